//! CPU rasteriser for synthetic RGB-D frames: what a depth camera sees of a prop at a pose.
//!
//! Pinhole camera from [`crate::camera::Intrinsics`] (distortion applied per vertex), z-buffer,
//! perspective-correct interpolation, base-colour texture with bilinear filtering or vertex
//! colours, back faces culled, Lambert + ambient shading in linear light with a movable
//! directional light and an optional Blinn-Phong highlight (glossy props, room lights). Output: RGB8, depth in u16 millimetres (0 = no object, like the D435) and
//! the object mask. Pixel centres sit at integer pixel coordinates (OpenCV).
//!
//! Frames: `pose` maps the mesh frame to the camera frame (`x_cam = R x + T`, OpenCV camera axes).
//! Threading: [`render`] runs on the calling thread and allocates only its output; render many
//! frames in parallel with [`render_batch`].

pub mod files;

use crate::camera::Intrinsics;
use crate::math::{Quat, Vec2, Vec3};
use crate::mesh::{linear_to_srgb, srgb_to_linear, Mesh};
use rayon::prelude::*;

/// Errors of rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Unusable input.
    #[error("cannot render: {0}")]
    Invalid(String),
}

/// Object-to-camera pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation (mesh frame to camera frame).
    pub rotation: Quat,
    /// Translation, metres, camera frame.
    pub translation: Vec3,
}

/// Lighting and background.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Direction towards the light, camera frame (normalised here).
    pub light: Vec3,
    /// Ambient term, fraction of the albedo.
    pub ambient: f32,
    /// Diffuse term, fraction of the albedo.
    pub diffuse: f32,
    /// Background colour, sRGB 8-bit (a green screen by default).
    pub background: [u8; 3],
    /// Colour of the light, linear RGB multipliers of ambient and diffuse (white: `[1, 1, 1]`).
    pub light_colour: [f32; 3],
    /// Blinn-Phong highlight strength, linear light added on top of the albedo's shading
    /// (0: matte, the default).
    pub specular: f32,
    /// Blinn-Phong exponent of the highlight (larger: smaller, sharper highlights).
    pub shininess: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            light: Vec3::new(-0.3, -0.6, -1.0),
            ambient: 0.35,
            diffuse: 0.75,
            background: [40, 170, 60],
            light_colour: [1.0; 3],
            specular: 0.0,
            shininess: 32.0,
        }
    }
}

/// A rendered frame, row-major, row 0 at the top (`Default`: empty, for buffers that
/// [`render_into`] sizes).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Frame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
    /// Depth, millimetres, 0 where the object is absent.
    pub depth: Vec<u16>,
    /// 255 on the object, 0 elsewhere.
    pub mask: Vec<u8>,
}

/// Positions of `mesh` deformed by morph-target `weights` (one per target, missing ones 0).
pub fn deform(mesh: &Mesh, weights: &[f32]) -> Result<Vec<Vec3>, RenderError> {
    let mut p = Vec::new();
    deform_into(mesh, weights, &mut p)?;
    Ok(p)
}

/// [`deform`] into `out` (cleared first), reusing its allocation.
pub fn deform_into(mesh: &Mesh, weights: &[f32], out: &mut Vec<Vec3>) -> Result<(), RenderError> {
    if weights.len() > mesh.morph_targets.len() {
        return Err(RenderError::Invalid(format!(
            "{} weights for {} morph targets",
            weights.len(),
            mesh.morph_targets.len()
        )));
    }
    if weights.iter().any(|w| !w.is_finite()) {
        return Err(RenderError::Invalid("a weight is not finite".into()));
    }
    out.clear();
    out.extend_from_slice(&mesh.positions);
    for (t, &w) in mesh.morph_targets.iter().zip(weights) {
        if w != 0.0 {
            for (q, d) in out.iter_mut().zip(&t.deltas) {
                *q += d * w;
            }
        }
    }
    Ok(())
}

