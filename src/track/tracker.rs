//! The run-time tracker: per frame, the shared preprocessing, the ONNX prediction, the pose from
//! depth and the temporal filter; on a background thread or step by step.
//!
//! Per frame ([`Pipeline::process`]):
//! 1. segmentation (`classify_frame`, `segment_frame`): the frame white-balanced
//!    ([`crate::vision::Balance`], every [`BALANCE_EVERY`] frames while tracked and every
//!    acquiring frame, the last estimate kept when a frame has too few greys to vote, or,
//!    while tracked after an acquisition that only a locus light passed and under the frame's
//!    own balance hardly met ([`HOLD_LIGHT_BELOW`]), that light;
//!    [`TrackerOptions::white_balance`]), [`crate::vision::classify`] with the
//!    prop's palette, on a shared camera while acquiring without what another prop's palette
//!    explains better (`drop_rivals`), then [`crate::vision::segment`]: the accepted pixels
//!    narrowed to the prop's depth
//!    component (near the filters' prediction when there is one, else the one of the prop's
//!    size), so that things of the prop's colours elsewhere in a room are not the prop; then the
//!    occlusion test (`drop_occluders`): pixels in front of the prop rendered at the prediction
//!    (a hand's fingers, whose colour a JPEG stream mixes with the prop's) are left out of the
//!    mask and the fit; then the flattened crop ([`crate::vision::crop_codes`], the same pixels
//!    as in training);
//! 2. every `every`-th found frame, the network (ONNX Runtime) predicts the shape coefficients
//!    and the rotation, decoded in the frame of the viewing ray through the mask centroid;
//! 3. the position (the paper's Eq. 7): the median of the valid depth pixels under the mask
//!    (zeros and the few edge pixels that see the background do not move a median) plus the
//!    prop's surface-to-centroid offset, along the ray through the mask centroid; every frame,
//!    whether or not the network runs; with the depth fit ([`super::refine`]), its pose and
//!    shape instead;
//! 4. a first measurement (at the start or after a loss) fits the pose alone, the shape held
//!    at the mean ([`super::refine::DepthFit::fit_acquired_with`]), and is taken only when the
//!    prop re-rendered at it overlaps the mask ([`TrackerOptions::acquire_iou`]: its classes
//!    meet the mask's as the frame was balanced or under one of the locus lights, as seen or
//!    at the exposure the prop is seen at, `overlap_under_lights`) and the mask does not go on
//!    beside it at its depth (a panel of
//!    its colours: `excess`); one refused
//!    with over [`MIN_OCCLUDER`] of its mask in front of the fit (a hand) is fitted again
//!    without those pixels (`unoccluded`); one still refused is searched for again from all
//!    turns of a cube, when the mask shows enough of the prop ([`SEARCH_MIN_AREA`]), and that
//!    fit tested the same two ways; a candidate still refused hands over to the largest one
//!    more than the prop's diameter in front of it, then to the largest within the prop's
//!    diameter of it, itself left out (the prop behind a hand of its colours), then to the
//!    first again with the depth layers in front of its largest peeled off (fingers of its
//!    colours over it, one depth component with it: [`PEEL_CANDIDATE`],
//!    [`crate::vision::segment::peel_front`]; [`CANDIDATES_PER_FRAME`]);
//! 5. filtering: a tracked measurement whose position lies beyond the filters' gate
//!    ([`MAX_POSITION_INNOVATION`]: a fit that jumped onto a hand or clutter) is a miss, and
//!    the next frames are acquisitions coasting on the state; else a constant-velocity Kalman
//!    filter per position axis and per shape coefficient, slerp for the rotation; frames
//!    without a prediction take the filters' extrapolation.
//!
//! Quality: mask pixels, whether the mask touches the frame border (`in_view`), the prop-coloured
//! pixels the segmentation dropped (`clutter_pixels`), the normalised innovation of the position
//! and the rotation innovation in degrees, and a status: `tracking` (measured this frame: the
//! only valid state), `coasting` (not found this frame; the filters' extrapolation, flagged not
//! valid), `lost` (not found for `lost_after` frames, or never found).
//!
//! Threading ([`Tracker`]): `start` moves the source to a capture thread and the pipeline to an
//! inference thread; between them a one-frame mailbox where the newest frame wins (dropped
//! frames are counted; `lossless` makes capture wait instead, for recordings); the latest state
//! is published under a `parking_lot` mutex held only for a copy, so readers never wait for
//! inference. `stop` joins both and takes the parts back; `step` runs one frame on the caller's
//! thread while stopped.

use super::camera::{Camera, CameraCore};
use super::feed::{capture_loop, guarded, inference_loop, Shared};
use super::filter::{Kalman1, RotationFilter};
use super::params::{ray_rotation, to_quaternion, ParamLayout};
use super::predict::{
    image_to_chw_with, ExecutionProvider, PredictError, Predictor, PredictorOptions,
};
use super::refine::{DepthFit, FitScratch, Observed, RefineOptions};
use crate::camera::{full_window, robust_depth_in, window_rows, Window};
use crate::capture::synthetic::Trajectory;
use crate::capture::{CaptureError, CaptureFrame, FrameSource};
use crate::math::{Quat, Vec3};
use crate::prop::Prop;
use crate::vision::segment::{
    peel_front, segment_excluding, Prior, PropExtent, SegmentScratch, Segmented,
};
use crate::vision::{self, VisionError};
use serde::Serialize;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Errors of the tracker.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// From the predictor (ONNX Runtime, the model).
    #[error(transparent)]
    Predict(#[from] PredictError),
    /// From the capture source.
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// From the preprocessing (a malformed frame).
    #[error("preprocessing: {0}")]
    Vision(#[from] VisionError),
    /// Bad settings.
    #[error("tracker: {0}")]
    Invalid(String),
    /// A call in the wrong state (start while running, step while running).
    #[error("tracker: {0}")]
    State(String),
    /// A failure inside the tracker, not caused by the caller's input: a thread that could not
    /// start or that panicked, a broken internal invariant. Open the tracker again; report it
    /// if it repeats.
    #[error("internal tracker error: {0}")]
    Internal(String),
}

/// Tracker settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerOptions {
    /// Run the network on every `every`-th found frame (1: all; the paper used 2).
    pub every: u32,
    /// ONNX Runtime intra-op threads (0: its default, all cores); default
    /// [`super::predict::DEFAULT_THREADS`] (1).
    pub threads: usize,
    /// Where ONNX Runtime runs the network (a provider it lacks falls back to the CPU, see
    /// [`Tracker::provider_note`]).
    pub provider: ExecutionProvider,
    /// Slerp factor of each rotation measurement (1: no smoothing).
    pub rotation_alpha: f32,
    /// Position process noise (white acceleration), m^2/s^3.
    pub position_q: f32,
    /// Position measurement variance, m^2.
    pub position_r: f32,
    /// Shape-coefficient process noise, s.d.^2/s^3.
    pub shape_q: f32,
    /// Shape-coefficient measurement variance, s.d.^2.
    pub shape_r: f32,
    /// Fewest mask pixels that count as found.
    pub min_mask_pixels: usize,
    /// Frames without the object before the state is lost (coasting until then).
    pub lost_after: u32,
    /// Farthest distance at which the prop is acquired without a prior (a prop is held within
    /// reach), metres.
    pub max_range_m: f32,
    /// Least overlap (intersection over union, same colour class, pixels hidden by nearer
    /// things left out; the best of the frame's balance and, with `white_balance`, the
    /// locus lights) between the mask and the prop re-rendered at its measured pose for a
    /// first measurement (start or reacquisition) to be taken: things of the prop's colours
    /// that are not the prop fail it.
    pub acquire_iou: f32,
    /// Capture waits while the inference thread is busy (no frame dropped) instead of
    /// replacing the waiting frame (newest wins).
    pub lossless: bool,
    /// How long capture waits for a frame.
    pub timeout: Duration,
    /// Divide the light's colour cast out of each frame before its pixels are classified
    /// ([`vision::Balance`]): the classes are the studio's colours, and a warm or cool room
    /// light moves a prop's pixels out of them (Spot under room 23's 3,270 K lamp was never
    /// acquired without it). On, the acquisition test also tries the lights of the locus
    /// when the frame's balance fails it (`overlap_under_lights`). Off: trust the camera's
    /// own white balance.
    pub white_balance: bool,
    /// Refine each frame's rotation, position and shape by fitting the prop's shape model to
    /// the depth under the mask ([`super::refine`]), started from the network's prediction (or,
    /// on frames without one, the filters' state); `None`: the network and the depth median
    /// alone (the paper).
    pub depth_fit: Option<RefineOptions>,
}

impl Default for TrackerOptions {
    fn default() -> Self {
        TrackerOptions {
            every: 1,
            threads: super::predict::DEFAULT_THREADS,
            provider: ExecutionProvider::Cpu,
            rotation_alpha: 0.6,
            position_q: 0.5,
            position_r: 4e-6,
            shape_q: 20.0,
            shape_r: 0.1,
            min_mask_pixels: 64,
            lost_after: 3,
            max_range_m: 1.5,
            acquire_iou: 0.5,
            lossless: false,
            timeout: Duration::from_secs(2),
            white_balance: true,
            depth_fit: Some(RefineOptions::default()),
        }
    }
}

impl TrackerOptions {
    /// Checks ranges.
    pub fn validate(&self) -> Result<(), TrackError> {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        if self.every == 0 || self.every > 1000 {
            return Err(TrackError::Invalid(format!(
                "every = {} must be in 1..=1000",
                self.every
            )));
        }
        let filters_ok = [self.position_q, self.position_r, self.shape_q, self.shape_r]
            .into_iter()
            .all(pos);
        if let Some(f) = &self.depth_fit {
            f.validate()
                .map_err(|e| TrackError::Invalid(e.to_string()))?;
        }
        if !(pos(self.max_range_m)
            && self.acquire_iou.is_finite()
            && (0.0..=1.0).contains(&self.acquire_iou))
        {
            return Err(TrackError::Invalid(format!(
                "max_range_m {} must be positive and acquire_iou {} in [0, 1]",
                self.max_range_m, self.acquire_iou
            )));
        }
        if self.threads > MAX_THREADS {
            return Err(TrackError::Invalid(format!(
                "threads = {} must be at most {MAX_THREADS} (0: ONNX Runtime's default)",
                self.threads
            )));
        }
        if self.lost_after == 0 || self.lost_after > 10_000 {
            return Err(TrackError::Invalid(format!(
                "lost_after = {} must be in 1..=10000",
                self.lost_after
            )));
        }
        if !(pos(self.rotation_alpha) && self.rotation_alpha <= 1.0 && filters_ok) {
            return Err(TrackError::Invalid(
                "filter settings must be positive and finite, rotation_alpha at most 1".into(),
            ));
        }
        Ok(())
    }
}

/// Tracking status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrackStatus {
    /// The object was measured in this frame.
    Tracking,
    /// Not found in this frame; the pose is the filters' extrapolation, reported with
    /// `valid = false` (an engine may show it for the few frames until `lost`).
    Coasting,
    /// Not found for a while, or never: the pose is not valid.
    Lost,
    /// No new state for [`STALE_AFTER`] (a stalled or disconnected camera, a model that
    /// hangs): the last pose as it was, not valid. Set by the readers, never by the pipeline.
    Stale,
}

/// Time spent per stage on one frame, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Latency {
    /// Waiting for and reading the frame.
    pub capture_ms: f32,
    /// Segmentation, flattening, crop, depth statistic.
    pub preprocess_ms: f32,
    /// The network (0 on frames without a prediction).
    pub inference_ms: f32,
    /// The depth fit (0 without one).
    pub fit_ms: f32,
    /// Decoding and filtering.
    pub filter_ms: f32,
    /// Waiting for the inference thread after the frame arrived (0 when stepped).
    pub queue_ms: f32,
    /// From the frame's arrival (the capture call's return) to the published state: the
    /// queue, the stages and the publication.
    pub total_ms: f32,
}

/// The tracker's output for one frame. Camera frame (docs/design.md): metres, OpenCV axes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackState {
    /// Source frame number.
    pub frame: u64,
    /// Source timestamp, seconds.
    pub timestamp_s: f64,
    /// Status.
    pub status: TrackStatus,
    /// Whether `position` and `rotation` were measured on this frame (status `tracking`);
    /// a coasting state carries the extrapolated pose with `valid = false`.
    pub valid: bool,
    /// Centroid position, metres.
    pub position: [f32; 3],
    /// Object-to-camera rotation `[x, y, z, w]`, `w >= 0`.
    pub rotation: [f32; 4],
    /// Shape coefficients, s.d.
    pub coefficients: Vec<f32>,
    /// Blend weights `pc1+, pc1-, ...` in `[0, 1]`.
    pub weights: Vec<f32>,
    /// Whether the network ran on this frame.
    pub predicted: bool,
    /// Object pixels found.
    pub mask_pixels: u32,
    /// False when the mask touches the frame border (the object is partly out of view).
    pub in_view: bool,
    /// Whether this frame had depth under the mask.
    pub has_depth: bool,
    /// Pixels of the prop's colours that the depth segmentation left out (clutter, the room).
    pub clutter_pixels: u32,
    /// Normalised innovation squared of the position (mean over axes).
    pub position_innovation: f32,
    /// Angle between the predicted and the measured rotation, degrees (0 without a prediction).
    pub rotation_innovation_deg: f32,
    /// Stage times.
    pub latency: Latency,
    /// Frames dropped by the capture thread so far (newest wins).
    pub dropped: u64,
    /// Frames processed so far.
    pub processed: u64,
    /// Seconds since this state was published, as of the read that returned it (0 as the
    /// pipeline makes it).
    pub age_s: f64,
    /// The filters' velocity of `position`, metres per second, camera frame (0 when lost).
    pub velocity: [f32; 3],
    /// The filters' angular velocity, radians per second about a camera-frame axis (0 when
    /// lost).
    pub angular_velocity: [f32; 3],
}

