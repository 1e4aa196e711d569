//! `vrprops eval` and the demo report: how well a prop tracks, measured on fresh synthetic data,
//! written as JSON, SVG plots (plotters), PNG images and one HTML page.
//!
//! Two measurements, both with a seed the prop was not trained with:
//! - **test set** (the paper's Table 1 metric): `count` random crops rendered by the dataset
//!   module, predicted one at a time through ONNX Runtime ([`crate::track::eval::evaluate`]):
//!   MSE per standardised parameter, per-weight MAE, rotation geodesic error, prediction time;
//!   and, with [`EvalOptions::depth_fit`], the same after the depth fit started from each
//!   prediction ([`crate::track::refine`]) on the crop's frame with D435-like depth noise;
//! - **tracking**: `frames` full RGB-D frames of the synthetic source (smooth trajectory of
//!   pose and shape, colour and depth noise, occluders as the dataset settings make them) through
//!   the real run-time [`Pipeline`] (segmentation, crop, network, position from depth, the
//!   depth fit when on, filters):
//!   rotation and position errors, weight MAE, the vertex RMS error of the predicted shape
//!   against the true shape (object frame, millimetres), and frames per second.
//!
//! Outputs in the report folder: `eval.json`, `errors.svg` (errors over time), `weights.svg`
//! (per-weight MAE), and with `images > 0`: `frame_K.png` (the camera frame beside the
//! prediction re-rendered over it), `blendshapes.png` (each component at -2 s.d., mean, +2 s.d.)
//! and `report.html` linking everything. Files are written atomically.
//!
//! Threading: runs on the caller's thread; the test set uses the global rayon pool.

pub mod demo;
mod text;

use crate::capture::scene::Scene;
use crate::capture::synthetic::{Away, SyntheticOptions, SyntheticSource};
use crate::capture::FrameSource;
use crate::math::{Quat, Vec3};
use crate::prop::Prop;
use crate::render::{self, Pose, RenderOptions};
use crate::track::eval::TestMetrics;
use crate::track::TrackStatus;
use crate::track::{Pipeline, TrackerOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A stage of the evaluation failed.
    #[error("{0}")]
    Failed(String),
}

fn io(path: &Path, e: impl std::fmt::Display) -> ReportError {
    ReportError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn failed(what: &str) -> impl Fn(&dyn std::fmt::Display) -> ReportError + '_ {
    move |e| ReportError::Failed(format!("{what}: {e}"))
}

/// What to measure.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Test-set samples (crops).
    pub count: usize,
    /// Tracked frames of the synthetic source.
    pub frames: u64,
    /// Seed of both (use one the prop was not trained with; training uses its seed and
    /// seed + 1,000,003).
    pub seed: u64,
    /// Network every n-th frame while tracking (1: every frame).
    pub every: u32,
    /// ONNX Runtime threads (0: its default, all cores; default 1).
    pub threads: usize,
    /// Frames to save as images for the HTML report (0: no images, no HTML).
    pub images: usize,
    /// The depth fit ([`crate::track::refine`]) measured on the test set and used by the
    /// tracker; `None`: the network alone.
    pub depth_fit: Option<crate::track::refine::RefineOptions>,
    /// The scenes of the tracked sequences, one sequence each (the first is
    /// [`EvalReport::tracking`]): the room and the studio by default.
    pub scenes: Vec<Scene>,
    /// Take the prop out of view for a while in every sequence.
    pub away: Option<Away>,
    /// The `simulate.json` of the prop's deformation set (in its build's work folder), whose
    /// spread per kind of handling the report shows; `None`: not shown.
    pub deformations: Option<std::path::PathBuf>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            count: 500,
            frames: 300,
            seed: 7,
            every: 1,
            threads: crate::track::predict::DEFAULT_THREADS,
            images: 0,
            depth_fit: Some(crate::track::refine::RefineOptions::default()),
            scenes: vec![Scene::Room, Scene::Studio],
            away: None,
            deformations: None,
        }
    }
}

/// One tracked frame's errors.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameError {
    /// Frame number.
    pub frame: u64,
    /// The pose was valid.
    pub valid: bool,
    /// Rotation geodesic error, degrees.
    pub rotation_deg: f32,
    /// Centroid position error, millimetres.
    pub position_mm: f32,
    /// Mean absolute blend-weight error.
    pub weight_mae: f32,
    /// RMS of the vertex error of the predicted shape (object frame), millimetres.
    pub vertex_rms_mm: f32,
    /// The tracker's status.
    pub status: TrackStatus,
    /// Whether the prop's centroid was in the image (the truth).
    pub in_view: bool,
    /// Whether any of the prop was in the image (the truth).
    pub visible: bool,
    /// Fraction of the prop's pixels the hands covered (0 in the studio).
    pub hand_cover: f32,
}

pub use crate::stats::Spread;

