//! The exact discrete covariance of the paper scheme's tangent map (docs/model.md §19).
//!
//! The Monte Carlo integrates the equations of motion with the scheme of §12.1 at its step `Δt`.
//! Linearised about the deterministic run, one step of that scheme is a linear map of the state
//! `z_i = (δq_i, δq_{i−1}, δq̇_i, δI_i, δI_{i−1})` (`3n + 2` entries):
//!
//! `z_{i+1} = Φ_i z_i + c w_i`, `Φ_i = L + U G_i Vᵀ`,
//!
//! with `L` the scheme with the constant part of the force Jacobians (the motor torque, the rock
//! spring and dashpot `k_c`, `c` on the bit's `u`, a static geometric stiffness `K_G`), `U` the
//! columns through which a force on a nonlinear DOF enters a step (`Δt² A⁻¹ e_d` into `δq_{i+1}`
//! and `Δt M⁻¹ e_d` into `δq̇_{i+1}`), `Vᵀ` the reads of `δq_i`, `δq̇_i` the force laws depend on,
//! `G_i` the rest of the analytic Jacobians at the deterministic state of step `i`, and `w_i` the
//! bit-torque noise of §10 with variance `2π S₀ / Δt`. The covariance obeys
//! `P_{i+1} = Φ_i P_i Φ_iᵀ + (2π S₀/Δt) c cᵀ` exactly (the noise at step 0 also enters `q₋₁`
//! through the scheme's start, which `c` of the first step includes). This is the linear part of
//! what each Monte Carlo sample computes, so in the linear regime the two agree to sampling error
//! at any `Δt`, and both converge as the scheme does when `Δt` is refined.
//!
//! In the eigenbasis of `L = X Λ X⁻¹` (diagonalised per decoupled block: axial, torsion with the
//! motor, the two bending planes) a step is `X̃ ← Λ X̃ Λᴴ + Ũ R + Rᴴ Ũᴴ + q c̃ c̃ᴴ` with a few
//! rows `R` built from the reads: `O(s m²)` per step for `s` reads, as matrix products (faer gemm)
//! over fixed blocks of rows, in parallel, with sums that do not depend on the thread count.

use super::ltv::{EigenBasis, LowRankSystem, LtvError};
use crate::model::Model;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par, c64};

/// Rows per block of the blocked products: fixed, so the sums do not depend on the thread count.
const BLOCK: usize = 32;
use rayon::prelude::*;

/// The tangent map of the paper scheme in the eigenbasis of its constant part.
#[derive(Debug, Clone)]
pub struct TangentMap {
    /// DOFs.
    pub n: usize,
    /// States `3n + 2`.
    pub m: usize,
    /// Step [s].
    pub dt: f64,
    /// DOFs whose force has a time-varying Jacobian (rows of `G`).
    pub writes: Vec<usize>,
    /// State entries the time-varying Jacobian reads (columns of `G`): `δq_d` is `d`, `δq̇_d` is
    /// `2n + d`.
    pub reads: Vec<usize>,
    /// The constant part of `G` folded into `L` (row-major `writes × reads`).
    pub g_const: Vec<f64>,
    /// `L` in its eigenbasis with `c̃` (`b`), `Ũ` (`u`, the `writes` columns then the start
    /// column) and the reads `W̃` (`w`).
    pub basis: EigenBasis,
}

