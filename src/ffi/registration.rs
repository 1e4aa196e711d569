//! The C API of the camera-to-world registration ([`crate::track::registration`]).

use super::api::{err, free_boxed, VrpPose};
use super::{boundary, VrpStatus};
use crate::track::registration::Registration;
use std::panic::AssertUnwindSafe;

/// Point pairs for registering the camera to the world (opaque). Threading: any thread, one
/// call at a time per handle (`add_pair` and `solve` take an internal lock, so concurrent calls
/// are safe but serialised).
pub struct VrpRegistration {
    inner: parking_lot::Mutex<Registration>,
}

/// A new, empty registration into `*out`; free it with [`vrp_registration_free`].
///
/// # Safety
/// `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_registration_new(out: *mut *mut VrpRegistration) -> VrpStatus {
    let a = AssertUnwindSafe(out);
    boundary(move || {
        let out = *a;
        if out.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_registration_new: out is NULL",
            ));
        }
        let r = Box::new(VrpRegistration {
            inner: parking_lot::Mutex::new(Registration::new()),
        });
        // SAFETY: checked non-null; writable by contract.
        unsafe { *out = Box::into_raw(r) };
        Ok(())
    })
}

/// Adds a pair: the prop's tracked position (`camera_point`, metres, the camera frame in the
/// engine's handedness) and the same point in the world (`world_point`, metres). Errors:
/// `VRP_STATUS_INVALID_ARGUMENT` for a non-finite point or over 100,000 pairs.
///
/// # Safety
/// `r` NULL or live; the points NULL or 3 readable floats each.
#[no_mangle]
pub unsafe extern "C" fn vrp_registration_add_pair(
    r: *mut VrpRegistration,
    camera_point: *const f32,
    world_point: *const f32,
) -> VrpStatus {
    let a = AssertUnwindSafe((r, camera_point, world_point));
    boundary(move || {
        let (r, c, w) = *a;
        // SAFETY: NULL or live by contract.
        let Some(r) = (unsafe { r.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_registration_add_pair: r is NULL",
            ));
        };
        if c.is_null() || w.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_registration_add_pair: a point is NULL",
            ));
        }
        // SAFETY: 3 readable floats each, by contract.
        let (c, w) = unsafe { (*c.cast::<[f32; 3]>(), *w.cast::<[f32; 3]>()) };
        r.inner
            .lock()
            .add(c, w)
            .map_err(|e| err(VrpStatus::InvalidArgument, e.to_string()))
    })
}

/// Solves for the camera's pose in the world, `world = R * camera + t` (`camera_to_world`:
/// `position` = t, `rotation` = R as a quaternion, `valid` = 1) and the RMS distance of the
/// pairs that agree (`*rms_m`, metres; wrong pairs, over 1 cm off, are left out). Errors:
/// `VRP_STATUS_INVALID_ARGUMENT` with fewer than 3 pairs, pairs on one line, or no 3 that agree.
/// Outputs are written only on success.
///
/// # Safety
/// `r` NULL or live; `camera_to_world` and `rms_m` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_registration_solve(
    r: *const VrpRegistration,
    camera_to_world: *mut VrpPose,
    rms_m: *mut f32,
) -> VrpStatus {
    let a = AssertUnwindSafe((r, camera_to_world, rms_m));
    boundary(move || {
        let (r, out, rms) = *a;
        // SAFETY: NULL or live by contract.
        let Some(r) = (unsafe { r.as_ref() }) else {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_registration_solve: r is NULL",
            ));
        };
        if out.is_null() || rms.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_registration_solve: camera_to_world or rms_m is NULL",
            ));
        }
        let s = r
            .inner
            .lock()
            .solve()
            .map_err(|e| err(VrpStatus::InvalidArgument, e.to_string()))?;
        let q = nalgebra::UnitQuaternion::from_matrix(&s.transform.rotation);
        let t = s.transform.translation;
        // SAFETY: checked non-null; writable by contract.
        unsafe {
            *out = VrpPose {
                position: [t.x as f32, t.y as f32, t.z as f32],
                rotation: [q.i as f32, q.j as f32, q.k as f32, q.w as f32],
                valid: 1,
            };
            *rms = s.rms_m as f32;
        }
        Ok(())
    })
}

/// Frees a registration; NULL is a no-op.
///
/// # Safety
/// `r` NULL or a live handle from [`vrp_registration_new`]; not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn vrp_registration_free(r: *mut VrpRegistration) {
    // SAFETY: NULL or a live handle from `Box::into_raw`, by the caller's contract.
    unsafe { free_boxed(r) }
}
