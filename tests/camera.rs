//! One camera, several props: two trackers (the sponge and Spot, tests/data) on one synthetic
//! camera, each with its own inference thread, against the same props tracked alone on the
//! same paths, in the studio and in the room; the scene's rules (props before the start, no
//! step) and stopping one tracker while the other runs.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use vrprops::capture::scene::Scene;
use vrprops::capture::synthetic::{SyntheticOptions, SyntheticSource};
use vrprops::capture::FrameSource;
use vrprops::capture::SourceSpec;
use vrprops::prop::Prop;
use vrprops::track::tracker::truth_errors;
use vrprops::track::{Camera, RunState, TrackError, TrackState, Tracker, TrackerOptions};

fn load(name: &str) -> Arc<Prop> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("tests/data/{name}.vrprop"));
    Arc::new(vrprops::prop::load(&p).expect("the test prop loads"))
}

fn options(prop: &Prop) -> TrackerOptions {
    TrackerOptions {
        lossless: true,
        depth_fit: vrprops::track::refine::RefineOptions::from_settings(&prop.manifest.track),
        ..Default::default()
    }
}

fn synthetic(seed: u64, frames: u64) -> SyntheticOptions {
    SyntheticOptions {
        seed,
        frames: Some(frames),
        ..Default::default()
    }
}

fn room(seed: u64, frames: u64) -> SyntheticOptions {
    SyntheticOptions {
        scene: Scene::Room,
        ..synthetic(seed, frames)
    }
}

fn scene(props: &[Arc<Prop>], seed: u64, frames: u64) -> SyntheticSource {
    scene_with(props, synthetic(seed, frames))
}

fn scene_with(props: &[Arc<Prop>], opt: SyntheticOptions) -> SyntheticSource {
    let configs: Vec<_> = props.iter().map(|p| p.dataset_config()).collect();
    let pairs: Vec<_> = props
        .iter()
        .zip(&configs)
        .map(|(p, c)| (&p.mesh, c))
        .collect();
    SyntheticSource::scene(&pairs, opt).expect("the scene")
}

/// A tracker's states against the truth of their frames.
#[derive(Debug, Default)]
struct Errors {
    frames: usize,
    valid: usize,
    rotation_deg: Vec<f32>,
    position_mm: Vec<f32>,
}

impl Errors {
    fn add(&mut self, st: &TrackState, tracker: &Tracker) {
        self.frames += 1;
        if !st.valid {
            return;
        }
        self.valid += 1;
        let gt = tracker.ground_truth(st.frame).expect("synthetic truth");
        let e = truth_errors(st, &gt);
        self.rotation_deg.push(e.rotation_deg);
        self.position_mm.push(1000.0 * e.position_m);
    }

    fn median(v: &[f32]) -> f32 {
        let mut v = v.to_vec();
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f32::INFINITY)
    }

    fn summary(&self) -> (f32, f32, f32) {
        (
            self.valid as f32 / self.frames.max(1) as f32,
            Self::median(&self.rotation_deg),
            Self::median(&self.position_mm),
        )
    }
}

/// Prop `index` of the scene alone on its path, stepped frame by frame.
fn alone(props: &[Arc<Prop>], index: usize, opt: SyntheticOptions) -> Errors {
    let frames = opt.frames.unwrap_or(0);
    let source = scene_with(props, opt).keep_only(index).unwrap();
    let p = Arc::clone(&props[index]);
    let mut t = Tracker::new(Arc::clone(&p), Box::new(source), options(&p)).unwrap();
    let mut e = Errors::default();
    for _ in 0..frames {
        let st = t.step().unwrap();
        e.add(&st, &t);
    }
    e
}