fn spread(v: Vec<f32>) -> Spread {
    Spread::of(&v)
}

/// Tracking metrics over the synthetic sequence.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrackingMetrics {
    /// Frames processed.
    pub frames: u64,
    /// Frames with a valid pose.
    pub valid_frames: u64,
    /// Rotation error, degrees.
    pub rotation_deg: Spread,
    /// Position error from depth, millimetres.
    pub position_mm: Spread,
    /// Mean absolute blend-weight error per frame.
    pub weight_mae: Spread,
    /// Vertex RMS error of the shape, millimetres (0 for a rigid prop).
    pub vertex_rms_mm: Spread,
    /// Vertex RMS error of always predicting the mean shape, millimetres (the baseline).
    pub vertex_rms_mean_shape_mm: Spread,
    /// Frames per second of the pipeline on this machine (rendering of the frames excluded).
    pub fps: f64,
    /// Mean time of the network per prediction, milliseconds.
    pub inference_ms: f64,
    /// Frames with the prop's centroid in the image.
    pub in_view_frames: u64,
    /// Of those, frames with a valid pose.
    pub tracked_in_view: u64,
    /// Frames with a valid pose while the prop's centroid was out of the image.
    pub valid_out_of_view: u64,
    /// Fraction of the prop's pixels covered by hands, over the frames where it was rendered.
    pub hand_cover: Spread,
    /// With [`EvalOptions::away`]: how the tracker handled the prop leaving and coming back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub away: Option<AwayMetrics>,
}

/// How the tracker handled the prop leaving the view and coming back. "Out of view": the
/// centroid outside the image; "away": all of the prop outside it.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct AwayMetrics {
    /// Frames from the first frame out of view to the first `lost` state (`None`: never).
    pub lost_after_frames: Option<u64>,
    /// Valid poses while the prop was away.
    pub valid_while_away: u64,
    /// Frames away.
    pub away_frames: u64,
    /// Valid poses while the prop was out of view but partly visible.
    pub valid_partly_out: u64,
    /// Frames from the first frame back in view to the first valid pose (`None`: never).
    pub reacquired_after_frames: Option<u64>,
}

/// One tracked sequence: its scene, metrics and per-frame errors.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SequenceReport {
    /// The scene.
    pub scene: Scene,
    /// Metrics.
    pub tracking: TrackingMetrics,
    /// Per-frame errors.
    pub per_frame: Vec<FrameError>,
}

/// Everything `vrprops eval` measures.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    /// The prop's name.
    pub prop: String,
    /// Blend weights of the prop (0 for rigid).
    pub weights: usize,
    /// Seed of the test set and the sequence.
    pub seed: u64,
    /// The test set (the paper's Table 1 metric is `test.mse_per_param`).
    pub test: TestMetrics,
    /// The first tracked sequence's metrics (the room by default; `sequences[0].tracking`).
    pub tracking: TrackingMetrics,
    /// Every tracked sequence, one per scene of [`EvalOptions::scenes`].
    pub sequences: Vec<SequenceReport>,
    /// Where this ran: CPU threads.
    pub machine_threads: usize,
    /// The deformation set's largest displacement over the bounding-box diagonal, overall and
    /// per kind of handling (from [`EvalOptions::deformations`]).
    #[serde(default)]
    pub deformations: Option<DeformationSpread>,
}

/// What [`EvalReport::deformations`] takes from `simulate.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DeformationSpread {
    /// Percentiles 0, 10, 50, 90, 100 over every sample.
    pub relative_max_displacement_percentiles: [f64; 5],
    /// The same per kind of handling.
    #[serde(default)]
    pub relative_max_displacement_by_handling: Vec<crate::fem::batch::HandlingSpread>,
}

/// The deformation spread recorded in the `simulate.json` at `path`.
fn read_deformations(path: &Path) -> Result<DeformationSpread, ReportError> {
    let text = crate::fsio::read_to_string_limited(path, 256 << 20).map_err(|e| io(path, e))?;
    serde_json::from_str(&text).map_err(|e| {
        ReportError::Failed(format!(
            "'{}', line {} column {}: {e} (a simulate.json of random mode is expected; rerun `vrprops simulate`, or move the file away to evaluate without it)",
            path.display(),
            e.line(),
            e.column()
        ))
    })
}

fn quat(q: &[f32; 4]) -> Quat {
    Quat::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]))
}

fn vertex_rms(mesh: &crate::mesh::Mesh, a: &[f32], b: &[f32]) -> Result<f32, ReportError> {
    if mesh.morph_targets.is_empty() {
        return Ok(0.0);
    }
    let pa = render::deform(mesh, a).map_err(|e| failed("deforming the mesh")(&e))?;
    let pb = render::deform(mesh, b).map_err(|e| failed("deforming the mesh")(&e))?;
    let s: f32 = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (x - y).norm_squared())
        .sum();
    Ok(1000.0 * (s / pa.len().max(1) as f32).sqrt())
}

