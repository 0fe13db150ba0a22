//! Top-drive speed control (docs/model.md §18): the PI speed controller that replaces the DC motor
//! of §9 when `[top_drive] control = "pi_speed"`, as plain data and functions.
//!
//! The controller's one state is its integral term `s = k_i ∫ (ω_ref − φ̇_top) dt` [N·m]; the torque
//! on the top `θu` is `T = clamp(k_p e + s, −T_max, T_max)`, `e = ω_ref − φ̇_top`. While the limit
//! holds (`|k_p e + s| ≥ T_max`) the integral is frozen (anti-windup). The integral starts at the
//! steady drilling torque `TOB(ω_d, WOB_static)` of §7, so `T(0)` balances the bit.
//!
//! Each integrator advances `s` in its own way (the system description stays apart from the
//! integrators' workspaces):
//! - `paper` (§12.1): forward Euler, `s_{i+1} = s_i + Δt k_i e_i` unless saturated at step `i`,
//!   like the scheme's own velocity recursion ([`PiSpeed::euler_step`]);
//! - `central`: the trapezoidal rule, implicit in the top's speed like the motor current
//!   ([`PiSpeed::trapezoid_step`]); whether the integral is frozen is decided by the step before,
//!   so the implicit torque is a continuous, piecewise-linear function of the speed;
//! - `dopri45`: `ṡ = k_i e` (0 while saturated) as one more state ([`PiSpeed::integral_rate`]).
//!
//! The tuning rules of the soft-torque cure and the linear stability of the torsional chain are in
//! [`crate::control::tuning`].

pub mod tuning;

/// A PI speed controller on the top-drive inertia (docs/model.md §18).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiSpeed {
    /// Proportional gain `k_p` [N·m·s/rad].
    pub kp: f64,
    /// Integral gain `k_i` [N·m/rad].
    pub ki: f64,
    /// Torque limit `T_max` [N·m] (infinite for none).
    pub torque_limit: f64,
    /// Initial integral term `s(0)` [N·m]: the steady drilling torque.
    pub initial_integral: f64,
    /// Freeze the integral while the limit holds (always on for case files; off only to show
    /// the windup it prevents).
    pub anti_windup: bool,
}

impl PiSpeed {
    /// The unclamped command `k_p e + s` [N·m].
    #[inline]
    pub fn command(&self, integral: f64, error: f64) -> f64 {
        self.kp * error + integral
    }

    /// Whether the torque limit holds at integral `integral` and speed error `error`.
    #[inline]
    pub fn saturated(&self, integral: f64, error: f64) -> bool {
        self.command(integral, error).abs() >= self.torque_limit
    }

    /// The torque on the top `T = clamp(k_p e + s, ±T_max)` [N·m].
    #[inline]
    pub fn torque(&self, integral: f64, error: f64) -> f64 {
        self.command(integral, error)
            .clamp(-self.torque_limit, self.torque_limit)
    }

    /// Whether the integral is frozen: the limit holds and anti-windup is on.
    #[inline]
    pub fn frozen(&self, integral: f64, error: f64) -> bool {
        self.anti_windup && self.saturated(integral, error)
    }

    /// `ṡ = k_i e`, 0 while the limit holds (anti-windup).
    #[inline]
    pub fn integral_rate(&self, integral: f64, error: f64) -> f64 {
        if self.frozen(integral, error) {
            0.0
        } else {
            self.ki * error
        }
    }

    /// One forward-Euler step of the integral over `dt` from `(s_i, e_i)`.
    #[inline]
    pub fn euler_step(&self, integral: f64, error: f64, dt: f64) -> f64 {
        if self.frozen(integral, error) {
            integral
        } else {
            integral + dt * self.ki * error
        }
    }

    /// One trapezoidal step of the integral over `dt`: from `s_prev`, `e_prev` to the error
    /// `error` at the end of the step. Frozen when `frozen` ([`Self::frozen`] at the step before).
    /// Returns the new integral, the torque and `∂T/∂e` at the end of the step.
    #[inline]
    pub fn trapezoid_step(
        &self,
        integral_prev: f64,
        error_prev: f64,
        error: f64,
        dt: f64,
        frozen: bool,
    ) -> (f64, f64, f64) {
        let (integral, ds_de) = if frozen {
            (integral_prev, 0.0)
        } else {
            (
                integral_prev + 0.5 * dt * self.ki * (error_prev + error),
                0.5 * dt * self.ki,
            )
        };
        let u = self.command(integral, error);
        if u.abs() >= self.torque_limit {
            (
                integral,
                u.clamp(-self.torque_limit, self.torque_limit),
                0.0,
            )
        } else {
            (integral, u, self.kp + ds_de)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::PiSpeed;

    fn pi(limit: f64) -> PiSpeed {
        PiSpeed {
            kp: 100.0,
            ki: 50.0,
            torque_limit: limit,
            initial_integral: 10.0,
            anti_windup: true,
        }
    }

    #[test]
    fn torque_is_clamped_and_the_integral_frozen_at_the_limit() {
        let c = pi(200.0);
        assert_eq!(c.torque(10.0, 1.0), 110.0);
        assert_eq!(c.torque(10.0, 3.0), 200.0);
        assert_eq!(c.torque(10.0, -3.0), -200.0);
        assert_eq!(c.integral_rate(10.0, 1.0), 50.0);
        assert_eq!(c.integral_rate(10.0, 3.0), 0.0);
        assert_eq!(c.euler_step(10.0, 1.0, 0.1), 15.0);
        assert_eq!(c.euler_step(10.0, 3.0, 0.1), 10.0);
    }

    #[test]
    fn trapezoid_integrates_the_mean_error() {
        let c = pi(f64::INFINITY);
        let (s, t, d) = c.trapezoid_step(10.0, 1.0, 3.0, 0.1, false);
        // s = 10 + 0.05·50·4 = 20; T = 300 + 20; ∂T/∂e = k_p + Δt/2 k_i.
        assert!((s - 20.0).abs() < 1e-12);
        assert!((t - 320.0).abs() < 1e-12);
        assert!((d - 102.5).abs() < 1e-12);
        let (s, t, d) = c.trapezoid_step(10.0, 1.0, 3.0, 0.1, true);
        assert_eq!((s, t, d), (10.0, 310.0, 100.0));
        let (_, t, d) = pi(250.0).trapezoid_step(10.0, 1.0, 3.0, 0.1, false);
        assert_eq!((t, d), (250.0, 0.0));
    }
}
