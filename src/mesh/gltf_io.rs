//! glTF 2.0 reader (`.gltf` and `.glb`, via the `gltf` crate) and GLB writer.
//!
//! Reads POSITION, NORMAL, TEXCOORD_n (the base-colour texture's set), COLOR_0, indices, the
//! base-colour texture (embedded, data URI or file) and morph-target POSITION deltas named by
//! `mesh.extras.targetNames`, over all triangle primitives of the default scene's nodes (node
//! transforms applied). Every accessor is checked against its buffer before the `gltf` crate reads
//! it, so a malformed file gives an error, never a panic.
//!
//! Positions: render vertices are welded back to positions through the `_VRP_POSITION_INDEX`
//! attribute that the writer adds (FLOAT scalar, exact to 2^24), or, in files from other tools, by
//! identical position and morph deltas, in first-occurrence order.
//!
//! Written: one mesh, one primitive, u32 indices, COLOR_0 as linear float RGB, the texture as PNG
//! inside the binary chunk, morph targets with `extras.targetNames` (read by glTFast, Blender and
//! three.js), a material with metallic 0 and roughness 1.

use super::{
    decode_texture, linear_to_srgb, resolve_relative, srgb_to_linear, write_atomic, Imported,
    Location, Mesh, MeshError, MorphTarget, Problem, ResourceLoader, Texture, MAX_MORPH_BYTES,
    MAX_MORPH_TARGETS, MAX_TRIANGLES, MAX_VERTICES,
};
use crate::math::{Mat3, Mat4, Vec3};
use base64::Engine as _;
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::Semantic;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::Path;

const POSITION_INDEX: &str = "VRP_POSITION_INDEX";

struct Ctx<'a> {
    path: &'a Path,
    buffers: Vec<Vec<u8>>,
    /// File offset of buffer 0's first byte when it is a GLB binary chunk.
    bin_offset: Option<u64>,
}

impl Ctx<'_> {
    fn err(&self, problem: Problem, message: impl Into<String>) -> MeshError {
        MeshError::format(self.path, Location::File, problem, message)
    }

    /// Checks that `acc` is dense, of an allowed type, and lies inside its buffer; returns its count.
    fn check(
        &self,
        acc: &gltf::Accessor,
        what: &str,
        types: &[DataType],
        dims: &[Dimensions],
    ) -> Result<usize, MeshError> {
        let i = acc.index();
        if acc.sparse().is_some() {
            return Err(self.err(
                Problem::Unsupported,
                format!("accessor {i} ({what}) is sparse; re-export without sparse accessors"),
            ));
        }
        if !types.contains(&acc.data_type()) || !dims.contains(&acc.dimensions()) {
            return Err(self.err(
                Problem::Unsupported,
                format!(
                    "accessor {i} ({what}) is {:?} {:?}, which is not allowed there",
                    acc.data_type(),
                    acc.dimensions()
                ),
            ));
        }
        let count = acc.count();
        if count == 0 || count > MAX_TRIANGLES * 3 {
            return Err(self.err(
                Problem::TooLarge,
                format!("accessor {i} ({what}) has count {count}"),
            ));
        }
        let Some(view) = acc.view() else {
            return Err(self.err(
                Problem::Unsupported,
                format!("accessor {i} ({what}) has no bufferView"),
            ));
        };
        let elem = acc.size() as u64;
        let stride = view.stride().map_or(elem, |s| s as u64);
        if stride < elem {
            return Err(self.err(Problem::Inconsistent, format!("bufferView {} has byteStride {stride}, smaller than the {elem}-byte elements of accessor {i}", view.index())));
        }
        let need = acc.offset() as u64 + stride * (count as u64 - 1) + elem;
        if need > view.length() as u64 {
            return Err(self.err(
                Problem::TooLarge,
                format!(
                    "accessor {i} ({what}) needs {need} bytes but bufferView {} holds {}",
                    view.index(),
                    view.length()
                ),
            ));
        }
        let buf_len = self.buffers[view.buffer().index()].len() as u64;
        if view.offset() as u64 + view.length() as u64 > buf_len {
            return Err(self.err(
                Problem::Truncated,
                format!(
                    "bufferView {} ends at byte {} of buffer {}, which holds {buf_len}",
                    view.index(),
                    view.offset() + view.length(),
                    view.buffer().index()
                ),
            ));
        }
        Ok(count)
    }

    /// Where element `k` of `acc` lies, for messages.
    fn element_location(&self, acc: &gltf::Accessor, k: usize) -> Location {
        let (Some(view), Some(bin)) = (acc.view(), self.bin_offset) else {
            return Location::File;
        };
        if view.buffer().index() != 0 {
            return Location::File;
        }
        let stride = view.stride().unwrap_or(acc.size()) as u64;
        Location::Offset(bin + view.offset() as u64 + acc.offset() as u64 + stride * k as u64)
    }

    fn check_finite(
        &self,
        acc: &gltf::Accessor,
        what: &str,
        values: &[[f32; 3]],
    ) -> Result<(), MeshError> {
        if let Some(k) = values.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(MeshError::format(
                self.path,
                self.element_location(acc, k),
                Problem::NonFinite,
                format!("{what} {k} (accessor {}) is not finite", acc.index()),
            ));
        }
        Ok(())
    }
}

