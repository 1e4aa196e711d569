//! The PCA blendshape model (the paper's Eq. 3): mean shape plus the principal components that
//! keep a given fraction of the variance of an aligned deformation set; component `i` with
//! coefficient s.d. `sigma_i` becomes the morph targets `pc{i}+` = `+2 sigma_i v_i` and `pc{i}-` =
//! `-2 sigma_i v_i`, so a coefficient `a` (in s.d.) maps to weights `w+ = clamp(a/2, 0, 1)`,
//! `w- = clamp(-a/2, 0, 1)` (docs/design.md).
//!
//! Scale: the `3V x 3V` covariance is never formed. A randomised SVD (Halko, Martinsson & Tropp,
//! with power iterations) of the `K x 3V` data matrix, centred in place in f32, costs
//! `O(K 3V l)` for `l` components plus oversampling, each product one pass of faer's parallel
//! GEMM over the set; the sketch is grown once, to `max_components`, when its first
//! [`FIRST_COMPONENTS`] do not reach the kept variance. `scripts/bench-pca.sh` runs it beside
//! scikit-learn's randomised PCA on the same `.npy`.

use crate::mesh::{Mesh, MorphTarget};
use faer::{Accum, Mat, MatRef, Par};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use serde::Serialize;

/// Errors of the blendshape stage.
#[derive(Debug, thiserror::Error)]
pub enum BlendshapeError {
    /// Unusable input or options.
    #[error("cannot build blendshapes: {0}")]
    Invalid(String),
    /// The mesh could not be built or written.
    #[error(transparent)]
    Mesh(#[from] crate::mesh::MeshError),
}

/// PCA settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PcaOptions {
    /// Fraction of the variance the kept components must explain.
    pub variance: f64,
    /// Cap on the number of components.
    pub max_components: usize,
    /// Fraction of the samples held out (the last ones) to measure reconstruction.
    pub held_out: f64,
    /// Seed of the random projection.
    pub seed: u64,
    /// Power iterations of the randomised SVD.
    pub power_iterations: usize,
}

impl Default for PcaOptions {
    fn default() -> Self {
        PcaOptions {
            variance: 0.90,
            max_components: 32,
            held_out: 0.1,
            seed: 0,
            power_iterations: 3,
        }
    }
}

/// What the blendshapes stage writes beside `model.glb` (`blendshapes.json`): one schema for
/// `vrprops blendshapes` and `vrprops build` (docs/design.md). Deterministic: no timings, so the
/// same inputs and seed give the same bytes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageReport {
    /// Components kept.
    pub components: usize,
    /// Standard deviation of each component's coefficient, metres.
    pub sigma_m: Vec<f64>,
    /// Fraction of the total variance each component explains.
    pub explained_variance_ratio: Vec<f64>,
    /// Their sum.
    pub variance_kept: f64,
    /// Total variance (sum over coordinates), m^2.
    pub total_variance_m2: f64,
    /// RMS vertex distance to the reconstruction, metres: `train` and `held_out` (null when no
    /// sample was held out).
    pub reconstruction_rms_m: RmsReport,
    /// Samples fitted and held out.
    pub samples: SampleCounts,
    /// The PCA settings.
    pub options: PcaOptions,
    /// Bytes of the largest matrices held during the fit.
    pub working_bytes: usize,
    /// The morph targets of `model.glb`, in order (`pc1+`, `pc1-`, ...).
    pub target_names: Vec<String>,
}

/// Reconstruction RMS of [`StageReport`], metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RmsReport {
    /// Of the fitted samples.
    pub train: f64,
    /// Of the held-out samples (`None`: none held out).
    pub held_out: Option<f64>,
}

/// Sample counts of [`StageReport`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct SampleCounts {
    /// Fitted.
    pub train: usize,
    /// Held out.
    pub held_out: usize,
}

