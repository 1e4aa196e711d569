//! Pinhole camera model with Brown-Conrady distortion, in the OpenCV convention.
//!
//! Camera frame: x right, y down, z forward, origin at the optical centre, metres. Pixel
//! coordinates: x right, y down, `(0, 0)` at the centre of the top-left pixel (OpenCV, and
//! librealsense's `rs2_project_point_to_pixel`).

use crate::math::{Vec2, Vec3};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Depth unit of the D435's Z16 stream, metres per count.
pub const D435_DEPTH_SCALE: f32 = 0.001;

/// Brown-Conrady (OpenCV "plumb bob") distortion: radial `k1, k2, k3`, tangential `p1, p2`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    /// Radial r^2 coefficient.
    pub k1: f32,
    /// Radial r^4 coefficient.
    pub k2: f32,
    /// Tangential coefficient 1.
    pub p1: f32,
    /// Tangential coefficient 2.
    pub p2: f32,
    /// Radial r^6 coefficient.
    pub k3: f32,
}

impl Distortion {
    /// True when every coefficient is zero.
    pub fn is_zero(&self) -> bool {
        *self == Distortion::default()
    }

    /// Distorts normalised image coordinates `(x/z, y/z)`.
    pub fn apply(&self, n: Vec2) -> Vec2 {
        let (x, y) = (n.x, n.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Vec2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Inverts [`Distortion::apply`] by fixed-point iteration (converges for the moderate
    /// distortion of depth-camera colour lenses).
    pub fn remove(&self, d: Vec2) -> Vec2 {
        if self.is_zero() {
            return d;
        }
        let mut n = d;
        for _ in 0..50 {
            let err = self.apply(n) - d;
            if err.norm() < 1e-9 {
                break;
            }
            n -= err;
        }
        n
    }
}

/// Pinhole intrinsics with image size and distortion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Lens distortion.
    #[serde(default)]
    pub distortion: Distortion,
}

/// Why intrinsics were rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A parameter is out of range.
    #[error("invalid camera intrinsics: {0}")]
    Invalid(String),
}

impl Default for Intrinsics {
    fn default() -> Self {
        Intrinsics::d435_colour()
    }
}

impl Intrinsics {
    /// The Intel RealSense D435 colour stream at 848x480 (the paper's camera).
    pub fn d435_colour() -> Intrinsics {
        Intrinsics {
            width: 848,
            height: 480,
            fx: 622.084,
            fy: 622.154,
            cx: 426.034,
            cy: 245.07,
            distortion: Distortion::default(),
        }
    }

