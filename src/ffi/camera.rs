//! The C API of a camera shared by several trackers ([`crate::track::camera`]).

use super::api::{
    err, free_boxed, spec_of, track_error, TrackingDesc, VrpProp, VrpSourceDesc, VrpTracker,
};
use super::{boundary, FfiError, VrpStatus};
use crate::track::{Camera, Tracker};
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::time::Duration;

/// A camera that several trackers share (opaque): one capture thread feeds every tracker
/// started on it. Threading: every call on it may come from any thread at once; trackers
/// keep the camera open, so [`vrp_camera_free`] may come before theirs (the capture stops
/// when the last of them stops).
pub struct VrpCamera {
    camera: Camera,
    tracking: TrackingDesc,
    lossless: bool,
}

/// How long the shared capture waits for a frame.
const FRAME_TIMEOUT: Duration = Duration::from_secs(2);

fn camera_open_impl(d: &VrpSourceDesc) -> Result<Box<VrpCamera>, FfiError> {
    let spec = spec_of(d)?;
    let tracking = TrackingDesc::of(d);
    let camera = Camera::open(&spec, FRAME_TIMEOUT).map_err(track_error)?;
    Ok(Box::new(VrpCamera {
        camera,
        tracking,
        lossless: !spec.is_live(),
    }))
}

/// Opens the camera `*source` into `*out_camera` for trackers to share
/// ([`vrp_tracker_open_on_camera`]); the descriptor's tracking fields (`every`, `threads`,
/// `depth_fit`, `fit_points`) apply to every tracker opened on it. A RealSense camera, a
/// recording or an image folder is opened now (errors as [`super::vrp_tracker_open`]'s). A
/// synthetic camera renders one scene of the props of the trackers opened on it, in that order,
/// made when the first of them starts: open them all before starting any. Free it with
/// [`vrp_camera_free`]. Thread-safe.
///
/// # Safety
/// `source` NULL or a valid descriptor whose `path` is NULL or NUL-terminated; `out_camera`
/// NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_camera_open(
    source: *const VrpSourceDesc,
    out_camera: *mut *mut VrpCamera,
) -> VrpStatus {
    let a = AssertUnwindSafe((source, out_camera));
    boundary(move || {
        let (source, out_camera) = *a;
        // SAFETY: NULL or valid by contract.
        let Some(d) = (unsafe { source.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_camera_open: source is NULL",
            ));
        };
        if out_camera.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_camera_open: out_camera is NULL",
            ));
        }
        let c = camera_open_impl(d)?;
        // SAFETY: checked non-null, writable by contract.
        unsafe { *out_camera = Box::into_raw(c) };
        Ok(())
    })
}

fn open_on_camera_impl(prop: &VrpProp, camera: &VrpCamera) -> Result<Box<VrpTracker>, FfiError> {
    let prop = Arc::clone(&prop.inner);
    let opt = camera.tracking.options(&prop, camera.lossless)?;
    let t = Tracker::on_camera(prop, &camera.camera, opt).map_err(track_error)?;
    Ok(VrpTracker::of(t))
}

/// Opens a tracker of `prop` on the shared `camera` into `*out_tracker` (stopped: call
/// [`super::vrp_tracker_start`]; [`super::vrp_tracker_step`] answers `VRP_STATUS_WRONG_STATE`,
/// the camera's thread reads the frames). Each tracker has its own inference thread; the props
/// are told apart by palette and depth. `VRP_STATUS_WRONG_STATE` on a synthetic camera whose
/// scene already started; at most 8 trackers a camera. Free it with
/// [`super::vrp_tracker_free`]. Thread-safe.
///
/// # Safety
/// `prop` and `camera` NULL or live; `out_tracker` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_tracker_open_on_camera(
    prop: *const VrpProp,
    camera: *const VrpCamera,
    out_tracker: *mut *mut VrpTracker,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, camera, out_tracker));
    boundary(move || {
        let (prop, camera, out_tracker) = *a;
        // SAFETY: NULL or live by contract.
        let (Some(p), Some(c)) = (unsafe { prop.as_ref() }, unsafe { camera.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_open_on_camera: prop or camera is NULL",
            ));
        };
        if out_tracker.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_tracker_open_on_camera: out_tracker is NULL",
            ));
        }
        let t = open_on_camera_impl(p, c)?;
        // SAFETY: checked non-null, writable by contract.
        unsafe { *out_tracker = Box::into_raw(t) };
        Ok(())
    })
}

/// Releases the caller's handle of the camera; NULL is a no-op. Returns at once: the trackers
/// opened on it keep it open until they are freed. The camera is closed when the last of them
/// is.
///
/// # Safety
/// `camera` NULL or a live handle from [`vrp_camera_open`]; no call may use it concurrently or
/// afterwards.
#[no_mangle]
pub unsafe extern "C" fn vrp_camera_free(camera: *mut VrpCamera) {
    // SAFETY: NULL or a live handle from `Box::into_raw`, by the caller's contract.
    unsafe { free_boxed(camera) }
}
