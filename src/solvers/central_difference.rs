//! The paper's central-difference scheme (`paper`), docs/model.md §12.1, eqs. 40–51 and steps 1–12.
//!
//! `A = M + Δt/2 C` and `M` are factored once; each step is two sparse products for eq. 43, two
//! for the acceleration, two sparse triangular solve pairs and the force evaluation, with every
//! buffer allocated before the loop.

use super::storage::{SchemeMatrices, StepAlgebra};
use crate::forces::top_drive::TopDrive;
use crate::linalg::banded::NotPositiveDefinite;
use crate::linalg::{CsrMatrix, Ordering};
use crate::model::{ForceReport, Lanes, Model};
use std::ops::ControlFlow;

/// A second-order system `M q̈ + C q̇ + K q = F(q, q̇, I, t)` driven, optionally, by a DC motor
/// whose current `I` the integrator advances (docs/model.md §9), or by the PI speed controller of
/// §18, whose integral term then takes the current's place (the "command voltage" is then its
/// reference speed). The drill-string [`Model`] is one;
/// tests use single-DOF oscillators through the same integrator and noise code.
pub trait Dynamics {
    /// Mass matrix `M`.
    fn mass(&self) -> &CsrMatrix;
    /// Stiffness matrix `K`.
    fn stiffness(&self) -> &CsrMatrix;
    /// Damping matrix `C`.
    fn damping(&self) -> &CsrMatrix;
    /// The motor and the DOF whose rate it feels, if the system has one.
    fn motor(&self) -> Option<(TopDrive, Option<usize>)>;
    /// Index of the set point in force at step `step` of size `dt`.
    fn set_point_at_step(&self, step: u64, dt: f64) -> usize;
    /// Motor command voltage of set point `index` [V].
    fn command_voltage(&self, index: usize) -> f64;
    /// Evaluates `F` into `f` at set point `index` with random bit torque `noise_torque`.
    fn forces(
        &self,
        index: usize,
        q: &[f64],
        q_dot: &[f64],
        current: f64,
        noise_torque: f64,
        f: &mut [f64],
    ) -> ForceReport;
    /// Human-readable name of a DOF, for divergence messages.
    fn describe_dof(&self, dof: usize) -> String;

    /// The forces that depend on nothing that changes in a run (the drill string's weights,
    /// docs/model.md §6), natural order, when the system's force laws over lanes can take them
    /// as given: a step loop then copies them into `f` in its own numbering once per step
    /// ([`Self::weight_rows`]) and calls [`Self::forces_lanes`] or
    /// [`Self::explicit_forces_lanes`] with `weighted = true`, which add the rest onto them
    /// instead of writing each weight through the DOF map. `None` (the default): the laws over
    /// lanes write every force.
    fn lane_weights(&self) -> Option<&[f64]> {
        None
    }

    /// [`Self::lane_weights`] in every lane of `rows` rows numbered by `map` (`map[d]`: the row
    /// of DOF `d`; other rows zero), or `None`.
    fn weight_rows<const W: usize>(&self, map: &[usize], rows: usize) -> Option<Vec<[f64; W]>> {
        let weights = self.lane_weights()?;
        debug_assert_eq!(weights.len(), map.len(), "one row per DOF");
        let mut out = vec![[0.0; W]; rows];
        for (&g, &r) in weights.iter().zip(map) {
            out[r] = [g; W];
        }
        Some(out)
    }