    /// Checks that sizes and focal lengths are positive and everything is finite.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return Err(CameraError::Invalid(format!(
                "image size {}x{} must be between 1 and 16384 on each side",
                self.width, self.height
            )));
        }
        let vals = [
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.distortion.k1,
            self.distortion.k2,
            self.distortion.p1,
            self.distortion.p2,
            self.distortion.k3,
        ];
        if vals.iter().any(|v| !v.is_finite()) || self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(CameraError::Invalid(
                "focal lengths must be positive and all values finite".into(),
            ));
        }
        Ok(())
    }

    /// Projects a camera-frame point (metres) to pixel coordinates; `None` behind the camera.
    pub fn project(&self, p: &Vec3) -> Option<Vec2> {
        if p.z <= 0.0 {
            return None;
        }
        let n = self.distortion.apply(Vec2::new(p.x / p.z, p.y / p.z));
        Some(Vec2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy))
    }

    /// The camera-frame point at pixel `px` whose z is `depth` metres.
    pub fn unproject(&self, px: &Vec2, depth: f32) -> Vec3 {
        let d = Vec2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        let n = self.distortion.remove(d);
        Vec3::new(n.x * depth, n.y * depth, depth)
    }

    /// True when pixel coordinates lie inside the image (pixel centres from 0 to size-1, with
    /// half a pixel of border).
    pub fn contains(&self, px: &Vec2) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < self.width as f32 - 0.5
            && px.y < self.height as f32 - 0.5
    }

    /// The same camera with the image resized to `width x height` (focal lengths and principal
    /// point scaled; pixel centres stay aligned).
    pub fn scaled(&self, width: u32, height: u32) -> Intrinsics {
        let sx = width as f32 / self.width as f32;
        let sy = height as f32 / self.height as f32;
        Intrinsics {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion,
        }
    }

    /// The same camera seen through the `width x height` window of its image whose top-left
    /// pixel is `(x0, y0)`: pixel `(x, y)` of the window is pixel `(x0 + x, y0 + y)` of the
    /// image (so a renderer can draw only the part of a frame an object covers).
    pub fn window(&self, x0: u32, y0: u32, width: u32, height: u32) -> Intrinsics {
        Intrinsics {
            width,
            height,
            cx: self.cx - x0 as f32,
            cy: self.cy - y0 as f32,
            ..*self
        }
    }

    /// Horizontal field of view, radians.
    pub fn fov_x(&self) -> f32 {
        2.0 * (self.width as f32 / (2.0 * self.fx)).atan()
    }

    /// The window of the image that a ball of `radius` metres about `centre` (camera frame)
    /// can cover, plus `pad` pixels, clipped to the image: `Some([0, 0, 0, 0])` when it is
    /// wholly outside, `None` when it reaches the camera plane (it may then cover any pixel).
    /// The ball's `x/z` and `y/z` ranges are exact (its tangents in the xz and yz planes); the
    /// distortion is applied to the corners and edge midpoints of that range.
    pub fn ball_window(&self, centre: &Vec3, radius: f32, pad: u32) -> Option<Window> {
        let tangents = |a: f32| -> Option<(f32, f32)> {
            let d = (a * a + centre.z * centre.z).sqrt();
            if !(centre.z > radius && d > radius && radius >= 0.0) {
                return None;
            }
            let (c, s) = (a.atan2(centre.z), (radius / d).asin());
            let (lo, hi) = (c - s, c + s);
            let limit = std::f32::consts::FRAC_PI_2 - 1e-3;
            (lo > -limit && hi < limit).then(|| (lo.tan(), hi.tan()))
        };
        let (xs, ys) = (tangents(centre.x)?, tangents(centre.y)?);
        let (mut lo, mut hi) = (Vec2::repeat(f32::INFINITY), Vec2::repeat(f32::NEG_INFINITY));
        let xm = 0.5 * (xs.0 + xs.1);
        let ym = 0.5 * (ys.0 + ys.1);
        for (x, y) in [
            (xs.0, ys.0),
            (xs.1, ys.0),
            (xs.0, ys.1),
            (xs.1, ys.1),
            (xm, ys.0),
            (xm, ys.1),
            (xs.0, ym),
            (xs.1, ym),
        ] {
            let n = self.distortion.apply(Vec2::new(x, y));
            let q = Vec2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy);
            lo = lo.inf(&q);
            hi = hi.sup(&q);
        }
        let (w, h) = (self.width as f32, self.height as f32);
        let x0 = (lo.x.floor() - pad as f32).max(0.0);
        let y0 = (lo.y.floor() - pad as f32).max(0.0);
        let x1 = (hi.x.ceil() + pad as f32).min(w - 1.0);
        let y1 = (hi.y.ceil() + pad as f32).min(h - 1.0);
        if !(x0 <= x1 && y0 <= y1) {
            return Some([0; 4]);
        }
        Some([
            x0 as u32,
            y0 as u32,
            (x1 - x0) as u32 + 1,
            (y1 - y0) as u32 + 1,
        ])
    }
}

/// A rectangle of an image, `[x0, y0, width, height]` pixels, `(x0, y0)` its top-left pixel
/// (the convention of [`crate::render::covered_window`]).
pub type Window = [u32; 4];

/// The whole of a `width x height` image as a [`Window`].
pub fn full_window(width: u32, height: u32) -> Window {
    [0, 0, width, height]
}

/// Row by row, the index ranges that `win` (clipped to a `w x h` image) covers in a
/// row-major buffer of that image.
pub fn window_rows(win: Window, w: usize, h: usize) -> impl Iterator<Item = Range<usize>> {
    let x0 = (win[0] as usize).min(w);
    let x1 = x0.saturating_add(win[2] as usize).min(w);
    let y0 = (win[1] as usize).min(h);
    let y1 = y0.saturating_add(win[3] as usize).min(h);
    (y0..y1).map(move |y| y * w + x0..y * w + x1)
}

