//! Bit–rock interaction (docs/model.md §7, eqs. 19–27).

use crate::case::{Bit, Rock};

/// Rock contact constants of eqs. 20–22 and the formation surface of eq. 23.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RockContact {
    /// Shear modulus `G₀ = E₀ / (2(1+ν))` [Pa].
    pub shear_modulus: f64,
    /// Contact stiffness `k_c = G₀ r₀ / (1−ν)` [N/m].
    pub stiffness: f64,
    /// Contact damping `c = 3.4 r₀² √(G₀ ρ₀) / (1−ν)` [N·s/m].
    pub damping: f64,
    /// Surface amplitude s₀ [m].
    pub surface_amplitude: f64,
    /// Surface lobes n_b.
    pub lobes: f64,
}

impl RockContact {
    /// Derives the contact constants from the rock description.
    pub fn new(rock: &Rock) -> Self {
        let nu = rock.poisson_ratio;
        let g0 = rock.youngs_modulus_pa / (2.0 * (1.0 + nu));
        let r0 = rock.foundation_radius_m;
        Self {
            shear_modulus: g0,
            stiffness: g0 * r0 / (1.0 - nu),
            damping: 3.4 * r0 * r0 * (g0 * rock.density_kg_m3).sqrt() / (1.0 - nu),
            surface_amplitude: rock.surface_amplitude_m,
            lobes: rock.surface_lobes,
        }
    }

    /// Weight on bit (eq. 19, clamped at zero): `max(0, k_c (x − s) + c (ẋ − ṡ))` when `x ≥ s`,
    /// with `s = s₀ sin(n_b φ)`, `ṡ = s₀ n_b cos(n_b φ) φ̇`. `x`, `ẋ` are the bit's `u`, `u̇`.
    #[inline]
    pub fn weight_on_bit(&self, x: f64, x_dot: f64, phi: f64, phi_dot: f64) -> f64 {
        self.weight_on_bit_on(x, x_dot, self.surface_phase(phi), phi_dot)
    }

    /// `(sin n_b φ, cos n_b φ)`: the phase of the formation surface under the bit, for the `_on`
    /// variants (one evaluation where several laws read the same `φ`).
    #[inline]
    pub fn surface_phase(&self, phi: f64) -> (f64, f64) {
        (self.lobes * phi).sin_cos()
    }

    /// [`Self::weight_on_bit`] with the surface phase `(sin, cos)` of [`Self::surface_phase`].
    #[inline]
    pub fn weight_on_bit_on(
        &self,
        x: f64,
        x_dot: f64,
        (sin, cos): (f64, f64),
        phi_dot: f64,
    ) -> f64 {
        let s = self.surface_amplitude * sin;
        if x < s {
            return 0.0;
        }
        let s_dot = self.surface_amplitude * self.lobes * cos * phi_dot;
        (self.stiffness * (x - s) + self.damping * (x_dot - s_dot)).max(0.0)
    }

    /// `(∂WOB/∂ẋ, ∂WOB/∂φ̇)` of [`Self::weight_on_bit`] at fixed `x`, `φ`: `(c, −c s₀ n_b cos(n_b φ))`
    /// in contact, zero off the rock.
    #[inline]
    pub fn weight_on_bit_rate_derivatives(
        &self,
        x: f64,
        x_dot: f64,
        phi: f64,
        phi_dot: f64,
    ) -> (f64, f64) {
        self.weight_on_bit_rate_derivatives_on(x, x_dot, self.surface_phase(phi), phi_dot)
    }

    /// [`Self::weight_on_bit_rate_derivatives`] with the surface phase of
    /// [`Self::surface_phase`].
    #[inline]
    pub fn weight_on_bit_rate_derivatives_on(
        &self,
        x: f64,
        x_dot: f64,
        (sin, cos): (f64, f64),
        phi_dot: f64,
    ) -> (f64, f64) {
        let s = self.surface_amplitude * sin;
        let s_dot = self.surface_amplitude * self.lobes * cos * phi_dot;
        if x < s || self.stiffness * (x - s) + self.damping * (x_dot - s_dot) <= 0.0 {
            return (0.0, 0.0);
        }
        (
            self.damping,
            -self.damping * self.surface_amplitude * self.lobes * cos,
        )
    }
}

/// The bit's torque law (eqs. 24–27).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BitLaw {
    /// Bit radius r_b [m].
    pub radius: f64,
    /// μ₀.
    pub mu0: f64,
    /// α₁ [s/rad].
    pub alpha1: f64,
    /// α₂ [s²/rad²].
    pub alpha2: f64,
    /// ν_f [s/rad].
    pub nu_f: f64,
    /// ξ₀.
    pub xi0: f64,
    /// ROP coefficient c₁.
    pub c1: f64,
    /// ROP offset c₂ [m/s].
    pub c2: f64,
}

impl BitLaw {
    /// From the case's bit description.
    pub fn new(bit: &Bit) -> Self {
        Self {
            radius: bit.radius_m,
            mu0: bit.mu0,
            alpha1: bit.alpha1_s_rad,
            alpha2: bit.alpha2_s2_rad2,
            nu_f: bit.nu_f_s_rad,
            xi0: bit.xi0,
            c1: bit.rop_c1,
            c2: bit.rop_c2_m_s,
        }
    }

    /// Friction law `μ(φ̇) = μ₀ (tanh φ̇ + α₁ φ̇ / (1 + α₂ φ̇²) + ν_f φ̇)` (eq. 27).
    #[inline]
    pub fn friction(&self, phi_dot: f64) -> f64 {
        self.mu0
            * (phi_dot.tanh()
                + self.alpha1 * phi_dot / (1.0 + self.alpha2 * phi_dot * phi_dot)
                + self.nu_f * phi_dot)
    }