    /// [`Self::forces`] for `W` states side by side ([`Lanes`]: DOF `d` of lane `l` at
    /// `q.rows[q.map[d]][l]`, `f` in the same numbering), lane by lane bit-identical to `W`
    /// calls of `forces`. With `weighted`, `f` holds [`Self::weight_rows`] on entry (a system
    /// whose [`Self::lane_weights`] is `None` ignores it). The default ignores `weighted` for any
    /// system: it gathers each lane into `scratch` (at least `3n` long) and calls `forces`,
    /// which writes every force (weights included); the drill string
    /// overrides it with force laws written over the lanes.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn forces_lanes<const W: usize>(
        &self,
        index: usize,
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        current: &[f64; W],
        noise_torque: &[f64; W],
        f: &mut [[f64; W]],
        weighted: bool,
        report: &mut [ForceReport; W],
        scratch: &mut [f64],
    ) {
        let _ = weighted;
        each_lane(q, q_dot, f, scratch, |l, qn, vn, fnat| {
            report[l] = self.forces(index, qn, vn, current[l], noise_torque[l], fnat);
        });
    }

    /// [`Self::explicit_forces`] for `W` states side by side ([`Lanes`]), lane by lane
    /// bit-identical (`weighted` as for [`Self::forces_lanes`]); the default gathers each lane
    /// into `scratch` (at least `3n` long).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn explicit_forces_lanes<const W: usize>(
        &self,
        index: usize,
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        noise_torque: &[f64; W],
        f: &mut [[f64; W]],
        weighted: bool,
        scratch: &mut [f64],
    ) {
        let _ = weighted;
        each_lane(q, q_dot, f, scratch, |l, qn, vn, fnat| {
            self.explicit_forces(index, qn, vn, noise_torque[l], fnat);
        });
    }

    /// [`Self::implicit_forces`] at fixed displacements `q`, as a law of the rates `v` alone
    /// (`law(v, f, ∂f/∂v)`): what depends on `q` only is formed once, before the `central`
    /// scheme's Newton iterates of a step evaluate the law (docs/model.md §12.2), with the
    /// values of `implicit_forces` at each. The default calls `implicit_forces`.
    #[inline]
    fn implicit_law<'a>(
        &'a self,
        index: usize,
        q: &'a [f64],
    ) -> impl FnMut(&[f64], &mut [f64], &mut [f64]) -> ForceReport + 'a {
        move |v, f, dfdv| self.implicit_forces(index, q, v, f, dfdv)
    }

    /// [`Self::implicit_law`] for lane `lane` of `W` states side by side ([`Lanes`]); the
    /// default gathers the lane's displacements into `scratch` (at least `n` long), once.
    #[inline]
    fn implicit_law_lane<'a, const W: usize>(
        &'a self,
        index: usize,
        q: Lanes<'a, W>,
        lane: usize,
        scratch: &'a mut [f64],
    ) -> impl FnMut(&[f64], &mut [f64], &mut [f64]) -> ForceReport + 'a {
        let n = q.map.len();
        let qn = &mut scratch[..n];
        for (d, x) in qn.iter_mut().enumerate() {
            *x = q.at(d, lane);
        }
        let qn: &'a [f64] = qn;
        move |v, f, dfdv| self.implicit_forces(index, qn, v, f, dfdv)
    }

    /// [`Self::explicit_forces_lanes`] with a system and a set point of its own for each lane
    /// (`systems[l]` at `index[l]`): lane `l` bit-identical to `systems[l].explicit_forces`.
    /// The default gathers each lane into `scratch` (at least `3n` long) and calls its own
    /// system's law; the drill string runs its laws over the lanes when every system has the
    /// first one's.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn explicit_forces_lanes_each<const W: usize>(
        systems: &[&Self; W],
        index: &[usize; W],
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        noise_torque: &[f64; W],
        f: &mut [[f64; W]],
        scratch: &mut [f64],
    ) where
        Self: Sized,
    {
        each_systems_explicit_forces(systems, index, q, q_dot, noise_torque, f, scratch);
    }

    /// DOFs whose forces depend stiffly on their rates and are solved implicitly by the `central`
    /// scheme (for the drill string: the bit's `u` and `θu`). Default: none.
    fn implicit_dofs(&self) -> Vec<usize> {
        Vec::new()
    }

    /// The DOFs whose rates [`Self::explicit_forces`] reads, when it reads fewer than all: the
    /// `central` scheme then extrapolates only those rates (each a division per step and lane).
    /// Default: `None`, every DOF.
    fn explicit_rate_dofs(&self) -> Option<Vec<usize>> {
        None
    }

    /// Every force except the implicit ones of [`Self::implicit_forces`] and the motor torque.
    /// The default, [`Self::forces`] at zero current, is right for systems without implicit DOFs
    /// whose motor torque is proportional to the current.
    fn explicit_forces(
        &self,
        index: usize,
        q: &[f64],
        q_dot: &[f64],
        noise_torque: f64,
        f: &mut [f64],
    ) {
        self.forces(index, q, q_dot, 0.0, noise_torque, f);
    }

    /// The implicit forces on [`Self::implicit_dofs`] for displacements `q` and the rates `v` of
    /// those DOFs, into `f` (one per implicit DOF) and `∂f/∂v` into `dfdv` (row-major).
    fn implicit_forces(
        &self,
        index: usize,
        q: &[f64],
        v: &[f64],
        f: &mut [f64],
        dfdv: &mut [f64],
    ) -> ForceReport {
        let _ = (index, q, v);
        f.fill(0.0);
        dfdv.fill(0.0);
        ForceReport::default()
    }
}

