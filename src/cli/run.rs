//! `drillsim run`: a deterministic simulation (docs/model.md §12–§13).

use super::{CliError, input_error, load_case, parse_integrator, parse_window, unstable_step};
use clap::Args;
use drillsim::case::validate::fmt_num;
use drillsim::case::{IntegratorKind, StepSize};
use drillsim::model::Model;
use drillsim::output::Window;
use drillsim::output::files::write_json;
use drillsim::output::profile::{ProfileRecorder, write_envelope_csv};
use drillsim::output::{BackgroundCsvSink, CsvSink};
use drillsim::simulation::{
    RunError, RunRequest, RunStatus, check_request, simulate_streaming_with,
};
use drillsim::solvers::{NoNoise, limits};
use std::io::IsTerminal;
use std::path::PathBuf;

/// Arguments of `drillsim run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Case file (TOML); the built-in paper case (stick-slip at 15 rad/s) when omitted.
    pub case: Option<PathBuf>,
    /// Output folder (created if needed).
    #[arg(long, default_value = "drillsim-out")]
    pub out: PathBuf,
    /// Metrics window `T0:T1` in seconds; repeat for several (at most 64). Default: the second
    /// half of the run after its last set-point change (of the whole run when there is none).
    #[arg(long = "window", value_parser = parse_window, allow_hyphen_values = true)]
    pub windows: Vec<Window>,
    /// Override the simulated time [s].
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Override the time step: seconds, or `auto` for a safe step from the stability limits.
    #[arg(long, value_parser = super::parse_step, allow_hyphen_values = true)]
    pub dt: Option<StepSize>,
    /// Override the integrator: `paper` (docs/model.md §12.1), `central` (default for new cases) or
    /// `dopri45` (adaptive reference; `--dt` is then its sampling step).
    #[arg(long, value_parser = parse_integrator)]
    pub integrator: Option<IntegratorKind>,
    /// Relative tolerance of `dopri45` (default 1e-6).
    #[arg(long, allow_hyphen_values = true)]
    pub rtol: Option<f64>,
    /// Absolute tolerance of `dopri45` (default 1e-9).
    #[arg(long, allow_hyphen_values = true)]
    pub atol: Option<f64>,
    /// Print every integrator's stability limits for the case and check the step, without running.
    #[arg(long)]
    pub check: bool,
    /// Also draw the figures into `OUT/plots/` (as `drillsim plot OUT` does).
    #[arg(long)]
    pub plots: bool,
    /// Geometric stiffness (docs/model.md §17): `off` (the paper), `static` (K_G of the static
    /// state of the set point in force) or `dynamic` (K_G of the current axial strain, every step).
    /// Overrides the case's `[model] geometric_stiffness`.
    #[arg(long, value_enum)]
    pub geometric_stiffness: Option<super::GeometricArg>,
    /// Units of the console lines: `si` (default) or `field` (rpm, klbf, kft·lbf, ft, inches for
    /// displacements); the CSV and JSON files stay SI (summary.json's `units` entry says so).
    #[arg(long, value_enum, default_value = "si")]
    pub units: super::UnitsArg,
    /// Also write the along-string profile: `profile.csv` (every node at every output time: u, v,
    /// w, θu and their rates, lateral excursion, wall contact force, axial force, bending
    /// stress), `profile_envelope.csv` (each node's extremes over every step of each window) and
    /// the window maxima along the string in summary.json (`along_string`).
    #[arg(long)]
    pub profile: bool,
}

