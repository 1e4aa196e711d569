//! The depth fit's fast path ([`super::Correspondence::Field`], the parent module's doc says
//! why): correspondences from a nearest-point field of the model precomputed once per prop,
//! the normal equations summed per model point, the `(6 + C)^2` system solved in place.
//!
//! Frames: the field lives in the object frame of the mean shape (metres); an observed point is
//! taken into the object frame with the current pose (`q = R^T (p - t)`), looked up, and paired
//! with the model point the field names, deformed by the current coefficients.
//!
//! Why the sums are per model point: a point-to-plane row `[(R x) x n, n, n . b_k]` depends on
//! the model point alone, so the `N` observed points pairing with `M` model points cost `N`
//! lookups and residuals plus `M` outer products, instead of `N` outer products (`M` is about
//! a tenth of `N` here).
//!
//! Threading: [`NearestField`] is immutable and `Sync`; a fit runs on the caller's thread with
//! the caller's [`FitScratch`] (no allocation once the scratch has grown to the model's size).

use super::{Observed, RefineError, RefineOptions, RefineReport, ShapeModel};
use crate::math::Vec3;
use kiddo::{KdTree, SquaredEuclidean};
use rayon::prelude::*;

/// No model point of the class (a class absent from the model).
const NONE: u16 = u16::MAX;

/// Smallest cell of the field, metres: finer buys nothing against 1-2 mm of depth noise (the
/// pairing is point-to-plane, so a neighbour along the surface costs nothing).
const MIN_CELL_M: f32 = 0.0015;

/// Most cells per class; the cell grows for large props (memory: 2 bytes a cell a class).
const MAX_CELLS: usize = 1 << 18;

/// For every cell of a grid around the mean shape and every colour class, the nearest model
/// point of that class (its index). Object frame, metres. Immutable, `Sync`.
#[derive(Debug, Clone)]
pub struct NearestField {
    origin: Vec3,
    inv_cell: f32,
    dims: [usize; 3],
    cells: usize,
    classes: usize,
    /// `(class - 1) * cells + cell`, cells x fastest.
    index: Vec<u16>,
}

impl NearestField {
    /// The field of `model`'s points (mean shape) over their bounding box widened by
    /// `margin_m` on every side (beyond it no pair passes the gate). Built in parallel on the
    /// global rayon pool, once per prop (a few tenths of a second).
    pub fn new(model: &ShapeModel, margin_m: f32) -> Result<NearestField, RefineError> {
        let pts = &model.centroids;
        if pts.len() >= usize::from(NONE) {
            return Err(RefineError::Model(format!(
                "{} model points (at most {})",
                pts.len(),
                NONE - 1
            )));
        }
        if !(margin_m.is_finite() && margin_m >= 0.0) {
            return Err(RefineError::Invalid(format!("field margin {margin_m} m")));
        }
        let mut lo = Vec3::repeat(f32::INFINITY);
        let mut hi = Vec3::repeat(f32::NEG_INFINITY);
        for p in pts {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        if !lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
            return Err(RefineError::Model("model points are not finite".into()));
        }
        lo -= Vec3::repeat(margin_m);
        hi += Vec3::repeat(margin_m);
        let ext = hi - lo;
        let cell = ((ext.x * ext.y * ext.z) / MAX_CELLS as f32)
            .cbrt()
            .max(MIN_CELL_M);
        let dims = [0, 1, 2].map(|i| ((ext[i] / cell).ceil() as usize).clamp(1, 4096));
        let cells = dims[0] * dims[1] * dims[2];
        let classes = model.classes;
        let mut trees: Vec<KdTree<f32, 3>> = (0..classes).map(|_| KdTree::new()).collect();
        for (j, p) in pts.iter().enumerate() {
            if let Some(t) = trees.get_mut(usize::from(model.class[j]).wrapping_sub(1)) {
                t.add(&[p.x, p.y, p.z], j as u64);
            }
        }
        let total = classes.saturating_mul(cells);
        let mut index = Vec::new();
        index
            .try_reserve_exact(total)
            .map_err(|e| RefineError::Model(format!("a field of {total} cells: {e}")))?;
        index.resize(total, NONE);
        let slab = dims[0] * dims[1];
        index.par_chunks_mut(slab).enumerate().for_each(|(s, out)| {
            let (k, z) = (s / dims[2], s % dims[2]);
            let tree = &trees[k];
            if tree.size() == 0 {
                return;
            }
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let c = lo + Vec3::new(x as f32 + 0.5, y as f32 + 0.5, z as f32 + 0.5) * cell;
                    let nn = tree.nearest_one::<SquaredEuclidean>(&[c.x, c.y, c.z]);
                    out[y * dims[0] + x] = nn.item as u16;
                }
            }
        });
        Ok(NearestField {
            origin: lo,
            inv_cell: 1.0 / cell,
            dims,
            cells,
            classes,
            index,
        })
    }

    /// The nearest model point of class `code` to `p` (object frame), as far as the grid
    /// resolves it; `None` outside the grid or for a class the model lacks.
    #[inline]
    pub fn lookup(&self, p: &Vec3, code: u8) -> Option<usize> {
        let f = (p - self.origin) * self.inv_cell;
        let [dx, dy, dz] = self.dims;
        // Written so that NaN fails too.
        if !(f.x >= 0.0
            && f.y >= 0.0
            && f.z >= 0.0
            && f.x < dx as f32
            && f.y < dy as f32
            && f.z < dz as f32)
        {
            return None;
        }
        let k = usize::from(code);
        if k == 0 || k > self.classes {
            return None;
        }
        let cell = (f.z as usize * dy + f.y as usize) * dx + f.x as usize;
        let j = *self.index.get((k - 1) * self.cells + cell)?;
        (j != NONE).then_some(usize::from(j))
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.index.len() * 2
    }
}

