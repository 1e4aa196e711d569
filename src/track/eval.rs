//! Accuracy of an exported model on a fresh synthetic test set, through the run-time path
//! (ONNX Runtime predictor, target decoding): the paper's MSE per standardised parameter,
//! per-weight MAE, rotation geodesic error, and prediction latency.

use super::params::{crop_centre_of, geodesic_deg, ray_rotation, ParamLayout};
use super::predict::{image_to_chw, Predictor};
use super::refine::{DepthFit, Observed};
use crate::capture::synthetic::DepthNoise;
use crate::dataset::{Generator, Scratch};
use crate::math::Mat3;
use crate::math::Vec3;
use crate::rng::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Errors of measuring a model.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The model could not be loaded or run.
    #[error(transparent)]
    Predict(#[from] super::predict::PredictError),
    /// The test samples could not be made.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    /// The depth fit could not be set up or observe a frame.
    #[error(transparent)]
    Fit(#[from] super::refine::RefineError),
    /// The model, the layout and the test set do not fit together.
    #[error("{0}")]
    Invalid(String),
    /// `test.json` could not be written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// Test-set metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestMetrics {
    /// Samples.
    pub samples: usize,
    /// Seed of the test set.
    pub seed: u64,
    /// MSE per standardised parameter, averaged over the targets (the paper's Table 1).
    pub mse_per_param: f32,
    /// MSE per standardised target.
    pub mse: Vec<f32>,
    /// Mean absolute error per blend weight.
    pub weight_mae: Vec<f32>,
    /// Rotation geodesic error, median, degrees.
    pub rotation_median_deg: f32,
    /// Rotation geodesic error, 90th percentile, degrees.
    pub rotation_p90_deg: f32,
    /// Mean prediction time per image at batch 1 (ONNX Runtime), milliseconds.
    pub predict_ms: f64,
    /// The same samples after the depth fit ([`crate::track::refine`]) started from each
    /// prediction, when measured (`vrprops eval` with the fit on).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_fit: Option<FitMetrics>,
}

/// Test-set metrics of the network's prediction refined by the depth fit. The depth is the
/// rendered depth with the synthetic source's D435-like noise (`1 + 2 z^2` mm s.d., 2%
/// dropouts, the wall behind); samples where the fit finds too few points keep the network's
/// prediction (`unfitted`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitMetrics {
    /// MSE per standardised parameter, averaged over the targets (the paper's Table 1 metric).
    pub mse_per_param: f32,
    /// MSE per standardised target.
    pub mse: Vec<f32>,
    /// Mean absolute error per blend weight.
    pub weight_mae: Vec<f32>,
    /// Rotation geodesic error, median, degrees.
    pub rotation_median_deg: f32,
    /// Rotation geodesic error, 90th percentile, degrees.
    pub rotation_p90_deg: f32,
    /// Centroid position error, median, millimetres.
    pub position_median_mm: f32,
    /// Centroid position error, 90th percentile, millimetres.
    pub position_p90_mm: f32,
    /// Mean time of the fit per sample, milliseconds.
    pub fit_ms: f64,
    /// Samples the fit could not refine.
    pub unfitted: usize,
}

/// Sums of one set of predictions against the targets.
struct Acc {
    se: Vec<f64>,
    wae: Vec<f64>,
    rot: Vec<f32>,
    pos: Vec<f32>,
}

impl Acc {
    fn new(p: usize, c: usize, n: usize) -> Acc {
        Acc {
            se: vec![0.0; p],
            wae: vec![0.0; 2 * c],
            rot: Vec::with_capacity(n),
            pos: Vec::with_capacity(n),
        }
    }

    /// Adds one prediction: standardised outputs `out`, standardised targets `t`, raw targets
    /// `raw`, the decoded prediction and the true rotation.
    fn add(
        &mut self,
        out: &[f32],
        t: &[f32],
        raw: &[f32],
        weights: &[f32],
        r: &Mat3,
        truth: &Mat3,
    ) {
        for ((s, o), v) in self.se.iter_mut().zip(out).zip(t) {
            *s += f64::from((o - v).powi(2));
        }
        for (c, &a) in raw[..self.wae.len() / 2].iter().enumerate() {
            let (wp, wm) = crate::blendshape::pair_weights(f64::from(a));
            self.wae[2 * c] += (f64::from(weights[2 * c]) - wp).abs();
            self.wae[2 * c + 1] += (f64::from(weights[2 * c + 1]) - wm).abs();
        }
        self.rot.push(geodesic_deg(r, truth));
    }

