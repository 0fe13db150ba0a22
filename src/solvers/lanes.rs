//! Batched integration: `W` independent runs of one system stepped side by side (docs/model.md
//! §12, §14), for ensembles.
//!
//! Every vector is stored structure-of-arrays (`[f64; W]` per DOF, in the scheme's banded order),
//! so each band product and each substitution row works on all `W` runs at once and the `W`
//! dependency chains of a substitution overlap; the force laws run over the lanes in the same
//! numbering ([`crate::model::Lanes`]). Each lane gets exactly the floating-point operations of
//! the single-run integrator, in the same order, so a batch is bit-identical to `W` separate
//! runs (tests/batched_runs.rs) and a Monte Carlo's statistics do not depend on how samples are
//! grouped. The step loop is compiled for the machine's vector width at run time
//! ([`pulp::Arch::dispatch`]: AVX2 where present, the baseline otherwise), so one binary runs on
//! any x86-64.

use super::central_difference::{
    CHECK_SUMS, Divergence, Dynamics, NoiseSource, PaperScheme, StepView, check_finite,
    combine_sums, copy_weights,
};
use crate::linalg::{BandedCholesky, BandedMatrix, Ordering, PairStart};
use crate::model::{ForceReport, Lanes};

/// Runs per batch: 8 doubles, one AVX-512 register or two AVX2 ones.
pub const LANES: usize = 8;

/// What a batched run tells its caller at each step.
pub trait LaneObserver {
    /// Whether the caller wants the lanes' views of step `step` (e.g. an output time).
    fn wants(&mut self, step: u64) -> bool;
    /// Lane `lane`'s view of a wanted step (only for lanes still running).
    fn observe(&mut self, lane: usize, view: &StepView<'_>);
    /// Polled every step: `true` abandons the whole batch.
    fn stop(&self) -> bool {
        false
    }
    /// How many of the first lanes the caller keeps (the rest pad a short batch; a scheme that
    /// runs lanes one after the other skips them).
    fn lanes_kept(&self) -> usize {
        usize::MAX
    }

    /// The DOFs whose `q` and `q̇` the observer reads, when it reads only a few: the views it is
    /// shown then hold just those (the other entries are left as they were and mean nothing),
    /// so showing a lane costs a few copies instead of two whole vectors. `None`: all.
    fn reads(&self) -> Option<&[usize]> {
        None
    }
}

/// How a batched run ended, lane by lane.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneOutcome {
    /// Per lane: completed, or the divergence that ended it.
    pub lanes: Vec<Result<(), Divergence>>,
    /// The observer stopped the batch before its end.
    pub stopped: bool,
}

/// Row-major padded storage of `W` vectors.
fn padded<const W: usize>(n: usize, b: usize) -> Vec<[f64; W]> {
    vec![[0.0; W]; n + 2 * b]
}

/// `x[i][l] += c[l] · g[i]` in the registers of `simd` (`W` a multiple of its width): the
/// operations of the single run's `x += (Δt² f_j) g`, lane by lane.
#[inline(always)]
fn add_scaled_column<S: pulp::Simd, const W: usize>(
    simd: S,
    c: &[f64; W],
    g: &[f64],
    x: &mut [[f64; W]],
) {
    let nv = W / S::F64_LANES;
    assert_eq!(nv * S::F64_LANES, W, "the lanes fill whole vectors");
    let (cv, _) = S::as_simd_f64s(&c[..]);
    for (xi, &gi) in x.iter_mut().zip(g) {
        let gv = simd.splat_f64s(gi);
        let (xv, _) = S::as_mut_simd_f64s(&mut xi[..]);
        for j in 0..nv {
            xv[j] = simd.add_f64s(xv[j], simd.mul_f64s(cv[j], gv));
        }
    }
}

