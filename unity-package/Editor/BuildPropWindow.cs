// vrprops editor: Tools/VR Props/Build Prop... runs the offline pipeline without blocking the editor.
using System;
using System.IO;
using UnityEditor;
using UnityEngine;

namespace VrProps.EditorTools
{
    /// <summary>
    /// The Build Prop window: mesh file, rigid or soft, stiffness, preset and output folder; runs
    /// <c>vrprops build ... --progress json</c> as a child process, shows its progress, cancels it,
    /// and refreshes the AssetDatabase when the prop lands in the project.
    /// </summary>
    public sealed class BuildPropWindow : EditorWindow
    {
        PropBuildRequest request = new PropBuildRequest();
        PropBuildProcess running;
        string executable = "";
        string status = "";
        MessageType statusType = MessageType.None;
        // The scan's size in mesh units (vrprops info), measured once per path.
        string measuredPath;
        float[] measuredSize;
        string measureError;

        /// <summary>Opens the window.</summary>
        [MenuItem("Tools/VR Props/Build Prop...")]
        public static void Open()
        {
            BuildPropWindow w = GetWindow<BuildPropWindow>(false, "Build Prop");
            w.minSize = new Vector2(420f, 260f);
            w.Show();
        }

        void OnEnable()
        {
            executable = EditorPrefs.GetString(VrPropsSettings.ExecutableKey, "");
            BuildSession.RestoreForm(request);
            if (string.IsNullOrEmpty(request.OutputFolder))
            {
                request.OutputFolder = Path.Combine(Application.dataPath, "StreamingAssets");
            }
            running = BuildSession.Reattach();
            if (running != null)
            {
                status = "building " + request.OutputPath + " (reattached)";
                statusType = MessageType.Info;
            }
            EditorApplication.update += OnEditorUpdate;
        }

        // A domain reload (Play, a recompile) or closing the window: the build goes on, the session
        // keeps where it is, and the next OnEnable reads on.
        void OnDisable()
        {
            EditorApplication.update -= OnEditorUpdate;
            BuildSession.SaveForm(request);
            if (running != null)
            {
                BuildSession.Save(running);
                running.Detach();
                running = null;
            }
        }

        void OnGUI()
        {
            EditorGUILayout.LabelField("Scan", "");
            EditorGUILayout.BeginHorizontal();
            request.MeshPath = EditorGUILayout.TextField("Mesh (OBJ/PLY/glTF)", request.MeshPath);
            if (GUILayout.Button("Browse"))
            {
                string p = EditorUtility.OpenFilePanel("Mesh of the object", "", "obj,ply,gltf,glb");
                if (!string.IsNullOrEmpty(p))
                {
                    request.MeshPath = p;
                }
            }
            EditorGUILayout.EndHorizontal();
            request.Units = (MeshUnits)EditorGUILayout.EnumPopup("Mesh units", request.Units);
            if (request.Units == MeshUnits.Custom)
            {
                request.CustomScale = EditorGUILayout.FloatField("Metres per mesh unit", request.CustomScale);
            }
            ShowMeasuredSize();
            request.Kind = (PropKind)EditorGUILayout.EnumPopup("Object type", request.Kind);
            if (request.Kind == PropKind.Soft)
            {
                request.YoungModulusPa = EditorGUILayout.FloatField("Stiffness (Young's modulus, Pa)", request.YoungModulusPa);
            }
            request.Preset = (PropPreset)EditorGUILayout.EnumPopup("Training preset", request.Preset);
            request.Device = (PropTrainDevice)EditorGUILayout.EnumPopup("Training device", request.Device);
            EditorGUILayout.BeginHorizontal();
            request.OutputFolder = EditorGUILayout.TextField("Output folder", request.OutputFolder);
            if (GUILayout.Button("Browse"))
            {
                string p = EditorUtility.OpenFolderPanel("Output folder", request.OutputFolder, "");
                if (!string.IsNullOrEmpty(p))
                {
                    request.OutputFolder = p;
                }
            }
            EditorGUILayout.EndHorizontal();
            string exe = EditorGUILayout.TextField("vrprops executable", executable);
            if (exe != executable)
            {
                executable = exe;
                EditorPrefs.SetString(VrPropsSettings.ExecutableKey, executable);
            }

            if (running != null)
            {
                BuildProgress p = running.Latest;
                // The whole build's fraction, so the bar does not restart at every stage.
                double whole = p == null ? double.NaN : (!double.IsNaN(p.Overall) ? p.Overall : p.Fraction);
                float f = double.IsNaN(whole) ? 0f : (float)whole;
                string label = p == null ? "starting" : p.Stage + (string.IsNullOrEmpty(p.Message) ? "" : ": " + p.Message)
                    + (double.IsNaN(p.EtaSeconds) ? "" : " (" + Math.Ceiling(p.EtaSeconds) + " s left)");
                EditorGUI.ProgressBar(EditorGUILayout.GetControlRect(), f, label);
                if (GUILayout.Button("Cancel"))
                {
                    running.Cancel();
                }
            }
            else if (GUILayout.Button("Build"))
            {
                StartBuild();
            }
            if (!string.IsNullOrEmpty(status))
            {
                EditorGUILayout.HelpBox(status, statusType);
            }
        }

