//! Model-based refinement of a prediction against the depth image: the network's rotation, the
//! position from depth and the network's shape coefficients are the start of a Gauss-Newton fit
//! of the prop's linear shape model (the mean mesh plus the PCA components) to the RGB-D points
//! under the mask.
//!
//! Why: a single colour crop under uniform rotations carries the shape only through
//! view-specific features, which the compact network does not learn on a CPU (docs/results.md);
//! the depth camera measures the surface directly, and the shape model is linear in its
//! coefficients, so a few least-squares iterations recover both the shape and a finer pose.
//!
//! The fit (all in the camera frame, metres):
//! - model points: the centroids of the mesh's triangles (at most `max_model_points`, evenly
//!   strided), each with its colour class (the prop's classifier applied to the albedo at the
//!   triangle's vertices) and its face normal; a point is `v_j(a) = m_j + sum_k a_k b_jk` in the
//!   object frame, `b_jk` being component `k` per s.d. (half the `pcK+` morph target);
//! - observed points: the pixels with a class code and a valid depth, unprojected with the
//!   intrinsics, strided to at most `max_points`;
//! - correspondences: each observed point pairs with the nearest model point of the same class
//!   among those facing the camera (the paper's colour-aware ICP, with the flattened colours), if
//!   nearer than a gate that shrinks from `gate_m` to `final_gate_m` over the iterations. Two
//!   ways to find it ([`Correspondence`]):
//!   - `field` (default, [`NearestField`]): a grid around the mean shape (object frame, cells of
//!     1.5 mm or more, the gate as margin) holds per class the index of the nearest model
//!     point, computed once per prop; an observed point is taken into the object frame with the
//!     current pose and looked up (O(1)), then paired with that model point deformed by the
//!     current coefficients (only the points paired are deformed). The normal equations are
//!     summed per model point (a point-to-plane row depends on the model point alone), then
//!     solved in place on the fixed `(6 + C)^2` system, all on the caller's thread, no
//!     allocation once a [`FitScratch`] has grown;
//!   - `kdtree`: k-d trees of the facing model points, rebuilt every iteration (the first
//!     implementation; kept for the benchmark `examples/bench_depth_fit.rs`).
//!
//!   Why a field rather than projective association (ICG, Stoiber et al. 2022; KinectFusion):
//!   projective association pairs a model point with the pixel it projects to, which needs a
//!   visibility pass (a z-buffer of the model) per iteration on non-convex props such as Spot,
//!   and its capture range is the search window, which must grow to the 3 cm gate for the
//!   network's starts and the half turns (tens of degrees off). The field keeps today's cost
//!   function exactly (nearest same-class point, point-to-plane, the same gate), and with it
//!   the cost that compares starts and the accuracy that was tuned (docs/results.md), while a
//!   lookup is a few nanoseconds whatever the gate. What it gives up: the nearest point is that
//!   of the mean shape (the coefficients move points by up to about a centimetre at 2 s.d.,
//!   mostly along the normal, where point-to-plane does not care) and of the grid cell.
//!   Measured: examples/bench_depth_fit.rs, docs/performance.md.
//! - residuals: point-to-plane (Huber, `huber_m`) plus `point_weight` times point-to-point,
//!   and a Gaussian prior on the coefficients, `prior_m2 * |a|^2` (a coefficient is N(0, 1) in
//!   s.d.; `prior_m2` is the depth noise variance that one s.d. of prior is worth);
//! - the silhouette term (field path, `silhouette_weight`): every `k`-th facing model point
//!   (about `silhouette_points`) that projects outside the mask where the measured depth is
//!   further than it (free space) costs its image distance to the mask (a chamfer distance
//!   transform of 2 px cells over the mask's box widened by 40 px, computed once per frame),
//!   past a 2 px dead zone, in metres at its depth; Huber-weighted, all the tested points
//!   together weigh `silhouette_weight` (0.05) times the observed points. The data term alone
//!   pairs observed points with the model and says nothing of model that sticks out: seen
//!   edge-on, the state fit slid to poses 20-140 deg off that explained one thin face's points
//!   as well (studio seed 23, frames 690-720 and 1083-1105). At weight 1 the largest rotation
//!   error of that sequence is 10 deg (142 without), but the crops' coefficient MSE goes from
//!   0.175 to 0.304 and room seed 7's rotation p90 from 14 to 48 deg; at 0.05 the slides shrink
//!   (largest error 100 deg), the crops keep 0.175, room seed 7's p90 goes from 14.1 to 6.8
//!   deg and ten more room and studio sequences gain a little (docs/results.md).
//!   Pixels nearer than the model point (hands, occluders) or without depth add nothing, so
//!   the term does not see a hand as free space;
//! - unknowns: a rotation increment about the object's centroid (3), the translation (3) and the
//!   coefficients (C), solved by Cholesky on the `(6 + C)^2` normal equations; the coefficients
//!   stay in [-2, 2], where the blendshape pairs are linear.
//!
//! Starts and budgets (field path; iterations x points, about 57 ns a point-iteration on the
//! 2-core development machine): a frame of a tracked sequence starts from the filters' state
//! (their rotation, shape and predicted position; the position, not the one that puts the
//! model's visible centroid on the observed points' centroid, because a hand over part of the
//! prop or the frame's border cutting it moves that centroid by centimetres, and from there
//! the fit slid onto a wrong pose that explained the part in view about as well: Spot, room
//! seed 404, frames 92-97) with 3 iterations, the last on all points ([`DepthFit::fit_tracked_with`], about 1.3 ms);
//! when that fit does not explain the points to the noise, the network's prediction is a
//! second hypothesis with the warm budget, 2 pose + 6 full iterations
//! ([`DepthFit::fit_predicted_with`], about 2 ms): the next frames' fits from the state
//! finish what it leaves unconverged. Only when the state is doubtful (it explains the points
//! poorly) does the prediction get the full budget, its half turns screened first by 6 pose
//! iterations on 4,000 points each, then 6 + 15 iterations from the best
//! ([`DepthFit::fit_observed_with`], 7-12 ms), as do a first measurement and `vrprops eval`'s
//! crops: cheaper screening or a warm budget there lost Spot's flips (rotation p90 of a
//! sequence 1.3 -> 17.8 deg). Doubtful frames are rare, but where they are over 1% of a
//! sequence its p99 exceeds 6 ms (2.7-7.5 ms measured, docs/performance.md).

//! Threading: [`ShapeModel`], [`NearestField`] and [`DepthFit`] are immutable and `Sync`; the
//! field path runs on the caller's thread; the k-d tree path ([`refine`]) spreads the per-point
//! sums of each iteration over the global rayon pool (fixed chunks added in order, so the
//! result does not depend on the thread count).

use crate::camera::Intrinsics;
use crate::math::{Mat3, Vec2, Vec3};
use crate::mesh::Mesh;
use crate::vision::Classifier;
use kiddo::{KdTree, SquaredEuclidean};
use rayon::prelude::*;

mod field;
mod silhouette;
pub use field::{FitScratch, NearestField};

/// Errors of the refinement.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// The mesh or its morph targets do not make a shape model.
    #[error("refinement model: {0}; rebuild the prop (vrprops build) or turn refinement off")]
    Model(String),
    /// Settings out of range.
    #[error("refinement settings: {0}")]
    Invalid(String),
}

pub use crate::prop::settings::{Correspondence, TrackSettings};

/// Settings of [`refine`] and [`DepthFit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineOptions {
    /// How correspondences are found.
    pub correspondence: Correspondence,
    /// Pose-only iterations of a fit started from the filters' state
    /// ([`DepthFit::fit_tracked_with`]; the field path only, the k-d tree path uses
    /// `rigid_iterations`).
    pub tracking_rigid_iterations: u32,
    /// Pose-and-shape iterations (at most) of a fit started from the filters' state.
    pub tracking_iterations: u32,
    /// The last iterations of a fit from the filters' state that use every observed point
    /// (the others use `coarse_points`).
    pub tracking_fine_iterations: u32,
    /// Pose-only iterations of a fit started from the network's prediction while the filters
    /// hold a state ([`DepthFit::fit_predicted_with`], the field path): the prediction is then
    /// a second hypothesis beside the state's fit, a few degrees from it, and what it leaves
    /// unconverged the next frames' fits from the state finish.
    pub warm_rigid_iterations: u32,
    /// Pose-and-shape iterations (at most) of such a fit.
    pub warm_iterations: u32,
    /// The last iterations of such a fit that use every observed point.
    pub warm_fine_iterations: u32,
    /// Observed points (an even subset) each half-turn start is screened with before the full
    /// fit runs from the best start: telling a flip from the truth needs a coarse cost only.
    pub screen_points: usize,
    /// Pose-only iterations of that screening (the field path).
    pub screen_iterations: u32,
    /// Gauss-Newton iterations of the pose alone before the shape joins (a far start would
    /// otherwise bend the shape to fit a wrong pose).
    pub rigid_iterations: u32,
    /// Gauss-Newton iterations of pose and shape (at most).
    pub iterations: u32,
    /// Most observed points used (the mask's depth pixels, strided).
    pub max_points: usize,
    /// Points used (an even subset) in all but the last `fine_iterations` iterations.
    pub coarse_points: usize,
    /// Last iterations that use every observed point.
    pub fine_iterations: u32,
    /// Correspondence gate of the first iteration, metres.
    pub gate_m: f32,
    /// Correspondence gate of the last iteration, metres.
    pub final_gate_m: f32,
    /// Huber threshold of the point-to-plane residual, metres.
    pub huber_m: f32,
    /// Weight of the point-to-point residual beside the point-to-plane one.
    pub point_weight: f32,
    /// Weight of the N(0, 1) prior on each shape coefficient, m^2 (about the depth noise
    /// variance: 1.5 mm s.d. at half a metre on a D435).
    pub prior_m2: f32,
    /// Start the shape from the network's coefficients (true) or from the mean shape (false):
    /// on the props measured (docs/results.md) the network's shape is no better than the mean,
    /// and a wrong start bends the shape while the pose is still converging.
    pub network_shape: bool,
    /// Also start from the prediction turned half a turn about each object axis, and keep the
    /// start that explains the points best ([`RefineReport::cost_m2`]): the network's typical
    /// gross error on box-like props is such a flip between similar faces.
    pub flips: bool,
    /// Model points (an even subset of all) tested against the mask's free space each
    /// iteration (the silhouette term, field path; `silhouette.rs` in this module).
    pub silhouette_points: usize,
    /// Weight of the silhouette term: all the tested points sticking out count as much as all
    /// the observed points' depth residuals at weight 1; 0 turns the term off. At 1 it ends the
    /// edge-on slides of studio seed 23 but costs accuracy elsewhere (docs/results.md); 0.05
    /// measured best over ten sequences.
    pub silhouette_weight: f32,
}

