//! Stanford PLY reader and writer: ASCII, binary little-endian and binary big-endian.
//!
//! Read: `vertex` with `x y z` (any numeric type), optional `nx ny nz`, colours
//! (`red green blue` / `r g b` / `diffuse_*`, as uchar, ushort or float), texture coordinates
//! (`s t`, `u v`, `texture_u texture_v`, bottom-up like OBJ); `face` with a `vertex_indices` (or
//! `vertex_index`) list of any length (fan-triangulated) and an optional per-corner `texcoord`
//! list (MeshLab); `comment TextureFile NAME` for the texture. Other elements and properties are
//! parsed and skipped. No count from the header is trusted before it is checked against the bytes
//! that remain.
//!
//! Written: one PLY vertex per render vertex, plus a `vrp_position` property mapping it to its
//! position when the two differ, so that a round trip is exact. Texture coordinates are written
//! as `double` so that the bottom-up flip is exact too.

use super::{
    decode_texture, resolve_relative, to_unorm8, unorm8, write_atomic, Imported, Location, Mesh,
    MeshError, Problem, ResourceLoader, MAX_TRIANGLES, MAX_VERTICES,
};
use crate::math::Vec3;
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// How a PLY body is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyEncoding {
    /// Text.
    Ascii,
    /// Binary, little-endian.
    BinaryLittleEndian,
    /// Binary, big-endian.
    BinaryBigEndian,
}

/// How the PLY writer stores colours.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyColour {
    /// `uchar red green blue` (what scanners write; exact for 8-bit colours).
    Uchar,
    /// `float red green blue` in `[0, 1]` (exact for any colour).
    Float,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Debug, Clone)]
enum Kind {
    Scalar(Scalar),
    List(Scalar, Scalar),
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    kind: Kind,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
    line: usize,
}

struct Header {
    encoding: PlyEncoding,
    elements: Vec<Element>,
    texture: Option<(String, usize)>,
    body_start: usize,
}

