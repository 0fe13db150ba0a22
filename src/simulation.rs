//! A deterministic run end to end: static state (docs/model.md §6), initial conditions (§11), the
//! integrator with its stability check (§12), and the outputs of §13 — one pipeline, called by
//! the CLI and usable from other programs.

use crate::case::{IntegratorKind, StepSize};
use crate::model::Model;
use crate::output::{
    Recorder, RowSink, TimeSeries, TimeSeriesRecorder, Window, WindowAccumulator, WindowMetrics,
};
use crate::solvers::dormand_prince::{AdaptiveStats, Dopri45, Tolerances};
use crate::solvers::stability::StabilityLimits;
use crate::solvers::{
    Divergence, FixedStep, NoNoise, NoiseSource, RunEnd, StaticState, limits, solve_static,
};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRequest {
    /// Simulated time [s].
    pub duration: f64,
    /// Time step [s] (for `dopri45`, the sampling step of outputs and metrics).
    pub dt: f64,
    /// Output interval [s] (rounded to a whole number of steps, at least one).
    pub output_interval: f64,
    /// Windows for the metrics.
    pub windows: Vec<Window>,
    /// Integrator.
    pub integrator: IntegratorKind,
    /// Tolerances of the adaptive integrator.
    pub rtol: f64,
    /// Absolute tolerance of the adaptive integrator.
    pub atol: f64,
}

/// Default relative tolerance of `dopri45`.
pub const DEFAULT_RTOL: f64 = 1e-6;
/// Default absolute tolerance of `dopri45`.
pub const DEFAULT_ATOL: f64 = 1e-9;

impl RunRequest {
    /// The request a case describes, with one window over the second half of the run. A step of
    /// `"auto"` is resolved to the integrator's suggested safe step (see [`resolve_auto_step`]).
    pub fn from_model(model: &Model) -> Self {
        let s = &model.case.simulation;
        let dt = match s.dt_s {
            StepSize::Seconds(dt) => dt,
            StepSize::Auto => resolve_auto_step(model, s.integrator).unwrap_or(f64::NAN),
        };
        Self {
            duration: s.duration_s,
            dt,
            output_interval: s.output_interval_s,
            windows: vec![default_window(s.duration_s, last_change_time(model))],
            integrator: s.integrator,
            rtol: s.rtol.unwrap_or(DEFAULT_RTOL),
            atol: s.atol.unwrap_or(DEFAULT_ATOL),
        }
    }

    /// Number of steps `N = round(duration / Δt)`.
    pub fn n_steps(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }

    /// Steps between output rows.
    pub fn output_every(&self) -> u64 {
        ((self.output_interval / self.dt).round() as u64).max(1)
    }
}

/// The safe step of `dt_s = "auto"`: the largest step not above the integrator's suggested step
/// (90 % of its stability limit) that divides the output interval into whole steps.
pub fn resolve_auto_step(model: &Model, integrator: IntegratorKind) -> Result<f64, RunError> {
    let l = limits(model, integrator).map_err(|e| RunError::Numerical(e.to_string()))?;
    let interval = model.case.simulation.output_interval_s;
    let per_output = (interval / l.suggested_dt()).ceil().max(1.0);
    Ok(interval / per_output)
}

/// The default metrics window of a run of length `duration` whose last set-point change is at
/// `last_change` (0 when there is none, or when it falls outside the run): the second half of the
/// time after that change — the second half of the run when nothing changes.
///
/// The first half holds the start-up transient (the string winds up from rest and the first
/// stick-slip cycles settle), and a set-point change starts another one (the paper's speed-up
/// from 15 to 30 rad/s at 40 s takes some 15 s to die out), so the window starts halfway through
/// the last stretch of constant set points. The second half of a run holds twice the cycles of
/// the last quarter used before (e.g. 40 s hold about 11 stick-slip cycles of the paper case's
/// 3.7 s, where a last quarter of a 60-s run of a 6.3-s cycle held 2.4 and biased the mean by
/// 13 %). A window that holds fewer than two periods is warned about
/// ([`crate::output::metrics::WindowMetrics::warning`]).
pub fn default_window(duration: f64, last_change: f64) -> Window {
    let start = if last_change > 0.0 && last_change < duration {
        last_change
    } else {
        0.0
    };
    Window {
        t0: start + 0.5 * (duration - start),
        t1: duration,
    }
}

