//! The command line's arguments (clap): what `vrprops` parses. The stages' tunables are the
//! library's `Settings` types, flattened in; the defaults live there.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use vrprops::capture::{scene::Scene, synthetic::Away, SourceSpec};
use vrprops::mesh::{self, ImportOptions};
use vrprops::stages::{self, BuildConfig, Event};

#[derive(Parser)]
#[command(name = "vrprops", version, about = "Turn a real object into a tracked virtual prop for VR/AR", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// How a mesh is read by the commands that take an imported mesh (they keep its frame).
#[derive(clap::Args, Clone)]
pub struct ReadArgs {
    /// Multiply every coordinate by this factor (0.001 for a scan in millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f32,
    /// Move the bounding-box centre to the origin.
    #[arg(long)]
    pub recentre: bool,
    /// Base-colour texture image (PNG/JPEG) for a mesh whose file names none (OBJ without MTL).
    #[arg(long)]
    pub texture: Option<PathBuf>,
}

impl ReadArgs {
    pub fn options(&self) -> ImportOptions {
        ImportOptions {
            scale: self.scale,
            recentre: self.recentre,
            texture: self.texture.clone(),
        }
    }

    pub fn load(&self, path: &std::path::Path) -> Result<mesh::Mesh> {
        let imported = mesh::load(path, &self.options())?;
        for w in &imported.warnings {
            eprintln!("warning: {w}");
        }
        Ok(imported.mesh)
    }
}

/// Progress display of a long command.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ProgressMode {
    /// A bar on the terminal.
    Bar,
    /// One JSON event per line on stdout (the schema of `vrprops::progress::Event`).
    Json,
    /// Nothing.
    None,
}

/// What every long command shares: threads and progress.
#[derive(clap::Args, Clone)]
pub struct RunArgs {
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Progress display: a bar on a terminal, JSON lines for machines (stage, fraction,
    /// overall, eta_s, message; the Unity editor reads them), or none.
    #[arg(long, value_enum, default_value_t = ProgressMode::Bar)]
    pub progress: ProgressMode,
    /// Also append every progress event as a JSON line to this file, flushed per line: a
    /// reader that was away (the Unity editor after a domain reload) picks up where it was.
    #[arg(long)]
    pub progress_file: Option<PathBuf>,
}

impl RunArgs {
    pub fn init(&self) -> Result<()> {
        if let Some(t) = self.threads {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build_global()
                .context("setting --threads")?;
        }
        Ok(())
    }