impl Default for RefineOptions {
    fn default() -> Self {
        // The keys a prop can set take their defaults from there (one set of defaults).
        let t = TrackSettings::default();
        RefineOptions {
            correspondence: t.correspondence,
            tracking_rigid_iterations: 0,
            tracking_iterations: t.tracking_iterations,
            tracking_fine_iterations: 1,
            warm_rigid_iterations: 2,
            warm_iterations: 6,
            warm_fine_iterations: 1,
            screen_points: 4000,
            screen_iterations: 6,
            rigid_iterations: 6,
            iterations: 15,
            max_points: t.points,
            coarse_points: 4000,
            fine_iterations: 4,
            gate_m: 0.03,
            final_gate_m: 0.008,
            huber_m: 0.003,
            point_weight: 0.0,
            prior_m2: 2e-6,
            network_shape: false,
            flips: t.flips,
            silhouette_points: 600,
            silhouette_weight: 0.05,
        }
    }
}

impl RefineOptions {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), RefineError> {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        if self.rigid_iterations > 1000 {
            return Err(RefineError::Invalid(format!(
                "rigid_iterations = {} must be at most 1000",
                self.rigid_iterations
            )));
        }
        if self.tracking_rigid_iterations > 1000
            || self.tracking_iterations == 0
            || self.tracking_iterations > 1000
        {
            return Err(RefineError::Invalid(format!(
                "tracking iterations {} rigid + {} must be at most 1000 each, the second at least 1",
                self.tracking_rigid_iterations, self.tracking_iterations
            )));
        }
        if self.warm_rigid_iterations > 1000
            || self.warm_iterations == 0
            || self.warm_iterations > 1000
            || self.screen_iterations == 0
            || self.screen_iterations > 1000
        {
            return Err(RefineError::Invalid(format!(
                "warm iterations {} rigid + {} and screen iterations {} must be in 1..=1000 (warm rigid 0..=1000)",
                self.warm_rigid_iterations, self.warm_iterations, self.screen_iterations
            )));
        }
        if self.screen_points < 16 || self.screen_points > 1_000_000 {
            return Err(RefineError::Invalid(format!(
                "screen_points = {} must be in 16..=1000000",
                self.screen_points
            )));
        }
        if self.silhouette_points < 16 || self.silhouette_points > 1_000_000 {
            return Err(RefineError::Invalid(format!(
                "silhouette_points = {} must be in 16..=1000000",
                self.silhouette_points
            )));
        }
        if self.iterations == 0 || self.iterations > 1000 {
            return Err(RefineError::Invalid(format!(
                "iterations = {} must be in 1..=1000",
                self.iterations
            )));
        }
        if self.coarse_points < 16 || self.coarse_points > 1_000_000 {
            return Err(RefineError::Invalid(format!(
                "coarse_points = {} must be in 16..=1000000",
                self.coarse_points
            )));
        }
        if self.max_points < 16 || self.max_points > 1_000_000 {
            return Err(RefineError::Invalid(format!(
                "max_points = {} must be in 16..=1000000",
                self.max_points
            )));
        }
        if !(pos(self.gate_m)
            && pos(self.final_gate_m)
            && pos(self.huber_m)
            && self.point_weight.is_finite()
            && self.point_weight >= 0.0
            && self.prior_m2.is_finite()
            && self.prior_m2 >= 0.0
            && self.silhouette_weight.is_finite()
            && self.silhouette_weight >= 0.0)
        {
            return Err(RefineError::Invalid(
                "gates and Huber threshold must be positive, weights non-negative, all finite"
                    .into(),
            ));
        }
        Ok(())
    }
}

impl RefineOptions {
    /// The fit's options for a prop's `[track]` settings, `None` with the fit off.
    pub fn from_settings(settings: &TrackSettings) -> Option<RefineOptions> {
        settings
            .depth_fit
            .then(|| RefineOptions::default().with_settings(settings))
    }

    /// These options with a prop's `[track]` settings (the fit's on/off aside).
    pub fn with_settings(self, s: &TrackSettings) -> RefineOptions {
        RefineOptions {
            correspondence: s.correspondence,
            max_points: s.points,
            coarse_points: self.coarse_points.min(s.points),
            tracking_iterations: s.tracking_iterations,
            flips: s.flips,
            ..self
        }
    }
}

/// Most model points kept (triangle centroids, strided).
const MAX_MODEL_POINTS: usize = 6000;

/// The prop's linear shape model, sampled at triangle centroids. Immutable, `Sync`.
#[derive(Debug, Clone)]
pub struct ShapeModel {
    components: usize,
    /// Mean positions (object frame) and their per-s.d. component deltas (`p * C + k`).
    positions: Vec<Vec3>,
    position_basis: Vec<Vec3>,
    /// Per model point: its triangle (position indices), the mean of its vertices' component
    /// deltas (`j * C + k`) and its class code (1-based).
    triangles: Vec<[u32; 3]>,
    point_basis: Vec<Vec3>,
    /// Largest distance of a mean-shape position from the centroid, metres.
    radius: f32,
    class: Vec<u8>,
    classes: usize,
    /// Per model point, mean shape, object frame: the triangle's centroid and its edges
    /// `p1 - p0`, `p2 - p0` (the deformed normal is their cross product; the field path
    /// deforms only the points it pairs).
    centroids: Vec<Vec3>,
    edges: Vec<[Vec3; 2]>,
    /// Per model point and component (`j * C + k`): the deltas of the centroid and of the two
    /// edges, packed `[c.x, c.y, c.z, e1.x, .., e2.z, 0, 0, 0]`, so that deforming a point is a
    /// 12-lane multiply-add per component (it vectorises; three `Vec3`s apart did not).
    deform_basis: Vec<[f32; 12]>,
}

impl ShapeModel {
    /// Builds the model of `mesh` (the prop's mean mesh with its `pcK+`/`pcK-` morph targets in
    /// that order) with `components` components, classing each triangle by its albedo with
    /// `classifier`. Triangles whose albedo has no class are left out.
    pub fn new(
        mesh: &Mesh,
        classifier: &Classifier,
        components: usize,
    ) -> Result<ShapeModel, RefineError> {
        if mesh.morph_targets.len() < 2 * components {
            return Err(RefineError::Model(format!(
                "{} morph targets for {components} components",
                mesh.morph_targets.len()
            )));
        }
        let np = mesh.positions.len();
        let mut position_basis = Vec::new();
        position_basis
            .try_reserve_exact(np.saturating_mul(components))
            .map_err(|e| RefineError::Model(format!("{np} positions: {e}")))?;
        for p in 0..np {
            for k in 0..components {
                let d = mesh.morph_targets[2 * k].deltas.get(p).ok_or_else(|| {
                    RefineError::Model(format!("morph target {} is short", 2 * k))
                })?;
                position_basis.push(d * 0.5);
            }
        }
        let stride = mesh.triangles.len().div_ceil(MAX_MODEL_POINTS).max(1);
        // Duplicated triangles (scans have them) would give kiddo buckets of identical points.
        let mut seen = std::collections::HashSet::new();
        let mut triangles = Vec::new();
        let mut class = Vec::new();
        let mut classes = 0usize;
        for t in mesh.triangles.iter().step_by(stride) {
            let mut c = [0f32; 3];
            let mut pos = [0u32; 3];
            for (i, &v) in t.iter().enumerate() {
                let v = v as usize;
                let col = mesh.colour_at_vertex(v).ok_or_else(|| {
                    RefineError::Model("the mesh has neither colours nor a texture".into())
                })?;
                for (a, b) in c.iter_mut().zip(col) {
                    *a += b / 3.0;
                }
                pos[i] = *mesh.vertex_position.get(v).ok_or_else(|| {
                    RefineError::Model(format!("render vertex {v} has no position"))
                })?;
                if pos[i] as usize >= np {
                    return Err(RefineError::Model(format!(
                        "position {} out of range",
                        pos[i]
                    )));
                }
            }
            let code = classifier.code(c.map(crate::mesh::to_unorm8));
            let mut key = pos;
            key.sort_unstable();
            if code == 0 || !seen.insert(key) {
                continue;
            }
            classes = classes.max(code as usize);
            triangles.push(pos);
            class.push(code);
        }
        if triangles.len() < 16 {
            return Err(RefineError::Model(format!(
                "only {} triangles have a colour class of the prop's palette",
                triangles.len()
            )));
        }
        let mut point_basis = Vec::new();
        point_basis
            .try_reserve_exact(triangles.len().saturating_mul(components))
            .map_err(|e| RefineError::Model(format!("{} triangles: {e}", triangles.len())))?;
        for tri in &triangles {
            for k in 0..components {
                let s: Vec3 = tri
                    .iter()
                    .map(|&q| position_basis[q as usize * components + k])
                    .sum();
                point_basis.push(s / 3.0);
            }
        }
        let radius = mesh.positions.iter().map(|p| p.norm()).fold(0.0, f32::max);
        let mut deform_basis = Vec::new();
        deform_basis
            .try_reserve_exact(triangles.len().saturating_mul(components))
            .map_err(|e| RefineError::Model(format!("{} triangles: {e}", triangles.len())))?;
        let mut centroids = Vec::with_capacity(triangles.len());
        let mut edges = Vec::with_capacity(triangles.len());
        for (j, tri) in triangles.iter().enumerate() {
            let [p0, p1, p2] = tri.map(|q| mesh.positions[q as usize]);
            centroids.push((p0 + p1 + p2) / 3.0);
            edges.push([p1 - p0, p2 - p0]);
            for k in 0..components {
                let [b0, b1, b2] = tri.map(|q| position_basis[q as usize * components + k]);
                let (c, d1, d2) = (point_basis[j * components + k], b1 - b0, b2 - b0);
                let mut packed = [0f32; 12];
                for (i, v) in [c, d1, d2].iter().enumerate() {
                    packed[3 * i..3 * i + 3].copy_from_slice(v.as_slice());
                }
                deform_basis.push(packed);
            }
        }
        Ok(ShapeModel {
            centroids,
            edges,
            deform_basis,
            radius,
            components,
            positions: mesh.positions.clone(),
            position_basis,
            triangles,
            point_basis,
            class,
            classes,
        })
    }

    /// Shape components.
    pub fn components(&self) -> usize {
        self.components
    }

    /// Model points (classed triangles).
    pub fn points(&self) -> usize {
        self.triangles.len()
    }

    /// The depth window of observed points around their median depth: the object's radius
    /// (the mean shape's, widened by 20%) plus 2 cm of noise, metres.
    pub fn depth_window_m(&self) -> f32 {
        1.2 * self.radius + 0.02
    }

    /// A start for the translation: the one that puts the centroid of the model's visible
    /// surface (rotation `rotation`, coefficients `a`, triangles weighted by their area seen
    /// along the mean viewing direction, as pixels sample them) on the centroid of the observed
    /// points. `None` when nothing is observed or visible.
    pub fn initial_translation(&self, obs: &Observed, rotation: &Mat3, a: &[f32]) -> Option<Vec3> {
        if obs.is_empty() || a.len() != self.components {
            return None;
        }
        let mean_obs = obs.points.iter().sum::<Vec3>() / obs.len() as f32;
        let dir = mean_obs.try_normalize(1e-9)?;
        let a: Vec<f64> = a.iter().map(|&v| f64::from(v).clamp(-2.0, 2.0)).collect();
        let mut deformed = Vec::new();
        self.deformed(&a, &mut deformed);
        let (mut acc, mut total) = (Vec3::zeros(), 0f32);
        for tri in &self.triangles {
            let [p0, p1, p2] = tri.map(|i| deformed[i as usize]);
            let n = rotation * (p1 - p0).cross(&(p2 - p0));
            // Twice the triangle's area times its cosine to the view, facing the camera only.
            let w = -n.dot(&dir);
            if w > 0.0 {
                acc += rotation * ((p0 + p1 + p2) / 3.0) * w;
                total += w;
            }
        }
        (total > 0.0 && total.is_finite()).then(|| mean_obs - acc / total)
    }

