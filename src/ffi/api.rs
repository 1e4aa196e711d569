//! Props and trackers across the C boundary.
//!
//! Handles:
//! - `VrpProp` (from [`vrp_prop_load`], freed by [`vrp_prop_free`]): immutable; every function
//!   taking a `const VrpProp *` may run on any thread at once. A tracker keeps what it needs of
//!   its prop alive, so the prop may be freed while trackers opened on it run.
//! - `VrpTracker` (from [`vrp_tracker_open`], freed by [`vrp_tracker_free`]): the control calls
//!   (start, stop, step) are serialised by an internal lock and may come from any thread;
//!   [`vrp_tracker_latest`] never waits for inference and may run on any thread concurrently
//!   with everything but [`vrp_tracker_free`], which must be the last call on the handle.
#![allow(unsafe_code)]

use super::{boundary, copy_c_string, FfiError, VrpStatus};
use crate::capture::synthetic::SyntheticOptions;
use crate::capture::{CaptureError, SourceSpec};
use crate::prop::{Prop, PropError};
use crate::track::predict::PredictError;
use crate::track::tracker::{Seen, TrackReader};
use crate::track::{RunState, TrackError, TrackStatus, Tracker, TrackerOptions};
use std::ffi::{c_char, CStr};
use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::Arc;

/// A loaded prop (opaque).
pub struct VrpProp {
    pub(crate) inner: Arc<Prop>,
}

/// A tracker of one prop on one source (opaque).
pub struct VrpTracker {
    control: parking_lot::Mutex<Tracker>,
    reader: TrackReader,
    components: usize,
    /// Where the network runs, and why not where the desc asked (empty: it does).
    provider: VrpExecutionProvider,
    provider_note: String,
}

/// Where ONNX Runtime runs the network ([`VrpSourceDesc::execution_provider`]). Fixed numbers.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VrpExecutionProvider {
    /// ONNX Runtime's CPU provider (the default).
    Cpu = 0,
    /// NVIDIA CUDA, device 0: needs the onnxruntime-gpu library with CUDA and cuDNN.
    Cuda = 1,
    /// DirectML (Windows, any DirectX 12 GPU): needs the onnxruntime-directml library.
    Directml = 2,
}

impl VrpExecutionProvider {
    fn of(p: crate::track::ExecutionProvider) -> VrpExecutionProvider {
        match p {
            crate::track::ExecutionProvider::Cpu => VrpExecutionProvider::Cpu,
            crate::track::ExecutionProvider::Cuda => VrpExecutionProvider::Cuda,
            crate::track::ExecutionProvider::DirectMl => VrpExecutionProvider::Directml,
        }
    }
}

/// Which capture source [`VrpSourceDesc::kind`] names. Fixed numbers.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VrpSourceKind {
    /// An Intel RealSense camera: `path` is its serial number, or NULL/empty for the first.
    Realsense = 0,
    /// A RealSense recording (`.bag`, `.db3`) at `path`.
    Recording = 1,
    /// A folder of PNG frames at `path` (color_NNNNNN.png, depth_NNNNNN.png, intrinsics.json).
    Images = 2,
    /// The prop rendered along a known trajectory (`seed`, `frames`, `fps`, `realtime`).
    Synthetic = 3,
}

/// What [`vrp_tracker_open`] opens and how it tracks. Fill it with
/// [`vrp_source_desc_default`] first, then set the fields you need.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct VrpSourceDesc {
    /// A [`VrpSourceKind`] value.
    pub kind: i32,
    /// UTF-8, NUL-terminated: the camera serial, the recording file or the image folder; NULL
    /// for the synthetic source. Copied during the call.
    pub path: *const c_char,
    /// Synthetic: the seed of the trajectory and noise.
    pub seed: u64,
    /// Synthetic: frames before the end of the stream (0: endless).
    pub frames: u64,
    /// Frames per second (0: 30): the synthetic source's rate, or the camera's (30 or 60).
    pub fps: f32,
    /// Synthetic: 1 to deliver frames at `fps` as a camera does, 0 as fast as rendered.
    pub realtime: i32,
    /// Run the network on every `every`-th frame (0 or 1: every frame; the paper used 2).
    pub every: u32,
    /// ONNX Runtime intra-op threads (0: its default, all cores; the default descriptor's 1 is
    /// fastest for the compact network and leaves the other cores to the engine).
    pub threads: u32,
    /// The depth fit on every tracked frame: -1 the prop's setting (`prop.json` `track`, on
    /// unless its `build.toml` said otherwise), 0 off, 1 on.
    pub depth_fit: i32,
    /// Most observed depth points the fit uses a frame (its point budget; 0: the prop's
    /// setting; 16..=1000000).
    pub fit_points: u32,
    /// A [`VrpExecutionProvider`] value: where ONNX Runtime runs the network. One the loaded
    /// ONNX Runtime library lacks, or that fails to start, falls back to the CPU; the tracker
    /// says so ([`vrp_tracker_execution_provider`]).
    pub execution_provider: i32,
    /// 1 (the default) to divide the light's colour cast out of each frame before its pixels
    /// are classified (the prop's palette holds its colours under a white light; a warm or
    /// cool room light moves its pixels out of them), 0 to trust the camera's white balance.
    pub white_balance: i32,
}

