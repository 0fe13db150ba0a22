//! Window metrics of docs/model.md §13, accumulated over every time step in the window.
//!
//! Memory does not grow with the window: min/max/sums are running values, and the bit speed is
//! kept only as the means of at most [`MAX_PERIOD_BINS`] equal bins of consecutive steps, from
//! which the period is found (see [`WindowAccumulator`] and [`autocorrelation_period`]).

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::{Deserialize, Serialize};

/// At most this many bins of bit speed are kept per window (2¹⁶: 1 MiB of sums and counts).
/// A window of `n` steps is cut into bins of `m = ⌈n / 2¹⁶⌉` consecutive steps, so the
/// autocorrelation is sampled every `h = m Δt`: every step (`m = 1`) up to 65 536 steps
/// (e.g. 13 s at Δt = 2e-4 s, 50 s at 7.7e-4 s), 18 ms for a 1200-s window at 2e-4 s.
pub const MAX_PERIOD_BINS: usize = 1 << 16;

/// The bin means must keep this share of the step-by-step variance of the bit speed for a period
/// to be reported: below it the bit speed varies mostly within a bin, i.e. faster than the bins
/// resolve (a sinusoid keeps `sinc²(h/T)`: 0.8 at `T ≈ 3.6 h`), and the binned signal could show
/// an alias instead of the period.
pub const MIN_RESOLVED_VARIANCE: f64 = 0.8;

/// A time window `[t0, t1]` [s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
}

/// Min, max and mean of a quantity over a window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MinMaxMean {
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Mean over the steps.
    pub mean: f64,
}

/// The metrics of one window.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowMetrics {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Bit speed [rad/s].
    pub bit_speed: MinMaxMean,
    /// Stick-slip severity `(max − min) / (2 mean)` of bit speed; `None` (JSON null) when the
    /// window's mean bit speed is not positive.
    pub ssi: Option<f64>,
    /// Bit speed below `0.1 ω_d` somewhere in the window (ω_d in force at `t1`).
    pub stick_slip: bool,
    /// Dominant period of the bit speed [s] (docs/model.md §13): the lag of the highest peak of its
    /// normalised autocorrelation after the first zero crossing, if above 0.5, refined by a
    /// parabola; `None` (null) when there is none (e.g. fewer than two cycles in the window).
    /// See [`autocorrelation_period`].
    pub period_s: Option<f64>,
    /// Number of periods the window holds, `(t1 − t0) / period_s` (a real number, not a count of
    /// whole cycles); `None` when there is no period.
    #[serde(default)]
    pub cycles: Option<f64>,
    /// Weight on bit [N].
    pub wob: MinMaxMean,
    /// Torque on bit [N·m].
    pub tob: MinMaxMean,
    /// Share of the window's steps with WOB = 0.
    pub bit_bounce_fraction: f64,
    /// Maximum lateral bit excursion `max √(v² + w²)` [m].
    pub max_lateral_m: f64,
    /// Number of steps in the window.
    pub steps: u64,
}

impl WindowMetrics {
    /// A warning when the window is too short for its metrics to be trusted: it holds fewer than
    /// two periods of the bit speed, or it shows stick-slip without a period (the
    /// autocorrelation finds none, as with fewer than two cycles). The mean and SSI of such a
    /// window depend on where in the cycle it starts and ends.
    pub fn warning(&self) -> Option<String> {
        let span = format!("{}–{} s", fmt_plain(self.t0), fmt_plain(self.t1));
        match (self.period_s, self.cycles) {
            (Some(p), Some(c)) if c < 2.0 => Some(format!(
                "window {span} holds only {c:.2} periods of the bit speed (period {p:.3} s): its \
                 mean and SSI depend on where the cycle is cut; use a window of at least {} s",
                fmt_plain((2.0 * p * 100.0).ceil() / 100.0)
            )),
            (None, _) if self.stick_slip => Some(format!(
                "window {span} shows stick-slip but no period: it holds fewer than two cycles or \
                 the motion is not periodic; its mean and SSI depend on where the cycle is cut: \
                 widen the window"
            )),
            _ => None,
        }
    }
}

/// The warnings of a set of windows (see [`WindowMetrics::warning`]), in window order.
pub fn window_warnings(windows: &[WindowMetrics]) -> Vec<String> {
    windows.iter().filter_map(WindowMetrics::warning).collect()
}

