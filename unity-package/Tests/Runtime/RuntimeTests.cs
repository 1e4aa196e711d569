// Unity Test Framework tests of the run-time scripts (Window > General > Test Runner > PlayMode or
// EditMode). The repository's CI compiles them against its UnityEngine and NUnit stubs and runs
// them with its own runner (tests/csharp/PackageTestRunner.cs), so the same cases run both ways.
// Tests that need a built prop read its folder from VRPROPS_TEST_PROP (e.g. the repository's
// tests/data/sponge.vrprop) and are ignored without it.
using System;
using System.IO;
using NUnit.Framework;
using UnityEngine;
using VrProps.Unity;

namespace VrProps.Tests
{
    /// <summary>The run-time layer's cases that Unity's test runner can run.</summary>
    [TestFixture]
    public sealed class RuntimeTests
    {
        static string TestProp()
        {
            string p = Environment.GetEnvironmentVariable("VRPROPS_TEST_PROP");
            if (string.IsNullOrEmpty(p) || !Directory.Exists(p))
            {
                Assert.Ignore("set VRPROPS_TEST_PROP to a prop folder (tests/data/sponge.vrprop) to run this test");
            }
            return p;
        }

        /// <summary>The camera frame's axes to Unity's: y flipped, pinned values.</summary>
        [Test]
        public void CameraFrameToUnityFlipsY()
        {
            Float3 p = CameraFrame.ToUnityPosition(new Float3(0.1f, 0.2f, 0.7f));
            Assert.AreEqual(0.1f, p.X, 1e-7);
            Assert.AreEqual(-0.2f, p.Y, 1e-7);
            Assert.AreEqual(0.7f, p.Z, 1e-7);
            Quat q = CameraFrame.ToUnityRotation(new Quat(0.1f, 0.2f, 0.3f, 0.9f));
            Assert.AreEqual(-0.1f, q.X, 1e-7);
            Assert.AreEqual(0.2f, q.Y, 1e-7);
            Assert.AreEqual(-0.3f, q.Z, 1e-7);
            Assert.AreEqual(0.9f, q.W, 1e-7);
        }

        /// <summary>Without an XR display (or a provider) the display time is now.</summary>
        [Test]
        public void DisplayTimeWithoutXrIsNow()
        {
            DisplayTime.Provider = null;
            ulong before = VrPropTracker.ClockNowNs();
            ulong t = DisplayTime.PredictedNs();
            if (DisplayTime.XrRefreshRate() > 0f)
            {
                Assert.Ignore("an XR display is running");
            }
            Assert.IsTrue(t >= before && t - before < 50000000UL, "now, not " + (t - before) + " ns ahead");
            DisplayTime.Provider = () => 42UL;
            Assert.AreEqual(42UL, DisplayTime.PredictedNs());
            DisplayTime.Provider = null;
        }

        /// <summary>Four exact pairs place the camera where it is.</summary>
        [Test]
        public void CalibrationFromExactPairsFindsTheCamera()
        {
            var rig = new GameObject("calibration test");
            var cam = new GameObject("camera");
            var pointer = new GameObject("pointer");
            try
            {
                var cal = rig.AddComponent<CameraCalibration>();
                cal.cameraTransform = cam.transform;
                cal.pointer = pointer.transform;
                cal.pairsWanted = 4;
                Quaternion rot = new Quaternion(0f, (float)Math.Sin(Math.PI / 8), 0f, (float)Math.Cos(Math.PI / 8));
                Vector3 pos = new Vector3(0.2f, 1.4f, -0.3f);
                float[][] points = { new[] { 0f, 0f, 0.5f }, new[] { 0.2f, 0f, 0.6f }, new[] { 0f, 0.2f, 0.7f }, new[] { -0.1f, -0.1f, 0.4f } };
                foreach (float[] p in points)
                {
                    var s = new TrackState(0) { Position = new Float3(p[0], p[1], p[2]), Valid = true, Status = TrackStatus.Tracking };
                    pointer.transform.position = rot * CameraCalibration.CameraPoint(s, cal.markOnProp) + pos;
                    Assert.IsTrue(cal.CapturePair(s), cal.Instructions);
                }
                Assert.IsTrue(cal.Solved, "solved");
                Assert.AreEqual(pos.x, cam.transform.position.x, 1e-4);
                Assert.AreEqual(pos.y, cam.transform.position.y, 1e-4);
                Assert.AreEqual(pos.z, cam.transform.position.z, 1e-4);
                Assert.IsTrue(cal.ResidualMm < 0.1f, "residual " + cal.ResidualMm + " mm");
                cal.ResetPairs();
            }
            finally
            {
                UnityEngine.Object.DestroyImmediate(rig);
                UnityEngine.Object.DestroyImmediate(cam);
                UnityEngine.Object.DestroyImmediate(pointer);
            }
        }

        /// <summary>The mesh built from the C API has the prop's vertices, in Unity's axes, and its blendshapes.</summary>
        [Test]
        public void PropObjectBuildsThePropsMesh()
        {
            using (VrProp prop = VrProp.Load(TestProp()))
            {
                PropMesh m = PropMesh.Read(prop);
                GameObject go = PropObject.Create(prop, "x.vrprop", null);
                try
                {
                    Mesh mesh = go.GetComponent<SkinnedMeshRenderer>().sharedMesh;
                    Assert.AreEqual(m.VertexCount, mesh.vertexCount);
                    Assert.AreEqual(prop.BlendshapeCount, mesh.blendShapeCount);
                    Assert.AreEqual(-m.Positions[1], mesh.vertices[0].y, 1e-6);
                    Assert.AreEqual(m.Indices[1], mesh.triangles[2]);
                }
                finally
                {
                    UnityEngine.Object.DestroyImmediate(go);
                }
            }
        }
    }
}
