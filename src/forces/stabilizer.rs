//! Stabilizer unbalance and wall friction (MODEL.md §5, eq. 28).

use super::sign;

/// Rotating unbalance force at a node of twist `θu` and rate `θ̇u`:
/// `F_v = −m_s e θ̇u² cos θu`, `F_w = +m_s e θ̇u² sin θu`. Returns `(F_v, F_w)` [N].
#[inline]
pub fn unbalance_force(mass: f64, eccentricity: f64, theta_u: f64, theta_u_dot: f64) -> (f64, f64) {
    let magnitude = mass * eccentricity * theta_u_dot * theta_u_dot;
    let (sin, cos) = theta_u.sin_cos();
    (-magnitude * cos, magnitude * sin)
}

/// Friction torque of a stabilizer pressed on the wall by its unbalance:
/// `T = −μ_w R_w m_s e θ̇u² sign(θ̇u)` [N·m].
#[inline]
pub fn wall_friction_torque(
    friction: f64,
    radius: f64,
    mass: f64,
    eccentricity: f64,
    theta_u_dot: f64,
) -> f64 {
    -friction * radius * mass * eccentricity * theta_u_dot * theta_u_dot * sign(theta_u_dot)
}
