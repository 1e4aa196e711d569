//! Quasi-static corotational FEM: Newton-type iterations with the corotated linear tangent
//! `sum_e R_e K_e R_e^T` (SOFA's "large" hexahedra; the rotation's derivative is left out, as
//! there), each linear system solved matrix-free by conjugate gradients with a 3x3 block-Jacobi
//! preconditioner, loads applied in steps, convergence tested on the residual force.
//!
//! The tangent `sum_e R_e K_e R_e^T` is positive semi-definite by construction (each `K_e` is),
//! whatever the rotations; it is positive definite exactly when the constraints remove the six
//! rigid motions of every connected piece of the body. A "not positive definite" CG breakdown
//! therefore always meant an unheld body: a fixed region that caught the grid at one node or
//! along one line of nodes (a box around a face that missed the grid nodes, which lay outside
//! it), leaving rotations free, and CG wandering along that null space until rounding made
//! `p.Ap` negative or the Newton step diverged. [`Model::solve`] checks this up front
//! (`held_rigidly`) and says which piece is free, instead of failing inside CG.
//!
//! Threading: a [`Model`] is immutable and `Sync`; one `solve` runs on the calling thread, so
//! samples are solved in parallel by calling it from several threads.

use super::element::{lame, rotation, stiffness, Ke};
use super::grid::Grid;
use super::FemError;
use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// An isotropic linear-elastic material (small strains in each element's rotated frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Young's modulus, Pa.
    pub young: f64,
    /// Poisson ratio, in `[0, 0.49]`.
    pub poisson: f64,
}

impl Default for Material {
    /// A soft foam sponge: 100 kPa, Poisson 0.3.
    fn default() -> Self {
        Material {
            young: 1.0e5,
            poisson: 0.3,
        }
    }
}

impl Material {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), FemError> {
        if !(self.young.is_finite() && self.young > 0.0) {
            return Err(FemError::Invalid(format!(
                "Young's modulus {} Pa must be positive",
                self.young
            )));
        }
        if !(0.0..=0.49).contains(&self.poisson) {
            return Err(FemError::Invalid(format!(
                "Poisson ratio {} must lie in [0, 0.49]",
                self.poisson
            )));
        }
        Ok(())
    }
}

/// Boundary conditions and loads of one solve, per grid node.
#[derive(Debug, Clone, Default)]
pub struct Loads {
    /// Nodes held at their rest position.
    pub fixed: Vec<bool>,
    /// Nodes held at their rest position along some axes only (`true`: held; rollers).
    pub held: Vec<(u32, [bool; 3])>,
    /// Nodes moved to a target position (metres), reached gradually over the load steps.
    pub prescribed: Vec<(u32, Vector3<f64>)>,
    /// External force on each node, newtons (empty: none).
    pub forces: Vec<Vector3<f64>>,
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolveOptions {
    /// Load increments.
    pub load_steps: usize,
    /// Newton iterations allowed per load step.
    pub max_newton: usize,
    /// Converged when the residual force is below this fraction of the load scale.
    pub tolerance: f64,
    /// Relative residual at which each CG solve stops.
    pub cg_tolerance: f64,
    /// CG iterations allowed per linear solve.
    pub max_cg: usize,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            load_steps: 4,
            max_newton: 100,
            tolerance: 1e-5,
            cg_tolerance: 1e-3,
            max_cg: 4000,
        }
    }
}

impl SolveOptions {
    /// The settings of random batches (`vrprops simulate --random`, `vrprops build`): two load
    /// steps and a residual tolerance of 1e-4 (the defaults, 4 steps and 1e-5, are for single
    /// solves that must be exact).
    pub fn random_batch() -> SolveOptions {
        SolveOptions {
            load_steps: 2,
            tolerance: 1e-4,
            ..SolveOptions::default()
        }
    }
}

/// What a solve cost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SolveStats {
    /// Newton iterations over all load steps.
    pub newton_iterations: usize,
    /// CG iterations over all linear solves.
    pub cg_iterations: usize,
    /// Final residual relative to the load scale.
    pub residual: f64,
    /// Seconds spent on rotations and internal forces.
    pub assembly_seconds: f64,
    /// Seconds spent in CG.
    pub solve_seconds: f64,
}

