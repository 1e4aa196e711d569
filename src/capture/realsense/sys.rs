//! The few librealsense calls that `realsense-rust` 1.3 does not wrap, behind safe types:
//! playback of a recording with real-time mode off (made before anything streams, then handed
//! to a pipeline, so no frame is dropped) and the align processing block as a `Send` value.
//! Everything else (frames, profiles, live pipelines) goes through realsense-rust in
//! `crate::capture::realsense`. The one module outside `crate::ffi` allowed `unsafe`: these are
//! calls out of Rust into librealsense, kept with the capture code that owns them (so `capture`
//! never depends on `ffi`, which depends on `capture`).
//!
//! Threading: each value is used by one thread at a time; librealsense objects may move between
//! threads (they are reference-counted C++ objects with internal locking), hence `Send`.
#![allow(unsafe_code)]

use realsense_rust::frame::CompositeFrame;
use realsense_sys as sys;
use std::ffi::CString;
use std::path::Path;
use std::ptr::NonNull;
use std::time::Duration;

/// Turns a librealsense error into its message (and frees it).
///
/// # Safety
/// `err` must be NULL or an error returned by librealsense, not yet freed.
unsafe fn take_error(err: *mut sys::rs2_error, what: &str) -> Result<(), String> {
    if err.is_null() {
        return Ok(());
    }
    // SAFETY: a live error object; its message is a NUL-terminated string it owns.
    let msg = unsafe {
        let m = sys::rs2_get_error_message(err);
        let s = if m.is_null() {
            "unknown error".to_string()
        } else {
            std::ffi::CStr::from_ptr(m).to_string_lossy().into_owned()
        };
        sys::rs2_free_error(err);
        s
    };
    Err(format!("{what}: {msg}"))
}

/// What [`Playback::next`] found.
pub enum Next {
    /// A frameset (owned; released when dropped).
    Frames(CompositeFrame),
    /// Nothing within the timeout, the recording still playing.
    Timeout,
    /// The recording has ended.
    End,
}

/// A recording played through a pipeline with real-time mode off.
pub struct Playback {
    ctx: NonNull<sys::rs2_context>,
    dev: NonNull<sys::rs2_device>,
    cfg: NonNull<sys::rs2_config>,
    pipe: NonNull<sys::rs2_pipeline>,
    profile: NonNull<sys::rs2_pipeline_profile>,
    pdev: NonNull<sys::rs2_device>,
}

// SAFETY: the handles are owned by this value alone and librealsense allows using them from any
// one thread at a time.
unsafe impl Send for Playback {}

fn non_null<T>(p: *mut T, what: &str) -> Result<NonNull<T>, String> {
    NonNull::new(p).ok_or_else(|| format!("{what} returned NULL"))
}

impl Playback {
    /// Opens `path` (`.bag` or `.db3`) with every recorded stream enabled.
    pub fn open(path: &Path) -> Result<Playback, String> {
        let file = CString::new(path.to_string_lossy().as_bytes())
            .map_err(|_| format!("{}: the path contains a NUL byte", path.display()))?;
        let mut err = std::ptr::null_mut();
        // SAFETY: plain librealsense C calls; every pointer passed is live, every error checked
        // before the result is used; partially built state is released on failure.
        unsafe {
            let ctx = sys::rs2_create_context(sys::RS2_API_VERSION as i32, &mut err);
            take_error(err, "rs2_create_context")?;
            let ctx = non_null(ctx, "rs2_create_context")?;
            let fail_ctx = |e: String| {
                sys::rs2_delete_context(ctx.as_ptr());
                e
            };
            let dev = sys::rs2_context_add_device(ctx.as_ptr(), file.as_ptr(), &mut err);
            take_error(err, &format!("opening {}", path.display())).map_err(fail_ctx)?;
            let dev = non_null(dev, "rs2_context_add_device").map_err(fail_ctx)?;
            let fail_dev = |e: String| {
                sys::rs2_delete_device(dev.as_ptr());
                sys::rs2_delete_context(ctx.as_ptr());
                e
            };
            sys::rs2_playback_device_set_real_time(dev.as_ptr(), 0, &mut err);
            take_error(err, "rs2_playback_device_set_real_time").map_err(fail_dev)?;
            let cfg = sys::rs2_create_config(&mut err);
            take_error(err, "rs2_create_config").map_err(fail_dev)?;
            let cfg = non_null(cfg, "rs2_create_config").map_err(fail_dev)?;
            let fail_cfg = |e: String| {
                sys::rs2_delete_config(cfg.as_ptr());
                fail_dev(e)
            };
            sys::rs2_config_enable_all_stream(cfg.as_ptr(), &mut err);
            take_error(err, "rs2_config_enable_all_stream").map_err(fail_cfg)?;
            let pipe = sys::rs2_create_pipeline(ctx.as_ptr(), &mut err);
            take_error(err, "rs2_create_pipeline").map_err(fail_cfg)?;
            let pipe = non_null(pipe, "rs2_create_pipeline").map_err(fail_cfg)?;
            let fail_pipe = |e: String| {
                sys::rs2_delete_pipeline(pipe.as_ptr());
                fail_cfg(e)
            };
            sys::rs2_pipeline_set_device(pipe.as_ptr(), dev.as_ptr(), &mut err);
            take_error(err, "rs2_pipeline_set_device").map_err(fail_pipe)?;
            let profile =
                sys::rs2_pipeline_start_with_config(pipe.as_ptr(), cfg.as_ptr(), &mut err);
            take_error(err, &format!("starting playback of {}", path.display()))
                .map_err(fail_pipe)?;
            let profile = non_null(profile, "rs2_pipeline_start_with_config").map_err(fail_pipe)?;
            let pdev = sys::rs2_pipeline_profile_get_device(profile.as_ptr(), &mut err);
            let pdev = take_error(err, "rs2_pipeline_profile_get_device")
                .and_then(|()| non_null(pdev, "rs2_pipeline_profile_get_device"));
            let pdev = match pdev {
                Ok(p) => p,
                Err(e) => {
                    let mut e2 = std::ptr::null_mut();
                    sys::rs2_pipeline_stop(pipe.as_ptr(), &mut e2);
                    let _ = take_error(e2, "stop");
                    sys::rs2_delete_pipeline_profile(profile.as_ptr());
                    return Err(fail_pipe(e));
                }
            };
            Ok(Playback {
                ctx,
                dev,
                cfg,
                pipe,
                profile,
                pdev,
            })
        }
    }