/// A number for a message: shortest form, 4 significant digits at most.
fn fmt_plain(v: f64) -> String {
    crate::output::format::fmt_sig(v, 4)
}

#[derive(Debug, Clone, Copy)]
struct Running {
    min: f64,
    max: f64,
    sum: f64,
}

impl Running {
    fn new() -> Self {
        Self {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            sum: 0.0,
        }
    }
    #[inline]
    fn push(&mut self, x: f64) {
        self.min = self.min.min(x);
        self.max = self.max.max(x);
        self.sum += x;
    }
    fn finish(&self, n: u64) -> MinMaxMean {
        MinMaxMean {
            min: self.min,
            max: self.max,
            mean: self.sum / n.max(1) as f64,
        }
    }
}

/// Bit speed of a window as the means of equal bins of consecutive steps, sized up front.
#[derive(Debug, Clone)]
struct SpeedBins {
    /// Steps per bin `m`.
    per_bin: u64,
    /// Per bin: sum of `x − shift`.
    sum: Vec<f64>,
    /// Per bin: number of steps.
    count: Vec<u64>,
    /// Subtracted from every value before summing (the first value), against cancellation.
    shift: f64,
    /// Sum of `(x − shift)` and of `(x − shift)²` over all steps (the step-by-step variance).
    s1: f64,
    s2: f64,
}

impl SpeedBins {
    fn new(expected_steps: f64) -> Self {
        let n = if expected_steps.is_finite() && expected_steps > 0.0 {
            expected_steps.min(1e18) as u64
        } else {
            1
        };
        let per_bin = n.div_ceil(MAX_PERIOD_BINS as u64).max(1);
        // One spare bin for the end-point tolerance.
        let bins = (n.div_ceil(per_bin) as usize + 1).min(MAX_PERIOD_BINS + 1);
        Self {
            per_bin,
            sum: vec![0.0; bins],
            count: vec![0; bins],
            shift: 0.0,
            s1: 0.0,
            s2: 0.0,
        }
    }

    #[inline]
    fn push(&mut self, index: u64, x: f64) {
        if index == 0 {
            self.shift = x;
        }
        let y = x - self.shift;
        let b = ((index / self.per_bin) as usize).min(self.sum.len() - 1);
        self.sum[b] += y;
        self.count[b] += 1;
        self.s1 += y;
        self.s2 += y * y;
    }

    /// The dominant period [s] for steps `dt` apart.
    fn period(&self, dt: f64) -> Option<f64> {
        let used = self.count.iter().take_while(|&&c| c > 0).count();
        let means: Vec<f64> = (0..used)
            .map(|b| self.sum[b] / self.count[b] as f64)
            .collect();
        let n: u64 = self.count[..used].iter().sum();
        if n < 2 || used < 4 {
            return None;
        }
        let mean = self.s1 / n as f64;
        let var_steps = self.s2 / n as f64 - mean * mean;
        let bin_mean = means.iter().sum::<f64>() / used as f64;
        let var_bins = means.iter().map(|y| (y - bin_mean).powi(2)).sum::<f64>() / used as f64;
        if !(var_steps > 0.0) || var_bins < MIN_RESOLVED_VARIANCE * var_steps {
            return None;
        }
        autocorrelation_period(&means, self.per_bin as f64 * dt)
    }
}

/// Accumulates one window's metrics step by step, in memory bounded independently of the
/// window's length: running min/max/sums, and the bit speed as the means of at most
/// [`MAX_PERIOD_BINS`] bins of `m = ⌈n / 2¹⁶⌉` consecutive steps (`n` the window's steps),
/// allocated once here. The period is the autocorrelation period of the bin means
/// ([`autocorrelation_period`]), sampled every `m Δt`: a boxcar average over `m` steps, which
/// leaves the period of a periodic signal unchanged; with `m = 1` it is the period of the
/// steps themselves. Bin averaging shifts the period by less than 0.1 % while a period spans
/// at least 100 bins (tested), and when the bins resolve too little of the variance (see
/// [`MIN_RESOLVED_VARIANCE`]) no period is reported.
#[derive(Debug, Clone)]
pub struct WindowAccumulator {
    window: Window,
    dt: f64,
    speed: Running,
    wob: Running,
    tob: Running,
    bounce: u64,
    max_lateral: f64,
    steps: u64,
    bins: SpeedBins,
}