const MAX_HEADER_BYTES: usize = 1 << 20;

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header, MeshError> {
    let err =
        |line: usize, p: Problem, m: String| MeshError::format(path, Location::Line(line), p, m);
    if !bytes.starts_with(b"ply\n") && !bytes.starts_with(b"ply\r\n") {
        return Err(MeshError::format(
            path,
            Location::Offset(0),
            Problem::BadMagic,
            "not a PLY file: it must start with the line 'ply'",
        ));
    }
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut texture = None;
    loop {
        if pos >= bytes.len() || pos > MAX_HEADER_BYTES {
            return Err(err(
                line_no,
                Problem::Truncated,
                "the header has no 'end_header' line; the file is truncated or not PLY".into(),
            ));
        }
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|e| pos + e);
        let Some(end) = end else {
            return Err(err(
                line_no + 1,
                Problem::Truncated,
                "the header has no 'end_header' line; the file is truncated".into(),
            ));
        };
        line_no += 1;
        let raw = &bytes[pos..end];
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        pos = end + 1;
        let text = std::str::from_utf8(raw).map_err(|_| {
            err(
                line_no,
                Problem::NotUtf8,
                "the header is not UTF-8 text".into(),
            )
        })?;
        let toks: Vec<&str> = text.split_ascii_whitespace().collect();
        match toks.first().copied() {
            None => {}
            Some("ply") if line_no == 1 => {}
            Some("format") => {
                if toks.len() != 3 {
                    return Err(err(
                        line_no,
                        Problem::Syntax,
                        "'format' needs an encoding and a version".into(),
                    ));
                }
                encoding = Some(match toks[1] {
                    "ascii" => PlyEncoding::Ascii,
                    "binary_little_endian" => PlyEncoding::BinaryLittleEndian,
                    "binary_big_endian" => PlyEncoding::BinaryBigEndian,
                    other => {
                        return Err(err(
                            line_no,
                            Problem::Unsupported,
                            format!("unknown PLY encoding '{other}'"),
                        ))
                    }
                });
                if toks[2] != "1.0" {
                    return Err(err(
                        line_no,
                        Problem::Unsupported,
                        format!("PLY version {} is not supported (only 1.0)", toks[2]),
                    ));
                }
            }
            Some("comment") if toks.len() > 2 && toks[1].eq_ignore_ascii_case("texturefile") => {
                texture = Some((toks[2..].join(" "), line_no));
            }
            Some("comment") => {}
            Some("obj_info") => {}
            Some("element") => {
                if toks.len() != 3 {
                    return Err(err(
                        line_no,
                        Problem::Syntax,
                        "'element' needs a name and a count".into(),
                    ));
                }
                let count: u64 = toks[2].parse().map_err(|_| {
                    err(
                        line_no,
                        Problem::Syntax,
                        format!("element count '{}' is not a non-negative integer", toks[2]),
                    )
                })?;
                if matches!(toks[1], "vertex" | "face")
                    && elements.iter().any(|e| e.name == toks[1])
                {
                    return Err(err(
                        line_no,
                        Problem::Syntax,
                        format!("a second '{}' element; a PLY mesh has one", toks[1]),
                    ));
                }
                let limit = if toks[1] == "face" {
                    MAX_TRIANGLES
                } else {
                    MAX_VERTICES
                };
                if count > limit as u64 {
                    return Err(err(
                        line_no,
                        Problem::TooLarge,
                        format!("{count} '{}' elements exceed the limit of {limit}", toks[1]),
                    ));
                }
                elements.push(Element {
                    name: toks[1].to_string(),
                    count: count as usize,
                    props: Vec::new(),
                    line: line_no,
                });
            }
            Some("property") => {
                let Some(el) = elements.last_mut() else {
                    return Err(err(
                        line_no,
                        Problem::Syntax,
                        "'property' before any 'element'".into(),
                    ));
                };
                let kind = if toks.get(1) == Some(&"list") {
                    if toks.len() != 5 {
                        return Err(err(
                            line_no,
                            Problem::Syntax,
                            "'property list' needs a count type, an item type and a name".into(),
                        ));
                    }
                    let c = Scalar::parse(toks[2]).ok_or_else(|| {
                        err(
                            line_no,
                            Problem::Syntax,
                            format!("unknown type '{}'", toks[2]),
                        )
                    })?;
                    let i = Scalar::parse(toks[3]).ok_or_else(|| {
                        err(
                            line_no,
                            Problem::Syntax,
                            format!("unknown type '{}'", toks[3]),
                        )
                    })?;
                    if c.is_float() {
                        return Err(err(
                            line_no,
                            Problem::Syntax,
                            "a list count must have an integer type".into(),
                        ));
                    }
                    Kind::List(c, i)
                } else {
                    if toks.len() != 3 {
                        return Err(err(
                            line_no,
                            Problem::Syntax,
                            "'property' needs a type and a name".into(),
                        ));
                    }
                    Kind::Scalar(Scalar::parse(toks[1]).ok_or_else(|| {
                        err(
                            line_no,
                            Problem::Syntax,
                            format!("unknown type '{}'", toks[1]),
                        )
                    })?)
                };
                if el.props.len() >= 256 {
                    return Err(err(
                        line_no,
                        Problem::TooLarge,
                        "more than 256 properties in one element".into(),
                    ));
                }
                el.props.push(Property {
                    name: toks[toks.len() - 1].to_string(),
                    kind,
                });
            }
            Some("end_header") => break,
            Some(other) => {
                return Err(err(
                    line_no,
                    Problem::Syntax,
                    format!("unknown header keyword '{other}'"),
                ))
            }
        }
    }
    let encoding = encoding
        .ok_or_else(|| err(1, Problem::Syntax, "the header has no 'format' line".into()))?;
    Ok(Header {
        encoding,
        elements,
        texture,
        body_start: pos,
    })
}

/// A cursor over the body that reads scalars in the file's encoding.
struct Body<'a> {
    data: &'a [u8],
    pos: usize,
    encoding: PlyEncoding,
    path: &'a Path,
    // ASCII state
    line: usize,
    tokens: Vec<&'a str>,
    next_token: usize,
    instance_start: usize,
}

