//! The `vrprops` command-line tool: one subcommand per pipeline stage.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use vrprops::align::{align_set, icp, icp_set, Cloud, IcpOptions, Reference};
use vrprops::blendshape::{validate_rig, PcaOptions};
use vrprops::build::{BlendshapesSection, ImportSection, SimulateSection};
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

/// The import stage's own settings: its defaults are `vrprops build`'s `[import]` (it
/// recentres), while the commands that read an already imported mesh keep its frame.
#[derive(clap::Args, Clone)]
struct ImportStageArgs {
    /// Multiply every coordinate by this factor (0.001 for a scan in millimetres).
    #[arg(long, default_value_t = ImportSection::default().scale)]
    scale: f32,
    /// Move the bounding-box centre to the origin (`--recentre false` keeps the scan's origin).
    #[arg(long, default_value_t = ImportSection::default().recentre, num_args = 0..=1,
          default_missing_value = "true", action = clap::ArgAction::Set)]
    recentre: bool,
    /// Base-colour texture image (PNG/JPEG) for a mesh whose file names none (OBJ without MTL).
    #[arg(long)]
    texture: Option<PathBuf>,
}

impl From<ImportStageArgs> for ImportArgs {
    fn from(a: ImportStageArgs) -> Self {
        ImportArgs {
            scale: a.scale,
            recentre: a.recentre,
            texture: a.texture,
        }
    }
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
        import: ImportStageArgs,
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
        /// Random mode: the seed (same seed, same bytes; default `vrprops build`'s).
        #[arg(long, default_value_t = vrprops::build::BuildConfig::default().seed)]
        seed: u64,
        /// Output .npy file.
        #[arg(short, long)]
        output: PathBuf,
        /// Grid cells along the longest side (default: the scenario's, else 16; random mode as
        /// `vrprops build`'s `[simulate] resolution`, 12).
        #[arg(long)]
        resolution: Option<usize>,
        /// Random mode: Young's modulus, Pa (the defaults of random mode are `vrprops build`'s
        /// `[simulate]`).
        #[arg(long, default_value_t = SimulateSection::default().young_pa)]
        young: f64,
        /// Random mode: Poisson ratio (at most 0.49).
        #[arg(long, default_value_t = SimulateSection::default().poisson)]
        poisson: f64,
        /// Random mode: grip force of a hand, N (caps deformations of stiff objects).
        #[arg(long, default_value_t = SimulateSection::default().hand_force_n)]
        hand_force: f64,
        /// Random mode: cap on an imposed displacement, fraction of the bounding-box diagonal.
        #[arg(long, default_value_t = SimulateSection::default().max_fraction)]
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
    /// Rigid alignment: a deformation set sample by sample (`SET --mesh MESH`, Kabsch on the shared
    /// vertex order by default), or two meshes (`--source A --target B`, ICP-colour by default).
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
        /// Method (default: kabsch for sets, icp-colour for pairs).
        #[arg(long, value_enum)]
        method: Option<AlignMethod>,
        /// Set mode: align each sample to the rest mesh (default: keeps the prop's frame) or to the
        /// first sample (the paper).
        #[arg(long, value_enum, default_value_t = AlignReference::Rest)]
        reference: AlignReference,
        /// ICP: weight of the position term (per bounding-box diagonal).
        #[arg(long, default_value_t = vrprops::align::IcpOptions::default().alpha)]
        alpha: f64,
        /// ICP-colour: weight of the colour term (per RGB-cube diagonal).
        #[arg(long, default_value_t = vrprops::align::IcpOptions::default().beta)]
        beta: f64,
        /// ICP: iteration cap.
        #[arg(long, default_value_t = vrprops::align::IcpOptions::default().max_iterations)]
        max_iterations: usize,
        #[command(flatten)]
        import: ImportArgs,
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
        /// Use an artist-made rig instead: a glTF/GLB that already has morph targets (validated and
        /// copied to the output).
        #[arg(long, conflicts_with_all = ["aligned", "mesh"])]
        from_gltf: Option<PathBuf>,
        /// Output GLB.
        #[arg(short, long)]
        output: PathBuf,
        /// Fraction of the variance to keep (`vrprops build`'s `[blendshapes]` default).
        #[arg(long, default_value_t = BlendshapesSection::default().variance)]
        variance: f64,
        /// Cap on the number of components.
        #[arg(long, default_value_t = BlendshapesSection::default().max_components)]
        max_components: usize,
        /// Fraction of samples (the last ones) held out to measure reconstruction.
        #[arg(long, default_value_t = PcaOptions::default().held_out)]
        held_out: f64,
        /// Seed of the randomised SVD (default `vrprops build`'s).
        #[arg(long, default_value_t = vrprops::build::BuildConfig::default().seed)]
        seed: u64,
        #[command(flatten)]
        import: ImportArgs,
    },
    /// Render a prop at a pose as the D435 colour camera sees it (RGB, optional depth and mask).
    Render {
        /// The model (GLB with morph targets, or any mesh).
        model: PathBuf,
        /// Object-to-camera rotation as a quaternion qx,qy,qz,qw (normalised here).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.0, 0.0, 0.0, 1.0])]
        rotation: Vec<f32>,
        /// Object-to-camera translation x,y,z in metres (camera frame: x right, y down, z forward).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.0, 0.0, 0.5])]
        translation: Vec<f32>,
        /// Morph-target weights w1,w2,... in [0, 1].
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        weights: Vec<f32>,
        /// Output RGB PNG.
        #[arg(short, long)]
        output: PathBuf,
        /// Output 16-bit depth PNG (millimetres).
        #[arg(long)]
        depth: Option<PathBuf>,
        /// Output mask PNG.
        #[arg(long)]
        mask: Option<PathBuf>,
        #[command(flatten)]
        import: ImportArgs,
    },
    /// Find the object's colour classes (the preprocessing palette) by clustering the colours of
    /// its texture or vertex colours, or of a captured frame; write it as JSON and a swatch PNG
    /// (top: the colour under full light, bottom: the paint of flattened images).
    Palette {
        /// The model (its texture or vertex colours are clustered); not needed with --frame.
        model: Option<PathBuf>,
        /// Calibrate from this RGB frame of the real object in front of the green screen.
        #[arg(long)]
        frame: Option<PathBuf>,
        /// With --frame: a mask PNG of the object's pixels (default: not the border's colour).
        #[arg(long, requires = "frame")]
        mask: Option<PathBuf>,
        /// Most classes.
        #[arg(long, default_value_t = 8)]
        max_classes: usize,
        /// Output palette JSON.
        #[arg(short, long)]
        output: PathBuf,
        /// Output swatch PNG.
        #[arg(long)]
        swatch: Option<PathBuf>,
        /// Seed of the colour sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[command(flatten)]
        import: ImportArgs,
    },
    /// Segment, flatten, crop and resize one RGB frame with a palette: the network's input, as
    /// training and tracking make it.
    Preprocess {
        /// The RGB frame (PNG/JPEG).
        image: PathBuf,
        /// The palette JSON (from `vrprops palette`).
        #[arg(long)]
        palette: PathBuf,
        /// Crop rule: adaptive:FACTOR (default adaptive:1.3) or fixed:PIXELS (the paper: fixed:384).
        #[arg(long, default_value = "adaptive:1.3")]
        crop: String,
        /// How object pixels are painted: flat (the class colour, the paper) or shaded.
        #[arg(long, value_enum, default_value = "flat")]
        paint: PaintArg,
        /// Network input side, pixels.
        #[arg(long, default_value_t = 128)]
        size: u32,
        /// Output crop PNG.
        #[arg(short, long)]
        output: PathBuf,
        /// Output full-frame mask PNG.
        #[arg(long)]
        mask: Option<PathBuf>,
    },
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
        /// The dataset settings of the run (TOML, as given to `train --dataset-config`).
        #[arg(long)]
        dataset_config: Option<PathBuf>,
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
    /// kept with a hash of their inputs and settings and skipped when unchanged; an interrupted
    /// training continues from its last epoch. Needs a build with `--features train`.
    Build(Box<BuildArgs>),
    /// Measure a prop on fresh synthetic data (test crops and a tracked sequence): MSE per
    /// standardised parameter, weight MAE, rotation, position and vertex errors, fps; writes
    /// eval.json and SVG plots to PROP/report/ (or -o).
    Eval(Box<EvalArgs>),
    /// The main job on the built-in object: build the soft sponge prop (compact preset), track a
    /// synthetic sequence through the real tracker, and write OUT/report.html with images.
    /// Later runs reuse the built prop.
    Demo(Box<DemoArgs>),
    /// Write the frames of a source to an image folder (color_NNNNNN.png, depth_NNNNNN.png,
    /// intrinsics.json), e.g. a synthetic recording with known ground truth.
    Record {
        /// The prop (for the synthetic source).
        prop: PathBuf,
        /// realsense[:SERIAL], bag:FILE, images:DIR or synthetic[:SEED].
        #[arg(long, default_value = "synthetic")]
        source: String,
        /// Frames to write.
        #[arg(long, default_value_t = 60)]
        frames: u64,
        /// Scene of the synthetic source (overrides synthetic:SEED:SCENE).
        #[arg(long)]
        scene: Option<vrprops::capture::scene::Scene>,
        /// Take the synthetic prop out of view: START:DURATION in seconds.
        #[arg(long)]
        away: Option<vrprops::capture::synthetic::Away>,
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
struct TrackArgs {
    /// The prop directory (NAME.vrprop).
    prop: PathBuf,
    /// realsense[:SERIAL], bag:FILE, images:DIR or synthetic[:SEED].
    #[arg(long, default_value = "synthetic")]
    source: String,
    /// Run the network on every K-th frame, the filter extrapolating between (the paper: 2).
    #[arg(long, default_value_t = 1)]
    every: u32,
    /// Stop after this many frames (the synthetic source is endless otherwise).
    #[arg(long)]
    frames: Option<u64>,
    /// ONNX Runtime threads (0: its default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Run capture and inference on the background threads (as the C API's start) and sample
    /// the latest state, instead of stepping frame by frame.
    #[arg(long)]
    background: bool,
    /// Pace the synthetic source at its frame rate, as a camera.
    #[arg(long)]
    realtime: bool,
    /// Frame rate of the camera (30 or 60) or of the synthetic source.
    #[arg(long, default_value_t = 30)]
    fps: u32,
    /// Print no per-frame lines, only the summary.
    #[arg(long)]
    quiet: bool,
    /// Write the summary as JSON to this file too.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Scene of the synthetic source (overrides synthetic:SEED:SCENE): studio, room,
    /// wall:COLOUR.
    #[arg(long)]
    scene: Option<vrprops::capture::scene::Scene>,
    /// Take the synthetic prop out of view: START:DURATION in seconds.
    #[arg(long)]
    away: Option<vrprops::capture::synthetic::Away>,
    /// Refine every tracked frame by the depth fit (on) or not (off); default: the prop's
    /// setting (prop.json `track.depth_fit`, on unless its build.toml said otherwise).
    #[arg(long, value_enum)]
    depth_fit: Option<OnOff>,
}

#[derive(clap::Args)]
struct DatasetArgs {
    /// The model: model.glb from `vrprops blendshapes` (a mean mesh with pc1+, pc1-, ...), or
    /// any mesh (a rigid prop).
    model: Option<PathBuf>,
    /// Output directory.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Samples in the whole dataset.
    #[arg(long, default_value_t = 1000)]
    count: u64,
    /// Seed: the same seed gives the same bytes (default `vrprops build`'s).
    #[arg(long, default_value_t = vrprops::build::BuildConfig::default().seed)]
    seed: u64,
    /// Settings (TOML, every key optional; see README).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Make only part i of N (zero-based), e.g. 0/4; join the parts with `dataset merge`.
    #[arg(long)]
    shard: Option<String>,
    /// Finish an interrupted run in the same directory.
    #[arg(long)]
    resume: bool,
    /// Also write preview.png beside the dataset: N raw frames next to their network inputs.
    #[arg(long)]
    preview: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Progress display.
    #[arg(long, value_enum, default_value_t = Progress::Bar)]
    progress: Progress,
    #[command(flatten)]
    import: ImportArgs,
}

#[derive(clap::Args)]
struct BuildArgs {
    /// The scan: OBJ, PLY, glTF or GLB (textured or vertex-coloured).
    mesh: Option<PathBuf>,
    /// The prop folder to write, NAME.vrprop.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Settings (TOML; every key optional: `--print-config` shows them with their defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Overrides the config's kind: rigid (0 blendshapes) or soft.
    #[arg(long)]
    kind: Option<String>,
    /// Overrides the training preset: compact (CPU), paper (ResNet-34, 384 px; for a GPU), tiny.
    #[arg(long)]
    preset: Option<String>,
    /// Overrides the material's Young's modulus, pascals (soft).
    #[arg(long)]
    young: Option<f64>,
    /// Overrides the seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Overrides `[import] scale`: metres per mesh unit (0.001 for a scan in millimetres).
    #[arg(long)]
    scale: Option<f32>,
    /// Overrides the training time limit, minutes (0: none).
    #[arg(long)]
    time_limit_min: Option<f64>,
    /// The prop's name (default: the output folder's name).
    #[arg(long)]
    name: Option<String>,
    /// Work folder of the stages (default NAME.build beside the output).
    #[arg(long)]
    work: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    print_config: bool,
    /// Progress display: bar (terminal), json (one line per report: stage, fraction, overall,
    /// eta_s, message; for the Unity editor), none.
    #[arg(long, value_enum, default_value_t = Progress::Bar)]
    progress: Progress,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// The prop folder (NAME.vrprop).
    prop: PathBuf,
    /// Test-set crops, and frames of the tracked sequence.
    #[arg(long, default_value_t = 500)]
    count: usize,
    /// Seed of the fresh data (training used the build seed and seed + 1000003).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Run the network every K-th tracked frame.
    #[arg(long, default_value_t = 1)]
    every: u32,
    /// ONNX Runtime threads (0: its default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Frames to save as images with an HTML page (0: none).
    #[arg(long, default_value_t = 0)]
    images: usize,
    /// Refine each prediction by fitting the prop's shape model to the depth (on), or measure
    /// the network alone (off).
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    depth_fit: OnOff,
    /// Frames of each tracked sequence (default: --count).
    #[arg(long)]
    frames: Option<u64>,
    /// Scenes of the tracked sequences, comma-separated: room (clutter, hands, changing light,
    /// D435 artefacts), studio (the green wall), wall:COLOUR (grey, white, black, beige or
    /// RRGGBB); the first is the report's headline.
    #[arg(long, value_delimiter = ',', default_values = ["room", "studio"])]
    scene: Vec<vrprops::capture::scene::Scene>,
    /// Take the prop out of view: START:DURATION in seconds (e.g. 4:2).
    #[arg(long)]
    away: Option<vrprops::capture::synthetic::Away>,
    /// Report folder (default PROP/report).
    #[arg(short, long)]
    output: Option<PathBuf>,
}

/// A switch.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum OnOff {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

#[derive(clap::Args)]
struct DemoArgs {
    /// Output folder (the prop, its work folder, report.html).
    #[arg(short, long, default_value = "demo")]
    output: PathBuf,
    /// Training time limit, minutes: with the release build of a fresh clone (about 9 minutes
    /// on 2 cores) `scripts/demo.sh` stays within 15 minutes (measured: 14.4 with 5 minutes).
    #[arg(long, default_value_t = 4.0)]
    minutes: f64,
    /// Frames of each tracked sequence.
    #[arg(long, default_value_t = 300)]
    frames: u64,
    /// Scenes of the tracked sequences, comma-separated: room (clutter, hands, changing light,
    /// D435 artefacts), studio (the green wall), wall:COLOUR (grey, white, black, beige or
    /// RRGGBB); the first is the report's headline.
    #[arg(long, value_delimiter = ',', default_values = ["room", "studio"])]
    scene: Vec<vrprops::capture::scene::Scene>,
    /// Take the prop out of view: START:DURATION in seconds (e.g. 4:2).
    #[arg(long)]
    away: Option<vrprops::capture::synthetic::Away>,
    /// Extra build settings (TOML, as `vrprops build --config`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Progress display.
    #[arg(long, value_enum, default_value_t = Progress::Bar)]
    progress: Progress,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// A dataset directory (from `vrprops dataset`).
    #[arg(long, conflicts_with = "online")]
    dataset: Option<PathBuf>,
    /// Render training samples online from this model (model.glb): no image seen twice.
    #[arg(long)]
    online: Option<PathBuf>,
    /// Dataset settings for --online (TOML, as `vrprops dataset --config`); input_size is set
    /// from the preset.
    #[arg(long, requires = "online")]
    dataset_config: Option<PathBuf>,
    /// Preset: tiny (seconds), compact (CPU default), paper (ResNet-34, 384 px, SGD; for a GPU).
    #[arg(long, default_value = "compact")]
    preset: String,
    /// Output directory (model.onnx, train.json, checkpoint/).
    #[arg(short, long)]
    output: PathBuf,
    /// Continue from OUTPUT/checkpoint.
    #[arg(long)]
    resume: bool,
    /// Initial weights: a torchvision ResNet .pth or .safetensors (ImageNet).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Seed (default `vrprops build`'s).
    #[arg(long, default_value_t = vrprops::build::BuildConfig::default().seed)]
    seed: u64,
    /// Override the preset's epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Override the preset's time limit, minutes (0: none).
    #[arg(long)]
    time_limit_min: Option<f64>,
    /// Override the rotation representation: 6d or 9.
    #[arg(long)]
    rotation: Option<String>,
    /// Override the rotation frame: ray (relative to the viewing ray through the crop centre,
    /// the default) or camera (the paper).
    #[arg(long)]
    rotation_frame: Option<String>,
    /// Online rotation curriculum START_DEG:EPOCHS: training rotations start within START_DEG
    /// of the model's orientation and widen to the full range over EPOCHS epochs.
    #[arg(long)]
    curriculum: Option<String>,
    /// Override the learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Override the batch size.
    #[arg(long)]
    batch: Option<usize>,
    /// Override the training samples per epoch (online).
    #[arg(long)]
    epoch_samples: Option<usize>,
    /// Override the validation samples.
    #[arg(long)]
    val_samples: Option<usize>,
    /// Override the online producer threads.
    #[arg(long)]
    producers: Option<usize>,
    /// Override the network: blocks per stage, e.g. 1,1,1,1 or 2,2,2,2.
    #[arg(long, value_delimiter = ',')]
    blocks: Option<Vec<usize>>,
    /// Override the base width.
    #[arg(long)]
    width: Option<usize>,
    /// Override the input size.
    #[arg(long)]
    input_size: Option<usize>,
    /// Override the head: pool (global average pool + linear, torchvision), spatial (the last
    /// feature map flattened into the linear layer) or mlp (pool, a hidden ReLU layer, linear).
    #[arg(long, value_enum)]
    head: Option<HeadArg>,
    /// Worker threads for training and rendering (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// With --online: after training, measure model.onnx through ONNX Runtime on this many fresh
    /// samples of another seed (written to OUTPUT/test.json).
    #[arg(long, default_value_t = 500)]
    test_samples: usize,
    /// With --online: also measure the network refined by the depth fit on the test samples (the
    /// tracker's default path).
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    depth_fit: OnOff,
    /// Progress display.
    #[arg(long, value_enum, default_value_t = Progress::Bar)]
    progress: Progress,
}

/// Mean of `v`, 0 when empty (a rigid prop has no weights).
#[cfg_attr(not(feature = "train"), allow(dead_code))]
fn mean_or_zero(v: &[f32]) -> f32 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f32>() / v.len() as f32
    }
}