/// The window of `camera`'s image that `positions` (object frame, metres) cover at `pose`:
/// `[x0, y0, width, height]` in pixels, containing every pixel [`render_into`] can draw for them
/// (plus `pad` pixels), clipped to the image; `None` when none of it is in view.
pub fn covered_window(
    positions: &[Vec3],
    pose: &Pose,
    camera: &Intrinsics,
    pad: u32,
) -> Option<[u32; 4]> {
    let (mut lo, mut hi) = (Vec2::repeat(f32::INFINITY), Vec2::repeat(f32::NEG_INFINITY));
    for p in positions {
        let c = pose.rotation * p + pose.translation;
        // The renderer skips triangles with a vertex this near, so such vertices draw nothing.
        if c.z <= 1e-3 {
            continue;
        }
        if let Some(q) = camera.project(&c) {
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
    }
    if !(lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite()) {
        return None;
    }
    let (w, h) = (camera.width as f32, camera.height as f32);
    let x0 = (lo.x.floor() - pad as f32).max(0.0);
    let y0 = (lo.y.floor() - pad as f32).max(0.0);
    let x1 = (hi.x.ceil() + pad as f32).min(w - 1.0);
    let y1 = (hi.y.ceil() + pad as f32).min(h - 1.0);
    (x0 <= x1 && y0 <= y1).then(|| {
        [
            x0 as u32,
            y0 as u32,
            (x1 - x0) as u32 + 1,
            (y1 - y0) as u32 + 1,
        ]
    })
}

/// True when some position's render vertices carry different normals (hard edges, as on a box):
/// such meshes are shaded with face normals, others with smooth normals.
fn has_hard_edges(mesh: &Mesh) -> bool {
    let Some(n) = &mesh.normals else { return false };
    let mut first: Vec<Option<Vec3>> = vec![None; mesh.positions.len()];
    for (v, &p) in mesh.vertex_position.iter().enumerate() {
        match first[p as usize] {
            None => first[p as usize] = Some(n[v]),
            Some(m) if (m - n[v]).norm() > 1e-3 => return true,
            _ => {}
        }
    }
    false
}

/// sRGB 8-bit level to linear `[0, 1]`.
fn srgb8_to_linear_table() -> &'static [f32; 256] {
    static T: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    T.get_or_init(|| std::array::from_fn(|k| srgb_to_linear(k as f32 / 255.0)))
}

/// Entries of the linear-to-sRGB8 table: fine enough that the result is the correctly rounded
/// level or its neighbour (the sRGB curve's steepest slope is 12.92 at 0).
const TO_SRGB_STEPS: usize = 1 << 14;

/// Linear `[0, 1]` (index `l * (TO_SRGB_STEPS - 1)`) to sRGB 8-bit.
fn linear_to_srgb8_table() -> &'static [u8] {
    static T: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        (0..TO_SRGB_STEPS)
            .map(|i| {
                let l = i as f32 / (TO_SRGB_STEPS - 1) as f32;
                (linear_to_srgb(l) * 255.0).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    })
}

/// Linear `[0, 1]` (clamped) to sRGB 8-bit through a table: the correctly rounded level or its
/// neighbour, without a `powf`.
#[inline]
pub fn encode_srgb8(l: f32) -> u8 {
    to_srgb8(linear_to_srgb8_table(), l)
}

/// sRGB 8-bit to linear `[0, 1]` through a table.
#[inline]
pub fn decode_srgb8(v: u8) -> f32 {
    srgb8_to_linear_table()[v as usize]
}

/// [`srgb_to_linear`] by table for the 8-bit levels (`k / 255`, the colours meshes carry), so
/// a frame does not pay three `powf` per vertex; exactly equal to it everywhere.
#[inline]
fn srgb_to_linear_fast(table: &[f32; 256], v: f32) -> f32 {
    let k = (v * 255.0).round();
    if (0.0..=255.0).contains(&k) && k / 255.0 == v {
        table[k as usize]
    } else {
        srgb_to_linear(v)
    }
}

#[inline]
fn to_srgb8(table: &[u8], l: f32) -> u8 {
    let i = (l.clamp(0.0, 1.0) * (TO_SRGB_STEPS - 1) as f32 + 0.5) as usize;
    table.get(i).copied().unwrap_or(255)
}

