//! Triangle meshes: the model every stage shares, and its readers and writers.
//!
//! A [`Mesh`] separates *positions* (unique surface points, the unit that simulation, alignment
//! and PCA work on: `deformations.npy` is `[K, positions.len(), 3]`) from *render vertices* (what
//! a GPU draws, split where UVs, normals or colours are discontinuous). `vertex_position` maps
//! each render vertex to its position.
//!
//! Formats: OBJ (+MTL, `map_Kd`, `v x y z r g b`), PLY (ASCII and binary of both endiannesses),
//! glTF 2.0 (`.gltf`, `.glb`, with morph targets) for reading; GLB and PLY for writing. Round trips
//! through GLB are exact, bit for bit.

mod colour;
pub mod demo;
mod error;
mod gltf_io;
mod obj;
mod ply;
mod topology;

pub use colour::{linear_to_srgb, srgb_to_linear, to_unorm8, unorm8};
pub use error::{Location, MeshError, Problem};
pub use gltf_io::{read_gltf_bytes, write_glb, write_glb_bytes};
pub use obj::read_obj_bytes;
pub use ply::{
    read_ply_bytes, read_ply_points, write_ply, write_ply_bytes, PlyColour, PlyEncoding, PointCloud,
};
pub use topology::{MeshReport, Topology};

use crate::math::{Aabb, Vec3};
use std::path::{Path, PathBuf};

/// Largest number of positions or render vertices accepted (2^24: float-exact indices).
pub const MAX_VERTICES: usize = 1 << 24;
/// Largest number of triangles accepted.
pub const MAX_TRIANGLES: usize = 1 << 25;
/// Largest file accepted by the readers, in bytes.
pub const MAX_FILE_BYTES: u64 = 2 << 30;
/// Largest morph-target count accepted.
pub const MAX_MORPH_TARGETS: usize = 1024;
/// Most bytes of morph-target deltas a mesh may hold (all targets together, 12 bytes a
/// vertex): 256 MB, far above any prop (64 targets of 20,000 vertices are 15 MB).
pub const MAX_MORPH_BYTES: usize = 256 << 20;

/// A base-colour texture: 8-bit sRGB, row 0 at the top (the glTF and image-file convention).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// The pixels.
    pub image: image::RgbImage,
}

/// A morph target (blendshape): per-position displacements in metres, mesh frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MorphTarget {
    /// Its name (`pc1+`, `pc1-`, ... for props; see `docs/design.md`).
    pub name: String,
    /// One delta per position (`deltas.len() == mesh.positions.len()`).
    pub deltas: Vec<Vec3>,
}

/// A triangle mesh in metres, in the mesh's own frame.
///
/// Invariants (checked by [`Mesh::validate`], which every reader runs): all indices in range,
/// every per-render-vertex attribute as long as `vertex_position`, every position used by some
/// render vertex, all numbers finite, at least one triangle.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Unique positions, metres.
    pub positions: Vec<Vec3>,
    /// For each render vertex, the index of its position.
    pub vertex_position: Vec<u32>,
    /// Triangles as render-vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// Unit normals per render vertex, if the file had them.
    pub normals: Option<Vec<Vec3>>,
    /// Texture coordinates per render vertex, glTF convention: `(0, 0)` is the top-left corner
    /// of the image, v grows downwards. (OBJ's bottom-up v is flipped on import.)
    pub uvs: Option<Vec<[f32; 2]>>,
    /// sRGB-encoded colours in `[0, 1]` per render vertex.
    pub colours: Option<Vec<[f32; 3]>>,
    /// The base-colour texture, sampled at `uvs`.
    pub texture: Option<Texture>,
    /// Morph targets over the positions.
    pub morph_targets: Vec<MorphTarget>,
}

/// Options applied when a mesh file is imported.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// Factor applied to every coordinate (0.001 for a scan in millimetres).
    pub scale: f32,
    /// Move the bounding-box centre to the origin (off by default: the file's frame is kept).
    pub recentre: bool,
    /// A base-colour texture image to use instead of (or where the file names none, as for an
    /// OBJ without MTL) the file's own; needs texture coordinates.
    pub texture: Option<PathBuf>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            scale: 1.0,
            recentre: false,
            texture: None,
        }
    }
}

