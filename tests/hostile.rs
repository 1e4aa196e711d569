//! Hostile files (issue 19): a mesh or a prop package is untrusted input that users download and
//! share. None of them may read outside its folder, block on a special file, or ask for
//! gigabytes before a check; each fails at once with a message that says why.

use base64::Engine;
use std::path::Path;
use std::time::{Duration, Instant};

/// A one-triangle glTF whose only buffer has `uri`.
fn gltf_with_buffer(uri: &str) -> String {
    serde_json::json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0
    })
    .to_string()
}

/// The error of loading `path`, which must come within a second.
fn fails_fast(path: &Path) -> String {
    let t0 = Instant::now();
    let e = vrprops::mesh::load(path, &Default::default())
        .err()
        .unwrap_or_else(|| panic!("{} loaded", path.display()))
        .to_string();
    assert!(
        t0.elapsed() < Duration::from_secs(1),
        "{}: {:?}",
        path.display(),
        t0.elapsed()
    );
    e
}

#[test]
fn gltf_buffers_outside_the_mesh_folder_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let inner = dir.path().join("prop");
    std::fs::create_dir(&inner).unwrap();
    // A real file one folder up: it exists, and still may not be read.
    std::fs::write(dir.path().join("outside.bin"), [0u8; 36]).unwrap();
    for uri in [
        "/dev/zero",
        "../outside.bin",
        "sub/../../outside.bin",
        "/etc/passwd",
    ] {
        let p = inner.join("evil.gltf");
        std::fs::write(&p, gltf_with_buffer(uri)).unwrap();
        let e = fails_fast(&p);
        assert!(e.contains("refused") && e.contains(uri), "{uri}: {e}");
    }
    // A device or a pipe beside the mesh: not a regular file, refused without reading.
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink("/dev/zero", inner.join("zero.bin")).unwrap();
        let p = inner.join("zero.gltf");
        std::fs::write(&p, gltf_with_buffer("zero.bin")).unwrap();
        let e = fails_fast(&p);
        assert!(e.contains("not a regular file"), "{e}");
    }
    // The same through the command line a user runs.
    let p = inner.join("evil.gltf");
    std::fs::write(&p, gltf_with_buffer("/dev/zero")).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vrprops"))
        .args(["info", p.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("refused"), "{err}");
}

#[test]
fn an_obj_material_library_that_is_a_fifo_fails_without_waiting() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("m.mtl");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if !made.is_ok_and(|s| s.success()) {
        eprintln!("SKIPPED: no mkfifo");
        return;
    }
    let obj = dir.path().join("a.obj");
    std::fs::write(&obj, "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = fails_fast(&obj);
    assert!(e.contains("not a regular file"), "{e}");
    std::fs::write(
        &obj,
        "mtllib ../m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    let e = fails_fast(&obj);
    assert!(e.contains("refused") && e.contains("line 1"), "{e}");
}

/// 30,000 vertices and 1,024 morph targets that all name one delta accessor: 370 MB of deltas
/// asked for by a 720 kB file.
#[test]
fn morph_targets_sharing_one_accessor_are_refused_before_allocating() {
    let n = 30_000usize;
    let mut bin = Vec::with_capacity(n * 24);
    for i in 0..n {
        for v in [i as f32 * 1e-5, (i % 3) as f32 * 1e-3, 0.0] {
            bin.extend_from_slice(&v.to_le_bytes());
        }
    }
    bin.extend(std::iter::repeat_n(0u8, n * 12));
    let data = base64::engine::general_purpose::STANDARD.encode(&bin);
    let targets: Vec<_> = (0..1024)
        .map(|_| serde_json::json!({"POSITION": 1}))
        .collect();
    let g = serde_json::json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": format!("data:application/octet-stream;base64,{data}"),
                     "byteLength": bin.len()}],
        "bufferViews": [{"buffer": 0, "byteLength": n * 12},
                        {"buffer": 0, "byteOffset": n * 12, "byteLength": n * 12}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": n, "type": "VEC3",
             "min": [0, 0, 0], "max": [0, 0, 0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "targets": targets}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0
    });
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("many.gltf");
    std::fs::write(&p, g.to_string()).unwrap();
    let e = fails_fast(&p);
    assert!(e.contains("1024 morph targets") && e.contains("MB"), "{e}");
}

fn err_of<T, E: std::fmt::Display>(r: Result<T, E>) -> String {
    match r {
        Ok(_) => panic!("loaded"),
        Err(e) => e.to_string(),
    }
}

