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

/// The committed seed corpus of every fuzz target (fuzz/corpus/TARGET/seed-*), the crashes it
/// once found (tests/data/fuzz/TARGET/) and deterministic mutations of the seeds (byte flips,
/// insertions, deletions, truncations, splices; 3,000 per target): each through the fuzz
/// target's own entry point, in a bounded time. The short run CI makes of the fuzzers.
#[test]
fn every_fuzz_target_survives_its_corpus_and_mutations() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut total = 0usize;
    for (name, target) in vrprops::fuzzing::TARGETS {
        let mut seeds: Vec<Vec<u8>> = Vec::new();
        // The committed seeds (not the fuzzer's own finds) and every saved crash.
        for (dir, seeds_only) in [
            (root.join("fuzz/corpus").join(name), true),
            (root.join("tests/data/fuzz").join(name), false),
        ] {
            let seed = |p: &std::path::PathBuf| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("seed-"))
            };
            let mut files: Vec<_> = std::fs::read_dir(&dir)
                .into_iter()
                .flatten()
                .flatten()
                .map(|e| e.path())
                .filter(|p| !seeds_only || seed(p))
                .collect();
            files.sort();
            seeds.extend(files.iter().map(|p| std::fs::read(p).unwrap()));
        }
        assert!(
            !seeds.is_empty(),
            "{name}: no seed corpus (run fuzz/seed.sh)"
        );
        let t0 = std::time::Instant::now();
        let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ name.len() as u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let run = |input: &[u8]| {
            let r = std::panic::catch_unwind(|| target(input));
            assert!(r.is_ok(), "{name} panicked on {} bytes", input.len());
        };
        for s in &seeds {
            run(s);
        }
        for _ in 0..3000 {
            let mut m = seeds[(next() as usize) % seeds.len()].clone();
            for _ in 0..1 + next() % 4 {
                let at = if m.is_empty() {
                    0
                } else {
                    (next() as usize) % m.len()
                };
                match next() % 5 {
                    0 if !m.is_empty() => m[at] ^= 1 << (next() % 8),
                    1 => m.insert(at, next() as u8),
                    2 if !m.is_empty() => {
                        m.remove(at);
                    }
                    3 => m.truncate(at),
                    _ => {
                        let other = &seeds[(next() as usize) % seeds.len()];
                        if !other.is_empty() {
                            let from = (next() as usize) % other.len();
                            let n = (next() as usize % 64).min(other.len() - from);
                            let at = at.min(m.len());
                            m.splice(at..at, other[from..from + n].iter().copied());
                        }
                    }
                }
            }
            run(&m);
        }
        total += seeds.len() + 3000;
        eprintln!(
            "{name}: {} seeds + 3000 mutations in {:.1} s",
            seeds.len(),
            t0.elapsed().as_secs_f64()
        );
    }
    assert!(total > 9 * 3000);
}
