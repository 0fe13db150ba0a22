//! Stability limits of the fixed-step integrators (docs/model.md §12), from the case's `M`, `K`, `C`
//! and the stiffest contacts: the rock spring and damping on the bit's axial DOF (§7) and the wall
//! spring on every lateral translation (§8).
//!
//! - `paper` (§12.1): `Δt < 2/ω_max` (displacement recursion) and `Δt < 2/λ_max(M⁻¹C)`
//!   (forward-Euler velocity), with contacts excluded as docs/model.md prescribes.
//! - With the PI speed controller of docs/model.md §18, `C` includes its gain `k_p` on the top's
//!   twist (a damper the paper's forward-Euler velocity feels).
//! - `central`: damping and the velocity-dependent bit forces are central and implicit, so only
//!   the explicit stiffness counts, contacts included: `Δt < 2/ω_max,contact`.
//! - `dopri45` is adaptive: its step is chosen by error control (and limited by it), so no fixed
//!   limit applies; `dt_s` is its sampling step.
//!
//! With geometric stiffness on (docs/model.md §17) the explicit stiffness is `K + K_G(N_op)`, `N_op`
//! the element forces of the static state of each set point of the schedule; the limits are those
//! of the set point with the largest eigenvalue. For `dynamic`, whose `K_G` follows the axial
//! strain, the static forces are the estimate (the strain fluctuates about them). A buckled string
//! (`K + K_G` indefinite) has negative eigenvalues; the explicit step is set by the largest one.
//! Damping stays `αM + βK` with the material `K`.

use super::modal::{ModalError, largest_eigenvalue};
use crate::case::IntegratorKind;
use crate::geometric::{GeometricStiffness, static_geometric_stiffness};
use crate::linalg::CsrMatrix;
use crate::model::Model;
use serde::Serialize;

/// Largest stable steps and what sets them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StabilityLimits {
    /// The integrator these limits are for.
    pub integrator: IntegratorKind,
    /// The geometric stiffness in the stiffness of these limits (docs/model.md §17): with `static`
    /// or `dynamic`, `K` below stands for `K + K_G(N_op)` at the worst set point.
    pub geometric_stiffness: GeometricStiffness,
    /// Highest natural frequency ω_max = √λ_max(M⁻¹K) [rad/s].
    pub omega_max: f64,
    /// λ_max(M⁻¹C) [1/s].
    pub damping_rate_max: f64,
    /// √λ_max(M⁻¹(K + K_contact)) with the rock and wall springs engaged [rad/s].
    pub omega_max_contact: f64,
    /// λ_max(M⁻¹(C + C_rock)) [1/s].
    pub damping_rate_max_contact: f64,
    /// `2/ω_max` [s].
    pub dt_displacement: f64,
    /// `2/λ_max(M⁻¹C)` [s].
    pub dt_velocity: f64,
    /// `2/ω_max,contact` [s].
    pub dt_contact: f64,
}

impl StabilityLimits {
    /// The binding limit of the integrator [s] (infinite for the adaptive one).
    pub fn dt_max(&self) -> f64 {
        match self.integrator {
            IntegratorKind::Paper => self.dt_displacement.min(self.dt_velocity),
            IntegratorKind::Central => self.dt_contact,
            IntegratorKind::Dopri45 => f64::INFINITY,
        }
    }

    /// What sets the binding limit, in words.
    pub fn binding(&self) -> &'static str {
        if self.geometric_stiffness != GeometricStiffness::Off {
            return match self.integrator {
                IntegratorKind::Paper if self.dt_velocity <= self.dt_displacement => {
                    "2/λ_max(M⁻¹C), forward-Euler velocity"
                }
                IntegratorKind::Paper => "2/ω_max of K + K_G, displacement recursion",
                IntegratorKind::Central => {
                    "2/ω_max of K + K_G with the rock and wall springs engaged"
                }
                IntegratorKind::Dopri45 => "none (adaptive step under error control)",
            };
        }
        match self.integrator {
            IntegratorKind::Paper if self.dt_velocity <= self.dt_displacement => {
                "2/λ_max(M⁻¹C), forward-Euler velocity"
            }
            IntegratorKind::Paper => "2/ω_max, displacement recursion",
            IntegratorKind::Central => "2/ω_max with the rock and wall springs engaged",
            IntegratorKind::Dopri45 => "none (adaptive step under error control)",
        }
    }

    /// A safe step to suggest: 90 % of the limit, rounded down to two significant digits. For the
    /// adaptive integrator, the paper's sampling step of 2e-4 s.
    pub fn suggested_dt(&self) -> f64 {
        let limit = self.dt_max();
        if limit.is_finite() {
            round_down_2sig(0.9 * limit)
        } else {
            2e-4
        }
    }

    /// The limits with another integrator's binding rule.
    pub fn for_integrator(mut self, integrator: IntegratorKind) -> Self {
        self.integrator = integrator;
        self
    }
}