impl WindowAccumulator {
    /// An accumulator for `window` in a run of step `dt`.
    pub fn new(window: Window, dt: f64) -> Self {
        let expected = ((window.t1 - window.t0) / dt).ceil() + 1.0;
        Self {
            window,
            dt,
            speed: Running::new(),
            wob: Running::new(),
            tob: Running::new(),
            bounce: 0,
            max_lateral: 0.0,
            steps: 0,
            bins: SpeedBins::new(expected),
        }
    }

    /// The window.
    pub fn window(&self) -> Window {
        self.window
    }

    /// Adds step values at `time` if it lies in the window (with a tolerance of a thousandth of
    /// a step for the end points); the bit's lateral displacement is asked of `lateral` only then.
    #[inline]
    pub fn push(
        &mut self,
        time: f64,
        bit_speed: f64,
        wob: f64,
        tob: f64,
        lateral: impl FnOnce() -> f64,
    ) {
        if !self.covers(time) {
            return;
        }
        let lateral = lateral();
        self.bins.push(self.steps, bit_speed);
        self.steps += 1;
        self.speed.push(bit_speed);
        self.wob.push(wob);
        self.tob.push(tob);
        if wob == 0.0 {
            self.bounce += 1;
        }
        self.max_lateral = self.max_lateral.max(lateral);
    }

    /// Whether [`Self::push`] takes a step at `time`: inside the window, to a thousandth of a
    /// step.
    #[inline]
    pub fn covers(&self, time: f64) -> bool {
        let eps = 1e-3 * self.dt;
        time >= self.window.t0 - eps && time <= self.window.t1 + eps
    }

    /// Final metrics; `desired_speed_at_end` is ω_d in force at `t1`.
    pub fn finish(&self, desired_speed_at_end: f64) -> WindowMetrics {
        let bit_speed = self.speed.finish(self.steps);
        // Defined only for a positive mean speed (a window of backward or stopped rotation has none).
        let ssi = (bit_speed.mean > 0.0)
            .then(|| (bit_speed.max - bit_speed.min) / (2.0 * bit_speed.mean));
        let stick_slip = bit_speed.min < 0.1 * desired_speed_at_end;
        let period_s = self.bins.period(self.dt);
        WindowMetrics {
            t0: self.window.t0,
            t1: self.window.t1,
            bit_speed,
            ssi,
            stick_slip,
            period_s,
            cycles: period_s.map(|p| (self.window.t1 - self.window.t0) / p),
            wob: self.wob.finish(self.steps),
            tob: self.tob.finish(self.steps),
            bit_bounce_fraction: self.bounce as f64 / self.steps.max(1) as f64,
            max_lateral_m: self.max_lateral,
            steps: self.steps,
        }
    }
}

