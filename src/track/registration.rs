//! Registration of the camera to the engine's tracking space from corresponding points: the
//! prop's tracked position in the camera frame and the same point in the world (an XR
//! controller's tip on the prop's marked spot). The result maps camera points to world points,
//! `world = R camera + t` (both frames of the same handedness: the engine converts OpenCV's
//! camera axes first; docs/design.md).
//!
//! Robust to wrong pairs (a touch in the wrong place, a frame tracked badly): RANSAC over
//! minimal triples (Kabsch on 3 pairs, inliers within [`Registration::inlier_m`]), then Kabsch
//! on the inliers, re-selected and refitted until the set no longer changes. Deterministic: the
//! triples come from a fixed seed.
//!
//! Threading: a [`Registration`] is plain data, `Send + Sync`; one writer at a time.

use crate::align::{kabsch, Rigid};
use nalgebra::Vector3;

/// Errors of the registration.
#[derive(Debug, thiserror::Error)]
pub enum RegistrationError {
    /// A point is not finite, or too many pairs.
    #[error("{0}")]
    Invalid(String),
    /// Not enough pairs, or none that agree.
    #[error("{0}")]
    Unsolvable(String),
}

/// The camera's pose in the world and how well the pairs fit it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// Camera to world: `world = rotation * camera + translation`, metres.
    pub transform: Rigid,
    /// RMS distance of the inlier pairs after the fit, metres.
    pub rms_m: f64,
    /// Pairs within the inlier distance.
    pub inliers: usize,
    /// Pairs given.
    pub pairs: usize,
}

/// Point pairs collected for one registration.
#[derive(Debug, Clone)]
pub struct Registration {
    pairs: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// A pair is an inlier when the fit maps its camera point within this distance of its world
    /// point, metres. Default 1 cm: a controller tip placed by hand on the prop's mark.
    pub inlier_m: f64,
}

impl Default for Registration {
    fn default() -> Self {
        Registration {
            pairs: Vec::new(),
            inlier_m: 0.01,
        }
    }
}

/// Most pairs one registration keeps (a guided flow collects tens).
pub const MAX_PAIRS: usize = 100_000;

/// RANSAC triples tried.
const TRIALS: usize = 500;

impl Registration {
    /// An empty registration.
    pub fn new() -> Registration {
        Registration::default()
    }

    /// Pairs so far.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// True before the first pair.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Adds a pair: `camera` (metres, camera frame) and `world` (metres, world frame).
    pub fn add(&mut self, camera: [f32; 3], world: [f32; 3]) -> Result<(), RegistrationError> {
        if !camera.iter().chain(&world).all(|v| v.is_finite()) {
            return Err(RegistrationError::Invalid(format!(
                "the pair {camera:?} -> {world:?} is not finite"
            )));
        }
        if self.pairs.len() >= MAX_PAIRS {
            return Err(RegistrationError::Invalid(format!(
                "a registration holds at most {MAX_PAIRS} pairs"
            )));
        }
        let v = |p: [f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        self.pairs.push((v(camera), v(world)));
        Ok(())
    }

    /// The camera-to-world transform (see the module doc). Needs 3 pairs that agree and are
    /// not on one line.
    pub fn solve(&self) -> Result<Solution, RegistrationError> {
        let n = self.pairs.len();
        if n < 3 {
            return Err(RegistrationError::Unsolvable(format!(
                "{n} pairs: at least 3 are needed (touch the prop in 3 or more places, not on \
                 one line)"
            )));
        }
        let mut best: Option<(usize, Rigid)> = None;
        let mut rng = crate::rng::Rng::new(0x5e9_1573, n as u64);
        for _ in 0..TRIALS {
            let (a, b, c) = (rng.index(n), rng.index(n), rng.index(n));
            if a == b || b == c || a == c {
                continue;
            }
            let idx = [a, b, c];
            let Some(t) = self.fit(&idx) else {
                continue;
            };
            let count = self.inliers(&t).len();
            if best.as_ref().is_none_or(|(k, _)| count > *k) {
                best = Some((count, t));
            }
        }
        let Some((_, mut t)) = best else {
            return Err(RegistrationError::Unsolvable(
                "the pairs lie on one line: touch the prop in places that span it".into(),
            ));
        };
        let mut set = self.inliers(&t);
        for _ in 0..10 {
            if set.len() < 3 {
                break;
            }
            let Some(refit) = self.fit(&set) else {
                break;
            };
            t = refit;
            let next = self.inliers(&t);
            if next == set {
                break;
            }
            set = next;
        }
        if set.len() < 3 {
            return Err(RegistrationError::Unsolvable(format!(
                "no 3 pairs agree within {:.0} mm: check that each pair is one point seen by the \
                 camera and touched in the world",
                1000.0 * self.inlier_m
            )));
        }
        let sq: f64 = set.iter().map(|&i| self.residual(&t, i).powi(2)).sum();
        Ok(Solution {
            transform: t,
            rms_m: (sq / set.len() as f64).sqrt(),
            inliers: set.len(),
            pairs: n,
        })
    }

    /// Kabsch on the pairs `idx`; `None` when they are (nearly) collinear.
    fn fit(&self, idx: &[usize]) -> Option<Rigid> {
        let src: Vec<Vector3<f64>> = idx.iter().map(|&i| self.pairs[i].0).collect();
        let dst: Vec<Vector3<f64>> = idx.iter().map(|&i| self.pairs[i].1).collect();
        if !spans_a_plane(&src) {
            return None;
        }
        kabsch(&src, &dst, None).ok()
    }

    fn residual(&self, t: &Rigid, i: usize) -> f64 {
        let (c, w) = &self.pairs[i];
        (t.apply(c) - w).norm()
    }

    fn inliers(&self, t: &Rigid) -> Vec<usize> {
        (0..self.pairs.len())
            .filter(|&i| self.residual(t, i) <= self.inlier_m)
            .collect()
    }
}

/// Whether `p` spans a plane: some three of them make a triangle whose area is not negligible
/// against the spread (1e-6 of the squared extent).
fn spans_a_plane(p: &[Vector3<f64>]) -> bool {
    let Some(first) = p.first() else {
        return false;
    };
    let far = p
        .iter()
        .max_by(|a, b| (*a - first).norm().total_cmp(&(*b - first).norm()));
    let Some(far) = far else {
        return false;
    };
    let axis = far - first;
    let scale = axis.norm_squared();
    scale > 1e-12
        && p.iter()
            .any(|q| axis.cross(&(q - first)).norm() > 1e-3 * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn few_or_collinear_pairs_are_refused() {
        let mut r = Registration::new();
        r.add([0.0, 0.0, 0.5], [1.0, 0.0, 0.0]).unwrap();
        r.add([0.1, 0.0, 0.5], [1.1, 0.0, 0.0]).unwrap();
        assert!(r.solve().unwrap_err().to_string().contains("at least 3"));
        r.add([0.2, 0.0, 0.5], [1.2, 0.0, 0.0]).unwrap();
        assert!(r.solve().unwrap_err().to_string().contains("one line"));
        assert!(r.add([f32::NAN, 0.0, 0.0], [0.0; 3]).is_err());
    }
}
