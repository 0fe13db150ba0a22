//! Borehole wall contact (docs/model.md §8, eqs. 29–30, with the friction sign of §16).

use super::sign;

/// Wall contact law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallContact {
    /// Radial clearance g_c [m] of [`Self::force`]; nodes with their own use [`Self::force_at`].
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
        self.force_at(self.clearance, v, w, theta_u_dot)
    }

    /// [`Self::force_at`] where the caller knows the node's [`contact_onset_sq`]: the same
    /// value, bit for bit, without the square root where `v² + w²` is below the onset (the
    /// common case: the node is off the wall).
    #[inline(always)]
    pub fn force_at_node(
        &self,
        clearance: f64,
        onset_sq: f64,
        v: f64,
        w: f64,
        theta_u_dot: f64,
    ) -> WallForce {
        if off_wall(onset_sq, v, w) {
            WallForce::default()
        } else {
            self.force_at(clearance, v, w, theta_u_dot)
        }
    }

    /// [`Self::force`] at a node with its own clearance `clearance` [m] (a section's
    /// `(hole − D)/2`, a stabilizer's `(hole − blade)/2`; docs/model.md §8).
    #[inline]
    pub fn force_at(&self, clearance: f64, v: f64, w: f64, theta_u_dot: f64) -> WallForce {
        let rho = (v * v + w * w).sqrt();
        if rho < clearance || rho == 0.0 {
            return WallForce::default();
        }
        let normal = self.stiffness * (rho - clearance);
        WallForce {
            f_v: -normal * v / rho,
            f_w: -normal * w / rho,
            torque: -self.friction * self.radius * normal * sign(theta_u_dot),
        }
    }
}

/// The least `r²` whose correctly rounded square root is not below `clearance`: since the
/// square root is monotone, `√(v² + w²) < clearance` holds exactly when `v² + w² <` this, so a
/// force loop can tell a node off the wall ([`off_wall`]) without the root and decide as
/// [`WallContact::force_at`] does for every `v`, `w` (NaN and infinities included). For a
/// clearance that is not positive (or NaN) it is −∞: every node then goes to `force_at`.
pub fn contact_onset_sq(clearance: f64) -> f64 {
    if !(clearance > 0.0) {
        return f64::NEG_INFINITY;
    }
    // c² is within an ulp or two of the answer; walk down below it, then up to the first.
    let mut x = clearance * clearance;
    while x > 0.0 && x.sqrt() >= clearance {
        x = x.next_down();
    }
    while x.sqrt() < clearance {
        x = x.next_up();
    }
    x
}

/// Whether a node at `(v, w)` is strictly inside the clearance whose [`contact_onset_sq`] is
/// `onset_sq`, so that the wall exerts nothing ([`WallContact::force_at`] returns zeros).
#[inline(always)]
pub fn off_wall(onset_sq: f64, v: f64, w: f64) -> bool {
    v * v + w * w < onset_sq
}

#[cfg(test)]
mod tests {
    use super::*;

    const WALL: WallContact = WallContact {
        clearance: 0.05,
        stiffness: 4.2667e9,
        friction: 0.3,
        radius: 0.1078,
    };

    #[test]
    fn no_force_inside_the_clearance() {
        assert_eq!(WALL.force(0.03, 0.039, 10.0), WallForce::default());
        assert_eq!(WALL.force(0.0, 0.0, 10.0), WallForce::default());
    }

    #[test]
    fn radial_spring_and_friction_beyond_the_clearance() {
        // ρ = 0.06 (3-4-5 triangle), penetration 0.01 m: |F| = k_w · 0.01, pointing to the axis.
        let (v, w) = (0.036, 0.048);
        let f = WALL.force(v, w, 12.0);
        let normal = 4.2667e9 * 0.01;
        assert!((f.f_v + normal * 0.6).abs() < 1e-6 * normal);
        assert!((f.f_w + normal * 0.8).abs() < 1e-6 * normal);
        // Eq. 30 with the sign of the twist rate (docs/model.md §16): opposes the rotation.
        assert!((f.torque + 0.3 * 0.1078 * normal).abs() < 1e-6 * normal);
        assert!((WALL.force(v, w, -12.0).torque - 0.3 * 0.1078 * normal).abs() < 1e-6 * normal);
        assert_eq!(WALL.force(v, w, 0.0).torque, 0.0);
    }

    #[test]
    fn the_onset_splits_the_squares_where_the_root_crosses_the_clearance() {
        // Against the definition: the root of the onset is not below c, of the next lower
        // double it is; and the shortcut decides as `force_at` does on both sides.
        for c in [0.05, 0.0127, 0.1, 1e-3, 0.0254 * 0.75, 3.0, 1e-150, 7e153] {
            let t = contact_onset_sq(c);
            assert!(t.sqrt() >= c, "c = {c}");
            assert!(t.next_down().sqrt() < c, "c = {c}");
            for k in -3..=3_i32 {
                let mut r2 = t;
                for _ in 0..k.unsigned_abs() {
                    r2 = if k < 0 { r2.next_down() } else { r2.next_up() };
                }
                let v = r2.sqrt();
                // (v, 0) and a rotated point with the same v² + w² up to rounding.
                for (v, w) in [(v, 0.0), (0.6 * v, 0.8 * v)] {
                    let direct = WALL.force_at(c, v, w, 3.0);
                    let node = WALL.force_at_node(c, t, v, w, 3.0);
                    assert_eq!(direct, node, "c = {c}, v = {v}, w = {w}");
                    // Off the wall exactly where the law's root is below the clearance.
                    assert_eq!(off_wall(t, v, w), (v * v + w * w).sqrt() < c);
                }
            }
        }
        // Not positive: every point goes to the law.
        assert_eq!(contact_onset_sq(0.0), f64::NEG_INFINITY);
        assert_eq!(contact_onset_sq(f64::NAN), f64::NEG_INFINITY);
        assert_eq!(contact_onset_sq(f64::INFINITY), f64::INFINITY);
        let t = contact_onset_sq(0.05);
        for (v, w) in [(f64::NAN, 0.0), (f64::INFINITY, 0.0), (0.0, -f64::INFINITY)] {
            let (a, b) = (
                WALL.force_at(0.05, v, w, 1.0),
                WALL.force_at_node(0.05, t, v, w, 1.0),
            );
            assert_eq!(
                [a.f_v, a.f_w, a.torque].map(f64::to_bits),
                [b.f_v, b.f_w, b.torque].map(f64::to_bits)
            );
        }
    }

    #[test]
    fn a_node_with_its_own_clearance() {
        // ρ = 0.06 against a clearance of 0.02: penetration 0.04 m.
        let f = WALL.force_at(0.02, 0.036, 0.048, 1.0);
        let normal = 4.2667e9 * 0.04;
        assert!((f.f_v + normal * 0.6).abs() < 1e-6 * normal);
        assert_eq!(WALL.force_at(0.07, 0.036, 0.048, 1.0), WallForce::default());
    }
}
