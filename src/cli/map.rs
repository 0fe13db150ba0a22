//! `drillsim map`: a stick-slip stability map over table speed and hook-load ratio.

use super::{CliError, input_error, load_case, parse_integrator, parse_window};
use clap::Args;
use drillsim::case::IntegratorKind;
use drillsim::case::validate::fmt_num;
use drillsim::output::Window;
use drillsim::output::files::write_json;
use drillsim::output::format::{fmt_sig, fmt_step};
use drillsim::simulation::default_window;
use drillsim::stability_map::{
    GainGrid, MapPoint, MapRequest, MapSummary, linspace, map_warnings, prepare_map_share,
    run_map_jobs,
};
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Arguments of `drillsim map`.
#[derive(Debug, Args)]
pub struct MapArgs {
    /// Case file (TOML); the built-in paper case when omitted. Its set-point changes are ignored:
    /// every point holds its ω_d and r_h from t = 0.
    pub case: Option<PathBuf>,
    /// Output folder (created if needed).
    #[arg(long, default_value = "drillsim-map")]
    pub out: PathBuf,
    /// Desired table speeds `FIRST:LAST:COUNT` [rad/s].
    #[arg(long, default_value = "5:40:8", value_parser = parse_range)]
    pub speeds: (f64, f64, usize),
    /// Hook-load ratios `FIRST:LAST:COUNT` (WOB_static = (1 − r_h) W).
    #[arg(long, default_value = "0.5:0.9:5", value_parser = parse_range)]
    pub hook_load_ratios: (f64, f64, usize),
    /// Simulated time of every point [s]; the case's duration when omitted.
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Metrics window `T0:T1` [s]; the second half of the run when omitted.
    #[arg(long, value_parser = parse_window, allow_hyphen_values = true)]
    pub window: Option<Window>,
    /// Integrator of every point; the case's when omitted (`central` is 4–5 times faster).
    #[arg(long, value_parser = parse_integrator)]
    pub integrator: Option<IntegratorKind>,
    /// Time step [s]; the integrator's automatic safe step when omitted.
    #[arg(long, allow_hyphen_values = true)]
    pub dt: Option<f64>,
    /// Worker threads (1 to 256; default: all cores). The result does not depend on it.
    #[arg(long, value_parser = super::parse_threads, allow_hyphen_values = true)]
    pub threads: Option<usize>,
    /// Also draw the map figure into `OUT/plots/` (as `drillsim plot OUT` does).
    #[arg(long)]
    pub plots: bool,
    /// Geometric stiffness (docs/model.md §17): `off` (the paper), `static` (K_G of the static
    /// state of the set point in force) or `dynamic` (K_G of the current axial strain, every step).
    /// Overrides the case's `[model] geometric_stiffness`.
    #[arg(long, value_enum)]
    pub geometric_stiffness: Option<super::GeometricArg>,
    /// Map over the PI speed controller's gains instead (docs/model.md §18): proportional gains
    /// `FIRST:LAST:COUNT` [N·m·s/rad], with --ki; every point at the case's first set point with
    /// `[top_drive] control = "pi_speed"` (--speeds and --hook-load-ratios are then ignored).
    #[arg(long, value_parser = parse_range, requires = "ki", conflicts_with = "factor", allow_hyphen_values = true)]
    pub kp: Option<(f64, f64, usize)>,
    /// Integral gains `FIRST:LAST:COUNT` [N·m/rad] of a gain map (with --kp).
    #[arg(long, value_parser = parse_range, requires = "kp", allow_hyphen_values = true)]
    pub ki: Option<(f64, f64, usize)>,
    /// Map over the soft-torque factor F instead (`FIRST:LAST:COUNT`): k_p = F ζ, k_i = ω_s² J_td
    /// as `drillsim tune` computes them.
    #[arg(long, value_parser = parse_range, allow_hyphen_values = true)]
    pub factor: Option<(f64, f64, usize)>,
    /// Top-drive inertia J_td [kg·m²] of a gain or factor map; required when the case has none.
    #[arg(long, value_name = "J_TD")]
    pub inertia: Option<f64>,
}

