//! Replays inputs that once crashed a reader under the fuzzer (tests/data/fuzz/<reader>/), plus
//! truncations and byte flips of real files: every one must give a mesh or an error, never a panic.

mod common;

use std::path::Path;
use vrprops::mesh::{
    demo::DemoObject, read_gltf_bytes, read_obj_bytes, read_ply_bytes, write_glb_bytes,
    write_ply_bytes, Imported, MeshError, NoResources, PlyColour, PlyEncoding,
};

type Reader = fn(&[u8], &Path, &dyn vrprops::mesh::ResourceLoader) -> Result<Imported, MeshError>;

fn readers() -> [(&'static str, Reader); 3] {
    [
        ("obj", read_obj_bytes),
        ("ply", read_ply_bytes),
        ("gltf", read_gltf_bytes),
    ]
}

fn survive(name: &str, read: Reader, bytes: &[u8]) {
    let r = std::panic::catch_unwind(|| read(bytes, Path::new("fuzz.bin"), &NoResources));
    match r {
        Ok(Ok(m)) => m
            .mesh
            .validate()
            .unwrap_or_else(|e| panic!("{name}: an invalid mesh was returned: {e}")),
        Ok(Err(_)) => {}
        Err(_) => panic!("{name} reader panicked"),
    }
}

#[test]
fn saved_crashes_no_longer_crash() {
    let mut replayed = 0;
    for (name, read) in readers() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/fuzz")
            .join(name);
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            let bytes = std::fs::read(entry.path()).unwrap();
            survive(&format!("{name} {}", entry.path().display()), read, &bytes);
            replayed += 1;
        }
    }
    assert!(replayed > 0, "no saved fuzz inputs found");
}

#[test]
fn truncations_and_flips_of_real_files_never_panic() {
    let sponge = DemoObject::Box.mesh();
    let spot_head: Vec<u8> = std::fs::read(common::spot_obj())
        .unwrap()
        .into_iter()
        .take(6000)
        .collect();
    let inputs: [(&str, Reader, Vec<u8>); 4] = [
        ("obj", read_obj_bytes, spot_head),
        (
            "ply",
            read_ply_bytes,
            write_ply_bytes(
                &sponge,
                PlyEncoding::BinaryLittleEndian,
                PlyColour::Uchar,
                None,
            )
            .unwrap(),
        ),
        (
            "ply",
            read_ply_bytes,
            write_ply_bytes(&sponge, PlyEncoding::Ascii, PlyColour::Float, None).unwrap(),
        ),
        ("gltf", read_gltf_bytes, write_glb_bytes(&sponge).unwrap()),
    ];
    for (name, read, bytes) in inputs {
        let step = (bytes.len() / 300).max(1);
        for cut in (0..bytes.len()).step_by(step) {
            survive(name, read, &bytes[..cut]);
        }
        // Deterministic byte flips (xorshift), a few hundred per file.
        let mut s = 0x9E37_79B9_7F4A_7C15u64;
        for _ in 0..300 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let mut b = bytes.clone();
            let at = (s % b.len() as u64) as usize;
            b[at] ^= (s >> 32) as u8 | 1;
            survive(name, read, &b);
        }
    }
}
