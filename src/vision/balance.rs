//! White balance of a frame before its pixels are classified: the colour cast of the room's
//! light (a tungsten lamp at 3,200 K, a cool window at 7,500 K) estimated from the frame's
//! near-grey pixels and divided out. With `TrackerOptions::white_balance` on (the default)
//! the tracker estimates it every few frames and on every acquiring frame, and its
//! acquisition test also tries the lights of the locus ([`Balance::for_light`]) on the prop
//! re-rendered at a candidate pose, a target of known colours, where the frame's estimate
//! fails (a room with few greys, or a warm surface filling it), and keeps the light that
//! passed while the prop stays tracked when the frame's own balance hardly met the prop's
//! classes.
//!
//! Why: the palette's classes are colour directions; a cast turns every one of them. Spot's
//! white, grey and black become its orange and brown under a 3,200 K light (room seed 23: of
//! the pixels rendered white at the true pose, 5,600 observed orange and 7,600 brown), so the
//! acquisition test, which asks the re-rendered prop's classes to meet the observed ones,
//! refused every frame of the sequence, and the network saw wrongly flattened crops. A camera
//! whose auto white balance is off or fooled sends such frames.
//!
//! The estimate (a vote of the frame's near-grey pixels along the black-body locus):
//! 1. every [`SAMPLE_STRIDE`]-th pixel that is neither dark nor clipped is taken into log
//!    chromaticity `(ln r/g, ln b/g)`, linear light;
//! 2. one within [`LOCUS_DIST`] of the locus of black-body light from [`MIN_K`] to [`MAX_K`]
//!    ([`crate::dataset::augment::kelvin_to_linear_gain`], the locus that the room scene's
//!    light and the training's randomisation use) votes for the temperature of the light
//!    under which a grey surface looks like it (a table of the locus over chromaticity, built
//!    once, makes a vote two logarithms and a lookup); saturated surfaces, the studio's green
//!    wall or a red book, lie far from the locus and do not vote;
//! 3. the light is the mode of the votes (smoothed over three [`STEP_K`] steps): the greys,
//!    whites and blacks of a room agree on it, while each tinted surface votes alone;
//! 4. the correction divides each channel by the light's gain, scaled to keep a grey's luma.
//!
//! With fewer than [`MIN_GREY_SHARE`] of the samples voting for the mode (a frame filled by a
//! coloured backdrop, as the studio's) the frame is left as it is. Staying on the locus keeps
//! a scene whose greys lean green or magenta from being pulled off it. A surface of a warm
//! tint filling much of the frame (a beige wall) pulls the estimate towards a warm light. What
//! it changes on the room scene: docs/results.md.
//!
//! Threading: pure functions; [`Balance`] is a small `Copy` value.

use crate::camera::{window_rows, Window};
use crate::dataset::augment::kelvin_to_linear_gain;
use crate::render::{decode_srgb8, encode_srgb8};

/// Every this many pixels is sampled for the estimate (about 17,700 of an 848x480 frame).
pub const SAMPLE_STRIDE: usize = 23;
/// Least share of the samples that must vote for the light (lie near the locus, module doc)
/// for a correction.
pub const MIN_GREY_SHARE: f32 = 0.05;
/// Lowest colour temperature of the light estimated, kelvin.
pub const MIN_K: f32 = 2500.0;
/// Highest colour temperature of the light estimated, kelvin.
pub const MAX_K: f32 = 10000.0;
/// Step of the search along the locus, kelvin.
const STEP_K: f32 = 50.0;
/// Samples darker (mean linear level) than this carry too little colour.
const MIN_LEVEL: f32 = 0.01;
/// Samples with a channel at or above this sRGB value are clipped.
const MAX_SRGB: u8 = 250;

/// Steps of the locus searched.
const LOCUS_STEPS: usize = ((MAX_K - MIN_K) / STEP_K) as usize + 1;

/// Side of a cell of the table of [`Locus`], in log chromaticity.
const CELL: f32 = 0.01;

/// The black-body locus tabulated over log chromaticity `(ln r/g, ln b/g)`: for each cell of
/// [`CELL`] the step of the locus nearest its centre, if within [`LOCUS_DIST`] (built once;
/// a sample then costs two logarithms and a lookup).
struct Locus {
    /// Lowest `ln r/g` and `ln b/g` of the table.
    origin: [f32; 2],
    /// Cells along `ln r/g` and `ln b/g`.
    size: [usize; 2],
    /// Row-major over `ln b/g`, then `ln r/g`; [`NONE`] far from the locus.
    steps: Vec<u8>,
}

/// A cell of [`Locus`] far from the locus.
const NONE: u8 = u8::MAX;
const _: () = assert!(LOCUS_STEPS < NONE as usize);

