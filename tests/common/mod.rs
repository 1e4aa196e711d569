//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// `../shared` beside the checkout (or `$VRPROPS_SHARED`): the real meshes the tests read.
pub fn shared() -> PathBuf {
    let p = std::env::var_os("VRPROPS_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared"));
    assert!(
        p.join("meshes").is_dir(),
        "the test meshes are missing: expected {}/meshes (Spot and Bob); set VRPROPS_SHARED to the shared folder",
        p.display()
    );
    p
}

pub fn spot_obj() -> PathBuf {
    shared().join("meshes/spot/spot_triangulated.obj")
}

pub fn spot_texture() -> PathBuf {
    shared().join("meshes/spot/spot_texture.png")
}

pub fn bob_obj() -> PathBuf {
    shared().join("meshes/bob/bob_tri.obj")
}

/// Spot, 12 cm long, centred, with its texture.
pub fn spot_mesh() -> vrprops::mesh::Mesh {
    vrprops::mesh::load(
        &spot_obj(),
        &vrprops::mesh::ImportOptions {
            scale: 0.12,
            recentre: true,
            texture: Some(spot_texture()),
        },
    )
    .expect("spot")
    .mesh
}

/// Bob, 8 cm scale, centred (its MTL names the texture).
pub fn bob_mesh() -> vrprops::mesh::Mesh {
    vrprops::mesh::load(
        &bob_obj(),
        &vrprops::mesh::ImportOptions {
            scale: 0.08,
            recentre: true,
            ..Default::default()
        },
    )
    .expect("bob")
    .mesh
}

/// The demo sponge with one blendshape pair: squash along z / stretch.
pub fn soft_sponge() -> vrprops::mesh::Mesh {
    let mut m = vrprops::mesh::demo::DemoObject::Sponge.mesh();
    let plus: Vec<vrprops::math::Vec3> = m
        .positions
        .iter()
        .map(|p| vrprops::math::Vec3::new(0.1 * p.x, 0.0, -0.4 * p.z))
        .collect();
    let minus: Vec<vrprops::math::Vec3> = plus.iter().map(|d| -d).collect();
    m.morph_targets = vec![
        vrprops::mesh::MorphTarget {
            name: "pc1+".into(),
            deltas: plus,
        },
        vrprops::mesh::MorphTarget {
            name: "pc1-".into(),
            deltas: minus,
        },
    ];
    m
}

/// The arguments of tests/c/tracker.c and tests/csharp/CoreTests.cs: the test prop, a copy with a wrong format version, an
/// image folder recorded from the synthetic source, and the thresholds (rotation median in
/// degrees, weight MAE) derived from the prop's own test metrics.
pub fn tracker_program_args(tmp: &std::path::Path) -> Vec<String> {
    let prop = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop");
    let bad = tmp.join("bad.vrprop");
    std::fs::create_dir_all(&bad).unwrap();
    for f in ["model.glb", "model.onnx"] {
        std::fs::copy(prop.join(f), bad.join(f)).unwrap();
    }
    let mut j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(prop.join("prop.json")).unwrap()).unwrap();
    // A trajectory lingers in views a random test set visits briefly (two faces of one colour):
    // its median must stay within the test set's 90th percentile.
    let trained = j["metrics"]["rotation_p90_deg"].as_f64().unwrap();
    // The weights: no worse than the model's own test-set error (mean over weights) plus 0.05.
    let wm = j["metrics"]["weight_mae"].as_array().unwrap();
    let wmae = wm.iter().filter_map(|v| v.as_f64()).sum::<f64>() / wm.len().max(1) as f64;
    j["version"] = 2.into();
    std::fs::write(bad.join("prop.json"), j.to_string()).unwrap();
    let p = vrprops::prop::load(&prop).unwrap();
    let images = tmp.join("frames");
    let mut src = vrprops::capture::synthetic::SyntheticSource::new(
        &p.mesh,
        &p.dataset_config(),
        vrprops::capture::synthetic::SyntheticOptions {
            seed: 3,
            frames: Some(8),
            ..Default::default()
        },
    )
    .unwrap();
    use vrprops::capture::FrameSource;
    while let Ok(f) = src.next_frame(std::time::Duration::from_secs(1)) {
        vrprops::capture::images::write_frame(&images, &f, 30.0).unwrap();
    }
    vec![
        prop.display().to_string(),
        bad.display().to_string(),
        images.display().to_string(),
        format!("{:.2}", trained + 5.0),
        format!("{:.4}", wmae + 0.05),
    ]
}