    /// The next frameset, waiting at most `timeout`.
    pub fn next(&mut self, timeout: Duration) -> Result<Next, String> {
        let ms = u32::try_from(timeout.as_millis()).unwrap_or(u32::MAX);
        let mut err = std::ptr::null_mut();
        let mut frame = std::ptr::null_mut();
        // SAFETY: live pipeline and device; the frame, when returned, is owned by us and handed
        // to realsense-rust, which releases it.
        unsafe {
            let got =
                sys::rs2_pipeline_try_wait_for_frames(self.pipe.as_ptr(), &mut frame, ms, &mut err);
            take_error(err, "rs2_pipeline_try_wait_for_frames")?;
            if got != 0 {
                if let Some(f) = NonNull::new(frame) {
                    return Ok(Next::Frames(CompositeFrame::from(f)));
                }
            }
            let st = sys::rs2_playback_device_get_current_status(self.pdev.as_ptr(), &mut err);
            take_error(err, "rs2_playback_device_get_current_status")?;
            if st == sys::rs2_playback_status_RS2_PLAYBACK_STATUS_STOPPED {
                Ok(Next::End)
            } else {
                Ok(Next::Timeout)
            }
        }
    }
}

impl Drop for Playback {
    fn drop(&mut self) {
        let mut err = std::ptr::null_mut();
        // SAFETY: every handle is live and owned; released once, in reverse order of creation.
        unsafe {
            sys::rs2_pipeline_stop(self.pipe.as_ptr(), &mut err);
            let _ = take_error(err, "rs2_pipeline_stop");
            sys::rs2_delete_device(self.pdev.as_ptr());
            sys::rs2_delete_pipeline_profile(self.profile.as_ptr());
            sys::rs2_delete_pipeline(self.pipe.as_ptr());
            sys::rs2_delete_config(self.cfg.as_ptr());
            sys::rs2_delete_device(self.dev.as_ptr());
            sys::rs2_delete_context(self.ctx.as_ptr());
        }
    }
}

/// librealsense's align block (depth resampled into the colour camera's view), `Send`.
pub struct AlignToColour {
    block: NonNull<sys::rs2_processing_block>,
    queue: NonNull<sys::rs2_frame_queue>,
}

// SAFETY: owned handles; librealsense's processing blocks lock internally.
unsafe impl Send for AlignToColour {}

impl AlignToColour {
    /// A block aligning depth to the colour stream.
    pub fn new() -> Result<AlignToColour, String> {
        let mut err = std::ptr::null_mut();
        // SAFETY: plain C calls, errors checked, partial state released on failure.
        unsafe {
            let block = sys::rs2_create_align(sys::rs2_stream_RS2_STREAM_COLOR, &mut err);
            take_error(err, "rs2_create_align")?;
            let block = non_null(block, "rs2_create_align")?;
            let queue = sys::rs2_create_frame_queue(1, &mut err);
            if let Err(e) = take_error(err, "rs2_create_frame_queue") {
                sys::rs2_delete_processing_block(block.as_ptr());
                return Err(e);
            }
            let Some(queue) = NonNull::new(queue) else {
                sys::rs2_delete_processing_block(block.as_ptr());
                return Err("rs2_create_frame_queue returned NULL".into());
            };
            sys::rs2_start_processing_queue(block.as_ptr(), queue.as_ptr(), &mut err);
            if let Err(e) = take_error(err, "rs2_start_processing_queue") {
                sys::rs2_delete_frame_queue(queue.as_ptr());
                sys::rs2_delete_processing_block(block.as_ptr());
                return Err(e);
            }
            Ok(AlignToColour { block, queue })
        }
    }

    /// Aligns a frameset (consumed) and returns the aligned one.
    pub fn process(
        &mut self,
        frames: CompositeFrame,
        timeout: Duration,
    ) -> Result<CompositeFrame, String> {
        let ms = u32::try_from(timeout.as_millis()).unwrap_or(u32::MAX);
        let mut err = std::ptr::null_mut();
        // SAFETY: `rs2_process_frame` takes ownership of the frame: realsense-rust's wrapper
        // gives its reference up (`get_owned_raw`), so the frame is released exactly once.
        unsafe {
            let raw = frames.get_owned_raw();
            sys::rs2_process_frame(self.block.as_ptr(), raw.as_ptr(), &mut err);
            take_error(err, "rs2_process_frame (align)")?;
            let out = sys::rs2_wait_for_frame(self.queue.as_ptr(), ms, &mut err);
            take_error(err, "rs2_wait_for_frame (align)")?;
            let out = non_null(out, "rs2_wait_for_frame (align)")?;
            Ok(CompositeFrame::from(out))
        }
    }
}

impl Drop for AlignToColour {
    fn drop(&mut self) {
        // SAFETY: owned handles, released once.
        unsafe {
            sys::rs2_delete_processing_block(self.block.as_ptr());
            sys::rs2_delete_frame_queue(self.queue.as_ptr());
        }
    }
}
