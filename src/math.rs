//! nalgebra aliases shared by every stage: single-precision 3D geometry.
//!
//! Units are metres unless a doc comment says otherwise. Frames are named where a value is used
//! (mesh frame, object frame, camera frame; see `docs/design.md`).

/// A 3-vector (position in metres, direction, or RGB in `[0, 1]`).
pub type Vec3 = nalgebra::Vector3<f32>;
/// A 2-vector (pixel coordinates or texture coordinates).
pub type Vec2 = nalgebra::Vector2<f32>;
/// A 4-vector.
pub type Vec4 = nalgebra::Vector4<f32>;
/// A 3D point (position in metres).
pub type Point3 = nalgebra::Point3<f32>;
/// A 3x3 matrix (rotation, covariance, intrinsics).
pub type Mat3 = nalgebra::Matrix3<f32>;
/// A 4x4 matrix (homogeneous transform).
pub type Mat4 = nalgebra::Matrix4<f32>;
/// A unit quaternion; stored and passed as `[x, y, z, w]` at API boundaries.
pub type Quat = nalgebra::UnitQuaternion<f32>;
/// A rigid transform (rotation then translation).
pub type Iso3 = nalgebra::Isometry3<f32>;

/// An axis-aligned bounding box in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Smallest coordinate on each axis.
    pub min: Vec3,
    /// Largest coordinate on each axis.
    pub max: Vec3,
}

impl Aabb {
    /// The box around `points`, or `None` when there are none.
    pub fn from_points<'a>(points: impl IntoIterator<Item = &'a Vec3>) -> Option<Aabb> {
        let mut it = points.into_iter();
        let first = *it.next()?;
        let mut b = Aabb {
            min: first,
            max: first,
        };
        for p in it {
            b.min = b.min.inf(p);
            b.max = b.max.sup(p);
        }
        Some(b)
    }

    /// Edge lengths along x, y, z.
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }

    /// Length of the diagonal.
    pub fn diagonal(&self) -> f32 {
        self.size().norm()
    }

    /// Centre point.
    pub fn centre(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aabb_of_points() {
        let pts = [Vec3::new(1.0, -2.0, 3.0), Vec3::new(-1.0, 4.0, 0.5)];
        let b = Aabb::from_points(&pts).unwrap();
        assert_eq!(b.min, Vec3::new(-1.0, -2.0, 0.5));
        assert_eq!(b.max, Vec3::new(1.0, 4.0, 3.0));
        assert_eq!(b.centre(), Vec3::new(0.0, 1.0, 1.75));
        assert!(Aabb::from_points(&[]).is_none());
    }
}
