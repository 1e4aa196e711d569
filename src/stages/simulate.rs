//! The simulate stage: random handling deformations of the imported mesh by the volumetric FEM
//! ([`crate::fem::batch`]), or one deterministic load case from a TOML scenario.

use super::{io, stage_err, write_json, Event, Progress, StageError};
use crate::fem::batch::{mesh_hash, run_random, RandomConfig, RandomReport};
use crate::fem::random::Intensity;
use crate::fem::{self, GridSummary, Scenario, SolveStats};
use crate::mesh::{self, Mesh};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `[simulate]` settings, and `vrprops simulate`'s flags (random mode).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Deformed samples (the paper: 1,000-7,000).
    #[arg(long, default_value_t = Settings::default().count)]
    pub count: usize,
    /// FEM grid cells along the longest side (a scenario's own `resolution` wins; scenario mode
    /// without either raises 16 to give 4 cells across the thinnest side).
    #[arg(long, default_value_t = Settings::default().resolution)]
    pub resolution: usize,
    /// Young's modulus, pascals (3e4: a foam sponge).
    #[arg(long = "young", alias = "young-pa", default_value_t = Settings::default().young_pa)]
    pub young_pa: f64,
    /// Poisson's ratio (at most 0.49).
    #[arg(long, default_value_t = Settings::default().poisson)]
    pub poisson: f64,
    /// Force of a firm one-handed grip, newtons (caps the deformations of stiff objects).
    #[arg(long = "hand-force", alias = "hand-force-n",
          default_value_t = Settings::default().hand_force_n)]
    pub hand_force_n: f64,
    /// Cap on an imposed displacement, fraction of the bounding-box diagonal.
    #[arg(long, default_value_t = Settings::default().max_fraction)]
    pub max_fraction: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            count: 1000,
            resolution: 12,
            young_pa: 3e4,
            poisson: 0.3,
            hand_force_n: Intensity::default().hand_force,
            max_fraction: Intensity::default().max_fraction,
        }
    }
}

impl Settings {
    /// Everything that determines the random run's bytes for `mesh` and `seed` (the FEM's own
    /// configuration; the build hashes it).
    pub fn random_config(&self, mesh: &Mesh, seed: u64) -> RandomConfig {
        RandomConfig {
            count: self.count,
            seed,
            resolution: self.resolution,
            material: fem::Material {
                young: self.young_pa,
                poisson: self.poisson,
            },
            intensity: Intensity {
                hand_force: self.hand_force_n,
                max_fraction: self.max_fraction,
            },
            solver: fem::SolveOptions::random_batch(),
            positions: mesh.positions.len(),
            mesh_hash: mesh_hash(mesh),
        }
    }
}

/// The `simulate.json` written beside a set's `.npy`.
pub fn report_path(output: &Path) -> PathBuf {
    output.with_file_name("simulate.json")
}

/// Random mode: `settings.count` deformations of `mesh` to `output` (`.npy` `[K, V, 3]`,
/// metres) and `simulate.json` beside it. `resume` keeps the finished samples of an interrupted
/// run with the same configuration. Progress is reported on the caller's thread (the FEM runs
/// on a scoped thread and the rayon pool).
pub fn run(
    mesh: &Mesh,
    settings: &Settings,
    seed: u64,
    output: &Path,
    resume: bool,
    progress: Progress,
) -> Result<RandomReport, StageError> {
    let config = settings.random_config(mesh, seed);
    let t0 = Instant::now();
    let (tx, rx) = std::sync::mpsc::channel::<(usize, usize)>();
    let report = std::thread::scope(|s| {
        let h = s.spawn(|| {
            run_random(mesh, &config, output, resume, &|d, t| {
                let _ = tx.send((d, t));
            })
        });
        // run_random's callback runs on rayon's threads; the caller's must run here.
        let mut last = Instant::now();
        loop {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok((d, t)) if last.elapsed() > Duration::from_millis(200) || d == t => {
                    last = Instant::now();
                    progress(&Event::count(
                        "simulate",
                        d as u64,
                        t as u64,
                        t0.elapsed().as_secs_f64(),
                    ));
                }
                Ok(_) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) if !h.is_finished() => {}
                Err(_) => break,
            }
        }
        h.join().map_err(|_| StageError::Stage {
            stage: "simulate",
            message: "the FEM thread panicked".into(),
        })
    })?
    .map_err(|e| stage_err("simulate")(&e))?;
    write_json(&report_path(output), &report)?;
    Ok(report)
}