/// The per-lane defaults of [`Dynamics`]: each lane's displacements and rates gathered into
/// node-major order in `scratch` (at least `3n` long), `force(lane, q, q̇, f)` called, and `f`
/// scattered back into the lanes' numbering.
#[inline]
pub(super) fn each_lane<const W: usize>(
    q: Lanes<'_, W>,
    q_dot: Lanes<'_, W>,
    f: &mut [[f64; W]],
    scratch: &mut [f64],
    mut force: impl FnMut(usize, &[f64], &[f64], &mut [f64]),
) {
    let n = q.map.len();
    let (qn, rest) = scratch.split_at_mut(n);
    let (vn, rest) = rest.split_at_mut(n);
    let fnat = &mut rest[..n];
    for l in 0..W {
        for d in 0..n {
            qn[d] = q.at(d, l);
            vn[d] = q_dot.at(d, l);
        }
        force(l, qn, vn, fnat);
        for (d, &r) in q.map.iter().enumerate() {
            f[r][l] = fnat[d];
        }
    }
}

impl Dynamics for Model {
    fn mass(&self) -> &CsrMatrix {
        &self.matrices.mass
    }
    fn stiffness(&self) -> &CsrMatrix {
        &self.matrices.stiffness
    }
    fn damping(&self) -> &CsrMatrix {
        &self.matrices.damping
    }
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        Some((self.top_drive, self.dofs.top_theta))
    }
    fn set_point_at_step(&self, step: u64, dt: f64) -> usize {
        self.schedule.index_at_step(step, dt)
    }
    fn command_voltage(&self, index: usize) -> f64 {
        self.schedule.point(index).command_voltage
    }
    #[inline]
    fn forces(
        &self,
        index: usize,
        q: &[f64],
        q_dot: &[f64],
        current: f64,
        noise_torque: f64,
        f: &mut [f64],
    ) -> ForceReport {
        Model::forces(
            self,
            &self.schedule.point(index),
            q,
            q_dot,
            current,
            noise_torque,
            f,
        )
    }
    fn describe_dof(&self, dof: usize) -> String {
        self.mesh.describe_dof(dof)
    }
    #[inline(always)]
    fn forces_lanes<const W: usize>(
        &self,
        index: usize,
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        current: &[f64; W],
        noise_torque: &[f64; W],
        f: &mut [[f64; W]],
        weighted: bool,
        report: &mut [ForceReport; W],
        _scratch: &mut [f64],
    ) {
        Model::forces_lanes(
            self,
            &self.schedule.point(index),
            q,
            q_dot,
            current,
            noise_torque,
            (f, weighted),
            report,
        );
    }
    fn lane_weights(&self) -> Option<&[f64]> {
        Some(&self.gravity.vector)
    }
    #[inline(always)]
    fn explicit_forces_lanes_each<const W: usize>(
        systems: &[&Self; W],
        index: &[usize; W],
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        noise_torque: &[f64; W],
        f: &mut [[f64; W]],
        scratch: &mut [f64],
    ) {
        let first = systems[0];
        if systems.iter().all(|s| first.same_explicit_laws(s)) {
            let points: [_; W] = std::array::from_fn(|l| systems[l].schedule.point(index[l]));
            let loads = (
                std::array::from_fn(|l| points[l].hook_load),
                std::array::from_fn(|l| points[l].static_wob),
            );
            first.forces_except_bit_and_motor_lanes_at(loads, q, q_dot, noise_torque, (f, false));
        } else {
            each_systems_explicit_forces(systems, index, q, q_dot, noise_torque, f, scratch);
        }
    }
    fn implicit_dofs(&self) -> Vec<usize> {
        vec![self.dofs.bit_u, self.dofs.bit_theta]
    }
    fn explicit_rate_dofs(&self) -> Option<Vec<usize>> {
        Some(self.explicit_rate_dofs())
    }
    #[inline(always)]
    fn explicit_forces_lanes<const W: usize>(
        &self,
        index: usize,
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        noise_torque: &[f64; W],
        f: &mut [[f64; W]],
        weighted: bool,
        _scratch: &mut [f64],
    ) {
        self.forces_except_bit_and_motor_lanes(
            &self.schedule.point(index),
            q,
            q_dot,
            noise_torque,
            (f, weighted),
        );
    }
    #[inline]
    fn implicit_law_lane<'a, const W: usize>(
        &'a self,
        index: usize,
        q: Lanes<'a, W>,
        lane: usize,
        _scratch: &'a mut [f64],
    ) -> impl FnMut(&[f64], &mut [f64], &mut [f64]) -> ForceReport + 'a {
        let d = &self.dofs;
        let law = self.bit_rock_on(
            &self.schedule.point(index),
            q.at(d.bit_u, lane),
            q.at(d.bit_theta, lane),
        );
        move |v, f, dfdv| law.implicit_into(v, f, dfdv)
    }
    #[inline]
    fn explicit_forces(
        &self,
        index: usize,
        q: &[f64],
        q_dot: &[f64],
        noise_torque: f64,
        f: &mut [f64],
    ) {
        self.forces_except_bit_and_motor(&self.schedule.point(index), q, q_dot, noise_torque, f);
    }
    #[inline]
    fn implicit_forces(
        &self,
        index: usize,
        q: &[f64],
        v: &[f64],
        f: &mut [f64],
        dfdv: &mut [f64],
    ) -> ForceReport {
        self.implicit_law(index, q)(v, f, dfdv)
    }
    #[inline]
    fn implicit_law<'a>(
        &'a self,
        index: usize,
        q: &'a [f64],
    ) -> impl FnMut(&[f64], &mut [f64], &mut [f64]) -> ForceReport + 'a {
        let d = &self.dofs;
        let law = self.bit_rock_on(&self.schedule.point(index), q[d.bit_u], q[d.bit_theta]);
        move |v, f, dfdv| law.implicit_into(v, f, dfdv)
    }
}