/// A mesh read from a file, with the warnings its import produced (things a user should know
/// that do not stop the import: a likely unit mistake, ignored statements, dropped attributes).
#[derive(Debug, Clone)]
pub struct Imported {
    /// The mesh.
    pub mesh: Mesh,
    /// Human-readable warnings, each naming the file.
    pub warnings: Vec<String>,
}

/// Reads auxiliary files (material libraries, textures, glTF buffers) that a mesh refers to.
/// Readers get one, so that in-memory parsing (tests, fuzzing) needs no file system.
pub trait ResourceLoader {
    /// The bytes of `path`.
    fn load(&self, path: &Path) -> std::io::Result<Vec<u8>>;
}

/// Loads resources from the file system, refusing files over [`MAX_FILE_BYTES`].
#[derive(Debug, Clone, Copy, Default)]
pub struct FsLoader;

impl ResourceLoader for FsLoader {
    fn load(&self, path: &Path) -> std::io::Result<Vec<u8>> {
        read_limited(path)
    }
}

/// A loader that finds nothing: for parsing a lone buffer.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoResources;

impl ResourceLoader for NoResources {
    fn load(&self, path: &Path) -> std::io::Result<Vec<u8>> {
        Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            format!("no external files available for '{}'", path.display()),
        ))
    }
}

/// Reads a whole regular file of at most [`MAX_FILE_BYTES`] ([`crate::fsio::read_limited`]).
pub(crate) fn read_limited(path: &Path) -> std::io::Result<Vec<u8>> {
    crate::fsio::read_limited(path, MAX_FILE_BYTES)
}

/// Mesh file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Wavefront OBJ.
    Obj,
    /// Stanford PLY.
    Ply,
    /// glTF 2.0, JSON or binary.
    Gltf,
}