/// The last set-point change of a model's schedule [s] (0 when there is none).
pub fn last_change_time(model: &Model) -> f64 {
    model.schedule.points().last().map_or(0.0, |p| p.start_time)
}

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The step is beyond the integrator's stability limit.
    #[error(
        "time step {dt} s exceeds the stability limit {limit:.4e} s of the {name} integrator ({why}); \
         a safe step is {suggested:e} s"
    , limit = limits.dt_max(), name = limits.integrator.name(), why = limits.binding(),
      suggested = limits.suggested_dt())]
    UnstableStep {
        /// Requested step.
        dt: f64,
        /// The limits.
        limits: StabilityLimits,
    },
    /// A window lies outside the run.
    #[error("window {t0}:{t1} is outside the run [0, {duration}] s or empty")]
    WindowOutsideRun {
        /// Start.
        t0: f64,
        /// End.
        t1: f64,
        /// Run length.
        duration: f64,
    },
    /// More metrics windows than [`MAX_WINDOWS`].
    #[error("{count} metrics windows: at most {MAX_WINDOWS} (each is tracked at every step)")]
    TooManyWindows {
        /// Windows asked for.
        count: usize,
    },
    /// A numerical failure before the run (e.g. a matrix not positive definite).
    #[error("{0}")]
    Numerical(String),
    /// The caller's stop flag was raised (a signal): the run stopped at `time_s`.
    #[error("interrupted at t = {time_s} s")]
    Interrupted {
        /// Simulated time reached [s].
        time_s: f64,
    },
    /// The streamed time series could not be written (e.g. the disk is full).
    #[error("cannot write the time series: {0}")]
    Output(std::io::Error),
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunStatus {
    /// Completed.
    Ok,
    /// Stopped at a non-finite value.
    Diverged(Divergence),
}

/// Everything a deterministic run produces.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The static state the run starts from.
    pub static_state: StaticState,
    /// The integrator's stability limits.
    pub limits: StabilityLimits,
    /// The time series.
    pub series: TimeSeries,
    /// Window metrics (empty when diverged).
    pub windows: Vec<WindowMetrics>,
    /// Steps taken.
    pub steps: u64,
    /// Wall-clock time of the integration [s].
    pub wall_time_s: f64,
    /// Completion status.
    pub status: RunStatus,
    /// Step statistics of the adaptive integrator (`dopri45` only; `steps` then counts samples).
    pub adaptive: Option<AdaptiveStats>,
}

/// Most metrics windows a run takes: each is updated at every step of the run and reported in
/// `summary.json` and on the console, so a run with thousands of them would crawl and print for
/// pages (a mistake, not a use).
pub const MAX_WINDOWS: usize = 64;

/// Checks a request against the model before any work: at most [`MAX_WINDOWS`] windows, each
/// inside the run, and a stable step.
pub fn check_request(model: &Model, req: &RunRequest) -> Result<StabilityLimits, RunError> {
    if req.windows.len() > MAX_WINDOWS {
        return Err(RunError::TooManyWindows {
            count: req.windows.len(),
        });
    }
    for w in &req.windows {
        let ok = w.t0.is_finite()
            && w.t1.is_finite()
            && w.t0 >= 0.0
            && w.t1 > w.t0
            && w.t1 <= req.duration * (1.0 + 1e-12);
        if !ok {
            return Err(RunError::WindowOutsideRun {
                t0: w.t0,
                t1: w.t1,
                duration: req.duration,
            });
        }
    }
    let limits = limits(model, req.integrator).map_err(|e| RunError::Numerical(e.to_string()))?;
    if !(req.dt > 0.0) || req.dt >= limits.dt_max() {
        return Err(RunError::UnstableStep { dt: req.dt, limits });
    }
    Ok(limits)
}

/// Initial velocity `q̇(0)`: every `θu` at ω_d(0), all else zero (docs/model.md §11).
pub fn initial_velocity(model: &Model) -> Vec<f64> {
    let omega = model.schedule.initial().desired_speed;
    let mut v = vec![0.0; model.n_dofs()];
    for node in &model.mesh.nodes {
        if let Some(d) = node.dof(crate::fe::Dof::ThetaU) {
            v[d] = omega;
        }
    }
    v
}

/// Runs a deterministic simulation (no noise).
pub fn simulate(model: &Model, req: &RunRequest) -> Result<RunResult, RunError> {
    simulate_with_noise(model, req, &mut NoNoise)
}

/// Runs a simulation with the given bit-torque noise source.
pub fn simulate_with_noise(
    model: &Model,
    req: &RunRequest,
    noise: &mut impl NoiseSource,
) -> Result<RunResult, RunError> {
    simulate_with_progress(model, req, noise, |_| {})
}

