//! The preprocessing shared by the dataset and the runtime (the paper's Algorithm 3), so that
//! training and tracking see the same pixels: classify every pixel by a colour palette (robust to
//! shading, see [`palette`]), paint it with its class colour or black ("flatten"), take the mask
//! centroid (Eq. 4), crop a square around it and resize it to the network input.
//!
//! Images are RGB8, row-major, row 0 at the top; pixel centres at integer coordinates.

pub mod balance;
pub mod calibrate;
pub mod files;
pub mod palette;
pub mod segment;

pub use balance::Balance;
pub use calibrate::{calibrate_from_frame, calibrate_from_mesh, swatch, CalibrateOptions};
pub use palette::{Classifier, ColourClass, Palette};

use crate::camera::{window_rows, Window};
use crate::math::Vec2;
use serde::{Deserialize, Serialize};

/// Errors of preprocessing and palette calibration.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// Unusable input.
    #[error("cannot preprocess: {0}")]
    Invalid(String),
    /// No object pixel in the frame.
    #[error("no pixel matches the palette: the object is not in view or the palette is wrong")]
    NotFound,
    /// A palette that cannot be used.
    #[error("bad palette: {0}")]
    Palette(String),
}

/// How the square crop is sized.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CropRule {
    /// A fixed side in pixels (the paper: 384 at 848x480).
    Fixed(u32),
    /// `factor` times the mask's larger extent, so distance does not change apparent size.
    Adaptive(f32),
}

impl std::str::FromStr for CropRule {
    type Err = VisionError;

    /// `adaptive:FACTOR` or `fixed:PIXELS`.
    fn from_str(s: &str) -> Result<CropRule, VisionError> {
        let bad = |what: &str| {
            VisionError::Invalid(format!(
                "crop '{s}': {what}; use adaptive:FACTOR (e.g. adaptive:1.3) or fixed:PIXELS \
                 (the paper: fixed:384)"
            ))
        };
        match s.split_once(':') {
            Some(("adaptive", f)) => match f.parse::<f32>() {
                Ok(v) if v.is_finite() && v > 0.0 && v <= 10.0 => Ok(CropRule::Adaptive(v)),
                _ => Err(bad("the factor must be a number in (0, 10]")),
            },
            Some(("fixed", p)) => match p.parse::<u32>() {
                Ok(v) if (8..=4096).contains(&v) => Ok(CropRule::Fixed(v)),
                _ => Err(bad("the side must be 8 to 4096 pixels")),
            },
            _ => Err(bad("unknown rule")),
        }
    }
}

/// How object pixels are painted in the network input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Paint {
    /// The class's paint colour (the paper's flattening): invariant to light and shading, so
    /// the network sees a deformation only where it moves the outline or a colour boundary.
    #[default]
    Flat,
    /// The class's paint colour scaled by the pixel's shade factor `t` (pixel = `t` x albedo,
    /// linear light, capped at 1): still invariant to the light's colour and to the camera's
    /// colour response within the class tolerance, but the shading across a bent or dented face
    /// reaches the network.
    Shaded,
}

/// The result of preprocessing one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Preprocessed {
    /// The flattened crop, `size x size` RGB8.
    pub image: Vec<u8>,
    /// Side of `image`, pixels.
    pub size: u32,
    /// Mask centroid in the frame, pixels.
    pub centroid: Vec2,
    /// Side of the square crop in the frame, pixels (the scale label of adaptive crops).
    pub crop_side: f32,
    /// Object pixels found.
    pub object_pixels: usize,
    /// Class code of every frame pixel (0: not the object), row-major `width x height`: the
    /// full-frame mask, for depth statistics.
    pub codes: Vec<u8>,
}

/// Fraction of object pixels ignored at each end of the mask's extent (isolated noise pixels
/// far from the object must not inflate the adaptive crop).
const EXTENT_TRIM: f64 = 0.002;

/// Segments, flattens, crops and resizes an RGB8 frame of `width x height`: [`classify`] then
/// [`crop_codes`].
///
/// Output: `size x size` RGB8, object pixels painted with their class colour (times their
/// shade with [`Paint::Shaded`]), the rest black;
/// pixels of the crop outside the frame are black. Nearest-neighbour resampling keeps the class
/// colours crisp. Errors: a buffer of the wrong length, `size` outside 1..=4096, no object pixel
/// ([`VisionError::NotFound`]).
pub fn preprocess(
    rgb: &[u8],
    width: u32,
    height: u32,
    classifier: &Classifier,
    rule: CropRule,
    paint: Paint,
    size: u32,
) -> Result<Preprocessed, VisionError> {
    let mut codes = Vec::new();
    classify(rgb, width, height, classifier, &mut codes)?;
    crop_codes(rgb, width, height, codes, classifier, rule, paint, size)
}

