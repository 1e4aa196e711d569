//! Domain randomisation: what differs between a clean render and a real D435 frame, each with
//! a probability and a range (`[randomise]` in `dataset.toml`).
//!
//! Drawn before rendering: light direction (towards the camera's side of the object), diffuse
//! intensity, ambient level, light colour temperature, background colour jitter, highlights.
//! Applied to the rendered frame, in this order: background texture (low-frequency value noise on background
//! pixels), occluders (hand-like shapes in skin tones crossing the object: a palm ellipse and
//! four finger capsules, nearer than the object), exposure and white balance (gains in linear
//! light), blur (Gaussian), sensor noise (Gaussian, sRGB levels).
//!
//! The degradations are applied to the region the crop can see (the object's box grown to the
//! crop, plus the blur radius), not to the whole frame: outside it the frame is flat background,
//! which no palette takes for the object, so the preprocessed crop is the same and the cost per
//! sample stays proportional to the object's size.

use crate::math::Vec3;
use crate::mesh::{linear_to_srgb, srgb_to_linear};
use crate::render::Frame;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// One randomised quantity: applied with `probability`, value uniform in `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effect {
    /// Probability in `[0, 1]`.
    pub probability: f32,
    /// Smallest value.
    pub min: f32,
    /// Largest value.
    pub max: f32,
}

impl Effect {
    const fn new(probability: f32, min: f32, max: f32) -> Effect {
        Effect {
            probability,
            min,
            max,
        }
    }

    /// The value drawn, `None` when the effect is not applied. Draws the same number of
    /// random values whatever the outcome, so one effect's settings do not shift the others.
    fn draw(&self, rng: &mut Rng) -> Option<f32> {
        let on = rng.chance(self.probability);
        let v = rng.range(self.min, self.max);
        on.then_some(v)
    }

    fn validate(&self, name: &str) -> Result<(), String> {
        if !(self.probability.is_finite()
            && (0.0..=1.0).contains(&self.probability)
            && self.min.is_finite()
            && self.max.is_finite()
            && self.min <= self.max)
        {
            return Err(format!(
                "randomise.{name}: probability {} must be in [0, 1] and min {} <= max {}",
                self.probability, self.min, self.max
            ));
        }
        Ok(())
    }
}

/// Domain randomisation settings. Units: angles in degrees, temperatures in kelvin, levels in
/// 8-bit sRGB steps, gains as factors, sizes relative to the object's projected radius.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Randomisation {
    /// Angle of the light from the camera's viewing axis (otherwise the default light).
    pub light_angle_deg: Effect,
    /// Diffuse intensity (otherwise 0.75).
    pub diffuse: Effect,
    /// Ambient level (otherwise 0.35).
    pub ambient: Effect,
    /// Light colour temperature (otherwise white).
    pub colour_temperature_k: Effect,
    /// The background (green screen) colour under full light, sRGB 8-bit.
    pub background: [u8; 3],
    /// Background brightness factor.
    pub background_gain: Effect,
    /// Background hue jitter: per-channel gain deviation.
    pub background_tint: Effect,
    /// Amplitude of low-frequency texture on the background, levels.
    pub background_texture: Effect,
    /// Occluder size relative to the object's projected radius (probability: how often one
    /// hand-like occluder crosses the object).
    pub occluder: Effect,
    /// Exposure gain.
    pub exposure: Effect,
    /// White balance: per-channel gain deviation.
    pub white_balance: Effect,
    /// Gaussian blur sigma, pixels.
    pub blur_sigma: Effect,
    /// Gaussian noise sigma, levels.
    pub noise_sigma: Effect,
    /// Blinn-Phong highlight strength on the object (exponent 24), as the room's lights make
    /// ([`crate::capture::scene`]).
    pub specular: Effect,
}

impl Default for Randomisation {
    fn default() -> Self {
        Randomisation {
            light_angle_deg: Effect::new(1.0, 0.0, 70.0),
            diffuse: Effect::new(1.0, 0.5, 0.95),
            ambient: Effect::new(1.0, 0.2, 0.5),
            colour_temperature_k: Effect::new(0.6, 4500.0, 8000.0),
            background: crate::render::RenderOptions::default().background,
            background_gain: Effect::new(1.0, 0.7, 1.2),
            background_tint: Effect::new(0.5, 0.0, 0.08),
            background_texture: Effect::new(0.5, 0.0, 12.0),
            occluder: Effect::new(0.3, 0.25, 0.6),
            exposure: Effect::new(0.7, 0.75, 1.25),
            white_balance: Effect::new(0.5, 0.0, 0.06),
            blur_sigma: Effect::new(0.5, 0.3, 1.2),
            noise_sigma: Effect::new(0.9, 1.0, 6.0),
            specular: Effect::new(0.5, 0.0, 0.25),
        }
    }
}