/// Measures `prop` and writes the report into `out`; `progress(stage, fraction)`.
pub fn evaluate(
    prop: Arc<Prop>,
    opt: &EvalOptions,
    out: &Path,
    progress: &mut dyn FnMut(&str, f64),
) -> Result<EvalReport, ReportError> {
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    // Read first: a bad file fails in milliseconds, not after the sequences.
    let deformations = opt
        .deformations
        .as_deref()
        .map(read_deformations)
        .transpose()?;
    let dc = prop.dataset_config();
    // Test set.
    progress("test set", 0.0);
    let generator = crate::dataset::Generator::new(&prop.mesh, &dc, opt.seed)
        .map_err(|e| failed("the test set")(&e))?;
    let mut predictor = crate::track::Predictor::load(
        &prop.network_path(),
        &crate::track::PredictorOptions {
            threads: opt.threads,
            ..Default::default()
        },
    )
    .map_err(|e| failed("loading the network")(&e))?;
    let fit = match opt.depth_fit {
        Some(o) => Some(
            crate::track::refine::DepthFit::new(
                &prop.mesh,
                &prop.classifier,
                prop.manifest.layout.components,
                o,
            )
            .map_err(|e| failed("the depth fit")(&e))?,
        ),
        None => None,
    };
    let test = crate::track::eval::evaluate(
        &mut predictor,
        &prop.manifest.layout,
        &generator,
        opt.count.max(1),
        fit.as_ref(),
    )
    .map_err(|e| failed("the test set")(&e))?;
    drop(predictor);
    progress("test set", 1.0);

    // Tracking: one sequence per scene.
    let scenes = if opt.scenes.is_empty() {
        vec![Scene::Room]
    } else {
        opt.scenes.clone()
    };
    let mut sequences = Vec::new();
    let mut images = Vec::new();
    for (i, &scene) in scenes.iter().enumerate() {
        let (seq, mut imgs) = track_sequence(&prop, opt, scene, &mut |f| {
            progress(
                &format!("tracking ({scene})"),
                (i as f64 + f) / scenes.len() as f64,
            )
        })?;
        sequences.push(seq);
        images.append(&mut imgs);
    }
    let n = prop.manifest.blendshapes.len();
    let report = EvalReport {
        prop: prop.manifest.name.clone(),
        weights: n,
        seed: opt.seed,
        test,
        tracking: sequences[0].tracking.clone(),
        sequences,
        machine_threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        deformations,
    };
    let path = out.join("eval.json");
    let bytes = serde_json::to_vec_pretty(&report).map_err(|e| io(&path, e))?;
    crate::fsio::write_atomic(&path, &bytes).map_err(|e| io(&path, e))?;
    plot_errors(&report, &out.join("errors.svg"))?;
    plot_weights(
        &report,
        &prop.manifest.blendshapes,
        &out.join("weights.svg"),
    )?;
    if opt.images > 0 {
        progress("images", 0.0);
        let mut names = Vec::new();
        for (i, (scene, frame, st, fe, mask)) in images.iter().enumerate() {
            let name = format!("frame_{i}.png");
            overlay_png(&prop, frame, st, mask, &out.join(&name))?;
            names.push((name, *scene, fe.clone()));
        }
        let shapes = if n > 0 {
            blendshapes_png(&prop, &out.join("blendshapes.png"))?;
            true
        } else {
            false
        };
        write_html(&report, &names, shapes, &out.join("report.html"))?;
        progress("images", 1.0);
    }
    Ok(report)
}

/// A saved frame of a sequence: its scene, the camera frame, the tracked state, its errors and
/// the tracker's mask (class codes).
type SavedFrame = (
    Scene,
    crate::capture::CaptureFrame,
    crate::track::TrackState,
    FrameError,
    Vec<u8>,
);