impl Format {
    /// The format named by a path's extension.
    pub fn from_path(path: &Path) -> Result<Format, MeshError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Ok(Format::Obj),
            "ply" => Ok(Format::Ply),
            "gltf" | "glb" => Ok(Format::Gltf),
            _ => Err(MeshError::UnsupportedFormat {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }
}

/// Reads a mesh file (format from the extension), applies `options` and validates the result.
pub fn load(path: &Path, options: &ImportOptions) -> Result<Imported, MeshError> {
    Format::from_path(path)?;
    load_bytes(&read_file(path)?, path, options)
}

/// Reads a mesh file's bytes ([`read_limited`]), for [`load_bytes`].
pub fn read_file(path: &Path) -> Result<Vec<u8>, MeshError> {
    read_limited(path).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// [`load`] of bytes already read from `path` (which names the format by its extension and
/// anchors the files the mesh names).
pub fn load_bytes(
    bytes: &[u8],
    path: &Path,
    options: &ImportOptions,
) -> Result<Imported, MeshError> {
    let format = Format::from_path(path)?;
    let loader = FsLoader;
    let mut imported = match format {
        Format::Obj => read_obj_bytes(bytes, path, &loader)?,
        Format::Ply => read_ply_bytes(bytes, path, &loader)?,
        Format::Gltf => read_gltf_bytes(bytes, path, &loader)?,
    };
    apply_options(&mut imported, path, options)?;
    Ok(imported)
}

fn apply_options(
    imported: &mut Imported,
    path: &Path,
    options: &ImportOptions,
) -> Result<(), MeshError> {
    if !(options.scale.is_finite() && options.scale > 0.0) {
        return Err(MeshError::Invalid(format!(
            "scale {} is not a positive finite number",
            options.scale
        )));
    }
    if let Some(tex) = &options.texture {
        if imported.mesh.uvs.is_none() {
            return Err(MeshError::format(
                path,
                Location::File,
                Problem::Inconsistent,
                format!(
                    "a texture ('{}') was given but the mesh has no texture coordinates",
                    tex.display()
                ),
            ));
        }
        let bytes = read_limited(tex).map_err(|source| MeshError::Io {
            path: tex.clone(),
            source,
        })?;
        if imported.mesh.texture.is_some() {
            imported.warnings.push(format!(
                "'{}': its own texture is replaced by '{}'",
                path.display(),
                tex.display()
            ));
        }
        imported.mesh.texture = Some(decode_texture(&bytes, tex, tex, Location::File)?);
    }
    let mesh = &mut imported.mesh;
    if options.scale != 1.0 {
        mesh.scale(options.scale);
    }
    if options.recentre {
        if let Some(b) = mesh.bounding_box() {
            mesh.translate(-b.centre());
        }
    }
    mesh.validate()?;
    if let Some(b) = mesh.bounding_box() {
        let extent = b.size().max();
        if extent > 5.0 {
            imported.warnings.push(format!(
                "'{}': the mesh is {extent:.1} units across; if it was scanned in millimetres use --scale 0.001 (centimetres: --scale 0.01), since vrprops works in metres",
                path.display()
            ));
        } else if extent < 0.005 {
            imported.warnings.push(format!(
                "'{}': the mesh is only {extent:.5} units across; if its unit is not metres, set --scale",
                path.display()
            ));
        }
    }
    Ok(())
}

/// Writes `mesh` to `path` in the format of its extension (`.glb` or `.ply`; PLY as binary
/// little-endian with 8-bit colours), atomically.
pub fn save(mesh: &Mesh, path: &Path) -> Result<(), MeshError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    match ext.as_str() {
        "glb" => write_glb(mesh, path),
        "ply" => write_ply(
            mesh,
            path,
            PlyEncoding::BinaryLittleEndian,
            PlyColour::Uchar,
        ),
        _ => Err(MeshError::UnsupportedFormat {
            path: path.to_path_buf(),
            extension: format!("{ext} (writing supports .glb and .ply)"),
        }),
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a reader
/// never sees a half-written file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MeshError> {
    crate::fsio::write_atomic(path, bytes).map_err(|source| MeshError::Write {
        path: path.to_path_buf(),
        source,
    })
}

impl Mesh {
    /// Number of render vertices.
    pub fn render_vertex_count(&self) -> usize {
        self.vertex_position.len()
    }

    /// True when render vertex `i` is position `i` for every `i` (no seams): writers then need
    /// not store the render-vertex-to-position map.
    pub fn has_identity_position_map(&self) -> bool {
        self.positions.len() == self.vertex_position.len()
            && self
                .vertex_position
                .iter()
                .enumerate()
                .all(|(i, &p)| i as u32 == p)
    }

    /// The position of each render vertex.
    pub fn render_positions(&self) -> Vec<Vec3> {
        self.vertex_position
            .iter()
            .map(|&p| self.positions[p as usize])
            .collect()
    }

    /// Bounding box of the positions, `None` for an empty mesh.
    pub fn bounding_box(&self) -> Option<Aabb> {
        Aabb::from_points(&self.positions)
    }

    /// Multiplies every coordinate and morph delta by `s`.
    pub fn scale(&mut self, s: f32) {
        for p in &mut self.positions {
            *p *= s;
        }
        for t in &mut self.morph_targets {
            for d in &mut t.deltas {
                *d *= s;
            }
        }
    }

    /// Moves every position by `t` (metres).
    pub fn translate(&mut self, t: Vec3) {
        for p in &mut self.positions {
            *p += t;
        }
    }

    /// The colour of render vertex `v` in sRGB `[0, 1]`: the texture sampled bilinearly at its UV
    /// when there is a texture, else its vertex colour, else `None`.
    pub fn colour_at_vertex(&self, v: usize) -> Option<[f32; 3]> {
        if let (Some(tex), Some(uvs)) = (&self.texture, &self.uvs) {
            let uv = uvs.get(v)?;
            return Some(tex.sample_bilinear(uv[0], uv[1]));
        }
        self.colours.as_ref()?.get(v).copied()
    }

    /// One colour per position (the mean over its render vertices), for stages that work on
    /// positions (ICP-colour, palettes). `None` when the mesh has neither texture nor colours.
    pub fn position_colours(&self) -> Option<Vec<[f32; 3]>> {
        if self.colours.is_none() && !(self.texture.is_some() && self.uvs.is_some()) {
            return None;
        }
        let mut sum = vec![[0.0f32; 4]; self.positions.len()];
        for v in 0..self.vertex_position.len() {
            let c = self.colour_at_vertex(v)?;
            let s = &mut sum[self.vertex_position[v] as usize];
            s[0] += c[0];
            s[1] += c[1];
            s[2] += c[2];
            s[3] += 1.0;
        }
        Some(
            sum.into_iter()
                .map(|s| {
                    let n = s[3].max(1.0);
                    [s[0] / n, s[1] / n, s[2] / n]
                })
                .collect(),
        )
    }

    /// Area-weighted vertex normals computed from the positions (smooth across UV seams), one per
    /// render vertex. Render vertices of degenerate regions get `+z`.
    pub fn compute_normals(&self) -> Vec<Vec3> {
        let mut acc = vec![Vec3::zeros(); self.positions.len()];
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertex_position[i as usize] as usize);
            let n = (self.positions[b] - self.positions[a])
                .cross(&(self.positions[c] - self.positions[a]));
            acc[a] += n;
            acc[b] += n;
            acc[c] += n;
        }
        self.vertex_position
            .iter()
            .map(|&p| acc[p as usize].try_normalize(1e-20).unwrap_or_else(Vec3::z))
            .collect()
    }

