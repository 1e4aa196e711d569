// vrprops editor: runs `vrprops build` as a child process. No UnityEditor dependency.
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.Globalization;
using System.IO;
using System.Text;
using System.Text.RegularExpressions;

namespace VrProps.EditorTools
{
    /// <summary>Rigid (0 blendshapes) or soft (FEM-simulated deformations).</summary>
    public enum PropKind
    {
        /// <summary>A rigid object: pose only.</summary>
        Rigid,
        /// <summary>A soft object: pose and shape.</summary>
        Soft,
    }

    /// <summary>The training preset of <c>vrprops build</c>.</summary>
    public enum PropPreset
    {
        /// <summary>The CPU default (minutes on a laptop).</summary>
        Compact,
        /// <summary>The paper's ResNet-34 at 384x384 (for a GPU; hours).</summary>
        Paper,
    }

    /// <summary>The length unit the scan's coordinates are in (scanners often write millimetres).</summary>
    public enum MeshUnits
    {
        /// <summary>Metres (the scale 1).</summary>
        Metres,
        /// <summary>Centimetres (the scale 0.01).</summary>
        Centimetres,
        /// <summary>Millimetres (the scale 0.001).</summary>
        Millimetres,
        /// <summary>Inches (the scale 0.0254).</summary>
        Inches,
        /// <summary>Any factor (<see cref="PropBuildRequest.CustomScale"/>).</summary>
        Custom,
    }

    /// <summary>What the Build Prop window asks <c>vrprops build</c> for.</summary>
    public sealed class PropBuildRequest
    {
        /// <summary>The scan: an OBJ, PLY, glTF or GLB file.</summary>
        public string MeshPath = "";
        /// <summary>Rigid or soft.</summary>
        public PropKind Kind = PropKind.Soft;
        /// <summary>Soft: the material's Young's modulus, pascals (a foam sponge is about 3e4).</summary>
        public float YoungModulusPa = 30000f;
        /// <summary>The training preset.</summary>
        public PropPreset Preset = PropPreset.Compact;
        /// <summary>The folder that receives NAME.vrprop (StreamingAssets for use at run time).</summary>
        public string OutputFolder = "";
        /// <summary>The prop's name (empty: the mesh file's name).</summary>
        public string Name = "";
        /// <summary>The seed of every random stage.</summary>
        public int Seed = 1;
        /// <summary>The unit of the scan's coordinates.</summary>
        public MeshUnits Units = MeshUnits.Metres;
        /// <summary>With <see cref="MeshUnits.Custom"/>: metres per mesh unit.</summary>
        public float CustomScale = 1f;
        /// <summary>
        /// The stages' work folder (empty: <c>NAME.build</c> beside the output, which under
        /// StreamingAssets would ship in player builds). The window uses
        /// <see cref="DefaultWorkFolder"/>, under the project's Library folder, which Unity
        /// neither imports nor ships.
        /// </summary>
        public string WorkFolder = "";

        /// <summary>The work folder for this prop in a project: <c>Library/VrProps/NAME.build</c>.</summary>
        public string DefaultWorkFolder(string projectRoot)
        {
            return Path.Combine(projectRoot, "Library", "VrProps", Path.GetFileNameWithoutExtension(OutputPath) + ".build");
        }

        /// <summary>
        /// Removes what a killed build left beside the prop folder (<c>.NAME.vrprop.tmp-PID</c>,
        /// <c>.NAME.vrprop.old-PID</c>: the package being written). The next build removes them
        /// too; this keeps a cancelled build from leaving them in the project.
        /// </summary>
        public void RemoveTemporaries()
        {
            string parent = Path.GetDirectoryName(OutputPath);
            string name = Path.GetFileName(OutputPath);
            if (string.IsNullOrEmpty(parent) || !Directory.Exists(parent))
            {
                return;
            }
            foreach (string pattern in new[] { "." + name + ".tmp-*", "." + name + ".old-*" })
            {
                foreach (string d in Directory.GetDirectories(parent, pattern))
                {
                    try { Directory.Delete(d, true); } catch (IOException) { } catch (UnauthorizedAccessException) { }
                }
            }
        }

        /// <summary>Metres per mesh unit (<c>vrprops build --scale</c>, build.toml <c>[import] scale</c>).</summary>
        public float Scale
        {
            get
            {
                switch (Units)
                {
                    case MeshUnits.Centimetres: return 0.01f;
                    case MeshUnits.Millimetres: return 0.001f;
                    case MeshUnits.Inches: return 0.0254f;
                    case MeshUnits.Custom: return CustomScale;
                    default: return 1f;
                }
            }
        }

        /// <summary>The prop folder this request produces.</summary>
        public string OutputPath
        {
            get
            {
                string n = string.IsNullOrEmpty(Name) ? Path.GetFileNameWithoutExtension(MeshPath) : Name;
                return Path.Combine(OutputFolder, n + ".vrprop");
            }
        }

