//! Benchmark: ICP-colour between two ~50,000-point coloured clouds (a finely gridded four-colour
//! box and the same box rotated by 30 degrees with 0.5 mm noise).
//! Run: `cargo run --release --example bench_align`

use nalgebra::{Rotation3, Unit, Vector3};
use std::time::Instant;
use vrprops::align::{icp, Cloud, IcpOptions};
use vrprops::math::Vec3;
use vrprops::mesh::demo::grid_box;

fn main() {
    let m = grid_box(
        Vec3::new(0.13, 0.09, 0.06),
        [130, 90, 60],
        [0, 1, 2, 3, 1, 0],
    );
    let source = Cloud::from_mesh(&m);
    let r = Rotation3::from_axis_angle(
        &Unit::new_normalize(Vector3::new(1.0, 2.0, 0.5)),
        30f64.to_radians(),
    );
    let mut s = 1u64;
    let mut noise = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.001
    };
    let target = Cloud {
        points: source
            .points
            .iter()
            .map(|p| r * p + Vector3::new(0.2, 0.0, 0.4) + Vector3::new(noise(), noise(), noise()))
            .collect(),
        colours: source.colours.clone(),
    };
    for (name, beta) in [("icp-colour", 2.0), ("icp", 0.0)] {
        let t0 = Instant::now();
        let res = icp(
            &source,
            &target,
            &IcpOptions {
                beta,
                ..Default::default()
            },
        )
        .expect("icp");
        let secs = t0.elapsed().as_secs_f64();
        let err = (res.transform.rotation * r.inverse().into_inner()).trace();
        let err = ((err - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        println!(
            "{name}: {} -> {} points, {:.2} s ({} iterations, {:.1} ms each), rotation error {err:.3} deg, RMS {:.3} mm",
            source.points.len(), target.points.len(), secs, res.iterations, 1000.0 * secs / res.iterations as f64, 1000.0 * res.rms
        );
    }
}