impl TangentMap {
    /// The tangent map of `model` at step `dt`; `writes`/`reads` the pattern of the time-varying
    /// Jacobian, `g_const` its constant part, `k_g` a constant extra stiffness (dense `n × n`,
    /// row-major; the static geometric stiffness) or empty.
    pub fn new(
        model: &Model,
        dt: f64,
        writes: Vec<usize>,
        reads: Vec<usize>,
        g_const: Vec<f64>,
        k_g: &[f64],
    ) -> Result<Self, LtvError> {
        use faer::linalg::solvers::Solve;
        let n = model.n_dofs();
        let m = 3 * n + 2;
        let (iq, iqp, iv, ii, iip) = (0, n, 2 * n, 3 * n, 3 * n + 1);
        let mass = model.matrices.mass.to_dense();
        let c = model.matrices.damping.to_dense();
        let mut k = model.matrices.stiffness.to_dense();
        if !k_g.is_empty() {
            for i in 0..n {
                for j in 0..n {
                    k[(i, j)] += k_g[i * n + j];
                }
            }
        }
        let id = Mat::<f64>::identity(n, n);
        let m_inv = mass
            .llt(faer::Side::Lower)
            .map_err(|_| LtvError::NoConvergence)?
            .solve(&id);
        let a = &mass + &c * (0.5 * dt);
        let a_inv = a
            .llt(faer::Side::Lower)
            .map_err(|_| LtvError::NoConvergence)?
            .solve(&id);
        let dt2 = dt * dt;
        let qq = &a_inv * (&mass * 2.0 - &k * dt2);
        let qp = &a_inv * (&c * (0.5 * dt) - &mass);
        let vq = &m_inv * &k * (-dt);
        let vv = &id - &m_inv * &c * dt;
        let mut l = Mat::<f64>::zeros(m, m);
        for i in 0..n {
            for j in 0..n {
                l[(iq + i, iq + j)] = qq[(i, j)];
                l[(iq + i, iqp + j)] = qp[(i, j)];
                l[(iv + i, iq + j)] = vq[(i, j)];
                l[(iv + i, iv + j)] = vv[(i, j)];
            }
            l[(iqp + i, iq + i)] = 1.0;
        }
        let td = &model.top_drive;
        let kn = td.torque_constant();
        if let Some(top) = model.dofs.top_theta {
            for i in 0..n {
                l[(iq + i, ii)] = dt2 * a_inv[(i, top)] * kn;
                l[(iv + i, ii)] = dt * m_inv[(i, top)] * kn;
            }
            l[(ii, iv + top)] = -2.0 * dt * kn / td.inductance;
        }
        l[(ii, ii)] = -2.0 * dt * td.resistance / td.inductance;
        l[(ii, iip)] = 1.0;
        l[(iip, ii)] = 1.0;
        // Input columns: a force on DOF d enters δq_{i+1} by Δt² A⁻¹ e_d and δq̇_{i+1} by Δt M⁻¹ e_d.
        let column = |d: usize| {
            let mut col = vec![0.0; m];
            for i in 0..n {
                col[iq + i] = dt2 * a_inv[(i, d)];
                col[iv + i] = dt * m_inv[(i, d)];
            }
            col
        };
        let r = writes.len();
        let s = reads.len();
        let mut inputs = Mat::<f64>::zeros(m, r + 1);
        for (kk, &d) in writes.iter().enumerate() {
            let col = column(d);
            for i in 0..m {
                inputs[(i, kk)] = col[i];
            }
        }
        for (kk, _) in writes.iter().enumerate() {
            for (ll, &rd) in reads.iter().enumerate() {
                let g = g_const[kk * s + ll];
                if g != 0.0 {
                    for i in 0..m {
                        l[(i, rd)] += inputs[(i, kk)] * g;
                    }
                }
            }
        }
        // The start column: the noise of step 0 also enters q₋₁ = q₀ − Δt q̇₀ + Δt²/2 q̈₀.
        let bit = model.dofs.bit_theta;
        for i in 0..n {
            inputs[(iqp + i, r)] = 0.5 * dt2 * m_inv[(i, bit)];
        }
        let b = column(bit);
        let sys = LowRankSystem {
            a0: l,
            b,
            inputs,
            reads: reads.clone(),
        };
        let basis = EigenBasis::new(&sys)?;
        Ok(Self {
            n,
            m,
            dt,
            writes,
            reads,
            g_const,
            basis,
        })
    }

