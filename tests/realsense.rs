//! The RealSense path on a real recording made in the test: synthetic RGB-D frames of the test
//! prop are recorded to `.db3` by librealsense's software device and recorder
//! (tests/c/rs_record.c), played back through `RealSenseSource` (real-time mode off), compared
//! with what was recorded, and tracked.
//!
//! Needs the `realsense` feature and librealsense (scripts/setup-realsense.sh makes a test-only
//! copy from the pyrealsense2 wheel; scripts/test.sh does this). Without them the test says why
//! it is skipped.

#[cfg(not(feature = "realsense"))]
#[test]
fn realsense_recording_round_trip() {
    eprintln!(
        "SKIPPED: this test build has no `realsense` feature. Run `bash scripts/setup-realsense.sh` \
         and test with `PKG_CONFIG_PATH=.tools/realsense/lib/pkgconfig cargo test --features realsense` \
         (scripts/test.sh does both when it can)."
    );
}

#[cfg(feature = "realsense")]
#[test]
fn realsense_recording_round_trip() {
    round_trip(1);
}

/// Depth recorded at half resolution with its own intrinsics: the source must align it to the
/// colour camera (librealsense's align block, as for a live D435).
#[cfg(feature = "realsense")]
#[test]
fn realsense_recording_with_unaligned_depth_is_aligned() {
    round_trip(2);
}

