// vrprops editor: what survives a domain reload of the Build Prop window (SessionState).
using System;
using System.Globalization;
using UnityEditor;

namespace VrProps.EditorTools
{
    /// <summary>
    /// The running build and the window's form kept in <c>SessionState</c> (one editor session:
    /// it survives domain reloads, Play mode and the window closing; not an editor restart). The
    /// build keeps its process id, its progress file and how far it was read, so a reopened
    /// window reattaches (<see cref="PropBuildProcess.Attach"/>). Main thread only.
    /// </summary>
    public static class BuildSession
    {
        const string Pid = "VrProps.Build.Pid";
        const string File = "VrProps.Build.ProgressFile";
        const string Offset = "VrProps.Build.Offset";
        const string Form = "VrProps.Build.Form.";

        /// <summary>Keeps where <paramref name="run"/> is (nothing for a run without a progress file).</summary>
        public static void Save(PropBuildProcess run)
        {
            if (run == null || string.IsNullOrEmpty(run.ProgressFile))
            {
                return;
            }
            SessionState.SetInt(Pid, run.ProcessId);
            SessionState.SetString(File, run.ProgressFile);
            SessionState.SetString(Offset, run.Offset.ToString(CultureInfo.InvariantCulture));
        }

        /// <summary>The build this session left running (or finished since), read on; null when none.</summary>
        public static PropBuildProcess Reattach()
        {
            int pid = SessionState.GetInt(Pid, 0);
            string file = SessionState.GetString(File, "");
            if (pid == 0 || string.IsNullOrEmpty(file))
            {
                return null;
            }
            long offset;
            long.TryParse(SessionState.GetString(Offset, "0"), NumberStyles.Integer, CultureInfo.InvariantCulture, out offset);
            return PropBuildProcess.Attach(pid, file, offset);
        }

        /// <summary>Forgets the build (it ended and its result was shown).</summary>
        public static void Clear()
        {
            SessionState.EraseInt(Pid);
            SessionState.EraseString(File);
            SessionState.EraseString(Offset);
        }

        /// <summary>Keeps the form's fields.</summary>
        public static void SaveForm(PropBuildRequest r)
        {
            SessionState.SetString(Form + "MeshPath", r.MeshPath);
            SessionState.SetInt(Form + "Kind", (int)r.Kind);
            SessionState.SetFloat(Form + "YoungModulusPa", r.YoungModulusPa);
            SessionState.SetInt(Form + "Preset", (int)r.Preset);
            SessionState.SetInt(Form + "Device", (int)r.Device);
            SessionState.SetString(Form + "OutputFolder", r.OutputFolder);
            SessionState.SetString(Form + "Name", r.Name);
            SessionState.SetInt(Form + "Seed", r.Seed);
            SessionState.SetInt(Form + "Units", (int)r.Units);
            SessionState.SetFloat(Form + "CustomScale", r.CustomScale);
            SessionState.SetString(Form + "WorkFolder", r.WorkFolder);
            SessionState.SetString(Form + "ProgressFile", r.ProgressFile);
            SessionState.SetInt(Form + "Saved", 1);
        }

        /// <summary>Puts the kept fields back into <paramref name="r"/> (unchanged when none were kept).</summary>
        public static void RestoreForm(PropBuildRequest r)
        {
            if (SessionState.GetInt(Form + "Saved", 0) != 1)
            {
                return;
            }
            r.MeshPath = SessionState.GetString(Form + "MeshPath", r.MeshPath);
            r.Kind = (PropKind)SessionState.GetInt(Form + "Kind", (int)r.Kind);
            r.YoungModulusPa = SessionState.GetFloat(Form + "YoungModulusPa", r.YoungModulusPa);
            r.Preset = (PropPreset)SessionState.GetInt(Form + "Preset", (int)r.Preset);
            r.Device = (PropTrainDevice)SessionState.GetInt(Form + "Device", (int)r.Device);
            r.OutputFolder = SessionState.GetString(Form + "OutputFolder", r.OutputFolder);
            r.Name = SessionState.GetString(Form + "Name", r.Name);
            r.Seed = SessionState.GetInt(Form + "Seed", r.Seed);
            r.Units = (MeshUnits)SessionState.GetInt(Form + "Units", (int)r.Units);
            r.CustomScale = SessionState.GetFloat(Form + "CustomScale", r.CustomScale);
            r.WorkFolder = SessionState.GetString(Form + "WorkFolder", r.WorkFolder);
            r.ProgressFile = SessionState.GetString(Form + "ProgressFile", r.ProgressFile);
        }
    }
}