/// Buffers of the fast fit and the observation, reused frame to frame (one per tracker
/// thread). `Default` is empty; the first fit grows it to the model's size.
#[derive(Debug, Clone, Default)]
pub struct FitScratch {
    epoch: u32,
    /// Per model point: the iteration (`epoch`) its `facing` is of.
    stamp: Vec<u32>,
    /// The coefficients' version: it changes whenever the coefficients may have (a fit's start,
    /// each shape update), so the pose-only iterations deform the model once, not once each.
    shape_epoch: u32,
    /// Per model point: the `shape_epoch` its deformed centroid and normal are of.
    shape_stamp: Vec<u32>,
    /// Deformed centroid and unit normal, object frame; `facing`: seen from the camera.
    x: Vec<Vec3>,
    n: Vec<Vec3>,
    facing: Vec<bool>,
    /// Per model point sums of weight, weighted residual and weighted offset (object frame).
    sw: Vec<f64>,
    swr: Vec<f64>,
    swd: Vec<[f64; 3]>,
    touched: Vec<u32>,
    jtj: Vec<f64>,
    jtr: Vec<f64>,
    row: Vec<f64>,
    /// Coefficients: current, start, best start.
    pub(super) a: Vec<f64>,
    pub(super) start_a: Vec<f64>,
    /// Depth histogram of the observation (raw units from the nearest depth).
    pub(super) hist: Vec<u32>,
    pub(super) raw: Vec<u16>,
}

impl FitScratch {
    fn prepare(&mut self, points: usize, dim: usize) {
        for v in [&mut self.sw, &mut self.swr] {
            v.clear();
            v.resize(points, 0.0);
        }
        self.swd.clear();
        self.swd.resize(points, [0.0; 3]);
        if self.stamp.len() != points {
            self.stamp.clear();
            self.stamp.resize(points, 0);
            self.epoch = 0;
            self.shape_stamp.clear();
            self.shape_stamp.resize(points, 0);
            self.shape_epoch = 0;
        }
        self.x.resize(points, Vec3::zeros());
        self.n.resize(points, Vec3::zeros());
        self.facing.resize(points, false);
        self.jtj.resize(dim * dim, 0.0);
        self.jtr.resize(dim, 0.0);
        self.row.resize(dim, 0.0);
        self.touched.clear();
    }

