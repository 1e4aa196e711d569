//! CNN training with burn, behind the `train` cargo feature: on the CPU (the pure-Rust `flex`
//! backend), or on a GPU through wgpu (feature `gpu`) or CUDA (feature `cuda`); see [`device`].
//!
//! The network regresses the standardised targets of [`crate::track::ParamLayout`]: the shape
//! coefficients and the rotation (9 entries or 6-D), with MSE. Data come from a dataset directory
//! (a 90/10 train/validation split, shuffled per epoch) or are rendered `--online` by producer
//! threads with the dataset module while the network trains: every training image is new, the
//! validation set is samples `0..val` of the same seed, training uses samples `val..`.
//!
//! Output directory: `model.onnx` (best epoch), `train.json` (settings, target layout and
//! statistics, metrics per epoch), `checkpoint/` (model, optimiser and loop state after every
//! epoch, for `resume`; portable between backends). Threading: burn's flex backend and the
//! validation rendering run on the global rayon pool (set it with `--threads`); the batch feeder
//! and the online producers are threads of their own ([`feed`]).

pub mod device;
pub mod export;
pub mod feed;
pub mod model;

pub use device::{Selected, TrainDevice};
pub use model::{Head, NetConfig, ResNet};

use crate::camera::Intrinsics;
use crate::dataset::{self, DatasetError, Generator, Scratch};
use crate::track::{image_to_chw, params, ParamLayout, RotationFrame, RotationRepr};
use burn::module::Module;
use burn::nn::loss::{MseLoss, Reduction};
use burn::optim::momentum::MomentumConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, SgdConfig};
use burn::tensor::{Device, Tensor, TensorData};
use feed::{permutation, steps_per_epoch, Batch, Feeder, Offline, Rows, Source};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Errors of training.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Settings or data that cannot be used.
    #[error("train: {0}")]
    Invalid(String),
    /// A file could not be read or written.
    #[error("train: '{path}': {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The dataset stage failed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// ONNX export failed.
    #[error("ONNX export: {0}")]
    Export(String),
    /// burn failed (a panic inside the framework is caught and reported here).
    #[error("training framework: {0}")]
    Burn(String),
}

/// Optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Optimiser {
    /// Adam (beta 0.9, 0.999).
    Adam {
        /// Learning rate.
        lr: f64,
    },
    /// SGD with momentum (no dampening), the paper's.
    Sgd {
        /// Learning rate.
        lr: f64,
        /// Momentum.
        momentum: f64,
    },
}

/// Learning-rate schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Schedule {
    /// Constant.
    Constant,
    /// Cosine decay to 5% over the planned epochs.
    Cosine,
}

/// Every training setting (`train.json` records them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Preset name this came from.
    pub preset: String,
    /// Network shape (outputs are set from the targets).
    pub net: NetConfig,
    /// Rotation representation.
    pub rotation: RotationRepr,
    /// Rotation frame (runs written before this field: camera).
    #[serde(default)]
    pub frame: RotationFrame,
    /// Optimiser.
    pub optimiser: Optimiser,
    /// Schedule.
    pub schedule: Schedule,
    /// Batch size.
    pub batch: usize,
    /// Most epochs.
    pub epochs: usize,
    /// Training samples per epoch in online mode.
    pub epoch_samples: usize,
    /// Validation samples (online: rendered once; offline: at most this many of the split).
    pub val_samples: usize,
    /// Stop when the validation metric has not improved for this many epochs (0: never).
    pub patience: usize,
    /// Stop after this many seconds of training (checked after each step), if set.
    pub time_limit_s: Option<f64>,
    /// Online producer threads.
    pub producers: usize,
    /// Online rotation curriculum: training rotations start within this angle of the model's
    /// orientation (degrees) and widen linearly to the dataset's range over
    /// `curriculum_epochs`; validation always uses the full range. `None`: no curriculum.
    #[serde(default)]
    pub curriculum_start_deg: Option<f32>,
    /// Epochs over which the curriculum widens to the full range.
    #[serde(default)]
    pub curriculum_epochs: usize,
    /// Seed (weights, shuffling, online samples).
    pub seed: u64,
}

