//! Capture sources: where RGB-D frames come from.
//!
//! A [`FrameSource`] yields [`CaptureFrame`]s: colour RGB8 and depth (u16, aligned to colour,
//! [`CaptureFrame::depth_scale`] metres per unit; the D435 default is 1 mm), the colour
//! intrinsics, a timestamp and a frame number. Sources here:
//! - [`synthetic::SyntheticSource`]: renders the prop itself along a known smooth trajectory of
//!   pose and shape, with sensor noise, so every test has ground truth;
//! - [`images::ImageFolderSource`]: a folder of PNG frames (`color_NNNNNN.png` RGB8,
//!   `depth_NNNNNN.png` 16-bit grey) with `intrinsics.json`, written by
//!   [`images::write_frame`] (`vrprops record`).
//!
//! Threading: a source is `Send` and used by one thread at a time (the tracker's capture
//! thread, or the caller in synchronous mode).

pub mod images;
#[cfg(feature = "realsense")]
pub mod realsense;
pub mod scene;
pub mod synthetic;

use crate::camera::Intrinsics;
use crate::math::{Quat, Vec3};
use std::path::PathBuf;
use std::time::Duration;

/// Errors of a capture source.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaptureError {
    /// No frame arrived in time.
    #[error("no frame within {0:?}: check that the camera is streaming")]
    Timeout(Duration),
    /// The device went away; the source may come back ([`FrameSource::reopen`]).
    #[error("the capture device is disconnected: {0}")]
    Disconnected(String),
    /// A recording or a finite source has no more frames.
    #[error("end of stream after {0} frames")]
    EndOfStream(u64),
    /// A file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A file's content is unusable.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong and what to do.
        message: String,
    },
    /// Bad settings.
    #[error("capture: {0}")]
    Invalid(String),
    /// The source is not available in this build.
    #[error("capture: {0}")]
    Unsupported(String),
}

/// One RGB-D frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureFrame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB8, row-major, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
    /// Depth aligned to colour, `width * height` units of `depth_scale` (0: no measurement);
    /// empty when the source has no depth.
    pub depth: Vec<u16>,
    /// Metres per depth unit.
    pub depth_scale: f32,
    /// Colour intrinsics.
    pub intrinsics: Intrinsics,
    /// Capture time, seconds (the source's clock).
    pub timestamp_s: f64,
    /// Frame number from the source, from 0.
    pub number: u64,
}

impl CaptureFrame {
    /// Checks buffer sizes against the dimensions.
    pub fn validate(&self) -> Result<(), CaptureError> {
        let n = self.width as usize * self.height as usize;
        if self.rgb.len() != 3 * n || !(self.depth.is_empty() || self.depth.len() == n) {
            return Err(CaptureError::Invalid(format!(
                "frame {}: {} colour bytes and {} depth pixels for {}x{}",
                self.number,
                self.rgb.len(),
                self.depth.len(),
                self.width,
                self.height
            )));
        }
        if !(self.timestamp_s.is_finite() && self.timestamp_s >= 0.0) {
            return Err(CaptureError::Invalid(format!(
                "frame {}: timestamp {} s is not a finite, non-negative time",
                self.number, self.timestamp_s
            )));
        }
        let scale_ok = self.depth_scale.is_finite() && self.depth_scale > 0.0;
        if !self.depth.is_empty() && !scale_ok {
            return Err(CaptureError::Invalid(format!(
                "frame {}: depth scale {} m per unit must be positive and finite",
                self.number, self.depth_scale
            )));
        }
        self.intrinsics
            .validate()
            .map_err(|e| CaptureError::Invalid(format!("frame {}: {e}", self.number)))?;
        if self.intrinsics.width != self.width || self.intrinsics.height != self.height {
            return Err(CaptureError::Invalid(format!(
                "frame {} is {}x{} but its intrinsics are for {}x{}",
                self.number, self.width, self.height, self.intrinsics.width, self.intrinsics.height
            )));
        }
        Ok(())
    }
}

/// The true state behind a synthetic frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// Object-to-camera rotation.
    pub rotation: Quat,
    /// Centroid position, metres, camera frame.
    pub translation: Vec3,
    /// Shape coefficients, s.d.
    pub coefficients: Vec<f32>,
    /// Blend weights `pc1+, pc1-, ...`.
    pub weights: Vec<f32>,
    /// Whether the centroid projects into the image (at least about half the prop in view).
    pub in_view: bool,
    /// Whether any of the prop's bounding sphere is in the image (false: entirely out of view).
    pub visible: bool,
}

/// Something that yields RGB-D frames.
pub trait FrameSource: Send {
    /// The next frame, waiting at most `timeout`.
    fn next_frame(&mut self, timeout: Duration) -> Result<CaptureFrame, CaptureError>;
    /// Nominal frame rate, frames per second.
    fn fps(&self) -> f32;
    /// A one-line description (for logs and errors).
    fn describe(&self) -> String;
    /// The ground truth of frame `number`, for synthetic sources.
    fn ground_truth(&self, _number: u64) -> Option<GroundTruth> {
        None
    }
    /// The known trajectory of a synthetic source (ground truth by frame number).
    fn trajectory(&self) -> Option<synthetic::Trajectory> {
        None
    }
    /// The trajectory of the scene's prop `index` (0: [`FrameSource::trajectory`]), for
    /// synthetic scenes of several props.
    fn trajectory_of(&self, index: usize) -> Option<synthetic::Trajectory> {
        if index == 0 {
            self.trajectory()
        } else {
            None
        }
    }
    /// Tries to reopen after [`CaptureError::Disconnected`]; `Ok(false)` while the device is
    /// still absent. Sources that cannot disconnect return `Ok(true)`.
    fn reopen(&mut self) -> Result<bool, CaptureError> {
        Ok(true)
    }
}

