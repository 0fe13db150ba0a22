//! Random response without sampling: the linearised covariance of docs/model.md §19.
//!
//! The Monte Carlo integrates the paper scheme (§12.1) at the case's step; [`run_covariance`]
//! propagates the exact covariance of that scheme's tangent map along the deterministic run
//! (`S₀ = 0`), `P_{i+1} = Φ_i P_i Φ_iᵀ + (2π S₀/Δt) c cᵀ` ([`discrete`]), with the analytic
//! Jacobians of every force law ([`jacobian`]: bit–rock with the formation term, unbalance, wall
//! contact, the DC motor's current, a static geometric stiffness). So in the linear regime it
//! agrees with the Monte Carlo to sampling error at any step, converges as the scheme does under
//! step refinement (first order), and scales σ ∝ √S₀ exactly (tests/covariance_drill.rs).
//! The deterministic run is integrated twice: first for its switching (stick, bounce, wall: the
//! [`Validity`] of `summary.json`) and the pattern of the time-varying Jacobian, then alongside
//! the recursion. Cost: `O(s m²)` per step for the `m = 3n + 2` states and `s` reads, as blocked
//! matrix products in the frame rotating with the modes ([`discrete::Recursion`]; under half the
//! CPU time of the recursion without it, [`run_covariance_reference`], kept as the reference):
//! seconds for a short run, minutes for the paper's 80 s (docs/model.md §19 on the faster routes
//! measured and refused). [`Modes`] can restrict the recursion
//! to the slow modes of `L`, but on the paper case that is not converged (docs/model.md §19), so
//! every caller keeps [`Modes::All`].
//!
//! `--stationary` ([`CovarianceRequest::stationary`]): the final revolution of the bit is taken
//! as periodic; its monodromy `Φ_T` and noise covariance `Q_T` give `P = Φ_T P Φ_Tᵀ + Q_T`,
//! solved through the eigendecomposition of `Φ_T` ([`periodic_lyapunov`]; neutral multipliers,
//! the string's mean-angle drift, left out). About 7 s for the paper case.
//!
//! [`control`]: the control-variate Monte Carlo, every sample paired with its linear response on
//! the same noise. [`ltv`] keeps the continuous-time low-rank core (eigenbasis, ETD2RK, Lyapunov)
//! with its closed-form tests (tests/covariance.rs); the drill-string driver no longer uses it.

pub mod blocked;
pub mod control;
pub mod discrete;
pub mod jacobian;
pub mod ltv;

use crate::case::{GeometricStiffness, IntegratorKind};
use crate::model::Model;
use crate::monte_carlo::{DrillStringProbe, McWindow, Probe, rows_in_window};
use crate::output::Window;
use crate::simulation::{RunError, RunRequest, check_request, initial_velocity};
use crate::solvers::stability::StabilityLimits;
use crate::solvers::{FixedStep, NoNoise, StaticState, StepView, solve_static};
use discrete::Recursion;
pub use discrete::TangentMap;
use faer::{Mat, c64};
use jacobian::{ForceJacobian, bit_rock_gradient, force_jacobian};
use ltv::LtvError;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering as AtomicOrdering};
use std::time::Instant;

/// A linear-covariance run.
#[derive(Debug, Clone, PartialEq)]
pub struct CovarianceRequest {
    /// The deterministic run (duration, step, integrator, output interval, windows).
    pub run: RunRequest,
    /// Noise intensity S₀ [(N·m)²·s].
    pub s0: f64,
    /// The periodic steady state at the final operating point instead of the transient.
    pub stationary: bool,
    /// The modes of the tangent map's constant part the covariance is propagated in.
    pub modes: Modes,
}

/// The modal basis of the covariance recursion (docs/model.md §19).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Modes {
    /// Every mode of `L`: the exact recursion (the reference).
    All,
    /// The modes of `L` whose rate `|ln λ| / Δt` is at most this [rad/s].
    Cutoff(f64),
}

impl Modes {
    /// The indices of the kept modes of `map`, ascending.
    pub fn keep(&self, map: &TangentMap) -> Vec<usize> {
        match *self {
            Modes::All => (0..map.m).collect(),
            Modes::Cutoff(w) => map
                .mode_rates()
                .iter()
                .enumerate()
                .filter(|(_, r)| **r <= w)
                .map(|(i, _)| i)
                .collect(),
        }
    }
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
    /// Deterministic response per (row, channel) of [`crate::monte_carlo::MC_CHANNELS`] (the mean to first order).
    pub mean: Vec<f64>,
    /// Linear standard deviation per (row, channel).
    pub std: Vec<f64>,
    /// Window figures (standard errors 0).
    pub windows: Vec<McWindow>,
    /// Where the linearisation is doubtful.
    pub validity: Validity,
    /// States of the linearised system.
    pub states: usize,
    /// Modes the covariance was propagated in (`states` for [`Modes::All`]).
    pub modes: usize,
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

/// Per-window counters of the deterministic response's switching.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    steps: u64,
    stick: u64,
    bounce: u64,
    wall: u64,
}

/// The dense static geometric stiffness `K_G` of operating point `op` (row-major `n × n`): the
/// force law `−K_G q` is linear in `q`, so its columns are the force of the unit vectors.
fn static_geometric_stiffness(model: &Model, static_wob: f64) -> Vec<f64> {
    let n = model.n_dofs();
    let mut k = vec![0.0; n * n];
    let mut e = vec![0.0; n];
    let mut f = vec![0.0; n];
    for j in 0..n {
        e[j] = 1.0;
        f.fill(0.0);
        model.geometric.add_to(static_wob, &e, &mut f);
        e[j] = 0.0;
        for i in 0..n {
            k[i * n + j] = -f[i];
        }
    }
    k
}