/// A pose in the camera frame (OpenCV axes: x right, y down, z forward; metres).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VrpPose {
    /// Object centroid, metres.
    pub position: [f32; 3],
    /// Object-to-camera rotation, unit quaternion `[x, y, z, w]`.
    pub rotation: [f32; 4],
    /// 1 when the pose was measured on this frame (tracking); 0 when coasting (the pose is
    /// the filters' extrapolation, which an engine may show for the few frames until lost) or
    /// lost.
    pub valid: i32,
}

/// Tracking status in [`VrpFrameInfo::status`]. Fixed numbers.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VrpTrackStatus {
    /// The object was measured in this frame.
    Tracking = 0,
    /// Not found in this frame; the pose is extrapolated and `valid` is 0.
    Coasting = 1,
    /// Not found for a while, or never: the pose is not valid.
    Lost = 2,
    /// No new frame for 0.5 s (a stalled or unplugged camera, a hanging model): the last pose
    /// as it was, `valid` 0.
    Stale = 3,
}

/// Background-thread state in [`VrpFrameInfo::run_state`]. Fixed numbers.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VrpRunState {
    /// Not started, or stopped.
    Stopped = 0,
    /// Capturing and tracking.
    Running = 1,
    /// The source ended; the threads finished.
    Ended = 2,
    /// The camera is disconnected; capture retries.
    Disconnected = 3,
    /// An error stopped the threads (see [`vrp_tracker_error_message`]).
    Failed = 4,
}

/// About the frame of the latest state.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VrpFrameInfo {
    /// Source frame number.
    pub frame: u64,
    /// Source timestamp, seconds.
    pub timestamp_s: f64,
    /// A [`VrpTrackStatus`] value.
    pub status: i32,
    /// A [`VrpRunState`] value.
    pub run_state: i32,
    /// 1 when the network ran on this frame.
    pub predicted: i32,
    /// 0 when the object touches the frame border (partly out of view).
    pub in_view: i32,
    /// 1 when depth under the mask gave the position.
    pub has_depth: i32,
    /// Object pixels found.
    pub mask_pixels: u32,
    /// Normalised innovation squared of the position filter.
    pub position_innovation: f32,
    /// Angle between the predicted and the measured rotation, degrees.
    pub rotation_innovation_deg: f32,
    /// Waiting for and reading the frame, ms.
    pub capture_ms: f32,
    /// Segmentation, crop and depth statistic, ms.
    pub preprocess_ms: f32,
    /// The network, ms (0 without a prediction).
    pub inference_ms: f32,
    /// The depth fit (observation and Gauss-Newton), ms (0 with the fit off).
    pub fit_ms: f32,
    /// Decoding and filtering, ms.
    pub filter_ms: f32,
    /// Waiting for the inference thread after the frame arrived, ms (0 when stepped).
    pub queue_ms: f32,
    /// From the frame's arrival (the capture call's return) to the published state, ms: the
    /// queue, the stages and the publication.
    pub total_ms: f32,
    /// When the frame arrived, nanoseconds on the library's clock ([`vrp_clock_now_ns`]).
    pub arrival_ns: u64,
    /// Frames dropped by capture so far (newest wins).
    pub dropped: u64,
    /// Frames processed so far.
    pub processed: u64,
    /// Seconds since this state was published, as of this read (over 0.5: status stale).
    pub age_s: f64,
}

pub(crate) fn err(status: VrpStatus, message: impl Into<String>) -> FfiError {
    FfiError::new(status, message)
}

fn prop_error(e: PropError) -> FfiError {
    let status = match &e {
        PropError::Io { .. } => VrpStatus::Io,
        PropError::Format { .. } | PropError::Dataset(_) => VrpStatus::Format,
        PropError::Invalid(_) => VrpStatus::InvalidArgument,
    };
    err(status, e.to_string())
}

pub(crate) fn capture_status(e: &CaptureError) -> VrpStatus {
    match e {
        CaptureError::EndOfStream(_) => VrpStatus::EndOfStream,
        CaptureError::Io { .. } => VrpStatus::Io,
        CaptureError::Format { .. } => VrpStatus::Format,
        CaptureError::Invalid(_) => VrpStatus::InvalidArgument,
        CaptureError::Unsupported(_) => VrpStatus::NotAvailable,
        CaptureError::Timeout(_) | CaptureError::Disconnected(_) => VrpStatus::Capture,
    }
}

