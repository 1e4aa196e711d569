//! The train stage: the CNN (shape coefficients and rotation) trained on samples rendered
//! online from the shape model, or on a dataset directory, exported as `model.onnx` and measured
//! through ONNX Runtime on fresh samples of another seed. The trainer itself is
//! [`crate::train`] (cargo feature `train`); without it [`run`] says so.

#[cfg(feature = "train")]
use super::{io, stage_err, Event};
use super::{Progress, StageError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A training preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Seconds: for tests.
    Tiny,
    /// The CPU default (96 px, a small ResNet, 14 minutes).
    #[default]
    Compact,
    /// The paper's ResNet-34 at 384 px, SGD: for a GPU.
    Paper,
}

impl Preset {
    /// Its name, as `TrainConfig::preset` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Tiny => "tiny",
            Preset::Compact => "compact",
            Preset::Paper => "paper",
        }
    }
}

/// Where to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TrainDevice {
    /// The CPU (burn's flex backend, on all `--threads`).
    Cpu,
    /// A GPU: CUDA (built with feature `cuda`) or wgpu (feature `gpu`: Vulkan, Metal, DirectX
    /// 12), a software adapter such as lavapipe included; fails when there is none.
    Gpu,
    /// A hardware GPU when one is usable, else the CPU, saying why.
    #[default]
    Auto,
}

/// `[train]` settings, and `vrprops train`'s main flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Preset: tiny (seconds, tests), compact (the CPU default), paper (ResNet-34 at 384 px,
    /// for a GPU).
    #[arg(long, value_enum, default_value_t = Settings::default().preset)]
    pub preset: Preset,
    /// Time limit, minutes (0: none; default: the preset's, 14 for compact).
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// Most epochs (default: the preset's).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Training samples per epoch (default: the preset's).
    #[arg(long)]
    pub epoch_samples: Option<usize>,
    /// Online data: fresh samples of another seed to measure the exported model on (0: none).
    #[arg(long, default_value_t = Settings::default().test_samples)]
    pub test_samples: usize,
    /// Where to train: cpu, gpu (CUDA or wgpu, fails without one) or auto (a hardware GPU when
    /// one is usable, else the CPU). Not part of the build's stage hash: checkpoints move
    /// between devices.
    #[arg(long, value_enum, default_value_t = Settings::default().device)]
    pub device: TrainDevice,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            preset: Preset::Compact,
            time_limit_min: None,
            epochs: None,
            epoch_samples: None,
            test_samples: 500,
            device: TrainDevice::Auto,
        }
    }
}

/// The rotation representation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RotationArg {
    /// The first two matrix columns, Gram-Schmidt on decoding.
    #[value(name = "6d")]
    SixD,
    /// The nine matrix entries (the paper).
    #[value(name = "9")]
    Matrix9,
}

/// The rotation frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FrameArg {
    /// Relative to the viewing ray through the crop centre.
    Ray,
    /// The object-to-camera rotation (the paper).
    Camera,
}

/// The network's head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HeadArg {
    /// Global average pool + linear (torchvision).
    Pool,
    /// The last feature map flattened into the linear layer.
    Spatial,
    /// Pool, a hidden ReLU layer, linear.
    Mlp,
}

/// The rest of a preset, for experiments (`vrprops train` only; a build uses the preset).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct Overrides {
    /// The rotation representation.
    #[arg(long, value_enum)]
    pub rotation: Option<RotationArg>,
    /// The rotation frame.
    #[arg(long, value_enum)]
    pub rotation_frame: Option<FrameArg>,
    /// Online rotation curriculum START_DEG:EPOCHS: training rotations start within START_DEG
    /// of the model's orientation and widen to the full range over EPOCHS epochs.
    #[arg(long)]
    pub curriculum: Option<String>,
    /// The learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// The batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// The validation samples.
    #[arg(long)]
    pub val_samples: Option<usize>,
    /// The online producer threads.
    #[arg(long)]
    pub producers: Option<usize>,
    /// The network's blocks per stage, e.g. 1,1,1,1 or 2,2,2,2.
    #[arg(long, value_delimiter = ',')]
    pub blocks: Option<Vec<usize>>,
    /// The base width.
    #[arg(long)]
    pub width: Option<usize>,
    /// The input size, pixels.
    #[arg(long)]
    pub input_size: Option<usize>,
    /// The head.
    #[arg(long, value_enum)]
    pub head: Option<HeadArg>,
}

/// Where the training samples come from.
#[derive(Debug, Clone)]
pub enum Input {
    /// A dataset directory (from `vrprops dataset`).
    Offline(PathBuf),
    /// Rendered online from this model (`model.glb`) with these dataset settings (their
    /// `input_size` is set from the network's).
    Online {
        /// The model.
        model: PathBuf,
        /// The dataset settings.
        dataset: Box<crate::dataset::DatasetConfig>,
    },
}