/// Tracks `opt.frames` frames of the synthetic source in `scene` through the real pipeline and
/// measures them against the truth; also returns the frames picked for images.
fn track_sequence(
    prop: &Arc<Prop>,
    opt: &EvalOptions,
    scene: Scene,
    progress: &mut dyn FnMut(f64),
) -> Result<(SequenceReport, Vec<SavedFrame>), ReportError> {
    let dc = prop.dataset_config();
    let mut source = SyntheticSource::new(
        &prop.mesh,
        &dc,
        SyntheticOptions {
            seed: opt.seed,
            frames: Some(opt.frames.max(1)),
            scene,
            away: opt.away,
            ..Default::default()
        },
    )
    .map_err(|e| failed("the synthetic source")(&e))?;
    let mut pipeline = Pipeline::new(
        prop.clone(),
        TrackerOptions {
            every: opt.every.max(1),
            threads: opt.threads,
            lossless: true,
            depth_fit: opt.depth_fit,
            ..Default::default()
        },
    )
    .map_err(|e| failed("the tracker")(&e))?;
    let n = prop.manifest.blendshapes.len();
    let zero = vec![0f32; n];
    let mut per_frame = Vec::new();
    let mut mean_shape = Vec::new();
    let mut busy = 0.0f64;
    let mut inference = (0.0f64, 0usize);
    let picks: Vec<u64> = (0..opt.images)
        .map(|i| (opt.frames.max(1) * (2 * i as u64 + 1)) / (2 * opt.images.max(1) as u64))
        .collect();
    let mut images = Vec::new();
    for k in 0..opt.frames.max(1) {
        let frame = match source.next_frame(std::time::Duration::from_secs(10)) {
            Ok(f) => f,
            Err(crate::capture::CaptureError::EndOfStream(_)) => break,
            Err(e) => return Err(failed("the synthetic source")(&e)),
        };
        let t0 = Instant::now();
        let st = pipeline
            .process(&frame, 0.0)
            .map_err(|e| failed("tracking")(&e))?;
        busy += t0.elapsed().as_secs_f64();
        if st.predicted {
            inference.0 += f64::from(st.latency.inference_ms);
            inference.1 += 1;
        }
        let gt = source.state(frame.number);
        let hand_cover = source.last_room_stats().map_or(0.0, |r| r.hand_cover);
        let mut fe = FrameError {
            frame: frame.number,
            valid: st.valid,
            rotation_deg: f32::NAN,
            position_mm: f32::NAN,
            weight_mae: f32::NAN,
            vertex_rms_mm: f32::NAN,
            status: st.status,
            in_view: gt.in_view,
            visible: gt.visible,
            hand_cover,
        };
        if st.valid {
            let e = crate::track::tracker::truth_errors(&st, &gt);
            mean_shape.push(vertex_rms(&prop.mesh, &zero, &gt.weights)?);
            fe.rotation_deg = e.rotation_deg;
            fe.position_mm = 1000.0 * e.position_m;
            fe.weight_mae = e.weight_mae;
            fe.vertex_rms_mm = vertex_rms(&prop.mesh, &st.weights, &gt.weights)?;
        }
        if picks.contains(&k) {
            images.push((
                scene,
                frame,
                st.clone(),
                fe.clone(),
                pipeline.last_codes().to_vec(),
            ));
        }
        per_frame.push(fe);
        progress((k + 1) as f64 / opt.frames.max(1) as f64);
    }
    let valid: Vec<&FrameError> = per_frame.iter().filter(|f| f.valid).collect();
    let in_view = per_frame.iter().filter(|f| f.in_view).count() as u64;
    let tracking = TrackingMetrics {
        frames: per_frame.len() as u64,
        valid_frames: valid.len() as u64,
        rotation_deg: spread(valid.iter().map(|f| f.rotation_deg).collect()),
        position_mm: spread(valid.iter().map(|f| f.position_mm).collect()),
        weight_mae: spread(valid.iter().map(|f| f.weight_mae).collect()),
        vertex_rms_mm: spread(valid.iter().map(|f| f.vertex_rms_mm).collect()),
        vertex_rms_mean_shape_mm: spread(mean_shape),
        fps: per_frame.len() as f64 / busy.max(1e-9),
        inference_ms: inference.0 / inference.1.max(1) as f64,
        in_view_frames: in_view,
        tracked_in_view: valid.iter().filter(|f| f.in_view).count() as u64,
        valid_out_of_view: valid.iter().filter(|f| !f.in_view).count() as u64,
        hand_cover: spread(
            per_frame
                .iter()
                .filter(|f| f.in_view && f.hand_cover > 0.0)
                .map(|f| f.hand_cover)
                .collect(),
        ),
        away: opt.away.map(|_| away_metrics(&per_frame)),
    };
    Ok((
        SequenceReport {
            scene,
            tracking,
            per_frame,
        },
        images,
    ))
}

/// Leaving and coming back (the first stretch of frames out of view).
fn away_metrics(per_frame: &[FrameError]) -> AwayMetrics {
    let left = per_frame.iter().position(|f| !f.in_view);
    let back = left.and_then(|l| per_frame[l..].iter().position(|f| f.in_view).map(|b| l + b));
    let away = match (left, back) {
        (Some(l), Some(b)) => &per_frame[l..b],
        (Some(l), None) => &per_frame[l..],
        _ => &[],
    };
    let after = |from: Option<usize>, pred: &dyn Fn(&FrameError) -> bool| {
        from.and_then(|i| per_frame[i..].iter().position(pred).map(|k| k as u64))
    };
    AwayMetrics {
        lost_after_frames: after(left, &|f| f.status == TrackStatus::Lost),
        valid_while_away: away.iter().filter(|f| f.valid && !f.visible).count() as u64,
        away_frames: away.iter().filter(|f| !f.visible).count() as u64,
        valid_partly_out: away.iter().filter(|f| f.valid && f.visible).count() as u64,
        reacquired_after_frames: after(back, &|f| f.valid),
    }
}

