//! Probe of the depth fit alone ([`vrprops::track::refine`]), without the network: on `N`
//! synthetic test samples of a prop (seed 7, the prop's dataset settings), the fit starts from
//! the true rotation turned by `ANGLE` degrees about a random axis and the mean shape, on the
//! rendered depth with the synthetic source's D435-like noise (`NOISE=0`: clean). Prints the
//! coefficients' MSE (s.d.^2; the prior alone gives about 1), the rotation error and the time
//! per fit. Settings by environment: `N ANGLE NOISE POINTS ITERS PRIOR GATE FGATE PW HUBER
//! FLIPS FINE COARSE RIGID` (see `RefineOptions`).
//!
//! Run: `cargo run --release --example probe_depth_fit PROP_DIR`.
use vrprops::capture::synthetic::DepthNoise;
use vrprops::dataset::{Generator, Scratch};
use vrprops::math::Quat;
use vrprops::rng::Rng;
use vrprops::track::refine::{DepthFit, RefineOptions};

fn env<T: std::str::FromStr>(k: &str, d: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: probe_depth_fit PROP_DIR");
        std::process::exit(2);
    };
    let prop = match vrprops::prop::load(std::path::Path::new(&path)) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    let c = prop.manifest.layout.components;
    let mut o = RefineOptions::default();
    o.max_points = env("POINTS", o.max_points);
    o.iterations = env("ITERS", o.iterations);
    o.prior_m2 = env("PRIOR", o.prior_m2);
    o.gate_m = env("GATE", o.gate_m);
    o.final_gate_m = env("FGATE", o.final_gate_m);
    o.point_weight = env("PW", o.point_weight);
    o.huber_m = env("HUBER", o.huber_m);
    o.flips = env("FLIPS", 1u32) == 1;
    o.fine_iterations = env("FINE", o.fine_iterations);
    o.coarse_points = env("COARSE", o.coarse_points);
    o.rigid_iterations = env("RIGID", o.rigid_iterations);
    let n: u64 = env("N", 100);
    let angle: f32 = env("ANGLE", 10.0);
    let noisy: u32 = env("NOISE", 1);
    let fit = DepthFit::new(&prop.mesh, &prop.classifier, c, o).unwrap();
    let g = Generator::new(&prop.mesh, &prop.dataset_config(), 7).unwrap();
    let names = g.parameter_names().to_vec();
    let noise = DepthNoise::new(&mut Rng::new(7, 1));
    let mut s = Scratch::default();
    let mut se = vec![0f64; c];
    let (mut rot, mut unf, mut ms) = (Vec::new(), 0, 0.0);
    for i in 0..n {
        let smp = g.sample(i, &mut s).unwrap();
        let f = s.frame().unwrap();
        let mut depth = f.depth.clone();
        if noisy == 1 {
            noise.apply(&mut depth, &f.mask, &mut Rng::new(3, i));
        }
        let codes: Vec<u8> = f
            .rgb
            .chunks_exact(3)
            .map(|p| g.classifier().code([p[0], p[1], p[2]]))
            .collect();
        let obs = fit
            .observe(&depth, 0.001, &codes, f.width, f.height, g.camera())
            .unwrap();
        let r = vrprops::track::eval::rotation_of(&names, &smp.labels).unwrap();
        let mut rng = Rng::new(11, i);
        let axis = nalgebra::Unit::new_normalize(rng.direction());
        let off = Quat::from_axis_angle(&axis, angle.to_radians());
        let r0 = off.to_rotation_matrix().into_inner() * r;
        let a0 = vec![0f32; c];
        let t0 = std::time::Instant::now();
        let res = fit.fit_observed(&obs, &r0, &a0, true).unwrap();
        ms += t0.elapsed().as_secs_f64() * 1000.0;
        let truth: Vec<f32> = smp.labels[..c].to_vec();
        match res {
            Some((e, rep)) if rep.inliers > 0 => {
                for k in 0..c {
                    se[k] += f64::from((e.coefficients[k] - truth[k]).powi(2));
                }
                let err = vrprops::track::params::geodesic_deg(&e.rotation, &r);
                rot.push(err);
            }
            _ => {
                unf += 1;
                for k in 0..c {
                    se[k] += f64::from(truth[k].powi(2));
                }
            }
        }
    }
    rot.sort_by(f32::total_cmp);
    let mse: Vec<f64> = se.iter().map(|v| v / n as f64).collect();
    println!(
        "coef MSE mean {:.3}: {:?}; rot median {:.2} p90 {:.2}; unfitted {unf}; {:.1} ms/fit; points {}",
        mse.iter().sum::<f64>() / c as f64,
        mse.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>(),
        rot[rot.len() / 2],
        rot[rot.len() * 9 / 10],
        ms / n as f64,
        o.max_points
    );
}
