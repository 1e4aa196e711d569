//! The C ABI: with `capture::realsense::sys` (the outbound calls into librealsense that
//! realsense-rust does not wrap) the only module allowed `unsafe`. Header: `include/vrprops.h` (cbindgen,
//! `cbindgen.toml`); a test fails when the committed header is stale.
//!
//! Rules every export follows (see `docs/design.md`): a thin wrapper over a safe `_impl` returning
//! `Result`, run inside [`boundary`] (a `catch_unwind`, so a panic never crosses into the host
//! engine), null pointers give [`VrpStatus::NullArgument`], out-parameters are written only on
//! success (and the needed size on [`VrpStatus::BufferTooSmall`]), and a failure leaves a message
//! for [`vrp_last_error_message`] on the calling thread.
//!
//! Threading: the functions here touch no shared state; the last-error message is per thread.
//! The handle types and their thread rules: `VrpProp` and `VrpTracker` in [`api`], `VrpCamera`
//! in [`camera`], `VrpRegistration` in [`registration`].
#![allow(unsafe_code)]

mod api;
mod camera;
mod mesh;
mod registration;
pub use api::*;
pub use camera::*;
pub use mesh::*;
pub use registration::*;

use std::cell::RefCell;
use std::ffi::c_char;
use std::panic::{catch_unwind, AssertUnwindSafe, UnwindSafe};

/// Version of the C ABI. Bumped on any incompatible change to an exported signature or struct;
/// bindings (C#) refuse a library whose version differs from the one they were generated for.
pub const VRP_ABI_VERSION: u32 = 6;

/// Status codes returned by every C function that can fail. The numbers are fixed: new codes get
/// new numbers, and retired numbers are never reused.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VrpStatus {
    /// Success.
    Ok = 0,
    /// A required pointer argument was NULL.
    NullArgument = 1,
    /// A caller buffer is too small; the needed size was written to the size out-parameter.
    BufferTooSmall = 2,
    /// An argument is out of range or malformed (e.g. a path that is not UTF-8).
    InvalidArgument = 3,
    /// A file could not be read or written.
    Io = 4,
    /// A file's content is malformed or unsupported.
    Format = 5,
    /// Nothing has been tracked yet (no frame processed).
    NoFrame = 6,
    /// Not available for this object or in this build (e.g. ground truth of a camera source).
    NotAvailable = 7,
    /// The call does not fit the object's state (start while running, step while running).
    WrongState = 8,
    /// ONNX Runtime is missing or failed (the message says what to install).
    Runtime = 9,
    /// The capture device failed (timeout, disconnection).
    Capture = 10,
    /// The source has no more frames (a recording's end, a finite synthetic run).
    EndOfStream = 11,
    /// A failure inside vrprops, not caused by the arguments: a Rust panic caught at the
    /// boundary, a worker thread that could not start or that panicked. A bug or an exhausted
    /// system; please report it if it repeats.
    Internal = 99,
}

/// An error inside an `_impl`: the status to return and the message to keep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FfiError {
    /// The status code.
    pub status: VrpStatus,
    /// What went wrong, where, and what to do.
    pub message: String,
}

impl FfiError {
    /// An error with `status` and `message`.
    pub fn new(status: VrpStatus, message: impl Into<String>) -> FfiError {
        FfiError {
            status,
            message: message.into(),
        }
    }
}

thread_local! {
    static LAST_ERROR: RefCell<String> = const { RefCell::new(String::new()) };
}

fn set_last_error(message: &str) {
    LAST_ERROR.with(|e| {
        let mut e = e.borrow_mut();
        e.clear();
        e.push_str(message);
    });
}

/// Runs `f` so that no panic escapes, turning its error into a status and a last-error message.
pub fn boundary(f: impl FnOnce() -> Result<(), FfiError> + UnwindSafe) -> VrpStatus {
    match catch_unwind(f) {
        Ok(Ok(())) => VrpStatus::Ok,
        Ok(Err(e)) => {
            set_last_error(&e.message);
            e.status
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_last_error(&format!(
                "internal error in vrprops (please report it): {what}"
            ));
            VrpStatus::Internal
        }
    }
}

/// The ABI version this library implements ([`VRP_ABI_VERSION`]). Thread-safe.
#[no_mangle]
pub extern "C" fn vrp_abi_version() -> u32 {
    VRP_ABI_VERSION
}

static VERSION: &[u8] = concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes();

/// The library version as a static NUL-terminated UTF-8 string (e.g. `"0.1.0"`); never NULL,
/// never freed by the caller. Thread-safe.
#[no_mangle]
pub extern "C" fn vrp_version() -> *const c_char {
    VERSION.as_ptr().cast()
}