/// The median depth (metres) of valid pixels (`depth > 0`) where `mask != 0`, using `scratch`;
/// `None` with fewer than 16 valid pixels.
pub fn robust_depth_with(
    depth: &[u16],
    mask: &[u8],
    scale: f32,
    scratch: &mut Vec<u16>,
) -> Option<f32> {
    scratch.clear();
    scratch.extend(
        depth
            .iter()
            .zip(mask)
            .filter(|(&d, &m)| d > 0 && m != 0)
            .map(|(&d, _)| d),
    );
    median_of(scratch, scale)
}

/// [`robust_depth_with`] over the pixels of `win` only (`depth` and `mask` row-major
/// `w x h`): the same value when the mask is empty outside `win`, at the window's cost.
pub fn robust_depth_in(
    depth: &[u16],
    mask: &[u8],
    (w, h, win): (usize, usize, Window),
    scale: f32,
    scratch: &mut Vec<u16>,
) -> Option<f32> {
    scratch.clear();
    if depth.len() != w * h || mask.len() != w * h {
        return None;
    }
    for r in window_rows(win, w, h) {
        scratch.extend(
            depth[r.clone()]
                .iter()
                .zip(&mask[r])
                .filter(|(&d, &m)| d > 0 && m != 0)
                .map(|(&d, _)| d),
        );
    }
    median_of(scratch, scale)
}

/// The median of `scratch`'s raw depths in metres; `None` with fewer than 16.
fn median_of(scratch: &mut [u16], scale: f32) -> Option<f32> {
    if scratch.len() < 16 {
        return None;
    }
    let mid = scratch.len() / 2;
    let (_, m, _) = scratch.select_nth_unstable(mid);
    Some(f32::from(*m) * scale)
}

/// [`robust_depth_with`] with its own scratch.
pub fn robust_depth_m(depth: &[u16], mask: &[u8], scale: f32) -> Option<f32> {
    robust_depth_with(depth, mask, scale, &mut Vec::new())
}

/// The s.d. of a D435's depth noise at distance `z` metres, millimetres: `1 + 2 z^2` (9 mm at
/// 2 m, inside Intel's published RMS error of under 2% there; 1.5 mm at half a metre). The
/// camera model's,
/// used by the synthetic source to add noise and by the tracker to judge a fit's residual.
pub fn depth_sigma_mm(z: f32) -> f32 {
    1.0 + 2.0 * z * z
}

