// The C# public layer against the real native library (libvrprops.so) and ONNX Runtime.
// Run by tests/csharp.rs: mono core_tests.exe PROP BAD_PROP IMAGES MAX_ROT_DEG MAX_WEIGHT_MAE
using System;
using System.Collections.Generic;
using System.IO;
using System.Threading;

namespace VrProps.Tests
{
    internal static class CoreTests
    {
        const int Frames = 100;

        static double AngleDeg(Quat a, Quat b)
        {
            double d = Math.Abs(a.X * b.X + a.Y * b.Y + a.Z * b.Z + a.W * b.W);
            return 2.0 * Math.Acos(Math.Min(1.0, d)) * 180.0 / Math.PI;
        }

        /// <summary>Rotates v by the unit quaternion q (Hamilton convention, as the library's).</summary>
        static Float3 Rotate(Quat q, Float3 v)
        {
            // t = 2 q.xyz x v; v' = v + w t + q.xyz x t
            double tx = 2 * (q.Y * v.Z - q.Z * v.Y);
            double ty = 2 * (q.Z * v.X - q.X * v.Z);
            double tz = 2 * (q.X * v.Y - q.Y * v.X);
            return new Float3(
                (float)(v.X + q.W * tx + (q.Y * tz - q.Z * ty)),
                (float)(v.Y + q.W * ty + (q.Z * tx - q.X * tz)),
                (float)(v.Z + q.W * tz + (q.X * ty - q.Y * tx)));
        }