fn parse_range(s: &str) -> Result<(f64, f64, usize), String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [a, b, n] = parts.as_slice() else {
        return Err(format!("`{s}` must be FIRST:LAST:COUNT"));
    };
    let a: f64 = a
        .trim()
        .parse()
        .map_err(|_| format!("`{a}` is not a number"))?;
    let b: f64 = b
        .trim()
        .parse()
        .map_err(|_| format!("`{b}` is not a number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("`{n}` is not a whole number"))?;
    if n == 0 || !a.is_finite() || !b.is_finite() {
        return Err(format!(
            "`{s}`: FIRST and LAST must be finite and COUNT at least 1"
        ));
    }
    if n == 1 && a != b {
        return Err(format!(
            "`{s}`: COUNT 1 is one point, so FIRST and LAST must be equal ({a} ≠ {b}); \
             give COUNT at least 2 for the range, or `{a}:{a}:1`"
        ));
    }
    if n > MAX_POINTS {
        return Err(format!(
            "`{s}`: COUNT must be at most {MAX_POINTS} (a map holds at most {MAX_POINTS} points)"
        ));
    }
    Ok((a, b, n))
}

/// The most points a map holds (speeds × hook-load ratios): each point is a full run, and all are
/// checked before the first one runs.
pub const MAX_POINTS: usize = 10_000;

/// The checks of `drillsim map` (bad input: exit 2) and its request.
pub(super) fn prepare(
    args: &MapArgs,
) -> Result<(drillsim::case::Case, drillsim::case::CaseSource, MapRequest), CliError> {
    let (mut case, source) = load_case(args.case.as_ref())?;
    if let Some(g) = args.geometric_stiffness {
        case.model.geometric_stiffness = g.into();
    }
    let duration = args.duration.unwrap_or(case.simulation.duration_s);
    if !(duration > 0.0) || !duration.is_finite() {
        return Err(input_error(format!(
            "--duration = {duration}: must be a finite number > 0 (seconds)"
        )));
    }
    if let Some(dt) = args.dt
        && (!(dt > 0.0) || !dt.is_finite())
    {
        return Err(input_error(format!(
            "--dt = {dt}: must be a finite number > 0 (seconds)"
        )));
    }
    // Map points hold their set points from t = 0: the second half of the run.
    let window = args.window.unwrap_or(default_window(duration, 0.0));
    if !(window.t0 >= 0.0 && window.t1 > window.t0 && window.t1 <= duration) {
        return Err(input_error(format!(
            "--window {}:{}: must satisfy 0 ≤ T0 < T1 ≤ duration = {} s",
            fmt_num(window.t0),
            fmt_num(window.t1),
            fmt_num(duration)
        )));
    }
    if let Some(dt) = args.dt {
        if let Err(rule) = drillsim::case::validate::steps_rule(duration, dt) {
            return Err(input_error(format!(
                "--dt = {} s with a duration of {} s: the time step {rule}",
                fmt_num(dt),
                fmt_num(duration)
            )));
        }
        let n_steps = (duration / dt).round() as u64;
        if drillsim::case::validate::steps_in_window(window.t0, window.t1, dt, n_steps) == 0 {
            return Err(input_error(format!(
                "--window {}:{}: holds no time step (steps every {} s); widen it to at least one \
                 step",
                fmt_num(window.t0),
                fmt_num(window.t1),
                fmt_num(dt)
            )));
        }
    }
    let gains = gain_grid(args, &case, &source)?;
    let points = match &gains {
        Some(g) => g.kp_nm_s_rad.len().saturating_mul(g.ki_nm_rad.len()),
        None => args.speeds.2.saturating_mul(args.hook_load_ratios.2),
    };
    if points > MAX_POINTS && gains.is_some() {
        return Err(input_error(format!(
            "--kp/--ki: {points} points: a map holds at most {MAX_POINTS} points (each is a full run)"
        )));
    }
    if points > MAX_POINTS {
        return Err(input_error(format!(
            "--speeds … :{} × --hook-load-ratios … :{} = {points} points: a map holds at most \
             {MAX_POINTS} points (each is a full run)",
            args.speeds.2, args.hook_load_ratios.2
        )));
    }
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(super::MAX_THREADS)
    });
    let req = MapRequest {
        speeds: linspace(args.speeds.0, args.speeds.1, args.speeds.2),
        hook_load_ratios: linspace(
            args.hook_load_ratios.0,
            args.hook_load_ratios.1,
            args.hook_load_ratios.2,
        ),
        duration,
        window,
        integrator: args.integrator.unwrap_or(case.simulation.integrator),
        dt: args.dt,
        threads,
        gains,
    };
    Ok((case, source, req))
}

