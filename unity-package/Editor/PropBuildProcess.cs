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

    /// <summary>Where <c>vrprops build</c> trains the network (its <c>--device</c>).</summary>
    public enum PropTrainDevice
    {
        /// <summary>A hardware GPU when the vrprops binary was built with one (feature gpu or cuda) and one is usable, else the CPU.</summary>
        Auto,
        /// <summary>The CPU.</summary>
        Cpu,
        /// <summary>A GPU; the build fails when there is none.</summary>
        Gpu,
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
        /// <summary>Where to train (Auto passes no flag: the binary's default, auto).</summary>
        public PropTrainDevice Device = PropTrainDevice.Auto;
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
        /// <summary>
        /// Where <c>vrprops build</c> also appends its progress lines (<c>--progress-file</c>; empty:
        /// none). The window puts it beside the work folder (NAME.build.progress.jsonl), so a build outlives the window and a
        /// domain reload: the reopened window reads on from where it was.
        /// </summary>
        public string ProgressFile = "";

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
            if (!string.IsNullOrEmpty(ProgressFile))
            {
                a.Add("--progress-file=" + ProgressFile);
            }
            if (Device != PropTrainDevice.Auto)
            {
                a.Add("--device");
                a.Add(Device == PropTrainDevice.Gpu ? "gpu" : "cpu");
            }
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
        // With a progress file: the lines come from the file, read on from `offset`.
        readonly string progressFile;
        long offset;
        bool detached;
        readonly Queue<BuildProgress> progress = new Queue<BuildProgress>();
        readonly List<string> errorTail = new List<string>();
        readonly List<string> otherLines = new List<string>();
        bool cancelled;

        /// <summary>The latest progress line seen.</summary>
        public BuildProgress Latest { get; private set; }

        PropBuildProcess(Process p, string progressFile, long offset)
        {
            process = p;
            this.progressFile = progressFile;
            this.offset = offset;
        }

        /// <summary>The child's process id (kept by the window to reattach).</summary>
        public int ProcessId { get; private set; }

        /// <summary>The progress file read, or null (progress from stdout).</summary>
        public string ProgressFile
        {
            get { return progressFile; }
        }

        /// <summary>Bytes of the progress file consumed so far.</summary>
        public long Offset
        {
            get { return offset; }
        }

        /// <summary>Starts <paramref name="executable"/> with <paramref name="arguments"/>, its progress lines read from its stdout.</summary>
        /// <exception cref="FileNotFoundException">the executable does not exist.</exception>
        public static PropBuildProcess Start(string executable, string arguments, string workingDirectory)
        {
            return Start(executable, arguments, workingDirectory, null);
        }

        /// <summary>
        /// Starts <paramref name="executable"/> with <paramref name="arguments"/>; with a
        /// <paramref name="progressFile"/> (the one the arguments pass as <c>--progress-file</c>)
        /// the progress is read from that file and stdout is not redirected, so the child never
        /// blocks on a pipe nobody reads after a domain reload.
        /// </summary>
        /// <exception cref="FileNotFoundException">the executable does not exist.</exception>
        public static PropBuildProcess Start(string executable, string arguments, string workingDirectory, string progressFile)
        {
            if (string.IsNullOrEmpty(executable) || !File.Exists(executable))
            {
                throw new FileNotFoundException("the vrprops executable '" + executable + "' does not exist: " + VrPropsSettings.MissingExecutableHelp, executable);
            }
            bool fromFile = !string.IsNullOrEmpty(progressFile);
            var info = new ProcessStartInfo(executable, arguments)
            {
                UseShellExecute = false,
                // With a progress file nothing is piped: a pipe closed by a domain reload would
                // break the child's writes (Rust panics on a failed stderr write).
                RedirectStandardOutput = !fromFile,
                RedirectStandardError = !fromFile,
                CreateNoWindow = true,
                WorkingDirectory = string.IsNullOrEmpty(workingDirectory) ? Environment.CurrentDirectory : workingDirectory,
            };
            if (!fromFile)
            {
                info.StandardOutputEncoding = Encoding.UTF8;
                info.StandardErrorEncoding = Encoding.UTF8;
            }
            long start = fromFile && File.Exists(progressFile) ? new FileInfo(progressFile).Length : 0;
            var p = new Process { StartInfo = info, EnableRaisingEvents = true };
            var run = new PropBuildProcess(p, fromFile ? progressFile : null, start);
            if (!fromFile)
            {
                p.OutputDataReceived += (s, e) => run.OnOutput(e.Data);
            }
            if (!fromFile)
            {
                p.ErrorDataReceived += (s, e) => run.OnError(e.Data);
            }
            p.Start();
            run.ProcessId = p.Id;
            if (!fromFile)
            {
                p.BeginOutputReadLine();
                p.BeginErrorReadLine();
            }
            return run;
        }

        /// <summary>
        /// Reattaches to a build started earlier (before a domain reload, or by a window since
        /// closed): process <paramref name="processId"/>, its progress read on from byte
        /// <paramref name="fromOffset"/> of <paramref name="progressFile"/>. A process that has
        /// gone is reported as exited, the rest of its file still read. Its stderr is lost (it
        /// went to the old reader); the exit code is unknown (<see cref="ExitCode"/> null), the
        /// last progress line says how it ended.
        /// </summary>
        public static PropBuildProcess Attach(int processId, string progressFile, long fromOffset)
        {
            if (string.IsNullOrEmpty(progressFile))
            {
                throw new ArgumentException("a progress file is needed to reattach", "progressFile");
            }
            Process p = null;
            try
            {
                p = Process.GetProcessById(processId);
            }
            catch (ArgumentException)
            {
                // Not running any more.
            }
            catch (InvalidOperationException)
            {
            }
            var run = new PropBuildProcess(p, progressFile, Math.Max(0, fromOffset));
            run.ProcessId = processId;
            return run;
        }

        /// <summary>
        /// Stops reading without stopping the child (a domain reload, the window closing): the
        /// build goes on; <see cref="Attach"/> reads on. Only for a run with a progress file.
        /// </summary>
        public void Detach()
        {
            detached = true;
            if (process != null)
            {
                process.Dispose();
            }
        }

        /// <summary>
        /// Reads the progress file's new complete lines, to its end in 1 MiB steps. The offset
        /// moves only past whole lines (a line being written, or a character split between
        /// reads, is read whole next time, also by a reattached reader).
        /// </summary>
        void ReadFile()
        {
            if (progressFile == null || !File.Exists(progressFile))
            {
                return;
            }
            using (var f = new FileStream(progressFile, FileMode.Open, FileAccess.Read, FileShare.ReadWrite | FileShare.Delete))
            {
                while (f.Length > offset)
                {
                    f.Seek(offset, SeekOrigin.Begin);
                    var buf = new byte[Math.Min(f.Length - offset, 1 << 20)];
                    int n = f.Read(buf, 0, buf.Length);
                    int end = Array.LastIndexOf(buf, (byte)'\n', Math.Max(0, n - 1));
                    if (n <= 0 || end < 0)
                    {
                        return;
                    }
                    offset += end + 1;
                    foreach (string line in Encoding.UTF8.GetString(buf, 0, end).Split('\n'))
                    {
                        OnOutput(line.TrimEnd('\r'));
                    }
                }
            }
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
            if (!detached)
            {
                ReadFile();
            }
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
            get
            {
                try
                {
                    return process != null && !detached && !process.HasExited;
                }
                catch (InvalidOperationException)
                {
                    return false;
                }
            }
        }

        /// <summary>True after <see cref="Cancel"/>.</summary>
        public bool Cancelled
        {
            get { return cancelled; }
        }

        /// <summary>The exit code once exited (otherwise null).</summary>
        public int? ExitCode
        {
            get
            {
                try
                {
                    return process != null && !detached && process.HasExited ? process.ExitCode : (int?)null;
                }
                catch (InvalidOperationException)
                {
                    // A reattached process that is not this editor's child: no exit code.
                    return null;
                }
            }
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
                if (process != null && !process.HasExited)
                {
                    process.Kill();
                }
            }
            catch (InvalidOperationException)
            {
                // It exited in between.
            }
            catch (System.ComponentModel.Win32Exception)
            {
                // Gone, or not ours to kill.
            }
        }

        /// <summary>Waits up to <paramref name="milliseconds"/> for the child and its output (tests, shutdown).</summary>
        public bool WaitForExit(int milliseconds)
        {
            if (process == null)
            {
                return true;
            }
            if (!process.WaitForExit(milliseconds))
            {
                return false;
            }
            try
            {
                process.WaitForExit(); // flushes the asynchronous readers
            }
            catch (InvalidOperationException)
            {
            }
            return true;
        }

        /// <summary>Kills a running child and frees the process object (<see cref="Detach"/> leaves it running).</summary>
        public void Dispose()
        {
            if (detached)
            {
                return;
            }
            if (Running)
            {
                Cancel();
            }
            if (process != null)
            {
                process.Dispose();
            }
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
