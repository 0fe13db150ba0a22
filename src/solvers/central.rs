//! Central difference with the consistent velocity (`central`, the default integrator;
//! docs/model.md §12.2).
//!
//! Displacements follow the paper's eq. 43, `A q_{i+1} = Δt² F_i + (2M − Δt² K) q_i + (Δt/2 C − M) q_{i−1}`
//! with `A = M + Δt/2 C`, but the velocity is the central one of eq. 40,
//! `q̇_i = (q_{i+1} − q_{i−1}) / (2Δt)`, instead of the paper's decoupled forward-Euler recursion
//! (eq. 48). The forces that depend stiffly on velocity — the bit–rock law (WOB through the rock
//! damping, TOB through μ(φ̇)) and the top-drive torque, whose current is integrated with the
//! trapezoidal rule (A-stable, unlike the paper's leapfrog eq. 51) — are therefore implicit in
//! `q_{i+1}`. Because `A` is constant, `q_{i+1} = q_lin + Δt² G f` with `G = A⁻¹ E` precomputed for
//! the few implicit DOFs `E`, and Newton's method runs on those few unknowns only (three for the
//! drill string: bit `u`, bit `θu`, top `θu`). The remaining velocity-dependent forces (stabilizer
//! unbalance and wall friction) use the second-order BDF2 extrapolation
//! `(3q_i − 4q_{i−1} + q_{i−2}) / (2Δt)`.
//!
//! The scheme is second order. Damping and the implicit forces put no limit on the step; the
//! explicit stiffness does, contacts included: `Δt < 2/ω_max` with the rock and wall springs engaged
//! (see [`super::stability`]).

use super::central_difference::{
    Divergence, Dynamics, NoiseSource, Observer, RunEnd, StepView, check_finite_at, copy_weights,
    fill_view,
};
use super::storage::{SchemeMatrices, StepAlgebra};
use crate::linalg::PaddedVector;
use crate::linalg::banded::NotPositiveDefinite;
use crate::model::{ForceReport, Lanes};

/// Newton tolerance on the implicit forces, relative to `1 + |f|`.
const NEWTON_TOL: f64 = 1e-11;
/// Newton iteration cap.
const NEWTON_MAX_ITER: usize = 30;

/// The `central` scheme, factored for one system and step.
pub struct CentralScheme {
    pub(super) dt: f64,
    pub(super) matrices: SchemeMatrices,
    /// Implicit unknowns (natural DOF indices): the system's implicit DOFs, then the motor's DOF.
    pub(super) unknowns: Vec<usize>,
    /// Internal positions of the unknowns.
    pub(super) positions: Vec<usize>,
    /// Number of the system's own implicit DOFs (the motor's DOF follows, if any).
    pub(super) n_system: usize,
    /// `G = A⁻¹ E`, column-major in internal order (`k` columns of length `n`).
    pub(super) g: Vec<f64>,
    /// `G` restricted to the unknowns' rows, `k × k` row-major.
    pub(super) g_uu: Vec<f64>,
    /// The rows `lo..hi` of each column of `G` outside which it is zero (`A` is block diagonal,
    /// so `A⁻¹ e_d` lives in the field block of DOF `d`).
    pub(super) g_ranges: Vec<(usize, usize)>,
    /// Internal positions of the rates the explicit forces read
    /// ([`Dynamics::explicit_rate_dofs`]), sorted; `None`: all.
    pub(super) rate_rows: Option<Vec<usize>>,
}

impl std::fmt::Debug for CentralScheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CentralScheme")
            .field("dt", &self.dt)
            .field("unknowns", &self.unknowns)
            .finish()
    }
}

