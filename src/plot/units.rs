//! The units of figure axes and report tables (`drillsim plot/report --units field`): every file
//! stays SI, and the figures and the report convert at display time only.
//!
//! SI keeps the figures as they have always been (speeds in rad/s, WOB in kN, TOB in kN·m, depths
//! in m, small lengths with an SI prefix); field units give rpm, klbf, kft·lbf, ft for depths and
//! inches for displacements and clearances, with the defining constants of
//! [`crate::case::units`] (1 ft = 0.3048 m, 1 lbf = 4.4482216152605 N).

use crate::case::units::{DisplayUnits, FOOT_M, POUND_FORCE_N};
pub use crate::case::units::{INCH_M, PSI_PA};

impl DisplayUnits {
    /// Factor from rad/s and the unit of speed axes.
    pub fn speed_axis(self) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (1.0, "rad/s"),
            DisplayUnits::Field => (60.0 / std::f64::consts::TAU, "rpm"),
        }
    }

    /// Factor from N and the unit of force axes (WOB).
    pub fn force_axis(self) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (1e-3, "kN"),
            DisplayUnits::Field => (1.0 / (1e3 * POUND_FORCE_N), "klbf"),
        }
    }

    /// Factor from N·m and the unit of torque axes (TOB).
    pub fn torque_axis(self) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (1e-3, "kN·m"),
            DisplayUnits::Field => (1.0 / (1e3 * POUND_FORCE_N * FOOT_M), "kft·lbf"),
        }
    }

    /// Factor from m and the unit of depth axes.
    pub fn depth_axis(self) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (1.0, "m"),
            DisplayUnits::Field => (1.0 / FOOT_M, "ft"),
        }
    }

    /// Factor from m and the unit of a small length (displacement, clearance) of magnitude
    /// `max_abs`: an SI prefix of m (as [`crate::plot::draw::si_scale`]) or inches.
    pub fn small_length_axis(self, max_abs: f64) -> (f64, String) {
        match self {
            DisplayUnits::Si => crate::plot::draw::si_scale(max_abs, "m"),
            DisplayUnits::Field => (1.0 / INCH_M, "in".to_string()),
        }
    }

    /// Factor from Pa and the unit of stress axes.
    pub fn stress_axis(self) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (1e-6, "MPa"),
            DisplayUnits::Field => (1e-3 / PSI_PA, "ksi"),
        }
    }
}