fn map_gltf_error(e: gltf::Error, path: &Path) -> MeshError {
    use gltf::binary::Error as B;
    match e {
        gltf::Error::Deserialize(j) => MeshError::format(
            path,
            Location::Line(j.line()),
            if j.is_eof() {
                Problem::Truncated
            } else {
                Problem::Syntax
            },
            format!("invalid glTF JSON at column {}: {j}", j.column()),
        ),
        gltf::Error::Binary(b) => {
            let (problem, msg) = match &b {
                B::Magic(m) => (Problem::BadMagic, format!("not a GLB file (magic {m:?})")),
                B::Length { .. } | B::ChunkLength { .. } => {
                    (Problem::Truncated, format!("GLB is truncated: {b}"))
                }
                B::Version(v) => (
                    Problem::Unsupported,
                    format!("GLB version {v} is not supported (only 2)"),
                ),
                _ => (Problem::Syntax, format!("malformed GLB: {b}")),
            };
            MeshError::format(path, Location::Offset(0), problem, msg)
        }
        gltf::Error::Validation(errs) => {
            let list: Vec<String> = errs
                .iter()
                .take(5)
                .map(|(p, e)| format!("{p}: {e}"))
                .collect();
            MeshError::format(
                path,
                Location::File,
                Problem::Inconsistent,
                format!("invalid glTF: {}", list.join("; ")),
            )
        }
        other => MeshError::format(
            path,
            Location::File,
            Problem::Syntax,
            format!("cannot read glTF: {other}"),
        ),
    }
}

/// A GLB header whose total length is under its own 12 bytes makes gltf 1.4.1 subtract with
/// overflow (a panic where overflow checks are on): refused here first.
fn check_glb_header(bytes: &[u8], path: &Path) -> Result<(), MeshError> {
    let Some(head) = bytes.get(..12).filter(|h| h.starts_with(b"glTF")) else {
        return Ok(());
    };
    let length = u32::from_le_bytes([head[8], head[9], head[10], head[11]]) as usize;
    if length < 12 || length > bytes.len() {
        return Err(MeshError::format(
            path,
            Location::Offset(8),
            Problem::Truncated,
            format!(
                "the GLB header gives a total length of {length} bytes; the file has {}",
                bytes.len()
            ),
        ));
    }
    Ok(())
}

/// `gltf::Gltf::from_slice`, minus a panic: gltf-json 1.4.1's primitive validation hook indexes
/// `accessors[POSITION]` before checking the index, so out-of-range attribute indices are
/// rejected here first, then the crate's full validation runs.
fn parse_validated(bytes: &[u8], path: &Path) -> Result<gltf::Gltf, MeshError> {
    check_glb_header(bytes, path)?;
    let raw =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| map_gltf_error(e, path))?;
    let root = raw.document.into_json();
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            for (semantic, index) in &prim.attributes {
                if index.value() >= accessors {
                    return Err(MeshError::format(
                        path,
                        Location::File,
                        Problem::IndexOutOfRange,
                        format!(
                            "meshes[{m}].primitives[{p}].attributes.{semantic:?} refers to accessor {}, but there are {accessors}",
                            index.value()
                        ),
                    ));
                }
            }
        }
    }
    let document = gltf::Document::from_json(root).map_err(|e| map_gltf_error(e, path))?;
    Ok(gltf::Gltf {
        document,
        blob: raw.blob,
    })
}

fn decode_data_uri(uri: &str) -> Option<Vec<u8>> {
    let rest = uri.strip_prefix("data:")?;
    let (meta, data) = rest.split_once(',')?;
    if !meta.ends_with(";base64") {
        return None;
    }
    base64::engine::general_purpose::STANDARD.decode(data).ok()
}