impl CentralScheme {
    /// Forms and factors the scheme's matrices for step `dt`.
    pub fn new(system: &impl Dynamics, dt: f64) -> Result<Self, NotPositiveDefinite> {
        let matrices = SchemeMatrices::new(system, dt)?;
        let (ord, a_factor) = (&matrices.ord, &matrices.a_factor);
        let (n, b) = (ord.len(), matrices.bandwidth());
        let mut unknowns = system.implicit_dofs();
        let n_system = unknowns.len();
        if let Some((_, Some(top))) = system.motor() {
            assert!(
                !unknowns.contains(&top),
                "the motor's DOF must not be an implicit DOF of the system"
            );
            unknowns.push(top);
        }
        let inv = ord.old_to_new();
        let positions: Vec<usize> = unknowns.iter().map(|&d| inv[d]).collect();
        let kk = unknowns.len();
        let mut g = vec![0.0; n * kk];
        let mut col = PaddedVector::zeros(n, b);
        for (j, &p) in positions.iter().enumerate() {
            col.inner_mut().fill(0.0);
            col.inner_mut()[p] = 1.0;
            a_factor.solve_padded(&mut col);
            g[j * n..(j + 1) * n].copy_from_slice(col.inner());
        }
        let mut g_uu = vec![0.0; kk * kk];
        for (r, &p) in positions.iter().enumerate() {
            for j in 0..kk {
                g_uu[r * kk + j] = g[j * n + p];
            }
        }
        let g_ranges = g
            .chunks_exact(n.max(1))
            .take(kk)
            .map(|col| {
                let lo = col.iter().position(|&x| x != 0.0).unwrap_or(0);
                let hi = col.iter().rposition(|&x| x != 0.0).map_or(lo, |h| h + 1);
                (lo, hi)
            })
            .collect();
        let rate_rows = system.explicit_rate_dofs().map(|dofs| {
            let mut rows: Vec<usize> = dofs.iter().map(|&d| inv[d]).collect();
            rows.sort_unstable();
            rows
        });
        Ok(Self {
            dt,
            matrices,
            unknowns,
            positions,
            n_system,
            g,
            g_uu,
            g_ranges,
            rate_rows,
        })
    }

    /// Time step [s].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Integrates `n_steps` steps from `q(0) = q0`, `q̇(0) = q_dot0`, `I(0) = I₀`, calling
    /// `observer` at every step 0…N with the central velocity.
    pub fn run<S: Dynamics, N: NoiseSource, O: Observer>(
        &mut self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut N,
        observer: &mut O,
    ) -> Result<RunEnd, Divergence> {
        super::dispatch::run(self, system, q0, q_dot0, n_steps, noise, observer)
    }
}

impl CentralScheme {
    /// The start (the same for every run of an ensemble: no noise at `t = 0`): `q̈₀` from the full
    /// forces at `t = 0`, then `q₋₁`, `q₋₂` by Taylor expansion, into `q`, `q_prev`, `q_prev2`
    /// (in the storage `alg`).
    pub(super) fn start<A: StepAlgebra, S: Dynamics>(
        &self,
        alg: &mut A,
        system: &S,
        (q0, q_dot0): (&[f64], &[f64]),
        [q, q_prev, q_prev2]: [&mut A::V; 3],
    ) {
        let (h, h2) = (self.dt, self.dt * self.dt);
        let current0 = system.motor().map_or(0.0, |(td, _)| td.initial_state());
        let op0 = system.set_point_at_step(0, h);
        let mut f_nat = vec![0.0; q0.len()];
        system.forces(op0, q0, q_dot0, current0, 0.0, &mut f_nat);
        let (mut v, mut f, mut acc) = (alg.zeros(), alg.zeros(), alg.zeros());
        alg.gather(q0, q);
        alg.gather(q_dot0, &mut v);
        alg.gather(&f_nat, &mut f);
        alg.acceleration(&f, q, &v, &mut acc);
        let (qi, vi, ai) = (A::values(q), A::values(&v), A::values(&acc));
        let (qp, qpp) = (A::values_mut(q_prev), A::values_mut(q_prev2));
        for r in 0..qi.len() {
            qp[r] = qi[r] - h * vi[r] + 0.5 * h2 * ai[r];
            qpp[r] = qi[r] - 2.0 * h * vi[r] + 2.0 * h2 * ai[r];
        }
    }
}

impl super::dispatch::StepLoop for CentralScheme {
    #[inline(always)]
    fn run_body<S: Dynamics>(
        &self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut impl NoiseSource,
        observer: &mut impl Observer,
    ) -> Result<RunEnd, Divergence> {
        match self.matrices.interleaved() {
            Some(lanes) => self.step_loop(lanes, system, q0, q_dot0, n_steps, noise, observer),
            None => {
                let banded = self.matrices.banded();
                self.step_loop(banded, system, q0, q_dot0, n_steps, noise, observer)
            }
        }
    }
}

