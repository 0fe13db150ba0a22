//! The `drillsim` command line: a thin layer over the library.

pub mod buckling;
pub mod campbell;
pub mod covariance;
pub mod durable;
pub mod init;
pub mod map;
#[cfg(feature = "mpi")]
pub mod map_mpi;
pub mod mc;
pub mod mc_merge;
#[cfg(feature = "mpi")]
pub mod mc_mpi;
pub mod modes;
pub mod plot;
pub mod progress;
pub mod report;
pub mod run;
pub mod static_cmd;
pub mod tune;
pub mod uq;
#[cfg(feature = "mpi")]
pub mod uq_mpi;

use clap::{Parser, Subcommand};
use drillsim::case::validate::PathSeg;
use drillsim::case::{
    BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, Case, CaseSource, load_case_file, parse_case,
};
use std::path::PathBuf;

/// Drill-string vibration simulator (finite elements, Qiu & Yang 2013).
#[derive(Debug, Parser)]
#[command(name = "drillsim", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a case and write `timeseries.csv` and `summary.json`.
    Run(run::RunArgs),
    /// Print the static (hanging, weight-on-bit) state of a case.
    Static(static_cmd::StaticArgs),
    /// Monte Carlo under random bit torque: write `stats.csv` and `summary.json`.
    Mc(mc::McArgs),
    /// Merge the parts of a split Monte Carlo run (`mc --part K/P`) into `stats.csv` and
    /// `summary.json`, bit-identical to a single run.
    McMerge(mc_merge::McMergeArgs),
    /// Random response by linearisation (no sampling): σ of every Monte Carlo channel into
    /// `stats.csv` and `summary.json` in the Monte Carlo's format.
    Covariance(covariance::CovarianceArgs),
    /// List the natural frequencies and mode kinds of a case, and ω_max.
    Modes(modes::ModesArgs),
    /// Linear buckling under the weight on bit: critical WOB, whether the case is buckled, modes.
    Buckling(buckling::BucklingArgs),
    /// Critical speeds: natural frequencies against rotary speed, excitation lines and crossings
    /// (Campbell diagram, `campbell.json` and a figure with --out).
    Campbell(campbell::CampbellArgs),
    /// Stick-slip stability map over table speed and hook-load ratio (weight on bit).
    Map(map::MapArgs),
    /// Draw the figures of a finished output folder into `DIR/plots/` (PNG and SVG).
    Plot(plot::PlotArgs),
    /// Write `DIR/report.html`: case, static state, window metrics, verdict and every figure.
    Report(report::ReportArgs),
    /// Uncertain case values (`[[uncertain]]`): probability of stick-slip and bit bounce, spread
    /// of the window metrics, Sobol indices with --sobol: `samples.csv` and `summary.json`.
    Uq(uq::UqArgs),
    /// Merge the parts of a split uncertain-parameter run (`uq --part K/P`), bit-identical to a
    /// single run.
    UqMerge(uq::UqMergeArgs),
    /// Write a commented case file (the paper case by default) to start a case of your own.
    Init(init::InitArgs),
    /// Soft-torque tuning of a PI top-drive speed controller: gains, reflection, stick-slip growth.
    Tune(tune::TuneArgs),
}

/// `--geometric-stiffness` (docs/model.md §17); overrides the case's `[model] geometric_stiffness`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GeometricArg {
    /// No geometric stiffness (the paper).
    Off,
    /// K_G of the static state of the set point in force.
    Static,
    /// K_G of the current axial strain, every step.
    Dynamic,
}

impl From<GeometricArg> for drillsim::case::GeometricStiffness {
    fn from(a: GeometricArg) -> Self {
        use drillsim::case::GeometricStiffness as G;
        match a {
            GeometricArg::Off => G::Off,
            GeometricArg::Static => G::Static,
            GeometricArg::Dynamic => G::Dynamic,
        }
    }
}

/// A failure, split by exit status: 2 for bad input, 1 for a failed run.
#[derive(Debug)]
pub enum CliError {
    /// Bad input: refused before any work.
    Input(miette::Report),
    /// The run failed (divergence, I/O).
    Failure(miette::Report),
    /// Stopped cleanly by a signal: exit status 128 + signal (130 for SIGINT, 143 for SIGTERM).
    Interrupted {
        /// Exit status.
        code: i32,
        /// What was kept and how to go on.
        report: miette::Report,
    },
}

impl CliError {
    /// Process exit status.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) => 2,
            CliError::Failure(_) => 1,
            CliError::Interrupted { code, .. } => *code,
        }
    }

    /// The report to print.
    pub fn report(&self) -> &miette::Report {
        match self {
            CliError::Input(r) | CliError::Failure(r) => r,
            CliError::Interrupted { report, .. } => report,
        }
    }
}

