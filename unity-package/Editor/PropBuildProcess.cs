// vrprops editor: runs `vrprops build` as a child process. No UnityEditor dependency.
using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.Globalization;
using System.IO;
using System.Text;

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
            if (Kind == PropKind.Soft && !(YoungModulusPa > 0f && YoungModulusPa < 1e12f))
            {
                return "the material stiffness (Young's modulus) must be a positive number of pascals";
            }
            return null;
        }

        /// <summary>The command-line arguments of <c>vrprops build</c> (one string, quoted for Process.Start).</summary>
        public string Arguments()
        {
            var a = new List<string>
            {
                "build",
                MeshPath,
                "-o",
                OutputPath,
                "--kind",
                Kind == PropKind.Rigid ? "rigid" : "soft",
                "--preset",
                Preset == PropPreset.Paper ? "paper" : "compact",
                "--seed",
                Seed.ToString(CultureInfo.InvariantCulture),
                "--progress",
                "json",
            };
            if (Kind == PropKind.Soft)
            {
                a.Add("--young");
                a.Add(YoungModulusPa.ToString("R", CultureInfo.InvariantCulture));
            }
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
