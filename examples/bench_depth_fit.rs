//! Benchmark: the depth fit ([`vrprops::track::refine`]) with the k-d tree correspondences
//! (`correspondence = kdtree`, the first implementation) against the nearest-point field
//! (`field`, the default) on the same frames, in one run, on one core (a one-thread rayon pool
//! runs both, so the k-d tree path's parallel sums stay on that core too).
//!
//! Frames: `N` (default 300) consecutive 848x480 frames of the synthetic source (seed `SEED`,
//! default 23, the D435-like depth noise and colour noise), segmented by the prop's classifier
//! as the tracker does. Two modes per method:
//! - `tracking`: each frame starts from the method's own result on the previous frame, as the
//!   tracker starts from its filters' state (field: `fit_tracked_with`; k-d tree: today's
//!   state fit, `fit_observed` without half turns); the first frame starts as `cold`;
//! - `cold`: each frame starts from the true rotation turned by `ANGLE` degrees (default 20)
//!   about a seeded random axis and the mean shape, with the half turns (as `vrprops eval`'s
//!   crops start from the network).
//!
//! Printed per method and mode, one JSON line: errors against the ground truth (rotation
//! median/p90, degrees; position median/p90, mm; coefficient MSE, s.d.^2; vertex RMS
//! median/p90, mm, of the fitted shape against the true one), and time per frame of the
//! observation plus the fit (median, p99, mean; wall and the thread's CPU time from
//! `CLOCK_THREAD_CPUTIME_ID`), plus the observation alone.
//!
//! Run: `cargo run --release --example bench_depth_fit [PROP_DIR]` (default: the test prop
//! tests/data/sponge.vrprop). Environment: `N SEED ANGLE`, the options `POINTS COARSE
//! TRACK_RIGID TRACK_ITERS TRACK_FINE SCREEN_POINTS SCREEN_ITERS RIGID ITERS FINE`
//! ([`RefineOptions`]), `ONLY=field|kdtree`,
//! `MODES=tracking,cold` (either or both).

use std::path::PathBuf;
use std::time::{Duration, Instant};
use vrprops::capture::synthetic::{SyntheticOptions, SyntheticSource};
use vrprops::capture::{CaptureFrame, FrameSource, GroundTruth};
use vrprops::math::{Mat3, Quat};
use vrprops::rng::Rng;
use vrprops::track::refine::{
    Correspondence, DepthFit, Estimate, FitScratch, Observed, RefineOptions,
};

fn env<T: std::str::FromStr>(k: &str, d: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(d)
}

/// The calling thread's CPU time, seconds.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write; the clock id is a constant Linux supports.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

struct Frame {
    frame: CaptureFrame,
    codes: Vec<u8>,
    truth: GroundTruth,
}

#[derive(Default)]
struct Stats {
    rot: Vec<f32>,
    pos: Vec<f32>,
    vrms: Vec<f32>,
    se: f64,
    ses: usize,
    wall: Vec<f64>,
    cpu: Vec<f64>,
    obs_wall: Vec<f64>,
    unfitted: usize,
}

fn q(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn r1(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn vertex_rms_mm(mesh: &vrprops::mesh::Mesh, a: &[f32], b: &[f32]) -> f32 {
    let wa = vrprops::blendshape::weights_of(a);
    let wb = vrprops::blendshape::weights_of(b);
    let (Ok(pa), Ok(pb)) = (
        vrprops::render::deform(mesh, &wa),
        vrprops::render::deform(mesh, &wb),
    ) else {
        return f32::NAN;
    };
    let s: f32 = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (x - y).norm_squared())
        .sum();
    1000.0 * (s / pa.len().max(1) as f32).sqrt()
}

fn main() {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop")
        });
    let prop = vrprops::prop::load(&dir).expect("load the prop");
    let m = &prop.manifest;
    let c = m.layout.components;
    let n: u64 = env("N", 300);
    let seed: u64 = env("SEED", 23);
    let angle: f32 = env("ANGLE", 20.0);
    let mut src = SyntheticSource::new(
        &prop.mesh,
        &prop.dataset_config(),
        SyntheticOptions {
            seed,
            frames: Some(n),
            ..Default::default()
        },
    )
    .expect("synthetic source");
    let mut frames = Vec::new();
    while let Ok(f) = src.next_frame(Duration::from_secs(1)) {
        let truth = src.state(f.number);
        let Ok(pre) = vrprops::vision::preprocess(
            &f.rgb,
            f.width,
            f.height,
            &prop.classifier,
            m.crop,
            m.paint,
            m.input_size,
        ) else {
            continue;
        };
        frames.push(Frame {
            codes: pre.codes,
            frame: f,
            truth,
        });
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool");
    let methods: &[Correspondence] = match std::env::var("ONLY").as_deref() {
        Ok("field") => &[Correspondence::Field],
        Ok("kdtree") => &[Correspondence::Kdtree],
        _ => &[Correspondence::Kdtree, Correspondence::Field],
    };
    for &corr in methods {
        let t0 = Instant::now();
        let fit = DepthFit::new(&prop.mesh, &prop.classifier, c, {
            let d = RefineOptions::default();
            RefineOptions {
                correspondence: corr,
                max_points: env("POINTS", d.max_points),
                coarse_points: env("COARSE", d.coarse_points),
                tracking_rigid_iterations: env("TRACK_RIGID", d.tracking_rigid_iterations),
                tracking_iterations: env("TRACK_ITERS", d.tracking_iterations),
                tracking_fine_iterations: env("TRACK_FINE", d.tracking_fine_iterations),
                screen_points: env("SCREEN_POINTS", d.screen_points),
                screen_iterations: env("SCREEN_ITERS", d.screen_iterations),
                rigid_iterations: env("RIGID", d.rigid_iterations),
                iterations: env("ITERS", d.iterations),
                fine_iterations: env("FINE", d.fine_iterations),
                ..d
            }
        })
        .expect("the fit");
        let build_s = t0.elapsed().as_secs_f64();
        let modes = std::env::var("MODES").unwrap_or_else(|_| "tracking,cold".into());
        for mode in modes
            .split(',')
            .filter(|m| ["tracking", "cold"].contains(m))
        {
            let st = pool.install(|| run(&fit, &prop.mesh, &frames, mode, angle));
            print(&st, corr, mode, &fit, build_s, c);
        }
    }
}

