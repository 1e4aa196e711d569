//! The dataset stage: a synthetic D435 training set rendered from the shape model (random pose
//! and shape, domain randomisation, the run time's preprocessing). Its settings are
//! [`DatasetConfig`] (`[dataset]` of `build.toml`, or `vrprops dataset --config`); `vrprops
//! build` renders the same samples online instead of writing them.

use super::{stage_err, Event, Progress, StageError};
use crate::dataset::{preview_sheet, write_dataset, DatasetConfig, Generator, Shard, WriteReport};
use crate::mesh::Mesh;
use std::path::Path;
use std::time::Instant;

/// What to write besides the settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Job {
    /// Samples in the whole dataset.
    pub count: u64,
    /// Seed: the same seed gives the same bytes.
    pub seed: u64,
    /// Make only part `i` of `N`, to be joined by [`crate::dataset::merge`].
    pub shard: Option<Shard>,
    /// Finish an interrupted run in the same directory.
    pub resume: bool,
    /// Also write `preview.png`: this many raw frames beside their network inputs (at most 64).
    pub preview: Option<u64>,
}

/// Renders the dataset of `model` into `output` (meta.json, images.npy, labels.npy, poses.npy).
pub fn run(
    model: &Mesh,
    output: &Path,
    config: &DatasetConfig,
    job: &Job,
    progress: Progress,
) -> Result<(WriteReport, Vec<String>), StageError> {
    let err = stage_err("dataset");
    let g = Generator::new(model, config, job.seed).map_err(|e| err(&e))?;
    let t0 = Instant::now();
    let sink = std::cell::RefCell::new(progress);
    let report = write_dataset(&g, job.count, output, job.shard, job.resume, &|d, t| {
        if let Ok(mut p) = sink.try_borrow_mut() {
            p(&Event::count("dataset", d, t, t0.elapsed().as_secs_f64()));
        }
    })
    .map_err(|e| err(&e))?;
    if let Some(k) = job.preview {
        let sheet = preview_sheet(&g, k.min(64), 160).map_err(|e| err(&e))?;
        let path = output.join("preview.png");
        crate::fsio::write_png(&path, &sheet.into()).map_err(|e| super::io(&path, e))?;
    }
    Ok((report, g.parameter_names().to_vec()))
}