impl TrackState {
    /// Position and rotation `dt_s` seconds after this state's frame, extrapolated at the
    /// filters' velocities (as a display time a frame or two ahead needs). The caller bounds
    /// `dt_s`: [`MAX_AHEAD_S`] in the readers.
    pub fn extrapolated(&self, dt_s: f32) -> ([f32; 3], [f32; 4]) {
        let p = Vec3::from(self.position) + Vec3::from(self.velocity) * dt_s;
        let [x, y, z, w] = self.rotation;
        let q = Quat::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let spin = Quat::from_scaled_axis(Vec3::from(self.angular_velocity) * dt_s);
        let r = spin * q;
        let r = if r.w < 0.0 {
            -r.into_inner()
        } else {
            r.into_inner()
        };
        (p.into(), [r.i, r.j, r.k, r.w])
    }
}

/// The furthest a reader extrapolates a state from its frame's arrival, seconds: a display
/// time up to three frames of 30 fps ahead; further, the pose is not valid.
pub const MAX_AHEAD_S: f64 = 0.1;

/// A state older than this is reported [`TrackStatus::Stale`] and not valid: at 30 fps it is
/// 15 frames without news.
pub const STALE_AFTER: Duration = Duration::from_millis(500);

/// A published state as a reader sees it now: `valid`, `status` and `age_s` take its age into
/// account (a state older than [`STALE_AFTER`] is `Stale`, not valid); the rest is `state`.
#[derive(Debug, Clone, Copy)]
pub struct Seen<'a> {
    /// The state as published (its `valid`, `status` and `age_s` are the pipeline's).
    pub state: &'a TrackState,
    /// Whether the pose may be shown as tracked now.
    pub valid: bool,
    /// The status now.
    pub status: TrackStatus,
    /// Seconds since it was published.
    pub age_s: f64,
    /// When its frame arrived (the capture call returned it), on the library's clock
    /// ([`super::clock::now_ns`]).
    pub arrival_ns: u64,
}

impl Seen<'_> {
    /// The pose at `time_ns` on the library's clock, extrapolated from the frame's arrival; not
    /// valid (and `Stale`) beyond [`MAX_AHEAD_S`] either side, or when `valid` is not.
    pub fn at(&self, time_ns: u64) -> ([f32; 3], [f32; 4], bool, TrackStatus) {
        let dt = (time_ns as f64 - self.arrival_ns as f64) * 1e-9;
        if dt.abs() > MAX_AHEAD_S {
            let s = self.state;
            let status = if s.status == TrackStatus::Lost {
                TrackStatus::Lost
            } else {
                TrackStatus::Stale
            };
            return (s.position, s.rotation, false, status);
        }
        let (p, q) = self.state.extrapolated(dt as f32);
        (p, q, self.valid, self.status)
    }
}

pub use crate::camera::{robust_depth_m, robust_depth_with};

struct Filters {
    pos: [Kalman1; 3],
    shape: Vec<Kalman1>,
    rot: RotationFilter,
    t: f64,
}

impl Filters {
    /// Seconds from the last update to `t` (0 for earlier times), at most [`MAX_GAP_S`]: no
    /// extrapolation reaches further (a longer gap drops the state, see `Pipeline::process`).
    fn dt(&self, t: f64) -> f32 {
        (t - self.t).clamp(0.0, MAX_GAP_S) as f32
    }

    /// The position extrapolated to time `t`, metres.
    fn position_at(&self, t: f64) -> Vec3 {
        let dt = self.dt(t);
        Vec3::from(std::array::from_fn(|i| self.pos[i].x + self.pos[i].v * dt))
    }

    /// The velocity, metres per second.
    fn velocity(&self) -> Vec3 {
        Vec3::new(self.pos[0].v, self.pos[1].v, self.pos[2].v)
    }
}

/// One frame at a time: preprocessing, prediction, pose, filter. Threading: `Send`, one user.
pub struct Pipeline {
    prop: Arc<Prop>,
    predictor: Predictor,
    opt: TrackerOptions,
    filters: Option<Filters>,
    /// The last measurement jumped ([`MAX_POSITION_INNOVATION`]): the next frames are
    /// acquisitions (the full acquisition test), coasting on `filters` until one is found or
    /// the prop is lost.
    reacquire: bool,
    misses: u32,
    /// The timestamp of the last frame processed, seconds.
    last_t: Option<f64>,
    found: u64,
    processed: u64,
    chw: Vec<f32>,
    depth_scratch: Vec<u16>,
    fit: Option<DepthFit>,
    extent: PropExtent,
    codes: Vec<u8>,
    /// The frame's class codes before segmentation, kept while acquiring for a second
    /// candidate ([`CANDIDATES_PER_FRAME`]).
    classified: Vec<u8>,
    /// The mask as segmented, kept while an acquisition clears occluders from it.
    kept: Vec<u8>,
    /// Per pixel, nonzero where another prop's palette on a shared camera accepts it (while
    /// acquiring: `drop_rivals`).
    rival: Vec<u8>,
    /// This frame's white balance ([`vision::Balance`]).
    balance: vision::Balance,
    /// The corrections of the lights on the black-body locus that the acquisition test tries
    /// when the frame's own balance fails it ([`overlap_under_lights`]); empty with
    /// [`TrackerOptions::white_balance`] off. At most [`MAX_LIGHTS`].
    lights: Vec<vision::Balance>,
    /// The locus light under which the prop was acquired, when under the frame's own balance
    /// its classes hardly met ([`HOLD_LIGHT_BELOW`]) and one of `lights` passed the test: the
    /// frames' balance while the prop is tracked, in place of the frame's estimate that
    /// failed; dropped on the next frame without a filter state (lost, or reacquiring after
    /// a jump).
    held_light: Option<vision::Balance>,
    /// This frame's RGB8 white-balanced within `window` (stale outside it): what is classified
    /// and cropped when `balance` changes anything (`balanced_rgb`).
    balanced: Vec<u8>,
    /// The window of this frame that preprocessing looked at (the prior's gate, or the whole
    /// frame): `codes` is 0 outside it.
    window: Window,
    seg_scratch: SegmentScratch,
    check: Check,
    /// The fit's buffers, reused frame to frame.
    fit_scratch: FitScratch,
    observed: Observed,
    /// The other trackers on a shared camera, whose props this one's acquisition avoids.
    peers: Option<super::camera::Peers>,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline")
            .field("prop", &self.prop.manifest.name)
            .field("opt", &self.opt)
            .field("processed", &self.processed)
            .finish()
    }
}

impl Pipeline {
    /// Loads the prop's network.
    pub fn new(prop: Arc<Prop>, opt: TrackerOptions) -> Result<Pipeline, TrackError> {
        opt.validate()?;
        let predictor = Predictor::load(
            &prop.network_path(),
            &PredictorOptions {
                threads: opt.threads,
                provider: opt.provider,
            },
        )?;
        let layout: &ParamLayout = &prop.manifest.layout;
        if predictor.output_count() != layout.len()
            || predictor.input_size() != prop.manifest.input_size as usize
        {
            return Err(TrackError::Invalid(format!(
                "{}: the network takes {1}x{1} and gives {2} outputs; prop.json says {3}x{3} and {4}",
                prop.network_path().display(),
                predictor.input_size(),
                predictor.output_count(),
                prop.manifest.input_size,
                layout.len()
            )));
        }
        let fit = match opt.depth_fit {
            Some(o) => Some(
                DepthFit::new(&prop.mesh, &prop.classifier, layout.components, o).map_err(|e| {
                    TrackError::Invalid(format!("{e} (the tracker's depth_fit option)"))
                })?,
            ),
            None => None,
        };
        let extent = PropExtent {
            radius_m: prop.manifest.radius_m.max(1e-3),
            mean_area_m2: mean_projected_area(&prop.mesh).max(1e-6),
            max_range_m: opt.max_range_m,
        };
        Ok(Pipeline {
            fit,
            extent,
            codes: Vec::new(),
            classified: Vec::new(),
            kept: Vec::new(),
            rival: Vec::new(),
            balance: vision::Balance::default(),
            lights: if opt.white_balance {
                locus_lights()
            } else {
                Vec::new()
            },
            held_light: None,
            balanced: Vec::new(),
            window: [0; 4],
            seg_scratch: SegmentScratch::default(),
            peers: None,
            check: Check::default(),
            prop,
            predictor,
            opt,
            filters: None,
            reacquire: false,
            misses: u32::MAX,
            last_t: None,
            found: 0,
            processed: 0,
            chw: Vec::new(),
            depth_scratch: Vec::new(),
            fit_scratch: FitScratch::default(),
            observed: Observed::default(),
        })
    }

    /// The prop.
    pub fn prop(&self) -> &Arc<Prop> {
        &self.prop
    }

    /// The class codes of the last processed frame after the depth segmentation (the prop's
    /// mask, 0: not the prop), `width x height`; empty before the first frame.
    pub fn last_codes(&self) -> &[u8] {
        &self.codes
    }

    /// Forgets the filter state (the next found frame starts afresh).
    pub fn reset(&mut self) {
        self.filters = None;
        self.reacquire = false;
        self.misses = u32::MAX;
        self.last_t = None;
    }

    /// Processes one frame; `capture_ms` is the time the caller spent getting it. The state's
    /// `latency.total_ms` is the time this call took; the tracker's threads and `step` make it
    /// the time from the frame's arrival to its publication. The steps are the module doc's:
    /// `classify_frame`, then `measure` (`segment_frame`, `predict_pose`, `depth_fit`,
    /// `position_from_depth`, and `confirms` on a first measurement), `measure` again from the
    /// same classification for further candidates while acquiring ([`CANDIDATES_PER_FRAME`]),
    /// and `track` (`jumps`, `update_filters`, `publish`) or `missed`.
    pub fn process(
        &mut self,
        frame: &CaptureFrame,
        capture_ms: f32,
    ) -> Result<TrackState, TrackError> {
        let t_start = Instant::now();
        frame.validate()?;
        self.check_time(frame)?;
        self.processed += 1;
        let mut latency = Latency {
            capture_ms,
            ..Default::default()
        };
        let t = frame.timestamp_s;
        // After a jump the frame is an acquisition; the state is kept only to coast on.
        let held = if self.reacquire {
            self.filters.take()
        } else {
            None
        };
        let prior = self.prior(frame);
        // On a shared camera: not where the camera's other props are tracked, and while
        // acquiring not what their palettes explain better.
        let exclude = self
            .peers
            .as_ref()
            .map(|p| p.tracked_elsewhere())
            .unwrap_or_default();
        let rivals = match (&prior, &self.peers) {
            (None, Some(p)) => p.rivals(),
            _ => Vec::new(),
        };
        let candidates = if prior.is_none() {
            CANDIDATES_PER_FRAME
        } else {
            1
        };
        let mut extent = self.extent;
        let mut behind = None;
        for candidate in 0..candidates {
            // The third looks beside the first, which was refused (module doc, step 4).
            let near = match (candidate, behind) {
                (BESIDE_CANDIDATE, Some(best)) => Some(Prior {
                    position: best,
                    gate_m: 2.0 * self.extent.radius_m,
                }),
                (BESIDE_CANDIDATE, None) => continue,
                _ => None,
            };
            if candidate >= BESIDE_CANDIDATE {
                extent = self.extent;
            }
            let t0 = Instant::now();
            // The segmentation clears the codes it does not keep: a later candidate starts
            // from the frame's classification, kept, not classified again.
            if candidate == 0 {
                self.classify_frame(frame, prior.as_ref())?;
                self.drop_rivals(frame, &rivals);
                if candidates > 1 {
                    self.classified.clone_from(&self.codes);
                }
            } else {
                self.codes.clone_from(&self.classified);
            }
            latency.preprocess_ms += ms(t0);
            let scope = Scope {
                prior: prior.as_ref(),
                exclude: &exclude,
                near: near.as_ref(),
                extent: &extent,
                peel: candidate == PEEL_CANDIDATE,
            };
            match self.measure(frame, scope, &mut latency)? {
                Outcome::Found(m) => {
                    self.reacquire = false;
                    return self.track(frame, *m, latency, t_start);
                }
                // The next candidate only in front of the refused one (module doc, step 4).
                Outcome::Refused { centroid, best } => {
                    if candidate == 0 {
                        behind = best;
                        extent.max_range_m = centroid.z - 2.0 * self.extent.radius_m;
                    }
                }
                Outcome::NotFound if candidate == 0 => break,
                Outcome::NotFound => {}
            }
        }
        if held.is_some() {
            self.filters = held;
        }
        Ok(self.missed(frame, t, latency, t_start))
    }

    /// Where the filters put the prop in this frame, with the gate of its segmentation.
    fn prior(&self, frame: &CaptureFrame) -> Option<Prior> {
        self.filters.as_ref().map(|f| {
            let motion = f.velocity().norm() * f.dt(frame.timestamp_s);
            Prior {
                position: f.position_at(frame.timestamp_s),
                gate_m: 1.2 * self.extent.radius_m + 0.05 + motion.min(MAX_GATE_MOTION_M),
            }
        })
    }

