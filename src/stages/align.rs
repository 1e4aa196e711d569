//! The align stage: every FEM sample rigidly aligned to a reference (Kabsch on the shared vertex
//! order, or the paper's ICP with a colour term), so the PCA sees shape, not motion; and the
//! pair mode of `vrprops align` (one mesh to another by ICP-colour).

use super::{stage_err, write_json, Event, Progress, StageError};
use crate::align::{align_set, icp, icp_set, Cloud, IcpOptions, Reference};
use crate::mesh::Mesh;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How samples are aligned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Kabsch on the shared vertex order (exact for FEM samples, which keep correspondence).
    #[default]
    Kabsch,
    /// The paper's ICP with the colour term `a*|x-x'| + b*|rgb-rgb'|` (no correspondence assumed).
    IcpColour,
    /// ICP on positions only.
    Icp,
}

/// `[align]` settings, and `vrprops align`'s flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Method (two meshes, which share no vertex order, take icp-colour in place of kabsch).
    #[arg(long, value_enum, default_value_t = Settings::default().method)]
    pub method: Method,
    /// Align each sample to the rest mesh (keeps the prop's frame) or to the first sample (the
    /// paper).
    #[arg(long, value_enum, default_value_t = Settings::default().reference)]
    pub reference: Reference,
    /// ICP: weight of the position term (per bounding-box diagonal).
    #[arg(long, default_value_t = Settings::default().alpha)]
    pub alpha: f64,
    /// ICP-colour: weight of the colour term (per RGB-cube diagonal).
    #[arg(long, default_value_t = Settings::default().beta)]
    pub beta: f64,
    /// ICP: iteration cap.
    #[arg(long, default_value_t = Settings::default().max_iterations)]
    pub max_iterations: usize,
}

impl Default for Settings {
    fn default() -> Self {
        let icp = IcpOptions::default();
        Settings {
            method: Method::Kabsch,
            reference: Reference::Rest,
            alpha: icp.alpha,
            beta: icp.beta,
            max_iterations: icp.max_iterations,
        }
    }
}

impl Settings {
    fn icp_options(&self, method: Method) -> IcpOptions {
        IcpOptions {
            alpha: self.alpha,
            beta: if method == Method::Icp {
                0.0
            } else {
                self.beta
            },
            max_iterations: self.max_iterations,
            ..IcpOptions::default()
        }
    }
}

/// What the set alignment did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    /// The method used.
    pub method: Method,
    /// Samples aligned.
    pub samples: usize,
    /// Mean RMS distance of a sample to the reference after alignment, metres.
    pub mean_rms_m: f64,
    /// Seconds.
    pub seconds: f64,
}

/// Aligns the set `set` (`.npy` `[K, V, 3]`, metres, samples of `mesh`) and writes the aligned
/// set to `output` (same shape).
pub fn run(
    mesh: &Mesh,
    set: &Path,
    output: &Path,
    settings: &Settings,
    progress: Progress,
) -> Result<Report, StageError> {
    let err = stage_err("align");
    let a = crate::npy::read(set).map_err(|e| err(&e))?;
    let v = mesh.positions.len();
    if a.shape.len() != 3 || a.shape[0] == 0 || a.shape[1] != v || a.shape[2] != 3 {
        return Err(StageError::Invalid(format!(
            "{} has shape {:?}; expected [K, {v}, 3] with K >= 1 for a mesh of {v} vertices \
             (was the set made from this mesh?)",
            set.display(),
            a.shape
        )));
    }
    let t0 = Instant::now();
    let (aligned, rms) = match settings.method {
        Method::Kabsch => {
            let rest: Vec<nalgebra::Vector3<f64>> =
                mesh.positions.iter().map(|p| p.cast()).collect();
            align_set(&a.data, v, &rest, settings.reference).map_err(|e| err(&e))?
        }
        m => {
            let reference = match settings.reference {
                Reference::Rest => Cloud::from_mesh(mesh),
                Reference::First => Cloud {
                    points: a.data[..3 * v]
                        .chunks_exact(3)
                        .map(|c| nalgebra::Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64))
                        .collect(),
                    colours: mesh.position_colours().unwrap_or_default(),
                },
            };
            icp_set(
                &a.data,
                v,
                &reference,
                &settings.icp_options(m),
                &mut |d, t| progress(&Event::count("align", d as u64, t as u64, 0.0)),
            )
            .map_err(|e| err(&e))?
        }
    };
    crate::npy::write(output, &a.shape, &aligned).map_err(|e| err(&e))?;
    Ok(Report {
        method: settings.method,
        samples: a.shape[0],
        mean_rms_m: rms.iter().sum::<f64>() / rms.len().max(1) as f64,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// `transform.json` of the pair mode.
#[derive(Debug, Clone, Serialize)]
pub struct PairReport {
    /// The mesh moved.
    pub source: PathBuf,
    /// The mesh aligned to.
    pub target: PathBuf,
    /// icp or icp-colour.
    pub method: Method,
    /// Position weight.
    pub alpha: f64,
    /// Colour weight (0 for icp).
    pub beta: f64,
    /// Source-to-target transform, row-major 4x4, metres.
    pub matrix: [[f64; 4]; 4],
    /// RMS distance of the kept pairs, metres.
    pub rms_m: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Fraction of source points kept as inliers.
    pub fitness: f64,
    /// Angle of the rotation, degrees.
    pub rotation_degrees: f64,
}

/// Pair mode: ICP from `source` to `target` (meshes or coloured PLY point clouds, read with
/// `import`); writes `output` (`transform.json`).
pub fn run_pair(
    source: &Path,
    target: &Path,
    output: &Path,
    settings: &Settings,
    import: &crate::mesh::ImportOptions,
) -> Result<PairReport, StageError> {
    let err = stage_err("align");
    let a = Cloud::load(source, import).map_err(|e| err(&e))?;
    let b = Cloud::load(target, import).map_err(|e| err(&e))?;
    // Two meshes share no vertex order: Kabsch does not apply, ICP-colour does.
    let method = match settings.method {
        Method::Kabsch => Method::IcpColour,
        m => m,
    };
    let opts = settings.icp_options(method);
    let res = icp(&a, &b, &opts).map_err(|e| err(&e))?;
    let report = PairReport {
        source: source.to_path_buf(),
        target: target.to_path_buf(),
        method,
        alpha: opts.alpha,
        beta: opts.beta,
        matrix: res.transform.rows(),
        rms_m: res.rms,
        iterations: res.iterations,
        fitness: res.fitness,
        rotation_degrees: res.transform.angle_degrees(),
    };
    write_json(output, &report)?;
    Ok(report)
}
