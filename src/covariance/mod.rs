//! Random response without sampling: the linearised covariance of docs/model.md §19.
//!
//! The equations of motion are linearised about the deterministic response `x̄(t)` (`S₀ = 0`) of
//! the case, state `x = (q, q̇, I)` (displacements, velocities, motor current):
//! `δẋ = A(t) δx + b w(t)` with
//!
//! `A = [0, I, 0; M⁻¹(J_q − K), M⁻¹(J_v − C), M⁻¹ K_m n e_top; 0, −(K_m n/L) e_topᵀ, −R_m/L]`,
//!
//! `J_q`, `J_v` the analytic Jacobians of the force laws at `x̄(t)` ([`jacobian`]), and
//! `b = [0; M⁻¹ e_φ; 0]` the bit-torque noise of §10. The covariance obeys
//! `Ṗ = A P + P Aᵀ + 2π S₀ b bᵀ`, `P(0) = 0`; a channel's σ is `√(hᵀ P h)`, `h` its linearised
//! output map (WOB and TOB through their gradients, the others a single state).
//!
//! How it is made cheap ([`ltv`]): the Jacobians are nonzero only on a few DOFs (the bit's `u`,
//! `θu`, `v`, `w`, and any node that touches the wall), so `A(t) = A₀ + B_R G(t) S` with `A₀`
//! constant (the linearisation averaged over the final revolution of the bit) and a low-rank time
//! variation. In the eigenbasis of `A₀` the constant part is integrated exactly and the low-rank
//! part by the exponential Runge–Kutta scheme ETD2RK: `O(r m²)` per step for `m` states and `r`
//! nonlinear DOFs, second order in the step, with no stability limit from the stiff modes (the
//! rock contact, the high, heavily Rayleigh-damped modes). No modes are truncated: the full state
//! is kept, so there is no modal truncation error to bound. The step is a whole number of the
//! deterministic run's steps that divides the output interval, at most [`DEFAULT_MAX_STEP`].
//!
//! `--stationary` ([`CovarianceRequest::stationary`]): the periodic steady state at the final
//! operating point, with the final revolution of `x̄` taken as periodic: the monodromy `Φ_T` of
//! that revolution and its noise covariance `Q_T` give the discrete Lyapunov equation
//! `P = Φ_T P Φ_Tᴴ + Q_T`, solved by Smith's doubling `P ← P + Φ P Φᴴ`, `Φ ← Φ²`; for a
//! time-invariant linearisation this is the Lyapunov equation `A P + P Aᵀ + 2π S₀ b bᵀ = 0`,
//! solved directly in the eigenbasis.
//!
//! **Status (issue 11, work in progress).** The core ([`ltv`]) is exact for time-invariant
//! systems and second order for time-varying ones (tests/covariance.rs); the Jacobians are
//! checked against central differences of [`Model::forces`]. For the paper case, however,
//! [`run_covariance`] is not yet usable: the σ of bit speed still changes by up to 30 % at single
//! output times between the steps 2e-3 s and 4e-4 s (the formation-surface coupling
//! `∂WOB/∂φ = −k_c s₀ cos φ` is treated explicitly against the stiff rock contact), the WOB/TOB σ
//! are dominated by cancellation (`k_c δx − k_c s₀ cos φ δφ`) and come out zero or inconsistent,
//! and the cost is about 2.5 ms per step for the 213 states (12 s per 10 s simulated). It is
//! therefore not wired to the command line.

pub mod jacobian;
pub mod ltv;

use crate::case::IntegratorKind;
use crate::model::Model;
use crate::monte_carlo::{MC_CHANNELS, McWindow, rows_in_window};
use crate::output::Window;
use crate::simulation::{RunError, RunRequest, check_request, initial_velocity};
use crate::solvers::stability::StabilityLimits;
use crate::solvers::{FixedStep, NoNoise, StaticState, StepView, solve_static};
use faer::{Mat, c64};
use jacobian::{ForceJacobian, bit_rock_gradient, force_jacobian};
use ltv::{EigenBasis, LowRankSystem, LtvError, Propagator};
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::time::Instant;