impl CentralScheme {
    /// Whether single runs use the lane-interleaved storage (docs/model.md §2).
    pub fn uses_interleaved_storage(&self) -> bool {
        self.matrices.interleaved().is_some()
    }

    /// Keeps single runs in the banded storage (the same numbers; to compare the two).
    pub fn keep_banded_storage(&mut self) {
        self.matrices.keep_banded();
    }

    /// The step loop of [`Self::run`] on the storage `alg`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn step_loop<A: StepAlgebra, S: Dynamics>(
        &self,
        mut alg: A,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut impl NoiseSource,
        observer: &mut impl Observer,
    ) -> Result<RunEnd, Divergence> {
        let n = q0.len();
        let (h, h2) = (self.dt, self.dt * self.dt);
        let kk = self.unknowns.len();
        let ns = self.n_system;
        let motor = system.motor();

        // Natural-order views for observers (the forces read the storage through `slots`).
        let mut q_nat = q0.to_vec();
        let mut v_nat = vec![0.0; n];
        let slots: Vec<usize> = (0..n).map(|d| alg.position(d)).collect();
        let top_slot = motor.and_then(|(_, d)| d).map(|d| slots[d]);
        let mut scratch = vec![0.0; 3 * n];
        // Internal storage.
        let mut q = alg.zeros();
        let mut q_prev = alg.zeros();
        let mut q_prev2 = alg.zeros();
        let mut q_next = alg.zeros();
        let mut work = alg.zeros();
        let mut f = alg.zeros();
        // Newton workspace.
        let mut fu = vec![0.0; kk];
        let mut v0 = vec![0.0; kk];

        let current0 = motor.map_or(0.0, |(td, _)| td.initial_state());
        let op0 = system.set_point_at_step(0, h);
        self.start(
            &mut alg,
            system,
            (q0, q_dot0),
            [&mut q, &mut q_prev, &mut q_prev2],
        );
        // The unknowns' positions, the columns of G (with the ranges outside which they are
        // zero) and the rates the explicit forces read, in the storage.
        let positions: Vec<usize> = self.unknowns.iter().map(|&d| alg.position(d)).collect();
        let len = A::values(&q).len();
        let mut g = vec![0.0; kk * len];
        let mut g_ranges = Vec::with_capacity(kk);
        {
            let mut nat = vec![0.0; n];
            let mut col = alg.zeros();
            for j in 0..kk {
                self.matrices
                    .ord
                    .scatter(&self.g[j * n..(j + 1) * n], &mut nat);
                alg.gather(&nat, &mut col);
                let c = A::values(&col);
                g[j * len..(j + 1) * len].copy_from_slice(c);
                let lo = c.iter().position(|&x| x != 0.0).unwrap_or(0);
                let hi = c.iter().rposition(|&x| x != 0.0).map_or(lo, |h| h + 1);
                g_ranges.push((lo, hi));
            }
        }
        let weights = system.weight_rows::<1>(&slots, len);
        let rate_slots: Option<Vec<usize>> = self.rate_rows.as_ref().map(|rows| {
            rows.iter()
                .map(|&r| alg.position(self.matrices.ord.old(r)))
                .collect()
        });

        // PI speed control (docs/model.md §18): `frozen_prev` says whether the limit held at the
        // step before (the integral is then frozen over this step).
        let mut drive = DriveHistory {
            current_prev: current0,
            top_speed_prev: motor.and_then(|(_, d)| d).map_or(0.0, |d| q_dot0[d]),
            voltage_prev: system.command_voltage(op0),
            frozen_prev: false,
        };
        let mut newton_work = NewtonWork::new(kk, ns);
        for step in 0..=n_steps {
            let time = step as f64 * h;
            let op = system.set_point_at_step(step, h);
            // Explicit forces at (q_i, BDF2 velocity), the rates in `work` (the other slots keep
            // what they held, which nothing reads).
            {
                let (qi, qp, qpp) = (A::values(&q), A::values(&q_prev), A::values(&q_prev2));
                let bdf2 = |r: usize| (3.0 * qi[r] - 4.0 * qp[r] + qpp[r]) / (2.0 * h);
                let vp = A::values_mut(&mut work);
                match &rate_slots {
                    Some(rows) => rows.iter().for_each(|&r| vp[r] = bdf2(r)),
                    None => (0..len).for_each(|r| vp[r] = bdf2(r)),
                }
            }
            let noise_torque = noise.next_torque();
            // `explicit_forces` (bit-identical: `explicit_forces_lanes` of one lane), read from
            // and written to the storage.
            let weighted = copy_weights(
                weights.as_deref(),
                A::values_mut(&mut f).as_chunks_mut::<1>().0,
            );
            system.explicit_forces_lanes(
                op,
                Lanes {
                    map: &slots,
                    rows: A::values(&q).as_chunks::<1>().0,
                },
                Lanes {
                    map: &slots,
                    rows: A::values(&work).as_chunks::<1>().0,
                },
                &[noise_torque],
                A::values_mut(&mut f).as_chunks_mut::<1>().0,
                weighted,
                &mut scratch,
            );
            // Linear part of eq. 43.
            alg.next_displacement(h2, &f, &q, &q_prev, &mut q_next);

            // Newton on the implicit forces f_u: v_u = v0 + (Δt/2) G_uu f_u.
            for (j, &p) in positions.iter().enumerate() {
                v0[j] = (A::values(&q_next)[p] - A::values(&q_prev)[p]) / (2.0 * h);
            }
            let voltage = system.command_voltage(op);
            let solved = self.newton(
                &motor,
                step,
                voltage,
                current0,
                &drive,
                &v0,
                &mut fu,
                &mut newton_work,
                system.implicit_law_lane(
                    op,
                    Lanes {
                        map: &slots,
                        rows: A::values(&q).as_chunks::<1>().0,
                    },
                    0,
                    &mut scratch,
                ),
            );
            let Some((mut report, current, drive_torque)) = solved else {
                return Err(Divergence {
                    step,
                    time,
                    what: "the implicit bit and motor forces (Newton did not converge)".to_string(),
                });
            };
            {
                let qn = A::values_mut(&mut q_next);
                for (j, fj) in fu.iter().enumerate() {
                    // In the interleaved storage the range spans the other fields' slots too,
                    // whose entries are zero: a contiguous vector loop costs less than a strided
                    // one (callgrind: central run 4.13e8 against 4.73e8 instructions).
                    let (lo, hi) = g_ranges[j];
                    let col = &g[j * len + lo..j * len + hi];
                    for (x, g) in qn[lo..hi].iter_mut().zip(col) {
                        *x += h2 * fj * g;
                    }
                }
            }
            report.motor_torque = match &motor {
                Some((td, _)) if td.speed_control.is_none() => td.torque(current),
                Some(_) => drive_torque,
                None => 0.0,
            };
            let bad = || alg.first_not_finite(&q_next);
            check_finite_at(
                system,
                bad,
                step,
                time,
                A::values(&q_next),
                current,
                &report,
            )?;
            // The observer's view: q_i and the central velocity q̇_i of what it reads.
            {
                let (qi, qn, qp) = (A::values(&q), A::values(&q_next), A::values(&q_prev));
                let central = |s: usize| (qn[s] - qp[s]) / (2.0 * h);
                fill_view(
                    observer.reads(step),
                    &slots,
                    (|s| qi[s], central),
                    (&mut q_nat, &mut v_nat),
                );
            }
            let view = StepView {
                step,
                time,
                operating_point: op,
                q: &q_nat,
                q_dot: &v_nat,
                current,
                forces: report,
                noise_torque,
            };
            if observer.observe(&view).is_break() {
                return Ok(RunEnd {
                    steps: step,
                    stopped_early: true,
                });
            }
            // Advance.
            drive.current_prev = current;
            // The central rate q̇_i of the top (the observer's, when it is shown).
            drive.top_speed_prev = top_slot.map_or(0.0, |s| {
                (A::values(&q_next)[s] - A::values(&q_prev)[s]) / (2.0 * h)
            });
            if let Some(pi) = motor.as_ref().and_then(|(td, _)| td.speed_control.as_ref()) {
                drive.frozen_prev = pi.frozen(current, voltage - drive.top_speed_prev);
            }
            drive.voltage_prev = voltage;
            std::mem::swap(&mut q_prev2, &mut q_prev);
            std::mem::swap(&mut q_prev, &mut q);
            std::mem::swap(&mut q, &mut q_next);
        }
        Ok(RunEnd {
            steps: n_steps,
            stopped_early: false,
        })
    }
}

