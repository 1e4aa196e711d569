//! `vrprops build`: from a scanned mesh to a prop package in one resumable command.
//!
//! Stages, each a library call of its module, each writing into the work directory
//! (`NAME.build/` beside the output unless given):
//!
//! | stage | output (work dir) | skipped for |
//! |---|---|---|
//! | `import` | `mesh.glb` (the scan in metres, optionally recentred) | |
//! | `simulate` | `deformations.npy` `[K, V, 3]` + `simulate.json` (FEM, random handling) | rigid |
//! | `align` | `aligned.npy` (Kabsch on the shared vertex order, or ICP-colour) | rigid |
//! | `blendshapes` | `model.glb` (mean mesh + `pc1+`, `pc1-`, ...) + `blendshapes.json` | rigid (copies `mesh.glb`) |
//! | `train` | `train/` (model.onnx, train.json, checkpoint/, test.json); samples rendered online | |
//! | `package` | the output `NAME.vrprop/` (prop.json, model.glb, model.onnx) | |
//!
//! Resumability: a finished stage writes `STAGE.stage.json` with the SHA-256 of its parameters
//! and of its inputs' records; a rerun skips a stage whose hash is unchanged and whose outputs
//! exist, and redoes it and everything after it otherwise. An interrupted stage resumes where
//! its module can: the FEM keeps finished samples (`.partial` files), training continues from
//! its last epoch checkpoint (`train/started.json` holds the hash it was started with). Files
//! are written atomically, so a kill at any moment leaves either the old or the new file.
//!
//! Threading: [`build`] runs on the caller's thread and uses the global rayon pool.

use crate::align::{align_set, Reference};
use crate::blendshape::PcaOptions;
use crate::dataset::DatasetConfig;
use crate::fem::batch::{mesh_hash, run_random, RandomConfig};
use crate::fem::random::Intensity;
use crate::mesh::{self, ImportOptions};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Errors of the build.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The configuration is malformed.
    #[error("{path}: {message}")]
    Config {
        /// The config file.
        path: PathBuf,
        /// What is wrong (line and column where TOML says).
        message: String,
    },
    /// A setting or input is out of range.
    #[error("{0}")]
    Invalid(String),
    /// A stage failed.
    #[error("stage {stage}: {message}")]
    Stage {
        /// The stage.
        stage: &'static str,
        /// Its error.
        message: String,
    },
    /// This build of vrprops has no trainer.
    #[error(
        "this vrprops was built without the trainer (cargo feature `train`): build it with \
         `cargo build --release --features train`"
    )]
    NoTrainer,
}

fn io(path: &Path, e: impl std::fmt::Display) -> BuildError {
    BuildError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn stage_err(stage: &'static str) -> impl Fn(&dyn std::fmt::Display) -> BuildError {
    move |e| BuildError::Stage {
        stage,
        message: e.to_string(),
    }
}

/// Rigid (pose only) or soft (pose and shape).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// No blendshapes.
    Rigid,
    /// FEM-simulated deformations, PCA blendshapes.
    #[default]
    Soft,
}

/// How the alignment stage aligns the deformed samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AlignMethod {
    /// Kabsch on the shared vertex order (exact for FEM samples, which keep correspondence).
    #[default]
    Kabsch,
    /// The paper's ICP with the colour term `a*|x-x'| + b*|rgb-rgb'|` (no correspondence assumed).
    IcpColour,
}

/// `[import]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImportSection {
    /// Factor applied to every coordinate (0.001 for a scan in millimetres). Default 1.
    pub scale: f32,
    /// Move the bounding-box centre to the origin. Default true.
    pub recentre: bool,
    /// A base-colour texture for a mesh whose file names none. Default none.
    pub texture: Option<PathBuf>,
}

impl Default for ImportSection {
    fn default() -> Self {
        ImportSection {
            scale: 1.0,
            recentre: true,
            texture: None,
        }
    }
}