/// Eq. 43 over the lanes, as both fixed-step schemes take it:
/// `A q_{i+1} = Δt² F_i + (2M − Δt² K) q_i + (Δt/2 C − M) q_{i−1}` (`q_next` padded like `q`).
#[inline(always)]
fn displacement_update<S: pulp::Simd, const W: usize>(
    simd: S,
    [b_current, b_previous]: [&BandedMatrix; 2],
    a_factor: &BandedCholesky,
    dt2: f64,
    f: &[[f64; W]],
    [q, q_prev]: [&[[f64; W]]; 2],
    q_next: &mut [[f64; W]],
) {
    let (n, b) = (f.len(), b_current.bandwidth());
    b_current.mul_add_pair_lanes(
        simd,
        1.0,
        PairStart::Scaled(dt2, f),
        q,
        b_previous,
        q_prev,
        &mut q_next[b..b + n],
    );
    a_factor.solve_lanes(simd, q_next);
}

/// The lanes' state at a step, for the observer.
struct LaneState<'a, const W: usize> {
    map: &'a [usize],
    q: &'a [[f64; W]],
    q_dot: &'a [[f64; W]],
    current: &'a [f64; W],
    report: &'a [ForceReport; W],
    noise_torque: &'a [f64; W],
    running: &'a [bool; W],
}

impl<const W: usize> LaneState<'_, W> {
    /// Shows each running lane's [`StepView`] (in node-major order, through `q_nat`, `q_dot_nat`).
    fn show(
        &self,
        observer: &mut impl LaneObserver,
        step: u64,
        time: f64,
        operating_points: &[usize; W],
        q_nat: &mut [f64],
        q_dot_nat: &mut [f64],
    ) {
        for l in (0..W).filter(|&l| self.running[l]) {
            let operating_point = operating_points[l];
            match observer.reads() {
                Some(dofs) => {
                    for &d in dofs {
                        let r = self.map[d];
                        q_nat[d] = self.q[r][l];
                        q_dot_nat[d] = self.q_dot[r][l];
                    }
                }
                None => {
                    for (d, &r) in self.map.iter().enumerate() {
                        q_nat[d] = self.q[r][l];
                        q_dot_nat[d] = self.q_dot[r][l];
                    }
                }
            }
            let view = StepView {
                step,
                time,
                operating_point,
                q: q_nat,
                q_dot: q_dot_nat,
                current: self.current[l],
                forces: self.report[l],
                noise_torque: self.noise_torque[l],
            };
            observer.observe(l, &view);
        }
    }
}

/// Per-lane finiteness check of [`check_finite`], on the lanes still running.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn check_lanes<S: Dynamics, const W: usize>(
    model: &S,
    ord: &Ordering,
    step: u64,
    time: f64,
    q: &[[f64; W]],
    current: &[f64; W],
    report: &[ForceReport; W],
    running: &mut [bool; W],
    outcome: &mut [Result<(), Divergence>],
    lane_q: &mut [f64],
) {
    // Lane by lane the partial sums of `finite_sum`, in its order.
    let mut part = [[0.0; W]; CHECK_SUMS];
    for (i, row) in q.iter().enumerate() {
        let s = &mut part[i % CHECK_SUMS];
        for l in 0..W {
            s[l] += row[l];
        }
    }
    for l in 0..W {
        let sum = combine_sums(&std::array::from_fn(|k| part[k][l]));
        let total = sum + current[l] + report[l].wob + report[l].tob;
        if running[l] && !total.is_finite() {
            for (x, row) in lane_q.iter_mut().zip(q) {
                *x = row[l];
            }
            if let Err(e) = check_finite(model, ord, step, time, lane_q, current[l], &report[l]) {
                outcome[l] = Err(e);
                running[l] = false;
            }
        }
    }
}

impl PaperScheme {
    /// [`PaperScheme::run`] for `W` runs side by side, one noise source per lane, all from the
    /// same `q(0) = q0`, `q̇(0) = q_dot0`: lane `l` is bit-identical to `run` with `noises[l]`.
    /// A lane that diverges stops being observed and reports its [`Divergence`]; the others go on.
    pub fn run_lanes<S: Dynamics, N: NoiseSource, const W: usize>(
        &self,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        super::dispatch::run_lanes(self, model, q0, q_dot0, n_steps, noises, observer)
    }
}