    /// The frame measured (the codes classified; `exclude` left out of the segmentation and
    /// candidates looked for within `extent`): its mask and crop, the network's prediction
    /// every `every`-th found frame, the depth fit and the position; without a filter state it
    /// must be confirmed, a refused fit of a mask of at least [`SEARCH_MIN_AREA`] of the
    /// prop's area searched for again from all turns of a cube (`searched`), and a candidate
    /// still refused is [`Outcome::Refused`]. Adds the times to `latency`.
    fn measure(
        &mut self,
        frame: &CaptureFrame,
        scope: Scope<'_>,
        latency: &mut Latency,
    ) -> Result<Outcome, TrackError> {
        let t_seg = Instant::now();
        let t = frame.timestamp_s;
        let (pre, seg) = self.segment_frame(frame, scope)?;
        let search = seg.area_m2 >= SEARCH_MIN_AREA * self.extent.mean_area_m2;
        let Some(mut pre) = pre else {
            latency.preprocess_ms += ms(t_seg);
            return Ok(Outcome::NotFound);
        };
        let border = touches_border(&pre.codes, frame.width as usize, frame.height as usize);
        let surface = if frame.depth.is_empty() {
            None
        } else {
            robust_depth_in(
                &frame.depth,
                &pre.codes,
                (frame.width as usize, frame.height as usize, self.window),
                frame.depth_scale,
                &mut self.depth_scratch,
            )
        };
        latency.preprocess_ms += ms(t_seg);
        let predict = self.filters.is_none() || self.found % u64::from(self.opt.every) == 0;
        self.found += 1;
        let mut measured = None;
        if predict {
            let t0 = Instant::now();
            measured = Some(self.predict_pose(frame, &pre)?);
            latency.inference_ms += ms(t0);
        }
        let t1 = Instant::now();
        // Kept for the acquisition search only: tracked frames allocate nothing for it.
        let network = if self.filters.is_none() {
            measured.clone()
        } else {
            None
        };
        let fitted = self.depth_fit(frame, &pre.codes, measured.as_ref(), t, false)?;
        if self.fit.is_some() {
            latency.fit_ms += ms(t1);
        }
        let fitted_t = fitted.map(|(d, translation)| {
            measured = Some(d);
            translation
        });
        let mut position = fitted_t
            .or_else(|| self.position_from_depth(frame, &pre, surface, measured.as_ref(), t));
        if self.filters.is_none() {
            if let (Some(d), Some(p)) = (measured.take(), position.take()) {
                let t2 = Instant::now();
                let acquired = self.acquired(frame, &mut pre.codes, (d, p), network, search, t)?;
                // Without a depth fit there is no fit time, only the acquisition test's.
                if self.fit.is_some() {
                    latency.fit_ms += ms(t2);
                }
                let Some((d, p)) = acquired else {
                    self.codes = pre.codes;
                    return Ok(match seg.centroid {
                        Some(centroid) => Outcome::Refused {
                            centroid,
                            best: seg.best,
                        },
                        None => Outcome::NotFound,
                    });
                };
                measured = Some(d);
                position = Some(p);
            }
        }
        Ok(Outcome::Found(Box::new(Measurement {
            pre,
            clutter: seg.dropped,
            border,
            has_depth: surface.is_some(),
            predicted: predict,
            measured,
            position,
        })))
    }

    /// The filters updated with a found frame's measurement, and the state published.
    fn track(
        &mut self,
        frame: &CaptureFrame,
        m: Measurement,
        mut latency: Latency,
        t_start: Instant,
    ) -> Result<TrackState, TrackError> {
        let t1 = Instant::now();
        let t = frame.timestamp_s;
        if self.jumps(t, m.position) {
            self.codes = m.pre.codes;
            self.reacquire = true;
            return Ok(self.missed(frame, t, latency, t_start));
        }
        let centroid = m.pre.centroid;
        let (pos_innov, rot_innov) =
            self.update_filters(t, m.measured.as_ref(), m.position, || {
                frame.intrinsics.unproject(&centroid, 0.5)
            })?;
        self.misses = 0;
        let mut st = self.publish(frame, TrackStatus::Tracking, t);
        debug_assert_eq!(st.coefficients.len(), self.prop.manifest.layout.components);
        st.predicted = m.predicted;
        st.mask_pixels = u32::try_from(m.pre.object_pixels).unwrap_or(u32::MAX);
        st.in_view = !m.border;
        st.has_depth = m.has_depth;
        st.clutter_pixels = u32::try_from(m.clutter).unwrap_or(u32::MAX);
        st.position_innovation = pos_innov;
        st.rotation_innovation_deg = rot_innov;
        latency.filter_ms = ms(t1);
        latency.total_ms = ms(t_start);
        st.latency = latency;
        self.codes = m.pre.codes;
        Ok(st)
    }

    /// The network's shape coefficients and rotation for the crop `pre`: the normalisation the
    /// prop was trained with (as prop.json records it), ONNX Runtime, then the decoding in the
    /// frame of the viewing ray through the mask centroid.
    fn predict_pose(
        &mut self,
        frame: &CaptureFrame,
        pre: &vision::Preprocessed,
    ) -> Result<super::params::Decoded, TrackError> {
        let m = &self.prop.manifest;
        self.chw.clear();
        image_to_chw_with(
            &pre.image,
            m.input_size as usize,
            &m.image_mean,
            &m.image_std,
            &mut self.chw,
        )?;
        let out = self.predictor.predict(&self.chw, 1)?;
        let ray = ray_rotation(&frame.intrinsics, pre.centroid);
        m.layout.decode(&out, &ray).map_err(TrackError::Invalid)
    }

    /// A refused first measurement fitted again without what lies in front of it: the pixels
    /// in front of the prop at the fit's pose `d`, `p` are cleared from `codes`
    /// ([`Pipeline::clear_in_front`]) and the pose fitted again from it; its pose and centroid
    /// if the acquisition test confirms it. Without a state nothing tells a hand of the prop's
    /// colours from the prop, and one in the mask pulls the fit off even from the true pose.
    fn unoccluded(
        &mut self,
        frame: &CaptureFrame,
        codes: &mut [u8],
        d: &super::params::Decoded,
        p: &Vec3,
        t: f64,
    ) -> Result<Option<(super::params::Decoded, Vec3)>, TrackError> {
        let pose = crate::render::Pose {
            rotation: Quat::from_matrix(&d.rotation),
            translation: *p,
        };
        let (cleared, total) = self.clear_in_front(frame, codes, &pose, &d.weights)?;
        // A few pixels in front are the fit's error, not a hand: fitting again without them
        // is only another start, and another chance for clutter of the prop's colours to pass.
        if cleared == 0 || (cleared as f32) < MIN_OCCLUDER * total as f32 {
            return Ok(None);
        }
        let Some((d, p)) = self.depth_fit(frame, codes, Some(d), t, false)? else {
            return Ok(None);
        };
        Ok(self.confirms(frame, codes, &d, &p)?.then_some((d, p)))
    }

    /// A first measurement (no filter state), `first` (the fit of the network's prediction:
    /// rotation, shape and centroid), confirmed or found again: the acquisition test
    /// ([`Pipeline::confirms`]) on it; refused, on its fit without what lies in front of it
    /// ([`Pipeline::unoccluded`]); then, with `search` and the `network`'s prediction, the
    /// depth fit from all turns of a cube about the network's rotation, tested the same two
    /// ways. The network's flips come first because the sponge's and the box's shapes are
    /// nearly symmetric and only the colours (the test) tell their turns apart; the search is
    /// for the views the network gets a quarter turn wrong (a hand over the prop, the frame's
    /// border cutting it). `codes` is the mask: with the occluders cleared when the pose
    /// found needed it, unchanged when none is found.
    fn acquired(
        &mut self,
        frame: &CaptureFrame,
        codes: &mut Vec<u8>,
        first: (super::params::Decoded, Vec3),
        network: Option<super::params::Decoded>,
        search: bool,
        t: f64,
    ) -> Result<Option<(super::params::Decoded, Vec3)>, TrackError> {
        let mut kept = std::mem::take(&mut self.kept);
        kept.clone_from(codes);
        let mut found = self.confirmed(frame, codes, &kept, first, t)?;
        if let (None, true, Some(n)) = (&found, search, &network) {
            if let Some(m) = self.depth_fit(frame, codes, Some(n), t, true)? {
                found = self.confirmed(frame, codes, &kept, m, t)?;
            }
        }
        self.kept = kept;
        Ok(found)
    }

    /// The fit `m` if the acquisition test confirms it, else its fit without what lies in
    /// front of it if that is confirmed; `codes` is left as the confirmed pose needs it, or
    /// restored to `kept`.
    fn confirmed(
        &mut self,
        frame: &CaptureFrame,
        codes: &mut [u8],
        kept: &[u8],
        m: (super::params::Decoded, Vec3),
        t: f64,
    ) -> Result<Option<(super::params::Decoded, Vec3)>, TrackError> {
        if self.confirms(frame, codes, &m.0, &m.1)? {
            return Ok(Some(m));
        }
        let found = self.unoccluded(frame, codes, &m.0, &m.1, t)?;
        if found.is_none() {
            codes.copy_from_slice(kept);
        }
        Ok(found)
    }

    /// The depth fit ([`super::refine`]) of the masked depth pixels: its rotation, shape and
    /// centroid (camera frame, metres), or `None` without a fit, without depth or when no start
    /// fits. It starts from the filters' state (the temporally consistent start, few
    /// iterations; a doubtful state, one that explains the points poorly or whose outline
    /// leaves the mask, again with the warm budget) and, unless a state fit explains the
    /// points, from the network's `measured` pose: with the half turns when the state is
    /// doubtful; without a state, the pose alone, from the half turns or, with `search`, from
    /// all turns of a cube ([`DepthFit::fit_acquired_with`]). The prediction's fit must explain
    /// the points clearly better to win.
    fn depth_fit(
        &mut self,
        frame: &CaptureFrame,
        codes: &[u8],
        measured: Option<&super::params::Decoded>,
        t: f64,
        search: bool,
    ) -> Result<Option<(super::params::Decoded, Vec3)>, TrackError> {
        let (Some(fit), false) = (&self.fit, frame.depth.is_empty()) else {
            return Ok(None);
        };
        // The fit's inputs are the tracker's own (validated at load): its errors are ours.
        let err = |e: super::refine::RefineError| TrackError::Internal(e.to_string());
        fit.observe_into(
            &frame.depth,
            frame.depth_scale,
            codes,
            frame.width,
            frame.height,
            &frame.intrinsics,
            &mut self.fit_scratch,
            &mut self.observed,
        )
        .map_err(err)?;
        let obs = &self.observed;
        // The filters' prediction for this frame: rotation and shape.
        let start = self.filters.as_ref().map(|f| {
            let dt = (t - f.t).max(0.0) as f32;
            let r = f.rot.at(t).to_rotation_matrix().into_inner();
            let a: Vec<f32> = f.shape.iter().map(|k| k.x + k.v * dt).collect();
            (r, f.position_at(t), a)
        });
        let mut from_state = match &start {
            Some((r, p, a)) => fit
                .fit_tracked_with(&mut self.fit_scratch, obs, r, Some(p), a)
                .map_err(err)?,
            None => None,
        };
        let explains = |test: (f32, f32, f32)| {
            from_state
                .as_ref()
                .is_some_and(|(e, rep)| explains_points(e, rep, test))
        };
        // A state fit that explains the points to the depth noise needs no second start.
        let settled_test = (SETTLED_NOISE_FACTOR, 0.9, SETTLED_OUTSIDE);
        let settled = explains(settled_test);
        let doubtful = !explains((DOUBTFUL_NOISE_FACTOR, 0.7, DOUBTFUL_OUTSIDE));
        let fair = explains((FAIR_NOISE_FACTOR, FAIR_INLIERS, FAIR_OUTSIDE));
        // A doubtful state also gets the warm budget from the same start: its few tracking
        // iterations cannot follow a fast turn (an edge-on sponge), and the network's start
        // is often further off there (docs/results.md, the outline test).
        if let (true, Some((r, p, a))) = (doubtful, &start) {
            let longer = fit
                .fit_predicted_with(&mut self.fit_scratch, obs, (r, Some(p)), a, false)
                .map_err(err)?;
            from_state = match (from_state, longer) {
                (Some(s), Some(l)) => Some(if l.1.cost_m2 < s.1.cost_m2 { l } else { s }),
                (s, l) => s.or(l),
            };
        }
        // A doubtful state that the longer fit settled needs no start from the network.
        let resettled = doubtful
            && from_state
                .as_ref()
                .is_some_and(|(e, rep)| explains_points(e, rep, settled_test));
        // Beside a fair state the prediction is a second hypothesis (the warm budget); with a
        // doubtful state or none it gets the full budget and the half turns.
        let from_net = match (measured, settled || resettled) {
            (Some(d), false) => {
                let a = fit.start_shape(&d.coefficients);
                let s = &mut self.fit_scratch;
                if start.is_none() {
                    fit.fit_acquired_with(s, obs, &d.rotation, &a, search)
                } else if !doubtful {
                    fit.fit_predicted_with(s, obs, (&d.rotation, None), &a, false)
                } else {
                    fit.fit_observed_with(s, obs, &d.rotation, &a, true)
                }
                .map_err(err)?
            }
            _ => None,
        };
        Ok(prefer(from_state, from_net, fair).map(|(e, _)| {
            let weights = crate::blendshape::weights_of(&e.coefficients);
            let d = super::params::Decoded {
                coefficients: e.coefficients,
                weights,
                rotation: e.rotation,
            };
            (d, e.translation)
        }))
    }