    fn mse(&self, n: usize) -> Vec<f32> {
        self.se.iter().map(|v| (v / n as f64) as f32).collect()
    }

    fn mae(&self, n: usize) -> Vec<f32> {
        self.wae.iter().map(|v| (v / n as f64) as f32).collect()
    }
}

/// Median and 90th percentile of `v` (0 for an empty one; [`crate::stats`]).
fn quantiles(v: Vec<f32>) -> (f32, f32) {
    let s = crate::stats::Spread::of(&v);
    (s.median, s.p90)
}

/// Seed offset of the test set made after online training: the network trains on samples of
/// `seed`, and is measured on samples of `seed + TEST_SEED_OFFSET` with the same palette.
pub const TEST_SEED_OFFSET: u64 = 1_000_003;

/// The test-set generator of an online training run: the training generator's model settings
/// and palette, and the seed `seed + TEST_SEED_OFFSET` (samples the network never saw).
pub fn test_generator(
    mesh: &crate::mesh::Mesh,
    dc: &crate::dataset::DatasetConfig,
    train: &Generator,
    seed: u64,
) -> Result<Generator, crate::dataset::DatasetError> {
    let mut dc = dc.clone();
    dc.palette = Some(train.palette().clone());
    Generator::new(mesh, &dc, seed.wrapping_add(TEST_SEED_OFFSET))
}

/// Measures a training run's exported `run/model.onnx` through ONNX Runtime (2 threads) on `n`
/// samples of `g`, with the depth fit of `g`'s model when `fit` is given, and writes the metrics
/// to `run/test.json` (atomically).
pub fn measure_run(
    run: &std::path::Path,
    layout: &ParamLayout,
    g: &Generator,
    n: usize,
    fit: Option<&super::refine::RefineOptions>,
) -> Result<TestMetrics, EvalError> {
    let mut p = Predictor::load(
        &run.join("model.onnx"),
        &super::predict::PredictorOptions::default(),
    )?;
    let fit = match fit {
        Some(o) => Some(DepthFit::new(
            g.mesh(),
            g.classifier(),
            layout.components,
            *o,
        )?),
        None => None,
    };
    let m = evaluate(&mut p, layout, g, n, fit.as_ref())?;
    let path = run.join("test.json");
    let io = |e: &dyn std::fmt::Display| EvalError::Io {
        path: path.clone(),
        message: e.to_string(),
    };
    let bytes = serde_json::to_vec_pretty(&m).map_err(|e| io(&e))?;
    crate::fsio::write_atomic(&path, &bytes).map_err(|e| io(&e))?;
    Ok(m)
}

/// The row-major rotation `r00..r22` of a dataset label row, given the label names.
pub fn rotation_of(names: &[String], row: &[f32]) -> Result<Mat3, String> {
    let mut m = [0f32; 9];
    for (k, v) in m.iter_mut().enumerate() {
        let n = format!("r{}{}", k / 3, k % 3);
        let i = names
            .iter()
            .position(|x| *x == n)
            .and_then(|i| row.get(i))
            .ok_or_else(|| format!("the labels have no column '{n}'"))?;
        *v = *i;
    }
    Ok(Mat3::from_row_slice(&m))
}

