//! Fuzzes the gltf reader: any input must give a mesh or an error, never a panic, and a mesh it
//! returns must satisfy the Mesh invariants.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use vrprops::mesh::{read_gltf_bytes, NoResources};

fuzz_target!(|data: &[u8]| {
    if let Ok(imported) = read_gltf_bytes(data, Path::new("fuzz.glb"), &NoResources) {
        imported.mesh.validate().expect("a returned mesh is valid");
    }
});
