//! Covariance of a linear time-varying system with a low-rank time variation (docs/model.md §19):
//! `δẋ = (A₀ + B_R G(t) S) δx + b w(t)`, `E[w(t) w(t')] = 2π S₀ δ(t − t')`, so
//! `Ṗ = A P + P Aᵀ + 2π S₀ b bᵀ`.
//!
//! `A₀` is constant; the time variation enters through `r` columns `B_R` (the DOFs that feel a
//! nonlinear force) and reads `s` state entries `S` (the DOFs those forces depend on), with a small
//! `r × s` matrix `G(t)`. In the eigenbasis of `A₀ = V Λ V⁻¹` the covariance `X = V⁻¹ P V⁻ᴴ`
//! obeys `Ẋ = L∘X + N(t, X) + Q̃` with `(L∘X)_ij = (λ_i + λ̄_j) X_ij`, `N = F̃ X + X F̃ᴴ`,
//! `F̃ = (V⁻¹B_R) G(t) (S V)` and `Q̃ = 2π S₀ b̃ b̃ᴴ`, `b̃ = V⁻¹ b`. The constant part is
//! integrated exactly (elementwise exponentials); the low-rank part with the second-order
//! exponential Runge–Kutta scheme ETD2RK of Cox & Matthews (2002):
//!
//! `a = e^{Lh}∘X_n + h φ₁(Lh)∘(N(t_n, X_n) + Q̃)`,
//! `X_{n+1} = a + h φ₂(Lh)∘(N(t_{n+1}, a) − N(t_n, X_n))`,
//!
//! with `φ₁(z) = (e^z − 1)/z`, `φ₂(z) = (e^z − 1 − z)/z²`. For a time-invariant system (`G ≡ 0`)
//! the step is the exact solution of the Lyapunov differential equation for any `h`; otherwise it
//! converges as `h²`, and stiff modes (`|λ| h ≫ 1`) relax to their quasi-static balance instead
//! of limiting the step. Each step costs `O(r m²)` for `m` states.

use faer::c64;
use faer::{Mat, MatRef};
use rayon::prelude::*;

/// The system: constant part, noise input and the pattern of the time-varying part.
#[derive(Debug, Clone)]
pub struct LowRankSystem {
    /// `A₀`, `m × m`.
    pub a0: Mat<f64>,
    /// Noise input `b` (length `m`).
    pub b: Vec<f64>,
    /// `B_R`: the `r` input columns of the time-varying part, `m × r`.
    pub inputs: Mat<f64>,
    /// `S`: the `s` state entries the time-varying part reads.
    pub reads: Vec<usize>,
}

/// Why the eigenbasis cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LtvError {
    /// The eigensolver failed.
    #[error("the eigendecomposition of the linearised system matrix did not converge")]
    NoConvergence,
    /// The eigenvectors are (nearly) dependent.
    #[error(
        "the linearised system matrix is (nearly) defective: the condition number of its \
         eigenvectors is {0:.3e}"
    )]
    Defective(f64),
    /// An eigenvalue with non-negative real part: no stationary covariance.
    #[error(
        "the linearisation at the final operating point is not asymptotically stable \
         (eigenvalue {re:.4e} {im:+.4e} i): it has no stationary covariance"
    )]
    Unstable {
        /// Real part.
        re: f64,
        /// Imaginary part.
        im: f64,
    },
}

/// `A₀` in its eigenbasis, with the projected input and read patterns.
#[derive(Debug, Clone)]
pub struct EigenBasis {
    /// States `m`.
    pub m: usize,
    /// Eigenvalues `λ_i`.
    pub lambda: Vec<c64>,
    /// Eigenvectors `V` (columns), row-major `m × m`.
    pub v: Vec<c64>,
    /// `b̃ = V⁻¹ b`.
    pub b: Vec<c64>,
    /// `Ũ = V⁻¹ B_R`, row-major `m × r`.
    pub u: Vec<c64>,
    /// `W̃ = S V`, row-major `s × m`.
    pub w: Vec<c64>,
    /// `r`.
    pub r: usize,
    /// `s`.
    pub s: usize,
    /// Condition number estimate `‖V‖_F ‖V⁻¹‖_F / m` of the eigenvectors.
    pub condition: f64,
    /// The decoupled components of `A₀` (state indices; mode `j` belongs to the component of
    /// state `j`, each component diagonalised on its own states).
    pub blocks: Vec<Vec<usize>>,
}

/// Largest accepted eigenvector condition number.
pub const MAX_CONDITION: f64 = 1e10;