    /// A new iteration: every point's `facing` is stale.
    fn next_epoch(&mut self) {
        advance(&mut self.epoch, &mut self.stamp);
    }

    /// New coefficients: every point's deformation is stale too.
    fn next_shape(&mut self) {
        advance(&mut self.shape_epoch, &mut self.shape_stamp);
    }
}

/// The next value of the counter `epoch`, never 0 (the stamps' "never"): on wrapping, every
/// stamp is reset to 0 first, so no old stamp can match a new epoch.
fn advance(epoch: &mut u32, stamps: &mut [u32]) {
    *epoch = epoch.wrapping_add(1);
    if *epoch == 0 {
        stamps.fill(0);
        *epoch = 1;
    }
}

/// A pose in f64: `x_cam = q * x_obj + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Pose {
    pub q: nalgebra::UnitQuaternion<f64>,
    pub t: nalgebra::Vector3<f64>,
}

/// Runs `rigid` pose-only then `full` pose-and-shape Gauss-Newton iterations on `pose` and
/// `s.a` (updated in place), the last `fine` of them on every observed point and the others
/// on every `step`-th of about `opt.coarse_points`; the gate shrinks from `gate_m` to
/// `final_gate_m`. Returns the report of the last iteration that paired enough points
/// (`inliers = 0` and `pose`, `s.a` unchanged when none did).
#[allow(clippy::too_many_arguments)]
/// The iterations and points of one fit (one start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Budget {
    /// Iterations of the pose alone.
    pub rigid: u32,
    /// Iterations of pose and shape after them (at most: converged fits stop).
    pub full: u32,
    /// The last iterations that use every observed point.
    pub fine: u32,
    /// Points (an even subset) the other iterations use.
    pub coarse_points: usize,
}

