//! A tracking session as `vrprops track` runs it: a [`Tracker`] stepped frame by frame or run
//! on its background threads, one [`FrameLine`] per frame (the JSON line the command prints),
//! and a [`Summary`] of rates, latencies and, for the synthetic source, errors against the
//! truth.

use super::tracker::{truth_errors, Latency, TrackError, TrackState, TrackStatus, Tracker};
use crate::stats::{quantile, Spread};
use serde::Serialize;
use std::time::{Duration, Instant};

/// How the session runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SessionOptions {
    /// Stop after this many frames (`None`: until the source ends).
    pub frames: Option<u64>,
    /// Run capture and inference on the background threads (as the C API's start) and sample
    /// the latest state, instead of stepping frame by frame.
    pub background: bool,
}

/// The tracked frame's quality signals.
#[derive(Debug, Clone, Serialize)]
pub struct Quality {
    /// Object pixels found.
    pub mask_pixels: u32,
    /// False when the mask touches the border.
    pub in_view: bool,
    /// Prop-coloured pixels the depth segmentation left out.
    pub clutter_pixels: u32,
    /// Depth under the mask.
    pub has_depth: bool,
    /// Normalised innovation squared of the position.
    pub position_innovation: f32,
    /// Angle between predicted and measured rotation, degrees.
    pub rotation_innovation_deg: f32,
}

/// Errors against the synthetic source's truth.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FrameError {
    /// Rotation error, degrees.
    pub rotation_deg: f32,
    /// Position error, millimetres.
    pub position_mm: f32,
    /// Mean absolute weight error.
    pub weight_mae: f32,
}

/// One frame of `vrprops track`'s output (camera frame, metres; docs/design.md).
#[derive(Debug, Clone, Serialize)]
pub struct FrameLine {
    /// Source frame number.
    pub frame: u64,
    /// Source timestamp, seconds.
    pub time: f64,
    /// Status.
    pub status: TrackStatus,
    /// Measured on this frame.
    pub valid: bool,
    /// Centroid, metres.
    pub position: [f32; 3],
    /// Object-to-camera rotation `[x, y, z, w]`.
    pub quaternion: [f32; 4],
    /// Blend weights by name.
    pub weights: serde_json::Map<String, serde_json::Value>,
    /// The network ran on this frame.
    pub predicted: bool,
    /// Quality signals.
    pub quality: Quality,
    /// Stage times, milliseconds.
    pub latency_ms: Latency,
    /// Frames dropped by the capture thread so far.
    pub dropped: u64,
    /// Against the truth (synthetic source, valid frames).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<FrameError>,
}

impl FrameLine {
    fn of(st: &TrackState, names: &[String], error: Option<FrameError>) -> FrameLine {
        FrameLine {
            frame: st.frame,
            time: st.timestamp_s,
            status: st.status,
            valid: st.valid,
            position: st.position,
            quaternion: st.rotation,
            weights: names
                .iter()
                .zip(&st.weights)
                .map(|(n, w)| (n.clone(), serde_json::json!(w)))
                .collect(),
            predicted: st.predicted,
            quality: Quality {
                mask_pixels: st.mask_pixels,
                in_view: st.in_view,
                clutter_pixels: st.clutter_pixels,
                has_depth: st.has_depth,
                position_innovation: st.position_innovation,
                rotation_innovation_deg: st.rotation_innovation_deg,
            },
            latency_ms: st.latency,
            dropped: st.dropped,
            error,
        }
    }
}

/// Mean stage times over the session, milliseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MeanLatency {
    /// Waiting for and reading frames.
    pub capture: f32,
    /// Preprocessing.
    pub preprocess: f32,
    /// The network.
    pub inference: f32,
    /// The depth fit.
    pub fit: f32,
    /// Filters.
    pub filter: f32,
    /// Arrival to published state.
    pub total: f32,
}

/// Median and 99th percentile of a time, milliseconds.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quantiles {
    /// Median.
    pub median: Option<f32>,
    /// 99th percentile.
    pub p99: Option<f32>,
}

impl Quantiles {
    /// Of `v` (`None` each when empty).
    fn of(v: &[f32]) -> Quantiles {
        Quantiles {
            median: quantile(v, 0.5),
            p99: quantile(v, 0.99),
        }
    }
}