        /// <summary>Checks the request; returns an error message or null.</summary>
        public string Validate()
        {
            if (string.IsNullOrEmpty(MeshPath) || !File.Exists(MeshPath))
            {
                return "choose the mesh file (OBJ, PLY, glTF or GLB): '" + MeshPath + "' does not exist";
            }
            string ext = Path.GetExtension(MeshPath).ToLowerInvariant();
            if (ext != ".obj" && ext != ".ply" && ext != ".gltf" && ext != ".glb")
            {
                return "the mesh must be .obj, .ply, .gltf or .glb, not '" + ext + "'";
            }
            if (string.IsNullOrEmpty(OutputFolder))
            {
                return "choose the output folder (Assets/StreamingAssets to use the prop at run time)";
            }
            if (!(Scale > 0f && Scale < 1e6f))
            {
                return "the scale (metres per mesh unit) must be a positive number";
            }
            if (Kind == PropKind.Soft && !(YoungModulusPa > 0f && YoungModulusPa < 1e12f))
            {
                return "the material stiffness (Young's modulus) must be a positive number of pascals";
            }
            return null;
        }

        /// <summary>The command-line arguments of <c>vrprops build</c> (one string, quoted for Process.Start).</summary>
        public string Arguments()
        {
            // Paths as `--flag=VALUE` and the mesh after `--`: a path that starts with '-' stays a path.
            var a = new List<string>
            {
                "build",
                "--output=" + OutputPath,
            };
            if (!string.IsNullOrEmpty(WorkFolder))
            {
                a.Add("--work=" + WorkFolder);
            }
            a.AddRange(new[]
            {
                "--kind",
                Kind == PropKind.Rigid ? "rigid" : "soft",
                "--preset",
                Preset == PropPreset.Paper ? "paper" : "compact",
                "--seed",
                Seed.ToString(CultureInfo.InvariantCulture),
                "--progress",
                "json",
            });
            if (Scale != 1f)
            {
                a.Add("--scale");
                a.Add(Scale.ToString("R", CultureInfo.InvariantCulture));
            }
            if (Kind == PropKind.Soft)
            {
                a.Add("--young");
                a.Add(YoungModulusPa.ToString("R", CultureInfo.InvariantCulture));
            }
            a.Add("--");
            a.Add(MeshPath);
            var b = new StringBuilder();
            foreach (string s in a)
            {
                if (b.Length > 0)
                {
                    b.Append(' ');
                }
                b.Append(Quote(s));
            }
            return b.ToString();
        }

        /// <summary>Quotes one argument by the rules Process.Start's parser (and the C runtime) undo.</summary>
        public static string Quote(string s)
        {
            if (s.Length > 0 && s.IndexOfAny(new[] { ' ', '\t', '"', '\\', '\'' }) < 0)
            {
                return s;
            }
            var b = new StringBuilder("\"");
            int slashes = 0;
            foreach (char c in s)
            {
                if (c == '\\')
                {
                    slashes++;
                    continue;
                }
                if (c == '"')
                {
                    b.Append('\\', slashes * 2 + 1);
                }
                else
                {
                    b.Append('\\', slashes);
                }
                slashes = 0;
                b.Append(c);
            }
            b.Append('\\', slashes * 2);
            b.Append('"');
            return b.ToString();
        }
    }

    /// <summary>
    /// The scan's measured size, from <c>vrprops info MESH --json</c> (its bounding box in mesh
    /// units), and what it means for a prop held in a hand. Main-thread use; <see cref="Measure"/>
    /// waits for the child at most its timeout.
    /// </summary>
    public static class MeshSize
    {
        /// <summary>The largest side a prop may have, metres (as <c>vrprops build</c> checks).</summary>
        public const float MaxSideMetres = 1f;
        /// <summary>The smallest side's limit, metres.</summary>
        public const float MinSideMetres = 0.02f;

        static readonly Regex SizeField = new Regex(
            "\"size\"\\s*:\\s*\\[\\s*([-+0-9.eE]+)\\s*,\\s*([-+0-9.eE]+)\\s*,\\s*([-+0-9.eE]+)\\s*\\]");

        /// <summary>The bounding-box size (x, y, z, mesh units) in <c>vrprops info --json</c> output, or null.</summary>
        public static float[] Parse(string json)
        {
            Match m = SizeField.Match(json ?? "");
            if (!m.Success)
            {
                return null;
            }
            var s = new float[3];
            for (int i = 0; i < 3; i++)
            {
                if (!float.TryParse(m.Groups[i + 1].Value, NumberStyles.Float, CultureInfo.InvariantCulture, out s[i]) || !(s[i] >= 0f))
                {
                    return null;
                }
            }
            return s;
        }

