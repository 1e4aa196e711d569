//! Benchmark: training images per second per preset (random inputs, Adam, on all rayon
//! threads) and ONNX Runtime latency at batch 1 for the exported `compact` and `paper` networks
//! with 1 and 2 intra-op threads. One JSON line per measurement.
//! Run: `cargo run --release --features train --example bench_train` (ONNX Runtime from
//! `bash scripts/setup.sh` or $ORT_DYLIB_PATH). `BENCH_PAPER_STEPS=0` skips training the paper
//! preset (about a minute per step on 2 cores).

use std::time::Instant;
use vrprops::track::{Predictor, PredictorOptions};
use vrprops::train::{export, throughput, TrainConfig};

fn main() {
    let outputs = 9 + 6; // the demo sponge: 9 components + a 6-D rotation
    let paper_steps: usize = std::env::var("BENCH_PAPER_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let dir = tempfile_dir();
    for (preset, steps) in [("tiny", 10), ("compact", 8), ("paper", paper_steps)] {
        let mut cfg = TrainConfig::preset(preset).expect("preset");
        if preset == "paper" {
            cfg.batch = 2;
        }
        let (ips, model) = throughput(&cfg, outputs, steps.max(1)).expect("throughput");
        if steps > 0 {
            println!(
                "{}",
                serde_json::json!({"bench": "train", "preset": preset, "net": cfg.net.name(), "batch": cfg.batch,
                    "images_per_s": (ips * 10.0).round() / 10.0, "threads": rayon::current_num_threads()})
            );
        }
        if preset == "tiny" {
            continue;
        }
        let onnx = export::to_onnx(&model, cfg.net.input_size).expect("export");
        let path = dir.join(format!("{preset}.onnx"));
        std::fs::write(&path, onnx).expect("write");
        for threads in [1, 2] {
            let mut p = match Predictor::load(&path, &PredictorOptions { threads }) {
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

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("vrprops-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}
