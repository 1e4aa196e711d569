//! `vrprops demo`, the main job on the built-in object: the soft sponge built by the stage
//! chain (compact preset, time-limited training), then evaluated on fresh synthetic data in
//! each scene, with `report.html` and its images.

use super::{evaluate, EvalOptions, EvalReport, ReportError};
use crate::capture::scene::Scene;
use crate::capture::synthetic::Away;
use crate::stages::{BuildConfig, BuildReport, BuildRequest, Event, Kind};
use std::path::PathBuf;

/// What the demo does.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Output folder: the prop `sponge.vrprop`, its work folder, `report.html`.
    pub output: PathBuf,
    /// Build settings (kind, name and the time limit are set from this demo).
    pub config: BuildConfig,
    /// Training time limit, minutes.
    pub minutes: f64,
    /// Frames of each tracked sequence.
    pub frames: u64,
    /// Scenes of the tracked sequences; the first is the headline.
    pub scenes: Vec<Scene>,
    /// Take the prop out of view for a while.
    pub away: Option<Away>,
}

/// Builds (or reuses) the sponge and evaluates it: `build_progress` gets the build's events,
/// `eval_progress` the evaluation's (stage, fraction), both on this thread.
pub fn run(
    opt: &DemoOptions,
    build_progress: &mut dyn FnMut(&Event),
    eval_progress: &mut dyn FnMut(&str, f64),
) -> Result<(BuildReport, EvalReport), ReportError> {
    let failed =
        |what: &str, e: &dyn std::fmt::Display| ReportError::Failed(format!("{what}: {e}"));
    std::fs::create_dir_all(&opt.output).map_err(|e| super::io(&opt.output, e))?;
    let mesh_path = opt.output.join("sponge.glb");
    crate::mesh::save(&crate::mesh::demo::DemoObject::Sponge.mesh(), &mesh_path)
        .map_err(|e| failed("the demo object", &e))?;
    let mut cfg = opt.config.clone();
    cfg.kind = Kind::Soft;
    cfg.train.time_limit_min = Some(opt.minutes);
    cfg.name = Some("sponge".into());
    let req = BuildRequest {
        mesh: mesh_path,
        output: opt.output.join("sponge.vrprop"),
        work: None,
        config: cfg,
    };
    let built = crate::stages::build(&req, build_progress).map_err(|e| failed("build", &e))?;
    let prop = crate::prop::load(&built.prop).map_err(|e| failed("the prop", &e))?;
    // `vrprops eval`'s defaults, with the report's images and the demo's sequences.
    let eval = EvalOptions {
        frames: opt.frames,
        images: 6,
        scenes: opt.scenes.clone(),
        away: opt.away,
        deformations: Some(built.work.join("simulate.json")).filter(|p| p.is_file()),
        ..EvalOptions::default()
    };
    let report = evaluate(std::sync::Arc::new(prop), &eval, &opt.output, eval_progress)?;
    Ok((built, report))
}