pub(crate) fn track_error(e: TrackError) -> FfiError {
    let status = match &e {
        TrackError::Predict(PredictError::Runtime(_) | PredictError::Run(_)) => VrpStatus::Runtime,
        TrackError::Predict(PredictError::Model { .. }) => VrpStatus::Format,
        TrackError::Predict(PredictError::Invalid(_)) => VrpStatus::InvalidArgument,
        TrackError::Capture(c) => capture_status(c),
        TrackError::Vision(_) | TrackError::Invalid(_) => VrpStatus::InvalidArgument,
        TrackError::State(_) => VrpStatus::WrongState,
        TrackError::Internal(_) => VrpStatus::Internal,
    };
    err(status, e.to_string())
}

/// A NUL-terminated UTF-8 argument.
///
/// # Safety
/// `p` must be NULL or point to a NUL-terminated string.
unsafe fn c_str<'a>(p: *const c_char, what: &str) -> Result<&'a str, FfiError> {
    if p.is_null() {
        return Err(err(VrpStatus::NullArgument, format!("{what} is NULL")));
    }
    // SAFETY: non-null and NUL-terminated by the caller's contract.
    unsafe { CStr::from_ptr(p) }.to_str().map_err(|e| {
        err(
            VrpStatus::InvalidArgument,
            format!("{what} is not UTF-8: {e}"),
        )
    })
}

fn load_impl(path: &str) -> Result<Box<VrpProp>, FfiError> {
    let p = crate::prop::load(std::path::Path::new(path)).map_err(prop_error)?;
    Ok(Box::new(VrpProp { inner: Arc::new(p) }))
}

/// Loads the prop package at `path` (a `NAME.vrprop` directory, UTF-8) into `*out_prop`.
/// Errors: `VRP_STATUS_IO` (missing files), `VRP_STATUS_FORMAT` (a malformed `prop.json`, a
/// wrong format version, a mesh that does not match). Thread-safe.
///
/// # Safety
/// `path` must be NULL or NUL-terminated; `out_prop` must be NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_load(
    path: *const c_char,
    out_prop: *mut *mut VrpProp,
) -> VrpStatus {
    let a = AssertUnwindSafe((path, out_prop));
    boundary(move || {
        let (path, out_prop) = *a;
        if out_prop.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_prop_load: out_prop is NULL",
            ));
        }
        // SAFETY: the caller's contract on `path`.
        let p = unsafe { c_str(path, "vrp_prop_load: path") }?;
        let prop = load_impl(p)?;
        // SAFETY: checked non-null; the caller guarantees it is writable.
        unsafe { *out_prop = Box::into_raw(prop) };
        Ok(())
    })
}

/// Frees a prop; NULL is a no-op. Trackers opened on it keep working.
///
/// # Safety
/// `prop` must be NULL or a handle from [`vrp_prop_load`] not yet freed; no other call may use
/// it concurrently or afterwards.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_free(prop: *mut VrpProp) {
    // SAFETY: NULL or a live handle from `Box::into_raw`, by the caller's contract.
    unsafe { free_boxed(prop) }
}

/// Drops a handle made by `Box::into_raw` (NULL: nothing), never unwinding into C.
///
/// # Safety
/// `p` must be NULL or come from `Box::into_raw` and not be used afterwards.
pub(crate) unsafe fn free_boxed<T>(p: *mut T) {
    if p.is_null() {
        return;
    }
    let p = AssertUnwindSafe(p);
    // SAFETY: by this function's contract. Dropping a tracker joins its threads.
    let _ = std::panic::catch_unwind(move || drop(unsafe { Box::from_raw(*p) }));
}

/// Number of blend weights (blendshapes `pc1+`, `pc1-`, ...) of the prop: twice the shape
/// components, 0 for a rigid prop or a NULL handle. Thread-safe.
///
/// # Safety
/// `prop` must be NULL or a live handle.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_blendshape_count(prop: *const VrpProp) -> u32 {
    // SAFETY: NULL or live by the caller's contract.
    match unsafe { prop.as_ref() } {
        Some(p) => u32::try_from(p.inner.manifest.blendshapes.len()).unwrap_or(u32::MAX),
        None => 0,
    }
}

fn copy_out(s: &str, buf: *mut c_char, len: usize, out_len: *mut usize) -> Result<(), FfiError> {
    // Never a slice longer than what is written (a `len` of SIZE_MAX is not a size).
    let n = len.min(s.len() + 1);
    let slice: &mut [u8] = if buf.is_null() {
        &mut []
    } else {
        // SAFETY: the caller guarantees `buf` points to `len` (at least `n`) writable bytes.
        unsafe { std::slice::from_raw_parts_mut(buf.cast::<u8>(), n) }
    };
    match copy_c_string(s, slice) {
        Ok(n) => {
            // SAFETY: checked non-null by the callers; writable by contract.
            unsafe { *out_len = n };
            Ok(())
        }
        Err(needed) => {
            // SAFETY: as above.
            unsafe { *out_len = needed };
            Err(err(
                VrpStatus::BufferTooSmall,
                format!("the buffer holds {len} bytes, {needed} are needed"),
            ))
        }
    }
}