/// Runs `drillsim run`.
pub fn run(args: RunArgs) -> Result<(), CliError> {
    let (mut case, source) = load_case(args.case.as_ref())?;
    if let Some(g) = args.geometric_stiffness {
        case.model.geometric_stiffness = g.into();
    }
    let units: drillsim::case::units::DisplayUnits = args.units.into();
    if case.top.fix_axial || case.top.fix_torsion {
        return Err(input_error(format!(
            "{}: `top.fix_axial` and `top.fix_torsion` must be false for a run: the top carries the \
             hook load and the top-drive torque (docs/model.md §4, §9); clamped tops are for modal analysis",
            source.name
        )));
    }
    let model = super::build_model(&case, &source)?;
    let mut req = super::request_with_overrides(
        &model,
        &case,
        &source,
        args.duration,
        args.integrator,
        args.dt,
        &args.windows,
    )?;
    super::check_step_count(&req, args.dt.is_some(), args.duration.is_some())?;
    for (flag, given) in [("--rtol", args.rtol), ("--atol", args.atol)] {
        if let Some(v) = given
            && req.integrator != IntegratorKind::Dopri45
        {
            return Err(input_error(format!(
                "{flag} = {}: only the adaptive integrator dopri45 takes a tolerance; the {} \
                 integrator has a fixed step (give --integrator dopri45, or leave {flag} out)",
                fmt_num(v),
                req.integrator.name()
            )));
        }
    }
    if let Some(r) = args.rtol {
        if let Err(rule) = drillsim::case::validate::rtol_rule(r) {
            return Err(input_error(format!("--rtol = {}: {rule}", fmt_num(r))));
        }
        req.rtol = r;
    }
    if let Some(a) = args.atol {
        if !(a > 0.0) || !a.is_finite() {
            return Err(input_error(format!(
                "--atol = {}: must be a finite number > 0",
                fmt_num(a)
            )));
        }
        req.atol = a;
    }
    if args.check {
        return check(&model, &req, &source.name);
    }
    // Refuse before any work: windows and the stability limit.
    match check_request(&model, &req) {
        Ok(_) => {}
        Err(RunError::UnstableStep { dt, limits }) => {
            return Err(unstable_step(
                dt,
                &limits,
                args.dt.is_some() || args.integrator.is_some(),
                &source,
            ));
        }
        Err(RunError::TooManyWindows { count }) => {
            return Err(super::too_many_windows(count));
        }
        Err(RunError::WindowOutsideRun { t0, t1, duration }) => {
            return Err(input_error(format!(
                "--window {}:{}: must satisfy 0 ≤ T0 < T1 ≤ duration = {} s",
                fmt_num(t0),
                fmt_num(t1),
                fmt_num(duration)
            )));
        }
        Err(e) => return Err(CliError::Failure(miette::miette!("{e}"))),
    }

    // The output folder: checked before any work; the new files are built beside it and replace
    // it only when complete (a stopped or failed run leaves the previous result as it was).
    let dir = super::durable::prepare_output(&args.out, false)?;
    let columns = drillsim::output::channels::series_columns(&model);
    let rows = (req.n_steps() / req.output_every()) as f64 + 1.0;
    // About 20 characters per number in shortest round-trip form.
    let series_bytes = rows * columns.len() as f64 * 20.0;
    let profile_columns = ProfileRecorder::<CsvSink<std::fs::File>>::columns();
    let profile_bytes = if args.profile {
        rows * model.mesh.nodes.len() as f64 * profile_columns.len() as f64 * 20.0
    } else {
        0.0
    };
    let csv_bytes = series_bytes + profile_bytes;
    if let Some(free) = drillsim::output::staging::disk_free_bytes(dir.staging())
        && csv_bytes > free as f64
    {
        dir.discard();
        let what = if args.profile {
            format!(
                "timeseries.csv and profile.csv would take about {} ({} rows every {} s over --duration {} s, {} columns; profile {} nodes × {} columns per row)",
                drillsim::linalg::memory::human_bytes(csv_bytes),
                rows,
                fmt_num(req.output_every() as f64 * req.dt),
                fmt_num(req.duration),
                columns.len(),
                model.mesh.nodes.len(),
                profile_columns.len()
            )
        } else {
            format!(
                "timeseries.csv would take about {} ({} rows every {} s over --duration {} s, {} columns)",
                drillsim::linalg::memory::human_bytes(csv_bytes),
                rows,
                fmt_num(req.output_every() as f64 * req.dt),
                fmt_num(req.duration),
                columns.len()
            )
        };
        return Err(input_error(format!(
            "--out {}: {what}; the file system has {} free: shorten --duration, raise simulation.output_interval_s{} or free space",
            args.out.display(),
            drillsim::linalg::memory::human_bytes(free as f64),
            if args.profile {
                ", leave out --profile"
            } else {
                ""
            }
        )));
    }
    let interrupt = super::durable::Interrupt::install()?;

    eprintln!(
        "drillsim run: {} — {} DOFs, Δt = {} s, {} s ({} steps), integrator {}",
        source.name,
        model.n_dofs(),
        drillsim::output::format::fmt_step(req.dt),
        fmt_num(req.duration),
        req.n_steps(),
        req.integrator.name()
    );
    // A bar on a terminal; a plain line every few seconds in pipes and logs.
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new((req.duration * 1000.0).round() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} simulated {msg} [{bar:40}] {percent}% ({elapsed} elapsed, {eta} left)",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar
    });
    let mut lines = super::progress::LineProgress::new("drillsim run");
    let series_path = dir.staging().join("timeseries.csv");
    let io_err = |e: std::io::Error| {
        CliError::Failure(miette::miette!(
            "cannot write output in {}: {e}; the previous contents of {} are untouched",
            args.out.display(),
            args.out.display()
        ))
    };
    // Formatted and written beside the step loop (a thread of its own), the same bytes.
    let sink = std::fs::File::create(&series_path).and_then(|f| {
        BackgroundCsvSink::new(std::io::BufWriter::with_capacity(1 << 16, f), &columns)
    });
    let sink = match sink {
        Ok(s) => s,
        Err(e) => {
            dir.discard();
            return Err(io_err(e));
        }
    };
    let mut profile = if args.profile {
        // Also on a thread of its own: 31 rows of 15 numbers per output time.
        let sink = std::fs::File::create(dir.staging().join("profile.csv")).and_then(|f| {
            BackgroundCsvSink::new(
                std::io::BufWriter::with_capacity(1 << 16, f),
                &profile_columns,
            )
        });
        match sink {
            Ok(s) => Some(ProfileRecorder::new(
                &model,
                req.output_every(),
                req.dt,
                &req.windows,
                s,
            )),
            Err(e) => {
                dir.discard();
                return Err(io_err(e));
            }
        }
    } else {
        None
    };
    let mut observe_profile = |v: &drillsim::solvers::StepView<'_>| match profile.as_mut() {
        Some(p) => p.observe(v),
        None => Ok(()),
    };
    let outcome = simulate_streaming_with(
        &model,
        &req,
        &mut NoNoise,
        sink,
        if args.profile {
            Some(&mut observe_profile)
        } else {
            None
        },
        |t| {
            if let Some(b) = &bar {
                b.set_position((t * 1000.0).round() as u64);
                b.set_message(format!("{t:.1} s of {} s", fmt_num(req.duration)));
            } else {
                let frac = (t / req.duration).clamp(0.0, 1.0);
                lines.report(frac, || {
                    format!(
                        "simulated {t:.1} of {} s ({:.1} %)",
                        fmt_num(req.duration),
                        100.0 * frac
                    )
                });
            }
        },
        interrupt.flag(),
    );
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    // The profile: flushed and synced, and its envelope written, only for a finished run.
    let mut along_string = None;
    if let (Ok((result, _)), Some(p)) = (&outcome, profile) {
        let ok = matches!(result.status, RunStatus::Ok);
        if ok {
            along_string = Some(p.summary());
        }
        let written = (if ok {
            write_envelope_csv(&dir.staging().join("profile_envelope.csv"), &p)
        } else {
            Ok(())
        })
        .and_then(|()| {
            p.into_sink().finish().and_then(|w| {
                w.into_inner()
                    .map_err(|e| e.into_error())
                    .and_then(|f| f.sync_all())
            })
        });
        if let Err(e) = written {
            dir.discard();
            return Err(io_err(e));
        }
    }
    let result = match outcome {
        Ok((result, sink)) => match sink.finish().and_then(|w| {
            w.into_inner()
                .map_err(|e| e.into_error())
                .and_then(|f| f.sync_all())
        }) {
            Ok(()) => result,
            Err(e) => {
                dir.discard();
                return Err(io_err(e));
            }
        },
        Err(e) => {
            dir.discard();
            return Err(match e {
                RunError::Interrupted { time_s } => interrupt.error(format!(
                    "stopped at t = {time_s:.3} s of {} s; partial files removed, the previous contents of {} are untouched",
                    fmt_num(req.duration),
                    args.out.display()
                )),
                RunError::Output(e) => io_err(e),
                e => CliError::Failure(miette::miette!("{e}")),
            });
        }
    };
    let units_entry = {
        let mut u = units.summary().with_columns("timeseries.csv", &columns);
        if args.profile {
            u = u
                .with_columns("profile.csv", &profile_columns)
                .with_columns(
                    "profile_envelope.csv",
                    &drillsim::output::profile::ENVELOPE_COLUMNS,
                );
        }
        u
    };
    let summary = drillsim::simulation::run_summary(
        &source.name,
        &case.title,
        &model,
        &req,
        &result,
        units_entry,
        along_string,
    );
    if let Err(e) = write_json(&dir.staging().join("summary.json"), &summary) {
        dir.discard();
        return Err(io_err(e));
    }
    if interrupt.raised() {
        dir.discard();
        return Err(interrupt.error(format!(
            "partial files removed, the previous contents of {} are untouched",
            args.out.display()
        )));
    }
    dir.commit().map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot move the finished output into {}: {e}",
            args.out.display()
        ))
    })?;

    if let RunStatus::Diverged(d) = &result.status {
        return Err(CliError::Failure(miette::miette!(
            "{d}; partial time series and status \"diverged\" written to {}",
            args.out.display()
        )));
    }
    match &result.adaptive {
        Some(a) => println!(
            "{} samples from {} adaptive steps ({} rejected, step {:.2e}…{:.2e} s) in {:.2} s wall time; outputs in {}",
            result.steps,
            a.accepted,
            a.rejected,
            a.min_step,
            a.max_step,
            result.wall_time_s,
            args.out.display()
        ),
        None => println!(
            "{} steps in {:.2} s wall time; outputs in {}",
            result.steps,
            result.wall_time_s,
            args.out.display()
        ),
    }
    let f = |n: f64| {
        let (v, u) = units.force(n);
        format!("{v:.4e} {u}")
    };
    let f3 = |n: f64| {
        let (v, u) = units.force(n);
        format!("{v:.3e} {u}")
    };
    let tq = |nm: f64| {
        let (v, u) = units.torque(nm);
        format!("{v:.3e} {u}")
    };
    let sp = |w: f64| units.angular_velocity(w).0;
    let speed_unit = units.angular_velocity(0.0).1;
    println!(
        "static: W = {}, hook load = {}, WOB_static = {}",
        f(result.static_state.total_weight_n),
        f(result.static_state.hook_load_n),
        f(result.static_state.wob_static_n)
    );
    for w in &result.windows {
        let period = match (w.period_s, w.cycles) {
            (Some(p), Some(c)) => format!("{p:.2} s ({c:.1} cycles)"),
            _ => "— (no cycle found)".to_string(),
        };
        println!(
            "window {}–{} s: bit speed {:.2}…{:.2} {speed_unit} (mean {:.2}), SSI {}, {}; period {}; \
             WOB mean {} (min {}); TOB mean {}; bit bounce {:.1} %; max lateral {:.3e} {}",
            fmt_num(w.t0),
            fmt_num(w.t1),
            sp(w.bit_speed.min),
            sp(w.bit_speed.max),
            sp(w.bit_speed.mean),
            w.ssi
                .map_or("undefined (mean ≤ 0)".to_string(), |s| format!("{s:.3}")),
            if w.stick_slip {
                "STICK-SLIP"
            } else {
                "no stick-slip"
            },
            period,
            f3(w.wob.mean),
            f3(w.wob.min),
            tq(w.tob.mean),
            100.0 * w.bit_bounce_fraction,
            units.displacement(w.max_lateral_m).0,
            units.displacement(0.0).1
        );
    }
    for w in &summary.warnings {
        eprintln!("warning: {w}");
    }
    if args.plots {
        let opts = drillsim::plot::PlotOptions {
            units,
            ..Default::default()
        };
        super::plot::write_plots(&args.out, &opts)?;
    }
    Ok(())
}

