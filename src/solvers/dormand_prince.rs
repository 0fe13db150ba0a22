//! The adaptive reference integrator (`dopri45`, docs/model.md §12.2): Dormand–Prince 5(4) with error
//! control on the first-order form of the equations, the motor current a state.
//!
//! The state is `y = (q, q̇, I)` with
//! `ẏ = (q̇, M⁻¹(F(q, q̇, I) − C q̇ − K q), (V_c − K_m n φ̇_top − R_m I)/L)` (docs/model.md §9), `I`
//! present only when the system has a motor. The method is the Dormand–Prince pair as in Hairer,
//! Nørsett & Wanner, *Solving ODEs I* (2nd ed.), §II.5 and their code `DOPRI5`:
//!
//! - the 7-stage tableau with FSAL (the last stage is `f` at the new point, reused as the first
//!   stage of the next step), the 5th-order solution propagated (local extrapolation);
//! - the error estimate `y₅ − y₄`, measured in the RMS norm
//!   `√(1/N Σ (errᵢ / (atol + rtol·max(|yᵢ|, |yᵢ,new|)))²)`;
//! - Hairer's PI step-size controller (β = 0.04, safety 0.9, growth at most ×10, decrease at most
//!   ×0.2 per step, no growth right after a rejection) and his initial-step heuristic;
//! - Hairer's 4th-order continuous extension (`CONTD5`) for the output at the sample times.
//!
//! Set-point changes (a new command voltage `V_c` or hook load) are discontinuities in time: they
//! take effect at the first sample time `t_k ≥ t_s` (as in the fixed-step integrators, which
//! switch at the first step with `t_i ≥ t_s`), and the integration stops exactly at that time
//! and restarts from there with the new set point, never stepping across it.
//!
//! Internally the DOFs are renumbered by reverse Cuthill–McKee, so the products with `K`, `C` and
//! the solve with `M` are short banded loops; every buffer is allocated before the step loop.
//! Reference runs are deterministic: there is no noise input.

use crate::forces::top_drive::TopDrive;
use crate::linalg::banded::NotPositiveDefinite;
use crate::linalg::{BandedCholesky, BandedMatrix, Ordering, PaddedVector, SolveWork};
use crate::model::ForceReport;
use crate::solvers::central_difference::{Divergence, Dynamics, Observer, StepView};

/// The Dormand–Prince 5(4) coefficients (Hairer, Nørsett & Wanner, Table II.5.2, and DOPRI5's
/// dense output `CONTD5`), public so the tests can check the order conditions.
pub mod tableau {
    pub const C2: f64 = 1.0 / 5.0;
    pub const C3: f64 = 3.0 / 10.0;
    pub const C4: f64 = 4.0 / 5.0;
    pub const C5: f64 = 8.0 / 9.0;
    pub const A21: f64 = 1.0 / 5.0;
    pub const A31: f64 = 3.0 / 40.0;
    pub const A32: f64 = 9.0 / 40.0;
    pub const A41: f64 = 44.0 / 45.0;
    pub const A42: f64 = -56.0 / 15.0;
    pub const A43: f64 = 32.0 / 9.0;
    pub const A51: f64 = 19372.0 / 6561.0;
    pub const A52: f64 = -25360.0 / 2187.0;
    pub const A53: f64 = 64448.0 / 6561.0;
    pub const A54: f64 = -212.0 / 729.0;
    pub const A61: f64 = 9017.0 / 3168.0;
    pub const A62: f64 = -355.0 / 33.0;
    pub const A63: f64 = 46732.0 / 5247.0;
    pub const A64: f64 = 49.0 / 176.0;
    pub const A65: f64 = -5103.0 / 18656.0;
    // 5th-order weights (= the 7th stage's row: FSAL; b₂ = b₇ = 0).
    pub const B1: f64 = 35.0 / 384.0;
    pub const B3: f64 = 500.0 / 1113.0;
    pub const B4: f64 = 125.0 / 192.0;
    pub const B5: f64 = -2187.0 / 6784.0;
    pub const B6: f64 = 11.0 / 84.0;
    // Error coefficients b − b̂ (b̂ the embedded 4th-order weights).
    pub const E1: f64 = 71.0 / 57600.0;
    pub const E3: f64 = -71.0 / 16695.0;
    pub const E4: f64 = 71.0 / 1920.0;
    pub const E5: f64 = -17253.0 / 339200.0;
    pub const E6: f64 = 22.0 / 525.0;
    pub const E7: f64 = -1.0 / 40.0;
    // Dense output (DOPRI5's CONTD5, order 4).
    pub const D1: f64 = -12715105075.0 / 11282082432.0;
    pub const D3: f64 = 87487479700.0 / 32700410799.0;
    pub const D4: f64 = -10690763975.0 / 1880347072.0;
    pub const D5: f64 = 701980252875.0 / 199316789632.0;
    pub const D6: f64 = -1453857185.0 / 822651844.0;
    pub const D7: f64 = 69997945.0 / 29380423.0;
}
use tableau::*;

