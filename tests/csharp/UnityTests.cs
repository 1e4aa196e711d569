// The Unity-facing scripts (component, editor runner) against the UnityEngine stubs, and the
// component against the real native library. Run by tests/csharp.rs:
//   mono unity_tests.exe PROP TMPDIR
using System;
using System.Collections.Generic;
using System.IO;
using System.Threading;
using UnityEngine;
using VrProps.EditorTools;

namespace VrProps.Tests
{
    using TrackerComponent = VrProps.Unity.TrackedProp;

    internal static class UnityTests
    {
        static void SameRotation(Quaternion a, Quaternion b, string what)
        {
            double d = Math.Abs(a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w);
            TestKit.True(d > 1 - 1e-5, what + ": " + a + " vs " + b);
        }

        static void SamePoint(Vector3 a, Vector3 b, string what)
        {
            TestKit.Near(a.x, b.x, 1e-5, what + " x");
            TestKit.Near(a.y, b.y, 1e-5, what + " y");
            TestKit.Near(a.z, b.z, 1e-5, what + " z");
        }

        sealed class Scene
        {
            internal GameObject Camera = new GameObject("camera");
            internal GameObject Prop = new GameObject("prop");
            internal SkinnedMeshRenderer Renderer;
            internal TrackerComponent Tracker;

            internal Scene(params string[] meshBlendshapes)
            {
                var model = new GameObject("model");
                model.transform.SetParent(Prop.transform);
                Renderer = model.AddComponent<SkinnedMeshRenderer>();
                Renderer.sharedMesh = new Mesh { name = "sponge" };
                Renderer.sharedMesh.blendShapeNames.AddRange(meshBlendshapes);
                Tracker = Prop.AddComponent<TrackerComponent>();
                Camera.transform.position = new Vector3(0f, 1.5f, -0.2f);
                // 90 degrees about Unity's y.
                Camera.transform.rotation = new Quaternion(0f, (float)Math.Sin(Math.PI / 4), 0f, (float)Math.Cos(Math.PI / 4));
                Tracker.cameraTransform = Camera.transform;
            }
        }

        static TrackState State(float[] w, bool valid)
        {
            var s = new TrackState(w.Length);
            Array.Copy(w, s.Weights, w.Length);
            s.Position = new Float3(0.1f, 0.2f, 0.7f);
            double n = Math.Sqrt(0.1 * 0.1 + 0.2 * 0.2 + 0.3 * 0.3 + 0.9 * 0.9);
            s.Rotation = new Quat((float)(0.1 / n), (float)(0.2 / n), (float)(0.3 / n), (float)(0.9 / n));
            s.Valid = valid;
            s.Status = valid ? TrackStatus.Tracking : TrackStatus.Lost;
            return s;
        }

        /// <summary>Polls the component until its worker's open is adopted (or 60 s pass).</summary>
        static void WaitOpened(TrackerComponent c)
        {
            DateTime deadline = DateTime.UtcNow.AddSeconds(60);
            while (c.Phase == TrackerComponent.OpenPhase.Opening && DateTime.UtcNow < deadline)
            {
                c.Poll(1f / 60f);
                Thread.Sleep(2);
            }
        }

        /// <summary>Waits up to 30 s for a condition that background work makes true.</summary>
        static bool WaitFor(Func<bool> done)
        {
            DateTime deadline = DateTime.UtcNow.AddSeconds(30);
            while (!done() && DateTime.UtcNow < deadline)
            {
                Thread.Sleep(5);
            }
            return done();
        }

        static string WriteScript(string dir, string name, string body)
        {
            string path = Path.Combine(dir, name);
            File.WriteAllText(path, "#!/bin/sh\n" + body + "\n");
            var chmod = System.Diagnostics.Process.Start("chmod", "+x \"" + path + "\"");
            chmod.WaitForExit();
            return path;
        }

