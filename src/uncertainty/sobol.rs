//! Sobol sensitivity indices from the Saltelli design (docs/model.md §20).
//!
//! Two independent sample matrices `A` and `B` (`N × d`) and, for each input `i`, `A_B^(i)`: `A`
//! with its column `i` from `B`. The model runs on every row of the three kinds: `N (d + 2)`
//! runs. With `V` the variance of the `2N` outputs `f(A)`, `f(B)`:
//!
//! - first order (Saltelli et al. 2010): `S_i = (1/N) Σ_j (f(B)_j − f₀) (f(A_B^(i))_j − f(A)_j) / V`,
//!   with the outputs centred on their mean `f₀` over `A` and `B` (`E[f(A_B^(i)) − f(A)] = 0`, so the
//!   centring changes no expectation, but without it the estimator's variance grows with `f₀²`:
//!   an output like the mean WOB, 4e5 N with σ = 50 N, gave `S` in the thousands at N = 64);
//! - total (Jansen 1999): `S_Ti = (1/2N) Σ_j (f(A)_j − f(A_B^(i))_j)² / V`.
//!
//! Intervals: percentile bootstrap over the rows `j` (resampled with replacement, the estimators
//! recomputed with their own `V`), from a generator keyed by the seed, so they are reproducible.

use super::distributions::tagged_rng;
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// The outputs of the Saltelli design for one quantity: row `j` of each kind.
#[derive(Debug, Clone, PartialEq)]
pub struct SaltelliOutputs {
    /// `f(A)_j`.
    pub fa: Vec<f64>,
    /// `f(B)_j`.
    pub fb: Vec<f64>,
    /// `f(A_B^(i))_j`, one vector per input `i`.
    pub fab: Vec<Vec<f64>>,
}

/// First-order and total indices of each input.
#[derive(Debug, Clone, PartialEq)]
pub struct Indices {
    /// `S_i`.
    pub first: Vec<f64>,
    /// `S_Ti`.
    pub total: Vec<f64>,
}

/// The estimators on rows `rows` (indices into the outputs, repeats allowed). `NaN` indices when
/// the outputs do not vary.
pub fn indices_on(out: &SaltelliOutputs, rows: &[usize]) -> Indices {
    let n = rows.len() as f64;
    let mut sum = 0.0;
    for &j in rows {
        sum += out.fa[j] + out.fb[j];
    }
    let mean = sum / (2.0 * n);
    let mut var = 0.0;
    for &j in rows {
        var += (out.fa[j] - mean).powi(2) + (out.fb[j] - mean).powi(2);
    }
    let v = var / (2.0 * n - 1.0);
    let d = out.fab.len();
    let (mut first, mut total) = (vec![0.0; d], vec![0.0; d]);
    for i in 0..d {
        let (mut s1, mut st) = (0.0, 0.0);
        for &j in rows {
            let (a, b, ab) = (out.fa[j], out.fb[j], out.fab[i][j]);
            s1 += (b - mean) * (ab - a);
            st += (a - ab) * (a - ab);
        }
        first[i] = s1 / n / v;
        total[i] = st / (2.0 * n) / v;
    }
    if !(v > 0.0) {
        first.fill(f64::NAN);
        total.fill(f64::NAN);
    }
    Indices { first, total }
}

/// An index with its bootstrap 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The estimate on all rows (null when the output does not vary).
    pub value: Option<f64>,
    /// 2.5 % and 97.5 % percentiles of the bootstrap estimates.
    pub ci95: [Option<f64>; 2],
}

/// The indices of each input with bootstrap intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SobolIndices {
    /// Rows used (rows where every run gave the output).
    pub rows: u64,
    /// First-order `S_i`, one per input.
    pub first: Vec<Estimate>,
    /// Total `S_Ti`, one per input.
    pub total: Vec<Estimate>,
}

/// Bootstrap resamples of the intervals.
pub const BOOTSTRAP_RESAMPLES: usize = 1000;

/// The indices of `out` with percentile-bootstrap 95 % intervals from `resamples` resamples
/// drawn from the generator of (`seed`, `stream`).
pub fn sobol_indices(
    out: &SaltelliOutputs,
    resamples: usize,
    seed: u64,
    stream: u64,
) -> SobolIndices {
    let n = out.fa.len();
    let d = out.fab.len();
    let all: Vec<usize> = (0..n).collect();
    let point = indices_on(out, &all);
    let mut rng = tagged_rng("drillsim sobol bootstrap", seed, stream);
    let (mut boot_first, mut boot_total) = (vec![Vec::new(); d], vec![Vec::new(); d]);
    let mut rows = vec![0usize; n];
    if n > 0 {
        for _ in 0..resamples {
            for r in rows.iter_mut() {
                *r = rng.random_range(0..n);
            }
            let b = indices_on(out, &rows);
            for i in 0..d {
                if b.first[i].is_finite() {
                    boot_first[i].push(b.first[i]);
                }
                if b.total[i].is_finite() {
                    boot_total[i].push(b.total[i]);
                }
            }
        }
    }
    let est = |value: f64, boot: &mut Vec<f64>| {
        boot.sort_by(f64::total_cmp);
        Estimate {
            value: value.is_finite().then_some(value),
            ci95: [
                super::stats::quantile_sorted(boot, 0.025),
                super::stats::quantile_sorted(boot, 0.975),
            ],
        }
    };
    SobolIndices {
        rows: n as u64,
        first: (0..d)
            .map(|i| est(point.first[i], &mut boot_first[i]))
            .collect(),
        total: (0..d)
            .map(|i| est(point.total[i], &mut boot_total[i]))
            .collect(),
    }
}