    /// The position without a depth fit (the paper's Eq. 7): the robust depth of the mask
    /// (`surface`, metres) plus the prop's surface-to-centroid offset for the current rotation,
    /// along the ray through the mask centroid; without depth, the filters' depth; camera
    /// frame, metres.
    fn position_from_depth(
        &self,
        frame: &CaptureFrame,
        pre: &vision::Preprocessed,
        surface: Option<f32>,
        measured: Option<&super::params::Decoded>,
        t: f64,
    ) -> Option<Vec3> {
        // The centroid lies behind the visible surface by an offset that depends on the view.
        let rot_now = measured.map(|d| d.rotation).or_else(|| {
            self.filters
                .as_ref()
                .map(|f| f.rot.at(t).to_rotation_matrix().into_inner())
        });
        let dir = frame
            .intrinsics
            .unproject(&pre.centroid, 1.0)
            .try_normalize(1e-9)
            .unwrap_or_else(Vec3::z);
        let offset = match &rot_now {
            Some(r) => self.prop.centroid_offset(r, &dir) * dir.z,
            None => self.prop.manifest.centroid_offset_m,
        };
        let z = match (surface, &self.filters) {
            (Some(s), _) => Some(s + offset),
            (None, Some(f)) => Some(f.pos[2].x),
            (None, None) => None,
        };
        z.map(|z| frame.intrinsics.unproject(&pre.centroid, z))
    }

    /// Whether the measured position `p` at time `t` lies beyond the filters' gate
    /// ([`MAX_POSITION_INNOVATION`]): the fit jumped onto something else (a hand, clutter
    /// within the segmentation's gate), so the frame counts as a miss.
    fn jumps(&self, t: f64, p: Option<Vec3>) -> bool {
        let (Some(f), Some(p)) = (&self.filters, p) else {
            return false;
        };
        let dt = f.dt(t);
        let nis = (0..3)
            .map(|i| f.pos[i].innovation_after(dt, p[i]))
            .sum::<f32>()
            / 3.0;
        nis > MAX_POSITION_INNOVATION
    }

    /// Starts the filters at the first measurement (at `fallback` without a position) or
    /// predicts them to `t` and updates them with this frame's measurements; returns the
    /// normalised position innovation and the rotation innovation in degrees.
    fn update_filters(
        &mut self,
        t: f64,
        measured: Option<&super::params::Decoded>,
        pos_meas: Option<Vec3>,
        fallback: impl FnOnce() -> Vec3,
    ) -> Result<(f32, f32), TrackError> {
        let mut pos_innov = 0.0;
        let mut rot_innov = 0.0;
        match (&mut self.filters, measured) {
            (None, Some(d)) => {
                let p = pos_meas.unwrap_or_else(fallback);
                self.filters = Some(Filters {
                    pos: std::array::from_fn(|i| {
                        Kalman1::new(p[i], self.opt.position_q, self.opt.position_r)
                    }),
                    shape: d
                        .coefficients
                        .iter()
                        .map(|&a| Kalman1::new(a, self.opt.shape_q, self.opt.shape_r))
                        .collect(),
                    rot: RotationFilter::new(
                        Quat::from_matrix(&d.rotation),
                        t,
                        self.opt.rotation_alpha,
                    ),
                    t,
                });
            }
            (Some(f), _) => {
                let dt = (t - f.t) as f32;
                for k in f.pos.iter_mut().chain(f.shape.iter_mut()) {
                    k.predict(dt);
                }
                if let Some(p) = pos_meas {
                    pos_innov = (0..3).map(|i| f.pos[i].update(p[i])).sum::<f32>() / 3.0;
                }
                if let Some(d) = measured {
                    for (k, &a) in f.shape.iter_mut().zip(&d.coefficients) {
                        k.update(a);
                    }
                    rot_innov = f.rot.update(Quat::from_matrix(&d.rotation), t);
                }
                f.t = t;
            }
            (None, None) => return Err(TrackError::Internal("no filter and no prediction".into())),
        }
        Ok((pos_innov, rot_innov))
    }

    /// Refuses a frame older than the last one (a source whose clock ran back: every
    /// filter and extrapolation assumes time moves forward) and drops the state after a gap of
    /// over [`MAX_GAP_S`] (a stall, a paused stream: the filters' prediction that far ahead is
    /// not a pose; the prop is acquired afresh).
    fn check_time(&mut self, frame: &CaptureFrame) -> Result<(), TrackError> {
        let t = frame.timestamp_s;
        if let Some(last) = self.last_t {
            if t < last {
                return Err(TrackError::Capture(crate::capture::CaptureError::Invalid(
                    format!(
                        "frame {} at {t} s comes after a frame at {last} s: the source's timestamps must not go back",
                        frame.number
                    ),
                )));
            }
        }
        self.last_t = Some(t);
        if self.filters.as_ref().is_some_and(|f| t - f.t > MAX_GAP_S) {
            self.filters = None;
            self.misses = u32::MAX;
        }
        Ok(())
    }

    /// The frame's colour classes ([`vision::classify_in`]) into the tracker's codes, only in
    /// the window that the prior's gate can reach (pixels outside cannot be chosen), which
    /// becomes the frame's window.
    fn classify_frame(
        &mut self,
        frame: &CaptureFrame,
        prior: Option<&Prior>,
    ) -> Result<(), TrackError> {
        self.window = prior.map_or(full_window(frame.width, frame.height), |p| {
            p.window(&frame.intrinsics)
        });
        // The light changes slowly: estimated every few frames while tracked, on every frame
        // while acquiring; while tracked after an acquisition under a locus light, that light.
        if prior.is_none() {
            self.held_light = None;
        }
        if let Some(light) = self.held_light {
            self.balance = light;
        } else if self.opt.white_balance && (prior.is_none() || self.processed % BALANCE_EVERY == 1)
        {
            // Too few greys to vote is no evidence of a white light: the last estimate stays
            // (room 3006: 60 frames of a 4,470 K room left uncorrected lost Spot's white).
            if let Some(b) = vision::Balance::estimate(&frame.rgb) {
                self.balance = b;
            }
        }
        if !self.balance.is_identity() {
            self.balance.apply_in(
                &frame.rgb,
                (frame.width, frame.height, self.window),
                &mut self.balanced,
            );
        }
        vision::classify_in(
            balanced_rgb(&self.balance, &self.balanced, frame),
            (frame.width, frame.height, self.window),
            &self.prop.classifier,
            &mut self.codes,
        )?;
        Ok(())
    }

    /// Clears from the codes what the palettes of `rivals` (the other props on a shared camera)
    /// explain better ([`crate::vision::segment::drop_rivals`]), over the frame's window as
    /// classified and white-balanced. Returns the pixels cleared.
    fn drop_rivals(&mut self, frame: &CaptureFrame, rivals: &[Arc<Prop>]) -> usize {
        if rivals.is_empty() || frame.depth.is_empty() {
            return 0;
        }
        let (w, h) = (frame.width as usize, frame.height as usize);
        self.rival.clear();
        self.rival.resize(w * h, 0);
        let rgb = balanced_rgb(&self.balance, &self.balanced, frame);
        for r in window_rows(self.window, w, h) {
            let px = &rgb[3 * r.start..3 * r.end];
            for (k, p) in self.rival[r].iter_mut().zip(px.chunks_exact(3)) {
                let p = [p[0], p[1], p[2]];
                *k = u8::from(rivals.iter().any(|q| q.classifier.code(p) != 0));
            }
        }
        crate::vision::segment::drop_rivals(
            &mut self.codes,
            &self.rival,
            &frame.depth,
            frame.depth_scale,
            &frame.intrinsics,
            self.window,
            &mut self.seg_scratch,
        )
    }

    /// The classified codes narrowed to the prop by depth ([`crate::vision::segment`], with
    /// the filters' prediction as the prior, the components within `exclude`'s gates left out
    /// without one), the occluders dropped, flattened and cropped; `None` when too few pixels
    /// are left. Also returns what the segmentation found.
    fn segment_frame(
        &mut self,
        frame: &CaptureFrame,
        scope: Scope<'_>,
    ) -> Result<(Option<vision::Preprocessed>, Segmented), TrackError> {
        let prop = Arc::clone(&self.prop);
        let m = &prop.manifest;
        let mut codes = std::mem::take(&mut self.codes);
        let seg = segment_excluding(
            &mut codes,
            &frame.depth,
            frame.depth_scale,
            &frame.intrinsics,
            scope.extent,
            scope.prior,
            scope.exclude,
            scope.near,
            &mut self.seg_scratch,
        );
        let peeled = if scope.peel {
            peel_front(
                &mut codes,
                &frame.depth,
                frame.depth_scale,
                (frame.width as usize, frame.height as usize, self.window),
                &mut self.seg_scratch,
            )
        } else {
            0
        };
        let hidden = self.drop_occluders(frame, &mut codes)?;
        let kept = seg.pixels.saturating_sub(hidden + peeled);
        if (scope.peel && peeled == 0) || kept < self.opt.min_mask_pixels {
            self.codes = codes;
            return Ok((None, seg));
        }
        match vision::crop_codes_in(
            balanced_rgb(&self.balance, &self.balanced, frame),
            (frame.width, frame.height, self.window),
            codes,
            &self.prop.classifier,
            m.crop,
            m.paint,
            m.input_size,
        ) {
            Ok(p) => Ok((Some(p), seg)),
            Err(VisionError::NotFound) => Ok((None, seg)),
            Err(e) => Err(e.into()),
        }
    }

    /// Clears the codes of pixels in front of the prop: with a filter state, the prop is
    /// rendered at the state's prediction for this frame and the pixels in front of it cleared
    /// ([`Pipeline::clear_in_front`]). Returns the pixels cleared.
    fn drop_occluders(
        &mut self,
        frame: &CaptureFrame,
        codes: &mut [u8],
    ) -> Result<usize, TrackError> {
        let Some(f) = &self.filters else {
            return Ok(0);
        };
        let t = frame.timestamp_s;
        let dt = f.dt(t);
        let pose = crate::render::Pose {
            rotation: f.rot.at(t),
            translation: f.position_at(t),
        };
        let a: Vec<f32> = f
            .shape
            .iter()
            .map(|k| (k.x + k.v * dt).clamp(-2.0, 2.0))
            .collect();
        let weights = crate::blendshape::weights_of(&a);
        Ok(self.clear_in_front(frame, codes, &pose, &weights)?.0)
    }

    /// Clears the codes of the prop-coloured pixels in front of the prop rendered at `pose`
    /// with blend `weights`: every one whose depth is over [`OCCLUDER_MARGIN_M`] nearer than
    /// the rendered surface (or, beside it, than its nearest point) is taken for something
    /// between the camera and the prop (a finger, whose colour the JPEG stream mixes with the
    /// prop's; a palm of a prop-like colour) and left out of the mask and the fit. Clears
    /// nothing without depth, or when over [`MAX_OCCLUDED`] of the mask would go and what
    /// stays is under [`MIN_KEPT`] of the rendered prop (the pose is off, not the prop
    /// hidden). Only the frame's window is looked at. Returns the pixels cleared (or that
    /// would have been) and the mask's pixels.
    fn clear_in_front(
        &mut self,
        frame: &CaptureFrame,
        codes: &mut [u8],
        pose: &crate::render::Pose,
        weights: &[f32],
    ) -> Result<(usize, usize), TrackError> {
        if frame.depth.is_empty() || !self.render_check(frame, pose, weights, false)? {
            return Ok((0, 0));
        }
        let model = &self.check;
        // The check renders millimetres; the frame's depth is in units of `depth_scale`.
        let scale = frame.depth_scale;
        let margin = metres_to_units(OCCLUDER_MARGIN_M, scale);
        // Beside the rendered prop, in front of its nearest point: a palm holding it.
        let nearest = model
            .frame
            .mask
            .iter()
            .zip(&model.frame.depth)
            .filter(|(&m, _)| m != 0)
            .map(|(_, &md)| mm_to_units(md, scale))
            .min()
            .unwrap_or(0);
        let w = frame.width as usize;
        let in_front = |i: usize, d: u16| {
            let d = i64::from(d);
            d != 0
                && match model.depth_at(i % w, i / w) {
                    Some(md) => mm_to_units(md, scale) - d > margin,
                    None => nearest - d > margin,
                }
        };
        let (mut cleared, mut total) = (0usize, 0usize);
        let rows = || window_rows(self.window, w, frame.height as usize);
        for r in rows() {
            for (i, (&k, &d)) in r.clone().zip(codes[r.clone()].iter().zip(&frame.depth[r])) {
                if k != 0 {
                    total += 1;
                    cleared += usize::from(in_front(i, d));
                }
            }
        }
        // More than hands hide, with too little left for the prop, means the pose is off (the
        // prop is in front of where the state puts it): clearing then would take the prop away
        // from its own fit. A prop mostly out of view under a hand keeps what is left of it.
        let kept = total - cleared;
        let rendered = model.frame.mask.iter().filter(|&&m| m != 0).count();
        if cleared as f32 > MAX_OCCLUDED * total as f32
            && (kept as f32) < MIN_KEPT * rendered as f32
        {
            return Ok((0, total));
        }
        for r in rows() {
            for (i, (k, &d)) in r
                .clone()
                .zip(codes[r.clone()].iter_mut().zip(&frame.depth[r]))
            {
                if *k != 0 && in_front(i, d) {
                    *k = 0;
                }
            }
        }
        Ok((cleared, total))
    }