pub(super) fn run(
    model: &ShapeModel,
    field: &NearestField,
    s: &mut FitScratch,
    obs: &Observed,
    opt: &RefineOptions,
    pose: &mut Pose,
    budget: Budget,
) -> RefineReport {
    let Budget {
        rigid,
        full,
        fine,
        coarse_points,
    } = budget;
    let c = model.components;
    let dim = 6 + c;
    let mut report = RefineReport {
        points: obs.len(),
        ..Default::default()
    };
    let min_pairs = (6 + c).max(12);
    if obs.len() < min_pairs || s.a.len() != c {
        return report;
    }
    s.prepare(model.points(), dim);
    // The caller may have set `s.a`: the cached deformations are of other coefficients.
    s.next_shape();
    let iters = rigid + full;
    let huber = f64::from(opt.huber_m);
    let cap = f64::from(opt.final_gate_m).powi(2);
    let pw = f64::from(opt.point_weight);
    let mut last = None;
    for it in 0..iters {
        let gate = super::gate_at(opt, it, iters);
        let gate2 = (gate * gate) as f32;
        let step = if it + fine >= iters {
            1
        } else {
            obs.len().div_ceil(coarse_points.max(1)).max(1)
        };
        let used = obs.len().div_ceil(step);
        let shape = it >= rigid;
        let n_eff = if shape { dim } else { 6 };
        s.next_epoch();
        let rot = pose.q.to_rotation_matrix().into_inner();
        let r32 = rot.cast::<f32>();
        let rt = r32.transpose();
        let t32 = pose.t.cast::<f32>();
        // The camera centre in the object frame: facing tests without rotating normals.
        let eye = -(rt * t32);
        let (epoch, shape_epoch) = (s.epoch, s.shape_epoch);
        let (mut pairs, mut sq, mut capped) = (0usize, 0f64, 0f64);
        let FitScratch {
            stamp,
            shape_stamp,
            x,
            n,
            facing,
            sw,
            swr,
            swd,
            touched,
            jtj,
            jtr,
            row,
            a,
            ..
        } = s;
        let mut cache = PointCache {
            epoch,
            shape_epoch,
            eye,
            stamp,
            shape_stamp,
            x,
            n,
            facing,
        };
        for i in (0..obs.len()).step_by(step) {
            let p = obs.points[i];
            let q = rt * (p - t32);
            let Some(j0) = field.lookup(&q, obs.class[i]) else {
                continue;
            };
            cache.fill(model, a, j0);
            let (x, facing) = (&*cache.x, &*cache.facing);
            let mut j = j0;
            let mut best = if facing[j] {
                (x[j] - q).norm_squared()
            } else {
                f32::INFINITY
            };
            // The field is of the mean shape: look again where the point would be had the
            // model point's deformation not moved it (on the sponge this alone brings the
            // coefficients' MSE from 0.05 to the k-d tree's 0.01).
            let q2 = q - (x[j0] - model.centroids[j0]);
            if let Some(j2) = field.lookup(&q2, obs.class[i]) {
                if j2 != j0 {
                    cache.fill(model, a, j2);
                    let (x, facing) = (&*cache.x, &*cache.facing);
                    let d2 = (x[j2] - q).norm_squared();
                    if facing[j2] && d2 < best {
                        best = d2;
                        j = j2;
                    }
                }
            }
            if !best.is_finite() {
                continue;
            }
            let (x, n) = (&*cache.x, &*cache.n);
            let d = x[j] - q;
            if d.norm_squared() > gate2 {
                continue;
            }
            let r = f64::from(n[j].dot(&d));
            let w = if r.abs() <= huber {
                1.0
            } else {
                huber / r.abs()
            };
            if sw[j] == 0.0 {
                touched.push(j as u32);
            }
            sw[j] += w;
            swr[j] += w * r;
            if pw > 0.0 {
                for e in 0..3 {
                    swd[j][e] += w * f64::from(d[e]);
                }
            }
            pairs += 1;
            sq += r * r;
            capped += (r * r).min(cap);
        }
        report.iterations = it + 1;
        report.inliers = pairs;
        report.cost_m2 = ((capped + used.saturating_sub(pairs) as f64 * cap) / used as f64) as f32;
        report.rms_m = if pairs > 0 {
            (sq / pairs as f64).sqrt() as f32
        } else {
            0.0
        };
        jtj[..dim * dim].fill(0.0);
        jtr[..dim].fill(0.0);
        for &j in touched.iter() {
            let j = j as usize;
            let xj = cache.x[j].cast::<f64>();
            let nj = cache.n[j].cast::<f64>();
            let u = rot * xj.cross(&nj);
            let nc = rot * nj;
            row[..3].copy_from_slice(u.as_slice());
            row[3..6].copy_from_slice(nc.as_slice());
            let basis = model.centroid_basis(j);
            if shape {
                for (k, b) in basis.iter().enumerate() {
                    row[6 + k] = nj.dot(&b.cast::<f64>());
                }
            }
            add_outer(jtj, jtr, dim, &row[..n_eff], sw[j], swr[j]);
            if pw > 0.0 {
                // Point-to-point per camera axis e: row [(R x) x e, e, (R b_k)_e], residual
                // (R d)_e summed over the points.
                let rx = rot * xj;
                let sd = rot * nalgebra::Vector3::from(swd[j]);
                for e in 0..3 {
                    let mut unit = nalgebra::Vector3::zeros();
                    unit[e] = 1.0;
                    let g = rx.cross(&unit);
                    row[..3].copy_from_slice(g.as_slice());
                    row[3..6].copy_from_slice(unit.as_slice());
                    if shape {
                        for (k, b) in basis.iter().enumerate() {
                            row[6 + k] = (rot * b.cast::<f64>())[e];
                        }
                    }
                    add_outer(jtj, jtr, dim, &row[..n_eff], pw * sw[j], pw * sd[e]);
                }
            }
            sw[j] = 0.0;
            swr[j] = 0.0;
            swd[j] = [0.0; 3];
        }
        touched.clear();
        let mut normal = Normal {
            dim,
            n_eff,
            jtj,
            jtr,
            row,
        };
        let (sil_cost, outside) = silhouette_rows(
            model,
            &obs.silhouette,
            opt,
            (&rot, &pose.t, used),
            &mut cache,
            &mut normal,
            a,
        );
        let Normal { jtj, jtr, .. } = normal;
        report.cost_m2 += sil_cost as f32;
        report.outside = outside;
        if pairs < min_pairs {
            break;
        }
        if shape {
            // The N(0, 1) prior on each coefficient.
            let lambda = f64::from(opt.prior_m2);
            for k in 0..c {
                jtj[(6 + k) * dim + 6 + k] += lambda;
                jtr[6 + k] += lambda * a[k];
            }
        }
        let scale = (0..n_eff)
            .map(|i| jtj[i * dim + i])
            .fold(0.0, f64::max)
            .max(1e-12);
        for i in 0..n_eff {
            jtj[i * dim + i] += 1e-9 * scale;
        }
        if !cholesky_solve(jtj, dim, n_eff, jtr) {
            break;
        }
        let delta = &jtr[..n_eff];
        if delta.iter().any(|v| !v.is_finite()) {
            break;
        }
        let mut omega = -nalgebra::Vector3::new(delta[0], delta[1], delta[2]);
        let on = omega.norm();
        if on > 0.2 {
            omega *= 0.2 / on;
        }
        let mut dt = -nalgebra::Vector3::new(delta[3], delta[4], delta[5]);
        let tn = dt.norm();
        if tn > 0.01 {
            dt *= 0.01 / tn;
        }
        pose.q = nalgebra::UnitQuaternion::new(omega) * pose.q;
        pose.t += dt;
        let mut da_max = 0f64;
        if shape {
            for k in 0..c {
                let v = (a[k] - delta[6 + k]).clamp(-2.0, 2.0);
                da_max = da_max.max((v - a[k]).abs());
                a[k] = v;
            }
            s.next_shape();
        }
        last = Some(report);
        if shape && step == 1 && omega.norm() < STOP_RAD && dt.norm() < STOP_M && da_max < STOP_SD {
            break;
        }
    }
    last.unwrap_or(RefineReport {
        inliers: 0,
        ..report
    })
}