    /// A copy with the positions replaced (a deformed shape in the same vertex order).
    pub fn with_positions(&self, positions: Vec<Vec3>) -> Result<Mesh, MeshError> {
        if positions.len() != self.positions.len() {
            return Err(MeshError::Invalid(format!(
                "{} positions given for a mesh of {}",
                positions.len(),
                self.positions.len()
            )));
        }
        let mut m = self.clone();
        m.positions = positions;
        m.normals = None;
        m.validate()?;
        Ok(m)
    }

    /// Checks the invariants listed on [`Mesh`].
    pub fn validate(&self) -> Result<(), MeshError> {
        let np = self.positions.len();
        let nv = self.vertex_position.len();
        if np > MAX_VERTICES || nv > MAX_VERTICES {
            return Err(MeshError::Invalid(format!(
                "{np} positions / {nv} render vertices exceed the limit of {MAX_VERTICES}"
            )));
        }
        if self.triangles.len() > MAX_TRIANGLES {
            return Err(MeshError::Invalid(format!(
                "{} triangles exceed the limit of {MAX_TRIANGLES}",
                self.triangles.len()
            )));
        }
        if self.triangles.is_empty() {
            return Err(MeshError::Invalid("the mesh has no triangles".into()));
        }
        if let Some(i) = self
            .positions
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::Invalid(format!("position {i} is not finite")));
        }
        let mut used = vec![false; np];
        for (v, &p) in self.vertex_position.iter().enumerate() {
            match used.get_mut(p as usize) {
                Some(u) => *u = true,
                None => {
                    return Err(MeshError::Invalid(format!(
                        "render vertex {v} refers to position {p} of {np}"
                    )))
                }
            }
        }
        if let Some(p) = used.iter().position(|u| !u) {
            return Err(MeshError::Invalid(format!(
                "position {p} is used by no render vertex"
            )));
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&i) = tri.iter().find(|&&i| i as usize >= nv) {
                return Err(MeshError::Invalid(format!(
                    "triangle {t} refers to render vertex {i} of {nv}"
                )));
            }
        }
        fn check_len<T>(name: &str, a: &Option<Vec<T>>, nv: usize) -> Result<(), MeshError> {
            match a {
                Some(v) if v.len() != nv => Err(MeshError::Invalid(format!(
                    "{} {name} for {nv} render vertices",
                    v.len()
                ))),
                _ => Ok(()),
            }
        }
        check_len("normals", &self.normals, nv)?;
        check_len("uvs", &self.uvs, nv)?;
        check_len("colours", &self.colours, nv)?;
        let finite = |x: &[f32]| x.iter().all(|c| c.is_finite());
        if let Some(n) = &self.normals {
            if let Some(i) = n.iter().position(|v| !finite(v.as_slice())) {
                return Err(MeshError::Invalid(format!("normal {i} is not finite")));
            }
        }
        if let Some(u) = &self.uvs {
            if let Some(i) = u.iter().position(|v| !finite(v)) {
                return Err(MeshError::Invalid(format!("uv {i} is not finite")));
            }
        }
        if let Some(c) = &self.colours {
            if let Some(i) = c
                .iter()
                .position(|v| !v.iter().all(|x| (0.0..=1.0).contains(x)))
            {
                return Err(MeshError::Invalid(format!("colour {i} is outside [0, 1]")));
            }
        }
        if self.texture.is_some() && self.uvs.is_none() {
            return Err(MeshError::Invalid(
                "the mesh has a texture but no texture coordinates".into(),
            ));
        }
        if let Some(t) = &self.texture {
            if t.image.width() == 0 || t.image.height() == 0 {
                return Err(MeshError::Invalid("the texture is empty".into()));
            }
        }
        if self.morph_targets.len() > MAX_MORPH_TARGETS {
            return Err(MeshError::Invalid(format!(
                "{} morph targets exceed the limit of {MAX_MORPH_TARGETS}",
                self.morph_targets.len()
            )));
        }
        for t in &self.morph_targets {
            if t.deltas.len() != np {
                return Err(MeshError::Invalid(format!(
                    "morph target '{}' has {} deltas for {np} positions",
                    t.name,
                    t.deltas.len()
                )));
            }
            if t.deltas.iter().any(|d| !finite(d.as_slice())) {
                return Err(MeshError::Invalid(format!(
                    "morph target '{}' has a non-finite delta",
                    t.name
                )));
            }
        }
        Ok(())
    }
}

