//! Random mode: K deformations of a mesh, in parallel, resumable, written as
//! `deformations.npy` `[K, V, 3]` f32 plus `simulate.json`.
//!
//! Files while running: `OUT.partial` (the .npy with its final header, rows appended in draw
//! order) and `OUT.partial.jsonl` (the configuration, then one record per draw, failed draws
//! included). `resume` continues from them when the configuration is identical; the result is
//! byte-identical to an uninterrupted run. On completion `OUT.partial` is renamed to `OUT`.

use super::random::{draw, position_normals, Draw, Handling, Intensity, Surface, HANDLINGS};
use super::{FemError, Grid, GridSummary, Material, Model, SolveOptions, SolveStats};
use crate::mesh::Mesh;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything that determines a random run's output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RandomConfig {
    /// Samples to produce.
    pub count: usize,
    /// Seed.
    pub seed: u64,
    /// Grid cells along the longest side.
    pub resolution: usize,
    /// Material.
    pub material: Material,
    /// How large deformations get.
    pub intensity: Intensity,
    /// Solver settings.
    pub solver: SolveOptions,
    /// Positions in the mesh (checked on resume).
    pub positions: usize,
    /// FNV-1a hash of the mesh positions and triangles (checked on resume).
    pub mesh_hash: String,
}

/// One draw's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// Draw index (stream of the seed).
    pub attempt: u64,
    /// Row in the output, or `None` for a failed solve (skipped, not written).
    pub row: Option<usize>,
    /// What was drawn.
    pub draw: Draw,
    /// Solver statistics (of the failure, when it failed).
    pub stats: Option<SolveStats>,
    /// Why it failed.
    pub error: Option<String>,
    /// Largest vertex displacement, metres.
    pub max_displacement: f64,
    /// `max_displacement` over the bounding-box diagonal.
    pub relative_max_displacement: f64,
    /// Wall-clock seconds of the solve.
    pub seconds: f64,
}

/// The finished run.
#[derive(Debug, Clone, Serialize)]
pub struct RandomReport {
    /// Configuration.
    pub config: RandomConfig,
    /// Grid size.
    pub grid: GridSummary,
    /// Failed draws (skipped).
    pub failed: usize,
    /// Percentiles 0, 10, 50, 90, 100 of the relative maximum displacement of the samples.
    pub relative_max_displacement_percentiles: [f64; 5],
    /// The same per kind of handling, in [`HANDLINGS`] order.
    pub relative_max_displacement_by_handling: Vec<HandlingSpread>,
    /// Seconds of this invocation (a resumed run counts only its own part).
    pub seconds: f64,
    /// Samples per second of this invocation.
    pub samples_per_second: f64,
    /// Every draw.
    pub samples: Vec<SampleRecord>,
}

/// The spread of one kind of handling's samples in [`RandomReport`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HandlingSpread {
    /// The handling.
    pub kind: Handling,
    /// Solved samples of this kind.
    pub samples: usize,
    /// Percentiles 0, 10, 50, 90, 100 of their maximum displacement over the bounding-box
    /// diagonal (zeros when there are none).
    pub relative_max_displacement_percentiles: [f64; 5],
}

/// Nearest-rank percentiles 0, 10, 50, 90 and 100 of `values` (zeros when empty).
fn percentiles(mut values: Vec<f64>) -> [f64; 5] {
    values.sort_by(f64::total_cmp);
    [0.0, 0.1, 0.5, 0.9, 1.0].map(|q| {
        let last = values.len().saturating_sub(1);
        values
            .get((last as f64 * q).round() as usize)
            .copied()
            .unwrap_or(0.0)
    })
}