/// Copies the name of blend weight `index` (`"pc1+"`, ...; the morph target name in
/// `model.glb`, which Unity's importer keeps) into `buf` of `len` bytes, NUL-terminated, and
/// its length without the NUL to `*out_len`. A short buffer gives `VRP_STATUS_BUFFER_TOO_SMALL`
/// with the needed size (NUL included) in `*out_len`. Thread-safe.
///
/// # Safety
/// `prop` NULL or live; `buf` NULL or `len` writable bytes; `out_len` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_blendshape_name(
    prop: *const VrpProp,
    index: u32,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, buf, out_len));
    boundary(move || {
        let (prop, buf, out_len) = *a;
        // SAFETY: NULL or live by contract.
        let Some(p) = (unsafe { prop.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_prop_blendshape_name: prop is NULL",
            ));
        };
        if out_len.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_prop_blendshape_name: out_len is NULL",
            ));
        }
        let names = &p.inner.manifest.blendshapes;
        let name = names.get(index as usize).ok_or_else(|| {
            err(
                VrpStatus::InvalidArgument,
                format!(
                    "blendshape index {index} is out of range (the prop has {})",
                    names.len()
                ),
            )
        })?;
        copy_out(name, buf, len, out_len)
    })
}

/// Copies the prop's name (UTF-8) like [`vrp_prop_blendshape_name`]. Thread-safe.
///
/// # Safety
/// As [`vrp_prop_blendshape_name`].
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_name(
    prop: *const VrpProp,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, buf, out_len));
    boundary(move || {
        let (prop, buf, out_len) = *a;
        // SAFETY: NULL or live by contract.
        let Some(p) = (unsafe { prop.as_ref() }) else {
            return Err(err(VrpStatus::NullArgument, "vrp_prop_name: prop is NULL"));
        };
        if out_len.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_prop_name: out_len is NULL",
            ));
        }
        copy_out(&p.inner.manifest.name, buf, len, out_len)
    })
}

/// Fills `*out` with the defaults: the synthetic source, seed 0, endless, 30 fps, not paced,
/// the network on every frame, one ONNX Runtime thread, the prop's depth-fit settings.
///
/// # Safety
/// `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_source_desc_default(out: *mut VrpSourceDesc) -> VrpStatus {
    if out.is_null() {
        return boundary(|| {
            Err(err(
                VrpStatus::NullArgument,
                "vrp_source_desc_default: out is NULL",
            ))
        });
    }
    // SAFETY: non-null and writable by contract.
    unsafe {
        *out = VrpSourceDesc {
            kind: VrpSourceKind::Synthetic as i32,
            path: std::ptr::null(),
            seed: 0,
            frames: 0,
            fps: 30.0,
            realtime: 0,
            every: 1,
            threads: crate::track::predict::DEFAULT_THREADS as u32,
            depth_fit: -1,
            fit_points: 0,
            execution_provider: VrpExecutionProvider::Cpu as i32,
            white_balance: 1,
        }
    };
    VrpStatus::Ok
}

pub(crate) fn spec_of(d: &VrpSourceDesc) -> Result<SourceSpec, FfiError> {
    // SAFETY: the caller's contract on `path`.
    let path = |what: &str| -> Result<PathBuf, FfiError> {
        let s = unsafe { c_str(d.path, what) }?;
        if s.is_empty() {
            return Err(err(VrpStatus::InvalidArgument, format!("{what} is empty")));
        }
        Ok(PathBuf::from(s))
    };
    match d.kind {
        k if k == VrpSourceKind::Realsense as i32 => {
            let serial = if d.path.is_null() {
                None
            } else {
                // SAFETY: as above.
                Some(unsafe { c_str(d.path, "source.path (serial)") }?.to_string())
                    .filter(|s| !s.is_empty())
            };
            let fps = if d.fps == 0.0 { 30 } else { d.fps as u32 };
            Ok(SourceSpec::RealSense { serial, fps })
        }
        k if k == VrpSourceKind::Recording as i32 => {
            Ok(SourceSpec::Recording(path("source.path (recording file)")?))
        }
        k if k == VrpSourceKind::Images as i32 => {
            Ok(SourceSpec::Images(path("source.path (image folder)")?))
        }
        k if k == VrpSourceKind::Synthetic as i32 => {
            let fps = if d.fps == 0.0 { 30.0 } else { d.fps };
            Ok(SourceSpec::Synthetic(SyntheticOptions {
                seed: d.seed,
                frames: (d.frames > 0).then_some(d.frames),
                fps,
                realtime: d.realtime != 0,
                ..Default::default()
            }))
        }
        k => Err(err(
            VrpStatus::InvalidArgument,
            format!("source.kind {k} is not a VrpSourceKind (0..=3)"),
        )),
    }
}