/// What the stage did (`train.stage.json`'s summary; `vrprops train` prints it as JSON).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Epoch of the exported model.
    pub best_epoch: usize,
    /// Why training stopped.
    pub stopped: String,
    /// Epochs in the history.
    pub epochs: usize,
    /// The exported model measured on fresh samples (online data with `test_samples` > 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test: Option<crate::track::eval::TestMetrics>,
}

/// The training run's outputs in `dir`.
pub fn outputs(dir: &Path) -> [PathBuf; 2] {
    [dir.join("model.onnx"), dir.join("train.json")]
}

/// The trainer's configuration for these settings: the preset, then `settings`, then
/// `overrides`.
#[cfg(feature = "train")]
pub fn config(
    settings: &Settings,
    overrides: &Overrides,
    seed: u64,
) -> Result<crate::train::TrainConfig, StageError> {
    use crate::track::{RotationFrame, RotationRepr};
    use crate::train::{Head, Optimiser, TrainConfig};
    let bad = |m: String| StageError::Invalid(m);
    let mut c = TrainConfig::preset(settings.preset.name()).map_err(|e| bad(e.to_string()))?;
    c.seed = seed;
    if let Some(t) = settings.time_limit_min {
        c.time_limit_s = (t > 0.0).then_some(t * 60.0);
    }
    if let Some(e) = settings.epochs {
        c.epochs = e;
    }
    if let Some(e) = settings.epoch_samples {
        c.epoch_samples = e;
    }
    let o = overrides;
    if let Some(r) = o.rotation {
        c.rotation = match r {
            RotationArg::SixD => RotationRepr::SixD,
            RotationArg::Matrix9 => RotationRepr::Matrix9,
        };
    }
    if let Some(f) = o.rotation_frame {
        c.frame = match f {
            FrameArg::Ray => RotationFrame::Ray,
            FrameArg::Camera => RotationFrame::Camera,
        };
    }
    if let Some(s) = &o.curriculum {
        let (d, e) = s
            .split_once(':')
            .ok_or_else(|| bad(format!("curriculum {s}: use START_DEG:EPOCHS, e.g. 30:12")))?;
        c.curriculum_start_deg = Some(
            d.parse()
                .map_err(|_| bad(format!("curriculum {s}: START_DEG is not a number")))?,
        );
        c.curriculum_epochs = e
            .parse()
            .map_err(|_| bad(format!("curriculum {s}: EPOCHS is not a whole number")))?;
    }
    if let Some(lr) = o.lr {
        c.optimiser = match c.optimiser {
            Optimiser::Adam { .. } => Optimiser::Adam { lr },
            Optimiser::Sgd { momentum, .. } => Optimiser::Sgd { lr, momentum },
        };
    }
    if let Some(b) = o.batch {
        c.batch = b;
    }
    if let Some(v) = o.val_samples {
        c.val_samples = v;
    }
    if let Some(v) = o.producers {
        c.producers = v;
    }
    if let Some(b) = &o.blocks {
        let [b0, b1, b2, b3] = b[..] else {
            return Err(bad(format!(
                "blocks {b:?}: give four numbers, e.g. 2,2,2,2"
            )));
        };
        c.net.blocks = [b0, b1, b2, b3];
    }
    if let Some(h) = o.head {
        c.net.head = match h {
            HeadArg::Pool => Head::Pool,
            HeadArg::Spatial => Head::Spatial,
            HeadArg::Mlp => Head::Mlp,
        };
    }
    if let Some(w) = o.width {
        c.net.width = w;
    }
    if let Some(s) = o.input_size {
        c.net.input_size = s;
    }
    Ok(c)
}

/// Everything [`run`] needs besides its input and output.
#[derive(Debug, Clone)]
pub struct Job<'a> {
    /// The trainer's configuration ([`config`]).
    #[cfg(feature = "train")]
    pub config: crate::train::TrainConfig,
    /// Fresh test samples to measure on (online input only).
    pub test_samples: usize,
    /// Also measure the network refined by the depth fit on them.
    pub depth_fit: bool,
    /// Continue from `dir/checkpoint`.
    pub resume: bool,
    /// Initial weights: a torchvision ResNet `.pth` or `.safetensors`.
    pub init: Option<&'a Path>,
    /// Where to train.
    pub device: TrainDevice,
}

