//! The C boundary as a C or C++ program sees it: the committed header must match what cbindgen
//! generates from src/ffi (regenerate with `VRPROPS_BLESS=1 cargo test --test bindings`), and a
//! C program compiled against it and linked to the cdylib must pass.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn generate_header() -> String {
    let config =
        cbindgen::Config::from_file(root().join("cbindgen.toml")).expect("read cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_src(root().join("src/ffi/mod.rs"))
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header");
    let mut out = Vec::new();
    bindings.write(&mut out);
    String::from_utf8(out).unwrap()
}

#[test]
fn committed_header_is_up_to_date() {
    let generated = generate_header();
    let path = root().join("include/vrprops.h");
    if std::env::var_os("VRPROPS_BLESS").is_some() {
        std::fs::write(&path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        committed == generated,
        "include/vrprops.h is stale: regenerate it with `VRPROPS_BLESS=1 cargo test --test bindings` and commit it"
    );
}

/// The folder holding the cdylib built for this test run (target/<profile>/).
fn library_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).unwrap().to_path_buf()
}

#[test]
fn c_program_links_and_runs() {
    // `cargo test` builds the library as an rlib only; the cdylib comes from `cargo build --lib`
    // (scripts/test.sh runs it first). Refuse a missing or stale one rather than test old code.
    let lib = library_dir();
    let so = lib.join("libvrprops.so");
    let built = std::fs::metadata(&so)
        .and_then(|m| m.modified())
        .unwrap_or_else(|_| {
            panic!(
                "{} is missing: build it with `cargo build --lib` (scripts/test.sh does) and rerun",
                so.display()
            )
        });
    for entry in std::fs::read_dir(root().join("src/ffi")).unwrap().flatten() {
        let changed = entry.metadata().unwrap().modified().unwrap();
        assert!(
            changed <= built,
            "{} is older than {}: rebuild it with `cargo build --lib`",
            so.display(),
            entry.path().display()
        );
    }
    let out_dir = tempfile::tempdir().unwrap();
    let exe = out_dir.path().join("smoke");
    let status = Command::new("cc")
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"])
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("tests/c/smoke.c"))
        .arg("-L")
        .arg(&lib)
        .arg("-lvrprops")
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .status()
        .expect("run cc");
    assert!(status.success(), "compiling tests/c/smoke.c failed");
    let out = Command::new(&exe)
        .env("LD_LIBRARY_PATH", &lib)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprint!("{stdout}");
    assert!(stdout.contains("C smoke test passed"));
}

#[test]
fn header_compiles_as_cpp() {
    let status = Command::new("c++")
        .args([
            "-std=c++11",
            "-Wall",
            "-Werror",
            "-fsyntax-only",
            "-x",
            "c++",
        ])
        .arg(root().join("include/vrprops.h"))
        .status()
        .expect("run c++");
    assert!(status.success());
}

/// Compiles a C program in tests/c against the header and the cdylib, returning its path.
fn compile_c(name: &str, dir: &Path, extra: &[&str]) -> PathBuf {
    let lib = library_dir();
    let exe = dir.join(name);
    let status = Command::new("cc")
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-D_POSIX_C_SOURCE=199309L",
        ])
        .args(extra)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join(format!("tests/c/{name}.c")))
        .arg("-L")
        .arg(&lib)
        .arg("-lvrprops")
        .arg("-lm")
        .arg("-o")
        .arg(&exe)
        .status()
        .expect("run cc");
    assert!(status.success(), "compiling tests/c/{name}.c failed");
    exe
}

#[test]
fn c_tracker_program_tracks_the_synthetic_source() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = compile_c("tracker", tmp.path(), &[]);
    let args = common::tracker_program_args(tmp.path());
    let out = Command::new(&exe)
        .args(&args)
        .env("LD_LIBRARY_PATH", library_dir())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "tests/c/tracker.c failed");
    assert!(stdout.contains("C tracker test passed"));
}

/// tests/c/camera.c: two props (the sponge and Spot) tracked from one synthetic camera through
/// the C API, each near its own path's truth; the camera's rules.
#[test]
fn c_camera_program_tracks_two_props_from_one_camera() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = compile_c("camera", tmp.path(), &[]);
    let out = Command::new(&exe)
        .arg(root().join("tests/data/sponge.vrprop"))
        .arg(root().join("tests/data/spot.vrprop"))
        .args(["90", "10", "10"])
        .env("LD_LIBRARY_PATH", library_dir())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "tests/c/camera.c failed");
    assert!(stdout.contains("C camera test passed"));
}

/// examples/c/track_to_obj.cpp, a C++ program on the C API: it tracks the synthetic source and
/// writes the deformed, posed mesh of the last frame as OBJ, which must read back with the
/// prop's triangles, in front of the camera, near the true pose.
#[test]
fn cpp_example_writes_the_tracked_mesh_as_obj() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = tmp.path().join("track_to_obj");
    let status = Command::new("c++")
        .args(["-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic"])
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("examples/c/track_to_obj.cpp"))
        .arg("-L")
        .arg(library_dir())
        .arg("-lvrprops")
        .arg("-o")
        .arg(&exe)
        .status()
        .expect("run c++");
    assert!(
        status.success(),
        "compiling examples/c/track_to_obj.cpp failed"
    );
    let prop = root().join("tests/data/sponge.vrprop");
    let obj = tmp.path().join("frame.obj");
    let out = Command::new(&exe)
        .arg(&prop)
        .arg(&obj)
        .arg("20")
        .env("LD_LIBRARY_PATH", library_dir())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprint!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success() && stdout.contains("valid 1"),
        "the example failed"
    );
    let m = vrprops::mesh::load(&obj, &Default::default()).unwrap().mesh;
    let p = vrprops::prop::load(&prop).unwrap();
    assert_eq!(m.triangles.len(), p.mesh.triangles.len());
    // The mesh's centroid is where the truth puts the prop in frame 19.
    let centroid = m
        .positions
        .iter()
        .fold(vrprops::math::Vec3::zeros(), |a, b| a + b)
        / m.positions.len() as f32;
    let src = vrprops::capture::synthetic::SyntheticSource::new(
        &p.mesh,
        &p.dataset_config(),
        vrprops::capture::synthetic::SyntheticOptions {
            seed: 7,
            ..Default::default()
        },
    )
    .unwrap();
    use vrprops::capture::FrameSource;
    let gt = src.ground_truth(19).unwrap();
    let d = (centroid - gt.translation).norm();
    assert!(
        centroid.z > 0.2 && d < 0.02,
        "centroid {centroid:?}, truth {:?}",
        gt.translation
    );
}