impl Locus {
    /// The table, built on first use.
    fn get() -> &'static Locus {
        static LOCUS: std::sync::OnceLock<Locus> = std::sync::OnceLock::new();
        LOCUS.get_or_init(Locus::new)
    }

    fn new() -> Locus {
        let points: Vec<[f32; 2]> = (0..LOCUS_STEPS)
            .map(|i| chroma(kelvin_to_linear_gain(kelvin_of(i))))
            .collect();
        let lo = |c: usize| points.iter().map(|p| p[c]).fold(f32::INFINITY, f32::min) - LOCUS_DIST;
        let hi = |c: usize| {
            points
                .iter()
                .map(|p| p[c])
                .fold(f32::NEG_INFINITY, f32::max)
                + LOCUS_DIST
        };
        let origin = [lo(0), lo(1)];
        let size = [0, 1].map(|c| ((hi(c) - origin[c]) / CELL).ceil().max(1.0) as usize);
        let mut steps = vec![NONE; size[0] * size[1]];
        for (j, row) in steps.chunks_exact_mut(size[0]).enumerate() {
            for (i, cell) in row.iter_mut().enumerate() {
                let c = [
                    origin[0] + (i as f32 + 0.5) * CELL,
                    origin[1] + (j as f32 + 0.5) * CELL,
                ];
                let (k, d2) = points
                    .iter()
                    .map(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2))
                    .enumerate()
                    .fold((0, f32::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
                if d2 <= LOCUS_DIST * LOCUS_DIST {
                    *cell = k as u8;
                }
            }
        }
        Locus {
            origin,
            size,
            steps,
        }
    }

    /// The step of the locus whose light turns grey into the colour `l` (linear RGB), if `l`
    /// lies within [`LOCUS_DIST`] of the locus.
    fn nearest(&self, l: [f32; 3]) -> Option<usize> {
        let c = chroma(l);
        let i = ((c[0] - self.origin[0]) / CELL).floor();
        let j = ((c[1] - self.origin[1]) / CELL).floor();
        if !(i >= 0.0 && j >= 0.0 && (i as usize) < self.size[0] && (j as usize) < self.size[1]) {
            return None;
        }
        match self.steps[j as usize * self.size[0] + i as usize] {
            NONE => None,
            k => Some(usize::from(k)),
        }
    }
}

/// The colour temperature of step `i` of the locus, kelvin.
fn kelvin_of(i: usize) -> f32 {
    MIN_K + i as f32 * STEP_K
}

/// Log chromaticity `(ln r/g, ln b/g)` of a linear colour.
fn chroma(l: [f32; 3]) -> [f32; 2] {
    let g = l[1].max(1e-4);
    [(l[0].max(1e-4) / g).ln(), (l[2].max(1e-4) / g).ln()]
}

/// Largest log-chromaticity distance of a colour from the locus that still votes for its
/// light (0.08: about 8% in each ratio).
const LOCUS_DIST: f32 = 0.08;

/// The Rec. 709 luma of a linear RGB colour.
pub fn luma(linear: [f32; 3]) -> f32 {
    0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]
}

/// A frame's white balance: per-channel lookup tables from the frame's sRGB values to
/// corrected ones.
#[derive(Clone, Copy)]
pub struct Balance {
    /// Colour temperature of the light estimated, kelvin (6,500: none).
    pub kelvin: f32,
    /// Linear gains applied, red, green, blue.
    pub gains: [f32; 3],
    luts: [[u8; 256]; 3],
}

impl std::fmt::Debug for Balance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Balance")
            .field("kelvin", &self.kelvin)
            .field("gains", &self.gains)
            .finish_non_exhaustive()
    }
}

impl Default for Balance {
    fn default() -> Self {
        Balance::with_gains(6500.0, [1.0; 3])
    }
}

impl Balance {
    /// The correction of linear `gains` (each clamped to [0.25, 4]).
    pub fn with_gains(kelvin: f32, gains: [f32; 3]) -> Balance {
        let gains = gains.map(|g| {
            if g.is_finite() {
                g.clamp(0.25, 4.0)
            } else {
                1.0
            }
        });
        let luts = std::array::from_fn(|c| {
            std::array::from_fn(|v| encode_srgb8(decode_srgb8(v as u8) * gains[c]))
        });
        Balance {
            kelvin,
            gains,
            luts,
        }
    }

    /// The balance of an RGB8 image (module doc); `None` when too few of its pixels lie near
    /// the locus to tell its light (no evidence of a white light either).
    pub fn estimate(rgb: &[u8]) -> Option<Balance> {
        let locus = Locus::get();
        let mut votes = [0u32; LOCUS_STEPS];
        let mut samples = 0u32;
        for p in rgb.chunks_exact(3).step_by(SAMPLE_STRIDE) {
            if p.iter().any(|&v| v >= MAX_SRGB) {
                continue;
            }
            let l = [p[0], p[1], p[2]].map(decode_srgb8);
            if (l[0] + l[1] + l[2]) / 3.0 < MIN_LEVEL {
                continue;
            }
            samples += 1;
            if let Some(i) = locus.nearest(l) {
                votes[i] += 1;
            }
        }
        // The mode of the votes, smoothed over three steps.
        let smoothed = |i: usize| {
            let lo = i.saturating_sub(1);
            let hi = (i + 2).min(LOCUS_STEPS);
            votes[lo..hi].iter().sum::<u32>()
        };
        let best = (0..LOCUS_STEPS).max_by_key(|&i| (smoothed(i), std::cmp::Reverse(i)))?;
        if samples == 0 || (smoothed(best) as f32) < MIN_GREY_SHARE * samples as f32 {
            return None;
        }
        Some(Balance::for_light(kelvin_of(best)))
    }