/// The tracking fields of a [`VrpSourceDesc`] (what a shared camera keeps for the trackers
/// opened on it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct TrackingDesc {
    every: u32,
    threads: u32,
    depth_fit: i32,
    fit_points: u32,
    execution_provider: i32,
    white_balance: i32,
}

impl TrackingDesc {
    pub(crate) fn of(d: &VrpSourceDesc) -> TrackingDesc {
        TrackingDesc {
            every: d.every,
            threads: d.threads,
            depth_fit: d.depth_fit,
            fit_points: d.fit_points,
            execution_provider: d.execution_provider,
            white_balance: d.white_balance,
        }
    }

    /// The tracker options for `prop`: its `track` settings with these overrides; `lossless`
    /// for sources whose frames must all be processed.
    pub(crate) fn options(&self, prop: &Prop, lossless: bool) -> Result<TrackerOptions, FfiError> {
        let mut settings = prop.manifest.track;
        match self.depth_fit {
            -1 => {}
            0 => settings.depth_fit = false,
            1 => settings.depth_fit = true,
            v => {
                return Err(err(
                    VrpStatus::InvalidArgument,
                    format!("source.depth_fit {v} must be -1 (the prop's), 0 (off) or 1 (on)"),
                ))
            }
        }
        if self.fit_points != 0 {
            settings.points = self.fit_points as usize;
        }
        settings.validate().map_err(|e| {
            err(
                VrpStatus::InvalidArgument,
                format!("source.fit_points: {e}"),
            )
        })?;
        let provider = crate::track::ExecutionProvider::from_code(self.execution_provider)
            .ok_or_else(|| {
                err(
                    VrpStatus::InvalidArgument,
                    format!(
                        "source.execution_provider {} must be 0 (CPU), 1 (CUDA) or 2 (DirectML)",
                        self.execution_provider
                    ),
                )
            })?;
        let white_balance = match self.white_balance {
            0 => false,
            1 => true,
            v => {
                return Err(err(
                    VrpStatus::InvalidArgument,
                    format!("source.white_balance {v} must be 0 (off) or 1 (on)"),
                ))
            }
        };
        Ok(TrackerOptions {
            every: self.every.max(1),
            threads: self.threads as usize,
            provider,
            lossless,
            white_balance,
            depth_fit: crate::track::refine::RefineOptions::from_settings(&settings),
            ..Default::default()
        })
    }
}

impl VrpTracker {
    /// The handle of `t`.
    pub(crate) fn of(t: Tracker) -> Box<VrpTracker> {
        let reader = t.reader();
        let components = t.components();
        let provider = VrpExecutionProvider::of(t.provider());
        let provider_note = t.provider_note().unwrap_or_default().to_string();
        Box::new(VrpTracker {
            control: parking_lot::Mutex::new(t),
            reader,
            components,
            provider,
            provider_note,
        })
    }
}

fn open_impl(prop: &VrpProp, d: &VrpSourceDesc) -> Result<Box<VrpTracker>, FfiError> {
    let spec = spec_of(d)?;
    let prop = Arc::clone(&prop.inner);
    let opt = TrackingDesc::of(d).options(&prop, !spec.is_live())?;
    let source = spec
        .open(&prop.mesh, &prop.dataset_config())
        .map_err(|e| err(capture_status(&e), e.to_string()))?;
    let t = Tracker::new(prop, source, opt).map_err(track_error)?;
    Ok(VrpTracker::of(t))
}

/// Opens a tracker of `prop` on the source `*source` into `*out_tracker` (stopped: call
/// [`vrp_tracker_start`] or [`vrp_tracker_step`]). Loads the network through ONNX Runtime
/// (`VRP_STATUS_RUNTIME` with what to install when the library is missing). Thread-safe.
///
/// # Safety
/// `prop` NULL or live; `source` NULL or a valid descriptor whose `path` is NULL or
/// NUL-terminated; `out_tracker` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_open(
    prop: *const VrpProp,
    source: *const VrpSourceDesc,
    out_tracker: *mut *mut VrpTracker,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, source, out_tracker));
    boundary(move || {
        let (prop, source, out_tracker) = *a;
        // SAFETY: NULL or live/valid by contract.
        let (Some(p), Some(d)) = (unsafe { prop.as_ref() }, unsafe { source.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_open: prop or source is NULL",
            ));
        };
        if out_tracker.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_open: out_tracker is NULL",
            ));
        }
        let t = open_impl(p, d)?;
        // SAFETY: checked non-null, writable by contract.
        unsafe { *out_tracker = Box::into_raw(t) };
        Ok(())
    })
}

fn with_tracker(
    t: *mut VrpTracker,
    what: &str,
    f: impl FnOnce(&mut Tracker) -> Result<(), TrackError>,
) -> Result<(), FfiError> {
    // SAFETY: NULL or live by the caller's contract; only shared access, the lock serialises.
    let Some(t) = (unsafe { t.as_ref() }) else {
        return Err(err(
            VrpStatus::NullArgument,
            format!("{what}: tracker is NULL"),
        ));
    };
    let mut g = t.control.lock();
    f(&mut g).map_err(track_error)
}

