//! Benchmark: frames per second of the CPU rasteriser at 848x480 (D435 colour), one thread and
//! a rayon batch, for the demo sponge (2,816 triangles) and Bob (10,688 triangles, textured).
//! Run: `cargo run --release --example bench_render` (needs ../shared/meshes or $VRPROPS_SHARED).

use std::time::Instant;
use vrprops::camera::Intrinsics;
use vrprops::math::{Quat, Vec3};
use vrprops::mesh::{self, demo::DemoObject, ImportOptions};
use vrprops::render::{render, render_batch, Job, Pose, RenderOptions};

fn main() {
    let shared = std::env::var("VRPROPS_SHARED").unwrap_or_else(|_| "../shared".into());
    let bob = mesh::load(
        std::path::Path::new(&format!("{shared}/meshes/bob/bob_tri.obj")),
        &ImportOptions {
            scale: 0.08,
            recentre: true,
            ..Default::default()
        },
    )
    .expect("bob")
    .mesh;
    let k = Intrinsics::d435_colour();
    let opt = RenderOptions::default();
    for (name, m) in [("sponge", DemoObject::Sponge.mesh()), ("bob", bob)] {
        let jobs: Vec<Job> = (0..64)
            .map(|i| {
                let a = i as f32 * 0.1;
                Job {
                    weights: vec![],
                    pose: Pose {
                        rotation: Quat::from_euler_angles(a, 2.0 * a, 0.5 * a),
                        translation: Vec3::new(0.05 * a.sin(), 0.03 * a.cos(), 0.45),
                    },
                }
            })
            .collect();
        let t0 = Instant::now();
        for j in &jobs {
            std::hint::black_box(render(&m, None, &j.pose, &k, &opt).expect("render"));
        }
        let single = jobs.len() as f64 / t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        std::hint::black_box(render_batch(&m, &jobs, &k, &opt).expect("batch"));
        let batch = jobs.len() as f64 / t1.elapsed().as_secs_f64();
        println!("{name}: {} triangles, {single:.0} frames/s on one thread, {batch:.0} frames/s batched on {} threads", m.triangles.len(), rayon::current_num_threads());
    }
}