/// A map error as the command reports it: a numerical failure of a run exit 1, the rest exit 2.
pub(super) fn map_error(e: drillsim::stability_map::MapError) -> CliError {
    match e {
        drillsim::stability_map::MapError::Run {
            source: drillsim::simulation::RunError::Numerical(_),
            ..
        } => CliError::Failure(miette::miette!("{e}")),
        other => input_error(other),
    }
}

/// Runs `drillsim map`.
pub fn run(args: MapArgs) -> Result<(), CliError> {
    let (case, source, req) = prepare(&args)?;
    // The output folder is checked before any work and filled in a staging folder beside it,
    // swapped in at the end: an interrupted map leaves the previous result as it was.
    let dir = super::durable::prepare_output(&args.out, false)?;
    // Every point is built and checked before the banner and before any runs: bad points are
    // refused with status 2.
    let jobs = prepare_map_share(&case, &req, 0..usize::MAX).map_err(|e| {
        let _ = std::fs::remove_dir_all(dir.staging());
        map_error(e)
    })?;
    let (duration, threads) = (req.duration, req.threads);
    let (nx, ny) = match &req.gains {
        Some(g) => (g.kp_nm_s_rad.len(), g.ki_nm_rad.len()),
        None => (req.speeds.len(), req.hook_load_ratios.len()),
    };
    eprintln!(
        "drillsim map: {} — {} × {} points, {} s each, integrator {}, Δt = {}, {threads} threads",
        source.name,
        nx,
        ny,
        fmt_num(duration),
        req.integrator.name(),
        req.dt
            .map_or("auto".to_string(), |dt| format!("{} s", fmt_step(dt))),
    );
    let start = Instant::now();
    let total = nx * ny;
    let progress = Mutex::new(super::progress::Progress::new(
        "drillsim map",
        total as u64,
        "points",
    ));
    let report = |done: usize, _total: usize| {
        if let Ok(mut p) = progress.lock() {
            p.update(done as u64);
        }
    };
    let points = run_map_jobs(&jobs, &req, &report, &AtomicBool::new(false));
    if let Ok(p) = progress.lock() {
        p.finish();
    }
    let points = points.map_err(|e| {
        // Nothing was written: leave the previous result as it was.
        let _ = std::fs::remove_dir_all(dir.staging());
        map_error(e)
    })?;
    let wall = start.elapsed().as_secs_f64();
    finish(&args, &case, &source, &req, points, wall, dir)
}

/// Writes a map's `map.csv` and `summary.json` (with `req.threads` and `wall`) into `dir`'s
/// staging folder, the figure with `--plots`, moves them into place and prints the table; a map
/// with diverged points is written, then reported as a failure.
pub(super) fn finish(
    args: &MapArgs,
    case: &drillsim::case::Case,
    source: &drillsim::case::CaseSource,
    req: &MapRequest,
    points: Vec<MapPoint>,
    wall: f64,
    dir: drillsim::output::staging::OutputDir,
) -> Result<(), CliError> {
    let (duration, window, threads) = (req.duration, req.window, req.threads);

    let staging = dir.staging().to_path_buf();
    let summary_path = args.out.join("summary.json");
    let io_err = |e: std::io::Error| {
        let _ = std::fs::remove_dir_all(&staging);
        CliError::Failure(miette::miette!(
            "cannot write in {}: {e}; the previous contents of {} are untouched",
            staging.display(),
            args.out.display()
        ))
    };
    write_map_csv(&staging.join("map.csv"), &points).map_err(io_err)?;
    let diverged = points.iter().any(|p| p.status != "ok");
    let summary = MapSummary {
        case: source.name.clone(),
        title: case.title.clone(),
        integrator: req.integrator.name().to_string(),
        dt: req.dt,
        duration_s: duration,
        window,
        speeds_rad_s: req.speeds.clone(),
        hook_load_ratios: req.hook_load_ratios.clone(),
        threads,
        wall_time_s: wall,
        status: if diverged { "diverged" } else { "ok" }.to_string(),
        warnings: map_warnings(&points),
        gains: req.gains.clone(),
        points,
    };
    write_json(&staging.join("summary.json"), &summary).map_err(io_err)?;
    if args.plots && !diverged {
        super::plot::write_plots_shown(
            &staging,
            &args.out,
            &drillsim::plot::PlotOptions::default(),
        )?;
    }
    dir.commit().map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot move the map into {}: {e}",
            args.out.display()
        ))
    })?;

    let (x_axis, y_axis) = summary.axes();
    println!(
        "SSI over {}–{} s (* = stick-slip: bit speed below 0.1 ω_d; div = diverged); rows {}, \
         columns {}",
        fmt_num(window.t0),
        fmt_num(window.t1),
        y_axis.description,
        x_axis.description
    );
    print!("{}", map_table(&summary));
    println!(
        "{} points in {:.1} s; outputs in {}",
        summary.points.len(),
        wall,
        args.out.display()
    );
    if let Some(first) = summary.warnings.first() {
        eprintln!(
            "warning: {} of {} points: {first}{}",
            summary.warnings.len(),
            summary.points.len(),
            if summary.warnings.len() > 1 {
                " (all in summary.json, `warnings`)"
            } else {
                ""
            }
        );
    }
    if diverged {
        return Err(CliError::Failure(miette::miette!(
            "some points diverged; see {}",
            summary_path.display()
        )));
    }
    Ok(())
}

