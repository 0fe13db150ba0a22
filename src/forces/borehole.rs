//! Borehole wall contact (MODEL.md §8, eqs. 29–30, with the friction sign of §16).

use super::sign;

/// Wall contact law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallContact {
    /// Radial clearance g_c [m].
    pub clearance: f64,
    /// Contact stiffness k_w [N/m].
    pub stiffness: f64,
    /// Friction coefficient μ_w.
    pub friction: f64,
    /// Friction radius R_w [m].
    pub radius: f64,
}

/// Forces of the wall on one node: lateral components and friction torque.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WallForce {
    /// Force on `v` [N].
    pub f_v: f64,
    /// Force on `w` [N].
    pub f_w: f64,
    /// Torque on `θu` [N·m].
    pub torque: f64,
}

impl WallContact {
    /// Contact force at lateral position `(v, w)` with twist rate `θ̇u`: when `ρ = √(v² + w²) ≥ g_c`,
    /// radial `F = −k_w (ρ − g_c)` and torque `−μ_w R_w k_w (ρ − g_c) sign(θ̇u)`; zero otherwise.
    #[inline]
    pub fn force(&self, v: f64, w: f64, theta_u_dot: f64) -> WallForce {
        let rho = (v * v + w * w).sqrt();
        if rho < self.clearance || rho == 0.0 {
            return WallForce::default();
        }
        let normal = self.stiffness * (rho - self.clearance);
        WallForce {
            f_v: -normal * v / rho,
            f_w: -normal * w / rho,
            torque: -self.friction * self.radius * normal * sign(theta_u_dot),
        }
    }
}
