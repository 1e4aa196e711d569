//! Intel RealSense cameras and recordings through `realsense-rust` (feature `realsense`; needs
//! librealsense >= 2.56 installed, or the test-only copy `scripts/setup-realsense.sh` makes).
//!
//! - Camera: colour RGB8 and depth Z16 at 848x480 and 30 or 60 fps, by serial number or the
//!   first camera found; depth is aligned to colour by librealsense's align block; the colour
//!   intrinsics are read from the device. A disconnection is reported as
//!   [`CaptureError::Disconnected`] and [`FrameSource::reopen`] restarts the stream once a
//!   camera with that serial is back.
//! - Recordings (`.bag`, `.db3`): played with real-time mode off, so no frame is dropped.
//!   Depth recorded already aligned (same size and intrinsics as colour) is passed through
//!   untouched; otherwise it is aligned like a live stream.

use super::{CaptureError, CaptureFrame, FrameSource};
use crate::camera::{Distortion, Intrinsics};
mod sys;
use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, CompositeFrame, DepthFrame, PixelKind};
use realsense_rust::kind::{Rs2CameraInfo, Rs2Format, Rs2StreamKind};
use realsense_rust::pipeline::{ActivePipeline, InactivePipeline};
use realsense_rust::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Duration;
use sys::{AlignToColour, Next, Playback};

enum Inner {
    Camera(ActivePipeline),
    Recording(Playback),
    /// Between a disconnection and a successful reopen.
    Closed,
}

/// A RealSense camera or recording. Threading: `Send`, one user at a time.
pub struct RealSenseSource {
    inner: Inner,
    align: Option<AlignToColour>,
    serial: Option<String>,
    /// The serial of the camera actually opened (the first one when `serial` is `None`).
    opened_serial: Option<String>,
    path: Option<PathBuf>,
    fps: u32,
    next: u64,
}

impl std::fmt::Debug for RealSenseSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe())
    }
}

/// Colour and depth size of the camera stream.
const WIDTH: usize = 848;
const HEIGHT: usize = 480;

/// Whether a camera with `serial` (any camera for `None`) is connected.
fn present(ctx: &Context, serial: Option<&str>) -> bool {
    ctx.query_devices(Default::default()).iter().any(|d| {
        serial.is_none_or(|s| {
            d.info(Rs2CameraInfo::SerialNumber)
                .is_some_and(|v| v.to_string_lossy() == s)
        })
    })
}

fn start_camera(serial: Option<&str>, fps: u32) -> Result<ActivePipeline, CaptureError> {
    let ctx = Context::new()
        .map_err(|e| CaptureError::Disconnected(format!("librealsense context: {e}")))?;
    let found = present(&ctx, serial);
    if !found {
        return Err(CaptureError::Disconnected(match serial {
            Some(s) => format!("no RealSense camera with serial {s} is connected"),
            None => "no RealSense camera is connected".into(),
        }));
    }
    let mut cfg = Config::new();
    let err =
        |e: &dyn std::fmt::Display| CaptureError::Invalid(format!("RealSense configuration: {e}"));
    if let Some(s) = serial {
        let c = std::ffi::CString::new(s).map_err(|e| err(&e))?;
        cfg.enable_device_from_serial(&c).map_err(|e| err(&e))?;
    }
    cfg.enable_stream(
        Rs2StreamKind::Color,
        None,
        WIDTH,
        HEIGHT,
        Rs2Format::Rgb8,
        fps as usize,
    )
    .map_err(|e| err(&e))?
    .enable_stream(
        Rs2StreamKind::Depth,
        None,
        WIDTH,
        HEIGHT,
        Rs2Format::Z16,
        fps as usize,
    )
    .map_err(|e| err(&e))?;
    let pipe = InactivePipeline::try_from(&ctx).map_err(|e| err(&e))?;
    pipe.start(Some(cfg))
        .map_err(|e| CaptureError::Disconnected(format!("starting the camera: {e}")))
}

impl RealSenseSource {
    /// Opens a camera (`serial`, or the first one) streaming at `fps` (30 or 60).
    pub fn open_camera(serial: Option<&str>, fps: u32) -> Result<RealSenseSource, CaptureError> {
        if fps != 30 && fps != 60 {
            return Err(CaptureError::Invalid(format!(
                "{fps} fps: the D435 streams 848x480 at 30 or 60"
            )));
        }
        let pipe = start_camera(serial, fps)?;
        let opened_serial = pipe
            .profile()
            .device()
            .info(Rs2CameraInfo::SerialNumber)
            .map(|v| v.to_string_lossy().into_owned());
        Ok(RealSenseSource {
            inner: Inner::Camera(pipe),
            align: None,
            serial: serial.map(str::to_string),
            opened_serial,
            path: None,
            fps,
            next: 0,
        })
    }