/// Renders `mesh` with `positions` (e.g. from [`deform`]; `None`: the mesh's own) at `pose`.
///
/// Allocates the frame; use [`render_into`] to reuse one.
pub fn render(
    mesh: &Mesh,
    positions: Option<&[Vec3]>,
    pose: &Pose,
    camera: &Intrinsics,
    opt: &RenderOptions,
) -> Result<Frame, RenderError> {
    let mut frame = Frame::default();
    let mut zbuf = Vec::new();
    render_into(mesh, positions, pose, camera, opt, &mut frame, &mut zbuf)?;
    Ok(frame)
}

/// Renders into `frame` (resized to the camera's image size), reusing its buffers and the
/// z-buffer scratch `zbuf` (camera-frame z per pixel, metres), so that a loop allocates nothing
/// per frame but small per-vertex arrays.
pub fn render_into(
    mesh: &Mesh,
    positions: Option<&[Vec3]>,
    pose: &Pose,
    camera: &Intrinsics,
    opt: &RenderOptions,
    frame: &mut Frame,
    zbuf: &mut Vec<f32>,
) -> Result<(), RenderError> {
    let pos = checked_positions(mesh, positions, camera)?;
    let (w, h) = (camera.width as usize, camera.height as usize);
    clear_target(frame, zbuf, camera);
    frame.rgb.resize(3 * w * h, 0);
    for px in frame.rgb.chunks_exact_mut(3) {
        px.copy_from_slice(&opt.background);
    }
    let (cam, proj) = camera_space(pos, pose, camera);
    let flat = has_hard_edges(mesh);
    let smooth: Vec<Vec3> = if flat {
        Vec::new()
    } else {
        let mut acc = vec![Vec3::zeros(); cam.len()];
        for t in &mesh.triangles {
            let p = t.map(|v| mesh.vertex_position[v as usize] as usize);
            let n = (cam[p[1]] - cam[p[0]]).cross(&(cam[p[2]] - cam[p[0]]));
            for &i in &p {
                acc[i] += n;
            }
        }
        acc.into_iter()
            .map(|n| n.try_normalize(1e-30).unwrap_or_else(Vec3::z))
            .collect()
    };
    let light = opt.light.try_normalize(1e-12).unwrap_or_else(|| -Vec3::z());
    let lin = srgb8_to_linear_table();
    let out_table = linear_to_srgb8_table();
    let texture = mesh.texture.as_ref().zip(mesh.uvs.as_ref());
    // Vertex colours interpolated in linear light.
    let colours: Option<Vec<[f32; 3]>> = if texture.is_some() {
        None
    } else {
        mesh.colours.as_ref().map(|c| {
            c.iter()
                .map(|c| c.map(|v| srgb_to_linear_fast(lin, v)))
                .collect()
        })
    };
    let lc = opt.light_colour;
    let rgb = &mut frame.rgb;
    rasterise(mesh, &cam, &proj, (w, h), zbuf, |f: &Fragment| {
        let (vi, pi, fnorm, (x, y)) = (f.vi, f.pi, f.normal, f.pixel);
        let (b0, b1, b2) = f.bary;
        let albedo: [f32; 3] = if let Some((tex, uv)) = texture {
            let u = uv[vi[0]][0] * b0 + uv[vi[1]][0] * b1 + uv[vi[2]][0] * b2;
            let v = uv[vi[0]][1] * b0 + uv[vi[1]][1] * b1 + uv[vi[2]][1] * b2;
            tex.sample_bilinear(u, v)
                .map(|c| lin[((c * 255.0 + 0.5) as usize).min(255)])
        } else if let Some(col) = &colours {
            let (c0, c1, c2) = (col[vi[0]], col[vi[1]], col[vi[2]]);
            std::array::from_fn(|k| c0[k] * b0 + c1[k] * b1 + c2[k] * b2)
        } else {
            [0.5; 3]
        };
        let n = if flat {
            fnorm
        } else {
            (smooth[pi[0]] * b0 + smooth[pi[1]] * b1 + smooth[pi[2]] * b2)
                .try_normalize(1e-12)
                .unwrap_or(fnorm)
        };
        let ndl = n.dot(&light);
        let shade = opt.ambient + opt.diffuse * ndl.max(0.0);
        // The half vector between the light and the view direction (towards the camera).
        let highlight = if opt.specular > 0.0 && ndl > 0.0 {
            let view = -Vec3::new(
                (x as f32 - camera.cx) / camera.fx,
                (y as f32 - camera.cy) / camera.fy,
                1.0,
            )
            .normalize();
            let half = (view + light).try_normalize(1e-12).unwrap_or(view);
            opt.specular * n.dot(&half).max(0.0).powf(opt.shininess)
        } else {
            0.0
        };
        for k in 0..3 {
            rgb[3 * f.index + k] = to_srgb8(out_table, (albedo[k] * shade + highlight) * lc[k]);
        }
    });
    write_depth(frame, zbuf);
    Ok(())
}