// Step-size control (DOPRI5 defaults).
const SAFETY: f64 = 0.9;
const BETA: f64 = 0.04;
const EXPO1: f64 = 0.2 - BETA * 0.75;
/// Largest decrease: h_new ≥ 0.2 h.
const FAC_MIN_INV: f64 = 5.0;
/// Largest increase: h_new ≤ 10 h.
const FAC_MAX_INV: f64 = 0.1;
/// Relative step below which the integration is declared stuck.
const MIN_STEP_RELATIVE: f64 = 1e-14;

/// Error tolerances: component `i` of the local error is measured against
/// `atol + rtol·max(|yᵢ|, |yᵢ,new|)` (the same `atol` for displacements, velocities and current).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
}

impl Default for Tolerances {
    /// `rtol = 1e-6`, `atol = 1e-9`: on the paper's cases the bit speed then agrees with a run at
    /// 100× tighter tolerances to about 1e-8 of its range (tests/dopri_reference.rs).
    fn default() -> Self {
        Self {
            rtol: 1e-6,
            atol: 1e-9,
        }
    }
}

impl Tolerances {
    /// Checks `atol > 0` (states that stay exactly zero, such as an unexcited lateral DOF, need
    /// it) and `0 ≤ rtol`, both finite; a nonzero `rtol` below 1e-14 is beyond double precision.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.atol.is_finite() && self.atol > 0.0 && self.rtol.is_finite() && self.rtol >= 0.0)
        {
            return Err(format!(
                "tolerances must be finite with atol > 0 and rtol ≥ 0 (rtol = {}, atol = {})",
                self.rtol, self.atol
            ));
        }
        if self.rtol > 0.0 && self.rtol < 1e-14 {
            return Err(format!(
                "rtol = {:e} is below the resolution of double precision (use ≥ 1e-14)",
                self.rtol
            ));
        }
        Ok(())
    }
}

/// Counts and extremes of a run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdaptiveStats {
    /// Accepted steps.
    pub accepted: u64,
    /// Rejected step attempts.
    pub rejected: u64,
    /// Evaluations of the right-hand side `ẏ = f(y)` (6 per attempted step with FSAL, plus the
    /// initial-step heuristic and one per restart at a set-point change). The force evaluations
    /// at the sample times for the observer are not included.
    pub f_evals: u64,
    /// Smallest accepted step [s] (0 if none; the last step before a set-point change or the end
    /// is shortened to land on it).
    pub min_step: f64,
    /// Largest accepted step [s] (0 if none).
    pub max_step: f64,
    /// Whether the observer stopped the run early.
    pub stopped_early: bool,
}

/// How the step is chosen.
#[derive(Debug, Clone, Copy)]
enum Control {
    Adaptive(Tolerances),
    /// Constant step (shortened only to land on set-point changes and the end), no error control.
    Fixed(f64),
}

/// The right-hand side `f(y)` with its workspace, in the internal (banded) order.
struct Rhs {
    n: usize,
    ord: Ordering,
    m_factor: BandedCholesky,
    damping: BandedMatrix,
    stiffness: BandedMatrix,
    motor: Option<TopDrive>,
    /// Internal index of the DOF whose rate the motor feels.
    top_theta: Option<usize>,
    q_pad: PaddedVector,
    v_pad: PaddedVector,
    acc: PaddedVector,
    /// The workspace of `m_factor`'s solves.
    m_work: SolveWork,
    /// Natural-order `q`, `q̇`, `F` for the forces and the observer.
    q_nat: Vec<f64>,
    v_nat: Vec<f64>,
    f_nat: Vec<f64>,
}