/// A raw depth sample (u16 counts, 0 = no data) in metres; `None` for no data.
pub fn depth_to_metres(raw: u16, scale: f32) -> Option<f32> {
    (raw != 0).then(|| f32::from(raw) * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ball_window_holds_the_ball_and_little_more() {
        let mut k = Intrinsics::d435_colour();
        // Tight without distortion; with it, the corners of the range make it larger.
        for (k1, c, r) in [
            (0.0, Vec3::new(0.0, 0.0, 0.5), 0.15),
            (0.0, Vec3::new(0.3, -0.2, 0.6), 0.1),
            (0.0, Vec3::new(-0.25, 0.1, 0.45), 0.2),
            (0.05, Vec3::new(0.3, -0.2, 0.6), 0.1),
            (-0.05, Vec3::new(-0.25, 0.1, 0.45), 0.2),
        ] {
            k.distortion.k1 = k1;
            let win = k.ball_window(&c, r, 0).unwrap();
            let (mut lo, mut hi) = (Vec2::repeat(f32::INFINITY), Vec2::repeat(f32::NEG_INFINITY));
            // Points on the sphere, 2,000 of them (a Fibonacci lattice).
            for i in 0..2000 {
                let zc = 1.0 - 2.0 * (i as f32 + 0.5) / 2000.0;
                let a = i as f32 * 2.399_963;
                let s = (1.0 - zc * zc).sqrt();
                let p = c + r * Vec3::new(s * a.cos(), s * a.sin(), zc);
                let q = k.project(&p).unwrap();
                lo = lo.inf(&q);
                hi = hi.sup(&q);
            }
            let clip = |v: f32, m: u32| v.clamp(0.0, m as f32 - 1.0);
            let (x0, x1) = (clip(lo.x, k.width), clip(hi.x, k.width));
            let (y0, y1) = (clip(lo.y, k.height), clip(hi.y, k.height));
            let (wx0, wy0) = (win[0] as f32, win[1] as f32);
            let (wx1, wy1) = (wx0 + win[2] as f32 - 1.0, wy0 + win[3] as f32 - 1.0);
            assert!(
                wx0 <= x0 && wy0 <= y0 && wx1 >= x1 && wy1 >= y1,
                "{win:?} {lo} {hi}"
            );
            let slack = if k1 == 0.0 { 2.0 } else { 40.0 };
            let most = (x0 - wx0).max(wx1 - x1).max(y0 - wy0).max(wy1 - y1);
            assert!(most < slack, "{most} px more than the ball");
        }
        // Reaching the camera plane: any pixel; wholly outside the image: none.
        assert!(k.ball_window(&Vec3::new(0.0, 0.0, 0.1), 0.15, 2).is_none());
        assert_eq!(
            k.ball_window(&Vec3::new(3.0, 0.0, 0.5), 0.1, 2),
            Some([0; 4])
        );
    }

    #[test]
    fn window_rows_are_clipped_to_the_image() {
        let rows: Vec<_> = window_rows([2, 1, 10, 2], 6, 4).collect();
        assert_eq!(rows, vec![8..12, 14..18]);
        assert_eq!(
            window_rows([7, 0, 3, 3], 6, 4)
                .filter(|r| !r.is_empty())
                .count(),
            0
        );
        let (d, m) = (vec![500u16; 24 * 24], vec![1u8; 24 * 24]);
        let all = robust_depth_m(&d, &m, 0.001);
        assert_eq!(
            robust_depth_in(&d, &m, (24, 24, [4, 4, 8, 8]), 0.001, &mut Vec::new()),
            all
        );
        assert_eq!(
            robust_depth_in(&d, &m, (24, 24, [4, 4, 2, 2]), 0.001, &mut Vec::new()),
            None
        );
    }

    #[test]
    fn a_window_sees_the_same_points_shifted() {
        let k = Intrinsics::d435_colour();
        let win = k.window(100, 40, 200, 120);
        let p = Vec3::new(-0.1, -0.05, 0.8);
        let (a, b) = (k.project(&p).unwrap(), win.project(&p).unwrap());
        assert!((a.x - 100.0 - b.x).abs() < 1e-4 && (a.y - 40.0 - b.y).abs() < 1e-4);
        assert_eq!((win.width, win.height), (200, 120));
        let back = win.unproject(&b, 0.8);
        assert!((back - p).norm() < 1e-5);
    }

    #[test]
    fn d435_defaults() {
        let k = Intrinsics::d435_colour();
        assert_eq!((k.width, k.height), (848, 480));
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy),
            (622.084, 622.154, 426.034, 245.07)
        );
        assert!(k.validate().is_ok());
        assert!((k.fov_x().to_degrees() - 68.57).abs() < 0.1);
    }

    #[test]
    fn project_unproject_round_trip_with_distortion() {
        let mut k = Intrinsics::d435_colour();
        k.distortion = Distortion {
            k1: -0.05,
            k2: 0.02,
            p1: 0.001,
            p2: -0.0005,
            k3: 0.0,
        };
        for p in [
            Vec3::new(0.0, 0.0, 0.5),
            Vec3::new(0.1, -0.07, 0.4),
            Vec3::new(-0.2, 0.12, 0.7),
        ] {
            let px = k.project(&p).unwrap();
            let back = k.unproject(&px, p.z);
            assert!((back - p).norm() < 1e-5, "{p} -> {px} -> {back}");
        }
        assert!(k.project(&Vec3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn centre_projects_to_principal_point() {
        let k = Intrinsics::d435_colour();
        let px = k.project(&Vec3::new(0.0, 0.0, 1.0)).unwrap();
        assert_eq!(px, Vec2::new(k.cx, k.cy));
        let s = k.scaled(424, 240);
        assert!((s.fx - k.fx / 2.0).abs() < 1e-4);
        assert_eq!(depth_to_metres(0, D435_DEPTH_SCALE), None);
        assert_eq!(depth_to_metres(500, D435_DEPTH_SCALE), Some(0.5));
    }

    #[test]
    fn invalid_intrinsics_rejected() {
        let mut k = Intrinsics::d435_colour();
        k.fx = 0.0;
        assert!(k.validate().is_err());
        k.fx = f32::NAN;
        assert!(k.validate().is_err());
    }
}