/// Checks that the covariance can follow `run` on `model` (the paper integrator; no dynamic
/// geometric stiffness; a static one only at a constant hook load).
pub fn check_covariance_request(model: &Model, run: &RunRequest) -> Result<(), CovarianceError> {
    if model.top_drive.speed_control.is_some() {
        return Err(CovarianceError::Integrator(
            "the linear covariance linearises the DC motor of docs/model.md §9 only; the PI \
             speed controller of §18 (`control = \"pi_speed\"`) is not supported"
                .to_string(),
        ));
    }
    if run.integrator != IntegratorKind::Paper {
        return Err(CovarianceError::Integrator(format!(
            "integrator `{}`: the linear covariance is the tangent map of the paper scheme \
             (docs/model.md §19); use --integrator paper (the Monte Carlo to compare with must \
             use it too)",
            run.integrator.name()
        )));
    }
    match model.geometric.mode() {
        GeometricStiffness::Off => {}
        GeometricStiffness::Dynamic => {
            return Err(CovarianceError::Integrator(
                "geometric_stiffness = \"dynamic\": its Jacobian couples every lateral and axial \
                 DOF of the collar at every step, which the covariance does not propagate; use \
                 \"static\" or \"off\""
                    .into(),
            ));
        }
        GeometricStiffness::Static => {
            let w0 = model.schedule.initial().static_wob;
            if model.schedule.points().iter().any(|p| p.static_wob != w0)
                || model.schedule.has_ramps()
            {
                return Err(CovarianceError::Integrator(
                    "geometric_stiffness = \"static\" with a change of the hook load: the \
                     covariance keeps K_G of the initial set point; use a constant hook load"
                        .into(),
                ));
            }
        }
    }
    Ok(())
}

/// The Jacobian of step `step` into `g` (row-major `writes × reads`, minus `g_const`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn jacobian_block(
    model: &Model,
    op: &crate::operation::OperatingPoint,
    q: &[f64],
    q_dot: &[f64],
    jac: &mut ForceJacobian,
    wpos: &[usize],
    rpos: &[usize],
    n: usize,
    s: usize,
    g_const: &[f64],
    g: &mut [f64],
) {
    force_jacobian(model, op, q, q_dot, jac);
    g.copy_from_slice(g_const);
    for v in g.iter_mut() {
        *v = -*v;
    }
    for &(i, j, val) in &jac.dq {
        let (a, b) = (wpos[i], rpos[j]);
        debug_assert!(a != usize::MAX && b != usize::MAX);
        g[a * s + b] += val;
    }
    for &(i, j, val) in &jac.dv {
        let (a, b) = (wpos[i], rpos[2 * n + j]);
        debug_assert!(a != usize::MAX && b != usize::MAX);
        g[a * s + b] += val;
    }
}

/// Output maps of the seven channels: (state, coefficient) lists.
pub(crate) type ChannelMaps = [Vec<(usize, f64)>; 7];

/// The output maps of the channels of [`crate::monte_carlo::MC_CHANNELS`] at a state of the deterministic run, as
/// (state, coefficient) lists of the tangent state (`δq` at `d`, `δq̇` at `2n + d`).
pub(crate) fn output_maps(
    model: &Model,
    op: &crate::operation::OperatingPoint,
    q: &[f64],
    q_dot: &[f64],
    out: &mut [Vec<(usize, f64)>; 7],
) {
    let n = model.n_dofs();
    let d = model.dofs;
    for o in out.iter_mut() {
        o.clear();
    }
    out[0].push((2 * n + d.bit_theta, 1.0));
    if let Some(t) = d.top_theta {
        out[1].push((2 * n + t, 1.0));
    }
    out[2].push((d.bit_u, 1.0));
    if let Some((a, b)) = d.bit_lateral {
        out[3].push((a, 1.0));
        out[4].push((b, 1.0));
    }
    let g = if op.off_bottom {
        jacobian::BitRockGradient::default()
    } else {
        bit_rock_gradient(
            model,
            op,
            q[d.bit_u],
            q_dot[d.bit_u],
            q[d.bit_theta],
            q_dot[d.bit_theta],
        )
    };
    let idx = [d.bit_u, 2 * n + d.bit_u, d.bit_theta, 2 * n + d.bit_theta];
    for (ch, grad) in [(5, g.dwob), (6, g.dtob)] {
        for (&i, c) in idx.iter().zip(grad) {
            if c != 0.0 {
                out[ch].push((i, c));
            }
        }
    }
}

/// The real output maps of every channel with unit coefficients on every state it may read:
/// which components the outputs touch (so which blocks the recursion keeps).
fn structural_outputs(model: &Model, basis: &blocked::RealBasis) -> Vec<Vec<f64>> {
    let n = model.n_dofs();
    let d = model.dofs;
    let mut lists: Vec<Vec<(usize, f64)>> = vec![
        vec![(2 * n + d.bit_theta, 1.0)],
        vec![(d.bit_u, 1.0)],
        vec![
            (d.bit_u, 1.0),
            (2 * n + d.bit_u, 1.0),
            (d.bit_theta, 1.0),
            (2 * n + d.bit_theta, 1.0),
        ],
    ];
    if let Some(t) = d.top_theta {
        lists.push(vec![(2 * n + t, 1.0)]);
    }
    if let Some((a, b)) = d.bit_lateral {
        lists.push(vec![(a, 1.0)]);
        lists.push(vec![(b, 1.0)]);
    }
    lists
        .iter()
        .map(|h| {
            let mut out = vec![0.0; basis.m];
            basis.project_output(h, &mut out);
            out
        })
        .collect()
}

/// What the deterministic pass gives the covariance and the control variate: the response, its
/// switching, and the tangent map with the pattern of its time-varying Jacobian.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The static state.
    pub static_state: StaticState,
    /// The scheme's stability limits.
    pub limits: StabilityLimits,
    /// Deterministic channels per (row, channel).
    pub mean: Vec<f64>,
    counts: Vec<Counts>,
    /// The tangent map.
    pub map: TangentMap,
    /// Row of `G` of each DOF (`usize::MAX` if none).
    pub wpos: Vec<usize>,
    /// Column of `G` of each tangent-state entry (`usize::MAX` if none).
    pub rpos: Vec<usize>,
    /// The constant part of `G` folded into the map.
    pub g_const: Vec<f64>,
    /// Wall-clock time of the deterministic pass [s].
    pub deterministic_time_s: f64,
    /// The Jacobians and output maps of every step, kept from the deterministic pass when they
    /// fit in [`REPLAY_LIMIT_BYTES`], so the recursion needs no second pass.
    pub replay: Option<Replay>,
}