    /// The deformed centroid of model point `j` and its unit normal (zero for a degenerate
    /// triangle), object frame, coefficients `a` (s.d., `components` of them).
    #[inline]
    fn deformed_point(&self, j: usize, a: &[f64]) -> (Vec3, Vec3) {
        let (x, e1, e2) = self.deformed_parts(j, a, false);
        let n = e1
            .cross(&e2)
            .try_normalize(1e-12)
            .unwrap_or_else(Vec3::zeros);
        (x, n)
    }

    /// The centroid and the two edges of model point `j` deformed by `a` (each coefficient
    /// clamped to +/-2 s.d. with `clamp`), object frame.
    #[inline]
    fn deformed_parts(&self, j: usize, a: &[f64], clamp: bool) -> (Vec3, Vec3, Vec3) {
        let c = self.components;
        let (x, [e1, e2]) = (self.centroids[j], self.edges[j]);
        let mut acc = [0f32; 12];
        for (i, v) in [x, e1, e2].iter().enumerate() {
            acc[3 * i..3 * i + 3].copy_from_slice(v.as_slice());
        }
        for (&ak, b) in a.iter().zip(&self.deform_basis[j * c..(j + 1) * c]) {
            let ak = if clamp {
                (ak as f32).clamp(-2.0, 2.0)
            } else {
                ak as f32
            };
            for (s, &d) in acc.iter_mut().zip(b) {
                *s += d * ak;
            }
        }
        let v = |i: usize| Vec3::new(acc[i], acc[i + 1], acc[i + 2]);
        (v(0), v(3), v(6))
    }

    /// The component deltas of model point `j` (per s.d., object frame).
    #[inline]
    fn centroid_basis(&self, j: usize) -> &[Vec3] {
        let c = self.components;
        &self.point_basis[j * c..(j + 1) * c]
    }

    /// [`ShapeModel::initial_translation`] without allocating: every model point's deformed
    /// triangle, weighted by its area seen along the mean viewing direction. Where the frame's
    /// border cuts the prop (some facing points project outside the image), the observed
    /// points are those of the part in view only: the visible centroid is taken again over the
    /// points that land in the image at the start found, [`BORDER_PASSES`] times. Without
    /// that the start sits inward by up to half the cut part, and from there the fit slides
    /// to a pose centimetres nearer that explains the part in view about as well.
    pub fn initial_translation_with(
        &self,
        obs: &Observed,
        rotation: &Mat3,
        a: &[f64],
    ) -> Option<Vec3> {
        if obs.is_empty() || a.len() != self.components {
            return None;
        }
        let mean_obs = obs.points.iter().sum::<Vec3>() / obs.len() as f32;
        let dir = rotation.transpose() * mean_obs.try_normalize(1e-9)?;
        let image = obs.camera.as_ref();
        let mut t = None;
        for _ in 0..=BORDER_PASSES {
            let (mut acc, mut total, mut cut) = (Vec3::zeros(), 0f32, false);
            for j in 0..self.points() {
                let (x, e1, e2) = self.deformed_parts(j, a, true);
                // Twice the triangle's area times its cosine to the view, facing the camera only.
                let w = -e1.cross(&e2).dot(&dir);
                if w <= 0.0 {
                    continue;
                }
                if let (Some(k), Some(t)) = (image, t) {
                    if !in_image(k, &(rotation * x + t)) {
                        cut = true;
                        continue;
                    }
                }
                acc += x * w;
                total += w;
            }
            if !(total > 0.0 && total.is_finite()) {
                return t;
            }
            let next = mean_obs - rotation * (acc / total);
            // The first pass takes every facing point; a pass that finds them all in view
            // changed nothing and is the last.
            let again = t.is_none() || cut;
            t = Some(next);
            if !again {
                break;
            }
        }
        t
    }

    fn deformed(&self, a: &[f64], out: &mut Vec<Vec3>) {
        out.clear();
        let c = self.components;
        out.extend(self.positions.iter().enumerate().map(|(p, m)| {
            let mut v = *m;
            for (k, &ak) in a.iter().enumerate().take(c) {
                v += self.position_basis[p * c + k] * ak as f32;
            }
            v
        }));
    }
}

/// Passes of [`ShapeModel::initial_translation_with`] over the points in view when the frame's
/// border cuts the prop (each moves the start outward; two settle it to a millimetre or so).
const BORDER_PASSES: usize = 2;

/// Whether the camera-frame point `p` projects into the `k.width x k.height` image.
fn in_image(k: &Intrinsics, p: &Vec3) -> bool {
    k.project(p).is_some_and(|px| {
        px.x >= 0.0 && px.y >= 0.0 && px.x < k.width as f32 && px.y < k.height as f32
    })
}

/// The observed points under the mask, camera frame, metres, with their class codes.
#[derive(Debug, Clone, Default)]
pub struct Observed {
    points: Vec<Vec3>,
    class: Vec<u8>,
    /// Where the model must not be: the mask's distance transform and the depth around it.
    silhouette: silhouette::Silhouette,
    /// The camera of the frame (its image bounds tell where the border cuts the prop).
    camera: Option<Intrinsics>,
}

impl Observed {
    /// The pixels of `codes` (class code per pixel, 0: not the object; `width x height`) with a
    /// depth `depth * scale` metres in `(0, 10]`, unprojected with `intrinsics`, strided on a
    /// square grid to at most `max_points`; then those within `window_m` of the median depth of
    /// the nearest depth cluster (`2 window_m` deep) that holds a tenth of them: pixels of the
    /// object's colours that see past it at its edges, or belong to things further back, are
    /// dropped.
    #[allow(clippy::too_many_arguments)]
    pub fn from_frame(
        depth: &[u16],
        scale: f32,
        codes: &[u8],
        width: u32,
        height: u32,
        intrinsics: &Intrinsics,
        max_points: usize,
        window_m: f32,
    ) -> Result<Observed, RefineError> {
        let mut o = Observed::default();
        o.fill(
            depth,
            scale,
            codes,
            width,
            height,
            intrinsics,
            (max_points, window_m, true),
            &mut FitScratch::default(),
        )?;
        Ok(o)
    }

    /// [`Observed::from_frame`] into `self`, reusing its buffers and `scratch`'s (no
    /// allocation once they have grown): `(max_points, window_m, silhouette)`, the mask's
    /// distance transform for the silhouette term computed only with `silhouette` (it costs
    /// a tenth of a millisecond a frame that a fit without the term would waste).
    #[allow(clippy::too_many_arguments)]
    pub fn fill(
        &mut self,
        depth: &[u16],
        scale: f32,
        codes: &[u8],
        width: u32,
        height: u32,
        intrinsics: &Intrinsics,
        (max_points, window_m, silhouette): (usize, f32, bool),
        scratch: &mut FitScratch,
    ) -> Result<(), RefineError> {
        let (w, h) = (width as usize, height as usize);
        self.points.clear();
        self.class.clear();
        self.silhouette.clear();
        self.camera =
            (intrinsics.width == width && intrinsics.height == height).then_some(*intrinsics);
        if depth.len() != w * h || codes.len() != w * h {
            return Err(RefineError::Invalid(format!(
                "{} depth values and {} codes for a {width}x{height} frame",
                depth.len(),
                codes.len()
            )));
        }
        if !(scale.is_finite() && scale > 0.0 && window_m.is_finite() && window_m >= 0.0) {
            return Err(RefineError::Invalid(format!(
                "depth scale {scale} and window {window_m} m must be positive and finite"
            )));
        }
        // Count the valid pixels and bound them, row by row (rows without a code are skipped
        // at memory speed).
        let (mut n, mut y0, mut y1, mut x0, mut x1) = (0usize, h, 0usize, w, 0usize);
        for y in 0..h {
            let row = &codes[y * w..(y + 1) * w];
            let Some((first, last)) = nonzero_span(row) else {
                continue;
            };
            let drow = &depth[y * w + first..=y * w + last];
            let k: usize = row[first..=last]
                .iter()
                .zip(drow)
                .map(|(&c, &d)| usize::from(c != 0 && d != 0))
                .sum();
            if k > 0 {
                n += k;
                y0 = y0.min(y);
                y1 = y;
                x0 = x0.min(first);
                x1 = x1.max(last);
            }
        }
        if n == 0 {
            return Ok(());
        }
        if silhouette {
            self.silhouette
                .fill(codes, depth, w, h, (x0, x1, y0, y1), scale, intrinsics);
        }
        let stride = ((n as f64 / max_points.max(1) as f64).sqrt().ceil() as usize).max(1);
        // The same grid as a scan of the whole frame from (0, 0).
        let (gy0, gx0) = (y0.div_ceil(stride) * stride, x0.div_ceil(stride) * stride);
        let max_raw = (10.0 / scale).min(65535.0) as u16;
        scratch.raw.clear();
        for y in (gy0..=y1).step_by(stride) {
            for x in (gx0..=x1).step_by(stride) {
                let i = y * w + x;
                let d = depth[i];
                if codes[i] == 0 || d == 0 || d > max_raw {
                    continue;
                }
                let z = f32::from(d) * scale;
                self.points
                    .push(intrinsics.unproject(&Vec2::new(x as f32, y as f32), z));
                self.class.push(codes[i]);
                scratch.raw.push(d);
            }
        }
        if self.points.is_empty() {
            return Ok(());
        }
        // The nearest cluster in depth with at least a tenth of the points: the prop in front of
        // anything of its colours further back. On a histogram of the raw depths (cumulative
        // counts): the first depth d whose window [d, d + 2 window] holds enough points.
        let (dmin, dmax) = scratch
            .raw
            .iter()
            .fold((u16::MAX, 0u16), |(a, b), &d| (a.min(d), b.max(d)));
        let span = usize::from(dmax - dmin) + 1;
        let cum = &mut scratch.hist;
        cum.clear();
        cum.resize(span, 0);
        for &d in &scratch.raw {
            cum[usize::from(d - dmin)] += 1;
        }
        for b in 1..span {
            cum[b] += cum[b - 1];
        }
        let total = cum[span - 1] as usize;
        let need = (total / 10).max(16).min(total);
        let win = ((2.0 * window_m / scale) as usize).min(span);
        let mut median = {
            let mid = (total / 2) as u32;
            cum.partition_point(|&c| c <= mid)
        };
        for b in 0..span {
            let before = if b == 0 { 0 } else { cum[b - 1] };
            if cum[b] == before {
                continue;
            }
            let end = cum[(b + win).min(span - 1)];
            if (end - before) as usize >= need {
                let mid = (before + end) / 2;
                median = cum.partition_point(|&c| c <= mid);
                break;
            }
        }
        let median_m = (dmin as usize + median) as f32 * scale;
        let mut k = 0;
        for i in 0..self.points.len() {
            if (self.points[i].z - median_m).abs() <= window_m {
                self.points[k] = self.points[i];
                self.class[k] = self.class[i];
                k += 1;
            }
        }
        self.points.truncate(k);
        self.class.truncate(k);
        Ok(())
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when no point was kept.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// The first and last index of a nonzero byte of `row`, by blocks of 32 (the OR of a block
/// vectorises, so the rows without the object cost little).
fn nonzero_span(row: &[u8]) -> Option<(usize, usize)> {
    const B: usize = 32;
    let any = |c: &[u8]| c.iter().fold(0u8, |a, &b| a | b) != 0;
    let full = row.len() / B * B;
    let first = row[..full]
        .chunks_exact(B)
        .position(any)
        .and_then(|b| row[b * B..].iter().position(|&v| v != 0).map(|p| b * B + p))
        .or_else(|| row[full..].iter().position(|&v| v != 0).map(|p| full + p))?;
    let last = row[full..]
        .iter()
        .rposition(|&v| v != 0)
        .map(|p| full + p)
        .or_else(|| {
            row[..full].chunks_exact(B).rposition(any).and_then(|b| {
                row[b * B..(b + 1) * B]
                    .iter()
                    .rposition(|&v| v != 0)
                    .map(|p| b * B + p)
            })
        })
        .unwrap_or(first);
    Some((first, last))
}

/// A pose and shape: `x_cam = rotation * v(coefficients) + translation`.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Object-to-camera rotation.
    pub rotation: Mat3,
    /// The object's centroid in the camera frame, metres.
    pub translation: Vec3,
    /// Shape coefficients, s.d.
    pub coefficients: Vec<f32>,
}

/// What a refinement did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefineReport {
    /// Iterations run.
    pub iterations: u32,
    /// Observed points.
    pub points: usize,
    /// Points paired in the last iteration.
    pub inliers: usize,
    /// RMS point-to-plane residual of the paired points in the last iteration, metres.
    pub rms_m: f32,
    /// Mean over all observed points of the squared point-to-plane residual, capped at the
    /// final gate squared (an unpaired point costs the cap), m^2: lower explains more. The
    /// field path adds the silhouette term's mean capped square over the tested model points,
    /// times its weight.
    pub cost_m2: f32,
    /// Share of the silhouette term's tested model points (facing the camera) that stick out
    /// of the mask into free space in the last iteration: a wrong pose that explains the
    /// visible points shows here. Field path; 0 without the term and on the k-d tree path.
    pub outside: f32,
}