/// Source of the random bit torque `w_i` (docs/model.md §10), one value per step.
pub trait NoiseSource {
    /// The bit torque of the next step [N·m].
    fn next_torque(&mut self) -> f64;

    /// Whether the source is identically zero (deterministic runs). Default: false.
    fn is_deterministic(&self) -> bool {
        false
    }
}

/// Deterministic runs: no noise.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoNoise;

impl NoiseSource for NoNoise {
    #[inline]
    fn next_torque(&mut self) -> f64 {
        0.0
    }

    fn is_deterministic(&self) -> bool {
        true
    }
}

/// What an observer sees at each step `i` (after `F_i` is known).
#[derive(Debug, Clone, Copy)]
pub struct StepView<'a> {
    /// Step index i.
    pub step: u64,
    /// `t_i = i Δt` [s].
    pub time: f64,
    /// Index of the operating point in force.
    pub operating_point: usize,
    /// `q_i`, node-major. Where the observer names the DOFs it reads ([`Observer::reads`]), only
    /// those entries are current at this step; the others hold values of an earlier step.
    pub q: &'a [f64],
    /// `q̇_i`, node-major; current entries as for `q`.
    pub q_dot: &'a [f64],
    /// Motor current `I_i` [A].
    pub current: f64,
    /// Forces reported by `F_i`.
    pub forces: ForceReport,
    /// Random bit torque in `F_i` [N·m].
    pub noise_torque: f64,
}