/// Largest record of the deterministic pass kept for the recursion (beyond it the run is
/// integrated a second time alongside the recursion).
pub const REPLAY_LIMIT_BYTES: usize = 1 << 29;

/// [`REPLAY_LIMIT_BYTES`], or `DRILLSIM_REPLAY_LIMIT_BYTES` when set (for tests of the path
/// without a record).
fn replay_limit_bytes() -> usize {
    std::env::var("DRILLSIM_REPLAY_LIMIT_BYTES")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(REPLAY_LIMIT_BYTES)
}

/// The force Jacobians of every step and the output maps of every output row, as the
/// deterministic pass found them, in parts of a whole number of output intervals: each part is
/// set once, when the pass has gone through it, so a recursion on another thread can follow the
/// pass part by part (docs/model.md §19 "The deterministic pass beside the recursion").
#[derive(Debug, Clone)]
pub struct Replay {
    /// Steps per part (a multiple of the output interval).
    part_steps: usize,
    /// Steps between output rows.
    every: usize,
    parts: Vec<std::sync::OnceLock<ReplayPart>>,
}

/// The record of steps `k · part_steps ..` up to the next part.
#[derive(Debug, Clone, Default)]
struct ReplayPart {
    /// Start of each step's entries in `entries` (one more than the steps).
    offsets: Vec<usize>,
    /// `(DOF written, tangent-state entry read, value)`: the displacement derivatives of a step
    /// then its rate derivatives, as [`jacobian::force_jacobian`] lists them.
    entries: Vec<(u32, u32, f64)>,
    /// The output maps of the part's output rows.
    maps: Vec<ChannelMaps>,
}

impl ReplayPart {
    fn bytes(&self) -> usize {
        self.entries.len() * std::mem::size_of::<(u32, u32, f64)>()
            + self.offsets.len() * 8
            + self.maps.len() * 7 * 64
    }
}

/// Steps per part of the record, about (rounded up to whole output intervals).
const REPLAY_PART_STEPS: usize = 2048;

impl Replay {
    /// An empty record for `n_steps` steps with an output row every `every` steps.
    fn new(n_steps: u64, every: u64) -> Self {
        let every = every.max(1) as usize;
        let part_steps = REPLAY_PART_STEPS.div_ceil(every) * every;
        let parts = (0..n_steps as usize / part_steps + 1)
            .map(|_| std::sync::OnceLock::new())
            .collect();
        Self {
            part_steps,
            every,
            parts,
        }
    }

    /// The part holding step `i`.
    fn part(&self, i: usize) -> &ReplayPart {
        self.parts[i / self.part_steps]
            .get()
            .expect("the deterministic pass has recorded this step")
    }

    /// Whether the pass has recorded the part holding step `i` (its Jacobian and, at an output
    /// step, its output maps).
    fn has(&self, i: u64) -> bool {
        self.parts
            .get(i as usize / self.part_steps)
            .is_some_and(|p| p.get().is_some())
    }

    /// `G` of step `i` (row-major `writes × reads`, without the constant part): the same sums
    /// as [`jacobian_block`].
    fn jacobian(
        &self,
        i: usize,
        wpos: &[usize],
        rpos: &[usize],
        s: usize,
        g_const: &[f64],
        g: &mut [f64],
    ) {
        g.copy_from_slice(g_const);
        for v in g.iter_mut() {
            *v = -*v;
        }
        let (part, k) = (self.part(i), i % self.part_steps);
        for &(a, b, val) in &part.entries[part.offsets[k]..part.offsets[k + 1]] {
            g[wpos[a as usize] * s + rpos[b as usize]] += val;
        }
    }

    /// The output maps of output row `row`.
    fn maps(&self, row: usize) -> &ChannelMaps {
        let i = row * self.every;
        &self.part(i).maps[(i % self.part_steps) / self.every]
    }

    /// Every output row's maps in order.
    fn all_maps(&self) -> impl Iterator<Item = &ChannelMaps> {
        self.parts
            .iter()
            .flat_map(|p| p.get().expect("the record is complete").maps.iter())
    }
}

/// Runs the deterministic response of `model` under `run` from the static state, calling
/// `observer` at every step.
pub fn integrate_deterministic(
    model: &Model,
    run: &RunRequest,
    static_state: &StaticState,
    observer: &mut dyn FnMut(&StepView<'_>),
) -> Result<(), CovarianceError> {
    integrate_deterministic_until(model, run, static_state, observer, &AtomicBool::new(false))
}

/// [`integrate_deterministic`] that can be stopped: raising `stop` (e.g. on Ctrl-C) ends the run
/// at its next step with [`RunError::Interrupted`].
pub fn integrate_deterministic_until(
    model: &Model,
    run: &RunRequest,
    static_state: &StaticState,
    observer: &mut dyn FnMut(&StepView<'_>),
    stop: &AtomicBool,
) -> Result<(), CovarianceError> {
    let q_dot0 = initial_velocity(model);
    let mut obs = |v: &StepView<'_>| {
        if stop.load(AtomicOrdering::Relaxed) {
            return ControlFlow::Break(());
        }
        observer(v);
        ControlFlow::Continue(())
    };
    let end = FixedStep::new(run.integrator, model, run.dt)
        .map_err(|e| RunError::Numerical(e.to_string()))?
        .run(
            model,
            &static_state.q0,
            &q_dot0,
            run.n_steps(),
            &mut NoNoise,
            &mut obs,
        )
        .map_err(|div| CovarianceError::Diverged(div.to_string()))?;
    if end.stopped_early && stop.load(AtomicOrdering::Relaxed) {
        return Err(RunError::Interrupted {
            time_s: end.steps as f64 * run.dt,
        }
        .into());
    }
    Ok(())
}

/// The deterministic pass and the tangent map of `model` under `run` (docs/model.md §19).
pub fn setup(model: &Model, run: &RunRequest) -> Result<Setup, CovarianceError> {
    setup_until(model, run, &AtomicBool::new(false))
}

/// [`setup`] that can be stopped (see [`integrate_deterministic_until`]).
pub fn setup_until(
    model: &Model,
    run: &RunRequest,
    stop: &AtomicBool,
) -> Result<Setup, CovarianceError> {
    let record = Replay::new(run.n_steps(), run.output_every());
    let (mut setup, kept, _) = deterministic_pass(model, run, stop, &record, &mut |_| {}, &|| {})?;
    setup.replay = kept.then_some(record);
    Ok(setup)
}

/// A tangent map with the rows of its writes (`wpos`, per DOF) and columns of its reads (`rpos`,
/// per tangent-state entry) in `G`, and `G`'s constant part.
type TangentParts = (TangentMap, Vec<usize>, Vec<usize>, Vec<f64>);

/// Which force-law entries the time-varying Jacobian has: the DOFs it writes, the tangent-state
/// entries it reads (always the bit's `u`, `θ` and their rates first), and the constant part of
/// the bit's `∂WOB/∂u`, `∂WOB/∂u̇` folded into the map.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Pattern {
    writes: Vec<usize>,
    reads: Vec<usize>,
    g_const_bit: (f64, f64),
}