impl EigenBasis {
    /// Diagonalises `A₀` (faer's real nonsymmetric eigensolver) and projects `b`, `B_R`, `S`.
    ///
    /// `A₀` is first split into the connected components of its sparsity graph (in the drill
    /// string: the coupled axial–torsional–motor system and the two bending planes, which have the
    /// same eigenvalues): each is diagonalised on its own, so repeated eigenvalues of decoupled
    /// parts do not make the eigenvectors dependent.
    pub fn new(sys: &LowRankSystem) -> Result<Self, LtvError> {
        let m = sys.a0.nrows();
        let blocks = components(&sys.a0);
        let mut v = Mat::<c64>::zeros(m, m);
        let mut v_inv = Mat::<c64>::zeros(m, m);
        let mut lambda = vec![c64::new(0.0, 0.0); m];
        let mut condition: f64 = 1.0;
        for block in &blocks {
            let k = block.len();
            let sub = Mat::<f64>::from_fn(k, k, |i, j| sys.a0[(block[i], block[j])]);
            let eig = sub.eigen().map_err(|_| LtvError::NoConvergence)?;
            let vm = eig.U();
            let mut vb = Mat::<c64>::zeros(k, k);
            for j in 0..k {
                let norm = (0..k).map(|i| vm[(i, j)].norm_sqr()).sum::<f64>().sqrt();
                lambda[block[j]] = eig.S()[j];
                for i in 0..k {
                    vb[(i, j)] = vm[(i, j)] / norm;
                }
            }
            let finite = |z: c64| z.re.is_finite() && z.im.is_finite();
            if (0..k * k).any(|q| !finite(vb[(q / k, q % k)])) || !finite(lambda[block[0]]) {
                return Err(LtvError::NoConvergence);
            }
            let mut inv = Mat::<c64>::identity(k, k);
            use faer::linalg::solvers::Solve;
            vb.as_ref().partial_piv_lu().solve_in_place(inv.as_mut());
            let inv_norm = (0..k * k)
                .map(|q| inv[(q / k, q % k)].norm_sqr())
                .sum::<f64>()
                .sqrt();
            // ‖V‖_F ‖V⁻¹‖_F / k with unit columns: 1 for an orthonormal basis.
            condition = condition.max(inv_norm * (k as f64).sqrt() / k as f64);
            for i in 0..k {
                for j in 0..k {
                    v[(block[i], block[j])] = vb[(i, j)];
                    v_inv[(block[i], block[j])] = inv[(i, j)];
                }
            }
        }
        if !(condition.is_finite() && condition < MAX_CONDITION) {
            return Err(LtvError::Defective(condition));
        }
        let r = sys.inputs.ncols();
        let s = sys.reads.len();
        let mut rhs = Mat::<c64>::zeros(m, 1 + r);
        for i in 0..m {
            rhs[(i, 0)] = c64::new(sys.b[i], 0.0);
            for k in 0..r {
                rhs[(i, 1 + k)] = c64::new(sys.inputs[(i, k)], 0.0);
            }
        }
        let proj = &v_inv * &rhs;
        let rhs = Mat::<c64>::from_fn(m, 1 + r, |i, j| {
            // Shifted so that column m is b and m + 1 + k the inputs, as below.
            proj[(i, j)]
        });
        let m_off = 0usize;
        let mut vv = vec![c64::new(0.0, 0.0); m * m];
        for i in 0..m {
            for j in 0..m {
                vv[i * m + j] = v[(i, j)];
            }
        }
        let b = (0..m).map(|i| rhs[(i, m_off)]).collect();
        let mut u = vec![c64::new(0.0, 0.0); m * r];
        for i in 0..m {
            for k in 0..r {
                u[i * r + k] = rhs[(i, m_off + 1 + k)];
            }
        }
        let mut w = vec![c64::new(0.0, 0.0); s * m];
        for (k, &idx) in sys.reads.iter().enumerate() {
            w[k * m..(k + 1) * m].copy_from_slice(&vv[idx * m..(idx + 1) * m]);
        }
        Ok(Self {
            m,
            lambda,
            v: vv,
            b,
            u,
            w,
            r,
            s,
            condition,
            blocks,
        })
    }

    /// `g = Vᴴ h` for a sparse real output map `h` (entries `(state, coefficient)`): the output's
    /// variance is `gᴴ X g`.
    pub fn project_output(&self, h: &[(usize, f64)], g: &mut [c64]) {
        let m = self.m;
        g.fill(c64::new(0.0, 0.0));
        for &(idx, coef) in h {
            let row = &self.v[idx * m..(idx + 1) * m];
            for (gj, vj) in g.iter_mut().zip(row) {
                *gj += vj.conj() * coef;
            }
        }
    }