/// Runs a simulation, calling `progress` with the simulated time about every 1 % of the run
/// (for progress bars; it is not called in the time-step loop otherwise).
pub fn simulate_with_progress(
    model: &Model,
    req: &RunRequest,
    noise: &mut impl NoiseSource,
    progress: impl FnMut(f64),
) -> Result<RunResult, RunError> {
    let n_steps = req.n_steps();
    let recorder = TimeSeriesRecorder::new(model, req.output_every(), n_steps);
    let never = AtomicBool::new(false);
    let (mut result, recorder) =
        simulate_into(model, req, noise, recorder, None, progress, &never)?;
    result.series = recorder.finish();
    Ok(result)
}

/// Runs a simulation streaming its time series into `sink` (e.g. a [`crate::output::CsvSink`]
/// on a file), so memory does not grow with the duration: the returned result's `series` holds
/// the column names and no rows. `progress` is called with the simulated time about every 1 % of
/// the run (and at least every 10⁴ steps); raising `stop` (e.g. from a signal handler) ends the
/// run at the next step with [`RunError::Interrupted`]; a failing sink ends it with
/// [`RunError::Output`].
pub fn simulate_streaming<S: RowSink>(
    model: &Model,
    req: &RunRequest,
    noise: &mut impl NoiseSource,
    sink: S,
    progress: impl FnMut(f64),
    stop: &AtomicBool,
) -> Result<(RunResult, S), RunError> {
    simulate_streaming_with(model, req, noise, sink, None, progress, stop)
}

/// A second observer of a run's steps (see [`simulate_streaming_with`]): an error from it ends the
/// run.
pub type StepHook<'h> = &'h mut dyn FnMut(&crate::solvers::StepView<'_>) -> std::io::Result<()>;

/// [`simulate_streaming`] with a second observer `extra` called at every step after the time
/// series has recorded it (e.g. a [`crate::output::profile::ProfileRecorder`] writing the
/// along-string profile); an error from it ends the run with [`RunError::Output`]. `extra` is
/// shown every DOF at every step; without it the run fills, between output steps, only the few
/// entries its window metrics read ([`crate::solvers::Observer::reads`]).
pub fn simulate_streaming_with<S: RowSink>(
    model: &Model,
    req: &RunRequest,
    noise: &mut impl NoiseSource,
    sink: S,
    extra: Option<StepHook<'_>>,
    progress: impl FnMut(f64),
    stop: &AtomicBool,
) -> Result<(RunResult, S), RunError> {
    let recorder = Recorder::with_sink(model, req.output_every(), sink);
    let (result, recorder) = simulate_into(model, req, noise, recorder, extra, progress, stop)?;
    Ok((result, recorder.into_sink()))
}

fn simulate_into<S: RowSink>(
    model: &Model,
    req: &RunRequest,
    noise: &mut impl NoiseSource,
    mut recorder: Recorder<S>,
    mut extra: Option<StepHook<'_>>,
    mut progress: impl FnMut(f64),
    stop: &AtomicBool,
) -> Result<(RunResult, Recorder<S>), RunError> {
    let limits = check_request(model, req)?;
    let static_state = solve_static(model, model.schedule.initial())
        .map_err(|e| RunError::Numerical(e.to_string()))?;
    let n_steps = req.n_steps();
    let mut accs: Vec<WindowAccumulator> = req
        .windows
        .iter()
        .map(|&w| WindowAccumulator::new(w, req.dt))
        .collect();
    let kn = model.top_drive.torque_constant();
    let dofs = model.dofs;
    let q_dot0 = initial_velocity(model);
    let start = Instant::now();
    let progress_every = (n_steps / 100).clamp(1, 10_000);
    let mut write_error: Option<std::io::Error> = None;
    let mut stopped_at: Option<f64> = None;
    let extra_reads_all = extra.is_some();
    let observer = |v: &crate::solvers::StepView<'_>| {
        if v.step.is_multiple_of(progress_every) {
            progress(v.time);
        }
        if stop.load(Ordering::Relaxed) {
            stopped_at = Some(v.time);
            return ControlFlow::Break(());
        }
        let observed = recorder
            .observe(v, kn)
            .and_then(|()| extra.as_mut().map_or(Ok(()), |x| x(v)));
        if let Err(e) = observed {
            write_error = Some(e);
            return ControlFlow::Break(());
        }
        // The bit's lateral displacement (a `hypot`) once, at the first window that takes the step.
        let mut lateral = None;
        for acc in accs.iter_mut() {
            acc.push(
                v.time,
                v.q_dot[dofs.bit_theta],
                v.forces.wob,
                v.forces.tob,
                || *lateral.get_or_insert_with(|| dofs.bit_lateral_displacement(v.q)),
            );
        }
        ControlFlow::Continue(())
    };
    // Between output steps the recorder reads nothing and the windows the bit's speed and
    // lateral displacement; an extra observer reads everything.
    let mut observer = crate::solvers::ReadsBetween {
        dofs: std::iter::once(dofs.bit_theta)
            .chain(dofs.bit_lateral.into_iter().flat_map(|(a, b)| [a, b]))
            .collect(),
        every: if extra_reads_all {
            1
        } else {
            req.output_every()
        },
        observe: observer,
    };
    let numerical =
        |e: crate::linalg::banded::NotPositiveDefinite| RunError::Numerical(e.to_string());
    let mut adaptive = None;
    let outcome = match req.integrator {
        IntegratorKind::Paper | IntegratorKind::Central => {
            FixedStep::new(req.integrator, model, req.dt)
                .map_err(|e| RunError::Numerical(e.to_string()))?
                .run(
                    model,
                    &static_state.q0,
                    &q_dot0,
                    n_steps,
                    noise,
                    &mut observer,
                )
        }
        IntegratorKind::Dopri45 => {
            if !noise.is_deterministic() {
                return Err(RunError::Numerical(
                    "dopri45 is a deterministic reference: it does not take a random bit torque"
                        .into(),
                ));
            }
            let tol = Tolerances {
                rtol: req.rtol,
                atol: req.atol,
            };
            tol.validate().map_err(RunError::Numerical)?;
            Dopri45::new(model)
                .map_err(numerical)?
                .run(
                    model,
                    &static_state.q0,
                    &q_dot0,
                    req.dt,
                    n_steps,
                    tol,
                    &mut observer,
                )
                .map(|stats| {
                    adaptive = Some(stats);
                    RunEnd {
                        steps: n_steps,
                        stopped_early: stats.stopped_early,
                    }
                })
        }
    };
    let wall_time_s = start.elapsed().as_secs_f64();
    if let Some(e) = write_error {
        return Err(RunError::Output(e));
    }
    if let Some(time_s) = stopped_at {
        return Err(RunError::Interrupted { time_s });
    }
    let (status, steps) = match outcome {
        Ok(end) => (RunStatus::Ok, end.steps),
        Err(d) => {
            let s = d.step;
            (RunStatus::Diverged(d), s)
        }
    };
    let windows = match status {
        RunStatus::Ok => accs
            .iter()
            .map(|a| a.finish(model.schedule.at(a.window().t1).desired_speed))
            .collect(),
        RunStatus::Diverged(_) => Vec::new(),
    };
    let series = TimeSeries {
        columns: recorder.columns().to_vec(),
        data: Vec::new(),
    };
    Ok((
        RunResult {
            static_state,
            limits,
            series,
            windows,
            steps,
            wall_time_s,
            status,
            adaptive,
        },
        recorder,
    ))
}

