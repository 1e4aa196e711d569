//! CNN training (burn, pure-Rust `flex` CPU backend), behind the `train` cargo feature.
//!
//! The network regresses the standardised targets of [`crate::track::ParamLayout`]: the shape
//! coefficients and the rotation (9 entries or 6-D), with MSE. Data come from a dataset directory
//! (a 90/10 train/validation split, shuffled per epoch) or are rendered `--online` by producer
//! threads with the dataset module while the network trains: every training image is new, the
//! validation set is samples `0..val` of the same seed, training uses samples `val..`.
//!
//! Output directory: `model.onnx` (best epoch), `train.json` (settings, target layout and
//! statistics, metrics per epoch), `checkpoint/` (model, optimiser and loop state after every
//! epoch, for `resume`). Threading: burn's flex backend and the renderer run on the global rayon
//! pool (set it with `--threads`); online producers are extra threads.

pub mod export;
pub mod model;

pub use model::{Head, NetConfig, ResNet};

use crate::dataset::{self, DatasetError, Generator, Scratch};
use crate::track::{image_to_chw, params, ParamLayout, RotationFrame, RotationRepr};
use burn::module::Module;
use burn::nn::loss::{MseLoss, Reduction};
use burn::optim::momentum::MomentumConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, SgdConfig};
use burn::tensor::{Device, Tensor, TensorData};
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
    /// Training images per second in this epoch.
    pub images_per_s: f64,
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

struct Offline {
    images: Vec<u8>,
    raw: Vec<f32>,
    train: Vec<usize>,
    size: usize,
}

struct Online {
    rx: std::sync::mpsc::Receiver<(u64, Result<dataset::Sample, DatasetError>)>,
    pending: std::collections::BTreeMap<u64, dataset::Sample>,
    next: u64,
    stop: Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Drop for Online {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        // Drain so producers blocked on a full channel see the stop flag.
        while self.rx.try_recv().is_ok() {}
        for t in self.threads.drain(..) {
            while !t.is_finished() {
                while self.rx.try_recv().is_ok() {}
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let _ = t.join();
        }
    }
}

impl Online {
    fn start(g: Arc<Generator>, first: u64, producers: usize, capacity: usize) -> Online {
        let (tx, rx) = std::sync::mpsc::sync_channel(capacity);
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let counter = Arc::new(std::sync::atomic::AtomicU64::new(first));
        let threads = (0..producers.max(1))
            .map(|_| {
                let (g, tx, stop, counter) = (g.clone(), tx.clone(), stop.clone(), counter.clone());
                std::thread::spawn(move || {
                    let mut s = Scratch::default();
                    while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                        let i = counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                        let r = g.sample(i, &mut s);
                        if tx.send((i, r)).is_err() {
                            break;
                        }
                    }
                })
            })
            .collect();
        Online {
            rx,
            pending: Default::default(),
            next: first,
            stop,
            threads,
        }
    }

    /// The next sample in index order (deterministic whatever the producers' timing).
    fn next(&mut self) -> Result<dataset::Sample, TrainError> {
        loop {
            if let Some(s) = self.pending.remove(&self.next) {
                self.next += 1;
                return Ok(s);
            }
            let (i, r) = self
                .rx
                .recv()
                .map_err(|_| TrainError::Invalid("the sample producers stopped".into()))?;
            self.pending.insert(i, r?);
        }
    }
}

fn permutation(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = crate::rng::Rng::new(seed ^ 0x5348_5546, epoch as u64);
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.index(i + 1);
        p.swap(i, j);
    }
    p
}

