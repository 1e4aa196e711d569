//! The `vrprops` command-line tool: one subcommand per pipeline stage.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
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
