//! What the network predicts and how its outputs become a shape and a rotation.
//!
//! Targets (in this order): the `C` shape coefficients `a1..aC` (PCA s.d.), then the rotation as
//! the paper's 9 matrix entries (row-major) or the 6-D representation (the first two columns of
//! the matrix, Zhou et al. 2019). Each target is standardised with the training set's mean and
//! s.d. Decoding de-standardises, turns the coefficients into blend weights (docs/design.md) and
//! projects the rotation onto SO(3): SVD for the 9 entries (the nearest rotation), Gram-Schmidt
//! for the 6-D form; what leaves here is always a proper rotation.
//!
//! The rotation is regressed in the frame of the viewing ray through the crop centre by default
//! ([`RotationFrame::Ray`], the "allocentric" rotation of the 6-D pose literature): a crop shows
//! the object as a camera looking straight at it would, so an object at the image edge and one at
//! the centre with the same camera-frame rotation look different by the ray's angle (up to 34
//! degrees across a D435 frame), which the network, seeing only the crop, cannot know. The target
//! is `Rray^T R`, where `Rray` is the smallest rotation taking the optical axis `+z` to the ray;
//! decoding returns `Rray R'` (camera frame). [`ray_rotation`] computes `Rray` from the
//! intrinsics and the crop centre, the same way in the dataset, training and the tracker.

use crate::camera::Intrinsics;
use crate::math::{Mat3, Quat, Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// How the rotation is regressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RotationRepr {
    /// The 9 entries of the matrix, row-major (the paper).
    Matrix9,
    /// The first two columns (6 numbers), Gram-Schmidt on decoding.
    SixD,
}

impl RotationRepr {
    /// Numbers per rotation.
    pub fn len(self) -> usize {
        match self {
            RotationRepr::Matrix9 => 9,
            RotationRepr::SixD => 6,
        }
    }

    /// Always false (a representation has entries); for clippy's `len_without_is_empty`.
    pub fn is_empty(self) -> bool {
        false
    }

    /// Names of the entries.
    pub fn names(self) -> Vec<String> {
        match self {
            RotationRepr::Matrix9 => (0..3)
                .flat_map(|i| (0..3).map(move |j| format!("r{i}{j}")))
                .collect(),
            RotationRepr::SixD => ["r00", "r10", "r20", "r01", "r11", "r21"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }
    }
}

/// The frame the rotation is regressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RotationFrame {
    /// The object-to-camera rotation itself (the paper).
    #[default]
    Camera,
    /// Relative to the viewing ray through the crop centre (module doc); the default for training.
    Ray,
}

/// The smallest rotation taking the optical axis `+z` to the viewing ray through pixel `centre`
/// (pixels of the full frame, lens distortion removed); camera frame, `+z` forward.
pub fn ray_rotation(camera: &Intrinsics, centre: Vec2) -> Mat3 {
    let d = camera.unproject(&centre, 1.0);
    let Some(d) = d.try_normalize(1e-9) else {
        return Mat3::identity();
    };
    let z = Vec3::z();
    let axis = z.cross(&d);
    let s = axis.norm();
    let c = z.dot(&d);
    if s < 1e-9 || !s.is_finite() || !c.is_finite() {
        return Mat3::identity();
    }
    let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), s.atan2(c));
    r.into_inner()
}

/// The layout of the network's outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamLayout {
    /// PCA components (blendshape pairs); 0 for a rigid prop.
    pub components: usize,
    /// The rotation's representation.
    pub rotation: RotationRepr,
    /// The rotation's frame (models written before this field: camera).
    #[serde(default)]
    pub frame: RotationFrame,
    /// Mean of each target (training set).
    pub mean: Vec<f32>,
    /// S.d. of each target (training set, floored at 1e-6).
    pub std: Vec<f32>,
}

/// A decoded prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// Shape coefficients, s.d.
    pub coefficients: Vec<f32>,
    /// Blend weights `pc1+, pc1-, ...` in `[0, 1]`.
    pub weights: Vec<f32>,
    /// Object-to-camera rotation (proper, camera frame whatever the layout's frame).
    pub rotation: Mat3,
}

/// The crop centre `crop_u, crop_v` of a dataset label row (pixels of the full frame).
pub fn crop_centre_of(names: &[String], row: &[f32]) -> Result<Vec2, String> {
    let col = |n: &str| {
        names
            .iter()
            .position(|x| x == n)
            .and_then(|i| row.get(i).copied())
            .ok_or_else(|| format!("the labels have no column '{n}'"))
    };
    Ok(Vec2::new(col("crop_u")?, col("crop_v")?))
}

impl ParamLayout {
    /// Number of targets.
    pub fn len(&self) -> usize {
        self.components + self.rotation.len()
    }

