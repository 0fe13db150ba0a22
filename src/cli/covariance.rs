//! `drillsim covariance`: the random response by linearisation (docs/model.md §19), written in
//! the Monte Carlo's format.

use super::{CliError, input_error, parse_window};
use clap::Args;
use drillsim::case::validate::fmt_num;
use drillsim::case::{IntegratorKind, parse_case};
use drillsim::covariance::{
    CovarianceError, CovarianceRequest, CovarianceSummary, check_covariance_request,
    run_covariance, write_stats_csv,
};
use drillsim::monte_carlo::{McError, McRequest, check_mc_request};
use drillsim::output::Window;
use drillsim::output::files::write_json;
use drillsim::simulation::RunError;
use std::path::PathBuf;

/// Name of the case used when none is given.
const DEFAULT_CASE_NAME: &str = "qiu-yang-2013/mc-s0-200";
/// The paper's Monte Carlo case (ω_d = 30 rad/s, r_h = 0.6, S₀ = 200, 80 s).
const DEFAULT_CASE_TOML: &str = include_str!("../../examples/qiu-yang-2013/mc-s0-200.toml");

/// Arguments of `drillsim covariance`.
#[derive(Debug, Args)]
pub struct CovarianceArgs {
    /// Case file (TOML); the paper's Monte Carlo case (ω_d = 30 rad/s, S₀ = 200) when omitted.
    pub case: Option<PathBuf>,
    /// Noise intensity S₀ [(N·m)²·s] (≥ 0). Default: the case's `noise.intensity`.
    #[arg(long, allow_hyphen_values = true)]
    pub s0: Option<f64>,
    /// Output folder (created if needed): `stats.csv` and `summary.json` as `drillsim mc` writes.
    #[arg(long, default_value = "drillsim-cov-out")]
    pub out: PathBuf,
    /// Window `T0:T1` in seconds for the summary figures; repeat for several. Default: the second
    /// half of the run after its last set-point change (of the whole run when there is none).
    #[arg(long = "window", value_parser = parse_window, allow_hyphen_values = true)]
    pub windows: Vec<Window>,
    /// The periodic steady state at the final operating point (the final revolution of the
    /// deterministic run taken as periodic: discrete Lyapunov equation) instead of the transient.
    #[arg(long)]
    pub stationary: bool,
    /// Override the simulated time [s].
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Override the time step: seconds, or `auto` for a safe step of the paper scheme.
    #[arg(long, value_parser = super::parse_step, allow_hyphen_values = true)]
    pub dt: Option<drillsim::case::StepSize>,
}

/// Runs `drillsim covariance`.
pub fn run(args: CovarianceArgs) -> Result<(), CliError> {
    let (case, source) = match &args.case {
        Some(_) => super::load_case(args.case.as_ref())?,
        None => parse_case(DEFAULT_CASE_NAME, DEFAULT_CASE_TOML)
            .map_err(|e| CliError::Input(miette::Report::new(e)))?,
    };
    if case.top.fix_axial || case.top.fix_torsion {
        return Err(input_error(format!(
            "{}: `top.fix_axial` and `top.fix_torsion` must be false for a run: the top carries the \
             hook load and the top-drive torque (docs/model.md §4, §9); clamped tops are for modal analysis",
            source.name
        )));
    }
    if case.simulation.integrator != IntegratorKind::Paper {
        return Err(input_error(format!(
            "{}: simulation.integrator = \"{}\": the linear covariance is the tangent map of the \
             paper scheme (docs/model.md §19); set integrator = \"paper\" (and run the Monte Carlo \
             to compare with on it too)",
            source.name,
            case.simulation.integrator.name()
        )));
    }
    let model = super::build_model(&case, &source)?;
    let run = super::request_with_overrides(
        &model,
        &case,
        &source,
        args.duration,
        Some(IntegratorKind::Paper),
        args.dt,
        &args.windows,
    )?;
    let s0 = match args.s0 {
        Some(s) if !(s.is_finite() && s >= 0.0) => {
            return Err(input_error(format!(
                "--s0 = {s}: the noise intensity must be a finite number ≥ 0 [(N·m)²·s]"
            )));
        }
        Some(s) => s,
        None => case.noise.intensity,
    };
    check_covariance_request(&model, &run)
        .map_err(|e| input_error(format!("{}: {e}", source.name)))?;
    let check = McRequest {
        run: run.clone(),
        samples: 2,
        s0,
        seed: 0,
        threads: 1,
        keep_paths: 0,
    };
    check_mc_request(&model, &check).map_err(|e| match e {
        McError::Run(RunError::UnstableStep { dt, limits }) => {
            super::unstable_step(dt, &limits, args.dt.is_some(), &source)
        }
        McError::Run(RunError::TooManyWindows { count }) => super::too_many_windows(count),
        McError::Run(RunError::WindowOutsideRun { t0, t1, duration }) => input_error(format!(
            "--window {}:{}: must satisfy 0 ≤ T0 < T1 ≤ duration = {} s",
            fmt_num(t0),
            fmt_num(t1),
            fmt_num(duration)
        )),
        McError::WindowWithoutOutput { t0, t1, interval } => input_error(format!(
            "--window {}:{}: holds no output time (outputs every {} s); widen it",
            fmt_num(t0),
            fmt_num(t1),
            fmt_num(interval)
        )),
        e => input_error(e),
    })?;
    super::check_step_count(&run, args.dt.is_some(), args.duration.is_some())?;
    let dir = super::durable::prepare_output(&args.out, false)?;
    let threads = rayon::current_num_threads();
    eprintln!(
        "drillsim covariance: {} — {} DOFs, Δt = {} s, {} s ({} steps), S₀ = {}{}, {} threads",
        source.name,
        model.n_dofs(),
        drillsim::output::format::fmt_step(run.dt),
        fmt_num(run.duration),
        run.n_steps(),
        fmt_num(s0),
        if args.stationary { ", stationary" } else { "" },
        threads
    );
    let req = CovarianceRequest {
        run,
        s0,
        stationary: args.stationary,
        modes: drillsim::covariance::Modes::All,
    };
    let res = match run_covariance(&model, &req) {
        Ok(r) => r,
        Err(e) => {
            dir.discard();
            return Err(match e {
                CovarianceError::Integrator(msg) => input_error(msg),
                e => CliError::Failure(miette::miette!("{e}")),
            });
        }
    };
    let fail = |e: std::io::Error| {
        CliError::Failure(miette::miette!(
            "cannot write in {}: {e}; the previous contents of {} are untouched",
            dir.staging().display(),
            args.out.display()
        ))
    };
    let staging = dir.staging().to_path_buf();
    write_stats_csv(&staging.join("stats.csv"), &res).map_err(fail)?;
    let summary = CovarianceSummary::of_run(&source.name, &case.title, &model, &req, &res, threads);
    write_json(&staging.join("summary.json"), &summary).map_err(fail)?;
    dir.commit().map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot move the finished output into {}: {e}",
            args.out.display()
        ))
    })?;
    println!(
        "linear covariance: {} states, {} steps in {:.2} s wall time ({:.2} s deterministic); \
         outputs in {}",
        res.states,
        req.run.n_steps(),
        summary.mc.wall_time_s,
        res.deterministic_time_s,
        args.out.display()
    );
    super::mc::print_windows(&res.windows, Default::default());
    println!("validity: {}", res.validity.note);
    Ok(())
}