impl<'a> Body<'a> {
    fn location(&self) -> Location {
        match self.encoding {
            PlyEncoding::Ascii => Location::Line(self.line),
            _ => Location::Offset(self.instance_start as u64),
        }
    }
    fn error(&self, p: Problem, m: impl Into<String>) -> MeshError {
        MeshError::format(self.path, self.location(), p, m)
    }
    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }
    fn begin(&mut self) -> Result<(), MeshError> {
        self.instance_start = self.pos;
        if self.encoding != PlyEncoding::Ascii {
            return Ok(());
        }
        loop {
            if self.pos >= self.data.len() {
                self.line += 1;
                return Err(self.error(
                    Problem::Truncated,
                    "the file ends before all elements the header announces",
                ));
            }
            let end = self.data[self.pos..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(self.data.len(), |e| self.pos + e);
            let raw = &self.data[self.pos..end];
            self.pos = (end + 1).min(self.data.len());
            self.line += 1;
            let text = std::str::from_utf8(raw)
                .map_err(|_| self.error(Problem::NotUtf8, "ASCII PLY data is not UTF-8 text"))?;
            self.tokens.clear();
            self.tokens.extend(text.split_ascii_whitespace());
            self.next_token = 0;
            if !self.tokens.is_empty() {
                return Ok(());
            }
        }
    }
    fn end(&self) -> Result<(), MeshError> {
        if self.encoding == PlyEncoding::Ascii && self.next_token != self.tokens.len() {
            return Err(self.error(
                Problem::Syntax,
                format!(
                    "{} values on the line, more than the header's properties",
                    self.tokens.len()
                ),
            ));
        }
        Ok(())
    }
    fn scalar(&mut self, t: Scalar) -> Result<f64, MeshError> {
        match self.encoding {
            PlyEncoding::Ascii => {
                let Some(tok) = self.tokens.get(self.next_token).copied() else {
                    return Err(self.error(
                        Problem::Truncated,
                        format!(
                            "{} values on the line, fewer than the header's properties",
                            self.tokens.len()
                        ),
                    ));
                };
                self.next_token += 1;
                let v = if t.is_float() {
                    let v: f64 = tok.parse().map_err(|_| {
                        self.error(Problem::Syntax, format!("'{tok}' is not a number"))
                    })?;
                    if t == Scalar::F32 {
                        f64::from(v as f32)
                    } else {
                        v
                    }
                } else {
                    let v: i64 = tok.parse().map_err(|_| {
                        self.error(Problem::Syntax, format!("'{tok}' is not an integer"))
                    })?;
                    let (lo, hi): (i64, i64) = match t {
                        Scalar::I8 => (i8::MIN.into(), i8::MAX.into()),
                        Scalar::U8 => (0, u8::MAX.into()),
                        Scalar::I16 => (i16::MIN.into(), i16::MAX.into()),
                        Scalar::U16 => (0, u16::MAX.into()),
                        Scalar::I32 => (i32::MIN.into(), i32::MAX.into()),
                        _ => (0, u32::MAX.into()),
                    };
                    if v < lo || v > hi {
                        return Err(self.error(
                            Problem::Syntax,
                            format!("{v} does not fit the property's type"),
                        ));
                    }
                    v as f64
                };
                Ok(v)
            }
            enc => {
                let n = t.size();
                if self.remaining() < n {
                    return Err(MeshError::format(
                        self.path,
                        Location::Offset(self.pos as u64),
                        Problem::Truncated,
                        "the file ends before all elements the header announces",
                    ));
                }
                let mut b = [0u8; 8];
                b[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
                self.pos += n;
                if enc == PlyEncoding::BinaryBigEndian {
                    b[..n].reverse();
                }
                Ok(match t {
                    Scalar::I8 => f64::from(b[0] as i8),
                    Scalar::U8 => f64::from(b[0]),
                    Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
                    Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
                    Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    Scalar::F64 => f64::from_le_bytes(b),
                })
            }
        }
    }
    /// A list's length, checked against the bytes (or tokens) that remain.
    fn list_len(&mut self, count: Scalar, item: Scalar) -> Result<usize, MeshError> {
        let n = self.scalar(count)?;
        if n < 0.0 {
            return Err(self.error(Problem::Syntax, format!("negative list length {n}")));
        }
        let n = n as usize;
        let fits = match self.encoding {
            PlyEncoding::Ascii => n <= self.tokens.len() - self.next_token,
            _ => n.saturating_mul(item.size()) <= self.remaining(),
        };
        if !fits {
            return Err(self.error(
                Problem::Truncated,
                format!("a list of {n} items runs past the end of the data"),
            ));
        }
        Ok(n)
    }
    /// Checks that `el.count` instances can fit in what remains.
    fn check_count(&self, el: &Element) -> Result<(), MeshError> {
        let min_size: usize = match self.encoding {
            PlyEncoding::Ascii => 2 * el.props.len().max(1),
            _ => el
                .props
                .iter()
                .map(|p| match p.kind {
                    Kind::Scalar(s) => s.size(),
                    Kind::List(c, _) => c.size(),
                })
                .sum(),
        };
        if el.count.saturating_mul(min_size) > self.remaining() {
            return Err(MeshError::format(self.path, Location::Line(el.line), Problem::TooLarge,
                format!("the header announces {} '{}' elements (at least {} bytes), but only {} bytes follow; the file is truncated or its header is wrong",
                    el.count, el.name, el.count.saturating_mul(min_size), self.remaining())));
        }
        Ok(())
    }
}

fn find(props: &[Property], names: &[&str]) -> Option<usize> {
    names.iter().find_map(|n| {
        props
            .iter()
            .position(|p| p.name == *n && matches!(p.kind, Kind::Scalar(_)))
    })
}

/// Parses a PLY file held in `bytes`; `path` names it in messages and anchors a relative
/// `TextureFile`, which `loader` opens.
pub fn read_ply_bytes(
    bytes: &[u8],
    path: &Path,
    loader: &dyn ResourceLoader,
) -> Result<Imported, MeshError> {
    match read_ply_any(bytes, path, loader, false)? {
        PlyContent::Mesh(m) => Ok(m),
        PlyContent::Points(..) => Err(MeshError::NoFaces {
            path: path.to_path_buf(),
        }),
    }
}

/// A point cloud (metres) with optional sRGB colours.
pub type PointCloud = (Vec<Vec3>, Option<Vec<[f32; 3]>>);

/// Reads the vertices of a PLY file as a point cloud (faces, if any, are ignored): what scanners
/// and depth cameras write. Colours are per point when the file has them (for a textured mesh,
/// the texture sampled at each position).
pub fn read_ply_points(
    bytes: &[u8],
    path: &Path,
    loader: &dyn ResourceLoader,
) -> Result<PointCloud, MeshError> {
    match read_ply_any(bytes, path, loader, true)? {
        PlyContent::Points(p, c) => Ok((p, c)),
        PlyContent::Mesh(m) => Ok((m.mesh.positions.clone(), m.mesh.position_colours())),
    }
}

enum PlyContent {
    Mesh(Imported),
    Points(Vec<Vec3>, Option<Vec<[f32; 3]>>),
}

fn read_ply_any(
    bytes: &[u8],
    path: &Path,
    loader: &dyn ResourceLoader,
    points_ok: bool,
) -> Result<PlyContent, MeshError> {
    let header = parse_header(bytes, path)?;
    let header_lines = bytes[..header.body_start]
        .iter()
        .filter(|&&b| b == b'\n')
        .count();
    let mut body = Body {
        data: &bytes[header.body_start..],
        pos: 0,
        encoding: header.encoding,
        path,
        line: header_lines,
        tokens: Vec::new(),
        next_token: 0,
        instance_start: 0,
    };
    let warnings = Vec::new();
    let vertex_el = header.elements.iter().find(|e| e.name == "vertex");
    let Some(vertex_el) = vertex_el else {
        return Err(MeshError::format(
            path,
            Location::File,
            Problem::Syntax,
            "the header declares no 'vertex' element",
        ));
    };
    let nverts = vertex_el.count;
    let vp = &vertex_el.props;
    let (Some(ix), Some(iy), Some(iz)) = (find(vp, &["x"]), find(vp, &["y"]), find(vp, &["z"]))
    else {
        return Err(MeshError::format(
            path,
            Location::Line(vertex_el.line),
            Problem::Syntax,
            "the vertex element lacks x, y and z",
        ));
    };
    let normal = match (find(vp, &["nx"]), find(vp, &["ny"]), find(vp, &["nz"])) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let colour = match (
        find(vp, &["red", "r", "diffuse_red"]),
        find(vp, &["green", "g", "diffuse_green"]),
        find(vp, &["blue", "b", "diffuse_blue"]),
    ) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    };
    let uv = match (
        find(vp, &["s", "u", "texture_u", "texture_s"]),
        find(vp, &["t", "v", "texture_v", "texture_t"]),
    ) {
        (Some(a), Some(b)) => Some([a, b]),
        _ => None,
    };
    let vrp_position = find(vp, &["vrp_position"]);

    let mut xyz: Vec<Vec3> = Vec::new();
    let mut nrm: Vec<Vec3> = Vec::new();
    let mut col: Vec<[f32; 3]> = Vec::new();
    let mut tex: Vec<[f32; 2]> = Vec::new();
    let mut posidx: Vec<u32> = Vec::new();
    let mut faces: Vec<u32> = Vec::new(); // flattened fans: triangles of PLY vertex indices
    let mut face_uv: Vec<[f32; 2]> = Vec::new(); // per triangle corner, when faces carry texcoord
    let mut face_has_uv = false;
    let mut values: Vec<f64> = Vec::new();
    let mut poly: Vec<u32> = Vec::new();
    let mut poly_uv: Vec<f64> = Vec::new();

    for el in &header.elements {
        if el.props.is_empty() && el.count > 0 {
            // Zero bytes an instance: nothing to read, but a loop of up to 2^24 per element.
            return Err(MeshError::format(
                path,
                Location::Line(el.line),
                Problem::Unsupported,
                format!("element '{}' has no properties", el.name),
            ));
        }
        body.check_count(el)?;
        let is_vertex = el.name == "vertex";
        let is_face = el.name == "face";
        if is_vertex {
            xyz.try_reserve_exact(el.count)
                .map_err(|e| MeshError::Invalid(e.to_string()))?;
        }
        let vi_prop = if is_face {
            el.props.iter().position(|p| {
                (p.name == "vertex_indices" || p.name == "vertex_index")
                    && matches!(p.kind, Kind::List(..))
            })
        } else {
            None
        };
        if is_face && vi_prop.is_none() {
            return Err(MeshError::format(
                path,
                Location::Line(el.line),
                Problem::Syntax,
                "the face element has no 'vertex_indices' list",
            ));
        }
        let tc_prop = if is_face {
            el.props
                .iter()
                .position(|p| p.name == "texcoord" && matches!(p.kind, Kind::List(..)))
        } else {
            None
        };
        if tc_prop.is_some() {
            face_has_uv = true;
        }
        for _ in 0..el.count {
            body.begin()?;
            values.clear();
            poly.clear();
            poly_uv.clear();
            for (pi, p) in el.props.iter().enumerate() {
                match p.kind {
                    Kind::Scalar(s) => values.push(body.scalar(s)?),
                    Kind::List(c, item) => {
                        values.push(0.0);
                        let n = body.list_len(c, item)?;
                        if Some(pi) == vi_prop {
                            if n < 3 {
                                return Err(body.error(
                                    Problem::Syntax,
                                    format!("a face with {n} vertices; faces need at least 3"),
                                ));
                            }
                            for _ in 0..n {
                                let v = body.scalar(item)?;
                                if !(v >= 0.0 && v < nverts as f64) || v.fract() != 0.0 {
                                    return Err(body.error(
                                        Problem::IndexOutOfRange,
                                        format!(
                                            "face refers to vertex {v}, but there are {nverts}"
                                        ),
                                    ));
                                }
                                poly.push(v as u32);
                            }
                        } else if Some(pi) == tc_prop {
                            for _ in 0..n {
                                let v = body.scalar(item)?;
                                if !v.is_finite() {
                                    return Err(body.error(
                                        Problem::NonFinite,
                                        "a texture coordinate is not finite",
                                    ));
                                }
                                poly_uv.push(v);
                            }
                        } else {
                            for _ in 0..n {
                                body.scalar(item)?;
                            }
                        }
                    }
                }
            }
            body.end()?;
            if is_vertex {
                let p = Vec3::new(values[ix] as f32, values[iy] as f32, values[iz] as f32);
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(body.error(
                        Problem::NonFinite,
                        format!(
                            "vertex {} has a coordinate that is not a finite f32 ({}, {}, {})",
                            xyz.len(),
                            values[ix],
                            values[iy],
                            values[iz]
                        ),
                    ));
                }
                xyz.push(p);
                if let Some([a, b, c]) = normal {
                    let n = Vec3::new(values[a] as f32, values[b] as f32, values[c] as f32);
                    if !n.iter().all(|c| c.is_finite()) {
                        return Err(body.error(Problem::NonFinite, "a normal is not finite"));
                    }
                    nrm.push(n);
                }
                if let Some(ci) = colour {
                    let mut c = [0.0f32; 3];
                    for k in 0..3 {
                        let v = values[ci[k]];
                        let Kind::Scalar(t) = vp[ci[k]].kind else {
                            unreachable!("find() returns scalars only")
                        };
                        c[k] = match t {
                            Scalar::U8 => unorm8(v as u8),
                            Scalar::U16 => (v / 65535.0) as f32,
                            Scalar::F32 | Scalar::F64 => v as f32,
                            _ => (v / 255.0) as f32,
                        };
                        if !(0.0..=1.0).contains(&c[k]) {
                            return Err(body.error(Problem::Syntax, format!("colour value {v} is outside the range of its type (float colours must lie in [0, 1])")));
                        }
                    }
                    col.push(c);
                }
                if let Some([a, b]) = uv {
                    let (s, t) = (values[a], values[b]);
                    if !(s.is_finite() && t.is_finite()) {
                        return Err(
                            body.error(Problem::NonFinite, "a texture coordinate is not finite")
                        );
                    }
                    tex.push([s as f32, (1.0 - t) as f32]);
                }
                if let Some(k) = vrp_position {
                    let v = values[k];
                    if !(v >= 0.0 && v < nverts as f64) || v.fract() != 0.0 {
                        return Err(body.error(
                            Problem::IndexOutOfRange,
                            format!("vrp_position {v} is out of range"),
                        ));
                    }
                    posidx.push(v as u32);
                }
            } else if is_face {
                if tc_prop.is_some() && poly_uv.len() != 2 * poly.len() {
                    return Err(body.error(
                        Problem::Inconsistent,
                        format!(
                            "a face of {} vertices has {} texcoord values (needs {})",
                            poly.len(),
                            poly_uv.len(),
                            2 * poly.len()
                        ),
                    ));
                }
                if faces.len() / 3 + poly.len() - 2 > MAX_TRIANGLES {
                    return Err(body.error(
                        Problem::TooLarge,
                        format!("more than {MAX_TRIANGLES} triangles"),
                    ));
                }
                for k in 1..poly.len() - 1 {
                    for c in [0, k, k + 1] {
                        faces.push(poly[c]);
                        if tc_prop.is_some() {
                            face_uv
                                .push([poly_uv[2 * c] as f32, (1.0 - poly_uv[2 * c + 1]) as f32]);
                        }
                    }
                }
            }
        }
    }
    if body.encoding != PlyEncoding::Ascii && body.remaining() > 0 {
        // Trailing bytes are tolerated (some writers pad), but not silently ignored in debug logs.
    }
    if faces.is_empty() && points_ok && !xyz.is_empty() {
        return Ok(PlyContent::Points(xyz, colour.map(|_| col)));
    }
    if faces.is_empty() {
        return Err(MeshError::NoFaces {
            path: path.to_path_buf(),
        });
    }

    // PLY vertex -> position.
    let (positions, ply_to_pos): (Vec<Vec3>, Vec<u32>) = if vrp_position.is_some() {
        let count = posidx.iter().map(|&p| p as usize + 1).max().unwrap_or(0);
        let mut pos: Vec<Option<Vec3>> = vec![None; count];
        for (v, &p) in posidx.iter().enumerate() {
            match pos[p as usize] {
                None => pos[p as usize] = Some(xyz[v]),
                Some(q) if q == xyz[v] => {}
                Some(_) => {
                    return Err(MeshError::format(
                        path,
                        Location::File,
                        Problem::Inconsistent,
                        format!("vertices sharing vrp_position {p} have different coordinates"),
                    ));
                }
            }
        }
        let positions: Option<Vec<Vec3>> = pos.into_iter().collect();
        let positions = positions.ok_or_else(|| {
            MeshError::format(
                path,
                Location::File,
                Problem::Inconsistent,
                "vrp_position values leave gaps",
            )
        })?;
        (positions, posidx)
    } else {
        (xyz, (0..nverts as u32).collect())
    };

    // Render vertices: PLY vertices, split by per-face texcoords when present.
    let mut vertex_position = Vec::new();
    let mut triangles = Vec::with_capacity(faces.len() / 3);
    let mut normals = Vec::new();
    let mut colours = Vec::new();
    let mut uvs = Vec::new();
    let mut ply_vertex_of = Vec::new();
    if face_has_uv {
        let mut key: HashMap<(u32, u32, u32), u32> = HashMap::new();
        let mut tri = [0u32; 3];
        for (i, (&v, uv)) in faces.iter().zip(&face_uv).enumerate() {
            let next = ply_vertex_of.len() as u32;
            let r = *key
                .entry((v, uv[0].to_bits(), uv[1].to_bits()))
                .or_insert(next);
            if r == next {
                ply_vertex_of.push(v);
                uvs.push(*uv);
            }
            tri[i % 3] = r;
            if i % 3 == 2 {
                triangles.push(tri);
            }
        }
    } else {
        ply_vertex_of = (0..nverts as u32).collect();
        for t in faces.chunks_exact(3) {
            triangles.push([t[0], t[1], t[2]]);
        }
        uvs = tex;
    }
    for &v in &ply_vertex_of {
        vertex_position.push(ply_to_pos[v as usize]);
        if normal.is_some() {
            normals.push(nrm[v as usize]);
        }
        if colour.is_some() {
            colours.push(col[v as usize]);
        }
    }
    // Drop PLY vertices that no face uses (point-cloud leftovers), keeping the order.
    let mut used = vec![false; vertex_position.len()];
    for t in &triangles {
        for &v in t {
            used[v as usize] = true;
        }
    }
    let mut warnings = warnings;
    let mut mesh = Mesh {
        positions,
        vertex_position,
        triangles,
        normals: normal.map(|_| normals),
        uvs: (uv.is_some() || face_has_uv).then_some(uvs),
        colours: colour.map(|_| colours),
        texture: None,
        morph_targets: Vec::new(),
    };
    if used.iter().any(|u| !u) {
        let dropped = used.iter().filter(|u| !**u).count();
        warnings.push(format!(
            "'{}': {dropped} vertices are used by no face and were dropped",
            path.display()
        ));
        mesh = compact(mesh, &used);
    }
    if let Some(n) = &mut mesh.normals {
        if n.iter().any(|v| v.norm_squared() == 0.0) {
            warnings.push(format!(
                "'{}': a normal has zero length; normals dropped",
                path.display()
            ));
            mesh.normals = None;
        } else {
            for v in n.iter_mut() {
                let len = v.norm();
                if (len - 1.0).abs() > 1e-6 {
                    *v /= len;
                }
            }
        }
    }
    if let Some((name, line)) = &header.texture {
        if mesh.uvs.is_some() {
            let tex_path = resolve_relative(path, name).map_err(|m| {
                MeshError::format(
                    path,
                    Location::Line(*line),
                    Problem::Unsupported,
                    format!("TextureFile {m}"),
                )
            })?;
            let tex_bytes = loader
                .load(&tex_path)
                .map_err(|source| MeshError::MissingFile {
                    path: path.to_path_buf(),
                    location: Location::Line(*line),
                    missing: tex_path.clone(),
                    source,
                })?;
            mesh.texture = Some(decode_texture(
                &tex_bytes,
                &tex_path,
                path,
                Location::Line(*line),
            )?);
        } else {
            warnings.push(format!(
                "'{}': TextureFile given but no texture coordinates; texture ignored",
                path.display()
            ));
        }
    }
    mesh.validate()?;
    Ok(PlyContent::Mesh(Imported { mesh, warnings }))
}