    /// Opens a recording for playback without real-time pacing.
    pub fn open_recording(path: &Path) -> Result<RealSenseSource, CaptureError> {
        if !path.is_file() {
            return Err(CaptureError::Io {
                path: path.to_path_buf(),
                message: "no such recording".into(),
            });
        }
        let p = Playback::open(path).map_err(|message| CaptureError::Format {
            path: path.to_path_buf(),
            message,
        })?;
        Ok(RealSenseSource {
            inner: Inner::Recording(p),
            align: None,
            serial: None,
            opened_serial: None,
            path: Some(path.to_path_buf()),
            fps: 30,
            next: 0,
        })
    }

    fn convert(
        &mut self,
        fs: CompositeFrame,
        timeout: Duration,
    ) -> Result<CaptureFrame, CaptureError> {
        let bad = |m: String| CaptureError::Format {
            path: self.path.clone().unwrap_or_else(|| PathBuf::from("camera")),
            message: m,
        };
        let needs_align = {
            let colour: Vec<ColorFrame> = fs.frames_of_type();
            let depth: Vec<DepthFrame> = fs.frames_of_type();
            match (colour.first(), depth.first()) {
                (Some(c), Some(d)) => {
                    let ci = c
                        .stream_profile()
                        .intrinsics()
                        .map_err(|e| bad(e.to_string()))?;
                    let di = d
                        .stream_profile()
                        .intrinsics()
                        .map_err(|e| bad(e.to_string()))?;
                    (
                        ci.0.width,
                        ci.0.height,
                        ci.0.fx,
                        ci.0.fy,
                        ci.0.ppx,
                        ci.0.ppy,
                    ) != (
                        di.0.width,
                        di.0.height,
                        di.0.fx,
                        di.0.fy,
                        di.0.ppx,
                        di.0.ppy,
                    )
                }
                (Some(_), None) => false,
                (None, _) => return Err(bad("a frameset without a colour frame".into())),
            }
        };
        let fs = if needs_align {
            if self.align.is_none() {
                self.align = Some(AlignToColour::new().map_err(CaptureError::Invalid)?);
            }
            match &mut self.align {
                Some(a) => a.process(fs, timeout).map_err(CaptureError::Invalid)?,
                None => fs,
            }
        } else {
            fs
        };
        let colour: Vec<ColorFrame> = fs.frames_of_type();
        let depth: Vec<DepthFrame> = fs.frames_of_type();
        let c = colour
            .first()
            .ok_or_else(|| bad("no colour frame after alignment".into()))?;
        if c.stream_profile().format() != Rs2Format::Rgb8 {
            return Err(bad(format!(
                "colour format {:?}: vrprops reads RGB8",
                c.stream_profile().format()
            )));
        }
        let (w, h) = (c.width(), c.height());
        let n = w
            .checked_mul(h)
            .filter(|&n| n > 0 && n <= 16_777_216)
            .ok_or_else(|| bad(format!("{w}x{h} colour frame")))?;
        let mut rgb = Vec::new();
        rgb.try_reserve_exact(3 * n)
            .map_err(|e| bad(e.to_string()))?;
        for y in 0..h {
            for x in 0..w {
                match c.get_unchecked(x, y) {
                    PixelKind::Bgr8 { r, g, b } | PixelKind::Rgb8 { r, g, b } => {
                        rgb.extend_from_slice(&[*r, *g, *b])
                    }
                    other => return Err(bad(format!("unexpected colour pixel {other:?}"))),
                }
            }
        }
        let (depth, depth_scale) = match depth.first() {
            Some(d) if d.width() == w && d.height() == h => {
                let mut v = Vec::new();
                v.try_reserve_exact(n).map_err(|e| bad(e.to_string()))?;
                for y in 0..h {
                    for x in 0..w {
                        match d.get_unchecked(x, y) {
                            PixelKind::Z16 { depth } => v.push(*depth),
                            other => return Err(bad(format!("unexpected depth pixel {other:?}"))),
                        }
                    }
                }
                (v, d.depth_units().map_err(|e| bad(e.to_string()))?)
            }
            Some(d) => {
                return Err(bad(format!(
                    "depth {}x{} after alignment, colour {w}x{h}",
                    d.width(),
                    d.height()
                )))
            }
            None => (Vec::new(), crate::camera::D435_DEPTH_SCALE),
        };
        let ki = c
            .stream_profile()
            .intrinsics()
            .map_err(|e| bad(e.to_string()))?;
        let k = ki.0.coeffs;
        let intrinsics = Intrinsics {
            width: u32::try_from(w).map_err(|e| bad(e.to_string()))?,
            height: u32::try_from(h).map_err(|e| bad(e.to_string()))?,
            fx: ki.0.fx,
            fy: ki.0.fy,
            cx: ki.0.ppx,
            cy: ki.0.ppy,
            // librealsense's Brown-Conrady order: k1, k2, p1, p2, k3 (zero on the D435 colour).
            distortion: Distortion {
                k1: k[0],
                k2: k[1],
                p1: k[2],
                p2: k[3],
                k3: k[4],
            },
        };
        intrinsics.validate().map_err(|e| bad(e.to_string()))?;
        let f = CaptureFrame {
            width: intrinsics.width,
            height: intrinsics.height,
            rgb,
            depth,
            depth_scale,
            intrinsics,
            timestamp_s: c.timestamp() / 1000.0,
            number: self.next,
        };
        self.next += 1;
        Ok(f)
    }
}

