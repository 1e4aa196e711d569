//! Benchmark: training images per second per backend and preset (random inputs made
//! beforehand, Adam, the loss read back every step as training does), and ONNX Runtime latency
//! at batch 1 for the exported `compact` and `paper` networks with 1 and 2 intra-op threads.
//! One JSON line per measurement.
//!
//! Run: `cargo run --release --features train --example bench_train` (CPU), or with
//! `--features gpu` (wgpu) or `--features cuda`, and `BENCH_DEVICES=cpu,gpu` (the default: `cpu`,
//! plus `gpu` when built with a GPU feature). ONNX Runtime from `bash scripts/setup.sh` or
//! $ORT_DYLIB_PATH. `BENCH_PAPER_STEPS=0` skips training the paper preset (about a minute per
//! step on 2 CPU cores); on a GPU the paper preset runs at its own batch of 16.

use burn::module::Module;
use std::time::Instant;
use vrprops::track::{Predictor, PredictorOptions};
use vrprops::train::{device, export, throughput, TrainConfig, TrainDevice};

fn main() {
    let outputs = 9 + 6; // the demo sponge: 9 components + a 6-D rotation
    let paper_steps: usize = std::env::var("BENCH_PAPER_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let default_devices = if cfg!(any(feature = "gpu", feature = "cuda")) {
        "cpu,gpu"
    } else {
        "cpu"
    };
    let devices = std::env::var("BENCH_DEVICES").unwrap_or_else(|_| default_devices.into());
    let dir = tempfile_dir();
    for name in devices.split(',') {
        let choice = match name.trim() {
            "cpu" => TrainDevice::Cpu,
            "gpu" => TrainDevice::Gpu,
            "auto" => TrainDevice::Auto,
            other => {
                eprintln!("unknown device '{other}' in BENCH_DEVICES: use cpu, gpu or auto");
                std::process::exit(2);
            }
        };
        let sel = match device::select(choice) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("skipping {name}: {e}");
                continue;
            }
        };
        eprintln!("{}", sel.describe());
        let gpu = sel.backend != device::Backend::Flex;
        for (preset, steps) in [("tiny", 10), ("compact", 8), ("paper", paper_steps)] {
            let mut cfg = TrainConfig::preset(preset).expect("preset");
            if preset == "paper" && !gpu {
                cfg.batch = 2;
            }
            if steps == 0 {
                continue;
            }
            let steps = if gpu { steps.max(10) } else { steps };
            let (ips, _) = throughput(&cfg, outputs, steps, &sel).expect("throughput");
            println!(
                "{}",
                serde_json::json!({"bench": "train", "backend": sel.backend.name(), "device": sel.name,
                    "preset": preset, "net": cfg.net.name(), "batch": cfg.batch, "steps": steps,
                    "images_per_s": (ips * 10.0).round() / 10.0, "threads": rayon::current_num_threads()})
            );
        }
    }
    render_feed();
    let cpu = device::Selected::cpu(None);
    for preset in ["compact", "paper"] {
        let cfg = TrainConfig::preset(preset).expect("preset");
        let mut net = cfg.net.clone();
        net.outputs = outputs;
        // Weights drawn now (burn initialises lazily), so the export holds them as constants.
        let drawn = vrprops::train::ResNet::new(&net, &cpu.device).into_record();
        let model = vrprops::train::ResNet::new(&net, &cpu.device)
            .try_load_record(drawn)
            .expect("weights");
        let onnx = export::to_onnx(&model, cfg.net.input_size).expect("export");
        let path = dir.join(format!("{preset}.onnx"));
        std::fs::write(&path, onnx).expect("write");
        for threads in [1, 2] {
            let mut p = match Predictor::load(
                &path,
                &PredictorOptions {
                    threads,
                    ..Default::default()
                },
            ) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("skipping the predictor benchmark: {e}");
                    return;
                }
            };
            let s = cfg.net.input_size;
            let x = vec![0.1f32; 3 * s * s];
            for _ in 0..3 {
                p.predict(&x, 1).expect("warm-up");
            }
            let n = if preset == "paper" { 10 } else { 100 };
            let t0 = Instant::now();
            for _ in 0..n {
                std::hint::black_box(p.predict(&x, 1).expect("predict"));
            }
            let ms = t0.elapsed().as_secs_f64() * 1000.0 / n as f64;
            println!(
                "{}",
                serde_json::json!({"bench": "predict", "preset": preset, "net": cfg.net.name(), "batch": 1,
                    "intra_threads": threads, "ms_per_frame": (ms * 100.0).round() / 100.0})
            );
        }
    }
}

/// What the online feed can give a device: training samples of the committed test sponge
/// rendered per second at the compact and paper input sizes, on 1 and on all rayon threads (the
/// trainer's `--producers` threads render one sample each at a time).
fn render_feed() {
    use rayon::prelude::*;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop");
    let prop = match vrprops::prop::load(&dir) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("skipping the rendering benchmark: {e}");
            return;
        }
    };
    for size in [96u32, 384] {
        let dc = vrprops::dataset::DatasetConfig {
            input_size: size,
            ..prop.dataset_config()
        };
        let g = vrprops::dataset::Generator::new(&prop.mesh, &dc, 1).expect("generator");
        let mut warm = vrprops::dataset::Scratch::default();
        for i in 0..4 {
            g.sample(i, &mut warm).expect("warm-up sample");
        }
        for threads in [1, rayon::current_num_threads()] {
            let n = 16 * threads as u64;
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let t0 = Instant::now();
            pool.install(|| {
                (0..n)
                    .into_par_iter()
                    .for_each_init(vrprops::dataset::Scratch::default, |s, i| {
                        std::hint::black_box(g.sample(1000 + i, s).expect("sample"));
                    })
            });
            let per_s = n as f64 / t0.elapsed().as_secs_f64();
            println!(
                "{}",
                serde_json::json!({"bench": "render", "input_size": size, "threads": threads,
                    "samples_per_s": (per_s * 10.0).round() / 10.0})
            );
        }
    }
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vrprops-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}
