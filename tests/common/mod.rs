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
