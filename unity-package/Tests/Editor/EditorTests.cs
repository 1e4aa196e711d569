// Unity Test Framework tests of the editor scripts (Test Runner > EditMode); the repository's CI
// runs the same cases against its stubs (tests/csharp/PackageTestRunner.cs).
using System;
using NUnit.Framework;
using VrProps.EditorTools;

namespace VrProps.Tests
{
    /// <summary>The editor layer's cases that Unity's test runner can run.</summary>
    [TestFixture]
    public sealed class EditorTests
    {
        /// <summary>Progress lines parse, the whole build's fraction included; other text is not progress.</summary>
        [Test]
        public void ProgressLinesParse()
        {
            BuildProgress p;
            Assert.IsTrue(BuildProgress.TryParse("{\"stage\": \"train\", \"fraction\": 0.25, \"overall\": 0.6, \"eta_s\": 12.5, \"message\": \"epoch 2\"}", out p));
            Assert.AreEqual("train", p.Stage);
            Assert.AreEqual(0.25, p.Fraction, 1e-12);
            Assert.AreEqual(0.6, p.Overall, 1e-12);
            Assert.AreEqual(12.5, p.EtaSeconds, 1e-12);
            Assert.IsFalse(BuildProgress.TryParse("building...", out p));
            Assert.IsNull(p);
        }

        /// <summary>The build's arguments keep paths whole and pass the progress file.</summary>
        [Test]
        public void BuildArgumentsKeepPathsWhole()
        {
            var r = new PropBuildRequest { MeshPath = "/a b/-mesh.obj", OutputFolder = "/out dir", WorkFolder = "/w", ProgressFile = "/w.progress.jsonl", Kind = PropKind.Rigid };
            string a = r.Arguments();
            Assert.IsTrue(a.Contains("\"--output=/out dir/-mesh.vrprop\""), a);
            Assert.IsTrue(a.Contains("--progress-file=/w.progress.jsonl"), a);
            Assert.IsTrue(a.EndsWith("-- \"/a b/-mesh.obj\""), a);
        }

        /// <summary>The session keeps the form across a domain reload.</summary>
        [Test]
        public void TheFormSurvivesAReload()
        {
            var form = new PropBuildRequest { MeshPath = "/scan.ply", Seed = 11, Preset = PropPreset.Paper, Units = MeshUnits.Millimetres };
            BuildSession.SaveForm(form);
            var back = new PropBuildRequest();
            BuildSession.RestoreForm(back);
            Assert.AreEqual("/scan.ply", back.MeshPath);
            Assert.AreEqual(11, back.Seed);
            Assert.AreEqual(PropPreset.Paper, back.Preset);
            Assert.AreEqual(MeshUnits.Millimetres, back.Units);
        }
    }
}