/// The dominant period of `x`, sampled every `h` seconds (docs/model.md §13): with the normalised
/// autocorrelation `r(k) = Σᵢ (xᵢ − x̄)(xᵢ₊ₖ − x̄) / Σᵢ (xᵢ − x̄)²` (the sum over the `n − k`
/// overlapping samples, computed by FFT on a zero-padded copy), the lag `k` of the highest
/// `r(k)` after its first zero crossing, if `r(k) > 0.5`, refined by the parabola through
/// the three values around it: period `(k + δ) h`. `None` when there is no such peak.
///
/// The overlap sum tapers the autocorrelation by `(n − k)/n`, which pulls the peak of a sinusoid
/// towards shorter lags by `1/(4π² c)` of the period with `c` cycles in the window: 0.25 % with
/// 10 cycles, 1 % with 2.5; the sharper peaks of stick-slip cycles move less.
///
/// The overlap sum makes a peak at lag `k` at most about `(n − k)/n` of a perfectly periodic
/// signal's, so a window of fewer than two cycles has no peak above 0.5; a ripple on the cycle
/// raises peaks at fractions of the period, but below the one at the full period, which both
/// components share.
pub fn autocorrelation_period(x: &[f64], h: f64) -> Option<f64> {
    let n = x.len();
    if n < 4 || !(h > 0.0) {
        return None;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let len = (2 * n).next_power_of_two();
    let mut buf: Vec<Complex<f64>> = x
        .iter()
        .map(|v| Complex::new(v - mean, 0.0))
        .chain(std::iter::repeat(Complex::new(0.0, 0.0)))
        .take(len)
        .collect();
    let mut planner = FftPlanner::<f64>::new();
    planner.plan_fft_forward(len).process(&mut buf);
    for c in buf.iter_mut() {
        *c = Complex::new(c.norm_sqr(), 0.0);
    }
    planner.plan_fft_inverse(len).process(&mut buf);
    let r0 = buf[0].re;
    if !(r0 > 0.0) || !r0.is_finite() {
        return None;
    }
    let r: Vec<f64> = buf[..n].iter().map(|c| c.re / r0).collect();
    let first_zero = (1..n).find(|&k| r[k] <= 0.0)?;
    let (k, &peak) = r
        .iter()
        .enumerate()
        .take(n - 1)
        .skip(first_zero + 1)
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    if !(peak > 0.5) || r[k - 1] > peak || r[k + 1] > peak {
        return None;
    }
    let (a, b, c) = (r[k - 1], peak, r[k + 1]);
    let curv = a - 2.0 * b + c;
    let delta = if curv < 0.0 {
        (0.5 * (a - c) / curv).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some((k as f64 + delta) * h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A stick-slip-like bit speed of period `t_p`: stuck (0) for 30 % of the cycle, then a slip
    /// with a ripple of period `t_p / 3` riding on it.
    fn stick_slip(t: f64, t_p: f64, ripple: f64) -> f64 {
        let p = (t / t_p).rem_euclid(1.0);
        if p < 0.3 {
            return 0.0;
        }
        // Slip: a jump to 25 rad/s decaying to a 13-rad/s plateau near the window mean, on
        // which a ripple of period T/3 crosses the mean again and again.
        let s = p - 0.3;
        13.0 + 12.0 * (-s / 0.08).exp()
            + ripple * (1.0 - (-s / 0.03).exp()) * (2.0 * PI * 3.0 * t / t_p + 0.7).sin()
    }

    /// Pushes `f(t)` at every step of `window`, returning the metrics.
    fn metrics_of(window: Window, dt: f64, f: impl Fn(f64) -> f64) -> WindowMetrics {
        let mut acc = WindowAccumulator::new(window, dt);
        let n = ((window.t1 - window.t0) / dt).round() as u64;
        for k in 0..=n {
            let t = window.t0 + k as f64 * dt;
            acc.push(t, f(t), 1.0, 1.0, || 0.0);
        }
        assert!(acc.bins.sum.len() <= MAX_PERIOD_BINS + 1);
        acc.finish(15.0)
    }

    /// The former definition (mean interval between upward crossings of the window mean), to
    /// show the ripple fools it.
    fn mean_upcrossing_period(x: &[f64], dt: f64) -> f64 {
        let level = x.iter().sum::<f64>() / x.len() as f64;
        let ups: Vec<f64> = x
            .windows(2)
            .enumerate()
            .filter(|(_, w)| w[0] < level && w[1] >= level)
            .map(|(k, w)| (k as f64 + (level - w[0]) / (w[1] - w[0])) * dt)
            .collect();
        (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64
    }

    #[test]
    fn period_of_stick_slip_with_a_ripple_is_the_cycle_not_the_ripple() {
        let (t_p, dt) = (4.0, 1e-3);
        let w = Window { t0: 20.0, t1: 80.0 };
        let m = metrics_of(w, dt, |t| stick_slip(t, t_p, 5.0));
        let p = m.period_s.expect("a period");
        assert!((p / t_p - 1.0).abs() < 0.005, "period {p} vs {t_p}");
        assert!((m.cycles.unwrap() - 60.0 / p).abs() < 1e-12);
        assert_eq!(m.warning(), None);
        // The ripple adds mean crossings: the old definition is far off on this signal.
        let x: Vec<f64> = (0..60_000)
            .map(|k| stick_slip(20.0 + k as f64 * dt, t_p, 5.0))
            .collect();
        let old = mean_upcrossing_period(&x, dt);
        assert!((old / t_p - 1.0).abs() > 0.1, "mean crossings gave {old}");
    }

    #[test]
    fn period_of_a_pure_sinusoid() {
        for (t_p, dt) in [(3.7, 1e-3), (0.2094, 2e-4)] {
            let w = Window {
                t0: 0.0,
                t1: 30.0 * t_p,
            };
            let m = metrics_of(w, dt, |t| 12.0 + 5.0 * (2.0 * PI * t / t_p).sin());
            let p = m.period_s.expect("a period");
            assert!((p / t_p - 1.0).abs() < 0.005, "period {p} vs {t_p}");
        }
    }

    #[test]
    fn fewer_than_two_cycles_have_no_period_and_warn() {
        let t_p = 4.0;
        let sine = |t: f64| 15.0 + 15.0 * (2.0 * PI * t / t_p).sin();
        let short = metrics_of(
            Window {
                t0: 0.0,
                t1: 1.8 * t_p,
            },
            1e-3,
            sine,
        );
        assert_eq!(short.period_s, None);
        assert_eq!(short.cycles, None);
        assert!(short.stick_slip);
        assert!(short.warning().unwrap().contains("no period"), "{short:?}");
        let long = metrics_of(
            Window {
                t0: 0.0,
                t1: 2.6 * t_p,
            },
            1e-3,
            sine,
        );
        let p = long.period_s.expect("2.6 cycles have a period");
        // Short by the taper's 1/(4π² · 2.6) = 0.97 %.
        let taper = 1.0 / (4.0 * PI * PI * 2.6);
        assert!((p / t_p - (1.0 - taper)).abs() < 0.002, "{p}");
        assert_eq!(long.warning(), None);
        // A window holding fewer than two of its periods warns.
        let mut few = long.clone();
        few.cycles = Some(1.5);
        assert!(few.warning().unwrap().contains("1.50 periods"));
    }

    #[test]
    fn bin_averaging_does_not_bias_the_period() {
        // 2.6 million steps → bins of 40 steps (h = 0.04 s), 100 bins per period.
        let (t_p, dt) = (4.0, 1e-3);
        let w = Window {
            t0: 0.0,
            t1: (MAX_PERIOD_BINS * 40) as f64 * dt - dt,
        };
        let acc = WindowAccumulator::new(w, dt);
        assert_eq!(acc.bins.per_bin, 40);
        let m = metrics_of(w, dt, |t| stick_slip(t, t_p, 5.0));
        let p = m.period_s.expect("a period");
        assert!((p / t_p - 1.0).abs() < 1e-3, "binned period {p} vs {t_p}");
        assert_eq!(m.steps, MAX_PERIOD_BINS as u64 * 40);
    }

    #[test]
    fn oscillation_faster_than_the_bins_gives_no_alias() {
        // Bins of 100 steps of 5 ms (0.5 s) over a 0.3-s cycle: the bin means alias it.
        let dt = 5e-3;
        let w = Window {
            t0: 0.0,
            t1: (MAX_PERIOD_BINS * 100) as f64 * dt,
        };
        let m = metrics_of(w, dt, |t| 30.0 + 3.0 * (2.0 * PI * t / 0.3).sin());
        assert_eq!(m.period_s, None, "{:?}", m.period_s);
    }

    #[test]
    fn constant_and_tiny_inputs_have_no_period() {
        assert_eq!(autocorrelation_period(&[1.0; 100], 0.1), None);
        assert_eq!(autocorrelation_period(&[1.0, 2.0], 0.1), None);
        assert_eq!(autocorrelation_period(&[], 0.1), None);
    }

    #[test]
    fn window_metrics_of_known_samples() {
        let mut w = WindowAccumulator::new(Window { t0: 1.0, t1: 2.0 }, 0.5);
        for (t, s, wob) in [
            (0.5, 100.0, 1.0),
            (1.0, 1.0, 0.0),
            (1.5, 3.0, 2.0),
            (2.0, 2.0, 4.0),
            (2.5, 50.0, 1.0),
        ] {
            w.push(t, s, wob, 2.0 * wob, || 0.1 * s);
        }
        let m = w.finish(15.0);
        assert_eq!(m.steps, 3);
        assert_eq!(
            (m.bit_speed.min, m.bit_speed.max, m.bit_speed.mean),
            (1.0, 3.0, 2.0)
        );
        assert!((m.ssi.unwrap() - 0.5).abs() < 1e-15);
        assert!(m.stick_slip); // 1.0 < 1.5
        assert!((m.bit_bounce_fraction - 1.0 / 3.0).abs() < 1e-15);
        assert!((m.max_lateral_m - 0.3).abs() < 1e-15);
        assert_eq!(m.tob.max, 8.0);
        assert_eq!(m.period_s, None);
    }
}