/// `drillsim run --check`: every integrator's stability limits, and whether the run's step is safe.
fn check(model: &Model, req: &RunRequest, name: &str) -> Result<(), CliError> {
    let failure =
        |e: drillsim::solvers::modal::ModalError| CliError::Failure(miette::miette!("{e}"));
    let base = limits(model, req.integrator).map_err(failure)?;
    println!("Stability limits of {name} ({} DOFs):", model.n_dofs());
    match base.geometric_stiffness {
        drillsim::case::GeometricStiffness::Off => {}
        drillsim::case::GeometricStiffness::Static => println!(
            "  geometric stiffness static: K + K_G(N_op) of the static state, largest over the set points"
        ),
        drillsim::case::GeometricStiffness::Dynamic => println!(
            "  geometric stiffness dynamic: K + K_G(N_op) of the static state, largest over the set \
             points (an estimate: K_G follows the axial strain)"
        ),
    }
    if let Some(pi) = &model.top_drive.speed_control {
        println!(
            "  top drive: PI speed control (docs/model.md §18), k_p = {:.4e} N·m·s/rad, k_i = {:.4e} \
             N·m/rad on J_td = {} kg·m²: k_p is in C below (the paper's forward-Euler velocity \
             feels it); central integrates the controller implicitly (no limit of its own)",
            pi.kp, pi.ki, model.case.top_drive.inertia_kg_m2
        );
    }
    println!(
        "  ω_max = {:.4} rad/s (2/ω_max = {:.4e} s)",
        base.omega_max, base.dt_displacement
    );
    println!(
        "  λ_max(M⁻¹C) = {:.4} 1/s (2/λ = {:.4e} s)",
        base.damping_rate_max, base.dt_velocity
    );
    println!(
        "  with the rock and wall springs engaged: ω_max = {:.4} rad/s (2/ω_max = {:.4e} s); with rock damping λ_max(M⁻¹C) = {:.4} 1/s",
        base.omega_max_contact, base.dt_contact, base.damping_rate_max_contact
    );
    println!();
    println!("  integrator   largest stable step   suggested step   set by");
    for kind in [
        IntegratorKind::Paper,
        IntegratorKind::Central,
        IntegratorKind::Dopri45,
    ] {
        let l = base.for_integrator(kind);
        let limit = if l.dt_max().is_finite() {
            format!("{:.4e} s", l.dt_max())
        } else {
            "adaptive".to_string()
        };
        let marker = if kind == req.integrator { "*" } else { " " };
        println!(
            "{marker} {:<10} {limit:>20}   {:>12} s   {}",
            kind.name(),
            drillsim::output::format::fmt_step(l.suggested_dt()),
            l.binding()
        );
    }
    println!();
    let stable = req.dt > 0.0 && req.dt < base.dt_max();
    println!(
        "This run: integrator {}, dt = {} s: {}",
        req.integrator.name(),
        drillsim::output::format::fmt_step(req.dt),
        if stable {
            "stable"
        } else {
            "BEYOND the stability limit"
        }
    );
    if stable {
        Ok(())
    } else {
        Err(input_error(format!(
            "dt = {} s is beyond the {} limit {:.4e} s",
            fmt_num(req.dt),
            req.integrator.name(),
            base.dt_max()
        )))
    }
}