/// Where the drive state stood after the previous step (the trapezoidal motor and PI laws of
/// the `central` scheme need it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct DriveHistory {
    pub(super) current_prev: f64,
    pub(super) top_speed_prev: f64,
    pub(super) voltage_prev: f64,
    pub(super) frozen_prev: bool,
}

/// Buffers of one Newton solve.
#[derive(Debug, Clone)]
pub(super) struct NewtonWork {
    vu: Vec<f64>,
    gsys: Vec<f64>,
    dsys: Vec<f64>,
    jac: Vec<f64>,
    res: Vec<f64>,
}

impl NewtonWork {
    pub(super) fn new(kk: usize, ns: usize) -> Self {
        Self {
            vu: vec![0.0; kk],
            gsys: vec![0.0; ns],
            dsys: vec![0.0; ns * ns],
            jac: vec![0.0; kk * kk],
            res: vec![0.0; kk],
        }
    }
}

impl CentralScheme {
    /// The step's implicit forces `f_u` on the bit's DOFs and the motor (Newton from the previous
    /// step's `fu`, in place), with `implicit(v_u, f, ∂f/∂v)` the system's implicit forces at the
    /// step's displacements: the force report, the drive state and the drive torque, or `None`
    /// if Newton does not converge.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(super) fn newton(
        &self,
        motor: &Option<(crate::forces::top_drive::TopDrive, Option<usize>)>,
        step: u64,
        voltage: f64,
        current0: f64,
        drive: &DriveHistory,
        v0: &[f64],
        fu: &mut [f64],
        work: &mut NewtonWork,
        implicit: impl FnMut(&[f64], &mut [f64], &mut [f64]) -> ForceReport,
    ) -> Option<(ForceReport, f64, f64)> {
        // The drill string's sizes (the bit's u and θu, then the motor) known at compile time, so
        // the small loops unroll; the same operations either way.
        if self.unknowns.len() == 3 && self.n_system == 2 {
            self.newton_sized::<3, 2>(
                motor, step, voltage, current0, drive, v0, fu, work, implicit,
            )
        } else {
            self.newton_sized::<0, 0>(
                motor, step, voltage, current0, drive, v0, fu, work, implicit,
            )
        }
    }

    /// [`Self::newton`] with `K` unknowns of which `NS` the system's (`0, 0`: as the scheme has).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn newton_sized<const K: usize, const NS: usize>(
        &self,
        motor: &Option<(crate::forces::top_drive::TopDrive, Option<usize>)>,
        step: u64,
        voltage: f64,
        current0: f64,
        drive: &DriveHistory,
        v0: &[f64],
        fu: &mut [f64],
        work: &mut NewtonWork,
        mut implicit: impl FnMut(&[f64], &mut [f64], &mut [f64]) -> ForceReport,
    ) -> Option<(ForceReport, f64, f64)> {
        let h = self.dt;
        let kk = if K == 0 { self.unknowns.len() } else { K };
        let ns = if K == 0 { self.n_system } else { NS };
        let g_uu = &self.g_uu[..kk * kk];
        let (v0, fu) = (&v0[..kk], &mut fu[..kk]);
        let DriveHistory {
            current_prev,
            top_speed_prev,
            voltage_prev,
            frozen_prev,
        } = *drive;
        let NewtonWork {
            vu,
            gsys,
            dsys,
            jac,
            res,
        } = work;
        let (vu, gsys, dsys) = (&mut vu[..kk], &mut gsys[..ns], &mut dsys[..ns * ns]);
        let (jac, res) = (&mut jac[..kk * kk], &mut res[..kk]);
        let mut drive_torque = 0.0;
        let mut report = ForceReport::default();
        let mut current = current0;
        let mut converged = kk == 0;
        for _ in 0..NEWTON_MAX_ITER {
            for j in 0..kk {
                let mut s = v0[j];
                for l in 0..kk {
                    s += 0.5 * h * g_uu[j * kk + l] * fu[l];
                }
                vu[j] = s;
            }
            // g(v) and ∂g/∂v (block diagonal: the system's block, then the motor).
            report = implicit(&vu[..ns], gsys, dsys);
            let mut dmotor = 0.0;
            let mut gmotor = 0.0;
            if let Some((td, top)) = &motor {
                // With the top's twist clamped the motor still runs, at φ̇_top = 0.
                let top_speed = if top.is_some() { vu[ns] } else { 0.0 };
                if let Some(pi) = &td.speed_control {
                    // Trapezoidal integral, implicit in the top's speed.
                    let error = voltage - top_speed;
                    let (integral, torque, dtorque_de) = if step == 0 {
                        let u = pi.command(current0, error);
                        let d = if u.abs() >= pi.torque_limit {
                            0.0
                        } else {
                            pi.kp
                        };
                        (current0, pi.torque(current0, error), d)
                    } else {
                        pi.trapezoid_step(
                            current_prev,
                            voltage_prev - top_speed_prev,
                            error,
                            h,
                            frozen_prev,
                        )
                    };
                    current = integral;
                    drive_torque = torque;
                    gmotor = torque;
                    if top.is_some() {
                        dmotor = -dtorque_de;
                    }
                } else {
                    let km = td.torque_constant();
                    let damp = h * td.resistance / (2.0 * td.inductance);
                    if step == 0 {
                        current = current0;
                    } else {
                        current = (current_prev * (1.0 - damp)
                            + h / (2.0 * td.inductance)
                                * (voltage_prev + voltage - km * (top_speed_prev + top_speed)))
                            / (1.0 + damp);
                        if top.is_some() {
                            dmotor = -km * km * h / (2.0 * td.inductance * (1.0 + damp));
                        }
                    }
                    gmotor = km * current;
                    drive_torque = gmotor;
                }
            }
            // Residual and Jacobian J = I − (Δt/2) D G_uu.
            for j in 0..kk {
                let gj = if j < ns { gsys[j] } else { gmotor };
                res[j] = fu[j] - gj;
                for l in 0..kk {
                    let mut dg = 0.0;
                    if j < ns {
                        for m in 0..ns {
                            dg += dsys[j * ns + m] * g_uu[m * kk + l];
                        }
                    } else {
                        dg = dmotor * g_uu[ns * kk + l];
                    }
                    jac[j * kk + l] = if j == l { 1.0 } else { 0.0 } - 0.5 * h * dg;
                }
            }
            if !solve_dense_in_place(jac, res, kk) {
                break;
            }
            let mut small = true;
            for j in 0..kk {
                fu[j] -= res[j];
                if !(res[j].abs() <= NEWTON_TOL * (1.0 + fu[j].abs())) {
                    small = false;
                }
            }
            if small {
                converged = true;
                break;
            }
        }
        // Final implicit state: the last iteration's report and current go with the converged f_u
        // to within the Newton tolerance.
        converged.then_some((report, current, drive_torque))
    }
}

