//! `vrprops build`: the stages chained, from a scanned mesh to a prop package in one resumable
//! command. Each stage is its module's `run` with its `Settings` (the `[section]` of
//! `build.toml`), exactly as its subcommand calls it.
//!
//! | stage | output (work dir) | skipped for |
//! |---|---|---|
//! | `import` | `mesh.glb` (the scan in metres, recentred) | |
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

use super::{align, blendshapes, import, io, package, simulate, train, Event, StageError};
use crate::dataset::DatasetConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Rigid (pose only) or soft (pose and shape).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// No blendshapes.
    Rigid,
    /// FEM-simulated deformations, PCA blendshapes.
    #[default]
    Soft,
}

/// Every setting of `vrprops build` (`--config build.toml`; every key optional, defaults as
/// documented per field; `vrprops build --print-config` prints them all). Each section is its
/// stage's `Settings`, the type its subcommand's flags fill.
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
    pub import: import::Settings,
    /// FEM.
    pub simulate: simulate::Settings,
    /// Alignment.
    pub align: align::Settings,
    /// PCA.
    pub blendshapes: blendshapes::Settings,
    /// Synthetic images (the `vrprops dataset` settings; `input_size` follows the preset).
    pub dataset: DatasetConfig,
    /// Training.
    pub train: train::Settings,
    /// The tracker's depth fit, recorded in prop.json.
    pub track: crate::prop::TrackSettings,
}

impl Default for BuildConfig {
    fn default() -> Self {
        BuildConfig {
            kind: Kind::Soft,
            name: None,
            seed: 1,
            import: import::Settings::default(),
            simulate: simulate::Settings::default(),
            align: align::Settings::default(),
            blendshapes: blendshapes::Settings::default(),
            dataset: DatasetConfig::default(),
            train: train::Settings::default(),
            track: crate::prop::TrackSettings::default(),
        }
    }
}

impl BuildConfig {
    /// Reads a TOML file (every key optional; unknown keys are errors with their line).
    pub fn from_toml(path: &Path) -> Result<BuildConfig, StageError> {
        super::read_toml(path)
    }

    /// Parses TOML text (`path` names it in messages).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<BuildConfig, StageError> {
        super::parse_toml(text, path)
    }

    /// The whole configuration as TOML (the defaults when nothing was set).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Everything that can be checked before any stage runs, so a mistake costs seconds, not
    /// the FEM: the trainer is compiled in, the preset and the tracker settings are valid, a
    /// soft prop has samples to analyse. (The mesh's size is checked once it is read.)
    pub fn validate(&self) -> Result<(), StageError> {
        if self.kind == Kind::Soft && self.simulate.count < 2 {
            return Err(StageError::Invalid(format!(
                "[simulate] count = {}: a soft prop needs at least 2 deformed samples (the \
                 paper used 1,000-7,000)",
                self.simulate.count
            )));
        }
        if !(self.import.scale.is_finite() && self.import.scale > 0.0) {
            return Err(StageError::Invalid(format!(
                "[import] scale = {}: metres per mesh unit must be a positive number (0.001 for \
                 millimetres)",
                self.import.scale
            )));
        }
        self.track
            .validate()
            .map_err(|e| StageError::Invalid(format!("[track]: {e}")))?;
        #[cfg(feature = "train")]
        {
            train::config(&self.train, &train::Overrides::default(), self.seed)?;
            Ok(())
        }
        #[cfg(not(feature = "train"))]
        Err(StageError::NoTrainer)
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
    output.with_file_name(format!("{}.build", package::name_of(output)))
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

fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or_default()
}

