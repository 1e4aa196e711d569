//! Rigid alignment: Kabsch/Umeyama with known correspondences, and ICP whose correspondences
//! minimise `alpha * |x_i - x_j| / D + beta * |rgb_i - rgb_j| / sqrt(3)` (the paper's Eq. 1-2 with
//! the position term normalised by the target's bounding-box diagonal `D` and the colour term by
//! the RGB cube's diagonal, so the defaults do not depend on the object's size). Plain ICP is the
//! same code with `beta = 0`.
//!
//! Exact search for that combined distance with a Euclidean kd-tree (kiddo): points are stored
//! as `[a x, b c]` with `a = alpha / D`, `b = beta / sqrt(3)`, whose Euclidean distance `d_e`
//! satisfies `d_e <= d_s <= sqrt(2) d_e` for the combined distance `d_s`. The Euclidean nearest
//! gives a candidate with `d_s = r`; every point that could beat it has `d_e <= r`, so a radius
//! query of `r` followed by evaluating `d_s` on its points returns the exact minimiser.

use crate::math::Vec3;
use kiddo::{KdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

type V3 = Vector3<f64>;

/// Errors of alignment.
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    /// Unusable input.
    #[error("cannot align: {0}")]
    Invalid(String),
}

/// A rigid transform `x' = R x + t` (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Rotation.
    pub rotation: Matrix3<f64>,
    /// Translation, metres.
    pub translation: V3,
}

impl Rigid {
    /// The identity.
    pub fn identity() -> Rigid {
        Rigid {
            rotation: Matrix3::identity(),
            translation: V3::zeros(),
        }
    }
    /// Applies the transform to a point.
    pub fn apply(&self, p: &V3) -> V3 {
        self.rotation * p + self.translation
    }
    /// `self` after `first`.
    pub fn compose(&self, first: &Rigid) -> Rigid {
        Rigid {
            rotation: self.rotation * first.rotation,
            translation: self.rotation * first.translation + self.translation,
        }
    }
    /// The 4x4 homogeneous matrix.
    pub fn matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
    /// The 4x4 matrix as rows (what `transform.json` holds).
    pub fn rows(&self) -> [[f64; 4]; 4] {
        let m = self.matrix();
        std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
    }
    /// Rotation angle, degrees.
    pub fn angle_degrees(&self) -> f64 {
        ((self.rotation.trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    }
}

/// The rigid transform minimising `sum w_i |R s_i + t - d_i|^2` (Kabsch with SVD, proper rotation).
pub fn kabsch(src: &[V3], dst: &[V3], weights: Option<&[f64]>) -> Result<Rigid, AlignError> {
    if src.len() != dst.len() || src.len() < 3 {
        return Err(AlignError::Invalid(format!(
            "{} source and {} target points; need the same number, at least 3",
            src.len(),
            dst.len()
        )));
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i]);
    let total: f64 = (0..src.len()).map(w).sum();
    if total.is_nan() || total <= 0.0 {
        return Err(AlignError::Invalid("the weights sum to zero".into()));
    }
    let cs = (0..src.len()).map(|i| src[i] * w(i)).sum::<V3>() / total;
    let cd = (0..dst.len()).map(|i| dst[i] * w(i)).sum::<V3>() / total;
    let mut h = Matrix3::zeros();
    for i in 0..src.len() {
        h += (src[i] - cs) * (dst[i] - cd).transpose() * w(i);
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(AlignError::Invalid("SVD failed".into()));
    };
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    Ok(Rigid {
        rotation: r,
        translation: cd - r * cs,
    })
}

/// A coloured point set (metres, sRGB in `[0, 1]`).
#[derive(Debug, Clone, Default)]
pub struct Cloud {
    /// Points.
    pub points: Vec<V3>,
    /// One colour per point (empty: no colours).
    pub colours: Vec<[f32; 3]>,
}

impl Cloud {
    /// Reads a cloud: a PLY point cloud or mesh (its vertices, with colours), or any mesh format
    /// (its positions, coloured by texture or vertex colours); `options` as for mesh import.
    pub fn load(
        path: &std::path::Path,
        options: &crate::mesh::ImportOptions,
    ) -> Result<Cloud, crate::mesh::MeshError> {
        let is_ply = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
        if !is_ply {
            return Ok(Cloud::from_mesh(&crate::mesh::load(path, options)?.mesh));
        }
        let bytes = std::fs::read(path).map_err(|source| crate::mesh::MeshError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let (points, colours) = crate::mesh::read_ply_points(&bytes, path, &crate::mesh::FsLoader)?;
        let s = f64::from(options.scale);
        Ok(Cloud {
            points: points.iter().map(|p| p.cast::<f64>() * s).collect(),
            colours: colours.unwrap_or_default(),
        })
    }

    /// The positions of a mesh with their colours (texture at the UVs or vertex colours).
    pub fn from_mesh(mesh: &crate::mesh::Mesh) -> Cloud {
        Cloud {
            points: mesh.positions.iter().map(|p: &Vec3| p.cast()).collect(),
            colours: mesh.position_colours().unwrap_or_default(),
        }
    }
}

/// ICP settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IcpOptions {
    /// Weight of the position term (per bounding-box diagonal).
    pub alpha: f64,
    /// Weight of the colour term (per RGB-cube diagonal); 0 gives plain ICP.
    pub beta: f64,
    /// Iteration cap.
    pub max_iterations: usize,
    /// Stop when the RMS changes by less than this fraction.
    pub tolerance: f64,
    /// Reject pairs whose combined distance exceeds this multiple of the median.
    pub reject: f64,
}

impl Default for IcpOptions {
    fn default() -> Self {
        IcpOptions {
            alpha: 1.0,
            beta: 2.0,
            max_iterations: 100,
            tolerance: 1e-6,
            reject: 3.0,
        }
    }
}

/// The outcome of ICP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// Source-to-target transform.
    pub transform: Rigid,
    /// RMS position distance of the kept pairs, metres.
    pub rms: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Fraction of source points kept as inliers at the end.
    pub fitness: f64,
}