        /// <summary>
        /// Shows the scan's size in metres at the chosen units, with a warning and the likely units
        /// when it is not hand-sized (a scan in millimetres read as metres is 1,000 times too big).
        /// </summary>
        void ShowMeasuredSize()
        {
            if (string.IsNullOrEmpty(request.MeshPath) || !File.Exists(request.MeshPath))
            {
                return;
            }
            if (request.MeshPath != measuredPath)
            {
                measuredPath = request.MeshPath;
                string exe = VrPropsSettings.Find(executable, Environment.GetEnvironmentVariable("PATH"));
                measuredSize = null;
                measureError = exe == null ? "set the vrprops executable to measure the mesh" : null;
                if (exe != null)
                {
                    measuredSize = MeshSize.Measure(exe, request.MeshPath, 10000, out measureError);
                }
            }
            if (measuredSize == null)
            {
                EditorGUILayout.LabelField("Measured size", measureError ?? "");
                return;
            }
            bool fits;
            string text = MeshSize.Describe(measuredSize, request.Scale, out fits);
            if (fits)
            {
                EditorGUILayout.LabelField("Measured size", text);
            }
            else
            {
                EditorGUILayout.HelpBox("Measured size " + text, MessageType.Warning);
            }
        }

        void StartBuild()
        {
            string error = request.Validate();
            string exe = VrPropsSettings.Find(executable, Environment.GetEnvironmentVariable("PATH"));
            if (error == null && exe == null)
            {
                error = "the vrprops executable was not found ("
                    + (string.IsNullOrEmpty(executable) ? "none set, none on PATH" : "'" + executable + "' does not exist") + "): "
                    + VrPropsSettings.MissingExecutableHelp;
            }
            if (error != null)
            {
                status = error;
                statusType = MessageType.Error;
                return;
            }
            try
            {
                Directory.CreateDirectory(request.OutputFolder);
                string projectRoot = Path.GetDirectoryName(Application.dataPath);
                request.WorkFolder = request.DefaultWorkFolder(projectRoot);
                request.ProgressFile = request.WorkFolder + ".progress.jsonl";
                Directory.CreateDirectory(Path.GetDirectoryName(request.ProgressFile));
                File.Delete(request.ProgressFile);
                running = PropBuildProcess.Start(exe, request.Arguments(), request.OutputFolder, request.ProgressFile);
                BuildSession.Save(running);
                BuildSession.SaveForm(request);
                status = "building " + request.OutputPath;
                statusType = MessageType.Info;
            }
            catch (Exception e)
            {
                status = "could not start " + exe + ": " + e.Message;
                statusType = MessageType.Error;
            }
        }

        void OnEditorUpdate()
        {
            if (running == null)
            {
                return;
            }
            if (running.Poll().Count > 0)
            {
                BuildSession.Save(running);
                Repaint();
            }
            if (running.Running)
            {
                return;
            }
            running.WaitForExit(1000);
            running.Poll();
            BuildSession.Clear();
            // A reattached build is not this editor's child: its last progress line says how it ended.
            // `vrprops build`'s last line: stage "build" at fraction 1 ("wrote ...").
            BuildProgress last = running.Latest;
            bool done = last != null && (last.Stage == "done" || (last.Stage == "build" && last.Fraction >= 1.0));
            int code = running.ExitCode ?? (done ? 0 : -1);
            if (running.Cancelled)
            {
                request.RemoveTemporaries();
                status = "cancelled: finished stages are kept (" + request.WorkFolder + "), Build again resumes";
                statusType = MessageType.Warning;
            }
            else if (code == 0)
            {
                status = "built " + request.OutputPath;
                statusType = MessageType.Info;
                AssetDatabase.Refresh();
                try
                {
                    status += "; prefab " + CreatePropObject.CreatePrefab(request.OutputPath, CreatePropObject.AssetRoot) + " (drag it into the scene)";
                }
                catch (Exception e)
                {
                    status += "; no prefab (" + e.Message + "): use GameObject > VR Props > Create Prop Object";
                    statusType = MessageType.Warning;
                }
            }
            else
            {
                status = running.ExitCode.HasValue
                    ? "vrprops build failed (exit code " + code + "):\n" + (string.IsNullOrEmpty(running.ErrorText) ? "its messages are in the Editor log" : running.ErrorText)
                    : "vrprops build ended before it finished (last stage: " + (running.Latest != null ? running.Latest.Stage : "none") + "); the Editor log has its messages; Build again resumes";
                statusType = MessageType.Error;
            }
            running.Dispose();
            running = null;
            Repaint();
        }
    }
}