    /// Renders the prop at `pose` with blend `weights` into the check (only the window of the
    /// image it covers), reusing its buffers, its colour too with `colour` (else the check's
    /// `rgb` is empty); `false` when none of it is in view.
    fn render_check(
        &mut self,
        frame: &CaptureFrame,
        pose: &crate::render::Pose,
        weights: &[f32],
        colour: bool,
    ) -> Result<bool, TrackError> {
        let err = |e: crate::render::RenderError| {
            TrackError::Internal(format!("re-rendering the prop: {e}"))
        };
        let ch = &mut self.check;
        crate::render::deform_into(&self.prop.mesh, weights, &mut ch.positions).map_err(err)?;
        let Some(win) = crate::render::covered_window(&ch.positions, pose, &frame.intrinsics, 1)
        else {
            ch.window = [0; 4];
            return Ok(false);
        };
        ch.window = win;
        let camera = frame.intrinsics.window(win[0], win[1], win[2], win[3]);
        let (mesh, positions) = (&self.prop.mesh, Some(ch.positions.as_slice()));
        if colour {
            let opt = crate::render::RenderOptions::default();
            crate::render::render_into(
                mesh,
                positions,
                pose,
                &camera,
                &opt,
                &mut ch.frame,
                &mut ch.zbuf,
            )
        } else {
            crate::render::render_depth_into(
                mesh,
                positions,
                pose,
                &camera,
                &mut ch.frame,
                &mut ch.zbuf,
            )
        }
        .map_err(err)?;
        Ok(true)
    }

    /// The state of a frame where the prop was not found: coasting on the filters until
    /// `lost_after` misses, then lost (the filters are dropped, so the next find starts afresh).
    fn missed(
        &mut self,
        frame: &CaptureFrame,
        t: f64,
        latency: Latency,
        t_start: Instant,
    ) -> TrackState {
        self.misses = self.misses.saturating_add(1);
        let lost = self.misses >= self.opt.lost_after || self.filters.is_none();
        if lost {
            self.filters = None;
            self.reacquire = false;
        }
        let status = if lost {
            TrackStatus::Lost
        } else {
            TrackStatus::Coasting
        };
        let mut st = self.publish(frame, status, t);
        st.latency = Latency {
            total_ms: ms(t_start),
            ..latency
        };
        st
    }

    /// Whether a first measurement (no filter state yet) is the prop: the prop re-rendered at
    /// the measured rotation, shape and position must overlap the mask by
    /// [`TrackerOptions::acquire_iou`] (intersection over union of the pixels of the same
    /// colour class; model pixels behind a nearer depth, a hand, are left out), as the frame
    /// was balanced or under one of the locus lights ([`overlap_under_lights`]), and the mask
    /// must not go on beside it at its depth for more than [`MAX_EXCESS`] of its pixels (a
    /// panel of the prop's colours, which a fit covers with one face: [`excess`]).
    fn confirms(
        &mut self,
        frame: &CaptureFrame,
        codes: &[u8],
        d: &super::params::Decoded,
        position: &Vec3,
    ) -> Result<bool, TrackError> {
        if self.opt.acquire_iou <= 0.0 || frame.depth.is_empty() {
            return Ok(true);
        }
        let pose = crate::render::Pose {
            rotation: Quat::from_matrix(&d.rotation),
            translation: *position,
        };
        if !self.render_check(frame, &pose, &d.weights, true)? {
            return Ok(false);
        }
        let seen = Sight {
            codes,
            rgb: &frame.rgb,
            depth: &frame.depth,
            scale: frame.depth_scale,
            width: frame.width as usize,
        };
        let classifier = &self.prop.classifier;
        let mut iou = overlap(&self.check, &seen, classifier);
        let mut light = None;
        if iou < self.opt.acquire_iou {
            let (lit, best) = overlap_under_lights(&self.check, &seen, classifier, &self.lights);
            if iou < HOLD_LIGHT_BELOW * self.opt.acquire_iou {
                light = best;
            }
            iou = iou.max(lit);
        }
        if iou < self.opt.acquire_iou {
            return Ok(false);
        }
        let beside = excess(&self.check, &seen);
        let confirmed = beside <= MAX_EXCESS;
        if confirmed {
            self.held_light = light;
        }
        Ok(confirmed)
    }

    fn publish(&self, frame: &CaptureFrame, status: TrackStatus, t: f64) -> TrackState {
        let c = self.prop.manifest.layout.components;
        let mut st = TrackState {
            frame: frame.number,
            timestamp_s: frame.timestamp_s,
            status,
            valid: false,
            position: [0.0; 3],
            rotation: [0.0, 0.0, 0.0, 1.0],
            coefficients: vec![0.0; c],
            weights: vec![0.0; 2 * c],
            predicted: false,
            mask_pixels: 0,
            in_view: false,
            has_depth: false,
            clutter_pixels: 0,
            position_innovation: 0.0,
            rotation_innovation_deg: 0.0,
            latency: Latency::default(),
            dropped: 0,
            processed: self.processed,
            age_s: 0.0,
            velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
        };
        if let (Some(f), false) = (&self.filters, status == TrackStatus::Lost) {
            // Coasting frames extrapolate to this frame's time without changing the filters.
            let dt = f.dt(t);
            st.valid = status == TrackStatus::Tracking;
            st.position = f.position_at(t).into();
            st.velocity = f.velocity().into();
            st.angular_velocity = f.rot.angular_velocity().into();
            let q = f.rot.at(t);
            st.rotation = to_quaternion(&q.to_rotation_matrix().into_inner());
            for (k, s) in f.shape.iter().enumerate() {
                let a = (s.x + s.v * dt).clamp(-3.0, 3.0);
                st.coefficients[k] = a;
                let (p, mi) = crate::blendshape::pair_weights(f64::from(a));
                st.weights[2 * k] = p as f32;
                st.weights[2 * k + 1] = mi as f32;
            }
        }
        st
    }
}

/// The fit from the filters' state is settled (the prediction's fit is skipped) when its RMS
/// residual is within this factor of the D435's depth noise at its distance and nine tenths of
/// the points pair.
const SETTLED_NOISE_FACTOR: f32 = 2.0;

/// Prop-coloured pixels this much nearer than the prop rendered at the filters' prediction are
/// an occluder's, metres: the prediction's error plus three s.d. of depth noise.
const OCCLUDER_MARGIN_M: f32 = 0.01;

/// Most ONNX Runtime threads a tracker may ask for (the count reaches ONNX Runtime as a C int;
/// no machine a tracker runs on has more cores).
pub const MAX_THREADS: usize = 1024;

/// The longest gap between frames (seconds) over which the filters' state is carried and
/// extrapolated; after a longer one the prop is acquired afresh.
const MAX_GAP_S: f64 = 0.5;

/// Most of a first measurement's mask that may lie beside the prop at its fit, at its depth,
/// as a share of the prop's rendered pixels ([`excess`]). Measured on room sequences (demo
/// sponge seeds 7-1304 and 2001-2004, Spot's 7-505 and 2001-2008, the search at 12
/// iterations): the 40 acquisitions of the prop itself 0.00-0.10; a panel of the test
/// sponge's colours 0.7 m behind it (room 8, frame 85, after the prop came back into view),
/// which the fit covered with one face at an overlap of 0.58, 0.42.
const MAX_EXCESS: f32 = 0.25;

/// An acquisition that a locus light passed keeps that light while the prop is tracked
/// (`Pipeline::held_light`) only when under the frame's own balance the overlap was below
/// this share of [`TrackerOptions::acquire_iou`]: the frame's estimate was then wrong (Spot,
/// room 3006: 0.09 under the frame's 3,450 K for a 4,470 K light, 0.54 under the best light;
/// held, the 56 frames tracked over 10 deg off after the acquisition were gone), while an
/// overlap just short of the test is a right estimate that a held light makes worse (the
/// demo sponge, room 2002: 0.49 under the frame's 3,500 K for 3,580 K, 0.54 under the light;
/// held, 39 frames went over 10 deg off instead of 1).
const HOLD_LIGHT_BELOW: f32 = 0.5;

/// Lights tried by the acquisition test ([`overlap_under_lights`]): 2,500-10,000 K every
/// [`LIGHT_STEP_K`].
const MAX_LIGHTS: usize = 16;

/// Step between the acquisition test's lights, kelvin: a step turns a grey's colour by
/// 1-7 deg (4 deg at 5,000 K), so the nearest light is within 3.5 deg of the room's, well
/// inside the classes' 22 deg tolerance (Spot's nearest two classes, white and orange, are
/// 16 deg apart). Spot's right poses in rooms 2003 and 2008 met best at 5,500 and 5,750 K in
/// steps of 250 K.
const LIGHT_STEP_K: f32 = 500.0;

/// How far beyond the prop's rendered depths a mask pixel still counts as at its depth
/// ([`excess`]), metres: the D435's noise at 1.5 m is 5.5 mm s.d.
const EXCESS_DEPTH_MARGIN_M: f32 = 0.01;

/// Least share of the prop's mean projected area that a mask must show for the acquisition
/// search (`Pipeline::searched`): a small patch of one of the prop's colours has too little
/// shape to tell an edge-on prop from a panel, and a search free to turn the prop any way is
/// the likeliest to find a view that matches one. The views the search is for show more: the
/// demo sponge under a hand in room 1102, 0.61, and cut by the frame's border in room 404,
/// 0.48. (A guard: its effect has not been measured apart from the search's.)
pub const SEARCH_MIN_AREA: f32 = 0.35;

/// Frames between the white balance's estimates while the prop is tracked (every frame while
/// it is acquired): the room's light drifts over seconds.
const BALANCE_EVERY: u64 = 4;

/// Largest share of the mask the occlusion test clears (hands hide 10-40% of a held prop)
/// unless what it leaves is at least [`MIN_KEPT`] of the rendered prop.
const MAX_OCCLUDED: f32 = 0.45;

/// Least share of a refused first measurement's mask that must lie in front of its fit for
/// the acquisition to fit it again without them ([`Pipeline::unoccluded`]): hands cover
/// 10-40% of a held prop (Spot under a hand, room 23: 23-32%), a fit a little off leaves a
/// few pixels in front (a red panel of the test sponge's colour, room 8: 5 of 3,645, which
/// the refit then matched at an overlap of 0.58).
const MIN_OCCLUDER: f32 = 0.05;

/// Share of the rendered prop's pixels that the pixels left by the occlusion test must reach
/// when it clears over [`MAX_OCCLUDED`] of the mask: the prop cut by the frame's border under
/// a hand's fingers (Spot, room 7, frame 247: 17,000 px of it beside 14,000 px of fingers).
const MIN_KEPT: f32 = 0.5;

/// Most motion of the prop between the filters' last update and this frame that widens the
/// segmentation's gate, metres: larger steps are not followed (the prop leaving the view
/// must not hand the gate to the clutter behind).
const MAX_GATE_MOTION_M: f32 = 0.05;

/// A state fit is fair when this fraction of the points pair...
const FAIR_INLIERS: f32 = 0.75;
/// ...and its RMS residual is within this factor of the D435's depth noise.
const FAIR_NOISE_FACTOR: f32 = 4.0;
/// A fair state fit is kept against a start whose fit turns more than this, degrees.
const MAX_JUMP_DEG: f32 = 30.0;
/// The state is doubtful (the prediction's fit tries the half turns) unless its fit's RMS
/// residual is within this factor of the depth noise with seven tenths of the points paired...
const DOUBTFUL_NOISE_FACTOR: f32 = 3.0;
/// ...and at most this share of its silhouette's tested points out of the mask over free space.
/// A pose that slid to a wrong face can explain the visible points to the noise (an edge-on
/// sponge half under a hand) while its outline sticks out: on room seed 7 (the sequence these
/// three limits were read from) the tracked frames within 20 deg had a median share of 0.011
/// (p99 0.22, largest 0.29), the slid ones 0.29-0.42 (median 0.36).
const DOUBTFUL_OUTSIDE: f32 = 0.25;
/// The share of silhouette points outside the mask a settled state fit may have.
const SETTLED_OUTSIDE: f32 = 0.15;
/// The share of silhouette points outside the mask a fair state fit may have.
const FAIR_OUTSIDE: f32 = 0.2;

/// The fit from the network's prediction replaces the one from the filters' state when its
/// cost is below this fraction of it.
const STATE_MARGIN: f32 = 0.8;

/// The position gate of a tracked prop: a measurement whose normalised innovation squared
/// (mean over the three axes, [`Kalman1::innovation_after`]) exceeds this is not taken; the
/// frame counts as a miss, and the next frames are acquisitions (the full acquisition test),
/// coasting on the state until one is found. A chi-square of one degree of freedom exceeds
/// 10 with probability 0.0016. Over the 7,100 valid frames of the demo sponge's 16 and Spot's
/// 8 room sequences, the 60 above it were all over 10 mm or 10 deg off (jumps onto a hand or
/// clutter); of the 27 between 5 and 10, 21 were.
pub const MAX_POSITION_INNOVATION: f32 = 10.0;

/// Candidates measured per frame while acquiring (no filter state): the segmentation's
/// largest plausible one; when the acquisition test refuses it, the largest of those more
/// than the prop's diameter nearer the camera; then the largest within the prop's diameter of
/// the refused one ([`BESIDE_CANDIDATE`]). The prop is held in front of the room, so a
/// refused panel of its colours must not hide a prop before it (room 1102: a panel of 8,500 px
/// at 0.93 m, the sponge at 0.5 m in three pieces of 7,100 px in all); one from anywhere else
/// is no likelier the prop (a second candidate from anywhere took a 775 px patch at 1.34 m
/// for the prop while it was out of view, and a panel at 1.41 m for the whole of room 23). Each costs a copy of the frame's classes, a segmentation, the network and
/// a fit, on refused frames only.
const CANDIDATES_PER_FRAME: usize = 4;

/// The candidate ([`CANDIDATES_PER_FRAME`]) that, when the first was refused, is the first
/// again with the depth layers in front of its largest peeled off
/// ([`crate::vision::segment::peel_front`]): fingers of the prop's colours over it that
/// joined its depth component (Spot in room 3005). Skipped when there is nothing to peel.
const PEEL_CANDIDATE: usize = 3;