/// The `summary.json` of a finished run (docs/model.md §13), the one description of it that
/// `drillsim run` and the Python package both write: status, static state, stability limits,
/// window metrics and their warnings, set-point changes, `units` (what the files' columns are
/// in) and the along-string summary when the run recorded one.
pub fn run_summary(
    case_name: &str,
    title: &str,
    model: &Model,
    req: &RunRequest,
    result: &RunResult,
    units: crate::case::units::UnitsSummary,
    along_string: Option<crate::output::profile::AlongStringSummary>,
) -> crate::output::files::RunSummary {
    use crate::output::files::{
        DivergenceSummary, LimitsSummary, RunSummary, StaticSummary, set_point_changes,
        unreached_changes,
    };
    let (status, divergence) = match &result.status {
        RunStatus::Ok => ("ok", None),
        RunStatus::Diverged(d) => (
            "diverged",
            Some(DivergenceSummary {
                time_s: d.time,
                step: d.step,
                quantity: d.what.clone(),
            }),
        ),
    };
    RunSummary {
        case: case_name.to_owned(),
        title: title.to_owned(),
        dofs: model.n_dofs(),
        dt: req.dt,
        duration_s: req.duration,
        integrator: req.integrator.name().to_string(),
        steps: result.steps,
        wall_time_s: result.wall_time_s,
        status: status.to_string(),
        divergence,
        static_state: StaticSummary::from(&result.static_state),
        stability: LimitsSummary::from(&result.limits),
        windows: result.windows.clone(),
        adaptive: result.adaptive,
        warnings: crate::output::metrics::window_warnings(&result.windows)
            .into_iter()
            .chain(unreached_changes(&model.schedule, req.duration))
            .collect(),
        set_point_changes: set_point_changes(&model.schedule, req.duration),
        units,
        along_string,
    }
}