/// Largest covariance step by default [s] (1/100 of a revolution at 30 rad/s).
pub const DEFAULT_MAX_STEP: f64 = 2e-3;

/// A linear-covariance run.
#[derive(Debug, Clone, PartialEq)]
pub struct CovarianceRequest {
    /// The deterministic run (duration, step, integrator, output interval, windows).
    pub run: RunRequest,
    /// Noise intensity S₀ [(N·m)²·s].
    pub s0: f64,
    /// The periodic steady state at the final operating point instead of the transient.
    pub stationary: bool,
    /// Largest covariance step [s].
    pub max_step: f64,
}

/// Why a covariance run failed.
#[derive(Debug, thiserror::Error)]
pub enum CovarianceError {
    /// The request was refused (window, step) or the deterministic run could not start.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The deterministic response diverged.
    #[error("the deterministic response diverged: {0}")]
    Diverged(String),
    /// The linearisation cannot be propagated.
    #[error(transparent)]
    Linear(#[from] LtvError),
    /// The integrator is not a fixed-step one.
    #[error("{0}")]
    Integrator(String),
}

/// Where the linearisation is doubtful, over one window (docs/model.md §19: the Jacobian switches
/// where the deterministic response sticks, bounces or touches the wall).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WindowValidity {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Share of the window's steps with the deterministic bit speed below 0.1 ω_d.
    pub stick_fraction: f64,
    /// Share with WOB = 0 (the bit off the rock).
    pub bounce_fraction: f64,
    /// Share with some lateral node at or beyond the wall clearance.
    pub wall_contact_fraction: f64,
    /// Smallest `(φ̇̄ − 0.1 ω_d) / σ_φ̇` over the window's output times: how many standard
    /// deviations the random bit speed is from sticking.
    pub stick_margin_sigmas: Option<f64>,
    /// Smallest `WOB̄ / σ_WOB`: standard deviations from bouncing.
    pub bounce_margin_sigmas: Option<f64>,
    /// Smallest `(g_c − ρ̄_bit) / max(σ_y, σ_z)`: standard deviations of the bit from the wall.
    pub wall_margin_sigmas: Option<f64>,
    /// Whether the linearisation is to be trusted over the window: no switching of the
    /// deterministic response and every margin at least [`MARGIN_SIGMAS`].
    pub linear: bool,
}

/// The margin (in standard deviations) from a switching surface below which the linear σ is
/// flagged: a Gaussian response crosses 3σ 0.13 % of the time.
pub const MARGIN_SIGMAS: f64 = 3.0;

/// The `validity` object of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Validity {
    /// Per window.
    pub windows: Vec<WindowValidity>,
    /// Whether every window is linear.
    pub linear: bool,
    /// In plain words.
    pub note: String,
}

/// Everything a covariance run produces.
#[derive(Debug, Clone)]
pub struct CovarianceResult {
    /// The static state.
    pub static_state: StaticState,
    /// The deterministic integrator's stability limits.
    pub limits: StabilityLimits,
    /// Output times [s].
    pub times: Vec<f64>,
    /// Deterministic response per (row, channel) of [`MC_CHANNELS`] (the mean to first order).
    pub mean: Vec<f64>,
    /// Linear standard deviation per (row, channel).
    pub std: Vec<f64>,
    /// Window figures (standard errors 0).
    pub windows: Vec<McWindow>,
    /// Where the linearisation is doubtful.
    pub validity: Validity,
    /// States of the linearised system.
    pub states: usize,
    /// DOFs with a nonlinear force (the rank of the time variation).
    pub nonlinear_dofs: usize,
    /// Covariance step [s].
    pub step: f64,
    /// Condition number of the eigenvectors of `A₀`.
    pub condition: f64,
    /// Wall-clock time of the deterministic run [s].
    pub deterministic_time_s: f64,
    /// Wall-clock time of the covariance [s].
    pub covariance_time_s: f64,
}