/// The refusal of more `--window`s than the run takes ([`drillsim::simulation::MAX_WINDOWS`]).
pub fn too_many_windows(count: usize) -> CliError {
    input_error(format!(
        "--window given {count} times: at most {} windows (each is tracked at every step)",
        drillsim::simulation::MAX_WINDOWS
    ))
}

/// A bad-input error with a plain message.
pub fn input_error(msg: impl std::fmt::Display) -> CliError {
    CliError::Input(miette::miette!("{msg}"))
}

/// Loads the case at `path`, or the built-in paper case when `None`.
pub fn load_case(path: Option<&PathBuf>) -> Result<(Case, CaseSource), CliError> {
    let loaded = match path {
        Some(p) => load_case_file(p),
        None => parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML),
    };
    loaded.map_err(|e| CliError::Input(miette::Report::new(e)))
}

/// Builds the model of a case; derived quantities that are not usable (and a mesh too large for
/// memory) are refused at their input fields, located in the case file.
pub fn build_model(case: &Case, source: &CaseSource) -> Result<drillsim::model::Model, CliError> {
    use drillsim::model::{Model, ModelError};
    Model::new(case).map_err(|e| match e {
        ModelError::Invalid(v) => CliError::Input(miette::Report::new(source.error_for(&v))),
        other => input_error(format!("{}: {other}", source.name)),
    })
}

/// A refusal at a case field found after validation (a numerical failure blamed on its input).
pub fn located(source: &CaseSource, v: drillsim::case::Violation) -> CliError {
    CliError::Input(miette::Report::new(source.error_for(&[v])))
}

/// The numerical checks of a run made before any work: the stability limits (eigenproblems) and the
/// static state must be computable and finite; a failure is refused at the input field that
/// causes it (docs/model.md §6, §12).
pub fn check_numerics(
    model: &drillsim::model::Model,
    source: &CaseSource,
    integrator: drillsim::case::IntegratorKind,
) -> Result<drillsim::solvers::StabilityLimits, CliError> {
    let limits = drillsim::solvers::limits(model, integrator)
        .map_err(|e| located(source, model.blame_modal(&e)))?;
    drillsim::solvers::solve_static(model, model.schedule.initial())
        .map_err(|e| located(source, model.blame_static(&e)))?;
    Ok(limits)
}

/// The key path `simulation.dt_s`.
pub fn dt_path() -> Vec<PathSeg> {
    vec![PathSeg::key("simulation"), PathSeg::key("dt_s")]
}

/// Parses a `T0:T1` window.
pub fn parse_window(s: &str) -> Result<drillsim::output::Window, String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("window `{s}` must be written T0:T1 (seconds)"))?;
    let t0: f64 = a
        .trim()
        .parse()
        .map_err(|_| format!("window start `{a}` is not a number"))?;
    let t1: f64 = b
        .trim()
        .parse()
        .map_err(|_| format!("window end `{b}` is not a number"))?;
    Ok(drillsim::output::Window { t0, t1 })
}

/// The refusal of a step past the integrator's stability limit: pointing at `simulation.dt_s` in
/// the case file, or naming `--dt` when the step (or the integrator) came from the command line.
pub fn unstable_step(
    dt: f64,
    limits: &drillsim::solvers::StabilityLimits,
    from_flags: bool,
    source: &CaseSource,
) -> CliError {
    use drillsim::case::validate::fmt_num;
    let rule = format!(
        "must be below the {} integrator's stability limit {:.4e} s, set by {} (2/ω_max = {:.4e} s, \
         ω_max = {:.2} rad/s; 2/λ_max(M⁻¹C) = {:.4e} s; with contacts 2/ω_max = {:.4e} s); a safe step is {} s",
        limits.integrator.name(),
        limits.dt_max(),
        limits.binding(),
        limits.dt_displacement,
        limits.omega_max,
        limits.dt_velocity,
        limits.dt_contact,
        drillsim::output::format::fmt_step(limits.suggested_dt())
    );
    if from_flags {
        input_error(format!("--dt = {}: {rule}", fmt_num(dt)))
    } else {
        CliError::Input(miette::Report::new(source.error_at(
            &dt_path(),
            "simulation.dt_s",
            fmt_num(dt),
            rule,
        )))
    }
}