/// [`render_into`] without colour: only `frame.depth` and `frame.mask` (the same values), with
/// `frame.rgb` left empty; for tests that need the prop's surface, not its look (the
/// tracker's occluder test), at a fraction of the cost.
pub fn render_depth_into(
    mesh: &Mesh,
    positions: Option<&[Vec3]>,
    pose: &Pose,
    camera: &Intrinsics,
    frame: &mut Frame,
    zbuf: &mut Vec<f32>,
) -> Result<(), RenderError> {
    let pos = checked_positions(mesh, positions, camera)?;
    let (w, h) = (camera.width as usize, camera.height as usize);
    clear_target(frame, zbuf, camera);
    frame.rgb.clear();
    let (cam, proj) = camera_space(pos, pose, camera);
    rasterise(mesh, &cam, &proj, (w, h), zbuf, |_| {});
    write_depth(frame, zbuf);
    Ok(())
}

/// The positions to draw (`positions`, or the mesh's own), checked against the mesh and the
/// camera.
fn checked_positions<'a>(
    mesh: &'a Mesh,
    positions: Option<&'a [Vec3]>,
    camera: &Intrinsics,
) -> Result<&'a [Vec3], RenderError> {
    camera
        .validate()
        .map_err(|e| RenderError::Invalid(e.to_string()))?;
    let pos = positions.unwrap_or(&mesh.positions);
    if pos.len() != mesh.positions.len() {
        return Err(RenderError::Invalid(format!(
            "{} positions for a mesh of {}",
            pos.len(),
            mesh.positions.len()
        )));
    }
    Ok(pos)
}

/// `pos` in the camera frame at `pose`, and projected (`None` for a vertex too near to draw).
fn camera_space(pos: &[Vec3], pose: &Pose, camera: &Intrinsics) -> (Vec<Vec3>, Vec<Option<Vec2>>) {
    let r = pose.rotation;
    let cam: Vec<Vec3> = pos.iter().map(|p| r * p + pose.translation).collect();
    let proj = cam
        .iter()
        .map(|p| if p.z > 1e-3 { camera.project(p) } else { None })
        .collect();
    (cam, proj)
}

/// Sizes `frame` to the camera's image and clears its depth, mask and the z-buffer.
fn clear_target(frame: &mut Frame, zbuf: &mut Vec<f32>, camera: &Intrinsics) {
    let n = camera.width as usize * camera.height as usize;
    frame.width = camera.width;
    frame.height = camera.height;
    frame.depth.clear();
    frame.depth.resize(n, 0);
    frame.mask.clear();
    frame.mask.resize(n, 0);
    zbuf.clear();
    zbuf.resize(n, f32::INFINITY);
}

/// The depth (millimetres, at least 1) and mask of every pixel the z-buffer holds a surface at.
fn write_depth(frame: &mut Frame, zbuf: &[f32]) {
    for ((d, m), &z) in frame.depth.iter_mut().zip(&mut frame.mask).zip(zbuf) {
        if z.is_finite() {
            *d = (z * 1000.0).round().clamp(1.0, 65535.0) as u16;
            *m = 255;
        }
    }
}

/// A pixel that a front face wins in the z-buffer.
struct Fragment {
    /// The triangle's corners (indices into the mesh's attributes).
    vi: [usize; 3],
    /// Their positions' indices.
    pi: [usize; 3],
    /// The face's unit normal, camera frame.
    normal: Vec3,
    /// Perspective-correct barycentric weights.
    bary: (f32, f32, f32),
    /// Pixel coordinates.
    pixel: (i64, i64),
    /// Index of the pixel in the image.
    index: usize,
}