/// A discretised body ready to solve.
#[derive(Debug, Clone)]
pub struct Model {
    /// The grid.
    pub grid: Grid,
    /// The material.
    pub material: Material,
    k: Ke,
}

type V3 = Vector3<f64>;

/// The per-element vectors of one product with the element stiffness, `24 x E` column-major
/// (column `e`: element `e`'s eight nodes, x y z each, in its rotated frame). Every element of
/// the regular grid has the same stiffness `K`, so the `E` products are one matrix product
/// (`Y = K U`, matrixmultiply's blocked kernel): the demo sponge's FEM ran 1.38x faster than
/// with `E` matrix-vector products (docs/performance.md). Allocated once per solve: 384 bytes
/// per element.
struct ElementBuffers {
    u: DMatrix<f64>,
    y: DMatrix<f64>,
}

impl ElementBuffers {
    fn new(elements: usize) -> ElementBuffers {
        ElementBuffers {
            u: DMatrix::zeros(24, elements),
            y: DMatrix::zeros(24, elements),
        }
    }

    /// `y = k u`.
    fn multiply(&mut self, k: &Ke) {
        self.y.gemm(1.0, k, &self.u, 0.0);
    }
}

impl Model {
    /// A model of `grid` made of `material`.
    pub fn new(grid: Grid, material: Material) -> Result<Model, FemError> {
        material.validate()?;
        let (l, m) = lame(material.young, material.poisson);
        let k = stiffness(&grid.spacing, l, m);
        Ok(Model { grid, material, k })
    }

    fn rotations(&self, x: &[V3]) -> Vec<Matrix3<f64>> {
        self.grid
            .elements
            .iter()
            .map(|el| rotation(&el.map(|n| x[n as usize]), &self.grid.spacing))
            .collect()
    }

    /// Internal elastic force at positions `x` (newtons, per node): `-sum R K (R^T x - X)`.
    pub fn internal_forces(&self, x: &[V3]) -> Vec<V3> {
        let rots = self.rotations(x);
        let mut buf = ElementBuffers::new(self.grid.elements.len());
        self.forces_with(x, &rots, &mut buf)
    }

    fn forces_with(&self, x: &[V3], rots: &[Matrix3<f64>], buf: &mut ElementBuffers) -> Vec<V3> {
        let rest = &self.grid.nodes;
        let elements = self.grid.elements.iter().zip(rots);
        for ((el, r), mut u) in elements.zip(buf.u.column_iter_mut()) {
            // Displacements in the element's rotated frame, about its centroid: measuring from
            // the origin instead would leave a spurious second-order stretch |X| theta^2 / 2.
            let rt = r.transpose();
            let xc = el.iter().map(|&n| x[n as usize]).sum::<V3>() / 8.0;
            let rc = el.iter().map(|&n| rest[n as usize]).sum::<V3>() / 8.0;
            for (a, &n) in el.iter().enumerate() {
                let n = n as usize;
                u.fixed_rows_mut::<3>(3 * a)
                    .copy_from(&(rt * (x[n] - xc) - (rest[n] - rc)));
            }
        }
        buf.multiply(&self.k);
        let mut f = vec![V3::zeros(); x.len()];
        let elements = self.grid.elements.iter().zip(rots);
        for ((el, r), fl) in elements.zip(buf.y.column_iter()) {
            for a in 0..8 {
                f[el[a] as usize] -= r * fl.fixed_rows::<3>(3 * a);
            }
        }
        f
    }

    fn apply_tangent(
        &self,
        v: &[V3],
        rots: &[Matrix3<f64>],
        out: &mut [V3],
        buf: &mut ElementBuffers,
    ) {
        let elements = self.grid.elements.iter().zip(rots);
        for ((el, r), mut u) in elements.zip(buf.u.column_iter_mut()) {
            let rt = r.transpose();
            for a in 0..8 {
                u.fixed_rows_mut::<3>(3 * a)
                    .copy_from(&(rt * v[el[a] as usize]));
            }
        }
        buf.multiply(&self.k);
        out.iter_mut().for_each(|o| *o = V3::zeros());
        let elements = self.grid.elements.iter().zip(rots);
        for ((el, r), y) in elements.zip(buf.y.column_iter()) {
            for a in 0..8 {
                out[el[a] as usize] += r * y.fixed_rows::<3>(3 * a);
            }
        }
    }

