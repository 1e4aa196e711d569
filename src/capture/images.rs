//! Folders of PNG frames: `intrinsics.json` (the colour [`Intrinsics`] plus `depth_scale`,
//! metres per depth unit, and `fps`), `color_NNNNNN.png` (RGB8) and `depth_NNNNNN.png` (16-bit
//! grey, aligned to colour; optional), numbered from 0 without gaps.

use super::{CaptureError, CaptureFrame, FrameSource};
use crate::camera::Intrinsics;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// `intrinsics.json` of an image folder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FolderInfo {
    /// Colour intrinsics.
    pub intrinsics: Intrinsics,
    /// Metres per depth unit.
    pub depth_scale: f32,
    /// Frame rate the frames were taken at.
    pub fps: f32,
}

/// Reads an image folder in order. Threading: `Send`, one user at a time.
#[derive(Debug)]
pub struct ImageFolderSource {
    dir: PathBuf,
    info: FolderInfo,
    next: u64,
}

fn io(path: &Path, e: impl std::fmt::Display) -> CaptureError {
    CaptureError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Name of colour frame `n`.
pub fn colour_name(n: u64) -> String {
    format!("color_{n:06}.png")
}

/// Name of depth frame `n`.
pub fn depth_name(n: u64) -> String {
    format!("depth_{n:06}.png")
}

impl FolderInfo {
    /// Parses and checks `intrinsics.json` (`path` names it in messages).
    pub fn parse(bytes: &[u8], path: &Path) -> Result<FolderInfo, CaptureError> {
        let fmt = |message: String| CaptureError::Format {
            path: path.to_path_buf(),
            message,
        };
        let info: FolderInfo = serde_json::from_slice(bytes)
            .map_err(|e| fmt(format!("line {}, column {}: {e}", e.line(), e.column())))?;
        info.intrinsics.validate().map_err(|e| fmt(e.to_string()))?;
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !(positive(info.depth_scale) && positive(info.fps)) {
            return Err(fmt("depth_scale and fps must be positive".into()));
        }
        Ok(info)
    }
}

/// A frame PNG is at most 848x480x3 bytes raw; 64 MB covers any camera's, compressed or not.
const MAX_IMAGE_BYTES: u64 = 64 << 20;

/// Reads an image file with a bound on the file and on the decoder's memory.
fn read_image(path: &Path) -> Result<image::DynamicImage, CaptureError> {
    let bytes = crate::fsio::read_limited(path, MAX_IMAGE_BYTES).map_err(|e| io(path, e))?;
    let mut r = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| io(path, e))?;
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(256 << 20);
    r.limits(limits);
    r.decode().map_err(|e| io(path, e))
}

impl ImageFolderSource {
    /// Opens `dir` (reads `intrinsics.json`; frames are read as they are asked for).
    pub fn open(dir: &Path) -> Result<ImageFolderSource, CaptureError> {
        let p = dir.join("intrinsics.json");
        let bytes = crate::fsio::read_limited(&p, 1 << 20).map_err(|e| {
            io(
                &p,
                format!("cannot read ({e}): an image folder needs intrinsics.json beside color_000000.png"),
            )
        })?;
        let info = FolderInfo::parse(&bytes, &p)?;
        Ok(ImageFolderSource {
            dir: dir.to_path_buf(),
            info,
            next: 0,
        })
    }

    /// The folder's settings.
    pub fn info(&self) -> &FolderInfo {
        &self.info
    }
}

impl FrameSource for ImageFolderSource {
    fn next_frame(&mut self, _timeout: Duration) -> Result<CaptureFrame, CaptureError> {
        let n = self.next;
        let cp = self.dir.join(colour_name(n));
        if !cp.exists() {
            return Err(CaptureError::EndOfStream(n));
        }
        let k = &self.info.intrinsics;
        let img = read_image(&cp)?;
        if img.width() != k.width || img.height() != k.height {
            return Err(CaptureError::Format {
                path: cp,
                message: format!(
                    "{}x{}, but intrinsics.json says {}x{}",
                    img.width(),
                    img.height(),
                    k.width,
                    k.height
                ),
            });
        }
        let rgb = img.into_rgb8().into_raw();
        let dp = self.dir.join(depth_name(n));
        let depth = if dp.exists() {
            let d = read_image(&dp)?;
            if d.width() != k.width || d.height() != k.height {
                return Err(CaptureError::Format {
                    path: dp,
                    message: "depth and colour sizes differ".into(),
                });
            }
            match d {
                image::DynamicImage::ImageLuma16(g) => g.into_raw(),
                _ => {
                    return Err(CaptureError::Format {
                        path: dp,
                        message: "depth must be a 16-bit grey PNG".into(),
                    })
                }
            }
        } else {
            Vec::new()
        };
        self.next += 1;
        Ok(CaptureFrame {
            width: k.width,
            height: k.height,
            rgb,
            depth,
            depth_scale: self.info.depth_scale,
            intrinsics: *k,
            timestamp_s: n as f64 / f64::from(self.info.fps),
            number: n,
        })
    }