        /// <summary>
        /// Runs <c>executable info MESH --json</c> and returns the size in mesh units, or null with
        /// <paramref name="error"/> set (the child is killed after <paramref name="timeoutMs"/>).
        /// </summary>
        public static float[] Measure(string executable, string meshPath, int timeoutMs, out string error)
        {
            error = null;
            var psi = new ProcessStartInfo(executable, "info " + PropBuildRequest.Quote(meshPath) + " --json")
            {
                UseShellExecute = false,
                RedirectStandardOutput = true,
                RedirectStandardError = true,
                CreateNoWindow = true,
            };
            try
            {
                using (Process p = Process.Start(psi))
                {
                    var stdout = p.StandardOutput.ReadToEndAsync();
                    var stderr = p.StandardError.ReadToEndAsync();
                    if (!p.WaitForExit(timeoutMs))
                    {
                        try { p.Kill(); } catch (InvalidOperationException) { }
                        error = "vrprops info did not answer within " + timeoutMs + " ms";
                        return null;
                    }
                    p.WaitForExit();
                    if (p.ExitCode != 0)
                    {
                        error = stderr.Result.Trim();
                        return null;
                    }
                    float[] s = Parse(stdout.Result);
                    if (s == null)
                    {
                        error = "vrprops info printed no size";
                    }
                    return s;
                }
            }
            catch (Exception e) when (e is System.ComponentModel.Win32Exception || e is InvalidOperationException || e is IOException)
            {
                error = "cannot run " + executable + ": " + e.Message;
                return null;
            }
        }

        /// <summary>
        /// The size in metres at <paramref name="scale"/> and, when its largest side is outside
        /// hand size, the units that would bring it there: one line for the window.
        /// </summary>
        public static string Describe(float[] size, float scale, out bool fits)
        {
            float side = Math.Max(size[0], Math.Max(size[1], size[2]));
            float metres = side * scale;
            fits = metres >= MinSideMetres && metres <= MaxSideMetres;
            string text = string.Format(CultureInfo.InvariantCulture, "{0:0.###} x {1:0.###} x {2:0.###} m",
                size[0] * scale, size[1] * scale, size[2] * scale);
            if (fits)
            {
                return text;
            }
            var options = new List<string>();
            foreach (MeshUnits u in new[] { MeshUnits.Metres, MeshUnits.Centimetres, MeshUnits.Millimetres, MeshUnits.Inches })
            {
                float m = side * new PropBuildRequest { Units = u }.Scale;
                if (m >= MinSideMetres && m <= MaxSideMetres)
                {
                    options.Add(u.ToString().ToLowerInvariant() + string.Format(CultureInfo.InvariantCulture, " ({0:0.###} m)", m));
                }
            }
            return text + ": a prop held in a hand is " + MinSideMetres.ToString(CultureInfo.InvariantCulture) + " to "
                + MaxSideMetres.ToString(CultureInfo.InvariantCulture) + " m across; "
                + (options.Count > 0 ? "the scan is probably in " + string.Join(" or ", options) : "set a custom scale")
                + " (Units)";
        }
    }

    /// <summary>
    /// A running <c>vrprops</c> child process. Its stdout's JSON progress lines and its stderr are
    /// read on thread-pool threads into queues; the editor drains them with <see cref="Poll"/> from
    /// its update loop, so it never blocks. Thread rules: Poll, Cancel and the properties from one
    /// thread (the editor's main thread).
    /// </summary>
    public sealed class PropBuildProcess : IDisposable
    {
        readonly Process process;
        readonly object gate = new object();
        readonly Queue<BuildProgress> progress = new Queue<BuildProgress>();
        readonly List<string> errorTail = new List<string>();
        readonly List<string> otherLines = new List<string>();
        bool cancelled;

        /// <summary>The latest progress line seen.</summary>
        public BuildProgress Latest { get; private set; }

        PropBuildProcess(Process p)
        {
            process = p;
        }

        /// <summary>Starts <paramref name="executable"/> with <paramref name="arguments"/>.</summary>
        /// <exception cref="FileNotFoundException">the executable does not exist.</exception>
        public static PropBuildProcess Start(string executable, string arguments, string workingDirectory)
        {
            if (string.IsNullOrEmpty(executable) || !File.Exists(executable))
            {
                throw new FileNotFoundException("the vrprops executable '" + executable + "' does not exist: " + VrPropsSettings.MissingExecutableHelp, executable);
            }
            var info = new ProcessStartInfo(executable, arguments)
            {
                UseShellExecute = false,
                RedirectStandardOutput = true,
                RedirectStandardError = true,
                CreateNoWindow = true,
                WorkingDirectory = string.IsNullOrEmpty(workingDirectory) ? Environment.CurrentDirectory : workingDirectory,
                StandardOutputEncoding = Encoding.UTF8,
                StandardErrorEncoding = Encoding.UTF8,
            };
            var p = new Process { StartInfo = info, EnableRaisingEvents = true };
            var run = new PropBuildProcess(p);
            p.OutputDataReceived += (s, e) => run.OnOutput(e.Data);
            p.ErrorDataReceived += (s, e) => run.OnError(e.Data);
            p.Start();
            p.BeginOutputReadLine();
            p.BeginErrorReadLine();
            return run;
        }

