//! The tracker in a real-looking room (the synthetic source's `room` scene: clutter in the
//! prop's colours, hands, changing light, JPEG, D435 depth artefacts) and before plain walls of
//! any colour, with the committed test prop (tests/data), the real ONNX Runtime and the CLI.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use vrprops::capture::scene::Scene;
use vrprops::capture::synthetic::{Away, SyntheticOptions, SyntheticSource};
use vrprops::capture::FrameSource;
use vrprops::track::{Pipeline, TrackStatus, TrackerOptions};

fn test_prop() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sponge.vrprop")
}

fn prop() -> Arc<vrprops::prop::Prop> {
    load(&test_prop())
}

fn spot() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/spot.vrprop")
}

fn load(path: &std::path::Path) -> Arc<vrprops::prop::Prop> {
    Arc::new(vrprops::prop::load(path).expect("the test prop loads"))
}

/// One tracked frame.
struct Frame {
    status: TrackStatus,
    /// The centroid was in the image.
    in_view: bool,
    /// Some of the prop was in the image.
    visible: bool,
    /// Rotation (deg) and position (mm) errors of a valid state.
    err: Option<(f32, f32)>,
}

struct Run {
    frames: Vec<Frame>,
    hand_cover: Vec<f32>,
}

fn track(scene: Scene, seed: u64, frames: u64, away: Option<Away>) -> Run {
    track_prop(prop(), scene, seed, frames, away)
}

fn track_prop(
    p: Arc<vrprops::prop::Prop>,
    scene: Scene,
    seed: u64,
    frames: u64,
    away: Option<Away>,
) -> Run {
    track_with(p, scene, seed, frames, away, TrackerOptions::default())
}