/// Receives every step of a run.
pub trait Observer {
    /// Called at steps 0, 1, …, N. Returning `Break` stops the run.
    fn observe(&mut self, view: &StepView<'_>) -> ControlFlow<()>;

    /// The DOFs whose `q` and `q̇` the observer reads at step `step`, when it reads only a few:
    /// a fixed-step run then fills just those entries of the view it shows (the others are left
    /// as they were and mean nothing), instead of renumbering both whole vectors every step.
    /// `None` (the default): all.
    fn reads(&self, _step: u64) -> Option<&[usize]> {
        None
    }
}

/// An observer `observe` that reads only the DOFs `dofs` except at every `every`-th step, where
/// it reads them all ([`Observer::reads`]): e.g. a run that records whole rows at its output
/// steps and tracks a few channels at every step in between.
pub struct ReadsBetween<F> {
    /// The observer.
    pub observe: F,
    /// What it reads between its full steps.
    pub dofs: Vec<usize>,
    /// Its full steps: the multiples of this (≥ 1).
    pub every: u64,
}

impl<F: FnMut(&StepView<'_>) -> ControlFlow<()>> Observer for ReadsBetween<F> {
    #[inline(always)]
    fn observe(&mut self, view: &StepView<'_>) -> ControlFlow<()> {
        (self.observe)(view)
    }

    #[inline(always)]
    fn reads(&self, step: u64) -> Option<&[usize]> {
        (!step.is_multiple_of(self.every.max(1))).then_some(&self.dofs[..])
    }
}

/// [`Dynamics::explicit_forces_lanes_each`] lane by lane: each lane's own system's
/// `explicit_forces`, gathered through `scratch` (at least `3n` long).
#[inline]
fn each_systems_explicit_forces<S: Dynamics, const W: usize>(
    systems: &[&S; W],
    index: &[usize; W],
    q: Lanes<'_, W>,
    q_dot: Lanes<'_, W>,
    noise_torque: &[f64; W],
    f: &mut [[f64; W]],
    scratch: &mut [f64],
) {
    each_lane(q, q_dot, f, scratch, |l, qn, vn, fnat| {
        systems[l].explicit_forces(index[l], qn, vn, noise_torque[l], fnat);
    });
}

/// Copies a step loop's weights ([`Dynamics::weight_rows`]) into its storage's `f` (`W` lanes a
/// row; a single run has one): whether there were any (the `weighted` of
/// [`Dynamics::forces_lanes`]).
#[inline(always)]
pub(super) fn copy_weights<const W: usize>(
    weights: Option<&[[f64; W]]>,
    f: &mut [[f64; W]],
) -> bool {
    match weights {
        Some(w) => {
            f.copy_from_slice(w);
            true
        }
        None => false,
    }
}

/// Fills the natural-order view `q_nat`, `q_dot_nat` with what `reads` names, or all: DOF `d`
/// from `q(slots[d])` and `q_dot(slots[d])` (a storage's values, or a rate formed from them).
#[inline(always)]
pub(super) fn fill_view(
    reads: Option<&[usize]>,
    slots: &[usize],
    (q, q_dot): (impl Fn(usize) -> f64, impl Fn(usize) -> f64),
    (q_nat, q_dot_nat): (&mut [f64], &mut [f64]),
) {
    match reads {
        Some(dofs) => {
            for &d in dofs {
                q_nat[d] = q(slots[d]);
                q_dot_nat[d] = q_dot(slots[d]);
            }
        }
        None => {
            for ((x, v), &s) in q_nat.iter_mut().zip(q_dot_nat.iter_mut()).zip(slots) {
                *x = q(s);
                *v = q_dot(s);
            }
        }
    }
}

impl<F: FnMut(&StepView<'_>) -> ControlFlow<()>> Observer for F {
    fn observe(&mut self, view: &StepView<'_>) -> ControlFlow<()> {
        self(view)
    }
}

/// A run produced a non-finite value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the solution diverged at t = {time:.6} s (step {step}): {what} is not finite")]
pub struct Divergence {
    /// Step at which it was detected.
    pub step: u64,
    /// Time [s].
    pub time: f64,
    /// The first non-finite quantity (a DOF, the current or a force).
    pub what: String,
}

/// The paper's scheme, factored for one model and step.
///
/// Internally the DOFs are renumbered by reverse Cuthill–McKee so every matrix is banded with a
/// small half-bandwidth (3 for the paper case). The force laws read and write the step loop's own
/// storage through its DOF map (`Dynamics::forces_lanes` over one lane, no gather or scatter);
/// observers see node-major vectors (docs/model.md §2), filled with the DOFs they read.
pub struct PaperScheme {
    pub(super) dt: f64,
    pub(super) matrices: SchemeMatrices,
}

impl std::fmt::Debug for PaperScheme {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PaperScheme")
            .field("dt", &self.dt)
            .field("bandwidth", &self.bandwidth())
            .finish()
    }
}

