//! The `vrprops` binary: `info`, `import` and `demo-object` as a user runs them.

mod common;

use common::*;
use std::process::Command;

fn vrprops(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_vrprops"))
        .args(args)
        .output()
        .expect("run vrprops")
}

fn json_info(path: &str, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["info", path, "--json"];
    args.extend_from_slice(extra);
    let out = vrprops(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn info_on_the_test_meshes() {
    let spot = spot_obj();
    let tex = spot_texture();
    let j = json_info(
        spot.to_str().unwrap(),
        &["--texture", tex.to_str().unwrap()],
    );
    assert_eq!(j["positions"], 2930);
    assert_eq!(j["render_vertices"], 3225);
    assert_eq!(j["triangles"], 5856);
    assert_eq!(j["texture"], serde_json::json!([1024, 1024]));
    assert_eq!(j["topology"]["watertight"], true);
    let j = json_info(bob_obj().to_str().unwrap(), &[]);
    assert_eq!(
        (j["positions"].as_u64(), j["triangles"].as_u64()),
        (Some(5344), Some(10688))
    );
    assert_eq!(j["has_normals"], true);
    // Text output, and the millimetre hint for a large mesh.
    let out = vrprops(&["info", spot.to_str().unwrap(), "--scale", "100"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stderr.contains("--scale 0.001"),
        "{stderr}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("watertight:         yes"));
}

#[test]
fn demo_objects_written_and_described() {
    let dir = tempfile::tempdir().unwrap();
    for (name, size) in [("box", [0.10, 0.07, 0.05]), ("sponge", [0.12, 0.08, 0.04])] {
        for ext in ["glb", "ply"] {
            let p = dir.path().join(format!("{name}.{ext}"));
            let out = vrprops(&["demo-object", name, "-o", p.to_str().unwrap()]);
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let j = json_info(p.to_str().unwrap(), &[]);
            for k in 0..3 {
                assert!((j["size"][k].as_f64().unwrap() - size[k]).abs() < 1e-6);
            }
            assert_eq!(j["has_colours"], true);
            assert_eq!(j["topology"]["watertight"], true);
            assert_eq!(j["topology"]["degenerate_triangles"], 0);
        }
    }
}

#[test]
fn import_converts_and_errors_are_reported_not_panicked() {
    let dir = tempfile::tempdir().unwrap();
    let out_glb = dir.path().join("bob.glb");
    let out = vrprops(&[
        "import",
        bob_obj().to_str().unwrap(),
        "-o",
        out_glb.to_str().unwrap(),
        "--scale",
        "0.1",
        "--recentre",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = json_info(out_glb.to_str().unwrap(), &[]);
    assert_eq!(j["positions"], 5344);
    assert!(j["size"][0].as_f64().unwrap() < 0.2);

    let bad = dir.path().join("broken.ply");
    std::fs::write(
        &bad,
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    let out = vrprops(&["info", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.starts_with("error: ") && stderr.contains("broken.ply"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"));
}

#[test]
fn simulate_scenario_and_random_mode_write_npy_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("sponge.glb");
    assert!(
        vrprops(&["demo-object", "sponge", "-o", glb.to_str().unwrap()])
            .status
            .success()
    );
    let scenario = dir.path().join("push.toml");
    std::fs::write(&scenario, "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [-0.061, -0.05, -0.03]\nmax = [-0.052, 0.05, 0.03]\n[[load]]\nmin = [0.05, -0.05, 0.019]\nmax = [0.061, 0.05, 0.03]\nforce = [0.0, 0.0, -3.0]\n").unwrap();
    let one = dir.path().join("one.npy");
    let preview = dir.path().join("one.glb");
    let out = vrprops(&[
        "simulate",
        glb.to_str().unwrap(),
        "--scenario",
        scenario.to_str().unwrap(),
        "-o",
        one.to_str().unwrap(),
        "--resolution",
        "10",
        "--preview",
        preview.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let a = vrprops::npy::read(&one).unwrap();
    assert_eq!(a.shape, vec![1, 1410, 3]);
    assert!(preview.is_file());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("simulate.json")).unwrap()).unwrap();
    assert_eq!(report["scenario"]["material"]["young"], 1e5);
    assert!(
        report["samples"][0]["stats"]["newton_iterations"]
            .as_u64()
            .unwrap()
            > 0
    );

    let many = dir.path().join("many.npy");
    let out = vrprops(&[
        "simulate",
        glb.to_str().unwrap(),
        "--count",
        "4",
        "--seed",
        "3",
        "-o",
        many.to_str().unwrap(),
        "--progress",
        "json",
        "--resolution",
        "8",
        "--progress-file",
        dir.path().join("progress.jsonl").to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The progress file holds the same lines as stdout (the Unity editor reads it after a
    // domain reload).
    let logged = std::fs::read_to_string(dir.path().join("progress.jsonl")).unwrap();
    assert_eq!(logged, String::from_utf8_lossy(&out.stdout));
    let last: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    assert_eq!(
        (last["stage"].as_str(), last["fraction"].as_f64()),
        (Some("simulate"), Some(1.0))
    );
    assert_eq!(vrprops::npy::read(&many).unwrap().shape, vec![4, 1410, 3]);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("simulate.json")).unwrap()).unwrap();
    assert_eq!(report["config"]["seed"], 3);
    assert_eq!(
        report["samples"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| !s["row"].is_null())
            .count(),
        4
    );

    // A scenario with a typo is an error with its line, not a crash.
    std::fs::write(
        &scenario,
        "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixd]]\n",
    )
    .unwrap();
    let out = vrprops(&[
        "simulate",
        glb.to_str().unwrap(),
        "--scenario",
        scenario.to_str().unwrap(),
        "-o",
        one.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("line 4"),
        "{stderr}"
    );
}

#[test]
fn align_and_blendshapes_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("sponge.glb");
    assert!(
        vrprops(&["demo-object", "sponge", "-o", glb.to_str().unwrap()])
            .status
            .success()
    );
    let set = dir.path().join("d.npy");
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    let out = vrprops(&[
        "simulate",
        &p(&glb),
        "--count",
        "12",
        "--seed",
        "2",
        "-o",
        &p(&set),
        "--resolution",
        "8",
        "--progress",
        "none",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let aligned = dir.path().join("a.npy");
    let out = vrprops(&["align", &p(&set), "--mesh", &p(&glb), "-o", &p(&aligned)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        vrprops::npy::read(&aligned).unwrap().shape,
        vec![12, 1410, 3]
    );
    let model = dir.path().join("model.glb");
    let out = vrprops(&[
        "blendshapes",
        &p(&aligned),
        "--mesh",
        &p(&glb),
        "-o",
        &p(&model),
        "--held-out",
        "0.2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("blendshapes.json")).unwrap())
            .unwrap();
    let n = report["components"].as_u64().unwrap() as usize;
    assert!(n >= 1 && report["variance_kept"].as_f64().unwrap() >= 0.9);
    assert_eq!(report["target_names"].as_array().unwrap().len(), 2 * n);
    let info = json_info(&p(&model), &[]);
    assert_eq!(info["morph_targets"][0], "pc1+");
    // Pair mode: a rotated copy is found again.
    let rotated = dir.path().join("rot.glb");
    let mut m = vrprops::mesh::demo::DemoObject::Box.mesh();
    let r = nalgebra::Rotation3::from_euler_angles(0.2, 0.1, 0.5);
    for q in &mut m.positions {
        *q = (r * q.cast::<f64>()).cast::<f32>();
    }
    m.normals = None;
    vrprops::mesh::save(&m, &rotated).unwrap();
    let boxp = dir.path().join("box.glb");
    vrprops::mesh::save(&vrprops::mesh::demo::DemoObject::Box.mesh(), &boxp).unwrap();
    let tj = dir.path().join("t.json");
    let out = vrprops(&[
        "align",
        "--source",
        &p(&boxp),
        "--target",
        &p(&rotated),
        "-o",
        &p(&tj),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let t: serde_json::Value = serde_json::from_slice(&std::fs::read(&tj).unwrap()).unwrap();
    let angle = t["rotation_degrees"].as_f64().unwrap();
    let expected = r.angle().to_degrees();
    assert!((angle - expected).abs() < 0.5, "{angle} vs {expected}");
    assert_eq!(t["matrix"][3], serde_json::json!([0.0, 0.0, 0.0, 1.0]));
    // Wrong shapes are refused with a message.
    let out = vrprops(&[
        "blendshapes",
        &p(&aligned),
        "--mesh",
        &p(&boxp),
        "-o",
        &p(&model),
    ]);
    assert!(
        !out.status.success()
            && String::from_utf8_lossy(&out.stderr).contains("expected [K, 312, 3]")
    );
}

#[test]
fn artist_rigs_are_validated() {
    let dir = tempfile::tempdir().unwrap();
    let p = |x: &std::path::Path| x.to_str().unwrap().to_string();
    let mut m = vrprops::mesh::demo::DemoObject::Sponge.mesh();
    let squash: Vec<vrprops::math::Vec3> = m
        .positions
        .iter()
        .map(|q| vrprops::math::Vec3::new(0.0, 0.0, -0.3 * q.z))
        .collect();
    m.morph_targets = vec![vrprops::mesh::MorphTarget {
        name: "squash".into(),
        deltas: squash,
    }];
    let rig = dir.path().join("rig.glb");
    vrprops::mesh::save(&m, &rig).unwrap();
    let out_glb = dir.path().join("model.glb");
    let out = vrprops(&["blendshapes", "--from-gltf", &p(&rig), "-o", &p(&out_glb)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("blendshapes.json")).unwrap())
            .unwrap();
    assert_eq!(report["target_names"], serde_json::json!(["squash"]));
    // A mesh without targets, and a target that moves nothing, are refused.
    let plain = dir.path().join("plain.glb");
    vrprops::mesh::save(&vrprops::mesh::demo::DemoObject::Sponge.mesh(), &plain).unwrap();
    let out = vrprops(&["blendshapes", "--from-gltf", &p(&plain), "-o", &p(&out_glb)]);
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no morph targets")
    );
    m.morph_targets[0]
        .deltas
        .iter_mut()
        .for_each(|d| *d = vrprops::math::Vec3::zeros());
    vrprops::mesh::save(&m, &rig).unwrap();
    let out = vrprops(&["blendshapes", "--from-gltf", &p(&rig), "-o", &p(&out_glb)]);
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("moves no vertex")
    );
}

#[test]
fn render_writes_rgb_depth_and_mask() {
    let dir = tempfile::tempdir().unwrap();
    let glb = dir.path().join("box.glb");
    assert!(
        vrprops(&["demo-object", "box", "-o", glb.to_str().unwrap()])
            .status
            .success()
    );
    let (rgb, depth, mask) = (
        dir.path().join("rgb.png"),
        dir.path().join("depth.png"),
        dir.path().join("mask.png"),
    );
    let out = vrprops(&[
        "render",
        glb.to_str().unwrap(),
        "--rotation",
        "0,0,0,1",
        "--translation",
        "0.01,-0.02,0.5",
        "-o",
        rgb.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--mask",
        mask.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = image::open(&depth).unwrap().into_luma16();
    assert_eq!(d.dimensions(), (848, 480));
    let centre = vrprops::camera::Intrinsics::d435_colour()
        .project(&vrprops::math::Vec3::new(0.01, -0.02, 0.475))
        .unwrap();
    assert_eq!(
        d.get_pixel(centre.x.round() as u32, centre.y.round() as u32)[0],
        475
    );
    let m = image::open(&mask).unwrap().into_luma8();
    assert_eq!(m.get_pixel(0, 0)[0], 0);
    assert!(image::open(&rgb).unwrap().into_rgb8().dimensions() == (848, 480));
    let out = vrprops(&[
        "render",
        glb.to_str().unwrap(),
        "--rotation",
        "0,0,0",
        "-o",
        rgb.to_str().unwrap(),
    ]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("qx,qy,qz,qw"));
}

/// `vrprops build` on the demo sponge (tiny preset, 40 FEM samples): killed in the middle of
/// training, rerun: the finished stages are kept, training resumes from its checkpoint, and the
/// prop loads; a third run redoes nothing; a changed setting redoes its stage and the later ones.
/// Then `vrprops eval` measures the prop and writes its report.
#[cfg(feature = "train")]
#[test]
fn build_resumes_after_a_kill_and_eval_reports() {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mesh = dir.join("sponge.glb");
    let out = vrprops(&["demo-object", "sponge", "-o", mesh.to_str().unwrap()]);
    assert!(out.status.success());
    let cfg = dir.join("build.toml");
    std::fs::write(
        &cfg,
        "[simulate]\ncount = 40\n[train]\npreset = \"tiny\"\nepochs = 10\ntest_samples = 40\n",
    )
    .unwrap();
    let prop = dir.join("sponge.vrprop");
    let args = [
        "build",
        mesh.to_str().unwrap(),
        "-o",
        prop.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--progress",
        "json",
    ];
    // First run: kill it once two epochs have been checkpointed.
    let mut child = Command::new(env!("CARGO_BIN_EXE_vrprops"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut epochs = 0;
    let mut killed = false;
    for line in BufReader::new(child.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        let v: serde_json::Value = serde_json::from_str(&line).expect("a JSON progress line");
        for k in ["stage", "fraction", "overall", "message"] {
            assert!(v.get(k).is_some(), "{k} missing in {line}");
        }
        if v["stage"] == "train" && v["message"].as_str().unwrap().contains("val MSE/param") {
            epochs += 1;
            if epochs == 2 {
                child.kill().unwrap();
                killed = true;
                break;
            }
        }
    }
    let _ = child.wait();
    assert!(killed, "training reached its second epoch");
    assert!(
        !prop.join("prop.json").exists(),
        "no prop from a killed build"
    );
    // Second run: resumes.
    let o = vrprops(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let said = |stage: &str, msg: &str| {
        lines
            .iter()
            .any(|v| v["stage"] == stage && v["message"].as_str().unwrap().contains(msg))
    };
    for s in ["import", "simulate", "align", "blendshapes"] {
        assert!(said(s, "up to date"), "{s} was redone");
    }
    assert!(said("train", "resuming from the last checkpoint"));
    assert!(!said("train", "epoch 1:"), "epoch 1 was redone");
    let train: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("sponge.build/train/train.json")).unwrap())
            .unwrap();
    assert_eq!(train["history"].as_array().unwrap().len(), 10);
    let p = vrprops::prop::load(&prop).expect("the resumed build's prop loads");
    assert_eq!(p.manifest.name, "sponge");
    assert!(!p.manifest.blendshapes.is_empty());
    // Third run: nothing to do.
    let o = vrprops(&args);
    assert!(o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("train (kept)") && stderr.contains("package (kept)"),
        "{stderr}"
    );
    // A changed PCA setting redoes blendshapes and everything after, not the FEM.
    std::fs::write(
        &cfg,
        "[simulate]\ncount = 40\n[blendshapes]\nvariance = 0.8\n[train]\npreset = \"tiny\"\nepochs = 1\ntest_samples = 40\n",
    )
    .unwrap();
    let o = vrprops(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("simulate (kept)")
            && !stderr.contains("blendshapes (kept)")
            && !stderr.contains("train (kept)"),
        "{stderr}"
    );
    // eval: JSON plus plots, and the HTML report with images.
    let rep = dir.join("report");
    let o = vrprops(&[
        "eval",
        prop.to_str().unwrap(),
        "--count",
        "30",
        "--seed",
        "9",
        "--images",
        "2",
        "-o",
        rep.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e: serde_json::Value =
        serde_json::from_slice(&std::fs::read(rep.join("eval.json")).unwrap()).unwrap();
    assert_eq!(e["test"]["samples"], 30);
    assert_eq!(e["tracking"]["frames"], 30);
    assert!(e["test"]["mse_per_param"].as_f64().unwrap() > 0.0);
    assert!(e["tracking"]["position_mm"]["median"].as_f64().unwrap() < 100.0);
    for f in [
        "errors.svg",
        "weights.svg",
        "frame_0.png",
        "frame_1.png",
        "blendshapes.png",
        "report.html",
    ] {
        assert!(rep.join(f).exists(), "{f} missing");
    }
    let svg = std::fs::read_to_string(rep.join("errors.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("rotation error"));
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    assert!(html.contains("frame_1.png") && html.contains("MSE per standardised parameter"));
    // Errors name what to fix.
    let o = vrprops(&[
        "build",
        mesh.to_str().unwrap(),
        "-o",
        dir.join("x").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("NAME.vrprop"));
    let o = vrprops(&["build", "--print-config"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("young_pa") && text.contains("[train]"),
        "{text}"
    );
}

/// Mistakes that would otherwise surface after the FEM stop `vrprops build` before its first
/// stage (the preset, with a list of the valid ones) or right after the import (a mesh far
/// outside hand size, with its measured size and the `[import] scale` that fixes it), and
/// leave no simulation behind.
#[test]
fn build_refuses_bad_settings_before_the_fem() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("sponge.glb");
    let o = vrprops(&["demo-object", "sponge", "-o", mesh.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run = |name: &str, toml: &str, extra: &[&str]| {
        let cfg = dir.path().join(format!("{name}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        let work = dir.path().join(format!("{name}.work"));
        let out = dir.path().join(format!("{name}.vrprop"));
        let mut args = vec![
            "build",
            mesh.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--work",
            work.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = vrprops(&args);
        assert!(!o.status.success(), "{name} built");
        assert!(
            !work.join("deformations.npy").exists(),
            "{name}: the FEM ran"
        );
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    // A scan in millimetres read as metres: 120 m across.
    let e = run("mm", "[import]\nscale = 1000.0\n", &[]);
    assert!(
        e.contains("millimetres") && e.contains("scale = 1 ") && e.contains("120.000"),
        "{e}"
    );
    // The same through the flag the Unity window passes.
    let e = run("flag", "", &["--scale", "1000"]);
    assert!(
        e.contains("millimetres") && e.contains("scale = 1000"),
        "{e}"
    );
    // Too small to hold: 1.2 mm.
    let e = run("tiny", "[import]\nscale = 0.01\n", &[]);
    assert!(e.contains("largest side must be 0.02 to 1 m"), "{e}");
    // Paths as the Unity window passes them: `--output=`, `--work=` and the mesh after `--`.
    let cfg = dir.path().join("mm2.toml");
    std::fs::write(&cfg, "[import]\nscale = 1000.0\n").unwrap();
    let o = vrprops(&[
        "build",
        &format!("--output={}", dir.path().join("mm2.vrprop").display()),
        &format!("--work={}", dir.path().join("mm2.work").display()),
        "--config",
        cfg.to_str().unwrap(),
        "--",
        mesh.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("millimetres"), "{e}");
    let e = run("preset", "", &["--preset", "huge"]);
    assert!(e.contains("huge") && e.contains("compact"), "{e}");
    // The same in build.toml: the closed set of presets is an enum, its error has the line.
    let e = run("preset-toml", "[train]\npreset = \"huge\"\n", &[]);
    assert!(
        e.contains("huge") && e.contains("compact") && e.contains("line 2"),
        "{e}"
    );
}

/// The default a stage subcommand's `--help` shows for `flag`.
fn help_default(command: &str, flag: &str) -> f64 {
    let o = vrprops(&[command, "--help"]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let at = text
        .find(&format!("--{flag} <"))
        .unwrap_or_else(|| panic!("{command} --help has no --{flag}: {text}"));
    let rest = &text[at..];
    let d = rest.find("[default: ").expect("a default") + "[default: ".len();
    let end = rest[d..].find(']').unwrap();
    rest[d..d + end].parse().unwrap()
}

/// The stage commands and `vrprops build` take their defaults from one place: what
/// `vrprops simulate --help` shows is what `vrprops build --print-config` prints, and the stage
/// run alone does what the build's stage does (the import recentres).
#[test]
fn stage_commands_and_build_share_their_defaults() {
    let o = vrprops(&["build", "--print-config"]);
    let cfg: toml::Value = toml::from_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    let num = |section: &str, key: &str| -> f64 {
        let v = &cfg[section][key];
        v.as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .unwrap_or_else(|| panic!("{section}.{key}: {v:?}"))
    };
    for (cmd, flag, section, key) in [
        ("simulate", "young", "simulate", "young_pa"),
        ("simulate", "poisson", "simulate", "poisson"),
        ("simulate", "hand-force", "simulate", "hand_force_n"),
        ("simulate", "max-fraction", "simulate", "max_fraction"),
        ("align", "alpha", "align", "alpha"),
        ("align", "beta", "align", "beta"),
        ("blendshapes", "variance", "blendshapes", "variance"),
        (
            "blendshapes",
            "max-components",
            "blendshapes",
            "max_components",
        ),
        ("import", "scale", "import", "scale"),
        ("simulate", "count", "simulate", "count"),
        ("simulate", "resolution", "simulate", "resolution"),
        ("align", "max-iterations", "align", "max_iterations"),
        ("blendshapes", "held-out", "blendshapes", "held_out"),
        ("train", "test-samples", "train", "test_samples"),
    ] {
        assert_eq!(
            help_default(cmd, flag),
            num(section, key),
            "vrprops {cmd} --{flag} vs [{section}] {key}"
        );
    }
    // The dataset's default input size is the default preset's: `vrprops train --dataset`
    // takes what `vrprops dataset` writes.
    assert_eq!(num("dataset", "input_size"), 96.0);
    // `vrprops import` recentres as the build's import does; `--recentre false` keeps the origin.
    let dir = tempfile::tempdir().unwrap();
    let bob = bob_obj();
    let centre = |args: &[&str]| -> f64 {
        let out = dir.path().join("bob.glb");
        let mut a = vec![
            "import",
            bob.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--scale",
            "0.1",
        ];
        a.extend_from_slice(args);
        let o = vrprops(&a);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let j = json_info(out.to_str().unwrap(), &[]);
        (0..3)
            .map(|k| {
                let c =
                    0.5 * (j["bbox_min"][k].as_f64().unwrap() + j["bbox_max"][k].as_f64().unwrap());
                c.abs()
            })
            .fold(0.0, f64::max)
    };
    assert!(centre(&[]) < 1e-6, "recentred by default");
    assert!(centre(&["--recentre", "false"]) > 1e-3, "kept");
}

/// The stages one by one with their defaults make what `vrprops build` makes with its defaults
/// (same mesh, same default seed): byte-identical `mesh.glb`, `deformations.npy`, `aligned.npy`
/// and `model.glb`, and training from the same settings on the same samples. Small: 12 FEM
/// samples, the tiny preset.
#[test]
fn the_stages_one_by_one_make_what_build_makes() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let ok = |args: &[&str]| {
        let o = vrprops(args);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    ok(&["demo-object", "sponge", "-o", &d("scan.glb")]);
    let cfg = "[simulate]\ncount = 12\n[train]\npreset = \"tiny\"\ntime_limit_min = 0.2\ntest_samples = 16\n";
    std::fs::write(d("b.toml"), cfg).unwrap();
    ok(&[
        "build",
        &d("scan.glb"),
        "-o",
        &d("sp.vrprop"),
        "--config",
        &d("b.toml"),
        "--work",
        &d("work"),
        "--progress",
        "none",
    ]);
    ok(&["import", &d("scan.glb"), "-o", &d("mesh.glb")]);
    ok(&[
        "simulate",
        &d("mesh.glb"),
        "--count",
        "12",
        "-o",
        &d("deformations.npy"),
        "--progress",
        "none",
    ]);
    ok(&[
        "align",
        &d("deformations.npy"),
        "--mesh",
        &d("mesh.glb"),
        "-o",
        &d("aligned.npy"),
    ]);
    ok(&[
        "blendshapes",
        &d("aligned.npy"),
        "--mesh",
        &d("mesh.glb"),
        "-o",
        &d("model.glb"),
    ]);
    for (mine, built) in [
        ("mesh.glb", "work/mesh.glb"),
        ("deformations.npy", "work/deformations.npy"),
        ("aligned.npy", "work/aligned.npy"),
        ("model.glb", "work/model.glb"),
        ("blendshapes.json", "work/blendshapes.json"),
    ] {
        let (a, b) = (
            std::fs::read(d(mine)).unwrap(),
            std::fs::read(d(built)).unwrap(),
        );
        assert!(a == b, "{mine} differs from the build's {built}");
    }
    // Training: the same settings and the same samples (the online generator's description
    // names the seed and the sample ranges).
    ok(&[
        "train",
        "--online",
        &d("model.glb"),
        "--preset",
        "tiny",
        "--time-limit-min",
        "0.2",
        "--test-samples",
        "16",
        "-o",
        &d("run"),
        "--progress",
        "none",
    ]);
    let json = |p: &str| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d(p)).unwrap()).unwrap()
    };
    let (mine, built) = (json("run/train.json"), json("work/train/train.json"));
    assert_eq!(mine["config"], built["config"], "training settings");
    assert_eq!(mine["data"], built["data"], "training samples");
    assert_eq!(mine["layout"], built["layout"], "output layout");
}

/// `vrprops build` killed 20 times at random moments of training and packaging (the FEM of
/// 12 samples is done first): every rerun resumes or finishes, never fails on what a kill
/// left, and no prop folder that does not load is ever left; the last run finishes.
#[test]
fn a_build_killed_twenty_times_resumes_and_never_leaves_a_mixed_prop() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mesh = dir.join("sponge.glb");
    assert!(
        vrprops(&["demo-object", "sponge", "-o", mesh.to_str().unwrap()])
            .status
            .success()
    );
    let cfg = dir.join("build.toml");
    std::fs::write(
        &cfg,
        "[simulate]\ncount = 12\nresolution = 6\n[train]\npreset = \"tiny\"\nepochs = 3\ntest_samples = 8\n",
    )
    .unwrap();
    let prop = dir.join("k.vrprop");
    let build = || {
        let mut c = Command::new(env!("CARGO_BIN_EXE_vrprops"));
        c.args([
            "build",
            mesh.to_str().unwrap(),
            "-o",
            prop.to_str().unwrap(),
        ])
        .args(["--config", cfg.to_str().unwrap(), "--progress", "none"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped());
        c
    };
    // The FEM, alignment and PCA once; the kills then land in training and packaging.
    let mut first = build().spawn().unwrap();
    let work = dir.join("k.build");
    let t0 = std::time::Instant::now();
    while !work.join("blendshapes.stage.json").exists() && t0.elapsed().as_secs() < 300 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = first.kill();
    let _ = first.wait();
    let mut rng = 0x853c_49e6_748f_ea9bu64;
    let mut finished = 0;
    for k in 0..20 {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let mut child = build().spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(200 + rng % 2500));
        let _ = child.kill();
        let o = child.wait_with_output().unwrap();
        if o.status.success() {
            finished += 1;
        } else if o.status.code().is_some() {
            // Exited by itself, not by the kill: only with a message, never from a leftover.
            panic!("run {k} failed: {}", String::from_utf8_lossy(&o.stderr));
        }
        if prop.exists() {
            vrprops::prop::load(&prop)
                .unwrap_or_else(|e| panic!("after kill {k}: a prop that does not load: {e}"));
        }
    }
    let o = build().output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    vrprops::prop::load(&prop).unwrap();
    eprintln!("{finished} of 20 runs finished before their kill");
}