impl super::dispatch::LaneLoop for PaperScheme {
    #[inline(always)]
    fn run_lanes_body<Sm: pulp::Simd, S: Dynamics, N: NoiseSource, const W: usize>(
        &self,
        simd: Sm,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        let n = q0.len();
        let b = self.bandwidth();
        let dt = self.dt;
        let dt2 = dt * dt;
        let motor = model.motor();
        let top_theta = motor.and_then(|(_, d)| d);
        let ord = &self.matrices.ord;
        let map = ord.old_to_new();
        let top_row = top_theta.map(|d| map[d]);

        let mut q = padded::<W>(n, b);
        let mut q_prev = padded::<W>(n, b);
        let mut q_dot = padded::<W>(n, b);
        let mut q_next = padded::<W>(n, b);
        let mut acc = padded::<W>(n, b);
        let mut f = vec![[0.0; W]; n];
        let weights = model.weight_rows::<W>(&map, n);
        for d in 0..n {
            q[map[d] + b] = [q0[d]; W];
            q_dot[map[d] + b] = [q_dot0[d]; W];
        }
        let mut scratch = vec![0.0; 3 * n];
        let (mut q_nat, mut q_dot_nat) = (vec![0.0; n], vec![0.0; n]);
        let mut lane_q = vec![0.0; n];

        let current0 = motor.map_or(0.0, |(td, _)| td.initial_state());
        let mut current = [current0; W];
        let mut current_prev = current;
        let mut noise_torque = [0.0; W];
        let mut report = [ForceReport::default(); W];
        let mut running = [true; W];
        let mut outcome: Vec<Result<(), Divergence>> = (0..W).map(|_| Ok(())).collect();
        for step in 0..=n_steps {
            if observer.stop() {
                return LaneOutcome {
                    lanes: outcome,
                    stopped: true,
                };
            }
            let time = step as f64 * dt;
            let op_index = model.set_point_at_step(step, dt);
            for (t, noise) in noise_torque.iter_mut().zip(noises.iter_mut()) {
                *t = noise.next_torque();
            }
            let weighted = copy_weights(weights.as_deref(), &mut f);
            model.forces_lanes(
                op_index,
                Lanes {
                    map: &map,
                    rows: &q[b..b + n],
                },
                Lanes {
                    map: &map,
                    rows: &q_dot[b..b + n],
                },
                &current,
                &noise_torque,
                &mut f,
                weighted,
                &mut report,
                &mut scratch,
            );
            // q̈ = M⁻¹ (F − C q̇ − K q).
            self.matrices.damping.mul_add_pair_lanes(
                simd,
                -1.0,
                PairStart::Copy(&f),
                &q_dot,
                &self.matrices.stiffness,
                &q,
                &mut acc[b..b + n],
            );
            self.matrices.m_factor.solve_lanes(simd, &mut acc);
            if step == 0 {
                for (((p, &x), &v), &a) in q_prev
                    .as_flattened_mut()
                    .iter_mut()
                    .zip(q.as_flattened())
                    .zip(q_dot.as_flattened())
                    .zip(acc.as_flattened())
                {
                    *p = x - dt * v + 0.5 * dt2 * a;
                }
            }
            // Step 0 checks the start value q₋₁, as the single run does.
            let checked = if step == 0 { &q_prev } else { &q };
            check_lanes(
                model,
                ord,
                step,
                time,
                &checked[b..b + n],
                &current,
                &report,
                &mut running,
                &mut outcome,
                &mut lane_q,
            );
            if !running.iter().any(|&r| r) {
                break;
            }
            if observer.wants(step) {
                let state = LaneState {
                    map: &map,
                    q: &q[b..b + n],
                    q_dot: &q_dot[b..b + n],
                    current: &current,
                    report: &report,
                    noise_torque: &noise_torque,
                    running: &running,
                };
                state.show(
                    observer,
                    step,
                    time,
                    &[op_index; W],
                    &mut q_nat,
                    &mut q_dot_nat,
                );
            }
            if step == n_steps {
                break;
            }

            // Eq. 43: A q_{i+1} = Δt² F_i + (2M − Δt² K) q_i + (Δt/2 C − M) q_{i−1}.
            displacement_update(
                simd,
                [&self.matrices.b_current, &self.matrices.b_previous],
                &self.matrices.a_factor,
                dt2,
                &f,
                [&q, &q_prev],
                &mut q_next,
            );
            // Eq. 51 (leapfrog current) with V_c and φ̇_top at t_i.
            if let Some((td, _)) = &motor {
                let voltage = model.command_voltage(op_index);
                for l in 0..W {
                    let top_speed_i = top_row.map_or(0.0, |r| q_dot[r + b][l]);
                    let current_next = match &td.speed_control {
                        None => {
                            current_prev[l]
                                + 2.0 * dt * td.current_rate(voltage, top_speed_i, current[l])
                        }
                        Some(pi) => pi.euler_step(current[l], voltage - top_speed_i, dt),
                    };
                    current_prev[l] = current[l];
                    current[l] = current_next;
                }
            }
            // Eq. 48: q̇_{i+1} = q̇_i + Δt q̈_i.
            for (v, &a) in q_dot[b..b + n]
                .as_flattened_mut()
                .iter_mut()
                .zip(acc[b..b + n].as_flattened())
            {
                *v += dt * a;
            }
            std::mem::swap(&mut q_prev, &mut q);
            std::mem::swap(&mut q, &mut q_next);
        }
        LaneOutcome {
            lanes: outcome,
            stopped: false,
        }
    }
}