/// The mean of `v` (0 when empty).
fn mean_of(v: &[f32]) -> f32 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f32>() / v.len() as f32
    }
}

fn save_rgb(path: &Path, w: u32, h: u32, rgb: Vec<u8>) -> Result<(), ReportError> {
    let img = image::RgbImage::from_raw(w, h, rgb)
        .ok_or_else(|| ReportError::Failed(format!("{}: image size", path.display())))?;
    let mut bytes = Vec::new();
    image::DynamicImage::ImageRgb8(img)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| io(path, e))?;
    crate::fsio::write_atomic(path, &bytes).map_err(|e| io(path, e))
}

/// A `side`-pixel square crop of an RGB image around `(cx, cy)` with half-size `half`,
/// nearest-neighbour resampled; outside pixels are dark grey.
fn crop(rgb: &[u8], w: u32, h: u32, cx: f32, cy: f32, half: f32, side: u32) -> Vec<u8> {
    let mut out = vec![40u8; (side * side * 3) as usize];
    for y in 0..side {
        for x in 0..side {
            let sx = cx - half + (x as f32 + 0.5) * 2.0 * half / side as f32;
            let sy = cy - half + (y as f32 + 0.5) * 2.0 * half / side as f32;
            if sx >= 0.0 && sy >= 0.0 && (sx as u32) < w && (sy as u32) < h {
                let s = 3 * (sy as usize * w as usize + sx as usize);
                let d = 3 * (y * side + x) as usize;
                out[d..d + 3].copy_from_slice(&rgb[s..s + 3]);
            }
        }
    }
    out
}

/// The camera frame with the tracker's mask tinted cyan, beside the prediction re-rendered over
/// it (40% blend, magenta outline).
fn overlay_png(
    prop: &Prop,
    frame: &crate::capture::CaptureFrame,
    st: &crate::track::TrackState,
    mask: &[u8],
    path: &Path,
) -> Result<(), ReportError> {
    let k = &frame.intrinsics;
    let mut over = frame.rgb.clone();
    // The tracker's mask, tinted cyan on the camera frame.
    let mut seen = frame.rgb.clone();
    for (px, &m) in seen.chunks_exact_mut(3).zip(mask) {
        if m != 0 {
            for (c, t) in px.iter_mut().zip([0u8, 230, 230]) {
                *c = ((u16::from(*c) + u16::from(t)) / 2) as u8;
            }
        }
    }
    if st.valid {
        let pose = Pose {
            rotation: quat(&st.rotation),
            translation: Vec3::new(st.position[0], st.position[1], st.position[2]),
        };
        let pos = render::deform(&prop.mesh, &st.weights).map_err(|e| failed("overlay")(&e))?;
        let r = render::render(&prop.mesh, Some(&pos), &pose, k, &RenderOptions::default())
            .map_err(|e| failed("overlay")(&e))?;
        let (w, h) = (r.width as usize, r.height as usize);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if r.mask[i] == 0 {
                    continue;
                }
                let edge = x == 0
                    || y == 0
                    || x + 1 == w
                    || y + 1 == h
                    || r.mask[i - 1] == 0
                    || r.mask[i + 1] == 0
                    || r.mask[i - w] == 0
                    || r.mask[i + w] == 0;
                for c in 0..3 {
                    let v = if edge {
                        [255u8, 0, 255][c]
                    } else {
                        (0.6 * f32::from(frame.rgb[3 * i + c]) + 0.4 * f32::from(r.rgb[3 * i + c]))
                            as u8
                    };
                    over[3 * i + c] = v;
                }
            }
        }
    }
    // Crop around the object: the tracked centroid when valid, else the frame centre.
    let centre = if st.valid {
        k.project(&Vec3::new(st.position[0], st.position[1], st.position[2]))
    } else {
        None
    };
    let (cx, cy) = centre.map_or((k.width as f32 / 2.0, k.height as f32 / 2.0), |p| {
        (p.x, p.y)
    });
    let z = st.position[2].max(0.2);
    let half = (2.0 * prop.manifest.radius_m * k.fx / z).clamp(32.0, k.height as f32 / 2.0);
    let side = 256;
    let a = crop(&seen, frame.width, frame.height, cx, cy, half, side);
    let b = crop(&over, frame.width, frame.height, cx, cy, half, side);
    let mut both = vec![255u8; (2 * side + 8) as usize * side as usize * 3];
    let row = (2 * side + 8) as usize * 3;
    for y in 0..side as usize {
        let s = y * side as usize * 3;
        both[y * row..y * row + side as usize * 3].copy_from_slice(&a[s..s + side as usize * 3]);
        let o = y * row + (side as usize + 8) * 3;
        both[o..o + side as usize * 3].copy_from_slice(&b[s..s + side as usize * 3]);
    }
    save_rgb(path, 2 * side + 8, side, both)
}