impl Rhs {
    #[inline]
    fn current(&self, y: &[f64]) -> f64 {
        if self.motor.is_some() {
            y[2 * self.n]
        } else {
            0.0
        }
    }

    /// Evaluates the forces at `y` with set point `op`, leaving natural-order `q`, `q̇`, `F` in the
    /// workspace.
    #[inline]
    fn forces<S: Dynamics>(&mut self, system: &S, op: usize, y: &[f64]) -> ForceReport {
        let n = self.n;
        self.ord.scatter(&y[..n], &mut self.q_nat);
        self.ord.scatter(&y[n..2 * n], &mut self.v_nat);
        let current = self.current(y);
        system.forces(op, &self.q_nat, &self.v_nat, current, 0.0, &mut self.f_nat)
    }

    /// `dy = f(y)` with set point `op` and command voltage `voltage`.
    #[inline]
    fn eval<S: Dynamics>(
        &mut self,
        system: &S,
        op: usize,
        voltage: f64,
        y: &[f64],
        dy: &mut [f64],
    ) -> ForceReport {
        let n = self.n;
        let report = self.forces(system, op, y);
        let (q, v) = (&y[..n], &y[n..2 * n]);
        self.q_pad.inner_mut().copy_from_slice(q);
        self.v_pad.inner_mut().copy_from_slice(v);
        {
            let a = self.acc.inner_mut();
            self.ord.gather(&self.f_nat, a);
            self.damping.mul_add_padded(-1.0, self.v_pad.padded(), a);
            self.stiffness.mul_add_padded(-1.0, self.q_pad.padded(), a);
        }
        self.m_factor
            .solve_padded_with(&mut self.acc, &mut self.m_work);
        dy[..n].copy_from_slice(v);
        dy[n..2 * n].copy_from_slice(self.acc.inner());
        if let Some(td) = &self.motor {
            let top_speed = self.top_theta.map_or(0.0, |k| v[k]);
            dy[2 * n] = td.state_rate(voltage, top_speed, y[2 * n]);
        }
        report
    }

    /// Name of state component `i` (internal order).
    fn describe(&self, system: &impl Dynamics, i: usize) -> String {
        let n = self.n;
        if i < n {
            system.describe_dof(self.ord.old(i))
        } else if i < 2 * n {
            format!("the rate of {}", system.describe_dof(self.ord.old(i - n)))
        } else {
            "the motor current".to_string()
        }
    }
}

/// Stage vectors and dense-output coefficients.
struct Work {
    y: Vec<f64>,
    y_new: Vec<f64>,
    y_stage: Vec<f64>,
    /// `k[0..7]`: the stage derivatives; `k[0]` is `f` at `y` (FSAL).
    k: [Vec<f64>; 7],
    /// Dense output `r₂..r₅` of CONTD5 (`r₁ = y`).
    dense: [Vec<f64>; 4],
    /// State at a sample time.
    y_sample: Vec<f64>,
}

/// Dormand–Prince 5(4) with error control, factored for one system.
pub struct Dopri45 {
    rhs: Rhs,
    work: Work,
    max_step: f64,
}

impl std::fmt::Debug for Dopri45 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dopri45")
            .field("dofs", &self.rhs.n)
            .field("states", &self.dim())
            .field("bandwidth", &self.rhs.stiffness.bandwidth())
            .field("max_step", &self.max_step)
            .finish()
    }
}