/// `[simulate]` settings (soft props).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulateSection {
    /// Deformed samples. Default 1000 (the paper: 1,000-7,000).
    pub count: usize,
    /// FEM grid cells along the longest side. Default 12.
    pub resolution: usize,
    /// Young's modulus, pascals. Default 3e4 (a foam sponge).
    pub young_pa: f64,
    /// Poisson's ratio. Default 0.3.
    pub poisson: f64,
    /// Force of a firm one-handed grip, newtons. Default 40.
    pub hand_force_n: f64,
    /// Cap on an imposed displacement, fraction of the bounding-box diagonal. Default 0.25.
    pub max_fraction: f64,
}

impl Default for SimulateSection {
    fn default() -> Self {
        SimulateSection {
            count: 1000,
            resolution: 12,
            young_pa: 3e4,
            poisson: 0.3,
            hand_force_n: Intensity::default().hand_force,
            max_fraction: Intensity::default().max_fraction,
        }
    }
}

/// `[align]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignSection {
    /// Method. Default kabsch.
    pub method: AlignMethod,
    /// ICP-colour: weight of the position term (per bounding-box diagonal). Default 1, as
    /// `vrprops align` ([`crate::align::IcpOptions`]).
    pub alpha: f64,
    /// ICP-colour: weight of the colour term (per RGB-cube diagonal). Default 2, as
    /// `vrprops align`.
    pub beta: f64,
}

impl Default for AlignSection {
    fn default() -> Self {
        AlignSection {
            method: AlignMethod::Kabsch,
            alpha: crate::align::IcpOptions::default().alpha,
            beta: crate::align::IcpOptions::default().beta,
        }
    }
}

/// `[blendshapes]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BlendshapesSection {
    /// Fraction of the variance the components keep. Default 0.9 (the paper).
    pub variance: f64,
    /// Cap on the components. Default 32.
    pub max_components: usize,
}

impl Default for BlendshapesSection {
    fn default() -> Self {
        let p = PcaOptions::default();
        BlendshapesSection {
            variance: p.variance,
            max_components: p.max_components,
        }
    }
}

/// `[train]` settings: the preset and the overrides a user needs most.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSection {
    /// Preset: tiny (seconds, tests), compact (the CPU default), paper (ResNet-34 at 384 px, for
    /// a GPU). Default compact.
    pub preset: String,
    /// Time limit, minutes (0: none; default: the preset's, 14 for compact).
    pub time_limit_min: Option<f64>,
    /// Most epochs (default: the preset's).
    pub epochs: Option<usize>,
    /// Training samples per epoch (default: the preset's).
    pub epoch_samples: Option<usize>,
    /// Fresh samples of another seed to measure the exported model on. Default 500.
    pub test_samples: usize,
}

impl Default for TrainSection {
    fn default() -> Self {
        TrainSection {
            preset: "compact".into(),
            time_limit_min: None,
            epochs: None,
            epoch_samples: None,
            test_samples: 500,
        }
    }
}

/// Every setting of `vrprops build` (`--config build.toml`; every key optional, defaults as
/// documented per field; `vrprops build --print-config` prints them all).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BuildConfig {
    /// Rigid or soft. Default soft.
    pub kind: Kind,
    /// The prop's name (default: the output folder's name without `.vrprop`).
    pub name: Option<String>,
    /// Seed of every random stage. Default 1.
    pub seed: u64,
    /// Import.
    pub import: ImportSection,
    /// FEM.
    pub simulate: SimulateSection,
    /// Alignment.
    pub align: AlignSection,
    /// PCA.
    pub blendshapes: BlendshapesSection,
    /// Synthetic images (the `vrprops dataset` settings; `input_size` follows the preset).
    pub dataset: DatasetConfig,
    /// Training.
    pub train: TrainSection,
    /// The tracker's depth fit, recorded in prop.json.
    pub track: crate::track::refine::TrackSettings,
}

impl Default for BuildConfig {
    fn default() -> Self {
        BuildConfig {
            kind: Kind::Soft,
            name: None,
            seed: 1,
            import: ImportSection::default(),
            simulate: SimulateSection::default(),
            align: AlignSection::default(),
            blendshapes: BlendshapesSection::default(),
            dataset: DatasetConfig::default(),
            train: TrainSection::default(),
            track: crate::track::refine::TrackSettings::default(),
        }
    }
}

