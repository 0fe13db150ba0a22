//! DC-motor top drive through a gearbox (MODEL.md §9, eqs. 33–35).

use crate::case::TopDrive as TopDriveCase;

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