    /// `gᴴ X g` (real up to rounding) for Hermitian `X`. Summed in row order on one thread: a
    /// parallel sum's order (and so its last bits) would depend on the thread scheduling.
    pub fn quadratic(&self, x: &[c64], g: &[c64]) -> f64 {
        let m = self.m;
        x.chunks(m)
            .zip(g.iter())
            .map(|(row, gi)| {
                let mut s = c64::new(0.0, 0.0);
                for (xij, gj) in row.iter().zip(g) {
                    s += xij * gj;
                }
                (gi.conj() * s).re
            })
            .sum()
    }

    /// The physical covariance `P = V X Vᴴ` (dense `m × m`, for tests and the stationary report).
    pub fn physical(&self, x: &[c64]) -> Mat<f64> {
        let m = self.m;
        let v = MatRef::from_row_major_slice(&self.v, m, m);
        let xm = MatRef::from_row_major_slice(x, m, m);
        let p = v * xm * v.adjoint();
        Mat::from_fn(m, m, |i, j| p[(i, j)].re)
    }

    /// The stationary covariance of the time-invariant system `A₀` (Lyapunov equation
    /// `A₀ P + P A₀ᵀ + 2π S₀ b bᵀ = 0`): `X_ij = −Q̃_ij / (λ_i + λ̄_j)`.
    pub fn stationary(&self, s0: f64) -> Result<Vec<c64>, LtvError> {
        if let Some(l) = self.lambda.iter().find(|l| !(l.re < 0.0)) {
            return Err(LtvError::Unstable { re: l.re, im: l.im });
        }
        let m = self.m;
        let q = 2.0 * std::f64::consts::PI * s0;
        let mut x = vec![c64::new(0.0, 0.0); m * m];
        for i in 0..m {
            for j in 0..m {
                let l = self.lambda[i] + self.lambda[j].conj();
                x[i * m + j] = -(self.b[i] * self.b[j].conj() * q) / l;
            }
        }
        Ok(x)
    }
}

/// The connected components of the sparsity graph of `a` (states coupled by a nonzero entry in
/// either direction), each sorted, in order of their smallest state.
pub fn components(a: &Mat<f64>) -> Vec<Vec<usize>> {
    let m = a.nrows();
    let mut parent: Vec<usize> = (0..m).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for i in 0..m {
        for j in 0..m {
            if i != j && a[(i, j)] != 0.0 {
                let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
                if ri != rj {
                    parent[ri.max(rj)] = ri.min(rj);
                }
            }
        }
    }
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut index = vec![usize::MAX; m];
    for i in 0..m {
        let root = find(&mut parent, i);
        if index[root] == usize::MAX {
            index[root] = out.len();
            out.push(Vec::new());
        }
        out[index[root]].push(i);
    }
    out
}

/// `φ₁(z) = (e^z − 1)/z` and `φ₂(z) = (e^z − 1 − z)/z²`, by their Taylor series near 0.
pub fn phi12(z: c64) -> (c64, c64) {
    if z.norm() < 0.5 {
        // Σ z^k/(k+1)! and Σ z^k/(k+2)!: 20 terms leave < 0.5^20/20! relative.
        let (mut p1, mut p2) = (c64::new(0.0, 0.0), c64::new(0.0, 0.0));
        let mut term = c64::new(1.0, 0.0); // z^k / k!
        for k in 0..20 {
            p1 += term / (k + 1) as f64;
            p2 += term / ((k + 1) * (k + 2)) as f64;
            term = term * z / (k + 1) as f64;
        }
        (p1, p2)
    } else {
        let e = z.exp();
        let one = c64::new(1.0, 0.0);
        ((e - one) / z, (e - one - z) / (z * z))
    }
}

/// The ETD2RK propagator of the covariance for a fixed step `h`.
pub struct Propagator<'a> {
    basis: &'a EigenBasis,
    h: f64,
    s0: f64,
    /// `e^{λh}`, `h φ₁(λh)`, `h φ₂(λh)` per eigenvalue (for vectors).
    ev: Vec<c64>,
    p1v: Vec<c64>,
    p2v: Vec<c64>,
    /// `e^{ℓh}`, `h φ₁(ℓh)`, `h φ₂(ℓh)` per element, row-major.
    e: Vec<c64>,
    p1: Vec<c64>,
    p2: Vec<c64>,
    /// `Q̃` (row-major).
    q: Vec<c64>,
    /// Workspace: `N_n`, stage value, `(H X)ᵀ` (`m × r`), `H` (`r × m`).
    n0: Vec<c64>,
    stage: Vec<c64>,
    hx: Vec<c64>,
    hmat: Vec<c64>,
}

