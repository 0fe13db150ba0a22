//! Operating set points and their schedule (MODEL.md §7, §11).
//!
//! Each operating point carries the values derived from its set points — hook load, static weight
//! on bit, rate of penetration, the cutting term of the torque law and the motor's command
//! voltage — so the time-step loop only looks them up.

use crate::case::Case;
use crate::forces::bit_rock::BitLaw;
use crate::forces::gravity::hook_load;
use crate::forces::top_drive::TopDrive;

/// A set of set points in force from `start_time` on, with derived values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// Time from which it applies [s].
    pub start_time: f64,
    /// Desired table speed ω_d [rad/s].
    pub desired_speed: f64,
    /// Hook-load ratio r_h.
    pub hook_load_ratio: f64,
    /// Hook load `F_h = r_h W` [N].
    pub hook_load: f64,
    /// `WOB_static = (1 − r_h) W` [N].
    pub static_wob: f64,
    /// `ROP = c₁ WOB_static √ω_d + c₂` [m/s].
    pub rate_of_penetration: f64,
    /// Depth of cut `δ_c = 2π ROP / ω_d` [m].
    pub depth_of_cut: f64,
    /// `ξ₀ √(δ_c / r_b)`.
    pub cutting_term: f64,
    /// Motor command voltage `V_c = K_m n ω_d` [V].
    pub command_voltage: f64,
}

impl OperatingPoint {
    fn new(
        start_time: f64,
        omega: f64,
        r_h: f64,
        weight: f64,
        bit: &BitLaw,
        td: &TopDrive,
    ) -> Self {
        let static_wob = (1.0 - r_h) * weight;
        Self {
            start_time,
            desired_speed: omega,
            hook_load_ratio: r_h,
            hook_load: hook_load(r_h, weight),
            static_wob,
            rate_of_penetration: bit.rate_of_penetration(static_wob, omega),
            depth_of_cut: bit.depth_of_cut(static_wob, omega),
            cutting_term: bit.cutting_term(static_wob, omega),
            command_voltage: td.command_voltage(omega),
        }
    }
}

/// The operating points of a run in time order; the first starts at `t = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    points: Vec<OperatingPoint>,
}

impl Schedule {
    /// Builds the schedule of a (validated) case for total weight `weight`.
    pub fn new(case: &Case, weight: f64, bit: &BitLaw, td: &TopDrive) -> Self {
        let op = &case.operation;
        let (mut omega, mut r_h) = (op.desired_speed_rad_s, op.hook_load_ratio);
        let mut points = vec![OperatingPoint::new(0.0, omega, r_h, weight, bit, td)];
        for ch in &op.changes {
            omega = ch.desired_speed_rad_s.unwrap_or(omega);
            r_h = ch.hook_load_ratio.unwrap_or(r_h);
            points.push(OperatingPoint::new(ch.time_s, omega, r_h, weight, bit, td));
        }
        Self { points }
    }

    /// All operating points.
    pub fn points(&self) -> &[OperatingPoint] {
        &self.points
    }

    /// The initial operating point.
    pub fn initial(&self) -> &OperatingPoint {
        &self.points[0]
    }

    /// The operating point in force at time `t` (the last with `start_time ≤ t`).
    pub fn at(&self, t: f64) -> &OperatingPoint {
        let k = self.points.partition_point(|p| p.start_time <= t);
        &self.points[k.saturating_sub(1)]
    }

    /// Index of the operating point in force at step `i` of step `dt`: a change at `t_s` applies
    /// from the first step with `t_i = i Δt ≥ t_s` (MODEL.md §12.1).
    pub fn index_at_step(&self, step: u64, dt: f64) -> usize {
        // A millionth of a step absorbs the rounding of `i Δt` (e.g. 200000 · 2e-4 vs 40).
        let t = step as f64 * dt + 1e-6 * dt;
        self.points
            .partition_point(|p| p.start_time <= t)
            .saturating_sub(1)
    }
}