impl BuildConfig {
    /// Reads a TOML file (every key optional; unknown keys are errors with their line).
    pub fn from_toml(path: &Path) -> Result<BuildConfig, BuildError> {
        let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
        toml::from_str(&text).map_err(|e| BuildError::Config {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// The whole configuration as TOML (the defaults when nothing was set).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }
}

/// What to build.
#[derive(Debug, Clone)]
pub struct BuildRequest {
    /// The scan (OBJ, PLY, glTF, GLB).
    pub mesh: PathBuf,
    /// The prop folder to write (`NAME.vrprop`).
    pub output: PathBuf,
    /// Work folder for the stages' outputs (default `NAME.build` beside the output).
    pub work: Option<PathBuf>,
    /// Settings.
    pub config: BuildConfig,
}

/// One progress report: the event of every long command ([`crate::progress::Event`]).
pub type BuildEvent = crate::progress::Event;

/// How one stage went.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageOutcome {
    /// The stage.
    pub stage: String,
    /// Skipped: its outputs were up to date.
    pub skipped: bool,
    /// Seconds spent (0 when skipped).
    pub seconds: f64,
    /// The hash of its parameters and inputs.
    pub hash: String,
}

/// What [`build`] did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BuildReport {
    /// The prop folder written.
    pub prop: PathBuf,
    /// The work folder.
    pub work: PathBuf,
    /// Every stage in order.
    pub stages: Vec<StageOutcome>,
}

/// A stage's record (`STAGE.stage.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StageRecord {
    stage: String,
    hash: String,
    seconds: f64,
    outputs: Vec<String>,
    summary: serde_json::Value,
}

/// The default work folder: `NAME.build` beside `NAME.vrprop`.
pub fn default_work_dir(output: &Path) -> PathBuf {
    let stem = output
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("prop");
    output.with_file_name(format!("{stem}.build"))
}

fn sha256_hex(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

fn json_bytes<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

struct Ctx<'a> {
    work: PathBuf,
    stages: Vec<StageOutcome>,
    progress: &'a mut dyn FnMut(&BuildEvent),
    /// (stage, weight) of the stages this build runs, for `overall`.
    weights: Vec<(&'static str, f64)>,
    /// Set when a stage ran: every later stage runs too.
    dirty: bool,
}

impl Ctx<'_> {
    fn overall(&self, stage: &str, fraction: f64) -> f64 {
        let total: f64 = self.weights.iter().map(|w| w.1).sum();
        let mut before = 0.0;
        for (s, w) in &self.weights {
            if *s == stage {
                return ((before + w * fraction.clamp(0.0, 1.0)) / total).clamp(0.0, 1.0);
            }
            before += w;
        }
        (before / total).clamp(0.0, 1.0)
    }

    fn report(&mut self, stage: &'static str, fraction: f64, eta_s: Option<f64>, message: String) {
        let e = BuildEvent::new(
            stage,
            fraction,
            self.overall(stage, fraction),
            eta_s,
            message,
        );
        (self.progress)(&e);
    }

    fn record_path(&self, stage: &str) -> PathBuf {
        self.work.join(format!("{stage}.stage.json"))
    }

    /// The record of a finished stage with this hash whose outputs all exist.
    fn finished(&self, stage: &str, hash: &str) -> Option<StageRecord> {
        let text = std::fs::read_to_string(self.record_path(stage)).ok()?;
        let r: StageRecord = serde_json::from_str(&text).ok()?;
        (r.hash == hash && r.outputs.iter().all(|o| self.work.join(o).exists())).then_some(r)
    }

    /// Runs `body` unless the stage is up to date; writes its record after it succeeded.
    fn stage(
        &mut self,
        stage: &'static str,
        hash: String,
        outputs: &[&str],
        body: impl FnOnce(&mut Self) -> Result<serde_json::Value, BuildError>,
    ) -> Result<String, BuildError> {
        if !self.dirty {
            if let Some(r) = self.finished(stage, &hash) {
                self.report(stage, 1.0, Some(0.0), "up to date".into());
                self.stages.push(StageOutcome {
                    stage: stage.into(),
                    skipped: true,
                    seconds: 0.0,
                    hash: r.hash.clone(),
                });
                return Ok(r.hash);
            }
        }
        self.dirty = true;
        // A stale record must not survive a failed rerun.
        let rp = self.record_path(stage);
        if rp.exists() {
            std::fs::remove_file(&rp).map_err(|e| io(&rp, e))?;
        }
        self.report(stage, 0.0, None, "starting".into());
        let t0 = Instant::now();
        let summary = body(self)?;
        let seconds = t0.elapsed().as_secs_f64();
        let rec = StageRecord {
            stage: stage.into(),
            hash: hash.clone(),
            seconds,
            outputs: outputs.iter().map(|s| s.to_string()).collect(),
            summary,
        };
        let bytes = serde_json::to_vec_pretty(&rec).map_err(|e| io(&rp, e))?;
        crate::fsio::write_atomic(&rp, &bytes).map_err(|e| io(&rp, e))?;
        self.report(stage, 1.0, Some(0.0), format!("done in {seconds:.1} s"));
        self.stages.push(StageOutcome {
            stage: stage.into(),
            skipped: false,
            seconds,
            hash: hash.clone(),
        });
        Ok(hash)
    }
}