/// Records 8 frames with depth subsampled by `step` (1: already aligned), plays them back,
/// checks them and tracks them.
#[cfg(feature = "realsense")]
fn round_trip(step: usize) {
    use std::io::Write;
    use std::path::PathBuf;
    use std::process::Command;
    use std::sync::Arc;
    use std::time::Duration;
    use vrprops::capture::synthetic::{SyntheticOptions, SyntheticSource};
    use vrprops::capture::{CaptureError, FrameSource, SourceSpec};
    use vrprops::math::Quat;
    use vrprops::track::{TrackStatus, Tracker, TrackerOptions};

    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let prop = Arc::new(vrprops::prop::load(&root.join("tests/data/sponge.vrprop")).unwrap());
    let n = 8u64;
    let mut src = SyntheticSource::new(
        &prop.mesh,
        &prop.dataset_config(),
        SyntheticOptions {
            seed: 9,
            frames: Some(n),
            ..Default::default()
        },
    )
    .unwrap();
    let frames: Vec<_> =
        std::iter::from_fn(|| src.next_frame(Duration::from_secs(1)).ok()).collect();
    assert_eq!(frames.len() as u64, n);
    let tmp = tempfile::tempdir().unwrap();
    // The frames as tests/c/rs_record.c reads them.
    let raw = tmp.path().join("frames.raw");
    {
        let k = frames[0].intrinsics;
        let mut f = std::io::BufWriter::new(std::fs::File::create(&raw).unwrap());
        f.write_all(b"VRPRAW02").unwrap();
        for v in [k.width, k.height, n as u32, 30] {
            f.write_all(&v.to_le_bytes()).unwrap();
        }
        for v in [k.fx, k.fy, k.cx, k.cy, frames[0].depth_scale] {
            f.write_all(&v.to_le_bytes()).unwrap();
        }
        // Pixel (x, y) of the subsampled image is the centre of a step x step block.
        let (dw, dh) = (k.width as usize / step, k.height as usize / step);
        let s = step as f32;
        for v in [dw as u32, dh as u32] {
            f.write_all(&v.to_le_bytes()).unwrap();
        }
        for v in [
            k.fx / s,
            k.fy / s,
            (k.cx + 0.5) / s - 0.5,
            (k.cy + 0.5) / s - 0.5,
        ] {
            f.write_all(&v.to_le_bytes()).unwrap();
        }
        for fr in &frames {
            f.write_all(&(fr.timestamp_s * 1000.0).to_le_bytes())
                .unwrap();
            f.write_all(&fr.rgb).unwrap();
            for y in 0..dh {
                for x in 0..dw {
                    let d = fr.depth[(y * step) * k.width as usize + x * step];
                    f.write_all(&d.to_le_bytes()).unwrap();
                }
            }
        }
    }
    // Compile and run the recorder against the same librealsense the crate links.
    let libs = Command::new("pkg-config")
        .args(["--libs", "realsense2"])
        .output()
        .expect("pkg-config");
    let libdir = Command::new("pkg-config")
        .args(["--variable=libdir", "realsense2"])
        .output()
        .expect("pkg-config");
    let libdir = String::from_utf8_lossy(&libdir.stdout).trim().to_string();
    let exe = tmp.path().join("rs_record");
    let status = Command::new("cc")
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-D_DEFAULT_SOURCE",
            "-o",
        ])
        .arg(&exe)
        .arg(root.join("tests/c/rs_record.c"))
        .args(String::from_utf8_lossy(&libs.stdout).split_whitespace())
        .arg(format!("-Wl,-rpath,{libdir}"))
        .status()
        .expect("cc");
    assert!(status.success(), "compiling tests/c/rs_record.c failed");
    let rec = tmp.path().join("synthetic.db3");
    let out = Command::new(&exe).arg(&raw).arg(&rec).output().unwrap();
    eprintln!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "the recorder failed");

    // Played back: every pixel, depth value, intrinsic and timestamp as recorded.
    let spec: SourceSpec = format!("bag:{}", rec.display()).parse().unwrap();
    let mut play = spec.open(&prop.mesh, &prop.dataset_config()).unwrap();
    for (i, want) in frames.iter().enumerate() {
        let got = play.next_frame(Duration::from_secs(5)).unwrap();
        assert_eq!(got.number, i as u64);
        assert_eq!((got.width, got.height), (want.width, want.height));
        assert!(got.rgb == want.rgb, "colour of frame {i} differs");
        if step == 1 {
            assert!(got.depth == want.depth, "depth of frame {i} differs");
        } else {
            // Aligned into the colour view: where both have depth, the same surface.
            assert_eq!(got.depth.len(), want.depth.len());
            let both: Vec<f32> = got
                .depth
                .iter()
                .zip(&want.depth)
                .filter(|(a, b)| **a > 0 && **b > 0)
                .map(|(a, b)| (f32::from(*a) - f32::from(*b)).abs())
                .collect();
            assert!(
                both.len() > want.depth.len() / 2,
                "{} pixels with depth",
                both.len()
            );
            let mut e = both.clone();
            e.sort_by(f32::total_cmp);
            assert!(
                e[e.len() / 2] < 10.0,
                "median aligned depth error {} mm",
                e[e.len() / 2]
            );
        }
        assert_eq!(got.intrinsics, want.intrinsics);
        assert!((got.depth_scale - want.depth_scale).abs() < 1e-9);
        assert!(
            (got.timestamp_s - want.timestamp_s).abs() < 1e-6,
            "{} {}",
            got.timestamp_s,
            want.timestamp_s
        );
    }
    match play.next_frame(Duration::from_millis(500)) {
        Err(CaptureError::EndOfStream(k)) => assert_eq!(k, n),
        Err(CaptureError::Timeout(_)) => {
            // Some librealsense versions report the end only on the next wait.
            assert!(matches!(
                play.next_frame(Duration::from_millis(500)),
                Err(CaptureError::EndOfStream(_))
            ));
        }
        other => panic!("expected the end of the recording, got {other:?}"),
    }
    drop(play);

    // The tracker runs on the recording: every frame tracked, close to the recorded truth.
    let play = spec.open(&prop.mesh, &prop.dataset_config()).unwrap();
    let mut t = Tracker::new(prop.clone(), play, TrackerOptions::default()).unwrap();
    let mut errs = Vec::new();
    for i in 0..n {
        let s = t.step().unwrap();
        assert_eq!(s.status, TrackStatus::Tracking);
        let gt = src.ground_truth(i).unwrap();
        let q = Quat::from_quaternion(nalgebra::Quaternion::new(
            s.rotation[3],
            s.rotation[0],
            s.rotation[1],
            s.rotation[2],
        ));
        errs.push(q.angle_to(&gt.rotation).to_degrees());
        assert!(vrprops::track::tracker::distance(&s.position, &gt.translation) < 0.03);
    }
    errs.sort_by(f32::total_cmp);
    let p90 = prop.manifest.metrics.as_ref().unwrap()["rotation_p90_deg"]
        .as_f64()
        .unwrap() as f32;
    eprintln!("rotation errors on the recording: {errs:?}");
    assert!(errs[errs.len() / 2] < p90 + 5.0);
}