/// Every tracker's distinct published states until all runs end (polled every millisecond;
/// the lossless camera waits for the slowest, so few are missed).
fn run_together(trackers: &mut [Tracker], limit: Duration) -> Vec<Errors> {
    for t in trackers.iter_mut() {
        t.start().unwrap();
    }
    let mut seen: Vec<BTreeMap<u64, TrackState>> = vec![BTreeMap::new(); trackers.len()];
    let t0 = Instant::now();
    loop {
        for (t, s) in trackers.iter().zip(&mut seen) {
            if let Some(st) = t.latest() {
                s.entry(st.frame).or_insert(st);
            }
        }
        let ended = trackers.iter().all(|t| t.run_state() != RunState::Running);
        if ended || t0.elapsed() > limit {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    for t in trackers.iter_mut() {
        assert_eq!(t.run_state(), RunState::Ended, "{:?}", t.last_error());
        t.stop().unwrap();
    }
    trackers
        .iter()
        .zip(&seen)
        .map(|(t, s)| {
            let mut e = Errors::default();
            for st in s.values() {
                e.add(st, t);
            }
            e
        })
        .collect()
}

/// Every prop of `props` tracked by its own tracker on one synthetic camera of `opt`.
fn track_on_one_camera(props: &[Arc<Prop>], opt: SyntheticOptions) -> Vec<Errors> {
    let camera = Camera::open(&SourceSpec::Synthetic(opt), Duration::from_secs(2)).unwrap();
    let mut trackers: Vec<Tracker> = props
        .iter()
        .map(|p| Tracker::on_camera(Arc::clone(p), &camera, options(p)).unwrap())
        .collect();
    run_together(&mut trackers, Duration::from_secs(300))
}

/// A prop tracked beside others (`together`) as well as alone on its path (`single`): at least
/// 80% of the `frames` published, valid within 5 points, medians within 20% (and a floor at
/// the noise of a median).
fn assert_as_well_as_alone(together: &Errors, single: &Errors, frames: u64) {
    let (valid1, rot1, pos1) = single.summary();
    let (valid2, rot2, pos2) = together.summary();
    assert!(
        together.frames as u64 >= frames * 8 / 10,
        "{} states",
        together.frames
    );
    assert!(valid2 >= valid1 - 0.05, "{valid2} vs {valid1}");
    assert!(rot2 <= 1.2 * rot1 + 0.1, "rotation {rot2} vs {rot1}");
    assert!(pos2 <= 1.2 * pos1 + 0.1, "position {pos2} vs {pos1}");
}

#[test]
fn two_props_on_one_synthetic_camera_track_as_well_as_each_alone() {
    let props = [load("sponge"), load("spot")];
    let (seed, frames) = (3, 90);
    let together = track_on_one_camera(&props, synthetic(seed, frames));
    for (k, e) in together.iter().enumerate() {
        let single = alone(&props, k, synthetic(seed, frames));
        let (valid1, rot1, pos1) = single.summary();
        let (valid2, rot2, pos2) = e.summary();
        eprintln!(
            "{}: alone {:.0}% valid, rotation median {rot1:.3} deg, position {pos1:.3} mm; \
             with the other prop {:.0}% of {} states, {rot2:.3} deg, {pos2:.3} mm",
            props[k].manifest.name,
            100.0 * valid1,
            100.0 * valid2,
            e.frames
        );
        assert_as_well_as_alone(e, &single, frames);
    }
}

/// Two props in one room (clutter, hands, light, D435 artefacts): each is held (the first by
/// the room's hands, the second by one of them), and the sponge, tracked on the shared camera
/// beside Spot and its hand, does as well as alone in the same room on the same path.
#[test]
fn two_props_in_one_room_are_each_held_and_the_sponge_tracks_as_well_as_alone() {
    let props = [load("sponge"), load("spot")];
    let (seed, frames) = (31, 60);
    // Both props in view, each with a hand on it, and the hands hide some of their pixels.
    let mut both = scene_with(&props, room(seed, 4));
    let mut first = scene_with(&props, room(seed, 4)).keep_only(0).unwrap();
    for _ in 0..4 {
        both.next_frame(Duration::from_secs(5)).unwrap();
        first.next_frame(Duration::from_secs(5)).unwrap();
        let (b, f) = (
            both.last_room_stats().unwrap(),
            first.last_room_stats().unwrap(),
        );
        assert_eq!((b.props_held, f.props_held), (2, 1), "{b:?} {f:?}");
        assert!(b.hand_cover > 0.02 && f.hand_cover > 0.02, "{b:?} {f:?}");
    }

    let together = track_on_one_camera(&props, room(seed, frames));
    let single = alone(&props, 0, room(seed, frames));
    let (valid1, rot1, pos1) = single.summary();
    let (valid2, rot2, pos2) = together[0].summary();
    eprintln!(
        "sponge in the room: alone {:.0}% valid, rotation median {rot1:.3} deg, position \
         {pos1:.3} mm; beside Spot {:.0}% of {} states, {rot2:.3} deg, {pos2:.3} mm; Spot {:.0}% \
         valid",
        100.0 * valid1,
        100.0 * valid2,
        together[0].frames,
        100.0 * together[1].summary().0
    );
    assert!(valid1 >= 0.8, "the sponge alone in the room: {valid1}");
    assert_as_well_as_alone(&together[0], &single, frames);
}

#[test]
fn a_synthetic_scene_takes_its_props_before_it_starts_and_is_not_stepped() {
    let props = [load("sponge"), load("spot")];
    let camera = Camera::open(
        &SourceSpec::Synthetic(synthetic(1, 1000)),
        Duration::from_secs(2),
    )
    .unwrap();
    let mut a = Tracker::on_camera(Arc::clone(&props[0]), &camera, options(&props[0])).unwrap();
    assert!(matches!(a.step(), Err(TrackError::State(_))));
    a.start().unwrap();
    let late = Tracker::on_camera(Arc::clone(&props[1]), &camera, options(&props[1]));
    assert!(matches!(late, Err(TrackError::State(_))), "{late:?}");
    let t0 = Instant::now();
    while a.latest().is_none() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(a.latest().is_some());
    // The scene has the sponge alone, on the single-prop path: its truth is that of a
    // one-prop source.
    let single = scene(&props[..1], 1, 1000);
    let st = a.latest().unwrap();
    assert_eq!(a.ground_truth(st.frame), Some(single.state(st.frame)));
    a.stop().unwrap();
}

#[test]
fn stopping_one_tracker_leaves_the_other_fed_and_the_camera_ends_with_the_last() {
    let props = [load("sponge"), load("spot")];
    let camera = Camera::open(
        &SourceSpec::Synthetic(synthetic(2, 400)),
        Duration::from_secs(2),
    )
    .unwrap();
    let mut a = Tracker::on_camera(Arc::clone(&props[0]), &camera, options(&props[0])).unwrap();
    let mut b = Tracker::on_camera(Arc::clone(&props[1]), &camera, options(&props[1])).unwrap();
    a.start().unwrap();
    b.start().unwrap();
    assert_eq!(camera.running(), 2);
    let wait_for = |t: &Tracker, frame: u64| {
        let t0 = Instant::now();
        while t.latest().is_none_or(|s| s.frame < frame) && t0.elapsed() < Duration::from_secs(120)
        {
            std::thread::sleep(Duration::from_millis(5));
        }
        t.latest().map_or(0, |s| s.frame)
    };
    assert!(wait_for(&b, 5) >= 5);
    let t0 = Instant::now();
    a.stop().unwrap();
    assert!(t0.elapsed() < Duration::from_secs(3));
    assert_eq!(camera.running(), 1);
    let at_stop = a.latest().unwrap().frame;
    let b_then = b.latest().unwrap().frame;
    // b goes on; a, stopped, is no longer fed.
    assert!(wait_for(&b, b_then + 10) >= b_then + 10);
    assert_eq!(a.latest().unwrap().frame, at_stop);
    assert_eq!(a.run_state(), RunState::Stopped);
    // Restarted, a is fed again from the camera's current frame.
    a.start().unwrap();
    assert!(wait_for(&a, at_stop + 5) >= at_stop + 5);
    drop(camera);
    a.stop().unwrap();
    b.stop().unwrap();
}