/// The prop's name: the config's, else the output folder's stem.
pub fn prop_name(req: &BuildRequest) -> String {
    req.config.name.clone().unwrap_or_else(|| {
        req.output
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("prop")
            .to_string()
    })
}

#[cfg(feature = "train")]
fn load_mesh(path: &Path) -> Result<mesh::Mesh, BuildError> {
    mesh::load(path, &ImportOptions::default())
        .map(|i| i.mesh)
        .map_err(|e| stage_err("import")(&e))
}

/// Runs the build; `progress` receives every report (on the caller's thread).
pub fn build(
    req: &BuildRequest,
    progress: &mut dyn FnMut(&BuildEvent),
) -> Result<BuildReport, BuildError> {
    let cfg = &req.config;
    if req.output.extension().and_then(|e| e.to_str()) != Some("vrprop") {
        return Err(BuildError::Invalid(format!(
            "the output {} must be a folder named NAME.vrprop",
            req.output.display()
        )));
    }
    if cfg.kind == Kind::Soft && cfg.simulate.count < 2 {
        return Err(BuildError::Invalid(format!(
            "simulate.count = {}: a soft prop needs at least 2 deformed samples (the paper used 1,000-7,000)",
            cfg.simulate.count
        )));
    }
    preflight(cfg)?;
    let work = req
        .work
        .clone()
        .unwrap_or_else(|| default_work_dir(&req.output));
    std::fs::create_dir_all(&work).map_err(|e| io(&work, e))?;
    let soft = cfg.kind == Kind::Soft;
    let mut weights = vec![("import", 0.01)];
    if soft {
        weights.extend([("simulate", 0.15), ("align", 0.01), ("blendshapes", 0.02)]);
    } else {
        weights.push(("blendshapes", 0.001));
    }
    weights.extend([("train", 0.78), ("package", 0.03)]);
    let mut ctx = Ctx {
        work: work.clone(),
        stages: Vec::new(),
        progress,
        weights,
        dirty: false,
    };

    // import: always re-read the scan (seconds); its GLB bytes are the hash downstream.
    ctx.report(
        "import",
        0.0,
        None,
        format!("reading {}", req.mesh.display()),
    );
    let imported = mesh::load(
        &req.mesh,
        &ImportOptions {
            scale: cfg.import.scale,
            recentre: cfg.import.recentre,
            texture: cfg.import.texture.clone(),
        },
    )
    .map_err(|e| stage_err("import")(&e))?;
    for w in &imported.warnings {
        ctx.report("import", 0.5, None, format!("warning: {w}"));
    }
    let glb = mesh::write_glb_bytes(&imported.mesh).map_err(|e| stage_err("import")(&e))?;
    let import_hash = sha256_hex(&[b"import", &glb]);
    let mesh_path = work.join("mesh.glb");
    let import_hash = ctx.stage("import", import_hash, &["mesh.glb"], |_| {
        crate::fsio::write_atomic(&mesh_path, &glb).map_err(|e| io(&mesh_path, e))?;
        Ok(serde_json::json!({
            "source": req.mesh, "vertices": imported.mesh.positions.len(),
            "triangles": imported.mesh.triangles.len(), "warnings": imported.warnings,
        }))
    })?;
    let m = imported.mesh;
    check_size(&m, cfg.import.scale)?;

    // simulate, align, blendshapes (soft); a rigid prop's model is the mesh.
    let model_path = work.join("model.glb");
    let model_hash = if soft {
        let rc = RandomConfig {
            count: cfg.simulate.count,
            seed: cfg.seed,
            resolution: cfg.simulate.resolution,
            material: crate::fem::Material {
                young: cfg.simulate.young_pa,
                poisson: cfg.simulate.poisson,
            },
            intensity: Intensity {
                hand_force: cfg.simulate.hand_force_n,
                max_fraction: cfg.simulate.max_fraction,
            },
            solver: crate::fem::SolveOptions::random_batch(),
            positions: m.positions.len(),
            mesh_hash: mesh_hash(&m),
        };
        let h = sha256_hex(&[b"simulate", import_hash.as_bytes(), &json_bytes(&rc)]);
        let def_path = work.join("deformations.npy");
        let sim_hash = ctx.stage(
            "simulate",
            h,
            &["deformations.npy", "simulate.json"],
            |ctx| {
                let t0 = Instant::now();
                let (tx, rx) = std::sync::mpsc::channel::<(usize, usize)>();
                let (mr, rcr, dp) = (&m, &rc, &def_path);
                let report = std::thread::scope(|s| {
                    let h = s.spawn(move || {
                        run_random(mr, rcr, dp, true, &|d, t| {
                            let _ = tx.send((d, t));
                        })
                    });
                    // Reports on this thread: the callback of run_random runs on rayon's.
                    let mut last = Instant::now();
                    loop {
                        match rx.recv_timeout(std::time::Duration::from_millis(200)) {
                            Ok((d, t)) if last.elapsed().as_millis() > 200 || d == t => {
                                last = Instant::now();
                                let f = d as f64 / t.max(1) as f64;
                                let el = t0.elapsed().as_secs_f64();
                                let eta = (f > 0.0).then(|| el / f - el);
                                ctx.report("simulate", f, eta, format!("{d}/{t} samples"));
                            }
                            Ok(_) => {}
                            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                                if h.is_finished() {
                                    break;
                                }
                            }
                            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                        }
                    }
                    h.join().map_err(|_| BuildError::Stage {
                        stage: "simulate",
                        message: "the FEM thread panicked".into(),
                    })
                })?
                .map_err(|e| stage_err("simulate")(&e))?;
                let json = serde_json::to_vec_pretty(&report).map_err(|e| io(&work, e))?;
                let jp = work.join("simulate.json");
                crate::fsio::write_atomic(&jp, &json).map_err(|e| io(&jp, e))?;
                Ok(serde_json::json!({
                    "samples": rc.count, "failed_draws": report.failed,
                    "samples_per_second": report.samples_per_second,
                }))
            },
        )?;
        let aligned_path = work.join("aligned.npy");
        let h = sha256_hex(&[b"align", sim_hash.as_bytes(), &json_bytes(&cfg.align)]);
        let align_hash = ctx.stage("align", h, &["aligned.npy"], |ctx| {
            let a = crate::npy::read(&def_path).map_err(|e| stage_err("align")(&e))?;
            let v = m.positions.len();
            let rest: Vec<nalgebra::Vector3<f64>> = m.positions.iter().map(|p| p.cast()).collect();
            let (aligned, rms) = match cfg.align.method {
                AlignMethod::Kabsch => align_set(&a.data, v, &rest, Reference::Rest)
                    .map_err(|e| stage_err("align")(&e))?,
                AlignMethod::IcpColour => {
                    let opts = crate::align::IcpOptions {
                        alpha: cfg.align.alpha,
                        beta: cfg.align.beta,
                        ..crate::align::IcpOptions::default()
                    };
                    crate::align::icp_set(
                        &a.data,
                        v,
                        &crate::align::Cloud::from_mesh(&m),
                        &opts,
                        &mut |d, t| {
                            ctx.report("align", d as f64 / t as f64, None, format!("{d}/{t}"))
                        },
                    )
                    .map_err(|e| stage_err("align")(&e))?
                }
            };
            crate::npy::write(&aligned_path, &a.shape, &aligned)
                .map_err(|e| stage_err("align")(&e))?;
            let mean_rms = rms.iter().sum::<f64>() / rms.len().max(1) as f64;
            Ok(serde_json::json!({"method": cfg.align.method, "mean_rms_m": mean_rms}))
        })?;
        let h = sha256_hex(&[
            b"blendshapes",
            align_hash.as_bytes(),
            &json_bytes(&cfg.blendshapes),
            &cfg.seed.to_le_bytes(),
        ]);
        ctx.stage(
            "blendshapes",
            h,
            &["model.glb", "blendshapes.json"],
            |_| {
                let a = crate::npy::read(&aligned_path).map_err(|e| stage_err("blendshapes")(&e))?;
                let opts = PcaOptions {
                    variance: cfg.blendshapes.variance,
                    max_components: cfg.blendshapes.max_components,
                    seed: cfg.seed,
                    ..PcaOptions::default()
                };
                let (model, report) =
                    crate::blendshape::run_stage(&m, &a.data, &a.shape, &opts)
                        .map_err(|e| stage_err("blendshapes")(&e))?;
                mesh::save(&model, &model_path).map_err(|e| stage_err("blendshapes")(&e))?;
                let jp = work.join("blendshapes.json");
                let bytes = serde_json::to_vec_pretty(&report).map_err(|e| io(&jp, e))?;
                crate::fsio::write_atomic(&jp, &bytes).map_err(|e| io(&jp, e))?;
                Ok(serde_json::json!({"components": report.components, "variance_kept": report.variance_kept}))
            },
        )?
    } else {
        let h = sha256_hex(&[b"rigid-model", import_hash.as_bytes()]);
        ctx.stage("blendshapes", h, &["model.glb"], |_| {
            crate::fsio::write_atomic(&model_path, &glb).map_err(|e| io(&model_path, e))?;
            Ok(serde_json::json!({"components": 0, "rigid": true}))
        })?
    };

    // train
    let mut dc = cfg.dataset.clone();
    let train_dir = work.join("train");
    let train_hash = train_stage(&mut ctx, cfg, &model_path, &model_hash, &mut dc, &train_dir)?;

    // package
    let name = prop_name(req);
    let track = serde_json::to_string(&cfg.track).unwrap_or_default();
    let h = sha256_hex(&[
        b"package",
        train_hash.as_bytes(),
        name.as_bytes(),
        track.as_bytes(),
    ]);
    let out = req.output.clone();
    // The package record lives in the work folder but its output is the prop folder: check it.
    if !out.join("prop.json").exists() {
        ctx.dirty = true;
    }
    ctx.stage("package", h, &[], |_| {
        let m = crate::prop::package(&model_path, &train_dir, &dc, &name, &out, &cfg.track)
            .map_err(|e| stage_err("package")(&e))?;
        // The package must load as the tracker will load it.
        crate::prop::load(&out).map_err(|e| stage_err("package")(&e))?;
        Ok(serde_json::json!({"prop": out, "components": m.layout.components, "metrics": m.metrics}))
    })?;
    let report = BuildReport {
        prop: req.output.clone(),
        work,
        stages: ctx.stages,
    };
    (ctx.progress)(&BuildEvent::new(
        "build",
        1.0,
        1.0,
        Some(0.0),
        format!("wrote {}", req.output.display()),
    ));
    Ok(report)
}