/// Trains a network and exports `model.onnx` into `out`.
///
/// With `resume`, continues from `out/checkpoint` (refused when its settings differ).
pub fn train(
    cfg: &TrainConfig,
    data: Data,
    out: &Path,
    resume: bool,
    init: Option<&Path>,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, TrainError> {
    cfg.validate()?;
    let io = |path: &Path, e: &dyn std::fmt::Display| TrainError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(out.join("checkpoint")).map_err(|e| io(out, &e))?;
    let size = cfg.net.input_size;
    // Validation set and target layout.
    let (components, label_names, val_rows, data_desc, mut offline, generator, camera) = match &data
    {
        Data::Offline(dir) => {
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
            let rows: Vec<(Vec<u8>, Vec<f32>)> = val_idx
                .iter()
                .map(|&i| {
                    (
                        ds.images[i * size * size * 3..(i + 1) * size * size * 3].to_vec(),
                        ds.labels[i * p..(i + 1) * p].to_vec(),
                    )
                })
                .collect();
            let off = Offline {
                images: ds.images,
                raw: ds.labels,
                train: train_idx.to_vec(),
                size,
            };
            (
                ds.meta.components,
                ds.meta.parameter_names,
                rows,
                format!(
                    "dataset {} ({k} samples, {} for validation)",
                    dir.display(),
                    n_val
                ),
                Some(off),
                None,
                ds.meta.intrinsics,
            )
        }
        Data::Online(g) => {
            if g.config().input_size as usize != size {
                return Err(TrainError::Invalid(format!(
                    "the generator renders {0}x{0} crops, the network takes {size}x{size}",
                    g.config().input_size
                )));
            }
            let rows: Vec<(Vec<u8>, Vec<f32>)> = {
                use rayon::prelude::*;
                (0..cfg.val_samples as u64)
                    .into_par_iter()
                    .map_init(Scratch::default, |s, i| {
                        g.sample(i, s).map(|x| (x.image, x.labels))
                    })
                    .collect::<Result<_, _>>()?
            };
            (
                g.components(),
                g.parameter_names().to_vec(),
                rows,
                format!(
                    "online (seed {}, validation samples 0..{}, training from {})",
                    g.seed(),
                    cfg.val_samples,
                    cfg.val_samples
                ),
                None,
                Some(g.clone()),
                *g.camera(),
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
    let p_out = layout.len();
    // Statistics: the offline training split, or the online validation samples' labels.
    let stat_rows: Vec<Vec<f32>> = match &offline {
        Some(o) => {
            let p = label_names.len();
            o.train
                .iter()
                .map(|&i| layout.raw_targets(&label_names, &o.raw[i * p..(i + 1) * p], &camera))
                .collect::<Result<_, _>>()
                .map_err(TrainError::Invalid)?
        }
        None => val_rows
            .iter()
            .map(|(_, l)| layout.raw_targets(&label_names, l, &camera))
            .collect::<Result<_, _>>()
            .map_err(TrainError::Invalid)?,
    };
    let n = stat_rows.len() as f64;
    layout.mean = (0..p_out)
        .map(|j| (stat_rows.iter().map(|r| f64::from(r[j])).sum::<f64>() / n) as f32)
        .collect();
    layout.std = (0..p_out)
        .map(|j| {
            let m = f64::from(layout.mean[j]);
            let v = stat_rows
                .iter()
                .map(|r| (f64::from(r[j]) - m).powi(2))
                .sum::<f64>()
                / n;
            (v.sqrt() as f32).max(1e-6)
        })
        .collect();
    let val = {
        let mut x = Vec::with_capacity(val_rows.len() * 3 * size * size);
        let mut raw = Vec::with_capacity(val_rows.len() * p_out);
        let mut rot = Vec::new();
        let mut ray = Vec::new();
        for (img, l) in &val_rows {
            image_to_chw(img, size, &mut x).map_err(|e| TrainError::Invalid(e.to_string()))?;
            raw.extend(
                layout
                    .raw_targets(&label_names, l, &camera)
                    .map_err(TrainError::Invalid)?,
            );
            rot.push(rotation_of(&label_names, l)?);
            let c = params::crop_centre_of(&label_names, l).map_err(TrainError::Invalid)?;
            ray.push(params::ray_rotation(&camera, c));
        }
        Val {
            x,
            raw,
            rot,
            ray,
            n: val_rows.len(),
        }
    };
    let mut net = cfg.net.clone();
    net.outputs = p_out;
    net.validate().map_err(TrainError::Invalid)?;
    // What a resumed run must share (it may extend epochs, patience and the time limit).
    let settings = {
        let mut c = cfg.clone();
        c.epochs = 0;
        c.patience = 0;
        c.time_limit_s = None;
        serde_json::json!({"config": c, "net": net, "data": data_desc})
    };
    let ckpt = out.join("checkpoint");
    let state_path = ckpt.join("state.json");
    let dev = Device::flex().autodiff();
    dev.seed(cfg.seed);
    let mut model = ResNet::new(&net, &dev);
    let mut optim: ModuleOptimizer = match cfg.optimiser {
        Optimiser::Adam { .. } => AdamConfig::new().init(),
        Optimiser::Sgd { momentum, .. } => SgdConfig::new()
            .with_momentum(Some(
                MomentumConfig::new()
                    .with_momentum(momentum)
                    .with_dampening(0.0)
                    .with_nesterov(false),
            ))
            .init(),
    };
    let mut report = TrainReport {
        config: cfg.clone(),
        layout: layout.clone(),
        data: data_desc.clone(),
        history: Vec::new(),
        best_epoch: 0,
        next_sample: cfg.val_samples as u64,
        stopped: String::new(),
    };
    let mut start_epoch = 1;
    if resume && state_path.exists() {
        let text = std::fs::read(&state_path).map_err(|e| io(&state_path, &e))?;
        let state: serde_json::Value =
            serde_json::from_slice(&text).map_err(|e| io(&state_path, &e))?;
        if state["settings"] != settings {
            return Err(TrainError::Invalid(format!(
                "'{}' was trained with other settings or data; train into another directory or \
                 drop --resume",
                out.display()
            )));
        }
        report =
            serde_json::from_value(state["report"].clone()).map_err(|e| io(&state_path, &e))?;
        report.config = cfg.clone();
        // The files the state names (older checkpoints: the fixed names).
        let named = |key: &str, old: &str| {
            let n = state[key].as_str().unwrap_or(old);
            let plain = std::path::Path::new(n).components().count() == 1 && !n.contains("..");
            ckpt.join(if plain { n } else { old })
        };
        let mp = named("model", "model.bpk");
        model = guarded("loading the checkpoint", || {
            ResNet::new(&net, &dev).try_load_file(&mp)
        })?
        .map_err(|e| io(&mp, &e))?;
        let op = named("optim", "optim.bpk");
        optim =
            guarded("loading the optimiser state", || optim.load(&op))?.map_err(|e| io(&op, &e))?;
        start_epoch = report.history.len() + 1;
    } else if let Some(init) = init {
        model = load_init(model, init)?;
    }
    let t_start = std::time::Instant::now();
    let elapsed0 = report.history.last().map_or(0.0, |m| m.elapsed_s);
    // The generator of an epoch: the full one, or one with the curriculum's rotation range.
    let epoch_generator = |epoch: usize| -> Result<Option<Arc<Generator>>, TrainError> {
        let Some(g) = &generator else {
            return Ok(None);
        };
        let full = g.config().max_angle_deg;
        let a = cfg.curriculum_angle(epoch, full);
        if a >= full {
            return Ok(Some(g.clone()));
        }
        let dc = dataset::DatasetConfig {
            max_angle_deg: a,
            palette: Some(g.palette().clone()),
            ..g.config().clone()
        };
        Ok(Some(Arc::new(Generator::new(g.mesh(), &dc, g.seed())?)))
    };
    let mut online_angle = generator
        .as_ref()
        .map(|g| cfg.curriculum_angle(start_epoch, g.config().max_angle_deg));
    let mut online = epoch_generator(start_epoch)?
        .map(|g| Online::start(g, report.next_sample, cfg.producers, 4 * cfg.batch));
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
    let loss_fn = MseLoss::new();
    let per = 3 * size * size;
    let mut stopped = String::from("epochs done");
    let mut timed_out = false;
    for epoch in start_epoch..=cfg.epochs {
        if let (Some(g), Some(on)) = (&generator, &mut online) {
            let a = cfg.curriculum_angle(epoch, g.config().max_angle_deg);
            if online_angle != Some(a) {
                let next = on.next;
                let eg = epoch_generator(epoch)?.ok_or_else(|| {
                    TrainError::Invalid("internal: online data without a generator".into())
                })?;
                *on = Online::start(eg, next, cfg.producers, 4 * cfg.batch);
                online_angle = Some(a);
            }
        }
        let lr = cfg.lr(epoch - 1);
        let t_epoch = std::time::Instant::now();
        let order = offline
            .as_ref()
            .map(|o| permutation(o.train.len(), cfg.seed, epoch));
        let steps = match &offline {
            Some(o) => o.train.len() / cfg.batch,
            None => cfg.epoch_samples / cfg.batch,
        };
        if steps == 0 {
            return Err(TrainError::Invalid(
                "fewer training samples than one batch".into(),
            ));
        }
        let mut loss_sum = 0f64;
        let mut done = 0usize;
        for step in 0..steps {
            let mut xs = Vec::with_capacity(cfg.batch * per);
            let mut ys = Vec::with_capacity(cfg.batch * p_out);
            for b in 0..cfg.batch {
                let (img, mut t): (Vec<u8>, Vec<f32>) = match (&mut offline, &mut online) {
                    (Some(o), _) => {
                        let i = o.train[order.as_ref().map_or(0, |p| p[step * cfg.batch + b])];
                        let p = label_names.len();
                        let s = o.size;
                        (
                            o.images[i * s * s * 3..(i + 1) * s * s * 3].to_vec(),
                            layout
                                .raw_targets(&label_names, &o.raw[i * p..(i + 1) * p], &camera)
                                .map_err(TrainError::Invalid)?,
                        )
                    }
                    (None, Some(on)) => {
                        let s = on.next()?;
                        let t = layout
                            .raw_targets(&label_names, &s.labels, &camera)
                            .map_err(TrainError::Invalid)?;
                        (s.image, t)
                    }
                    (None, None) => unreachable!("one data source"),
                };
                image_to_chw(&img, size, &mut xs)
                    .map_err(|e| TrainError::Invalid(e.to_string()))?;
                layout.standardise(&mut t);
                ys.extend(t);
            }
            let (m2, loss) = guarded("training step", || {
                let x =
                    Tensor::<4>::from_data(TensorData::new(xs, [cfg.batch, 3, size, size]), &dev);
                let y = Tensor::<2>::from_data(TensorData::new(ys, [cfg.batch, p_out]), &dev);
                let pred = model.clone().forward(x);
                let loss = loss_fn.forward(pred, y, Reduction::Mean);
                let lv = loss.clone().into_scalar::<f32>();
                let grads = GradientsParams::from_grads(loss.backward(), &model);
                (optim.step(lr, model.clone(), grads), lv)
            })?;
            model = m2;
            if !loss.is_finite() {
                return Err(TrainError::Invalid(format!(
                    "the loss became {loss} at epoch {epoch}, step {step}: lower the learning rate"
                )));
            }
            loss_sum += f64::from(loss);
            done += 1;
            progress(Progress::Step {
                epoch,
                step: step + 1,
                steps,
                loss,
            });
            if cfg
                .time_limit_s
                .is_some_and(|l| elapsed0 + t_start.elapsed().as_secs_f64() > l)
            {
                stopped = format!("time limit ({} s)", cfg.time_limit_s.unwrap_or(0.0));
                timed_out = true;
                break;
            }
        }
        let m = evaluate(
            &model,
            &layout,
            &val,
            size,
            epoch,
            lr,
            loss_sum / done as f64,
            done * cfg.batch,
            t_epoch,
            elapsed0 + t_start.elapsed().as_secs_f64(),
        )?;
        finish_epoch(
            &mut report,
            m,
            &mut best,
            &mut stale,
            &model,
            &optim,
            out,
            &ckpt,
            &settings,
            online.as_ref().map(|o| o.next),
            progress,
        )?;
        if timed_out {
            break;
        }
        // While a curriculum widens the rotations, the full-range validation cannot plateau.
        let widening = cfg.curriculum_start_deg.is_some() && epoch <= cfg.curriculum_epochs;
        if cfg.patience > 0 && stale >= cfg.patience && !widening {
            stopped = format!("no improvement for {} epochs", cfg.patience);
            break;
        }
    }
    drop(online.take());
    report.stopped = stopped;
    // Export the best epoch.
    let best_path = out.join("checkpoint").join("best.bpk");
    let best_model = guarded("loading the best epoch", || {
        ResNet::new(&net, &Device::flex()).try_load_file(&best_path)
    })?
    .map_err(|e| io(&best_path, &e))?;
    let onnx = guarded("ONNX export", || export::to_onnx(&best_model, size))??;
    let onnx_path = out.join("model.onnx");
    crate::fsio::write_atomic(&onnx_path, &onnx).map_err(|e| io(&onnx_path, &e))?;
    let rp = out.join("train.json");
    let text = serde_json::to_vec_pretty(&report).map_err(|e| io(&rp, &e))?;
    crate::fsio::write_atomic(&rp, &text).map_err(|e| io(&rp, &e))?;
    // Keep `model` alive until here so its checkpoint matches the report.
    let _ = model.num_params();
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
    out: &Path,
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
    let _ = out;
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
        elapsed_s,
    })
}

/// Runs the inference snapshot of `model` over `n` normalised images, in batches of 32.
pub fn predict_batches(
    model: &ResNet,
    x: &[f32],
    n: usize,
    size: usize,
    outputs: usize,
) -> Result<Vec<f32>, TrainError> {
    let m = model.valid();
    let d = Device::flex();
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

/// Training throughput of a network shape, images per second: `steps` optimiser steps of
/// `batch` random images (after one warm-up step), on the global rayon pool. Returns the
/// throughput and the untrained model (for export benchmarks).
pub fn throughput(
    cfg: &TrainConfig,
    outputs: usize,
    steps: usize,
) -> Result<(f64, ResNet), TrainError> {
    let mut net = cfg.net.clone();
    net.outputs = outputs;
    net.validate().map_err(TrainError::Invalid)?;
    let dev = Device::flex().autodiff();
    dev.seed(cfg.seed);
    let mut model = ResNet::new(&net, &dev);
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