/// The candidate ([`CANDIDATES_PER_FRAME`]) that, when the first was refused, is the largest
/// plausible component within the prop's diameter of the first's largest one, that one left
/// out: a hand of the prop's colours held in front of it is larger than the prop it hides
/// (Spot in room 7: half of a 52,000 px first candidate was a palm at 0.37 m, the rest Spot
/// behind it at 0.41-0.47 m, taken as the palm's piece; refused for 120 frames).
const BESIDE_CANDIDATE: usize = 2;

/// Where `Pipeline::measure` looks: the segmentation's prior (the filters' prediction), the
/// gates of the other props tracked on the camera, the gate a candidate must lie within (the
/// third's) and the prop's extent with the range of this candidate.
#[derive(Clone, Copy)]
struct Scope<'a> {
    prior: Option<&'a Prior>,
    exclude: &'a [Prior],
    near: Option<&'a Prior>,
    extent: &'a PropExtent,
    /// The mask's layers in front of its largest cleared ([`PEEL_CANDIDATE`]).
    peel: bool,
}

/// What `Pipeline::measure` made of a frame.
enum Outcome {
    /// The prop, measured.
    Found(Box<Measurement>),
    /// A candidate that the acquisition test refused, at `centroid`, its largest component at
    /// `best` (camera frame, metres).
    Refused { centroid: Vec3, best: Option<Vec3> },
    /// Nothing of the prop's colours and size.
    NotFound,
}

/// A found frame's measurement.
struct Measurement {
    pre: vision::Preprocessed,
    /// Prop-coloured pixels the segmentation dropped.
    clutter: usize,
    /// The mask touches the frame's border.
    border: bool,
    has_depth: bool,
    /// The network ran on this frame.
    predicted: bool,
    measured: Option<super::params::Decoded>,
    /// Centroid, camera frame, metres.
    position: Option<Vec3>,
}

/// The frame's pixels as classified and cropped: white-balanced (`balanced`, within the
/// window) or, when the `balance` changes nothing, the frame's own (no copy made).
fn balanced_rgb<'a>(
    balance: &vision::Balance,
    balanced: &'a [u8],
    frame: &'a CaptureFrame,
) -> &'a [u8] {
    if balance.is_identity() {
        &frame.rgb
    } else {
        balanced
    }
}

/// Whether a mask's pixels touch the border of a `w x h` frame (the prop partly out of view).
fn touches_border(codes: &[u8], w: usize, h: usize) -> bool {
    (0..w).any(|x| codes[x] != 0 || codes[(h - 1) * w + x] != 0)
        || (0..h).any(|y| codes[y * w] != 0 || codes[y * w + w - 1] != 0)
}

/// Whether a fit explains its points: at least `share` of them inliers, an RMS within
/// `factor` times the D435's depth noise at the fit's depth, and at most `outside` of its
/// silhouette's tested points sticking out of the mask into free space.
fn explains_points(
    e: &super::refine::Estimate,
    rep: &super::refine::RefineReport,
    (factor, share, outside): (f32, f32, f32),
) -> bool {
    let z = e.translation.z.max(0.1);
    let noise_m = 0.001 * crate::camera::depth_sigma_mm(z);
    rep.points > 0
        && rep.inliers as f32 >= share * rep.points as f32
        && rep.rms_m <= factor * noise_m
        && rep.outside <= outside
}

type Fitted = (super::refine::Estimate, super::refine::RefineReport);

/// The state's fit or the prediction's: the prediction's wins when its cost is clearly lower
/// ([`STATE_MARGIN`]), unless the state's fit is `fair` and the prediction's jumps more than
/// [`MAX_JUMP_DEG`] from it (at camera rate a held prop turns a few degrees a frame, and an
/// occluded or edge-on view can let a wrong pose explain the points about as well).
fn prefer(from_state: Option<Fitted>, from_net: Option<Fitted>, fair: bool) -> Option<Fitted> {
    match (from_state, from_net) {
        (Some(s), Some(n)) => {
            let jump = super::params::geodesic_deg(&n.0.rotation, &s.0.rotation);
            let keep_state = fair && jump > MAX_JUMP_DEG;
            Some(if n.1.cost_m2 < STATE_MARGIN * s.1.cost_m2 && !keep_state {
                n
            } else {
                s
            })
        }
        (s, n) => s.or(n),
    }
}

/// The mask's pixels outside the prop rendered in `model` whose depth lies within the rendered
/// depths (nearest to farthest, widened by [`EXCESS_DEPTH_MARGIN_M`]), as a share of the
/// rendered pixels. A held prop has background behind its outline and hands in front of it,
/// so little of its mask lies beside it at its own depth; a panel of its colours larger than
/// the prop, covered by one of its faces, leaves the rest of the panel there. 0 when nothing
/// is rendered (the check's depth is in millimetres, `seen`'s in its own units).
fn excess(model: &Check, seen: &Sight<'_>) -> f32 {
    let (codes, depth, scale, width) = (seen.codes, seen.depth, seen.scale, seen.width);
    let [x0, y0, ww, wh] = model.window.map(|v| v as usize);
    let rendered = model.frame.mask.iter().zip(&model.frame.depth);
    let (mut near, mut far, mut count) = (u16::MAX, 0u16, 0usize);
    for (_, &md) in rendered.filter(|(&m, _)| m != 0) {
        near = near.min(md);
        far = far.max(md);
        count += 1;
    }
    if count == 0 || width == 0 {
        return 0.0;
    }
    let margin = metres_to_units(EXCESS_DEPTH_MARGIN_M, scale);
    let span = mm_to_units(near, scale) - margin..=mm_to_units(far, scale) + margin;
    let covered = |x: usize, y: usize| {
        let (wx, wy) = (x.wrapping_sub(x0), y.wrapping_sub(y0));
        wx < ww && wy < wh && model.frame.mask.get(wy * ww + wx).is_some_and(|&m| m != 0)
    };
    let beside = codes
        .iter()
        .zip(depth)
        .enumerate()
        .filter(|&(i, (&k, &d))| {
            k != 0 && span.contains(&i64::from(d)) && !covered(i % width, i / width)
        })
        .count();
    beside as f32 / count as f32
}

/// A rendered depth (millimetres) in a frame's depth units of `scale` metres.
fn mm_to_units(mm: u16, scale: f32) -> i64 {
    metres_to_units(0.001 * f32::from(mm), scale)
}

/// A length (metres) in a frame's depth units of `scale` metres, rounded.
fn metres_to_units(m: f32, scale: f32) -> i64 {
    (f64::from(m) / f64::from(scale.max(1e-6))).round() as i64
}

/// What the camera saw of a frame, for the acquisition test: the mask's class `codes` (0: not
/// the mask), the raw RGB8, the depth (units of `scale` metres), `width` pixels a row.
struct Sight<'a> {
    codes: &'a [u8],
    rgb: &'a [u8],
    depth: &'a [u16],
    scale: f32,
    width: usize,
}

/// The rendered pixels of `model` that count in an overlap with `seen`, as
/// `(window pixel, image pixel, observed code)`: all but those behind a nearer depth that the
/// mask does not take (a hand).
fn counted<'a>(
    model: &'a Check,
    seen: &'a Sight<'_>,
) -> impl Iterator<Item = (usize, usize, u8)> + 'a {
    let near_units = metres_to_units(0.015, seen.scale);
    let [x0, y0, ww, _] = model.window.map(|v| v as usize);
    let rendered = model.frame.mask.iter().zip(&model.frame.depth).enumerate();
    rendered.filter_map(move |(j, (&m, &md))| {
        if m == 0 || ww == 0 {
            return None;
        }
        let i = (y0 + j / ww) * seen.width + x0 + j % ww;
        let k = seen.codes.get(i).copied().unwrap_or(0);
        let d = seen.depth.get(i).copied().unwrap_or(0);
        let hidden = d != 0 && mm_to_units(md, seen.scale) - i64::from(d) > near_units;
        (!(hidden && k == 0)).then_some((j, i, k))
    })
}

/// The class code of the prop rendered at window pixel `j` of `model` (0 for a check rendered
/// without colour, the occluder test's: nothing matches it).
fn rendered_code(model: &Check, classifier: &crate::vision::Classifier, j: usize) -> u8 {
    model
        .frame
        .rgb
        .get(3 * j..3 * j + 3)
        .map_or(0, |p| classifier.code([p[0], p[1], p[2]]))
}

/// Intersection over union of two pixel sets, 0 when both are empty.
fn iou_of(inter: usize, model_px: usize, observed: usize) -> f32 {
    let union = model_px + observed - inter.min(model_px + observed);
    if union == 0 {
        0.0
    } else {
        inter as f32 / union as f32
    }
}

/// Intersection over union of the re-rendered prop `model` (its mask, depth and colours) and
/// the mask's class codes in `seen`: a pixel counts for the intersection when both are the
/// prop and of the same class (a thing of one of the prop's colours does not pass for the
/// prop); model pixels where the observed depth is over 15 mm nearer (something in front: a
/// hand) and that the mask does not take are left out of the union ([`counted`]).
fn overlap(model: &Check, seen: &Sight<'_>, classifier: &crate::vision::Classifier) -> f32 {
    let observed = seen.codes.iter().filter(|&&k| k != 0).count();
    let (mut inter, mut model_px) = (0usize, 0usize);
    for (j, _, k) in counted(model, seen) {
        model_px += 1;
        if k != 0 && rendered_code(model, classifier, j) == k {
            inter += 1;
        }
    }
    iou_of(inter, model_px, observed)
}

/// The best [`overlap`] of the prop rendered in `model` with the mask of `seen` when the mask's
/// pixels are classified again from the raw colours under each of `lights` (at most
/// [`MAX_LIGHTS`]), as they are and with the exposure the prop is seen at ([`exposure_of`]),
/// and the correction that gave it (`None` with no lights). The frame's own balance is a vote
/// of the whole frame's greys, and a room can mislead it: room 2008 (Spot, a 5,060 K light)
/// has too few greys for any correction, so most of Spot's white is seen orange; in room 2003
/// (5,900 K) it finds 4,200 K. Spot's white, grey and black differ in brightness only, so an
/// exposure the rendering does not share turns one into the next (room 3005 at the true pose:
/// 6,100 of 9,900 white pixels seen grey). The prop at a right pose is a target of known
/// colours that one light makes meet; a wrong pose mixes mismatches no single light undoes
/// (room sequences of the demo sponge and Spot, seeds 7-1304 and 2001-2008: the best light gave
/// no wrong pose over 0.45).
fn overlap_under_lights(
    model: &Check,
    seen: &Sight<'_>,
    classifier: &crate::vision::Classifier,
    lights: &[crate::vision::Balance],
) -> (f32, Option<vision::Balance>) {
    let lights = &lights[..lights.len().min(MAX_LIGHTS)];
    if lights.is_empty() {
        return (0.0, None);
    }
    let gain = exposure_of(model, seen);
    // An exposure within 5% of the rendering's adds nothing but hypotheses.
    let tried = if gain.ln().abs() < 0.05 {
        0
    } else {
        lights.len()
    };
    let exposed: [Option<vision::Balance>; MAX_LIGHTS] =
        std::array::from_fn(|i| lights.get(i).filter(|_| i < tried).map(|l| l.exposed(gain)));
    let hypotheses = || lights.iter().chain(exposed.iter().flatten());
    let observed = seen.codes.iter().filter(|&&k| k != 0).count();
    let mut inter = [0usize; 2 * MAX_LIGHTS];
    let mut model_px = 0usize;
    for (j, i, k) in counted(model, seen) {
        model_px += 1;
        let Some(raw) = seen.rgb.get(3 * i..3 * i + 3) else {
            continue;
        };
        let r = rendered_code(model, classifier, j);
        if k == 0 || r == 0 {
            continue;
        }
        for (light, n) in hypotheses().zip(inter.iter_mut()) {
            if classifier.code(light.pixel([raw[0], raw[1], raw[2]])) == r {
                *n += 1;
            }
        }
    }
    let best = (0..lights.len() + tried).max_by_key(|&i| inter[i]);
    let n = best.map_or(0, |i| inter[i]);
    (
        iou_of(n, model_px, observed),
        best.and_then(|i| hypotheses().nth(i)).copied(),
    )
}

/// Bins of [`exposure_of`]'s histogram of log luma ratios, over [-2, 2].
const EXPOSURE_BINS: usize = 80;

/// The gain that brings the mask's raw pixels in `seen` to the brightness of the prop rendered
/// in `model` over the pixels both cover: the inverse of the median ratio of their Rec. 709
/// lumas (linear light), binned by 0.05 in its logarithm; 1 when they share none. The room's
/// exposure drifts and its key light is not the rendering's.
fn exposure_of(model: &Check, seen: &Sight<'_>) -> f32 {
    let luma =
        |p: &[u8]| vision::balance::luma([p[0], p[1], p[2]].map(crate::render::decode_srgb8));
    let mut hist = [0u32; EXPOSURE_BINS];
    let mut n = 0u32;
    for (j, i, k) in counted(model, seen) {
        let (Some(r), Some(o)) = (
            model.frame.rgb.get(3 * j..3 * j + 3),
            seen.rgb.get(3 * i..3 * i + 3),
        ) else {
            continue;
        };
        let (lr, lo) = (luma(r), luma(o));
        if k == 0 || lr < 1e-3 || lo < 1e-3 {
            continue;
        }
        let x = (lo / lr).ln();
        let bin = ((x + 2.0) * EXPOSURE_BINS as f32 / 4.0).clamp(0.0, EXPOSURE_BINS as f32 - 1.0);
        hist[bin as usize] += 1;
        n += 1;
    }
    if n == 0 {
        return 1.0;
    }
    let mut acc = 0;
    let median = hist
        .iter()
        .position(|&c| {
            acc += c;
            2 * acc >= n
        })
        .unwrap_or(EXPOSURE_BINS / 2);
    let x = (median as f32 + 0.5) * 4.0 / EXPOSURE_BINS as f32 - 2.0;
    (-x).exp()
}

