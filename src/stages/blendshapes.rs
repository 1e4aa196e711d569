//! The blendshapes stage: PCA of the aligned set to the shape model (`model.glb`: the mean mesh
//! with morph targets `pc1+`, `pc1-`, ... at +/-2 s.d.) and `blendshapes.json` beside it; or an
//! artist-made rig, validated and copied.

use super::{stage_err, write_json, StageError};
use crate::blendshape::{run_stage, validate_rig, PcaOptions, StageReport};
use crate::mesh::{self, Mesh};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[blendshapes]` settings, and `vrprops blendshapes`'s flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Fraction of the variance the components keep (the paper: 0.9).
    #[arg(long, default_value_t = Settings::default().variance)]
    pub variance: f64,
    /// Cap on the number of components.
    #[arg(long, default_value_t = Settings::default().max_components)]
    pub max_components: usize,
    /// Fraction of the samples (the last ones) held out to measure reconstruction.
    #[arg(long, default_value_t = Settings::default().held_out)]
    pub held_out: f64,
}

impl Default for Settings {
    fn default() -> Self {
        let p = PcaOptions::default();
        Settings {
            variance: p.variance,
            max_components: p.max_components,
            held_out: p.held_out,
        }
    }
}

impl Settings {
    /// The PCA's options with `seed` (of its randomised SVD).
    pub fn pca(&self, seed: u64) -> PcaOptions {
        PcaOptions {
            variance: self.variance,
            max_components: self.max_components,
            held_out: self.held_out,
            seed,
            ..PcaOptions::default()
        }
    }
}

/// The `blendshapes.json` written beside a model.
pub fn report_path(output: &Path) -> PathBuf {
    output.with_file_name("blendshapes.json")
}

/// PCA of `aligned` (`.npy` `[K, V, 3]`, metres, samples of `mesh`): writes `output` (GLB) and
/// `blendshapes.json` beside it.
pub fn run(
    mesh: &Mesh,
    aligned: &Path,
    output: &Path,
    settings: &Settings,
    seed: u64,
) -> Result<StageReport, StageError> {
    let err = stage_err("blendshapes");
    let mut a = crate::npy::read(aligned).map_err(|e| err(&e))?;
    let (model, report) = run_stage(mesh, &mut a.data, &a.shape, &settings.pca(seed))
        .map_err(|e| err(&format!("{}: {e}", aligned.display())))?;
    mesh::save(&model, output).map_err(|e| err(&e))?;
    write_json(&report_path(output), &report)?;
    Ok(report)
}

/// `blendshapes.json` of an artist-made rig.
#[derive(Debug, Clone, Serialize)]
pub struct RigReport {
    /// The rig file.
    pub source: PathBuf,
    /// Always true: the targets are the artist's, not a PCA's.
    pub artist_rig: bool,
    /// Morph target names, in order.
    pub target_names: Vec<String>,
    /// Largest vertex displacement of each target at weight 1, metres.
    pub max_displacement_m: Vec<f64>,
}

/// An artist-made rig (a glTF/GLB with morph targets): validated, written to `output` and
/// described in `blendshapes.json` beside it.
pub fn from_rig(
    rig: &Path,
    output: &Path,
    import: &crate::mesh::ImportOptions,
) -> Result<RigReport, StageError> {
    let err = stage_err("blendshapes");
    let m = mesh::load(rig, import).map_err(|e| err(&e))?.mesh;
    let r = validate_rig(&m).map_err(|e| err(&e))?;
    mesh::save(&m, output).map_err(|e| err(&e))?;
    let report = RigReport {
        source: rig.to_path_buf(),
        artist_rig: true,
        target_names: r.target_names,
        max_displacement_m: r.max_displacement,
    };
    write_json(&report_path(output), &report)?;
    Ok(report)
}