/// Each component at -2 s.d., the mean and +2 s.d. (rows: components, at most 6).
fn blendshapes_png(prop: &Prop, path: &Path) -> Result<(), ReportError> {
    let k = crate::camera::Intrinsics::d435_colour();
    let n = prop.manifest.blendshapes.len();
    let comps = (n / 2).min(6);
    let z = (4.0 * prop.manifest.radius_m).max(0.25);
    let pose = Pose {
        rotation: Quat::from_euler_angles(-0.5, 0.6, 0.1),
        translation: Vec3::new(0.0, 0.0, z),
    };
    let cx = k.cx;
    let cy = k.cy;
    let half = (1.3 * prop.manifest.radius_m * k.fx / z).clamp(24.0, k.height as f32 / 2.0);
    let side = 160u32;
    let cols = 3usize;
    let w = cols * side as usize;
    let h = comps * side as usize;
    let mut sheet = vec![255u8; w * h * 3];
    for c in 0..comps {
        for (j, sign) in [-1i32, 0, 1].iter().enumerate() {
            let mut weights = vec![0f32; n];
            match sign {
                1 => weights[2 * c] = 1.0,
                -1 => weights[2 * c + 1] = 1.0,
                _ => {}
            }
            let pos =
                render::deform(&prop.mesh, &weights).map_err(|e| failed("blendshapes")(&e))?;
            let opts = RenderOptions {
                background: [255, 255, 255],
                ..RenderOptions::default()
            };
            let r = render::render(&prop.mesh, Some(&pos), &pose, &k, &opts)
                .map_err(|e| failed("blendshapes")(&e))?;
            let tile = crop(&r.rgb, r.width, r.height, cx, cy, half, side);
            for y in 0..side as usize {
                let d = ((c * side as usize + y) * w + j * side as usize) * 3;
                let s = y * side as usize * 3;
                sheet[d..d + side as usize * 3].copy_from_slice(&tile[s..s + side as usize * 3]);
            }
        }
    }
    save_rgb(path, w as u32, h as u32, sheet)
}

fn svg_err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> ReportError + '_ {
    move |e| ReportError::Failed(format!("{}: plotting: {e}", path.display()))
}