#[cfg(not(feature = "train"))]
fn train_cmd(_a: TrainArgs) -> Result<()> {
    bail!(
        "this vrprops was built without the trainer; build it with `cargo build --release --features train`"
    )
}

#[cfg(feature = "train")]
fn train_cmd(a: TrainArgs) -> Result<()> {
    use vrprops::train::{self, Data, TrainConfig};
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting --threads")?;
    }
    let mut cfg = TrainConfig::preset(&a.preset)?;
    cfg.seed = a.seed;
    if let Some(e) = a.epochs {
        cfg.epochs = e;
    }
    if let Some(t) = a.time_limit_min {
        cfg.time_limit_s = (t > 0.0).then_some(t * 60.0);
    }
    if let Some(r) = &a.rotation {
        cfg.rotation = match r.as_str() {
            "6d" => vrprops::track::RotationRepr::SixD,
            "9" => vrprops::track::RotationRepr::Matrix9,
            o => bail!("--rotation {o}: use 6d or 9"),
        };
    }
    if let Some(c) = &a.curriculum {
        let (d, e) = c
            .split_once(':')
            .context("--curriculum takes START_DEG:EPOCHS, e.g. 30:12")?;
        cfg.curriculum_start_deg = Some(d.parse().context("--curriculum START_DEG")?);
        cfg.curriculum_epochs = e.parse().context("--curriculum EPOCHS")?;
    }
    if let Some(f) = &a.rotation_frame {
        cfg.frame = match f.as_str() {
            "ray" => vrprops::track::RotationFrame::Ray,
            "camera" => vrprops::track::RotationFrame::Camera,
            o => bail!("--rotation-frame {o}: use ray or camera"),
        };
    }
    if let Some(lr) = a.lr {
        cfg.optimiser = match cfg.optimiser {
            train::Optimiser::Adam { .. } => train::Optimiser::Adam { lr },
            train::Optimiser::Sgd { momentum, .. } => train::Optimiser::Sgd { lr, momentum },
        };
    }
    if let Some(b) = a.batch {
        cfg.batch = b;
    }
    if let Some(v) = a.epoch_samples {
        cfg.epoch_samples = v;
    }
    if let Some(v) = a.val_samples {
        cfg.val_samples = v;
    }
    if let Some(v) = a.producers {
        cfg.producers = v;
    }
    if let Some(b) = &a.blocks {
        if b.len() != 4 {
            bail!("--blocks takes four numbers, e.g. 2,2,2,2");
        }
        cfg.net.blocks = [b[0], b[1], b[2], b[3]];
    }
    if let Some(h) = a.head {
        cfg.net.head = match h {
            HeadArg::Pool => vrprops::train::Head::Pool,
            HeadArg::Spatial => vrprops::train::Head::Spatial,
            HeadArg::Mlp => vrprops::train::Head::Mlp,
        };
    }
    if let Some(w) = a.width {
        cfg.net.width = w;
    }
    if let Some(s) = a.input_size {
        cfg.net.input_size = s;
    }
    let mut test_gen = None;
    let data = match (&a.dataset, &a.online) {
        (Some(d), None) => Data::Offline(d.clone()),
        (None, Some(m)) => {
            let mut dc = match &a.dataset_config {
                Some(p) => vrprops::dataset::DatasetConfig::from_toml(p)?,
                None => vrprops::dataset::DatasetConfig::default(),
            };
            dc.input_size = cfg.net.input_size as u32;
            let mesh = load(
                m,
                ImportArgs {
                    scale: 1.0,
                    recentre: false,
                    texture: None,
                },
            )?;
            let g = vrprops::dataset::Generator::new(&mesh, &dc, a.seed)?;
            if a.test_samples > 0 {
                test_gen = Some(vrprops::track::eval::test_generator(
                    &mesh, &dc, &g, a.seed,
                )?);
            }
            Data::Online(std::sync::Arc::new(g))
        }
        _ => bail!("give --dataset DIR or --online MODEL.glb"),
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "train epoch {prefix} [{bar:30}] {pos}/{len} steps, loss {msg}, ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    if a.progress != Progress::Bar {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let json = a.progress == Progress::Json;
    let t0 = std::time::Instant::now();
    let epochs = cfg.epochs;
    let report = train::train(
        &cfg,
        data,
        &a.output,
        a.resume,
        a.init.as_deref(),
        &mut |p| match p {
            train::Progress::Step {
                epoch,
                step,
                steps,
                loss,
            } => {
                bar.set_length(steps as u64);
                bar.set_position(step as u64);
                bar.set_prefix(format!("{epoch}/{epochs}"));
                bar.set_message(format!("{loss:.4}"));
                if json && (step % 10 == 0 || step == steps) {
                    let frac = ((epoch - 1) as f64 + step as f64 / steps as f64) / epochs as f64;
                    let e = vrprops::progress::Event::new(
                        "train",
                        frac,
                        frac,
                        None,
                        format!("epoch {epoch}/{epochs}, step {step}/{steps}, loss {loss:.4}"),
                    )
                    .with_detail(serde_json::json!({"epoch": epoch, "step": step, "steps": steps, "loss": loss, "elapsed_s": t0.elapsed().as_secs_f64()}));
                    println!("{}", e.json_line());
                }
            }
            train::Progress::Epoch(m) => {
                bar.suspend(|| {
                eprintln!(
                    "epoch {}: train loss {:.4}, val MSE/param {:.4}, rotation median {:.2} deg (p90 {:.2}), weight MAE {:.4}, {:.1} img/s, lr {:.2e}, {:.0} s",
                    m.epoch, m.train_loss, m.mse_per_param, m.rotation_median_deg, m.rotation_p90_deg,
                    mean_or_zero(&m.weight_mae),
                    m.images_per_s, m.lr, m.elapsed_s
                )
            });
                if json {
                    let frac = m.epoch as f64 / epochs.max(1) as f64;
                    let e = vrprops::progress::Event::new(
                        "train",
                        frac,
                        frac,
                        None,
                        format!("epoch {}: val MSE/param {:.4}", m.epoch, m.mse_per_param),
                    )
                    .with_detail(serde_json::json!({"epoch_metrics": m}));
                    println!("{}", e.json_line());
                }
            }
        },
    )?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} (best epoch {}, stopped: {})",
        a.output.join("model.onnx").display(),
        report.best_epoch,
        report.stopped
    );
    if let Some(g) = test_gen {
        let fit = (a.depth_fit == OnOff::On).then(vrprops::track::refine::RefineOptions::default);
        let m = vrprops::track::eval::measure_run(
            &a.output,
            &report.layout,
            &g,
            a.test_samples,
            fit.as_ref(),
        )
        .map_err(|e| anyhow::anyhow!("test set: {e}"))?;
        eprintln!(
            "test set ({} fresh samples, seed {}, ONNX Runtime): MSE per standardised parameter {:.4}, rotation median {:.2} deg (p90 {:.2}), mean weight MAE {:.4}, {:.2} ms per prediction",
            m.samples, m.seed, m.mse_per_param, m.rotation_median_deg, m.rotation_p90_deg,
            mean_or_zero(&m.weight_mae), m.predict_ms
        );
        if let Some(f) = &m.depth_fit {
            eprintln!(
                "test set with the depth fit: MSE per standardised parameter {:.4}, rotation median {:.2} deg (p90 {:.2}), position median {:.2} mm, mean weight MAE {:.4}, {:.1} ms per fit",
                f.mse_per_param, f.rotation_median_deg, f.rotation_p90_deg, f.position_median_mm,
                mean_or_zero(&f.weight_mae), f.fit_ms
            );
        }
        println!("{}", serde_json::to_string(&m)?);
    }
    Ok(())
}