impl Randomisation {
    /// No randomisation: the clean default render.
    pub fn none() -> Randomisation {
        let off = Effect::new(0.0, 0.0, 0.0);
        Randomisation {
            light_angle_deg: off,
            diffuse: off,
            ambient: off,
            colour_temperature_k: off,
            background: crate::render::RenderOptions::default().background,
            background_gain: off,
            background_tint: off,
            background_texture: off,
            occluder: off,
            exposure: off,
            white_balance: off,
            blur_sigma: off,
            noise_sigma: off,
            specular: off,
        }
    }

    pub(crate) fn validate(&self) -> Result<(), String> {
        for (n, e) in [
            ("light_angle_deg", &self.light_angle_deg),
            ("diffuse", &self.diffuse),
            ("ambient", &self.ambient),
            ("colour_temperature_k", &self.colour_temperature_k),
            ("background_gain", &self.background_gain),
            ("background_tint", &self.background_tint),
            ("background_texture", &self.background_texture),
            ("occluder", &self.occluder),
            ("exposure", &self.exposure),
            ("white_balance", &self.white_balance),
            ("blur_sigma", &self.blur_sigma),
            ("noise_sigma", &self.noise_sigma),
            ("specular", &self.specular),
        ] {
            e.validate(n)?;
        }
        let in_range = |e: &Effect, lo: f32, hi: f32| e.min >= lo && e.max <= hi;
        if !in_range(&self.colour_temperature_k, 1000.0, 40000.0)
            && self.colour_temperature_k.probability > 0.0
        {
            return Err("randomise.colour_temperature_k must lie in 1000..40000 K".into());
        }
        if !in_range(&self.blur_sigma, 0.0, 8.0) || !in_range(&self.noise_sigma, 0.0, 64.0) {
            return Err(
                "randomise.blur_sigma must lie in [0, 8] px and noise_sigma in [0, 64] levels"
                    .into(),
            );
        }
        if !in_range(&self.occluder, 0.0, 4.0) {
            return Err("randomise.occluder sizes must lie in [0, 4] object radii".into());
        }
        Ok(())
    }

    /// Draws one sample's looks.
    pub(crate) fn draw(&self, rng: &mut Rng) -> Looks {
        let d = crate::render::RenderOptions::default();
        let light = match self.light_angle_deg.draw(rng) {
            Some(a) => {
                // Towards the camera (-z) tilted by `a` in a random azimuth.
                let (a, phi) = (a.to_radians(), rng.range(0.0, std::f32::consts::TAU));
                Vec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), -a.cos())
            }
            None => {
                rng.uniform();
                d.light
            }
        };
        let diffuse = self.diffuse.draw(rng).unwrap_or(d.diffuse);
        let ambient = self.ambient.draw(rng).unwrap_or(d.ambient);
        let light_colour = self
            .colour_temperature_k
            .draw(rng)
            .map_or([1.0; 3], kelvin_to_linear_gain);
        let gain = self.background_gain.draw(rng).unwrap_or(1.0);
        let tint = self.background_tint.draw(rng).unwrap_or(0.0);
        let tints: [f32; 3] = std::array::from_fn(|_| 1.0 + tint * rng.range(-1.0, 1.0));
        let background: [u8; 3] = std::array::from_fn(|k| {
            let l = srgb_to_linear(f32::from(self.background[k]) / 255.0) * gain * tints[k];
            (linear_to_srgb(l.clamp(0.0, 1.0)) * 255.0).round() as u8
        });
        let texture = self.background_texture.draw(rng).unwrap_or(0.0);
        let occluder = self.occluder.draw(rng);
        let exposure = self.exposure.draw(rng).unwrap_or(1.0);
        let wb = self.white_balance.draw(rng).unwrap_or(0.0);
        let white_balance: [f32; 3] = std::array::from_fn(|_| 1.0 + wb * rng.range(-1.0, 1.0));
        let blur = self.blur_sigma.draw(rng).unwrap_or(0.0);
        let noise = self.noise_sigma.draw(rng).unwrap_or(0.0);
        let specular = self.specular.draw(rng).unwrap_or(0.0);
        Looks {
            light,
            diffuse,
            ambient,
            light_colour,
            background,
            texture,
            occluder,
            exposure,
            white_balance,
            blur,
            noise,
            specular,
        }
    }
}