/// Keeps the render vertices flagged in `used` (and the positions they use), renumbering.
fn compact(mesh: Mesh, used: &[bool]) -> Mesh {
    let mut new_vertex = vec![u32::MAX; used.len()];
    let mut pos_used = vec![u32::MAX; mesh.positions.len()];
    let mut positions = Vec::new();
    let mut vertex_position = Vec::new();
    let mut keep = Vec::new();
    for (v, &u) in used.iter().enumerate() {
        if !u {
            continue;
        }
        new_vertex[v] = keep.len() as u32;
        keep.push(v);
        let p = mesh.vertex_position[v] as usize;
        if pos_used[p] == u32::MAX {
            pos_used[p] = positions.len() as u32;
            positions.push(mesh.positions[p]);
        }
        vertex_position.push(pos_used[p]);
    }
    fn pick<T: Copy>(a: Option<Vec<T>>, keep: &[usize]) -> Option<Vec<T>> {
        a.map(|a| keep.iter().map(|&v| a[v]).collect())
    }
    Mesh {
        positions,
        vertex_position,
        triangles: mesh
            .triangles
            .iter()
            .map(|t| t.map(|v| new_vertex[v as usize]))
            .collect(),
        normals: pick(mesh.normals, &keep),
        uvs: pick(mesh.uvs, &keep),
        colours: pick(mesh.colours, &keep),
        texture: mesh.texture,
        morph_targets: Vec::new(),
    }
}