impl Dopri45 {
    /// Factors `M` (renumbered to a band) and allocates the workspace for `system`.
    pub fn new(system: &impl Dynamics) -> Result<Self, NotPositiveDefinite> {
        let (m, k, c) = (system.mass(), system.stiffness(), system.damping());
        let n = m.n();
        let ord = Ordering::reverse_cuthill_mckee(&[m, k, c]);
        let b = ord.bandwidth(m).max(ord.bandwidth(k)).max(ord.bandwidth(c));
        let m_factor = BandedCholesky::new(m, &ord, b)?;
        let m_work = m_factor.solve_work();
        let motor = system.motor();
        let inv = ord.old_to_new();
        let top_theta = motor.and_then(|(_, d)| d).map(|d| inv[d]);
        let dim = 2 * n + usize::from(motor.is_some());
        let z = || vec![0.0; dim];
        Ok(Self {
            rhs: Rhs {
                n,
                m_factor,
                damping: BandedMatrix::new(c, &ord, b),
                stiffness: BandedMatrix::new(k, &ord, b),
                motor: motor.map(|(td, _)| td),
                top_theta,
                q_pad: PaddedVector::zeros(n, b),
                v_pad: PaddedVector::zeros(n, b),
                acc: PaddedVector::zeros(n, b),
                m_work,
                q_nat: vec![0.0; n],
                v_nat: vec![0.0; n],
                f_nat: vec![0.0; n],
                ord,
            },
            work: Work {
                y: z(),
                y_new: z(),
                y_stage: z(),
                k: std::array::from_fn(|_| z()),
                dense: std::array::from_fn(|_| z()),
                y_sample: z(),
            },
            max_step: f64::INFINITY,
        })
    }

    /// Limits every step to `h_max` seconds (default: no limit).
    pub fn with_max_step(mut self, h_max: f64) -> Self {
        assert!(h_max > 0.0, "the maximum step must be positive");
        self.max_step = h_max;
        self
    }

    /// The step limit [s].
    pub fn max_step(&self) -> f64 {
        self.max_step
    }

    /// Number of states: `2n`, plus the motor current if the system has a motor.
    pub fn dim(&self) -> usize {
        self.work.y.len()
    }

    /// Integrates from `t = 0` to `n_samples · sample_dt` under error control, from
    /// `q(0) = q0`, `q̇(0) = q_dot0` and `I(0) = I₀` of the motor.
    ///
    /// `observer` is called at every sample time `t_k = k · sample_dt` (`k = 0 ..= n_samples`)
    /// with the state from the continuous extension and the forces evaluated at that state, so
    /// window metrics "over every time step" use the same uniform grid as the fixed-step
    /// integrators; `StepView::step` is `k` and `operating_point` the set point in force at `t_k`.
    /// The run stops exactly at each set-point change (taken as the first `t_k ≥ t_s`) and
    /// restarts there.
    ///
    /// Fails with [`Divergence`] when the state or a force becomes non-finite or the step size
    /// falls below `1e-14` of the time scale (the `what` then names the step size and the state
    /// component with the largest error).
    ///
    /// # Panics
    /// If the vectors do not match the system, `sample_dt` is not positive and finite, or the
    /// tolerances are invalid (see [`Tolerances::validate`]).
    #[allow(clippy::too_many_arguments)]
    pub fn run<S: Dynamics>(
        &mut self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        sample_dt: f64,
        n_samples: u64,
        tol: Tolerances,
        observer: &mut impl Observer,
    ) -> Result<AdaptiveStats, Divergence> {
        if let Err(e) = tol.validate() {
            panic!("{e}");
        }
        self.integrate(
            system,
            q0,
            q_dot0,
            sample_dt,
            n_samples,
            Control::Adaptive(tol),
            observer,
        )
    }

