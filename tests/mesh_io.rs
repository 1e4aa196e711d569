//! Mesh import and export on the real test meshes (Spot, Bob) and the demo objects: counts,
//! exact round trips through GLB and PLY, and every bad-input case giving a typed, located error.

mod common;

use common::*;
use std::path::Path;
use vrprops::math::Vec3;
use vrprops::mesh::{
    self, demo::DemoObject, read_gltf_bytes, read_obj_bytes, read_ply_bytes, write_glb_bytes,
    write_ply_bytes, ImportOptions, Location, Mesh, MeshError, MeshReport, MorphTarget,
    NoResources, PlyColour, PlyEncoding, Problem,
};

fn load(p: &Path) -> Mesh {
    mesh::load(p, &ImportOptions::default())
        .unwrap_or_else(|e| panic!("{e}"))
        .mesh
}

fn spot() -> Mesh {
    let opts = ImportOptions {
        texture: Some(spot_texture()),
        ..Default::default()
    };
    mesh::load(&spot_obj(), &opts).unwrap().mesh
}

/// Adds two morph targets with distinct, non-trivial deltas (a bend and a squash).
fn with_targets(mut m: Mesh) -> Mesh {
    let b = m.bounding_box().unwrap();
    let d = b.diagonal();
    let bend: Vec<Vec3> = m
        .positions
        .iter()
        .map(|p| Vec3::new(0.0, 0.05 * d * ((p.x - b.min.x) / d).powi(2), 0.0))
        .collect();
    let squash: Vec<Vec3> = m
        .positions
        .iter()
        .map(|p| {
            Vec3::new(
                0.1 * (p.x - b.centre().x),
                -0.2 * (p.y - b.centre().y),
                0.0137 * p.z,
            )
        })
        .collect();
    m.morph_targets = vec![
        MorphTarget {
            name: "pc1+".into(),
            deltas: bend,
        },
        MorphTarget {
            name: "pc1-".into(),
            deltas: squash,
        },
    ];
    m
}

fn glb_round_trip(m: &Mesh) -> Mesh {
    let bytes = write_glb_bytes(m).unwrap();
    read_gltf_bytes(&bytes, Path::new("mem.glb"), &NoResources)
        .unwrap_or_else(|e| panic!("{e}"))
        .mesh
}

#[test]
fn spot_and_bob_have_the_published_counts() {
    let s = spot();
    assert_eq!((s.positions.len(), s.triangles.len()), (2930, 5856));
    assert!(s.uvs.is_some() && s.texture.is_some());
    let b = load(&bob_obj());
    assert_eq!((b.positions.len(), b.triangles.len()), (5344, 10688));
    let tex = b.texture.as_ref().expect("bob's MTL names a texture");
    assert_eq!((tex.image.width(), tex.image.height()), (2048, 2048));
    assert!(b.normals.is_some());
    for m in [&s, &b] {
        let r = MeshReport::of(m);
        assert!(
            r.topology.watertight && r.topology.edge_manifold && r.topology.consistently_oriented
        );
        assert_eq!(
            (
                r.topology.boundary_loops,
                r.topology.degenerate_triangles,
                r.topology.components
            ),
            (0, 0, 1)
        );
    }
}

#[test]
fn obj_to_glb_to_mesh_is_exact() {
    for m in [
        with_targets(spot()),
        with_targets(load(&bob_obj())),
        DemoObject::Box.mesh(),
        with_targets(DemoObject::Sponge.mesh()),
    ] {
        let back = glb_round_trip(&m);
        assert_eq!(back.positions, m.positions);
        assert_eq!(back.vertex_position, m.vertex_position);
        assert_eq!(back.triangles, m.triangles);
        assert_eq!(back.uvs, m.uvs);
        assert_eq!(back.normals, m.normals);
        assert_eq!(back.colours, m.colours);
        assert_eq!(back.texture, m.texture);
        assert_eq!(back.morph_targets, m.morph_targets);
        assert_eq!(back, m);
    }
}