/// Adds the silhouette term's rows to the normal equations `eq` (the shape's columns when
/// `eq.n_eff` holds them): every `k`-th model point for about `opt.silhouette_points`, deformed
/// by `a` (through `cache`), facing the camera, that sticks out of the mask into free space
/// ([`super::silhouette::Silhouette::violation`]) at the pose `(rot, t)` (object to camera),
/// Huber-weighted, all of them together weighing `opt.silhouette_weight` times the `used`
/// observed points. Returns its cost (weight times the mean capped square over the tested
/// points, m^2).
fn silhouette_rows(
    model: &ShapeModel,
    sil: &super::silhouette::Silhouette,
    opt: &RefineOptions,
    (rot, t, used): (&nalgebra::Matrix3<f64>, &nalgebra::Vector3<f64>, usize),
    cache: &mut PointCache<'_>,
    eq: &mut Normal<'_>,
    a: &[f64],
) -> (f64, f32) {
    let weight = f64::from(opt.silhouette_weight);
    if weight <= 0.0 {
        return (0.0, 0.0);
    }
    let (dim, n_eff) = (eq.dim, eq.n_eff);
    let shape = n_eff > 6;
    let huber = f64::from(opt.huber_m);
    let cap = f64::from(opt.final_gate_m).powi(2);
    let step = model.points().div_ceil(opt.silhouette_points.max(1)).max(1);
    let (r32, t32) = (rot.cast::<f32>(), t.cast::<f32>());
    // Two passes: the tested count normalises the weights, so count first (cheap: the points
    // are deformed once and cached for the epoch).
    let (mut tested, mut sq) = (0usize, 0f64);
    for j in (0..model.points()).step_by(step) {
        cache.fill(model, a, j);
        if cache.facing[j] {
            tested += 1;
        }
    }
    if tested == 0 {
        return (0.0, 0.0);
    }
    let mut outside = 0usize;
    let w_point = weight * used as f64 / tested as f64;
    let (x, facing) = (&*cache.x, &*cache.facing);
    let Normal { jtj, jtr, row, .. } = eq;
    for j in (0..model.points()).step_by(step) {
        if !facing[j] {
            continue;
        }
        let p = r32 * x[j] + t32;
        let Some(v) = sil.violation(&p) else {
            continue;
        };
        let r = f64::from(v.r);
        outside += 1;
        sq += (r * r).min(cap);
        let w = if r <= huber { 1.0 } else { huber / r };
        let g = v.g.cast::<f64>();
        let rx = rot * x[j].cast::<f64>();
        row[..3].copy_from_slice(rx.cross(&g).as_slice());
        row[3..6].copy_from_slice(g.as_slice());
        if shape {
            for (k, b) in model.centroid_basis(j).iter().enumerate() {
                row[6 + k] = g.dot(&(rot * b.cast::<f64>()));
            }
        }
        add_outer(jtj, jtr, dim, &row[..n_eff], w_point * w, w_point * w * r);
    }
    (weight * sq / tested as f64, outside as f32 / tested as f32)
}