/// Which source to open: the CLI's `--source` and the C API's `VrpSourceDesc`.
#[derive(Debug, Clone, PartialEq)]
pub enum SourceSpec {
    /// A RealSense camera, by serial number or the first one found.
    RealSense {
        /// Serial number; `None`: the first camera.
        serial: Option<String>,
        /// Frame rate: 30 or 60.
        fps: u32,
    },
    /// A RealSense recording (`.bag`, `.db3`), played without real-time pacing.
    Recording(PathBuf),
    /// A folder of PNG frames ([`images`]).
    Images(PathBuf),
    /// The prop rendered along a known trajectory ([`synthetic`]).
    Synthetic(synthetic::SyntheticOptions),
}

impl std::str::FromStr for SourceSpec {
    type Err = CaptureError;

    /// `realsense[:SERIAL]`, `bag:FILE`, `images:DIR`, `synthetic[:SEED[:SCENE]]` (scene
    /// `studio`, the default, or `room`).
    fn from_str(s: &str) -> Result<SourceSpec, CaptureError> {
        let (kind, arg) = match s.split_once(':') {
            Some((k, a)) => (k, Some(a)),
            None => (s, None),
        };
        match (kind, arg) {
            ("realsense", a) => Ok(SourceSpec::RealSense {
                serial: a.filter(|a| !a.is_empty()).map(str::to_string),
                fps: 30,
            }),
            ("bag" | "recording", Some(p)) if !p.is_empty() => {
                Ok(SourceSpec::Recording(PathBuf::from(p)))
            }
            ("images", Some(p)) if !p.is_empty() => Ok(SourceSpec::Images(PathBuf::from(p))),
            ("synthetic", a) => {
                let (seed, scene) = a
                    .map(|a| a.split_once(':').unwrap_or((a, "")))
                    .unwrap_or_default();
                let seed = match seed {
                    "" => 0,
                    v => v.parse().map_err(|_| {
                        CaptureError::Invalid(format!("synthetic:{v}: the seed must be an integer"))
                    })?,
                };
                let scene = match scene {
                    "" => scene::Scene::default(),
                    v => v.parse()?,
                };
                Ok(SourceSpec::Synthetic(synthetic::SyntheticOptions {
                    seed,
                    scene,
                    ..Default::default()
                }))
            }
            _ => Err(CaptureError::Invalid(format!(
                "unknown source '{s}': use realsense[:SERIAL], bag:FILE, images:DIR or synthetic[:SEED]"
            ))),
        }
    }
}

impl SourceSpec {
    /// True for live cameras (frames may be dropped: newest wins); false for recordings and
    /// generated frames, which the tracker reads without loss.
    pub fn is_live(&self) -> bool {
        match self {
            SourceSpec::RealSense { .. } => true,
            SourceSpec::Synthetic(o) => o.realtime,
            _ => false,
        }
    }

    /// Opens the source; the synthetic source renders `model` with the camera, palette and
    /// crop of `config`.
    pub fn open(
        &self,
        model: &crate::mesh::Mesh,
        config: &crate::dataset::DatasetConfig,
    ) -> Result<Box<dyn FrameSource>, CaptureError> {
        self.open_scene(&[(model, config)])
    }

    /// Opens the source; the synthetic source renders every prop of `props` (a mesh and its
    /// dataset config each) in one scene ([`synthetic::SyntheticSource::scene`]); the others
    /// ignore `props`.
    pub fn open_scene(
        &self,
        props: &[(&crate::mesh::Mesh, &crate::dataset::DatasetConfig)],
    ) -> Result<Box<dyn FrameSource>, CaptureError> {
        match self {
            SourceSpec::Synthetic(o) => Ok(Box::new(synthetic::SyntheticSource::scene(
                props,
                o.clone(),
            )?)),
            SourceSpec::Images(dir) => Ok(Box::new(images::ImageFolderSource::open(dir)?)),
            #[cfg(feature = "realsense")]
            SourceSpec::RealSense { serial, fps } => Ok(Box::new(
                realsense::RealSenseSource::open_camera(serial.as_deref(), *fps)?,
            )),
            #[cfg(feature = "realsense")]
            SourceSpec::Recording(path) => {
                Ok(Box::new(realsense::RealSenseSource::open_recording(path)?))
            }
            #[cfg(not(feature = "realsense"))]
            SourceSpec::RealSense { .. } | SourceSpec::Recording(_) => {
                Err(CaptureError::Unsupported(
                    "this build of vrprops has no RealSense support (librealsense): use an \
                     image folder or the synthetic source, or a build with the `realsense` \
                     feature"
                        .into(),
                ))
            }
        }
    }
}