/// FNV-1a over the mesh's positions and triangles.
pub fn mesh_hash(mesh: &Mesh) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    let mut eat = |b: &[u8]| {
        for &x in b {
            h ^= u64::from(x);
            h = h.wrapping_mul(0x100000001b3);
        }
    };
    for p in &mesh.positions {
        for c in p.iter() {
            eat(&c.to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        for &v in t {
            eat(&mesh.vertex_position[v as usize].to_le_bytes());
        }
    }
    format!("{h:016x}")
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> FemError + '_ {
    move |e| FemError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

fn partial_paths(out: &Path) -> (PathBuf, PathBuf) {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "deformations.npy".into());
    (
        out.with_file_name(format!("{name}.partial")),
        out.with_file_name(format!("{name}.partial.jsonl")),
    )
}

/// A draw, its solve (surface positions and statistics) and its seconds.
type DrawOutcome = (
    u64,
    Draw,
    Result<(Vec<Vector3<f64>>, SolveStats), FemError>,
    f64,
);

/// Runs random mode. `progress(done, total)` is called after each batch of draws.
pub fn run_random(
    mesh: &Mesh,
    config: &RandomConfig,
    out: &Path,
    resume: bool,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<RandomReport, FemError> {
    if config.count == 0 || config.count > 1_000_000 {
        return Err(FemError::Invalid(format!(
            "count {} must be between 1 and 1000000",
            config.count
        )));
    }
    let t0 = Instant::now();
    let grid = Grid::new(mesh, config.resolution)?;
    let summary = GridSummary {
        resolution: config.resolution,
        cell_size: grid.h,
        elements: grid.elements.len(),
        nodes: grid.nodes.len(),
    };
    let model = Model::new(grid, config.material)?;
    let surface = Surface {
        points: mesh.positions.iter().map(|p| p.cast()).collect(),
        normals: position_normals(mesh),
    };
    let diag = mesh.bounding_box().map_or(1.0, |b| f64::from(b.diagonal()));
    let v = mesh.positions.len();
    let row_bytes = (v * 12) as u64;
    let header = crate::npy::header(&[config.count, v, 3]);
    let (npy_path, log_path) = partial_paths(out);
    let config_line =
        serde_json::to_string(config).map_err(|e| FemError::Invalid(e.to_string()))?;

    // Resume or start.
    let mut records: Vec<SampleRecord> = Vec::new();
    if resume && npy_path.exists() && log_path.exists() {
        let file = std::fs::File::open(&log_path).map_err(io(&log_path))?;
        let mut lines = std::io::BufReader::new(file).lines();
        let first = lines
            .next()
            .transpose()
            .map_err(io(&log_path))?
            .unwrap_or_default();
        if first != config_line {
            return Err(FemError::Invalid(format!("'{}' was started with other parameters or another mesh; remove it or run without --resume", log_path.display())));
        }
        for line in lines {
            let line = line.map_err(io(&log_path))?;
            match serde_json::from_str::<SampleRecord>(&line) {
                Ok(r) => records.push(r),
                Err(_) => break, // a line cut by the interruption
            }
        }
        let rows_on_disk = std::fs::metadata(&npy_path)
            .map_err(io(&npy_path))?
            .len()
            .saturating_sub(header.len() as u64)
            / row_bytes;
        // Keep the records whose rows are on disk.
        let mut rows = 0u64;
        records.retain(|r| match r.row {
            Some(_) if rows < rows_on_disk => {
                rows += 1;
                true
            }
            Some(_) => false,
            None => true,
        });
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&npy_path)
            .map_err(io(&npy_path))?;
        f.set_len(header.len() as u64 + rows * row_bytes)
            .map_err(io(&npy_path))?;
        let mut log = std::fs::File::create(&log_path).map_err(io(&log_path))?;
        writeln!(log, "{config_line}").map_err(io(&log_path))?;
        for r in &records {
            writeln!(log, "{}", serde_json::to_string(r).unwrap_or_default())
                .map_err(io(&log_path))?;
        }
    } else {
        std::fs::write(&npy_path, &header).map_err(io(&npy_path))?;
        std::fs::write(&log_path, format!("{config_line}\n")).map_err(io(&log_path))?;
    }
    let mut npy = std::fs::OpenOptions::new()
        .append(true)
        .open(&npy_path)
        .map_err(io(&npy_path))?;
    let mut log = std::fs::OpenOptions::new()
        .append(true)
        .open(&log_path)
        .map_err(io(&log_path))?;
    let mut done = records.iter().filter(|r| r.row.is_some()).count();
    let mut failed = records.len() - done;
    let mut next_attempt = records.last().map_or(0, |r| r.attempt + 1);
    let fresh_start = done;
    let batch = (rayon::current_num_threads() * 2).max(2) as u64;
    progress(done, config.count);
    while done < config.count {
        if failed > config.count / 10 + 20 {
            return Err(FemError::Solver(format!(
                "{failed} of {} draws failed to solve; lower the intensity or raise the resolution",
                records.len()
            )));
        }
        let attempts: Vec<u64> = (next_attempt..next_attempt + batch).collect();
        next_attempt += batch;
        let results: Vec<DrawOutcome> = attempts
            .par_iter()
            .map(|&a| {
                let t = Instant::now();
                let (d, loads) = draw(&model, &surface, &config.intensity, config.seed, a);
                let r = model
                    .solve(&loads, &config.solver)
                    .map(|(x, s)| (model.grid.surface(&x), s));
                (a, d, r, t.elapsed().as_secs_f64())
            })
            .collect();
        for (attempt, d, r, seconds) in results {
            if done == config.count {
                break;
            }
            let record = match r {
                Ok((positions, stats)) => {
                    let max = positions
                        .iter()
                        .zip(&surface.points)
                        .map(|(a, b)| (a - b).norm())
                        .fold(0.0, f64::max);
                    let mut row = Vec::with_capacity(row_bytes as usize);
                    for p in &positions {
                        for c in p.iter() {
                            row.extend_from_slice(&(*c as f32).to_le_bytes());
                        }
                    }
                    npy.write_all(&row).map_err(io(&npy_path))?;
                    done += 1;
                    SampleRecord {
                        attempt,
                        row: Some(done - 1),
                        draw: d,
                        stats: Some(stats),
                        error: None,
                        max_displacement: max,
                        relative_max_displacement: max / diag,
                        seconds,
                    }
                }
                Err(e) => {
                    failed += 1;
                    SampleRecord {
                        attempt,
                        row: None,
                        draw: d,
                        stats: None,
                        error: Some(e.to_string()),
                        max_displacement: 0.0,
                        relative_max_displacement: 0.0,
                        seconds,
                    }
                }
            };
            writeln!(
                log,
                "{}",
                serde_json::to_string(&record).unwrap_or_default()
            )
            .map_err(io(&log_path))?;
            records.push(record);
        }
        npy.flush().map_err(io(&npy_path))?;
        log.flush().map_err(io(&log_path))?;
        progress(done, config.count);
    }
    npy.sync_all().map_err(io(&npy_path))?;
    drop(npy);
    std::fs::rename(&npy_path, out).map_err(io(out))?;
    let _ = std::fs::remove_file(&log_path);
    let solved = || records.iter().filter(|r| r.row.is_some());
    let by_handling = HANDLINGS
        .iter()
        .map(|&kind| {
            let of_kind: Vec<f64> = solved()
                .filter(|r| r.draw.kind == kind)
                .map(|r| r.relative_max_displacement)
                .collect();
            HandlingSpread {
                kind,
                samples: of_kind.len(),
                relative_max_displacement_percentiles: percentiles(of_kind),
            }
        })
        .collect();
    let seconds = t0.elapsed().as_secs_f64();
    Ok(RandomReport {
        config: config.clone(),
        grid: summary,
        failed,
        relative_max_displacement_percentiles: percentiles(
            solved().map(|r| r.relative_max_displacement).collect(),
        ),
        relative_max_displacement_by_handling: by_handling,
        seconds,
        samples_per_second: (done - fresh_start) as f64 / seconds.max(1e-9),
        samples: records,
    })
}