impl FrameSource for RealSenseSource {
    fn next_frame(&mut self, timeout: Duration) -> Result<CaptureFrame, CaptureError> {
        let fs = match &mut self.inner {
            Inner::Camera(p) => p.wait(Some(timeout)).map_err(|e| {
                let m = e.to_string();
                if m.to_ascii_lowercase().contains("timeout") || m.contains("didn't arrive") {
                    CaptureError::Timeout(timeout)
                } else {
                    CaptureError::Disconnected(m)
                }
            }),
            Inner::Recording(p) => match p.next(timeout) {
                Ok(Next::Frames(f)) => Ok(f),
                Ok(Next::Timeout) => Err(CaptureError::Timeout(timeout)),
                Ok(Next::End) => Err(CaptureError::EndOfStream(self.next)),
                Err(message) => Err(CaptureError::Format {
                    path: self.path.clone().unwrap_or_default(),
                    message,
                }),
            },
            Inner::Closed => Err(CaptureError::Disconnected("the camera is closed".into())),
        };
        match fs {
            Ok(fs) => self.convert(fs, timeout),
            Err(CaptureError::Timeout(t)) if matches!(self.inner, Inner::Camera(_)) => {
                // A camera that stops delivering is checked for presence, the one opened (another
                // camera plugged in does not count): gone means unplugged.
                let serial = self.opened_serial.as_deref().or(self.serial.as_deref());
                let there = Context::new().is_ok_and(|c| present(&c, serial));
                if there {
                    Err(CaptureError::Timeout(t))
                } else {
                    self.inner = Inner::Closed;
                    Err(CaptureError::Disconnected(
                        "the camera was unplugged".into(),
                    ))
                }
            }
            Err(e @ CaptureError::Disconnected(_)) => {
                self.inner = Inner::Closed;
                Err(e)
            }
            Err(e) => Err(e),
        }
    }

    fn fps(&self) -> f32 {
        self.fps as f32
    }

    fn describe(&self) -> String {
        match (&self.path, &self.serial) {
            (Some(p), _) => format!("RealSense recording {}", p.display()),
            (None, Some(s)) => {
                format!("RealSense camera {s} ({WIDTH}x{HEIGHT} @ {} fps)", self.fps)
            }
            (None, None) => format!("RealSense camera ({WIDTH}x{HEIGHT} @ {} fps)", self.fps),
        }
    }

    fn reopen(&mut self) -> Result<bool, CaptureError> {
        if self.path.is_some() || !matches!(self.inner, Inner::Closed) {
            return Ok(true);
        }
        // The camera that was opened, not whichever is plugged in now.
        let serial = self.opened_serial.as_deref().or(self.serial.as_deref());
        match start_camera(serial, self.fps) {
            Ok(p) => {
                self.inner = Inner::Camera(p);
                self.align = None;
                Ok(true)
            }
            Err(CaptureError::Disconnected(_)) => Ok(false),
            Err(e) => Err(e),
        }
    }
}
