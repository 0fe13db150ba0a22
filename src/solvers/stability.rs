//! Stability limits of the paper's scheme (MODEL.md §12.1), from the case's `M`, `K`, `C` (rock
//! and wall contact excluded).

use super::modal::{ModalError, largest_eigenvalue};
use crate::fe::GlobalMatrices;
use serde::Serialize;

/// Largest stable steps of an integrator and what sets them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StabilityLimits {
    /// Highest natural frequency ω_max = √λ_max(M⁻¹K) [rad/s].
    pub omega_max: f64,
    /// λ_max(M⁻¹C) [1/s].
    pub damping_rate_max: f64,
    /// Displacement recursion limit `2/ω_max` [s].
    pub dt_displacement: f64,
    /// Forward-Euler velocity limit `2/λ_max(M⁻¹C)` [s].
    pub dt_velocity: f64,
}

impl StabilityLimits {
    /// The binding limit [s].
    pub fn dt_max(&self) -> f64 {
        self.dt_displacement.min(self.dt_velocity)
    }

    /// A safe step to suggest: 90 % of the limit, rounded down to two significant digits.
    pub fn suggested_dt(&self) -> f64 {
        round_down_2sig(0.9 * self.dt_max())
    }
}

/// Rounds a positive number down to two significant digits.
pub fn round_down_2sig(x: f64) -> f64 {
    if !(x > 0.0) || !x.is_finite() {
        return x;
    }
    let e = x.log10().floor() - 1.0;
    let scale = 10f64.powf(e);
    (x / scale).floor() * scale
}

/// Limits of the paper's central-difference scheme: `Δt < 2/ω_max` and `Δt < 2/λ_max(M⁻¹C)`.
pub fn paper_limits(m: &GlobalMatrices) -> Result<StabilityLimits, ModalError> {
    let lambda_k = largest_eigenvalue(&m.stiffness, &m.mass)?.max(0.0);
    let lambda_c = largest_eigenvalue(&m.damping, &m.mass)?.max(0.0);
    let omega_max = lambda_k.sqrt();
    Ok(StabilityLimits {
        omega_max,
        damping_rate_max: lambda_c,
        dt_displacement: if omega_max > 0.0 {
            2.0 / omega_max
        } else {
            f64::INFINITY
        },
        dt_velocity: if lambda_c > 0.0 {
            2.0 / lambda_c
        } else {
            f64::INFINITY
        },
    })
}

#[cfg(test)]
mod tests {
    use super::round_down_2sig;

    #[test]
    fn rounding_keeps_two_digits() {
        assert!((round_down_2sig(2.3301e-4) - 2.3e-4).abs() < 1e-18);
        assert!((round_down_2sig(0.0999) - 0.099).abs() < 1e-15);
    }
}