impl Pattern {
    fn new(
        model: &Model,
        entries: &std::collections::BTreeSet<(usize, usize)>,
        g_const_bit: (f64, f64),
    ) -> Self {
        let (n, d) = (model.n_dofs(), model.dofs);
        let mut writes: Vec<usize> = vec![d.bit_u, d.bit_theta];
        let mut reads: Vec<usize> =
            vec![d.bit_u, 2 * n + d.bit_u, d.bit_theta, 2 * n + d.bit_theta];
        for &(i, j) in entries {
            if !writes.contains(&i) {
                writes.push(i);
            }
            if !reads.contains(&j) {
                reads.push(j);
            }
        }
        Self {
            writes,
            reads,
            g_const_bit,
        }
    }

    /// The tangent map with this pattern, and the positions of its writes and reads in `G` and
    /// `G`'s constant part.
    fn tangent_map(
        &self,
        model: &Model,
        run: &RunRequest,
    ) -> Result<TangentParts, CovarianceError> {
        let (n, d) = (model.n_dofs(), model.dofs);
        let (writes, reads) = (&self.writes, &self.reads);
        let (r, s) = (writes.len(), reads.len());
        let mut wpos = vec![usize::MAX; n];
        for (k, &w) in writes.iter().enumerate() {
            wpos[w] = k;
        }
        let mut rpos = vec![usize::MAX; 3 * n + 2];
        for (k, &x) in reads.iter().enumerate() {
            rpos[x] = k;
        }
        let mut g_const = vec![0.0; r * s];
        g_const[wpos[d.bit_u] * s + rpos[d.bit_u]] = self.g_const_bit.0;
        g_const[wpos[d.bit_u] * s + rpos[2 * n + d.bit_u]] = self.g_const_bit.1;
        let k_g = if model.geometric.is_off() {
            Vec::new()
        } else {
            static_geometric_stiffness(model, model.schedule.initial().static_wob)
        };
        let map = TangentMap::new(
            model,
            run.dt,
            writes.clone(),
            reads.clone(),
            g_const.clone(),
            &k_g,
        )?;
        Ok((map, wpos, rpos, g_const))
    }
}

/// The deterministic pass (pass 1): the response, its switching, the pattern of the
/// Jacobians and the tangent map, recording every step's Jacobian and every output row's maps
/// into `record` part by part while they fit in [`REPLAY_LIMIT_BYTES`] (the returned flag says
/// whether all did). `on_first` is given the pattern of step 0's Jacobian as soon as the pass
/// has it, so a recursion can start on it before the pass ends (the pattern of the whole pass,
/// in `Setup::map`, can only be larger). `on_grow` is called when a later step's Jacobian has an
/// entry step 0's had not, before the part holding that step is published.
fn deterministic_pass(
    model: &Model,
    run: &RunRequest,
    stop: &AtomicBool,
    record: &Replay,
    on_first: &mut dyn FnMut(&Pattern),
    on_grow: &dyn Fn(),
) -> Result<(Setup, bool, Pattern), CovarianceError> {
    check_covariance_request(model, run)?;
    let limits = check_request(model, run)?;
    let static_state = solve_static(model, model.schedule.initial())
        .map_err(|e| RunError::Numerical(e.to_string()))?;
    let n = model.n_dofs();
    let n_steps = run.n_steps();
    let every = run.output_every();
    let rows = (n_steps / every) as usize + 1;
    let d = model.dofs;
    let clearance = model.wall.clearance;
    let omega_end: Vec<f64> = run
        .windows
        .iter()
        .map(|w| model.schedule.at(w.t1).desired_speed)
        .collect();
    let start = Instant::now();
    let mut mean = vec![0.0; rows * 7];
    let mut touched = vec![false; model.lateral_nodes.len()];
    let mut counts = vec![Counts::default(); run.windows.len()];
    let mut pattern = std::collections::BTreeSet::new();
    let mut seen: Vec<(usize, usize)> = Vec::new();
    let mut jac = ForceJacobian::new();
    let mut g_const_bit = (0.0, 0.0);
    let replay_limit = replay_limit_bytes();
    let part_steps = record.part_steps as u64;
    let (mut part, mut published_bytes, mut recording) = (ReplayPart::default(), 0usize, true);
    let publish = |part: &mut ReplayPart, k: usize| {
        let mut done = std::mem::take(part);
        done.offsets.push(done.entries.len());
        record.parts[k]
            .set(done)
            .expect("each part of the record is set once");
    };
    let mut out_maps: ChannelMaps = Default::default();
    let probe = DrillStringProbe::new(model);
    integrate_deterministic_until(
        model,
        run,
        &static_state,
        &mut |v: &StepView<'_>| {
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
            let op = model.schedule.point(v.operating_point);
            force_jacobian(model, &op, v.q, v.q_dot, &mut jac);
            // The pattern rarely changes from step to step: look before inserting.
            let known = seen.len();
            for &(i, j, _) in &jac.dq {
                if !seen.contains(&(i, j)) {
                    seen.push((i, j));
                    pattern.insert((i, j));
                }
            }
            for &(i, j, _) in &jac.dv {
                if !seen.contains(&(i, 2 * n + j)) {
                    seen.push((i, 2 * n + j));
                    pattern.insert((i, 2 * n + j));
                }
            }
            if v.step > 0 && seen.len() > known {
                on_grow();
            }
            if recording {
                if v.step > 0 && v.step.is_multiple_of(part_steps) {
                    published_bytes += part.bytes();
                    publish(&mut part, (v.step / part_steps - 1) as usize);
                }
                if v.step < n_steps {
                    part.offsets.push(part.entries.len());
                    for &(i, j, val) in &jac.dq {
                        part.entries.push((i as u32, j as u32, val));
                    }
                    for &(i, j, val) in &jac.dv {
                        part.entries.push((i as u32, (2 * n + j) as u32, val));
                    }
                }
                if v.step.is_multiple_of(every) {
                    output_maps(model, &op, v.q, v.q_dot, &mut out_maps);
                    part.maps.push(out_maps.clone());
                }
                if published_bytes + part.bytes() > replay_limit {
                    recording = false;
                    part = ReplayPart::default();
                }
            }
            if v.step == 0 {
                let g = bit_rock_gradient(model, &op, v.q[d.bit_u], v.q_dot[d.bit_u], 0.0, 0.0);
                if g.in_contact && !op.off_bottom {
                    g_const_bit = (-model.rock.stiffness, -model.rock.damping);
                }
                on_first(&Pattern::new(model, &pattern, g_const_bit));
            }
            if v.step.is_multiple_of(every) {
                let r = (v.step / every) as usize;
                probe.record(v, &mut mean[r * 7..(r + 1) * 7]);
            }
        },
        stop,
    )?;
    if recording {
        publish(&mut part, (n_steps / part_steps) as usize);
    }
    let deterministic_time_s = start.elapsed().as_secs_f64();

    // The tangent map: writes and reads of the time-varying Jacobian (always the bit's u, θ).
    let pattern = Pattern::new(model, &pattern, g_const_bit);
    let (map, wpos, rpos, g_const) = pattern.tangent_map(model, run)?;
    let setup = Setup {
        static_state,
        limits,
        mean,
        counts,
        map,
        wpos,
        rpos,
        g_const,
        deterministic_time_s,
        replay: None,
    };
    Ok((setup, recording, pattern))
}

