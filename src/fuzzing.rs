//! The entry points of the fuzz targets (`fuzz/fuzz_targets/`, run by cargo-fuzz) and of their
//! replay in the tests: one per reader of a user's file. Each takes arbitrary bytes and must
//! return, never panic, hang or allocate without bound; a mesh it accepts must be valid.

use crate::mesh::{self, ResourceLoader};
use std::path::Path;

/// A fuzz target's entry point.
pub type Target = fn(&[u8]);

/// Every target: its name (the folder of its corpus, `fuzz/corpus/NAME/`) and entry point.
pub const TARGETS: [(&str, Target); 9] = [
    ("obj", obj),
    ("ply", ply),
    ("gltf", gltf),
    ("mesh_resources", mesh_resources),
    ("npy", npy),
    ("prop_json", prop_json),
    ("intrinsics_json", intrinsics_json),
    ("scenario_toml", scenario_toml),
    ("build_toml", build_toml),
];

fn valid(r: Result<mesh::Imported, mesh::MeshError>) {
    if let Ok(imported) = r {
        if let Err(e) = imported.mesh.validate() {
            panic!("a returned mesh is invalid: {e}");
        }
    }
}

/// The OBJ reader, no external files.
pub fn obj(data: &[u8]) {
    valid(mesh::read_obj_bytes(
        data,
        Path::new("fuzz.obj"),
        &mesh::NoResources,
    ));
}

/// The PLY reader, no external files.
pub fn ply(data: &[u8]) {
    valid(mesh::read_ply_bytes(
        data,
        Path::new("fuzz.ply"),
        &mesh::NoResources,
    ));
}

/// The glTF reader, no external files.
pub fn gltf(data: &[u8]) {
    valid(mesh::read_gltf_bytes(
        data,
        Path::new("fuzz.glb"),
        &mesh::NoResources,
    ));
}

/// Every file a mesh names is the same blob (material library, texture, buffer).
struct Blob<'a>(&'a [u8]);

impl ResourceLoader for Blob<'_> {
    fn load(&self, _path: &Path) -> std::io::Result<Vec<u8>> {
        Ok(self.0.to_vec())
    }
}

/// A mesh reader with its resources: byte 0 picks OBJ, PLY or glTF, bytes 1-2 (little-endian)
/// the main file's length; the rest is what every file it names holds.
pub fn mesh_resources(data: &[u8]) {
    let [kind, a, b, rest @ ..] = data else {
        return;
    };
    let n = usize::from(u16::from_le_bytes([*a, *b])).min(rest.len());
    let (main, blob) = rest.split_at(n);
    let loader = Blob(blob);
    valid(match kind % 3 {
        0 => mesh::read_obj_bytes(main, Path::new("fuzz.obj"), &loader),
        1 => mesh::read_ply_bytes(main, Path::new("fuzz.ply"), &loader),
        _ => mesh::read_gltf_bytes(main, Path::new("fuzz.gltf"), &loader),
    });
}

/// The `.npy` readers (f32 and u8).
pub fn npy(data: &[u8]) {
    let _ = crate::npy::from_bytes(data, Path::new("fuzz.npy"));
    let _ = crate::npy::u8_from_bytes(data, Path::new("fuzz.npy"));
}

/// `prop.json` as `prop::load` checks it (its files are not read; the palette's classifier,
/// 6 ms to build, is left to the tests of `vision`).
pub fn prop_json(data: &[u8]) {
    let _ = crate::prop::parse_manifest(data, Path::new("prop.json"));
}

/// An image folder's `intrinsics.json`.
pub fn intrinsics_json(data: &[u8]) {
    let _ = crate::capture::images::FolderInfo::parse(data, Path::new("intrinsics.json"));
}

/// A FEM scenario (TOML).
pub fn scenario_toml(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = crate::fem::Scenario::from_toml(text, "fuzz.toml");
    }
}

/// `build.toml` and its validation.
pub fn build_toml(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(c) = crate::stages::BuildConfig::from_toml_str(text, Path::new("build.toml")) {
            let _ = c.validate();
        }
    }
}
