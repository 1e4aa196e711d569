//! The PCA blendshape model (the paper's Eq. 3): mean shape plus the principal components that
//! keep a given fraction of the variance of an aligned deformation set; component `i` with
//! coefficient s.d. `sigma_i` becomes the morph targets `pc{i}+` = `+2 sigma_i v_i` and `pc{i}-` =
//! `-2 sigma_i v_i`, so a coefficient `a` (in s.d.) maps to weights `w+ = clamp(a/2, 0, 1)`,
//! `w- = clamp(-a/2, 0, 1)` (docs/design.md).
//!
//! Scale: the `3V x 3V` covariance is never formed. A randomised SVD (Halko, Martinsson & Tropp,
//! with power iterations) of the centred `K x 3V` data matrix in f64 costs `O(K 3V l)` for `l`
//! components plus oversampling, and grows `l` until the kept variance is reached.

use crate::mesh::{Mesh, MorphTarget};
use nalgebra::{DMatrix, DVector};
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
/// morph targets), with the report written beside it.
pub fn run_stage(
    rest: &Mesh,
    aligned: &[f32],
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

fn gaussian(rng: &mut rand_chacha::ChaCha8Rng) -> f64 {
    let u =
        |r: &mut rand_chacha::ChaCha8Rng| ((r.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let (a, b) = (u(rng), u(rng));
    (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
}

fn orthonormal(m: DMatrix<f64>) -> DMatrix<f64> {
    m.qr().q()
}

/// Fits the model to `data` (`k` samples of `d` values each, row-major).
pub fn fit(data: &[f32], k: usize, d: usize, opt: &PcaOptions) -> Result<Pca, BlendshapeError> {
    if k < 2 || d == 0 || data.len() != k * d {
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
    let mut x = DMatrix::<f64>::zeros(n, d);
    for i in 0..n {
        for j in 0..d {
            x[(i, j)] = f64::from(data[i * d + j]);
        }
    }
    let mean: DVector<f64> = x.row_mean().transpose();
    for mut row in x.row_iter_mut() {
        row -= mean.transpose();
    }
    let total: f64 = x.iter().map(|v| v * v).sum();
    let total_variance = total / (n - 1) as f64;
    let rank_cap = n.min(d);
    let want = opt.max_components.min(rank_cap);
    // `want` components with 10 more for oversampling: at most `want` are kept, so a larger
    // sketch would only refine them, which the power iterations already do.
    let l = (want + 10).min(rank_cap);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opt.seed);
    let omega = DMatrix::<f64>::from_fn(d, l, |_, _| gaussian(&mut rng));
    let mut q = orthonormal(&x * omega);
    for _ in 0..opt.power_iterations {
        let z = orthonormal(x.transpose() * &q);
        q = orthonormal(&x * z);
    }
    let b = q.transpose() * &x; // l x d, Xc ~ Q B
    let eig = (&b * b.transpose()).symmetric_eigen();
    let mut order: Vec<usize> = (0..l).collect();
    order.sort_by(|&a, &c| eig.eigenvalues[c].total_cmp(&eig.eigenvalues[a]));
    let vals: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i].max(0.0)).collect();
    let vecs: Vec<DVector<f64>> = order
        .iter()
        .map(|&i| {
            let v = b.transpose() * eig.eigenvectors.column(i);
            let n = v.norm();
            if n > 0.0 {
                v / n
            } else {
                v
            }
        })
        .collect();
    let mut keep = 0;
    let mut acc = 0.0;
    while keep < want && keep < vals.len() {
        acc += vals[keep] / total.max(f64::MIN_POSITIVE);
        keep += 1;
        if acc >= opt.variance {
            break;
        }
    }
    let components: Vec<Vec<f64>> = vecs[..keep]
        .iter()
        .map(|v| v.iter().copied().collect())
        .collect();
    let sigma: Vec<f64> = vals[..keep]
        .iter()
        .map(|s2| (s2 / (n - 1) as f64).sqrt())
        .collect();
    let explained: Vec<f64> = vals[..keep]
        .iter()
        .map(|s2| s2 / total.max(f64::MIN_POSITIVE))
        .collect();
    let mean_v: Vec<f64> = mean.iter().copied().collect();
    let recon_rms = |rows: &mut dyn Iterator<Item = Vec<f64>>| -> (f64, usize) {
        let mut sum = 0.0;
        let mut count = 0;
        for r in rows {
            let c: Vec<f64> = r.iter().zip(&mean_v).map(|(a, m)| a - m).collect();
            let mut res = c.clone();
            for comp in &components {
                let a: f64 = comp.iter().zip(&c).map(|(p, q)| p * q).sum();
                for (r, p) in res.iter_mut().zip(comp) {
                    *r -= a * p;
                }
            }
            sum += res.iter().map(|v| v * v).sum::<f64>();
            count += 1;
        }
        (sum, count)
    };
    let row = |i: usize| -> Vec<f64> {
        data[i * d..(i + 1) * d]
            .iter()
            .map(|&v| f64::from(v))
            .collect()
    };
    let (st, ct) = recon_rms(&mut (0..n).map(row));
    let (sh, ch) = recon_rms(&mut (n..k).map(row));
    let v = (d / 3).max(1) as f64;
    Ok(Pca {
        mean: mean_v,
        components,
        sigma,
        explained_variance_ratio: explained.clone(),
        variance_kept: explained.iter().sum(),
        total_variance,
        train_samples: n,
        held_out_samples: held,
        train_rms: (st / (ct as f64 * v)).sqrt(),
        held_out_rms: if ch > 0 {
            (sh / (ch as f64 * v)).sqrt()
        } else {
            f64::NAN
        },
        working_bytes: 8 * (n * d + 3 * d * l + n * l),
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