fn run(
    fit: &DepthFit,
    mesh: &vrprops::mesh::Mesh,
    frames: &[Frame],
    mode: &str,
    angle: f32,
) -> Stats {
    let c = fit.model.components();
    let mut st = Stats::default();
    let mut scratch = FitScratch::default();
    let mut obs = Observed::default();
    let mut prev: Option<Estimate> = None;
    for (i, fr) in frames.iter().enumerate() {
        let f = &fr.frame;
        let truth_r = fr.truth.rotation.to_rotation_matrix().into_inner();
        let w0 = Instant::now();
        let c0 = thread_cpu_s();
        fit.observe_into(
            &f.depth,
            f.depth_scale,
            &fr.codes,
            f.width,
            f.height,
            &f.intrinsics,
            &mut scratch,
            &mut obs,
        )
        .expect("observe");
        let obs_wall = w0.elapsed().as_secs_f64();
        let res = match (&prev, mode) {
            (Some(p), "tracking") => match fit.options.correspondence {
                Correspondence::Field => fit.fit_tracked_with(
                    &mut scratch,
                    &obs,
                    &p.rotation,
                    Some(&p.translation),
                    &p.coefficients,
                ),
                Correspondence::Kdtree => {
                    fit.fit_observed_with(&mut scratch, &obs, &p.rotation, &p.coefficients, false)
                }
            },
            _ => {
                let mut rng = Rng::new(11, i as u64);
                let axis = nalgebra::Unit::new_normalize(rng.direction());
                let off = Quat::from_axis_angle(&axis, angle.to_radians());
                let r0: Mat3 = off.to_rotation_matrix().into_inner() * truth_r;
                fit.fit_observed_with(&mut scratch, &obs, &r0, &vec![0.0; c], true)
            }
        }
        .expect("fit");
        st.cpu.push(thread_cpu_s() - c0);
        st.wall.push(w0.elapsed().as_secs_f64());
        st.obs_wall.push(obs_wall);
        let truth_a = &fr.truth.coefficients;
        match res {
            Some((e, _)) => {
                st.rot
                    .push(vrprops::track::params::geodesic_deg(&e.rotation, &truth_r));
                st.pos
                    .push(1000.0 * (e.translation - fr.truth.translation).norm());
                for (a, b) in e.coefficients.iter().zip(truth_a) {
                    st.se += f64::from((a - b).powi(2));
                }
                st.ses += c;
                st.vrms.push(vertex_rms_mm(mesh, &e.coefficients, truth_a));
                prev = Some(e);
            }
            None => {
                st.unfitted += 1;
                prev = None;
            }
        }
    }
    st
}

fn print(st: &Stats, corr: Correspondence, mode: &str, fit: &DepthFit, build_s: f64, c: usize) {
    let f = |v: &[f32]| -> Vec<f64> { v.iter().map(|&x| f64::from(x)).collect() };
    let (mut rot, mut pos, mut vr) = (f(&st.rot), f(&st.pos), f(&st.vrms));
    let ms = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x * 1000.0).collect() };
    let (mut wall, mut cpu, mut ow) = (ms(&st.wall), ms(&st.cpu), ms(&st.obs_wall));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    println!(
        "{}",
        serde_json::json!({
            "bench": "depth_fit", "correspondence": format!("{corr:?}").to_lowercase(), "mode": mode,
            "components": c, "model_points": fit.model.points(),
            "field_mb": fit.field().map(|x| r1(x.bytes() as f64 / 1e6)),
            "build_s": r1(build_s),
            "frames": st.wall.len(), "unfitted": st.unfitted,
            "rotation_deg": {"median": r1(q(&mut rot, 0.5)), "p90": r1(q(&mut rot, 0.9))},
            "position_mm": {"median": r1(q(&mut pos, 0.5)), "p90": r1(q(&mut pos, 0.9))},
            "coefficient_mse": r1(st.se / st.ses.max(1) as f64),
            "vertex_rms_mm": {"median": r1(q(&mut vr, 0.5)), "p90": r1(q(&mut vr, 0.9))},
            "wall_ms": {"median": r1(q(&mut wall, 0.5)), "p99": r1(q(&mut wall, 0.99)), "mean": r1(mean(&wall))},
            "cpu_ms": {"median": r1(q(&mut cpu, 0.5)), "p99": r1(q(&mut cpu, 0.99)), "mean": r1(mean(&cpu))},
            "observe_wall_ms": {"median": r1(q(&mut ow, 0.5))},
        })
    );
}
