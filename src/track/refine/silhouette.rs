//! The free-space image of an observation, for the fit's silhouette term.
//!
//! Why: the depth points pair with the model (data to model) but nothing says where the model
//! must not be. Seen edge-on, a box-like prop shows one thin face whose points a pose turned tens
//! of degrees explains about as well, with the rest of the model sticking out past the mask
//! into space where the camera sees the background behind it; the state fit slid into such
//! poses on runs of 10-30 frames (docs/results.md). Model points that project outside the mask
//! where the depth there is further than the model point (free space) are pulled toward the
//! mask by their image distance to it, converted to metres at their depth: the free-space
//! constraint of model-based trackers (DART, Schmidt et al. 2014; the silhouette term of hand
//! trackers, htrack, Tagliasacchi et al. 2015), here on a distance transform of the mask.
//! Pixels nearer than the model point (a hand, an occluder) or without depth are no evidence and
//! add nothing.

use crate::camera::Intrinsics;
use crate::math::Vec3;

/// The mask's bounding box is widened by this many pixels on each side: a model point further
/// out adds nothing (about 3.5 cm at 0.43 m, past the fit's correspondence gate).
pub(super) const MARGIN_PX: usize = 40;

/// Image distances to the mask up to this many pixels are taken as the mask's own ragged edge
/// (edge pixels left out of the mask by segmentation and the depth's flying pixels, and the
/// distance's own cell).
const DEAD_ZONE_PX: f32 = 2.0;

/// The distance transform is of cells of this many pixels square: a quarter of the work of a
/// full-resolution one (its passes are a serial chain per row), at a resolution well within the
/// dead zone.
const CELL: usize = 2;

/// Depth further than the model point by this much is free space, metres (the D435's noise at
/// 1 m is a few millimetres; the props are a few centimetres deep).
const FREE_MARGIN_M: f32 = 0.02;

/// Over the widened mask box: per cell of [`CELL`] pixels the distance (cells, 3-4 chamfer) to
/// the nearest cell with a class code, and per pixel the raw depth. Buffers reused frame to
/// frame.
#[derive(Debug, Clone, Default)]
pub(super) struct Silhouette {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
    dist: Vec<f32>,
    depth: Vec<u16>,
    scale: f32,
    intrinsics: Option<Intrinsics>,
}

/// A model point's silhouette residual: `r` metres (image distance past the dead zone times
/// depth over focal length) and `g`, its gradient with respect to the camera-frame point
/// (dimensionless; the change of the depth factor left out).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Violation {
    pub r: f32,
    pub g: Vec3,
}

impl Silhouette {
    /// Empties it (no free-space evidence: the term adds nothing).
    pub fn clear(&mut self) {
        self.w = 0;
        self.h = 0;
        self.intrinsics = None;
    }

    /// The box `[x0, x1] x [y0, y1]` (the mask's bounds) widened by [`MARGIN_PX`] and clipped to
    /// the `width x height` frame, its distance transform to the pixels with a code and its
    /// depth (raw units, `scale` metres each).
    #[allow(clippy::too_many_arguments)]
    pub fn fill(
        &mut self,
        codes: &[u8],
        depth: &[u16],
        width: usize,
        height: usize,
        (x0, x1, y0, y1): (usize, usize, usize, usize),
        scale: f32,
        intrinsics: &Intrinsics,
    ) {
        let bx0 = x0.saturating_sub(MARGIN_PX);
        let by0 = y0.saturating_sub(MARGIN_PX);
        let bx1 = (x1 + MARGIN_PX).min(width.saturating_sub(1));
        let by1 = (y1 + MARGIN_PX).min(height.saturating_sub(1));
        if bx1 < bx0 || by1 < by0 || codes.len() < width * height || depth.len() < width * height {
            self.clear();
            return;
        }
        let (w, h) = (bx1 - bx0 + 1, by1 - by0 + 1);
        (self.x0, self.y0, self.w, self.h) = (bx0, by0, w, h);
        self.scale = scale;
        self.intrinsics = Some(*intrinsics);
        self.depth.clear();
        for y in by0..=by1 {
            let row = y * width;
            self.depth.extend_from_slice(&depth[row + bx0..=row + bx1]);
        }
        // Cells of CELL x CELL pixels, a cell a seed when any of its pixels has a code, inside a
        // border of one infinite cell all round (the chamfer passes need no bounds tests).
        let (cw, ch) = (w.div_ceil(CELL), h.div_ceil(CELL));
        let pw = cw + 2;
        self.dist.clear();
        self.dist.resize(pw * (ch + 2), f32::INFINITY);
        for (yy, y) in (by0..=by1).enumerate() {
            let row = &codes[y * width + bx0..=y * width + bx1];
            let out = &mut self.dist[(yy / CELL + 1) * pw + 1..(yy / CELL + 1) * pw + 1 + cw];
            for (o, c) in out.iter_mut().zip(row.chunks(CELL)) {
                if c.iter().any(|&k| k != 0) {
                    *o = 0.0;
                }
            }
        }
        chamfer(&mut self.dist, pw, ch + 2);
    }