        static int Main(string[] args)
        {
            if (args.Length != 2)
            {
                Console.WriteLine("usage: unity_tests.exe PROP TMPDIR");
                return 2;
            }
            string propPath = args[0], tmp = args[1];
            var t = new TestKit();
            string[] names = { "pc1+", "pc1-", "pc2+", "pc2-" };

            t.Case("Apply: weights by name, times 100; missing names skipped", () =>
            {
                var scene = new Scene("pc2-", "pc1+", "other", "pc1-");
                TestKit.True(scene.Tracker.BindNames(names) == 1, "pc2+ is missing");
                scene.Tracker.Apply(State(new[] { 0.3f, 0f, 0.9f, 0.5f }, true), 1f / 60f);
                SkinnedMeshRenderer r = scene.Renderer;
                TestKit.Near(r.GetBlendShapeWeight(1), 30.0, 1e-4, "pc1+ = 100 * 0.3");
                TestKit.Near(r.GetBlendShapeWeight(3), 0.0, 1e-4, "pc1- = 0");
                TestKit.Near(r.GetBlendShapeWeight(0), 50.0, 1e-4, "pc2- = 100 * 0.5");
                TestKit.True(!r.weights.ContainsKey(2), "the mesh's own blendshape is untouched");
                TestKit.Near(scene.Tracker.AppliedWeights[2], 0.9, 1e-6, "pc2+ kept in AppliedWeights");
            });

            t.Case("Apply: the camera-frame pose converted and placed relative to the camera", () =>
            {
                var scene = new Scene("pc1+", "pc1-");
                scene.Tracker.BindNames(new[] { "pc1+", "pc1-" });
                TrackState s = State(new[] { 0.2f, 0.4f }, true);
                scene.Tracker.meshImportedFromGltf = false;
                scene.Tracker.Apply(s, 1f / 60f);
                Transform cam = scene.Camera.transform;
                var local = new Vector3(0.1f, -0.2f, 0.7f); // (x, -y, z)
                SamePoint(scene.Prop.transform.position, cam.rotation * local + cam.position, "position");
                var qu = new Quaternion(-s.Rotation.X, s.Rotation.Y, -s.Rotation.Z, s.Rotation.W); // (-x, y, -z, w)
                SameRotation(scene.Prop.transform.rotation, cam.rotation * qu, "rotation");

                // A glTF-imported mesh (x negated by the importer) gets a half turn about its z:
                // a model point v (glTF frame) imported as (-vx, vy, vz) lands where the camera sees R v.
                var gltf = new Scene("pc1+", "pc1-");
                gltf.Tracker.BindNames(new[] { "pc1+", "pc1-" });
                gltf.Tracker.cameraTransform = null;
                gltf.Tracker.Apply(s, 1f / 60f);
                var v = new Float3(0.03f, -0.01f, 0.02f);
                Quat q = s.Rotation;
                var rq = new Quaternion(q.X, q.Y, q.Z, q.W);
                Vector3 seen = rq * new Vector3(v.X, v.Y, v.Z); // camera frame (OpenCV)
                Vector3 expected = new Vector3(seen.x, -seen.y, seen.z) + new Vector3(0.1f, -0.2f, 0.7f);
                Vector3 got = gltf.Prop.transform.rotation * new Vector3(-v.X, v.Y, v.Z) + gltf.Prop.transform.position;
                SamePoint(got, expected, "a glTF-imported vertex");
            });

            t.Case("Apply: lost and found events; the renderer hides while lost", () =>
            {
                var scene = new Scene("pc1+", "pc1-");
                scene.Tracker.BindNames(new[] { "pc1+", "pc1-" });
                int lost = 0, found = 0;
                scene.Tracker.onTrackingLost.AddListener(() => lost++);
                scene.Tracker.onTrackingFound.AddListener(() => found++);
                scene.Tracker.Apply(State(new[] { 0.2f, 0f }, true), 1f / 60f);
                TestKit.True(found == 1 && lost == 0 && scene.Tracker.IsTracking, "found once");
                Vector3 before = scene.Prop.transform.position;
                scene.Tracker.Apply(State(new[] { 0.9f, 0f }, false), 1f / 60f);
                scene.Tracker.Apply(State(new[] { 0.9f, 0f }, false), 1f / 60f);
                TestKit.True(lost == 1 && !scene.Tracker.IsTracking && !scene.Renderer.enabled, "lost once, hidden");
                SamePoint(scene.Prop.transform.position, before, "a lost state moves nothing");
                TestKit.Near(scene.Renderer.GetBlendShapeWeight(0), 20.0, 1e-4, "a lost state sets no weights");
                scene.Tracker.Apply(State(new[] { 0.9f, 0f }, true), 1f / 60f);
                TestKit.True(found == 2 && scene.Renderer.enabled, "found again, shown");
            });

            t.Case("Apply: smoothing is exponential per 1/60 s", () =>
            {
                var scene = new Scene("pc1+", "pc1-");
                scene.Tracker.BindNames(new[] { "pc1+", "pc1-" });
                scene.Tracker.cameraTransform = null;
                scene.Tracker.Apply(State(new[] { 0f, 0f }, true), 1f / 60f);
                scene.Tracker.positionSmoothing = 0.5f;
                scene.Tracker.weightSmoothing = 0.5f;
                TrackState s = State(new[] { 1f, 0f }, true);
                s.Position = new Float3(0.3f, 0.2f, 0.7f);
                scene.Tracker.Apply(s, 1f / 60f);
                TestKit.Near(scene.Prop.transform.position.x, 0.2, 1e-5, "halfway in one 1/60 s frame");
                TestKit.Near(scene.Renderer.GetBlendShapeWeight(0), 50.0, 1e-3, "weight halfway");
                scene.Tracker.Apply(s, 2f / 60f);
                TestKit.Near(scene.Prop.transform.position.x, 0.2 + 0.1 * 0.75, 1e-5, "three quarters of the rest in 2/60 s");
            });

            t.Case("the component on the real native tracker (synthetic source)", () =>
            {
                var scene = new Scene("pc1+", "pc1-", "pc2+", "pc2-");
                TrackerComponent c = scene.Tracker;
                c.propPath = Path.GetFullPath(propPath);
                c.source = TrackerComponent.Source.Synthetic;
                c.syntheticSeed = 4;
                c.Begin();
                TestKit.True(c.Phase == TrackerComponent.OpenPhase.Opening && c.Prop == null, "opening on the worker");
                WaitOpened(c);
                TestKit.True(string.IsNullOrEmpty(c.LastError), "no error: " + c.LastError);
                TestKit.True(c.Prop != null && c.Prop.BlendshapeCount >= 4, "the prop loaded");
                DateTime deadline = DateTime.UtcNow.AddSeconds(120);
                while (DateTime.UtcNow < deadline && (c.State == null || c.State.Processed < 20 || !c.IsTracking))
                {
                    c.Poll(1f / 60f);
                    Thread.Sleep(5);
                }
                TestKit.True(c.State != null && c.State.Processed >= 20, "20 frames tracked");
                TestKit.True(c.IsTracking, "tracking");
                // The pose applied is the state read, converted (the glTF half turn included).
                TrackState s = c.State;
                Transform cam = scene.Camera.transform;
                Float3 p = CameraFrame.ToUnityPosition(s.Position);
                SamePoint(scene.Prop.transform.position, cam.rotation * new Vector3(p.X, p.Y, p.Z) + cam.position, "applied position");
                Quat q = CameraFrame.ToUnityRotation(s.Rotation);
                SameRotation(scene.Prop.transform.rotation, cam.rotation * new Quaternion(q.X, q.Y, q.Z, q.W) * new Quaternion(0f, 0f, 1f, 0f), "applied rotation");
                for (int i = 0; i < 4; i++)
                {
                    TestKit.Near(scene.Renderer.GetBlendShapeWeight(i), 100.0 * s.Weights[i], 1e-3, "weight " + i);
                }
                TestKit.True(s.Position.Z > 0.2f && s.Position.Z < 2f, "in front of the camera: " + s.Position);
                c.End();
                TestKit.True(c.Prop == null && c.State == null, "End frees everything");
                c.Poll(1f / 60f); // a no-op once ended
            });

            t.Case("the component reports a bad prop path without throwing", () =>
            {
                var scene = new Scene("pc1+");
                scene.Tracker.propPath = "no-such-prop.vrprop";
                int logged = UnityEngine.Debug.Logged.Count;
                string raised = null;
                scene.Tracker.onError.AddListener(m => raised = m);
                scene.Tracker.Begin();
                WaitOpened(scene.Tracker);
                TestKit.True(scene.Tracker.Phase == TrackerComponent.OpenPhase.Failed, "failed: " + scene.Tracker.Phase);
                TestKit.True(scene.Tracker.LastError.Contains("no-such-prop") && raised == scene.Tracker.LastError, "LastError names the prop and onError raised it: " + scene.Tracker.LastError);
                UnityEditor.MessageType shown;
                string status = TrackedPropEditor.Status(scene.Tracker, out shown);
                TestKit.True(shown == UnityEditor.MessageType.Error && status.Contains("no-such-prop"), "the inspector shows the error: " + status);
                TestKit.True(UnityEngine.Debug.Logged.Count == logged + 1 && UnityEngine.Debug.Logged[logged].StartsWith("error:"), "one error logged");
                TestKit.True(TrackerComponent.ResolvePath("a.vrprop") == Path.Combine(Application.streamingAssetsPath, "a.vrprop"), "relative to StreamingAssets");
                TestKit.True(TrackerComponent.ResolvePath("/abs/a.vrprop") == "/abs/a.vrprop", "absolute kept");
            });

            t.Case("editor: progress lines parse; anything else is not progress", () =>
            {
                BuildProgress p;
                TestKit.True(BuildProgress.TryParse("{\"stage\": \"train\", \"fraction\": 0.25, \"eta_s\": 12.5, \"message\": \"epoch 2/8 \\\"ok\\\"\", \"epoch_metrics\": {\"mse\": [1, 2e-3]}}", out p), "a full line");
                TestKit.True(p.Stage == "train" && p.Fraction == 0.25 && p.EtaSeconds == 12.5 && p.Message == "epoch 2/8 \"ok\"", "fields: " + p.Message);
                TestKit.True(p.Fields["epoch_metrics"] is Dictionary<string, object>, "nested object kept");
                TestKit.True(BuildProgress.TryParse("{\"stage\":\"simulate\",\"fraction\":1.5,\"eta_s\":null}", out p) && p.Fraction == 1.0 && double.IsNaN(p.EtaSeconds), "clamped, null ETA");
                foreach (string bad in new[] { "", "building...", "{\"stage\": }", "[1, 2]", "{\"a\": 1} trailing", "{\"a\": \"unterminated}", new string('[', 100) })
                {
                    TestKit.True(!BuildProgress.TryParse(bad, out p) && p == null, "not progress: " + bad);
                }
            });

            t.Case("editor: the build command line survives spaces and quotes", () =>
            {
                string dir = Path.Combine(tmp, "args");
                Directory.CreateDirectory(dir);
                string mesh = Path.Combine(dir, "my \"soft\" sponge.obj");
                File.WriteAllText(mesh, "v 0 0 0\n");
                var req = new PropBuildRequest { MeshPath = mesh, OutputFolder = Path.Combine(dir, "Streaming Assets"), YoungModulusPa = 25000f, Seed = 3 };
                TestKit.True(req.Validate() == null, "valid: " + req.Validate());
                string echo = WriteScript(dir, "echo-args", "for a in \"$@\"; do printf '%s\\n' \"$a\"; done > \"" + Path.Combine(dir, "got.txt") + "\"");
                using (PropBuildProcess run = PropBuildProcess.Start(echo, req.Arguments(), dir))
                {
                    TestKit.True(run.WaitForExit(20000) && run.ExitCode == 0, "the script ran");
                }
                string[] got = File.ReadAllLines(Path.Combine(dir, "got.txt"));
                string[] want = { "build", "--output=" + Path.Combine(req.OutputFolder, "my \"soft\" sponge.vrprop"), "--kind", "soft", "--preset", "compact", "--seed", "3", "--progress", "json", "--young", "25000", "--", mesh };
                TestKit.True(string.Join("|", got) == string.Join("|", want), "arguments: " + string.Join("|", got));
                req.Device = PropTrainDevice.Gpu;
                TestKit.True(req.Arguments().Contains(" --device gpu "), "the training device is passed: " + req.Arguments());
                req.Device = PropTrainDevice.Auto;
                // The work folder outside Assets (Library/ is neither imported nor shipped).
                req.WorkFolder = req.DefaultWorkFolder(dir);
                TestKit.True(req.WorkFolder == Path.Combine(dir, "Library", "VrProps", "my \"soft\" sponge.build"), "work folder: " + req.WorkFolder);
                TestKit.True(req.Arguments().Contains(PropBuildRequest.Quote("--work=" + req.WorkFolder)), "the work folder is passed: " + req.Arguments());
                // What a cancelled build left beside the prop is removed.
                string left = Path.Combine(req.OutputFolder, ".my \"soft\" sponge.vrprop.tmp-42");
                Directory.CreateDirectory(left);
                File.WriteAllText(Path.Combine(left, "prop.json"), "{}");
                req.RemoveTemporaries();
                TestKit.True(!Directory.Exists(left), "temporaries removed");
                TestKit.True(new PropBuildRequest { MeshPath = mesh }.Validate().Contains("output folder"), "an output folder is required");
                TestKit.True(new PropBuildRequest { MeshPath = "/nope.obj", OutputFolder = dir }.Validate().Contains("does not exist"), "a missing mesh is named");
                TestKit.True(new PropBuildRequest { MeshPath = mesh, OutputFolder = dir, YoungModulusPa = -1f }.Validate().Contains("stiffness"), "a bad stiffness");
            });

            t.Case("editor: the scan's units and measured size", () =>
            {
                string dir = Path.Combine(tmp, "units");
                Directory.CreateDirectory(dir);
                string mesh = Path.Combine(dir, "scan.obj");
                File.WriteAllText(mesh, "v 0 0 0\n");
                var req = new PropBuildRequest { MeshPath = mesh, OutputFolder = dir, Units = MeshUnits.Millimetres, Kind = PropKind.Rigid };
                TestKit.True(req.Validate() == null && req.Scale == 0.001f, "millimetres: " + req.Scale);
                TestKit.True(req.Arguments().Contains(" --scale 0.001 "), "the scale is passed: " + req.Arguments());
                TestKit.True(!new PropBuildRequest { MeshPath = mesh, OutputFolder = dir }.Arguments().Contains("--scale"), "metres pass no scale");
                TestKit.True(new PropBuildRequest { MeshPath = mesh, OutputFolder = dir, Units = MeshUnits.Custom, CustomScale = 0f }.Validate().Contains("scale"), "a zero scale is refused");
                // What vrprops info --json prints, and a child that prints it.
                string json = "{\n  \"positions\": 8,\n  \"size\": [\n    120.6,\n    80,\n    4e1\n  ],\n  \"has_uvs\": false\n}";
                float[] size = MeshSize.Parse(json);
                TestKit.True(size != null && size[0] == 120.6f && size[1] == 80f && size[2] == 40f, "parsed");
                TestKit.True(MeshSize.Parse("{\"size\": [1, 2]}") == null && MeshSize.Parse("") == null, "no size");
                string info = WriteScript(dir, "info", "[ \"$1\" = info ] && [ \"$3\" = --json ] && printf '%s' '" + json.Replace("\n", "") + "'");
                string error;
                float[] measured = MeshSize.Measure(info, mesh, 20000, out error);
                TestKit.True(measured != null && measured[0] == 120.6f && error == null, "measured through the child: " + error);
                string failing = WriteScript(dir, "fails", "echo 'no such mesh' >&2; exit 1");
                TestKit.True(MeshSize.Measure(failing, mesh, 20000, out error) == null && error == "no such mesh", "its error: " + error);
                string slow = WriteScript(dir, "slow", "sleep 30");
                TestKit.True(MeshSize.Measure(slow, mesh, 300, out error) == null && error.Contains("300 ms"), "bounded wait: " + error);
                bool fits;
                string said = MeshSize.Describe(size, 1f, out fits);
                TestKit.True(!fits && said.Contains("millimetres (0.121 m)") && said.Contains("120.6 x 80 x 40 m"), "read as metres: " + said);
                said = MeshSize.Describe(size, 0.001f, out fits);
                TestKit.True(fits && said == "0.121 x 0.08 x 0.04 m", "as millimetres: " + said);
            });

            t.Case("editor: progress from a running child; exit codes and stderr", () =>
            {
                string dir = Path.Combine(tmp, "run");
                Directory.CreateDirectory(dir);
                string ok = WriteScript(dir, "ok", "echo '{\"stage\":\"simulate\",\"fraction\":0.5}'; echo 'not json'; sleep 0.2; echo '{\"stage\":\"train\",\"fraction\":1.0}'; echo '{\"stage\":\"done\",\"fraction\":1.0,\"message\":\"sponge.vrprop\"}'");
                var seen = new List<BuildProgress>();
                using (PropBuildProcess run = PropBuildProcess.Start(ok, "", dir))
                {
                    DateTime deadline = DateTime.UtcNow.AddSeconds(20);
                    while (run.Running && DateTime.UtcNow < deadline)
                    {
                        seen.AddRange(run.Poll());
                        Thread.Sleep(10);
                    }
                    TestKit.True(run.WaitForExit(5000), "exited");
                    seen.AddRange(run.Poll());
                    TestKit.True(run.ExitCode == 0 && !run.Cancelled, "exit 0");
                    TestKit.True(seen.Count == 3 && seen[0].Stage == "simulate" && run.Latest.Stage == "done" && run.Latest.Message == "sponge.vrprop", "three progress lines: " + seen.Count);
                    TestKit.True(run.OtherOutput == "not json", "other output kept");
                }
                string fail = WriteScript(dir, "fail", "echo 'error: the mesh has no triangles (mesh.obj)' >&2; exit 3");
                using (PropBuildProcess run = PropBuildProcess.Start(fail, "", dir))
                {
                    TestKit.True(run.WaitForExit(20000), "exited");
                    TestKit.True(run.ExitCode == 3 && run.ErrorText.Contains("no triangles"), "exit 3 with its message: " + run.ErrorText);
                }
                TestKit.Throws<FileNotFoundException>(() => PropBuildProcess.Start(Path.Combine(dir, "missing"), "", dir), "a missing executable");
            });

            t.Case("editor: a build outlives a domain reload and the window; its progress reattaches", () =>
            {
                string dir = Path.Combine(tmp, "reattach");
                Directory.CreateDirectory(dir);
                string file = Path.Combine(dir, "sponge.build.progress.jsonl");
                string build = WriteScript(dir, "slow-build",
                    "for a in \"$@\"; do case \"$a\" in --progress-file=*) f=\"${a#--progress-file=}\";; esac; done\n"
                    + "for i in 1 2 3 4 5 6; do printf '{\"stage\":\"train\",\"fraction\":0.%s,\"overall\":0.%s}\\n' $i $i >> \"$f\"; sleep 0.3; done\n"
                    + "printf '{\"stage\":\"done\",\"fraction\":1,\"overall\":1}\\n' >> \"$f\"");
                var req = new PropBuildRequest { ProgressFile = file };
                TestKit.True(req.ProgressFile == file, "the request carries the file");
                var seen = new List<BuildProgress>();
                PropBuildProcess run = PropBuildProcess.Start(build, PropBuildRequest.Quote("--progress-file=" + file), dir, file);
                DateTime deadline = DateTime.UtcNow.AddSeconds(20);
                while (seen.Count == 0 && DateTime.UtcNow < deadline)
                {
                    seen.AddRange(run.Poll());
                    Thread.Sleep(20);
                }
                TestKit.True(seen.Count > 0 && run.Running, "running with progress");
                // The domain reloads (or the window closes): the reader goes, the build does not.
                BuildSession.Save(run);
                run.Detach();
                run = null;
                Thread.Sleep(700);
                PropBuildProcess again = BuildSession.Reattach();
                TestKit.True(again != null, "reattached from the session");
                deadline = DateTime.UtcNow.AddSeconds(20);
                while ((again.Running || seen.Count == 0 || seen[seen.Count - 1].Stage != "done") && DateTime.UtcNow < deadline)
                {
                    seen.AddRange(again.Poll());
                    Thread.Sleep(20);
                }
                seen.AddRange(again.Poll());
                BuildSession.Clear();
                TestKit.True(!again.Running, "the build ended by itself");
                TestKit.True(seen.Count == 7 && seen[6].Stage == "done", "every line once, in order: " + seen.Count);
                for (int i = 1; i < seen.Count; i++)
                {
                    TestKit.True(seen[i].Overall > seen[i - 1].Overall, "overall rises: " + seen[i - 1].Overall + " then " + seen[i].Overall);
                }
                TestKit.True(BuildSession.Reattach() == null, "nothing left to reattach");
                var form = new PropBuildRequest { MeshPath = "/a/b.obj", Seed = 7, Kind = PropKind.Rigid, YoungModulusPa = 5e4f };
                BuildSession.SaveForm(form);
                var back = new PropBuildRequest();
                BuildSession.RestoreForm(back);
                TestKit.True(back.MeshPath == "/a/b.obj" && back.Seed == 7 && back.Kind == PropKind.Rigid && back.YoungModulusPa == 5e4f, "the form survives");
            });

            t.Case("editor: a build started from the window survives the window closing and a domain reload", () =>
            {
                string dir = Path.Combine(tmp, "window");
                string project = Path.Combine(dir, "Project");
                Directory.CreateDirectory(Path.Combine(project, "Assets"));
                string oldData = Application.dataPath;
                Application.dataPath = Path.Combine(project, "Assets");
                try
                {
                    string mesh = Path.Combine(dir, "sponge.obj");
                    File.WriteAllText(mesh, "v 0 0 0\n");
                    string exe = WriteScript(dir, "vrprops",
                        "for a in \"$@\"; do case \"$a\" in --progress-file=*) f=\"${a#--progress-file=}\";; --output=*) o=\"${a#--output=}\";; esac; done\n"
                        + "for i in 1 2 3 4 5 6; do printf '{\"stage\":\"train\",\"fraction\":0.%s,\"overall\":0.%s}\\n' $i $i >> \"$f\"; sleep 0.3; done\n"
                        + "mkdir -p \"$o\" && echo '{}' > \"$o/prop.json\"\n"
                        // The real CLI's last line (src/stages/chain.rs).
                        + "printf '{\"stage\":\"build\",\"fraction\":1,\"overall\":1,\"message\":\"wrote x\"}\\n' >> \"$f\"");
                    UnityEditor.EditorPrefs.SetString(VrPropsSettings.ExecutableKey, exe);
                    var flags = System.Reflection.BindingFlags.NonPublic | System.Reflection.BindingFlags.Instance;
                    Func<object, string, object> get = (o, name) => o.GetType().GetField(name, flags).GetValue(o);
                    Action<object, string> call = (o, name) => o.GetType().GetMethod(name, flags).Invoke(o, null);
                    var w = ScriptableObject.CreateInstance<BuildPropWindow>();
                    call(w, "OnEnable");
                    var req = (PropBuildRequest)get(w, "request");
                    req.MeshPath = mesh;
                    req.Kind = PropKind.Rigid;
                    req.OutputFolder = Path.Combine(project, "Assets", "StreamingAssets");
                    call(w, "StartBuild");
                    var run = (PropBuildProcess)get(w, "running");
                    TestKit.True(run != null, "started: " + get(w, "status"));
                    DateTime deadline = DateTime.UtcNow.AddSeconds(20);
                    while (run.Latest == null && DateTime.UtcNow < deadline)
                    {
                        call(w, "OnEditorUpdate");
                        Thread.Sleep(20);
                    }
                    TestKit.True(run.Latest != null && run.Running, "progress in the first window");
                    // Play pressed (a domain reload) or the window closed: OnDisable; then a new window.
                    call(w, "OnDisable");
                    Thread.Sleep(700);
                    var w2 = ScriptableObject.CreateInstance<BuildPropWindow>();
                    call(w2, "OnEnable");
                    TestKit.True(((string)get(w2, "status")).Contains("reattached") && get(w2, "running") != null, "reattached: " + get(w2, "status"));
                    TestKit.True(((PropBuildRequest)get(w2, "request")).MeshPath == mesh, "the form came back");
                    deadline = DateTime.UtcNow.AddSeconds(20);
                    while (get(w2, "running") != null && DateTime.UtcNow < deadline)
                    {
                        call(w2, "OnEditorUpdate");
                        Thread.Sleep(20);
                    }
                    string status = (string)get(w2, "status");
                    TestKit.True(get(w2, "running") == null && status.StartsWith("built "), "the reattached build finished: " + status);
                    // The stages' work folder and the progress file are under Library, not Assets.
                    TestKit.True(File.Exists(Path.Combine(project, "Library", "VrProps", "sponge.build.progress.jsonl")), "progress file in Library/VrProps");
                    foreach (string f in Directory.GetFiles(Path.Combine(project, "Assets"), "*", SearchOption.AllDirectories))
                    {
                        TestKit.True(!f.Contains(".build") && !f.EndsWith(".jsonl"), "work files under Assets: " + f);
                    }
                    call(w2, "OnDisable");
                }
                finally
                {
                    Application.dataPath = oldData;
                    BuildSession.Clear();
                }
            });

            t.Case("editor: cancel stops the child at once", () =>
            {
                string dir = Path.Combine(tmp, "cancel");
                Directory.CreateDirectory(dir);
                string slow = WriteScript(dir, "slow", "echo '{\"stage\":\"train\",\"fraction\":0.1}'; exec sleep 60");
                using (PropBuildProcess run = PropBuildProcess.Start(slow, "", dir))
                {
                    DateTime deadline = DateTime.UtcNow.AddSeconds(20);
                    while (run.Latest == null && DateTime.UtcNow < deadline)
                    {
                        run.Poll();
                        Thread.Sleep(10);
                    }
                    TestKit.True(run.Latest != null && run.Running, "running with progress");
                    DateTime t0 = DateTime.UtcNow;
                    run.Cancel();
                    TestKit.True(run.WaitForExit(10000), "stopped");
                    TestKit.True(run.Cancelled && run.ExitCode != 0, "cancelled, non-zero exit");
                    TestKit.True((DateTime.UtcNow - t0).TotalSeconds < 10, "well before the child's 60 s");
                }
            });

            t.Case("editor: the executable from the setting or PATH", () =>
            {
                string dir = Path.Combine(tmp, "bin dir");
                Directory.CreateDirectory(dir);
                string exe = WriteScript(dir, "vrprops", "exit 0");
                TestKit.True(VrPropsSettings.Find(exe, null) == exe, "the setting");
                TestKit.True(VrPropsSettings.Find(Path.Combine(dir, "nope"), dir) == null, "a set but missing path is not replaced by PATH");
                TestKit.True(VrPropsSettings.Find("", "/nonexistent" + Path.PathSeparator + dir) == exe, "found on PATH");
                TestKit.True(VrPropsSettings.Find("", "/nonexistent") == null, "none");
                TestKit.True(VrPropsSettings.MissingExecutableHelp.Contains("cargo build"), "the help says how to build it");
            });

            string spotPath = Path.Combine(Path.GetDirectoryName(Path.GetFullPath(propPath)), "spot.vrprop");

            t.Case("PropObject: the prop's mesh, blendshapes and texture in Unity's axes", () =>
            {
                foreach (string path in new[] { propPath, spotPath })
                {
                    using (VrProp prop = VrProp.Load(path))
                    {
                        PropMesh m = PropMesh.Read(prop);
                        GameObject go = VrProps.Unity.PropObject.Create(prop, "x.vrprop", null);
                        TestKit.True(!go.activeSelf, "created inactive");
                        var smr = go.GetComponent<SkinnedMeshRenderer>();
                        var tp = go.GetComponent<TrackerComponent>();
                        TestKit.True(tp != null && tp.propPath == "x.vrprop" && !tp.meshImportedFromGltf && tp.skinnedMeshRenderer == smr, "the component points at the prop and its own mesh");
                        Mesh mesh = smr.sharedMesh;
                        TestKit.True(mesh.vertexCount == m.VertexCount && mesh.triangles.Length == m.Indices.Length, "sizes");
                        for (int i = 0; i < m.VertexCount; i += 97)
                        {
                            SamePoint(mesh.vertices[i], new Vector3(m.Positions[3 * i], -m.Positions[3 * i + 1], m.Positions[3 * i + 2]), "vertex " + i);
                        }
                        for (int tri = 0; tri < m.Indices.Length; tri += 3 * 31)
                        {
                            TestKit.True(mesh.triangles[tri] == m.Indices[tri] && mesh.triangles[tri + 1] == m.Indices[tri + 2] && mesh.triangles[tri + 2] == m.Indices[tri + 1], "winding reversed at " + tri);
                        }
                        TestKit.True(mesh.blendShapeCount == prop.BlendshapeCount, "one blendshape per weight");
                        var d = new Vector3[m.VertexCount];
                        for (int k = 0; k < prop.BlendshapeCount; k++)
                        {
                            TestKit.True(mesh.GetBlendShapeName(k) == prop.BlendshapeNames[k], "name " + k);
                            mesh.GetBlendShapeFrameVertices(k, 0, d, null, null);
                            for (int i = 0; i < m.VertexCount; i += 211)
                            {
                                SamePoint(d[i], new Vector3(m.MorphDeltas[k][3 * i], -m.MorphDeltas[k][3 * i + 1], m.MorphDeltas[k][3 * i + 2]), "delta " + k + "/" + i);
                            }
                        }
                        if (m.Uvs != null)
                        {
                            TestKit.Near(mesh.uv[5].y, 1.0 - m.Uvs[11], 1e-6, "v flipped");
                        }
                        var tex = smr.sharedMaterial.mainTexture as Texture2D;
                        TestKit.True((tex != null) == (m.Texture != null), "a texture exactly when the prop has one");
                        if (tex != null)
                        {
                            byte[] raw = tex.GetRawTextureData();
                            int row = 4 * m.TextureWidth;
                            TestKit.True(tex.width == m.TextureWidth && raw[0] == m.Texture[(m.TextureHeight - 1) * row] && raw[row + 1] == m.Texture[(m.TextureHeight - 2) * row + 1], "rows bottom first");
                        }
                    }
                }
            });

            t.Case("editor: Create Prop Object saves the mesh, texture and material as assets", () =>
            {
                GameObject go = CreatePropObject.Create(spotPath, "Assets/VrProps-test");
                TestKit.True(go.activeSelf, "active once built");
                var created = UnityEditor.AssetDatabase.Created;
                TestKit.True(created.ContainsKey("Assets/VrProps-test/spot/spot-mesh.asset") && created.ContainsKey("Assets/VrProps-test/spot/spot.mat") && created.ContainsKey("Assets/VrProps-test/spot/spot-texture.asset"), "assets: " + string.Join(", ", created.Keys));
                TestKit.True(CreatePropObject.PropPath(Path.Combine(Application.streamingAssetsPath, "spot.vrprop")) == "spot.vrprop", "relative to StreamingAssets");
                string prefab = CreatePropObject.CreatePrefab(spotPath, "Assets/VrProps-test");
                GameObject saved;
                TestKit.True(prefab == "Assets/VrProps-test/spot/spot.prefab" && UnityEditor.PrefabUtility.Saved.TryGetValue(prefab, out saved), "the prefab: " + prefab);
                TestKit.True(UnityEditor.PrefabUtility.Saved[prefab].GetComponent<TrackerComponent>() != null && UnityEditor.PrefabUtility.Saved[prefab].GetComponent<SkinnedMeshRenderer>().sharedMesh.vertexCount > 0, "with its tracker and mesh");
                TestKit.True(UnityEngine.Object.Destroyed.Contains(UnityEditor.PrefabUtility.Saved[prefab]), "the scene object removed again");
                Directory.Delete("Assets/VrProps-test", true);
            });

            t.Case("two Tracked Props share one synthetic camera and both track", () =>
            {
                var a = new Scene();
                var b = new Scene();
                a.Prop.transform.SetParent(null);
                string[] paths = { Path.GetFullPath(propPath), spotPath };
                TrackerComponent[] cs = { a.Tracker, b.Tracker };
                for (int k = 0; k < 2; k++)
                {
                    cs[k].propPath = paths[k];
                    cs[k].source = TrackerComponent.Source.Synthetic;
                    cs[k].syntheticSeed = 6;
                    cs[k].skinnedMeshRenderer = null;
                    cs[k].Begin();
                }
                string key = TrackerSource.Synthetic(6, 0, true).DeviceKey();
                TestKit.True(VrProps.Unity.SharedCameras.Users(key) == 2, "one camera, two users");
                DateTime deadline = DateTime.UtcNow.AddSeconds(180);
                while (DateTime.UtcNow < deadline && !(cs[0].IsTracking && cs[1].IsTracking && cs[0].State.Processed >= 10 && cs[1].State.Processed >= 10))
                {
                    cs[0].Poll(1f / 60f);
                    cs[1].Poll(1f / 60f);
                    Thread.Sleep(5);
                }
                TestKit.True(cs[0].IsTracking && cs[1].IsTracking, "both track: " + cs[0].LastError + cs[1].LastError);
                TestKit.True(cs[0].State.ArrivalNs > 0 && cs[0].State.TotalMs >= cs[0].State.QueueMs, "arrival and latency");
                cs[0].End();
                TestKit.True(WaitFor(() => VrProps.Unity.SharedCameras.Users(key) == 1), "one user left");
                cs[1].End();
                TestKit.True(WaitFor(() => VrProps.Unity.SharedCameras.Users(key) == 0), "closed with the last");
            });

            // The times are printed, not asserted (no timing asserts in tests): the 5 ms figure of
            // the notes comes from this line. What is asserted is that nothing waits: Begin
            // returns before the open is done, End before the native objects are freed.
            t.Case("enable and disable 20 times: nothing waits on the main thread, the native side keeps up", () =>
            {
                var scene = new Scene();
                TrackerComponent c = scene.Tracker;
                c.propPath = Path.GetFullPath(propPath);
                c.source = TrackerComponent.Source.Synthetic;
                c.syntheticSeed = 9;
                string key = TrackerSource.Synthetic(9, 0, true).DeviceKey();
                double worstOn = 0, worstOff = 0, first = 0;
                int ran = 0;
                for (int i = 0; i < 20; i++)
                {
                    var sw = System.Diagnostics.Stopwatch.StartNew();
                    c.Begin();
                    TestKit.True(c.Phase == TrackerComponent.OpenPhase.Opening && c.Prop == null, "Begin returned before the open finished");
                    if (i == 0)
                    {
                        first = sw.Elapsed.TotalMilliseconds;
                    }
                    worstOn = Math.Max(worstOn, sw.Elapsed.TotalMilliseconds);
                    if (i % 2 == 1)
                    {
                        // Every other cycle runs to its first state; the others close while opening.
                        DateTime deadline = DateTime.UtcNow.AddSeconds(60);
                        while (c.State == null && DateTime.UtcNow < deadline && c.Phase != TrackerComponent.OpenPhase.Failed)
                        {
                            c.Poll(1f / 60f);
                            Thread.Sleep(2);
                        }
                        ran += c.State != null ? 1 : 0;
                    }
                    sw = System.Diagnostics.Stopwatch.StartNew();
                    c.End();
                    worstOff = Math.Max(worstOff, sw.Elapsed.TotalMilliseconds);
                }
                Console.WriteLine("enable/disable x20: worst enable " + worstOn.ToString("F2") + " ms (the first " + first.ToString("F2") + " ms), worst disable " + worstOff.ToString("F2") + " ms, " + ran + " of 10 ran: " + c.LastError);
                TestKit.True(ran == 10 && string.IsNullOrEmpty(c.LastError), "the runs tracked: " + c.LastError);
                TestKit.True(WaitFor(() => VrProps.Unity.SharedCameras.Users(key) == 0), "every camera freed in the background");
            });

            t.Case("display time: the XR display's frames ahead, else now; a provider wins", () =>
            {
                ulong before = VrPropTracker.ClockNowNs();
                ulong flat = VrProps.Unity.DisplayTime.PredictedNs();
                TestKit.True(flat >= before && flat - before < 50000000UL, "no XR: now");
                var hmd = new UnityEngine.XR.XRDisplaySubsystem { Running = true, RefreshRate = 90f };
                SubsystemManager.Registered.Add(hmd);
                ulong t0 = VrPropTracker.ClockNowNs();
                ulong xr = VrProps.Unity.DisplayTime.PredictedNs();
                double ahead = (xr - t0) * 1e-9;
                TestKit.True(ahead >= 2.0 / 90 - 1e-3 && ahead < 2.0 / 90 + 0.05, "two 90 Hz periods ahead: " + ahead);
                VrProps.Unity.DisplayTime.Provider = () => 42UL;
                TestKit.True(VrProps.Unity.DisplayTime.PredictedNs() == 42UL, "the provider");
                VrProps.Unity.DisplayTime.Provider = null;
                SubsystemManager.Registered.Clear();
            });

            t.Case("camera calibration: pairs from the tracked prop and a pointer give the camera's pose", () =>
            {
                var rig = new GameObject("rig");
                var cam = new GameObject("camera");
                var pointer = new GameObject("pointer");
                var cal = rig.AddComponent<VrProps.Unity.CameraCalibration>();
                cal.cameraTransform = cam.transform;
                cal.pointer = pointer.transform;
                cal.markOnProp = new Vector3(0f, 0.02f, -0.03f);
                cal.pairsWanted = 10;
                cal.useControllerTrigger = true;
                cal.saveTo = ScriptableObject.CreateInstance<VrProps.Unity.CameraCalibrationAsset>();
                // The true camera: 1.2 m up, turned 30 degrees about y and 20 about x.
                Quaternion rot = new Quaternion(0f, (float)Math.Sin(Math.PI / 12), 0f, (float)Math.Cos(Math.PI / 12)) * new Quaternion((float)Math.Sin(Math.PI / 18), 0f, 0f, (float)Math.Cos(Math.PI / 18));
                Vector3 pos = new Vector3(0.3f, 1.2f, -0.5f);
                var rng = new System.Random(5);
                TestKit.True(!cal.CapturePair(null) && cal.Instructions.Contains("not tracked"), "no state, no pair");
                for (int i = 0; i < 10; i++)
                {
                    TrackState s = State(new float[0], true);
                    s.Position = new Float3((float)(rng.NextDouble() - 0.5) * 0.4f, (float)(rng.NextDouble() - 0.5) * 0.3f, 0.4f + (float)rng.NextDouble() * 0.4f);
                    Vector3 camPoint = VrProps.Unity.CameraCalibration.CameraPoint(s, cal.markOnProp);
                    pointer.transform.position = rot * camPoint + pos;
                    TestKit.True(cal.CapturePair(s), "pair " + i + ": " + cal.Instructions);
                    if (i == 4)
                    {
                        TestKit.True(!cal.CapturePair(s) && cal.Instructions.Contains("cm from the last"), "the same point twice is refused");
                    }
                }
                TestKit.True(cal.Pairs == 10 && cal.Solved, "solved from 10 pairs");
                SamePoint(cam.transform.position, pos, "applied camera position");
                SameRotation(cam.transform.rotation, rot, "applied camera rotation");
                TestKit.True(cal.ResidualMm < 0.1f, "exact pairs: residual " + cal.ResidualMm + " mm");
                TestKit.True(cal.Save() && cal.saveTo.valid && cal.saveTo.pairs == 10, "saved");
                var cam2 = new GameObject("camera 2");
                var again = rig.AddComponent<VrProps.Unity.CameraCalibration>();
                again.cameraTransform = cam2.transform;
                again.saveTo = cal.saveTo;
                TestKit.True(again.LoadSaved(), "loaded");
                SamePoint(cam2.transform.position, pos, "loaded camera position");
                cal.ResetPairs();
                TestKit.True(cal.Pairs == 0 && !cal.Solved, "reset");
            });

            return t.Finish();
        }
    }
}