fn percent_decode(s: &str) -> String {
    fn hex(c: u8) -> Option<u8> {
        (c as char).to_digit(16).map(|d| d as u8)
    }
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push(h * 16 + l);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn load_uri(
    uri: &str,
    path: &Path,
    loader: &dyn ResourceLoader,
    what: &str,
) -> Result<Vec<u8>, MeshError> {
    if uri.starts_with("data:") {
        return decode_data_uri(uri).ok_or_else(|| {
            MeshError::format(
                path,
                Location::File,
                Problem::Syntax,
                format!("{what}: malformed base64 data URI"),
            )
        });
    }
    let file = resolve_relative(path, &percent_decode(uri)).map_err(|m| {
        MeshError::format(
            path,
            Location::File,
            Problem::Unsupported,
            format!("{what} uri {m}"),
        )
    })?;
    loader.load(&file).map_err(|source| MeshError::MissingFile {
        path: path.to_path_buf(),
        location: Location::File,
        missing: file,
        source,
    })
}

struct RawVertex {
    position: [f32; 3],
    index: Option<u32>,
}

/// Parses a glTF or GLB file held in `bytes`; `path` names it in messages and anchors relative
/// buffer and image URIs, which `loader` opens.
pub fn read_gltf_bytes(
    bytes: &[u8],
    path: &Path,
    loader: &dyn ResourceLoader,
) -> Result<Imported, MeshError> {
    let is_glb = bytes.starts_with(b"glTF");
    if !is_glb && bytes.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(MeshError::format(
            path,
            Location::Offset(0),
            Problem::BadMagic,
            "neither GLB (magic 'glTF') nor glTF JSON (starts with '{')",
        ));
    }
    if !is_glb && std::str::from_utf8(bytes).is_err() {
        let e = std::str::from_utf8(bytes)
            .err()
            .map_or(0, |e| e.valid_up_to());
        let line = bytes[..e].iter().filter(|&&b| b == b'\n').count() + 1;
        return Err(MeshError::format(
            path,
            Location::Line(line),
            Problem::NotUtf8,
            "glTF JSON is not UTF-8",
        ));
    }
    let mut gltf = parse_validated(bytes, path)?;
    let bin_offset = if is_glb && bytes.len() >= 20 {
        let json_len = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as u64;
        Some(20 + json_len + 8)
    } else {
        None
    };
    let mut warnings = Vec::new();
    let doc = &gltf.document;
    let mut buffers = Vec::new();
    for b in doc.buffers() {
        let data = match b.source() {
            gltf::buffer::Source::Bin => gltf.blob.take().ok_or_else(|| {
                MeshError::format(
                    path,
                    Location::File,
                    Problem::Inconsistent,
                    format!(
                        "buffer {} refers to the GLB binary chunk, which is missing",
                        b.index()
                    ),
                )
            })?,
            gltf::buffer::Source::Uri(uri) => {
                load_uri(uri, path, loader, &format!("buffer {}", b.index()))?
            }
        };
        if data.len() < b.length() {
            return Err(MeshError::format(
                path,
                Location::File,
                Problem::Truncated,
                format!(
                    "buffer {} holds {} bytes but declares {}",
                    b.index(),
                    data.len(),
                    b.length()
                ),
            ));
        }
        buffers.push(data);
    }
    let ctx = Ctx {
        path,
        buffers,
        bin_offset,
    };

    // Meshes and their world transforms, from the default scene (or every mesh if no scene).
    let mut instances: Vec<(gltf::Mesh, Mat4)> = Vec::new();
    let scene = doc.default_scene().or_else(|| doc.scenes().next());
    match scene {
        Some(scene) => {
            let mut stack: Vec<(gltf::Node, Mat4, usize)> =
                scene.nodes().map(|n| (n, Mat4::identity(), 0)).collect();
            let mut visited = 0usize;
            while let Some((node, parent, depth)) = stack.pop() {
                visited += 1;
                if depth > 64 || visited > 100_000 {
                    return Err(ctx.err(
                        Problem::Inconsistent,
                        "the node hierarchy is too deep or cyclic",
                    ));
                }
                let world = parent * Mat4::from(node.transform().matrix());
                if let Some(m) = node.mesh() {
                    instances.push((m, world));
                }
                for c in node.children() {
                    stack.push((c, world, depth + 1));
                }
            }
            instances.reverse();
        }
        None => instances.extend(doc.meshes().map(|m| (m, Mat4::identity()))),
    }

    let mut raw: Vec<RawVertex> = Vec::new();
    let mut deltas: Vec<Vec<[f32; 3]>> = Vec::new(); // per target, per render vertex
    let mut target_names: Option<Vec<String>> = None;
    let mut normals: Vec<Vec3> = Vec::new();
    let mut uvs: Vec<[f32; 2]> = Vec::new();
    let mut colours: Vec<[f32; 3]> = Vec::new();
    let (mut all_normals, mut all_uvs, mut all_colours, mut all_index) = (true, true, true, true);
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut image_index: Option<usize> = None;
    let mut index_base = 0u32;
    let mut skipped = 0usize;
    for (mesh, world) in &instances {
        let names: Option<Vec<String>> = mesh
            .extras()
            .as_ref()
            .and_then(|x| serde_json::from_str::<Value>(x.get()).ok())
            .and_then(|v| {
                v.get("targetNames")?.as_array().map(|a| {
                    a.iter()
                        .map(|n| n.as_str().unwrap_or("").to_string())
                        .collect()
                })
            });
        let identity = *world == Mat4::identity();
        let lin: Mat3 = world.fixed_view::<3, 3>(0, 0).into_owned();
        let normal_mat = lin.try_inverse().map(|m| m.transpose()).unwrap_or(lin);
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                skipped += 1;
                continue;
            }
            let Some(pos_acc) = prim.get(&Semantic::Positions) else {
                return Err(ctx.err(
                    Problem::Syntax,
                    format!("mesh {} has a primitive without POSITION", mesh.index()),
                ));
            };
            let n = ctx.check(&pos_acc, "POSITION", &[DataType::F32], &[Dimensions::Vec3])?;
            if raw.len() + n > MAX_VERTICES {
                return Err(ctx.err(
                    Problem::TooLarge,
                    format!("more than {MAX_VERTICES} vertices"),
                ));
            }
            let reader = prim.reader(|b| ctx.buffers.get(b.index()).map(|v| v.as_slice()));
            let mut positions: Vec<[f32; 3]> = reader
                .read_positions()
                .ok_or_else(|| ctx.err(Problem::TooLarge, "POSITION accessor out of range"))?
                .collect();
            ctx.check_finite(&pos_acc, "position", &positions)?;
            let count_ok = |acc: &gltf::Accessor, c: usize, what: &str| -> Result<(), MeshError> {
                if c != n {
                    return Err(ctx.err(
                        Problem::Inconsistent,
                        format!(
                            "accessor {} ({what}) has {c} elements for {n} vertices",
                            acc.index()
                        ),
                    ));
                }
                Ok(())
            };
            // Indices.
            let base = raw.len() as u32;
            match prim.indices() {
                Some(acc) => {
                    let c = ctx.check(
                        &acc,
                        "indices",
                        &[DataType::U8, DataType::U16, DataType::U32],
                        &[Dimensions::Scalar],
                    )?;
                    if c % 3 != 0 {
                        return Err(ctx.err(
                            Problem::Inconsistent,
                            format!(
                                "index accessor {} has {c} indices, not a multiple of 3",
                                acc.index()
                            ),
                        ));
                    }
                    if triangles.len() + c / 3 > MAX_TRIANGLES {
                        return Err(ctx.err(
                            Problem::TooLarge,
                            format!("more than {MAX_TRIANGLES} triangles"),
                        ));
                    }
                    let idx: Vec<u32> = reader
                        .read_indices()
                        .ok_or_else(|| ctx.err(Problem::TooLarge, "index accessor out of range"))?
                        .into_u32()
                        .collect();
                    if let Some(k) = idx.iter().position(|&i| i as usize >= n) {
                        return Err(MeshError::format(
                            path,
                            ctx.element_location(&acc, k),
                            Problem::IndexOutOfRange,
                            format!("index {k} is {} but the primitive has {n} vertices", idx[k]),
                        ));
                    }
                    triangles.extend(
                        idx.chunks_exact(3)
                            .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
                    );
                }
                None => {
                    if n % 3 != 0 {
                        return Err(ctx.err(
                            Problem::Inconsistent,
                            format!(
                                "a non-indexed primitive has {n} vertices, not a multiple of 3"
                            ),
                        ));
                    }
                    triangles.extend(
                        (0..n as u32 / 3)
                            .map(|t| [base + 3 * t, base + 3 * t + 1, base + 3 * t + 2]),
                    );
                }
            }
            // Normals.
            match prim.get(&Semantic::Normals) {
                Some(acc) => {
                    let c = ctx.check(&acc, "NORMAL", &[DataType::F32], &[Dimensions::Vec3])?;
                    count_ok(&acc, c, "NORMAL")?;
                    let v: Vec<[f32; 3]> = reader
                        .read_normals()
                        .ok_or_else(|| ctx.err(Problem::TooLarge, "NORMAL accessor out of range"))?
                        .collect();
                    ctx.check_finite(&acc, "normal", &v)?;
                    normals.extend(v.iter().map(|a| {
                        let n = Vec3::from(*a);
                        if identity {
                            n
                        } else {
                            (normal_mat * n).try_normalize(1e-30).unwrap_or(n)
                        }
                    }));
                }
                None => all_normals = false,
            }
            // Material: base-colour texture and its UV set.
            let pbr = prim.material().pbr_metallic_roughness();
            let tex_info = pbr.base_color_texture();
            let uv_set = tex_info.as_ref().map_or(0, |t| t.tex_coord());
            if let Some(t) = &tex_info {
                let img = t.texture().source().index();
                match image_index {
                    None => image_index = Some(img),
                    Some(i) if i == img => {}
                    Some(_) => return Err(ctx.err(Problem::Unsupported, "the primitives use different base-colour textures; a prop carries one: bake them into one atlas and re-export")),
                }
            }
            match prim.get(&Semantic::TexCoords(uv_set)) {
                Some(acc) => {
                    let c = ctx.check(
                        &acc,
                        "TEXCOORD",
                        &[DataType::F32, DataType::U8, DataType::U16],
                        &[Dimensions::Vec2],
                    )?;
                    count_ok(&acc, c, "TEXCOORD")?;
                    let v: Vec<[f32; 2]> = reader
                        .read_tex_coords(uv_set)
                        .ok_or_else(|| {
                            ctx.err(Problem::TooLarge, "TEXCOORD accessor out of range")
                        })?
                        .into_f32()
                        .collect();
                    if v.iter().any(|a| !(a[0].is_finite() && a[1].is_finite())) {
                        return Err(ctx.err(
                            Problem::NonFinite,
                            format!(
                                "a texture coordinate of accessor {} is not finite",
                                acc.index()
                            ),
                        ));
                    }
                    uvs.extend(v);
                }
                None => all_uvs = false,
            }
            match prim.get(&Semantic::Colors(0)) {
                Some(acc) => {
                    let c = ctx.check(
                        &acc,
                        "COLOR_0",
                        &[DataType::F32, DataType::U8, DataType::U16],
                        &[Dimensions::Vec3, Dimensions::Vec4],
                    )?;
                    count_ok(&acc, c, "COLOR_0")?;
                    let v: Vec<[f32; 3]> = reader
                        .read_colors(0)
                        .ok_or_else(|| ctx.err(Problem::TooLarge, "COLOR_0 accessor out of range"))?
                        .into_rgb_f32()
                        .collect();
                    if v.iter().flatten().any(|c| !(0.0..=1.0).contains(c)) {
                        return Err(ctx.err(
                            Problem::Syntax,
                            format!(
                                "COLOR_0 (accessor {}) has values outside [0, 1] or not finite",
                                acc.index()
                            ),
                        ));
                    }
                    colours.extend(v.iter().map(|c| c.map(linear_to_srgb)));
                }
                None => all_colours = false,
            }
            // Our own position map.
            let explicit: Option<Vec<u32>> =
                match prim.get(&Semantic::Extras(POSITION_INDEX.into())) {
                    Some(acc) => {
                        let c = ctx.check(
                            &acc,
                            "_VRP_POSITION_INDEX",
                            &[DataType::F32],
                            &[Dimensions::Scalar],
                        )?;
                        count_ok(&acc, c, "_VRP_POSITION_INDEX")?;
                        let it = gltf::accessor::Iter::<f32>::new(acc.clone(), |b| {
                            ctx.buffers.get(b.index()).map(|v| v.as_slice())
                        })
                        .ok_or_else(|| {
                            ctx.err(
                                Problem::TooLarge,
                                "_VRP_POSITION_INDEX accessor out of range",
                            )
                        })?;
                        let v: Vec<f32> = it.collect();
                        if let Some(k) = v.iter().position(|&x| {
                            !(x >= 0.0 && x < MAX_VERTICES as f32 && x.fract() == 0.0)
                        }) {
                            return Err(MeshError::format(
                                path,
                                ctx.element_location(&acc, k),
                                Problem::IndexOutOfRange,
                                format!("_VRP_POSITION_INDEX {k} is {}, not a vertex index", v[k]),
                            ));
                        }
                        Some(v.iter().map(|&x| x as u32 + index_base).collect())
                    }
                    None => {
                        all_index = false;
                        None
                    }
                };
            if let Some(e) = &explicit {
                index_base = e.iter().map(|&i| i + 1).max().unwrap_or(index_base);
            }
            // Morph targets.
            let targets: Vec<_> = prim.morph_targets().collect();
            if targets.len() > MAX_MORPH_TARGETS {
                return Err(ctx.err(
                    Problem::TooLarge,
                    format!(
                        "{} morph targets exceed the limit of {MAX_MORPH_TARGETS}",
                        targets.len()
                    ),
                ));
            }
            // Every target may point at one accessor: bound what they ask for before reading.
            let asked = deltas.iter().map(Vec::len).sum::<usize>() + targets.len() * n;
            if asked.saturating_mul(std::mem::size_of::<[f32; 3]>()) > MAX_MORPH_BYTES {
                return Err(ctx.err(
                    Problem::TooLarge,
                    format!(
                        "{} morph targets of {n} vertices need {} MB, more than the {} MB a \
                         prop's morph targets may hold; keep fewer targets",
                        targets.len(),
                        asked * 12 / 1_000_000,
                        MAX_MORPH_BYTES / 1_000_000
                    ),
                ));
            }
            if raw.is_empty() {
                deltas = vec![Vec::new(); targets.len()];
                target_names = names.clone();
            } else if targets.len() != deltas.len() {
                return Err(ctx.err(Problem::Unsupported, "primitives have different numbers of morph targets; merge them into one primitive"));
            }
            for (k, t) in targets.iter().enumerate() {
                match t.positions() {
                    Some(acc) => {
                        let c = ctx.check(
                            &acc,
                            "morph target POSITION",
                            &[DataType::F32],
                            &[Dimensions::Vec3],
                        )?;
                        count_ok(&acc, c, "morph target POSITION")?;
                        let v: Vec<[f32; 3]> =
                            gltf::accessor::Iter::<[f32; 3]>::new(acc.clone(), |b| {
                                ctx.buffers.get(b.index()).map(|v| v.as_slice())
                            })
                            .ok_or_else(|| {
                                ctx.err(Problem::TooLarge, "morph target accessor out of range")
                            })?
                            .collect();
                        ctx.check_finite(&acc, "morph delta", &v)?;
                        deltas[k].extend(v.iter().map(|d| {
                            if identity {
                                *d
                            } else {
                                (lin * Vec3::from(*d)).into()
                            }
                        }));
                    }
                    None => deltas[k].extend(std::iter::repeat_n([0.0; 3], n)),
                }
            }
            if !identity {
                for p in &mut positions {
                    *p = world.transform_point(&(*p).into()).coords.into();
                }
            }
            for (k, p) in positions.iter().enumerate() {
                raw.push(RawVertex {
                    position: *p,
                    index: explicit.as_ref().map(|e| e[k]),
                });
            }
        }
    }
    if skipped > 0 {
        warnings.push(format!(
            "'{}': {skipped} non-triangle primitives (points, lines, strips) ignored",
            path.display()
        ));
    }
    if triangles.is_empty() {
        return Err(MeshError::NoFaces {
            path: path.to_path_buf(),
        });
    }

    // Weld render vertices into positions.
    let nv = raw.len();
    let mut vertex_position = Vec::with_capacity(nv);
    let mut positions: Vec<Vec3> = Vec::new();
    let mut first_vertex: Vec<usize> = Vec::new();
    if all_index {
        let count = index_base as usize;
        let mut slot: Vec<Option<usize>> = vec![None; count];
        for (v, r) in raw.iter().enumerate() {
            let p = r.index.unwrap_or(0) as usize;
            match slot[p] {
                None => slot[p] = Some(v),
                Some(f) if raw[f].position == r.position && deltas.iter().all(|d| d[f] == d[v]) => {}
                Some(_) => return Err(ctx.err(Problem::Inconsistent, format!("vertices sharing _VRP_POSITION_INDEX {p} differ in position or morph deltas"))),
            }
            vertex_position.push(p as u32);
        }
        for (p, s) in slot.iter().enumerate() {
            let Some(f) = s else {
                return Err(ctx.err(
                    Problem::Inconsistent,
                    format!("_VRP_POSITION_INDEX leaves position {p} unused"),
                ));
            };
            positions.push(Vec3::from(raw[*f].position));
            first_vertex.push(*f);
        }
    } else {
        let mut map: HashMap<Vec<u32>, u32> = HashMap::new();
        let mut key = Vec::with_capacity(3 + 3 * deltas.len());
        for (v, r) in raw.iter().enumerate() {
            key.clear();
            key.extend(r.position.iter().map(|c| c.to_bits()));
            for d in &deltas {
                key.extend(d[v].iter().map(|c| c.to_bits()));
            }
            let next = positions.len() as u32;
            let p = *map.entry(key.clone()).or_insert(next);
            if p == next {
                positions.push(Vec3::from(r.position));
                first_vertex.push(v);
            }
            vertex_position.push(p);
        }
    }
    let names = match target_names {
        Some(n) if n.len() == deltas.len() => n,
        _ => {
            if !deltas.is_empty() {
                warnings.push(format!("'{}': morph targets are unnamed (no mesh.extras.targetNames); named target0, target1, ...", path.display()));
            }
            (0..deltas.len()).map(|k| format!("target{k}")).collect()
        }
    };
    let morph_targets = deltas
        .iter()
        .zip(names)
        .map(|(d, name)| MorphTarget {
            name,
            deltas: first_vertex.iter().map(|&v| Vec3::from(d[v])).collect(),
        })
        .collect();
    let texture = match image_index {
        Some(i) => Some(load_image(doc, i, &ctx, loader)?),
        None => None,
    };
    if texture.is_some() && !all_uvs {
        return Err(ctx.err(Problem::Inconsistent, "the material has a base-colour texture but some primitives have no texture coordinates"));
    }
    let has_uvs = all_uvs && !uvs.is_empty();
    let mesh = Mesh {
        positions,
        vertex_position,
        triangles,
        normals: (all_normals && !normals.is_empty()).then_some(normals),
        uvs: has_uvs.then_some(uvs),
        colours: (all_colours && !colours.is_empty()).then_some(colours),
        texture,
        morph_targets,
    };
    mesh.validate()?;
    Ok(Imported { mesh, warnings })
}