    /// The residual of a model point at `p` (camera frame, metres) that projects outside the
    /// mask onto free space; `None` inside the mask, its dead zone, outside the box, or where
    /// the pixel is nearer than the point or has no depth.
    pub fn violation(&self, p: &Vec3) -> Option<Violation> {
        let k = self.intrinsics.as_ref()?;
        if p.z <= 0.05 {
            return None;
        }
        let px = k.project(p)?;
        let (u, v) = (px.x - self.x0 as f32, px.y - self.y0 as f32);
        // Nearest pixel without a libm call (u, v >= 0 past the first test).
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (iu, iv) = ((u + 0.5) as usize, (v + 0.5) as usize);
        if iu >= self.w || iv >= self.h {
            return None;
        }
        let raw = self.depth[iv * self.w + iu];
        if raw == 0 || f32::from(raw) * self.scale < p.z + FREE_MARGIN_M {
            return None;
        }
        // The cell, its centre at CELL (c + 1/2) pixels, in the padded grid.
        let cs = CELL as f32;
        let (uc, vc) = (u / cs - 0.5, v / cs - 0.5);
        let (cu, cv) = ((uc + 0.5) as usize, (vc + 0.5) as usize);
        let pw = self.w.div_ceil(CELL) + 2;
        let i = (cv + 1) * pw + cu + 1;
        let d = self.dist[i];
        if !d.is_finite() {
            return None;
        }
        let gx = 0.5 * (self.dist[i + 1] - self.dist[i - 1]);
        let gy = 0.5 * (self.dist[i + pw] - self.dist[i - pw]);
        if !(gx.is_finite() && gy.is_finite()) {
            return None;
        }
        let dpx = cs * (d + gx * (uc - cu as f32) + gy * (vc - cv as f32)) - DEAD_ZONE_PX;
        if dpx <= 0.0 {
            return None;
        }
        let f = 0.5 * (k.fx + k.fy);
        let r = dpx * p.z / f;
        // d(pixel)/d(point) of the pinhole, times z / f: the image gradient in metres per metre.
        let g = Vec3::new(
            gx * k.fx / f,
            gy * k.fy / f,
            -(gx * k.fx * p.x + gy * k.fy * p.y) / (f * p.z),
        );
        Some(Violation { r, g })
    }
}

/// Two-pass 3-4 chamfer distance transform in place (`w x h`, row-major) of the interior of a
/// grid whose border cells are infinite: 0 on the seeds, infinity elsewhere on entry; about the
/// Euclidean distance in pixels on exit (within 8%).
fn chamfer(d: &mut [f32], w: usize, h: usize) {
    const A: f32 = 1.0;
    const B: f32 = 4.0 / 3.0;
    if w < 3 || h < 3 || d.len() < w * h {
        return;
    }
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let up = (d[i - w] + A).min(d[i - w - 1] + B).min(d[i - w + 1] + B);
            d[i] = d[i].min(d[i - 1] + A).min(up);
        }
    }
    for y in (1..h - 1).rev() {
        for x in (1..w - 1).rev() {
            let i = y * w + x;
            let down = (d[i + w] + A).min(d[i + w + 1] + B).min(d[i + w - 1] + B);
            d[i] = d[i].min(d[i + 1] + A).min(down);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            width: 200,
            height: 100,
            fx: 500.0,
            fy: 500.0,
            cx: 100.0,
            cy: 50.0,
            distortion: Default::default(),
        }
    }

    #[test]
    fn chamfer_distances_are_near_euclidean() {
        // 41 x 41 inside a border of one cell.
        let (w, h) = (43, 43);
        let mut d = vec![f32::INFINITY; w * h];
        d[21 * w + 21] = 0.0;
        chamfer(&mut d, w, h);
        for (x, y) in [(30, 20), (20, 5), (35, 35), (0, 0)] {
            let e = (((x as f32) - 20.0).powi(2) + ((y as f32) - 20.0).powi(2)).sqrt();
            let got = d[(y + 1) * w + x + 1];
            assert!((got - e).abs() <= 0.09 * e, "({x},{y}): {got} vs {e}");
        }
    }

    /// A mask over x in [90, 110], y in [40, 60] at 0.5 m in front of a wall at 1 m, with a
    /// "hand" at 0.3 m over x in [130, 140].
    fn scene() -> Silhouette {
        let k = intrinsics();
        let (w, h) = (200usize, 100usize);
        let mut codes = vec![0u8; w * h];
        let mut depth = vec![1000u16; w * h];
        for y in 40..=60 {
            for x in 90..=110 {
                codes[y * w + x] = 1;
                depth[y * w + x] = 500;
            }
            for x in 130..=140 {
                depth[y * w + x] = 300;
            }
        }
        let mut s = Silhouette::default();
        s.fill(&codes, &depth, w, h, (90, 110, 40, 60), 0.001, &k);
        s
    }

    #[test]
    fn points_past_the_mask_over_free_space_are_pulled_back_and_others_are_not() {
        let s = scene();
        let k = intrinsics();
        let at = |x: f32, y: f32, z: f32| k.unproject(&crate::math::Vec2::new(x, y), z);
        // Inside the mask, and in its dead zone: nothing.
        assert!(s.violation(&at(100.0, 50.0, 0.5)).is_none());
        assert!(s.violation(&at(111.5, 50.0, 0.5)).is_none());
        // 10 px right of the mask over the wall: about (10 - 2) px at 0.5 m / 500 px (within
        // the cells' pixel).
        let v = s.violation(&at(120.0, 50.0, 0.5)).unwrap();
        let want = 8.0 * 0.5 / 500.0;
        assert!((v.r - want).abs() < 0.15 * want, "{} vs {want}", v.r);
        // The gradient points away from the mask (+x), so moving the point -x lowers it.
        assert!(v.g.x > 0.5 && v.g.y.abs() < 0.2, "{:?}", v.g);
        // Over the nearer "hand": no evidence. Behind the wall: not free space either.
        assert!(s.violation(&at(135.0, 50.0, 0.5)).is_none());
        assert!(s.violation(&at(120.0, 50.0, 1.2)).is_none());
        // Past the widened box: nothing.
        assert!(s.violation(&at(190.0, 50.0, 0.5)).is_none());
        let mut empty = Silhouette::default();
        empty.clear();
        assert!(empty.violation(&at(120.0, 50.0, 0.5)).is_none());
    }
}