/// Starts capture and inference on background threads. `VRP_STATUS_WRONG_STATE` if running.
///
/// # Safety
/// `tracker` NULL or live.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_start(tracker: *mut VrpTracker) -> VrpStatus {
    let t = AssertUnwindSafe(tracker);
    boundary(move || with_tracker(*t, "vrp_tracker_start", |t| t.start()))
}

/// Stops the background threads; a no-op when stopped. Returns within 2 s whatever the camera
/// or the model does: the frame in progress is cancelled, and a thread that still has not
/// ended (a driver call that never returns) is left to end on its own; the call then returns
/// `VRP_STATUS_INTERNAL`, the run state is `FAILED` and the tracker must be freed.
///
/// # Safety
/// `tracker` NULL or live.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_stop(tracker: *mut VrpTracker) -> VrpStatus {
    let t = AssertUnwindSafe(tracker);
    boundary(move || with_tracker(*t, "vrp_tracker_stop", |t| t.stop()))
}

/// Processes one frame on the calling thread (the tracker must be stopped:
/// `VRP_STATUS_WRONG_STATE` otherwise) and publishes it; `VRP_STATUS_END_OF_STREAM` when the
/// source has no more frames.
///
/// # Safety
/// `tracker` NULL or live.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_step(tracker: *mut VrpTracker) -> VrpStatus {
    let t = AssertUnwindSafe(tracker);
    boundary(move || with_tracker(*t, "vrp_tracker_step", |t| t.step().map(|_| ())))
}

fn status_of(s: TrackStatus) -> VrpTrackStatus {
    match s {
        TrackStatus::Tracking => VrpTrackStatus::Tracking,
        TrackStatus::Coasting => VrpTrackStatus::Coasting,
        TrackStatus::Lost => VrpTrackStatus::Lost,
        TrackStatus::Stale => VrpTrackStatus::Stale,
    }
}

fn info_of(seen: &Seen, run: RunState) -> VrpFrameInfo {
    let s = seen.state;
    VrpFrameInfo {
        frame: s.frame,
        timestamp_s: s.timestamp_s,
        status: status_of(seen.status) as i32,
        run_state: run_state(run) as i32,
        predicted: i32::from(s.predicted),
        in_view: i32::from(s.in_view),
        has_depth: i32::from(s.has_depth),
        mask_pixels: s.mask_pixels,
        position_innovation: s.position_innovation,
        rotation_innovation_deg: s.rotation_innovation_deg,
        capture_ms: s.latency.capture_ms,
        preprocess_ms: s.latency.preprocess_ms,
        inference_ms: s.latency.inference_ms,
        fit_ms: s.latency.fit_ms,
        filter_ms: s.latency.filter_ms,
        queue_ms: s.latency.queue_ms,
        total_ms: s.latency.total_ms,
        arrival_ns: seen.arrival_ns,
        dropped: s.dropped,
        processed: s.processed,
        age_s: seen.age_s,
    }
}

fn run_state(r: RunState) -> VrpRunState {
    match r {
        RunState::Stopped => VrpRunState::Stopped,
        RunState::Running => VrpRunState::Running,
        RunState::Ended => VrpRunState::Ended,
        RunState::Disconnected => VrpRunState::Disconnected,
        RunState::Failed => VrpRunState::Failed,
    }
}

/// Writes `weights` (NULL allowed when `capacity` is 0) and checks the capacity first.
fn write_weights(
    src: &[f32],
    weights: *mut f32,
    capacity: usize,
    out_count: *mut usize,
) -> Result<(), FfiError> {
    if capacity < src.len() {
        // SAFETY: checked non-null by the callers; writable by contract.
        unsafe { *out_count = src.len() };
        return Err(err(
            VrpStatus::BufferTooSmall,
            format!(
                "weights holds {capacity} floats, the prop has {}",
                src.len()
            ),
        ));
    }
    if !src.is_empty() {
        if weights.is_null() {
            return Err(err(VrpStatus::NullArgument, "weights is NULL"));
        }
        // SAFETY: `capacity >= src.len()` writable floats by contract.
        unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), weights, src.len()) };
    }
    // SAFETY: as above.
    unsafe { *out_count = src.len() };
    Ok(())
}

/// Copies the latest published state: the pose to `*pose`, the blend weights (in
/// [`vrp_prop_blendshape_name`] order, each in `[0, 1]`; Unity takes `100 * w`) to `weights`
/// of `capacity` floats with their count in `*out_count`, and, when `info` is not NULL, the
/// frame's details. Never waits for inference. `VRP_STATUS_NO_FRAME` before the first frame;
/// `VRP_STATUS_BUFFER_TOO_SMALL` (count in `*out_count`, nothing else written) when `capacity`
/// is short. Thread-safe with every call but [`vrp_tracker_free`].
///
/// # Safety
/// `tracker` NULL or live; `pose` and `out_count` NULL or writable; `weights` NULL or
/// `capacity` writable floats; `info` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_latest(
    tracker: *const VrpTracker,
    pose: *mut VrpPose,
    weights: *mut f32,
    capacity: usize,
    out_count: *mut usize,
    info: *mut VrpFrameInfo,
) -> VrpStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe { latest(tracker, None, pose, weights, capacity, out_count, info) }
}