    /// A bar and the callback that shows every event on it (or prints it as JSON, and appends
    /// it to `--progress-file`).
    pub fn sink(&self) -> Result<(indicatif::ProgressBar, impl FnMut(&Event))> {
        let mut file = match &self.progress_file {
            Some(p) => Some(
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(p)
                    .with_context(|| format!("opening --progress-file {}", p.display()))?,
            ),
            None => None,
        };
        let bar = indicatif::ProgressBar::new(1000);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "[{bar:30}] {percent:>3}% {elapsed_precise} | {prefix}: {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        if self.progress != ProgressMode::Bar {
            bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
        let (b, mode) = (bar.clone(), self.progress);
        let f = move |e: &Event| {
            if let Some(f) = &mut file {
                use std::io::Write;
                // A full disk or a removed file must not stop the build: the display goes on.
                let _ = writeln!(f, "{}", e.json_line()).and_then(|()| f.flush());
            }
            b.set_position((e.overall * 1000.0) as u64);
            b.set_prefix(e.stage);
            b.set_message(e.message.clone());
            match mode {
                ProgressMode::Json => println!("{}", e.json_line()),
                ProgressMode::Bar if e.logged => {
                    b.suspend(|| eprintln!("{}: {}", e.stage, e.message))
                }
                _ => {}
            }
        };
        Ok((bar, f))
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum DemoName {
    Box,
    Sponge,
}

/// A switch.
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

#[derive(Subcommand)]
pub enum Command {
    /// Print counts, bounds, attributes and surface checks of a mesh (OBJ, PLY, glTF, GLB).
    Info {
        /// The mesh file.
        mesh: PathBuf,
        #[command(flatten)]
        read: ReadArgs,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Import a scan (OBJ, PLY, glTF, GLB) as GLB or PLY in metres: the pipeline's first stage.
    Import {
        /// The scan.
        mesh: PathBuf,
        /// Output file (.glb or .ply).
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        settings: stages::import::Settings,
    },
    /// Deform a mesh with the volumetric FEM: `--count K` random handling deformations (output
    /// `[K, V, 3]`, the defaults of `vrprops build`'s `[simulate]`) or one load case of a TOML
    /// scenario (`[1, V, 3]`); positions as .npy, `simulate.json` beside it.
    Simulate(Box<SimulateArgs>),
    /// Rigid alignment: a deformation set sample by sample (`SET --mesh MESH`), or two meshes
    /// (`--source A --target B`, ICP-colour).
    Align {
        /// A deformation set `.npy` `[K, V, 3]` to align (output: the aligned set).
        set: Option<PathBuf>,
        /// The prop mesh of the set (its vertex order and colours).
        #[arg(long)]
        mesh: Option<PathBuf>,
        /// Pair mode: the mesh to move.
        #[arg(long, conflicts_with = "set")]
        source: Option<PathBuf>,
        /// Pair mode: the mesh to align to.
        #[arg(long, requires = "source")]
        target: Option<PathBuf>,
        /// Output: aligned `.npy` (set mode) or `transform.json` (pair mode).
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        settings: stages::align::Settings,
        #[command(flatten)]
        read: ReadArgs,
    },
    /// PCA blendshapes of an aligned set: `model.glb` (mean mesh + morph targets pc1+, pc1-, ...)
    /// and `blendshapes.json` beside it.
    Blendshapes {
        /// The aligned set `.npy` `[K, V, 3]`.
        #[arg(required_unless_present = "from_gltf")]
        aligned: Option<PathBuf>,
        /// The prop mesh (vertex order, UVs, texture, colours).
        #[arg(long, required_unless_present = "from_gltf")]
        mesh: Option<PathBuf>,
        /// Use an artist-made rig instead: a glTF/GLB with morph targets (validated, copied).
        #[arg(long, conflicts_with_all = ["aligned", "mesh"])]
        from_gltf: Option<PathBuf>,
        /// Output GLB.
        #[arg(short, long)]
        output: PathBuf,
        #[command(flatten)]
        settings: stages::blendshapes::Settings,
        /// Seed of the randomised SVD (default `vrprops build`'s).
        #[arg(long, default_value_t = BuildConfig::default().seed)]
        seed: u64,
        #[command(flatten)]
        read: ReadArgs,
    },
    /// Render a prop at a pose as the D435 colour camera sees it (RGB, optional depth and mask).
    Render(Box<vrprops::render::files::RenderArgs>),
    /// Find the object's colour classes (the preprocessing palette) from its texture or vertex
    /// colours, or from a captured frame; write it as JSON and a swatch PNG.
    Palette(Box<vrprops::vision::files::PaletteArgs>),
    /// Segment, flatten, crop and resize one RGB frame with a palette: the network's input.
    Preprocess(Box<vrprops::vision::files::PreprocessArgs>),
    /// Render a synthetic training set (random pose and shape, domain randomisation, shared
    /// preprocessing): meta.json, images.npy, labels.npy, poses.npy. `dataset merge` joins shards.
    #[command(args_conflicts_with_subcommands = true)]
    Dataset {
        #[command(subcommand)]
        action: Option<DatasetAction>,
        #[command(flatten)]
        args: Box<DatasetArgs>,
    },
    /// Train the CNN (shape coefficients + rotation) on a dataset directory or on samples
    /// rendered online, and export model.onnx (needs a build with `--features train`).
    Train(Box<TrainArgs>),
    /// Package a trained model as a prop directory NAME.vrprop/ (prop.json, model.glb,
    /// model.onnx): what the tracker, the C API and Unity load.
    Package {
        /// The model the network was trained on (model.glb, or the rigid mesh).
        model: PathBuf,
        /// The training run directory (model.onnx, train.json, test.json).
        #[arg(long)]
        run: PathBuf,
        /// Settings of the run: a build.toml (its `[dataset]` and `[track]`), default the
        /// defaults.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The prop's name (default: the output directory's stem).
        #[arg(long)]
        name: Option<String>,
        /// Output directory, conventionally NAME.vrprop.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Track a prop: one JSON line per frame on stdout (pose, weights by name, quality,
    /// latencies; errors against the truth for the synthetic source), a summary on stderr.
    Track(Box<TrackArgs>),
    /// From a scanned mesh to a prop in one command: import, simulate (soft), align,
    /// blendshapes, train (samples rendered online), package. Resumable: finished stages are
    /// skipped when their inputs and settings are unchanged. Needs `--features train`.
    Build(Box<BuildArgs>),
    /// Measure a prop on fresh synthetic data (test crops and tracked sequences): MSE per
    /// standardised parameter, rotation, position and vertex errors, fps; writes eval.json and
    /// SVG plots to PROP/report/ (or -o).
    Eval(Box<EvalArgs>),
    /// The main job on the built-in object: build the soft sponge prop (compact preset), track
    /// synthetic sequences through the real tracker, and write OUT/report.html with images.
    /// Later runs reuse the built prop.
    Demo(Box<DemoArgs>),
    /// Write the frames of a source to an image folder (color_NNNNNN.png, depth_NNNNNN.png,
    /// intrinsics.json), e.g. a synthetic recording with known ground truth.
    Record {
        /// The prop (for the synthetic source).
        prop: PathBuf,
        #[command(flatten)]
        source: SourceArgs,
        /// Frames to write.
        #[arg(long, default_value_t = 60)]
        frames: u64,
        /// Output folder.
        #[arg(short, long)]
        output: PathBuf,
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

#[derive(clap::Args)]
pub struct SimulateArgs {
    /// The mesh file (imported: metres).
    pub mesh: PathBuf,
    /// A deterministic scenario (material, fixed regions, loads, prescribed motions) instead
    /// of random draws.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Output .npy file.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub settings: stages::simulate::Settings,
    /// Seed of the random draws (same seed, same bytes; default `vrprops build`'s).
    #[arg(long, default_value_t = BuildConfig::default().seed)]
    pub seed: u64,
    /// Continue an interrupted random run with the same parameters.
    #[arg(long)]
    pub resume: bool,
    /// Also write deformed meshes as GLB: scenario mode writes this file; random mode the first
    /// --preview-count samples into this folder as sample_NNNN.glb.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Random mode: how many samples --preview writes.
    #[arg(long, default_value_t = 6)]
    pub preview_count: usize,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub read: ReadArgs,
    /// Whether --resolution was given (scenario mode otherwise picks one for the mesh).
    #[arg(skip)]
    pub resolution_given: bool,
}

/// The frame source of `track` and `record`.
#[derive(clap::Args, Clone)]
pub struct SourceArgs {
    /// realsense[:SERIAL], bag:FILE, images:DIR or synthetic[:SEED[:SCENE]].
    #[arg(long, default_value = "synthetic")]
    pub source: String,
    /// Scene of the synthetic source (overrides synthetic:SEED:SCENE): studio, room,
    /// wall:COLOUR.
    #[arg(long)]
    pub scene: Option<Scene>,
    /// Take the synthetic prop out of view: START:DURATION in seconds.
    #[arg(long)]
    pub away: Option<Away>,
}

impl SourceArgs {
    pub fn spec(&self) -> Result<SourceSpec> {
        let mut spec: SourceSpec = self.source.parse()?;
        if let SourceSpec::Synthetic(o) = &mut spec {
            if let Some(s) = self.scene {
                o.scene = s;
            }
            o.away = self.away;
        }
        Ok(spec)
    }
}

#[derive(clap::Args)]
pub struct TrackArgs {
    /// The prop directory (NAME.vrprop); several: tracked together from one shared camera (the
    /// synthetic source renders them in one scene), on the background threads, each line with
    /// its prop's name.
    #[arg(required = true, num_args = 1..)]
    pub props: Vec<PathBuf>,
    #[command(flatten)]
    pub source: SourceArgs,
    /// Run the network on every K-th frame, the filter extrapolating between (the paper: 2).
    #[arg(long, default_value_t = 1)]
    pub every: u32,
    /// Stop after this many frames (the synthetic source is endless otherwise).
    #[arg(long)]
    pub frames: Option<u64>,
    /// ONNX Runtime threads (0: its default, all cores; 1, the default, is fastest for the
    /// compact network and leaves the other cores to the application).
    #[arg(long, default_value_t = vrprops::track::predict::DEFAULT_THREADS)]
    pub threads: usize,
    /// Where ONNX Runtime runs the network: cpu, cuda or directml (one the loaded ONNX Runtime
    /// library lacks falls back to the CPU, saying why on stderr).
    #[arg(long, value_enum, default_value_t = vrprops::track::ExecutionProvider::Cpu)]
    pub provider: vrprops::track::ExecutionProvider,
    /// Run capture and inference on the background threads (as the C API's start) and sample
    /// the latest state, instead of stepping frame by frame.
    #[arg(long)]
    pub background: bool,
    /// Pace the synthetic source at its frame rate, as a camera.
    #[arg(long)]
    pub realtime: bool,
    /// Frame rate of the camera (30 or 60) or of the synthetic source.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// Print no per-frame lines, only the summary.
    #[arg(long)]
    pub quiet: bool,
    /// Write the summary as JSON to this file too.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// Refine every tracked frame by the depth fit (on) or not (off); default: the prop's
    /// setting (prop.json `track.depth_fit`).
    #[arg(long, value_enum)]
    pub depth_fit: Option<OnOff>,
    /// Divide the light's colour cast out of each frame before it is classified (on, the
    /// default: the palette is the studio's colours, and a warm or cool light moves the
    /// prop's pixels out of it), or trust the camera's white balance (off).
    #[arg(long, value_enum, default_value = "on")]
    pub white_balance: OnOff,
}

#[derive(Subcommand)]
pub enum DatasetAction {
    /// Join shard directories (all of one dataset) into one.
    Merge {
        /// The shard directories.
        #[arg(required = true)]
        parts: Vec<PathBuf>,
        /// Output directory.
        #[arg(short, long)]
        output: PathBuf,
    },
}

#[derive(clap::Args)]
pub struct DatasetArgs {
    /// The model: model.glb from `vrprops blendshapes`, or any mesh (a rigid prop).
    pub model: Option<PathBuf>,
    /// Output directory.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Samples in the whole dataset.
    #[arg(long, default_value_t = 1000)]
    pub count: u64,
    /// Seed: the same seed gives the same bytes (default `vrprops build`'s).
    #[arg(long, default_value_t = BuildConfig::default().seed)]
    pub seed: u64,
    /// Settings (TOML, every key optional: the `[dataset]` of build.toml; docs/stages.md).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Make only part i of N (zero-based), e.g. 0/4; join the parts with `dataset merge`.
    #[arg(long)]
    pub shard: Option<String>,
    /// Finish an interrupted run in the same directory.
    #[arg(long)]
    pub resume: bool,
    /// Also write preview.png beside the dataset: N raw frames next to their network inputs.
    #[arg(long)]
    pub preview: Option<u64>,
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub read: ReadArgs,
}

#[derive(clap::Args)]
pub struct BuildArgs {
    /// The scan: OBJ, PLY, glTF or GLB (textured or vertex-coloured).
    pub mesh: Option<PathBuf>,
    /// The prop folder to write, NAME.vrprop.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Settings (TOML; every key optional: `--print-config` shows them with their defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Overrides the config's kind.
    #[arg(long, value_enum)]
    pub kind: Option<stages::Kind>,
    /// Overrides the training preset.
    #[arg(long, value_enum)]
    pub preset: Option<stages::train::Preset>,
    /// Where to train: cpu, gpu or auto (overrides `[train] device`; default auto).
    #[arg(long, value_enum)]
    pub device: Option<stages::train::TrainDevice>,
    /// Overrides the material's Young's modulus, pascals (soft).
    #[arg(long)]
    pub young: Option<f64>,
    /// Overrides the seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Overrides `[import] scale`: metres per mesh unit (0.001 for a scan in millimetres).
    #[arg(long)]
    pub scale: Option<f32>,
    /// Overrides the training time limit, minutes (0: none).
    #[arg(long)]
    pub time_limit_min: Option<f64>,
    /// The prop's name (default: the output folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Work folder of the stages (default NAME.build beside the output).
    #[arg(long)]
    pub work: Option<PathBuf>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The prop folder (NAME.vrprop).
    pub prop: PathBuf,
    /// Test-set crops, and frames of the tracked sequence.
    #[arg(long, default_value_t = 500)]
    pub count: usize,
    /// Seed of the fresh data (training used the build seed and seed + 1000003).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Run the network every K-th tracked frame.
    #[arg(long, default_value_t = 1)]
    pub every: u32,
    /// ONNX Runtime threads (0: its default, all cores; 1, the default, is fastest for the
    /// compact network and leaves the other cores to the application).
    #[arg(long, default_value_t = vrprops::track::predict::DEFAULT_THREADS)]
    pub threads: usize,
    /// Frames to save as images with an HTML page (0: none).
    #[arg(long, default_value_t = 0)]
    pub images: usize,
    /// Refine each prediction by the depth fit (on, the prop's settings), or the network alone.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    pub depth_fit: OnOff,
    /// Frames of each tracked sequence (default: --count).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Scenes of the tracked sequences, comma-separated: room, studio, wall:COLOUR; the first
    /// is the report's headline.
    #[arg(long, value_delimiter = ',', default_values = ["room", "studio"])]
    pub scene: Vec<Scene>,
    /// Take the prop out of view: START:DURATION in seconds (e.g. 4:2).
    #[arg(long)]
    pub away: Option<Away>,
    /// Report folder (default PROP/report).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output folder (the prop, its work folder, report.html).
    #[arg(short, long, default_value = "demo")]
    pub output: PathBuf,
    /// Training time limit, minutes: 2, so that `scripts/demo.sh` on a fresh clone (its release
    /// build about 11 minutes of it) stays within 15 minutes on 2 cores; the depth fit does most
    /// of the tracking's accuracy (docs/results.md: the 2- and 4-minute networks side by side).
    #[arg(long, default_value_t = 2.0)]
    pub minutes: f64,
    /// Frames of each tracked sequence.
    #[arg(long, default_value_t = 300)]
    pub frames: u64,
    /// Scenes of the tracked sequences, comma-separated: room, studio, wall:COLOUR.
    #[arg(long, value_delimiter = ',', default_values = ["room", "studio"])]
    pub scene: Vec<Scene>,
    /// Take the prop out of view: START:DURATION in seconds (e.g. 4:2).
    #[arg(long)]
    pub away: Option<Away>,
    /// Extra build settings (TOML, as `vrprops build --config`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Progress display.
    #[arg(long, value_enum, default_value_t = ProgressMode::Bar)]
    pub progress: ProgressMode,
}

#[derive(clap::Args)]
pub struct TrainArgs {
    /// A dataset directory (from `vrprops dataset`).
    #[arg(long, conflicts_with = "online")]
    pub dataset: Option<PathBuf>,
    /// Render training samples online from this model (model.glb): no image seen twice.
    #[arg(long)]
    pub online: Option<PathBuf>,
    /// Dataset settings for --online (TOML, as `vrprops dataset --config`); input_size is set
    /// from the network.
    #[arg(long, requires = "online")]
    pub dataset_config: Option<PathBuf>,
    /// Output directory (model.onnx, train.json, checkpoint/).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub settings: stages::train::Settings,
    #[command(flatten)]
    pub overrides: stages::train::Overrides,
    /// Seed (default `vrprops build`'s).
    #[arg(long, default_value_t = BuildConfig::default().seed)]
    pub seed: u64,
    /// Continue from OUTPUT/checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Initial weights: a torchvision ResNet .pth or .safetensors (ImageNet).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// With --online: also measure the network refined by the depth fit on the test samples.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    pub depth_fit: OnOff,
    #[command(flatten)]
    pub run: RunArgs,
}