/// Rounds a positive number down to two significant digits.
pub fn round_down_2sig(x: f64) -> f64 {
    if !(x > 0.0) || !x.is_finite() {
        return x;
    }
    let e = x.log10().floor() as i32 - 1;
    let mantissa = (x / 10f64.powi(e)).floor() as i64;
    // Through decimal text, so the result is the double nearest to the two-digit number.
    format!("{mantissa}e{e}").parse().unwrap_or(x)
}

/// The stability limits of `integrator` for `model`.
pub fn limits(model: &Model, integrator: IntegratorKind) -> Result<StabilityLimits, ModalError> {
    let m = &model.matrices;
    let geometric = model.geometric.mode();
    // The explicit stiffness: K, or K + K_G(N_op) at every set point (docs/model.md §17).
    let stiffnesses: Vec<CsrMatrix> = if geometric == GeometricStiffness::Off {
        vec![m.stiffness.clone()]
    } else {
        model
            .schedule
            .points()
            .iter()
            .map(|op| {
                m.stiffness
                    .linear_combination(1.0, &static_geometric_stiffness(model, op), 1.0)
            })
            .collect()
    };
    let (mut lambda_k, mut lambda_kc) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for k in &stiffnesses {
        lambda_k = worst(lambda_k, largest_eigenvalue(k, &m.mass)?);
        // Stiffest contacts: rock spring on the bit's u, wall spring on every lateral
        // translation. (One pass over K: adding the diagonal entries one by one would copy K
        // per lateral node.)
        let mut contact = crate::linalg::TripletBuilder::new(k.n());
        for (i, j, v) in k.entries() {
            contact.add(i, j, v);
        }
        contact.add(model.dofs.bit_u, model.dofs.bit_u, model.rock.stiffness);
        for node in &model.lateral_nodes {
            contact.add(node.v, node.v, model.wall.stiffness);
            contact.add(node.w, node.w, model.wall.stiffness);
        }
        lambda_kc = worst(lambda_kc, largest_eigenvalue(&contact.build(), &m.mass)?);
    }
    // The PI speed controller's proportional gain is a damper on the top's twist (docs/model.md
    // §18): explicit in the paper's forward-Euler velocity, implicit in `central`.
    let damping = match (&model.top_drive.speed_control, model.dofs.top_theta) {
        (Some(pi), Some(top)) if pi.kp > 0.0 => m.damping.with_diagonal_added(top, pi.kp),
        _ => m.damping.clone(),
    };
    let lambda_c = largest_eigenvalue(&damping, &m.mass)?;
    let c_contact = damping.with_diagonal_added(model.dofs.bit_u, model.rock.damping);
    let lambda_cc = largest_eigenvalue(&c_contact, &m.mass)?;
    for (what, value) in [
        ("λ_max(M⁻¹K)", lambda_k),
        ("λ_max(M⁻¹C)", lambda_c),
        ("λ_max(M⁻¹(K + K_contact))", lambda_kc),
        ("λ_max(M⁻¹(C + C_rock))", lambda_cc),
    ] {
        if !value.is_finite() {
            return Err(ModalError::NotFinite {
                what: what.to_string(),
                value,
            });
        }
    }
    let (lambda_k, lambda_c, lambda_kc, lambda_cc) = (
        lambda_k.max(0.0),
        lambda_c.max(0.0),
        lambda_kc.max(0.0),
        lambda_cc.max(0.0),
    );
    let two_over = |x: f64| if x > 0.0 { 2.0 / x } else { f64::INFINITY };
    Ok(StabilityLimits {
        integrator,
        geometric_stiffness: geometric,
        omega_max: lambda_k.sqrt(),
        damping_rate_max: lambda_c,
        omega_max_contact: lambda_kc.sqrt(),
        damping_rate_max_contact: lambda_cc,
        dt_displacement: two_over(lambda_k.sqrt()),
        dt_velocity: two_over(lambda_c),
        dt_contact: two_over(lambda_kc.sqrt()),
    })
}

/// The larger of two eigenvalues, a NaN winning (so it is reported as not finite).
fn worst(a: f64, b: f64) -> f64 {
    if b.is_nan() || b > a { b } else { a }
}

/// Limits of the paper's central-difference scheme (docs/model.md §12.1).
pub fn paper_limits(model: &Model) -> Result<StabilityLimits, ModalError> {
    limits(model, IntegratorKind::Paper)
}

#[cfg(test)]
mod tests {
    use super::round_down_2sig;

    #[test]
    fn rounding_keeps_two_digits() {
        assert_eq!(round_down_2sig(2.3301e-4), 2.3e-4);
        assert_eq!(round_down_2sig(0.0999), 0.099);
        assert_eq!(round_down_2sig(8.27e-4), 8.2e-4);
    }
}