        void OnOutput(string line)
        {
            if (line == null)
            {
                return;
            }
            BuildProgress bp;
            lock (gate)
            {
                if (BuildProgress.TryParse(line, out bp))
                {
                    progress.Enqueue(bp);
                }
                else if (line.Length > 0)
                {
                    otherLines.Add(line);
                }
            }
        }

        void OnError(string line)
        {
            if (line == null)
            {
                return;
            }
            lock (gate)
            {
                errorTail.Add(line);
                if (errorTail.Count > 40)
                {
                    errorTail.RemoveAt(0);
                }
            }
        }

        /// <summary>The progress lines that arrived since the last call (never blocks).</summary>
        public List<BuildProgress> Poll()
        {
            var r = new List<BuildProgress>();
            lock (gate)
            {
                while (progress.Count > 0)
                {
                    r.Add(progress.Dequeue());
                }
            }
            if (r.Count > 0)
            {
                Latest = r[r.Count - 1];
            }
            return r;
        }

        /// <summary>True until the child has exited.</summary>
        public bool Running
        {
            get { return !process.HasExited; }
        }

        /// <summary>True after <see cref="Cancel"/>.</summary>
        public bool Cancelled
        {
            get { return cancelled; }
        }

        /// <summary>The exit code once exited (otherwise null).</summary>
        public int? ExitCode
        {
            get { return process.HasExited ? process.ExitCode : (int?)null; }
        }

        /// <summary>The last lines of the child's stderr (its error messages).</summary>
        public string ErrorText
        {
            get
            {
                lock (gate)
                {
                    return string.Join("\n", errorTail.ToArray());
                }
            }
        }

        /// <summary>Stdout lines that were not progress JSON.</summary>
        public string OtherOutput
        {
            get
            {
                lock (gate)
                {
                    return string.Join("\n", otherLines.ToArray());
                }
            }
        }

        /// <summary>Stops the child. `vrprops build` keeps every finished stage, so a rerun resumes.</summary>
        public void Cancel()
        {
            cancelled = true;
            try
            {
                if (!process.HasExited)
                {
                    process.Kill();
                }
            }
            catch (InvalidOperationException)
            {
                // It exited in between.
            }
        }

        /// <summary>Waits up to <paramref name="milliseconds"/> for the child and its output (tests, shutdown).</summary>
        public bool WaitForExit(int milliseconds)
        {
            if (!process.WaitForExit(milliseconds))
            {
                return false;
            }
            process.WaitForExit(); // flushes the asynchronous readers
            return true;
        }

        /// <summary>Kills a running child and frees the process object.</summary>
        public void Dispose()
        {
            if (Running)
            {
                Cancel();
            }
            process.Dispose();
        }
    }

    /// <summary>Where the <c>vrprops</c> executable is (a setting; else found on PATH).</summary>
    public static class VrPropsSettings
    {
        /// <summary>The EditorPrefs key of the executable path.</summary>
        public const string ExecutableKey = "VrProps.ExecutablePath";

        /// <summary>What to do when the executable is missing.</summary>
        public const string MissingExecutableHelp =
            "build it with `cargo build --release --features train` in the vrprops repository (it is target/release/vrprops) "
            + "and set its path in Tools/VR Props/Build Prop... > vrprops executable, or put it on PATH";

        /// <summary>
        /// The executable: <paramref name="configured"/> when it exists, else <c>vrprops</c>
        /// (<c>vrprops.exe</c> on Windows) in a folder of <paramref name="pathVariable"/>; null when none.
        /// </summary>
        public static string Find(string configured, string pathVariable)
        {
            if (!string.IsNullOrEmpty(configured))
            {
                return File.Exists(configured) ? Path.GetFullPath(configured) : null;
            }
            if (string.IsNullOrEmpty(pathVariable))
            {
                return null;
            }
            bool windows = Environment.OSVersion.Platform == PlatformID.Win32NT;
            string name = windows ? "vrprops.exe" : "vrprops";
            foreach (string dir in pathVariable.Split(Path.PathSeparator))
            {
                if (dir.Length == 0)
                {
                    continue;
                }
                try
                {
                    string candidate = Path.Combine(dir, name);
                    if (File.Exists(candidate))
                    {
                        return candidate;
                    }
                }
                catch (ArgumentException)
                {
                    // A malformed PATH entry.
                }
            }
            return null;
        }
    }
}