impl super::FixedStep {
    /// `W` runs side by side ([`PaperScheme::run_lanes`], [`super::CentralScheme::run_lanes`]),
    /// each bit-identical to [`super::FixedStep::run`] with its noise source.
    ///
    /// A lane that diverges is run once more on its own to name what diverged: up to the step it
    /// fails at, its values are those of the single run, but a NaN can reach other DOFs of the
    /// batch's lane through the zero couplings between the decoupled field blocks that the
    /// single-vector substitution sweeps apart, so the single run is what names the first
    /// non-finite quantity (a divergence ends an ensemble, so this costs one run at most).
    pub fn run_lanes<S: Dynamics, N: NoiseSource + Clone, const W: usize>(
        &mut self,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        let fresh = noises.clone();
        let mut outcome = match self {
            super::FixedStep::Paper(s) => s.run_lanes(model, q0, q_dot0, n_steps, noises, observer),
            super::FixedStep::Central(s) => {
                s.run_lanes(model, q0, q_dot0, n_steps, noises, observer)
            }
        };
        let kept = observer.lanes_kept().min(W);
        for (l, lane) in outcome.lanes.iter_mut().enumerate().take(kept) {
            if lane.is_err() {
                let mut noise = fresh[l].clone();
                let mut nothing = |_: &StepView<'_>| std::ops::ControlFlow::Continue(());
                *lane = self
                    .run(model, q0, q_dot0, n_steps, &mut noise, &mut nothing)
                    .map(|_| ());
            }
        }
        outcome
    }
}

impl super::CentralScheme {
    /// [`super::CentralScheme::run`] for `W` runs side by side, one noise source per lane, all
    /// from the same `q(0) = q0`, `q̇(0) = q_dot0`: lane `l` is bit-identical to `run` with
    /// `noises[l]`. The band products, the substitution and the implicit columns run over the
    /// lanes; each lane's Newton solve for the bit and motor forces is the single run's own
    /// ([`super::CentralScheme::newton`]). A lane that diverges (or whose Newton fails) stops
    /// being observed and reports its [`Divergence`]; the others go on.
    pub fn run_lanes<S: Dynamics, N: NoiseSource, const W: usize>(
        &mut self,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        super::dispatch::run_lanes(self, model, q0, q_dot0, n_steps, noises, observer)
    }

