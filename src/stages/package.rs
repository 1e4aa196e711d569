//! The package stage: the shape model and the trained network as a prop folder `NAME.vrprop/`
//! (prop.json, model.glb, model.onnx), what the tracker, the C API and Unity load; checked by
//! loading it as they will.

use super::{stage_err, StageError};
use crate::dataset::DatasetConfig;
use crate::prop::{PropManifest, TrackSettings};
use std::path::Path;

/// Packages `model` and the training run `run_dir` (trained with `dataset`) as `output`, with
/// the tracker settings `track` recorded in prop.json, then loads it back.
pub fn run(
    model: &Path,
    run_dir: &Path,
    dataset: &DatasetConfig,
    name: &str,
    output: &Path,
    track: &TrackSettings,
) -> Result<PropManifest, StageError> {
    let err = stage_err("package");
    let m =
        crate::prop::package(model, run_dir, dataset, name, output, track).map_err(|e| err(&e))?;
    crate::prop::load(output).map_err(|e| err(&e))?;
    Ok(m)
}

/// The name of a prop written to `output`: its folder's stem (`sponge` for `sponge.vrprop`).
pub fn name_of(output: &Path) -> String {
    output
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("prop")
        .to_string()
}
