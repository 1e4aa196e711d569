//! Benchmark: the tracker's per-frame latency split into capture, preprocessing, inference and
//! filtering, and frames per second, on 848x480 RGB-D frames of the synthetic source rendered
//! beforehand (so capture is a memory read, as when a camera's frame is waiting), with the
//! network on every frame (`every` 1) and on every second frame (the paper's interpolation).
//! With `--features train` it also measures the `paper` network (ResNet-34, 384 px, untrained
//! weights: the speed does not depend on them) in the same prop.
//!
//! Run: `cargo run --release --example bench_track [PROP_DIR]` (default: the test prop
//! tests/data/sponge.vrprop); `--features train` adds the paper model. One JSON line per
//! measurement.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vrprops::capture::synthetic::{SyntheticOptions, SyntheticSource};
use vrprops::capture::{CaptureError, CaptureFrame, FrameSource};
use vrprops::track::{Tracker, TrackerOptions};

struct Replay {
    frames: Vec<CaptureFrame>,
    next: usize,
}

impl FrameSource for Replay {
    fn next_frame(&mut self, _: Duration) -> Result<CaptureFrame, CaptureError> {
        let f = self
            .frames
            .get(self.next)
            .cloned()
            .ok_or(CaptureError::EndOfStream(self.next as u64))?;
        self.next += 1;
        Ok(f)
    }
    fn fps(&self) -> f32 {
        30.0
    }
    fn describe(&self) -> String {
        "replay".into()
    }
}

fn bench(label: &str, prop: &Arc<vrprops::prop::Prop>, frames: &[CaptureFrame]) {
    for threads in [1usize, 2] {
        for every in [1u32, 2] {
            let src = Replay {
                frames: frames.to_vec(),
                next: 0,
            };
            let opt = TrackerOptions {
                every,
                threads,
                ..Default::default()
            };
            let mut t = Tracker::new(prop.clone(), Box::new(src), opt).expect("tracker");
            // Warm-up: the first frames (ONNX Runtime's first runs are slower).
            for _ in 0..3 {
                t.step().expect("warm-up");
            }
            let mut sum = [0f64; 5];
            let mut n = 0usize;
            let t0 = Instant::now();
            while let Ok(s) = t.step() {
                let l = s.latency;
                for (a, v) in sum.iter_mut().zip([
                    l.capture_ms,
                    l.preprocess_ms,
                    l.inference_ms,
                    l.filter_ms,
                    l.total_ms,
                ]) {
                    *a += f64::from(v);
                }
                n += 1;
            }
            let wall = t0.elapsed().as_secs_f64();
            let m = |i: usize| (sum[i] / n.max(1) as f64 * 1000.0).round() / 1000.0;
            println!(
                "{}",
                serde_json::json!({"bench": "track", "model": label, "input": prop.manifest.input_size,
                    "ort_threads": threads, "every": every, "frames": n,
                    "ms": {"capture": m(0), "preprocess": m(1), "inference": m(2), "filter": m(3), "total": m(4)},
                    "fps": ((n as f64 / wall) * 10.0).round() / 10.0})
            );
        }
    }
}

fn main() {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop")
        });
    let prop = Arc::new(vrprops::prop::load(&dir).expect("load the prop"));
    let mut src = SyntheticSource::new(
        &prop.mesh,
        &prop.dataset_config(),
        SyntheticOptions {
            seed: 1,
            frames: Some(123),
            ..Default::default()
        },
    )
    .expect("synthetic source");
    let t0 = Instant::now();
    let frames: Vec<CaptureFrame> =
        std::iter::from_fn(|| src.next_frame(Duration::from_secs(1)).ok()).collect();
    println!(
        "{}",
        serde_json::json!({"bench": "synthetic_source", "frames": frames.len(),
            "ms_per_frame": (t0.elapsed().as_secs_f64() * 1000.0 / frames.len() as f64 * 100.0).round() / 100.0})
    );
    bench(&prop.manifest.preset, &prop, &frames);
    #[cfg(feature = "train")]
    paper(&dir, &frames);
}

/// The same prop with the paper's network: ResNet-34, width 64, 384x384 input (fixed 384 px
/// crop, as the paper at 848x480), 9 rotation entries.
#[cfg(feature = "train")]
fn paper(dir: &std::path::Path, frames: &[CaptureFrame]) {
    use vrprops::train::{export, model::ResNet, TrainConfig};
    let tmp = std::env::temp_dir().join(format!("vrprops-bench-track-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("temp dir");
    std::fs::copy(dir.join("model.glb"), tmp.join("model.glb")).expect("copy");
    let mut j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("prop.json")).expect("prop.json"))
            .expect("json");
    let c = j["layout"]["components"].as_u64().expect("components") as usize;
    let mut cfg = TrainConfig::preset("paper").expect("preset");
    cfg.net.outputs = c + 9;
    let net = ResNet::new(&cfg.net, &burn::tensor::Device::flex());
    let onnx = export::to_onnx(&net, cfg.net.input_size).expect("export");
    std::fs::write(tmp.join("model.onnx"), onnx).expect("write");
    j["input_size"] = 384.into();
    j["crop"] = serde_json::json!({"fixed": 384});
    j["preset"] = "paper".into();
    j["layout"]["rotation"] = "matrix9".into();
    j["layout"]["frame"] = "camera".into();
    j["layout"]["mean"] = serde_json::json!(vec![0.0; c + 9]);
    j["layout"]["std"] = serde_json::json!(vec![1.0; c + 9]);
    std::fs::write(tmp.join("prop.json"), j.to_string()).expect("write");
    let prop = Arc::new(vrprops::prop::load(&tmp).expect("the paper prop"));
    bench("paper", &prop, &frames[..23]);
    let _ = std::fs::remove_dir_all(&tmp);
}