/// How the recursion beside the deterministic pass ended.
enum Beside {
    /// σ of every output row and channel.
    Done(Vec<f64>),
    /// Stopped (`stop` raised) after this many steps.
    Stopped(u64),
    /// Not taken (one thread, or the record or the pattern of step 0 did not hold): the
    /// recursion is to run after the pass.
    GaveUp,
}

/// The deterministic pass with the transient recursion beside it (docs/model.md §19 "The
/// deterministic pass beside the recursion"): a second thread builds the tangent map on the
/// pattern of step 0 and steps the recursion alone, a pass at a time as the record's parts
/// arrive; when the pass ends with the same pattern and a whole record, the recursion goes on
/// from there on two threads. The passes are the same as in one run after the pass, so σ is
/// bit-identical to it. Where the pattern grew (a node reached the wall after step 0) or the
/// record outgrew its limit, the recursion's work is dropped and `GaveUp` returned.
fn pass_beside_recursion(
    model: &Model,
    req: &CovarianceRequest,
    stop: &AtomicBool,
) -> Result<(Setup, Beside, f64), CovarianceError> {
    use std::sync::OnceLock;
    use std::time::Duration;
    let run = &req.run;
    let n_steps = run.n_steps();
    let every = run.output_every();
    let rows = (n_steps / every) as usize + 1;
    let record = Replay::new(n_steps, every);
    let first: OnceLock<Pattern> = OnceLock::new();
    let (pass_done, give_up) = (AtomicBool::new(false), AtomicBool::new(false));
    let nap = Duration::from_micros(50);
    let (pass, outcome, beside_time_s) = std::thread::scope(|scope| {
        let (record, first, pass_done, give_up) = (&record, &first, &pass_done, &give_up);
        let beside = scope.spawn(move || -> Beside {
            let pattern = loop {
                if let Some(p) = first.get() {
                    break p;
                }
                if give_up.load(AtomicOrdering::Acquire) || stop.load(AtomicOrdering::Relaxed) {
                    return Beside::GaveUp;
                }
                std::thread::sleep(nap);
            };
            let Ok((map, wpos, rpos, g_const)) = pattern.tangent_map(model, run) else {
                return Beside::GaveUp;
            };
            let (m, s) = (map.m, map.reads.len());
            let Ok(basis) = blocked::RealBasis::new(&map) else {
                return Beside::GaveUp;
            };
            let structure = structural_outputs(model, &basis);
            let mut brec = blocked::BlockRecursion::new(&basis, run.dt, req.s0, &structure);
            let mut std = vec![0.0; rows * 7];
            let (mut hreal, mut scratch) = (vec![0.0; m], vec![0.0; m]);
            let g_of =
                |i: u64, g: &mut [f64]| record.jacobian(i as usize, &wpos, &rpos, s, &g_const, g);
            let is_output = |i: u64| i.is_multiple_of(every);
            let mut out = |i: u64, view: &blocked::CovView<'_>| {
                let row = (i / every) as usize;
                let maps = record.maps(row);
                for ch in 0..7 {
                    basis.project_output(&maps[ch], &mut hreal);
                    std[row * 7 + ch] = view.variance(&hreal, &mut scratch).sqrt();
                }
            };
            // On this thread while the pass runs: a pass (steps i, i + 1, the output maps of
            // step i and, after the last pass, those of the end) once the record has it; paused
            // when the deterministic pass ends, or given up when the pattern grew (the pass
            // says so before it publishes the part where it grew, so a part seen here with the
            // flag down holds no entry outside step 0's pattern) or `stop` was raised.
            let pause = |i: u64| loop {
                let quit =
                    || give_up.load(AtomicOrdering::Acquire) || stop.load(AtomicOrdering::Relaxed);
                if quit() || pass_done.load(AtomicOrdering::Acquire) {
                    return true;
                }
                if record.has(i) && record.has((i + 2).min(n_steps)) {
                    return quit();
                }
                std::thread::sleep(nap);
            };
            use blocked::RunUntil;
            let mut end = brec.run_until(n_steps, 1, &g_of, &is_output, &mut out, stop, &pause);
            if end == RunUntil::Paused {
                if give_up.load(AtomicOrdering::Acquire) {
                    return Beside::GaveUp;
                }
                // The rest on two threads, as after the pass.
                end = brec.run_until(n_steps, 2, &g_of, &is_output, &mut out, stop, &|_| false);
            }
            match end {
                RunUntil::Finished => Beside::Done(std),
                _ => Beside::Stopped(brec.steps()),
            }
        });
        /// Releases the recursion beside the pass if the pass unwinds (a panic would otherwise
        /// leave it waiting for parts that never come, and the scope waiting for it).
        struct GiveUpOnUnwind<'g>(&'g AtomicBool);
        impl Drop for GiveUpOnUnwind<'_> {
            fn drop(&mut self) {
                if std::thread::panicking() {
                    self.0.store(true, AtomicOrdering::Release);
                }
            }
        }
        let guard = GiveUpOnUnwind(give_up);
        let pass = deterministic_pass(
            model,
            run,
            stop,
            record,
            &mut |p| {
                let _ = first.set(p.clone());
            },
            &|| give_up.store(true, AtomicOrdering::Release),
        );
        drop(guard);
        let after_pass = Instant::now();
        let held = !give_up.load(AtomicOrdering::Acquire)
            && matches!(&pass, Ok((_, true, p)) if first.get() == Some(p));
        if held {
            pass_done.store(true, AtomicOrdering::Release);
        } else {
            give_up.store(true, AtomicOrdering::Release);
        }
        let outcome = beside.join().unwrap_or(Beside::GaveUp);
        let outcome = if held { outcome } else { Beside::GaveUp };
        (pass, outcome, after_pass.elapsed().as_secs_f64())
    });
    let (mut setup, kept, _) = pass?;
    if kept {
        setup.replay = Some(record);
    }
    Ok((setup, outcome, beside_time_s))
}