    fn fps(&self) -> f32 {
        self.info.fps
    }

    fn describe(&self) -> String {
        format!("image folder {}", self.dir.display())
    }
}

/// Records `frames` frames of `source` into `dir` as `write_frame` writes them (numbered from
/// 0); stops early at the end of the stream. Returns the frames written. Waits at most 5 s for
/// each frame.
pub fn record(
    source: &mut dyn super::FrameSource,
    frames: u64,
    dir: &Path,
) -> Result<u64, CaptureError> {
    let fps = source.fps();
    for n in 0..frames {
        let mut f = match source.next_frame(std::time::Duration::from_secs(5)) {
            Ok(f) => f,
            Err(CaptureError::EndOfStream(_)) => return Ok(n),
            Err(e) => return Err(e),
        };
        f.number = n;
        write_frame(dir, &f, fps)?;
    }
    Ok(frames)
}

/// Writes `frame` into `dir` as frame `frame.number` (colour, depth if any; atomically), and
/// `intrinsics.json` when it is frame 0.
pub fn write_frame(dir: &Path, frame: &CaptureFrame, fps: f32) -> Result<(), CaptureError> {
    frame.validate()?;
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    if frame.number == 0 {
        let info = FolderInfo {
            intrinsics: frame.intrinsics,
            depth_scale: frame.depth_scale,
            fps,
        };
        let p = dir.join("intrinsics.json");
        let json = serde_json::to_vec_pretty(&info).map_err(|e| io(&p, e))?;
        crate::fsio::write_atomic(&p, &json).map_err(|e| io(&p, e))?;
    }
    let png = |img: image::DynamicImage, p: &Path| -> Result<(), CaptureError> {
        let mut buf = std::io::Cursor::new(Vec::new());
        img.write_to(&mut buf, image::ImageFormat::Png)
            .map_err(|e| io(p, e))?;
        crate::fsio::write_atomic(p, buf.get_ref()).map_err(|e| io(p, e))
    };
    let c = image::RgbImage::from_raw(frame.width, frame.height, frame.rgb.clone())
        .ok_or_else(|| CaptureError::Invalid("colour buffer size".into()))?;
    png(c.into(), &dir.join(colour_name(frame.number)))?;
    if !frame.depth.is_empty() {
        let d = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            frame.width,
            frame.height,
            frame.depth.clone(),
        )
        .ok_or_else(|| CaptureError::Invalid("depth buffer size".into()))?;
        png(
            image::DynamicImage::ImageLuma16(d),
            &dir.join(depth_name(frame.number)),
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let k = Intrinsics::d435_colour().scaled(64, 36);
        let frames: Vec<CaptureFrame> = (0..2u64)
            .map(|n| CaptureFrame {
                width: 64,
                height: 36,
                rgb: (0..64 * 36 * 3).map(|i| (i as u64 * 7 + n) as u8).collect(),
                depth: (0..64 * 36).map(|i| (i as u64 * 31 + n) as u16).collect(),
                depth_scale: 0.001,
                intrinsics: k,
                timestamp_s: n as f64 / 30.0,
                number: n,
            })
            .collect();
        for f in &frames {
            write_frame(dir.path(), f, 30.0).unwrap();
        }
        let mut s = ImageFolderSource::open(dir.path()).unwrap();
        for f in &frames {
            let g = s.next_frame(Duration::from_secs(1)).unwrap();
            assert_eq!(&g, f);
        }
        assert_eq!(
            s.next_frame(Duration::ZERO),
            Err(CaptureError::EndOfStream(2))
        );
        assert!(ImageFolderSource::open(&dir.path().join("nope")).is_err());
    }
}