struct Ctx<'a> {
    work: PathBuf,
    stages: Vec<StageOutcome>,
    progress: &'a mut dyn FnMut(&Event),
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

    /// Passes a stage's own event on with `overall` over the whole build.
    fn forward(&mut self, e: &Event) {
        let mut e = e.clone();
        e.overall = self.overall(e.stage, e.fraction);
        (self.progress)(&e);
    }

    fn report(&mut self, stage: &'static str, fraction: f64, eta_s: Option<f64>, message: String) {
        self.forward(&Event::new(stage, fraction, fraction, eta_s, message));
    }

    fn record_path(&self, stage: &str) -> PathBuf {
        self.work.join(format!("{stage}.stage.json"))
    }

    /// The record of a finished stage with this hash whose outputs all exist.
    fn finished(&self, stage: &str, hash: &str) -> Option<StageRecord> {
        let text = crate::fsio::read_to_string_limited(&self.record_path(stage), 1 << 24).ok()?;
        let r: StageRecord = serde_json::from_str(&text).ok()?;
        (r.hash == hash && r.outputs.iter().all(|o| self.work.join(o).exists())).then_some(r)
    }

    /// Runs `body` unless the stage is up to date; writes its record after it succeeded.
    fn stage(
        &mut self,
        stage: &'static str,
        hash: String,
        outputs: &[&str],
        body: impl FnOnce(&mut Self) -> Result<serde_json::Value, StageError>,
    ) -> Result<String, StageError> {
        if !self.dirty {
            if let Some(r) = self.finished(stage, &hash) {
                self.forward(&Event::new(stage, 1.0, 1.0, Some(0.0), "up to date".into()).logged());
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
        super::write_json(&rp, &rec)?;
        let done = Event::new(
            stage,
            1.0,
            1.0,
            Some(0.0),
            format!("done in {seconds:.1} s"),
        );
        self.forward(&done.logged());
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
    req.config
        .name
        .clone()
        .unwrap_or_else(|| package::name_of(&req.output))
}

/// Runs the build; `progress` receives every report (on the caller's thread).
pub fn build(
    req: &BuildRequest,
    progress: &mut dyn FnMut(&Event),
) -> Result<BuildReport, StageError> {
    let cfg = &req.config;
    if req.output.extension().and_then(|e| e.to_str()) != Some("vrprop") {
        return Err(StageError::Invalid(format!(
            "the output {} must be a folder named NAME.vrprop",
            req.output.display()
        )));
    }
    cfg.validate()?;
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
    let (m, glb, import_hash) = import_stage(&mut ctx, req)?;
    let model_path = work.join("model.glb");
    let model_hash = if soft {
        shape_stages(&mut ctx, cfg, &m, &import_hash)?
    } else {
        let h = sha256_hex(&[b"rigid-model", import_hash.as_bytes()]);
        ctx.stage("blendshapes", h, &["model.glb"], |_| {
            crate::fsio::write_atomic(&model_path, &glb).map_err(|e| io(&model_path, e))?;
            Ok(serde_json::json!({"components": 0, "rigid": true}))
        })?
    };
    let mut dc = cfg.dataset.clone();
    let train_dir = work.join("train");
    let train_hash = train_stage(&mut ctx, cfg, &model_path, &model_hash, &mut dc, &train_dir)?;
    package_stage(&mut ctx, req, &model_path, &train_dir, &dc, &train_hash)?;
    let report = BuildReport {
        prop: req.output.clone(),
        work,
        stages: ctx.stages,
    };
    (ctx.progress)(&Event::new(
        "build",
        1.0,
        1.0,
        Some(0.0),
        format!("wrote {}", req.output.display()),
    ));
    Ok(report)
}

/// Import: the scan is always re-read (seconds); its GLB bytes are the hash downstream.
fn import_stage(
    ctx: &mut Ctx,
    req: &BuildRequest,
) -> Result<(crate::mesh::Mesh, Vec<u8>, String), StageError> {
    ctx.report(
        "import",
        0.0,
        None,
        format!("reading {}", req.mesh.display()),
    );
    let imported = import::read(&req.mesh, &req.config.import)?;
    for w in &imported.report.warnings {
        ctx.report("import", 0.5, None, format!("warning: {w}"));
    }
    let hash = sha256_hex(&[b"import", &imported.glb]);
    let mesh_path = ctx.work.join("mesh.glb");
    let (glb, report) = (&imported.glb, &imported.report);
    let hash = ctx.stage("import", hash, &["mesh.glb"], |_| {
        crate::fsio::write_atomic(&mesh_path, glb).map_err(|e| io(&mesh_path, e))?;
        Ok(to_json(report))
    })?;
    Ok((imported.mesh, imported.glb, hash))
}

/// Simulate, align and blendshapes of a soft prop; returns the blendshapes' hash.
fn shape_stages(
    ctx: &mut Ctx,
    cfg: &BuildConfig,
    m: &crate::mesh::Mesh,
    import_hash: &str,
) -> Result<String, StageError> {
    let work = ctx.work.clone();
    let def_path = work.join("deformations.npy");
    let rc = cfg.simulate.random_config(m, cfg.seed);
    let h = sha256_hex(&[b"simulate", import_hash.as_bytes(), &json_bytes(&rc)]);
    let sim_hash = ctx.stage(
        "simulate",
        h,
        &["deformations.npy", "simulate.json"],
        |ctx| {
            let r = simulate::run(m, &cfg.simulate, cfg.seed, &def_path, true, &mut |e| {
                ctx.forward(e)
            })?;
            Ok(serde_json::json!({
                "samples": r.config.count, "failed_draws": r.failed,
                "samples_per_second": r.samples_per_second,
            }))
        },
    )?;
    let aligned_path = work.join("aligned.npy");
    let h = sha256_hex(&[b"align", sim_hash.as_bytes(), &json_bytes(&cfg.align)]);
    let align_hash = ctx.stage("align", h, &["aligned.npy"], |ctx| {
        let r = align::run(m, &def_path, &aligned_path, &cfg.align, &mut |e| {
            ctx.forward(e)
        })?;
        Ok(to_json(&r))
    })?;
    let h = sha256_hex(&[
        b"blendshapes",
        align_hash.as_bytes(),
        &json_bytes(&cfg.blendshapes),
        &cfg.seed.to_le_bytes(),
    ]);
    let model_path = work.join("model.glb");
    ctx.stage("blendshapes", h, &["model.glb", "blendshapes.json"], |_| {
        let r = blendshapes::run(m, &aligned_path, &model_path, &cfg.blendshapes, cfg.seed)?;
        Ok(serde_json::json!({"components": r.components, "variance_kept": r.variance_kept}))
    })
}

#[cfg(not(feature = "train"))]
fn train_stage(
    _ctx: &mut Ctx,
    _cfg: &BuildConfig,
    _model: &Path,
    _model_hash: &str,
    _dc: &mut DatasetConfig,
    _dir: &Path,
) -> Result<String, StageError> {
    Err(StageError::NoTrainer)
}

/// Training on samples rendered online from the model; resumes a run started with the same
/// hash (`train/started.json`), starts afresh otherwise. Sets `dc.input_size` to the network's.
#[cfg(feature = "train")]
fn train_stage(
    ctx: &mut Ctx,
    cfg: &BuildConfig,
    model: &Path,
    model_hash: &str,
    dc: &mut DatasetConfig,
    dir: &Path,
) -> Result<String, StageError> {
    let tc = train::config(&cfg.train, &train::Overrides::default(), cfg.seed)?;
    dc.input_size = tc.net.input_size as u32;
    let h = sha256_hex(&[
        b"train",
        model_hash.as_bytes(),
        &json_bytes(&tc),
        &json_bytes(dc),
        &(cfg.train.test_samples as u64).to_le_bytes(),
    ]);
    let input = train::Input::Online {
        model: model.to_path_buf(),
        dataset: Box::new(dc.clone()),
    };
    let started = dir.join("started.json");
    ctx.stage(
        "train",
        h.clone(),
        &["train/model.onnx", "train/train.json"],
        |ctx| {
            let resume = crate::fsio::read_to_string_limited(&started, 1 << 16)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .is_some_and(|v| v["hash"] == h.as_str())
                && dir.join("checkpoint").exists();
            if !resume && dir.exists() {
                std::fs::remove_dir_all(dir).map_err(|e| io(dir, e))?;
            }
            std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
            super::write_json(&started, &serde_json::json!({"hash": h}))?;
            let job = train::Job {
                config: tc,
                test_samples: cfg.train.test_samples,
                depth_fit: true,
                resume,
                init: None,
                device: cfg.train.device,
            };
            let r = train::run(&input, dir, &job, &mut |e| ctx.forward(e))?;
            Ok(to_json(&r))
        },
    )
}

/// Package, checked by loading it. Its record lives in the work folder but its output is the
/// prop folder: one that does not load (missing, half-written, edited) reruns it.
fn package_stage(
    ctx: &mut Ctx,
    req: &BuildRequest,
    model: &Path,
    train_dir: &Path,
    dc: &DatasetConfig,
    train_hash: &str,
) -> Result<(), StageError> {
    let cfg = &req.config;
    let name = prop_name(req);
    let track = serde_json::to_string(&cfg.track).unwrap_or_default();
    let h = sha256_hex(&[
        b"package",
        train_hash.as_bytes(),
        name.as_bytes(),
        track.as_bytes(),
    ]);
    let out = req.output.clone();
    if crate::prop::load(&out).is_err() {
        ctx.dirty = true;
    }
    ctx.stage("package", h, &[], |_| {
        let m = package::run(model, train_dir, dc, &name, &out, &cfg.track)?;
        Ok(serde_json::json!({"prop": out, "components": m.layout.components, "metrics": m.metrics}))
    })?;
    Ok(())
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