/// A prop's refinement: its shape model, the fit's settings and, for
/// [`Correspondence::Field`], the model's nearest-point field. Immutable, `Sync`.
#[derive(Debug, Clone)]
pub struct DepthFit {
    /// The shape model.
    pub model: ShapeModel,
    /// The fit's settings.
    pub options: RefineOptions,
    field: Option<NearestField>,
}

impl DepthFit {
    /// The model of `mesh` with `components` components classed by `classifier`, and `options`.
    pub fn new(
        mesh: &Mesh,
        classifier: &Classifier,
        components: usize,
        options: RefineOptions,
    ) -> Result<DepthFit, RefineError> {
        options.validate()?;
        let model = ShapeModel::new(mesh, classifier, components)?;
        let field = match options.correspondence {
            Correspondence::Field => Some(NearestField::new(&model, options.gate_m)?),
            Correspondence::Kdtree => None,
        };
        Ok(DepthFit {
            model,
            options,
            field,
        })
    }

    /// The nearest-point field (the field path only).
    pub fn field(&self) -> Option<&NearestField> {
        self.field.as_ref()
    }

    /// [`DepthFit::observe`] into `out`, reusing its buffers and `scratch`'s.
    #[allow(clippy::too_many_arguments)]
    pub fn observe_into(
        &self,
        depth: &[u16],
        scale: f32,
        codes: &[u8],
        width: u32,
        height: u32,
        intrinsics: &Intrinsics,
        scratch: &mut FitScratch,
        out: &mut Observed,
    ) -> Result<(), RefineError> {
        out.fill(
            depth,
            scale,
            codes,
            width,
            height,
            intrinsics,
            (
                self.options.max_points,
                self.model.depth_window_m(),
                self.field.is_some() && self.options.silhouette_weight > 0.0,
            ),
            scratch,
        )
    }

    /// The shape to start a fit from the network's prediction `predicted` with
    /// ([`RefineOptions::network_shape`]).
    pub fn start_shape(&self, predicted: &[f32]) -> Vec<f32> {
        if self.options.network_shape {
            predicted.to_vec()
        } else {
            vec![0.0; predicted.len()]
        }
    }

    /// The observed points of one frame: `codes` (class code per pixel), `depth` (u16, `scale`
    /// metres per unit) of a `width x height` frame ([`Observed::from_frame`] with this fit's
    /// point budget and the model's depth window).
    pub fn observe(
        &self,
        depth: &[u16],
        scale: f32,
        codes: &[u8],
        width: u32,
        height: u32,
        intrinsics: &Intrinsics,
    ) -> Result<Observed, RefineError> {
        Observed::from_frame(
            depth,
            scale,
            codes,
            width,
            height,
            intrinsics,
            self.options.max_points,
            self.model.depth_window_m(),
        )
    }

    /// Fits `obs` starting from the rotation and coefficients of a prediction; the translation
    /// starts at [`ShapeModel::initial_translation`]. With `try_flips` (and
    /// [`RefineOptions::flips`]) also from the half turns, one of which must lower the cost by
    /// a fifth to win. `None` when too few points pair.
    pub fn fit_observed(
        &self,
        obs: &Observed,
        rotation: &Mat3,
        coefficients: &[f32],
        try_flips: bool,
    ) -> Result<Option<(Estimate, RefineReport)>, RefineError> {
        self.fit_observed_with(
            &mut FitScratch::default(),
            obs,
            rotation,
            coefficients,
            try_flips,
        )
    }

    /// [`DepthFit::fit_observed`] with the caller's scratch (no allocation but the returned
    /// coefficients on the field path, once `scratch` has grown).
    pub fn fit_observed_with(
        &self,
        scratch: &mut FitScratch,
        obs: &Observed,
        rotation: &Mat3,
        coefficients: &[f32],
        try_flips: bool,
    ) -> Result<Option<(Estimate, RefineReport)>, RefineError> {
        check_start(
            rotation,
            &Vec3::zeros(),
            coefficients,
            self.model.components,
        )?;
        if let Some(field) = &self.field {
            let o = &self.options;
            return self.fit_field(
                field,
                scratch,
                obs,
                (rotation, None),
                coefficients,
                flips(try_flips && o.flips),
                field::Budget {
                    rigid: o.rigid_iterations,
                    full: o.iterations,
                    fine: o.fine_iterations,
                    coarse_points: o.coarse_points,
                },
            );
        }
        let flips = flips(self.options.flips && try_flips);
        // Each start's pose alone first; the full fit from the best of them.
        let mut best: Option<(Estimate, RefineReport)> = None;
        for f in flips {
            let r = rotation * f;
            let Some(t) = self.model.initial_translation(obs, &r, coefficients) else {
                return Ok(None);
            };
            let init = Estimate {
                rotation: r,
                translation: t,
                coefficients: coefficients.to_vec(),
            };
            let (est, rep) = if flips.len() > 1 {
                refine_phases(
                    &self.model,
                    obs,
                    &init,
                    &self.options,
                    (self.options.rigid_iterations.max(1), 0),
                    0,
                )?
            } else {
                refine(&self.model, obs, &init, &self.options)?
            };
            // A half turn must explain the points clearly better than the prediction itself.
            let margin = if best.is_some() { FLIP_MARGIN } else { 1.0 };
            if rep.inliers > 0
                && best
                    .as_ref()
                    .is_none_or(|b| rep.cost_m2 < margin * b.1.cost_m2)
            {
                best = Some((est, rep));
            }
        }
        if flips.len() > 1 {
            if let Some((e, _)) = &best {
                let init = Estimate {
                    coefficients: coefficients.to_vec(),
                    ..e.clone()
                };
                let (est, rep) = refine(&self.model, obs, &init, &self.options)?;
                best = (rep.inliers > 0).then_some((est, rep));
            }
        }
        Ok(best)
    }
}

impl DepthFit {
    /// The fit of a frame with nothing to go on but the network's `rotation` (acquiring: no
    /// filter state): the pose alone, the shape held at `coefficients`, for
    /// [`RefineOptions::rigid_iterations`] + [`RefineOptions::iterations`] iterations (the last
    /// [`RefineOptions::fine_iterations`] on every point), from the prediction and its half
    /// turns ([`RefineOptions::flips`]) or, with `search`, from all 24 turns of a cube about it
    /// (object frame); several starts are screened alone and the fit runs from the best.
    ///
    /// The shape is held because acquisition asks whether the prop is there at all: its
    /// deformations move the surface by millimetres, which do not decide that, but with the
    /// shape free a wrong pose bends the model over whatever it lies on (a panel of the
    /// prop's colours, a hand) until the re-rendering test passes (docs/results.md). The
    /// filters' fits free it from the next frame. `search` is for the views the network gets a
    /// quarter turn wrong (a hand across the prop, the frame's border cutting it), which the
    /// half turns do not reach. On the k-d tree path: [`DepthFit::fit_observed_with`] with
    /// flips (shape free).
    pub fn fit_acquired_with(
        &self,
        scratch: &mut FitScratch,
        obs: &Observed,
        rotation: &Mat3,
        coefficients: &[f32],
        search: bool,
    ) -> Result<Option<(Estimate, RefineReport)>, RefineError> {
        let o = &self.options;
        let Some(field) = &self.field else {
            return self.fit_observed_with(scratch, obs, rotation, coefficients, true);
        };
        let starts = if search && o.flips {
            &TURNS[..]
        } else {
            flips(o.flips)
        };
        self.fit_field(
            field,
            scratch,
            obs,
            (rotation, None),
            coefficients,
            starts,
            field::Budget {
                rigid: o.rigid_iterations + o.iterations,
                full: 0,
                fine: o.fine_iterations,
                coarse_points: o.coarse_points,
            },
        )
    }

    /// The fit of a frame started from the filters' state (rotation, coefficients, and the
    /// predicted `translation`, camera frame, metres; `None`: the start that puts the model's
    /// visible centroid on the observed points'): one start,
    /// [`RefineOptions::tracking_rigid_iterations`] and
    /// [`RefineOptions::tracking_iterations`] on the field path (the k-d tree path: as
    /// [`DepthFit::fit_observed`] without flips, from the centroid's start). `None` when too
    /// few points pair.
    pub fn fit_tracked_with(
        &self,
        scratch: &mut FitScratch,
        obs: &Observed,
        rotation: &Mat3,
        translation: Option<&Vec3>,
        coefficients: &[f32],
    ) -> Result<Option<(Estimate, RefineReport)>, RefineError> {
        match &self.field {
            Some(field) => self.fit_field(
                field,
                scratch,
                obs,
                (rotation, translation),
                coefficients,
                flips(false),
                field::Budget {
                    rigid: self.options.tracking_rigid_iterations,
                    full: self.options.tracking_iterations,
                    fine: self.options.tracking_fine_iterations,
                    coarse_points: self.options.coarse_points,
                },
            ),
            None => self.fit_observed_with(scratch, obs, rotation, coefficients, false),
        }
    }