/// As [`vrp_tracker_latest`], with the pose extrapolated by the filters to `time_ns` on the
/// library's clock ([`vrp_clock_now_ns`]; an engine passes its predicted display time): from
/// the frame's arrival, at most 0.1 s either side, beyond which the pose is the frame's, `valid`
/// is 0 and the status `VRP_TRACK_STATUS_STALE`. The weights are the frame's. Thread-safe as
/// `vrp_tracker_latest`.
///
/// # Safety
/// As [`vrp_tracker_latest`].
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_latest_at(
    tracker: *const VrpTracker,
    time_ns: u64,
    pose: *mut VrpPose,
    weights: *mut f32,
    capacity: usize,
    out_count: *mut usize,
    info: *mut VrpFrameInfo,
) -> VrpStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        latest(
            tracker,
            Some(time_ns),
            pose,
            weights,
            capacity,
            out_count,
            info,
        )
    }
}

/// Now on the library's monotonic clock, nanoseconds (since its first use in this process): the
/// clock of [`vrp_tracker_latest_at`]. Thread-safe.
#[no_mangle]
pub extern "C" fn vrp_clock_now_ns() -> u64 {
    std::panic::catch_unwind(crate::track::clock::now_ns).unwrap_or(0)
}

/// The body of [`vrp_tracker_latest`] and [`vrp_tracker_latest_at`].
///
/// # Safety
/// As [`vrp_tracker_latest`].
unsafe fn latest(
    tracker: *const VrpTracker,
    at: Option<u64>,
    pose: *mut VrpPose,
    weights: *mut f32,
    capacity: usize,
    out_count: *mut usize,
    info: *mut VrpFrameInfo,
) -> VrpStatus {
    let a = AssertUnwindSafe((tracker, pose, weights, out_count, info));
    boundary(move || {
        let (tracker, pose, weights, out_count, info) = *a;
        // SAFETY: NULL or live by contract.
        let Some(t) = (unsafe { tracker.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_latest: tracker is NULL",
            ));
        };
        if pose.is_null() || out_count.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_latest: pose or out_count is NULL",
            ));
        }
        let run = t.reader.run_state();
        t.reader.with_latest(|s| {
            let Some(seen) = s else {
                return Err(err(VrpStatus::NoFrame, "no frame has been tracked yet"));
            };
            let s = seen.state;
            write_weights(&s.weights, weights, capacity, out_count)?;
            let (position, rotation, valid, status) = match at {
                Some(t_ns) => seen.at(t_ns),
                None => (s.position, s.rotation, seen.valid, seen.status),
            };
            // SAFETY: checked non-null, writable by contract.
            unsafe {
                *pose = VrpPose {
                    position,
                    rotation,
                    valid: i32::from(valid),
                };
                if !info.is_null() {
                    let mut i = info_of(&seen, run);
                    i.status = status_of(status) as i32;
                    *info = i;
                }
            }
            Ok(())
        })
    })
}

/// The background threads' state as a [`VrpRunState`] value (`VRP_RUN_STATE_STOPPED` for a
/// NULL handle). Thread-safe.
///
/// # Safety
/// `tracker` NULL or live.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_run_state(tracker: *const VrpTracker) -> i32 {
    // SAFETY: NULL or live by contract.
    match unsafe { tracker.as_ref() } {
        Some(t) => std::panic::catch_unwind(AssertUnwindSafe(|| run_state(t.reader.run_state())))
            .unwrap_or(VrpRunState::Failed) as i32,
        None => VrpRunState::Stopped as i32,
    }
}

/// Copies the error that stopped the background threads (empty if none) like
/// [`vrp_prop_blendshape_name`]. Thread-safe.
///
/// # Safety
/// `tracker` NULL or live; `buf` NULL or `len` writable bytes; `out_len` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_error_message(
    tracker: *const VrpTracker,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> VrpStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        copy_tracker_string(
            tracker,
            buf,
            len,
            out_len,
            "vrp_tracker_error_message",
            |t| t.reader.last_error().unwrap_or_default(),
        )
    }
}

