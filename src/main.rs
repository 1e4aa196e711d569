//! The `vrprops` command-line tool: one subcommand per pipeline stage.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use vrprops::fem::batch::{mesh_hash, RandomConfig};
use vrprops::fem::random::Intensity;
use vrprops::fem::{self, Scenario};
use vrprops::mesh::{self, demo::DemoObject, ImportOptions, MeshReport};

#[derive(Parser)]
#[command(name = "vrprops", version, about = "Turn a real object into a tracked virtual prop for VR/AR", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct ImportArgs {
    /// Multiply every coordinate by this factor (0.001 for a scan in millimetres).
    #[arg(long, default_value_t = 1.0)]
    scale: f32,
    /// Move the bounding-box centre to the origin.
    #[arg(long)]
    recentre: bool,
    /// Base-colour texture image (PNG/JPEG) for a mesh whose file names none (OBJ without MTL).
    #[arg(long)]
    texture: Option<PathBuf>,
}

impl From<ImportArgs> for ImportOptions {
    fn from(a: ImportArgs) -> Self {
        ImportOptions {
            scale: a.scale,
            recentre: a.recentre,
            texture: a.texture,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum DemoName {
    Box,
    Sponge,
}

#[derive(Subcommand)]
enum Command {
    /// Print counts, bounds, attributes and surface checks of a mesh (OBJ, PLY, glTF, GLB).
    Info {
        /// The mesh file.
        mesh: PathBuf,
        #[command(flatten)]
        import: ImportArgs,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Import a mesh (OBJ, PLY, glTF, GLB) and write it as GLB or PLY: the pipeline's first stage.
    Import {
        /// The mesh file.
        mesh: PathBuf,
        /// Output file (.glb or .ply).
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        import: ImportArgs,
    },
    /// Deform a mesh with the volumetric FEM: one load case from a TOML scenario (output
    /// `[1, V, 3]`), or `--count K` random handling deformations (output `[K, V, 3]`); positions
    /// as .npy, parameters and per-sample solver statistics in `simulate.json` beside it.
    Simulate {
        /// The mesh file.
        mesh: PathBuf,
        /// A deterministic scenario (material, fixed regions, loads, prescribed motions).
        #[arg(long, conflicts_with = "count")]
        scenario: Option<PathBuf>,
        /// Random mode: the number of deformations to draw.
        #[arg(long, required_unless_present = "scenario")]
        count: Option<usize>,
        /// Random mode: the seed (same seed, same bytes).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output .npy file.
        #[arg(short, long)]
        output: PathBuf,
        /// Grid cells along the longest side (default: the scenario's, else 16; random mode 12).
        #[arg(long)]
        resolution: Option<usize>,
        /// Random mode: Young's modulus, Pa.
        #[arg(long, default_value_t = 1.0e5)]
        young: f64,
        /// Random mode: Poisson ratio (at most 0.49).
        #[arg(long, default_value_t = 0.3)]
        poisson: f64,
        /// Random mode: grip force of a hand, N (caps deformations of stiff objects).
        #[arg(long, default_value_t = 40.0)]
        hand_force: f64,
        /// Random mode: cap on an imposed displacement, fraction of the bounding-box diagonal.
        #[arg(long, default_value_t = 0.25)]
        max_fraction: f64,
        /// Random mode: continue an interrupted run with the same parameters.
        #[arg(long)]
        resume: bool,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Progress display: a bar on a terminal, JSON lines for machines, or none.
        #[arg(long, value_enum, default_value_t = Progress::Bar)]
        progress: Progress,
        /// Also write deformed meshes as GLB, for a look: scenario mode writes this file; random
        /// mode writes the first --preview-count samples into this folder as sample_NNNN.glb.
        #[arg(long)]
        preview: Option<PathBuf>,
        /// Random mode: how many samples --preview writes.
        #[arg(long, default_value_t = 6)]
        preview_count: usize,
        #[command(flatten)]
        import: ImportArgs,
    },
    /// Write a built-in demo object (the paper's box, or a soft sponge) as GLB or PLY.
    DemoObject {
        /// Which object.
        object: DemoName,
        /// Output file (.glb or .ply).
        #[arg(short, long)]
        output: PathBuf,
    },
}

fn load(path: &Path, import: ImportArgs) -> Result<mesh::Mesh> {
    let imported = mesh::load(path, &import.into())?;
    for w in &imported.warnings {
        eprintln!("warning: {w}");
    }
    Ok(imported.mesh)
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Progress {
    Bar,
    Json,
    None,
}

fn simulate_scenario(
    m: &mesh::Mesh,
    mesh_path: &Path,
    scenario: &Path,
    output: &Path,
    resolution: Option<usize>,
    preview: Option<&Path>,
) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(scenario)
        .with_context(|| format!("reading {}", scenario.display()))?;
    let sc = Scenario::from_toml(&text, &scenario.display().to_string())?;
    let t0 = std::time::Instant::now();
    let (d, grid) = fem::run_scenario(m, &sc, resolution)?;
    let seconds = t0.elapsed().as_secs_f64();
    let flat: Vec<f32> = d.positions.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
    vrprops::npy::write(output, &[1, m.positions.len(), 3], &flat)?;
    if let Some(p) = preview {
        mesh::save(&m.with_positions(d.positions.clone())?, p)?;
    }
    eprintln!(
        "wrote {} ({} elements, {} Newton / {} CG iterations, max displacement {:.2} mm, {seconds:.2} s)",
        output.display(), grid.elements, d.stats.newton_iterations, d.stats.cg_iterations, 1000.0 * d.max_displacement
    );
    Ok(serde_json::json!({
        "mesh": mesh_path, "scenario": sc, "grid": grid,
        "samples": [{"stats": d.stats, "max_displacement_m": d.max_displacement, "seconds": seconds}],
    }))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Info { mesh, import, json } => {
            let m = load(&mesh, import)?;
            let report = MeshReport::of(&m);
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                println!("{}", mesh.display());
                print!("{}", report.to_text());
            }
        }
        Command::Import {
            mesh,
            output,
            import,
        } => {
            let m = load(&mesh, import)?;
            mesh::save(&m, &output).with_context(|| format!("writing {}", output.display()))?;
            eprintln!(
                "wrote {} ({} positions, {} triangles)",
                output.display(),
                m.positions.len(),
                m.triangles.len()
            );
        }
        Command::Simulate {
            mesh,
            scenario,
            count,
            seed,
            output,
            resolution,
            young,
            poisson,
            hand_force,
            max_fraction,
            resume,
            threads,
            progress,
            preview,
            preview_count,
            import,
        } => {
            let m = load(&mesh, import)?;
            if let Some(t) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build_global()
                    .context("setting --threads")?;
            }
            let json_path = output.with_file_name("simulate.json");
            let report = match (scenario, count) {
                (Some(scenario), _) => simulate_scenario(
                    &m,
                    &mesh,
                    &scenario,
                    &output,
                    resolution,
                    preview.as_deref(),
                )?,
                (None, Some(count)) => {
                    let config = RandomConfig {
                        count,
                        seed,
                        resolution: resolution.unwrap_or(12),
                        material: fem::Material { young, poisson },
                        intensity: Intensity {
                            hand_force,
                            max_fraction,
                        },
                        solver: fem::SolveOptions {
                            load_steps: 2,
                            tolerance: 1e-4,
                            ..fem::SolveOptions::default()
                        },
                        positions: m.positions.len(),
                        mesh_hash: mesh_hash(&m),
                    };
                    let bar = indicatif::ProgressBar::new(count as u64);
                    bar.set_style(
                        indicatif::ProgressStyle::with_template(
                            "simulate [{bar:40}] {pos}/{len} samples, {per_sec}, ETA {eta}",
                        )
                        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
                    );
                    if progress != Progress::Bar {
                        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
                    }
                    let t0 = std::time::Instant::now();
                    let report = fem::batch::run_random(
                        &m,
                        &config,
                        &output,
                        resume,
                        &|done, total| {
                            bar.set_position(done as u64);
                            if progress == Progress::Json {
                                let el = t0.elapsed().as_secs_f64();
                                let frac = done as f64 / total as f64;
                                let eta = if done > 0 { el / frac - el } else { f64::NAN };
                                println!(
                                    "{}",
                                    serde_json::json!({"stage": "simulate", "fraction": frac, "done": done, "total": total, "eta_s": if eta.is_finite() { Some(eta) } else { None }})
                                );
                            }
                        },
                    )?;
                    bar.finish_and_clear();
                    if let Some(dir) = &preview {
                        std::fs::create_dir_all(dir)
                            .with_context(|| format!("creating {}", dir.display()))?;
                        let a = vrprops::npy::read(&output)?;
                        let v = m.positions.len();
                        for k in 0..preview_count.min(count) {
                            let row = &a.data[k * v * 3..(k + 1) * v * 3];
                            let pos = row
                                .chunks_exact(3)
                                .map(|c| vrprops::math::Vec3::new(c[0], c[1], c[2]))
                                .collect();
                            mesh::save(
                                &m.with_positions(pos)?,
                                &dir.join(format!("sample_{k:04}.glb")),
                            )?;
                        }
                    }
                    let p = report.relative_max_displacement_percentiles;
                    eprintln!(
                        "wrote {} ({count} samples, {} failed draws skipped, {} elements, {:.1} samples/s); max displacement / diagonal: min {:.3}, p10 {:.3}, median {:.3}, p90 {:.3}, max {:.3}",
                        output.display(), report.failed, report.grid.elements, report.samples_per_second, p[0], p[1], p[2], p[3], p[4]
                    );
                    serde_json::to_value(&report)?
                }
                (None, None) => bail!("give --scenario FILE or --count K"),
            };
            vrprops::fsio::write_atomic(
                &json_path,
                serde_json::to_string_pretty(&report)?.as_bytes(),
            )
            .with_context(|| format!("writing {}", json_path.display()))?;
        }
        Command::DemoObject { object, output } => {
            let d = match object {
                DemoName::Box => DemoObject::Box,
                DemoName::Sponge => DemoObject::Sponge,
            };
            let m = d.mesh();
            if output.extension().is_none() {
                bail!("'{}' has no extension; use .glb or .ply", output.display());
            }
            mesh::save(&m, &output)?;
            eprintln!(
                "wrote {} ({}: {} positions, {} triangles)",
                output.display(),
                d.name(),
                m.positions.len(),
                m.triangles.len()
            );
        }
    }
    Ok(())
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