/// The session's summary (`vrprops track` prints it on stderr, `--summary` writes it).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The source.
    pub source: String,
    /// Frames emitted.
    pub frames: u64,
    /// Frames the network ran on.
    pub predicted: usize,
    /// Frames per second over the session's wall time.
    pub fps: f64,
    /// Mean stage times.
    pub mean_latency_ms: MeanLatency,
    /// The depth fit's time.
    pub fit_ms: Quantiles,
    /// From each frame's arrival (the capture call's return) to its published state: what an
    /// engine reading the latest state waits on top of the camera's own latency.
    pub arrival_to_publish_ms: Quantiles,
    /// Of which waiting for the inference thread (0 when stepped).
    pub queue_ms: Quantiles,
    /// CPU time of the whole process per frame (all threads), milliseconds.
    pub cpu_ms_per_frame: f64,
    /// Less the time spent getting frames: a camera's frames cost the host nothing, the
    /// synthetic source renders them on this thread (an upper bound: if it ran on more than
    /// one core its CPU would exceed its time).
    pub cpu_ms_per_frame_without_capture: f64,
    /// Rotation error against the truth, degrees (valid frames of a synthetic source).
    pub rotation_error_deg: Option<Spread>,
    /// Position error, millimetres.
    pub position_error_mm: Option<Spread>,
    /// Mean absolute weight error.
    pub weight_mae: Option<Spread>,
    /// The error that ended a background run, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// What the session accumulates per frame.
#[derive(Default)]
struct Tally {
    latency: Vec<Latency>,
    predicted: usize,
    rotation: Vec<f32>,
    position_mm: Vec<f32>,
    weights: Vec<f32>,
}

impl Tally {
    fn add(&mut self, st: &TrackState, tracker: &Tracker) -> Option<FrameError> {
        self.latency.push(st.latency);
        self.predicted += usize::from(st.predicted);
        let gt = tracker.ground_truth(st.frame).filter(|_| st.valid)?;
        let e = truth_errors(st, &gt);
        let fe = FrameError {
            rotation_deg: e.rotation_deg,
            position_mm: 1000.0 * e.position_m,
            weight_mae: e.weight_mae,
        };
        self.rotation.push(fe.rotation_deg);
        self.position_mm.push(fe.position_mm);
        self.weights.push(fe.weight_mae);
        Some(fe)
    }

    fn mean(&self, f: fn(&Latency) -> f32) -> f32 {
        crate::stats::mean(&self.latency.iter().map(f).collect::<Vec<_>>()).unwrap_or(0.0)
    }
}

/// CPU time of this process (all threads), seconds; NaN where the clock is unavailable.
fn process_cpu_s() -> f64 {
    cpu_time::ProcessTime::try_now().map_or(f64::NAN, |t| t.as_duration().as_secs_f64())
}

/// Runs the session on `tracker` (whose source `source` describes; `names` are the prop's
/// blendshapes): `on_frame` gets every frame's line (on this thread). Ends at
/// `opt.frames`, at the end of the source, or at a background run's failure (its message in
/// the summary).
pub fn run(
    tracker: &mut Tracker,
    source: String,
    names: &[String],
    opt: &SessionOptions,
    on_frame: &mut dyn FnMut(&FrameLine),
) -> Result<Summary, TrackError> {
    let mut tally = Tally::default();
    let t0 = Instant::now();
    let cpu0 = process_cpu_s();
    let mut frames = 0u64;
    let mut emit = |st: &TrackState, tracker: &Tracker, frames: &mut u64| {
        *frames += 1;
        let err = tally.add(st, tracker);
        on_frame(&FrameLine::of(st, names, err));
    };
    let mut error = None;
    if opt.background {
        tracker.start()?;
        let mut last = None;
        loop {
            if let Some(st) = tracker.latest().filter(|s| Some(s.frame) != last) {
                last = Some(st.frame);
                emit(&st, tracker, &mut frames);
            }
            if opt.frames.is_some_and(|n| frames >= n)
                || tracker.wait_ended(Duration::from_millis(2))
            {
                break;
            }
        }
        tracker.stop()?;
        error = tracker.last_error();
    } else {
        while opt.frames.is_none_or(|n| frames < n) {
            match tracker.step() {
                Ok(st) => emit(&st, tracker, &mut frames),
                Err(TrackError::Capture(crate::capture::CaptureError::EndOfStream(_))) => break,
                Err(e) => return Err(e),
            }
        }
    }
    Ok(tally.summary(source, frames, t0, cpu0, error))
}