/// One scenario sample's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioSample {
    /// Solver statistics.
    pub stats: SolveStats,
    /// Largest vertex displacement, metres.
    pub max_displacement_m: f64,
    /// Wall-clock seconds of the solve.
    pub seconds: f64,
}

/// Scenario mode's `simulate.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioReport {
    /// The mesh file.
    pub mesh: PathBuf,
    /// The load case as read.
    pub scenario: Scenario,
    /// Grid size.
    pub grid: GridSummary,
    /// The one sample.
    pub samples: Vec<ScenarioSample>,
    /// Things the user should know (a grid too coarse across a thin part); also on stderr.
    pub warnings: Vec<String>,
}

/// Scenario mode: one load case (`[1, V, 3]` to `output`, `simulate.json` beside it, and the
/// deformed mesh to `preview` when given). The grid has the scenario's `resolution`, else
/// `resolution`, else one chosen for the mesh ([`fem::scenario_resolution`]).
pub fn run_scenario(
    mesh: &Mesh,
    mesh_path: &Path,
    scenario_path: &Path,
    output: &Path,
    resolution: Option<usize>,
    preview: Option<&Path>,
) -> Result<ScenarioReport, StageError> {
    let err = stage_err("simulate");
    let text = crate::fsio::read_to_string_limited(scenario_path, 1 << 20)
        .map_err(|e| io(scenario_path, e))?;
    let sc =
        Scenario::from_toml(&text, &scenario_path.display().to_string()).map_err(|e| err(&e))?;
    let t0 = Instant::now();
    let res = sc.resolution.or(resolution);
    let (d, grid) = fem::run_scenario(mesh, &sc, res).map_err(|e| err(&e))?;
    let seconds = t0.elapsed().as_secs_f64();
    let flat: Vec<f32> = d.positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    crate::npy::write(output, &[1, mesh.positions.len(), 3], &flat).map_err(|e| err(&e))?;
    if let Some(p) = preview {
        let deformed = mesh
            .with_positions(d.positions.clone())
            .map_err(|e| err(&e))?;
        mesh::save(&deformed, p).map_err(|e| err(&e))?;
    }
    let report = ScenarioReport {
        mesh: mesh_path.to_path_buf(),
        scenario: sc,
        grid,
        samples: vec![ScenarioSample {
            stats: d.stats,
            max_displacement_m: d.max_displacement,
            seconds,
        }],
        warnings: d.warnings,
    };
    write_json(&report_path(output), &report)?;
    Ok(report)
}

/// Writes the first `count` samples of the set `set` (`[K, V, 3]` for `mesh`) into `dir` as
/// `sample_NNNN.glb`, for a look.
pub fn write_previews(mesh: &Mesh, set: &Path, dir: &Path, count: usize) -> Result<(), StageError> {
    let err = stage_err("simulate");
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let a = crate::npy::read(set).map_err(|e| err(&e))?;
    let v = mesh.positions.len();
    let rows = a.shape.first().copied().unwrap_or(0);
    for k in 0..count.min(rows) {
        let Some(row) = a.data.get(k * v * 3..(k + 1) * v * 3) else {
            break;
        };
        let pos = row
            .chunks_exact(3)
            .map(|c| crate::math::Vec3::new(c[0], c[1], c[2]))
            .collect();
        let m = mesh.with_positions(pos).map_err(|e| err(&e))?;
        mesh::save(&m, &dir.join(format!("sample_{k:04}.glb"))).map_err(|e| err(&e))?;
    }
    Ok(())
}