/// The corrections of lights along the black-body locus from [`vision::balance::MIN_K`] to
/// [`vision::balance::MAX_K`], [`LIGHT_STEP_K`] apart.
fn locus_lights() -> Vec<vision::Balance> {
    use crate::vision::balance::{MAX_K, MIN_K};
    (0..MAX_LIGHTS)
        .map(|i| MIN_K + LIGHT_STEP_K * i as f32)
        .take_while(|&k| k <= MAX_K)
        .map(vision::Balance::for_light)
        .collect()
}

/// The prop re-rendered at a pose for the occlusion and acquisition checks: only the window of
/// the image it covers (so a frame costs the prop's pixels, not the image's), with its buffers
/// reused frame to frame.
#[derive(Debug, Default)]
struct Check {
    /// The window's pixels (`window[2] x window[3]`).
    frame: crate::render::Frame,
    zbuf: Vec<f32>,
    /// The deformed vertex positions, object frame, metres.
    positions: Vec<Vec3>,
    /// `[x0, y0, width, height]` of the window in image pixels; all 0 when nothing is in view.
    window: [u32; 4],
}

impl Check {
    /// The rendered depth (millimetres) at image pixel `(x, y)`, `None` off the prop.
    fn depth_at(&self, x: usize, y: usize) -> Option<u16> {
        let [x0, y0, w, h] = self.window.map(|v| v as usize);
        let (wx, wy) = (x.wrapping_sub(x0), y.wrapping_sub(y0));
        if wx >= w || wy >= h {
            return None;
        }
        let j = wy * w + wx;
        (self.frame.mask.get(j).copied().unwrap_or(0) != 0).then(|| self.frame.depth[j])
    }
}

/// The mean projected area of `mesh` over all view directions, m^2: a quarter of its surface
/// area (Cauchy's formula for a convex body; a bound from above otherwise).
pub fn mean_projected_area(mesh: &crate::mesh::Mesh) -> f32 {
    let p = |v: u32| {
        mesh.vertex_position
            .get(v as usize)
            .and_then(|&i| mesh.positions.get(i as usize))
            .copied()
            .unwrap_or_else(Vec3::zeros)
    };
    let area: f32 = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(p);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .sum();
    area / 4.0
}

fn ms(t: Instant) -> f32 {
    t.elapsed().as_secs_f32() * 1000.0
}

/// What the background threads are doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunState {
    /// Not started, or stopped.
    Stopped,
    /// Capturing and tracking.
    Running,
    /// The source ended (a recording or a finite synthetic run); the threads have finished.
    Ended,
    /// The camera is disconnected; capture retries until it comes back.
    Disconnected,
    /// A capture or inference error stopped the threads ([`Tracker::last_error`]).
    Failed,
}

/// The longest [`Tracker::stop`] (and so the C API's stop and free) waits for the threads.
pub const STOP_BOUND: Duration = Duration::from_secs(2);

/// Where a tracker's frames come from.
enum Input {
    /// Its own source, read by its own capture thread (`None` while that thread has it).
    Own(Option<Box<dyn FrameSource>>),
    /// A camera shared with other trackers ([`Camera`]), read by the camera's thread.
    Camera(Arc<CameraCore>),
}

/// The background threads; each returns its part when it ends.
struct Threads {
    /// The tracker's own capture thread (none on a shared camera).
    capture: Option<JoinHandle<Box<dyn FrameSource>>>,
    infer: JoinHandle<Pipeline>,
}

impl Threads {
    fn finished(&self) -> bool {
        self.infer.is_finished() && self.capture.as_ref().is_none_or(|c| c.is_finished())
    }
}

/// A prop tracker on one source, or on a camera shared with other trackers
/// ([`Tracker::on_camera`]). Threading: `Send`; its methods take `&mut self` except the
/// readers ([`Tracker::latest`], [`Tracker::latest_into`], [`Tracker::run_state`],
/// [`Tracker::last_error`]), which only copy under a short lock and may run on any thread while
/// the background threads work.
pub struct Tracker {
    shared: Arc<Shared>,
    input: Input,
    /// `None` while the inference thread has it.
    pipeline: Option<Pipeline>,
    threads: Option<Threads>,
    opt: TrackerOptions,
    components: usize,
    canceller: super::predict::Canceller,
    provider: ExecutionProvider,
    provider_note: Option<String>,
}

impl std::fmt::Debug for Tracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tracker")
            .field("running", &self.threads.is_some())
            .field("shared_camera", &matches!(self.input, Input::Camera(_)))
            .finish()
    }
}

impl Tracker {
    /// A stopped tracker of `prop` on `source`.
    pub fn new(
        prop: Arc<Prop>,
        source: Box<dyn FrameSource>,
        opt: TrackerOptions,
    ) -> Result<Tracker, TrackError> {
        let truth = source.trajectory();
        Tracker::with_input(prop, Input::Own(Some(source)), opt, truth)
    }

    /// A stopped tracker of `prop` on the shared `camera` (its capture thread feeds every
    /// tracker started on it; [`super::camera`]). On a synthetic camera the tracker's prop
    /// joins the scene: open every tracker on it before starting any. `opt.lossless` is the
    /// camera's; [`Tracker::step`] is for trackers with their own source.
    pub fn on_camera(
        prop: Arc<Prop>,
        camera: &Camera,
        opt: TrackerOptions,
    ) -> Result<Tracker, TrackError> {
        let core = Arc::clone(&camera.core);
        let mut t = Tracker::with_input(
            Arc::clone(&prop),
            Input::Camera(Arc::clone(&core)),
            opt,
            None,
        )?;
        let peers = core.join(&prop, &t.shared)?;
        if let Some(p) = t.pipeline.as_mut() {
            p.peers = Some(peers);
        }
        Ok(t)
    }

    fn with_input(
        prop: Arc<Prop>,
        input: Input,
        opt: TrackerOptions,
        truth: Option<Trajectory>,
    ) -> Result<Tracker, TrackError> {
        let components = prop.manifest.layout.components;
        let pipeline = Pipeline::new(prop, opt.clone())?;
        let canceller = pipeline.predictor.canceller();
        let provider = pipeline.predictor.provider();
        let provider_note = pipeline.predictor.provider_note().map(str::to_string);
        Ok(Tracker {
            shared: Arc::new(Shared::new(truth)),
            input,
            pipeline: Some(pipeline),
            threads: None,
            opt,
            components,
            canceller,
            provider,
            provider_note,
        })
    }

    /// Where ONNX Runtime runs the network: `opt.provider`, or the CPU after a fallback.
    pub fn provider(&self) -> ExecutionProvider {
        self.provider
    }

    /// Why the network does not run where `opt.provider` asked (`None`: it does).
    pub fn provider_note(&self) -> Option<&str> {
        self.provider_note.as_deref()
    }

    /// Shape components of the prop (weights are twice as many).
    pub fn components(&self) -> usize {
        self.components
    }

    /// The true state of frame `number` when the source is synthetic.
    pub fn ground_truth(&self, number: u64) -> Option<crate::capture::GroundTruth> {
        self.shared.truth.lock().as_ref().map(|t| t.state(number))
    }

    /// Starts capture and inference on background threads (on a shared camera: inference,
    /// and the camera's capture thread if it is not running). Error if already running.
    pub fn start(&mut self) -> Result<(), TrackError> {
        if self.threads.is_some() {
            return Err(TrackError::State("already running: call stop first".into()));
        }
        let mut pipeline = self
            .pipeline
            .take()
            .ok_or_else(|| TrackError::Internal("the tracker lost its pipeline".into()))?;
        self.shared.begin();
        let capture = match self.start_capture() {
            Ok(c) => c,
            Err(e) => {
                *self.shared.state.lock() = RunState::Stopped;
                self.pipeline = Some(pipeline);
                return Err(e);
            }
        };
        let sh = Arc::clone(&self.shared);
        let infer = std::thread::Builder::new()
            .name("vrprops-track".into())
            .spawn(move || {
                if guarded(&sh, "tracking", || inference_loop(&mut pipeline, &sh)) {
                    // Interrupted mid-frame: its state is not to be continued.
                    pipeline.reset();
                }
                pipeline
            });
        match infer {
            Ok(infer) => {
                self.threads = Some(Threads { capture, infer });
                Ok(())
            }
            Err(e) => {
                self.shared.request_stop();
                self.stop_capture(capture);
                *self.shared.state.lock() = RunState::Failed;
                Err(TrackError::Internal(format!(
                    "cannot start the tracking thread: {e}"
                )))
            }
        }
    }

    /// Starts the tracker's own capture thread, or joins its camera's.
    fn start_capture(&mut self) -> Result<Option<JoinHandle<Box<dyn FrameSource>>>, TrackError> {
        match &mut self.input {
            Input::Camera(core) => core.attach(&self.shared).map(|()| None),
            Input::Own(slot) => {
                let mut source = slot
                    .take()
                    .ok_or_else(|| TrackError::Internal("the tracker lost its source".into()))?;
                let sh = Arc::clone(&self.shared);
                let (timeout, lossless) = (self.opt.timeout, self.opt.lossless);
                // The source comes back through the handle, or is lost with a failed spawn.
                std::thread::Builder::new()
                    .name("vrprops-capture".into())
                    .spawn(move || {
                        guarded(&sh, "capture", || {
                            capture_loop(&mut *source, &*sh, timeout, lossless);
                        });
                        source
                    })
                    .map(Some)
                    .map_err(|e| {
                        TrackError::Internal(format!("cannot start the capture thread: {e}"))
                    })
            }
        }
    }

    /// Ends capture after a failed start: the own thread joined (it sees the stop within a
    /// frame wait), or the camera left.
    fn stop_capture(&mut self, capture: Option<JoinHandle<Box<dyn FrameSource>>>) {
        match (&mut self.input, capture) {
            (Input::Camera(core), _) => core.detach(&self.shared),
            (Input::Own(slot), Some(c)) => *slot = c.join().ok(),
            (Input::Own(_), None) => {}
        }
    }

    /// Stops the background threads, returning within [`STOP_BOUND`] whatever the source or
    /// the model does: the frame in progress is cancelled (ONNX Runtime's terminate flag) and a
    /// thread that still has not ended (a driver call that never returns) is left to end on its
    /// own, the run then `Failed` and the tracker unusable (open a new one). On a shared camera
    /// only this tracker stops; the camera goes on feeding the others. A no-op when stopped.
    pub fn stop(&mut self) -> Result<(), TrackError> {
        let Some(threads) = self.threads.take() else {
            return Ok(());
        };
        self.shared.request_stop();
        if let Input::Camera(core) = &self.input {
            core.detach(&self.shared);
        }
        self.canceller.cancel();
        let t0 = Instant::now();
        while !threads.finished() && t0.elapsed() < STOP_BOUND {
            std::thread::sleep(Duration::from_millis(2));
        }
        if !threads.finished() {
            let which = if threads.infer.is_finished() {
                "capture"
            } else {
                "tracking"
            };
            let m = format!(
                "the {which} thread did not stop within {} s (the camera or the model hangs); \
                 it was left to end on its own: open the tracker again",
                STOP_BOUND.as_secs_f32()
            );
            self.shared.fail(m.clone());
            return Err(TrackError::Internal(m));
        }
        let source = threads.capture.map(JoinHandle::join);
        let pipeline = threads.infer.join();
        self.canceller.reset();
        {
            let mut st = self.shared.state.lock();
            if *st == RunState::Running || *st == RunState::Disconnected {
                *st = RunState::Stopped;
            }
        }
        let source_ok = match (&mut self.input, source) {
            (Input::Own(slot), Some(Ok(s))) => {
                *slot = Some(s);
                true
            }
            (Input::Own(_), _) => false,
            (Input::Camera(_), _) => true,
        };
        match pipeline {
            Ok(p) if source_ok => {
                self.pipeline = Some(p);
                Ok(())
            }
            _ => Err(TrackError::Internal(
                "a tracker thread panicked; open the tracker again".into(),
            )),
        }
    }

    /// True while the background threads run.
    pub fn is_running(&self) -> bool {
        self.threads.is_some()
    }

    /// One frame on the caller's thread (the tracker must be stopped, on its own source).
    /// Returns the new state.
    pub fn step(&mut self) -> Result<TrackState, TrackError> {
        if self.threads.is_some() {
            return Err(TrackError::State(
                "step is for a stopped tracker: call stop first or read latest".into(),
            ));
        }
        let source = match &mut self.input {
            Input::Own(Some(s)) => s,
            Input::Own(None) => {
                return Err(TrackError::Internal("the tracker lost its source".into()))
            }
            Input::Camera(_) => {
                return Err(TrackError::State(
                    "a tracker on a shared camera runs on the camera's thread: call start and \
                     read latest (step reads a source of its own)"
                        .into(),
                ))
            }
        };
        let pipeline = self
            .pipeline
            .as_mut()
            .ok_or_else(|| TrackError::Internal("the tracker lost its pipeline".into()))?;
        let t0 = Instant::now();
        let frame = source.next_frame(self.opt.timeout)?;
        let arrival_ns = super::clock::now_ns();
        let st = pipeline.process(&frame, ms(t0))?;
        self.shared.publish(st, arrival_ns);
        // As published (age 0), with its arrival-to-publication time.
        self.shared
            .latest
            .lock()
            .as_ref()
            .map(|p| p.state.clone())
            .ok_or_else(|| TrackError::Internal("the state just published is missing".into()))
    }