/// Outcome of a completed run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunEnd {
    /// Steps taken.
    pub steps: u64,
    /// Whether the observer stopped the run early.
    pub stopped_early: bool,
}

impl PaperScheme {
    /// Forms and factors the scheme's matrices for step `dt`.
    pub fn new(system: &impl Dynamics, dt: f64) -> Result<Self, NotPositiveDefinite> {
        Ok(Self {
            dt,
            matrices: SchemeMatrices::new(system, dt)?,
        })
    }

    /// Time step [s].
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Whether single runs use the lane-interleaved storage (docs/model.md §2).
    pub fn uses_interleaved_storage(&self) -> bool {
        self.matrices.interleaved().is_some()
    }

    /// Keeps single runs in the banded storage (the same numbers; to compare the two).
    pub fn keep_banded_storage(&mut self) {
        self.matrices.keep_banded();
    }

    /// Half-bandwidth of the internal ordering.
    pub fn bandwidth(&self) -> usize {
        self.matrices.bandwidth()
    }

    /// Integrates `n_steps` steps from `q(0) = q0`, `q̇(0) = q_dot0`, `I(0) = I(−Δt) = I₀`,
    /// calling `observer` at every step (including step 0). The step loop is compiled for the
    /// machine's vector width at run time ([`pulp::Arch::dispatch`]); the operations are the
    /// same on every machine.
    pub fn run<S: Dynamics, N: NoiseSource, O: Observer>(
        &mut self,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut N,
        observer: &mut O,
    ) -> Result<RunEnd, Divergence> {
        super::dispatch::run(self, model, q0, q_dot0, n_steps, noise, observer)
    }
}

impl super::dispatch::StepLoop for PaperScheme {
    #[inline(always)]
    fn run_body<S: Dynamics>(
        &self,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut impl NoiseSource,
        observer: &mut impl Observer,
    ) -> Result<RunEnd, Divergence> {
        match self.matrices.interleaved() {
            Some(lanes) => self.step_loop(lanes, model, q0, q_dot0, n_steps, noise, observer),
            None => {
                let banded = self.matrices.banded();
                self.step_loop(banded, model, q0, q_dot0, n_steps, noise, observer)
            }
        }
    }
}