#[test]
fn glb_files_round_trip_through_disk_and_colour_lookup_agrees() {
    let dir = tempfile::tempdir().unwrap();
    let b = load(&bob_obj());
    let p = dir.path().join("bob.glb");
    mesh::save(&b, &p).unwrap();
    let back = load(&p);
    assert_eq!(back, b);
    // Texture colour at a vertex: bob is mostly yellow.
    let c = back.colour_at_vertex(0).unwrap();
    assert!(c.iter().all(|x| (0.0..=1.0).contains(x)));
    assert_eq!(back.position_colours().unwrap().len(), b.positions.len());
}

#[test]
fn ply_round_trips_in_every_encoding() {
    let sponge = DemoObject::Sponge.mesh();
    let s = spot();
    for enc in [
        PlyEncoding::Ascii,
        PlyEncoding::BinaryLittleEndian,
        PlyEncoding::BinaryBigEndian,
    ] {
        for colour in [PlyColour::Uchar, PlyColour::Float] {
            let bytes = write_ply_bytes(&sponge, enc, colour, None).unwrap();
            let back = read_ply_bytes(&bytes, Path::new("mem.ply"), &NoResources)
                .unwrap_or_else(|e| panic!("{enc:?}: {e}"))
                .mesh;
            assert_eq!(back, sponge, "{enc:?} {colour:?}");
        }
        let mut no_tex = s.clone();
        no_tex.texture = None;
        let bytes = write_ply_bytes(&no_tex, enc, PlyColour::Uchar, None).unwrap();
        let back = read_ply_bytes(&bytes, Path::new("mem.ply"), &NoResources)
            .unwrap()
            .mesh;
        assert_eq!(back, no_tex, "{enc:?} uvs");
    }
    // With the texture file beside it, through the file system.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("spot.ply");
    mesh::write_ply(&s, &p, PlyEncoding::BinaryBigEndian, PlyColour::Uchar).unwrap();
    assert!(dir.path().join("spot_texture.png").is_file());
    assert_eq!(load(&p), s);
}

#[test]
fn scanner_style_ply_with_per_face_texcoords_and_extra_elements() {
    let src = "ply\nformat ascii 1.0\ncomment made by a scanner\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nproperty float confidence\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\nelement face 2\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\nelement edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n0 0 0 0.9 255 0 0 255\n1 0 0 0.9 0 255 0 255\n1 1 0 0.9 0 0 255 255\n0 1 0 0.9 1 2 3 255\n3 0 1 2 6 0 0 1 0 1 1\n3 0 2 3 6 0.5 0.5 1 1 0 1\n0 1\n";
    let m = read_ply_bytes(src.as_bytes(), Path::new("scan.ply"), &NoResources)
        .unwrap()
        .mesh;
    assert_eq!(m.positions.len(), 4);
    assert_eq!(
        m.render_vertex_count(),
        5,
        "vertex 0 has two texcoords, vertex 2 one"
    );
    assert_eq!(m.uvs.as_ref().unwrap()[0], [0.0, 1.0]);
    assert_eq!(m.colours.as_ref().unwrap()[0], [1.0, 0.0, 0.0]);
}

#[test]
fn import_options_scale_recentre_and_warn() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("mm.ply");
    let mut big = DemoObject::Box.mesh();
    big.scale(1000.0);
    big.translate(Vec3::new(500.0, 0.0, 0.0));
    mesh::save(&big, &p).unwrap();
    let plain = mesh::load(&p, &ImportOptions::default()).unwrap();
    assert!(
        plain.warnings.iter().any(|w| w.contains("--scale 0.001")),
        "{:?}",
        plain.warnings
    );
    let fixed = mesh::load(
        &p,
        &ImportOptions {
            scale: 0.001,
            recentre: true,
            texture: None,
        },
    )
    .unwrap();
    assert!(fixed.warnings.is_empty(), "{:?}", fixed.warnings);
    let b = fixed.mesh.bounding_box().unwrap();
    assert!(b.centre().norm() < 1e-6 && (b.size() - DemoObject::Box.size()).norm() < 1e-5);
    let bad = mesh::load(
        &p,
        &ImportOptions {
            scale: -1.0,
            ..Default::default()
        },
    );
    assert!(bad.is_err());
}

// ---------------------------------------------------------------- bad input

