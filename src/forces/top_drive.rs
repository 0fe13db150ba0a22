//! DC-motor top drive through a gearbox (docs/model.md §9, eqs. 33–35), or the PI speed
//! controller of §18 ([`crate::control::PiSpeed`]) in its place.
//!
//! The integrators see one scalar drive state: the motor current `I` of the DC motor, or the
//! controller's integral term `s` [N·m]; and one command per set point: the voltage `V_c` of the
//! motor, or the reference speed `ω_ref = ω_d` of the controller.

use crate::case::{TopDrive as TopDriveCase, TopDriveControl};
use crate::control::PiSpeed;

/// Motor constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopDrive {
    /// Inductance L [H].
    pub inductance: f64,
    /// Resistance R_m [Ω].
    pub resistance: f64,
    /// Motor constant K_m [V·s/rad].
    pub motor_constant: f64,
    /// Gear ratio n.
    pub gear_ratio: f64,
    /// Initial current I₀ [A].
    pub initial_current: f64,
    /// The PI speed controller that replaces the motor (docs/model.md §18); `None`: the DC motor.
    pub speed_control: Option<PiSpeed>,
}

impl TopDrive {
    /// From the case's top-drive description.
    pub fn new(td: &TopDriveCase) -> Self {
        Self {
            inductance: td.inductance_h,
            resistance: td.resistance_ohm,
            motor_constant: td.motor_constant_v_s_rad,
            gear_ratio: td.gear_ratio,
            initial_current: td.initial_current_a,
            speed_control: (td.control == TopDriveControl::PiSpeed).then(|| PiSpeed {
                kp: td.kp_nm_s_rad.unwrap_or(0.0),
                ki: td.ki_nm_rad.unwrap_or(0.0),
                torque_limit: td.torque_limit_nm.unwrap_or(f64::INFINITY),
                // Set by the model from the initial operating point (docs/model.md §18).
                initial_integral: 0.0,
                anti_windup: true,
            }),
        }
    }

    /// The drive state at `t = 0`: `I₀`, or the controller's initial integral.
    #[inline]
    pub fn initial_state(&self) -> f64 {
        match &self.speed_control {
            None => self.initial_current,
            Some(pi) => pi.initial_integral,
        }
    }

    /// The drive's command at desired speed `ω_d`: `V_c = K_m n ω_d` for the motor, `ω_ref = ω_d`
    /// for the controller.
    #[inline]
    pub fn command(&self, desired_speed: f64) -> f64 {
        match &self.speed_control {
            None => self.command_voltage(desired_speed),
            Some(_) => desired_speed,
        }
    }

    /// Torque on the top `θu` for drive state `state`, command `command` and top speed
    /// `top_speed`: `K_m n I` (eq. 35), or the controller's torque.
    #[inline]
    pub fn drive_torque(&self, state: f64, command: f64, top_speed: f64) -> f64 {
        match &self.speed_control {
            None => self.torque(state),
            Some(pi) => pi.torque(state, command - top_speed),
        }
    }

    /// Rate of the drive state: `dI/dt` of eq. 33, or `ṡ` of the controller.
    #[inline]
    pub fn state_rate(&self, command: f64, top_speed: f64, state: f64) -> f64 {
        match &self.speed_control {
            None => self.current_rate(command, top_speed, state),
            Some(pi) => pi.integral_rate(state, command - top_speed),
        }
    }

    /// `K_m n` [N·m/A = V·s/rad].
    #[inline]
    pub fn torque_constant(&self) -> f64 {
        self.motor_constant * self.gear_ratio
    }

    /// Command voltage `V_c = K_m n ω_d` (eq. 34) [V].
    #[inline]
    pub fn command_voltage(&self, desired_speed: f64) -> f64 {
        self.torque_constant() * desired_speed
    }

    /// Torque on the top `θu`: `T_rb = K_m n I` (eq. 35) [N·m].
    #[inline]
    pub fn torque(&self, current: f64) -> f64 {
        self.torque_constant() * current
    }

    /// `dI/dt = (V_c − K_m n φ̇_top − R_m I) / L` (eq. 33).
    #[inline]
    pub fn current_rate(&self, voltage: f64, top_speed: f64, current: f64) -> f64 {
        (voltage - self.torque_constant() * top_speed - self.resistance * current) / self.inductance
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// docs/model.md §15 motor.
    fn paper() -> TopDrive {
        TopDrive {
            inductance: 0.005,
            resistance: 0.01,
            motor_constant: 6.0,
            gear_ratio: 7.2,
            initial_current: 500.0,
            speed_control: None,
        }
    }

    #[test]
    fn torque_and_voltage_follow_eqs_34_35() {
        let td = paper();
        assert!((td.torque_constant() - 43.2).abs() < 1e-12);
        assert!((td.torque(500.0) - 21_600.0).abs() < 1e-9);
        assert!((td.command_voltage(15.0) - 648.0).abs() < 1e-9);
    }

    #[test]
    fn steady_current_balances_the_back_emf() {
        // Eq. 33 at rest in I: R_m I = K_m n (ω_d − φ̇_top), so a 0.1 rad/s lag gives 432 A.
        let td = paper();
        let v = td.command_voltage(15.0);
        let i = td.torque_constant() * 0.1 / td.resistance;
        assert!(td.current_rate(v, 14.9, i).abs() < 1e-9);
        assert!(td.current_rate(v, 14.9, 0.0) > 0.0 && td.current_rate(v, 15.1, 0.0) < 0.0);
    }
}