    /// True when there are no targets (never, a rotation is always predicted).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Target names.
    pub fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = (1..=self.components).map(|k| format!("a{k}")).collect();
        n.extend(self.rotation.names());
        n
    }

    /// Raw (not standardised) targets from a dataset label row, given the label names and the
    /// camera the row was rendered with (for the ray frame).
    pub fn raw_targets(
        &self,
        label_names: &[String],
        row: &[f32],
        camera: &Intrinsics,
    ) -> Result<Vec<f32>, String> {
        let col = |n: &str| {
            label_names
                .iter()
                .position(|x| x == n)
                .and_then(|i| row.get(i).copied())
                .ok_or_else(|| format!("the labels have no column '{n}'"))
        };
        let mut a = Vec::with_capacity(self.components);
        for k in 1..=self.components {
            a.push(col(&format!("a{k}"))?);
        }
        let mut m = [0f32; 9];
        for (k, v) in m.iter_mut().enumerate() {
            *v = col(&format!("r{}{}", k / 3, k % 3))?;
        }
        let ray = match self.frame {
            RotationFrame::Ray => ray_rotation(camera, crop_centre_of(label_names, row)?),
            RotationFrame::Camera => Mat3::identity(),
        };
        self.encode(&a, &Mat3::from_row_slice(&m), &ray)
    }

    /// Raw (not standardised) targets of shape coefficients `a` (s.d., `components` of them)
    /// and the camera-frame rotation `rotation`; `ray` is [`ray_rotation`] of the crop centre
    /// (used in the ray frame only). The inverse of [`ParamLayout::decode`] before
    /// standardisation.
    pub fn encode(&self, a: &[f32], rotation: &Mat3, ray: &Mat3) -> Result<Vec<f32>, String> {
        if a.len() != self.components {
            return Err(format!(
                "{} coefficients for {} components",
                a.len(),
                self.components
            ));
        }
        let mut t = Vec::with_capacity(self.len());
        t.extend_from_slice(a);
        let r = match self.frame {
            RotationFrame::Ray => ray.transpose() * rotation,
            RotationFrame::Camera => *rotation,
        };
        match self.rotation {
            RotationRepr::Matrix9 => {
                t.extend((0..3).flat_map(|i| (0..3).map(move |j| r[(i, j)])));
            }
            RotationRepr::SixD => {
                t.extend([
                    r[(0, 0)],
                    r[(1, 0)],
                    r[(2, 0)],
                    r[(0, 1)],
                    r[(1, 1)],
                    r[(2, 1)],
                ]);
            }
        }
        Ok(t)
    }

    /// Standardises raw targets in place.
    pub fn standardise(&self, t: &mut [f32]) {
        for ((v, m), s) in t.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }

    /// Checks the statistics' lengths and values.
    pub fn validate(&self) -> Result<(), String> {
        if self.mean.len() != self.len() || self.std.len() != self.len() {
            return Err(format!(
                "{} means and {} s.d. for {} targets",
                self.mean.len(),
                self.std.len(),
                self.len()
            ));
        }
        if self.mean.iter().any(|v| !v.is_finite())
            || self.std.iter().any(|v| !(v.is_finite() && *v > 0.0))
        {
            return Err("target statistics must be finite, s.d. positive".into());
        }
        Ok(())
    }

    /// Decodes one standardised output row; `ray` is [`ray_rotation`] of the crop centre (used
    /// in the ray frame only, pass the identity for a camera-frame layout).
    pub fn decode(&self, out: &[f32], ray: &Mat3) -> Result<Decoded, String> {
        if out.len() != self.len() {
            return Err(format!("{} outputs, expected {}", out.len(), self.len()));
        }
        let raw: Vec<f32> = out
            .iter()
            .zip(&self.mean)
            .zip(&self.std)
            .map(|((v, m), s)| v * s + m)
            .collect();
        if raw.iter().any(|v| !v.is_finite()) {
            return Err("the network output is not finite".into());
        }
        let coefficients = raw[..self.components].to_vec();
        let weights = crate::blendshape::weights_of(&coefficients);
        let r = &raw[self.components..];
        let rotation = match self.rotation {
            RotationRepr::Matrix9 => project_svd(&Mat3::from_row_slice(r)),
            RotationRepr::SixD => gram_schmidt([r[0], r[1], r[2]], [r[3], r[4], r[5]]),
        };
        let rotation = match self.frame {
            RotationFrame::Camera => rotation,
            RotationFrame::Ray => project_svd(&(ray * rotation)),
        };
        Ok(Decoded {
            coefficients,
            weights,
            rotation,
        })
    }
}

/// The rotation nearest to `m` (Frobenius), by SVD, with the determinant forced to +1.
pub fn project_svd(m: &Mat3) -> Mat3 {
    let svd = m.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Mat3::identity();
    };
    let d = (u * vt).determinant().signum();
    let s = Mat3::from_diagonal(&Vec3::new(1.0, 1.0, if d < 0.0 { -1.0 } else { 1.0 }));
    let r = u * s * vt;
    if r.iter().all(|v| v.is_finite()) {
        r
    } else {
        Mat3::identity()
    }
}

/// The rotation whose first two columns are `a` and `b` orthonormalised (Gram-Schmidt).
pub fn gram_schmidt(a: [f32; 3], b: [f32; 3]) -> Mat3 {
    let a = Vec3::from(a);
    let b = Vec3::from(b);
    let Some(x) = a.try_normalize(1e-12) else {
        return Mat3::identity();
    };
    let Some(y) = (b - x * x.dot(&b)).try_normalize(1e-12) else {
        return Mat3::identity();
    };
    let z = x.cross(&y);
    Mat3::from_columns(&[x, y, z])
}