impl PaperScheme {
    /// The step loop of [`Self::run`] on the storage `alg`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn step_loop<A: StepAlgebra, S: Dynamics>(
        &self,
        mut alg: A,
        model: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut impl NoiseSource,
        observer: &mut impl Observer,
    ) -> Result<RunEnd, Divergence> {
        let n = q0.len();
        let dt = self.dt;
        let dt2 = dt * dt;
        let motor = model.motor();
        let top_theta = motor.and_then(|(_, d)| d);

        // Natural-order views for observers (the forces read the storage through `slots`).
        let mut q_nat = q0.to_vec();
        let mut q_dot_nat = q_dot0.to_vec();
        let slots: Vec<usize> = (0..n).map(|d| alg.position(d)).collect();
        let top_slot = top_theta.map(|d| slots[d]);
        let mut scratch = vec![0.0; 3 * n];
        // Internal storage.
        let mut q = alg.zeros();
        let mut q_prev = alg.zeros();
        let mut q_dot = alg.zeros();
        let mut q_next = alg.zeros();
        let mut f = alg.zeros();
        let mut acc = alg.zeros();
        alg.gather(q0, &mut q);
        alg.gather(q_dot0, &mut q_dot);
        let weights = model.weight_rows::<1>(&slots, A::values(&f).len());

        let mut current = motor.map_or(0.0, |(td, _)| td.initial_state());
        let mut current_prev = current;
        for step in 0..=n_steps {
            // Steps 10–11 (and 2–3 at t₀): F_i with its noise, then q̈_i.
            let time = step as f64 * dt;
            let op_index = model.set_point_at_step(step, dt);
            let noise_torque = noise.next_torque();
            // The forces of `forces` (bit-identical: `forces_lanes` of one lane), read from and
            // written to the storage.
            let mut reports = [ForceReport::default()];
            let weighted = copy_weights(
                weights.as_deref(),
                A::values_mut(&mut f).as_chunks_mut::<1>().0,
            );
            model.forces_lanes(
                op_index,
                Lanes {
                    map: &slots,
                    rows: A::values(&q).as_chunks::<1>().0,
                },
                Lanes {
                    map: &slots,
                    rows: A::values(&q_dot).as_chunks::<1>().0,
                },
                &[current],
                &[noise_torque],
                A::values_mut(&mut f).as_chunks_mut::<1>().0,
                weighted,
                &mut reports,
                &mut scratch,
            );
            let [report] = reports;
            // q̈_i, and (but at the first and the last step) the linear part of eq. 43, whose two
            // solves a storage may run side by side.
            let fused = step > 0 && step < n_steps;
            if fused {
                alg.acceleration_and_next_displacement(
                    dt2,
                    &f,
                    [&q, &q_dot, &q_prev],
                    &mut acc,
                    &mut q_next,
                );
            } else {
                alg.acceleration(&f, &q, &q_dot, &mut acc);
            }
            if step == 0 {
                // Step 4: q₋₁ = q₀ − Δt q̇₀ + Δt²/2 q̈₀.
                for ((p, &x), (&v, &a)) in A::values_mut(&mut q_prev)
                    .iter_mut()
                    .zip(A::values(&q))
                    .zip(A::values(&q_dot).iter().zip(A::values(&acc)))
                {
                    *p = x - dt * v + 0.5 * dt2 * a;
                }
                let bad = || alg.first_not_finite(&q_prev);
                check_finite_at(model, bad, 0, 0.0, A::values(&q_prev), current, &report)?;
            } else {
                let bad = || alg.first_not_finite(&q);
                check_finite_at(model, bad, step, time, A::values(&q), current, &report)?;
            }
            {
                let (qi, vi) = (A::values(&q), A::values(&q_dot));
                fill_view(
                    observer.reads(step),
                    &slots,
                    (|s| qi[s], |s| vi[s]),
                    (&mut q_nat, &mut q_dot_nat),
                );
            }
            let view = StepView {
                step,
                time,
                operating_point: op_index,
                q: &q_nat,
                q_dot: &q_dot_nat,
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
            if step == n_steps {
                break;
            }

            // Eq. 43: A q_{i+1} = Δt² F_i + (2M − Δt² K) q_i + (Δt/2 C − M) q_{i−1} (at step 0
            // here, once q₋₁ is known).
            if !fused {
                alg.next_displacement(dt2, &f, &q, &q_prev, &mut q_next);
            }
            // Eq. 51 (leapfrog current) with V_c and φ̇_top at t_i (q̇_i, before eq. 48).
            if let Some((td, _)) = &motor {
                let top_speed_i = top_slot.map_or(0.0, |s| A::values(&q_dot)[s]);
                let voltage = model.command_voltage(op_index);
                let current_next = match &td.speed_control {
                    None => {
                        current_prev + 2.0 * dt * td.current_rate(voltage, top_speed_i, current)
                    }
                    // The PI controller's integral (docs/model.md §18): forward Euler, like eq. 48.
                    Some(pi) => pi.euler_step(current, voltage - top_speed_i, dt),
                };
                current_prev = current;
                current = current_next;
            }
            // Eq. 48: q̇_{i+1} = q̇_i + Δt q̈_i.
            for (v, a) in A::values_mut(&mut q_dot).iter_mut().zip(A::values(&acc)) {
                *v += dt * a;
            }
            std::mem::swap(&mut q_prev, &mut q);
            std::mem::swap(&mut q, &mut q_next);
        }
        Ok(RunEnd {
            steps: n_steps,
            stopped_early: false,
        })
    }
}