/// Checks the crop rule and the network input size.
fn check_crop(rule: CropRule, size: u32) -> Result<(), VisionError> {
    if size == 0 || size > 4096 {
        return Err(VisionError::Invalid(format!(
            "network input size {size} must be between 1 and 4096"
        )));
    }
    match rule {
        CropRule::Fixed(s) if s == 0 || s > 16384 => Err(VisionError::Invalid(format!(
            "fixed crop side {s} must be between 1 and 16384"
        ))),
        CropRule::Adaptive(f) if !(f.is_finite() && f > 0.0 && f <= 16.0) => Err(
            VisionError::Invalid(format!("adaptive crop factor {f} must be in (0, 16]")),
        ),
        _ => Ok(()),
    }
}

/// The class code of every pixel of an RGB8 frame of `width x height` into `codes` (resized to
/// `width * height`; 0: not the object); returns the object pixels. Errors: a buffer of the
/// wrong length.
pub fn classify(
    rgb: &[u8],
    width: u32,
    height: u32,
    classifier: &Classifier,
    codes: &mut Vec<u8>,
) -> Result<usize, VisionError> {
    let full = crate::camera::full_window(width, height);
    classify_in(rgb, (width, height, full), classifier, codes)
}

/// [`classify`] of the pixels of `win` only; the codes of the rest are 0 (the tracker looks
/// only where its prior's gate can reach). Returns the object pixels.
pub fn classify_in(
    rgb: &[u8],
    (width, height, win): (u32, u32, Window),
    classifier: &Classifier,
    codes: &mut Vec<u8>,
) -> Result<usize, VisionError> {
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || rgb.len() != 3 * w * h {
        return Err(VisionError::Invalid(format!(
            "{} bytes are not a {width}x{height} RGB8 image",
            rgb.len()
        )));
    }
    codes.clear();
    codes.resize(w * h, 0);
    let mut n = 0;
    for r in window_rows(win, w, h) {
        let px = &rgb[3 * r.start..3 * r.end];
        for (k, p) in codes[r].iter_mut().zip(px.chunks_exact(3)) {
            *k = classifier.code([p[0], p[1], p[2]]);
            n += usize::from(*k != 0);
        }
    }
    Ok(n)
}

/// Flattens, crops and resizes the object pixels of `codes` (class code per pixel of the
/// `width x height` frame `rgb`, 0: not the object; from [`classify`], possibly narrowed by
/// [`segment`]'s depth test): the second half of [`preprocess`], which owns the codes.
#[allow(clippy::too_many_arguments)]
pub fn crop_codes(
    rgb: &[u8],
    width: u32,
    height: u32,
    codes: Vec<u8>,
    classifier: &Classifier,
    rule: CropRule,
    paint: Paint,
    size: u32,
) -> Result<Preprocessed, VisionError> {
    let full = crate::camera::full_window(width, height);
    crop_codes_in(
        rgb,
        (width, height, full),
        codes,
        classifier,
        rule,
        paint,
        size,
    )
}

/// [`crop_codes`] of codes that are 0 outside `win` (from [`classify_in`]): the mask's
/// centroid and extent are taken over `win` alone, at its cost.
pub fn crop_codes_in(
    rgb: &[u8],
    (width, height, win): (u32, u32, Window),
    codes: Vec<u8>,
    classifier: &Classifier,
    rule: CropRule,
    paint: Paint,
    size: u32,
) -> Result<Preprocessed, VisionError> {
    check_crop(rule, size)?;
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || rgb.len() != 3 * w * h || codes.len() != w * h {
        return Err(VisionError::Invalid(format!(
            "{} bytes and {} codes are not a {width}x{height} RGB8 image",
            rgb.len(),
            codes.len()
        )));
    }
    let mut cols = vec![0u32; w];
    let mut rows = vec![0u32; h];
    let (mut sx, mut sy, mut n) = (0u64, 0u64, 0usize);
    for r in window_rows(win, w, h) {
        let (y, x0) = (r.start / w, r.start % w);
        let mut row_n = 0u32;
        for (x, &k) in (x0..).zip(&codes[r]) {
            if k != 0 {
                sx += x as u64;
                cols[x] += 1;
                row_n += 1;
            }
        }
        rows[y] = row_n;
        sy += y as u64 * u64::from(row_n);
        n += row_n as usize;
    }
    if n == 0 {
        return Err(VisionError::NotFound);
    }
    let centroid = Vec2::new((sx as f64 / n as f64) as f32, (sy as f64 / n as f64) as f32);
    let crop_side = match rule {
        CropRule::Fixed(s) => s as f32,
        CropRule::Adaptive(f) => {
            let trim = (EXTENT_TRIM * n as f64) as u64;
            let (x0, x1) = trimmed_extent(&cols, trim);
            let (y0, y1) = trimmed_extent(&rows, trim);
            (f * ((x1 - x0 + 1).max(y1 - y0 + 1)) as f32).max(8.0)
        }
    };
    let mut image = vec![0u8; 3 * (size as usize) * (size as usize)];
    let scale = crop_side / size as f32;
    let x_of: Vec<Option<usize>> = (0..size as usize)
        .map(|u| {
            let x = (centroid.x - crop_side / 2.0 + (u as f32 + 0.5) * scale).floor();
            (x >= 0.0 && x < w as f32).then_some(x as usize)
        })
        .collect();
    for (v, out) in image.chunks_exact_mut(3 * size as usize).enumerate() {
        let y = (centroid.y - crop_side / 2.0 + (v as f32 + 0.5) * scale).floor();
        if y < 0.0 || y >= h as f32 {
            continue;
        }
        let line = &codes[y as usize * w..(y as usize + 1) * w];
        let pixels = &rgb[3 * y as usize * w..3 * (y as usize + 1) * w];
        for (o, x) in out.chunks_exact_mut(3).zip(&x_of) {
            let Some(x) = *x else { continue };
            let Some(&k) = line.get(x) else { continue };
            if k == 0 {
                continue;
            }
            let c = match (paint, pixels.get(3 * x..3 * x + 3)) {
                (Paint::Shaded, Some(p)) => classifier.paint_shaded(k, [p[0], p[1], p[2]]),
                _ => classifier.paint(k),
            };
            o.copy_from_slice(&c);
        }
    }
    Ok(Preprocessed {
        image,
        size,
        centroid,
        crop_side,
        object_pixels: n,
        codes,
    })
}