/// Several trackers on one shared camera ([`super::Camera`]), as `vrprops track A B`: each
/// started on the background threads, their latest states sampled every 2 ms (a lossless
/// camera waits for the slowest, so few are missed); `on_frame` gets the prop's index and
/// every new state's line. Ends when every run has ended, failed, or emitted `opt.frames`
/// lines. One summary per tracker (`sources[k]` its source's description).
pub fn run_shared(
    trackers: &mut [Tracker],
    sources: &[String],
    names: &[Vec<String>],
    opt: &SessionOptions,
    on_frame: &mut dyn FnMut(usize, &FrameLine),
) -> Result<Vec<Summary>, TrackError> {
    if sources.len() != trackers.len() || names.len() != trackers.len() {
        return Err(TrackError::Invalid(format!(
            "{} trackers, {} sources and {} name lists",
            trackers.len(),
            sources.len(),
            names.len()
        )));
    }
    let t0 = Instant::now();
    let cpu0 = process_cpu_s();
    let n = trackers.len();
    let mut tallies: Vec<Tally> = (0..n).map(|_| Tally::default()).collect();
    let mut frames = vec![0u64; n];
    let mut last: Vec<Option<u64>> = vec![None; n];
    for t in trackers.iter_mut() {
        t.start()?;
    }
    loop {
        let mut done = true;
        for (k, t) in trackers.iter().enumerate() {
            if let Some(st) = t.latest().filter(|s| Some(s.frame) != last[k]) {
                last[k] = Some(st.frame);
                if opt.frames.is_none_or(|m| frames[k] < m) {
                    frames[k] += 1;
                    let err = tallies[k].add(&st, t);
                    on_frame(k, &FrameLine::of(&st, &names[k], err));
                }
            }
            let finished = opt.frames.is_some_and(|m| frames[k] >= m)
                || matches!(
                    t.run_state(),
                    super::RunState::Ended | super::RunState::Failed | super::RunState::Stopped
                );
            done &= finished;
        }
        if done {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let mut summaries = Vec::with_capacity(n);
    for (k, (t, tally)) in trackers.iter_mut().zip(tallies).enumerate() {
        t.stop()?;
        summaries.push(tally.summary(sources[k].clone(), frames[k], t0, cpu0, t.last_error()));
    }
    Ok(summaries)
}

impl Tally {
    /// The summary of a session of `frames` lines that started at `t0` with the process CPU
    /// time `cpu0` (a shared camera's sessions each count the whole process).
    fn summary(
        self,
        source: String,
        frames: u64,
        t0: Instant,
        cpu0: f64,
        error: Option<String>,
    ) -> Summary {
        let wall = t0.elapsed().as_secs_f64();
        let cpu = process_cpu_s() - cpu0;
        let n = frames.max(1) as f64;
        let capture_ms: f64 = self.latency.iter().map(|l| f64::from(l.capture_ms)).sum();
        let fit: Vec<f32> = self.latency.iter().map(|l| l.fit_ms).collect();
        let total: Vec<f32> = self.latency.iter().map(|l| l.total_ms).collect();
        let queue: Vec<f32> = self.latency.iter().map(|l| l.queue_ms).collect();
        let spread = |v: &[f32]| (!v.is_empty()).then(|| Spread::of(v));
        Summary {
            source,
            frames,
            predicted: self.predicted,
            fps: frames as f64 / wall.max(1e-9),
            mean_latency_ms: MeanLatency {
                capture: self.mean(|l| l.capture_ms),
                preprocess: self.mean(|l| l.preprocess_ms),
                inference: self.mean(|l| l.inference_ms),
                fit: self.mean(|l| l.fit_ms),
                filter: self.mean(|l| l.filter_ms),
                total: self.mean(|l| l.total_ms),
            },
            fit_ms: Quantiles::of(&fit),
            arrival_to_publish_ms: Quantiles::of(&total),
            queue_ms: Quantiles::of(&queue),
            cpu_ms_per_frame: 1000.0 * cpu / n,
            cpu_ms_per_frame_without_capture: (1000.0 * cpu - capture_ms) / n,
            rotation_error_deg: spread(&self.rotation),
            position_error_mm: spread(&self.position_mm),
            weight_mae: spread(&self.weights),
            error,
        }
    }
}