/// Angle between two rotations, degrees.
pub fn geodesic_deg(a: &Mat3, b: &Mat3) -> f32 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

/// A rotation matrix as a unit quaternion `[x, y, z, w]`, `w >= 0`.
pub fn to_quaternion(r: &Mat3) -> [f32; 4] {
    let q = Quat::from_matrix(r);
    let q = if q.w < 0.0 {
        Quat::from_quaternion(-q.into_inner())
    } else {
        q
    };
    [q.i, q.j, q.k, q.w]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decoding_gives_proper_rotations_and_weights() {
        let r = Quat::from_euler_angles(0.3, -1.1, 2.0)
            .to_rotation_matrix()
            .into_inner();
        for repr in [RotationRepr::Matrix9, RotationRepr::SixD] {
            let layout = ParamLayout {
                components: 2,
                rotation: repr,
                frame: RotationFrame::Camera,
                mean: vec![0.0; 2 + repr.len()],
                std: vec![1.0; 2 + repr.len()],
            };
            let names = layout.names();
            let mut out = vec![1.0, -3.0];
            let noisy = r + Mat3::from_fn(|i, j| 0.05 * ((i * 3 + j) as f32).sin());
            match repr {
                RotationRepr::Matrix9 => {
                    out.extend((0..3).flat_map(|i| (0..3).map(move |j| noisy[(i, j)])))
                }
                RotationRepr::SixD => out.extend([
                    noisy[(0, 0)],
                    noisy[(1, 0)],
                    noisy[(2, 0)],
                    noisy[(0, 1)],
                    noisy[(1, 1)],
                    noisy[(2, 1)],
                ]),
            }
            assert_eq!(names.len(), out.len());
            let d = layout.decode(&out, &Mat3::identity()).unwrap();
            assert_eq!(d.weights, vec![0.5, 0.0, 0.0, 1.0]);
            assert!((d.rotation.determinant() - 1.0).abs() < 1e-5);
            assert!((d.rotation.transpose() * d.rotation - Mat3::identity()).norm() < 1e-5);
            assert!(geodesic_deg(&d.rotation, &r) < 5.0, "{repr:?}");
            assert!(layout.decode(&out[1..], &Mat3::identity()).is_err());
        }
        // A reflection is projected to a rotation.
        let refl = Mat3::from_diagonal(&Vec3::new(1.0, 1.0, -1.0));
        assert!((project_svd(&refl).determinant() - 1.0).abs() < 1e-5);
        let q = to_quaternion(&r);
        assert!(q[3] >= 0.0);
    }

    #[test]
    fn ray_frame_round_trips_and_centres_the_ray() {
        let cam = Intrinsics::d435_colour();
        // The principal point's ray is the axis.
        let r0 = ray_rotation(&cam, Vec2::new(cam.cx, cam.cy));
        assert!((r0 - Mat3::identity()).norm() < 1e-6);
        // A corner's ray is where the rotated axis points.
        let px = Vec2::new(10.0, 470.0);
        let rr = ray_rotation(&cam, px);
        let axis = rr * Vec3::z();
        let back = cam.project(&(axis * 0.5)).unwrap();
        assert!((back - px).norm() < 1e-2, "{back:?}");
        assert!((rr.determinant() - 1.0).abs() < 1e-5);
        // Encoding a label row in the ray frame and decoding with the same ray gives it back.
        let r = Quat::from_euler_angles(0.7, 0.2, -2.5)
            .to_rotation_matrix()
            .into_inner();
        let names: Vec<String> = ["a1", "crop_u", "crop_v"]
            .iter()
            .map(|s| s.to_string())
            .chain((0..9).map(|k| format!("r{}{}", k / 3, k % 3)))
            .collect();
        let mut row = vec![0.5, px.x, px.y];
        row.extend((0..3).flat_map(|i| (0..3).map(move |j| r[(i, j)])));
        for repr in [RotationRepr::Matrix9, RotationRepr::SixD] {
            let layout = ParamLayout {
                components: 1,
                rotation: repr,
                frame: RotationFrame::Ray,
                mean: vec![0.0; 1 + repr.len()],
                std: vec![1.0; 1 + repr.len()],
            };
            let t = layout.raw_targets(&names, &row, &cam).unwrap();
            let camera_frame = ParamLayout {
                frame: RotationFrame::Camera,
                ..layout.clone()
            }
            .raw_targets(&names, &row, &cam)
            .unwrap();
            assert!(t
                .iter()
                .zip(&camera_frame)
                .any(|(a, b)| (a - b).abs() > 0.05));
            let d = layout.decode(&t, &rr).unwrap();
            assert!(geodesic_deg(&d.rotation, &r) < 0.05, "{repr:?}");
            assert!((d.coefficients[0] - 0.5).abs() < 1e-6);
        }
    }
}