impl TrainConfig {
    /// A preset: `tiny` (seconds, for tests), `compact` (the CPU default), `paper` (ResNet-34,
    /// 384 px, SGD 1e-4, momentum 0.9: for a GPU).
    pub fn preset(name: &str) -> Result<TrainConfig, TrainError> {
        let base = TrainConfig {
            preset: name.into(),
            net: NetConfig {
                blocks: [2, 2, 2, 2],
                width: 16,
                input_size: 128,
                outputs: 0,
                head: Head::Pool,
            },
            rotation: RotationRepr::SixD,
            frame: RotationFrame::Ray,
            optimiser: Optimiser::Adam { lr: 1e-3 },
            schedule: Schedule::Cosine,
            batch: 32,
            epochs: 30,
            epoch_samples: 4096,
            val_samples: 512,
            patience: 6,
            time_limit_s: Some(14.0 * 60.0),
            producers: 1,
            curriculum_start_deg: None,
            curriculum_epochs: 0,
            seed: 0,
        };
        match name {
            "tiny" => Ok(TrainConfig {
                net: NetConfig {
                    blocks: [1, 1, 1, 1],
                    width: 8,
                    input_size: 64,
                    outputs: 0,
                    head: Head::Pool,
                },
                batch: 8,
                epochs: 3,
                epoch_samples: 96,
                val_samples: 32,
                patience: 0,
                time_limit_s: None,
                ..base
            }),
            "compact" => Ok(TrainConfig {
                net: NetConfig {
                    blocks: [1, 1, 1, 1],
                    width: 16,
                    input_size: crate::dataset::DEFAULT_INPUT_SIZE as usize,
                    outputs: 0,
                    head: Head::Pool,
                },
                ..base
            }),
            "paper" => Ok(TrainConfig {
                net: NetConfig {
                    blocks: [3, 4, 6, 3],
                    width: 64,
                    input_size: 384,
                    outputs: 0,
                    head: Head::Pool,
                },
                rotation: RotationRepr::Matrix9,
                frame: RotationFrame::Camera,
                optimiser: Optimiser::Sgd {
                    lr: 1e-4,
                    momentum: 0.9,
                },
                schedule: Schedule::Constant,
                batch: 16,
                epochs: 100,
                epoch_samples: 8192,
                val_samples: 1024,
                patience: 10,
                time_limit_s: None,
                ..base
            }),
            other => Err(TrainError::Invalid(format!(
                "unknown preset '{other}': use tiny, compact or paper"
            ))),
        }
    }

    fn validate(&self) -> Result<(), TrainError> {
        let bad = |m: String| Err(TrainError::Invalid(m));
        if !(1..=1024).contains(&self.batch) {
            return bad(format!("batch {} must be 1..=1024", self.batch));
        }
        if self.epochs == 0 || self.epochs > 100_000 {
            return bad(format!("epochs {} must be 1..=100000", self.epochs));
        }
        if self.epoch_samples < self.batch || self.val_samples == 0 {
            return bad("epoch_samples must be >= batch and val_samples > 0".into());
        }
        let lr = match self.optimiser {
            Optimiser::Adam { lr } | Optimiser::Sgd { lr, .. } => lr,
        };
        if !(lr.is_finite() && lr > 0.0 && lr < 10.0) {
            return bad(format!("learning rate {lr} must be in (0, 10)"));
        }
        if self.producers > 64 {
            return bad(format!("producers {} must be <= 64", self.producers));
        }
        if let Some(a) = self.curriculum_start_deg {
            if !(a.is_finite() && a > 0.0 && a <= 180.0) || self.curriculum_epochs == 0 {
                return bad(format!(
                    "curriculum start {a} deg must be in (0, 180] with curriculum_epochs >= 1"
                ));
            }
        }
        Ok(())
    }

    /// The training rotation range of epoch `epoch` (1-based) under the curriculum, degrees.
    pub fn curriculum_angle(&self, epoch: usize, full: f32) -> f32 {
        match self.curriculum_start_deg {
            Some(a) if a < full => {
                let t = (epoch.saturating_sub(1) as f32 / self.curriculum_epochs.max(1) as f32)
                    .min(1.0);
                a + (full - a) * t
            }
            _ => full,
        }
    }

    fn lr(&self, epoch: usize) -> f64 {
        let base = match self.optimiser {
            Optimiser::Adam { lr } | Optimiser::Sgd { lr, .. } => lr,
        };
        match self.schedule {
            Schedule::Constant => base,
            Schedule::Cosine => {
                let t = epoch as f64 / self.epochs.max(1) as f64;
                base * (0.05 + 0.95 * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
            }
        }
    }
}

/// Metrics of one epoch on the validation set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epoch (1-based).
    pub epoch: usize,
    /// Mean training loss (standardised MSE).
    pub train_loss: f32,
    /// The paper's Table 1 metric: MSE per standardised parameter, averaged.
    pub mse_per_param: f32,
    /// MSE per standardised target.
    pub mse: Vec<f32>,
    /// Mean absolute error per blend weight (`pc1+, pc1-, ..`).
    pub weight_mae: Vec<f32>,
    /// Rotation geodesic error, median, degrees.
    pub rotation_median_deg: f32,
    /// Rotation geodesic error, 90th percentile, degrees.
    pub rotation_p90_deg: f32,
    /// Learning rate used.
    pub lr: f64,
    /// Training images per second in this epoch (its steps and their waits for data).
    pub images_per_s: f64,
    /// Seconds of this epoch the training step waited for the batch feeder (rendering and
    /// preprocessing not keeping up with the device).
    #[serde(default)]
    pub data_wait_s: f64,
    /// Wall time since the start of training, seconds (across resumes).
    pub elapsed_s: f64,
}

/// `train.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainReport {
    /// Settings.
    pub config: TrainConfig,
    /// What the outputs are and their statistics.
    pub layout: ParamLayout,
    /// Where the data came from.
    pub data: String,
    /// What it trained on ([`Selected::describe`]; runs written before this field: empty).
    #[serde(default)]
    pub device: String,
    /// Epochs run.
    pub history: Vec<EpochMetrics>,
    /// Epoch of the exported model.
    pub best_epoch: usize,
    /// Next online sample index (resume).
    pub next_sample: u64,
    /// Why training stopped.
    pub stopped: String,
}

