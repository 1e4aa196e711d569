//! The dataset stage: determinism (same seed, same bytes), shards merged into the bytes of one
//! run, resume after a kill, labels consistent with what was rendered, numpy-readable arrays,
//! contact sheets of Spot, Bob and the demo sponge (written to target/previews for a look).

mod common;

use std::path::Path;
use std::process::Command;
use vrprops::dataset::{
    merge, preview_sheet, read_dataset, write_dataset, DatasetConfig, Generator, Scratch, Shard,
};
use vrprops::math::Vec3;

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn same_seed_same_bytes_and_shards_merge_into_them() {
    let g = Generator::new(&common::soft_sponge(), &DatasetConfig::default(), 11).unwrap();
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    let n = 300; // two chunks, the second partial
    write_dataset(&g, n, &a, None, false, &|_, _| {}).unwrap();
    write_dataset(&g, n, &b, None, false, &|_, _| {}).unwrap();
    assert_eq!(files(&a), files(&b), "same seed, same bytes");
    // One sample twice is bit-identical too.
    let (mut s1, mut s2) = (Scratch::default(), Scratch::default());
    assert_eq!(g.sample(7, &mut s1).unwrap(), g.sample(7, &mut s2).unwrap());
    assert_eq!(s1.frame().unwrap(), s2.frame().unwrap());
    // Three shards, merged.
    let parts: Vec<_> = (0..3).map(|i| t.path().join(format!("s{i}"))).collect();
    for (i, p) in parts.iter().enumerate() {
        let shard = Shard {
            index: i as u64,
            count: 3,
        };
        write_dataset(&g, n, p, Some(shard), false, &|_, _| {}).unwrap();
    }
    let merged = t.path().join("m");
    assert!(merge(&parts[..2], &merged).is_err(), "a shard missing");
    merge(&parts, &merged).unwrap();
    assert_eq!(files(&a), files(&merged), "merged shards, same bytes");
    // Another seed differs; a rerun into a finished directory is refused, a resume is a no-op.
    let g2 = Generator::new(&common::soft_sponge(), &DatasetConfig::default(), 12).unwrap();
    let c = t.path().join("c");
    write_dataset(&g2, n, &c, None, false, &|_, _| {}).unwrap();
    assert_ne!(files(&a), files(&c));
    assert!(write_dataset(&g, n, &a, None, false, &|_, _| {}).is_err());
    assert_eq!(
        write_dataset(&g, n, &a, None, true, &|_, _| {})
            .unwrap()
            .resumed,
        n
    );
    assert!(
        write_dataset(&g2, n, &a, None, true, &|_, _| {}).is_err(),
        "other settings"
    );
}

#[test]
fn labels_match_the_shape_and_pose_rendered() {
    let g = Generator::new(&common::soft_sponge(), &DatasetConfig::default(), 5).unwrap();
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("d");
    write_dataset(&g, 200, &d, None, false, &|_, _| {}).unwrap();
    let ds = read_dataset(&d).unwrap();
    let names = &ds.meta.parameter_names;
    let p = names.len();
    let col = |n: &str| names.iter().position(|x| x == n).unwrap();
    assert_eq!(ds.meta.components, 1);
    let mut a_sq = 0.0;
    for k in 0..200 {
        let row = &ds.labels[k * p..(k + 1) * p];
        let a = row[col("a1")];
        assert!((-2.0..=2.0).contains(&a));
        assert!((row[col("pc1+")] - (a / 2.0).clamp(0.0, 1.0)).abs() < 1e-6);
        assert!((row[col("pc1-")] - (-a / 2.0).clamp(0.0, 1.0)).abs() < 1e-6);
        a_sq += a * a;
        let pose = &ds.poses[k * 12..(k + 1) * 12];
        assert_eq!(pose[2], row[col("tz")]);
        assert_eq!(pose[3 + 5], row[col("r12")]);
        let q = [
            row[col("qx")],
            row[col("qy")],
            row[col("qz")],
            row[col("qw")],
        ];
        assert!((q.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-5);
        // The crop centre is where the object is: its projection.
        let t3 = Vec3::new(row[col("tx")], row[col("ty")], row[col("tz")]);
        let px = g.camera().project(&t3).unwrap();
        let off =
            ((px.x - row[col("crop_u")]).powi(2) + (px.y - row[col("crop_v")]).powi(2)).sqrt();
        assert!(
            off < 0.6 * row[col("crop_side")],
            "sample {k}: crop centre {off} px from the object"
        );
        // The image is not empty.
        let s = ds.meta.input_size as usize;
        let img = &ds.images[k * s * s * 3..(k + 1) * s * s * 3];
        assert!(img.chunks_exact(3).filter(|c| c != &[0, 0, 0]).count() > s * s / 20);
    }
    // Gaussian sampling with widen 1.25, clipped at 2: the spread of the coefficients.
    let sd = (a_sq / 200.0f32).sqrt();
    assert!((0.9..1.4).contains(&sd), "coefficient s.d. {sd}");
    // numpy reads the arrays (when numpy is there; required in CI).
    let py = format!(
        "import numpy as np, json\nm=json.load(open('{0}/meta.json'))\ni=np.load('{0}/images.npy'); l=np.load('{0}/labels.npy'); p=np.load('{0}/poses.npy')\nassert i.shape==(200,96,96,3) and i.dtype==np.uint8\nassert l.shape==(200,len(m['parameter_names'])) and p.shape==(200,12)\nprint('ok')",
        d.display()
    );
    match Command::new("python3").arg("-c").arg(&py).output() {
        Ok(o) if o.status.success() => assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "ok"),
        Ok(o) if std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_some() || String::from_utf8_lossy(&o.stderr).contains("Assertion") => {
            panic!("numpy check failed: {}", String::from_utf8_lossy(&o.stderr))
        }
        _ => eprintln!("SKIPPED the numpy check: python3 with numpy is not installed (scripts/setup.sh installs it)"),
    }
}

