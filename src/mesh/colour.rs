//! sRGB transfer functions.
//!
//! Mesh colours are stored sRGB-encoded in `[0, 1]` (as OBJ, PLY and texture images hold them);
//! glTF's `COLOR_0` is linear, so the glTF reader and writer convert. The pair is exact for every
//! colour that came from 8 bits (`k / 255`), which is what scanners write: `linear_to_srgb` snaps
//! to the 8-bit level whose linear value it was given.

/// sRGB-encoded `[0, 1]` to linear `[0, 1]` (IEC 61966-2-1), computed in f64.
pub fn srgb_to_linear(s: f32) -> f32 {
    let s = f64::from(s);
    let l = if s <= 0.04045 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    };
    l as f32
}

/// Linear `[0, 1]` to sRGB-encoded `[0, 1]`, the inverse of [`srgb_to_linear`]; exact on values
/// that [`srgb_to_linear`] made from an 8-bit level.
pub fn linear_to_srgb(l: f32) -> f32 {
    let lf = f64::from(l);
    let s = if lf <= 0.0031308 {
        lf * 12.92
    } else {
        1.055 * lf.powf(1.0 / 2.4) - 0.055
    };
    let s = s as f32;
    // Snap to the 8-bit level that maps to exactly this linear value, if there is one.
    let k = (s * 255.0).round();
    if (0.0..=255.0).contains(&k) {
        let level = k / 255.0;
        if srgb_to_linear(level) == l {
            return level;
        }
    }
    s
}

/// An 8-bit channel as `[0, 1]` (`k / 255`).
pub fn unorm8(k: u8) -> f32 {
    f32::from(k) / 255.0
}

/// `[0, 1]` to the nearest 8-bit level (clamped).
pub fn to_unorm8(c: f32) -> u8 {
    (c.clamp(0.0, 1.0) * 255.0).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eight_bit_levels_round_trip_exactly() {
        for k in 0..=255u8 {
            let s = unorm8(k);
            assert_eq!(linear_to_srgb(srgb_to_linear(s)), s, "level {k}");
            assert_eq!(to_unorm8(s), k);
        }
    }

    #[test]
    fn arbitrary_values_round_trip_closely() {
        for i in 0..=10_000 {
            let s = i as f32 / 10_000.0;
            let back = linear_to_srgb(srgb_to_linear(s));
            assert!((back - s).abs() <= 1e-6, "{s} -> {back}");
        }
    }
}