/// The looks of one sample.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Looks {
    pub light: Vec3,
    pub diffuse: f32,
    pub ambient: f32,
    pub light_colour: [f32; 3],
    pub background: [u8; 3],
    pub texture: f32,
    pub occluder: Option<f32>,
    pub exposure: f32,
    pub white_balance: [f32; 3],
    pub blur: f32,
    pub noise: f32,
    pub specular: f32,
}

/// Linear RGB gains of a black body at `k` kelvin, normalised to 1 at 6500 K (Tanner Helland's
/// fit of the Planckian locus in sRGB).
pub fn kelvin_to_linear_gain(k: f32) -> [f32; 3] {
    fn srgb(k: f32) -> [f32; 3] {
        let t = k / 100.0;
        let r = if t <= 66.0 {
            255.0
        } else {
            329.698_73 * (t - 60.0).powf(-0.133_204_76)
        };
        let g = if t <= 66.0 {
            99.470_8 * t.ln() - 161.119_57
        } else {
            288.122_16 * (t - 60.0).powf(-0.075_514_85)
        };
        let b = if t >= 66.0 {
            255.0
        } else if t <= 19.0 {
            0.0
        } else {
            138.517_73 * (t - 10.0).ln() - 305.044_8
        };
        [r, g, b].map(|v| srgb_to_linear((v / 255.0).clamp(0.0, 1.0)))
    }
    let (c, w) = (srgb(k), srgb(6500.0));
    std::array::from_fn(|i| c[i] / w[i].max(1e-6))
}

/// How large the region seen by the crop is.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Roi {
    /// A fixed crop side, pixels.
    Fixed(f32),
    /// A factor of the mask's larger extent.
    Factor(f32),
}

/// 65,536 standard normal values, shared: noise is read from it at a random offset and odd
/// stride per sample (one random draw per row instead of per pixel).
fn normal_table() -> &'static [f32] {
    static T: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        let mut r = Rng::new(0x6e6f697365, 0);
        (0..1 << 16).map(|_| r.normal()).collect()
    })
}