    fn block_jacobi(&self, rots: &[Matrix3<f64>], n: usize) -> Vec<Matrix3<f64>> {
        let mut d = vec![Matrix3::zeros(); n];
        for (el, r) in self.grid.elements.iter().zip(rots) {
            for a in 0..8 {
                let kaa: Matrix3<f64> = self.k.fixed_view::<3, 3>(3 * a, 3 * a).into_owned();
                d[el[a] as usize] += r * kaa * r.transpose();
            }
        }
        d.into_iter()
            .map(|m| m.try_inverse().unwrap_or_else(Matrix3::zeros))
            .collect()
    }

    /// Preconditioned CG on the constrained tangent system; returns the iterations used.
    fn cg(
        &self,
        rots: &[Matrix3<f64>],
        b: &[V3],
        free: &[V3],
        opt: &SolveOptions,
        x: &mut [V3],
        buf: &mut ElementBuffers,
    ) -> Result<usize, FemError> {
        let n = b.len();
        let pinv = self.block_jacobi(rots, n);
        let dot = |a: &[V3], b: &[V3]| a.iter().zip(b).map(|(p, q)| p.dot(q)).sum::<f64>();
        x.iter_mut().for_each(|v| *v = V3::zeros());
        let mut r: Vec<V3> = b
            .iter()
            .zip(free)
            .map(|(v, f)| v.component_mul(f))
            .collect();
        let b_norm = dot(&r, &r).sqrt();
        if b_norm == 0.0 {
            return Ok(0);
        }
        let mut z: Vec<V3> = r
            .iter()
            .zip(&pinv)
            .zip(free)
            .map(|((v, m), f)| (m * v).component_mul(f))
            .collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        let mut ap = vec![V3::zeros(); n];
        for it in 1..=opt.max_cg {
            self.apply_tangent(&p, rots, &mut ap, buf);
            for (v, f) in ap.iter_mut().zip(free) {
                v.component_mul_assign(f);
            }
            let pap = dot(&p, &ap);
            if pap.is_nan() || pap <= 0.0 {
                return Err(FemError::Solver(format!("the stiffness is not positive definite (p.Ap = {pap:e}); an element inverted (a load too large for the resolution: use more load steps)")));
            }
            let alpha = rz / pap;
            for i in 0..n {
                x[i] += p[i] * alpha;
                r[i] -= ap[i] * alpha;
            }
            if dot(&r, &r).sqrt() <= opt.cg_tolerance * b_norm {
                return Ok(it);
            }
            for i in 0..n {
                z[i] = (pinv[i] * r[i]).component_mul(&free[i]);
            }
            let rz_new = dot(&r, &z);
            let beta = rz_new / rz;
            rz = rz_new;
            for i in 0..n {
                p[i] = z[i] + p[i] * beta;
            }
        }
        Err(FemError::Solver(format!(
            "conjugate gradients did not converge in {} iterations",
            opt.max_cg
        )))
    }