    /// The fit of a frame started from the network's prediction while the filters hold a
    /// state (`translation` as in [`DepthFit::fit_tracked_with`], the state's for a longer fit
    /// of the state itself): on the field path with the warm budget
    /// ([`RefineOptions::warm_rigid_iterations`] and the next two), with `try_flips` also from
    /// the half turns; the k-d tree path and a tracker with no state use
    /// [`DepthFit::fit_observed_with`]. `None` when too few points pair.
    pub fn fit_predicted_with(
        &self,
        scratch: &mut FitScratch,
        obs: &Observed,
        (rotation, translation): (&Mat3, Option<&Vec3>),
        coefficients: &[f32],
        try_flips: bool,
    ) -> Result<Option<(Estimate, RefineReport)>, RefineError> {
        let o = &self.options;
        match &self.field {
            Some(field) => self.fit_field(
                field,
                scratch,
                obs,
                (rotation, translation),
                coefficients,
                flips(try_flips && o.flips),
                field::Budget {
                    rigid: o.warm_rigid_iterations,
                    full: o.warm_iterations,
                    fine: o.warm_fine_iterations,
                    coarse_points: o.coarse_points,
                },
            ),
            None => self.fit_observed_with(scratch, obs, rotation, coefficients, try_flips),
        }
    }

    /// The field path of the fits from `rotation` turned by each of `starts` (object frame):
    /// with several, each start's pose alone first on a coarse subset
    /// ([`RefineOptions::screen_points`], [`RefineOptions::screen_iterations`]; for more than
    /// the four flips [`SEARCH_POINTS`] and [`SEARCH_ITERATIONS`]), then `budget`
    /// from the best of them (the first start, the prediction itself, wins unless another's
    /// cost is below [`FLIP_MARGIN`] of the best); with one, `budget` from it, at `translation`
    /// when given ([`ShapeModel::initial_translation_with`] otherwise, and for every start of
    /// several).
    #[allow(clippy::too_many_arguments)]
    fn fit_field(
        &self,
        field: &NearestField,
        s: &mut FitScratch,
        obs: &Observed,
        (rotation, translation): (&Mat3, Option<&Vec3>),
        coefficients: &[f32],
        starts: &[Mat3],
        budget: field::Budget,
    ) -> Result<Option<(Estimate, RefineReport)>, RefineError> {
        let o = &self.options;
        o.validate()?;
        let c = self.model.components;
        check_start(rotation, &Vec3::zeros(), coefficients, c)?;
        s.start_a.clear();
        s.start_a
            .extend(coefficients.iter().map(|&v| f64::from(v).clamp(-2.0, 2.0)));
        let mut best: Option<(field::Pose, RefineReport)> = None;
        for f in starts {
            let r = rotation * f;
            let Some(t) = self.model.initial_translation_with(obs, &r, &s.start_a) else {
                return Ok(None);
            };
            let t = match translation {
                Some(t) if starts.len() == 1 => *t,
                _ => t,
            };
            let mut pose = field::Pose {
                q: nalgebra::UnitQuaternion::from_matrix(&r.cast::<f64>()),
                t: t.cast::<f64>(),
            };
            s.a.clone_from(&s.start_a);
            let b = if starts.len() > flips(true).len() {
                field::Budget {
                    rigid: SEARCH_ITERATIONS,
                    full: 0,
                    fine: 0,
                    coarse_points: SEARCH_POINTS.min(o.screen_points),
                }
            } else if starts.len() > 1 {
                field::Budget {
                    rigid: o.screen_iterations,
                    full: 0,
                    fine: 0,
                    coarse_points: o.screen_points,
                }
            } else {
                budget
            };
            let rep = field::run(&self.model, field, s, obs, o, &mut pose, b);
            let margin = if best.is_some() { FLIP_MARGIN } else { 1.0 };
            if rep.inliers > 0
                && best
                    .as_ref()
                    .is_none_or(|b| rep.cost_m2 < margin * b.1.cost_m2)
            {
                best = Some((pose, rep));
            }
        }
        if starts.len() > 1 {
            if let Some((mut pose, _)) = best {
                s.a.clone_from(&s.start_a);
                let rep = field::run(&self.model, field, s, obs, o, &mut pose, budget);
                best = (rep.inliers > 0).then_some((pose, rep));
            }
        }
        Ok(best.map(|(pose, rep)| {
            (
                Estimate {
                    rotation: pose.q.to_rotation_matrix().into_inner().cast::<f32>(),
                    translation: pose.t.cast::<f32>(),
                    coefficients: s.a.iter().map(|&v| v as f32).collect(),
                },
                rep,
            )
        }))
    }
}

/// A start must be finite and have one coefficient per component.
fn check_start(
    rotation: &Mat3,
    translation: &Vec3,
    coefficients: &[f32],
    c: usize,
) -> Result<(), RefineError> {
    let finite = rotation.iter().all(|v| v.is_finite())
        && translation.iter().all(|v| v.is_finite())
        && coefficients.iter().all(|v| v.is_finite());
    if !finite {
        return Err(RefineError::Invalid(
            "the start's rotation, translation and coefficients must be finite".into(),
        ));
    }
    if coefficients.len() != c {
        return Err(RefineError::Invalid(format!(
            "{} coefficients for a model of {c} components",
            coefficients.len()
        )));
    }
    Ok(())
}

/// The correspondence gate of iteration `it` of `iters`, metres: geometric from
/// [`RefineOptions::gate_m`] to [`RefineOptions::final_gate_m`] (the last one, or the only one,
/// at the final gate). Shared by the k-d tree and the field fits.
fn gate_at(opt: &RefineOptions, it: u32, iters: u32) -> f64 {
    let frac = if iters > 1 {
        f64::from(it) / f64::from(iters - 1)
    } else {
        1.0
    };
    f64::from(opt.gate_m) * (f64::from(opt.final_gate_m) / f64::from(opt.gate_m)).powf(frac)
}

/// The starts of a fit as turns of its rotation: the identity and, with `on`, the three half
/// turns.
fn flips(on: bool) -> &'static [Mat3] {
    if on {
        &TURNS[..4]
    } else {
        &TURNS[..1]
    }
}

/// Points of the acquisition search's screening of each of the 24 turns (at most
/// [`RefineOptions::screen_points`]): on room sequences (seeds 11, 101, 505, 707, 1102, 1203)
/// as good a choice as 4,000 points and 6 iterations, at under half the time (room 707's
/// acquiring frames, up to three candidates each: 28-42 ms of fit instead of 59-93 ms; both
/// measured with 4 screening iterations a turn, before [`SEARCH_ITERATIONS`] became 12).
pub const SEARCH_POINTS: usize = 1000;

/// Rigid iterations of the acquisition search's screening of each turn. Four left the right
/// turn of Spot under a hand behind a wrong one: its fit from the true pose holds at a lower
/// cost (room 505: 2.5e-5 against 4.4e-5 m^2, 4,940 against 3,112 inliers) but had not got
/// there in four. With twelve, Spot's room sequences (seeds 7-505) have 4 bad frames of 2,400
/// instead of 60, and seeds 2001-2008 205 instead of 309; the demo sponge's are the same but
/// for one reacquisition in room 1203 taken at its near-symmetric half turn (21 bad frames
/// instead of 3). The search finds more, panels of the prop's colours too, which
/// the acquisition's excess test refuses (`tracker::MAX_EXCESS`).
pub const SEARCH_ITERATIONS: u32 = 12;

/// A half turn replaces the prediction's own fit when its cost is below this fraction of it.
const FLIP_MARGIN: f32 = 0.8;

/// The 24 rotations of a cube, object frame: the identity, the half turns about the x, y and
/// z axes (the flips), then the quarter turns and the turns about the diagonals.
const TURNS: [Mat3; 24] = [
    Mat3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    Mat3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0),
    Mat3::new(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0),
    Mat3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0),
    Mat3::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0),
    Mat3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0),
    Mat3::new(-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0),
    Mat3::new(-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, -1.0, 0.0),
    Mat3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0),
    Mat3::new(0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    Mat3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0),
    Mat3::new(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0),
    Mat3::new(0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0),
    Mat3::new(0.0, 1.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0),
    Mat3::new(0.0, -1.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0),
    Mat3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0),
    Mat3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
    Mat3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
    Mat3::new(0.0, 0.0, -1.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0),
    Mat3::new(0.0, 0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
    Mat3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0),
    Mat3::new(0.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, 0.0),
    Mat3::new(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0),
    Mat3::new(0.0, 0.0, -1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 0.0),
];

type Mat = nalgebra::DMatrix<f64>;
type Vector = nalgebra::DVector<f64>;

/// Refines `init` against `obs` with `model` (module doc). Returns `init` unchanged, with
/// `inliers = 0`, when too few points pair (the object is hidden, or the start is far off).
pub fn refine(
    model: &ShapeModel,
    obs: &Observed,
    init: &Estimate,
    opt: &RefineOptions,
) -> Result<(Estimate, RefineReport), RefineError> {
    refine_phases(
        model,
        obs,
        init,
        opt,
        (opt.rigid_iterations, opt.iterations),
        opt.fine_iterations,
    )
}