/// A copy of the test prop whose prop.json names `model` and `network` as given.
fn prop_naming(model: &str, network: &str) -> tempfile::TempDir {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop");
    let dir = tempfile::tempdir().unwrap();
    for f in ["prop.json", "model.glb", "model.onnx"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    let p = dir.path().join("prop.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    v["model"] = model.into();
    v["network"] = network.into();
    std::fs::write(&p, v.to_string()).unwrap();
    dir
}

#[test]
fn a_prop_names_only_files_inside_its_package() {
    let ok = prop_naming("model.glb", "model.onnx");
    vrprops::prop::load(ok.path()).unwrap();
    for (model, network) in [
        ("../model.glb", "model.onnx"),
        ("model.glb", "../model.onnx"),
        ("/dev/zero", "model.onnx"),
        ("sub/model.glb", "model.onnx"),
        ("./model.glb", "model.onnx"),
    ] {
        let d = prop_naming(model, network);
        let t0 = Instant::now();
        let e = err_of(vrprops::prop::load(d.path()));
        assert!(t0.elapsed() < Duration::from_secs(1));
        assert!(
            e.contains("plain file name inside the package"),
            "{model} {network}: {e}"
        );
    }
    // A network that is not a regular file fails to load, at once.
    #[cfg(unix)]
    {
        let d = prop_naming("model.glb", "zero.onnx");
        std::os::unix::fs::symlink("/dev/zero", d.path().join("zero.onnx")).unwrap();
        let prop = vrprops::prop::load(d.path()).unwrap();
        let t0 = Instant::now();
        let e = err_of(vrprops::track::Predictor::load(
            &prop.network_path(),
            &Default::default(),
        ));
        assert!(t0.elapsed() < Duration::from_secs(1), "{e}");
    }
    // prop.json itself is read with a bound.
    let d = prop_naming("model.glb", "model.onnx");
    let big = d.path().join("prop.json");
    let f = std::fs::File::create(&big).unwrap();
    f.set_len(64 << 20).unwrap();
    let e = err_of(vrprops::prop::load(d.path()));
    assert!(e.contains("more than"), "{e}");
}

/// A training run to package: the test prop's network, its layout as `train.json`.
fn run_dir(root: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop");
    let run = root.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::copy(src.join("model.onnx"), run.join("model.onnx")).unwrap();
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("prop.json")).unwrap()).unwrap();
    let train = serde_json::json!({
        "layout": m["layout"],
        "config": {"net": {"input_size": m["input_size"]}, "preset": m["preset"]},
    });
    std::fs::write(run.join("train.json"), train.to_string()).unwrap();
    (src.join("model.glb"), run)
}

/// `vrprops package` killed at random moments, 20 times, over a package it already wrote
/// once with another name: after every kill the folder loads whole as the old or the new
/// package, or is absent, never mixed; the next run finishes and leaves no temporaries.
#[test]
fn killed_packaging_never_leaves_a_mixed_package() {
    let dir = tempfile::tempdir().unwrap();
    let (model, run) = run_dir(dir.path());
    let out = dir.path().join("p.vrprop");
    let package = |name: &str| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_vrprops"));
        c.args(["package", model.to_str().unwrap(), "--run"])
            .arg(&run)
            .args(["--name", name, "-o"])
            .arg(&out)
            .stderr(std::process::Stdio::null());
        c
    };
    assert!(package("first").status().unwrap().success());
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut finished = 0;
    for k in 0..20 {
        let mut child = package(if k % 2 == 0 { "second" } else { "first" })
            .spawn()
            .unwrap();
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        std::thread::sleep(Duration::from_millis(20 + rng % 900));
        let _ = child.kill();
        finished += usize::from(child.wait().unwrap().success());
        if out.exists() {
            let p = vrprops::prop::load(&out)
                .unwrap_or_else(|e| panic!("kill {k}: a package that does not load: {e}"));
            assert!(["first", "second"].contains(&p.manifest.name.as_str()));
        }
    }
    assert!(package("final").status().unwrap().success());
    assert_eq!(vrprops::prop::load(&out).unwrap().manifest.name, "final");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "temporaries left: {left:?}");
    eprintln!("{finished} of 20 runs finished before their kill");
}

/// A package whose network was replaced after packaging (or a half-copied one) is refused by
/// its recorded hash.
#[test]
fn a_package_whose_files_do_not_match_its_hashes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (model, run) = run_dir(dir.path());
    let out = dir.path().join("p.vrprop");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_vrprops"))
        .args(["package", model.to_str().unwrap(), "--run"])
        .arg(&run)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = vrprops::prop::load(&out).unwrap();
    assert!(p.manifest.sha256.is_some());
    let onnx = out.join("model.onnx");
    let mut b = std::fs::read(&onnx).unwrap();
    let last = b.len() - 1;
    b[last] ^= 1;
    std::fs::write(&onnx, b).unwrap();
    let e = err_of(vrprops::prop::load(&out));
    assert!(e.contains("model.onnx") && e.contains("sha256"), "{e}");
}

/// Elements without properties take no bytes: a header of thousands of them, each 2^24 long,
/// must not be a loop of 10^11 iterations.
#[test]
fn a_ply_of_elements_without_properties_fails_at_once() {
    let mut h = String::from("ply\nformat binary_little_endian 1.0\n");
    for i in 0..20_000 {
        h += &format!("element e{i} 16777216\n");
    }
    h += "element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    let mut bytes = h.into_bytes();
    bytes.extend([0u8; 36]);
    let t0 = Instant::now();
    let e = err_of(vrprops::mesh::read_ply_bytes(
        &bytes,
        Path::new("e.ply"),
        &vrprops::mesh::NoResources,
    ));
    assert!(t0.elapsed() < Duration::from_secs(1));
    assert!(e.contains("no properties"), "{e}");
}

/// 200,000 distinct `usemtl` names: a lookup by name, not a scan of the names so far (which
/// took 2 x 10^10 comparisons).
#[test]
fn an_obj_of_many_material_names_reads_in_linear_time() {
    let mut text = String::from("v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    for i in 0..200_000 {
        text += &format!("usemtl material_{i}\n");
    }
    text += "f 1 2 3\n";
    let t0 = Instant::now();
    let _ = vrprops::mesh::read_obj_bytes(
        text.as_bytes(),
        Path::new("m.obj"),
        &vrprops::mesh::NoResources,
    );
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
}