/// The state-space pieces of the linearised drill string that do not depend on time.
#[derive(Debug, Clone)]
pub struct Linearisation {
    /// DOFs.
    pub n: usize,
    /// States `2n + 1`.
    pub m: usize,
    /// `A` without the force Jacobians.
    pub a_lin: Mat<f64>,
    /// `M⁻¹`.
    pub m_inv: Mat<f64>,
    /// Noise input `b`.
    pub b: Vec<f64>,
}

impl Linearisation {
    /// The linear part of `A` and `b` of `model` (docs/model.md §19).
    pub fn new(model: &Model) -> Result<Self, CovarianceError> {
        if model.top_drive.speed_control.is_some() {
            return Err(CovarianceError::Integrator(
                "the linear covariance linearises the DC motor of docs/model.md §9 only; the PI \
                 speed controller of §18 (`control = \"pi_speed\"`) is not supported"
                    .to_string(),
            ));
        }
        let n = model.n_dofs();
        let m = 2 * n + 1;
        let mass = model.matrices.mass.to_dense();
        let llt = mass
            .llt(faer::Side::Lower)
            .map_err(|_| RunError::Numerical("the mass matrix is not positive definite".into()))?;
        use faer::linalg::solvers::Solve;
        let m_inv = llt.solve(Mat::<f64>::identity(n, n));
        let k = model.matrices.stiffness.to_dense();
        let c = model.matrices.damping.to_dense();
        let mk = &m_inv * &k;
        let mc = &m_inv * &c;
        let mut a = Mat::<f64>::zeros(m, m);
        for i in 0..n {
            a[(i, n + i)] = 1.0;
            for j in 0..n {
                a[(n + i, j)] = -mk[(i, j)];
                a[(n + i, n + j)] = -mc[(i, j)];
            }
        }
        let td = &model.top_drive;
        let kn = td.torque_constant();
        if let Some(top) = model.dofs.top_theta {
            for i in 0..n {
                a[(n + i, 2 * n)] = m_inv[(i, top)] * kn;
            }
            a[(2 * n, n + top)] = -kn / td.inductance;
        }
        a[(2 * n, 2 * n)] = -td.resistance / td.inductance;
        let mut b = vec![0.0; m];
        for i in 0..n {
            b[n + i] = m_inv[(i, model.dofs.bit_theta)];
        }
        Ok(Self {
            n,
            m,
            a_lin: a,
            m_inv,
            b,
        })
    }

    /// The system `A₀ = A_lin + B_R Ḡ S` with `Ḡ` (row-major `r × 2r`) on the nonlinear DOFs
    /// `dofs`: rows `F_d`, reads `q_d` then `q̇_d`.
    pub fn system(&self, dofs: &[usize], g_mean: &[f64]) -> LowRankSystem {
        let (n, m, r) = (self.n, self.m, dofs.len());
        let mut inputs = Mat::<f64>::zeros(m, r);
        for (k, &d) in dofs.iter().enumerate() {
            for i in 0..n {
                inputs[(n + i, k)] = self.m_inv[(i, d)];
            }
        }
        let reads: Vec<usize> = dofs
            .iter()
            .copied()
            .chain(dofs.iter().map(|d| n + d))
            .collect();
        let mut a0 = self.a_lin.clone();
        for k in 0..r {
            for (l, &col) in reads.iter().enumerate() {
                let g = g_mean[k * 2 * r + l];
                if g != 0.0 {
                    for i in 0..m {
                        a0[(i, col)] += inputs[(i, k)] * g;
                    }
                }
            }
        }
        LowRankSystem {
            a0,
            b: self.b.clone(),
            inputs,
            reads,
        }
    }
}

/// The DOFs the force Jacobians read and write: the bit's `u` and `θu`, the `v`, `w`, `θu` of
/// every unbalanced stabilizer, and those of the lateral nodes in `touched`.
fn nonlinear_dofs(model: &Model, touched: &[usize]) -> Vec<usize> {
    let mut d = vec![model.dofs.bit_u, model.dofs.bit_theta];
    for s in &model.unbalances {
        d.extend([s.dofs.v, s.dofs.w, s.dofs.theta]);
    }
    for &k in touched {
        let l = model.lateral_nodes[k];
        d.extend([l.v, l.w, l.theta]);
    }
    let mut seen = std::collections::HashSet::new();
    d.retain(|x| seen.insert(*x));
    d
}