fn load_image(
    doc: &gltf::Document,
    index: usize,
    ctx: &Ctx,
    loader: &dyn ResourceLoader,
) -> Result<Texture, MeshError> {
    let Some(image) = doc.images().nth(index) else {
        return Err(ctx.err(
            Problem::IndexOutOfRange,
            format!("image {index} does not exist"),
        ));
    };
    let bytes: Vec<u8> = match image.source() {
        gltf::image::Source::View { view, .. } => {
            let buf = &ctx.buffers[view.buffer().index()];
            let (start, end) = (view.offset(), view.offset().saturating_add(view.length()));
            buf.get(start..end)
                .ok_or_else(|| {
                    ctx.err(
                        Problem::Truncated,
                        format!("image {index}'s bufferView runs past its buffer"),
                    )
                })?
                .to_vec()
        }
        gltf::image::Source::Uri { uri, .. } => {
            load_uri(uri, ctx.path, loader, &format!("image {index}"))?
        }
    };
    decode_texture(
        &bytes,
        Path::new(&format!("image {index}")),
        ctx.path,
        Location::File,
    )
}

/// PNG bytes of `image` (deterministic: the same pixels give the same bytes).
pub(crate) fn encode_png(image: &image::RgbImage) -> Result<Vec<u8>, MeshError> {
    let mut out = Vec::new();
    image
        .write_with_encoder(image::codecs::png::PngEncoder::new(&mut out))
        .map_err(|e| MeshError::Invalid(format!("cannot encode the texture as PNG: {e}")))?;
    Ok(out)
}