/// First and last index of a histogram after dropping `trim` counts at each end.
fn trimmed_extent(hist: &[u32], trim: u64) -> (usize, usize) {
    let mut acc = 0u64;
    let mut lo = 0;
    for (i, &c) in hist.iter().enumerate() {
        acc += u64::from(c);
        if acc > trim {
            lo = i;
            break;
        }
    }
    acc = 0;
    let mut hi = lo;
    for (i, &c) in hist.iter().enumerate().rev() {
        acc += u64::from(c);
        if acc > trim {
            hi = i.max(lo);
            break;
        }
    }
    (lo, hi)
}

/// The object mask that [`preprocess`] uses (255 object, 0 not), full frame.
pub fn segment(rgb: &[u8], classifier: &Classifier) -> Vec<u8> {
    rgb.chunks_exact(3)
        .map(|p| {
            if classifier.code([p[0], p[1], p[2]]) != 0 {
                255
            } else {
                0
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_arguments_are_errors() {
        let c = Classifier::new(&Palette::demo()).unwrap();
        assert!(preprocess(&[0; 12], 2, 2, &c, CropRule::Fixed(4), Paint::Flat, 4).is_err());
        assert!(matches!(
            preprocess(&[0; 12], 2, 2, &c, CropRule::Fixed(4), Paint::Flat, 4),
            Err(VisionError::NotFound)
        ));
        assert!(preprocess(&[0; 11], 2, 2, &c, CropRule::Fixed(4), Paint::Flat, 4).is_err());
        assert!(preprocess(&[0; 12], 2, 2, &c, CropRule::Fixed(0), Paint::Flat, 4).is_err());
        assert!(preprocess(
            &[0; 12],
            2,
            2,
            &c,
            CropRule::Adaptive(f32::NAN),
            Paint::Flat,
            4
        )
        .is_err());
        assert!(preprocess(&[0; 12], 2, 2, &c, CropRule::Fixed(4), Paint::Flat, 0).is_err());
    }

    #[test]
    fn classify_in_a_window_is_classify_there_and_nothing_elsewhere() {
        let c = Classifier::new(&Palette::demo()).unwrap();
        let (w, h) = (40u32, 30u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect();
        let (mut all, mut part) = (Vec::new(), Vec::new());
        let n = classify(&rgb, w, h, &c, &mut all).unwrap();
        assert!(n > 0);
        let full = crate::camera::full_window(w, h);
        assert_eq!(classify_in(&rgb, (w, h, full), &c, &mut part).unwrap(), n);
        assert_eq!(part, all);
        let win = [5, 7, 20, 10];
        let m = classify_in(&rgb, (w, h, win), &c, &mut part).unwrap();
        for (i, (&a, &b)) in all.iter().zip(&part).enumerate() {
            let (x, y) = (i as u32 % w, i as u32 / w);
            let inside = (5..25).contains(&x) && (7..17).contains(&y);
            assert_eq!(b, if inside { a } else { 0 }, "pixel {x},{y}");
        }
        assert_eq!(m, part.iter().filter(|&&k| k != 0).count());
    }

    #[test]
    fn extent_ignores_isolated_pixels() {
        let mut h = vec![0u32; 100];
        h[3] = 1;
        for c in &mut h[40..60] {
            *c = 50;
        }
        assert_eq!(trimmed_extent(&h, 2), (40, 59));
        assert_eq!(trimmed_extent(&h, 0), (3, 59));
    }
}