/// [`refine`] with `rigid` pose-only iterations then `full` pose-and-shape ones, the last
/// `fine` of them on every point; the gate shrinks over all of them.
fn refine_phases(
    model: &ShapeModel,
    obs: &Observed,
    init: &Estimate,
    opt: &RefineOptions,
    (rigid, full): (u32, u32),
    fine: u32,
) -> Result<(Estimate, RefineReport), RefineError> {
    opt.validate()?;
    let c = model.components;
    let finite = init.rotation.iter().all(|v| v.is_finite())
        && init.translation.iter().all(|v| v.is_finite())
        && init.coefficients.iter().all(|v| v.is_finite());
    if !finite {
        return Err(RefineError::Invalid(
            "the start's rotation, translation and coefficients must be finite".into(),
        ));
    }
    if init.coefficients.len() != c {
        return Err(RefineError::Invalid(format!(
            "{} coefficients for a model of {c} components",
            init.coefficients.len()
        )));
    }
    let mut q = nalgebra::UnitQuaternion::from_matrix(&init.rotation.cast::<f64>());
    let mut rot = q.to_rotation_matrix().into_inner();
    let mut t = init.translation.cast::<f64>();
    let mut a: Vec<f64> = init
        .coefficients
        .iter()
        .map(|&v| f64::from(v).clamp(-2.0, 2.0))
        .collect();
    let mut report = RefineReport {
        points: obs.len(),
        ..Default::default()
    };
    let min_pairs = (6 + c).max(12);
    if obs.len() < min_pairs {
        return Ok((init.clone(), report));
    }
    let dim = 6 + c;
    let mut deformed = Vec::new();
    // Per visible model point: camera-frame position, normal, object-frame offset from the
    // centroid (rotated), and its triangle.
    let mut cam_pts: Vec<nalgebra::Vector3<f64>> = Vec::new();
    let mut cam_nrm: Vec<nalgebra::Vector3<f64>> = Vec::new();
    let mut idx: Vec<usize> = Vec::new();
    let iters = rigid + full;
    let mut best: Option<(Estimate, RefineReport)> = None;
    for it in 0..iters {
        let gate = gate_at(opt, it, iters);
        model.deformed(&a, &mut deformed);
        cam_pts.clear();
        cam_nrm.clear();
        idx.clear();
        let mut trees: Vec<KdTree<f64, 3>> = (0..model.classes).map(|_| KdTree::new()).collect();
        for (j, tri) in model.triangles.iter().enumerate() {
            let [p0, p1, p2] = tri.map(|i| deformed[i as usize].cast::<f64>());
            let n = (p1 - p0).cross(&(p2 - p0));
            let Some(n) = n.try_normalize(1e-12) else {
                continue;
            };
            let x = rot * ((p0 + p1 + p2) / 3.0) + t;
            let n = rot * n;
            // Facing the camera (a little past grazing counts).
            if n.dot(&x) > 0.1 * x.norm() {
                continue;
            }
            let k = model.class[j] as usize - 1;
            if let Some(tree) = trees.get_mut(k) {
                tree.add(&[x.x, x.y, x.z], cam_pts.len() as u64);
                cam_pts.push(x);
                cam_nrm.push(n);
                idx.push(j);
            }
        }
        let pw = f64::from(opt.point_weight);
        let huber = f64::from(opt.huber_m);
        let cap = f64::from(opt.final_gate_m).powi(2);
        let step = if it + fine >= iters {
            1
        } else {
            obs.len().div_ceil(opt.coarse_points).max(1)
        };
        let used = obs.len().div_ceil(step);
        // Per-chunk sums in parallel, added in chunk order (the same bytes every run).
        let add_point = |acc: &mut Sums, i: usize| {
            let (p, code) = (&obs.points[i], obs.class[i]);
            let Some(tree) = trees.get(code as usize - 1) else {
                return;
            };
            if tree.size() == 0 {
                return;
            }
            let p = p.cast::<f64>();
            let nn = tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z]);
            if nn.distance > gate * gate {
                return;
            }
            let m = nn.item as usize;
            let (x, n) = (cam_pts[m], cam_nrm[m]);
            let rv = x - t;
            // d x / d a_k = R * the mean of the triangle's component deltas.
            acc.db.clear();
            acc.db.extend(
                model.point_basis[idx[m] * c..(idx[m] + 1) * c]
                    .iter()
                    .map(|s| rot * s.cast::<f64>()),
            );
            // Point-to-plane.
            let r = n.dot(&(x - p));
            let w = if r.abs() <= huber {
                1.0
            } else {
                huber / r.abs()
            };
            let rxn = rv.cross(&n);
            acc.row[..3].copy_from_slice(&[rxn.x, rxn.y, rxn.z]);
            acc.row[3..6].copy_from_slice(&[n.x, n.y, n.z]);
            for k in 0..c {
                acc.row[6 + k] = n.dot(&acc.db[k]);
            }
            accumulate(&mut acc.jtj, &mut acc.jtr, &acc.row, r, w);
            // Point-to-point, per axis: d x / d omega = -[Rv]x, so axis e: (Rv x e).
            if pw > 0.0 {
                let d = x - p;
                for e in 0..3 {
                    let mut unit = nalgebra::Vector3::zeros();
                    unit[e] = 1.0;
                    let g = rv.cross(&unit);
                    acc.row[..3].copy_from_slice(&[g.x, g.y, g.z]);
                    acc.row[3..6].copy_from_slice(&[unit.x, unit.y, unit.z]);
                    for k in 0..c {
                        acc.row[6 + k] = acc.db[k][e];
                    }
                    accumulate(&mut acc.jtj, &mut acc.jtr, &acc.row, d[e], w * pw);
                }
            }
            acc.pairs += 1;
            acc.sq += r * r;
            acc.capped += (r * r).min(cap);
        };
        let selected: Vec<usize> = (0..obs.len()).step_by(step).collect();
        let parts: Vec<Sums> = selected
            .par_chunks(CHUNK)
            .map(|chunk| {
                let mut acc = Sums::new(dim, c);
                for &i in chunk {
                    add_point(&mut acc, i);
                }
                acc
            })
            .collect();
        let mut total = Sums::new(dim, c);
        for part in &parts {
            total.add(part);
        }
        let Sums {
            mut jtj,
            mut jtr,
            pairs,
            sq,
            capped,
            ..
        } = total;
        report.iterations = it + 1;
        report.inliers = pairs;
        report.cost_m2 = ((capped + used.saturating_sub(pairs) as f64 * cap) / used as f64) as f32;
        report.rms_m = if pairs > 0 {
            (sq / pairs as f64).sqrt() as f32
        } else {
            0.0
        };
        if pairs < min_pairs {
            break;
        }
        for i in 0..dim {
            for j in 0..i {
                jtj[(i, j)] = jtj[(j, i)];
            }
        }
        let shape = it >= rigid;
        if !shape {
            // Pose only: the shape's unknowns are pinned (unit diagonal, no gradient).
            for k in 6..dim {
                for j in 0..dim {
                    jtj[(k, j)] = 0.0;
                    jtj[(j, k)] = 0.0;
                }
                jtj[(k, k)] = 1.0;
                jtr[k] = 0.0;
            }
        }
        // The prior and a little damping.
        let lambda = if shape { f64::from(opt.prior_m2) } else { 0.0 };
        for k in 0..c {
            jtj[(6 + k, 6 + k)] += lambda;
            jtr[6 + k] += lambda * a[k];
        }
        let scale = (0..dim).map(|i| jtj[(i, i)]).fold(0.0, f64::max).max(1e-12);
        for i in 0..dim {
            jtj[(i, i)] += 1e-9 * scale;
        }
        let Some(chol) = jtj.clone().cholesky() else {
            break;
        };
        let delta = -chol.solve(&jtr);
        if delta.iter().any(|v| !v.is_finite()) {
            break;
        }
        let mut omega = nalgebra::Vector3::new(delta[0], delta[1], delta[2]);
        let on = omega.norm();
        if on > 0.2 {
            omega *= 0.2 / on;
        }
        let mut dt = nalgebra::Vector3::new(delta[3], delta[4], delta[5]);
        let tn = dt.norm();
        if tn > 0.01 {
            dt *= 0.01 / tn;
        }
        q = nalgebra::UnitQuaternion::new(omega) * q;
        rot = q.to_rotation_matrix().into_inner();
        t += dt;
        let mut da_max = 0f64;
        for k in 0..c {
            let v = (a[k] + delta[6 + k]).clamp(-2.0, 2.0);
            da_max = da_max.max((v - a[k]).abs());
            a[k] = v;
        }
        best = Some((
            Estimate {
                rotation: rot.cast::<f32>(),
                translation: t.cast::<f32>(),
                coefficients: a.iter().map(|&v| v as f32).collect(),
            },
            report,
        ));
        if shape && step == 1 && omega.norm() < 2e-5 && dt.norm() < 2e-6 && da_max < 2e-3 {
            break;
        }
    }
    Ok(best.unwrap_or_else(|| {
        (
            init.clone(),
            RefineReport {
                inliers: 0,
                ..report
            },
        )
    }))
}

/// Observed points per parallel chunk of the normal equations' sums.
const CHUNK: usize = 512;

/// Sums of the normal equations over a chunk of points, with the chunk's scratch rows.
struct Sums {
    jtj: Mat,
    jtr: Vector,
    pairs: usize,
    sq: f64,
    capped: f64,
    row: Vec<f64>,
    db: Vec<nalgebra::Vector3<f64>>,
}

impl Sums {
    fn new(dim: usize, c: usize) -> Sums {
        Sums {
            jtj: Mat::zeros(dim, dim),
            jtr: Vector::zeros(dim),
            pairs: 0,
            sq: 0.0,
            capped: 0.0,
            row: vec![0.0; dim],
            db: Vec::with_capacity(c),
        }
    }

    fn add(&mut self, o: &Sums) {
        self.jtj += &o.jtj;
        self.jtr += &o.jtr;
        self.pairs += o.pairs;
        self.sq += o.sq;
        self.capped += o.capped;
    }
}