#[derive(Default)]
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.data.len() % 4 != 0 {
            self.data.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.data.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.data.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }
    fn vec3(&mut self, values: &[[f32; 3]]) -> usize {
        let bytes: Vec<u8> = values
            .iter()
            .flatten()
            .flat_map(|c| c.to_le_bytes())
            .collect();
        let view = self.view(&bytes, Some(34962));
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for v in values {
            for k in 0..3 {
                min[k] = min[k].min(v[k]);
                max[k] = max[k].max(v[k]);
            }
        }
        self.accessor(json!({"bufferView": view, "componentType": 5126, "count": values.len(), "type": "VEC3", "min": min, "max": max}))
    }
    fn floats(&mut self, values: &[f32], ty: &str, count: usize) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|c| c.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(34962));
        self.accessor(
            json!({"bufferView": view, "componentType": 5126, "count": count, "type": ty}),
        )
    }
    fn accessor(&mut self, a: Value) -> usize {
        self.accessors.push(a);
        self.accessors.len() - 1
    }
}

/// Encodes `mesh` as a GLB (glTF 2.0 binary) file.
pub fn write_glb_bytes(mesh: &Mesh) -> Result<Vec<u8>, MeshError> {
    mesh.validate()?;
    let nv = mesh.render_vertex_count();
    let mut bin = Bin::default();
    let render: Vec<[f32; 3]> = mesh
        .vertex_position
        .iter()
        .map(|&p| mesh.positions[p as usize].into())
        .collect();
    let mut attributes = serde_json::Map::new();
    attributes.insert("POSITION".into(), json!(bin.vec3(&render)));
    if let Some(n) = &mesh.normals {
        let n: Vec<[f32; 3]> = n.iter().map(|v| (*v).into()).collect();
        let a = bin.vec3(&n);
        bin.accessors[a]
            .as_object_mut()
            .map(|o| (o.remove("min"), o.remove("max")));
        attributes.insert("NORMAL".into(), json!(a));
    }
    if let Some(uv) = &mesh.uvs {
        let flat: Vec<f32> = uv.iter().flatten().copied().collect();
        attributes.insert("TEXCOORD_0".into(), json!(bin.floats(&flat, "VEC2", nv)));
    }
    if let Some(c) = &mesh.colours {
        let flat: Vec<f32> = c.iter().flatten().map(|&x| srgb_to_linear(x)).collect();
        attributes.insert("COLOR_0".into(), json!(bin.floats(&flat, "VEC3", nv)));
    }
    let identity = mesh.has_identity_position_map();
    if !identity {
        let idx: Vec<f32> = mesh.vertex_position.iter().map(|&p| p as f32).collect();
        attributes.insert(
            format!("_{POSITION_INDEX}"),
            json!(bin.floats(&idx, "SCALAR", nv)),
        );
    }
    let idx_bytes: Vec<u8> = mesh
        .triangles
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    let idx_view = bin.view(&idx_bytes, Some(34963));
    let indices = bin.accessor(json!({"bufferView": idx_view, "componentType": 5125, "count": mesh.triangles.len() * 3, "type": "SCALAR"}));
    let targets: Vec<Value> = mesh
        .morph_targets
        .iter()
        .map(|t| {
            let d: Vec<[f32; 3]> = mesh
                .vertex_position
                .iter()
                .map(|&p| t.deltas[p as usize].into())
                .collect();
            json!({"POSITION": bin.vec3(&d)})
        })
        .collect();
    let mut primitive =
        json!({"attributes": attributes, "indices": indices, "material": 0, "mode": 4});
    let mut mesh_json = json!({"name": "prop", "primitives": []});
    if !targets.is_empty() {
        primitive["targets"] = json!(targets);
        let names: Vec<&str> = mesh.morph_targets.iter().map(|t| t.name.as_str()).collect();
        mesh_json["weights"] = json!(vec![0.0f32; names.len()]);
        mesh_json["extras"] = json!({"targetNames": names});
    }
    mesh_json["primitives"] = json!([primitive]);
    let mut material = json!({"name": "prop", "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}});
    let mut root = json!({
        "asset": {"version": "2.0", "generator": concat!("vrprops ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "prop", "mesh": 0}],
        "meshes": [mesh_json],
    });
    if let Some(t) = &mesh.texture {
        let png = encode_png(&t.image)?;
        let view = bin.view(&png, None);
        root["images"] = json!([{"bufferView": view, "mimeType": "image/png"}]);
        root["samplers"] =
            json!([{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}]);
        root["textures"] = json!([{"sampler": 0, "source": 0}]);
        material["pbrMetallicRoughness"]["baseColorTexture"] = json!({"index": 0, "texCoord": 0});
    }
    while bin.data.len() % 4 != 0 {
        bin.data.push(0);
    }
    root["materials"] = json!([material]);
    root["accessors"] = json!(bin.accessors);
    root["bufferViews"] = json!(bin.views);
    root["buffers"] = json!([{"byteLength": bin.data.len()}]);
    let mut js = serde_json::to_vec(&root).map_err(|e| MeshError::Invalid(e.to_string()))?;
    while js.len() % 4 != 0 {
        js.push(b' ');
    }
    let total = 12 + 8 + js.len() + 8 + bin.data.len();
    let total32 = u32::try_from(total).map_err(|_| {
        MeshError::Invalid(format!(
            "the GLB would be {total} bytes, over the format's 4 GiB limit"
        ))
    })?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total32.to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.data.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin.data);
    Ok(out)
}

/// Writes `mesh` to `path` as GLB, atomically.
pub fn write_glb(mesh: &Mesh, path: &Path) -> Result<(), MeshError> {
    let bytes = write_glb_bytes(mesh)?;
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::NoResources;

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("my%20tex.png"), "my tex.png");
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(percent_decode("a%2"), "a%2");
        assert_eq!(percent_decode("é%é"), "é%é");
    }

    #[test]
    fn garbage_is_rejected() {
        let e = read_gltf_bytes(
            b"glTF\x02\0\0\0\xff\xff\0\0",
            Path::new("x.glb"),
            &NoResources,
        )
        .unwrap_err();
        assert_eq!(e.problem(), Some(Problem::Truncated), "{e}");
        let e = read_gltf_bytes(b"hello", Path::new("x.gltf"), &NoResources).unwrap_err();
        assert_eq!(e.problem(), Some(Problem::BadMagic));
        let e = read_gltf_bytes(
            b"{\"asset\": {\"version\": \"2.0\"},\n \"meshes\": [",
            Path::new("x.gltf"),
            &NoResources,
        )
        .unwrap_err();
        assert_eq!(
            (e.problem(), e.location()),
            (Some(Problem::Truncated), Some(Location::Line(2))),
            "{e}"
        );
    }
}