/// The run request of a case with the command line's overrides, shared by `run` and `mc`: the
/// duration, the integrator, the step (seconds, or `auto` resolved for the chosen integrator) and
/// the windows (the second half of the run after its last set-point change when none is given). Everything is checked before any
/// work: the flags' rules, the step count bound, the output interval against the step, windows
/// inside the run and holding at least one step, and the numerics ([`check_numerics`]).
pub fn request_with_overrides(
    model: &drillsim::model::Model,
    case: &Case,
    source: &CaseSource,
    duration: Option<f64>,
    integrator: Option<drillsim::case::IntegratorKind>,
    dt: Option<drillsim::case::StepSize>,
    windows: &[drillsim::output::Window],
) -> Result<drillsim::simulation::RunRequest, CliError> {
    use drillsim::case::StepSize;
    use drillsim::case::validate::fmt_num;
    use drillsim::simulation::{RunRequest, default_window, last_change_time, resolve_auto_step};
    let mut req = RunRequest::from_model(model);
    if let Some(d) = duration {
        if !(d > 0.0) || !d.is_finite() {
            return Err(input_error(format!(
                "--duration = {}: must be a finite number > 0 (seconds)",
                fmt_num(d)
            )));
        }
        req.duration = d;
    }
    if let Some(kind) = integrator {
        req.integrator = kind;
    }
    check_numerics(model, source, req.integrator)?;
    req.dt = match dt.unwrap_or(case.simulation.dt_s) {
        StepSize::Seconds(dt) => dt,
        StepSize::Auto => resolve_auto_step(model, req.integrator)
            .map_err(|e| CliError::Failure(miette::miette!("{e}")))?,
    };
    // Which flag or case key each value came from, for the messages.
    let duration_name = if duration.is_some() {
        "--duration"
    } else {
        "simulation.duration_s"
    };
    if req.dt >= req.duration {
        return Err(input_error(format!(
            "time step {} s must be smaller than the duration {} s",
            fmt_num(req.dt),
            fmt_num(req.duration)
        )));
    }
    if let Some(StepSize::Seconds(step)) = dt
        && step > req.output_interval
    {
        return Err(input_error(format!(
            "--dt = {}: must be ≤ the case's simulation.output_interval_s = {} s (the output \
             interval holds whole steps)",
            fmt_num(step),
            fmt_num(req.output_interval)
        )));
    }
    let given = !windows.is_empty();
    req.windows = if given {
        windows.to_vec()
    } else {
        vec![default_window(req.duration, last_change_time(model))]
    };
    // A run past the step-count bound is refused by the caller ([`check_step_count`], after the
    // checks whose messages say more, e.g. Monte Carlo memory); counting its steps in a window
    // would only overflow.
    if drillsim::case::validate::steps_rule(req.duration, req.dt).is_err() {
        return Ok(req);
    }
    let n_steps = req.n_steps();
    for w in &req.windows {
        let inside = w.t0.is_finite()
            && w.t1.is_finite()
            && w.t0 >= 0.0
            && w.t1 > w.t0
            && w.t1 <= req.duration * (1.0 + 1e-12);
        if !inside {
            return Err(input_error(format!(
                "--window {}:{}: must satisfy 0 ≤ T0 < T1 ≤ duration = {} s",
                fmt_num(w.t0),
                fmt_num(w.t1),
                fmt_num(req.duration)
            )));
        }
        if drillsim::case::validate::steps_in_window(w.t0, w.t1, req.dt, n_steps) == 0 {
            let rule = format!(
                "holds no time step (steps every {} s); the window's metrics would be empty",
                fmt_num(req.dt)
            );
            return Err(input_error(if given {
                format!(
                    "--window {}:{}: {rule}; widen it to at least one step",
                    fmt_num(w.t0),
                    fmt_num(w.t1)
                )
            } else {
                format!(
                    "{duration_name} = {} s: the default window {}:{} (the second half of the \
                     run after its last set-point change) {rule}; give --window",
                    fmt_num(req.duration),
                    fmt_num(w.t0),
                    fmt_num(w.t1)
                )
            }));
        }
    }
    Ok(req)
}

/// The bound on the number of time steps of a request ([`drillsim::case::validate::MAX_STEPS`]),
/// naming the flags (or case keys) the step and the duration came from.
pub fn check_step_count(
    req: &drillsim::simulation::RunRequest,
    dt_given: bool,
    duration_given: bool,
) -> Result<(), CliError> {
    use drillsim::case::validate::{fmt_num, steps_rule};
    let dt_name = if dt_given { "--dt" } else { "simulation.dt_s" };
    let duration_name = if duration_given {
        "--duration"
    } else {
        "simulation.duration_s"
    };
    steps_rule(req.duration, req.dt).map_err(|rule| {
        input_error(format!(
            "{dt_name} = {} s with {duration_name} = {} s: the time step {rule}",
            fmt_num(req.dt),
            fmt_num(req.duration)
        ))
    })
}

/// Parses a time step: seconds, or `auto`.
pub fn parse_step(s: &str) -> Result<drillsim::case::StepSize, String> {
    if s == "auto" {
        return Ok(drillsim::case::StepSize::Auto);
    }
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds or `auto`"))?;
    if !(v > 0.0) || !v.is_finite() {
        return Err(format!(
            "--dt = {s}: must be a finite number > 0 (seconds) or `auto`"
        ));
    }
    Ok(drillsim::case::StepSize::Seconds(v))
}