/// Adds `w * row^T row` (upper triangle) and `w * row * r` to the normal equations.
fn accumulate(jtj: &mut Mat, jtr: &mut Vector, row: &[f64], r: f64, w: f64) {
    let n = row.len();
    for i in 0..n {
        let wi = w * row[i];
        if wi == 0.0 {
            continue;
        }
        jtr[i] += wi * r;
        for j in i..n {
            jtj[(i, j)] += wi * row[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Quat;
    use crate::mesh::demo::DemoObject;
    use crate::mesh::MorphTarget;
    use crate::render::{self, Pose, RenderOptions};
    use crate::vision::Palette;

    /// The class code of every pixel of the render `f` (0 off the prop), as segmentation gives.
    fn codes_of(f: &render::Frame, classifier: &Classifier) -> Vec<u8> {
        f.rgb
            .chunks_exact(3)
            .zip(&f.mask)
            .map(|(p, &m)| {
                if m != 0 {
                    classifier.code([p[0], p[1], p[2]])
                } else {
                    0
                }
            })
            .collect()
    }

    /// The demo sponge with two made-up components: a bend along x and a twist about x
    /// (`pcK+` at +2 s.d., `pcK-` its negative).
    fn bent_sponge() -> Mesh {
        let mut m = DemoObject::Sponge.mesh();
        let bend: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| Vec3::new(0.0, 0.0, 0.8 * p.x * p.x))
            .collect();
        let twist: Vec<Vec3> = m
            .positions
            .iter()
            .map(|p| {
                let ang = 3.0 * p.x;
                Vec3::new(0.0, -ang * p.z, ang * p.y)
            })
            .collect();
        for (i, d) in [bend, twist].into_iter().enumerate() {
            m.morph_targets.push(MorphTarget {
                name: format!("pc{}+", i + 1),
                deltas: d.clone(),
            });
            m.morph_targets.push(MorphTarget {
                name: format!("pc{}-", i + 1),
                deltas: d.iter().map(|v| -v).collect(),
            });
        }
        m
    }

    /// The bent sponge at its mean shape, rendered at a fixed pose, and its class codes.
    struct Seen {
        mesh: Mesh,
        classifier: Classifier,
        k: Intrinsics,
        q: Quat,
        f: render::Frame,
        codes: Vec<u8>,
    }

    fn sponge_seen() -> Seen {
        let mesh = bent_sponge();
        let classifier = Classifier::new(&Palette::demo()).unwrap();
        let k = Intrinsics::default();
        let q = Quat::from_euler_angles(-0.5, 0.7, 0.2);
        let pose = Pose {
            rotation: q,
            translation: Vec3::new(-0.01, 0.02, 0.5),
        };
        let f = render::render(&mesh, None, &pose, &k, &RenderOptions::default()).unwrap();
        let codes = codes_of(&f, &classifier);
        Seen {
            mesh,
            classifier,
            k,
            q,
            f,
            codes,
        }
    }

    /// [`sponge_seen`] with the default fit of two components and its observed points.
    fn sponge_observed() -> (Seen, DepthFit, Observed) {
        let seen = sponge_seen();
        let (fit, obs) = fit_and_observed(&seen);
        (seen, fit, obs)
    }

    /// The default fit of two components of `seen`'s mesh and the points of its codes.
    fn fit_and_observed(seen: &Seen) -> (DepthFit, Observed) {
        let fit = DepthFit::new(&seen.mesh, &seen.classifier, 2, RefineOptions::default()).unwrap();
        let f = &seen.f;
        let obs = fit
            .observe(&f.depth, 0.001, &seen.codes, f.width, f.height, &seen.k)
            .unwrap();
        (fit, obs)
    }

    #[test]
    fn the_fit_recovers_the_pose_and_the_shape_from_depth() {
        let mesh = bent_sponge();
        let classifier = Classifier::new(&Palette::demo()).unwrap();
        let model = ShapeModel::new(&mesh, &classifier, 2).unwrap();
        assert!(model.points() > 500, "{}", model.points());
        let k = Intrinsics::default();
        let truth_a = [1.3f32, -0.9];
        let weights: Vec<f32> = crate::blendshape::weights_of(&truth_a);
        let q = Quat::from_euler_angles(0.6, -0.4, 0.3);
        let pose = Pose {
            rotation: q,
            translation: Vec3::new(0.02, -0.01, 0.45),
        };
        let pos = render::deform(&mesh, &weights).unwrap();
        let f = render::render(&mesh, Some(&pos), &pose, &k, &RenderOptions::default()).unwrap();
        let codes = codes_of(&f, &classifier);
        let obs = Observed::from_frame(&f.depth, 0.001, &codes, f.width, f.height, &k, 1500, 0.2)
            .unwrap();
        assert!(obs.len() > 500, "{}", obs.len());
        // Start 12 degrees and 6 mm off, at the mean shape.
        let off = Quat::from_axis_angle(&Vec3::y_axis(), 12f32.to_radians());
        let init = Estimate {
            rotation: (off * q).to_rotation_matrix().into_inner(),
            translation: pose.translation + Vec3::new(0.004, -0.003, 0.003),
            coefficients: vec![0.0, 0.0],
        };
        let (est, rep) = refine(&model, &obs, &init, &RefineOptions::default()).unwrap();
        let rot_err =
            crate::track::params::geodesic_deg(&est.rotation, &q.to_rotation_matrix().into_inner());
        let pos_err = (est.translation - pose.translation).norm();
        eprintln!(
            "rotation error {rot_err:.2} deg, position error {:.2} mm, coefficients {:?} \
             (truth {truth_a:?}), {} of {} points paired, rms {:.2} mm, {} iterations",
            pos_err * 1000.0,
            est.coefficients,
            rep.inliers,
            rep.points,
            rep.rms_m * 1000.0,
            rep.iterations
        );
        assert!(rot_err < 1.5, "rotation error {rot_err} deg");
        assert!(pos_err < 0.0015, "position error {pos_err} m");
        for (a, b) in est.coefficients.iter().zip(truth_a) {
            assert!(
                (a - b).abs() < 0.15,
                "{:?} vs {truth_a:?}",
                est.coefficients
            );
        }
        // Nothing observed: the start comes back unchanged.
        let empty = Observed::default();
        let (same, rep) = refine(&model, &empty, &init, &RefineOptions::default()).unwrap();
        assert_eq!(same, init);
        assert_eq!(rep.inliers, 0);
        // Wrong sizes are errors, not panics.
        assert!(
            Observed::from_frame(&f.depth, 0.001, &codes[1..], f.width, f.height, &k, 99, 0.2)
                .is_err()
        );
        let bad = Estimate {
            coefficients: vec![0.0],
            ..init.clone()
        };
        assert!(refine(&model, &obs, &bad, &RefineOptions::default()).is_err());
        let nan = Estimate {
            rotation: Mat3::from_element(f32::NAN),
            ..init
        };
        assert!(refine(&model, &obs, &nan, &RefineOptions::default()).is_err());
    }

    #[test]
    fn the_field_fit_matches_the_kdtree_fit_and_reuses_its_scratch() {
        let mesh = bent_sponge();
        let classifier = Classifier::new(&Palette::demo()).unwrap();
        let k = Intrinsics::default();
        let truth_a = [1.1f32, -0.7];
        let q = Quat::from_euler_angles(-0.5, 0.7, 0.2);
        let pose = Pose {
            rotation: q,
            translation: Vec3::new(-0.01, 0.02, 0.5),
        };
        let pos = render::deform(&mesh, &crate::blendshape::weights_of(&truth_a)).unwrap();
        let f = render::render(&mesh, Some(&pos), &pose, &k, &RenderOptions::default()).unwrap();
        let codes = codes_of(&f, &classifier);
        let truth_r = q.to_rotation_matrix().into_inner();
        let off = Quat::from_axis_angle(&Vec3::x_axis(), 15f32.to_radians());
        let start = (off * q).to_rotation_matrix().into_inner();
        let mut errs = Vec::new();
        for corr in [Correspondence::Kdtree, Correspondence::Field] {
            let opt = RefineOptions {
                correspondence: corr,
                ..Default::default()
            };
            let fit = DepthFit::new(&mesh, &classifier, 2, opt).unwrap();
            assert_eq!(fit.field().is_some(), corr == Correspondence::Field);
            let mut s = FitScratch::default();
            let mut obs = Observed::default();
            fit.observe_into(
                &f.depth, 0.001, &codes, f.width, f.height, &k, &mut s, &mut obs,
            )
            .unwrap();
            assert_eq!(
                obs.points,
                fit.observe(&f.depth, 0.001, &codes, f.width, f.height, &k)
                    .unwrap()
                    .points
            );
            let (e, rep) = fit
                .fit_observed_with(&mut s, &obs, &start, &[0.0, 0.0], true)
                .unwrap()
                .unwrap();
            // The same scratch again: the same bytes (nothing carried over).
            let (e2, rep2) = fit
                .fit_observed_with(&mut s, &obs, &start, &[0.0, 0.0], true)
                .unwrap()
                .unwrap();
            assert_eq!((&e, rep), (&e2, rep2));
            // From the converged state, the tracking fit stays put.
            let (t, _) = fit
                .fit_tracked_with(
                    &mut s,
                    &obs,
                    &e.rotation,
                    Some(&e.translation),
                    &e.coefficients,
                )
                .unwrap()
                .unwrap();
            let rot = crate::track::params::geodesic_deg(&e.rotation, &truth_r);
            let rot_t = crate::track::params::geodesic_deg(&t.rotation, &truth_r);
            let pos = (e.translation - pose.translation).norm();
            eprintln!(
                "{corr:?}: rotation {rot:.2} deg (tracked {rot_t:.2}), position {:.2} mm, \
                 coefficients {:?} tracked {:?}, {} iterations",
                pos * 1000.0,
                e.coefficients,
                t.coefficients,
                rep.iterations
            );
            assert!(rot < 1.5 && rot_t < 1.5, "{rot} {rot_t}");
            assert!(pos < 0.0015, "{pos}");
            for ((a, b), c) in e.coefficients.iter().zip(truth_a).zip(&t.coefficients) {
                assert!((a - b).abs() < 0.15 && (c - b).abs() < 0.15, "{e:?} {t:?}");
            }
            errs.push(rot);
            // The warm budget with the screened half turns, from a start turned half a turn
            // (the flip a doubtful state tries): back within a few degrees of the truth.
            let flipped = start * Mat3::from_diagonal(&Vec3::new(1.0, -1.0, -1.0));
            let (w, _) = fit
                .fit_predicted_with(&mut s, &obs, (&flipped, None), &[0.0, 0.0], true)
                .unwrap()
                .unwrap();
            let rot_w = crate::track::params::geodesic_deg(&w.rotation, &truth_r);
            assert!(rot_w < 5.0, "warm fit from the half turn: {rot_w} deg");
            // Without the half turns it cannot leave the flip.
            let (n, _) = fit
                .fit_predicted_with(&mut s, &obs, (&flipped, None), &[0.0, 0.0], false)
                .unwrap()
                .unwrap();
            let rot_n = crate::track::params::geodesic_deg(&n.rotation, &truth_r);
            assert!(rot_n > 90.0, "no flips, yet {rot_n} deg");
            // Errors, not panics.
            assert!(fit
                .fit_observed_with(&mut s, &obs, &start, &[0.0], true)
                .is_err());
            let nan = Mat3::from_element(f32::NAN);
            assert!(fit
                .fit_tracked_with(&mut s, &obs, &nan, None, &[0.0, 0.0])
                .is_err());
            let none = fit
                .fit_tracked_with(&mut s, &Observed::default(), &start, None, &[0.0, 0.0])
                .unwrap();
            assert!(none.is_none());
        }
    }

    #[test]
    fn the_search_finds_a_pose_a_quarter_turn_off_that_the_half_turns_miss() {
        let (seen, fit, obs) = sponge_observed();
        let q = seen.q;
        let truth = q.to_rotation_matrix().into_inner();
        let mut s = FitScratch::default();
        // The network's rotation a quarter turn about the object's y axis off.
        let quarter = Quat::from_axis_angle(&Vec3::y_axis(), 90f32.to_radians());
        let start = (q * quarter).to_rotation_matrix().into_inner();
        let (flips, _) = fit
            .fit_acquired_with(&mut s, &obs, &start, &[0.0, 0.0], false)
            .unwrap()
            .unwrap();
        let (found, rep) = fit
            .fit_acquired_with(&mut s, &obs, &start, &[0.0, 0.0], true)
            .unwrap()
            .unwrap();
        let off_flips = crate::track::params::geodesic_deg(&flips.rotation, &truth);
        let off = crate::track::params::geodesic_deg(&found.rotation, &truth);
        eprintln!("half turns: {off_flips:.1} deg off; search: {off:.2} deg, {rep:?}");
        assert!(off_flips > 20.0, "the half turns reach it: {off_flips} deg");
        assert!(off < 3.0, "search: {off} deg");
        // Without flips, the search is the one-start fit.
        let one = DepthFit::new(
            &seen.mesh,
            &seen.classifier,
            2,
            RefineOptions {
                flips: false,
                ..Default::default()
            },
        )
        .unwrap();
        let (a, _) = one
            .fit_acquired_with(&mut s, &obs, &start, &[0.0, 0.0], true)
            .unwrap()
            .unwrap();
        let (b, _) = one
            .fit_acquired_with(&mut s, &obs, &start, &[0.0, 0.0], false)
            .unwrap()
            .unwrap();
        assert_eq!(a, b);
        assert!(fit
            .fit_acquired_with(
                &mut s,
                &obs,
                &Mat3::from_element(f32::NAN),
                &[0.0, 0.0],
                true
            )
            .is_err());
    }

    #[test]
    fn an_acquisition_fit_holds_the_shape_and_the_tracking_fit_frees_it() {
        let (seen, fit, obs) = sponge_observed();
        let q = seen.q;
        let truth = q.to_rotation_matrix().into_inner();
        let mut s = FitScratch::default();
        // Started 10 deg off with a shape 1.5 s.d. off in both components.
        let tilt = Quat::from_axis_angle(&Vec3::x_axis(), 10f32.to_radians());
        let start = (q * tilt).to_rotation_matrix().into_inner();
        let a0 = [1.5, -1.5];
        let (held, _) = fit
            .fit_acquired_with(&mut s, &obs, &start, &a0, false)
            .unwrap()
            .unwrap();
        assert_eq!(held.coefficients, a0.to_vec(), "the shape moved");
        let off = crate::track::params::geodesic_deg(&held.rotation, &truth);
        let (freed, _) = fit
            .fit_observed_with(&mut s, &obs, &start, &a0, false)
            .unwrap()
            .unwrap();
        eprintln!(
            "held shape: {off:.2} deg off; freed: {:?}",
            freed.coefficients
        );
        assert!(off < 10.0, "the held-shape pose is {off} deg off");
        assert_ne!(
            freed.coefficients,
            a0.to_vec(),
            "the free fit kept the shape"
        );
    }

    /// The sponge of [`sponge_seen`] moved right until the frame's border cuts it: the frame,
    /// its codes and the true translation.
    fn sponge_at_the_border() -> (Seen, Vec3) {
        let mut seen = sponge_seen();
        let pose = Pose {
            rotation: seen.q,
            translation: Vec3::new(0.32, 0.02, 0.5),
        };
        let f =
            render::render(&seen.mesh, None, &pose, &seen.k, &RenderOptions::default()).unwrap();
        seen.codes = codes_of(&f, &seen.classifier);
        seen.f = f;
        (seen, pose.translation)
    }

    #[test]
    fn the_start_of_a_prop_cut_by_the_border_is_where_the_part_in_view_puts_it() {
        let (seen, truth) = sponge_at_the_border();
        let (w, h) = (seen.f.width as usize, seen.f.height as usize);
        // The border cuts it: coded pixels on the last column.
        assert!((0..h).any(|y| seen.codes[y * w + w - 1] != 0));
        let (fit, obs) = fit_and_observed(&seen);
        let r = seen.q.to_rotation_matrix().into_inner();
        let t = fit
            .model
            .initial_translation_with(&obs, &r, &[0.0, 0.0])
            .unwrap();
        // The points of the part in view alone (no camera: the whole prop's visible centroid).
        let mut blind = obs.clone();
        blind.camera = None;
        let t0 = fit
            .model
            .initial_translation_with(&blind, &r, &[0.0, 0.0])
            .unwrap();
        let (e, e0) = ((t - truth).norm(), (t0 - truth).norm());
        eprintln!(
            "start {:.1} mm off, {:.1} mm without the border",
            1e3 * e,
            1e3 * e0
        );
        assert!(e < 0.004 && e0 > 2.0 * e, "{e} {e0}");
    }

    #[test]
    fn the_tracked_fit_starts_at_the_state_s_position_not_at_the_centroid_of_what_is_in_view() {
        let (mut seen, truth) = sponge_at_the_border();
        let (w, h) = (seen.f.width as usize, seen.f.height as usize);
        // A hand's worth cleared from its lower half (the tracker clears what is in front).
        let rows: Vec<usize> = (0..h)
            .filter(|&y| (0..w).any(|x| seen.codes[y * w + x] != 0))
            .collect();
        let mid = rows[rows.len() / 2];
        for k in &mut seen.codes[mid * w..] {
            *k = 0;
        }
        let (fit, obs) = fit_and_observed(&seen);
        let r = seen.q.to_rotation_matrix().into_inner();
        let mut s = FitScratch::default();
        let held = |t: Option<&Vec3>, s: &mut FitScratch| {
            let (e, _) = fit
                .fit_tracked_with(s, &obs, &r, t, &[0.0, 0.0])
                .unwrap()
                .unwrap();
            (e.translation - truth).norm()
        };
        let (from_state, from_centroid) = (held(Some(&truth), &mut s), held(None, &mut s));
        eprintln!(
            "tracked fit {:.1} mm off from the state's position, {:.1} mm from the centroid",
            1e3 * from_state,
            1e3 * from_centroid
        );
        // What is in view is mostly one face, along which point-to-plane slides freely: the
        // state's start keeps the slide to about half the centroid's.
        assert!(
            from_state < 0.015 && 1.5 * from_state < from_centroid,
            "{from_state} {from_centroid}"
        );
    }

    #[test]
    fn a_pose_off_the_outline_sticks_out_of_the_mask_and_the_true_one_does_not() {
        let Seen {
            mesh,
            classifier,
            k,
            q,
            f,
            codes,
        } = sponge_seen();
        // A wall 0.5 m behind the prop: free space around its outline.
        let depth: Vec<u16> = f
            .depth
            .iter()
            .map(|&d| if d == 0 { 1000 } else { d })
            .collect();
        let fit = DepthFit::new(&mesh, &classifier, 2, RefineOptions::default()).unwrap();
        let (mut s, mut obs) = (FitScratch::default(), Observed::default());
        fit.observe_into(
            &depth, 0.001, &codes, f.width, f.height, &k, &mut s, &mut obs,
        )
        .unwrap();
        let truth = q.to_rotation_matrix().into_inner();
        let (_, near) = fit
            .fit_tracked_with(&mut s, &obs, &truth, None, &[0.0, 0.0])
            .unwrap()
            .unwrap();
        // A quarter turn about the camera's axis, pose only: the long side where the short was.
        let turned = (Quat::from_axis_angle(&Vec3::z_axis(), 90f32.to_radians()) * q)
            .to_rotation_matrix()
            .into_inner();
        let (_, off) = fit
            .fit_predicted_with(&mut s, &obs, (&turned, None), &[0.0, 0.0], false)
            .unwrap()
            .unwrap();
        eprintln!(
            "outside: true pose {:.3}, turned {:.3}",
            near.outside, off.outside
        );
        assert!(near.outside < 0.05, "{near:?}");
        // Over the tracker's limit for a settled state (0.15).
        assert!(off.outside > 0.15, "{off:?}");
        // Without free space around it (no depth there) nothing is evidence.
        fit.observe_into(
            &f.depth, 0.001, &codes, f.width, f.height, &k, &mut s, &mut obs,
        )
        .unwrap();
        let (_, blind) = fit
            .fit_predicted_with(&mut s, &obs, (&turned, None), &[0.0, 0.0], false)
            .unwrap()
            .unwrap();
        assert_eq!(blind.outside, 0.0, "{blind:?}");
    }

    #[test]
    fn the_field_names_the_nearest_point_of_the_class() {
        let mesh = bent_sponge();
        let classifier = Classifier::new(&Palette::demo()).unwrap();
        let model = ShapeModel::new(&mesh, &classifier, 2).unwrap();
        let field = NearestField::new(&model, 0.02).unwrap();
        let mut rng = crate::rng::Rng::new(5, 0);
        let mut exact = 0;
        for _ in 0..500 {
            let j = (rng.next_u64() % model.points() as u64) as usize;
            let p = model.centroids[j] + rng.direction() * 0.003;
            let code = model.class[j];
            let got = field.lookup(&p, code).expect("inside the field");
            assert_eq!(model.class[got], code);
            let best = (0..model.points())
                .filter(|&i| model.class[i] == code)
                .map(|i| (model.centroids[i] - p).norm())
                .fold(f32::INFINITY, f32::min);
            let d = (model.centroids[got] - p).norm();
            // Within a cell's diagonal of the true nearest.
            assert!(d <= best + 0.0045, "{d} vs {best}");
            exact += usize::from(d <= best + 1e-6);
        }
        assert!(exact > 250, "{exact} of 500 exact");
        // Outside, a class the model lacks, NaN: nothing.
        assert!(field.lookup(&Vec3::repeat(1.0), 1).is_none());
        assert!(field.lookup(&Vec3::zeros(), 0).is_none());
        assert!(field.lookup(&Vec3::zeros(), 200).is_none());
        assert!(field.lookup(&Vec3::repeat(f32::NAN), 1).is_none());
    }

    #[test]
    fn nonzero_span_finds_the_ends() {
        let mut row = vec![0u8; 100];
        assert_eq!(nonzero_span(&row), None);
        row[40] = 1;
        assert_eq!(nonzero_span(&row), Some((40, 40)));
        row[3] = 2;
        row[97] = 3;
        assert_eq!(nonzero_span(&row), Some((3, 97)));
        row[97] = 0;
        row[70] = 1;
        assert_eq!(nonzero_span(&row), Some((3, 70)));
        assert_eq!(nonzero_span(&[0, 5]), Some((1, 1)));
        assert_eq!(nonzero_span(&[]), None);
    }

    #[test]
    fn track_settings_default_for_old_props_and_reject_bad_budgets() {
        let s: TrackSettings = serde_json::from_str("{}").unwrap();
        assert_eq!(s, TrackSettings::default());
        assert!(RefineOptions::from_settings(&s).is_some());
        let off: TrackSettings = serde_json::from_str(r#"{"depth_fit": false}"#).unwrap();
        assert!(RefineOptions::from_settings(&off).is_none());
        let k: TrackSettings =
            serde_json::from_str(r#"{"correspondence": "kdtree", "points": 5000}"#).unwrap();
        let o = RefineOptions::from_settings(&k).unwrap();
        assert_eq!(o.correspondence, Correspondence::Kdtree);
        assert_eq!((o.max_points, o.coarse_points), (5000, 4000));
        let bad = TrackSettings {
            points: 3,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
        // Every budget the settings accept, the fit accepts.
        for points in [
            *crate::prop::settings::POINTS.start(),
            *crate::prop::settings::POINTS.end(),
        ] {
            let edge = TrackSettings {
                points,
                tracking_iterations: *crate::prop::settings::ITERATIONS.end(),
                ..Default::default()
            };
            assert!(edge.validate().is_ok());
            assert!(RefineOptions::from_settings(&edge)
                .unwrap()
                .validate()
                .is_ok());
        }
        assert!(serde_json::from_str::<TrackSettings>(r#"{"pionts": 5}"#).is_err());
    }

    #[test]
    fn observed_points_keep_the_nearest_depth_cluster() {
        let k = Intrinsics::default();
        let (w, h) = (40u32, 30u32);
        let n = (w * h) as usize;
        // Left third: the prop at 0.5 m; the rest: the same colour class on a wall at 1.5 m
        // (twice as many pixels); one pixel without depth, one without a class.
        let mut depth = vec![1500u16; n];
        let mut codes = vec![1u8; n];
        for y in 0..h as usize {
            for x in 0..(w as usize / 3) {
                depth[y * w as usize + x] = 500 + (x % 3) as u16;
            }
        }
        depth[0] = 0;
        codes[1] = 0;
        let o = Observed::from_frame(&depth, 0.001, &codes, w, h, &k, 100_000, 0.1).unwrap();
        assert!(!o.is_empty());
        assert!(
            o.points.iter().all(|p| (p.z - 0.5).abs() < 0.01),
            "a wall point was kept"
        );
        assert_eq!(o.len(), 30 * 13 - 2);
        // Strided to the budget.
        let s = Observed::from_frame(&depth, 0.001, &codes, w, h, &k, 100, 0.1).unwrap();
        assert!(s.len() <= 100 && !s.is_empty(), "{}", s.len());
    }
}