    /// Checks that the held components (`free[i][k] == 0`) remove the six rigid motions of every
    /// connected piece of the grid: the tangent is then positive definite. A piece held at one
    /// node or along one line of nodes would turn freely, and CG would break down on it. A piece
    /// with no force and no prescribed node stays at rest and is not checked (loose debris of
    /// a scan).
    fn held_rigidly(&self, free: &[V3], loads: &Loads) -> Result<(), FemError> {
        let n = free.len();
        // Connected pieces (elements sharing a node), by union-find over the nodes.
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for el in &self.grid.elements {
            let a = find(&mut parent, el[0] as usize);
            for &b in &el[1..] {
                let b = find(&mut parent, b as usize);
                parent[b] = a;
            }
        }
        // Ordered, so that the piece an error names does not depend on hashing.
        let mut pieces: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for i in 0..n {
            let r = find(&mut parent, i);
            pieces.entry(r).or_default().push(i);
        }
        let nodes = &self.grid.nodes;
        let size = self.grid.h * self.grid.dims.iter().copied().max().unwrap_or(1) as f64;
        let mut moved = vec![false; n];
        for &(i, _) in &loads.prescribed {
            moved[i as usize] = true;
        }
        for (i, f) in loads.forces.iter().enumerate() {
            if *f != V3::zeros() {
                moved[i] = true;
            }
        }
        for members in pieces.values() {
            if !members.iter().any(|&i| moved[i]) {
                continue;
            }
            let c = members.iter().map(|&i| nodes[i]).sum::<V3>() / members.len() as f64;
            // Gram matrix of the six rigid modes (translations, rotations about c scaled by the
            // body's size) over the held components: singular exactly when a mode stays free.
            let mut g = nalgebra::Matrix6::<f64>::zeros();
            for &i in members {
                let p = (nodes[i] - c) / size;
                for k in 0..3 {
                    if free[i][k] != 0.0 {
                        continue;
                    }
                    let mut e = V3::zeros();
                    e[k] = 1.0;
                    // Component k of translation t_j is delta_jk; of rotation w_j: (e_j x p)_k.
                    let m = nalgebra::Vector6::new(
                        e.x,
                        e.y,
                        e.z,
                        (V3::x().cross(&p))[k],
                        (V3::y().cross(&p))[k],
                        (V3::z().cross(&p))[k],
                    );
                    g += m * m.transpose();
                }
            }
            let ev = g.symmetric_eigen().eigenvalues;
            let (lo, hi) = ev
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &e| (a.min(e), b.max(e)));
            if lo.is_nan() || lo <= 1e-9 * hi.max(1e-300) {
                let lo_corner = members
                    .iter()
                    .fold(V3::repeat(f64::INFINITY), |a, &i| a.inf(&nodes[i]));
                let hi_corner = members
                    .iter()
                    .fold(V3::repeat(f64::NEG_INFINITY), |a, &i| a.sup(&nodes[i]));
                let held = members
                    .iter()
                    .filter(|&&i| free[i] != V3::repeat(1.0))
                    .count();
                return Err(FemError::Unheld(format!(
                    "the piece of the body within [{:.4}, {:.4}, {:.4}]-[{:.4}, {:.4}, {:.4}] m is held at {held} grid node(s) that do not stop it moving or turning (none, one, or all on one line); make a [[fixed]] or [[displace]] box take in more of its surface, e.g. a whole face",
                    lo_corner.x, lo_corner.y, lo_corner.z, hi_corner.x, hi_corner.y, hi_corner.z
                )));
            }
        }
        Ok(())
    }

    /// Solves for the equilibrium positions (metres, per node) under `loads`.
    pub fn solve(
        &self,
        loads: &Loads,
        opt: &SolveOptions,
    ) -> Result<(Vec<V3>, SolveStats), FemError> {
        let n = self.grid.nodes.len();
        // Per node and axis: 1 free, 0 held.
        let mut free = vec![V3::repeat(1.0); n];
        for (i, &f) in loads.fixed.iter().enumerate().take(n) {
            if f {
                free[i] = V3::zeros();
            }
        }
        for &(i, axes) in &loads.held {
            let c = free
                .get_mut(i as usize)
                .ok_or_else(|| FemError::Invalid(format!("held node {i} out of range")))?;
            for k in 0..3 {
                if axes[k] {
                    c[k] = 0.0;
                }
            }
        }
        for &(i, _) in &loads.prescribed {
            let c = free
                .get_mut(i as usize)
                .ok_or_else(|| FemError::Invalid(format!("prescribed node {i} out of range")))?;
            *c = V3::zeros();
        }
        if free.iter().all(|f| *f == V3::repeat(1.0)) {
            return Err(FemError::Invalid(
                "the body is not held anywhere: add a fixed or displaced region".into(),
            ));
        }
        if !loads.forces.is_empty() && loads.forces.len() != n {
            return Err(FemError::Invalid("one force per node expected".into()));
        }
        self.held_rigidly(&free, loads)?;
        let rest = &self.grid.nodes;
        let mut x = rest.clone();
        let mut stats = SolveStats::default();
        let total_force: f64 = loads
            .forces
            .iter()
            .map(|f| f.norm_squared())
            .sum::<f64>()
            .sqrt();
        let mut reference = total_force;
        let mut dx = vec![V3::zeros(); n];
        let mut buf = ElementBuffers::new(self.grid.elements.len());
        let steps = opt.load_steps.max(1);
        for step in 1..=steps {
            let alpha = step as f64 / steps as f64;
            for &(i, target) in &loads.prescribed {
                let i = i as usize;
                x[i] = rest[i] + (target - rest[i]) * alpha;
            }
            let residual = |x: &[V3], rots: &[Matrix3<f64>], buf: &mut ElementBuffers| {
                let mut r = self.forces_with(x, rots, buf);
                for (i, ri) in r.iter_mut().enumerate() {
                    if let Some(f) = loads.forces.get(i) {
                        *ri += f * alpha;
                    }
                    ri.component_mul_assign(&free[i]);
                }
                let norm = r.iter().map(|v| v.norm_squared()).sum::<f64>().sqrt();
                (r, norm)
            };
            let t0 = Instant::now();
            let mut rots = self.rotations(&x);
            let (mut r, mut norm) = residual(&x, &rots, &mut buf);
            stats.assembly_seconds += t0.elapsed().as_secs_f64();
            reference = reference.max(norm).max(f64::MIN_POSITIVE);
            let mut converged = norm <= opt.tolerance * reference;
            let mut it = 0;
            while !converged {
                if it == opt.max_newton {
                    stats.residual = norm / reference;
                    return Err(FemError::NotConverged {
                        iterations: stats.newton_iterations,
                        residual: stats.residual,
                    });
                }
                it += 1;
                stats.newton_iterations += 1;
                let t1 = Instant::now();
                stats.cg_iterations += self.cg(&rots, &r, &free, opt, &mut dx, &mut buf)?;
                stats.solve_seconds += t1.elapsed().as_secs_f64();
                // Full steps: a residual-norm line search would reject the right step, because
                // the first linear step leaves a second-order stretch (theta^2 h) whose force is
                // large next to a small load although the displacement it needs is tiny.
                let t2 = Instant::now();
                for (a, d) in x.iter_mut().zip(&dx) {
                    *a += d;
                }
                rots = self.rotations(&x);
                (r, norm) = residual(&x, &rots, &mut buf);
                stats.assembly_seconds += t2.elapsed().as_secs_f64();
                if std::env::var_os("VRP_FEM_TRACE").is_some() {
                    eprintln!("step {step} it {it} residual {:.3e}", norm / reference);
                }
                if !norm.is_finite() || norm > 1e6 * reference {
                    return Err(FemError::Solver(
                        "the solution diverged (an element inverted?); use more load steps".into(),
                    ));
                }
                converged = norm <= opt.tolerance * reference;
            }
            stats.residual = norm / reference;
        }
        Ok((x, stats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::demo::grid_box;

    #[test]
    fn corotated_forces_match_linear_ones_for_small_displacements() {
        let mesh = grid_box(crate::math::Vec3::new(0.2, 0.02, 0.02), [10, 1, 1], [0; 6]);
        let model = Model::new(
            Grid::new(&mesh, 20).unwrap(),
            Material {
                young: 1e6,
                poisson: 0.3,
            },
        )
        .unwrap();
        let n = model.grid.nodes.len();
        // A small bending-like displacement field.
        let x: Vec<V3> = model
            .grid
            .nodes
            .iter()
            .map(|p| p + V3::new(0.0, 0.0, -1e-3 * (p.x + 0.1).powi(2)))
            .collect();
        let f_co = model.internal_forces(&x);
        let ident = vec![Matrix3::identity(); model.grid.elements.len()];
        let f_lin = model.forces_with(
            &x,
            &ident,
            &mut ElementBuffers::new(model.grid.elements.len()),
        );
        let rots = model.rotations(&x);
        let max_angle = rots
            .iter()
            .map(|r| nalgebra::Rotation3::from_matrix_unchecked(*r).angle())
            .fold(0.0, f64::max);
        let diff: f64 = (0..n)
            .map(|i| (f_co[i] - f_lin[i]).norm())
            .fold(0.0, f64::max);
        let mag: f64 = (0..n).map(|i| f_lin[i].norm()).fold(0.0, f64::max);
        assert!(
            diff < 0.05 * mag,
            "corotated {diff:e} vs linear {mag:e}, max angle {max_angle}"
        );
    }
}
