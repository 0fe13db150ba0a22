//! Operating set points and their schedule (docs/model.md §7, §11).
//!
//! Each operating point carries the values derived from its set points — hook load, static weight
//! on bit, rate of penetration, the cutting term of the torque law and the motor's command
//! voltage — so the time-step loop only looks them up.
//!
//! A change of set points is a step, or a linear ramp over `ramp_s` seconds: ω_d and r_h move
//! linearly from the values before to the new ones, and the derived values follow. The integrators
//! ask for the set point of each step by a key ([`Schedule::index_at_step`]) and evaluate forces
//! with the operating point of that key ([`Schedule::point`]): outside ramps the key is the index of
//! a stored point (so step changes are exactly as before); on a ramp it carries the step's time,
//! and the point is interpolated there without allocating.

use crate::case::Case;
use crate::forces::bit_rock::BitLaw;
use crate::forces::gravity::hook_load;
use crate::forces::top_drive::TopDrive;

/// A set of set points in force from `start_time` on, with derived values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OperatingPoint {
    /// Time from which it applies [s] (on a ramp: the time it was interpolated at).
    pub start_time: f64,
    /// Desired table speed ω_d [rad/s].
    pub desired_speed: f64,
    /// Hook-load ratio r_h (1 off bottom).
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
    /// Motor command voltage `V_c = K_m n ω_d` [V]; with the PI speed controller of
    /// docs/model.md §18, its reference speed `ω_ref = ω_d` [rad/s] (the drive's command).
    pub command_voltage: f64,
    /// The bit is off bottom: no rock contact, WOB = TOB = 0, the hook carries `W`.
    pub off_bottom: bool,
}

impl OperatingPoint {
    fn new(
        start_time: f64,
        omega: f64,
        r_h: f64,
        off_bottom: bool,
        weight: f64,
        bit: &BitLaw,
        td: &TopDrive,
    ) -> Self {
        let static_wob = (1.0 - r_h) * weight;
        let rop = bit.rate_of_penetration(static_wob, omega);
        // Off bottom, or on a ramp where the load is too light to drill (ROP ≤ 0; a set point of
        // the case itself has ROP > 0 by validation), the bit cuts nothing: δ_c = 0.
        let (rop, depth, cutting) = if off_bottom || !(rop > 0.0) {
            (0.0, 0.0, 0.0)
        } else {
            (
                rop,
                bit.depth_of_cut(static_wob, omega),
                bit.cutting_term(static_wob, omega),
            )
        };
        Self {
            start_time,
            desired_speed: omega,
            hook_load_ratio: r_h,
            hook_load: hook_load(r_h, weight),
            static_wob,
            rate_of_penetration: rop,
            depth_of_cut: depth,
            cutting_term: cutting,
            command_voltage: td.command(omega),
            off_bottom,
        }
    }
}

/// A linear ramp from point `from` to point `from + 1` of the schedule, starting at the latter's
/// start time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Ramp {
    /// Index of the point the ramp ends at (the one before is where it starts).
    to: usize,
    /// Start [s].
    start: f64,
    /// Duration [s] (> 0).
    duration: f64,
}

/// Keys at or above this bit carry a time on a ramp (see [`Schedule::index_at_step`]).
const RAMP_KEY: usize = 1 << (usize::BITS - 1);

/// The operating points of a run in time order; the first starts at `t = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    points: Vec<OperatingPoint>,
    ramps: Vec<Ramp>,
    weight: f64,
    bit: BitLaw,
    top_drive: TopDrive,
}

impl Schedule {
    /// Builds the schedule of a (validated, resolved) case for total weight `weight`.
    pub fn new(case: &Case, weight: f64, bit: &BitLaw, td: &TopDrive) -> Self {
        let op = &case.operation;
        let (mut omega, mut r_h) = (op.desired_speed_rad_s, op.hook_load_ratio);
        let mut off = op.off_bottom;
        if off {
            r_h = 1.0;
        }
        let mut points = vec![OperatingPoint::new(0.0, omega, r_h, off, weight, bit, td)];
        let mut ramps = Vec::new();
        for ch in &op.changes {
            omega = ch.desired_speed_rad_s.unwrap_or(omega);
            match ch.off_bottom {
                Some(o) => off = o,
                None if ch.hook_load_ratio.is_some() => off = false,
                None => {}
            }
            r_h = if off {
                1.0
            } else {
                ch.hook_load_ratio.unwrap_or(r_h)
            };
            if ch.ramp_s > 0.0 {
                ramps.push(Ramp {
                    to: points.len(),
                    start: ch.time_s,
                    duration: ch.ramp_s,
                });
            }
            // A ramp's end point holds from the end of the ramp.
            let start = ch.time_s + ch.ramp_s;
            points.push(OperatingPoint::new(start, omega, r_h, off, weight, bit, td));
        }
        Self {
            points,
            ramps,
            weight,
            bit: *bit,
            top_drive: *td,
        }
    }