    /// `dμ/dφ̇ = μ₀ (sech² φ̇ + α₁ (1 − α₂ φ̇²) / (1 + α₂ φ̇²)² + ν_f)`.
    #[inline]
    pub fn friction_slope(&self, phi_dot: f64) -> f64 {
        let sech = 1.0 / phi_dot.cosh();
        let den = 1.0 + self.alpha2 * phi_dot * phi_dot;
        self.mu0
            * (sech * sech
                + self.alpha1 * (1.0 - self.alpha2 * phi_dot * phi_dot) / (den * den)
                + self.nu_f)
    }

    /// Rate of penetration `ROP = c₁ F₀ √ω̄ + c₂` (eq. 26) [m/s].
    pub fn rate_of_penetration(&self, static_wob: f64, mean_speed: f64) -> f64 {
        crate::case::rate_of_penetration(self.c1, self.c2, static_wob, mean_speed)
    }

    /// Depth of cut per revolution `δ_c = 2π ROP / ω̄` (eq. 25) [m].
    pub fn depth_of_cut(&self, static_wob: f64, mean_speed: f64) -> f64 {
        2.0 * std::f64::consts::PI * self.rate_of_penetration(static_wob, mean_speed) / mean_speed
    }

    /// Cutting term `ξ₀ √(δ_c / r_b)` of eq. 24 at an operating point.
    pub fn cutting_term(&self, static_wob: f64, mean_speed: f64) -> f64 {
        self.xi0 * (self.depth_of_cut(static_wob, mean_speed) / self.radius).sqrt()
    }

    /// Torque on bit `TOB = WOB r_b (μ(φ̇) + ξ₀ √(δ_c / r_b))` (eq. 24).
    #[inline]
    pub fn torque_on_bit(&self, wob: f64, phi_dot: f64, cutting_term: f64) -> f64 {
        wob * self.radius * (self.friction(phi_dot) + cutting_term)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> (RockContact, BitLaw) {
        let rock = RockContact {
            shear_modulus: 1.6e10,
            stiffness: 4.2667e9,
            damping: 1.0511e6,
            surface_amplitude: 1e-3,
            lobes: 1.0,
        };
        let bit = BitLaw {
            radius: 0.22,
            mu0: 0.06,
            alpha1: 2.0,
            alpha2: 1.0,
            nu_f: 0.01,
            xi0: 1.0,
            c1: 1.35e-8,
            c2: -1.9e-4,
        };
        (rock, bit)
    }

    #[test]
    fn weight_and_torque_on_bit_follow_eqs_19_to_27() {
        let (rock, bit) = paper();
        let (x, xd, phi, phid): (f64, f64, f64, f64) = (1e-4, 0.002, 0.05, 15.0);
        let s = 1e-3 * phi.sin();
        let sd = 1e-3 * phi.cos() * phid;
        let wob = 4.2667e9 * (x - s) + 1.0511e6 * (xd - sd);
        assert!((rock.weight_on_bit(x, xd, phi, phid) - wob).abs() < 1e-9 * wob);
        // Clamped at zero: the rock pushes, never pulls (docs/model.md §16).
        assert_eq!(rock.weight_on_bit(s - 1e-9, 0.0, phi, 0.0), 0.0);
        assert_eq!(rock.weight_on_bit(s + 1e-9, -10.0, phi, 0.0), 0.0);
        // μ(15) = μ₀ (tanh 15 + 2·15/(1 + 225) + 0.01·15); TOB with the §15 cutting term 0.19909.
        let mu = 0.06 * (15f64.tanh() + 30.0 / 226.0 + 0.15);
        assert!((bit.friction(15.0) - mu).abs() < 1e-15);
        let tob = bit.torque_on_bit(4e5, 15.0, 0.19909);
        assert!((tob - 4e5 * 0.22 * (mu + 0.19909)).abs() < 1e-9 * tob);
        assert!(bit.friction(-3.0) == -bit.friction(3.0));
    }

    #[test]
    fn analytic_rate_derivatives_match_central_differences() {
        let (rock, bit) = paper();
        for &(x, xd, phi, phid) in &[
            (1e-4, 0.01, 0.3, 2.0),
            (9e-5, -0.02, 2.0, 0.1),
            (1.2e-4, 0.0, 5.0, -0.5),
        ] {
            let h = 1e-6;
            let (dx, dp) = rock.weight_on_bit_rate_derivatives(x, xd, phi, phid);
            let fx = (rock.weight_on_bit(x, xd + h, phi, phid)
                - rock.weight_on_bit(x, xd - h, phi, phid))
                / (2.0 * h);
            let fp = (rock.weight_on_bit(x, xd, phi, phid + h)
                - rock.weight_on_bit(x, xd, phi, phid - h))
                / (2.0 * h);
            assert!((dx - fx).abs() <= 1e-6 * dx.abs().max(1.0), "{dx} vs {fx}");
            assert!((dp - fp).abs() <= 1e-6 * dp.abs().max(1.0), "{dp} vs {fp}");
            let s = bit.friction_slope(phid);
            let fs = (bit.friction(phid + h) - bit.friction(phid - h)) / (2.0 * h);
            assert!((s - fs).abs() < 1e-7, "{s} vs {fs}");
        }
        // Off the rock the force and its derivatives vanish.
        assert_eq!(rock.weight_on_bit(-1e-3, 0.0, 0.0, 0.0), 0.0);
        assert_eq!(
            rock.weight_on_bit_rate_derivatives(-1e-3, 0.0, 0.0, 0.0),
            (0.0, 0.0)
        );
    }
}