impl<'a> Propagator<'a> {
    /// For step `h` and noise intensity `s0`.
    pub fn new(basis: &'a EigenBasis, h: f64, s0: f64) -> Self {
        let m = basis.m;
        let mut e = vec![c64::new(0.0, 0.0); m * m];
        let mut p1 = e.clone();
        let mut p2 = e.clone();
        let mut q = e.clone();
        let qs = 2.0 * std::f64::consts::PI * s0;
        for i in 0..m {
            for j in 0..m {
                let z = (basis.lambda[i] + basis.lambda[j].conj()) * h;
                let (f1, f2) = phi12(z);
                e[i * m + j] = z.exp();
                p1[i * m + j] = f1 * h;
                p2[i * m + j] = f2 * h;
                q[i * m + j] = basis.b[i] * basis.b[j].conj() * qs;
            }
        }
        let mut ev = vec![c64::new(0.0, 0.0); m];
        let mut p1v = ev.clone();
        let mut p2v = ev.clone();
        for i in 0..m {
            let z = basis.lambda[i] * h;
            let (f1, f2) = phi12(z);
            ev[i] = z.exp();
            p1v[i] = f1 * h;
            p2v[i] = f2 * h;
        }
        Self {
            basis,
            h,
            s0,
            ev,
            p1v,
            p2v,
            e,
            p1,
            p2,
            q,
            n0: vec![c64::new(0.0, 0.0); m * m],
            stage: vec![c64::new(0.0, 0.0); m * m],
            hx: vec![c64::new(0.0, 0.0); basis.r * m],
            hmat: vec![c64::new(0.0, 0.0); basis.r * m],
        }
    }

    /// Step [s].
    pub fn step_size(&self) -> f64 {
        self.h
    }

    /// Noise intensity S₀.
    pub fn s0(&self) -> f64 {
        self.s0
    }

    /// `F̃ Y` for the columns of `y` (row-major `m × m`) into `out`.
    fn low_rank_vectors(
        basis: &EigenBasis,
        g: &[f64],
        y: &[c64],
        hmat: &mut [c64],
        out: &mut [c64],
    ) {
        let (m, r, s) = (basis.m, basis.r, basis.s);
        hmat.fill(c64::new(0.0, 0.0));
        for k in 0..r {
            for l in 0..s {
                let gkl = g[k * s + l];
                if gkl != 0.0 {
                    for j in 0..m {
                        hmat[k * m + j] += basis.w[l * m + j] * gkl;
                    }
                }
            }
        }
        // HY (r × m) into the first r rows' worth of a scratch, then Ũ (HY).
        let mut hy = vec![c64::new(0.0, 0.0); r * m];
        for i in 0..m {
            for k in 0..r {
                let hki = hmat[k * m + i];
                if hki != c64::new(0.0, 0.0) {
                    for j in 0..m {
                        hy[k * m + j] += hki * y[i * m + j];
                    }
                }
            }
        }
        for i in 0..m {
            for j in 0..m {
                let mut acc = c64::new(0.0, 0.0);
                for k in 0..r {
                    acc += basis.u[i * r + k] * hy[k * m + j];
                }
                out[i * m + j] = acc;
            }
        }
    }

    /// One ETD2RK step of the noise-free linear system `ẏ = (Λ + F̃(t)) y` for every column of
    /// `y` (row-major `m × m`), in place: for the monodromy matrix of the stationary variant.
    pub fn step_vectors(&mut self, y: &mut [c64], g0: &[f64], g1: &[f64]) {
        let basis = self.basis;
        let m = basis.m;
        Self::low_rank_vectors(basis, g0, y, &mut self.hmat, &mut self.n0);
        for i in 0..m {
            for j in 0..m {
                let k = i * m + j;
                self.stage[k] = self.ev[i] * y[k] + self.p1v[i] * self.n0[k];
            }
        }
        Self::low_rank_vectors(basis, g1, &self.stage, &mut self.hmat, y);
        for i in 0..m {
            for j in 0..m {
                let k = i * m + j;
                y[k] = self.stage[k] + self.p2v[i] * (y[k] - self.n0[k]);
            }
        }
    }