    /// The continuous-time rate `|ln λ_i| / Δt` [rad/s] of each multiplier of `L`: the natural
    /// frequency of a structural mode (its damped frequency and decay together), the decay rate of
    /// the scheme's velocity and current modes.
    pub fn mode_rates(&self) -> Vec<f64> {
        self.basis
            .lambda
            .iter()
            .map(|l| {
                let (r, a) = (l.norm().max(1e-300).ln(), l.im.atan2(l.re));
                r.hypot(a) / self.dt
            })
            .collect()
    }

    /// The map restricted to the modes `keep` of `L` (indices into its eigenbasis, ascending): the
    /// Galerkin projection of the recursion onto those modes (docs/model.md §19). The covariance
    /// of the kept modes then obeys the same recursion with `m = keep.len()`.
    pub fn reduced(&self, keep: &[usize]) -> Self {
        let bs = &self.basis;
        let (m, k, s, r1) = (self.m, keep.len(), bs.s, bs.r);
        let mut v = vec![c64::new(0.0, 0.0); m * k];
        for i in 0..m {
            for (jj, &j) in keep.iter().enumerate() {
                v[i * k + jj] = bs.v[i * m + j];
            }
        }
        let mut u = vec![c64::new(0.0, 0.0); k * r1];
        for (ii, &i) in keep.iter().enumerate() {
            u[ii * r1..(ii + 1) * r1].copy_from_slice(&bs.u[i * r1..(i + 1) * r1]);
        }
        let mut w = vec![c64::new(0.0, 0.0); s * k];
        for l in 0..s {
            for (jj, &j) in keep.iter().enumerate() {
                w[l * k + jj] = bs.w[l * m + j];
            }
        }
        let basis = EigenBasis {
            m: k,
            lambda: keep.iter().map(|&i| bs.lambda[i]).collect(),
            v,
            b: keep.iter().map(|&i| bs.b[i]).collect(),
            u,
            w,
            r: r1,
            s,
            condition: bs.condition,
            // Kept modes renumbered, component by component.
            blocks: bs
                .blocks
                .iter()
                .map(|b| {
                    b.iter()
                        .filter_map(|i| keep.iter().position(|k| k == i))
                        .collect::<Vec<_>>()
                })
                .filter(|b| !b.is_empty())
                .collect(),
        };
        Self {
            n: self.n,
            m: k,
            dt: self.dt,
            writes: self.writes.clone(),
            reads: self.reads.clone(),
            g_const: self.g_const.clone(),
            basis,
        }
    }

    /// Whether every multiplier of `L` lies inside the unit circle.
    pub fn spectral_radius(&self) -> f64 {
        self.basis
            .lambda
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max)
    }
}

/// The covariance recursion in the eigenbasis, with its buffers (allocated once).
///
/// It is carried in the frame that rotates with `Λ` (docs/model.md §19): `X̃ = Λᵉ Z Λᵉᴴ`, `e`
/// the steps since the last anchoring. A step is then `Z ← Z + (Λ^{−e−1} F_L)(Λ̄^{−e−1} F_R)ᵀ`,
/// one matrix product added in place, instead of the entrywise `Λ X̃ Λᴴ` and a product; the reads
/// are `Y = W̃ X̃ = (W̃ Λᵉ) Z Λᵉᴴ`. Every [`Recursion::anchor_every`] steps (chosen so that
/// `|λ|^{−2e}` of the most damped mode stays below 1e100) `Z` is mapped back to `X̃` and `e`
/// reset. The recursion is the same as `X̃ ← Λ X̃ Λᴴ + F_L F_Rᵀ`; only the rounding differs.
#[derive(Debug, Clone)]
pub struct Recursion<'a> {
    map: &'a TangentMap,
    /// Noise variance per step `2π S₀ / Δt`.
    pub q: f64,
    /// `Z` (row-major `m × m`, Hermitian): `X̃ = Λᵉ Z Λᵉᴴ`.
    z: Vec<c64>,
    /// `λ_aᵉ`.
    pw: Vec<c64>,
    /// `e`.
    since_anchor: usize,
    /// Steps between anchorings.
    anchor_every: usize,
    wh: Vec<c64>,
    yt: Vec<c64>,
    ug: Vec<c64>,
    rt: Vec<c64>,
    t: Vec<c64>,
    yf: Vec<c64>,
    fl: Vec<c64>,
    fr: Vec<c64>,
    start: Vec<c64>,
    /// Whether `yt` holds the reads of the present `X̃`.
    yt_valid: bool,
    steps: u64,
}