    /// A reader of the published state that does not borrow the tracker (for other threads).
    pub fn reader(&self) -> TrackReader {
        TrackReader {
            shared: Arc::clone(&self.shared),
        }
    }

    /// The latest published state (`None` before the first frame). Never waits for inference.
    pub fn latest(&self) -> Option<TrackState> {
        self.shared.latest.lock().as_ref().map(|p| {
            let mut st = p.state.clone();
            (st.valid, st.status, st.age_s) = p.seen();
            st
        })
    }

    /// Copies the latest state into `out` reusing its buffers; false before the first frame.
    pub fn latest_into(&self, out: &mut TrackState) -> bool {
        match &*self.shared.latest.lock() {
            Some(p) => {
                p.copy_into(out);
                true
            }
            None => false,
        }
    }

    /// What the background threads are doing.
    pub fn run_state(&self) -> RunState {
        *self.shared.state.lock()
    }

    /// The error that stopped the threads, if any.
    pub fn last_error(&self) -> Option<String> {
        self.shared.error.lock().clone()
    }

    /// Waits until the background threads end by themselves (the source ended or failed) or
    /// `timeout` passes; true when they ended.
    pub fn wait_ended(&self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            match self.run_state() {
                RunState::Ended | RunState::Failed | RunState::Stopped => return true,
                _ => std::thread::sleep(Duration::from_millis(5)),
            }
        }
        false
    }
}

/// Reads what a [`Tracker`] publishes, from any thread, without waiting for inference (a
/// short lock held for a copy). `Send + Sync + Clone`.
#[derive(Clone)]
pub struct TrackReader {
    shared: Arc<Shared>,
}

impl TrackReader {
    /// Runs `f` on the latest state as seen now (`None` before the first frame) under the
    /// lock: keep it short.
    pub fn with_latest<R>(&self, f: impl FnOnce(Option<Seen>) -> R) -> R {
        let g = self.shared.latest.lock();
        f(g.as_ref().map(|p| {
            let (valid, status, age_s) = p.seen();
            Seen {
                state: &p.state,
                valid,
                status,
                age_s,
                arrival_ns: p.arrival_ns,
            }
        }))
    }

    /// What the background threads are doing.
    pub fn run_state(&self) -> RunState {
        *self.shared.state.lock()
    }

    /// The error that stopped the threads, if any.
    pub fn last_error(&self) -> Option<String> {
        self.shared.error.lock().clone()
    }

    /// The true state of frame `number` when the source is synthetic.
    pub fn ground_truth(&self, number: u64) -> Option<crate::capture::GroundTruth> {
        self.shared.truth.lock().as_ref().map(|t| t.state(number))
    }
}

impl Drop for Tracker {
    fn drop(&mut self) {
        let _ = self.stop();
        if let Input::Camera(core) = &self.input {
            core.leave(&self.shared);
        }
    }
}

/// Position error helper for evaluations: distance between two points, metres.
pub fn distance(a: &[f32; 3], b: &Vec3) -> f32 {
    (Vec3::from(*a) - b).norm()
}

/// A tracked state's errors against the truth of its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthErrors {
    /// Rotation geodesic error, degrees.
    pub rotation_deg: f32,
    /// Centroid distance, metres.
    pub position_m: f32,
    /// Mean absolute blend-weight error (0 for a rigid prop).
    pub weight_mae: f32,
}

/// The errors of `st` against `gt` (for `tracker.ground_truth(st.frame)` of a synthetic source).
pub fn truth_errors(st: &TrackState, gt: &crate::capture::GroundTruth) -> TruthErrors {
    let [x, y, z, w] = st.rotation;
    let q = Quat::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let weight_mae = if gt.weights.is_empty() {
        0.0
    } else {
        gt.weights
            .iter()
            .zip(&st.weights)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / gt.weights.len() as f32
    };
    TruthErrors {
        rotation_deg: q.angle_to(&gt.rotation).to_degrees(),
        position_m: distance(&st.position, &gt.translation),
        weight_mae,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 20 x 20 px prop rendered flat at 500 mm, its window at (10, 10) in a 60 x 60 frame.
    fn square_check() -> Check {
        let n = 20 * 20;
        Check {
            frame: crate::render::Frame {
                width: 20,
                height: 20,
                rgb: vec![0; 3 * n],
                depth: vec![500; n],
                mask: vec![255; n],
            },
            window: [10, 10, 20, 20],
            ..Check::default()
        }
    }

    /// What a 60 x 60 frame with depth in millimetres shows.
    fn sight<'a>(codes: &'a [u8], rgb: &'a [u8], depth: &'a [u16]) -> Sight<'a> {
        Sight {
            codes,
            rgb,
            depth,
            scale: 0.001,
            width: 60,
        }
    }

    /// A 60 x 60 frame's codes and depth (mm): class 1 at `depth_mm` over the square
    /// `[x0, x1) x [x0, x1)`, none elsewhere.
    fn frame_with(x0: usize, x1: usize, depth_mm: u16) -> (Vec<u8>, Vec<u16>) {
        let (mut codes, mut depth) = (vec![0u8; 3600], vec![2000u16; 3600]);
        for y in x0..x1 {
            for x in x0..x1 {
                codes[y * 60 + x] = 1;
                depth[y * 60 + x] = depth_mm;
            }
        }
        (codes, depth)
    }

    /// Spot's two nearest classes, white and orange (16 deg apart), on the green screen.
    fn white_and_orange() -> crate::vision::Classifier {
        let class = |name: &str, albedo: [u8; 3], tolerance_deg: f32| crate::vision::ColourClass {
            name: name.into(),
            albedo,
            tolerance_deg,
            shade: [0.12, 2.0],
            paint: albedo,
        };
        let palette = crate::vision::Palette {
            background: class("background", [40, 170, 60], 24.0),
            exclude: Vec::new(),
            classes: vec![
                class("white", [255, 238, 230], 22.0),
                class("orange", [255, 198, 167], 22.0),
            ],
            min_intensity: 0.004,
        };
        crate::vision::Classifier::new(&palette).unwrap()
    }

    /// Spot's white and grey, which differ in brightness only, on the green screen.
    fn white_and_grey() -> crate::vision::Classifier {
        let class = |name: &str, albedo: [u8; 3]| crate::vision::ColourClass {
            name: name.into(),
            albedo,
            tolerance_deg: 22.0,
            shade: [0.12, 2.0],
            paint: albedo,
        };
        let palette = crate::vision::Palette {
            background: class("background", [40, 170, 60]),
            exclude: Vec::new(),
            classes: vec![
                class("white", [255, 238, 230]),
                class("grey", [125, 125, 125]),
            ],
            min_intensity: 0.004,
        };
        crate::vision::Classifier::new(&palette).unwrap()
    }

    /// A 60 x 60 frame showing `albedo` (sRGB) under a light of `kelvin` at 0.8 of full light
    /// over the square `[10, 30)^2`, at the check's depth, classified by `classifier`.
    fn lit_square(
        classifier: &crate::vision::Classifier,
        albedo: impl Fn(usize) -> [u8; 3],
        kelvin: f32,
    ) -> (Vec<u8>, Vec<u8>, Vec<u16>) {
        lit_square_at(classifier, albedo, kelvin, 0.8)
    }

    /// [`lit_square`] at `level` of full light.
    fn lit_square_at(
        classifier: &crate::vision::Classifier,
        albedo: impl Fn(usize) -> [u8; 3],
        kelvin: f32,
        level: f32,
    ) -> (Vec<u8>, Vec<u8>, Vec<u16>) {
        let gain = crate::dataset::augment::kelvin_to_linear_gain(kelvin);
        let (mut rgb, mut codes, mut depth) =
            (vec![0u8; 3 * 3600], vec![0u8; 3600], vec![0u16; 3600]);
        for y in 10..30 {
            for x in 10..30 {
                let i = y * 60 + x;
                let a = albedo(x).map(crate::render::decode_srgb8);
                let c: [u8; 3] =
                    std::array::from_fn(|c| crate::render::encode_srgb8(a[c] * gain[c] * level));
                rgb[3 * i..3 * i + 3].copy_from_slice(&c);
                codes[i] = classifier.code(c);
                depth[i] = 500;
            }
        }
        (rgb, codes, depth)
    }

    #[test]
    fn the_acquisition_test_finds_the_light_under_which_the_prop_s_colours_meet() {
        let classifier = white_and_orange();
        let mut check = square_check();
        check.frame.rgb = [255, 238, 230].repeat(400);
        // Spot's white under a 3,200 K lamp that the frame's balance missed: seen orange.
        let (rgb, codes, depth) = lit_square(&classifier, |_| [255, 238, 230], 3200.0);
        assert!(
            codes[15 * 60 + 15] == 2,
            "white under 3,200 K is seen orange"
        );
        let seen = sight(&codes, &rgb, &depth);
        assert!(overlap(&check, &seen, &classifier) < 0.1);
        let lights = locus_lights();
        let (lit, best) = overlap_under_lights(&check, &seen, &classifier, &lights);
        assert!(lit > 0.95, "{lit}");
        let kelvin = best.map(|b| b.kelvin).unwrap();
        assert!((kelvin - 3200.0).abs() <= 1000.0, "{kelvin} K");
        // With no lights (white balance off) only the frame's own classes count.
        let (none, light) = overlap_under_lights(&check, &seen, &classifier, &[]);
        assert_eq!((none, light.is_none()), (0.0, true));
    }

    #[test]
    fn the_acquisition_test_finds_the_exposure_the_prop_is_seen_at() {
        let classifier = white_and_grey();
        let mut check = square_check();
        check.frame.rgb = [255, 238, 230].repeat(400);
        // Spot's white seen at a tenth of the rendering's brightness: grey.
        let (rgb, codes, depth) = lit_square_at(&classifier, |_| [255, 238, 230], 6500.0, 0.1);
        assert_eq!(codes[15 * 60 + 15], 2, "a dark white is seen grey");
        let seen = sight(&codes, &rgb, &depth);
        assert!(exposure_of(&check, &seen) > 4.0);
        assert!(overlap(&check, &seen, &classifier) < 0.1);
        let (lit, best) = overlap_under_lights(&check, &seen, &classifier, &locus_lights());
        assert!(lit > 0.95, "{lit}");
        assert!(best.unwrap().gains.iter().all(|&g| g > 2.0));
        // Seen as bright as rendered: no exposure to find.
        let (rgb, codes, depth) = lit_square_at(&classifier, |_| [255, 238, 230], 6500.0, 1.0);
        let gain = exposure_of(&check, &sight(&codes, &rgb, &depth));
        assert!((gain - 1.0).abs() < 0.05, "{gain}");
    }

    #[test]
    fn no_one_light_makes_a_wrong_pose_s_colours_meet() {
        let classifier = white_and_orange();
        let (white, orange) = ([255, 238, 230], [255, 198, 167]);
        // Rendered white on the left half and orange on the right; seen the other way round,
        // under neutral light: a pose turned by a half turn.
        let mut check = square_check();
        check.frame.rgb = (0..400)
            .flat_map(|j| if j % 20 < 10 { white } else { orange })
            .collect();
        let (rgb, codes, depth) =
            lit_square(&classifier, |x| if x < 20 { orange } else { white }, 6500.0);
        let seen = sight(&codes, &rgb, &depth);
        assert!(overlap(&check, &seen, &classifier) < 0.1);
        let (lit, _) = overlap_under_lights(&check, &seen, &classifier, &locus_lights());
        assert!(lit < 0.4, "{lit}");
    }

    #[test]
    fn the_locus_lights_span_the_balance_s_range() {
        let lights = locus_lights();
        assert_eq!(lights.len(), MAX_LIGHTS);
        assert_eq!(lights[0].kelvin, crate::vision::balance::MIN_K);
        assert_eq!(lights[MAX_LIGHTS - 1].kelvin, crate::vision::balance::MAX_K);
    }

    #[test]
    fn a_mask_the_prop_covers_has_no_excess() {
        let (codes, depth) = frame_with(10, 30, 500);
        assert_eq!(excess(&square_check(), &sight(&codes, &[], &depth)), 0.0);
    }

    #[test]
    fn a_panel_of_the_prop_s_colours_at_its_depth_is_excess_and_is_refused() {
        // A 40 x 40 panel at the prop's depth: 1,200 pixels beside its 400.
        let (codes, depth) = frame_with(0, 40, 505);
        let e = excess(&square_check(), &sight(&codes, &[], &depth));
        assert!((e - 3.0).abs() < 1e-6, "{e}");
        assert!(e > MAX_EXCESS);
    }

    #[test]
    fn mask_pixels_beside_the_prop_nearer_or_farther_than_it_are_not_excess() {
        let check = square_check();
        // A hand 25 mm in front of the prop, and a background 30 cm behind it.
        for d in [475, 800] {
            let (mut codes, mut depth) = frame_with(0, 40, d);
            for y in 10..30 {
                for x in 10..30 {
                    codes[y * 60 + x] = 1;
                    depth[y * 60 + x] = 500;
                }
            }
            assert_eq!(
                excess(&check, &sight(&codes, &[], &depth)),
                0.0,
                "at {d} mm"
            );
        }
        // Nothing rendered: no share to take.
        let (codes, depth) = frame_with(0, 40, 500);
        assert_eq!(excess(&Check::default(), &sight(&codes, &[], &depth)), 0.0);
    }
}