#[derive(Subcommand)]
enum DatasetAction {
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

fn save_png(path: &Path, img: image::DynamicImage) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )?;
    vrprops::fsio::write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))
}

fn parse_crop(s: &str) -> Result<vrprops::vision::CropRule> {
    use vrprops::vision::CropRule;
    match s.split_once(':') {
        Some(("adaptive", f)) => Ok(CropRule::Adaptive(
            f.parse()
                .with_context(|| format!("--crop {s}: bad factor"))?,
        )),
        Some(("fixed", p)) => Ok(CropRule::Fixed(
            p.parse().with_context(|| format!("--crop {s}: bad side"))?,
        )),
        _ => bail!("--crop {s}: use adaptive:FACTOR or fixed:PIXELS"),
    }
}

fn progress_reporter(
    stage: &'static str,
    total: u64,
    mode: Progress,
) -> (indicatif::ProgressBar, impl Fn(u64, u64)) {
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{stage} [{{bar:40}}] {{pos}}/{{len}}, {{per_sec}}, ETA {{eta}}"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    if mode != Progress::Bar {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let t0 = std::time::Instant::now();
    let b = bar.clone();
    let f = move |done: u64, total: u64| {
        b.set_position(done);
        if mode == Progress::Json {
            let e = vrprops::progress::Event::count(stage, done, total, t0.elapsed().as_secs_f64());
            println!("{}", e.json_line());
        }
    };
    (bar, f)
}