/// Steps between anchorings of a rotating frame: the most `e` with `|λ|_min^{−2e}` below
/// `max_growth`, at least 1 and at most `max_every`.
pub(crate) fn anchor_interval(lambda: &[c64], max_growth: f64, max_every: usize) -> usize {
    let min_mod = lambda.iter().map(|l| l.norm()).fold(1.0, f64::min);
    if min_mod >= 1.0 {
        max_every
    } else if min_mod <= 0.0 {
        1
    } else {
        ((max_growth.log10() / (-2.0 * min_mod.log10())).floor() as usize).clamp(1, max_every)
    }
}

/// Largest `|λ|^{−2e}` allowed in the rotating frame of [`Recursion`].
const MAX_FRAME_GROWTH: f64 = 1e100;

/// Longest stretch between anchorings of [`Recursion`].
const MAX_ANCHOR_EVERY: usize = 64;

impl<'a> Recursion<'a> {
    /// `P₀ = 0` with noise intensity `s0`.
    pub fn new(map: &'a TangentMap, s0: f64) -> Self {
        let m = map.m;
        let s = map.reads.len();
        let r = map.writes.len();
        let bs = &map.basis;
        // c̃ of step 0: Λ d̃ + b̃ (the reads of d are zero, so G₀ does not act on it).
        let start = (0..m)
            .map(|i| bs.lambda[i] * bs.u[i * (r + 1) + r] + bs.b[i])
            .collect();
        let anchor_every = anchor_interval(&bs.lambda, MAX_FRAME_GROWTH, MAX_ANCHOR_EVERY);
        Self {
            map,
            q: 2.0 * std::f64::consts::PI * s0 / map.dt,
            z: vec![c64::new(0.0, 0.0); m * m],
            pw: vec![c64::new(1.0, 0.0); m],
            since_anchor: 0,
            anchor_every,
            wh: vec![c64::new(0.0, 0.0); s * m],
            yt: vec![c64::new(0.0, 0.0); m * s],
            ug: vec![c64::new(0.0, 0.0); m * s],
            rt: vec![c64::new(0.0, 0.0); m * s],
            t: vec![c64::new(0.0, 0.0); s * s],
            yf: vec![c64::new(0.0, 0.0); s * m],
            fl: vec![c64::new(0.0, 0.0); m * (2 * s + 1)],
            fr: vec![c64::new(0.0, 0.0); m * (2 * s + 1)],
            start,
            yt_valid: false,
            steps: 0,
        }
    }

    /// Steps between anchorings of the rotating frame.
    pub fn anchor_every(&self) -> usize {
        self.anchor_every
    }

    /// Sets the steps between anchorings (at least 1; for tests of the frame).
    pub fn set_anchor_every(&mut self, k: usize) {
        self.anchor();
        self.anchor_every = k.max(1);
    }

    /// Maps `Z` back to `X̃` (`Z ← Λᵉ Z Λᵉᴴ`, `e ← 0`).
    fn anchor(&mut self) {
        if self.since_anchor == 0 {
            return;
        }
        let (m, pw) = (self.map.m, &self.pw);
        self.z.par_chunks_mut(m).enumerate().for_each(|(i, row)| {
            let pi = pw[i];
            for (v, pj) in row.iter_mut().zip(pw) {
                *v = pi * *v * pj.conj();
            }
        });
        self.pw.fill(c64::new(1.0, 0.0));
        self.since_anchor = 0;
    }

