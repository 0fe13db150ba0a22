//! Window metrics of MODEL.md §13, accumulated over every time step in the window.

use serde::{Deserialize, Serialize};

/// A time window `[t0, t1]` [s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
    /// Mean interval between upward crossings of the window-mean bit speed [s].
    pub period_s: Option<f64>,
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

/// Accumulates one window's metrics step by step; the bit speed of every step in the window is
/// kept (capacity reserved up front) because the period needs the window mean first.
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
    first_step_time: f64,
    speeds: Vec<f64>,
}

impl WindowAccumulator {
    /// An accumulator for `window` in a run of step `dt`.
    pub fn new(window: Window, dt: f64) -> Self {
        let cap = ((window.t1 - window.t0) / dt).ceil().max(0.0) as usize + 2;
        Self {
            window,
            dt,
            speed: Running::new(),
            wob: Running::new(),
            tob: Running::new(),
            bounce: 0,
            max_lateral: 0.0,
            steps: 0,
            first_step_time: f64::NAN,
            speeds: Vec::with_capacity(cap),
        }
    }

    /// The window.
    pub fn window(&self) -> Window {
        self.window
    }

    /// Adds step values at `time` if it lies in the window (with a tolerance of a thousandth of
    /// a step for the end points).
    #[inline]
    pub fn push(&mut self, time: f64, bit_speed: f64, wob: f64, tob: f64, lateral: f64) {
        let eps = 1e-3 * self.dt;
        if time < self.window.t0 - eps || time > self.window.t1 + eps {
            return;
        }
        if self.steps == 0 {
            self.first_step_time = time;
        }
        self.steps += 1;
        self.speed.push(bit_speed);
        self.wob.push(wob);
        self.tob.push(tob);
        if wob == 0.0 {
            self.bounce += 1;
        }
        self.max_lateral = self.max_lateral.max(lateral);
        self.speeds.push(bit_speed);
    }

    /// Final metrics; `desired_speed_at_end` is ω_d in force at `t1`.
    pub fn finish(&self, desired_speed_at_end: f64) -> WindowMetrics {
        let bit_speed = self.speed.finish(self.steps);
        // Defined only for a positive mean speed (a window of backward or stopped rotation has none).
        let ssi = (bit_speed.mean > 0.0)
            .then(|| (bit_speed.max - bit_speed.min) / (2.0 * bit_speed.mean));
        let stick_slip = bit_speed.min < 0.1 * desired_speed_at_end;
        WindowMetrics {
            t0: self.window.t0,
            t1: self.window.t1,
            bit_speed,
            ssi,
            stick_slip,
            period_s: upcrossing_period(
                &self.speeds,
                bit_speed.mean,
                self.first_step_time,
                self.dt,
            ),
            wob: self.wob.finish(self.steps),
            tob: self.tob.finish(self.steps),
            bit_bounce_fraction: self.bounce as f64 / self.steps.max(1) as f64,
            max_lateral_m: self.max_lateral,
            steps: self.steps,
        }
    }
}

/// Mean interval between upward crossings of `level` by `x` sampled every `dt` from `t_start`,
/// crossing times interpolated linearly. `None` with fewer than two crossings.
pub fn upcrossing_period(x: &[f64], level: f64, t_start: f64, dt: f64) -> Option<f64> {
    let mut first = None;
    let mut last = 0.0;
    let mut count = 0u64;
    for (k, w) in x.windows(2).enumerate() {
        if w[0] < level && w[1] >= level {
            let t = t_start + (k as f64 + (level - w[0]) / (w[1] - w[0])) * dt;
            first.get_or_insert(t);
            last = t;
            count += 1;
        }
    }
    match (first, count) {
        (Some(t0), c) if c >= 2 => Some((last - t0) / (c - 1) as f64),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn period_of_a_sampled_sine() {
        let dt = 1e-3;
        let x: Vec<f64> = (0..20_000)
            .map(|k| (2.0 * std::f64::consts::PI * k as f64 * dt / 3.7).sin())
            .collect();
        let p = upcrossing_period(&x, 0.0, 0.0, dt).unwrap();
        assert!((p - 3.7).abs() < 1e-6, "{p}");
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
            w.push(t, s, wob, 2.0 * wob, 0.1 * s);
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