/// The blendshapes stage, as `vrprops blendshapes` and `vrprops build` run it: the PCA of
/// `aligned` (`[K, V, 3]` f32 positions of `rest`'s V vertices, metres, row-major, `shape` its
/// dimensions) and the model mesh (the rest mesh with the mean shape and the `pcK+`/`pcK-`
/// morph targets), with the report written beside it. `aligned` is centred in place ([`fit`]).
pub fn run_stage(
    rest: &Mesh,
    aligned: &mut [f32],
    shape: &[usize],
    opts: &PcaOptions,
) -> Result<(Mesh, StageReport), BlendshapeError> {
    let v = rest.positions.len();
    if shape.len() != 3 || shape[1] != v || shape[2] != 3 {
        return Err(BlendshapeError::Invalid(format!(
            "the aligned set has shape {shape:?}; expected [K, {v}, 3] for a mesh of {v} positions"
        )));
    }
    let pca = fit(aligned, shape[0], 3 * v, opts)?;
    let model = model_mesh(rest, &pca)?;
    let report = StageReport {
        components: pca.components.len(),
        sigma_m: pca.sigma.clone(),
        explained_variance_ratio: pca.explained_variance_ratio.clone(),
        variance_kept: pca.variance_kept,
        total_variance_m2: pca.total_variance,
        reconstruction_rms_m: RmsReport {
            train: pca.train_rms,
            held_out: pca.held_out_rms.is_finite().then_some(pca.held_out_rms),
        },
        samples: SampleCounts {
            train: pca.train_samples,
            held_out: pca.held_out_samples,
        },
        options: *opts,
        working_bytes: pca.working_bytes,
        target_names: model.morph_targets.iter().map(|t| t.name.clone()).collect(),
    };
    Ok((model, report))
}

/// A fitted PCA model over `d = 3V` coordinates (metres).
#[derive(Debug, Clone, Serialize)]
pub struct Pca {
    /// Mean shape, `d` values.
    pub mean: Vec<f64>,
    /// Unit principal directions, each `d` values, by decreasing variance.
    pub components: Vec<Vec<f64>>,
    /// Standard deviation of each component's coefficient, metres.
    pub sigma: Vec<f64>,
    /// Fraction of the total variance each component explains.
    pub explained_variance_ratio: Vec<f64>,
    /// Sum of `explained_variance_ratio`.
    pub variance_kept: f64,
    /// Total variance (sum over coordinates), m^2.
    pub total_variance: f64,
    /// Samples used for fitting.
    pub train_samples: usize,
    /// Samples held out.
    pub held_out_samples: usize,
    /// RMS vertex distance of the training samples to their reconstruction, metres.
    pub train_rms: f64,
    /// RMS vertex distance of the held-out samples to their reconstruction, metres (NaN if none).
    pub held_out_rms: f64,
    /// Bytes of the largest matrices held during the fit.
    pub working_bytes: usize,
}

/// Oversampling of the randomised range finder: Halko, Martinsson & Tropp (2011, §4.2) find
/// `p = 5..10` enough for the sketch to hold the wanted subspace with high probability.
pub const OVERSAMPLE: usize = 10;

/// Components of the first sketch: most props need fewer (the demo sponge 12, a 10k-vertex scan
/// about 8); only when these do not reach the variance is a sketch of `max_components` made.
pub const FIRST_COMPONENTS: usize = 16;