/// Aligns `source` to `target`: centroids first (Algorithm 1), then ICP with the combined
/// distance.
pub fn icp(source: &Cloud, target: &Cloud, opt: &IcpOptions) -> Result<IcpResult, AlignError> {
    if source.points.len() < 3 || target.points.len() < 3 {
        return Err(AlignError::Invalid(
            "ICP needs at least 3 points on each side".into(),
        ));
    }
    let use_colour = opt.beta > 0.0;
    if use_colour
        && (source.colours.len() != source.points.len()
            || target.colours.len() != target.points.len())
    {
        return Err(AlignError::Invalid("ICP-colour needs a colour per point on both sides (a texture or vertex colours); use --method icp".into()));
    }
    let lo = target
        .points
        .iter()
        .fold(V3::repeat(f64::INFINITY), |a, p| a.inf(p));
    let hi = target
        .points
        .iter()
        .fold(V3::repeat(f64::NEG_INFINITY), |a, p| a.sup(p));
    let diag = (hi - lo).norm().max(1e-12);
    let a = opt.alpha / diag;
    let b = if use_colour {
        opt.beta / 3f64.sqrt()
    } else {
        0.0
    };
    let colour = |c: &Cloud, i: usize| -> V3 {
        if use_colour {
            V3::new(
                c.colours[i][0] as f64,
                c.colours[i][1] as f64,
                c.colours[i][2] as f64,
            )
        } else {
            V3::zeros()
        }
    };
    let key =
        |p: &V3, c: &V3| -> [f64; 6] { [a * p.x, a * p.y, a * p.z, b * c.x, b * c.y, b * c.z] };
    // The tree, with exact duplicates removed (kiddo cannot split a bucket of identical points).
    let mut tree: KdTree<f64, 6> = KdTree::with_capacity(target.points.len());
    let mut seen = std::collections::HashSet::new();
    for i in 0..target.points.len() {
        let k = key(&target.points[i], &colour(target, i));
        if seen.insert(k.map(f64::to_bits)) {
            tree.add(&k, i as u64);
        }
    }
    let combined = |p: &V3, c: &V3, j: usize| {
        a * (p - target.points[j]).norm() + b * (c - colour(target, j)).norm()
    };
    let mean = |pts: &[V3]| pts.iter().sum::<V3>() / pts.len() as f64;
    let mut t = Rigid {
        rotation: Matrix3::identity(),
        translation: mean(&target.points) - mean(&source.points),
    };
    let src_colours: Vec<V3> = (0..source.points.len())
        .map(|i| colour(source, i))
        .collect();
    let mut prev_rms = f64::INFINITY;
    let mut result = IcpResult {
        transform: t,
        rms: f64::INFINITY,
        iterations: 0,
        fitness: 0.0,
    };
    for it in 1..=opt.max_iterations.max(1) {
        let moved: Vec<V3> = source.points.iter().map(|p| t.apply(p)).collect();
        let pairs: Vec<(usize, usize, f64)> = {
            use rayon::prelude::*;
            moved
                .par_iter()
                .enumerate()
                .map(|(i, p)| {
                    let c = &src_colours[i];
                    let q = key(p, c);
                    let first = tree.nearest_one::<SquaredEuclidean>(&q);
                    let mut best = (first.item as usize, combined(p, c, first.item as usize));
                    if b > 0.0 {
                        let r = best.1;
                        for n in tree.within_unsorted::<SquaredEuclidean>(&q, r * r * (1.0 + 1e-12))
                        {
                            let d = combined(p, c, n.item as usize);
                            if d < best.1 {
                                best = (n.item as usize, d);
                            }
                        }
                    }
                    (i, best.0, best.1)
                })
                .collect()
        };
        let mut ds: Vec<f64> = pairs.iter().map(|p| p.2).collect();
        ds.sort_by(f64::total_cmp);
        let median = ds[ds.len() / 2];
        let limit = opt.reject * median.max(1e-15);
        let kept: Vec<&(usize, usize, f64)> = pairs.iter().filter(|p| p.2 <= limit).collect();
        if kept.len() < 3 {
            return Err(AlignError::Invalid(
                "fewer than 3 correspondences survived outlier rejection".into(),
            ));
        }
        let src: Vec<V3> = kept.iter().map(|p| source.points[p.0]).collect();
        let dst: Vec<V3> = kept.iter().map(|p| target.points[p.1]).collect();
        t = kabsch(&src, &dst, None)?;
        let rms = (src
            .iter()
            .zip(&dst)
            .map(|(s, d)| (t.apply(s) - d).norm_squared())
            .sum::<f64>()
            / src.len() as f64)
            .sqrt();
        result = IcpResult {
            transform: t,
            rms,
            iterations: it,
            fitness: kept.len() as f64 / pairs.len() as f64,
        };
        if prev_rms.is_finite() && (prev_rms - rms).abs() <= opt.tolerance * prev_rms.max(1e-30) {
            break;
        }
        prev_rms = rms;
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kabsch_recovers_a_known_transform_and_never_reflects() {
        let src: Vec<V3> = (0..20)
            .map(|i| {
                V3::new(
                    (i as f64 * 0.37).sin(),
                    (i as f64 * 0.91).cos(),
                    i as f64 * 0.05,
                )
            })
            .collect();
        let r = nalgebra::Rotation3::from_euler_angles(0.4, -0.9, 2.2).into_inner();
        let t = V3::new(0.1, -0.2, 0.3);
        let dst: Vec<V3> = src.iter().map(|p| r * p + t).collect();
        let k = kabsch(&src, &dst, None).unwrap();
        assert!((k.rotation - r).abs().max() < 1e-12 && (k.translation - t).norm() < 1e-12);
        let mirrored: Vec<V3> = src.iter().map(|p| V3::new(-p.x, p.y, p.z)).collect();
        assert!(
            kabsch(&src, &mirrored, None)
                .unwrap()
                .rotation
                .determinant()
                > 0.0
        );
        assert!(kabsch(&src[..2], &dst[..2], None).is_err());
    }
}

/// What each sample of a set is aligned to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Reference {
    /// The undeformed prop mesh (default): the PCA mean then lives in the prop's own frame, so the
    /// pose the tracker reports is the pose of the mesh the user imported.
    #[default]
    Rest,
    /// The first sample, as in the paper's Algorithm 1.
    First,
}

