//! The GLB files vrprops writes pass the Khronos glTF validator (the reference implementation
//! that Unity's glTFast, Blender and three.js are tested against) with no errors, warnings or
//! infos. `scripts/setup.sh` installs the validator from npm into `.tools/node`; without it (or
//! without node) the test says so and skips, unless VRPROPS_REQUIRE_TOOLS=1 (set by CI).

mod common;

use std::path::PathBuf;
use std::process::Command;
use vrprops::math::Vec3;
use vrprops::mesh::{self, demo::DemoObject, ImportOptions, MorphTarget};

#[test]
fn written_glb_files_pass_the_khronos_validator() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let modules = root.join(".tools/node/node_modules");
    let have_node = Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_node || !modules.join("gltf-validator").is_dir() {
        let why = format!(
            "skipped: needs node and the npm package gltf-validator in {} (run scripts/setup.sh)",
            modules.display()
        );
        assert!(std::env::var_os("VRPROPS_REQUIRE_TOOLS").is_none(), "{why}");
        eprintln!("{why}");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut sponge = DemoObject::Sponge.mesh();
    let bend: Vec<Vec3> = sponge
        .positions
        .iter()
        .map(|p| Vec3::new(0.0, 0.0, 2.0 * p.x * p.x))
        .collect();
    let neg: Vec<Vec3> = bend.iter().map(|d| -d).collect();
    sponge.morph_targets = vec![
        MorphTarget {
            name: "pc1+".into(),
            deltas: bend,
        },
        MorphTarget {
            name: "pc1-".into(),
            deltas: neg,
        },
    ];
    let bob = mesh::load(&common::bob_obj(), &ImportOptions::default())
        .unwrap()
        .mesh;
    let mut files = Vec::new();
    for (name, m) in [
        ("box", DemoObject::Box.mesh()),
        ("sponge_morph", sponge),
        ("bob", bob),
    ] {
        let p = dir.path().join(format!("{name}.glb"));
        mesh::save(&m, &p).unwrap();
        files.push(p);
    }
    let out = Command::new("node")
        .arg(root.join("tests/js/validate_gltf.js"))
        .arg(&modules)
        .args(&files)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), files.len());
    for r in &lines {
        assert_eq!(
            (&r["errors"], &r["warnings"], &r["infos"]),
            (&0.into(), &0.into(), &0.into()),
            "{r}"
        );
    }
}
