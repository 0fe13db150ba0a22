//! Analytic Jacobians of every force law the model evaluates (docs/model.md §5–§9, for the linearisation
//! of §19): `∂F/∂q`, `∂F/∂q̇` and `∂F/∂I` of [`Model::forces`] at a state, and the gradients of the
//! nonlinear outputs WOB and TOB.
//!
//! The formulas are differentiated from the force laws as written in `src/forces/*` (read, not
//! changed): the bit–rock law with the formation surface `s = s₀ sin(n_b φ)` and the WOB clamp
//! (§7), the torque law with `μ(φ̇)`, the stabilizer unbalance and its wall friction (§5), the
//! borehole wall (§8) and the motor torque (§9). The laws are piecewise smooth; at a state on a
//! switching surface (contact just made, `θ̇u = 0` in a friction sign) the one-sided derivative of
//! the branch the force law itself takes is returned.
//!
//! Geometric stiffness (§17): when the model's force evaluation gains the term `−K_G q`, its
//! Jacobian is the constant `−K_G` (`static`: `K_G` of the static state of the set point in force;
//! `dynamic` adds the derivative of `K_G(N(q))` in `q`). [`ForceJacobian::extra_stiffness`] is the
//! hook for it: the caller passes the matrix and its entries are added to `∂F/∂q` as `−K_G`.

use crate::forces::sign;
use crate::model::Model;
use crate::operation::OperatingPoint;

/// A sparse Jacobian as triplets `(row, column, value)`; repeated entries add.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ForceJacobian {
    /// `∂F_i/∂q_j`.
    pub dq: Vec<(usize, usize, f64)>,
    /// `∂F_i/∂q̇_j`.
    pub dv: Vec<(usize, usize, f64)>,
    /// `∂F_i/∂I` (the motor torque, §9).
    pub di: Vec<(usize, f64)>,
}

/// Gradients of the bit–rock outputs in the bit's `(x, ẋ, φ, φ̇)` (§7).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BitRockGradient {
    /// Whether the bit is on the rock (WOB > 0 on the smooth branch).
    pub in_contact: bool,
    /// WOB [N].
    pub wob: f64,
    /// `∂WOB/∂(x, ẋ, φ, φ̇)`.
    pub dwob: [f64; 4],
    /// `∂TOB/∂(x, ẋ, φ, φ̇)`.
    pub dtob: [f64; 4],
}

impl ForceJacobian {
    /// Empty.
    pub fn new() -> Self {
        Self::default()
    }

    /// Clears every entry (keeps the capacity).
    pub fn clear(&mut self) {
        self.dq.clear();
        self.dv.clear();
        self.di.clear();
    }

    /// The geometric-stiffness hook (§17): adds `−K_G` to `∂F/∂q`, `k_g` given as triplets of
    /// `K_G` (e.g. from the CSR matrix of the `static` option).
    pub fn extra_stiffness(&mut self, k_g: impl IntoIterator<Item = (usize, usize, f64)>) {
        for (i, j, v) in k_g {
            self.dq.push((i, j, -v));
        }
    }

    /// `∂F/∂q` as a dense row-major `n × n` matrix (for tests and small systems).
    pub fn dense_dq(&self, n: usize) -> Vec<f64> {
        dense(&self.dq, n)
    }

    /// `∂F/∂q̇` as a dense row-major `n × n` matrix.
    pub fn dense_dv(&self, n: usize) -> Vec<f64> {
        dense(&self.dv, n)
    }
}

fn dense(t: &[(usize, usize, f64)], n: usize) -> Vec<f64> {
    let mut a = vec![0.0; n * n];
    for &(i, j, v) in t {
        a[i * n + j] += v;
    }
    a
}