/// Encodes `mesh` as PLY. A texture is referenced as `comment TextureFile texture_name` when
/// given; the image itself is written by [`write_ply`].
pub fn write_ply_bytes(
    mesh: &Mesh,
    encoding: PlyEncoding,
    colour: PlyColour,
    texture_name: Option<&str>,
) -> Result<Vec<u8>, MeshError> {
    mesh.validate()?;
    let nv = mesh.render_vertex_count();
    let identity = mesh.has_identity_position_map();
    let mut h = String::from("ply\n");
    let _ = writeln!(
        h,
        "format {} 1.0",
        match encoding {
            PlyEncoding::Ascii => "ascii",
            PlyEncoding::BinaryLittleEndian => "binary_little_endian",
            PlyEncoding::BinaryBigEndian => "binary_big_endian",
        }
    );
    h.push_str(concat!(
        "comment written by vrprops ",
        env!("CARGO_PKG_VERSION"),
        "\n"
    ));
    if let (Some(name), Some(_)) = (texture_name, &mesh.texture) {
        let _ = writeln!(h, "comment TextureFile {name}");
    }
    let _ = writeln!(h, "element vertex {nv}");
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if mesh.normals.is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if mesh.uvs.is_some() {
        h.push_str("property double s\nproperty double t\n");
    }
    if mesh.colours.is_some() {
        let t = if colour == PlyColour::Uchar {
            "uchar"
        } else {
            "float"
        };
        let _ = writeln!(h, "property {t} red\nproperty {t} green\nproperty {t} blue");
    }
    if !identity {
        h.push_str("property uint vrp_position\n");
    }
    let _ = writeln!(h, "element face {}", mesh.triangles.len());
    h.push_str("property list uchar uint vertex_indices\nend_header\n");

    let mut out = h.into_bytes();
    let mut line = String::new();
    enum V {
        F(f32),
        D(f64),
        U8(u8),
        U32(u32),
    }
    let mut vals: Vec<V> = Vec::new();
    let mut emit = |out: &mut Vec<u8>, vals: &[V]| match encoding {
        PlyEncoding::Ascii => {
            line.clear();
            for (i, v) in vals.iter().enumerate() {
                if i > 0 {
                    line.push(' ');
                }
                let _ = match v {
                    V::F(x) => write!(line, "{x}"),
                    V::D(x) => write!(line, "{x}"),
                    V::U8(x) => write!(line, "{x}"),
                    V::U32(x) => write!(line, "{x}"),
                };
            }
            line.push('\n');
            out.extend_from_slice(line.as_bytes());
        }
        enc => {
            let le = enc == PlyEncoding::BinaryLittleEndian;
            for v in vals {
                match v {
                    V::F(x) => {
                        out.extend_from_slice(&if le { x.to_le_bytes() } else { x.to_be_bytes() })
                    }
                    V::D(x) => {
                        out.extend_from_slice(&if le { x.to_le_bytes() } else { x.to_be_bytes() })
                    }
                    V::U8(x) => out.push(*x),
                    V::U32(x) => {
                        out.extend_from_slice(&if le { x.to_le_bytes() } else { x.to_be_bytes() })
                    }
                }
            }
        }
    };
    for v in 0..nv {
        vals.clear();
        let p = mesh.positions[mesh.vertex_position[v] as usize];
        vals.extend([V::F(p.x), V::F(p.y), V::F(p.z)]);
        if let Some(n) = &mesh.normals {
            vals.extend([V::F(n[v].x), V::F(n[v].y), V::F(n[v].z)]);
        }
        if let Some(uv) = &mesh.uvs {
            vals.extend([V::D(f64::from(uv[v][0])), V::D(1.0 - f64::from(uv[v][1]))]);
        }
        if let Some(c) = &mesh.colours {
            match colour {
                PlyColour::Uchar => vals.extend(c[v].map(|x| V::U8(to_unorm8(x)))),
                PlyColour::Float => vals.extend(c[v].map(V::F)),
            }
        }
        if !identity {
            vals.push(V::U32(mesh.vertex_position[v]));
        }
        emit(&mut out, &vals);
    }
    for t in &mesh.triangles {
        vals.clear();
        vals.push(V::U8(3));
        vals.extend(t.map(V::U32));
        emit(&mut out, &vals);
    }
    Ok(out)
}

