//! The preprocessing shared by the dataset and the runtime (the paper's Algorithm 3), so that
//! training and tracking see the same pixels: classify every pixel by a colour palette in HSV
//! (robust to shading: hue with a tolerance, saturation and value floors), paint it with its
//! class colour or black ("flatten"), take the mask centroid (Eq. 4), crop a square around it and
//! resize it to the network input.
//!
//! Images are RGB8, row-major, row 0 at the top; pixel centres at integer coordinates.

use crate::math::Vec2;
use serde::{Deserialize, Serialize};

/// Errors of preprocessing.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// Unusable input.
    #[error("cannot preprocess: {0}")]
    Invalid(String),
}

/// One colour class of a palette.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourClass {
    /// Name (e.g. "blue").
    pub name: String,
    /// Hue centre, degrees in [0, 360).
    pub hue: f32,
    /// Accepted hue distance, degrees.
    pub hue_tolerance: f32,
    /// Minimum saturation in [0, 1].
    pub min_saturation: f32,
    /// Minimum value (brightness) in [0, 1].
    pub min_value: f32,
    /// The colour the class is painted with, sRGB 8-bit.
    pub paint: [u8; 3],
}

/// A palette: the background (green screen) first, then the object's colours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Palette {
    /// The background class (never part of the object).
    pub background: ColourClass,
    /// Object classes.
    pub classes: Vec<ColourClass>,
}

/// HSV of an 8-bit sRGB colour: hue in degrees [0, 360), saturation and value in [0, 1].
pub fn hsv(c: [u8; 3]) -> (f32, f32, f32) {
    let [r, g, b] = c.map(|v| f32::from(v) / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    (h, if max > 0.0 { d / max } else { 0.0 }, max)
}

fn hue_distance(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

impl ColourClass {
    /// A class around the hue of `paint`, with default tolerances.
    pub fn around(name: &str, paint: [u8; 3]) -> ColourClass {
        ColourClass {
            name: name.into(),
            hue: hsv(paint).0,
            hue_tolerance: 18.0,
            min_saturation: 0.35,
            min_value: 0.12,
            paint,
        }
    }

    fn accepts(&self, h: f32, s: f32, v: f32) -> Option<f32> {
        let d = hue_distance(h, self.hue);
        (d <= self.hue_tolerance && s >= self.min_saturation && v >= self.min_value).then_some(d)
    }
}

impl Palette {
    /// The palette of the built-in demo objects on the default green screen.
    pub fn demo() -> Palette {
        let names = ["blue", "red", "yellow", "purple"];
        Palette {
            background: ColourClass {
                name: "green screen".into(),
                hue: 128.0,
                hue_tolerance: 30.0,
                min_saturation: 0.3,
                min_value: 0.1,
                paint: [0, 0, 0],
            },
            classes: crate::mesh::demo::PALETTE
                .iter()
                .zip(names)
                .map(|(&c, n)| ColourClass::around(n, c))
                .collect(),
        }
    }

    /// The class index of a pixel (`None`: background or no class).
    pub fn classify(&self, c: [u8; 3]) -> Option<usize> {
        let (h, s, v) = hsv(c);
        if self.background.accepts(h, s, v).is_some() {
            return None;
        }
        let mut best: Option<(usize, f32)> = None;
        for (i, k) in self.classes.iter().enumerate() {
            if let Some(d) = k.accepts(h, s, v) {
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((i, d));
                }
            }
        }
        best.map(|b| b.0)
    }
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
}

/// Segments, flattens, crops and resizes an RGB8 frame of `width x height`.
pub fn preprocess(
    rgb: &[u8],
    width: u32,
    height: u32,
    palette: &Palette,
    rule: CropRule,
    size: u32,
) -> Result<Preprocessed, VisionError> {
    let (w, h) = (width as usize, height as usize);
    if rgb.len() != 3 * w * h || w == 0 || h == 0 {
        return Err(VisionError::Invalid(format!(
            "{} bytes are not a {width}x{height} RGB8 image",
            rgb.len()
        )));
    }
    if size == 0 || size > 4096 {
        return Err(VisionError::Invalid(format!(
            "network input size {size} must be between 1 and 4096"
        )));
    }
    let mut flat = vec![0u8; 3 * w * h];
    let (mut sx, mut sy, mut n) = (0f64, 0f64, 0usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0usize, 0usize);
    for i in 0..w * h {
        if let Some(k) = palette.classify([rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]]) {
            flat[3 * i..3 * i + 3].copy_from_slice(&palette.classes[k].paint);
            let (x, y) = (i % w, i / w);
            sx += x as f64;
            sy += y as f64;
            n += 1;
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
    }
    if n == 0 {
        return Err(VisionError::Invalid(
            "no pixel matches the palette: the object is not in view or the palette is wrong"
                .into(),
        ));
    }
    let centroid = Vec2::new((sx / n as f64) as f32, (sy / n as f64) as f32);
    let crop_side = match rule {
        CropRule::Fixed(s) => s as f32,
        CropRule::Adaptive(f) => (f * ((x1 - x0 + 1).max(y1 - y0 + 1)) as f32).max(8.0),
    };
    // Nearest-neighbour resampling keeps the flat class colours crisp; outside the frame is black.
    let mut image = vec![0u8; 3 * (size * size) as usize];
    let scale = crop_side / size as f32;
    for v in 0..size as usize {
        let fy = centroid.y - crop_side / 2.0 + (v as f32 + 0.5) * scale;
        let y = fy.floor();
        if y < 0.0 || y >= h as f32 {
            continue;
        }
        for u in 0..size as usize {
            let fx = centroid.x - crop_side / 2.0 + (u as f32 + 0.5) * scale;
            let x = fx.floor();
            if x < 0.0 || x >= w as f32 {
                continue;
            }
            let src = 3 * (y as usize * w + x as usize);
            let dst = 3 * (v * size as usize + u);
            image[dst..dst + 3].copy_from_slice(&flat[src..src + 3]);
        }
    }
    Ok(Preprocessed {
        image,
        size,
        centroid,
        crop_side,
        object_pixels: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_of_primaries() {
        assert_eq!(hsv([255, 0, 0]), (0.0, 1.0, 1.0));
        assert_eq!(hsv([0, 255, 0]).0, 120.0);
        assert_eq!(hsv([0, 0, 255]).0, 240.0);
        assert_eq!(hsv([128, 128, 128]).1, 0.0);
        assert!((hue_distance(355.0, 5.0) - 10.0).abs() < 1e-5);
    }

    #[test]
    fn demo_palette_classifies_its_own_colours_under_shading() {
        let p = Palette::demo();
        for (k, &c) in crate::mesh::demo::PALETTE.iter().enumerate() {
            for shade in [0.35f32, 0.6, 1.0] {
                let s = c.map(|v| (v as f32 * shade).round() as u8);
                assert_eq!(p.classify(s), Some(k), "{c:?} at shade {shade}");
            }
        }
        assert_eq!(p.classify([40, 170, 60]), None, "green screen");
        assert_eq!(p.classify([10, 10, 10]), None, "black");
        assert!(preprocess(&[0; 12], 2, 2, &p, CropRule::Fixed(4), 4).is_err());
    }
}