    /// The correction of a light of `kelvin` on the black-body locus: each channel divided by
    /// the light's gain, scaled to keep a grey's luma.
    pub fn for_light(kelvin: f32) -> Balance {
        let g = kelvin_to_linear_gain(kelvin);
        let inv = g.map(|v| 1.0 / v.max(1e-6));
        // The luma of the light's gains: the correction keeps a grey's brightness.
        let luma = luma(g);
        Balance::with_gains(kelvin, inv.map(|v| v * luma))
    }

    /// This correction with every channel's gain scaled by `gain` as well (an exposure).
    pub fn exposed(&self, gain: f32) -> Balance {
        Balance::with_gains(self.kelvin, self.gains.map(|g| g * gain))
    }

    /// Whether the balance changes nothing.
    pub fn is_identity(&self) -> bool {
        self.gains == [1.0; 3]
    }

    /// One pixel corrected.
    #[inline]
    pub fn pixel(&self, p: [u8; 3]) -> [u8; 3] {
        [
            self.luts[0][usize::from(p[0])],
            self.luts[1][usize::from(p[1])],
            self.luts[2][usize::from(p[2])],
        ]
    }

    /// `rgb` (RGB8, `width x height`) corrected into `out` within the rows of `win` (the
    /// pixels a tracker looks at); `out` is resized to the image and is 0 outside them.
    pub fn apply_in(
        &self,
        rgb: &[u8],
        (width, height, win): (u32, u32, Window),
        out: &mut Vec<u8>,
    ) {
        let (w, h) = (width as usize, height as usize);
        out.clear();
        out.resize(rgb.len(), 0);
        if rgb.len() != 3 * w * h {
            return;
        }
        for r in window_rows(win, w, h) {
            let src = &rgb[3 * r.start..3 * r.end];
            let dst = &mut out[3 * r.start..3 * r.end];
            for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(3)) {
                d.copy_from_slice(&self.pixel([s[0], s[1], s[2]]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::palette::angle_deg;

    /// An image of grey and coloured patches under a light of `k` kelvin.
    fn room(k: f32) -> Vec<u8> {
        let light = kelvin_to_linear_gain(k);
        let albedos = [
            [0.5, 0.5, 0.5],
            [0.8, 0.8, 0.8],
            [0.2, 0.2, 0.2],
            [0.6, 0.1, 0.1],
            [0.1, 0.5, 0.1],
        ];
        (0..10_000)
            .flat_map(|i| {
                let a: [f32; 3] = albedos[i % albedos.len()];
                (0..3).map(move |c| encode_srgb8(a[c] * light[c] * 0.9))
            })
            .collect()
    }

    #[test]
    fn a_tungsten_cast_is_found_and_divided_out() {
        let rgb = room(3200.0);
        let b = Balance::estimate(&rgb).unwrap();
        assert!((b.kelvin - 3200.0).abs() <= 300.0, "{b:?}");
        let grey = b.pixel([rgb[0], rgb[1], rgb[2]]).map(decode_srgb8);
        assert!(angle_deg(grey, [1.0; 3]) < 2.0, "{grey:?}");
        // Before the correction the grey patch is far off grey.
        let cast = [rgb[0], rgb[1], rgb[2]].map(decode_srgb8);
        assert!(angle_deg(cast, [1.0; 3]) > 10.0, "{cast:?}");
    }

    #[test]
    fn a_neutral_light_is_left_nearly_alone() {
        let b = Balance::estimate(&room(6500.0)).unwrap();
        assert!((b.kelvin - 6500.0).abs() <= 300.0, "{b:?}");
        assert!(b.gains.iter().all(|g| (g - 1.0).abs() < 0.05), "{b:?}");
    }

    #[test]
    fn a_frame_of_saturated_colour_is_not_corrected() {
        let green: Vec<u8> = (0..10_000).flat_map(|_| [40u8, 170, 60]).collect();
        // No estimate at all, which a tracker keeps its last one for.
        assert!(Balance::estimate(&green).is_none());
        assert!(Balance::estimate(&[]).is_none());
        assert!(Balance::estimate(&room(3200.0)).is_some());
    }

    #[test]
    fn the_correction_is_written_in_the_window_only() {
        let b = Balance::with_gains(3200.0, [0.5, 1.0, 2.0]);
        let rgb = vec![128u8; 3 * 4 * 3];
        let mut out = Vec::new();
        b.apply_in(&rgb, (4, 3, [0, 1, 4, 1]), &mut out);
        assert_eq!(out.len(), rgb.len());
        assert!(out[..12].iter().all(|&v| v == 0));
        assert!(out[24..].iter().all(|&v| v == 0));
        assert!(
            out[12] < 128 && out[13] == 128 && out[14] > 128,
            "{:?}",
            &out[12..15]
        );
    }
}