impl Texture {
    /// Bilinear sample at `(u, v)` (glTF convention, repeat wrapping), sRGB `[0, 1]`.
    pub fn sample_bilinear(&self, u: f32, v: f32) -> [f32; 3] {
        let (w, h) = (self.image.width() as usize, self.image.height() as usize);
        if w == 0 || h == 0 || !u.is_finite() || !v.is_finite() {
            return [0.0; 3];
        }
        let x = u.rem_euclid(1.0) * w as f32 - 0.5;
        let y = v.rem_euclid(1.0) * h as f32 - 0.5;
        let (xf, yf) = (x.floor(), y.floor());
        let (fx, fy) = (x - xf, y - yf);
        // Repeat wrapping: floor is in [-1, w - 1], so one conditional add/wrap suffices.
        let wrap = |i: f32, n: usize| -> (usize, usize) {
            let i = i as i64;
            let a = if i < 0 {
                n - 1
            } else {
                (i as usize).min(n - 1)
            };
            let b = if a + 1 >= n { 0 } else { a + 1 };
            (a, b)
        };
        let (x0, x1) = wrap(xf, w);
        let (y0, y1) = wrap(yf, h);
        let raw = self.image.as_raw();
        let px = |xi: usize, yi: usize| -> [f32; 3] {
            let o = 3 * (yi * w + xi);
            match raw.get(o..o + 3) {
                Some(p) => [f32::from(p[0]), f32::from(p[1]), f32::from(p[2])],
                None => [0.0; 3],
            }
        };
        let (a, b, c, d) = (px(x0, y0), px(x1, y0), px(x0, y1), px(x1, y1));
        let mut out = [0.0; 3];
        for i in 0..3 {
            let top = a[i] + (b[i] - a[i]) * fx;
            let bot = c[i] + (d[i] - c[i]) * fx;
            out[i] = (top + (bot - top) * fy) * (1.0 / 255.0);
        }
        out
    }
}