    /// `X̃` (row-major `m × m`, Hermitian).
    pub fn covariance(&mut self) -> &[c64] {
        self.anchor();
        &self.z
    }

    /// Sets `X̃`.
    pub fn set_covariance(&mut self, x: &[c64]) {
        self.pw.fill(c64::new(1.0, 0.0));
        self.since_anchor = 0;
        self.z.copy_from_slice(x);
        self.yt_valid = false;
    }

    /// One step `P ← Φ P Φᵀ + q c cᵀ` with the time-varying Jacobian `g` (row-major
    /// `writes × reads`, without the constant part).
    pub fn step(&mut self, g: &[f64]) {
        self.step_impl(g, false);
    }

    /// The same step without the rotating frame, as first built: `X̃ ← Λ X̃ Λᴴ + F_L F_Rᵀ` with
    /// the reads taken from `X̃` afresh (the reference the frame is tested against).
    pub fn step_reference(&mut self, g: &[f64]) {
        self.step_impl(g, true);
    }

    #[allow(clippy::needless_range_loop)]
    fn step_impl(&mut self, g: &[f64], reference: bool) {
        if reference {
            self.anchor();
            self.yt_valid = false;
        }
        let map = self.map;
        let bs = &map.basis;
        let (m, r, s) = (map.m, map.writes.len(), map.reads.len());
        let lam = &bs.lambda;
        let noise: &[c64] = if self.steps == 0 { &self.start } else { &bs.b };
        let q = self.q;
        let active = g.iter().any(|&v| v != 0.0);
        let kk2 = 2 * s + 1;
        if active && !self.yt_valid {
            let z = &self.z;
            let pw = &self.pw;
            // Ŵ = W̃ Λᵉ, then Yᵀ = conj(X̃) W̃ᵀ = diag(conj λᵉ) conj(Z) Ŵᵀ (m × s; Y = W̃ X̃, X̃
            // Hermitian), in fixed row blocks (faer gemm, sequential inside a block: the same
            // sums for any thread count).
            for k in 0..s {
                for a in 0..m {
                    self.wh[k * m + a] = bs.w[k * m + a] * pw[a];
                }
            }
            let wt = MatRef::from_row_major_slice(&self.wh, s, m).transpose();
            self.yt
                .par_chunks_mut(BLOCK * s)
                .zip(z.par_chunks(BLOCK * m))
                .enumerate()
                .for_each(|(blk, (yb, zb))| {
                    let rows = zb.len() / m;
                    let zm = MatRef::from_row_major_slice(zb, rows, m);
                    let ym = MatMut::from_row_major_slice_mut(yb, rows, s);
                    matmul(
                        ym,
                        Accum::Replace,
                        zm.conjugate(),
                        wt,
                        c64::new(1.0, 0.0),
                        Par::Seq,
                    );
                    for (ii, yrow) in yb.chunks_mut(s).enumerate() {
                        let c = pw[blk * BLOCK + ii].conj();
                        for v in yrow {
                            *v *= c;
                        }
                    }
                });
            self.yt_valid = true;
        }
        if active {
            let pw = &self.pw;
            // Ũ G (m × s).
            for i in 0..m {
                for kk in 0..s {
                    let mut acc = c64::new(0.0, 0.0);
                    for l in 0..r {
                        let gv = g[l * s + kk];
                        if gv != 0.0 {
                            acc += bs.u[i * (r + 1) + l] * gv;
                        }
                    }
                    self.ug[i * s + kk] = acc;
                }
            }
            // T = Y W̃ᴴ (s × s).
            for k in 0..s {
                for l in 0..s {
                    let w = &bs.w[l * m..(l + 1) * m];
                    let mut acc = c64::new(0.0, 0.0);
                    for j in 0..m {
                        acc += self.yt[j * s + k] * w[j].conj();
                    }
                    self.t[k * s + l] = acc;
                }
            }
            // Rᵀ_jk = Y_kj conj(λ_j) + ½ Σ_l T_kl conj(Ug_jl); then the factors of
            // Ũ R + Rᴴ Ũᴴ + q c̃ c̃ᴴ = F_L F_Rᵀ with rows F_L,i = [Ug_i, conj(Rᵀ_i), q c̃_i] and
            // F_R,j = [Rᵀ_j, conj(Ug_j), conj(c̃_j)], brought into the frame of step e + 1:
            // row j of F_L divided by λ_j^{e+1}, of F_R by its conjugate.
            for j in 0..m {
                for k in 0..s {
                    let mut acc = self.yt[j * s + k] * lam[j].conj();
                    for l in 0..s {
                        acc += self.t[k * s + l] * self.ug[j * s + l].conj() * 0.5;
                    }
                    self.rt[j * s + k] = acc;
                }
                let inv = if reference {
                    c64::new(1.0, 0.0)
                } else {
                    c64::new(1.0, 0.0) / (pw[j] * lam[j])
                };
                let inv_c = inv.conj();
                let (fl, fr) = (
                    &mut self.fl[j * kk2..(j + 1) * kk2],
                    &mut self.fr[j * kk2..(j + 1) * kk2],
                );
                for k in 0..s {
                    let (ugv, rtv) = (self.ug[j * s + k], self.rt[j * s + k]);
                    fl[k] = ugv * inv;
                    fl[s + k] = rtv.conj() * inv;
                    fr[k] = rtv * inv_c;
                    fr[s + k] = ugv.conj() * inv_c;
                }
                fl[2 * s] = noise[j] * q * inv;
                fr[2 * s] = noise[j].conj() * inv_c;
            }
        } else {
            let pw = &self.pw;
            for j in 0..m {
                let inv = if reference {
                    c64::new(1.0, 0.0)
                } else {
                    c64::new(1.0, 0.0) / (pw[j] * lam[j])
                };
                let (fl, fr) = (
                    &mut self.fl[j * kk2..(j + 1) * kk2],
                    &mut self.fr[j * kk2..(j + 1) * kk2],
                );
                fl.fill(c64::new(0.0, 0.0));
                fr.fill(c64::new(0.0, 0.0));
                fl[2 * s] = noise[j] * q * inv;
                fr[2 * s] = noise[j].conj() * inv.conj();
            }
        }
        // Z += F_L F_Rᵀ, in fixed row blocks; each block's rows then give their rows of the next
        // step's reads, Yᵀ = diag(conj λᵉ⁺¹) conj(Z) (W̃ Λᵉ⁺¹)ᵀ, while they are in cache.
        if reference {
            self.z.par_chunks_mut(m).enumerate().for_each(|(i, row)| {
                let li = lam[i];
                for (v, lj) in row.iter_mut().zip(lam) {
                    *v = li * *v * lj.conj();
                }
            });
        } else {
            for (p, l) in self.pw.iter_mut().zip(lam) {
                *p *= l;
            }
        }
        let pw = &self.pw;
        for k in 0..s {
            for a in 0..m {
                self.wh[k * m + a] = bs.w[k * m + a] * pw[a];
            }
        }
        let wt = MatRef::from_row_major_slice(&self.wh, s, m).transpose();
        let frt = MatRef::from_row_major_slice(&self.fr, m, kk2).transpose();
        let fl = &self.fl;
        self.z
            .par_chunks_mut(BLOCK * m)
            .zip(self.yt.par_chunks_mut(BLOCK * s))
            .enumerate()
            .for_each(|(blk, (out, yb))| {
                let i0 = blk * BLOCK;
                let rows = out.len() / m;
                let flb = MatRef::from_row_major_slice(&fl[i0 * kk2..(i0 + rows) * kk2], rows, kk2);
                matmul(
                    MatMut::from_row_major_slice_mut(out, rows, m),
                    Accum::Add,
                    flb,
                    frt,
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                matmul(
                    MatMut::from_row_major_slice_mut(yb, rows, s),
                    Accum::Replace,
                    MatRef::from_row_major_slice(out, rows, m).conjugate(),
                    wt,
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                for (ii, yrow) in yb.chunks_mut(s).enumerate() {
                    let c = pw[i0 + ii].conj();
                    for v in yrow {
                        *v *= c;
                    }
                }
            });
        self.yt_valid = !reference;
        if reference {
            self.steps += 1;
            return;
        }
        self.since_anchor += 1;
        self.steps += 1;
        if self.since_anchor >= self.anchor_every {
            self.anchor();
        }
    }

    /// `Φ F` for the columns of `f` (row-major `m × m` in the eigenbasis): the noise-free map.
    pub fn map_columns(&mut self, f: &mut [c64], g: &[f64]) {
        let map = self.map;
        let bs = &map.basis;
        let (m, r, s) = (map.m, map.writes.len(), map.reads.len());
        // Reads of every column: Y = W̃ F (s × m), in fixed column blocks.
        let w = MatRef::from_row_major_slice(&bs.w, s, m);
        {
            let fr = MatRef::from_row_major_slice(&*f, m, m);
            let y = &mut self.yf;
            let mut ym = MatMut::from_row_major_slice_mut(y, s, m);
            let mut j0 = 0;
            while j0 < m {
                let cols = BLOCK.min(m - j0);
                matmul(
                    ym.as_mut().subcols_mut(j0, cols),
                    Accum::Replace,
                    w,
                    fr.subcols(j0, cols),
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
                j0 += cols;
            }
        }
        let ug = &mut self.ug;
        for i in 0..m {
            for kk in 0..s {
                let mut acc = c64::new(0.0, 0.0);
                for l in 0..r {
                    acc += bs.u[i * (r + 1) + l] * g[l * s + kk];
                }
                ug[i * s + kk] = acc;
            }
        }
        // F ← Λ F + (Ũ G) Y, in fixed row blocks.
        let (y, ug) = (&self.yf, &*ug);
        let ym = MatRef::from_row_major_slice(y, s, m);
        f.par_chunks_mut(BLOCK * m)
            .enumerate()
            .for_each(|(blk, fb)| {
                let i0 = blk * BLOCK;
                let rows = fb.len() / m;
                for (ii, row) in fb.chunks_mut(m).enumerate() {
                    let li = bs.lambda[i0 + ii];
                    for v in row.iter_mut() {
                        *v *= li;
                    }
                }
                matmul(
                    MatMut::from_row_major_slice_mut(fb, rows, m),
                    Accum::Add,
                    MatRef::from_row_major_slice(&ug[i0 * s..(i0 + rows) * s], rows, s),
                    ym,
                    c64::new(1.0, 0.0),
                    Par::Seq,
                );
            });
    }

    /// The variance `hᵀ P h` of a real output map `h` (entries `(state, coefficient)`).
    pub fn variance(&self, h: &[(usize, f64)], g: &mut [c64]) -> f64 {
        self.map.basis.project_output(h, g);
        // gᴴ X̃ g = (Λᵉᴴ g)ᴴ Z (Λᵉᴴ g).
        for (gv, p) in g.iter_mut().zip(&self.pw) {
            *gv *= p.conj();
        }
        self.map.basis.quadratic(&self.z, g).max(0.0)
    }

    /// Marks the start of the run as past: every later step injects the noise through `c` alone
    /// (for a recursion that starts in the middle of a run).
    pub fn skip_start(&mut self) {
        self.steps = self.steps.max(1);
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }
}