fn gaussian(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let u =
        |r: &mut rand_chacha::ChaCha8Rng| ((r.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let (a, b) = (u(rng), u(rng));
    (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
}

/// Columns of the sample matrix summed in one task: 4 KiB of each row, so the pass streams.
const COLUMN_BLOCK: usize = 1024;

/// Subtracts from every row of `data` (`rows x d`, row-major) the mean of its first `n` rows,
/// and returns that mean. Deterministic whatever the thread count: each task sums a fixed block
/// of columns over the rows in order.
fn centre_in_place(data: &mut [f32], d: usize, n: usize) -> Vec<f64> {
    use rayon::prelude::*;
    let mut mean = vec![0.0f64; d];
    {
        let rows = &*data;
        mean.par_chunks_mut(COLUMN_BLOCK)
            .enumerate()
            .for_each(|(b, block)| {
                let (c0, width) = (b * COLUMN_BLOCK, block.len());
                for row in rows.chunks_exact(d).take(n) {
                    for (m, &v) in block.iter_mut().zip(&row[c0..c0 + width]) {
                        *m += f64::from(v);
                    }
                }
                for m in block.iter_mut() {
                    *m /= n as f64;
                }
            });
    }
    let mean32: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
    data.par_chunks_exact_mut(d).for_each(|row| {
        for (v, m) in row.iter_mut().zip(&mean32) {
            *v -= m;
        }
    });
    mean
}

/// Squared norm of each row of `x` (`rows x d`, row-major), accumulated in f64.
fn row_sq_norms(x: &[f32], d: usize) -> Vec<f64> {
    use rayon::prelude::*;
    x.par_chunks_exact(d)
        .map(|row| row.iter().map(|&v| f64::from(v) * f64::from(v)).sum())
        .collect()
}

/// `a b` with faer's parallel GEMM.
fn product(a: MatRef<'_, f32>, b: MatRef<'_, f32>) -> Mat<f32> {
    let mut out = Mat::<f32>::zeros(a.nrows(), b.ncols());
    faer::linalg::matmul::matmul(out.as_mut(), Accum::Replace, a, b, 1.0, Par::rayon(0));
    out
}

/// An orthonormal basis of the columns of `m` (thin Householder QR).
fn orthonormal(m: &Mat<f32>) -> Mat<f32> {
    m.qr().compute_thin_Q()
}

/// The randomised range finder with power iterations (Halko et al., Algorithms 4.1 and 4.4):
/// an orthonormal `n x l` basis `Q` with `X ~ Q Q^T X`. Each power iteration re-orthonormalises
/// both products, so the small singular values are not lost to rounding in f32.
fn range_finder(x: MatRef<'_, f32>, l: usize, power_iterations: usize, seed: u64) -> Mat<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let omega = Mat::<f32>::from_fn(x.ncols(), l, |_, _| gaussian(&mut rng) as f32);
    let mut q = orthonormal(&product(x, omega.as_ref()));
    for _ in 0..power_iterations {
        let z = orthonormal(&product(x.transpose(), q.as_ref()));
        q = orthonormal(&product(x, z.as_ref()));
    }
    q
}

/// The eigen-pairs of the covariance inside the range `q`: the thin SVD of `B = Q^T X` (in
/// f64), as squared singular values (decreasing) and unit right singular vectors (`d` each).
/// Signs follow scikit-learn's `svd_flip`: the largest coordinate of each vector is positive.
fn decompose(
    x: MatRef<'_, f32>,
    q: &Mat<f32>,
) -> Result<(Vec<f64>, Vec<Vec<f64>>), BlendshapeError> {
    // B^T = X^T Q, d x l: one pass over X.
    let bt = product(x.transpose(), q.as_ref());
    let b = Mat::<f64>::from_fn(bt.ncols(), bt.nrows(), |i, j| f64::from(bt[(j, i)]));
    let svd = b
        .thin_svd()
        .map_err(|e| BlendshapeError::Invalid(format!("the SVD did not converge: {e:?}")))?;
    let s = svd.S().column_vector();
    let v = svd.V();
    let mut order: Vec<usize> = (0..s.nrows()).collect();
    order.sort_by(|&a, &c| s[c].total_cmp(&s[a]));
    let vals = order.iter().map(|&i| s[i] * s[i]).collect();
    let vecs = order
        .iter()
        .map(|&i| {
            let mut col: Vec<f64> = (0..v.nrows()).map(|r| v[(r, i)]).collect();
            let big = col
                .iter()
                .copied()
                .fold(0.0f64, |m, c| if c.abs() > m.abs() { c } else { m });
            if big < 0.0 {
                col.iter_mut().for_each(|c| *c = -*c);
            }
            col
        })
        .collect();
    Ok((vals, vecs))
}

/// How many of the leading `vals` (squared singular values) reach `variance` of `total`, at most
/// `cap`; and whether they reach it.
fn components_for(vals: &[f64], total: f64, variance: f64, cap: usize) -> (usize, bool) {
    let mut acc = 0.0;
    for (i, v) in vals.iter().take(cap).enumerate() {
        acc += v / total.max(f64::MIN_POSITIVE);
        if acc >= variance {
            return (i + 1, true);
        }
    }
    (cap.min(vals.len()), false)
}

/// Sum of squared residuals of the rows of `x` (`rows x d`, centred, their squared norms
/// summing to `sq_norm`) after projection on the orthonormal `components`, and the row count:
/// `|x|^2 - |V^T x|^2` per row.
fn residual_sum(x: &[f32], d: usize, components: &[Vec<f64>], sq_norm: f64) -> (f64, usize) {
    let rows = x.len() / d.max(1);
    if rows == 0 {
        return (0.0, 0);
    }
    let mut explained = 0.0;
    if !components.is_empty() {
        let v = Mat::<f32>::from_fn(d, components.len(), |i, j| components[j][i] as f32);
        let p = product(MatRef::from_row_major_slice(x, rows, d), v.as_ref());
        for i in 0..rows {
            explained += (0..components.len())
                .map(|j| f64::from(p[(i, j)]).powi(2))
                .sum::<f64>();
        }
    }
    ((sq_norm - explained).max(0.0), rows)
}

/// Fits the model to `data` (`k` samples of `d` values each, row-major, metres), which it
/// centres in place: on return each row holds its sample less the mean of the fitted rows. No
/// copy of the set is made, so the memory held is the set plus `O((k + d) l)` for a sketch of
/// `l` columns; every product is one pass of faer's parallel f32 GEMM over the set.
///
/// The last `held_out` fraction of the rows is not fitted; it measures the reconstruction.
/// Reproducible for a seed on a machine (the sketch is seeded; the sums have a fixed order).
pub fn fit(data: &mut [f32], k: usize, d: usize, opt: &PcaOptions) -> Result<Pca, BlendshapeError> {
    if k < 2 || d == 0 || k.checked_mul(d) != Some(data.len()) {
        return Err(BlendshapeError::Invalid(format!(
            "{} values are not {k} samples of {d} coordinates (need at least 2 samples)",
            data.len()
        )));
    }
    let valid = opt.variance > 0.0 && opt.variance <= 1.0 && (0.0..0.9).contains(&opt.held_out);
    if !valid || opt.max_components == 0 {
        return Err(BlendshapeError::Invalid(
            "variance must lie in (0, 1], held-out in [0, 0.9), max-components >= 1".into(),
        ));
    }
    let held = ((k as f64 * opt.held_out).round() as usize).min(k - 2);
    let n = k - held;
    let mean = centre_in_place(data, d, n);
    let (train, test) = data.split_at(n * d);
    let total: f64 = row_sq_norms(train, d).iter().sum();
    let x = MatRef::from_row_major_slice(train, n, d);
    let rank_cap = n.min(d);
    let want = opt.max_components.min(rank_cap);
    // The first sketch; a second of `want` only when it falls short of the variance.
    let sketch = |cap: usize| -> Result<_, BlendshapeError> {
        let l = (cap + OVERSAMPLE).min(rank_cap);
        let q = range_finder(x, l, opt.power_iterations, opt.seed);
        let (vals, vecs) = decompose(x, &q)?;
        let (keep, reached) = components_for(&vals, total, opt.variance, cap);
        Ok((vals, vecs, keep, l, reached))
    };
    let mut fitted = sketch(want.min(FIRST_COMPONENTS))?;
    if !fitted.4 && want > FIRST_COMPONENTS {
        fitted = sketch(want)?;
    }
    let (vals, mut vecs, keep, l, _) = fitted;
    vecs.truncate(keep);
    let components = vecs;
    let sigma: Vec<f64> = vals[..keep]
        .iter()
        .map(|s2| (s2 / (n - 1) as f64).sqrt())
        .collect();
    let explained: Vec<f64> = vals[..keep]
        .iter()
        .map(|s2| s2 / total.max(f64::MIN_POSITIVE))
        .collect();
    // The training rows' norms are `total`: one pass over the set fewer.
    let (st, ct) = residual_sum(train, d, &components, total);
    let test_norm = row_sq_norms(test, d).iter().sum();
    let (sh, ch) = residual_sum(test, d, &components, test_norm);
    let v = (d / 3).max(1) as f64;
    Ok(Pca {
        mean,
        components,
        sigma,
        explained_variance_ratio: explained.clone(),
        variance_kept: explained.iter().sum(),
        total_variance: total / (n - 1) as f64,
        train_samples: n,
        held_out_samples: held,
        train_rms: (st / (ct as f64 * v)).sqrt(),
        held_out_rms: if ch > 0 {
            (sh / (ch as f64 * v)).sqrt()
        } else {
            f64::NAN
        },
        // The set, the sketch and its products (f32), B and V (f64).
        working_bytes: 4 * (k * d + 2 * d * l + 2 * n * l) + 8 * 2 * d * l,
    })
}

/// The blendshape model: `rest`'s attributes (UVs, texture, colours, normals) on the mean shape,
/// with the morph targets `pc1+`, `pc1-`, ... of `pca`.
pub fn model_mesh(rest: &Mesh, pca: &Pca) -> Result<Mesh, BlendshapeError> {
    let v = rest.positions.len();
    if pca.mean.len() != 3 * v {
        return Err(BlendshapeError::Invalid(format!(
            "the model has {} coordinates for a mesh of {v} positions",
            pca.mean.len()
        )));
    }
    let mut m = rest.clone();
    m.positions = pca
        .mean
        .chunks_exact(3)
        .map(|c| crate::math::Vec3::new(c[0] as f32, c[1] as f32, c[2] as f32))
        .collect();
    m.morph_targets.clear();
    for (i, (comp, s)) in pca.components.iter().zip(&pca.sigma).enumerate() {
        for (sign, suffix) in [(2.0, "+"), (-2.0, "-")] {
            let deltas = comp
                .chunks_exact(3)
                .map(|c| {
                    crate::math::Vec3::new(
                        (sign * s * c[0]) as f32,
                        (sign * s * c[1]) as f32,
                        (sign * s * c[2]) as f32,
                    )
                })
                .collect();
            m.morph_targets.push(MorphTarget {
                name: format!("pc{}{suffix}", i + 1),
                deltas,
            });
        }
    }
    m.validate()?;
    Ok(m)
}

/// Weights of the pair `pcK+`/`pcK-` for a coefficient `a` in standard deviations.
pub fn pair_weights(a: f64) -> (f64, f64) {
    ((a / 2.0).clamp(0.0, 1.0), (-a / 2.0).clamp(0.0, 1.0))
}

/// The blend weights `pc1+, pc1-, pc2+, ...` of coefficients `a` (s.d.), [`pair_weights`] each.
pub fn weights_of(a: &[f32]) -> Vec<f32> {
    a.iter()
        .flat_map(|&a| {
            let (p, m) = pair_weights(f64::from(a));
            [p as f32, m as f32]
        })
        .collect()
}

/// What an artist-made rig (a mesh that already has morph targets) offers the tracker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigReport {
    /// Target names, in order.
    pub target_names: Vec<String>,
    /// Largest vertex displacement of each target at weight 1, metres.
    pub max_displacement: Vec<f64>,
}

/// Validates the morph targets of an artist-made rig: at least one, unique non-empty names, each
/// moving some vertex (a target that moves nothing cannot be tracked).
pub fn validate_rig(mesh: &Mesh) -> Result<RigReport, BlendshapeError> {
    mesh.validate()?;
    if mesh.morph_targets.is_empty() {
        return Err(BlendshapeError::Invalid(
            "the glTF has no morph targets; build blendshapes from FEM samples instead".into(),
        ));
    }
    let mut names = std::collections::HashSet::new();
    let mut max_displacement = Vec::new();
    let diag = mesh.bounding_box().map_or(1.0, |b| f64::from(b.diagonal()));
    for t in &mesh.morph_targets {
        if t.name.trim().is_empty() || !names.insert(t.name.clone()) {
            return Err(BlendshapeError::Invalid(format!("morph target name '{}' is empty or repeated; name every target uniquely (mesh.extras.targetNames)", t.name)));
        }
        let m = t
            .deltas
            .iter()
            .map(|d| f64::from(d.norm()))
            .fold(0.0, f64::max);
        if m <= 1e-6 * diag {
            return Err(BlendshapeError::Invalid(format!(
                "morph target '{}' moves no vertex",
                t.name
            )));
        }
        max_displacement.push(m);
    }
    Ok(RigReport {
        target_names: mesh.morph_targets.iter().map(|t| t.name.clone()).collect(),
        max_displacement,
    })
}