#[test]
fn an_interrupted_run_resumes_to_the_same_bytes() {
    let t = tempfile::tempdir().unwrap();
    let model = t.path().join("box.glb");
    let bin = env!("CARGO_BIN_EXE_vrprops");
    assert!(Command::new(bin)
        .args(["demo-object", "box", "-o"])
        .arg(&model)
        .status()
        .unwrap()
        .success());
    let args = |dir: &Path| {
        let mut c = Command::new(bin);
        c.arg("dataset").arg(&model).arg("-o").arg(dir).args([
            "--count",
            "1280",
            "--seed",
            "3",
            "--progress",
            "none",
            "--threads",
            "1",
        ]);
        c
    };
    let (killed, clean) = (t.path().join("killed"), t.path().join("clean"));
    let mut child = args(&killed).spawn().unwrap();
    // Kill it once at least one chunk is on disk and before it finishes.
    let t0 = std::time::Instant::now();
    loop {
        let chunks = std::fs::read_dir(killed.join(".partial"))
            .map(|d| {
                d.filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.file_name().to_string_lossy().starts_with("chunk"))
                })
                .count()
            })
            .unwrap_or(0);
        if chunks >= 1 {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "finished before it could be interrupted"
        );
        assert!(t0.elapsed().as_secs() < 120);
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!killed.join("meta.json").exists(), "it was interrupted");
    // Without --resume the unfinished directory is refused; with it, it is finished.
    let o = args(&killed).output().unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--resume"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = args(&killed).arg("--resume").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(report["resumed"].as_u64().unwrap() >= 256, "{report}");
    assert!(args(&clean).status().unwrap().success());
    assert_eq!(files(&killed), files(&clean));
}

#[test]
fn contact_sheets_of_spot_bob_and_the_sponge() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("previews");
    std::fs::create_dir_all(&out).unwrap();
    for (name, m) in [
        ("spot", common::spot_mesh()),
        ("bob", common::bob_mesh()),
        ("sponge", common::soft_sponge()),
    ] {
        let g = Generator::new(&m, &DatasetConfig::default(), 1).unwrap();
        eprintln!(
            "{name}: palette {:?}",
            g.palette()
                .classes
                .iter()
                .map(|c| (&c.name, c.albedo))
                .collect::<Vec<_>>()
        );
        let sheet = preview_sheet(&g, 12, 128).unwrap();
        assert_eq!(sheet.width(), 4 * 2 * 128 + 3 * 8);
        // Left tiles show the green screen, right tiles black and painted pixels.
        let right = sheet.get_pixel(128 + 2, 2).0;
        assert_eq!(
            right,
            [0, 0, 0],
            "{name}: the crop's corner is not the object"
        );
        let p = out.join(format!("{name}.png"));
        sheet.save(&p).unwrap();
        eprintln!("wrote {}", p.display());
    }
}