/// Copies `message` plus a NUL into `buf`; returns the byte count written without the NUL, or
/// `Err(needed)` with the size needed including the NUL.
fn copy_c_string(message: &str, buf: &mut [u8]) -> Result<usize, usize> {
    let needed = message.len() + 1;
    if buf.len() < needed {
        return Err(needed);
    }
    buf[..message.len()].copy_from_slice(message.as_bytes());
    buf[message.len()] = 0;
    Ok(message.len())
}

fn last_error_message_impl(buf: Option<&mut [u8]>) -> Result<usize, usize> {
    LAST_ERROR.with(|e| copy_c_string(&e.borrow(), buf.unwrap_or(&mut [])))
}

/// Copies the calling thread's last error message (UTF-8, NUL-terminated; empty if no call on
/// this thread has failed yet) into `buf` of `len` bytes and writes its length without the NUL
/// to `*out_len`. When `len` is too small (or `buf` is NULL), returns
/// `VRP_STATUS_BUFFER_TOO_SMALL` and writes the needed size, NUL included, to `*out_len`.
/// Reading the message does not change it. Thread-safe: each thread has its own message.
///
/// # Safety
/// `buf` must be NULL or point to `len` writable bytes; `out_len` must point to a writable
/// `size_t`.
#[no_mangle]
pub unsafe extern "C" fn vrp_last_error_message(
    buf: *mut c_char,
    len: usize,
    out_len: *mut usize,
) -> VrpStatus {
    if out_len.is_null() {
        // Do not overwrite the message the caller is trying to read.
        return VrpStatus::NullArgument;
    }
    // Never a slice longer than what may be written (a `len` of SIZE_MAX is not a size).
    let len = len.min(LAST_ERROR.with(|e| e.borrow().len()) + 1);
    let slice = if buf.is_null() {
        None
    } else {
        // SAFETY: the caller guarantees `buf` points to `len` (or more) writable bytes.
        Some(unsafe { std::slice::from_raw_parts_mut(buf.cast::<u8>(), len) })
    };
    // A panic would leave the caller buffer half-written at worst, which is never read on failure.
    match catch_unwind(AssertUnwindSafe(move || last_error_message_impl(slice))) {
        Ok(Ok(n)) => {
            // SAFETY: checked non-null above; the caller guarantees it is writable.
            unsafe { *out_len = n };
            VrpStatus::Ok
        }
        Ok(Err(needed)) => {
            // SAFETY: as above.
            unsafe { *out_len = needed };
            VrpStatus::BufferTooSmall
        }
        Err(_) => VrpStatus::Internal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_last_error() -> (VrpStatus, String) {
        let mut n = 0usize;
        let s = unsafe { vrp_last_error_message(std::ptr::null_mut(), 0, &mut n) };
        assert_eq!(s, VrpStatus::BufferTooSmall);
        let mut buf = vec![0u8; n];
        let mut m = 0usize;
        let s = unsafe { vrp_last_error_message(buf.as_mut_ptr().cast(), buf.len(), &mut m) };
        assert_eq!(m + 1, n);
        (s, String::from_utf8(buf[..m].to_vec()).unwrap())
    }

    #[test]
    fn boundary_maps_errors_and_panics() {
        assert_eq!(boundary(|| Ok(())), VrpStatus::Ok);
        assert_eq!(
            boundary(|| Err(FfiError::new(VrpStatus::Io, "cannot read 'x'"))),
            VrpStatus::Io
        );
        assert_eq!(
            read_last_error(),
            (VrpStatus::Ok, "cannot read 'x'".to_string())
        );
        let s = boundary(|| panic!("boom"));
        assert_eq!(s, VrpStatus::Internal);
        assert!(read_last_error().1.contains("boom"));
    }

    #[test]
    fn last_error_is_per_thread_and_short_buffers_report_size() {
        boundary(|| Err(FfiError::new(VrpStatus::Format, "main thread")));
        std::thread::spawn(|| assert_eq!(read_last_error().1, ""))
            .join()
            .unwrap();
        let mut small = [0x55u8; 4];
        let mut n = 0usize;
        let s = unsafe { vrp_last_error_message(small.as_mut_ptr().cast(), small.len(), &mut n) };
        assert_eq!((s, n), (VrpStatus::BufferTooSmall, "main thread".len() + 1));
        assert_eq!(small, [0x55; 4], "nothing written to a short buffer");
        assert_eq!(
            unsafe { vrp_last_error_message(small.as_mut_ptr().cast(), 4, std::ptr::null_mut()) },
            VrpStatus::NullArgument
        );
    }

    #[test]
    fn version_strings() {
        assert_eq!(vrp_abi_version(), VRP_ABI_VERSION);
        let v = unsafe { std::ffi::CStr::from_ptr(vrp_version()) };
        assert_eq!(v.to_str().unwrap(), env!("CARGO_PKG_VERSION"));
    }
}