/// Runs the linear covariance of `model` (docs/model.md §19): the exact covariance recursion of
/// the paper scheme's tangent map along the deterministic run ([`discrete`]).
pub fn run_covariance(
    model: &Model,
    req: &CovarianceRequest,
) -> Result<CovarianceResult, CovarianceError> {
    run_covariance_until(model, req, &AtomicBool::new(false))
}

/// [`run_covariance`] that can be stopped: raising `stop` (e.g. on Ctrl-C) ends it at the next
/// step of either deterministic pass with [`RunError::Interrupted`].
pub fn run_covariance_until(
    model: &Model,
    req: &CovarianceRequest,
    stop: &AtomicBool,
) -> Result<CovarianceResult, CovarianceError> {
    run_covariance_impl(model, req, stop, false)
}

/// [`run_covariance`] with every step taken by [`discrete::Recursion::step_reference`] (the
/// recursion without the rotating frame, about twice the cost): the reference the fast step is
/// tested against (tests/covariance_modes.rs).
pub fn run_covariance_reference(
    model: &Model,
    req: &CovarianceRequest,
) -> Result<CovarianceResult, CovarianceError> {
    run_covariance_impl(model, req, &AtomicBool::new(false), true)
}

fn run_covariance_impl(
    model: &Model,
    req: &CovarianceRequest,
    stop: &AtomicBool,
    reference: bool,
) -> Result<CovarianceResult, CovarianceError> {
    let run = &req.run;
    let blocked_path = !req.stationary && !reference && matches!(req.modes, Modes::All);
    let (setup, beside, beside_time_s) = if blocked_path && rayon::current_num_threads() >= 2 {
        pass_beside_recursion(model, req, stop)?
    } else {
        (setup_until(model, run, stop)?, Beside::GaveUp, 0.0)
    };
    let Setup {
        static_state,
        limits,
        mean,
        counts,
        map,
        wpos,
        rpos,
        g_const,
        deterministic_time_s,
        replay,
    } = setup;
    let start = Instant::now();
    let integrate = |observer: &mut dyn FnMut(&StepView<'_>)| {
        integrate_deterministic_until(model, run, &static_state, observer, stop)
    };
    let n = model.n_dofs();
    let n_steps = run.n_steps();
    let every = run.output_every();
    let rows = (n_steps / every) as usize + 1;
    let (r, s) = (map.writes.len(), map.reads.len());
    let mut jac = ForceJacobian::new();
    let full_states = map.m;
    let reduced;
    let map = match req.modes {
        Modes::All => &map,
        modes => {
            reduced = map.reduced(&modes.keep(&map));
            &reduced
        }
    };
    let m = map.m;
    let mut rec = Recursion::new(map, req.s0);
    let mut g = vec![0.0; r * s];
    let mut gproj = vec![c64::new(0.0, 0.0); m];
    let mut maps: [Vec<(usize, f64)>; 7] = Default::default();
    let mut std = vec![0.0; rows * 7];
    let ops_last = model.schedule.at(run.duration);
    let omega = ops_last.desired_speed.abs().max(1e-9);
    let per_rev = ((std::f64::consts::TAU / omega / run.dt).round() as u64).clamp(1, n_steps);
    let first = n_steps - per_rev;
    let mut deflated = Vec::new();

    if let Beside::Stopped(steps) = beside {
        return Err(RunError::Interrupted {
            time_s: steps as f64 * run.dt,
        }
        .into());
    }
    if let Beside::Done(sigma) = beside {
        // The recursion ran beside the deterministic pass.
        std = sigma;
    } else if blocked_path {
        // Pass 2: the recursion along the deterministic run, in the real modal basis by blocks
        // (blocked.rs; the same recursion as `Recursion`, fewer terms).
        let basis =
            blocked::RealBasis::new(map).map_err(|e| CovarianceError::Integrator(e.to_string()))?;
        let structure = structural_outputs(model, &basis);
        let mut brec = blocked::BlockRecursion::new(&basis, run.dt, req.s0, &structure);
        let (mut hreal, mut scratch) = (vec![0.0; m], vec![0.0; m]);
        let mut record = |row: usize, maps: &ChannelMaps, view: &blocked::CovView<'_>| {
            for ch in 0..7 {
                basis.project_output(&maps[ch], &mut hreal);
                std[row * 7 + ch] = view.variance(&hreal, &mut scratch).sqrt();
            }
        };
        if let Some(rp) = replay.as_ref() {
            // The recursion from the deterministic pass's record, on up to two threads.
            let g_of =
                |i: u64, g: &mut [f64]| rp.jacobian(i as usize, &wpos, &rpos, s, &g_const, g);
            let finished = brec.run(
                n_steps,
                rayon::current_num_threads(),
                &g_of,
                &|i| i.is_multiple_of(every),
                &mut |i, view| {
                    let row = (i / every) as usize;
                    record(row, rp.maps(row), view);
                },
                stop,
            );
            if !finished {
                return Err(RunError::Interrupted {
                    time_s: brec.steps() as f64 * run.dt,
                }
                .into());
            }
        } else {
            integrate(&mut |v: &StepView<'_>| {
                let op = model.schedule.point(v.operating_point);
                if v.step.is_multiple_of(every) {
                    output_maps(model, &op, v.q, v.q_dot, &mut maps);
                    record((v.step / every) as usize, &maps, &brec.view());
                }
                if v.step < n_steps {
                    jacobian_block(
                        model, &op, v.q, v.q_dot, &mut jac, &wpos, &rpos, n, s, &g_const, &mut g,
                    );
                    brec.step(&g);
                }
            })?;
        }
    } else if !req.stationary {
        // Pass 2: the recursion along the deterministic run.
        integrate(&mut |v: &StepView<'_>| {
            let op = model.schedule.point(v.operating_point);
            if v.step.is_multiple_of(every) {
                let row = (v.step / every) as usize;
                output_maps(model, &op, v.q, v.q_dot, &mut maps);
                for ch in 0..7 {
                    std[row * 7 + ch] = rec.variance(&maps[ch], &mut gproj).sqrt();
                }
            }
            if v.step < n_steps {
                jacobian_block(
                    model, &op, v.q, v.q_dot, &mut jac, &wpos, &rpos, n, s, &g_const, &mut g,
                );
                if reference {
                    rec.step_reference(&g);
                } else {
                    rec.step(&g);
                }
            }
        })?;
    } else {
        // Pass 2: the Jacobians and output maps of the final revolution, taken as periodic.
        let len = per_rev as usize;
        let mut gseq = vec![0.0; len * r * s];
        let mut out_maps: Vec<(u64, ChannelMaps)> = Vec::new();
        integrate(&mut |v: &StepView<'_>| {
            if v.step < first {
                return;
            }
            let op = model.schedule.point(v.operating_point);
            if v.step < n_steps {
                let k = (v.step - first) as usize;
                jacobian_block(
                    model,
                    &op,
                    v.q,
                    v.q_dot,
                    &mut jac,
                    &wpos,
                    &rpos,
                    n,
                    s,
                    &g_const,
                    &mut gseq[k * r * s..(k + 1) * r * s],
                );
            }
            if v.step.is_multiple_of(every) {
                output_maps(model, &op, v.q, v.q_dot, &mut maps);
                out_maps.push((v.step, maps.clone()));
            }
        })?;
        let gat = |k: usize| &gseq[k * r * s..(k + 1) * r * s];
        // Q_T: the covariance over the revolution from zero (the start column only at t = 0).
        rec.skip_start();
        for k in 0..len {
            rec.step(gat(k));
        }
        let q_t = rec.covariance().to_vec();
        // Φ_T: the identity through the noise-free map.
        let mut phi = vec![c64::new(0.0, 0.0); m * m];
        for i in 0..m {
            phi[i * m + i] = c64::new(1.0, 0.0);
        }
        for k in 0..len {
            rec.map_columns(&mut phi, gat(k));
        }
        let (x, neutral) = periodic_lyapunov(&phi, &q_t, m)?;
        deflated = neutral;
        rec.set_covariance(&x);
        // σ over the revolution, then every output row at the same phase.
        let mut per_phase: Vec<(u64, [f64; 7])> = Vec::new();
        let mut next = 0;
        for k in 0..=len {
            let step = first + k as u64;
            if next < out_maps.len() && out_maps[next].0 == step {
                let mut sig = [0.0; 7];
                for (ch, sg) in sig.iter_mut().enumerate() {
                    *sg = rec.variance(&out_maps[next].1[ch], &mut gproj).sqrt();
                }
                per_phase.push((k as u64, sig));
                next += 1;
            }
            if k < len {
                rec.step(gat(k));
            }
        }
        for row in 0..rows {
            let step = row as u64 * every;
            let phase = (step as i64 - first as i64).rem_euclid(per_rev as i64) as u64;
            let best = per_phase
                .iter()
                .min_by_key(|(k, _)| {
                    let dist = k.abs_diff(phase) % per_rev;
                    dist.min(per_rev - dist)
                })
                .map(|p| p.1)
                .unwrap_or([0.0; 7]);
            std[row * 7..row * 7 + 7].copy_from_slice(&best);
        }
    }
    let covariance_time_s = start.elapsed().as_secs_f64() + beside_time_s;

    let times: Vec<f64> = (0..rows)
        .map(|row| (row as u64 * every) as f64 * run.dt)
        .collect();
    let windows: Vec<McWindow> = run
        .windows
        .iter()
        .map(|w| window_figures(&mean, &std, &times, w, run.dt))
        .collect();
    let mut validity = validity(model, run, &counts, &mean, &std, &times);
    if !deflated.is_empty() {
        validity.note.push_str(&format!(
            "; stationary: {} neutral multiplier(s) of the final revolution (|μ| = {}) left out — \
             a drift without restoring force, chiefly the string's mean angle, whose variance \
             grows without bound; the channels' σ exclude it",
            deflated.len(),
            deflated
                .iter()
                .map(|m: &f64| format!("{m:.9}"))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(CovarianceResult {
        static_state,
        limits,
        times,
        mean,
        std,
        windows,
        validity,
        states: full_states,
        modes: m,
        nonlinear_dofs: r,
        step: run.dt,
        condition: map.basis.condition,
        deterministic_time_s,
        covariance_time_s,
    })
}

/// Multipliers within this distance of the unit circle are neutral (a drift without restoring
/// force): left out of the periodic steady state.
pub const NEUTRAL_MULTIPLIER: f64 = 1e-6;

/// The periodic steady state `X = Φ X Φᴴ + Q` (row-major `m × m`) through the eigendecomposition
/// `Φ = W D W⁻¹`: `X̂_ab = Q̂_ab / (1 − d_a d̄_b)` with `Q̂ = W⁻¹ Q W⁻ᴴ`, the neutral multipliers
/// (`| |d| − 1 | ≤` [`NEUTRAL_MULTIPLIER`]·10³ and `|d| ≥ 1 −` [`NEUTRAL_MULTIPLIER`]) left out and
/// their moduli returned. Fails when a multiplier lies clearly outside the unit circle.
pub fn periodic_lyapunov(
    phi: &[c64],
    q: &[c64],
    m: usize,
) -> Result<(Vec<c64>, Vec<f64>), CovarianceError> {
    use faer::linalg::solvers::Solve;
    let f = Mat::<c64>::from_fn(m, m, |i, j| phi[i * m + j]);
    let eig = f.eigen().map_err(|_| LtvError::NoConvergence)?;
    let w = eig.U().to_owned();
    let d: Vec<c64> = (0..m).map(|i| eig.S()[i]).collect();
    let mut keep = vec![true; m];
    let mut neutral = Vec::new();
    for (a, da) in d.iter().enumerate() {
        let r = da.norm();
        if r > 1.0 + 1e3 * NEUTRAL_MULTIPLIER {
            return Err(CovarianceError::Linear(LtvError::Unstable {
                re: da.re,
                im: da.im,
            }));
        }
        if r >= 1.0 - NEUTRAL_MULTIPLIER {
            keep[a] = false;
            neutral.push(r);
        }
    }
    let lu = w.as_ref().partial_piv_lu();
    let qm = Mat::<c64>::from_fn(m, m, |i, j| q[i * m + j]);
    // Q̂ = W⁻¹ Q W⁻ᴴ = W⁻¹ (W⁻¹ Qᴴ)ᴴ, with Q Hermitian.
    let t = lu.solve(&qm);
    let qh = lu.solve(t.adjoint().to_owned());
    let xh = Mat::<c64>::from_fn(m, m, |a, b| {
        if keep[a] && keep[b] {
            qh[(a, b)] / (c64::new(1.0, 0.0) - d[a] * d[b].conj())
        } else {
            c64::new(0.0, 0.0)
        }
    });
    let x = &w * &xh * w.adjoint();
    Ok(((0..m * m).map(|k| x[(k / m, k % m)]).collect(), neutral))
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

/// `summary.json` of `drillsim covariance`: the Monte Carlo's fields (so `plot` and `report` read
/// it as one, with `samples` 0 and standard errors 0) and the method, its validity and timings.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CovarianceSummary {
    /// The Monte Carlo's `summary.json` fields.
    #[serde(flatten)]
    pub mc: crate::monte_carlo::files::McSummary,
    /// `"linear-covariance"`.
    pub method: String,
    /// Whether σ is the periodic steady state of the final operating point (`--stationary`).
    pub stationary: bool,
    /// Where the linearisation is doubtful.
    pub validity: Validity,
    /// States of the tangent map (`3n + 2`).
    pub states: usize,
    /// DOFs whose force laws are nonlinear along the run.
    pub nonlinear_dofs: usize,
    /// Condition number of the eigenvectors of the tangent map's constant part.
    pub eigenvector_condition: f64,
    /// Wall-clock time of the deterministic pass [s].
    pub deterministic_time_s: f64,
    /// Wall-clock time of the covariance (and second deterministic) pass [s].
    pub covariance_time_s: f64,
}

/// The value of `method` in a covariance `summary.json`.
pub const METHOD: &str = "linear-covariance";

impl CovarianceSummary {
    /// The summary of a finished covariance run of `model` under `req` (one description for
    /// `drillsim covariance` and the Python package); `threads` is what the caller reports.
    pub fn of_run(
        case_name: &str,
        title: &str,
        model: &Model,
        req: &CovarianceRequest,
        res: &CovarianceResult,
        threads: usize,
    ) -> Self {
        use crate::output::files::{LimitsSummary, StaticSummary, set_point_changes};
        Self {
            mc: crate::monte_carlo::files::McSummary {
                case: case_name.to_owned(),
                title: title.to_owned(),
                dofs: model.n_dofs(),
                integrator: req.run.integrator.name().to_string(),
                dt: req.run.dt,
                duration_s: req.run.duration,
                output_interval_s: req.run.output_every() as f64 * req.run.dt,
                steps_per_sample: req.run.n_steps(),
                samples: 0,
                samples_completed: 0,
                s0: req.s0,
                seed: 0,
                generator: "none: linear covariance (no sampling; standard errors 0)".to_string(),
                threads,
                wall_time_s: res.deterministic_time_s + res.covariance_time_s,
                status: "ok".to_string(),
                divergence: None,
                static_state: StaticSummary::from(&res.static_state),
                stability: LimitsSummary::from(&res.limits),
                windows: res.windows.clone(),
                set_point_changes: set_point_changes(&model.schedule, req.run.duration),
                control_variate: None,
            },
            method: METHOD.to_string(),
            stationary: req.stationary,
            validity: res.validity.clone(),
            states: res.states,
            nonlinear_dofs: res.nonlinear_dofs,
            eigenvector_condition: res.condition,
            deterministic_time_s: res.deterministic_time_s,
            covariance_time_s: res.covariance_time_s,
        }
    }
}

/// Writes `stats.csv` of a covariance run in the Monte Carlo's columns
/// ([`crate::monte_carlo::files::stats_columns`]): mean (the deterministic response), σ, and
/// standard errors 0.
pub fn write_stats_csv(path: &std::path::Path, res: &CovarianceResult) -> std::io::Result<()> {
    use std::io::Write;
    let cols = crate::monte_carlo::files::stats_columns(&crate::monte_carlo::MC_CHANNELS);
    let tmp = path.with_extension("csv.partial");
    {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(w, "{}", cols.join(","))?;
        for (r, &t) in res.times.iter().enumerate() {
            write!(w, "{t:e}")?;
            for ch in 0..7 {
                let (m, s) = (res.mean[r * 7 + ch], res.std[r * 7 + ch]);
                write!(w, ",{m:e},{s:e},{:e},{:e}", 0.0, 0.0)?;
            }
            writeln!(w)?;
        }
        w.flush()?;
    }
    std::fs::rename(&tmp, path)
}