/// The DOFs whose values the Jacobians need: the bit's, the unbalanced stabilizers' and every
/// lateral node's.
fn watched_dofs(model: &Model) -> Vec<usize> {
    let mut d = nonlinear_dofs(model, &[]);
    for l in &model.lateral_nodes {
        d.extend([l.v, l.w, l.theta]);
    }
    let mut seen = std::collections::HashSet::new();
    d.retain(|x| seen.insert(*x));
    d
}

/// The covariance step: the largest multiple `j` of the run's step `dt` that divides the output
/// interval (`every` steps) with `j dt ≤ max_step` (at least one step).
pub fn covariance_stride(dt: f64, every: u64, max_step: f64) -> u64 {
    (1..=every)
        .rev()
        .find(|j| every.is_multiple_of(*j) && *j as f64 * dt <= max_step * (1.0 + 1e-9))
        .unwrap_or(1)
}

/// Per-window counters of the deterministic response's switching.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    steps: u64,
    stick: u64,
    bounce: u64,
    wall: u64,
}

/// Runs the linear covariance of `model` (docs/model.md §19).
pub fn run_covariance(
    model: &Model,
    req: &CovarianceRequest,
) -> Result<CovarianceResult, CovarianceError> {
    let run = &req.run;
    if run.integrator == IntegratorKind::Dopri45 {
        return Err(CovarianceError::Integrator(
            "the covariance follows a fixed-step deterministic run: use the paper or central \
             integrator"
                .into(),
        ));
    }
    let limits = check_request(model, run)?;
    let static_state = solve_static(model, model.schedule.initial())
        .map_err(|e| RunError::Numerical(e.to_string()))?;
    let lin = Linearisation::new(model)?;
    let n = lin.n;
    let q_dot0 = initial_velocity(model);
    let n_steps = run.n_steps();
    let every = run.output_every();
    let stride = covariance_stride(run.dt, every, req.max_step);
    let h = stride as f64 * run.dt;
    let watched = watched_dofs(model);
    let nw = watched.len();
    let n_sub = (n_steps / stride) as usize + 1;
    let rows = (n_steps / every) as usize + 1;
    // Recorded along the deterministic run: watched q and q̇ and the set point at each
    // covariance step, the channels at each output time, the switching counts per window.
    let mut rec_q = vec![0.0; n_sub * nw];
    let mut rec_v = vec![0.0; n_sub * nw];
    let mut rec_op = vec![0usize; n_sub];
    let mut mean = vec![0.0; rows * MC_CHANNELS.len()];
    let mut touched = vec![false; model.lateral_nodes.len()];
    let mut counts = vec![Counts::default(); run.windows.len()];
    let omega_end: Vec<f64> = run
        .windows
        .iter()
        .map(|w| model.schedule.at(w.t1).desired_speed)
        .collect();
    let d = model.dofs;
    let clearance = model.wall.clearance;
    let mut last_step = 0u64;
    let start = Instant::now();
    let mut observer = |v: &StepView<'_>| {
        let step = v.step;
        last_step = step;
        let mut wall = false;
        for (k, l) in model.lateral_nodes.iter().enumerate() {
            if v.q[l.v].hypot(v.q[l.w]) >= clearance {
                touched[k] = true;
                wall = true;
            }
        }
        for (i, w) in run.windows.iter().enumerate() {
            let eps = 1e-9 * run.dt;
            if v.time >= w.t0 - eps && v.time <= w.t1 + eps {
                let c = &mut counts[i];
                c.steps += 1;
                c.stick += u64::from(v.q_dot[d.bit_theta] < 0.1 * omega_end[i]);
                c.bounce += u64::from(v.forces.wob == 0.0);
                c.wall += u64::from(wall);
            }
        }
        if step.is_multiple_of(stride) {
            let k = (step / stride) as usize;
            for (j, &dof) in watched.iter().enumerate() {
                rec_q[k * nw + j] = v.q[dof];
                rec_v[k * nw + j] = v.q_dot[dof];
            }
            rec_op[k] = v.operating_point;
        }
        if step.is_multiple_of(every) {
            let r = (step / every) as usize;
            let (bv, bw) = d.bit_lateral.map_or((0.0, 0.0), |(a, b)| (v.q[a], v.q[b]));
            mean[r * 7..(r + 1) * 7].copy_from_slice(&[
                v.q_dot[d.bit_theta],
                d.top_theta.map_or(0.0, |t| v.q_dot[t]),
                v.q[d.bit_u],
                bv,
                bw,
                v.forces.wob,
                v.forces.tob,
            ]);
        }
        ControlFlow::Continue(())
    };
    let outcome = FixedStep::new(run.integrator, model, run.dt)
        .map_err(|e| RunError::Numerical(e.to_string()))?
        .run(
            model,
            &static_state.q0,
            &q_dot0,
            n_steps,
            &mut NoNoise,
            &mut observer,
        );
    if let Err(div) = outcome {
        return Err(CovarianceError::Diverged(div.to_string()));
    }
    debug_assert_eq!(last_step, n_steps);
    let deterministic_time_s = start.elapsed().as_secs_f64();
    let start = Instant::now();

    // The nonlinear DOFs and the Jacobian block G(t) at every covariance step.
    let touched_nodes: Vec<usize> = (0..touched.len()).filter(|&k| touched[k]).collect();
    let dofs = nonlinear_dofs(model, &touched_nodes);
    let r = dofs.len();
    let s = 2 * r;
    let mut pos = vec![usize::MAX; n];
    for (k, &dof) in dofs.iter().enumerate() {
        pos[dof] = k;
    }
    let mut gseq = vec![0.0; n_sub * r * s];
    let mut q = vec![0.0; n];
    let mut qd = vec![0.0; n];
    let mut jac = ForceJacobian::new();
    let ops = model.schedule.points();
    for k in 0..n_sub {
        for (j, &dof) in watched.iter().enumerate() {
            q[dof] = rec_q[k * nw + j];
            qd[dof] = rec_v[k * nw + j];
        }
        force_jacobian(model, &ops[rec_op[k]], &q, &qd, &mut jac);
        let g = &mut gseq[k * r * s..(k + 1) * r * s];
        for &(i, j, val) in &jac.dq {
            g[pos[i] * s + pos[j]] += val;
        }
        for &(i, j, val) in &jac.dv {
            g[pos[i] * s + r + pos[j]] += val;
        }
    }
    // Ḡ: the average over the final revolution at the final set point.
    let omega = ops[rec_op[n_sub - 1]].desired_speed.abs().max(1e-9);
    let per_rev = ((std::f64::consts::TAU / omega / h).round() as usize).clamp(1, n_sub);
    let mut g_mean = vec![0.0; r * s];
    for k in n_sub - per_rev..n_sub {
        for (a, b) in g_mean.iter_mut().zip(&gseq[k * r * s..(k + 1) * r * s]) {
            *a += b / per_rev as f64;
        }
    }
    // The unbalance (a rotating force on the lateral DOFs driven by the twist) has a zero mean
    // and couples the bending planes to the torsion one way only: it stays wholly in the time
    // variation, so that A₀ keeps the torsion and the two planes (which share their eigenvalues)
    // decoupled and diagonalisable apart.
    let mut is_lateral = vec![false; n];
    let mut is_twist = vec![false; n];
    for node in &model.mesh.nodes {
        for kind in [crate::fe::Dof::V, crate::fe::Dof::W] {
            if let Some(x) = node.dof(kind) {
                is_lateral[x] = true;
            }
        }
        if let Some(x) = node.dof(crate::fe::Dof::ThetaU) {
            is_twist[x] = true;
        }
    }
    for (a, &row) in dofs.iter().enumerate() {
        for (b, &col) in dofs.iter().enumerate() {
            if is_lateral[row] && is_twist[col] {
                g_mean[a * s + b] = 0.0;
                g_mean[a * s + r + b] = 0.0;
            }
        }
    }
    for k in 0..n_sub {
        for (a, b) in gseq[k * r * s..(k + 1) * r * s].iter_mut().zip(&g_mean) {
            *a -= b;
        }
    }
    let sys = lin.system(&dofs, &g_mean);
    let basis = EigenBasis::new(&sys)?;
    let m = basis.m;

    // Output maps at covariance step k, as (state, coefficient) lists per channel.
    let every_sub = (every / stride) as usize;
    let at = |k: usize, dof: usize| {
        let j = watched
            .iter()
            .position(|&w| w == dof)
            .expect("a watched DOF");
        (rec_q[k * nw + j], rec_v[k * nw + j])
    };
    let output_map = |k: usize, ch: usize, out: &mut Vec<(usize, f64)>| {
        out.clear();
        match ch {
            0 => out.push((n + d.bit_theta, 1.0)),
            1 => {
                if let Some(t) = d.top_theta {
                    out.push((n + t, 1.0));
                }
            }
            2 => out.push((d.bit_u, 1.0)),
            3 | 4 => {
                if let Some((a, b)) = d.bit_lateral {
                    out.push((if ch == 3 { a } else { b }, 1.0));
                }
            }
            _ => {
                let (x, xd) = at(k, d.bit_u);
                let (p, pd) = at(k, d.bit_theta);
                let g = bit_rock_gradient(model, &ops[rec_op[k]], x, xd, p, pd);
                let grad = if ch == 5 { g.dwob } else { g.dtob };
                for (idx, c) in [d.bit_u, n + d.bit_u, d.bit_theta, n + d.bit_theta]
                    .into_iter()
                    .zip(grad)
                {
                    if c != 0.0 {
                        out.push((idx, c));
                    }
                }
            }
        }
    };
    let mut hmap = Vec::with_capacity(4);
    let mut gvec = vec![c64::new(0.0, 0.0); m];
    let mut sigmas = |k: usize, x: &[c64], out: &mut [f64]| {
        for (ch, o) in out.iter_mut().enumerate() {
            output_map(k, ch, &mut hmap);
            basis.project_output(&hmap, &mut gvec);
            *o = basis.quadratic(x, &gvec).max(0.0).sqrt();
        }
    };
    let mut std = vec![0.0; rows * 7];
    let mut prop = Propagator::new(&basis, h, req.s0);
    let block = r * s;
    let gat = |k: usize| &gseq[k * block..(k + 1) * block];
    if req.stationary {
        // The final revolution, steps first ..= n_sub − 1, taken as periodic.
        let first = n_sub - 1 - per_rev.min(n_sub - 1);
        let len = n_sub - 1 - first;
        let mut x = stationary_periodic(&basis, &mut prop, &gseq, block, first, len)?;
        let mut per_phase = vec![0.0; (len + 1) * 7];
        for k in first..n_sub {
            let kk = k - first;
            sigmas(k, &x, &mut per_phase[kk * 7..kk * 7 + 7]);
            if k + 1 < n_sub {
                prop.step(&mut x, gat(k), gat(k + 1));
            }
        }
        for row in 0..rows {
            let k = row * every_sub;
            let kk = if k >= first {
                k - first
            } else {
                (k as i64 - first as i64).rem_euclid(len.max(1) as i64) as usize
            };
            std[row * 7..row * 7 + 7].copy_from_slice(&per_phase[kk * 7..kk * 7 + 7]);
        }
    } else {
        let mut x = vec![c64::new(0.0, 0.0); m * m];
        sigmas(0, &x, &mut std[0..7]);
        for k in 0..n_sub - 1 {
            prop.step(&mut x, gat(k), gat(k + 1));
            if (k + 1).is_multiple_of(every_sub) {
                let row = (k + 1) / every_sub;
                sigmas(k + 1, &x, &mut std[row * 7..row * 7 + 7]);
            }
        }
    }
    let covariance_time_s = start.elapsed().as_secs_f64();

    let times: Vec<f64> = (0..rows)
        .map(|row| (row as u64 * every) as f64 * run.dt)
        .collect();
    let windows: Vec<McWindow> = run
        .windows
        .iter()
        .map(|w| window_figures(&mean, &std, &times, w, run.dt))
        .collect();
    let validity = validity(model, run, &counts, &mean, &std, &times);
    Ok(CovarianceResult {
        static_state,
        limits,
        times,
        mean,
        std,
        windows,
        validity,
        states: m,
        nonlinear_dofs: r,
        step: h,
        condition: basis.condition,
        deterministic_time_s,
        covariance_time_s,
    })
}