        static int Main(string[] args)
        {
            if (args.Length != 5 && args.Length != 6)
            {
                Console.WriteLine("usage: core_tests.exe PROP BAD_PROP IMAGES MAX_ROT_DEG MAX_WEIGHT_MAE [EXPECTED_MESH]");
                return 2;
            }
            string propPath = args[0], badProp = args[1], images = args[2];
            double maxRot = double.Parse(args[3], System.Globalization.CultureInfo.InvariantCulture);
            double maxWmae = double.Parse(args[4], System.Globalization.CultureInfo.InvariantCulture);
            var t = new TestKit();

            t.Case("the library loads and its ABI matches", () =>
            {
                VrPropsLibrary.EnsureLoaded();
                TestKit.True(VrPropsLibrary.Version.Length > 0 && VrPropsLibrary.Version.Contains("."), "a version like 0.1.0: " + VrPropsLibrary.Version);
            });

            if (args.Length > 5)
            {
                t.Case("the prop's mesh through the C API equals model.glb's render mesh", () =>
                {
                    var ci = System.Globalization.CultureInfo.InvariantCulture;
                    string[] lines = System.IO.File.ReadAllLines(args[5]);
                    Func<string, float[]> floats = l => Array.ConvertAll(l.Split(new[] { ' ' }, StringSplitOptions.RemoveEmptyEntries), x => float.Parse(x, ci));
                    string[] n = lines[0].Split(' ');
                    int v = int.Parse(n[0], ci), tri = int.Parse(n[1], ci), k = int.Parse(n[2], ci);
                    using (VrProp prop = VrProp.Load(propPath))
                    {
                        PropMesh m = PropMesh.Read(prop);
                        TestKit.True(m.VertexCount == v && m.Indices.Length == 3 * tri && m.MorphDeltas.Length == k && k == prop.BlendshapeCount,
                            "counts: " + m.VertexCount + " " + m.Indices.Length / 3 + " " + m.MorphDeltas.Length);
                        float[] pos = floats(lines[1]);
                        double worst = 0;
                        for (int i = 0; i < pos.Length; i++) worst = Math.Max(worst, Math.Abs(pos[i] - m.Positions[i]));
                        TestKit.True(worst < 1e-5, "positions within 0.01 mm of model.glb's: " + worst);
                        string[] idx = lines[2].Split(' ');
                        for (int i = 0; i < idx.Length; i++) TestKit.True(int.Parse(idx[i], ci) == m.Indices[i], "index " + i);
                        for (int j = 0; j < k; j++)
                        {
                            float[] d = floats(lines[3 + j]);
                            for (int i = 0; i < d.Length; i++) TestKit.True(d[i] == m.MorphDeltas[j][i], "blendshape " + j + " delta " + i);
                        }
                        float[] w = floats(lines[3 + k]);
                        float[] want = floats(lines[4 + k]);
                        var got = new float[m.Positions.Length];
                        m.Deform(w, got);
                        worst = 0;
                        for (int i = 0; i < got.Length; i++) worst = Math.Max(worst, Math.Abs(got[i] - want[i]));
                        TestKit.True(worst < 1e-5, "the deformed mesh is the mean plus the weighted targets: " + worst);
                        TestKit.True(m.Uvs == null || m.Uvs.Length == 2 * v, "uvs per vertex");
                        TestKit.True(m.Texture == null || m.Texture.Length == 4 * m.TextureWidth * m.TextureHeight, "RGBA8 texture");
                    }
                });
            }

            t.Case("camera registration: 100 pairs, 1 mm noise, 20% wrong: within 2 mm and 0.2 deg", () =>
            {
                var rng = new Random(7);
                Func<double> normal = () =>
                {
                    double s = 0;
                    for (int i = 0; i < 12; i++) s += rng.NextDouble();
                    return s - 6.0;
                };
                // The camera's pose in the world (Unity's handedness): a rotation and an offset.
                double qx = -0.1, qy = 0.3, qz = 0.2, qw = Math.Sqrt(1 - 0.01 - 0.09 - 0.04);
                double tx = -0.4, ty = 1.1, tz = 0.6;
                Func<double[], double[]> rotate = p =>
                {
                    double cx = 2 * (qy * p[2] - qz * p[1]), cy = 2 * (qz * p[0] - qx * p[2]), cz = 2 * (qx * p[1] - qy * p[0]);
                    return new[] { p[0] + qw * cx + (qy * cz - qz * cy), p[1] + qw * cy + (qz * cx - qx * cz), p[2] + qw * cz + (qx * cy - qy * cx) };
                };
                using (var reg = new CameraRegistration())
                {
                    TestKit.Throws<VrPropsException>(() => { Quat r0; Float3 p0; reg.Solve(out r0, out p0); }, "no pairs yet");
                    for (int i = 0; i < 100; i++)
                    {
                        double[] cam = { 0.5 * (rng.NextDouble() - 0.5), 0.5 * (rng.NextDouble() - 0.5), 0.35 + 0.5 * rng.NextDouble() };
                        double[] w = rotate(cam);
                        bool wrong = i % 5 == 0;
                        Func<int, double> off = k => wrong ? 0.05 + 0.15 * rng.NextDouble() : 0.001 * normal();
                        reg.AddPair(new Float3((float)cam[0], (float)cam[1], (float)cam[2]),
                            new Float3((float)(w[0] + tx + off(0)), (float)(w[1] + ty + off(1)), (float)(w[2] + tz + off(2))));
                    }
                    TestKit.True(reg.Count == 100, "100 pairs");
                    Quat r;
                    Float3 t0;
                    float rms = reg.Solve(out r, out t0);
                    double dp = Math.Sqrt((t0.X - tx) * (t0.X - tx) + (t0.Y - ty) * (t0.Y - ty) + (t0.Z - tz) * (t0.Z - tz));
                    double dot = Math.Abs(r.X * qx + r.Y * qy + r.Z * qz + r.W * qw);
                    double deg = 2 * Math.Acos(Math.Min(1, dot)) * 180 / Math.PI;
                    TestKit.True(dp < 0.002 && deg < 0.2 && rms < 0.003, "registration: " + (1000 * dp) + " mm, " + deg + " deg, rms " + (1000 * rms) + " mm");
                    TestKit.Throws<VrPropsException>(() => reg.AddPair(new Float3(float.NaN, 0, 0), new Float3(0, 0, 0)), "a NaN point");
                }
            });

            t.Case("camera frame to Unity: pinned values", () =>
            {
                Float3 p = CameraFrame.ToUnityPosition(new Float3(0.1f, 0.2f, 0.7f));
                TestKit.True(p.X == 0.1f && p.Y == -0.2f && p.Z == 0.7f, "p_u = (x, -y, z): " + p);
                Quat q = CameraFrame.ToUnityRotation(new Quat(0.1f, 0.2f, 0.3f, 0.927362f));
                TestKit.True(q.X == -0.1f && q.Y == 0.2f && q.Z == -0.3f && q.W == 0.927362f, "q_u = (-x, y, -z, w): " + q);
            });

            t.Case("camera frame to Unity: the converted rotation maps converted points", () =>
            {
                var rnd = new Random(5);
                for (int i = 0; i < 100; i++)
                {
                    double x = rnd.NextDouble() - 0.5, y = rnd.NextDouble() - 0.5, z = rnd.NextDouble() - 0.5, w = rnd.NextDouble() - 0.5;
                    double n = Math.Sqrt(x * x + y * y + z * z + w * w);
                    var q = new Quat((float)(x / n), (float)(y / n), (float)(z / n), (float)(w / n));
                    var v = new Float3((float)rnd.NextDouble(), (float)rnd.NextDouble(), (float)rnd.NextDouble());
                    Float3 a = CameraFrame.ToUnityPosition(Rotate(q, v));
                    Float3 b = Rotate(CameraFrame.ToUnityRotation(q), CameraFrame.ToUnityPosition(v));
                    TestKit.Near(a.X, b.X, 1e-5, "x");
                    TestKit.Near(a.Y, b.Y, 1e-5, "y");
                    TestKit.Near(a.Z, b.Z, 1e-5, "z");
                }
            });

            t.Case("VrProp.Load: bad arguments", () =>
            {
                TestKit.Throws<ArgumentNullException>(() => VrProp.Load(null), "null path");
                TestKit.Throws<ArgumentException>(() => VrProp.Load(""), "empty path");
                TestKit.Throws<ArgumentException>(() => VrProp.Load("a\0b"), "NUL in path");
                string missing = Path.Combine(Path.GetTempPath(), "vrprops-no-such-prop.vrprop");
                VrPropsException e = TestKit.ThrowsStatus(() => VrProp.Load(missing), VrPropsStatus.Io, "missing folder");
                TestKit.True(e.Message.Contains("vrprops-no-such-prop"), "the message names the path: " + e.Message);
                e = TestKit.ThrowsStatus(() => VrProp.Load(badProp), VrPropsStatus.Format, "format version 2");
                TestKit.True(e.Message.Contains("version"), "the message says version: " + e.Message);
            });

            t.Case("VrProp: name and blendshapes", () =>
            {
                using (VrProp prop = VrProp.Load(propPath))
                {
                    TestKit.True(prop.Name.Length > 0, "a name");
                    TestKit.True(prop.BlendshapeCount > 0 && prop.BlendshapeCount % 2 == 0, "an even number of weights: " + prop.BlendshapeCount);
                    TestKit.True(prop.BlendshapeNames[0] == "pc1+" && prop.BlendshapeNames[1] == "pc1-", "pc1+, pc1-: " + prop.BlendshapeNames[0]);
                    TestKit.True(prop.IndexOf("pc2-") == 3 && prop.IndexOf("nope") == -1, "IndexOf");
                }
            });

            t.Case("VrPropTracker.Open: bad arguments", () =>
            {
                TestKit.Throws<ArgumentNullException>(() => VrPropTracker.Open(null, TrackerSource.Synthetic(1)), "null prop");
                using (VrProp prop = VrProp.Load(propPath))
                {
                    TestKit.Throws<ArgumentNullException>(() => VrPropTracker.Open(prop, null), "null source");
                    TestKit.Throws<ArgumentException>(() => VrPropTracker.Open(prop, new TrackerSource { Kind = SourceKind.Images }), "images without a folder");
                    TestKit.Throws<ArgumentOutOfRangeException>(() => VrPropTracker.Open(prop, new TrackerSource { Kind = (SourceKind)42 }), "unknown kind");
                    string missing = Path.Combine(Path.GetTempPath(), "vrprops-no-such-folder");
                    VrPropsException e = Throws(() => VrPropTracker.Open(prop, TrackerSource.Images(missing)));
                    TestKit.True(e.Message.Contains("vrprops-no-such-folder"), "the message names the folder: " + e.Message);
                    TestKit.True(e.Status == VrPropsStatus.Io || e.Status == VrPropsStatus.Capture, "an I/O or capture status: " + e.Status);
                    prop.Dispose();
                    TestKit.Throws<ObjectDisposedException>(() => VrPropTracker.Open(prop, TrackerSource.Synthetic(1)), "disposed prop");
                }
            });

            t.Case("images source: step to the end on the caller's thread", () =>
            {
                using (VrProp prop = VrProp.Load(propPath))
                using (VrPropTracker tr = VrPropTracker.Open(prop, TrackerSource.Images(images)))
                {
                    TrackState s = tr.CreateState();
                    TestKit.True(!tr.TryGetLatest(s), "no state before the first frame");
                    int steps = 0;
                    while (tr.Step())
                    {
                        steps++;
                    }
                    TestKit.True(steps > 0, "frames were read");
                    TestKit.True(tr.TryGetLatest(s), "a state after the frames");
                    TestKit.True(s.Processed == (ulong)steps && s.Frame == (ulong)(steps - 1), "processed " + s.Processed + " of " + steps);
                    TestKit.True(s.HasDepth, "depth gave the position");
                    bool valid = s.Valid;
                    TestKit.True(tr.TryGetAt(VrPropTracker.ClockNowNs() + 33000000UL, s) && s.Valid == valid, "a frame ahead: as measured");
                    TestKit.True(tr.TryGetAt(VrPropTracker.ClockNowNs() + 2000000000UL, s) && !s.Valid && s.Status == TrackStatus.Stale, "2 s ahead: not valid");
                    TestKit.True(!tr.TryGetGroundTruth(0, s), "no ground truth for a folder");
                    TestKit.Throws<ArgumentException>(() => tr.TryGetLatest(new TrackState(1)), "a state too small");
                    TestKit.Throws<ArgumentNullException>(() => tr.TryGetLatest(null), "null state");
                }
            });

            t.Case("execution providers: CUDA on the CPU-only ONNX Runtime falls back to the CPU and says why", () =>
            {
                using (VrProp prop = VrProp.Load(propPath))
                {
                    TrackerSource cpu = TrackerSource.Images(images);
                    using (VrPropTracker tr = VrPropTracker.Open(prop, cpu))
                    {
                        TestKit.True(tr.ExecutionProvider == ExecutionProvider.Cpu && tr.ProviderNote == "", "the default: the CPU, no note");
                    }
                    TrackerSource cuda = TrackerSource.Images(images);
                    cuda.Provider = ExecutionProvider.Cuda;
                    using (VrPropTracker tr = VrPropTracker.Open(prop, cuda))
                    {
                        if (tr.ExecutionProvider == ExecutionProvider.Cpu)
                        {
                            TestKit.True(tr.ProviderNote.Contains("CUDAExecutionProvider"), "the note names the provider: " + tr.ProviderNote);
                        }
                        else
                        {
                            TestKit.True(tr.ExecutionProvider == ExecutionProvider.Cuda && tr.ProviderNote == "", "CUDA used, no note");
                        }
                        TestKit.True(tr.Step(), "it tracks either way");
                    }
                }
            });

            t.Case("synthetic source on the background thread: 100 frames against the truth", () =>
            {
                VrProp prop = VrProp.Load(propPath);
                VrPropTracker tr = VrPropTracker.Open(prop, TrackerSource.Synthetic(7, Frames));
                // The tracker keeps its prop alive.
                prop.Dispose();
                TestKit.True(prop.IsDisposed && tr.Prop == prop, "disposed, yet the tracker below runs on it");
                try
                {
                    tr.Start();
                    TestKit.ThrowsStatus(() => tr.Start(), VrPropsStatus.WrongState, "start while running");
                    TestKit.ThrowsStatus(() => tr.Step(), VrPropsStatus.WrongState, "step while running");
                    TrackState s = tr.CreateState();
                    TrackState truth = tr.CreateState();
                    var rot = new List<double>();
                    double wErr = 0, wZero = 0;
                    ulong last = ulong.MaxValue;
                    // The reader runs on another thread than the tracker's: read from a second one too.
                    int readerCalls = 0;
                    var reader = new Thread(() =>
                    {
                        TrackState mine = tr.CreateState();
                        while (tr.RunState == RunState.Running)
                        {
                            tr.TryGetLatest(mine);
                            Interlocked.Increment(ref readerCalls);
                            Thread.Sleep(1);
                        }
                    });
                    reader.Start();
                    DateTime deadline = DateTime.UtcNow.AddMinutes(5);
                    while (DateTime.UtcNow < deadline)
                    {
                        if (tr.TryGetLatest(s) && s.Frame != last)
                        {
                            last = s.Frame;
                            TestKit.True(tr.TryGetGroundTruth(s.Frame, truth), "ground truth of frame " + s.Frame);
                            if (s.Valid)
                            {
                                rot.Add(AngleDeg(s.Rotation, truth.Rotation));
                                for (int i = 0; i < s.Weights.Length; i++)
                                {
                                    TestKit.True(s.Weights[i] >= 0f && s.Weights[i] <= 1f, "weights in [0, 1]");
                                    wErr += Math.Abs(s.Weights[i] - truth.Weights[i]);
                                    wZero += Math.Abs(truth.Weights[i]);
                                }
                            }
                        }
                        RunState rs = tr.RunState;
                        if (rs == RunState.Ended || rs == RunState.Failed)
                        {
                            break;
                        }
                        Thread.Sleep(1);
                    }
                    reader.Join();
                    TestKit.True(tr.RunState == RunState.Ended, "the source ended: " + tr.RunState + " " + tr.ErrorMessage);
                    TestKit.True(tr.TryGetLatest(s), "a final state");
                    TestKit.True(s.Processed == Frames && s.Dropped == 0 && s.Frame == Frames - 1, "all frames, none dropped: " + s.Processed);
                    TestKit.True(s.RunState == RunState.Ended, "the state says ended");
                    TestKit.True(tr.ErrorMessage.Length == 0, "no error");
                    TestKit.True(readerCalls > 0, "the second reader ran");
                    TestKit.True(rot.Count > Frames / 2, "most frames sampled: " + rot.Count);
                    rot.Sort();
                    double median = rot[rot.Count / 2];
                    double wmae = wErr / (rot.Count * (double)s.Weights.Length);
                    double wzero = wZero / (rot.Count * (double)s.Weights.Length);
                    Console.WriteLine("{\"frames_sampled\": " + rot.Count + ", \"rotation_median_deg\": " + median.ToString("F2")
                        + ", \"rotation_p90_deg\": " + rot[rot.Count * 9 / 10].ToString("F2") + ", \"weight_mae\": " + wmae.ToString("F4")
                        + ", \"weight_mae_of_zero_weights\": " + wzero.ToString("F4") + "}");
                    TestKit.True(median < maxRot, "rotation median " + median + " < " + maxRot);
                    TestKit.True(wmae < maxWmae, "weight MAE " + wmae + " < " + maxWmae);
                    tr.Stop();
                    tr.Stop();
                    TestKit.True(!tr.Step(), "the stream has ended");
                }
                finally
                {
                    tr.Dispose();
                }
                TestKit.True(tr.IsDisposed, "disposed");
                TestKit.Throws<ObjectDisposedException>(() => tr.Start(), "start after dispose");
                TestKit.Throws<ObjectDisposedException>(() => tr.TryGetLatest(new TrackState(prop.BlendshapeCount)), "read after dispose");
                tr.Dispose();
            });

            t.Case("finalizers free what was never disposed", () =>
            {
                for (int i = 0; i < 3; i++)
                {
                    OpenAndDrop(propPath);
                }
                GC.Collect();
                GC.WaitForPendingFinalizers();
                GC.Collect();
                using (VrProp prop = VrProp.Load(propPath))
                {
                    TestKit.True(prop.BlendshapeCount > 0, "the library still works");
                }
            });

            return t.Finish();
        }

        static void OpenAndDrop(string propPath)
        {
            VrProp prop = VrProp.Load(propPath);
            VrPropTracker tr = VrPropTracker.Open(prop, TrackerSource.Synthetic(1, 3));
            tr.Step();
        }

        static VrPropsException Throws(Action body)
        {
            try
            {
                body();
            }
            catch (VrPropsException e)
            {
                return e;
            }
            throw new Exception("expected a VrPropsException");
        }
    }
}