/// Scan-converts the front faces of `mesh` (vertices `cam` in the camera frame, projected to
/// `proj`) into the `w x h` z-buffer `zbuf` (metres), calling `shade` for every fragment that
/// is nearer than what the pixel holds (a later nearer fragment overwrites it).
fn rasterise(
    mesh: &Mesh,
    cam: &[Vec3],
    proj: &[Option<Vec2>],
    (w, h): (usize, usize),
    zbuf: &mut [f32],
    mut shade: impl FnMut(&Fragment),
) {
    for t in &mesh.triangles {
        let vi = t.map(|v| v as usize);
        let pi = vi.map(|v| mesh.vertex_position[v] as usize);
        let (Some(a), Some(b), Some(c)) = (proj[pi[0]], proj[pi[1]], proj[pi[2]]) else {
            continue;
        };
        let (ca, cb, cc) = (cam[pi[0]], cam[pi[1]], cam[pi[2]]);
        let face_n = (cb - ca).cross(&(cc - ca));
        if face_n.dot(&ca) >= 0.0 {
            continue; // back face (or edge-on)
        }
        let area = (b - a).perp(&(c - a));
        if area.abs() < 1e-12 {
            continue;
        }
        let x0 = a.x.min(b.x).min(c.x).ceil().max(0.0) as i64;
        let x1 = (a.x.max(b.x).max(c.x).floor() as i64).min(w as i64 - 1);
        let y0 = a.y.min(b.y).min(c.y).ceil().max(0.0) as i64;
        let y1 = (a.y.max(b.y).max(c.y).floor() as i64).min(h as i64 - 1);
        if x0 > x1 || y0 > y1 {
            continue;
        }
        let normal = face_n.normalize();
        let iz = [1.0 / ca.z, 1.0 / cb.z, 1.0 / cc.z];
        let inv_area = 1.0 / area;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let p = Vec2::new(x as f32, y as f32);
                let l0 = (c - b).perp(&(p - b)) * inv_area;
                let l1 = (a - c).perp(&(p - c)) * inv_area;
                let l2 = 1.0 - l0 - l1;
                if l0 < 0.0 || l1 < 0.0 || l2 < 0.0 {
                    continue;
                }
                // Perspective-correct weights.
                let (q0, q1, q2) = (l0 * iz[0], l1 * iz[1], l2 * iz[2]);
                let s = q0 + q1 + q2;
                let z = 1.0 / s;
                let index = y as usize * w + x as usize;
                if z >= zbuf[index] {
                    continue;
                }
                zbuf[index] = z;
                shade(&Fragment {
                    vi,
                    pi,
                    normal,
                    bary: (q0 / s, q1 / s, q2 / s),
                    pixel: (x, y),
                    index,
                });
            }
        }
    }
}

/// One frame to render in a batch.
#[derive(Debug, Clone)]
pub struct Job {
    /// Morph-target weights.
    pub weights: Vec<f32>,
    /// Pose.
    pub pose: Pose,
}

/// Renders many frames of `mesh` in parallel (rayon), in the order of `jobs`.
pub fn render_batch(
    mesh: &Mesh,
    jobs: &[Job],
    camera: &Intrinsics,
    opt: &RenderOptions,
) -> Result<Vec<Frame>, RenderError> {
    jobs.par_iter()
        .map(|j| {
            let p = deform(mesh, &j.weights)?;
            render(mesh, Some(&p), &j.pose, camera, opt)
        })
        .collect()
}

impl Frame {
    /// Mean pixel position of the mask (Eq. 4), `None` if empty.
    pub fn mask_centroid(&self) -> Option<Vec2> {
        let (mut sx, mut sy, mut n) = (0f64, 0f64, 0u64);
        for (i, &m) in self.mask.iter().enumerate() {
            if m != 0 {
                sx += (i % self.width as usize) as f64;
                sy += (i / self.width as usize) as f64;
                n += 1;
            }
        }
        (n > 0).then(|| Vec2::new((sx / n as f64) as f32, (sy / n as f64) as f32))
    }
}