    /// `N(t, X) = F̃ X + X F̃ᴴ` into `out`, with `G` (row-major `r × s`) the time-varying block.
    /// Returns false (and leaves `out` zero) when `G` is zero.
    fn low_rank_term(
        basis: &EigenBasis,
        g: &[f64],
        x: &[c64],
        hmat: &mut [c64],
        hx: &mut [c64],
        out: &mut [c64],
    ) -> bool {
        let (m, r, s) = (basis.m, basis.r, basis.s);
        if g.iter().all(|&v| v == 0.0) {
            out.par_iter_mut().for_each(|z| *z = c64::new(0.0, 0.0));
            return false;
        }
        // H = G W̃ (r × m).
        hmat.fill(c64::new(0.0, 0.0));
        for k in 0..r {
            for l in 0..s {
                let gkl = g[k * s + l];
                if gkl != 0.0 {
                    let wrow = &basis.w[l * m..(l + 1) * m];
                    for (hj, wj) in hmat[k * m..(k + 1) * m].iter_mut().zip(wrow) {
                        *hj += wj * gkl;
                    }
                }
            }
        }
        // (HX)ᵀ (m × r): (HX)_kj = Σ_i H_ki X_ij = conj(Σ_i conj(H_ki) X_ji) (X Hermitian), a
        // dot product with row j of X, parallel over j.
        let hm: &[c64] = hmat;
        hx.par_chunks_mut(r)
            .zip(x.par_chunks(m))
            .for_each(|(out_j, row)| {
                for (k, o) in out_j.iter_mut().enumerate() {
                    let mut acc = c64::new(0.0, 0.0);
                    for (hi, xi) in hm[k * m..(k + 1) * m].iter().zip(row) {
                        acc += hi.conj() * xi;
                    }
                    *o = acc.conj();
                }
            });
        // N = T + Tᴴ with T = Ũ (HX): N_ij = Σ_k Ũ_ik (HX)_kj + conj(Ũ_jk (HX)_ki).
        let u = &basis.u;
        let hxt: &[c64] = hx;
        out.par_chunks_mut(m).enumerate().for_each(|(i, row)| {
            let (ui, hi) = (&u[i * r..(i + 1) * r], &hxt[i * r..(i + 1) * r]);
            for (j, nij) in row.iter_mut().enumerate() {
                let (uj, hj) = (&u[j * r..(j + 1) * r], &hxt[j * r..(j + 1) * r]);
                let mut a = c64::new(0.0, 0.0);
                let mut b = c64::new(0.0, 0.0);
                for k in 0..r {
                    a += ui[k] * hj[k];
                    b += uj[k] * hi[k];
                }
                *nij = a + b.conj();
            }
        });
        true
    }

    /// One step from `X_n` (in place) with the time-varying blocks `g0` at `t_n` and `g1` at
    /// `t_{n+1}` (row-major `r × s`).
    pub fn step(&mut self, x: &mut [c64], g0: &[f64], g1: &[f64]) {
        let basis = self.basis;
        let any0 = Self::low_rank_term(basis, g0, x, &mut self.hmat, &mut self.hx, &mut self.n0);
        // a = e∘X + p1∘(N0 + Q).
        {
            let (e, p1, q, n0) = (&self.e, &self.p1, &self.q, &self.n0);
            self.stage
                .par_iter_mut()
                .zip(x.par_iter())
                .enumerate()
                .for_each(|(k, (a, xk))| {
                    *a = e[k] * xk + p1[k] * (n0[k] + q[k]);
                });
        }
        let any1 = if g1.iter().any(|&v| v != 0.0) {
            // N1 into x (x is no longer needed).
            Self::low_rank_term(basis, g1, &self.stage, &mut self.hmat, &mut self.hx, x)
        } else {
            false
        };
        let p2 = &self.p2;
        let stage = &self.stage;
        let n0 = &self.n0;
        match (any0, any1) {
            (false, false) => x.copy_from_slice(stage),
            (_, true) => x
                .par_iter_mut()
                .enumerate()
                .for_each(|(k, xk)| *xk = stage[k] + p2[k] * (*xk - n0[k])),
            (true, false) => x
                .par_iter_mut()
                .enumerate()
                .for_each(|(k, xk)| *xk = stage[k] - p2[k] * n0[k]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_functions_are_continuous_across_the_series_switch() {
        for z in [
            c64::new(0.499, 0.0),
            c64::new(0.0, 0.499),
            c64::new(-0.3, 0.39),
        ] {
            let (a1, a2) = phi12(z);
            let e = z.exp();
            let one = c64::new(1.0, 0.0);
            let (b1, b2) = ((e - one) / z, (e - one - z) / (z * z));
            assert!((a1 - b1).norm() < 1e-14, "{a1} {b1}");
            assert!((a2 - b2).norm() < 1e-12, "{a2} {b2}");
        }
        let (p1, p2) = phi12(c64::new(0.0, 0.0));
        assert_eq!((p1.re, p2.re), (1.0, 0.5));
    }
}