/// Errors over time, one line per scene: rotation (deg), position (mm), vertex RMS (mm).
fn plot_errors(r: &EvalReport, path: &Path) -> Result<(), ReportError> {
    use plotters::prelude::*;
    let e = svg_err(path);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let parts = root.split_evenly((3, 1));
        type Series = (&'static str, fn(&FrameError) -> f32);
        let series: [Series; 3] = [
            ("rotation error (deg)", |f| f.rotation_deg),
            ("position error (mm)", |f| f.position_mm),
            ("vertex RMS error (mm)", |f| f.vertex_rms_mm),
        ];
        let colours = [
            RGBColor(200, 40, 40),
            RGBColor(40, 90, 200),
            RGBColor(30, 140, 60),
            RGBColor(150, 60, 170),
        ];
        let n = r
            .sequences
            .iter()
            .map(|q| q.per_frame.len())
            .max()
            .unwrap_or(0)
            .max(2) as f32;
        for (area, (label, get)) in parts.iter().zip(series) {
            let lines: Vec<(String, Vec<(f32, f32)>)> = r
                .sequences
                .iter()
                .map(|q| {
                    let pts = q
                        .per_frame
                        .iter()
                        .enumerate()
                        .filter(|(_, f)| f.valid && get(f).is_finite())
                        .map(|(i, f)| (i as f32, get(f)))
                        .collect();
                    (q.scene.to_string(), pts)
                })
                .collect();
            let top = lines
                .iter()
                .flat_map(|(_, p)| p.iter().map(|p| p.1))
                .fold(1e-3f32, f32::max)
                * 1.1;
            let mut chart = ChartBuilder::on(area)
                .caption(label, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d(0f32..n, 0f32..top)
                .map_err(|x| e(&x))?;
            chart
                .configure_mesh()
                .x_desc("frame")
                .draw()
                .map_err(|x| e(&x))?;
            for (i, (name, pts)) in lines.into_iter().enumerate() {
                let colour = colours[i % colours.len()];
                chart
                    .draw_series(LineSeries::new(pts, colour))
                    .map_err(|x| e(&x))?
                    .label(name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    crate::fsio::write_atomic(path, svg.as_bytes()).map_err(|x| io(path, x))
}

/// Per-weight MAE of the test set as bars, and the MSE per standardised target.
fn plot_weights(r: &EvalReport, names: &[String], path: &Path) -> Result<(), ReportError> {
    use plotters::prelude::*;
    let e = svg_err(path);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let parts = root.split_evenly((1, 2));
        let bars = |area: &DrawingArea<SVGBackend, plotters::coord::Shift>,
                    title: &str,
                    values: &[f32]|
         -> Result<(), ReportError> {
            let top = values.iter().copied().fold(1e-3f32, f32::max) * 1.15;
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(36)
                .y_label_area_size(48)
                .build_cartesian_2d(0f32..values.len().max(1) as f32, 0f32..top)
                .map_err(|x| e(&x))?;
            chart
                .configure_mesh()
                .x_desc("index")
                .draw()
                .map_err(|x| e(&x))?;
            chart
                .draw_series(values.iter().enumerate().map(|(i, v)| {
                    Rectangle::new(
                        [(i as f32 + 0.1, 0.0), (i as f32 + 0.9, *v)],
                        RGBColor(70, 110, 180).filled(),
                    )
                }))
                .map_err(|x| e(&x))?;
            Ok(())
        };
        let title = if names.is_empty() {
            "weight MAE (rigid: none)".to_string()
        } else {
            format!(
                "test-set MAE per weight ({} ... {})",
                names[0],
                names[names.len() - 1]
            )
        };
        bars(&parts[0], &title, &r.test.weight_mae)?;
        bars(
            &parts[1],
            "test-set MSE per standardised target",
            &r.test.mse,
        )?;
        root.present().map_err(|x| e(&x))?;
    }
    crate::fsio::write_atomic(path, svg.as_bytes()).map_err(|x| io(path, x))
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The deformation set's spread as an HTML table: percent of the bounding-box diagonal.
fn deformation_table(h: &mut String, d: &DeformationSpread) {
    h.push_str("<h2>Deformation set: largest vertex displacement, % of the bounding-box diagonal</h2>\
        <table><tr><th>handling</th><th>samples</th><th>min</th><th>p10</th><th>median</th><th>p90</th><th>max</th></tr>");
    let mut row = |name: &str, samples: String, p: &[f64; 5]| {
        h.push_str(&format!(
            "<tr><td style=\"text-align:left\">{}</td><td>{samples}</td>",
            esc(name)
        ));
        for v in p {
            h.push_str(&format!("<td>{:.1}</td>", 100.0 * v));
        }
        h.push_str("</tr>");
    };
    for k in &d.relative_max_displacement_by_handling {
        let name = serde_json::to_value(k.kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_default();
        row(
            &name,
            k.samples.to_string(),
            &k.relative_max_displacement_percentiles,
        );
    }
    row(
        "all",
        String::new(),
        &d.relative_max_displacement_percentiles,
    );
    h.push_str("</table>");
}

fn write_html(
    r: &EvalReport,
    frames: &[(String, Scene, FrameError)],
    shapes: bool,
    path: &Path,
) -> Result<(), ReportError> {
    let t = &r.tracking;
    let mut h = String::new();
    h.push_str("<!doctype html><html><head><meta charset=\"utf-8\"><title>vrprops report: ");
    h.push_str(&esc(&r.prop));
    h.push_str("</title><style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}\
        table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}\
        th{background:#f4f4f4}img{max-width:100%}figure{display:inline-block;margin:6px}</style></head><body>");
    h.push_str(&format!("<h1>Prop <code>{}</code></h1>", esc(&r.prop)));
    h.push_str(&format!(
        "<p>{} blend weights; fresh synthetic data of seed {} (not seen in training); {} CPU threads.</p>",
        r.weights, r.seed, r.machine_threads
    ));
    h.push_str(
        "<h2>Accuracy</h2><table><tr><th>metric</th><th>value</th><th>paper (ISMAR 2019)</th></tr>",
    );
    let row = |h: &mut String, m: &str, v: String, p: &str| {
        h.push_str(&format!(
            "<tr><td style=\"text-align:left\">{m}</td><td>{v}</td><td>{p}</td></tr>"
        ));
    };
    row(
        &mut h,
        &format!(
            "network alone: MSE per standardised parameter ({} test crops)",
            r.test.samples
        ),
        format!("{:.3}", r.test.mse_per_param),
        "0.42 box, 0.239 sponge, 2.37 unicorn",
    );
    row(
        &mut h,
        "network alone: rotation error, median / p90 (test crops)",
        format!(
            "{:.1} / {:.1} deg",
            r.test.rotation_median_deg, r.test.rotation_p90_deg
        ),
        "",
    );
    let wm = mean_of(&r.test.weight_mae);
    row(
        &mut h,
        "network alone: mean weight MAE (test crops)",
        format!("{wm:.3}"),
        "",
    );
    if let Some(f) = &r.test.depth_fit {
        row(
            &mut h,
            "with the depth fit: MSE per standardised parameter (test crops)",
            format!("{:.3}", f.mse_per_param),
            "0.42 box, 0.239 sponge, 2.37 unicorn",
        );
        row(
            &mut h,
            "with the depth fit: rotation median / p90, position median / p90, mean weight MAE",
            format!(
                "{:.1} / {:.1} deg, {:.1} / {:.1} mm, {:.3}",
                f.rotation_median_deg,
                f.rotation_p90_deg,
                f.position_median_mm,
                f.position_p90_mm,
                mean_of(&f.weight_mae)
            ),
            "",
        );
    }
    row(
        &mut h,
        "tracking: frames per second (pipeline, this machine, first sequence)",
        format!("{:.1} fps, network {:.1} ms", t.fps, t.inference_ms),
        "9.8 fps raw, 15.98 with interpolation (GTX 1070)",
    );
    h.push_str("</table>");
    h.push_str("<h2>Tracking, scene by scene</h2><table><tr><th>metric</th>");
    for q in &r.sequences {
        h.push_str(&format!("<th>{}</th>", esc(&q.scene.to_string())));
    }
    h.push_str("</tr>");
    type Cell = fn(&TrackingMetrics) -> String;
    let cells: [(&str, Cell); 7] = [
        ("frames: valid / in view / all", |t| {
            format!("{} / {} / {}", t.valid_frames, t.in_view_frames, t.frames)
        }),
        ("tracked while in view", |t| {
            format!(
                "{:.1}%",
                100.0 * t.tracked_in_view as f64 / t.in_view_frames.max(1) as f64
            )
        }),
        ("rotation error, median / p90", |t| {
            format!(
                "{:.1} / {:.1} deg",
                t.rotation_deg.median, t.rotation_deg.p90
            )
        }),
        ("position error, median / p90", |t| {
            format!("{:.1} / {:.1} mm", t.position_mm.median, t.position_mm.p90)
        }),
        ("vertex RMS, median (mean shape)", |t| {
            format!(
                "{:.2} mm ({:.2} mm)",
                t.vertex_rms_mm.median, t.vertex_rms_mean_shape_mm.median
            )
        }),
        ("hand cover, median / p90", |t| {
            format!(
                "{:.0}% / {:.0}%",
                100.0 * t.hand_cover.median,
                100.0 * t.hand_cover.p90
            )
        }),
        ("frames per second (pipeline)", |t| format!("{:.1}", t.fps)),
    ];
    for (name, cell) in cells {
        h.push_str(&format!("<tr><td style=\"text-align:left\">{name}</td>"));
        for q in &r.sequences {
            h.push_str(&format!("<td>{}</td>", esc(&cell(&q.tracking))));
        }
        h.push_str("</tr>");
    }
    h.push_str("</table>");
    h.push_str("<h2>Errors over time</h2><img src=\"errors.svg\" alt=\"errors over time\">");
    h.push_str(
        "<h2>Per weight and per target</h2><img src=\"weights.svg\" alt=\"per-weight errors\">",
    );
    h.push_str(
        "<h2>Frames: camera with the tracker's mask in cyan (left), prediction re-rendered over \
         it (right)</h2>",
    );
    for (name, scene, fe) in frames {
        let cap = if fe.valid {
            format!(
                "{scene}, frame {}: rotation {:.1} deg, position {:.1} mm, weight MAE {:.3}",
                fe.frame, fe.rotation_deg, fe.position_mm, fe.weight_mae
            )
        } else {
            format!("{scene}, frame {}: {:?}", fe.frame, fe.status)
        };
        h.push_str(&format!(
            "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
            esc(name),
            esc(&cap),
            esc(&cap)
        ));
    }
    if shapes {
        h.push_str("<h2>Blendshapes: each component at -2 s.d., mean, +2 s.d.</h2><img src=\"blendshapes.png\" alt=\"blendshapes\">");
    }
    if let Some(d) = &r.deformations {
        deformation_table(&mut h, d);
    }
    h.push_str("<p>Data: <a href=\"eval.json\">eval.json</a>.</p></body></html>\n");
    crate::fsio::write_atomic(path, h.as_bytes()).map_err(|e| io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_values() {
        // Nearest rank round((n - 1) q) (crate::stats): the 9th of 10 values.
        let s = spread((1..=10).map(|v| v as f32).collect());
        assert_eq!(s.median, 6.0);
        assert_eq!(s.p90, 9.0);
        let e = spread(vec![f32::NAN]);
        assert_eq!(e.median, 0.0);
    }

    #[test]
    fn crop_resamples_and_pads() {
        // 2x1 image: red, green.
        let rgb = [255, 0, 0, 0, 255, 0];
        let c = crop(&rgb, 2, 1, 1.0, 0.5, 1.0, 2);
        // Top row samples y = 0 (inside): red, green; bottom row y = 1 (outside): padded.
        assert_eq!(&c[0..3], &[255, 0, 0]);
        assert_eq!(&c[3..6], &[0, 255, 0]);
        assert_eq!(&c[6..9], &[40, 40, 40]);
    }

    #[test]
    fn html_escapes_names() {
        assert_eq!(esc("<a&\"b>"), "&lt;a&amp;&quot;b&gt;");
    }
}
