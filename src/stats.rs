//! Spreads of measurements: one definition of the median and the percentiles for every report
//! (`vrprops eval`, `vrprops track`'s summary, the test sets, the palette calibration).
//!
//! A quantile is the value at rank `round((n - 1) q)` of the sorted finite values (nearest rank,
//! no interpolation): a value that was measured, and the median of an even count is the upper
//! of the two middle values.

use serde::{Deserialize, Serialize};

/// The `q` quantile (`0 <= q <= 1`) of the finite values of `v` (any order), `None` when there
/// are none.
pub fn quantile(v: &[f32], q: f64) -> Option<f32> {
    quantiles(v, &[q]).pop().flatten()
}

/// The quantiles `qs` of the finite values of `v`, sorting once; `None` each when there are
/// none.
pub fn quantiles(v: &[f32], qs: &[f64]) -> Vec<Option<f32>> {
    let mut s: Vec<f32> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f32::total_cmp);
    qs.iter().map(|&q| at(&s, q)).collect()
}

/// The mean of the finite values of `v`, `None` when there are none (a rigid prop has no
/// weights to average).
pub fn mean(v: &[f32]) -> Option<f32> {
    let (sum, n) = v
        .iter()
        .filter(|x| x.is_finite())
        .fold((0.0f64, 0usize), |(s, n), &x| (s + f64::from(x), n + 1));
    (n > 0).then(|| (sum / n as f64) as f32)
}

fn at(sorted: &[f32], q: f64) -> Option<f32> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let r = ((n - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted.get(r.min(n - 1)).copied()
}

/// Median and 90th percentile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Spread {
    /// Median.
    pub median: f32,
    /// 90th percentile.
    pub p90: f32,
}

impl Spread {
    /// The spread of the finite values of `v` (0 and 0 when there are none).
    pub fn of(v: &[f32]) -> Spread {
        let q = quantiles(v, &[0.5, 0.9]);
        Spread {
            median: q[0].unwrap_or(0.0),
            p90: q[1].unwrap_or(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f32> = (1..=10).rev().map(|v| v as f32).collect();
        assert_eq!(quantile(&v, 0.5), Some(6.0));
        assert_eq!(mean(&[1.0, f32::NAN, 3.0]), Some(2.0));
        assert_eq!(mean(&[]), None);
        assert_eq!(quantile(&v, 0.9), Some(9.0));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&v, 1.0), Some(10.0));
        assert_eq!(quantile(&[3.0, f32::NAN, 1.0, 2.0], 0.5), Some(2.0));
        assert_eq!(quantile(&[f32::NAN], 0.5), None);
        assert_eq!(quantile(&[], 0.9), None);
        let s = Spread::of(&v);
        assert_eq!((s.median, s.p90), (6.0, 9.0));
        assert_eq!(Spread::of(&[]), Spread::default());
    }
}