/// The bit–rock gradients of §7 at the bit's axial displacement `x`, rate `ẋ`, twist `φ` and
/// rate `φ̇`: in contact (`x ≥ s` and `k_c (x − s) + c (ẋ − ṡ) > 0`)
/// `∂WOB/∂x = k_c`, `∂WOB/∂ẋ = c`, `∂WOB/∂φ = −k_c s₀ n_b cos(n_b φ) + c s₀ n_b² sin(n_b φ) φ̇`,
/// `∂WOB/∂φ̇ = −c s₀ n_b cos(n_b φ)`; and `∂TOB = r_b (μ(φ̇) + ξ₀√(δ_c/r_b)) ∂WOB`, plus
/// `WOB r_b μ'(φ̇)` in `φ̇`. Off the rock (or with the clamp active) everything is zero.
pub fn bit_rock_gradient(
    model: &Model,
    op: &OperatingPoint,
    x: f64,
    x_dot: f64,
    phi: f64,
    phi_dot: f64,
) -> BitRockGradient {
    let rock = &model.rock;
    let (s0, nb) = (rock.surface_amplitude, rock.lobes);
    let (sin, cos) = (nb * phi).sin_cos();
    let s = s0 * sin;
    let s_dot = s0 * nb * cos * phi_dot;
    let raw = rock.stiffness * (x - s) + rock.damping * (x_dot - s_dot);
    if x < s || raw <= 0.0 {
        return BitRockGradient::default();
    }
    if op.off_bottom {
        return BitRockGradient::default();
    }
    let (k, c) = (rock.stiffness, rock.damping);
    let dwob = [
        k,
        c,
        -k * s0 * nb * cos + c * s0 * nb * nb * sin * phi_dot,
        -c * s0 * nb * cos,
    ];
    let bit = &model.bit;
    let factor = bit.radius * (bit.friction(phi_dot) + op.cutting_term);
    let mut dtob = dwob.map(|d| factor * d);
    dtob[3] += raw * bit.radius * bit.friction_slope(phi_dot);
    BitRockGradient {
        in_contact: true,
        wob: raw,
        dwob,
        dtob,
    }
}