    /// All operating points (a ramp's end point starts at the end of the ramp).
    pub fn points(&self) -> &[OperatingPoint] {
        &self.points
    }

    /// Whether a set-point change ramps.
    pub fn has_ramps(&self) -> bool {
        !self.ramps.is_empty()
    }

    /// The initial operating point.
    pub fn initial(&self) -> &OperatingPoint {
        &self.points[0]
    }

    /// The operating point at time `t`: the last stored one with `start_time ≤ t`, or on a ramp
    /// the point interpolated at `t`.
    pub fn at(&self, t: f64) -> OperatingPoint {
        self.point(self.key_at(t))
    }

    /// The operating point of a key from [`Self::index_at_step`] (or an index into
    /// [`Self::points`]). Does not allocate.
    #[inline]
    pub fn point(&self, key: usize) -> OperatingPoint {
        if key < RAMP_KEY {
            return self.points[key];
        }
        let t = f64::from_bits((key & !RAMP_KEY) as u64);
        let ramp = self
            .ramps
            .iter()
            .rev()
            .find(|r| r.start <= t)
            .expect("a ramp key lies on a ramp");
        let (a, b) = (&self.points[ramp.to - 1], &self.points[ramp.to]);
        let s = ((t - ramp.start) / ramp.duration).clamp(0.0, 1.0);
        let lerp = |x: f64, y: f64| x + s * (y - x);
        // Off bottom only once the lift is complete; rock contact holds during the ramp.
        OperatingPoint::new(
            t,
            lerp(a.desired_speed, b.desired_speed),
            lerp(a.hook_load_ratio, b.hook_load_ratio),
            a.off_bottom && b.off_bottom,
            self.weight,
            &self.bit,
            &self.top_drive,
        )
    }

    /// Total (buoyed) weight `W` the points were derived with [N].
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// The key of the set point at time `t` (see [`Self::index_at_step`]).
    fn key_at(&self, t: f64) -> usize {
        let k = self
            .points
            .partition_point(|p| p.start_time <= t)
            .saturating_sub(1);
        if let Some(r) = self
            .ramps
            .iter()
            .find(|r| r.start < t && t < r.start + r.duration)
        {
            debug_assert_eq!(r.to, k + 1);
            return RAMP_KEY | (t.to_bits() as usize & !RAMP_KEY);
        }
        k
    }

    /// The set-point key at step `i` of step `dt`: a change at `t_s` applies from the first step
    /// with `t_i = i Δt ≥ t_s` (docs/model.md §12.1). Outside ramps the key is the index of the point in
    /// [`Self::points`]; on a ramp it encodes `t_i` (each step of a ramp has its own key) and
    /// [`Self::point`] interpolates there.
    pub fn index_at_step(&self, step: u64, dt: f64) -> usize {
        // A millionth of a step absorbs the rounding of `i Δt` (e.g. 200000 · 2e-4 vs 40).
        let t = step as f64 * dt + 1e-6 * dt;
        let k = self
            .points
            .partition_point(|p| p.start_time <= t)
            .saturating_sub(1);
        if self.ramps.is_empty() {
            return k;
        }
        let exact = step as f64 * dt;
        match self
            .ramps
            .iter()
            .find(|r| r.start <= t && exact < r.start + r.duration)
        {
            Some(_) if exact > 0.0 => RAMP_KEY | (exact.to_bits() as usize & !RAMP_KEY),
            _ => k,
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn keys_hold_a_time_exactly() {
        // Times are ≥ 0, so their sign bit is free for the ramp tag.
        for t in [1e-300, 0.5, 40.000_2, 1e9] {
            let key = super::RAMP_KEY | (f64::to_bits(t) as usize);
            assert_eq!(f64::from_bits((key & !super::RAMP_KEY) as u64), t);
        }
    }
}