/// The model points of one iteration, deformed on demand: borrowed from the [`FitScratch`]
/// for the iteration `epoch` and the coefficients `shape_epoch`, with the camera centre `eye`
/// in the object frame.
struct PointCache<'a> {
    epoch: u32,
    shape_epoch: u32,
    eye: Vec3,
    /// Per model point: the epoch its `facing` is of.
    stamp: &'a mut [u32],
    /// Per model point: the coefficients' epoch its `x` and `n` are of.
    shape_stamp: &'a mut [u32],
    /// Deformed centroid and unit normal, object frame; `facing`: seen from the camera.
    x: &'a mut [Vec3],
    n: &'a mut [Vec3],
    facing: &'a mut [bool],
}

impl PointCache<'_> {
    /// Deforms model point `j` by the coefficients `a` into the cache (once per coefficients,
    /// whichever term asks first) and tests whether it faces the camera (once per iteration),
    /// a little past grazing counting (as the k-d tree path).
    #[inline]
    fn fill(&mut self, model: &ShapeModel, a: &[f64], j: usize) {
        if self.stamp[j] == self.epoch {
            return;
        }
        self.stamp[j] = self.epoch;
        if self.shape_stamp[j] != self.shape_epoch {
            self.shape_stamp[j] = self.shape_epoch;
            (self.x[j], self.n[j]) = model.deformed_point(j, a);
        }
        let (xj, nj) = (self.x[j], self.n[j]);
        let v = xj - self.eye;
        self.facing[j] = nj != Vec3::zeros() && nj.dot(&v) <= 0.1 * v.norm();
    }
}

/// The normal equations of one iteration (dimension `dim = 6 + C`, the leading `n_eff` block
/// in use) with the row buffer they are built with, borrowed from the [`FitScratch`].
struct Normal<'a> {
    dim: usize,
    n_eff: usize,
    jtj: &'a mut [f64],
    jtr: &'a mut [f64],
    row: &'a mut [f64],
}

/// Converged: the last update turned less than this (radians), moved less than this (metres)
/// and changed no coefficient by more than this (s.d.): a hundredth of the depth noise's
/// effect, far below what the filters pass on.
const STOP_RAD: f64 = 5e-5;
const STOP_M: f64 = 1e-5;
const STOP_SD: f64 = 5e-3;

