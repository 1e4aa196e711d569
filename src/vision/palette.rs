//! Colour classes and the pixel classifier.
//!
//! The model is Lambertian shading under a roughly white light: a surface of albedo `a` (linear
//! RGB) is seen as `t * a` with a shade factor `t`. A pixel `p` matches a class when the angle
//! between `p` and `a` (in linear RGB, independent of `t`) is within the class's tolerance and the
//! least-squares shade `t = p.a / a.a` lies in the class's range. Achromatic classes (white, grey,
//! black) share a direction and are told apart by `t`. Among the classes that accept a pixel the
//! one with the lowest score `angle + 4 |ln(t / 0.8)|` (degrees) wins; when that is the
//! background, or none accepts, the pixel is not the object. Blurred edges, mixtures of object and
//! background, thus go to whichever they are nearer, which puts the boundary where the pixel is
//! half covered, as the renderer's mask does.
//!
//! [`Classifier`] tabulates the decision for every colour at 7 bits per channel (2 MiB, built in
//! parallel once), so classifying a pixel is one table lookup.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// One colour class of a palette.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourClass {
    /// Name (e.g. "blue", "class 3").
    pub name: String,
    /// The surface colour under full light, sRGB 8-bit.
    pub albedo: [u8; 3],
    /// Accepted angle between a pixel and the albedo in linear RGB, degrees.
    pub tolerance_deg: f32,
    /// Accepted shade factors `t` (pixel = `t` x albedo): `[min, max]`.
    pub shade: [f32; 2],
    /// The colour the class is painted with in flattened images, sRGB 8-bit (never black).
    pub paint: [u8; 3],
}

/// A palette: the background (green screen), then the object's colours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Palette {
    /// The background class (never part of the object).
    pub background: ColourClass,
    /// Colours that are never the object either (skin: the hands that hold it).
    #[serde(default)]
    pub exclude: Vec<ColourClass>,
    /// Object classes (at most 254).
    pub classes: Vec<ColourClass>,
    /// Pixels darker than this (mean of the linear channels) belong to no class.
    pub min_intensity: f32,
}