fn obj_err(src: &[u8]) -> MeshError {
    read_obj_bytes(src, Path::new("bad.obj"), &NoResources).unwrap_err()
}
fn ply_err(src: &[u8]) -> MeshError {
    read_ply_bytes(src, Path::new("bad.ply"), &NoResources).unwrap_err()
}
fn glb_err(src: &[u8]) -> MeshError {
    read_gltf_bytes(src, Path::new("bad.glb"), &NoResources).unwrap_err()
}
fn check(e: MeshError, problem: Problem, location: Option<Location>) {
    assert_eq!(e.problem(), Some(problem), "{e}");
    if let Some(l) = location {
        assert_eq!(e.location(), Some(l), "{e}");
    }
    let msg = e.to_string();
    assert!(msg.contains("bad."), "the message names the file: {msg}");
}

#[test]
fn bad_obj_input() {
    let spot_bytes = std::fs::read(spot_obj()).unwrap();
    let e = obj_err(&spot_bytes[..spot_bytes.len() / 3]);
    assert!(
        matches!(e, MeshError::NoFaces { .. }),
        "truncated before the faces: {e}"
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2"),
        Problem::Syntax,
        Some(Location::Line(4)),
    );
    check(
        obj_err(b"\x89PNG\r\n\x1a\n\0\0"),
        Problem::NotUtf8,
        Some(Location::Line(1)),
    );
    check(
        obj_err(b"v 0 0 0\nvt 0.5 \xff\n"),
        Problem::NotUtf8,
        Some(Location::Line(2)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 NaN 0\n"),
        Problem::NonFinite,
        Some(Location::Line(2)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 inf\n"),
        Problem::NonFinite,
        Some(Location::Line(2)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 1e39\n"),
        Problem::NonFinite,
        Some(Location::Line(2)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n"),
        Problem::IndexOutOfRange,
        Some(Location::Line(4)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -9\n"),
        Problem::IndexOutOfRange,
        Some(Location::Line(4)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n"),
        Problem::IndexOutOfRange,
        Some(Location::Line(5)),
    );
    check(
        obj_err(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n"),
        Problem::Syntax,
        Some(Location::Line(4)),
    );
    check(
        obj_err(b"v 0 0\n"),
        Problem::Syntax,
        Some(Location::Line(1)),
    );
    assert!(matches!(
        obj_err(b"# nothing\nv 0 0 0\n"),
        MeshError::NoFaces { .. }
    ));
    // Missing texture named by an MTL, through the file system.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("m.mtl"),
        "newmtl a\nKd 1 1 1\n\nmap_Kd -s 1 1 1 gone.png\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("bad.obj"),
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nusemtl a\nf 1/1 2/1 3/1\n",
    )
    .unwrap();
    let e = mesh::load(&dir.path().join("bad.obj"), &ImportOptions::default()).unwrap_err();
    match &e {
        MeshError::MissingFile {
            path,
            location,
            missing,
            ..
        } => {
            assert!(
                path.ends_with("m.mtl") && missing.ends_with("gone.png"),
                "{e}"
            );
            assert_eq!(*location, Location::Line(4));
        }
        other => panic!("expected a missing texture, got {other}"),
    }
}

fn sponge_ply(enc: PlyEncoding) -> Vec<u8> {
    write_ply_bytes(&DemoObject::Sponge.mesh(), enc, PlyColour::Uchar, None).unwrap()
}

fn header_len(b: &[u8]) -> usize {
    let pos = b.windows(11).position(|w| w == b"end_header\n").unwrap();
    pos + 11
}

#[test]
fn bad_ply_input() {
    let bin = sponge_ply(PlyEncoding::BinaryLittleEndian);
    let h = header_len(&bin);
    // Truncated body: located at the record that runs past the end.
    let e = ply_err(&bin[..bin.len() - 100]);
    assert!(
        matches!(e.location(), Some(Location::Offset(o)) if o as usize > bin.len() - h - 200),
        "{e}"
    );
    check(e, Problem::Truncated, None);
    // Truncated inside the vertices: the face count can no longer fit.
    check(ply_err(&bin[..h + 1000]), Problem::TooLarge, None);
    // Truncated inside the faces after the count check passed: a located truncation.
    let mut cut = bin.clone();
    cut.truncate(bin.len() - 3);
    let e = ply_err(&cut);
    assert!(
        matches!(
            e.problem(),
            Some(Problem::Truncated) | Some(Problem::TooLarge)
        ),
        "{e}"
    );
    check(ply_err(&bin[..h - 5]), Problem::Truncated, None);
    check(
        ply_err(b"plx\nformat ascii 1.0\n"),
        Problem::BadMagic,
        Some(Location::Offset(0)),
    );
    check(
        ply_err(b"ply\nformat ascii 1.0\ncomment \xfe\xff\nend_header\n"),
        Problem::NotUtf8,
        Some(Location::Line(3)),
    );
    // NaN coordinate in binary: located by byte offset (vertex 1's record).
    let mut nan = bin.clone();
    let stride = 3 * 4 + 3 * 4 + 3 + 4; // xyz, normal, rgb, vrp_position
    nan[h + stride + 4..h + stride + 8].copy_from_slice(&f32::NAN.to_le_bytes());
    check(
        ply_err(&nan),
        Problem::NonFinite,
        Some(Location::Offset((stride) as u64)),
    );
    // NaN in ASCII: located by line.
    let ascii = String::from_utf8(sponge_ply(PlyEncoding::Ascii)).unwrap();
    let mut lines: Vec<String> = ascii.lines().map(String::from).collect();
    let first_data = lines.iter().position(|l| l == "end_header").unwrap() + 1;
    let mut toks: Vec<String> = lines[first_data + 2].split(' ').map(String::from).collect();
    toks[1] = "nan".into();
    lines[first_data + 2] = toks.join(" ");
    check(
        ply_err(lines.join("\n").as_bytes()),
        Problem::NonFinite,
        Some(Location::Line(first_data + 3)),
    );
    let face_line = "3 0 1 99999";
    let src = format!("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n{face_line}\n");
    check(
        ply_err(src.as_bytes()),
        Problem::IndexOutOfRange,
        Some(Location::Line(13)),
    );
    let src = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n";
    assert!(matches!(ply_err(src.as_bytes()), MeshError::NoFaces { .. }));
    let src = "ply\nformat binary_little_endian 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nend_header\n";
    check(
        ply_err(src.as_bytes()),
        Problem::TooLarge,
        Some(Location::Line(3)),
    );
    // A list length larger than the remaining bytes.
    let mut src = b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uint int vertex_indices\nend_header\n".to_vec();
    src.extend_from_slice(&[0u8; 36]);
    src.extend_from_slice(&0xFFFF_FFF0u32.to_be_bytes());
    check(
        ply_err(&src),
        Problem::Truncated,
        Some(Location::Offset(36)),
    );
    // Missing texture file.
    let dir = tempfile::tempdir().unwrap();
    let with_tex = b"ply\nformat ascii 1.0\ncomment TextureFile nothere.png\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float s\nproperty float t\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n";
    std::fs::write(dir.path().join("bad.ply"), with_tex).unwrap();
    let e = mesh::load(&dir.path().join("bad.ply"), &ImportOptions::default()).unwrap_err();
    assert!(
        matches!(&e, MeshError::MissingFile { location: Location::Line(3), missing, .. } if missing.ends_with("nothere.png")),
        "{e}"
    );
}

/// Splits a GLB into its JSON and binary chunk.
fn glb_parts(b: &[u8]) -> (serde_json::Value, Vec<u8>) {
    let jl = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    let json = serde_json::from_slice(&b[20..20 + jl]).unwrap();
    let bin = b[20 + jl + 8..].to_vec();
    (json, bin)
}

fn glb_join(json: &serde_json::Value, bin: &[u8]) -> Vec<u8> {
    let mut js = serde_json::to_vec(json).unwrap();
    while js.len() % 4 != 0 {
        js.push(b' ');
    }
    let mut out = b"glTF".to_vec();
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&((28 + js.len() + bin.len()) as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(bin);
    out
}

#[test]
fn bad_gltf_input() {
    let good = write_glb_bytes(&with_targets(DemoObject::Box.mesh())).unwrap();
    let (json, bin) = glb_parts(&good);
    assert!(read_gltf_bytes(&glb_join(&json, &bin), Path::new("ok.glb"), &NoResources).is_ok());
    check(glb_err(&good[..good.len() / 2]), Problem::Truncated, None);
    check(
        glb_err(b"GLTF\x02\0\0\0"),
        Problem::BadMagic,
        Some(Location::Offset(0)),
    );
    let e = read_gltf_bytes(
        b"{\"asset\":{\"version\":\"2.0\"},\"x\":\"\xff\"}",
        Path::new("bad.gltf"),
        &NoResources,
    )
    .unwrap_err();
    check(e, Problem::NotUtf8, Some(Location::Line(1)));
    // NaN position: located at its byte offset in the file.
    let mut nan = good.clone();
    let jl = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let bin_start = 20 + jl + 8;
    let pos_view = json["accessors"][json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
        .as_u64()
        .unwrap() as usize]["bufferView"]
        .as_u64()
        .unwrap() as usize;
    let off = bin_start
        + json["bufferViews"][pos_view]["byteOffset"]
            .as_u64()
            .unwrap() as usize
        + 12 * 5;
    nan[off..off + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    check(
        glb_err(&nan),
        Problem::NonFinite,
        Some(Location::Offset(off as u64)),
    );
    // Index out of range.
    let mut bad = bin.clone();
    let ind_view = json["accessors"][json["meshes"][0]["primitives"][0]["indices"]
        .as_u64()
        .unwrap() as usize]["bufferView"]
        .as_u64()
        .unwrap() as usize;
    let ioff = json["bufferViews"][ind_view]["byteOffset"]
        .as_u64()
        .unwrap() as usize;
    bad[ioff + 8..ioff + 12].copy_from_slice(&1_000_000u32.to_le_bytes());
    check(
        glb_err(&glb_join(&json, &bad)),
        Problem::IndexOutOfRange,
        None,
    );
    // No triangles: the only primitive is points.
    let mut pts = json.clone();
    pts["meshes"][0]["primitives"][0]["mode"] = 0.into();
    assert!(matches!(
        glb_err(&glb_join(&pts, &bin)),
        MeshError::NoFaces { .. }
    ));
    // Accessor count larger than its buffer view, and an absurd one.
    for count in [1_000_000u64, 4_000_000_000] {
        let mut big = json.clone();
        let a = json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
            .as_u64()
            .unwrap() as usize;
        big["accessors"][a]["count"] = count.into();
        check(glb_err(&glb_join(&big, &bin)), Problem::TooLarge, None);
    }
    // Buffer declared larger than the binary chunk.
    let mut short = json.clone();
    short["buffers"][0]["byteLength"] = (bin.len() as u64 + 4096).into();
    check(glb_err(&glb_join(&short, &bin)), Problem::Truncated, None);
    // Missing external texture.
    let dir = tempfile::tempdir().unwrap();
    let mut ext = glb_parts(&write_glb_bytes(&spot()).unwrap()).0;
    ext["images"][0] = serde_json::json!({"uri": "missing%20tex.png"});
    let (_, sbin) = glb_parts(&write_glb_bytes(&spot()).unwrap());
    std::fs::write(dir.path().join("bad.glb"), glb_join(&ext, &sbin)).unwrap();
    let e = mesh::load(&dir.path().join("bad.glb"), &ImportOptions::default()).unwrap_err();
    assert!(
        matches!(&e, MeshError::MissingFile { missing, .. } if missing.ends_with("missing tex.png")),
        "{e}"
    );
    // Accessor with a stride smaller than its elements (would make the gltf crate panic).
    let mut stride = json.clone();
    stride["bufferViews"][pos_view]["byteStride"] = 4.into();
    check(
        glb_err(&glb_join(&stride, &bin)),
        Problem::Inconsistent,
        None,
    );
}

#[test]
fn unsupported_extensions_are_named() {
    let e = mesh::load(Path::new("thing.stl"), &ImportOptions::default()).unwrap_err();
    assert!(matches!(e, MeshError::UnsupportedFormat { .. }));
    assert!(e.to_string().contains(".obj, .ply, .gltf or .glb"));
    let e = mesh::load(Path::new("/nonexistent/x.obj"), &ImportOptions::default()).unwrap_err();
    assert!(matches!(e, MeshError::Io { .. }));
}