/// What a progress callback is told.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress<'a> {
    /// A step finished.
    Step {
        /// Epoch, 1-based.
        epoch: usize,
        /// Step within the epoch.
        step: usize,
        /// Steps per epoch.
        steps: usize,
        /// Its loss.
        loss: f32,
    },
    /// An epoch finished.
    Epoch(&'a EpochMetrics),
    /// The device was chosen (before the data are prepared).
    Device(&'a Selected),
}

/// Where training data come from.
pub enum Data {
    /// A dataset directory.
    Offline(PathBuf),
    /// Render online from this generator.
    Online(Arc<Generator>),
}

struct Val {
    /// `[n, 3, s, s]` normalised.
    x: Vec<f32>,
    /// Raw targets `[n, p]`.
    raw: Vec<f32>,
    /// True rotations.
    rot: Vec<crate::math::Mat3>,
    /// Rays of the crop centres (ray frame).
    ray: Vec<crate::math::Mat3>,
    n: usize,
}

fn rotation_of(names: &[String], row: &[f32]) -> Result<crate::math::Mat3, TrainError> {
    crate::track::eval::rotation_of(names, row).map_err(TrainError::Invalid)
}

/// Runs `f` turning a panic inside burn into an error.
fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, TrainError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|p| {
        let msg = p
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        TrainError::Burn(format!("{what}: {msg}"))
    })
}

/// How a run starts, besides its settings and data.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions<'a> {
    /// Continue from `out/checkpoint` (refused when its settings differ; the device may).
    pub resume: bool,
    /// Initial weights: a torchvision ResNet `.pth` or `.safetensors`.
    pub init: Option<&'a Path>,
    /// Where to train ([`device::select`]).
    pub device: TrainDevice,
}

/// The data of a run, read or rendered before training: the batches' source, what turns a
/// sample into targets, and the validation set.
struct Prepared {
    source: Source,
    rows: Rows,
    val: Val,
    /// What the data are, for `train.json` (and the resume check).
    desc: String,
}