/// The gain axes of `--kp`/`--ki` or `--factor` (docs/model.md §18), or `None` for a set-point map.
fn gain_grid(
    args: &MapArgs,
    case: &drillsim::case::Case,
    source: &drillsim::case::CaseSource,
) -> Result<Option<GainGrid>, CliError> {
    if args.kp.is_none() && args.factor.is_none() {
        return Ok(None);
    }
    let inertia = match args.inertia {
        Some(j) if j.is_finite() && j > 0.0 => j,
        Some(j) => {
            return Err(input_error(format!(
                "--inertia = {j}: must be a finite number > 0 (kg·m²)"
            )));
        }
        None if case.top_drive.inertia_kg_m2 > 0.0 => case.top_drive.inertia_kg_m2,
        None => {
            return Err(input_error(format!(
                "--inertia: {} has no top-drive inertia ([top_drive] inertia_kg_m2 = {} kg·m²); a \
                 gain map drives an inertia J_td > 0: give --inertia J_TD in kg·m²",
                source.name, case.top_drive.inertia_kg_m2
            )));
        }
    };
    if let (Some(kp), Some(ki)) = (args.kp, args.ki) {
        for (flag, r) in [("--kp", kp), ("--ki", ki)] {
            if r.0 < 0.0 || r.1 < 0.0 {
                return Err(input_error(format!(
                    "{flag} {}:{}:{}: gains must be ≥ 0",
                    fmt_num(r.0),
                    fmt_num(r.1),
                    r.2
                )));
            }
        }
        return Ok(Some(GainGrid {
            kp_nm_s_rad: linspace(kp.0, kp.1, kp.2),
            ki_nm_rad: linspace(ki.0, ki.1, ki.2),
            inertia_kg_m2: inertia,
            factors: Vec::new(),
        }));
    }
    let f = args.factor.expect("--kp or --factor");
    if f.0 < 0.0 || f.1 < 0.0 {
        return Err(input_error(format!(
            "--factor {}:{}:{}: factors must be ≥ 0",
            fmt_num(f.0),
            fmt_num(f.1),
            f.2
        )));
    }
    let model = super::build_model(case, source)?;
    let t = drillsim::control::tuning::tune(&model, 1.0, inertia)
        .map_err(|e| super::located(source, model.blame_modal(&e)))?;
    let factors = linspace(f.0, f.1, f.2);
    Ok(Some(GainGrid {
        kp_nm_s_rad: factors.iter().map(|x| x * t.impedance).collect(),
        ki_nm_rad: vec![t.ki],
        inertia_kg_m2: inertia,
        factors,
    }))
}