/// The periodic steady state at the start of the revolution `first .. first + len` of the
/// covariance steps: monodromy `Φ_T` (by the same ETD2RK on the columns of the identity) and
/// `Q_T` (the covariance over the revolution from zero), then Smith's doubling on
/// `X = Φ X Φᴴ + Q`. Time-invariant systems (`G ≡ 0`) get the Lyapunov solution directly.
fn stationary_periodic(
    basis: &EigenBasis,
    prop: &mut Propagator<'_>,
    gseq: &[f64],
    block: usize,
    first: usize,
    len: usize,
) -> Result<Vec<c64>, CovarianceError> {
    let m = basis.m;
    let gat = |k: usize| &gseq[k * block..(k + 1) * block];
    let invariant = (first..=first + len).all(|k| gat(k).iter().all(|&v| v == 0.0));
    if invariant || len == 0 {
        return Ok(basis.stationary(prop.s0())?);
    }
    // Q_T: the covariance over the revolution from zero.
    let mut q = vec![c64::new(0.0, 0.0); m * m];
    for k in first..first + len {
        prop.step(&mut q, gat(k), gat(k + 1));
    }
    // Φ_T: the columns of the identity through the noise-free recursion.
    let mut phi = vec![c64::new(0.0, 0.0); m * m];
    for i in 0..m {
        phi[i * m + i] = c64::new(1.0, 0.0);
    }
    for k in first..first + len {
        prop.step_vectors(&mut phi, gat(k), gat(k + 1));
    }
    Ok(smith(&phi, &q, m)?)
}

