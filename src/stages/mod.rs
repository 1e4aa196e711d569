//! The offline stages, each written once: a typed `Settings` (serde for `build.toml`, clap for
//! the stage's subcommand, one `Default`), a `run` function and a serialisable report. The stage
//! subcommands (`vrprops import`, `simulate`, `align`, `blendshapes`, `dataset`, `train`,
//! `package`) and `vrprops build` ([`chain`]) call the same functions with the same defaults,
//! so `vrprops simulate --help` and `vrprops build --print-config` show one value.
//!
//! | stage | module | reads | writes |
//! |---|---|---|---|
//! | import | [`import`] | a scan (OBJ, PLY, glTF, GLB) | `mesh.glb` (metres, recentred) |
//! | simulate | [`simulate`] | `mesh.glb` | `deformations.npy` `[K, V, 3]` + `simulate.json` |
//! | align | [`align`] | `deformations.npy` + `mesh.glb` | `aligned.npy` `[K, V, 3]` |
//! | blendshapes | [`blendshapes`] | `aligned.npy` + `mesh.glb` | `model.glb` + `blendshapes.json` |
//! | dataset | [`dataset`] | `model.glb` | `meta.json`, `images.npy`, `labels.npy`, `poses.npy` |
//! | train | [`train`] | `model.glb` (online) or a dataset | `model.onnx`, `train.json`, `test.json` |
//! | package | [`package`] | `model.glb` + the training run | `NAME.vrprop/` |
//!
//! The artifacts' contracts are in `docs/design.md`. Every stage reports progress as
//! [`Event`]s through a [`Progress`] callback on the caller's thread; `overall` is the stage's
//! own fraction (the chain rescales it to the whole build).
//!
//! Threading: every `run` runs on the caller's thread and uses the global rayon pool.

pub mod align;
pub mod blendshapes;
pub mod chain;
pub mod dataset;
pub mod import;
pub mod package;
pub mod simulate;
pub mod train;

pub use crate::progress::Event;
pub use chain::{
    build, default_work_dir, BuildConfig, BuildReport, BuildRequest, Kind, StageOutcome,
};

use std::path::{Path, PathBuf};

/// Where a stage's progress reports go (called on the caller's thread).
pub type Progress<'a> = &'a mut dyn FnMut(&Event);

/// Errors of the offline stages.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A configuration file is malformed.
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

pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> StageError {
    StageError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

pub(crate) fn stage_err(stage: &'static str) -> impl Fn(&dyn std::fmt::Display) -> StageError {
    move |e| StageError::Stage {
        stage,
        message: e.to_string(),
    }
}

/// Writes `value` as pretty JSON, atomically.
pub(crate) fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), StageError> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| io(path, e))?;
    crate::fsio::write_atomic(path, &bytes).map_err(|e| io(path, e))
}

/// Reads a TOML settings file (every key optional; unknown keys are errors with their line).
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, StageError> {
    let text =
        crate::fsio::read_to_string_limited(path, MAX_CONFIG_BYTES).map_err(|e| io(path, e))?;
    parse_toml(&text, path)
}

/// Parses TOML settings text (`path` names it in messages).
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, StageError> {
    toml::from_str(text).map_err(|e| StageError::Config {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// A settings file is text a person wrote: 1 MiB is far beyond any.
const MAX_CONFIG_BYTES: u64 = 1 << 20;
