//! Benchmark: training samples per second at 848x480 (D435 colour) for Spot, Bob and the demo
//! sponge: render + preprocess (clean) and render + domain randomisation + preprocess (the
//! dataset default), single thread and on all rayon threads.
//! Run: `cargo run --release --example bench_dataset` (needs ../shared/meshes or
//! $VRPROPS_SHARED). Prints one JSON line per object and mode.

use rayon::prelude::*;
use std::path::Path;
use std::time::Instant;
use vrprops::dataset::{DatasetConfig, Generator, Randomisation, Scratch};
use vrprops::mesh::{self, demo::DemoObject, ImportOptions};

fn main() {
    let shared = std::env::var("VRPROPS_SHARED").unwrap_or_else(|_| "../shared".into());
    let load = |obj: &str, tex: Option<&str>, scale: f32| {
        mesh::load(
            Path::new(&format!("{shared}/meshes/{obj}")),
            &ImportOptions {
                scale,
                recentre: true,
                texture: tex.map(|t| format!("{shared}/meshes/{t}").into()),
            },
        )
        .expect("mesh")
        .mesh
    };
    let objects = [
        (
            "spot",
            load(
                "spot/spot_triangulated.obj",
                Some("spot/spot_texture.png"),
                0.12,
            ),
        ),
        ("bob", load("bob/bob_tri.obj", None, 0.08)),
        ("sponge", DemoObject::Sponge.mesh()),
    ];
    let n: u64 = std::env::var("BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600);
    for (name, m) in &objects {
        for (mode, randomise) in [
            ("clean", Randomisation::none()),
            ("randomised", Randomisation::default()),
        ] {
            let cfg = DatasetConfig {
                randomise,
                ..DatasetConfig::default()
            };
            let g = Generator::new(m, &cfg, 1).expect("generator");
            let mut s = Scratch::default();
            // Warm up (tables, allocations).
            g.sample(0, &mut s).expect("sample");
            let t0 = Instant::now();
            for i in 0..n / 4 {
                std::hint::black_box(g.sample(i, &mut s).expect("sample"));
            }
            let single = (n / 4) as f64 / t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            (0..n)
                .into_par_iter()
                .for_each_init(Scratch::default, |s, i| {
                    std::hint::black_box(g.sample(i, s).expect("sample"));
                });
            let par = n as f64 / t1.elapsed().as_secs_f64();
            println!(
                "{}",
                serde_json::json!({"object": name, "triangles": m.triangles.len(), "mode": mode,
                    "frame": "848x480", "input": cfg.input_size, "samples_per_s_1_thread": single.round(),
                    "samples_per_s": par.round(), "threads": rayon::current_num_threads()})
            );
        }
    }
}