/// Partial sums of [`finite_sum`]: the entries of `q` taken round-robin into this many sums, so
/// the additions form that many independent chains (and vectorise) instead of one.
pub(crate) const CHECK_SUMS: usize = 8;

/// The sum whose finiteness [`check_finite`] tests: `q`'s entries `i ≡ k (mod 8)` summed in
/// order into `s_k`, then `((s₀ + s₁) + (s₂ + s₃)) + ((s₄ + s₅) + (s₆ + s₇))`. Any association
/// is finite only if every term is; this one costs an eighth of the latency of one chain.
#[inline(always)]
pub(crate) fn finite_sum(q: &[f64]) -> f64 {
    let mut s = [0.0f64; CHECK_SUMS];
    let chunks = q.chunks_exact(CHECK_SUMS);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..CHECK_SUMS {
            s[k] += c[k];
        }
    }
    for (k, &x) in rest.iter().enumerate() {
        s[k] += x;
    }
    combine_sums(&s)
}

/// The fixed pairing of the partial sums of [`finite_sum`].
#[inline(always)]
pub(crate) fn combine_sums(s: &[f64; CHECK_SUMS]) -> f64 {
    ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]))
}

/// Detects NaN/Inf: a sum is finite only if every term is, so the full scan runs only on failure.
#[inline]
pub(crate) fn check_finite(
    model: &impl Dynamics,
    ord: &Ordering,
    step: u64,
    time: f64,
    q: &[f64],
    current: f64,
    report: &ForceReport,
) -> Result<(), Divergence> {
    let bad = || q.iter().position(|x| !x.is_finite()).map(|k| ord.old(k));
    check_finite_at(model, bad, step, time, q, current, report)
}

/// [`check_finite`] of the values `q` of any storage, `bad()` the first DOF (natural order)
/// whose value is not finite (asked only when the check fails).
#[inline]
pub(crate) fn check_finite_at(
    model: &impl Dynamics,
    bad: impl FnOnce() -> Option<usize>,
    step: u64,
    time: f64,
    q: &[f64],
    current: f64,
    report: &ForceReport,
) -> Result<(), Divergence> {
    let sum: f64 = finite_sum(q) + current + report.wob + report.tob;
    if sum.is_finite() {
        return Ok(());
    }
    let what = if let Some(d) = bad() {
        model.describe_dof(d)
    } else if !current.is_finite() {
        "the motor current".to_string()
    } else if !report.wob.is_finite() {
        "the weight on bit".to_string()
    } else if !report.tob.is_finite() {
        "the torque on bit".to_string()
    } else {
        // All finite individually but the sum overflowed: values beyond ~1e308.
        "the solution (overflow)".to_string()
    };
    Err(Divergence { step, time, what })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The finiteness sum: exact on small integers (every association agrees there), the
    /// defining order on rounding-sensitive values, and non-finite whenever one entry is.
    #[test]
    fn finite_sum_is_its_definition_and_catches_every_bad_entry() {
        for n in [0usize, 1, 7, 8, 9, 106, 213] {
            let q: Vec<f64> = (1..=n).map(|i| i as f64).collect();
            assert_eq!(finite_sum(&q), (n * (n + 1) / 2) as f64, "n = {n}");
            let r: Vec<f64> = (0..n).map(|i| 1.0 / (i as f64 + 0.3)).collect();
            let mut s = [0.0; CHECK_SUMS];
            for (i, &x) in r.iter().enumerate() {
                s[i % CHECK_SUMS] += x;
            }
            let want = ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]));
            assert_eq!(finite_sum(&r).to_bits(), want.to_bits(), "n = {n}");
            for at in 0..n {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let mut b = r.clone();
                    b[at] = bad;
                    assert!(!finite_sum(&b).is_finite(), "n = {n}, {bad} at {at}");
                }
            }
        }
    }
}