/// Renders `n` samples of `g` (its seed is the test seed: use one the model was not trained
/// with) and measures `predictor` on them, one image at a time; with `fit`, also the depth fit
/// started from each prediction ([`TestMetrics::depth_fit`]).
pub fn evaluate(
    predictor: &mut Predictor,
    layout: &ParamLayout,
    g: &Generator,
    n: usize,
    fit: Option<&DepthFit>,
) -> Result<TestMetrics, EvalError> {
    layout.validate().map_err(EvalError::Invalid)?;
    let size = predictor.input_size();
    if predictor.output_count() != layout.len() {
        return Err(EvalError::Invalid(format!(
            "the model has {} outputs, the layout {}",
            predictor.output_count(),
            layout.len()
        )));
    }
    if g.config().input_size as usize != size || n == 0 {
        return Err(EvalError::Invalid(format!(
            "the test set must have {size}x{size} crops and at least one sample"
        )));
    }
    if let Some(f) = fit {
        if f.model.components() != layout.components {
            return Err(EvalError::Invalid(format!(
                "the depth fit has {} components, the layout {}",
                f.model.components(),
                layout.components
            )));
        }
    }
    let noise = DepthNoise::new(&mut Rng::new(g.seed(), u64::MAX - 1));
    // Each sample with the observed points of its frame (only when fitting).
    let samples: Vec<(crate::dataset::Sample, Option<Observed>)> = (0..n as u64)
        .into_par_iter()
        .map_init(Scratch::default, |s, i| {
            let smp = g.sample(i, s)?;
            let Some(fit) = fit else {
                return Ok((smp, None));
            };
            let f = s
                .frame()
                .ok_or_else(|| EvalError::Invalid("no frame rendered".into()))?;
            let mut depth = f.depth.clone();
            noise.apply(
                &mut depth,
                &f.mask,
                &mut Rng::new(g.seed() ^ 0x5eed_de97, i),
            );
            let cls = g.classifier();
            let codes: Vec<u8> = f
                .rgb
                .chunks_exact(3)
                .map(|p| cls.code([p[0], p[1], p[2]]))
                .collect();
            let obs = fit.observe(&depth, 0.001, &codes, f.width, f.height, g.camera())?;
            Ok((smp, Some(obs)))
        })
        .collect::<Result<_, EvalError>>()?;
    let names = g.parameter_names();
    let p = layout.len();
    let c = layout.components;
    let mut net = Acc::new(p, c, n);
    let mut fitted = Acc::new(p, c, n);
    let (mut unfitted, mut t_fit) = (0usize, 0f64);
    let mut x = Vec::with_capacity(3 * size * size);
    let mut t_pred = 0f64;
    for (s, obs) in &samples {
        x.clear();
        image_to_chw(&s.image, size, &mut x)?;
        let t0 = std::time::Instant::now();
        let out = predictor.predict(&x, 1)?;
        t_pred += t0.elapsed().as_secs_f64();
        let raw = layout
            .raw_targets(names, &s.labels, g.camera())
            .map_err(EvalError::Invalid)?;
        let mut t = raw.clone();
        layout.standardise(&mut t);
        let centre = crop_centre_of(names, &s.labels).map_err(EvalError::Invalid)?;
        let ray = ray_rotation(g.camera(), centre);
        let d = layout.decode(&out, &ray).map_err(EvalError::Invalid)?;
        let truth = rotation_of(names, &s.labels).map_err(EvalError::Invalid)?;
        net.add(&out, &t, &raw, &d.weights, &d.rotation, &truth);
        let (Some(f), Some(obs)) = (fit, obs) else {
            continue;
        };
        let t1 = std::time::Instant::now();
        let refined = f
            .fit_observed(obs, &d.rotation, &f.start_shape(&d.coefficients), true)?
            .map(|(e, _)| e);
        t_fit += t1.elapsed().as_secs_f64();
        let true_t = Vec3::new(s.pose[0], s.pose[1], s.pose[2]);
        match refined {
            Some(e) => {
                let mut o = layout
                    .encode(&e.coefficients, &e.rotation, &ray)
                    .map_err(EvalError::Invalid)?;
                layout.standardise(&mut o);
                let w = crate::blendshape::weights_of(&e.coefficients);
                fitted.add(&o, &t, &raw, &w, &e.rotation, &truth);
                fitted.pos.push(1000.0 * (e.translation - true_t).norm());
            }
            None => {
                unfitted += 1;
                fitted.add(&out, &t, &raw, &d.weights, &d.rotation, &truth);
            }
        }
    }
    let mse = net.mse(n);
    let (rm, r90) = quantiles(net.rot.clone());
    let depth_fit = fit.map(|_| {
        let mse = fitted.mse(n);
        let (fm, f90) = quantiles(fitted.rot.clone());
        let (pm, p90) = quantiles(fitted.pos.clone());
        FitMetrics {
            mse_per_param: mse.iter().sum::<f32>() / p as f32,
            mse,
            weight_mae: fitted.mae(n),
            rotation_median_deg: fm,
            rotation_p90_deg: f90,
            position_median_mm: pm,
            position_p90_mm: p90,
            fit_ms: 1000.0 * t_fit / n as f64,
            unfitted,
        }
    });
    Ok(TestMetrics {
        samples: n,
        seed: g.seed(),
        mse_per_param: mse.iter().sum::<f32>() / p as f32,
        mse,
        weight_mae: net.mae(n),
        rotation_median_deg: rm,
        rotation_p90_deg: r90,
        predict_ms: 1000.0 * t_pred / n as f64,
        depth_fit,
    })
}