/// The solution of the discrete Lyapunov equation `X = Φ X Φᴴ + Q` (row-major `m × m`) by
/// Smith's doubling `X ← X + Φ X Φᴴ`, `Φ ← Φ²` (`X₀ = Q`): after `j` iterations `X` holds the
/// first `2ʲ` terms of `Σ Φᵏ Q Φᵏᴴ`. Fails when `Φ` has a spectral radius ≥ 1.
pub fn smith(phi: &[c64], q: &[c64], m: usize) -> Result<Vec<c64>, LtvError> {
    let mut x = Mat::<c64>::from_fn(m, m, |i, j| q[i * m + j]);
    let mut f = Mat::<c64>::from_fn(m, m, |i, j| phi[i * m + j]);
    for _ in 0..64 {
        let add = &f * &x * f.adjoint();
        let add_norm = add.norm_l2();
        x += &add;
        if !add_norm.is_finite() {
            break;
        }
        if add_norm <= 1e-15 * x.norm_l2() {
            return Ok((0..m * m).map(|k| x[(k / m, k % m)]).collect());
        }
        f = &f * &f;
    }
    Err(LtvError::Unstable {
        re: f64::NAN,
        im: f64::NAN,
    })
}

/// Window figures of the covariance: time averages over the window's output times, as the Monte
/// Carlo's ([`crate::monte_carlo::window_figures`]), with standard errors 0.
pub fn window_figures(mean: &[f64], std: &[f64], times: &[f64], w: &Window, dt: f64) -> McWindow {
    let rows = rows_in_window(times, w, dt);
    let k = rows.len().max(1) as f64;
    let avg = |v: &[f64], ch: usize| rows.clone().map(|r| v[r * 7 + ch]).sum::<f64>() / k;
    McWindow {
        t0: w.t0,
        t1: w.t1,
        rows: rows.len(),
        mean_bit_speed: avg(mean, 0),
        std_bit_speed: avg(std, 0),
        std_top_speed: avg(std, 1),
        std_bit_axial_m: avg(std, 2),
        std_bit_y_m: avg(std, 3),
        std_bit_z_m: avg(std, 4),
        std_wob_n: avg(std, 5),
        std_tob_nm: avg(std, 6),
        se_mean_bit_speed: 0.0,
        se_std_bit_speed: 0.0,
        se_std_bit_axial_m: 0.0,
        se_std_bit_y_m: 0.0,
        se_std_bit_z_m: 0.0,
    }
}