    /// [`Self::run_lanes`] with a system and a start of its own for each lane: lane `l` is
    /// bit-identical to `run` of `systems[l]` from `starts[l] = (q(0), q̇(0))` with `noises[l]`
    /// (e.g. the points of a stability map, each at its own set point). The systems must share
    /// the scheme's matrices (the scheme is built from one of them), motor and implicit DOFs;
    /// their operating points, command voltages and force laws may differ. Where every lane has
    /// the same system the force laws run over the lanes at once, as in [`Self::run_lanes`];
    /// otherwise lane by lane.
    pub fn run_lanes_each<S: Dynamics, N: NoiseSource, const W: usize>(
        &mut self,
        systems: &[&S; W],
        starts: &[(&[f64], &[f64]); W],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        struct Each<'a, S, N, O, const W: usize> {
            scheme: &'a super::CentralScheme,
            systems: &'a [&'a S; W],
            starts: &'a [(&'a [f64], &'a [f64]); W],
            n_steps: u64,
            noises: &'a mut [N; W],
            observer: &'a mut O,
        }
        impl<S: Dynamics, N: NoiseSource, O: LaneObserver, const W: usize> pulp::WithSimd
            for Each<'_, S, N, O, W>
        {
            type Output = LaneOutcome;
            #[inline(always)]
            fn with_simd<Sm: pulp::Simd>(self, simd: Sm) -> LaneOutcome {
                self.scheme.run_lanes_each_body(
                    simd,
                    self.systems,
                    self.starts,
                    self.n_steps,
                    self.noises,
                    self.observer,
                )
            }
        }
        pulp::Arch::new().dispatch(Each {
            scheme: self,
            systems,
            starts,
            n_steps,
            noises,
            observer,
        })
    }
}

impl super::dispatch::LaneLoop for super::CentralScheme {
    #[inline(always)]
    fn run_lanes_body<Sm: pulp::Simd, S: Dynamics, N: NoiseSource, const W: usize>(
        &self,
        simd: Sm,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        self.run_lanes_each_body(
            simd,
            &[system; W],
            &[(q0, q_dot0); W],
            n_steps,
            noises,
            observer,
        )
    }
}