/// The file a relative reference in `base_file` points to (`\` accepted as a separator).
pub(crate) fn resolve_relative(base_file: &Path, reference: &str) -> Result<PathBuf, String> {
    let cleaned = reference.replace('\\', "/");
    let r = Path::new(&cleaned);
    // A mesh (a prop's above all, which users share) may only name files in its own folder or
    // below: no absolute paths, no way up.
    let inside = r.components().all(|c| {
        matches!(
            c,
            std::path::Component::Normal(_) | std::path::Component::CurDir
        )
    });
    if !inside || cleaned.is_empty() {
        return Err(format!(
            "'{reference}' is not a file beside the mesh or in a folder below it (absolute paths \
             and '..' are refused); copy the file next to the mesh and name it relatively"
        ));
    }
    Ok(base_file.parent().unwrap_or(Path::new("")).join(r))
}

/// Decodes a texture image (PNG or JPEG) with the image crate's allocation limits.
pub(crate) fn decode_texture(
    bytes: &[u8],
    file: &Path,
    referenced_from: &Path,
    location: Location,
) -> Result<Texture, MeshError> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| {
            MeshError::format(
                referenced_from,
                location,
                Problem::Unsupported,
                format!("texture '{}': {e}", file.display()),
            )
        })?;
    let img = reader.decode().map_err(|e| {
        MeshError::format(
            referenced_from,
            location,
            Problem::Unsupported,
            format!(
                "cannot decode texture '{}': {e} (use PNG or JPEG)",
                file.display()
            ),
        )
    })?;
    Ok(Texture {
        image: img.to_rgb8(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn triangle() -> Mesh {
        Mesh {
            positions: vec![Vec3::zeros(), Vec3::x(), Vec3::y()],
            vertex_position: vec![0, 1, 2],
            triangles: vec![[0, 1, 2]],
            ..Default::default()
        }
    }

    #[test]
    fn validate_catches_broken_invariants() {
        assert!(triangle().validate().is_ok());
        let mut m = triangle();
        m.triangles[0][2] = 3;
        assert!(m.validate().is_err());
        let mut m = triangle();
        m.positions.push(Vec3::z());
        assert!(m.validate().unwrap_err().to_string().contains("used by no"));
        let mut m = triangle();
        m.positions[1].x = f32::NAN;
        assert!(m.validate().is_err());
        let mut m = triangle();
        m.colours = Some(vec![[0.5; 3]; 2]);
        assert!(m.validate().is_err());
        let mut m = triangle();
        m.triangles.clear();
        assert!(m.validate().is_err());
    }

    #[test]
    fn normals_point_out_of_ccw_triangles() {
        let n = triangle().compute_normals();
        assert_eq!(n, vec![Vec3::z(); 3]);
    }

    #[test]
    fn bilinear_sampling_hits_pixel_centres() {
        let mut img = image::RgbImage::new(2, 1);
        img.put_pixel(0, 0, image::Rgb([0, 0, 0]));
        img.put_pixel(1, 0, image::Rgb([255, 255, 255]));
        let t = Texture { image: img };
        assert_eq!(t.sample_bilinear(0.25, 0.5), [0.0; 3]);
        assert_eq!(t.sample_bilinear(0.75, 0.5), [1.0; 3]);
        assert_eq!(t.sample_bilinear(0.5, 0.5), [0.5; 3]);
    }

    #[test]
    fn colour_prefers_texture_then_vertex_colour() {
        let mut m = triangle();
        assert_eq!(m.colour_at_vertex(0), None);
        m.colours = Some(vec![[0.25, 0.5, 1.0]; 3]);
        assert_eq!(m.colour_at_vertex(1), Some([0.25, 0.5, 1.0]));
        m.uvs = Some(vec![[0.5, 0.5]; 3]);
        m.texture = Some(Texture {
            image: image::RgbImage::from_pixel(1, 1, image::Rgb([255, 0, 0])),
        });
        assert_eq!(m.colour_at_vertex(1), Some([1.0, 0.0, 0.0]));
        assert_eq!(m.position_colours().unwrap()[2], [1.0, 0.0, 0.0]);
    }
}