/// Applies the post-render effects of `looks` to `frame`; returns the number of object pixels
/// an occluder hid (the frame's mask is cleared there).
pub(crate) fn apply(frame: &mut Frame, looks: &Looks, rng: &mut Rng, roi: Roi) -> usize {
    let (w, h) = (frame.width as usize, frame.height as usize);
    // Object box and centroid.
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    let (mut sx, mut sy, mut n) = (0u64, 0u64, 0u64);
    for (y, row) in frame.mask.chunks_exact(w).enumerate() {
        for (x, &m) in row.iter().enumerate() {
            if m != 0 {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
                sx += x as u64;
                sy += y as u64;
                n += 1;
            }
        }
    }
    if n == 0 {
        return 0;
    }
    let extent = (x1 - x0 + 1).max(y1 - y0 + 1) as f32;
    let side = match roi {
        Roi::Fixed(s) => s,
        Roi::Factor(f) => f * extent,
    };
    // The crop is centred on the (visible) mask centroid; an occluder can move that by about a
    // quarter of the extent. Blur reads 3 sigma beyond.
    let half = side / 2.0 + extent / 4.0 + 3.0 * looks.blur + 4.0;
    let (cx, cy) = (sx as f32 / n as f32, sy as f32 / n as f32);
    let clampx = |v: f32| v.clamp(0.0, (w - 1) as f32) as usize;
    let clampy = |v: f32| v.clamp(0.0, (h - 1) as f32) as usize;
    let (rx0, rx1) = (clampx(cx - half).min(x0), clampx(cx + half).max(x1));
    let (ry0, ry1) = (clampy(cy - half).min(y0), clampy(cy + half).max(y1));
    // Background texture.
    if looks.texture > 0.0 {
        let cell = 24usize;
        let gw = (rx1 - rx0) / cell + 2;
        let gh = (ry1 - ry0) / cell + 2;
        let grid: Vec<f32> = (0..gw * gh)
            .map(|_| rng.range(-1.0, 1.0) * looks.texture)
            .collect();
        for y in ry0..=ry1 {
            let fy = (y - ry0) as f32 / cell as f32;
            let (gy, ty) = (fy as usize, fy.fract());
            for x in rx0..=rx1 {
                let i = y * w + x;
                if frame.mask[i] != 0 {
                    continue;
                }
                let fx = (x - rx0) as f32 / cell as f32;
                let (gx, tx) = (fx as usize, fx.fract());
                let g = |a: usize, b: usize| grid.get(b * gw + a).copied().unwrap_or(0.0);
                let top = g(gx, gy) + (g(gx + 1, gy) - g(gx, gy)) * tx;
                let bot = g(gx, gy + 1) + (g(gx + 1, gy + 1) - g(gx, gy + 1)) * tx;
                let d = top + (bot - top) * ty;
                for c in &mut frame.rgb[3 * i..3 * i + 3] {
                    *c = (f32::from(*c) + d).round().clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    let hidden = match looks.occluder {
        Some(size) => occlude(frame, rng, size, [x0, y0, x1, y1], [rx0, ry0, rx1, ry1]),
        None => 0,
    };
    // Exposure and white balance: per-channel tables in linear light.
    if looks.exposure != 1.0 || looks.white_balance != [1.0; 3] {
        let tables: [[u8; 256]; 3] = std::array::from_fn(|c| {
            std::array::from_fn(|v| {
                let l =
                    crate::render::decode_srgb8(v as u8) * looks.exposure * looks.white_balance[c];
                crate::render::encode_srgb8(l)
            })
        });
        for y in ry0..=ry1 {
            let row = &mut frame.rgb[3 * (y * w + rx0)..3 * (y * w + rx1 + 1)];
            for px in row.chunks_exact_mut(3) {
                for c in 0..3 {
                    px[c] = tables[c][px[c] as usize];
                }
            }
        }
    }
    if looks.blur > 0.05 {
        blur(frame, looks.blur, [rx0, ry0, rx1, ry1]);
    }
    if looks.noise > 0.0 {
        let table = normal_table();
        let mask = table.len() - 1;
        for y in ry0..=ry1 {
            let mut at = (rng.next_u64() as usize) & mask;
            let stride = ((rng.next_u64() as usize) & 0xff) | 1;
            let row = &mut frame.rgb[3 * (y * w + rx0)..3 * (y * w + rx1 + 1)];
            for c in row.iter_mut() {
                at = (at + stride) & mask;
                *c = (f32::from(*c) + looks.noise * table[at])
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
    }
    hidden
}

/// Separable Gaussian blur of the region `r` (inclusive `[x0, y0, x1, y1]`), edges clamped to
/// the region.
fn blur(frame: &mut Frame, sigma: f32, r: [usize; 4]) {
    let w = frame.width as usize;
    let rad = (2.5 * sigma).ceil().clamp(1.0, 20.0) as usize;
    let k: Vec<f32> = (0..=2 * rad)
        .map(|i| {
            let d = i as f32 - rad as f32;
            (-(d * d) / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let s: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / s).collect();
    let (rw, rh) = (r[2] - r[0] + 1, r[3] - r[1] + 1);
    // Horizontal pass: each row padded by `rad` clamped pixels, into `tmp` (f32, interleaved).
    let mut tmp = vec![0f32; rw * rh * 3];
    let mut line = vec![0f32; (rw + 2 * rad) * 3];
    for y in 0..rh {
        let src = &frame.rgb[3 * ((r[1] + y) * w + r[0])..3 * ((r[1] + y) * w + r[2] + 1)];
        for (i, px) in line.chunks_exact_mut(3).enumerate() {
            let x = i.saturating_sub(rad).min(rw - 1);
            for c in 0..3 {
                px[c] = f32::from(src[3 * x + c]);
            }
        }
        let out = &mut tmp[3 * y * rw..3 * (y + 1) * rw];
        for (x, o) in out.chunks_exact_mut(3).enumerate() {
            let mut acc = [0f32; 3];
            for (j, &kv) in k.iter().enumerate() {
                let p = &line[3 * (x + j)..3 * (x + j) + 3];
                acc[0] += kv * p[0];
                acc[1] += kv * p[1];
                acc[2] += kv * p[2];
            }
            o.copy_from_slice(&acc);
        }
    }
    // Vertical pass, row by row, accumulating whole rows.
    let mut acc = vec![0f32; rw * 3];
    for y in 0..rh {
        acc.iter_mut().for_each(|v| *v = 0.0);
        for (j, &kv) in k.iter().enumerate() {
            let yy = (y + j).saturating_sub(rad).min(rh - 1);
            let row = &tmp[3 * yy * rw..3 * (yy + 1) * rw];
            for (a, &v) in acc.iter_mut().zip(row) {
                *a += kv * v;
            }
        }
        let dst = &mut frame.rgb[3 * ((r[1] + y) * w + r[0])..3 * ((r[1] + y) * w + r[2] + 1)];
        for (d, &a) in dst.iter_mut().zip(&acc) {
            *d = (a + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

/// Skin tones, sRGB (light to dark).
pub const SKIN: [[u8; 3]; 6] = [
    [255, 219, 186],
    [234, 192, 160],
    [214, 164, 128],
    [184, 128, 92],
    [141, 94, 62],
    [96, 62, 42],
];

/// A hand holding the object, as the camera sees it: a palm ellipse outside the object and four
/// finger capsules reaching across it, in a skin tone, nearer than the object (colour and depth).
/// The one definition of a hand, used by the dataset's occluder ([`Randomisation::occluder`])
/// and the room scene's hands ([`crate::capture::scene`]). Image-plane sizes are relative to
/// the object's projected radius (half the larger side of its mask's box).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hand {
    /// Skin tone, sRGB 8-bit (one of [`SKIN`]).
    pub skin: [u8; 3],
    /// Direction from the palm to the finger tips in the image, radians (0: +x).
    pub angle: f32,
    /// Palm radius over the object's projected radius.
    pub size: f32,
    /// Distance from the grip centre to the palm's near side, over the object's radius (the
    /// dataset: 0.2 to 1; above 1 the palm is beside the object). The finger tips end 1.2 palm
    /// radii past the grip centre whatever the reach.
    pub reach: f32,
    /// Offset of the grip from the box centre, over the radius (each axis within +-0.3).
    pub offset: [f32; 2],
    /// How much nearer than the object's nearest point the hand is, millimetres.
    pub gap_mm: u16,
}

impl Hand {
    /// A random hand of palm size `size` (object radii).
    pub fn random(rng: &mut Rng, size: f32) -> Hand {
        let skin = SKIN[rng.index(SKIN.len())];
        let angle = rng.range(0.0, std::f32::consts::TAU);
        let offset = [rng.range(-0.3, 0.3), rng.range(-0.3, 0.3)];
        let reach = rng.range(0.2, 1.0);
        let gap_mm = 30 + rng.index(40) as u16;
        Hand {
            skin,
            angle,
            size,
            reach,
            offset,
            gap_mm,
        }
    }

    /// Draws the hand over the object whose mask box is `obj` (inclusive `[x0, y0, x1, y1]`),
    /// only inside `roi` (inclusive): colour, depth (`gap_mm` nearer than the object's nearest
    /// depth) and the mask (cleared under the hand). Returns the object pixels it hid.
    pub fn draw(&self, frame: &mut Frame, obj: [usize; 4], roi: [usize; 4]) -> usize {
        let w = frame.width as usize;
        let radius = ((obj[2] - obj[0]).max(obj[3] - obj[1]) as f32 / 2.0).max(4.0);
        let (dx, dy) = (self.angle.cos(), self.angle.sin());
        // The palm sits outside the object on the side `-d`, fingers reach across it.
        let palm_r = self.size * radius * 0.9;
        let centre = (
            (obj[0] + obj[2]) as f32 / 2.0 + self.offset[0] * radius,
            (obj[1] + obj[3]) as f32 / 2.0 + self.offset[1] * radius,
        );
        let reach = radius * self.reach;
        let palm = (
            centre.0 - dx * (reach + palm_r),
            centre.1 - dy * (reach + palm_r),
        );
        let finger_len = palm_r * 1.6 + reach;
        let finger_r = palm_r * 0.22;
        let (nx, ny) = (-dy, dx);
        let fingers: [((f32, f32), (f32, f32)); 4] = std::array::from_fn(|i| {
            let off = (i as f32 - 1.5) * finger_r * 2.1;
            let base = (
                palm.0 + nx * off + dx * palm_r * 0.6,
                palm.1 + ny * off + dy * palm_r * 0.6,
            );
            let len = finger_len * [0.85, 1.0, 0.95, 0.75][i];
            (base, (base.0 + dx * len, base.1 + dy * len))
        });
        let nearest = (obj[1]..=obj[3])
            .flat_map(|y| frame.depth[y * w + obj[0]..=y * w + obj[2]].iter().copied())
            .filter(|&d| d != 0)
            .min()
            .unwrap_or(500);
        let depth_mm = nearest.saturating_sub(self.gap_mm).max(1);
        let lin = self.skin.map(|c| srgb_to_linear(f32::from(c) / 255.0));
        // Only the hand's bounding box needs visiting.
        let mut bx = (palm.0 - palm_r, palm.0 + palm_r);
        let mut by = (palm.1 - palm_r, palm.1 + palm_r);
        for &(a, b) in &fingers {
            bx = (
                bx.0.min(a.0.min(b.0) - finger_r),
                bx.1.max(a.0.max(b.0) + finger_r),
            );
            by = (
                by.0.min(a.1.min(b.1) - finger_r),
                by.1.max(a.1.max(b.1) + finger_r),
            );
        }
        let span = |lo: f32, hi: f32, a: usize, b: usize| -> Option<(usize, usize)> {
            let l = (lo.floor().max(a as f32)) as usize;
            let h = (hi.ceil().min(b as f32)) as usize;
            (hi >= a as f32 && lo <= b as f32 && l <= h).then_some((l, h))
        };
        let (Some((hx0, hx1)), Some((hy0, hy1))) = (
            span(bx.0, bx.1, roi[0], roi[2]),
            span(by.0, by.1, roi[1], roi[3]),
        ) else {
            return 0;
        };
        let mut hidden = 0;
        for y in hy0..=hy1 {
            for x in hx0..=hx1 {
                let (px, py) = (x as f32, y as f32);
                // Palm: an ellipse elongated along d.
                let (ux, uy) = (px - palm.0, py - palm.1);
                let along = ux * dx + uy * dy;
                let across = ux * nx + uy * ny;
                let mut inside =
                    (along / palm_r).powi(2) + (across / (palm_r * 0.85)).powi(2) <= 1.0;
                let mut shade = 1.0 - 0.25 * (across / palm_r).abs().min(1.0);
                if !inside {
                    for &(a, b) in &fingers {
                        let (ex, ey) = (b.0 - a.0, b.1 - a.1);
                        let t = (((px - a.0) * ex + (py - a.1) * ey) / (ex * ex + ey * ey))
                            .clamp(0.0, 1.0);
                        let (qx, qy) = (px - a.0 - t * ex, py - a.1 - t * ey);
                        let d = (qx * qx + qy * qy).sqrt();
                        if d <= finger_r {
                            inside = true;
                            shade = 1.0 - 0.35 * d / finger_r;
                            break;
                        }
                    }
                }
                if inside {
                    let i = y * w + x;
                    if frame.mask[i] != 0 {
                        hidden += 1;
                        frame.mask[i] = 0;
                    }
                    frame.depth[i] = depth_mm;
                    for (o, l) in frame.rgb[3 * i..3 * i + 3].iter_mut().zip(lin) {
                        *o = crate::render::encode_srgb8(l * shade * 0.9);
                    }
                }
            }
        }
        hidden
    }
}

/// Draws a random hand-like occluder over the object; returns the object pixels it hid.
fn occlude(frame: &mut Frame, rng: &mut Rng, size: f32, obj: [usize; 4], roi: [usize; 4]) -> usize {
    Hand::random(rng, size).draw(frame, obj, roi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_temperature_is_warm_below_6500_and_cool_above() {
        let warm = kelvin_to_linear_gain(3500.0);
        let cool = kelvin_to_linear_gain(9000.0);
        let white = kelvin_to_linear_gain(6500.0);
        assert!(warm[0] > warm[2] * 2.0, "{warm:?}");
        assert!(cool[2] > cool[0], "{cool:?}");
        assert!(white.iter().all(|v| (v - 1.0).abs() < 1e-5));
    }

    #[test]
    fn bad_settings_are_refused() {
        let mut r = Randomisation::default();
        r.noise_sigma.probability = 1.5;
        assert!(r.validate().is_err());
        let mut r = Randomisation::default();
        r.blur_sigma.min = 2.0;
        r.blur_sigma.max = 1.0;
        assert!(r.validate().is_err());
        assert!(Randomisation::default().validate().is_ok());
        assert!(Randomisation::none().validate().is_ok());
    }
}