fn load(path: &Path, import: ImportArgs) -> Result<mesh::Mesh> {
    let imported = mesh::load(path, &import.into())?;
    for w in &imported.warnings {
        eprintln!("warning: {w}");
    }
    Ok(imported.mesh)
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AlignMethod {
    Kabsch,
    IcpColour,
    Icp,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AlignReference {
    Rest,
    First,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
#[cfg_attr(not(feature = "train"), allow(dead_code))]
enum HeadArg {
    Pool,
    Spatial,
    Mlp,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum PaintArg {
    Flat,
    Shaded,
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
            let m = load(&mesh, import.into())?;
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
                        resolution: resolution.unwrap_or(SimulateSection::default().resolution),
                        material: fem::Material { young, poisson },
                        intensity: Intensity {
                            hand_force,
                            max_fraction,
                        },
                        solver: fem::SolveOptions::random_batch(),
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
                    let report =
                        fem::batch::run_random(&m, &config, &output, resume, &|done, total| {
                            bar.set_position(done as u64);
                            if progress == Progress::Json {
                                let e = vrprops::progress::Event::count(
                                    "simulate",
                                    done as u64,
                                    total as u64,
                                    t0.elapsed().as_secs_f64(),
                                );
                                println!("{}", e.json_line());
                            }
                        })?;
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
        Command::Align {
            set,
            mesh: mesh_path,
            source,
            target,
            output,
            method,
            reference,
            alpha,
            beta,
            max_iterations,
            import,
        } => {
            let icp_opts = |m: AlignMethod| IcpOptions {
                alpha,
                beta: if m == AlignMethod::Icp { 0.0 } else { beta },
                max_iterations,
                ..IcpOptions::default()
            };
            match (set, source, target) {
                (Some(set), _, _) => {
                    let mesh_path = mesh_path.context("set mode needs --mesh (the prop mesh of the set)")?;
                    let m = load(&mesh_path, import)?;
                    let a = vrprops::npy::read(&set)?;
                    let v = m.positions.len();
                    if a.shape.len() != 3 || a.shape[0] == 0 || a.shape[1] != v || a.shape[2] != 3 {
                        bail!("{} has shape {:?}; expected [K, {v}, 3] with K >= 1 for {}", set.display(), a.shape, mesh_path.display());
                    }
                    let rest: Vec<nalgebra::Vector3<f64>> = m.positions.iter().map(|p| p.cast()).collect();
                    let r = match reference { AlignReference::Rest => Reference::Rest, AlignReference::First => Reference::First };
                    let t0 = std::time::Instant::now();
                    let (aligned, rms) = match method.unwrap_or(AlignMethod::Kabsch) {
                        AlignMethod::Kabsch => align_set(&a.data, v, &rest, r)?,
                        m_ => {
                            let reference_cloud = match r {
                                Reference::Rest => Cloud::from_mesh(&m),
                                Reference::First => Cloud { points: a.data[..3 * v].chunks_exact(3).map(|c| nalgebra::Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64)).collect(), colours: m.position_colours().unwrap_or_default() },
                            };
                            icp_set(&a.data, v, &reference_cloud, &icp_opts(m_), &mut |_, _| {})?
                        }
                    };
                    vrprops::npy::write(&output, &a.shape, &aligned)?;
                    let mean_rms = rms.iter().sum::<f64>() / rms.len().max(1) as f64;
                    eprintln!("wrote {} ({} samples aligned in {:.2} s; mean RMS to the reference {:.3} mm)", output.display(), a.shape[0], t0.elapsed().as_secs_f64(), 1000.0 * mean_rms);
                }
                (None, Some(source), Some(target)) => {
                    let opts: ImportOptions = import.into();
                    let a = Cloud::load(&source, &opts)?;
                    let b = Cloud::load(&target, &opts)?;
                    let m_ = method.unwrap_or(AlignMethod::IcpColour);
                    if m_ == AlignMethod::Kabsch {
                        bail!("kabsch needs known correspondences (a deformation set); use --method icp-colour or icp for two meshes");
                    }
                    let res = icp(&a, &b, &icp_opts(m_))?;
                    let j = serde_json::json!({
                        "source": source, "target": target,
                        "method": if m_ == AlignMethod::Icp { "icp" } else { "icp-colour" },
                        "alpha": alpha, "beta": if m_ == AlignMethod::Icp { 0.0 } else { beta },
                        "matrix": res.transform.rows(), "rms_m": res.rms, "iterations": res.iterations, "fitness": res.fitness,
                        "rotation_degrees": res.transform.angle_degrees(),
                    });
                    vrprops::fsio::write_atomic(&output, serde_json::to_string_pretty(&j)?.as_bytes()).with_context(|| format!("writing {}", output.display()))?;
                    eprintln!("wrote {} (rotation {:.2} deg, RMS {:.3} mm, {} iterations, fitness {:.3})", output.display(), res.transform.angle_degrees(), 1000.0 * res.rms, res.iterations, res.fitness);
                }
                _ => bail!("give a deformation set (SET --mesh MESH) or two meshes (--source A --target B)"),
            }
        }
        Command::Blendshapes {
            from_gltf: Some(rig),
            output,
            import,
            ..
        } => {
            let m = load(&rig, import)?;
            let report = validate_rig(&m)?;
            mesh::save(&m, &output)?;
            let json_path = output.with_file_name("blendshapes.json");
            let j = serde_json::json!({"source": rig, "artist_rig": true, "target_names": report.target_names, "max_displacement_m": report.max_displacement});
            vrprops::fsio::write_atomic(&json_path, serde_json::to_string_pretty(&j)?.as_bytes())
                .with_context(|| format!("writing {}", json_path.display()))?;
            eprintln!(
                "wrote {} (artist rig with {} morph targets: {})",
                output.display(),
                report.target_names.len(),
                report.target_names.join(", ")
            );
        }
        Command::Blendshapes {
            aligned,
            mesh: mesh_path,
            output,
            variance,
            max_components,
            held_out,
            seed,
            import,
            ..
        } => {
            let (Some(aligned), Some(mesh_path)) = (aligned, mesh_path) else {
                bail!("give ALIGNED --mesh MESH, or --from-gltf RIG")
            };
            let m = load(&mesh_path, import)?;
            let a = vrprops::npy::read(&aligned)?;
            let opts = PcaOptions {
                variance,
                max_components,
                held_out,
                seed,
                ..PcaOptions::default()
            };
            let t0 = std::time::Instant::now();
            let (model, report) = vrprops::blendshape::run_stage(&m, &a.data, &a.shape, &opts)
                .with_context(|| format!("{} for {}", aligned.display(), mesh_path.display()))?;
            let seconds = t0.elapsed().as_secs_f64();
            mesh::save(&model, &output)?;
            let json_path = output.with_file_name("blendshapes.json");
            vrprops::fsio::write_atomic(
                &json_path,
                serde_json::to_string_pretty(&report)?.as_bytes(),
            )
            .with_context(|| format!("writing {}", json_path.display()))?;
            let rms = report.reconstruction_rms_m;
            eprintln!(
                "wrote {} ({} components keep {:.1}% of the variance; reconstruction RMS train {:.3} mm, held-out {:.3} mm; {seconds:.2} s, {:.0} MB working set)",
                output.display(), report.components, 100.0 * report.variance_kept, 1000.0 * rms.train, 1000.0 * rms.held_out.unwrap_or(f64::NAN), report.working_bytes as f64 / 1e6
            );
        }
        Command::Render {
            model,
            rotation,
            translation,
            weights,
            output,
            depth,
            mask,
            import,
        } => {
            if rotation.len() != 4 || translation.len() != 3 {
                bail!("--rotation takes qx,qy,qz,qw and --translation x,y,z");
            }
            let m = load(&model, import)?;
            let q = nalgebra::Quaternion::new(rotation[3], rotation[0], rotation[1], rotation[2]);
            if !(q.norm() > 1e-6 && q.norm().is_finite()) {
                bail!("--rotation {rotation:?} is not a rotation quaternion (qx,qy,qz,qw)");
            }
            let pose = vrprops::render::Pose {
                rotation: vrprops::math::Quat::from_quaternion(q),
                translation: vrprops::math::Vec3::new(
                    translation[0],
                    translation[1],
                    translation[2],
                ),
            };
            let k = vrprops::camera::Intrinsics::d435_colour();
            let p = vrprops::render::deform(&m, &weights)?;
            let f = vrprops::render::render(
                &m,
                Some(&p),
                &pose,
                &k,
                &vrprops::render::RenderOptions::default(),
            )?;
            let save = save_png;
            let rgb = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone())
                .context("frame size")?;
            save(&output, rgb.into())?;
            if let Some(d) = depth {
                let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
                    f.width,
                    f.height,
                    f.depth.clone(),
                )
                .context("frame size")?;
                save(&d, image::DynamicImage::ImageLuma16(img))?;
            }
            if let Some(mk) = mask {
                let img = image::GrayImage::from_raw(f.width, f.height, f.mask.clone())
                    .context("frame size")?;
                save(&mk, img.into())?;
            }
            let covered = f.mask.iter().filter(|&&v| v != 0).count();
            eprintln!(
                "wrote {} ({}x{}, {covered} object pixels)",
                output.display(),
                f.width,
                f.height
            );
        }
        Command::Palette {
            model,
            frame,
            mask,
            max_classes,
            output,
            swatch,
            seed,
            import,
        } => {
            use vrprops::vision::{calibrate_from_frame, calibrate_from_mesh, CalibrateOptions};
            let opt = CalibrateOptions {
                max_classes,
                seed,
                ..CalibrateOptions::default()
            };
            let cal = match (&frame, &model) {
                (Some(f), _) => {
                    let img = image::open(f)
                        .with_context(|| format!("reading {}", f.display()))?
                        .to_rgb8();
                    let m = match &mask {
                        Some(p) => Some(
                            image::open(p)
                                .with_context(|| format!("reading {}", p.display()))?
                                .to_luma8()
                                .into_raw(),
                        ),
                        None => None,
                    };
                    calibrate_from_frame(
                        img.as_raw(),
                        img.width(),
                        img.height(),
                        m.as_deref(),
                        &opt,
                    )?
                }
                (None, Some(m)) => calibrate_from_mesh(&load(m, import)?, &opt)?,
                (None, None) => bail!("give a MODEL or --frame RGB.png"),
            };
            for w in &cal.warnings {
                eprintln!("warning: {w}");
            }
            for (c, share) in cal.palette.classes.iter().zip(&cal.shares) {
                eprintln!(
                    "class '{}': albedo #{:02x}{:02x}{:02x}, {:.1}% of the samples, tolerance {:.0} deg",
                    c.name, c.albedo[0], c.albedo[1], c.albedo[2], 100.0 * share, c.tolerance_deg
                );
            }
            vrprops::fsio::write_atomic(
                &output,
                serde_json::to_string_pretty(&cal.palette)?.as_bytes(),
            )
            .with_context(|| format!("writing {}", output.display()))?;
            if let Some(sw) = swatch {
                save_png(&sw, vrprops::vision::swatch(&cal.palette).into())?;
            }
            println!("{}", serde_json::to_string(&cal)?);
        }
        Command::Preprocess {
            image: img_path,
            palette,
            crop,
            paint,
            size,
            output,
            mask,
        } => {
            let pal: vrprops::vision::Palette = serde_json::from_slice(
                &std::fs::read(&palette)
                    .with_context(|| format!("reading {}", palette.display()))?,
            )
            .with_context(|| format!("{}: not a palette JSON", palette.display()))?;
            let cls = vrprops::vision::Classifier::new(&pal)
                .map_err(|e| anyhow::anyhow!("{}: {e}", palette.display()))?;
            let img = image::open(&img_path)
                .with_context(|| format!("reading {}", img_path.display()))?
                .to_rgb8();
            let rule = parse_crop(&crop)?;
            let p = vrprops::vision::preprocess(
                img.as_raw(),
                img.width(),
                img.height(),
                &cls,
                rule,
                match paint {
                    PaintArg::Flat => vrprops::vision::Paint::Flat,
                    PaintArg::Shaded => vrprops::vision::Paint::Shaded,
                },
                size,
            )?;
            save_png(
                &output,
                image::RgbImage::from_raw(size, size, p.image.clone())
                    .context("crop size")?
                    .into(),
            )?;
            if let Some(m) = mask {
                let seg = vrprops::vision::segment(img.as_raw(), &cls);
                save_png(
                    &m,
                    image::GrayImage::from_raw(img.width(), img.height(), seg)
                        .context("mask size")?
                        .into(),
                )?;
            }
            println!(
                "{}",
                serde_json::json!({"centroid": [p.centroid.x, p.centroid.y], "crop_side": p.crop_side, "object_pixels": p.object_pixels})
            );
        }
        Command::Dataset { action, args } => match action {
            Some(DatasetAction::Merge { parts, output }) => {
                let m = vrprops::dataset::merge(&parts, &output)?;
                eprintln!(
                    "merged {} shards into {} ({} samples)",
                    parts.len(),
                    output.display(),
                    m.count
                );
            }
            None => {
                let DatasetArgs {
                    model,
                    output,
                    count,
                    seed,
                    config,
                    shard,
                    resume,
                    preview,
                    threads,
                    progress,
                    import,
                } = *args;
                let (Some(model), Some(output)) = (model, output) else {
                    bail!("give the MODEL and -o DIR (or `dataset merge PARTS.. -o DIR`)");
                };
                if let Some(t) = threads {
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(t)
                        .build_global()
                        .context("setting --threads")?;
                }
                let cfg = match &config {
                    Some(p) => vrprops::dataset::DatasetConfig::from_toml(p)?,
                    None => vrprops::dataset::DatasetConfig::default(),
                };
                let m = load(&model, import)?;
                let shard = shard
                    .as_deref()
                    .map(vrprops::dataset::Shard::parse)
                    .transpose()?;
                let g = vrprops::dataset::Generator::new(&m, &cfg, seed)?;
                let n = shard.map_or(count, |s| {
                    let r = s.range(count);
                    r.end - r.start
                });
                let (bar, report) = progress_reporter("dataset", n, progress);
                let r =
                    vrprops::dataset::write_dataset(&g, count, &output, shard, resume, &report)?;
                bar.finish_and_clear();
                if let Some(k) = preview {
                    let sheet = vrprops::dataset::preview_sheet(&g, k.min(64), 160)?;
                    save_png(&output.join("preview.png"), sheet.into())?;
                }
                eprintln!(
                    "wrote {} ({} samples, {} resumed, {:.1} samples/s, {} parameters)",
                    output.display(),
                    r.samples,
                    r.resumed,
                    r.samples_per_second,
                    g.parameter_names().len()
                );
                println!("{}", serde_json::to_string(&r)?);
            }
        },
        Command::Train(a) => train_cmd(*a)?,
        Command::Package {
            model,
            run,
            dataset_config,
            name,
            output,
        } => {
            let dc = match &dataset_config {
                Some(p) => vrprops::dataset::DatasetConfig::from_toml(p)?,
                None => vrprops::dataset::DatasetConfig::default(),
            };
            let name = name.unwrap_or_else(|| {
                output
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .unwrap_or("prop")
                    .to_string()
            });
            let m = vrprops::prop::package(
                &model,
                &run,
                &dc,
                &name,
                &output,
                &vrprops::track::refine::TrackSettings::default(),
            )?;
            eprintln!(
                "wrote {} ('{}': {} components, {} outputs, input {}x{}, centroid {:.1} mm behind the surface)",
                output.display(),
                m.name,
                m.layout.components,
                m.layout.len(),
                m.input_size,
                m.input_size,
                1000.0 * m.centroid_offset_m
            );
        }
        Command::Track(a) => track_cmd(*a)?,
        Command::Build(a) => build_cmd(*a)?,
        Command::Eval(a) => eval_cmd(*a)?,
        Command::Demo(a) => demo_cmd(*a)?,
        Command::Record {
            prop,
            source,
            frames,
            scene,
            away,
            output,
        } => {
            let prop = vrprops::prop::load(&prop)?;
            let mut spec: vrprops::capture::SourceSpec = source.parse()?;
            if let vrprops::capture::SourceSpec::Synthetic(o) = &mut spec {
                if let Some(s) = scene {
                    o.scene = s;
                }
                o.away = away;
            }
            let mut src = spec.open(&prop.mesh, &prop.dataset_config())?;
            let fps = src.fps();
            for n in 0..frames {
                let mut f = match src.next_frame(std::time::Duration::from_secs(5)) {
                    Ok(f) => f,
                    Err(vrprops::capture::CaptureError::EndOfStream(_)) => break,
                    Err(e) => return Err(e.into()),
                };
                f.number = n;
                vrprops::capture::images::write_frame(&output, &f, fps)?;
            }
            eprintln!(
                "wrote {} frames of {} to {}",
                frames,
                src.describe(),
                output.display()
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

/// Shows build reports as a bar (overall progress, stage message) or JSON lines.
fn build_progress(
    mode: Progress,
) -> (
    indicatif::ProgressBar,
    impl FnMut(&vrprops::build::BuildEvent),
) {
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "build [{bar:30}] {percent:>3}% {elapsed_precise} | {prefix}: {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    if mode != Progress::Bar {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let b = bar.clone();
    let f = move |e: &vrprops::build::BuildEvent| {
        b.set_position((e.overall * 1000.0) as u64);
        b.set_prefix(e.stage);
        b.set_message(e.message.clone());
        if mode == Progress::Json {
            println!("{}", serde_json::to_string(e).unwrap_or_default());
        }
        if mode == Progress::Bar && (e.message.starts_with("done") || e.message == "up to date") {
            b.suspend(|| eprintln!("{}: {}", e.stage, e.message));
        }
    };
    (bar, f)
}

fn run_build(
    req: &vrprops::build::BuildRequest,
    mode: Progress,
) -> Result<vrprops::build::BuildReport> {
    let (bar, mut f) = build_progress(mode);
    let r = vrprops::build::build(req, &mut f);
    bar.finish_and_clear();
    Ok(r?)
}

fn build_cmd(a: BuildArgs) -> Result<()> {
    use vrprops::build::{BuildConfig, BuildRequest, Kind};
    let mut cfg = match &a.config {
        Some(p) => BuildConfig::from_toml(p)?,
        None => BuildConfig::default(),
    };
    if let Some(k) = &a.kind {
        cfg.kind = match k.as_str() {
            "rigid" => Kind::Rigid,
            "soft" => Kind::Soft,
            o => bail!("--kind {o}: use rigid or soft"),
        };
    }
    if let Some(p) = &a.preset {
        cfg.train.preset = p.clone();
    }
    if let Some(y) = a.young {
        cfg.simulate.young_pa = y;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(s) = a.scale {
        cfg.import.scale = s;
    }
    if let Some(t) = a.time_limit_min {
        cfg.train.time_limit_min = Some(t);
    }
    if let Some(n) = &a.name {
        cfg.name = Some(n.clone());
    }
    if a.print_config {
        print!("{}", cfg.to_toml());
        return Ok(());
    }
    let (Some(mesh), Some(output)) = (a.mesh, a.output) else {
        bail!("give the MESH and -o NAME.vrprop (or --print-config)");
    };
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting --threads")?;
    }
    let req = BuildRequest {
        mesh,
        output,
        work: a.work,
        config: cfg,
    };
    let r = run_build(&req, a.progress)?;
    let ran: Vec<String> = r
        .stages
        .iter()
        .map(|s| {
            if s.skipped {
                format!("{} (kept)", s.stage)
            } else {
                format!("{} {:.0} s", s.stage, s.seconds)
            }
        })
        .collect();
    eprintln!("wrote {} ({})", r.prop.display(), ran.join(", "));
    Ok(())
}

fn print_eval(r: &vrprops::report::EvalReport) {
    eprintln!(
        "{}: test set ({} crops): MSE per standardised parameter {:.3}, rotation median {:.1} deg (p90 {:.1}), mean weight MAE {:.3}, {:.2} ms per prediction",
        r.prop,
        r.test.samples,
        r.test.mse_per_param,
        r.test.rotation_median_deg,
        r.test.rotation_p90_deg,
        mean_or_zero(&r.test.weight_mae),
        r.test.predict_ms
    );
    if let Some(f) = &r.test.depth_fit {
        eprintln!(
            "{}: test set with the depth fit: MSE per standardised parameter {:.3}, rotation median {:.1} deg (p90 {:.1}), position median {:.1} mm (p90 {:.1}), mean weight MAE {:.3}, {:.2} ms per fit, {} not fitted",
            r.prop,
            f.mse_per_param,
            f.rotation_median_deg,
            f.rotation_p90_deg,
            f.position_median_mm,
            f.position_p90_mm,
            mean_or_zero(&f.weight_mae),
            f.fit_ms,
            f.unfitted
        );
    }
    for q in &r.sequences {
        let t = &q.tracking;
        eprintln!(
            "{} ({}): tracking ({} frames, {} valid, {} of {} in view tracked, {} valid out of view): rotation median {:.1} deg (p90 {:.1}), position median {:.1} mm (p90 {:.1}), vertex RMS median {:.2} mm (mean shape {:.2} mm), hand cover median {:.0}%, {:.1} fps (network {:.1} ms)",
            r.prop,
            q.scene,
            t.frames,
            t.valid_frames,
            t.tracked_in_view,
            t.in_view_frames,
            t.valid_out_of_view,
            t.rotation_deg.median,
            t.rotation_deg.p90,
            t.position_mm.median,
            t.position_mm.p90,
            t.vertex_rms_mm.median,
            t.vertex_rms_mean_shape_mm.median,
            100.0 * t.hand_cover.median,
            t.fps,
            t.inference_ms
        );
        if let Some(w) = &t.away {
            eprintln!(
                "{} ({}): away: lost {:?} frames after the centroid left the view, {} valid of {} frames entirely out of view ({} valid while partly visible), valid again {:?} frames after it came back",
                r.prop, q.scene, w.lost_after_frames, w.valid_while_away, w.away_frames, w.valid_partly_out, w.reacquired_after_frames
            );
        }
    }
}

fn eval_cmd(a: EvalArgs) -> Result<()> {
    let prop = std::sync::Arc::new(
        vrprops::prop::load(&a.prop).with_context(|| format!("loading {}", a.prop.display()))?,
    );
    let out = a.output.unwrap_or_else(|| a.prop.join("report"));
    let opt = vrprops::report::EvalOptions {
        count: a.count,
        frames: a.frames.unwrap_or(a.count as u64),
        seed: a.seed,
        every: a.every,
        threads: a.threads,
        images: a.images,
        // The prop's settings (prop.json `track`: correspondence, point budget), on or off here.
        depth_fit: (a.depth_fit == OnOff::On).then(|| {
            vrprops::track::refine::RefineOptions::default().with_settings(&prop.manifest.track)
        }),
        scenes: a.scene,
        away: a.away,
    };
    let r = vrprops::report::evaluate(prop, &opt, &out, &mut |_, _| {})?;
    print_eval(&r);
    println!(
        "{}",
        serde_json::json!({"prop": r.prop, "test": r.test, "tracking": r.tracking})
    );
    eprintln!("wrote {}", out.join("eval.json").display());
    Ok(())
}

fn demo_cmd(a: DemoArgs) -> Result<()> {
    use vrprops::build::{BuildConfig, BuildRequest, Kind};
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("creating {}", a.output.display()))?;
    let mesh_path = a.output.join("sponge.glb");
    mesh::save(&mesh::demo::DemoObject::Sponge.mesh(), &mesh_path)?;
    let mut cfg = match &a.config {
        Some(p) => BuildConfig::from_toml(p)?,
        None => BuildConfig::default(),
    };
    cfg.kind = Kind::Soft;
    cfg.train.time_limit_min = Some(a.minutes);
    cfg.name = Some("sponge".into());
    let req = BuildRequest {
        mesh: mesh_path,
        output: a.output.join("sponge.vrprop"),
        work: None,
        config: cfg,
    };
    let r = run_build(&req, a.progress)?;
    let built = t0.elapsed().as_secs_f64();
    eprintln!(
        "demo: prop {} ready after {:.0} s ({})",
        r.prop.display(),
        built,
        r.stages
            .iter()
            .map(|s| if s.skipped {
                format!("{} kept", s.stage)
            } else {
                format!("{} {:.0} s", s.stage, s.seconds)
            })
            .collect::<Vec<_>>()
            .join(", ")
    );
    let prop = std::sync::Arc::new(vrprops::prop::load(&r.prop)?);
    let opt = vrprops::report::EvalOptions {
        count: 500,
        frames: a.frames,
        seed: 7,
        every: 1,
        threads: 0,
        images: 6,
        depth_fit: Some(vrprops::track::refine::RefineOptions::default()),
        scenes: a.scene,
        away: a.away,
    };
    let bar = indicatif::ProgressBar::new(1000);
    if a.progress != Progress::Bar {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let rep = vrprops::report::evaluate(prop, &opt, &a.output, &mut |stage, f| {
        bar.set_message(stage.to_string());
        bar.set_position((f * 1000.0) as u64);
    })?;
    bar.finish_and_clear();
    print_eval(&rep);
    eprintln!(
        "demo: wrote {} in {:.0} s",
        a.output.join("report.html").display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

fn track_cmd(a: TrackArgs) -> Result<()> {
    use vrprops::capture::SourceSpec;
    use vrprops::track::{TrackState, Tracker, TrackerOptions};
    let prop = std::sync::Arc::new(
        vrprops::prop::load(&a.prop).with_context(|| format!("loading {}", a.prop.display()))?,
    );
    let mut spec: SourceSpec = a.source.parse()?;
    match &mut spec {
        SourceSpec::Synthetic(o) => {
            o.frames = a.frames;
            o.realtime = a.realtime;
            o.fps = a.fps as f32;
            if let Some(s) = a.scene {
                o.scene = s;
            }
            o.away = a.away;
        }
        SourceSpec::RealSense { fps, .. } => *fps = a.fps,
        _ => {}
    }
    let source = spec.open(&prop.mesh, &prop.dataset_config())?;
    let desc = source.describe();
    let settings = prop.manifest.track;
    let depth_fit = match a.depth_fit {
        None => vrprops::track::refine::RefineOptions::from_settings(&settings),
        Some(OnOff::On) => {
            Some(vrprops::track::refine::RefineOptions::default().with_settings(&settings))
        }
        Some(OnOff::Off) => None,
    };
    let opt = TrackerOptions {
        every: a.every,
        threads: a.threads,
        lossless: !spec.is_live(),
        depth_fit,
        ..Default::default()
    };
    let names = prop.manifest.blendshapes.clone();
    let mut tracker = Tracker::new(prop, source, opt)?;
    let mut rot_err = Vec::new();
    let mut pos_err = Vec::new();
    let mut w_err = Vec::new();
    let mut lat: Vec<vrprops::track::Latency> = Vec::new();
    let mut predicted = 0usize;
    let t0 = std::time::Instant::now();
    let cpu0 = process_cpu_s();
    let mut emit = |st: &TrackState, tracker: &Tracker| {
        let mut line = serde_json::json!({
            "frame": st.frame,
            "time": st.timestamp_s,
            "status": st.status,
            "valid": st.valid,
            "position": st.position,
            "quaternion": st.rotation,
            "weights": names.iter().zip(&st.weights).map(|(n, w)| (n.clone(), serde_json::json!(w))).collect::<serde_json::Map<_, _>>(),
            "predicted": st.predicted,
            "quality": {
                "mask_pixels": st.mask_pixels,
                "in_view": st.in_view,
                "clutter_pixels": st.clutter_pixels,
                "has_depth": st.has_depth,
                "position_innovation": st.position_innovation,
                "rotation_innovation_deg": st.rotation_innovation_deg,
            },
            "latency_ms": st.latency,
            "dropped": st.dropped,
        });
        lat.push(st.latency);
        predicted += usize::from(st.predicted);
        if let (Some(gt), true) = (tracker.ground_truth(st.frame), st.valid) {
            let e = vrprops::track::tracker::truth_errors(st, &gt);
            let (re, pe, we) = (e.rotation_deg, e.position_m, e.weight_mae);
            rot_err.push(re);
            pos_err.push(pe);
            w_err.push(we);
            line["error"] = serde_json::json!({
                "rotation_deg": re, "position_mm": 1000.0 * pe, "weight_mae": we
            });
        }
        if !a.quiet {
            println!("{line}");
        }
    };
    let mut frames = 0u64;
    if a.background {
        tracker.start()?;
        let mut last = u64::MAX;
        loop {
            if let Some(st) = tracker.latest() {
                if st.frame != last {
                    last = st.frame;
                    frames += 1;
                    emit(&st, &tracker);
                }
            }
            if a.frames.is_some_and(|n| frames >= n)
                || tracker.wait_ended(std::time::Duration::from_millis(2))
            {
                break;
            }
        }
        tracker.stop()?;
        if let Some(e) = tracker.last_error() {
            eprintln!("tracker: {e}");
        }
    } else {
        loop {
            if a.frames.is_some_and(|n| frames >= n) {
                break;
            }
            match tracker.step() {
                Ok(st) => {
                    frames += 1;
                    emit(&st, &tracker);
                }
                Err(vrprops::track::TrackError::Capture(
                    vrprops::capture::CaptureError::EndOfStream(_),
                )) => break,
                Err(e) => return Err(e.into()),
            }
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = process_cpu_s() - cpu0;
    let capture_ms: f64 = lat.iter().map(|l| f64::from(l.capture_ms)).sum();
    let fit_ms: Vec<f32> = lat.iter().map(|l| l.fit_ms).collect();
    let p99 = vrprops::stats::quantile(&fit_ms, 0.99);
    let med = |v: &[f32]| vrprops::stats::quantile(v, 0.5);
    let p90 = |v: &[f32]| vrprops::stats::quantile(v, 0.9);
    let mean = |f: fn(&vrprops::track::Latency) -> f32| {
        lat.iter().map(f).sum::<f32>() / lat.len().max(1) as f32
    };
    let summary = serde_json::json!({
        "source": desc,
        "frames": frames,
        "predicted": predicted,
        "fps": frames as f64 / wall.max(1e-9),
        "mean_latency_ms": {
            "capture": mean(|l| l.capture_ms),
            "preprocess": mean(|l| l.preprocess_ms),
            "inference": mean(|l| l.inference_ms),
            "fit": mean(|l| l.fit_ms),
            "filter": mean(|l| l.filter_ms),
            "total": mean(|l| l.total_ms),
        },
        "fit_ms": {"median": med(&fit_ms), "p99": p99},
        "cpu_ms_per_frame": 1000.0 * cpu / frames.max(1) as f64,
        // Less the time spent getting frames: a camera's frames cost the host nothing, the
        // synthetic source renders them on this thread (an upper bound: if it ran on more
        // than one core its CPU would exceed its time).
        "cpu_ms_per_frame_without_capture": (1000.0 * cpu - capture_ms) / frames.max(1) as f64,
        "rotation_error_deg": {"median": med(&rot_err), "p90": p90(&rot_err)},
        "position_error_mm": {"median": med(&pos_err).map(|v| v * 1000.0), "p90": p90(&pos_err).map(|v| v * 1000.0)},
        "weight_mae": {"median": med(&w_err), "p90": p90(&w_err)},
    });
    eprintln!("{summary}");
    if let Some(p) = &a.summary {
        std::fs::write(p, serde_json::to_vec_pretty(&summary)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// CPU time of the whole process (all threads, user and system), seconds (`getrusage`).
fn process_cpu_s() -> f64 {
    // SAFETY: `getrusage` writes a `rusage` it is given; zeroed is a valid start.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to a `rusage`; RUSAGE_SELF is always supported.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