/// What can be checked before any stage runs (so a mistake costs seconds, not the FEM): the
/// trainer is compiled in and the preset exists.
fn preflight(cfg: &BuildConfig) -> Result<(), BuildError> {
    #[cfg(feature = "train")]
    {
        crate::train::TrainConfig::preset(&cfg.train.preset).map_err(|e| {
            BuildError::Invalid(format!("[train] preset = \"{}\": {e}", cfg.train.preset))
        })?;
        Ok(())
    }
    #[cfg(not(feature = "train"))]
    {
        let _ = cfg;
        Err(BuildError::NoTrainer)
    }
}

/// Props are held in a hand: the imported mesh's largest side must be 2 cm to 1 m.
pub const HAND_SIZE_M: std::ops::RangeInclusive<f32> = 0.02..=1.0;

/// Refuses a mesh far outside hand size (a scan in millimetres or centimetres, read as metres)
/// before the FEM runs, with its measured size and the `[import] scale` that would fix it.
/// `scale` is the one the import applied.
pub fn check_size(m: &mesh::Mesh, scale: f32) -> Result<(), BuildError> {
    let (mut lo, mut hi) = (
        crate::math::Vec3::repeat(f32::INFINITY),
        crate::math::Vec3::repeat(f32::NEG_INFINITY),
    );
    for p in &m.positions {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let side = (hi - lo).max();
    if HAND_SIZE_M.contains(&side) {
        return Ok(());
    }
    let size = format!(
        "the mesh measures {:.3} x {:.3} x {:.3} (after [import] scale = {scale}), read as metres",
        hi.x - lo.x,
        hi.y - lo.y,
        hi.z - lo.z
    );
    if !side.is_finite() || side <= 0.0 {
        return Err(BuildError::Invalid(format!(
            "{size}: it has no extent; check the file"
        )));
    }
    // The unit conversions that bring it to hand size, then a scale to 10 cm.
    let fits: Vec<String> = [
        ("millimetres", 0.001f32),
        ("centimetres", 0.01),
        ("inches", 0.0254),
    ]
    .iter()
    .filter(|(_, f)| HAND_SIZE_M.contains(&(side * f)))
    .map(|(u, f)| {
        format!(
            "in {u}, set [import] scale = {} ({:.3} m)",
            scale * f,
            side * f
        )
    })
    .collect();
    let to_10cm = scale * 0.1 / side;
    let advice = if fits.is_empty() {
        format!("set [import] scale = {to_10cm:.4} for a 10 cm prop")
    } else {
        format!(
            "if the scan is {}; or set [import] scale = {to_10cm:.4} for a 10 cm prop",
            fits.join("; if ")
        )
    };
    Err(BuildError::Invalid(format!(
        "{size}: a prop's largest side must be {} to {} m; {advice} (in build.toml, or the \
         Unity window's units)",
        HAND_SIZE_M.start(),
        HAND_SIZE_M.end()
    )))
}

#[cfg(not(feature = "train"))]
fn train_stage(
    _ctx: &mut Ctx,
    _cfg: &BuildConfig,
    _model: &Path,
    _model_hash: &str,
    _dc: &mut DatasetConfig,
    _dir: &Path,
) -> Result<String, BuildError> {
    Err(BuildError::NoTrainer)
}

#[cfg(feature = "train")]
fn train_stage(
    ctx: &mut Ctx,
    cfg: &BuildConfig,
    model: &Path,
    model_hash: &str,
    dc: &mut DatasetConfig,
    dir: &Path,
) -> Result<String, BuildError> {
    use crate::train::{self, Data, TrainConfig};
    let err = stage_err("train");
    let mut tc = TrainConfig::preset(&cfg.train.preset).map_err(|e| err(&e))?;
    tc.seed = cfg.seed;
    if let Some(t) = cfg.train.time_limit_min {
        tc.time_limit_s = (t > 0.0).then_some(t * 60.0);
    }
    if let Some(e) = cfg.train.epochs {
        tc.epochs = e;
    }
    if let Some(e) = cfg.train.epoch_samples {
        tc.epoch_samples = e;
    }
    dc.input_size = tc.net.input_size as u32;
    let h = sha256_hex(&[
        b"train",
        model_hash.as_bytes(),
        &json_bytes(&tc),
        &json_bytes(dc),
        &(cfg.train.test_samples as u64).to_le_bytes(),
    ]);
    let dc_final = dc.clone();
    let started = dir.join("started.json");
    ctx.stage(
        "train",
        h.clone(),
        &["train/model.onnx", "train/train.json"],
        |ctx| {
            // Resume a run started with the same hash; anything else starts afresh.
            let resume = std::fs::read_to_string(&started)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .is_some_and(|v| v["hash"] == h.as_str())
                && dir.join("checkpoint").exists();
            if !resume && dir.exists() {
                std::fs::remove_dir_all(dir).map_err(|e| io(dir, e))?;
            }
            std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
            let stamp = serde_json::to_vec(&serde_json::json!({"hash": h})).unwrap_or_default();
            crate::fsio::write_atomic(&started, &stamp).map_err(|e| io(&started, e))?;
            let m = load_mesh(model)?;
            let g = crate::dataset::Generator::new(&m, &dc_final, cfg.seed).map_err(|e| err(&e))?;
            let test_gen = crate::track::eval::test_generator(&m, &dc_final, &g, cfg.seed)
                .map_err(|e| err(&e))?;
            if resume {
                ctx.report(
                    "train",
                    0.0,
                    None,
                    "resuming from the last checkpoint".into(),
                );
            }
            let t0 = Instant::now();
            let epochs = tc.epochs.max(1);
            let limit = tc.time_limit_s;
            let mut last = Instant::now();
            let report = train::train(
                &tc,
                Data::Online(std::sync::Arc::new(g)),
                dir,
                resume,
                None,
                &mut |p| match p {
                    train::Progress::Step {
                        epoch,
                        step,
                        steps,
                        loss,
                    } => {
                        if last.elapsed().as_millis() < 500 && step != steps {
                            return;
                        }
                        last = Instant::now();
                        let by_epoch = ((epoch - 1) as f64 + step as f64 / steps.max(1) as f64)
                            / epochs as f64;
                        let el = t0.elapsed().as_secs_f64();
                        let f = match limit {
                            Some(l) => by_epoch.max(el / l),
                            None => by_epoch,
                        };
                        let eta = (f > 0.0).then(|| el / f - el);
                        ctx.report(
                            "train",
                            f.min(0.99),
                            eta,
                            format!("epoch {epoch}, step {step}/{steps}, loss {loss:.4}"),
                        );
                    }
                    train::Progress::Epoch(m) => {
                        ctx.report(
                            "train",
                            (m.epoch as f64 / epochs as f64).min(0.99),
                            None,
                            format!(
                                "epoch {}: val MSE/param {:.4}, rotation median {:.1} deg",
                                m.epoch, m.mse_per_param, m.rotation_median_deg
                            ),
                        );
                    }
                },
            )
            .map_err(|e| err(&e))?;
            let mut summary = serde_json::json!({
                "best_epoch": report.best_epoch, "stopped": report.stopped,
                "epochs": report.history.len(),
            });
            if cfg.train.test_samples > 0 {
                ctx.report(
                    "train",
                    0.99,
                    None,
                    "measuring the model on fresh samples".into(),
                );
                let tm = crate::track::eval::measure_run(
                    dir,
                    &report.layout,
                    &test_gen,
                    cfg.train.test_samples,
                    Some(&crate::track::refine::RefineOptions::default()),
                )
                .map_err(|e| err(&e))?;
                summary["test"] = serde_json::to_value(&tm).unwrap_or_default();
            }
            Ok(summary)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_config_key_has_a_default_and_round_trips() {
        let d = BuildConfig::default();
        let text = d.to_toml();
        let back: BuildConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, d);
        let empty: BuildConfig = toml::from_str("").unwrap();
        assert_eq!(empty, d);
        let partial: BuildConfig =
            toml::from_str("kind = \"rigid\"\n[simulate]\ncount = 50\n").unwrap();
        assert_eq!(partial.kind, Kind::Rigid);
        assert_eq!(partial.simulate.count, 50);
        assert_eq!(partial.simulate.young_pa, 3e4);
    }

    #[test]
    fn unknown_keys_are_errors_with_their_place() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("build.toml");
        std::fs::write(&p, "[simulate]\ncuont = 3\n").unwrap();
        let e = BuildConfig::from_toml(&p).unwrap_err().to_string();
        assert!(e.contains("cuont") && e.contains("line 2"), "{e}");
    }

    #[test]
    fn hashes_depend_on_every_part() {
        let a = sha256_hex(&[b"ab", b"c"]);
        assert_eq!(a.len(), 64);
        assert_ne!(a, sha256_hex(&[b"a", b"bc"]));
        assert_eq!(a, sha256_hex(&[b"ab", b"c"]));
    }

    #[test]
    fn work_dir_sits_beside_the_prop() {
        assert_eq!(
            default_work_dir(Path::new("/x/sponge.vrprop")),
            PathBuf::from("/x/sponge.build")
        );
    }
}