fn io_err(path: &Path, e: &dyn std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// A validation sample as rendered: the RGB8 crop and its raw labels.
type ValRow = (Vec<u8>, Vec<f32>);

/// A dataset directory: its training split, the validation split's rows, the component count,
/// the label names, the camera and a description.
#[allow(clippy::type_complexity)]
fn read_offline(
    cfg: &TrainConfig,
    dir: &Path,
) -> Result<(Offline, Vec<ValRow>, usize, Vec<String>, Intrinsics, String), TrainError> {
    let size = cfg.net.input_size;
    let ds = dataset::read_dataset(dir)?;
    if ds.meta.input_size as usize != size {
        return Err(TrainError::Invalid(format!(
            "the dataset's images are {0}x{0}, the network takes {size}x{size}: regenerate \
             the dataset with input_size = {size} or pick a preset with that input",
            ds.meta.input_size
        )));
    }
    let k = ds.meta.samples as usize;
    if k < 10 {
        return Err(TrainError::Invalid(format!(
            "{k} samples are too few to train on"
        )));
    }
    let p = ds.meta.parameter_names.len();
    let perm = permutation(k, cfg.seed, usize::MAX);
    let n_val = (k / 10).clamp(1, cfg.val_samples);
    let (val_idx, train_idx) = perm.split_at(n_val);
    let per = size * size * 3;
    let rows = val_idx
        .iter()
        .map(|&i| {
            (
                ds.images[i * per..(i + 1) * per].to_vec(),
                ds.labels[i * p..(i + 1) * p].to_vec(),
            )
        })
        .collect();
    let desc = format!(
        "dataset {} ({k} samples, {n_val} for validation)",
        dir.display()
    );
    let off = Offline {
        images: ds.images,
        raw: ds.labels,
        train: train_idx.to_vec(),
        size,
    };
    Ok((
        off,
        rows,
        ds.meta.components,
        ds.meta.parameter_names,
        ds.meta.intrinsics,
        desc,
    ))
}

/// Online data: the validation rows, samples `0..val_samples` of the generator's seed.
fn render_validation(cfg: &TrainConfig, g: &Generator) -> Result<Vec<ValRow>, TrainError> {
    if g.config().input_size as usize != cfg.net.input_size {
        return Err(TrainError::Invalid(format!(
            "the generator renders {0}x{0} crops, the network takes {1}x{1}",
            g.config().input_size,
            cfg.net.input_size
        )));
    }
    use rayon::prelude::*;
    Ok((0..cfg.val_samples as u64)
        .into_par_iter()
        .map_init(Scratch::default, |s, i| {
            g.sample(i, s).map(|x| (x.image, x.labels))
        })
        .collect::<Result<_, _>>()?)
}

/// The targets' mean and standard deviation, set in `layout` from `rows` of raw targets.
fn fit_statistics(layout: &mut ParamLayout, rows: &[Vec<f32>]) {
    let p = layout.len();
    let n = rows.len().max(1) as f64;
    layout.mean = (0..p)
        .map(|j| (rows.iter().map(|r| f64::from(r[j])).sum::<f64>() / n) as f32)
        .collect();
    layout.std = (0..p)
        .map(|j| {
            let m = f64::from(layout.mean[j]);
            let v = rows
                .iter()
                .map(|r| (f64::from(r[j]) - m).powi(2))
                .sum::<f64>()
                / n;
            (v.sqrt() as f32).max(1e-6)
        })
        .collect();
}

/// The validation set as network inputs, raw targets and true rotations.
fn validation_set(rows: &Rows, val_rows: &[ValRow], size: usize) -> Result<Val, TrainError> {
    let mut x = Vec::with_capacity(val_rows.len() * 3 * size * size);
    let mut raw = Vec::with_capacity(val_rows.len() * rows.layout.len());
    let (mut rot, mut ray) = (Vec::new(), Vec::new());
    for (img, l) in val_rows {
        image_to_chw(img, size, &mut x).map_err(|e| TrainError::Invalid(e.to_string()))?;
        raw.extend(
            rows.layout
                .raw_targets(&rows.label_names, l, &rows.camera)
                .map_err(TrainError::Invalid)?,
        );
        rot.push(rotation_of(&rows.label_names, l)?);
        let c = params::crop_centre_of(&rows.label_names, l).map_err(TrainError::Invalid)?;
        ray.push(params::ray_rotation(&rows.camera, c));
    }
    Ok(Val {
        x,
        raw,
        rot,
        ray,
        n: val_rows.len(),
    })
}

/// Reads or renders what the run trains and validates on, with the target statistics: those
/// of the offline training split, or of the online validation samples.
fn prepare(cfg: &TrainConfig, data: &Data) -> Result<Prepared, TrainError> {
    let (source, val_rows, components, label_names, camera, desc) = match data {
        Data::Offline(dir) => {
            let (off, rows, c, names, cam, desc) = read_offline(cfg, dir)?;
            (Source::Offline(Arc::new(off)), rows, c, names, cam, desc)
        }
        Data::Online(g) => {
            let rows = render_validation(cfg, g)?;
            let desc = format!(
                "online (seed {}, validation samples 0..{}, training from {})",
                g.seed(),
                cfg.val_samples,
                cfg.val_samples
            );
            let names = g.parameter_names().to_vec();
            (
                Source::Online(g.clone()),
                rows,
                g.components(),
                names,
                *g.camera(),
                desc,
            )
        }
    };
    let mut layout = ParamLayout {
        components,
        rotation: cfg.rotation,
        frame: cfg.frame,
        mean: Vec::new(),
        std: Vec::new(),
    };
    let raw_rows: Vec<Vec<f32>> = match &source {
        Source::Offline(o) => {
            let p = label_names.len();
            o.train
                .iter()
                .map(|&i| layout.raw_targets(&label_names, &o.raw[i * p..(i + 1) * p], &camera))
                .collect::<Result<_, _>>()
        }
        Source::Online(_) => val_rows
            .iter()
            .map(|(_, l)| layout.raw_targets(&label_names, l, &camera))
            .collect::<Result<_, _>>(),
    }
    .map_err(TrainError::Invalid)?;
    fit_statistics(&mut layout, &raw_rows);
    let rows = Rows {
        layout,
        label_names,
        camera,
    };
    let val = validation_set(&rows, &val_rows, cfg.net.input_size)?;
    Ok(Prepared {
        source,
        rows,
        val,
        desc,
    })
}

/// The optimiser of `cfg`, fresh.
fn optimiser(cfg: &TrainConfig) -> ModuleOptimizer {
    match cfg.optimiser {
        Optimiser::Adam { .. } => AdamConfig::new().init(),
        Optimiser::Sgd { momentum, .. } => SgdConfig::new()
            .with_momentum(Some(
                MomentumConfig::new()
                    .with_momentum(momentum)
                    .with_dampening(0.0)
                    .with_nesterov(false),
            ))
            .init(),
    }
}

/// A fresh network on the selected device (with autodiff), initialised on the CPU from the
/// seed so that every backend starts from the same weights. burn initialises parameters lazily,
/// in the order they are first used, so the weights are drawn here, all at once in the module's
/// order (`into_record`), whatever the device: a forward pass would draw them in another order.
fn initial_model(net: &NetConfig, seed: u64, sel: &Selected) -> Result<ResNet, TrainError> {
    let cpu = Device::flex().autodiff();
    cpu.seed(seed);
    let record = guarded("initialising the network", || {
        ResNet::new(net, &cpu).into_record()
    })?;
    let dev = sel.device.clone().autodiff();
    guarded("moving the network to its device", || {
        ResNet::new(net, &dev).try_load_record(record)
    })?
    .map_err(|e| TrainError::Burn(format!("moving the network to its device: {e}")))
}

/// The model, optimiser and report a run goes on from.
struct Start {
    model: ResNet,
    optim: ModuleOptimizer,
    report: TrainReport,
}

/// A fresh start (from `init` weights if given), or the last checkpoint of `out` when resuming
/// a run with the same `settings`. Checkpoints load onto any backend.
fn start_or_resume(
    cfg: &TrainConfig,
    net: &NetConfig,
    sel: &Selected,
    prepared: &Prepared,
    out: &Path,
    opts: &RunOptions,
    settings: &serde_json::Value,
) -> Result<Start, TrainError> {
    let ckpt = out.join("checkpoint");
    let state_path = ckpt.join("state.json");
    let report = TrainReport {
        config: cfg.clone(),
        layout: prepared.rows.layout.clone(),
        data: prepared.desc.clone(),
        device: sel.describe(),
        history: Vec::new(),
        best_epoch: 0,
        next_sample: cfg.val_samples as u64,
        stopped: String::new(),
    };
    let optim = optimiser(cfg);
    if !(opts.resume && state_path.exists()) {
        // Resuming loads the checkpoint instead: no weights drawn for nothing.
        let mut model = initial_model(net, cfg.seed, sel)?;
        if let Some(init) = opts.init {
            model = load_init(model, init)?;
        }
        return Ok(Start {
            model,
            optim,
            report,
        });
    }
    let text = std::fs::read(&state_path).map_err(|e| io_err(&state_path, &e))?;
    let state: serde_json::Value =
        serde_json::from_slice(&text).map_err(|e| io_err(&state_path, &e))?;
    if state["settings"] != *settings {
        return Err(TrainError::Invalid(format!(
            "'{}' was trained with other settings or data; train into another directory or \
             drop --resume",
            out.display()
        )));
    }
    let mut report: TrainReport =
        serde_json::from_value(state["report"].clone()).map_err(|e| io_err(&state_path, &e))?;
    report.config = cfg.clone();
    report.device = sel.describe();
    // The files the state names (older checkpoints: the fixed names).
    let named = |key: &str, old: &str| {
        let n = state[key].as_str().unwrap_or(old);
        let plain = std::path::Path::new(n).components().count() == 1 && !n.contains("..");
        ckpt.join(if plain { n } else { old })
    };
    let mp = named("model", "model.bpk");
    let dev = sel.device.clone().autodiff();
    let model = guarded("loading the checkpoint", || {
        ResNet::new(net, &dev).try_load_file(&mp)
    })?
    .map_err(|e| io_err(&mp, &e))?;
    let op = named("optim", "optim.bpk");
    let optim =
        guarded("loading the optimiser state", || optim.load(&op))?.map_err(|e| io_err(&op, &e))?;
    Ok(Start {
        model,
        optim,
        report,
    })
}

/// What one epoch's steps did.
struct EpochRun {
    loss_sum: f64,
    steps: usize,
    /// Seconds the step waited for the feeder.
    data_wait_s: f64,
    timed_out: bool,
}

/// The epoch's optimiser steps on batches from `feeder`, until `steps` or the time limit.
#[allow(clippy::too_many_arguments)]
fn run_epoch(
    cfg: &TrainConfig,
    epoch: usize,
    steps: usize,
    lr: f64,
    feeder: &Feeder,
    dev: &Device,
    p_out: usize,
    model: &mut ResNet,
    optim: &mut ModuleOptimizer,
    deadline: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(Progress),
) -> Result<EpochRun, TrainError> {
    let size = cfg.net.input_size;
    let loss_fn = MseLoss::new();
    let mut run = EpochRun {
        loss_sum: 0.0,
        steps: 0,
        data_wait_s: 0.0,
        timed_out: false,
    };
    for step in 0..steps {
        let t_wait = std::time::Instant::now();
        let Batch { x: xs, y: ys } = feeder.next()?;
        run.data_wait_s += t_wait.elapsed().as_secs_f64();
        let (m2, loss) = guarded("training step", || {
            let x = Tensor::<4>::from_data(TensorData::new(xs, [cfg.batch, 3, size, size]), dev);
            let y = Tensor::<2>::from_data(TensorData::new(ys, [cfg.batch, p_out]), dev);
            let pred = model.clone().forward(x);
            let loss = loss_fn.forward(pred, y, Reduction::Mean);
            let lv = loss.clone().into_scalar::<f32>();
            let grads = GradientsParams::from_grads(loss.backward(), &*model);
            (optim.step(lr, model.clone(), grads), lv)
        })?;
        *model = m2;
        if !loss.is_finite() {
            return Err(TrainError::Invalid(format!(
                "the loss became {loss} at epoch {epoch}, step {step}: lower the learning rate"
            )));
        }
        run.loss_sum += f64::from(loss);
        run.steps += 1;
        progress(Progress::Step {
            epoch,
            step: step + 1,
            steps,
            loss,
        });
        if deadline() {
            run.timed_out = true;
            break;
        }
    }
    Ok(run)
}

/// What a resumed run must share with the checkpoint: the settings less epochs, patience and
/// the time limit (a resume may extend them), the network and the data. The device is not part
/// of it: checkpoints are portable between backends.
fn resume_settings(cfg: &TrainConfig, net: &NetConfig, desc: &str) -> serde_json::Value {
    let mut c = cfg.clone();
    c.epochs = 0;
    c.patience = 0;
    c.time_limit_s = None;
    serde_json::json!({"config": c, "net": net, "data": desc})
}

/// Exports the best epoch's checkpoint as `out/model.onnx`, traced on the CPU whatever the run
/// trained on, and writes `out/train.json`.
fn export_best(
    net: &NetConfig,
    size: usize,
    out: &Path,
    report: &TrainReport,
) -> Result<(), TrainError> {
    let best_path = out.join("checkpoint").join("best.bpk");
    let best_model = guarded("loading the best epoch", || {
        ResNet::new(net, &Device::flex()).try_load_file(&best_path)
    })?
    .map_err(|e| io_err(&best_path, &e))?;
    let onnx = guarded("ONNX export", || export::to_onnx(&best_model, size))??;
    let onnx_path = out.join("model.onnx");
    crate::fsio::write_atomic(&onnx_path, &onnx).map_err(|e| io_err(&onnx_path, &e))?;
    let rp = out.join("train.json");
    let text = serde_json::to_vec_pretty(report).map_err(|e| io_err(&rp, &e))?;
    crate::fsio::write_atomic(&rp, &text).map_err(|e| io_err(&rp, &e))
}

/// Trains a network and exports `model.onnx` into `out`.
///
/// Steps: pick the device ([`device::select`]); read or render the data and the validation set
/// ([`prepare`]); start afresh or from the checkpoint; per epoch, the optimiser steps on batches
/// from the feeder ([`feed`]), validation, and the checkpoint; then the best epoch's ONNX export.
pub fn train(
    cfg: &TrainConfig,
    data: Data,
    out: &Path,
    opts: &RunOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, TrainError> {
    cfg.validate()?;
    std::fs::create_dir_all(out.join("checkpoint")).map_err(|e| io_err(out, &e))?;
    let sel = device::select(opts.device)?;
    progress(Progress::Device(&sel));
    let prepared = prepare(cfg, &data)?;
    let size = cfg.net.input_size;
    let p_out = prepared.rows.layout.len();
    let mut net = cfg.net.clone();
    net.outputs = p_out;
    net.validate().map_err(TrainError::Invalid)?;
    let settings = resume_settings(cfg, &net, &prepared.desc);
    let ckpt = out.join("checkpoint");
    let Start {
        mut model,
        mut optim,
        mut report,
    } = start_or_resume(cfg, &net, &sel, &prepared, out, opts, &settings)?;
    let start_epoch = report.history.len() + 1;
    let dev = sel.device.clone().autodiff();
    let t_start = std::time::Instant::now();
    let elapsed0 = report.history.last().map_or(0.0, |m| m.elapsed_s);
    let deadline = || {
        cfg.time_limit_s
            .is_some_and(|l| elapsed0 + t_start.elapsed().as_secs_f64() > l)
    };
    let mut best = report
        .history
        .iter()
        .find(|m| m.epoch == report.best_epoch)
        .map_or(f32::INFINITY, |m| m.mse_per_param);
    let mut stale = report
        .history
        .iter()
        .rev()
        .take_while(|m| m.epoch > report.best_epoch)
        .count();
    let steps = steps_per_epoch(cfg, &prepared.source);
    if steps == 0 {
        return Err(TrainError::Invalid(
            "fewer training samples than one batch".into(),
        ));
    }
    let online = matches!(prepared.source, Source::Online(_));
    let first_sample = report.next_sample;
    let mut batches_done = 0u64;
    let feeder = Feeder::start(
        cfg,
        prepared.source.clone(),
        prepared.rows.clone(),
        start_epoch,
        first_sample,
    )?;
    let mut stopped = String::from("epochs done");
    for epoch in start_epoch..=cfg.epochs {
        let lr = cfg.lr(epoch - 1);
        let t_epoch = std::time::Instant::now();
        let run = run_epoch(
            cfg, epoch, steps, lr, &feeder, &dev, p_out, &mut model, &mut optim, &deadline,
            progress,
        )?;
        batches_done += run.steps as u64;
        let mut m = evaluate(
            &model,
            &prepared.rows.layout,
            &prepared.val,
            size,
            epoch,
            lr,
            run.loss_sum / run.steps.max(1) as f64,
            run.steps * cfg.batch,
            t_epoch,
            elapsed0 + t_start.elapsed().as_secs_f64(),
        )?;
        m.data_wait_s = run.data_wait_s;
        let next = online.then(|| first_sample + batches_done * cfg.batch as u64);
        finish_epoch(
            &mut report,
            m,
            &mut best,
            &mut stale,
            &model,
            &optim,
            &ckpt,
            &settings,
            next,
            progress,
        )?;
        if run.timed_out {
            stopped = format!("time limit ({} s)", cfg.time_limit_s.unwrap_or(0.0));
            break;
        }
        // While a curriculum widens the rotations, the full-range validation cannot plateau.
        let widening = cfg.curriculum_start_deg.is_some() && epoch <= cfg.curriculum_epochs;
        if cfg.patience > 0 && stale >= cfg.patience && !widening {
            stopped = format!("no improvement for {} epochs", cfg.patience);
            break;
        }
    }
    drop(feeder);
    report.stopped = stopped;
    export_best(&net, size, out, &report)?;
    Ok(report)
}

#[allow(clippy::too_many_arguments)]
fn finish_epoch(
    report: &mut TrainReport,
    m: EpochMetrics,
    best: &mut f32,
    stale: &mut usize,
    model: &ResNet,
    optim: &ModuleOptimizer,
    ckpt: &Path,
    settings: &serde_json::Value,
    next_sample: Option<u64>,
    progress: &mut dyn FnMut(Progress),
) -> Result<(), TrainError> {
    let io = |path: &Path, e: &dyn std::fmt::Display| TrainError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    progress(Progress::Epoch(&m));
    if m.mse_per_param < *best {
        *best = m.mse_per_param;
        report.best_epoch = m.epoch;
        *stale = 0;
        let bp = ckpt.join("best.bpk");
        let tmp = ckpt.join("best.tmp.bpk");
        guarded("saving the best epoch", || model.clone().save_file(&tmp))?
            .map_err(|e| io(&tmp, &e))?;
        std::fs::rename(&tmp, &bp).map_err(|e| io(&bp, &e))?;
    } else {
        *stale += 1;
    }
    report.history.push(m);
    if let Some(n) = next_sample {
        report.next_sample = n;
    }
    // Checkpoint as a whole: this epoch's model and optimiser under their own names, then the
    // state that names them (the commit), then the older pair. A kill at any moment leaves a
    // state whose files are its own epoch's.
    let epoch = report.history.len();
    let (model_name, optim_name) = (format!("model-{epoch}.bpk"), format!("optim-{epoch}.bpk"));
    let mp = ckpt.join(&model_name);
    let tmp = ckpt.join("model.tmp.bpk");
    guarded("saving the checkpoint", || model.clone().save_file(&tmp))?
        .map_err(|e| io(&tmp, &e))?;
    std::fs::rename(&tmp, &mp).map_err(|e| io(&mp, &e))?;
    let op = ckpt.join(&optim_name);
    let tmp = ckpt.join("optim.tmp.bpk");
    guarded("saving the optimiser state", || optim.save(&tmp))?.map_err(|e| io(&tmp, &e))?;
    std::fs::rename(&tmp, &op).map_err(|e| io(&op, &e))?;
    let state = serde_json::json!({
        "settings": settings, "report": report, "model": model_name, "optim": optim_name,
    });
    let sp = ckpt.join("state.json");
    crate::fsio::write_atomic(
        &sp,
        &serde_json::to_vec_pretty(&state).map_err(|e| io(&sp, &e))?,
    )
    .map_err(|e| io(&sp, &e))?;
    for e in std::fs::read_dir(ckpt).map_err(|e| io(ckpt, &e))?.flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        let older = (n.starts_with("model") || n.starts_with("optim"))
            && n != model_name
            && n != optim_name;
        if older {
            let _ = std::fs::remove_file(e.path());
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn evaluate(
    model: &ResNet,
    layout: &ParamLayout,
    val: &Val,
    size: usize,
    epoch: usize,
    lr: f64,
    train_loss: f64,
    images: usize,
    t_epoch: std::time::Instant,
    elapsed_s: f64,
) -> Result<EpochMetrics, TrainError> {
    let images_per_s = images as f64 / t_epoch.elapsed().as_secs_f64().max(1e-9);
    let out = predict_batches(model, &val.x, val.n, size, layout.len())?;
    let p = layout.len();
    let mut se = vec![0f64; p];
    let mut wae = vec![0f64; 2 * layout.components];
    let mut rot = Vec::with_capacity(val.n);
    for k in 0..val.n {
        let o = &out[k * p..(k + 1) * p];
        let raw = &val.raw[k * p..(k + 1) * p];
        let mut t = raw.to_vec();
        layout.standardise(&mut t);
        for j in 0..p {
            se[j] += f64::from((o[j] - t[j]).powi(2));
        }
        let d = layout.decode(o, &val.ray[k]).map_err(TrainError::Invalid)?;
        for (c, &a) in raw[..layout.components].iter().enumerate() {
            let (wp, wm) = crate::blendshape::pair_weights(f64::from(a));
            wae[2 * c] += (f64::from(d.weights[2 * c]) - wp).abs();
            wae[2 * c + 1] += (f64::from(d.weights[2 * c + 1]) - wm).abs();
        }
        rot.push(params::geodesic_deg(&d.rotation, &val.rot[k]));
    }
    let n = val.n as f64;
    let mse: Vec<f32> = se.iter().map(|s| (s / n) as f32).collect();
    rot.sort_by(f32::total_cmp);
    let q = |f: f64| rot[((rot.len() - 1) as f64 * f).round() as usize];
    Ok(EpochMetrics {
        epoch,
        train_loss: train_loss as f32,
        mse_per_param: mse.iter().sum::<f32>() / p as f32,
        mse,
        weight_mae: wae.iter().map(|s| (s / n) as f32).collect(),
        rotation_median_deg: q(0.5),
        rotation_p90_deg: q(0.9),
        lr,
        images_per_s,
        data_wait_s: 0.0,
        elapsed_s,
    })
}

/// Runs the inference snapshot of `model` over `n` normalised images, in batches of 32, on the
/// model's device.
pub fn predict_batches(
    model: &ResNet,
    x: &[f32],
    n: usize,
    size: usize,
    outputs: usize,
) -> Result<Vec<f32>, TrainError> {
    let m = model.valid();
    let d = m.devices().into_iter().next().unwrap_or_else(Device::flex);
    let per = 3 * size * size;
    let mut out = Vec::with_capacity(n * outputs);
    for start in (0..n).step_by(32) {
        let b = (n - start).min(32);
        let chunk = x[start * per..(start + b) * per].to_vec();
        let v = guarded("inference", || {
            let t = Tensor::<4>::from_data(TensorData::new(chunk, [b, 3, size, size]), &d);
            m.forward(t).into_data().try_to_vec::<f32>()
        })?
        .map_err(|e| TrainError::Burn(format!("{e:?}")))?;
        out.extend(v);
    }
    Ok(out)
}

/// Loads ImageNet-style weights (torchvision ResNet `.pth` or `.safetensors`) into `model`,
/// remapping torchvision's `downsample.0/1` to `downsample.conv/bn`; the head (`fc`) is skipped
/// (its size differs), as are tensors whose shape differs (a narrower network).
pub fn load_init(mut model: ResNet, path: &Path) -> Result<ResNet, TrainError> {
    use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};
    let err = |e: &dyn std::fmt::Display| TrainError::Io {
        path: path.to_path_buf(),
        message: format!("cannot load initial weights: {e}"),
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let keep = |p: &str, _c: &str| !p.starts_with("fc.");
    let result = match ext.as_str() {
        "safetensors" => {
            let mut store = SafetensorsStore::from_file(path)
                .with_from_adapter(PyTorchToBurnAdapter)
                .with_key_remapping(r"downsample\.0\.", "downsample.conv.")
                .with_key_remapping(r"downsample\.1\.", "downsample.bn.")
                .with_predicate(keep)
                .allow_partial(true);
            guarded("loading safetensors", || model.load_from(&mut store))?.map_err(|e| err(&e))?
        }
        "pth" | "pt" => {
            let mut store = PytorchStore::from_file(path)
                .with_key_remapping(r"downsample\.0\.", "downsample.conv.")
                .with_key_remapping(r"downsample\.1\.", "downsample.bn.")
                .with_predicate(keep)
                .allow_partial(true);
            guarded("loading the PyTorch file", || model.load_from(&mut store))?
                .map_err(|e| err(&e))?
        }
        _ => {
            return Err(err(&"expected a .pth, .pt or .safetensors file"));
        }
    };
    if result.applied.is_empty() {
        return Err(err(&format!(
            "no tensor of the file matched the network ({} unused); is it a torchvision ResNet?",
            result.unused.len()
        )));
    }
    Ok(model)
}

/// Training throughput of a network shape on `sel`, images per second: `steps` optimiser steps
/// of `batch` random images (after one warm-up step, which also compiles a GPU's kernels), the
/// data made beforehand (rendering is not counted). Returns the throughput and the untrained
/// model (for export benchmarks).
pub fn throughput(
    cfg: &TrainConfig,
    outputs: usize,
    steps: usize,
    sel: &Selected,
) -> Result<(f64, ResNet), TrainError> {
    let mut net = cfg.net.clone();
    net.outputs = outputs;
    net.validate().map_err(TrainError::Invalid)?;
    let dev = sel.device.clone().autodiff();
    let mut model = initial_model(&net, cfg.seed, sel)?;
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let s = net.input_size;
    let mut rng = crate::rng::Rng::new(cfg.seed, 0);
    let loss_fn = MseLoss::new();
    let mut t0 = std::time::Instant::now();
    for k in 0..=steps {
        if k == 1 {
            t0 = std::time::Instant::now();
        }
        let xs: Vec<f32> = (0..cfg.batch * 3 * s * s).map(|_| rng.normal()).collect();
        let ys: Vec<f32> = (0..cfg.batch * outputs).map(|_| rng.normal()).collect();
        model = guarded("benchmark step", || {
            let x = Tensor::<4>::from_data(TensorData::new(xs, [cfg.batch, 3, s, s]), &dev);
            let y = Tensor::<2>::from_data(TensorData::new(ys, [cfg.batch, outputs]), &dev);
            let loss = loss_fn.forward(model.clone().forward(x), y, Reduction::Mean);
            // Read back as training does: a GPU's queue is drained every step.
            let _ = loss.clone().into_scalar::<f32>();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            optim.step(1e-3, model.clone(), grads)
        })?;
    }
    let ips = (steps * cfg.batch) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
    Ok((ips, model))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A resumed run compares its history with the one it wrote: `train.json` must give back
    /// every f64 exactly (serde_json's `float_roundtrip`), not the nearest neighbour.
    #[test]
    fn the_report_round_trips_bit_exactly_through_train_json() {
        let m = EpochMetrics {
            epoch: 1,
            train_loss: 1.472_030_3,
            mse_per_param: 1.0,
            mse: vec![1.0],
            weight_mae: vec![0.1],
            rotation_median_deg: 137.0,
            rotation_p90_deg: 152.0,
            lr: 1e-3,
            images_per_s: 4.150_179_923_450_564_5,
            data_wait_s: 0.093_616_109,
            elapsed_s: 3.855_540_417_000_000_3,
        };
        let state = serde_json::json!({ "report": [m.clone()] });
        let text = serde_json::to_vec(&state).unwrap();
        let back: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let back: Vec<EpochMetrics> = serde_json::from_value(back["report"].clone()).unwrap();
        assert_eq!(back[0].elapsed_s.to_bits(), m.elapsed_s.to_bits());
        assert_eq!(back[0], m);
    }

    #[test]
    fn the_curriculum_widens_linearly_to_the_full_range() {
        let mut cfg = TrainConfig::preset("compact").unwrap();
        assert_eq!(cfg.curriculum_angle(1, 180.0), 180.0);
        cfg.curriculum_start_deg = Some(30.0);
        cfg.curriculum_epochs = 12;
        cfg.validate().unwrap();
        assert_eq!(cfg.curriculum_angle(1, 180.0), 30.0);
        assert!((cfg.curriculum_angle(7, 180.0) - 105.0).abs() < 1e-4);
        assert_eq!(cfg.curriculum_angle(13, 180.0), 180.0);
        assert_eq!(cfg.curriculum_angle(40, 180.0), 180.0);
        // A dataset range narrower than the start: the dataset's.
        assert_eq!(cfg.curriculum_angle(1, 20.0), 20.0);
        cfg.curriculum_epochs = 0;
        assert!(cfg.validate().is_err());
    }
}