    /// The same method with a constant step `step` and no error control, for verification (the
    /// observed order under step halving). Steps are shortened only to land on set-point
    /// changes and the end; the output is sampled as in [`Dopri45::run`].
    ///
    /// # Panics
    /// As [`Dopri45::run`], or if `step` is not positive and finite.
    #[allow(clippy::too_many_arguments)]
    pub fn run_fixed<S: Dynamics>(
        &mut self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        step: f64,
        sample_dt: f64,
        n_samples: u64,
        observer: &mut impl Observer,
    ) -> Result<AdaptiveStats, Divergence> {
        assert!(
            step.is_finite() && step > 0.0,
            "the step must be positive and finite"
        );
        self.integrate(
            system,
            q0,
            q_dot0,
            sample_dt,
            n_samples,
            Control::Fixed(step),
            observer,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn integrate<S: Dynamics>(
        &mut self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        sample_dt: f64,
        n_samples: u64,
        control: Control,
        observer: &mut impl Observer,
    ) -> Result<AdaptiveStats, Divergence> {
        let Self {
            rhs,
            work,
            max_step,
        } = self;
        let max_step = *max_step;
        let n = rhs.n;
        assert_eq!(system.mass().n(), n, "the system does not match the factor");
        assert_eq!(
            usize::from(system.motor().is_some()),
            work.y.len() - 2 * n,
            "the system does not match the factor"
        );
        assert_eq!(q0.len(), n, "q0 has the wrong length");
        assert_eq!(q_dot0.len(), n, "q_dot0 has the wrong length");
        assert!(
            sample_dt.is_finite() && sample_dt > 0.0,
            "the sample step must be positive and finite"
        );
        let t_total = n_samples as f64 * sample_dt;
        let sample_time = |k: u64| k as f64 * sample_dt;

        // Segments of constant set point: boundaries at the sample indices where it changes.
        // (Allocated once per run, before the step loop.)
        let mut boundaries: Vec<u64> = Vec::new();
        let mut prev = system.set_point_at_step(0, sample_dt);
        for k in 1..=n_samples {
            let op = system.set_point_at_step(k, sample_dt);
            if op != prev {
                boundaries.push(k);
                prev = op;
            }
        }
        boundaries.push(n_samples);

        let mut stats = AdaptiveStats {
            accepted: 0,
            rejected: 0,
            f_evals: 0,
            min_step: f64::INFINITY,
            max_step: 0.0,
            stopped_early: false,
        };
        let finish = |mut s: AdaptiveStats| {
            if s.accepted == 0 {
                s.min_step = 0.0;
            }
            s
        };

        // Initial state and sample 0.
        rhs.ord.gather(q0, &mut work.y[..n]);
        rhs.ord.gather(q_dot0, &mut work.y[n..2 * n]);
        if let Some(td) = &rhs.motor {
            work.y[2 * n] = td.initial_state();
        }
        let mut op = system.set_point_at_step(0, sample_dt);
        let mut voltage = voltage_of(system, rhs, op);
        let report = rhs.eval(system, op, voltage, &work.y, &mut work.k[0]);
        stats.f_evals += 1;
        check_state(system, rhs, 0, 0.0, &work.y, &work.k[0], &report)?;
        if emit(observer, rhs, 0, 0.0, op, &work.y, report) {
            stats.stopped_early = true;
            return Ok(finish(stats));
        }
        let mut next_sample = 1u64;
        if n_samples == 0 {
            return Ok(finish(stats));
        }

        // Initial step.
        let h_initial = match control {
            Control::Fixed(step) => step,
            Control::Adaptive(tol) => {
                stats.f_evals += 1;
                initial_step(system, rhs, work, op, voltage, tol, max_step)
            }
        };
        let mut h = h_initial.min(max_step);

        let mut t = 0.0;
        let mut seg_start_sample = 0u64;
        for (seg, &seg_end_sample) in boundaries.iter().enumerate() {
            let t_start = sample_time(seg_start_sample);
            let t_end = sample_time(seg_end_sample);
            debug_assert!(t == t_start);
            if seg > 0 {
                // Restart with the new set point: f jumps here, so the FSAL stage is stale.
                op = system.set_point_at_step(seg_start_sample, sample_dt);
                voltage = voltage_of(system, rhs, op);
                let report = rhs.eval(system, op, voltage, &work.y, &mut work.k[0]);
                stats.f_evals += 1;
                check_state(
                    system,
                    rhs,
                    seg_start_sample,
                    t,
                    &work.y,
                    &work.k[0],
                    &report,
                )?;
            }
            let mut fac_old: f64 = 1e-4;
            let mut last_rejected = false;
            // Fixed mode: step j of the segment ends at t_start + (j + 1) h (no drift).
            let mut fixed_steps = 0u64;
            // Last attempt produced non-finite values in this component.
            let mut nonfinite: Option<usize> = None;
            while t < t_end {
                let (t_new, last) = match control {
                    Control::Fixed(step) => {
                        let t_next = t_start + (fixed_steps + 1) as f64 * step;
                        if t_next >= t_end - 1e-9 * step {
                            (t_end, true)
                        } else {
                            (t_next, false)
                        }
                    }
                    Control::Adaptive(_) => {
                        if t + 1.01 * h >= t_end {
                            (t_end, true)
                        } else {
                            (t + h, false)
                        }
                    }
                };
                let h_try = t_new - t;
                let h_min = MIN_STEP_RELATIVE * t.abs().max(t_total);
                if h_try.is_nan() || h_try <= h_min {
                    let what = match nonfinite {
                        Some(i) => rhs.describe(system, i),
                        None => format!(
                            "the step size ({h_try:.3e} s, below the minimum {h_min:.1e} s; \
                             the error estimate is largest in {})",
                            rhs.describe(system, largest_error_component(work, h, control))
                        ),
                    };
                    return Err(Divergence {
                        step: (t / sample_dt).floor() as u64,
                        time: t,
                        what,
                    });
                }

                let err = attempt(system, rhs, work, op, voltage, h_try, control);
                stats.f_evals += 6;
                let finite = err.is_finite();
                nonfinite = if finite { None } else { first_nonfinite(work) };

                match control {
                    Control::Fixed(_) => {
                        if !finite {
                            let i = nonfinite.unwrap_or(0);
                            return Err(Divergence {
                                step: (t_new / sample_dt).floor() as u64,
                                time: t_new,
                                what: rhs.describe(system, i),
                            });
                        }
                        fixed_steps += 1;
                    }
                    Control::Adaptive(_) => {
                        if err.is_nan() || err > 1.0 {
                            // Reject: shrink (by at most 5×, 5× for a non-finite attempt).
                            stats.rejected += 1;
                            let fac11 = if finite {
                                err.powf(EXPO1)
                            } else {
                                f64::INFINITY
                            };
                            h = h_try / FAC_MIN_INV.min(fac11 / SAFETY);
                            last_rejected = true;
                            continue;
                        }
                        // Accept: PI control of the next step.
                        let fac11 = err.powf(EXPO1);
                        let fac =
                            (fac11 / fac_old.powf(BETA) / SAFETY).clamp(FAC_MAX_INV, FAC_MIN_INV);
                        let mut h_next = h_try / fac;
                        fac_old = err.max(1e-4);
                        if last_rejected {
                            h_next = h_next.min(h_try);
                        }
                        last_rejected = false;
                        // A step shortened to land on t_end says little about the next segment.
                        let h_next = if last { h_next.max(h) } else { h_next };
                        h = h_next.min(max_step);
                    }
                }

                stats.accepted += 1;
                stats.min_step = stats.min_step.min(h_try);
                stats.max_step = stats.max_step.max(h_try);

                // Samples in (t, t_new].
                let mut dense_ready = false;
                while next_sample <= seg_end_sample {
                    let tk = sample_time(next_sample);
                    let at_end = last && next_sample == seg_end_sample;
                    if !(at_end || tk <= t_new) {
                        break;
                    }
                    let op_k = system.set_point_at_step(next_sample, sample_dt);
                    let y_k: &[f64] = if at_end || tk == t_new {
                        &work.y_new
                    } else {
                        if !dense_ready {
                            prepare_dense(work, h_try);
                            dense_ready = true;
                        }
                        let s = (tk - t) / h_try;
                        interpolate(work, s);
                        &work.y_sample
                    };
                    let report = rhs.forces(system, op_k, y_k);
                    check_report(next_sample, tk, &report)?;
                    if emit(observer, rhs, next_sample, tk, op_k, y_k, report) {
                        stats.stopped_early = true;
                        return Ok(finish(stats));
                    }
                    next_sample += 1;
                }

                // Advance (FSAL: k₁ ← k₇).
                std::mem::swap(&mut work.y, &mut work.y_new);
                work.k.swap(0, 6);
                t = t_new;
            }
            seg_start_sample = seg_end_sample;
        }
        debug_assert_eq!(next_sample, n_samples + 1);
        Ok(finish(stats))
    }
}

/// Command voltage of set point `op` (0 without a motor).
fn voltage_of(system: &impl Dynamics, rhs: &Rhs, op: usize) -> f64 {
    if rhs.motor.is_some() {
        system.command_voltage(op)
    } else {
        0.0
    }
}

/// One Dormand–Prince step of size `h` from `work.y` with `work.k[0] = f(y)`: fills `k[1..7]`,
/// `y_new`, and returns the error norm (0 in fixed mode unless non-finite; NaN or ∞ when the
/// attempt produced non-finite values).
#[inline]
fn attempt<S: Dynamics>(
    system: &S,
    rhs: &mut Rhs,
    work: &mut Work,
    op: usize,
    voltage: f64,
    h: f64,
    control: Control,
) -> f64 {
    let Work {
        y,
        y_new,
        y_stage,
        k,
        ..
    } = work;
    let d = y.len();
    let (y, y_new, ys) = (&y[..d], &mut y_new[..d], &mut y_stage[..d]);
    let [k1, k2, k3, k4, k5, k6, k7] = k;
    let (k1, k2, k3) = (&mut k1[..d], &mut k2[..d], &mut k3[..d]);
    let (k4, k5, k6, k7) = (&mut k4[..d], &mut k5[..d], &mut k6[..d], &mut k7[..d]);

    for i in 0..d {
        ys[i] = y[i] + h * (A21 * k1[i]);
    }
    rhs.eval(system, op, voltage, ys, k2);
    for i in 0..d {
        ys[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i]);
    }
    rhs.eval(system, op, voltage, ys, k3);
    for i in 0..d {
        ys[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
    }
    rhs.eval(system, op, voltage, ys, k4);
    for i in 0..d {
        ys[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
    }
    rhs.eval(system, op, voltage, ys, k5);
    for i in 0..d {
        ys[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
    }
    rhs.eval(system, op, voltage, ys, k6);
    for i in 0..d {
        y_new[i] = y[i] + h * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
    }
    rhs.eval(system, op, voltage, y_new, k7);

    match control {
        Control::Fixed(_) => {
            // No error control; a sum is finite only if every term is.
            let s: f64 = y_new.iter().sum::<f64>() + k7.iter().sum::<f64>();
            if s.is_finite() { 0.0 } else { f64::NAN }
        }
        Control::Adaptive(tol) => {
            let mut sum = 0.0;
            for i in 0..d {
                let e = h
                    * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
                let sc = tol.atol + tol.rtol * y[i].abs().max(y_new[i].abs());
                let r = e / sc;
                sum += r * r;
            }
            // A non-finite y_new with finite k's would give r = x/∞ = 0: check it too.
            let s: f64 = y_new.iter().sum();
            if s.is_finite() {
                (sum / d as f64).sqrt()
            } else {
                f64::NAN
            }
        }
    }
}

/// The state component contributing most to the last attempt's error estimate.
fn largest_error_component(work: &Work, h: f64, control: Control) -> usize {
    let tol = match control {
        Control::Adaptive(tol) => tol,
        Control::Fixed(_) => Tolerances {
            rtol: 0.0,
            atol: 1.0,
        },
    };
    let [k1, _, k3, k4, k5, k6, k7] = &work.k;
    let mut best = (0, -1.0);
    for i in 0..work.y.len() {
        let e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
        let sc = tol.atol + tol.rtol * work.y[i].abs().max(work.y_new[i].abs());
        let r = (e / sc).abs();
        if r > best.1 {
            best = (i, r);
        }
    }
    best.0
}

/// The first non-finite component of the last attempt (new state, then the stages).
fn first_nonfinite(work: &Work) -> Option<usize> {
    std::iter::once(&work.y_new)
        .chain(work.k.iter())
        .find_map(|v| v.iter().position(|x| !x.is_finite()))
}

/// Hairer's initial step (DOPRI5 `HINIT`, with RMS norms as in scipy): an explicit Euler trial
/// estimates the second derivative; the step makes the local error of a 5th-order method about
/// 0.01 in the norm. Uses `k[1]` and `y_stage` as scratch; costs one evaluation.
fn initial_step<S: Dynamics>(
    system: &S,
    rhs: &mut Rhs,
    work: &mut Work,
    op: usize,
    voltage: f64,
    tol: Tolerances,
    max_step: f64,
) -> f64 {
    let d = work.y.len();
    let (y, f0) = (&work.y, &work.k[0]);
    let scale = |i: usize| tol.atol + tol.rtol * y[i].abs();
    let rms =
        |g: &dyn Fn(usize) -> f64| ((0..d).map(|i| g(i).powi(2)).sum::<f64>() / d as f64).sqrt();
    let d0 = rms(&|i| y[i] / scale(i));
    let d1 = rms(&|i| f0[i] / scale(i));
    let h0 = if d0 < 1e-5 || d1 < 1e-5 {
        1e-6
    } else {
        0.01 * d0 / d1
    }
    .min(max_step);
    for i in 0..d {
        work.y_stage[i] = work.y[i] + h0 * work.k[0][i];
    }
    let (ys, f1) = (&work.y_stage, &mut work.k[1]);
    rhs.eval(system, op, voltage, ys, f1);
    let (y, f0, f1) = (&work.y, &work.k[0], &work.k[1]);
    let scale = |i: usize| tol.atol + tol.rtol * y[i].abs();
    let d2 = rms(&|i| (f1[i] - f0[i]) / scale(i)) / h0;
    let h1 = if d1 <= 1e-15 && d2 <= 1e-15 {
        (h0 * 1e-3).max(1e-6)
    } else {
        (0.01 / d1.max(d2)).powf(1.0 / 5.0)
    };
    (100.0 * h0).min(h1).min(max_step)
}

/// CONTD5 coefficients of the accepted step `y → y_new` of size `h` (before the FSAL swap).
fn prepare_dense(work: &mut Work, h: f64) {
    let Work {
        y, y_new, k, dense, ..
    } = work;
    let [k1, _, k3, k4, k5, k6, k7] = &*k;
    let [r2, r3, r4, r5] = dense;
    for i in 0..y.len() {
        let dy = y_new[i] - y[i];
        let bspl = h * k1[i] - dy;
        r2[i] = dy;
        r3[i] = bspl;
        r4[i] = dy - h * k7[i] - bspl;
        r5[i] = h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * k7[i]);
    }
}

/// `y_sample = y(t + s h)` from the CONTD5 coefficients, `s ∈ [0, 1]`.
#[inline]
fn interpolate(work: &mut Work, s: f64) {
    let s1 = 1.0 - s;
    let [r2, r3, r4, r5] = &work.dense;
    for i in 0..work.y.len() {
        work.y_sample[i] = work.y[i] + s * (r2[i] + s1 * (r3[i] + s * (r4[i] + s1 * r5[i])));
    }
}

/// Hands sample `k` to the observer; true if it asks to stop.
#[inline]
fn emit(
    observer: &mut impl Observer,
    rhs: &Rhs,
    step: u64,
    time: f64,
    op: usize,
    y: &[f64],
    forces: ForceReport,
) -> bool {
    let view = StepView {
        step,
        time,
        operating_point: op,
        q: &rhs.q_nat,
        q_dot: &rhs.v_nat,
        current: rhs.current(y),
        forces,
        noise_torque: 0.0,
    };
    observer.observe(&view).is_break()
}

/// Non-finite forces at a sample.
#[inline]
fn check_report(step: u64, time: f64, report: &ForceReport) -> Result<(), Divergence> {
    if (report.wob + report.tob + report.motor_torque).is_finite() {
        return Ok(());
    }
    let what = if !report.wob.is_finite() {
        "the weight on bit"
    } else if !report.tob.is_finite() {
        "the torque on bit"
    } else {
        "the motor torque"
    };
    Err(Divergence {
        step,
        time,
        what: what.to_string(),
    })
}

/// Non-finite initial (or restart) state or derivative.
fn check_state(
    system: &impl Dynamics,
    rhs: &Rhs,
    step: u64,
    time: f64,
    y: &[f64],
    dy: &[f64],
    report: &ForceReport,
) -> Result<(), Divergence> {
    let s: f64 = y.iter().sum::<f64>() + dy.iter().sum::<f64>();
    if s.is_finite() {
        return check_report(step, time, report);
    }
    let i = y
        .iter()
        .chain(dy)
        .position(|x| !x.is_finite())
        .map_or(0, |p| p % y.len());
    Err(Divergence {
        step,
        time,
        what: rhs.describe(system, i),
    })
}