/// The body of the tracker's string getters: null checks, then `text(tracker)` copied out like
/// [`vrp_prop_blendshape_name`], inside the panic boundary.
///
/// # Safety
/// As the getters: `tracker` NULL or live; `buf` NULL or `len` writable bytes; `out_len` NULL
/// or writable.
unsafe fn copy_tracker_string(
    tracker: *const VrpTracker,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
    what: &str,
    text: impl FnOnce(&VrpTracker) -> String,
) -> VrpStatus {
    let a = AssertUnwindSafe((tracker, buf, out_len, text));
    boundary(move || {
        // The whole wrapper moves in (a closure would otherwise capture its fields one by one).
        let a = a;
        let AssertUnwindSafe((tracker, buf, out_len, text)) = a;
        // SAFETY: NULL or live by contract.
        let Some(t) = (unsafe { tracker.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                format!("{what}: tracker is NULL"),
            ));
        };
        if out_len.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                format!("{what}: out_len is NULL"),
            ));
        }
        copy_out(&text(t), buf, len, out_len)
    })
}

/// Writes where the tracker's network runs (a [`VrpExecutionProvider`] value) to
/// `*out_provider`: the provider its desc asked for, or `VRP_EXECUTION_PROVIDER_CPU` after a
/// fallback, whose reason [`vrp_tracker_provider_note`] gives. Thread-safe.
///
/// # Safety
/// `tracker` NULL or live; `out_provider` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_execution_provider(
    tracker: *const VrpTracker,
    out_provider: *mut i32,
) -> VrpStatus {
    let a = AssertUnwindSafe((tracker, out_provider));
    boundary(move || {
        let (tracker, out_provider) = *a;
        // SAFETY: NULL or live by contract.
        let Some(t) = (unsafe { tracker.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_execution_provider: tracker is NULL",
            ));
        };
        if out_provider.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_execution_provider: out_provider is NULL",
            ));
        }
        // SAFETY: checked non-null, writable by contract.
        unsafe { *out_provider = t.provider as i32 };
        Ok(())
    })
}

/// Copies why the tracker's network does not run on the provider its desc asked for (empty if
/// it does) like [`vrp_prop_blendshape_name`]. Thread-safe.
///
/// # Safety
/// `tracker` NULL or live; `buf` NULL or `len` writable bytes; `out_len` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_provider_note(
    tracker: *const VrpTracker,
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> VrpStatus {
    // SAFETY: the caller's contract, passed on.
    unsafe {
        copy_tracker_string(
            tracker,
            buf,
            len,
            out_len,
            "vrp_tracker_provider_note",
            |t| t.provider_note.clone(),
        )
    }
}

/// The true pose and weights of frame `frame` for a synthetic source (for tests and demos);
/// `VRP_STATUS_NOT_AVAILABLE` for other sources. Arguments as [`vrp_tracker_latest`].
///
/// # Safety
/// As [`vrp_tracker_latest`].
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_ground_truth(
    tracker: *const VrpTracker,
    frame: u64,
    pose: *mut VrpPose,
    weights: *mut f32,
    capacity: usize,
    out_count: *mut usize,
) -> VrpStatus {
    let a = AssertUnwindSafe((tracker, pose, weights, out_count));
    boundary(move || {
        let (tracker, pose, weights, out_count) = *a;
        // SAFETY: NULL or live by contract.
        let Some(t) = (unsafe { tracker.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_ground_truth: tracker is NULL",
            ));
        };
        if pose.is_null() || out_count.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_ground_truth: pose or out_count is NULL",
            ));
        }
        let gt = t.reader.ground_truth(frame).ok_or_else(|| {
            err(
                VrpStatus::NotAvailable,
                "ground truth exists only for the synthetic source",
            )
        })?;
        debug_assert_eq!(gt.weights.len(), 2 * t.components);
        write_weights(&gt.weights, weights, capacity, out_count)?;
        let q = gt.rotation;
        let t3 = gt.translation;
        // SAFETY: checked non-null, writable by contract.
        unsafe {
            *pose = VrpPose {
                position: [t3.x, t3.y, t3.z],
                rotation: [q.i, q.j, q.k, q.w],
                valid: 1,
            }
        };
        Ok(())
    })
}

/// Stops the tracker's threads and frees it; NULL is a no-op. Returns within 2 s, as
/// [`vrp_tracker_stop`].
///
/// # Safety
/// `tracker` NULL or a live handle from [`vrp_tracker_open`]; no call may use it concurrently
/// or afterwards.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_free(tracker: *mut VrpTracker) {
    // SAFETY: NULL or a live handle from `Box::into_raw`, by the caller's contract.
    unsafe { free_boxed(tracker) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_errors_keep_their_kind_across_the_boundary() {
        let cases = [
            (
                TrackError::Internal("a tracker thread panicked".into()),
                VrpStatus::Internal,
            ),
            (TrackError::State("running".into()), VrpStatus::WrongState),
            (
                TrackError::Invalid("every = 0".into()),
                VrpStatus::InvalidArgument,
            ),
            (
                TrackError::Capture(CaptureError::EndOfStream(3)),
                VrpStatus::EndOfStream,
            ),
        ];
        for (e, want) in cases {
            let text = e.to_string();
            let f = track_error(e);
            assert_eq!(f.status, want, "{text}");
            assert_eq!(f.message, text);
        }
    }
}