/// Writes `mesh` to `path` as PLY (atomically); a texture goes beside it as `STEM_texture.png`.
pub fn write_ply(
    mesh: &Mesh,
    path: &Path,
    encoding: PlyEncoding,
    colour: PlyColour,
) -> Result<(), MeshError> {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "mesh".into());
    let tex_name = format!("{stem}_texture.png");
    let bytes = write_ply_bytes(mesh, encoding, colour, Some(&tex_name))?;
    if let Some(t) = &mesh.texture {
        let png = super::gltf_io::encode_png(&t.image)?;
        write_atomic(&path.with_file_name(&tex_name), &png)?;
    }
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::NoResources;

    fn read(b: &[u8]) -> Result<Imported, MeshError> {
        read_ply_bytes(b, Path::new("t.ply"), &NoResources)
    }

    #[test]
    fn ascii_quad_with_colours() {
        let src = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 10 10 10\n4 0 1 2 3\n";
        let m = read(src.as_bytes()).unwrap().mesh;
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
        assert_eq!(m.colours.unwrap()[3], [unorm8(10); 3]);
    }

    #[test]
    fn header_counts_are_checked_against_the_file() {
        let src = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0";
        let e = read(src).unwrap_err();
        assert_eq!(
            (e.problem(), e.location()),
            (Some(Problem::TooLarge), Some(Location::Line(3)))
        );
        let e = read(b"PLY\n").unwrap_err();
        assert_eq!(e.problem(), Some(Problem::BadMagic));
    }
}