fn validity(
    model: &Model,
    run: &RunRequest,
    counts: &[Counts],
    mean: &[f64],
    std: &[f64],
    times: &[f64],
) -> Validity {
    let mut out = Vec::new();
    for (w, c) in run.windows.iter().zip(counts) {
        let frac = |x: u64| x as f64 / c.steps.max(1) as f64;
        let omega = model.schedule.at(w.t1).desired_speed;
        let rows = rows_in_window(times, w, run.dt);
        let min_of = |f: &dyn Fn(usize) -> Option<f64>| {
            rows.clone()
                .filter_map(f)
                .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.min(b))))
        };
        let ratio = |num: f64, den: f64| (den > 0.0).then(|| num / den);
        let stick = min_of(&|r| ratio(mean[r * 7] - 0.1 * omega, std[r * 7]));
        let bounce = min_of(&|r| ratio(mean[r * 7 + 5], std[r * 7 + 5]));
        let wall = if model.dofs.bit_lateral.is_some() {
            min_of(&|r| {
                let rho = mean[r * 7 + 3].hypot(mean[r * 7 + 4]);
                ratio(
                    model.wall.clearance - rho,
                    std[r * 7 + 3].max(std[r * 7 + 4]),
                )
            })
        } else {
            None
        };
        let margin_ok = |m: Option<f64>| m.is_none_or(|m| m >= MARGIN_SIGMAS);
        let linear = c.stick == 0
            && c.bounce == 0
            && c.wall == 0
            && margin_ok(stick)
            && margin_ok(bounce)
            && margin_ok(wall);
        out.push(WindowValidity {
            t0: w.t0,
            t1: w.t1,
            stick_fraction: frac(c.stick),
            bounce_fraction: frac(c.bounce),
            wall_contact_fraction: frac(c.wall),
            stick_margin_sigmas: stick,
            bounce_margin_sigmas: bounce,
            wall_margin_sigmas: wall,
            linear,
        });
    }
    let linear = out.iter().all(|w| w.linear);
    let mut notes = Vec::new();
    for w in &out {
        let mut why = Vec::new();
        if w.stick_fraction > 0.0 {
            why.push(format!(
                "the deterministic bit speed is below 0.1 ω_d (sticks) {:.1} % of the time",
                100.0 * w.stick_fraction
            ));
        }
        if w.bounce_fraction > 0.0 {
            why.push(format!(
                "the bit leaves the rock (WOB = 0) {:.1} % of the time",
                100.0 * w.bounce_fraction
            ));
        }
        if w.wall_contact_fraction > 0.0 {
            why.push(format!(
                "the string touches the wall {:.1} % of the time",
                100.0 * w.wall_contact_fraction
            ));
        }
        for (name, m) in [
            ("sticking", w.stick_margin_sigmas),
            ("bouncing", w.bounce_margin_sigmas),
            ("the wall", w.wall_margin_sigmas),
        ] {
            if let Some(m) = m
                && m < MARGIN_SIGMAS
            {
                why.push(format!(
                    "the random response comes within {m:.2} σ of {name}"
                ));
            }
        }
        if !why.is_empty() {
            notes.push(format!(
                "window {}–{} s: {}; the force laws switch there, so the linear σ is doubtful \
                 (check it with drillsim mc)",
                w.t0,
                w.t1,
                why.join(", ")
            ));
        }
    }
    let note = if notes.is_empty() {
        format!(
            "the deterministic response neither sticks, bounces nor touches the wall in any window, \
             and the random response stays at least {MARGIN_SIGMAS} σ from each: the force laws \
             are smooth along it and the linear σ is to be trusted while the noise is small"
        )
    } else {
        notes.join("; ")
    };
    Validity {
        windows: out,
        linear,
        note,
    }
}