/// Jacobian of [`Model::forces`] (`F(q, q̇, I)` at operating point `op`) at `q`, `q̇`, appended to
/// `jac` (cleared first). `current` does not enter: the motor torque is linear in `I`.
pub fn force_jacobian(
    model: &Model,
    op: &OperatingPoint,
    q: &[f64],
    q_dot: &[f64],
    jac: &mut ForceJacobian,
) {
    jac.clear();
    // Stabilizer unbalance F_v = −m e θ̇² cos θ, F_w = m e θ̇² sin θ and its wall friction
    // T = −μ_w R_w m e θ̇ |θ̇| (§5).
    for s in &model.unbalances {
        let d = s.dofs;
        let (th, thd) = (q[d.theta], q_dot[d.theta]);
        let me = s.mass * s.eccentricity;
        let (sin, cos) = th.sin_cos();
        jac.dq.push((d.v, d.theta, me * thd * thd * sin));
        jac.dv.push((d.v, d.theta, -2.0 * me * thd * cos));
        jac.dq.push((d.w, d.theta, me * thd * thd * cos));
        jac.dv.push((d.w, d.theta, 2.0 * me * thd * sin));
        if s.wall_contact {
            jac.dv.push((
                d.theta,
                d.theta,
                -2.0 * model.wall.friction * model.wall.radius * me * thd.abs(),
            ));
        }
    }
    // Borehole wall (§8): radial spring beyond the clearance and its friction torque.
    for n in &model.lateral_nodes {
        let (v, w) = (q[n.v], q[n.w]);
        let rho = (v * v + w * w).sqrt();
        let wall = &model.wall;
        if rho < wall.clearance || rho == 0.0 {
            continue;
        }
        let kw = wall.stiffness;
        let normal = kw * (rho - wall.clearance);
        let (cv, cw) = (v / rho, w / rho);
        // ∂(−N v/ρ)/∂v = −k_w v²/ρ² − N w²/ρ³, etc.
        let n_over_rho = normal / rho;
        jac.dq
            .push((n.v, n.v, -kw * cv * cv - n_over_rho * cw * cw));
        jac.dq
            .push((n.v, n.w, -kw * cv * cw + n_over_rho * cv * cw));
        jac.dq
            .push((n.w, n.v, -kw * cv * cw + n_over_rho * cv * cw));
        jac.dq
            .push((n.w, n.w, -kw * cw * cw - n_over_rho * cv * cv));
        let sg = sign(q_dot[n.theta]);
        let mu_r = wall.friction * wall.radius;
        jac.dq.push((n.theta, n.v, -mu_r * kw * cv * sg));
        jac.dq.push((n.theta, n.w, -mu_r * kw * cw * sg));
    }
    // Bit–rock (§7): −WOB on the bit's u, −TOB on its θu.
    let d = &model.dofs;
    let g = bit_rock_gradient(
        model,
        op,
        q[d.bit_u],
        q_dot[d.bit_u],
        q[d.bit_theta],
        q_dot[d.bit_theta],
    );
    if g.in_contact {
        for (row, grad) in [(d.bit_u, g.dwob), (d.bit_theta, g.dtob)] {
            jac.dq.push((row, d.bit_u, -grad[0]));
            jac.dv.push((row, d.bit_u, -grad[1]));
            jac.dq.push((row, d.bit_theta, -grad[2]));
            jac.dv.push((row, d.bit_theta, -grad[3]));
        }
    }
    // Motor torque K_m n I on the top's θu (§9).
    if let Some(top) = d.top_theta {
        jac.di.push((top, model.top_drive.torque_constant()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, parse_case};

    /// A deterministic pseudo-random generator (splitmix64) for test states.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.next()
        }
    }

    fn model() -> Model {
        let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
        Model::new(&case).unwrap()
    }

    /// Central differences of `Model::forces` against the analytic Jacobian, at random states:
    /// `wall` puts some lateral nodes beyond the clearance, `on_rock` the bit on the rock.
    fn check_at_random_states(wall: bool, on_rock: bool, seed: u64) {
        let m = model();
        let n = m.n_dofs();
        let op = *m.schedule.initial();
        let mut rng = Rng(seed);
        let mut jac = ForceJacobian::new();
        let mut f_plus = vec![0.0; n];
        let mut f_minus = vec![0.0; n];
        for _trial in 0..6 {
            let mut q: Vec<f64> = (0..n).map(|_| rng.uniform(-1e-3, 1e-3)).collect();
            let mut v: Vec<f64> = (0..n).map(|_| rng.uniform(-0.05, 0.05)).collect();
            for node in &m.mesh.nodes {
                if let Some(t) = node.dof(crate::fe::Dof::ThetaU) {
                    q[t] = rng.uniform(-10.0, 10.0);
                    v[t] = rng.uniform(0.5, 40.0) * if rng.next() < 0.2 { -1.0 } else { 1.0 };
                }
            }
            for l in &m.lateral_nodes {
                let angle = rng.uniform(0.0, std::f64::consts::TAU);
                let rho = if wall && rng.next() < 0.6 {
                    m.wall.clearance * rng.uniform(1.01, 1.2)
                } else {
                    m.wall.clearance * rng.uniform(0.0, 0.95)
                };
                q[l.v] = rho * angle.cos();
                q[l.w] = rho * angle.sin();
            }
            let d = m.dofs;
            let s = m.rock.surface_amplitude * (m.rock.lobes * q[d.bit_theta]).sin();
            q[d.bit_u] = if on_rock {
                s + rng.uniform(2e-5, 2e-4)
            } else {
                s - rng.uniform(2e-5, 2e-4)
            };
            v[d.bit_u] = rng.uniform(-0.01, 0.01);
            let current = rng.uniform(0.0, 1000.0);
            force_jacobian(&m, &op, &q, &v, &mut jac);
            let (aq, av) = (jac.dense_dq(n), jac.dense_dv(n));
            for j in 0..n {
                for (which, analytic) in [(0, &aq), (1, &av)] {
                    let x = if which == 0 { &mut q } else { &mut v };
                    let h = 1e-7 * (1.0 + x[j].abs());
                    let x0 = x[j];
                    x[j] = x0 + h;
                    m.forces(&op, &q, &v, current, 0.0, &mut f_plus);
                    let x = if which == 0 { &mut q } else { &mut v };
                    x[j] = x0 - h;
                    m.forces(&op, &q, &v, current, 0.0, &mut f_minus);
                    let x = if which == 0 { &mut q } else { &mut v };
                    x[j] = x0;
                    for i in 0..n {
                        let fd = (f_plus[i] - f_minus[i]) / (2.0 * h);
                        let an = analytic[i * n + j];
                        let scale = an.abs().max(fd.abs()).max(1.0);
                        assert!(
                            (fd - an).abs() <= 2e-5 * scale,
                            "∂F[{}]/∂{}[{}]: analytic {an}, central difference {fd}",
                            m.mesh.describe_dof(i),
                            if which == 0 { "q" } else { "q̇" },
                            m.mesh.describe_dof(j)
                        );
                    }
                }
            }
            // The motor torque: ∂F/∂I = K_m n on the top's θu.
            let top = d.top_theta.unwrap();
            m.forces(&op, &q, &v, current + 1.0, 0.0, &mut f_plus);
            m.forces(&op, &q, &v, current - 1.0, 0.0, &mut f_minus);
            let fd = (f_plus[top] - f_minus[top]) / 2.0;
            assert_eq!(jac.di, vec![(top, m.top_drive.torque_constant())]);
            assert!((fd - jac.di[0].1).abs() < 1e-9 * fd.abs());
        }
    }

    #[test]
    fn every_force_law_matches_central_differences_on_the_rock_off_the_wall() {
        check_at_random_states(false, true, 1);
    }

    #[test]
    fn every_force_law_matches_central_differences_on_the_rock_and_the_wall() {
        check_at_random_states(true, true, 2);
    }

    #[test]
    fn every_force_law_matches_central_differences_off_the_rock_on_the_wall() {
        check_at_random_states(true, false, 3);
    }

    #[test]
    fn wob_and_tob_gradients_match_central_differences() {
        let m = model();
        let op = *m.schedule.initial();
        let mut rng = Rng(7);
        for _ in 0..20 {
            let phi = rng.uniform(-5.0, 5.0);
            let phid = rng.uniform(0.2, 35.0);
            let s = m.rock.surface_amplitude * phi.sin();
            let x = s + rng.uniform(5e-5, 2e-4);
            let xd = rng.uniform(-0.01, 0.01);
            let g = bit_rock_gradient(&m, &op, x, xd, phi, phid);
            assert!(g.in_contact);
            let z = [x, xd, phi, phid];
            for k in 0..4 {
                let h = 1e-7 * (1.0 + z[k].abs());
                let at = |dz: f64| {
                    let mut y = z;
                    y[k] += dz;
                    let wob = m.rock.weight_on_bit(y[0], y[1], y[2], y[3]);
                    (wob, m.bit.torque_on_bit(wob, y[3], op.cutting_term))
                };
                let (wp, tp) = at(h);
                let (wm, tm) = at(-h);
                let (fw, ft) = ((wp - wm) / (2.0 * h), (tp - tm) / (2.0 * h));
                assert!((fw - g.dwob[k]).abs() <= 1e-5 * fw.abs().max(1.0), "{k}");
                assert!((ft - g.dtob[k]).abs() <= 1e-5 * ft.abs().max(1.0), "{k}");
            }
            // The model's own rate derivatives (used by the implicit integrator) agree.
            let b = m.bit_rock(
                &op,
                &{
                    let mut q = vec![0.0; m.n_dofs()];
                    q[m.dofs.bit_u] = x;
                    q[m.dofs.bit_theta] = phi;
                    q
                },
                xd,
                phid,
            );
            assert!((b.dforce_u[1] + g.dwob[3]).abs() <= 1e-9 * g.dwob[3].abs().max(1.0));
        }
        // Off the rock: zero.
        let g = bit_rock_gradient(&m, &op, -1e-3, 0.0, 0.0, 30.0);
        assert_eq!(g, BitRockGradient::default());
    }

    #[test]
    fn geometric_stiffness_hook_adds_minus_kg() {
        let mut j = ForceJacobian::new();
        j.extra_stiffness([(0, 1, 2.5), (1, 1, -1.0)]);
        assert_eq!(j.dense_dq(2), vec![0.0, -2.5, 0.0, 1.0]);
    }
}