/// Trains into `dir` (model.onnx, train.json, checkpoint/, test.json), reporting on the caller's
/// thread: a step event every half second with the epoch, step and loss; an epoch event (logged)
/// with the epoch's metrics.
#[cfg(feature = "train")]
pub fn run(input: &Input, dir: &Path, job: &Job, progress: Progress) -> Result<Report, StageError> {
    use crate::train::{self, Data};
    let err = stage_err("train");
    let mut test_gen = None;
    let data = match input {
        Input::Offline(d) => Data::Offline(d.clone()),
        Input::Online { model, dataset } => {
            let mut dc = (**dataset).clone();
            dc.input_size = job.config.net.input_size as u32;
            let m = crate::mesh::load(model, &crate::mesh::ImportOptions::default())
                .map_err(|e| err(&e))?
                .mesh;
            let g =
                crate::dataset::Generator::new(&m, &dc, job.config.seed).map_err(|e| err(&e))?;
            if job.test_samples > 0 {
                test_gen = Some(
                    crate::track::eval::test_generator(&m, &dc, &g, job.config.seed)
                        .map_err(|e| err(&e))?,
                );
            }
            Data::Online(std::sync::Arc::new(g))
        }
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    if job.resume {
        progress(&Event::new(
            "train",
            0.0,
            0.0,
            None,
            "resuming from the last checkpoint".into(),
        ));
    }
    let t0 = std::time::Instant::now();
    let epochs = job.config.epochs.max(1);
    let limit = job.config.time_limit_s;
    let mut last: Option<std::time::Instant> = None;
    let opts = train::RunOptions {
        resume: job.resume,
        init: job.init,
        device: job.device,
    };
    let report = train::train(&job.config, data, dir, &opts, &mut |p| match p {
        train::Progress::Device(sel) => {
            let e = Event::new("train", 0.0, 0.0, None, sel.describe())
                .with_detail(serde_json::json!({
                    "backend": sel.backend.name(), "device": sel.name, "note": sel.note,
                }))
                .logged();
            progress(&e);
        }
        train::Progress::Step {
            epoch,
            step,
            steps,
            loss,
        } => {
            if last.is_some_and(|l| l.elapsed().as_millis() < 500) && step != steps {
                return;
            }
            last = Some(std::time::Instant::now());
            let by_epoch = ((epoch - 1) as f64 + step as f64 / steps.max(1) as f64) / epochs as f64;
            let el = t0.elapsed().as_secs_f64();
            // A time limit ends training before the last epoch: whichever comes first.
            let f = limit.map_or(by_epoch, |l| by_epoch.max(el / l)).min(0.99);
            let eta = (f > 0.0).then(|| el / f - el);
            let e = Event::new(
                "train",
                f,
                f,
                eta,
                format!("epoch {epoch}/{epochs}, step {step}/{steps}, loss {loss:.4}"),
            )
            .with_detail(serde_json::json!({
                "epoch": epoch, "step": step, "steps": steps, "loss": loss, "elapsed_s": el,
            }));
            progress(&e);
        }
        train::Progress::Epoch(m) => {
            let f = (m.epoch as f64 / epochs as f64).min(0.99);
            let weight_mae = crate::stats::mean(&m.weight_mae).unwrap_or(0.0);
            let e = Event::new(
                "train",
                f,
                f,
                None,
                format!(
                    "epoch {}: train loss {:.4}, val MSE/param {:.4}, rotation median {:.2} \
                         deg (p90 {:.2}), weight MAE {weight_mae:.4}, {:.1} img/s ({:.1} s \
                         waiting for data), lr {:.2e}, {:.0} s",
                    m.epoch,
                    m.train_loss,
                    m.mse_per_param,
                    m.rotation_median_deg,
                    m.rotation_p90_deg,
                    m.images_per_s,
                    m.data_wait_s,
                    m.lr,
                    m.elapsed_s
                ),
            )
            .with_detail(serde_json::json!({ "epoch_metrics": m }))
            .logged();
            progress(&e);
        }
    })
    .map_err(|e| err(&e))?;
    let mut out = Report {
        best_epoch: report.best_epoch,
        stopped: report.stopped.clone(),
        epochs: report.history.len(),
        test: None,
    };
    if let Some(g) = test_gen {
        progress(&Event::new(
            "train",
            0.99,
            0.99,
            None,
            "measuring the model on fresh samples".into(),
        ));
        let fit = job
            .depth_fit
            .then(crate::track::refine::RefineOptions::default);
        let m = crate::track::eval::measure_run(
            dir,
            &report.layout,
            &g,
            job.test_samples,
            fit.as_ref(),
        )
        .map_err(|e| err(&format!("test set: {e}")))?;
        out.test = Some(m);
    }
    Ok(out)
}

/// Without the trainer compiled in: says how to get it.
#[cfg(not(feature = "train"))]
pub fn run(
    _input: &Input,
    _dir: &Path,
    _job: &Job,
    _progress: Progress,
) -> Result<Report, StageError> {
    Err(StageError::NoTrainer)
}