fn track_with(
    p: Arc<vrprops::prop::Prop>,
    scene: Scene,
    seed: u64,
    frames: u64,
    away: Option<Away>,
    opt: TrackerOptions,
) -> Run {
    let mut src = SyntheticSource::new(
        &p.mesh,
        &p.dataset_config(),
        SyntheticOptions {
            seed,
            frames: Some(frames),
            scene,
            away,
            ..Default::default()
        },
    )
    .unwrap();
    let mut pipe = Pipeline::new(p.clone(), opt).unwrap();
    let mut run = Run {
        frames: Vec::new(),
        hand_cover: Vec::new(),
    };
    while let Ok(f) = src.next_frame(std::time::Duration::from_secs(5)) {
        let st = pipe.process(&f, 0.0).unwrap();
        let gt = src.state(f.number);
        if let Some(r) = src.last_room_stats() {
            run.hand_cover.push(r.hand_cover);
        }
        let err = st.valid.then(|| {
            let e = vrprops::track::tracker::truth_errors(&st, &gt);
            (e.rotation_deg, 1000.0 * e.position_m)
        });
        run.frames.push(Frame {
            status: st.status,
            in_view: gt.in_view,
            visible: gt.visible,
            err,
        });
    }
    run
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

impl Run {
    fn tracked_in_view(&self) -> f32 {
        let in_view: Vec<_> = self.frames.iter().filter(|f| f.in_view).collect();
        in_view.iter().filter(|f| f.err.is_some()).count() as f32 / in_view.len() as f32
    }
    fn rotation_median(&self) -> f32 {
        median(
            self.frames
                .iter()
                .filter_map(|f| f.err.map(|e| e.0))
                .collect(),
        )
    }
    fn position_median(&self) -> f32 {
        median(
            self.frames
                .iter()
                .filter_map(|f| f.err.map(|e| e.1))
                .collect(),
        )
    }
}

#[test]
fn the_prop_is_tracked_in_a_cluttered_room_with_hands_on_it() {
    let run = track(Scene::Room, 31, 60, None);
    let (tracked, rot, pos) = (
        run.tracked_in_view(),
        run.rotation_median(),
        run.position_median(),
    );
    let cover = median(run.hand_cover.clone());
    eprintln!(
        "room: {:.0}% of in-view frames tracked, rotation median {rot:.2} deg, position median \
         {pos:.2} mm, hand cover median {:.0}%",
        100.0 * tracked,
        100.0 * cover
    );
    // Hands cover a real share of the prop.
    assert!(cover > 0.08 && cover < 0.45, "hand cover {cover}");
    // Before depth segmentation the room's walls took over: errors of 100 deg and a metre.
    assert!(tracked >= 0.85, "{tracked}");
    assert!(rot < 5.0, "rotation median {rot}");
    assert!(pos < 8.0, "position median {pos}");
}

#[test]
fn spot_held_under_a_warm_lamp_is_acquired_and_tracked() {
    // Room seed 23 lights the scene at 3,270 K, and hands of Spot's own orange hold it: before
    // the white balance (the default) and the acquisition's refit without occluders, none of
    // 300 frames was acquired (Spot's white and grey were classified orange and brown).
    let run = track_prop(load(&spot()), Scene::Room, 23, 40, None);
    let first = run.frames.iter().position(|x| x.err.is_some());
    assert!(
        first.is_some_and(|f| f <= 20),
        "first valid frame {first:?}"
    );
    let (tracked, rot, pos) = (
        run.tracked_in_view(),
        run.rotation_median(),
        run.position_median(),
    );
    eprintln!(
        "Spot, warm room: first valid frame {first:?}, {:.0}% of in-view frames tracked, \
         rotation median {rot:.2} deg, position median {pos:.2} mm",
        100.0 * tracked
    );
    assert!(tracked >= 0.5, "{tracked}");
    assert!(rot < 5.0, "rotation median {rot}");
    assert!(pos < 8.0, "position median {pos}");
}

#[test]
fn spot_under_a_light_the_frame_s_white_balance_misjudges_is_acquired_at_once() {
    // Room 2003 lights the scene at 5,900 K and the frame's balance, a vote of its greys,
    // finds 4,200 K: Spot's classes met nowhere, and the first valid frame was 50 until the
    // acquisition test tried the lights of the locus.
    spot_is_acquired_at_once(2003);
}

/// Spot in room `seed`, 12 frames: valid by frame 3, then tracked in 70% of the in-view
/// frames, rotation median under 5 deg.
fn spot_is_acquired_at_once(seed: u64) {
    let run = track_prop(load(&spot()), Scene::Room, seed, 12, None);
    let first = run.frames.iter().position(|x| x.err.is_some());
    eprintln!(
        "Spot, room {seed}: first valid frame {first:?}, rotation median {:.2} deg",
        run.rotation_median()
    );
    assert!(first.is_some_and(|f| f <= 3), "first valid frame {first:?}");
    assert!(run.tracked_in_view() >= 0.7, "{}", run.tracked_in_view());
    assert!(run.rotation_median() < 5.0, "{}", run.rotation_median());
}

#[test]
fn spot_behind_fingers_of_its_colours_in_one_depth_component_with_it_is_acquired() {
    // Room 3005: two fingers of Spot's orange lie 3-10 cm in front of it, as many pixels as
    // Spot, and join its depth component; every fit of the whole was 30-70 deg off, and the
    // first valid frame was 239 until the candidate with the fingers' layers peeled off and
    // the acquisition test's exposure (Spot's white seen grey).
    spot_is_acquired_at_once(3005);
}

#[test]
fn spot_behind_a_palm_of_its_colours_is_acquired_and_a_jump_is_not_reported() {
    // Room 101: a palm of Spot's orange before it; from frame 68 the fit jumped 4-10 cm onto
    // the hand and was reported valid for 30 frames, up to 140 deg off.
    let run = track_prop(load(&spot()), Scene::Room, 101, 100, None);
    let first = run.frames.iter().position(|x| x.err.is_some());
    let worst = run
        .frames
        .iter()
        .filter_map(|f| f.err)
        .fold((0f32, 0f32), |a, e| (a.0.max(e.0), a.1.max(e.1)));
    eprintln!(
        "Spot, room 101: first valid frame {first:?}, {:.0}% of in-view frames tracked, \
         worst valid frame {:.1} deg, {:.1} mm",
        100.0 * run.tracked_in_view(),
        worst.0,
        worst.1
    );
    assert!(
        first.is_some_and(|f| f <= 10),
        "first valid frame {first:?}"
    );
    assert!(run.tracked_in_view() >= 0.6, "{}", run.tracked_in_view());
    assert!(
        worst.1 < 30.0 && worst.0 < 30.0,
        "a valid frame {worst:?} off"
    );
}

#[test]
fn plain_walls_of_any_colour_track_like_the_green_one() {
    let base = track(Scene::Studio, 5, 30, None);
    let (r0, p0) = (base.rotation_median(), base.position_median());
    // Grey and black walls took over the mask before; red is one of the prop's own colours.
    for wall in ["wall:grey", "wall:black", "wall:white", "wall:d21e23"] {
        let run = track(wall.parse().unwrap(), 5, 30, None);
        let (r, p) = (run.rotation_median(), run.position_median());
        eprintln!("{wall}: rotation median {r:.2} deg, position median {p:.2} mm (green: {r0:.2}, {p0:.2})");
        assert!(
            run.tracked_in_view() >= base.tracked_in_view() - 0.05,
            "{wall}"
        );
        assert!(r <= 1.2 * r0 + 0.1, "{wall}: rotation {r} vs {r0}");
        assert!(p <= 1.2 * p0 + 0.1, "{wall}: position {p} vs {p0}");
    }
}

#[test]
fn a_prop_taken_out_of_view_is_lost_quickly_and_found_again() {
    // It leaves 1 s in, is fully away for 1.5 s, and comes back.
    let away = Away {
        start_s: 1.0,
        duration_s: 1.5,
    };
    let run = track(Scene::Room, 8, 110, Some(away));
    let f = &run.frames;
    let left = f.iter().position(|x| !x.in_view).expect("the prop leaves");
    let back = left
        + f[left..]
            .iter()
            .position(|x| x.in_view)
            .expect("the prop comes back");
    let lost = f[left..]
        .iter()
        .position(|x| x.status == TrackStatus::Lost)
        .expect("lost");
    assert!(lost <= 5, "lost {lost} frames after leaving");
    let valid_away = f[left..back]
        .iter()
        .filter(|x| !x.visible && x.err.is_some())
        .count();
    assert_eq!(valid_away, 0, "valid poses while the prop was away");
    // Coasting is flagged, never valid.
    assert!(f
        .iter()
        .all(|x| x.status != TrackStatus::Coasting || x.err.is_none()));
    let again = f[back..]
        .iter()
        .position(|x| x.err.is_some())
        .expect("found again");
    assert!(again <= 10, "valid again {again} frames after coming back");
    // Found again means the prop, not a panel of its colours (which this sequence has, 0.7 m
    // behind it): every valid pose after its return is within 5 cm of the truth.
    let back_err: Vec<f32> = f[back..]
        .iter()
        .filter_map(|x| x.err.map(|e| e.1))
        .collect();
    let worst = back_err.iter().copied().fold(0.0f32, f32::max);
    eprintln!(
        "away: lost {lost} frames after leaving, valid again {again} frames after coming back, \
         position error after it up to {worst:.0} mm (median {:.0} mm)",
        median(back_err.clone())
    );
    assert!(worst < 50.0, "a valid pose {worst} mm off after the return");
}

#[test]
fn a_recorded_room_sequence_tracks_to_the_same_poses_as_the_live_source() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let prop = test_prop();
    let bin = env!("CARGO_BIN_EXE_vrprops");
    let run = |args: &[&str]| {
        let o = Command::new(bin).args(args).output().expect("run vrprops");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let p = prop.to_str().unwrap();
    run(&[
        "record",
        p,
        "--source",
        "synthetic:13",
        "--scene",
        "room",
        "--frames",
        "20",
        "-o",
        rec.to_str().unwrap(),
    ]);
    let recorded = run(&["track", p, "--source", &format!("images:{}", rec.display())]);
    let live = run(&[
        "track",
        p,
        "--source",
        "synthetic:13:room",
        "--frames",
        "20",
    ]);
    let poses = |s: &str| -> Vec<(String, Vec<f64>, Vec<f64>)> {
        s.lines()
            .map(|l| {
                let j: serde_json::Value = serde_json::from_str(l).unwrap();
                let v = |k: &str| -> Vec<f64> {
                    j[k].as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect()
                };
                (j["status"].to_string(), v("position"), v("quaternion"))
            })
            .collect()
    };
    let (a, b) = (poses(&recorded), poses(&live));
    assert_eq!(a.len(), 20);
    assert_eq!(a, b);
    assert!(a.iter().filter(|x| x.0 == "\"tracking\"").count() >= 15);
}