/// Solves the small dense system `a x = b` (row-major `k × k`) in place by Gaussian elimination
/// with partial pivoting; `b` becomes `x`. Returns false if `a` is singular.
fn solve_dense_in_place(a: &mut [f64], b: &mut [f64], k: usize) -> bool {
    // The drill string's three unknowns (the bit's u and θu, the motor): the same operations
    // with the size known, so the loops unroll.
    if k == 3 {
        return solve_dense_in_place_of::<3>(a, b);
    }
    solve_dense_in_place_dyn(a, b, k)
}

/// [`solve_dense_in_place_dyn`] for `K` unknowns on copies in registers: the same pivots (the
/// last of equal largest `|a_ic|`, as `max_by` picks), the same eliminations and the same
/// substitution, so the same bits, without the slices' bounds checks and index arithmetic.
#[inline(always)]
fn solve_dense_in_place_of<const K: usize>(a: &mut [f64], b: &mut [f64]) -> bool {
    let (a, b) = (&mut a[..K * K], &mut b[..K]);
    let mut m: [[f64; K]; K] = std::array::from_fn(|r| std::array::from_fn(|c| a[r * K + c]));
    let mut y: [f64; K] = std::array::from_fn(|r| b[r]);
    let mut ok = true;
    for c in 0..K {
        let mut p = c;
        for i in c + 1..K {
            if m[i][c].abs().total_cmp(&m[p][c].abs()) != std::cmp::Ordering::Less {
                p = i;
            }
        }
        if m[p][c] == 0.0 || !m[p][c].is_finite() {
            ok = false;
            break;
        }
        if p != c {
            m.swap(p, c);
            y.swap(p, c);
        }
        for r in c + 1..K {
            let factor = m[r][c] / m[c][c];
            for j in c..K {
                m[r][j] -= factor * m[c][j];
            }
            y[r] -= factor * y[c];
        }
    }
    if ok {
        for c in (0..K).rev() {
            let mut s = y[c];
            for j in c + 1..K {
                s -= m[c][j] * y[j];
            }
            y[c] = s / m[c][c];
        }
    }
    for r in 0..K {
        a[r * K..(r + 1) * K].copy_from_slice(&m[r]);
        b[r] = y[r];
    }
    ok
}

