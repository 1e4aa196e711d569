//! The run-time tracker on real components: a prop built by the pipeline (tests/data, see its
//! README), the real ONNX Runtime, the synthetic source with ground truth, image folders, and
//! the background threads.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use vrprops::capture::images::{write_frame, ImageFolderSource};
use vrprops::capture::synthetic::{SyntheticOptions, SyntheticSource};
use vrprops::capture::{CaptureError, FrameSource, SourceSpec};
use vrprops::math::Quat;
use vrprops::track::{RunState, TrackError, TrackState, TrackStatus, Tracker, TrackerOptions};

pub fn test_prop() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop")
}

fn prop() -> Arc<vrprops::prop::Prop> {
    Arc::new(vrprops::prop::load(&test_prop()).expect("the test prop loads"))
}

fn synthetic(p: &vrprops::prop::Prop, seed: u64, frames: u64) -> Box<dyn FrameSource> {
    Box::new(
        SyntheticSource::new(
            &p.mesh,
            &p.dataset_config(),
            SyntheticOptions {
                seed,
                frames: Some(frames),
                ..Default::default()
            },
        )
        .unwrap(),
    )
}

fn quat(s: &TrackState) -> Quat {
    Quat::from_quaternion(nalgebra::Quaternion::new(
        s.rotation[3],
        s.rotation[0],
        s.rotation[1],
        s.rotation[2],
    ))
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// The test-set rotation median the prop was trained to (prop.json metrics).
fn trained_rotation_median(p: &vrprops::prop::Prop) -> f32 {
    p.manifest
        .metrics
        .as_ref()
        .and_then(|m| m.get("rotation_median_deg"))
        .and_then(|v| v.as_f64())
        .expect("the test prop records its test metrics") as f32
}

#[test]
fn tracks_the_synthetic_trajectory_step_by_step() {
    let p = prop();
    let expected = trained_rotation_median(&p);
    let mut t = Tracker::new(p.clone(), synthetic(&p, 11, 90), TrackerOptions::default()).unwrap();
    let (mut rot, mut pos) = (Vec::new(), Vec::new());
    loop {
        match t.step() {
            Ok(s) => {
                assert_eq!(s.status, TrackStatus::Tracking, "frame {}", s.frame);
                assert!(s.valid && s.predicted && s.has_depth && s.in_view);
                assert_eq!(s.weights.len(), p.manifest.blendshapes.len());
                assert!(s.weights.iter().all(|w| (0.0..=1.0).contains(w)));
                let gt = t.ground_truth(s.frame).unwrap();
                rot.push(quat(&s).angle_to(&gt.rotation).to_degrees());
                pos.push(vrprops::track::tracker::distance(
                    &s.position,
                    &gt.translation,
                ));
            }
            Err(TrackError::Capture(CaptureError::EndOfStream(n))) => {
                assert_eq!(n, 90);
                break;
            }
            Err(e) => panic!("{e}"),
        }
    }
    let (r, d) = (median(rot), median(pos));
    eprintln!(
        "rotation median {r:.2} deg (test set {expected:.2}), position median {:.2} mm",
        1000.0 * d
    );
    // The filtered smooth trajectory is no harder than random test poses.
    assert!(r < 1.5 * expected + 3.0, "{r} vs {expected}");
    // Depth plus the view-dependent centroid offset gives the position: within a centimetre
    // (4.9 mm measured; a constant offset per prop gave 9.0 mm).
    assert!(d < 0.010, "{d}");
}

#[test]
fn background_threads_process_every_recorded_frame_and_end() {
    let p = prop();
    let opt = TrackerOptions {
        lossless: true,
        every: 2,
        ..Default::default()
    };
    let mut t = Tracker::new(p.clone(), synthetic(&p, 5, 40), opt).unwrap();
    assert!(t.latest().is_none());
    t.start().unwrap();
    assert!(matches!(t.start(), Err(TrackError::State(_))));
    assert!(matches!(t.step(), Err(TrackError::State(_))));
    let reader = t.reader();
    let probe = std::thread::spawn(move || {
        // Another thread reads while the tracker works.
        let mut seen = 0;
        for _ in 0..2000 {
            if reader.with_latest(|s| s.is_some()) {
                seen += 1;
            }
            if reader.run_state() == RunState::Ended {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        seen
    });
    assert!(t.wait_ended(Duration::from_secs(120)));
    assert!(probe.join().unwrap() > 0);
    assert_eq!(t.run_state(), RunState::Ended);
    let s = t.latest().unwrap();
    assert_eq!((s.frame, s.processed, s.dropped), (39, 40, 0));
    t.stop().unwrap();
    // Every second found frame ran the network.
    assert!(matches!(
        t.step(),
        Err(TrackError::Capture(CaptureError::EndOfStream(40)))
    ));
    // Start again after the end: the threads end at once.
    t.start().unwrap();
    assert!(t.wait_ended(Duration::from_secs(10)));
    t.stop().unwrap();
}

#[test]
fn an_image_folder_replays_the_same_frames_to_the_same_states() {
    let p = prop();
    let dir = tempfile::tempdir().unwrap();
    let mut src = synthetic(&p, 21, 12);
    let mut frames = Vec::new();
    while let Ok(f) = src.next_frame(Duration::from_secs(1)) {
        write_frame(dir.path(), &f, 30.0).unwrap();
        frames.push(f);
    }
    assert_eq!(frames.len(), 12);
    // Frames read back exactly.
    let mut back = ImageFolderSource::open(dir.path()).unwrap();
    for f in &frames {
        assert_eq!(&back.next_frame(Duration::from_secs(1)).unwrap(), f);
    }
    let run = |source: Box<dyn FrameSource>| -> Vec<TrackState> {
        let mut t = Tracker::new(p.clone(), source, TrackerOptions::default()).unwrap();
        let mut out = Vec::new();
        while let Ok(mut s) = t.step() {
            s.latency = Default::default();
            out.push(s);
        }
        out
    };
    let a = run(synthetic(&p, 21, 12));
    let spec: SourceSpec = format!("images:{}", dir.path().display()).parse().unwrap();
    let b = run(spec.open(&p.mesh, &p.dataset_config()).unwrap());
    assert_eq!(a.len(), 12);
    assert_eq!(a, b);
}

#[test]
fn the_object_leaving_the_view_is_coasted_then_lost_then_found() {
    let p = prop();
    let mut src = synthetic(&p, 2, 40);
    let mut frames = Vec::new();
    while let Ok(f) = src.next_frame(Duration::from_secs(1)) {
        frames.push(f);
    }
    // Frames 10..30 show only the background.
    let bg = frames[0].rgb[..3].to_vec();
    for f in &mut frames[10..30] {
        for px in f.rgb.chunks_exact_mut(3) {
            px.copy_from_slice(&bg);
        }
    }
    struct Replay(std::vec::IntoIter<vrprops::capture::CaptureFrame>);
    impl FrameSource for Replay {
        fn next_frame(
            &mut self,
            _: Duration,
        ) -> Result<vrprops::capture::CaptureFrame, CaptureError> {
            self.0.next().ok_or(CaptureError::EndOfStream(40))
        }
        fn fps(&self) -> f32 {
            30.0
        }
        fn describe(&self) -> String {
            "replay".into()
        }
    }
    let opt = TrackerOptions {
        lost_after: 5,
        ..Default::default()
    };
    let mut t = Tracker::new(p.clone(), Box::new(Replay(frames.into_iter())), opt).unwrap();
    let states: Vec<TrackState> = std::iter::from_fn(|| t.step().ok()).collect();
    assert_eq!(states.len(), 40);
    assert!(states[..10]
        .iter()
        .all(|s| s.status == TrackStatus::Tracking));
    // Coasting carries the extrapolated pose, flagged not valid.
    assert!(states[10..14]
        .iter()
        .all(|s| s.status == TrackStatus::Coasting && !s.valid && s.position[2] > 0.1));
    assert!(states[14..30]
        .iter()
        .all(|s| s.status == TrackStatus::Lost && !s.valid));
    assert!(states[30..]
        .iter()
        .all(|s| s.status == TrackStatus::Tracking && s.valid));
}

#[test]
fn a_wrong_prop_version_and_missing_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let src = test_prop();
    for f in ["model.glb", "model.onnx"] {
        std::fs::copy(src.join(f), dir.path().join(f)).unwrap();
    }
    let mut j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(src.join("prop.json")).unwrap()).unwrap();
    j["version"] = 99.into();
    std::fs::write(dir.path().join("prop.json"), j.to_string()).unwrap();
    let e = vrprops::prop::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("version 99") && e.contains("prop.json"), "{e}");
    let e = vrprops::prop::load(&dir.path().join("absent"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("prop.json") && e.contains("cannot read"), "{e}");
    // A prop written before `paint` existed is flat; an unknown paint is refused.
    j["version"] = 1.into();
    assert_eq!(
        j.get("paint"),
        None,
        "the committed test prop predates `paint`"
    );
    std::fs::write(dir.path().join("prop.json"), j.to_string()).unwrap();
    let old = vrprops::prop::load(dir.path()).unwrap();
    assert_eq!(old.manifest.paint, vrprops::vision::Paint::Flat);
    j["paint"] = "shaded".into();
    std::fs::write(dir.path().join("prop.json"), j.to_string()).unwrap();
    let shaded = vrprops::prop::load(dir.path()).unwrap();
    assert_eq!(
        shaded.dataset_config().paint,
        vrprops::vision::Paint::Shaded
    );
    j["paint"] = "glossy".into();
    std::fs::write(dir.path().join("prop.json"), j.to_string()).unwrap();
    assert!(vrprops::prop::load(dir.path()).is_err());
    j.as_object_mut().unwrap().remove("paint");
    j["layout"]["std"] = serde_json::json!([1.0]);
    std::fs::write(dir.path().join("prop.json"), j.to_string()).unwrap();
    assert!(vrprops::prop::load(dir.path()).is_err());
    // A camera source: a build without RealSense says so; with it, a machine without a camera
    // (this one) says that none is connected.
    let p = prop();
    let e = "realsense"
        .parse::<SourceSpec>()
        .unwrap()
        .open(&p.mesh, &p.dataset_config())
        .err()
        .unwrap();
    if cfg!(feature = "realsense") {
        assert!(matches!(e, CaptureError::Disconnected(_)), "{e}");
        assert!(e.to_string().contains("no RealSense camera"), "{e}");
    } else {
        assert!(matches!(e, CaptureError::Unsupported(_)), "{e}");
    }
    let e = "bag:/nonexistent.db3"
        .parse::<SourceSpec>()
        .unwrap()
        .open(&p.mesh, &p.dataset_config())
        .err()
        .unwrap();
    if cfg!(feature = "realsense") {
        assert!(matches!(e, CaptureError::Io { .. }), "{e}");
    }
    assert!("nonsense:1".parse::<SourceSpec>().is_err());
}

#[test]
fn a_live_source_drops_stale_frames_and_counts_them() {
    let p = prop();
    let mut src = synthetic(&p, 4, 6);
    let frames: Vec<_> =
        std::iter::from_fn(|| src.next_frame(Duration::from_secs(1)).ok()).collect();
    // A camera-like source that delivers 150 frames as fast as it can (faster than inference).
    struct Burst {
        frames: Vec<vrprops::capture::CaptureFrame>,
        n: u64,
    }
    impl FrameSource for Burst {
        fn next_frame(
            &mut self,
            _: Duration,
        ) -> Result<vrprops::capture::CaptureFrame, CaptureError> {
            if self.n == 150 {
                return Err(CaptureError::EndOfStream(150));
            }
            let mut f = self.frames[(self.n % 6) as usize].clone();
            f.number = self.n;
            f.timestamp_s = self.n as f64 / 30.0;
            self.n += 1;
            Ok(f)
        }
        fn fps(&self) -> f32 {
            30.0
        }
        fn describe(&self) -> String {
            "burst".into()
        }
    }
    let opt = TrackerOptions {
        lossless: false,
        ..Default::default()
    };
    let mut t = Tracker::new(p.clone(), Box::new(Burst { frames, n: 0 }), opt).unwrap();
    t.start().unwrap();
    assert!(t.wait_ended(Duration::from_secs(120)));
    t.stop().unwrap();
    let s = t.latest().unwrap();
    // Every frame was either tracked or replaced by a newer one; the last one was tracked.
    assert_eq!(
        s.processed + s.dropped,
        150,
        "{} + {}",
        s.processed,
        s.dropped
    );
    assert_eq!(s.frame, 149);
    assert!(s.dropped > 0);
}

/// The depth fit on fresh test crops of the test prop (real ONNX Runtime prediction as the
/// start, D435-like depth noise): it must recover the shape the network does not see and a
/// finer rotation; and off, the tracker runs the network alone.
#[test]
fn the_depth_fit_recovers_the_shape_that_the_network_misses() {
    let p = prop();
    let g = vrprops::dataset::Generator::new(&p.mesh, &p.dataset_config(), 77).unwrap();
    let mut predictor = vrprops::track::Predictor::load(
        &p.network_path(),
        &vrprops::track::PredictorOptions::default(),
    )
    .unwrap();
    let fit = vrprops::track::refine::DepthFit::new(
        &p.mesh,
        &p.classifier,
        p.manifest.layout.components,
        vrprops::track::refine::RefineOptions::default(),
    )
    .unwrap();
    let m = vrprops::track::eval::evaluate(&mut predictor, &p.manifest.layout, &g, 16, Some(&fit))
        .unwrap();
    let f = m.depth_fit.as_ref().expect("measured with the fit");
    let coef = |v: &[f32]| v[..p.manifest.layout.components].iter().sum::<f32>();
    let c = p.manifest.layout.components as f32;
    eprintln!(
        "network: MSE/param {:.3}, coefficients {:.3}, rotation median {:.1} deg; with the fit: \
         {:.3}, {:.3}, {:.2} deg, position median {:.2} mm, {:.1} ms per fit",
        m.mse_per_param,
        coef(&m.mse) / c,
        m.rotation_median_deg,
        f.mse_per_param,
        coef(&f.mse) / c,
        f.rotation_median_deg,
        f.position_median_mm,
        f.fit_ms
    );
    assert_eq!(f.unfitted, 0);
    assert!(
        coef(&f.mse) < 0.5 * coef(&m.mse),
        "{:?} vs {:?}",
        f.mse,
        m.mse
    );
    assert!(f.rotation_median_deg < 2.0, "{}", f.rotation_median_deg);
    assert!(f.position_median_mm < 3.0, "{}", f.position_median_mm);
    // Without the fit, the same measurement has no fit section.
    let m =
        vrprops::track::eval::evaluate(&mut predictor, &p.manifest.layout, &g, 2, None).unwrap();
    assert!(m.depth_fit.is_none());
    // A tracker without the fit runs and reports no fit time.
    let opt = TrackerOptions {
        depth_fit: None,
        ..Default::default()
    };
    let mut t = Tracker::new(p.clone(), synthetic(&p, 5, 3), opt).unwrap();
    let s = t.step().unwrap();
    assert!(s.valid);
    assert_eq!(s.latency.fit_ms, 0.0);
    let bad = TrackerOptions {
        depth_fit: Some(vrprops::track::refine::RefineOptions {
            iterations: 0,
            ..Default::default()
        }),
        ..Default::default()
    };
    assert!(matches!(
        Tracker::new(p.clone(), synthetic(&p, 5, 3), bad),
        Err(TrackError::Invalid(_))
    ));
    // A thread count that would wrap the C int ONNX Runtime takes is refused.
    let many = TrackerOptions {
        threads: 1 << 31,
        ..Default::default()
    };
    let e = Tracker::new(p.clone(), synthetic(&p, 5, 3), many).unwrap_err();
    assert!(e.to_string().contains("threads"), "{e}");
}

/// A source that hands out `frames` and then panics, as a broken driver might.
struct PanicsAfter(std::vec::IntoIter<vrprops::capture::CaptureFrame>);

impl FrameSource for PanicsAfter {
    fn next_frame(&mut self, _: Duration) -> Result<vrprops::capture::CaptureFrame, CaptureError> {
        match self.0.next() {
            Some(f) => Ok(f),
            None => panic!("the driver fell over"),
        }
    }
    fn fps(&self) -> f32 {
        30.0
    }
    fn describe(&self) -> String {
        "panics".into()
    }
}

fn frames_of(p: &vrprops::prop::Prop, seed: u64, n: u64) -> Vec<vrprops::capture::CaptureFrame> {
    let mut src = synthetic(p, seed, n);
    std::iter::from_fn(|| src.next_frame(Duration::from_secs(1)).ok()).collect()
}

/// A panic on a worker thread ends the run as FAILED with its message, the last pose stops
/// being valid, and stop returns (the host engine keeps running).
#[test]
fn a_panicking_source_fails_the_run_and_the_pose_is_not_left_valid() {
    let p = prop();
    let frames = frames_of(&p, 5, 12);
    let mut t = Tracker::new(
        p.clone(),
        Box::new(PanicsAfter(frames.into_iter())),
        TrackerOptions::default(),
    )
    .unwrap();
    t.start().unwrap();
    let t0 = std::time::Instant::now();
    while t.run_state() != RunState::Failed && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(t.run_state(), RunState::Failed);
    let e = t.last_error().unwrap_or_default();
    assert!(
        e.contains("panicked") && e.contains("the driver fell over"),
        "{e}"
    );
    if let Some(st) = t.latest() {
        assert!(!st.valid, "a frozen pose passes for tracking");
    }
    t.stop().unwrap();
}

/// Frames must carry a finite time that does not go back; after a gap of over half a second
/// the state is not extrapolated but the prop acquired afresh.
#[test]
fn timestamps_are_checked_and_a_long_gap_starts_afresh() {
    let p = prop();
    let frames = frames_of(&p, 9, 8);
    let mut pipe = vrprops::track::Pipeline::new(p.clone(), TrackerOptions::default()).unwrap();
    let mut nan = frames[0].clone();
    nan.timestamp_s = f64::NAN;
    assert!(matches!(
        pipe.process(&nan, 0.0),
        Err(TrackError::Capture(CaptureError::Invalid(_)))
    ));
    let states: Vec<TrackState> = frames[..6]
        .iter()
        .map(|f| pipe.process(f, 0.0).unwrap())
        .collect();
    assert!(
        states[1..]
            .iter()
            .all(|s| s.status == TrackStatus::Tracking),
        "{:?}",
        states.iter().map(|s| s.status).collect::<Vec<_>>()
    );
    // A continuing state measures innovations; a fresh one starts from its first measurement.
    assert!(states[5].position_innovation > 0.0);
    let e = pipe.process(&frames[2], 0.0).unwrap_err();
    assert!(e.to_string().contains("must not go back"), "{e}");
    let mut late = frames[6].clone();
    late.timestamp_s += 1.0;
    let st = pipe.process(&late, 0.0).unwrap();
    assert_eq!(
        (st.position_innovation, st.rotation_innovation_deg),
        (0.0, 0.0),
        "a 1 s gap was extrapolated over"
    );
}

/// A state nobody refreshes turns stale: after 0.5 s without a new frame the readers report
/// `stale`, not valid, with its age, whatever the pipeline said (a stalled or unplugged camera
/// must not leave a frozen pose passing for tracking).
#[test]
fn a_state_without_news_becomes_stale_and_not_valid() {
    let p = prop();
    let mut t = Tracker::new(p.clone(), synthetic(&p, 3, 10), TrackerOptions::default()).unwrap();
    let first = t.step().unwrap();
    assert!(first.valid && first.status == TrackStatus::Tracking);
    let now = t.latest().unwrap();
    assert!(now.valid && now.age_s < 0.5, "{}", now.age_s);
    std::thread::sleep(vrprops::track::tracker::STALE_AFTER + Duration::from_millis(100));
    let later = t.latest().unwrap();
    assert_eq!(later.status, TrackStatus::Stale);
    assert!(!later.valid && later.age_s > 0.5, "{later:?}");
    assert_eq!(later.position, first.position, "the last pose as it was");
    let mut into = first.clone();
    assert!(t.latest_into(&mut into));
    assert!(!into.valid && into.status == TrackStatus::Stale);
    // News again: fresh and valid.
    let again = t.step().unwrap();
    assert!(again.valid && t.latest().unwrap().valid);
}

/// A source whose `next_frame` never returns in time (a driver call that hangs).
struct Hang;

impl FrameSource for Hang {
    fn next_frame(&mut self, _: Duration) -> Result<vrprops::capture::CaptureFrame, CaptureError> {
        std::thread::sleep(Duration::from_secs(8));
        Err(CaptureError::Timeout(Duration::from_secs(8)))
    }
    fn fps(&self) -> f32 {
        30.0
    }
    fn describe(&self) -> String {
        "a hanging camera".into()
    }
}

/// Stop (and so drop and the C API's free) returns within its bound whatever the source does:
/// the stuck thread is left to end on its own and the run reported FAILED with why.
#[test]
fn stop_returns_within_its_bound_when_the_source_hangs() {
    let p = prop();
    let mut t = Tracker::new(p, Box::new(Hang), TrackerOptions::default()).unwrap();
    t.start().unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let t0 = std::time::Instant::now();
    let e = t.stop().unwrap_err().to_string();
    let took = t0.elapsed();
    assert!(
        took < vrprops::track::tracker::STOP_BOUND + Duration::from_millis(500),
        "{took:?}"
    );
    assert!(e.contains("capture thread did not stop"), "{e}");
    assert_eq!(t.run_state(), RunState::Failed);
    assert!(t.last_error().unwrap().contains("did not stop"));
    // Dropping it is as quick: the threads are already detached.
    let t0 = std::time::Instant::now();
    drop(t);
    assert!(t0.elapsed() < Duration::from_secs(1));
}

/// A synthetic camera paced at a very slow rate does not make a stop wait for its next frame:
/// its wait is bounded by the frame timeout.
#[test]
fn a_slow_paced_source_stops_within_the_bound() {
    let p = prop();
    let src = SyntheticSource::new(
        &p.mesh,
        &p.dataset_config(),
        SyntheticOptions {
            seed: 4,
            realtime: true,
            fps: 0.01,
            ..Default::default()
        },
    )
    .unwrap();
    let opt = TrackerOptions {
        timeout: Duration::from_millis(300),
        ..Default::default()
    };
    let mut t = Tracker::new(p, Box::new(src), opt).unwrap();
    t.start().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let t0 = std::time::Instant::now();
    t.stop().unwrap();
    assert!(
        t0.elapsed() < vrprops::track::tracker::STOP_BOUND,
        "{:?}",
        t0.elapsed()
    );
}

/// A cancelled predictor fails its runs at once until reset: what stop uses to end a model
/// run that would not return.
#[test]
fn a_cancelled_prediction_fails_until_reset() {
    let p = prop();
    let mut pr = vrprops::track::Predictor::load(&p.network_path(), &Default::default()).unwrap();
    let s = pr.input_size();
    let x = vec![0.0f32; 3 * s * s];
    assert!(pr.predict(&x, 1).is_ok());
    let c = pr.canceller();
    c.cancel();
    assert!(pr.predict(&x, 1).is_err());
    c.reset();
    assert!(pr.predict(&x, 1).is_ok());
}

/// Poses at display time: each tracked state extrapolated one frame (33 ms) ahead by the
/// filters' velocities, against the truth of the next frame; the frame's own pose held as the
/// baseline. And through the reader: a time beyond 0.1 s of the frame is not valid.
#[test]
fn states_extrapolated_a_frame_ahead_match_the_truth_then() {
    let p = prop();
    let n = 150;
    let mut t = Tracker::new(p.clone(), synthetic(&p, 11, n), TrackerOptions::default()).unwrap();
    let states: Vec<TrackState> = (0..n).map(|_| t.step().unwrap()).collect();
    let (mut ahead, mut held) = ((Vec::new(), Vec::new()), (Vec::new(), Vec::new()));
    let dt = 1.0 / 30.0;
    // The first frames settle the filters' velocities.
    for s in states.iter().skip(10).filter(|s| s.valid) {
        let Some(gt) = t.ground_truth(s.frame + 1) else {
            continue;
        };
        let mut e = s.clone();
        (e.position, e.rotation) = s.extrapolated(dt);
        let a = vrprops::track::tracker::truth_errors(&e, &gt);
        let h = vrprops::track::tracker::truth_errors(s, &gt);
        ahead.0.push(1000.0 * a.position_m);
        ahead.1.push(a.rotation_deg);
        held.0.push(1000.0 * h.position_m);
        held.1.push(h.rotation_deg);
    }
    assert!(ahead.0.len() > 100, "{} tracked frames", ahead.0.len());
    let (pa, ra) = (median(ahead.0), median(ahead.1));
    let (ph, rh) = (median(held.0), median(held.1));
    eprintln!("33 ms ahead: position {pa:.2} mm, rotation {ra:.2} deg (the frame's pose held: {ph:.2} mm, {rh:.2} deg)");
    assert!(pa <= 3.0 && ra <= 1.0, "{pa} mm, {ra} deg");
    // Through the reader, on the library's clock: near the frame valid, far from it not.
    let reader = t.reader();
    let now = vrprops::track::clock::now_ns();
    reader.with_latest(|s| {
        let s = s.unwrap();
        let (_, _, valid, _) = s.at(now);
        assert_eq!(valid, s.valid);
        let (_, _, valid, status) = s.at(now + 1_000_000_000);
        assert!(!valid && status == TrackStatus::Stale);
    });
}