/// Linear RGB of an 8-bit sRGB colour ([`crate::mesh::srgb_to_linear`] of `k / 255`, by table: the
/// classifier's table build calls this for two million colours and every class).
pub fn linear(c: [u8; 3]) -> [f32; 3] {
    c.map(crate::render::decode_srgb8)
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The shade factor `t` of the linear pixel `p` against the linear albedo `a` (pixel = `t` x
/// albedo, least squares); `None` when the albedo is black.
fn shade_factor(p: [f32; 3], a: [f32; 3]) -> Option<f32> {
    let aa = dot(a, a);
    (aa > 0.0).then(|| dot(p, a) / aa)
}

/// Angle between two linear colours in degrees (0 when either is black).
pub fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f32 {
    let n = (dot(a, a) * dot(b, b)).sqrt();
    if n <= 0.0 {
        return 0.0;
    }
    (dot(a, b) / n).clamp(-1.0, 1.0).acos().to_degrees()
}

impl ColourClass {
    /// A class of albedo `albedo`, painted with it, with default tolerances.
    pub fn around(name: &str, albedo: [u8; 3]) -> ColourClass {
        ColourClass {
            name: name.into(),
            albedo,
            tolerance_deg: 24.0,
            shade: [0.15, 2.0],
            paint: visible_paint(albedo),
        }
    }

    /// The default green-screen background class for a screen of colour `c` under full light.
    pub fn background(c: [u8; 3]) -> ColourClass {
        ColourClass {
            name: "background".into(),
            albedo: c,
            tolerance_deg: 24.0,
            shade: [0.02, 4.0],
            paint: [0, 0, 0],
        }
    }

    /// Human skin (the hands holding the prop), from light to dark skin tones: never the
    /// object unless a palette drops it.
    pub fn skin() -> ColourClass {
        ColourClass {
            name: "skin".into(),
            albedo: [224, 172, 140],
            tolerance_deg: 12.0,
            shade: [0.1, 2.5],
            paint: [0, 0, 0],
        }
    }

    /// Checks the class's numbers.
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.tolerance_deg.is_finite()
            && self.tolerance_deg > 0.0
            && self.tolerance_deg <= 90.0
            && self.shade[0].is_finite()
            && self.shade[1].is_finite()
            && self.shade[0] >= 0.0
            && self.shade[0] < self.shade[1];
        if !ok {
            return Err(format!(
                "class '{}': tolerance {} deg must be in (0, 90] and shade range {:?} increasing and non-negative",
                self.name, self.tolerance_deg, self.shade
            ));
        }
        if self.albedo == [0, 0, 0] {
            return Err(format!(
                "class '{}': a black albedo has no direction; use a dark grey",
                self.name
            ));
        }
        Ok(())
    }

    /// The class's score for the linear pixel `p`, `None` when it does not accept it.
    pub fn score(&self, p: [f32; 3]) -> Option<f32> {
        let a = linear(self.albedo);
        let t = shade_factor(p, a)?;
        if !(t >= self.shade[0] && t <= self.shade[1]) || t <= 0.0 {
            return None;
        }
        let ang = angle_deg(p, a);
        (ang <= self.tolerance_deg).then(|| ang + 4.0 * (t / 0.8).ln().abs())
    }
}

/// `c` if it is visibly not black, else a dark grey: black means "not the object" in flattened
/// images.
pub fn visible_paint(c: [u8; 3]) -> [u8; 3] {
    if c.iter().copied().max().unwrap_or(0) >= 32 {
        c
    } else {
        [48, 48, 48]
    }
}

impl Palette {
    /// The palette of the built-in demo objects on the default green screen.
    pub fn demo() -> Palette {
        let names = ["blue", "red", "yellow", "purple"];
        Palette {
            background: ColourClass::background(crate::render::RenderOptions::default().background),
            exclude: vec![ColourClass::skin()],
            classes: crate::mesh::demo::PALETTE
                .iter()
                .zip(names)
                .map(|(&c, n)| ColourClass::around(n, c))
                .collect(),
            min_intensity: 0.004,
        }
    }

    /// Checks every class; at most 254 object classes.
    pub fn validate(&self) -> Result<(), String> {
        if self.classes.is_empty() || self.classes.len() > 254 {
            return Err(format!(
                "a palette needs 1 to 254 object classes, this one has {}",
                self.classes.len()
            ));
        }
        if !(self.min_intensity.is_finite() && self.min_intensity >= 0.0) {
            return Err(format!("min_intensity {} must be >= 0", self.min_intensity));
        }
        self.background.validate()?;
        for c in &self.exclude {
            c.validate()?;
        }
        for c in &self.classes {
            c.validate()?;
            if c.paint == [0, 0, 0] {
                return Err(format!(
                    "class '{}' is painted black, the colour of 'not the object'",
                    c.name
                ));
            }
        }
        Ok(())
    }

    /// The class index of a pixel (`None`: background or no class), computed exactly.
    ///
    /// A pixel that no class accepts may be a mixture of the object and the background (an
    /// edge, blurred): it is split by non-negative least squares into `x a + y g` (class albedo
    /// `a`, background `g`, linear RGB); when the split explains it (residual within the class's
    /// tolerance) it goes to the class if the object's share of its intensity is at least half.
    pub fn classify(&self, c: [u8; 3]) -> Option<usize> {
        let p = linear(c);
        if (p[0] + p[1] + p[2]) / 3.0 < self.min_intensity {
            return None;
        }
        let mut best: Option<(Option<usize>, f32)> = self.background.score(p).map(|s| (None, s));
        for k in &self.exclude {
            if let Some(s) = k.score(p) {
                if best.is_none_or(|(_, bs)| s < bs) {
                    best = Some((None, s));
                }
            }
        }
        for (i, k) in self.classes.iter().enumerate() {
            if let Some(s) = k.score(p) {
                if best.is_none_or(|(_, bs)| s < bs) {
                    best = Some((Some(i), s));
                }
            }
        }
        if let Some((k, _)) = best {
            return k;
        }
        let g = linear(self.background.albedo);
        let pn = dot(p, p).sqrt();
        let mut mix: Option<(Option<usize>, f32)> = None;
        let candidates = self
            .exclude
            .iter()
            .map(|k| (None, k))
            .chain(self.classes.iter().enumerate().map(|(i, k)| (Some(i), k)));
        for (i, k) in candidates {
            let a = linear(k.albedo);
            let Some((x, y, res)) = split(p, a, g) else {
                continue;
            };
            let sin_tol = k.tolerance_deg.to_radians().sin();
            let share = x * (a[0] + a[1] + a[2]);
            let bg = y * (g[0] + g[1] + g[2]);
            if res <= sin_tol * pn && share >= bg && mix.is_none_or(|(_, r)| res < r) {
                mix = Some((i, res));
            }
        }
        mix.and_then(|m| m.0)
    }
}

/// Non-negative least squares `p ~ x a + y g`: `(x, y, residual norm)`, `None` when `a` and
/// `g` are parallel.
fn split(p: [f32; 3], a: [f32; 3], g: [f32; 3]) -> Option<(f32, f32, f32)> {
    let (aa, gg, ag) = (dot(a, a), dot(g, g), dot(a, g));
    let (pa, pg) = (dot(p, a), dot(p, g));
    let det = aa * gg - ag * ag;
    if det <= 1e-12 * aa * gg {
        return None;
    }
    let mut x = (pa * gg - pg * ag) / det;
    let mut y = (pg * aa - pa * ag) / det;
    if x < 0.0 {
        x = 0.0;
        y = (pg / gg).max(0.0);
    } else if y < 0.0 {
        y = 0.0;
        x = (pa / aa).max(0.0);
    }
    let r: [f32; 3] = std::array::from_fn(|k| p[k] - x * a[k] - y * g[k]);
    Some((x, y, dot(r, r).sqrt()))
}

/// Bits kept per channel by the [`Classifier`] table.
const LUT_BITS: u32 = 7;

/// A [`Palette`] tabulated for speed: `classify` is one lookup in a 2 MiB table.
///
/// Threading: immutable after construction, `Sync`; share one between threads.
#[derive(Debug, Clone)]
pub struct Classifier {
    palette: Palette,
    /// `0`: not the object; `k + 1`: class `k`.
    table: Vec<u8>,
}

impl Classifier {
    /// Tabulates `palette` (about 2 million exact classifications, in parallel).
    pub fn new(palette: &Palette) -> Result<Classifier, String> {
        palette.validate()?;
        let n = 1usize << (3 * LUT_BITS);
        let half = 1u32 << (8 - LUT_BITS - 1);
        let mut table = vec![0u8; n];
        table
            .par_chunks_mut(1 << (2 * LUT_BITS))
            .enumerate()
            .for_each(|(r, chunk)| {
                for (i, out) in chunk.iter_mut().enumerate() {
                    let g = i >> LUT_BITS;
                    let b = i & ((1 << LUT_BITS) - 1);
                    // The centre of the cell of 8-bit values that share these top bits.
                    let level = |q: usize| ((q as u32) << (8 - LUT_BITS)) + half;
                    let c = [level(r), level(g), level(b)].map(|v| v.min(255) as u8);
                    *out = palette.classify(c).map_or(0, |k| (k + 1) as u8);
                }
            });
        Ok(Classifier {
            palette: palette.clone(),
            table,
        })
    }

    /// The palette tabulated.
    pub fn palette(&self) -> &Palette {
        &self.palette
    }

    /// `0` when the pixel is not the object, `k + 1` for class `k`.
    #[inline]
    pub fn code(&self, c: [u8; 3]) -> u8 {
        let s = 8 - LUT_BITS;
        let i = ((c[0] as usize >> s) << (2 * LUT_BITS))
            | ((c[1] as usize >> s) << LUT_BITS)
            | (c[2] as usize >> s);
        self.table.get(i).copied().unwrap_or(0)
    }

    /// The class index of a pixel (`None`: background or no class).
    #[inline]
    pub fn classify(&self, c: [u8; 3]) -> Option<usize> {
        match self.code(c) {
            0 => None,
            k => Some(k as usize - 1),
        }
    }

    /// The paint of code `code` scaled by the shade factor of the pixel `px` (sRGB 8-bit)
    /// relative to the class albedo, in linear light, `t` capped to `[0.1, 1]`; never black
    /// (black for code 0).
    pub fn paint_shaded(&self, code: u8, px: [u8; 3]) -> [u8; 3] {
        let Some(class) = self.class_of(code) else {
            return [0, 0, 0];
        };
        let dec = crate::render::decode_srgb8;
        let Some(t) = shade_factor(px.map(dec), class.albedo.map(dec)) else {
            return class.paint;
        };
        let t = t.clamp(0.1, 1.0);
        visible_paint(class.paint.map(|v| crate::render::encode_srgb8(dec(v) * t)))
    }

    /// The paint of code `code` (black for 0).
    #[inline]
    pub fn paint(&self, code: u8) -> [u8; 3] {
        self.class_of(code).map_or([0, 0, 0], |c| c.paint)
    }

    /// The class of code `code` (`None` for 0 and for codes past the palette).
    #[inline]
    fn class_of(&self, code: u8) -> Option<&ColourClass> {
        code.checked_sub(1)
            .and_then(|k| self.palette.classes.get(k as usize))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_palette_classifies_its_own_colours_under_shading() {
        let p = Palette::demo();
        let lut = Classifier::new(&p).unwrap();
        for (k, &c) in crate::mesh::demo::PALETTE.iter().enumerate() {
            for shade in [0.35f32, 0.6, 1.0, 1.1] {
                let lin = linear(c).map(|v| crate::mesh::linear_to_srgb((v * shade).min(1.0)));
                let s = lin.map(|v| (v * 255.0).round() as u8);
                assert_eq!(p.classify(s), Some(k), "{c:?} at shade {shade}");
                assert_eq!(lut.classify(s), Some(k), "{c:?} at shade {shade} (table)");
            }
        }
        assert_eq!(p.classify([40, 170, 60]), None, "green screen");
        assert_eq!(p.classify([12, 60, 20]), None, "green screen in shadow");
        assert_eq!(p.classify([3, 3, 3]), None, "black");
        for skin in [
            [255, 219, 186],
            [214, 164, 128],
            [141, 94, 62],
            [96, 62, 42],
        ] {
            assert_eq!(p.classify(skin), None, "skin {skin:?}");
        }
        assert_eq!(lut.paint(0), [0, 0, 0]);
        assert_eq!(lut.paint(1), crate::mesh::demo::PALETTE[0]);
    }

    #[test]
    fn shaded_paint_scales_the_class_paint_by_the_shade() {
        let p = Palette::demo();
        let lut = Classifier::new(&p).unwrap();
        let class = &p.classes[0];
        let code = lut.code(class.albedo);
        assert_eq!(code, 1);
        // Full light: the paint itself; half the light (linear): a darker paint of the same hue.
        let full = lut.paint_shaded(code, class.albedo);
        let half = class
            .albedo
            .map(|v| crate::render::encode_srgb8(0.5 * crate::render::decode_srgb8(v)));
        let dim = lut.paint_shaded(code, half);
        for c in 0..3 {
            assert!((i32::from(full[c]) - i32::from(class.paint[c])).abs() <= 1);
            let want =
                crate::render::encode_srgb8(0.5 * crate::render::decode_srgb8(class.paint[c]));
            assert!((i32::from(dim[c]) - i32::from(want)).abs() <= 2, "{dim:?}");
        }
        assert_eq!(lut.paint_shaded(0, class.albedo), [0, 0, 0]);
        // Never black, however dark the pixel.
        assert_ne!(lut.paint_shaded(code, [1, 1, 4]), [0, 0, 0]);
    }

    #[test]
    fn achromatic_classes_are_told_apart_by_shade() {
        let mut p = Palette::demo();
        p.classes = vec![
            ColourClass::around("white", [240, 240, 240]),
            ColourClass::around("grey", [70, 70, 70]),
        ];
        assert_eq!(p.classify([235, 235, 235]), Some(0));
        assert_eq!(p.classify([65, 65, 65]), Some(1));
        assert_eq!(p.classify([170, 170, 170]), Some(0), "white in half shade");
    }

    #[test]
    fn bad_palettes_are_refused() {
        let mut p = Palette::demo();
        p.classes[0].tolerance_deg = f32::NAN;
        assert!(p.validate().is_err());
        let mut p = Palette::demo();
        p.classes[1].paint = [0, 0, 0];
        assert!(Classifier::new(&p).is_err());
        let mut p = Palette::demo();
        p.classes.clear();
        assert!(p.validate().is_err());
    }
}