/// Aligns every sample of `set` (`[K, V, 3]` flattened, metres) to the `reference` cloud with
/// ICP (ICP-colour when `opt.beta > 0`; each sample carries the reference's colours, as FEM
/// samples share the mesh's vertex colours), without using the shared vertex order. Returns the
/// aligned set and each sample's RMS after alignment; `progress(done, total)` after each sample.
pub fn icp_set(
    set: &[f32],
    v: usize,
    reference: &Cloud,
    opt: &IcpOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<f32>, Vec<f64>), AlignError> {
    if v == 0 || set.is_empty() || set.len() % (3 * v) != 0 {
        return Err(AlignError::Invalid(format!(
            "a set of {} values does not hold samples of {v} vertices",
            set.len()
        )));
    }
    let k = set.len() / (3 * v);
    let mut out = Vec::new();
    out.try_reserve_exact(set.len())
        .map_err(|e| AlignError::Invalid(format!("{} aligned values: {e}", set.len())))?;
    let mut rms = Vec::with_capacity(k);
    for (i, sample) in set.chunks_exact(3 * v).enumerate() {
        let cloud = Cloud {
            points: sample
                .chunks_exact(3)
                .map(|c| V3::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2])))
                .collect(),
            colours: reference.colours.clone(),
        };
        let r = icp(&cloud, reference, opt)?;
        out.extend(cloud.points.iter().flat_map(|p| {
            let q = r.transform.apply(p);
            [q.x as f32, q.y as f32, q.z as f32]
        }));
        rms.push(r.rms);
        progress(i + 1, k);
    }
    Ok((out, rms))
}

