//! Accuracy of an exported model on a fresh synthetic test set, through the run-time path
//! (ONNX Runtime predictor, target decoding): the paper's MSE per standardised parameter,
//! per-weight MAE, rotation geodesic error, and prediction latency.

use super::params::{crop_centre_of, geodesic_deg, ray_rotation, ParamLayout};
use super::predict::{image_to_chw, Predictor};
use crate::dataset::{Generator, Scratch};
use crate::math::Mat3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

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
/// samples of `g` and writes the metrics to `run/test.json` (atomically).
pub fn measure_run(
    run: &std::path::Path,
    layout: &ParamLayout,
    g: &Generator,
    n: usize,
) -> Result<TestMetrics, String> {
    let mut p = Predictor::load(
        &run.join("model.onnx"),
        &super::predict::PredictorOptions { threads: 2 },
    )
    .map_err(|e| e.to_string())?;
    let m = evaluate(&mut p, layout, g, n)?;
    let path = run.join("test.json");
    let bytes = serde_json::to_vec_pretty(&m).map_err(|e| e.to_string())?;
    crate::fsio::write_atomic(&path, &bytes).map_err(|e| format!("{}: {e}", path.display()))?;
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
/// with) and measures `predictor` on them, one image at a time.
pub fn evaluate(
    predictor: &mut Predictor,
    layout: &ParamLayout,
    g: &Generator,
    n: usize,
) -> Result<TestMetrics, String> {
    layout.validate()?;
    let size = predictor.input_size();
    if predictor.output_count() != layout.len() {
        return Err(format!(
            "the model has {} outputs, the layout {}",
            predictor.output_count(),
            layout.len()
        ));
    }
    if g.config().input_size as usize != size || n == 0 {
        return Err(format!(
            "the test set must have {size}x{size} crops and at least one sample"
        ));
    }
    let samples: Vec<crate::dataset::Sample> = (0..n as u64)
        .into_par_iter()
        .map_init(Scratch::default, |s, i| g.sample(i, s))
        .collect::<Result<_, _>>()
        .map_err(|e| e.to_string())?;
    let names = g.parameter_names();
    let p = layout.len();
    let mut se = vec![0f64; p];
    let mut wae = vec![0f64; 2 * layout.components];
    let mut rot = Vec::with_capacity(n);
    let mut x = Vec::with_capacity(3 * size * size);
    let mut t_pred = 0f64;
    for s in &samples {
        x.clear();
        image_to_chw(&s.image, size, &mut x).map_err(|e| e.to_string())?;
        let t0 = std::time::Instant::now();
        let out = predictor.predict(&x, 1).map_err(|e| e.to_string())?;
        t_pred += t0.elapsed().as_secs_f64();
        let raw = layout.raw_targets(names, &s.labels, g.camera())?;
        let mut t = raw.clone();
        layout.standardise(&mut t);
        for j in 0..p {
            se[j] += f64::from((out[j] - t[j]).powi(2));
        }
        let ray = ray_rotation(g.camera(), crop_centre_of(names, &s.labels)?);
        let d = layout.decode(&out, &ray)?;
        for (c, &a) in raw[..layout.components].iter().enumerate() {
            let (wp, wm) = crate::blendshape::pair_weights(f64::from(a));
            wae[2 * c] += (f64::from(d.weights[2 * c]) - wp).abs();
            wae[2 * c + 1] += (f64::from(d.weights[2 * c + 1]) - wm).abs();
        }
        rot.push(geodesic_deg(&d.rotation, &rotation_of(names, &s.labels)?));
    }
    let nn = n as f64;
    let mse: Vec<f32> = se.iter().map(|v| (v / nn) as f32).collect();
    rot.sort_by(f32::total_cmp);
    let q = |f: f64| rot[((rot.len() - 1) as f64 * f).round() as usize];
    Ok(TestMetrics {
        samples: n,
        seed: g.seed(),
        mse_per_param: mse.iter().sum::<f32>() / p as f32,
        mse,
        weight_mae: wae.iter().map(|v| (v / nn) as f32).collect(),
        rotation_median_deg: q(0.5),
        rotation_p90_deg: q(0.9),
        predict_ms: 1000.0 * t_pred / nn,
    })
}