#[inline(always)]
fn solve_dense_in_place_dyn(a: &mut [f64], b: &mut [f64], k: usize) -> bool {
    for c in 0..k {
        let p = (c..k)
            .max_by(|&i, &j| a[i * k + c].abs().total_cmp(&a[j * k + c].abs()))
            .unwrap_or(c);
        if a[p * k + c] == 0.0 || !a[p * k + c].is_finite() {
            return false;
        }
        if p != c {
            for j in 0..k {
                a.swap(p * k + j, c * k + j);
            }
            b.swap(p, c);
        }
        for r in c + 1..k {
            let factor = a[r * k + c] / a[c * k + c];
            for j in c..k {
                a[r * k + j] -= factor * a[c * k + j];
            }
            b[r] -= factor * b[c];
        }
    }
    for c in (0..k).rev() {
        let mut s = b[c];
        for j in c + 1..k {
            s -= a[c * k + j] * b[j];
        }
        b[c] = s / a[c * k + c];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::{solve_dense_in_place, solve_dense_in_place_dyn, solve_dense_in_place_of};

    /// The 3-unknown solve in registers against the general one, bit for bit (factors, solution
    /// and verdict), on random systems with ties between pivot candidates, zero and non-finite
    /// pivots.
    #[test]
    fn sized_dense_solve_is_the_general_one_bit_for_bit() {
        let mut seed = 5u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for case in 0..4000 {
            let mut a: Vec<f64> = (0..9).map(|_| rnd()).collect();
            let mut b: Vec<f64> = (0..3).map(|_| rnd()).collect();
            match case % 8 {
                // Equal magnitudes in the first column (the last of the largest is the pivot).
                1 => {
                    a[3] = -a[0];
                    a[6] = a[0];
                }
                2 => a[0] = 0.0,
                3 => {
                    a[0] = 0.0;
                    a[3] = 0.0;
                    a[6] = 0.0;
                }
                4 => a[4] = f64::NAN,
                5 => a[8] = f64::INFINITY,
                6 => {
                    // A singular matrix: the third row the sum of the first two.
                    for j in 0..3 {
                        a[6 + j] = a[j] + a[3 + j];
                    }
                }
                _ => {}
            }
            let (mut a1, mut b1) = (a.clone(), b.clone());
            let ok1 = solve_dense_in_place_dyn(&mut a1, &mut b1, 3);
            let ok2 = solve_dense_in_place_of::<3>(&mut a, &mut b);
            assert_eq!(ok1, ok2, "case {case}");
            if ok1 {
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a1), bits(&a), "case {case}: factors");
                assert_eq!(bits(&b1), bits(&b), "case {case}: solution");
            }
        }
    }

    #[test]
    fn dense_solve_with_pivoting() {
        let mut a = vec![0.0, 2.0, 1.0, 1.0, 1.0, 0.0, 3.0, 0.0, 1.0];
        let x = [1.0, -2.0, 0.5];
        let mut b: Vec<f64> = (0..3)
            .map(|r| (0..3).map(|c| a[r * 3 + c] * x[c]).sum())
            .collect();
        assert!(solve_dense_in_place(&mut a, &mut b, 3));
        for (u, v) in b.iter().zip(x) {
            assert!((u - v).abs() < 1e-14);
        }
    }
}