/// The SSI grid as an aligned table: one row per r_h, one column per ω_d, numbers with 4
/// significant digits, every column as wide as its widest entry.
pub fn map_table(summary: &MapSummary) -> String {
    let (x_axis, y_axis) = summary.axes();
    let corner = format!("{} \\ {}", y_axis.symbol, x_axis.symbol);
    let corner = corner.as_str();
    let heads: Vec<String> = x_axis.values.iter().map(|s| fmt_sig(*s, 4)).collect();
    let labels: Vec<String> = y_axis.values.iter().map(|r| fmt_sig(*r, 4)).collect();
    let cells: Vec<Vec<String>> = (0..y_axis.values.len())
        .map(|j| {
            (0..x_axis.values.len())
                .map(|i| {
                    let p = summary.point(i, j);
                    match &p.metrics {
                        Some(m) => format!(
                            "{}{}",
                            m.ssi.map_or("—".to_string(), |s| format!("{s:.3}")),
                            if m.stick_slip { "*" } else { " " }
                        ),
                        None => "div ".to_string(),
                    }
                })
                .collect()
        })
        .collect();
    let width = |s: &str| s.chars().count();
    let label_w = labels
        .iter()
        .map(|l| width(l))
        .chain([width(corner)])
        .max()
        .unwrap_or(0);
    let col_w: Vec<usize> = (0..heads.len())
        .map(|i| {
            cells
                .iter()
                .map(|row| width(&row[i]))
                .chain([width(&heads[i]) + 1, 6])
                .max()
                .unwrap_or(6)
        })
        .collect();
    let pad = |s: &str, w: usize| format!("{}{s}", " ".repeat(w.saturating_sub(width(s))));
    let mut out = pad(corner, label_w);
    for (h, &w) in heads.iter().zip(&col_w) {
        // Headers align with the numbers, not with the stick-slip marks after them.
        out.push_str("  ");
        out.push_str(&pad(&format!("{h} "), w));
    }
    out.truncate(out.trim_end().len());
    out.push('\n');
    for (label, row) in labels.iter().zip(&cells) {
        out.push_str(&pad(label, label_w));
        for (c, &w) in row.iter().zip(&col_w) {
            out.push_str("  ");
            out.push_str(&pad(c, w));
        }
        out.truncate(out.trim_end().len());
        out.push('\n');
    }
    out
}

fn write_map_csv(path: &std::path::Path, points: &[MapPoint]) -> std::io::Result<()> {
    let tmp = path.with_extension("csv.partial");
    {
        let mut w = csv::Writer::from_path(&tmp)?;
        // A gain map (docs/model.md §18) adds its gains as the last two columns.
        let gains = points.iter().any(|p| p.kp_nm_s_rad.is_some());
        let mut head = vec![
            "desired_speed_rad_s",
            "hook_load_ratio",
            "wob_static_n",
            "status",
            "ssi",
            "stick_slip",
            "bit_speed_min_rad_s",
            "bit_speed_max_rad_s",
            "bit_speed_mean_rad_s",
            "period_s",
            "cycles",
            "wob_mean_n",
            "wob_min_n",
            "bit_bounce_fraction",
            "max_lateral_m",
        ];
        if gains {
            head.extend(["kp_nm_s_rad", "ki_nm_rad"]);
        }
        w.write_record(&head)?;
        for p in points {
            let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:e}"));
            let m = p.metrics.as_ref();
            let mut row = vec![
                format!("{:e}", p.desired_speed_rad_s),
                format!("{:e}", p.hook_load_ratio),
                format!("{:e}", p.wob_static_n),
                p.status.clone(),
                opt(m.and_then(|m| m.ssi)),
                m.map_or(String::new(), |m| m.stick_slip.to_string()),
                opt(m.map(|m| m.bit_speed.min)),
                opt(m.map(|m| m.bit_speed.max)),
                opt(m.map(|m| m.bit_speed.mean)),
                opt(m.and_then(|m| m.period_s)),
                opt(m.and_then(|m| m.cycles)),
                opt(m.map(|m| m.wob.mean)),
                opt(m.map(|m| m.wob.min)),
                opt(m.map(|m| m.bit_bounce_fraction)),
                opt(m.map(|m| m.max_lateral_m)),
            ];
            if gains {
                row.extend([opt(p.kp_nm_s_rad), opt(p.ki_nm_rad)]);
            }
            w.write_record(&row)?;
        }
        w.flush()?;
    }
    std::fs::rename(tmp, path)
}