/// The most worker threads `mc` and `map` start: more only cost time to create (the output does
/// not depend on the count).
pub const MAX_THREADS: usize = 256;

/// Parses `--threads`: a whole number from 1 to [`MAX_THREADS`].
pub fn parse_threads(s: &str) -> Result<usize, String> {
    let rule = format!(
        "--threads = {s}: must be a whole number from 1 to {MAX_THREADS} (the most worker threads \
         drillsim starts; the output does not depend on the count)"
    );
    match s.trim().parse::<i128>() {
        Ok(n) if (1..=MAX_THREADS as i128).contains(&n) => Ok(n as usize),
        _ => Err(rule),
    }
}

/// `--units`: the units of console output (and of the `units` entry of `summary.json`); case
/// values are read in any unit, CSV columns stay SI.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum UnitsArg {
    /// SI: m, N, N·m, rad/s.
    #[default]
    Si,
    /// Field units: ft (depths), in (displacements), klbf, kft·lbf, psi, rpm, ppg.
    Field,
}

impl From<UnitsArg> for drillsim::case::units::DisplayUnits {
    fn from(u: UnitsArg) -> Self {
        match u {
            UnitsArg::Si => Self::Si,
            UnitsArg::Field => Self::Field,
        }
    }
}

/// Parses an integrator name (`paper`, `central`, `dopri45`).
pub fn parse_integrator(s: &str) -> Result<drillsim::case::IntegratorKind, String> {
    match s {
        "paper" => Ok(drillsim::case::IntegratorKind::Paper),
        "central" => Ok(drillsim::case::IntegratorKind::Central),
        "dopri45" => Ok(drillsim::case::IntegratorKind::Dopri45),
        _ => Err(format!(
            "unknown integrator `{s}`: use paper, central or dopri45"
        )),
    }
}

/// Runs the parsed command line.
pub fn main_with(cli: Cli) -> Result<(), CliError> {
    #[cfg(feature = "mpi")]
    if drillsim::cluster::launched_by_mpi()
        && !matches!(
            cli.command,
            Command::Mc(_) | Command::Uq(_) | Command::Map(_)
        )
    {
        let name = std::env::args().nth(1).unwrap_or_default();
        mc_mpi::refuse_other_command(&name)?;
    }
    match cli.command {
        Command::Run(args) => run::run(args),
        Command::Static(args) => static_cmd::run(args),
        Command::Mc(args) => {
            // Under an MPI launcher (feature `mpi`): the ensemble over the ranks (docs/cluster.md).
            #[cfg(feature = "mpi")]
            if drillsim::cluster::launched_by_mpi() {
                return mc_mpi::run(args);
            }
            mc::run(args)
        }
        Command::McMerge(args) => mc_merge::run(args),
        Command::Covariance(args) => covariance::run(args),
        Command::Modes(args) => modes::run(args),
        Command::Map(args) => {
            #[cfg(feature = "mpi")]
            if drillsim::cluster::launched_by_mpi() {
                return map_mpi::run(args);
            }
            map::run(args)
        }
        Command::Buckling(args) => buckling::run(args),
        Command::Campbell(args) => campbell::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Report(args) => report::run(args),
        Command::Init(args) => init::run(args),
        Command::Tune(args) => tune::run(args),
        Command::Uq(args) => {
            #[cfg(feature = "mpi")]
            if drillsim::cluster::launched_by_mpi() {
                return uq_mpi::run(args);
            }
            uq::run(args)
        }
        Command::UqMerge(args) => uq::run_merge(args),
    }
}

/// A count given on the command line: a whole number from `min` to `max`, also in scientific
/// notation when it is one exactly ("1e3", "2.5E4").
pub(crate) fn whole_count(s: &str, min: u64, max: u64) -> Option<u64> {
    let t = s.trim();
    let n = t.parse::<i128>().ok().or_else(|| {
        let x = t.parse::<f64>().ok()?;
        let scientific = t.contains(['e', 'E']);
        (scientific && x.is_finite() && x.fract() == 0.0 && x.abs() <= max as f64)
            .then_some(x as i128)
    })?;
    (i128::from(min)..=i128::from(max))
        .contains(&n)
        .then_some(n as u64)
}

/// Parses `--part K/P`.
pub(crate) fn parse_part(s: &str) -> Result<(u64, u64), String> {
    let bad = || format!("part `{s}` must be written K/P with 1 ≤ K ≤ P, e.g. 2/4");
    let (k, p) = s.split_once('/').ok_or_else(bad)?;
    let k: u64 = k.trim().parse().map_err(|_| bad())?;
    let p: u64 = p.trim().parse().map_err(|_| bad())?;
    if k == 0 || k > p {
        return Err(bad());
    }
    Ok((k, p))
}