/// Adds `w row^T row` and `row * wr` to the lower triangle (diagonal included) of the leading
/// `row.len()` block of `jtj` (row-major, stride `dim`; the upper triangle is left as it is:
/// [`cholesky_solve`] reads only the lower one, and half the products is half this loop, the
/// fit's largest cost with the shape's columns in) and to `jtr`.
#[inline]
fn add_outer(jtj: &mut [f64], jtr: &mut [f64], dim: usize, row: &[f64], w: f64, wr: f64) {
    for (i, &ri) in row.iter().enumerate() {
        jtr[i] += ri * wr;
        let wi = w * ri;
        let dst = &mut jtj[i * dim..i * dim + i + 1];
        for (d, &rj) in dst.iter_mut().zip(row) {
            *d += wi * rj;
        }
    }
}

/// Solves `m x = b` in place (`x` into `b`) for the leading `n x n` block of the symmetric
/// positive definite `m` given by its lower triangle (row-major, stride `dim`; the upper is
/// never read; the lower is overwritten by the Cholesky factor). False when `m` is not
/// positive definite.
fn cholesky_solve(m: &mut [f64], dim: usize, n: usize, b: &mut [f64]) -> bool {
    for j in 0..n {
        let mut d = m[j * dim + j];
        for k in 0..j {
            d -= m[j * dim + k] * m[j * dim + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        m[j * dim + j] = d;
        for i in j + 1..n {
            let mut v = m[i * dim + j];
            for k in 0..j {
                v -= m[i * dim + k] * m[j * dim + k];
            }
            m[i * dim + j] = v / d;
        }
    }
    for i in 0..n {
        let mut v = b[i];
        for k in 0..i {
            v -= m[i * dim + k] * b[k];
        }
        b[i] = v / m[i * dim + i];
    }
    for i in (0..n).rev() {
        let mut v = b[i];
        for k in i + 1..n {
            v -= m[k * dim + i] * b[k];
        }
        b[i] = v / m[i * dim + i];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lower_triangle_normal_equations_solve_as_the_full_ones() {
        // Least squares of 40 rows of 8 unknowns: the lower-triangle sums solved by Cholesky
        // against nalgebra's solve of the full normal equations.
        let (dim, n) = (10, 8);
        let mut jtj = vec![0.0; dim * dim];
        let mut jtr = vec![0.0; dim];
        let mut full = nalgebra::DMatrix::<f64>::zeros(n, n);
        let mut rhs = nalgebra::DVector::<f64>::zeros(n);
        let mut x = 0.37f64;
        let mut next = || {
            x = (x * 3.9 * (1.0 - x)).clamp(1e-6, 1.0 - 1e-6);
            x - 0.5
        };
        for _ in 0..40 {
            let row: Vec<f64> = (0..n).map(|_| next()).collect();
            let (w, r) = (1.0 + next(), next());
            add_outer(&mut jtj, &mut jtr, dim, &row, w, w * r);
            let v = nalgebra::DVector::from_vec(row);
            full += w * &v * v.transpose();
            rhs += w * r * &v;
        }
        assert!(cholesky_solve(&mut jtj, dim, n, &mut jtr));
        let want = full.lu().solve(&rhs).unwrap();
        for i in 0..n {
            assert!(
                (jtr[i] - want[i]).abs() < 1e-9 * want.amax().max(1.0),
                "{i}"
            );
        }
    }

    #[test]
    fn cholesky_solves_a_small_system() {
        // A = L L^T with L = [[2,0,0],[1,3,0],[0.5,-1,1]], stored with stride 4.
        let a = [[4.0, 2.0, 1.0], [2.0, 10.0, -2.5], [1.0, -2.5, 2.25]];
        let x = [1.0, -2.0, 0.5];
        let mut m = vec![0.0; 16];
        let mut b = vec![0.0; 4];
        for i in 0..3 {
            for j in 0..3 {
                m[i * 4 + j] = a[i][j];
                b[i] += a[i][j] * x[j];
            }
        }
        assert!(cholesky_solve(&mut m, 4, 3, &mut b));
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-12, "{b:?}");
        }
        let mut bad = vec![1.0, 2.0, 2.0, 1.0];
        assert!(!cholesky_solve(&mut bad, 2, 2, &mut [1.0, 1.0]));
    }
}