impl super::CentralScheme {
    #[inline(always)]
    fn run_lanes_each_body<Sm: pulp::Simd, S: Dynamics, N: NoiseSource, const W: usize>(
        &self,
        simd: Sm,
        systems: &[&S; W],
        starts: &[(&[f64], &[f64]); W],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome {
        use super::central::{DriveHistory, NewtonWork};
        use crate::linalg::PaddedVector;
        let system = systems[0];
        // One system for every lane (an ensemble): the force laws over the lanes at once.
        let uniform = systems.iter().all(|s| std::ptr::eq(*s, system));
        let n = starts[0].0.len();
        let b = self.matrices.b_current.bandwidth();
        let (h, h2) = (self.dt, self.dt * self.dt);
        let kk = self.unknowns.len();
        let ns = self.n_system;
        let motor = system.motor();
        let ord = &self.matrices.ord;
        let map = ord.old_to_new();
        let top_row = motor.and_then(|(_, d)| d).map(|d| map[d]);

        // Each lane's start (no noise at t = 0): its single run's.
        let current0 = motor.map_or(0.0, |(td, _)| td.initial_state());
        let op0: [usize; W] = std::array::from_fn(|l| systems[l].set_point_at_step(0, h));
        let mut q = padded::<W>(n, b);
        let mut q_prev = padded::<W>(n, b);
        let mut q_prev2 = padded::<W>(n, b);
        let mut q_next = padded::<W>(n, b);
        let mut vel = padded::<W>(n, b);
        {
            let mut banded = self.matrices.banded();
            let mut start = [(); 3].map(|_| PaddedVector::zeros(n, b));
            for l in 0..W {
                let [qs, qp, qpp] = &mut start;
                let (ql, vl) = starts[l];
                assert_eq!(ql.len(), n, "every lane's start has the scheme's DOFs");
                self.start(&mut banded, systems[l], (ql, vl), [qs, qp, qpp]);
                for r in 0..n {
                    q[r + b][l] = qs.inner()[r];
                    q_prev[r + b][l] = qp.inner()[r];
                    q_prev2[r + b][l] = qpp.inner()[r];
                }
            }
        }
        let mut f = vec![[0.0; W]; n];
        // The weights, copied in once per step (the lanes' common system only).
        let weights = if uniform {
            system.weight_rows::<W>(&map, n)
        } else {
            None
        };
        let mut scratch = vec![0.0; 3 * n];
        let (mut q_nat, mut v_nat) = (vec![0.0; n], vec![0.0; n]);
        let mut lane_q = vec![0.0; n];
        let mut fu = vec![vec![0.0; kk]; W];
        let mut v0 = vec![0.0; kk];
        let mut newton_work = NewtonWork::new(kk, ns);
        let mut drive: [DriveHistory; W] = std::array::from_fn(|l| DriveHistory {
            current_prev: current0,
            top_speed_prev: motor.and_then(|(_, d)| d).map_or(0.0, |d| starts[l].1[d]),
            voltage_prev: systems[l].command_voltage(op0[l]),
            frozen_prev: false,
        });
        let mut current = [current0; W];
        let mut report = [ForceReport::default(); W];
        let mut noise_torque = [0.0; W];
        let mut running = [true; W];
        let mut outcome: Vec<Result<(), Divergence>> = (0..W).map(|_| Ok(())).collect();
        let two_h = 2.0 * h;
        for step in 0..=n_steps {
            if observer.stop() {
                return LaneOutcome {
                    lanes: outcome,
                    stopped: true,
                };
            }
            let time = step as f64 * h;
            let op: [usize; W] = if uniform {
                [system.set_point_at_step(step, h); W]
            } else {
                std::array::from_fn(|l| systems[l].set_point_at_step(step, h))
            };
            // Explicit forces at (q_i, BDF2 velocity).
            let bdf2 = |r: usize, vel: &mut [[f64; W]]| {
                for l in 0..W {
                    vel[r][l] = (3.0 * q[r][l] - 4.0 * q_prev[r][l] + q_prev2[r][l]) / two_h;
                }
            };
            match &self.rate_rows {
                // The other rows keep the last central rates, which nothing reads.
                Some(rows) => rows.iter().for_each(|&r| bdf2(r + b, &mut vel)),
                None => (b..b + n).for_each(|r| bdf2(r, &mut vel)),
            }
            for (t, noise) in noise_torque.iter_mut().zip(noises.iter_mut()) {
                *t = noise.next_torque();
            }
            let (lq, lv) = (
                Lanes {
                    map: &map,
                    rows: &q[b..b + n],
                },
                Lanes {
                    map: &map,
                    rows: &vel[b..b + n],
                },
            );
            if uniform {
                let weighted = copy_weights(weights.as_deref(), &mut f);
                system.explicit_forces_lanes(
                    op[0],
                    lq,
                    lv,
                    &noise_torque,
                    &mut f,
                    weighted,
                    &mut scratch,
                );
            } else {
                S::explicit_forces_lanes_each(
                    systems,
                    &op,
                    lq,
                    lv,
                    &noise_torque,
                    &mut f,
                    &mut scratch,
                );
            }
            displacement_update(
                simd,
                [&self.matrices.b_current, &self.matrices.b_previous],
                &self.matrices.a_factor,
                h2,
                &f,
                [&q, &q_prev],
                &mut q_next,
            );

            // Each lane's Newton on its implicit forces f_u.
            let voltage: [f64; W] = if uniform {
                [system.command_voltage(op[0]); W]
            } else {
                std::array::from_fn(|l| systems[l].command_voltage(op[l]))
            };
            let mut drive_torque = [0.0; W];
            for l in 0..W {
                if !running[l] {
                    continue;
                }
                for (j, &p) in self.positions.iter().enumerate() {
                    v0[j] = (q_next[p + b][l] - q_prev[p + b][l]) / two_h;
                }
                let lanes_q = Lanes {
                    map: &map,
                    rows: &q[b..b + n],
                };
                let solved = self.newton(
                    &motor,
                    step,
                    voltage[l],
                    current0,
                    &drive[l],
                    &v0,
                    &mut fu[l],
                    &mut newton_work,
                    systems[l].implicit_law_lane(op[l], lanes_q, l, &mut scratch),
                );
                match solved {
                    Some((r, c, t)) => {
                        report[l] = r;
                        current[l] = c;
                        drive_torque[l] = t;
                    }
                    None => {
                        running[l] = false;
                        outcome[l] = Err(Divergence {
                            step,
                            time,
                            what: "the implicit bit and motor forces (Newton did not converge)"
                                .to_string(),
                        });
                    }
                }
            }
            // q_{i+1} += Δt² Σ_j f_u,j g_j.
            for (j, col) in self.g.chunks_exact(n).enumerate() {
                let mut c = [0.0; W];
                for l in 0..W {
                    c[l] = h2 * fu[l][j];
                }
                let (lo, hi) = self.g_ranges[j];
                add_scaled_column(simd, &c, &col[lo..hi], &mut q_next[b + lo..b + hi]);
            }
            for l in 0..W {
                report[l].motor_torque = match &motor {
                    Some((td, _)) if td.speed_control.is_none() => td.torque(current[l]),
                    Some(_) => drive_torque[l],
                    None => 0.0,
                };
            }
            check_lanes(
                system,
                ord,
                step,
                time,
                &q_next[b..b + n],
                &current,
                &report,
                &mut running,
                &mut outcome,
                &mut lane_q,
            );
            if !running.iter().any(|&r| r) {
                break;
            }
            if observer.wants(step) {
                // Central velocity q̇_i, for the observer alone (the next step's explicit forces
                // read the extrapolated rates).
                for ((v, &xn), &xp) in vel[b..b + n]
                    .as_flattened_mut()
                    .iter_mut()
                    .zip(q_next[b..b + n].as_flattened())
                    .zip(q_prev[b..b + n].as_flattened())
                {
                    *v = (xn - xp) / two_h;
                }
                let state = LaneState {
                    map: &map,
                    q: &q[b..b + n],
                    q_dot: &vel[b..b + n],
                    current: &current,
                    report: &report,
                    noise_torque: &noise_torque,
                    running: &running,
                };
                state.show(observer, step, time, &op, &mut q_nat, &mut v_nat);
            }
            // Advance.
            for l in 0..W {
                let d = &mut drive[l];
                d.current_prev = current[l];
                // The central rate q̇_i of the top (the observer's, when it is shown).
                d.top_speed_prev =
                    top_row.map_or(0.0, |r| (q_next[r + b][l] - q_prev[r + b][l]) / two_h);
                if let Some(pi) = motor.as_ref().and_then(|(td, _)| td.speed_control.as_ref()) {
                    d.frozen_prev = pi.frozen(current[l], voltage[l] - d.top_speed_prev);
                }
                d.voltage_prev = voltage[l];
            }
            std::mem::swap(&mut q_prev2, &mut q_prev);
            std::mem::swap(&mut q_prev, &mut q);
            std::mem::swap(&mut q, &mut q_next);
        }
        LaneOutcome {
            lanes: outcome,
            stopped: false,
        }
    }
}