/// Aligns every sample of `set` (`[K, V, 3]` flattened, metres) to the reference with Kabsch on
/// the shared vertex order (exact for FEM samples: same vertices, no correspondences to find).
/// Returns the aligned set and each sample's RMS distance to the reference after alignment.
pub fn align_set(
    set: &[f32],
    v: usize,
    rest: &[V3],
    reference: Reference,
) -> Result<(Vec<f32>, Vec<f64>), AlignError> {
    if v == 0 || set.is_empty() || set.len() % (3 * v) != 0 || rest.len() != v {
        return Err(AlignError::Invalid(format!(
            "a set of {} values does not hold samples of {v} vertices (the mesh has {})",
            set.len(),
            rest.len()
        )));
    }
    let sample = |k: usize| -> Vec<V3> {
        set[k * 3 * v..(k + 1) * 3 * v]
            .chunks_exact(3)
            .map(|c| V3::new(c[0] as f64, c[1] as f64, c[2] as f64))
            .collect()
    };
    let target = match reference {
        Reference::Rest => rest.to_vec(),
        Reference::First => sample(0),
    };
    let k = set.len() / (3 * v);
    let results: Vec<Result<(Vec<f32>, f64), AlignError>> = {
        use rayon::prelude::*;
        (0..k)
            .into_par_iter()
            .map(|i| {
                let s = sample(i);
                let t = kabsch(&s, &target, None)?;
                let moved: Vec<V3> = s.iter().map(|p| t.apply(p)).collect();
                let rms = (moved
                    .iter()
                    .zip(&target)
                    .map(|(a, b)| (a - b).norm_squared())
                    .sum::<f64>()
                    / v as f64)
                    .sqrt();
                Ok((
                    moved
                        .iter()
                        .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32])
                        .collect(),
                    rms,
                ))
            })
            .collect()
    };
    let mut out = Vec::with_capacity(set.len());
    let mut rms = Vec::with_capacity(k);
    for r in results {
        let (a, e) = r?;
        out.extend(a);
        rms.push(e);
    }
    Ok((out, rms))
}

#[cfg(test)]
mod set_tests {
    use super::*;

    #[test]
    fn empty_or_mismatched_sets_are_errors() {
        let rest = vec![V3::zeros(), V3::x(), V3::y()];
        assert!(align_set(&[], 3, &rest, Reference::First).is_err());
        assert!(align_set(&[0.0; 8], 3, &rest, Reference::Rest).is_err());
        let one: Vec<f32> = rest
            .iter()
            .flat_map(|p| [p.x as f32 + 1.0, p.y as f32, p.z as f32])
            .collect();
        let (out, rms) = align_set(&one, 3, &rest, Reference::Rest).unwrap();
        assert!(rms[0] < 1e-6 && (out[0] - 0.0).abs() < 1e-6);
    }

    #[test]
    fn icp_set_undoes_a_rotation_of_each_sample_without_correspondence() {
        // A 6x5x4 grid of points; each sample is the grid turned by 8 degrees and shifted, with
        // its points shuffled so that vertex order carries nothing.
        let mut pts = Vec::new();
        for i in 0..6 {
            for j in 0..5 {
                for k in 0..4 {
                    pts.push(V3::new(0.01 * i as f64, 0.012 * j as f64, 0.009 * k as f64));
                }
            }
        }
        let reference = Cloud {
            points: pts.clone(),
            colours: Vec::new(),
        };
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.0, 8f64.to_radians());
        let mut set = Vec::new();
        for s in 0..2 {
            let mut moved: Vec<V3> = pts
                .iter()
                .map(|p| r * p + V3::new(0.002 * s as f64, 0.001, 0.0))
                .collect();
            moved.reverse();
            set.extend(
                moved
                    .iter()
                    .flat_map(|p| [p.x as f32, p.y as f32, p.z as f32]),
            );
        }
        let opt = IcpOptions {
            beta: 0.0,
            ..IcpOptions::default()
        };
        let mut calls = 0;
        let (out, rms) =
            icp_set(&set, pts.len(), &reference, &opt, &mut |_, _| calls += 1).unwrap();
        assert_eq!((out.len(), rms.len(), calls), (set.len(), 2, 2));
        assert!(rms.iter().all(|r| *r < 1e-4), "{rms:?}");
        assert!(icp_set(&set[..7], pts.len(), &reference, &opt, &mut |_, _| {}).is_err());
    }
}
