//! Benchmark: the tracker's per-frame latency split into capture, preprocessing, inference,
//! depth fit and filtering, the fit's median and p99, the process CPU time per frame and frames
//! per second, on 848x480 RGB-D frames of the synthetic source rendered beforehand (so capture
//! is a memory read, as when a camera's frame is waiting), with the network on every frame
//! (`every` 1) and on every second frame (the paper's interpolation), in the studio and in the
//! room scene. With `--features train` it also measures the `paper` network (ResNet-34, 384 px,
//! untrained weights: the speed does not depend on them) in the same prop, studio only.
//!
//! Run: `cargo run --release --example bench_track [PROP_DIR]` (default: the test prop
//! tests/data/sponge.vrprop); `--features train` adds the paper model. Environment: `SCENES`
//! (default `studio,room`), `FRAMES` (default 123), `SEED` (default 1), `THREADS` (ONNX
//! Runtime threads, default `1,2`), `EVERY` (default `1,2`). One JSON line per measurement.
//! `allocs_per_frame` counts the heap allocations (and reallocations) made through Rust's
//! allocator while tracking, on all threads, divided by the frames: the replayed frame's copy
//! is among them, ONNX Runtime's own (C++) allocations are not.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vrprops::capture::scene::Scene;
use vrprops::capture::synthetic::{SyntheticOptions, SyntheticSource};
use vrprops::capture::{CaptureError, CaptureFrame, FrameSource};
use vrprops::track::{Tracker, TrackerOptions};

/// The system allocator, counting allocations and reallocations.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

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

/// A comma-separated list from the environment variable `name`, or `default`.
fn list<T: std::str::FromStr>(name: &str, default: &str) -> Vec<T> {
    std::env::var(name)
        .unwrap_or_else(|_| default.into())
        .split(',')
        .map(|v| {
            v.trim()
                .parse()
                .unwrap_or_else(|_| panic!("{name}: bad value '{v}'"))
        })
        .collect()
}

/// Process CPU time (all threads), seconds.
fn cpu_s() -> f64 {
    cpu_time::ProcessTime::now().as_duration().as_secs_f64()
}

/// The `q` quantile of `v` (nearest rank), milliseconds rounded to 0.01.
fn quantile(v: &mut [f32], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f32::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    (f64::from(v[i]) * 100.0).round() / 100.0
}

fn bench(label: &str, scene: &str, prop: &Arc<vrprops::prop::Prop>, frames: &[CaptureFrame]) {
    for threads in list::<usize>("THREADS", "1,2") {
        for every in list::<u32>("EVERY", "1,2") {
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
            let mut sum = [0f64; 6];
            let mut fit = Vec::with_capacity(frames.len());
            let mut valid = 0usize;
            let mut n = 0usize;
            let (t0, cpu0) = (Instant::now(), cpu_s());
            let allocs0 = ALLOCATIONS.load(Ordering::Relaxed);
            while let Ok(s) = t.step() {
                let l = s.latency;
                for (a, v) in sum.iter_mut().zip([
                    l.capture_ms,
                    l.preprocess_ms,
                    l.inference_ms,
                    l.fit_ms,
                    l.filter_ms,
                    l.total_ms,
                ]) {
                    *a += f64::from(v);
                }
                fit.push(l.fit_ms);
                valid += usize::from(s.valid);
                n += 1;
            }
            let (wall, cpu) = (t0.elapsed().as_secs_f64(), cpu_s() - cpu0);
            let allocs = ALLOCATIONS.load(Ordering::Relaxed) - allocs0;
            let m = |i: usize| (sum[i] / n.max(1) as f64 * 1000.0).round() / 1000.0;
            println!(
                "{}",
                serde_json::json!({"bench": "track", "model": label, "scene": scene,
                    "input": prop.manifest.input_size,
                    "ort_threads": threads, "every": every, "frames": n, "valid": valid,
                    "ms": {"capture": m(0), "preprocess": m(1), "inference": m(2), "fit": m(3),
                        "filter": m(4), "total": m(5)},
                    "fit_ms": {"median": quantile(&mut fit, 0.5), "p99": quantile(&mut fit, 0.99)},
                    "cpu_ms_per_frame": (cpu * 1000.0 / n.max(1) as f64 * 100.0).round() / 100.0,
                    "allocs_per_frame": (allocs as f64 / n.max(1) as f64 * 10.0).round() / 10.0,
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
    let count = list::<u64>("FRAMES", "123")[0];
    let seed = list::<u64>("SEED", "1")[0];
    for name in list::<String>("SCENES", "studio,room") {
        let scene: Scene = name.parse().expect("SCENES: studio, room or a wall");
        let frames = rendered(&prop, scene, seed, count);
        bench(&prop.manifest.preset, &name, &prop, &frames);
        #[cfg(feature = "train")]
        if scene == Scene::Studio {
            paper(&dir, &frames);
        }
    }
}

/// `count` frames of the synthetic source in `scene`, rendered now (the time printed).
fn rendered(prop: &vrprops::prop::Prop, scene: Scene, seed: u64, count: u64) -> Vec<CaptureFrame> {
    let mut src = SyntheticSource::new(
        &prop.mesh,
        &prop.dataset_config(),
        SyntheticOptions {
            seed,
            frames: Some(count),
            scene,
            ..Default::default()
        },
    )
    .expect("synthetic source");
    let t0 = Instant::now();
    let frames: Vec<CaptureFrame> =
        std::iter::from_fn(|| src.next_frame(Duration::from_secs(1)).ok()).collect();
    println!(
        "{}",
        serde_json::json!({"bench": "synthetic_source", "scene": format!("{scene:?}"),
            "frames": frames.len(),
            "ms_per_frame": (t0.elapsed().as_secs_f64() * 1000.0 / frames.len() as f64 * 100.0).round() / 100.0})
    );
    frames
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
    bench("paper", "studio", &prop, &frames[..23]);
    let _ = std::fs::remove_dir_all(&tmp);
}
