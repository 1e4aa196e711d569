//! Fuzzes the obj reader: any input must give a mesh or an error, never a panic, and a mesh it
//! returns must satisfy the Mesh invariants.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use vrprops::mesh::{read_obj_bytes, NoResources};

fuzz_target!(|data: &[u8]| {
    if let Ok(imported) = read_obj_bytes(data, Path::new("fuzz.obj"), &NoResources) {
        imported.mesh.validate().expect("a returned mesh is valid");
    }
});
