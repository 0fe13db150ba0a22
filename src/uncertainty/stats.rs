//! Statistics of the uncertain-parameter runs (docs/model.md §20): proportions with Wilson score
//! intervals, and the mean, standard deviation and quantiles of an output.

use serde::{Deserialize, Serialize};

/// The standard normal quantile of 0.975: a 95 % two-sided interval.
pub const Z95: f64 = 1.959_963_984_540_054;

/// The Wilson score interval of `k` successes in `n` trials at the normal quantile `z`:
/// `(p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n)`, `p̂ = k/n`. `(0, 1)` when `n = 0`.
pub fn wilson_interval(k: u64, n: u64, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (nf, p) = (n as f64, k as f64 / n as f64);
    let z2 = z * z;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = z / denom * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// A proportion with its Wilson 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Proportion {
    /// Runs where it holds.
    pub count: u64,
    /// Runs counted.
    pub n: u64,
    /// `count / n` (null when `n = 0`).
    pub p: Option<f64>,
    /// Wilson 95 % interval `[low, high]`.
    pub wilson95: [f64; 2],
}

impl Proportion {
    /// The proportion of `true` in `flags`.
    pub fn of(flags: impl IntoIterator<Item = bool>) -> Self {
        let (mut count, mut n) = (0u64, 0u64);
        for f in flags {
            n += 1;
            count += u64::from(f);
        }
        let (lo, hi) = wilson_interval(count, n, Z95);
        Self {
            count,
            n,
            p: (n > 0).then(|| count as f64 / n as f64),
            wilson95: [lo, hi],
        }
    }
}

/// The `q` quantile (0 ≤ q ≤ 1) of sorted values by linear interpolation between order
/// statistics (Hyndman & Fan type 7, the default of R and NumPy).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// Mean, standard deviation (divisor n − 1) and the 5, 50 and 95 % quantiles of an output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Values counted (runs where the output is defined).
    pub n: u64,
    /// Mean.
    pub mean: Option<f64>,
    /// Standard deviation (null for fewer than two values).
    pub std: Option<f64>,
    /// 5 % quantile.
    pub q05: Option<f64>,
    /// Median.
    pub q50: Option<f64>,
    /// 95 % quantile.
    pub q95: Option<f64>,
}

impl Spread {
    /// The spread of `values` (non-finite values are not counted).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let mean = (n > 0).then(|| v.iter().sum::<f64>() / n as f64);
        let std = mean
            .filter(|_| n >= 2)
            .map(|m| (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1) as f64).sqrt());
        Self {
            n: n as u64,
            mean,
            std,
            q05: quantile_sorted(&v, 0.05),
            q50: quantile_sorted(&v, 0.5),
            q95: quantile_sorted(&v, 0.95),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_hand_values() {
        // k = 0, n = 10: upper bound z²/(n + z²) = 3.8415/13.8415 = 0.27753.
        let (lo, hi) = wilson_interval(0, 10, Z95);
        assert_eq!(lo, 0.0);
        assert!((hi - 3.841_458_820_694_124 / 13.841_458_820_694_124).abs() < 1e-12);
        // k = 5, n = 10: symmetric about 0.5.
        let (lo, hi) = wilson_interval(5, 10, Z95);
        assert!((lo + hi - 1.0).abs() < 1e-12);
    }

    #[test]
    fn quantiles_interpolate() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile_sorted(&v, 0.5), Some(3.0));
        assert_eq!(quantile_sorted(&v, 0.05), Some(1.2));
        assert_eq!(quantile_sorted(&v, 0.95), Some(4.8));
    }
}
