//! `drillsim uq` and `drillsim uq-merge`: uncertain case values (docs/model.md §20).

use super::{CliError, input_error, load_case, parse_window};
use clap::Args;
use drillsim::case::uncertain::UncertainDoc;
use drillsim::case::validate::fmt_num;
use drillsim::case::{IntegratorKind, parse_case};
use drillsim::output::Window;
use drillsim::uncertainty::files::{
    PART_FILE, PART_FORMAT, UqContext, UqPart, UqSummary, merge_parts, samples_csv, write_outputs,
};
use drillsim::uncertainty::{UqPlan, distributions, prepare_runs, run_uq};
use std::path::PathBuf;
use std::time::Instant;

/// Name of the case used when none is given.
const DEFAULT_CASE_NAME: &str = "qiu-yang-2013/uq-stick-slip-15";
/// The paper's 15 rad/s case with μ₀ and the rock's Young's modulus uncertain.
const DEFAULT_CASE_TOML: &str = include_str!("../../examples/qiu-yang-2013/uq-stick-slip-15.toml");

/// Arguments of `drillsim uq`.
#[derive(Debug, Args)]
pub struct UqArgs {
    /// Case file (TOML) with `[[uncertain]]` entries; the paper's 15 rad/s case with μ₀ and rock
    /// stiffness uncertain when omitted.
    pub case: Option<PathBuf>,
    /// Number of samples N (≥ 2); with --sobol the rows of the Saltelli design (N (d + 2) runs).
    #[arg(long, default_value_t = 100, value_parser = parse_samples, allow_hyphen_values = true)]
    pub samples: u64,
    /// Output folder (created if needed).
    #[arg(long, default_value = "drillsim-uq-out")]
    pub out: PathBuf,
    /// Seed of the parameter draws and of the noise streams. Default: the case's
    /// `monte_carlo.seed`, else 0.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (1 to 256). Default: all cores. The output does not depend on it.
    #[arg(long, value_parser = super::parse_threads, allow_hyphen_values = true)]
    pub threads: Option<usize>,
    /// Window `T0:T1` in seconds of the metrics. Default: the second half of the run after its
    /// last set-point change.
    #[arg(long, value_parser = parse_window, allow_hyphen_values = true)]
    pub window: Option<Window>,
    /// Sensitivity: the Saltelli design and first-order and total Sobol indices of each output.
    #[arg(long)]
    pub sobol: bool,
    /// Run only part K of P (`K/P`, 1 ≤ K ≤ P): contiguous rows, written to `OUT/uq-part.json`
    /// for `drillsim uq-merge`.
    #[arg(long, value_parser = parse_part)]
    pub part: Option<(u64, u64)>,
    /// Override the simulated time per run [s].
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Override the time step: seconds, or `auto` for a safe step of the nominal case.
    #[arg(long, value_parser = super::parse_step, allow_hyphen_values = true)]
    pub dt: Option<drillsim::case::StepSize>,
    /// Override the integrator (`paper`, `central`, `dopri45`).
    #[arg(long, value_parser = super::parse_integrator)]
    pub integrator: Option<IntegratorKind>,
    /// Also draw the figures into `OUT/plots/`.
    #[arg(long)]
    pub plots: bool,
}

/// Arguments of `drillsim uq-merge`.
#[derive(Debug, Args)]
pub struct UqMergeArgs {
    /// The output folders of the parts (`drillsim uq --part K/P --out DIR`), any order.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Output folder of the merged run.
    #[arg(long, default_value = "drillsim-uq-out")]
    pub out: PathBuf,
    /// Also draw the figures into `OUT/plots/`.
    #[arg(long)]
    pub plots: bool,
}

fn parse_samples(s: &str) -> Result<u64, String> {
    super::whole_count(s, 2, 10_000_000)
        .ok_or_else(|| format!("--samples = {s}: must be a whole number from 2 to 10000000"))
}

use super::parse_part;

fn sha256_hex(text: &str) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// What `drillsim uq` settles before any run (and before its output folder).
pub(super) struct UqPrepared {
    pub source: drillsim::case::CaseSource,
    pub model: drillsim::model::Model,
    pub req: drillsim::simulation::RunRequest,
    pub seed: u64,
    pub plan: UqPlan,
    /// The rows this process runs.
    pub rows: std::ops::Range<u64>,
    /// The uncertain paths, in the entries' order.
    pub paths: Vec<String>,
    /// The drawn runs of `rows`, every one a valid case.
    pub runs: Vec<drillsim::uncertainty::PreparedRun>,
    pub threads: usize,
    pub context: UqContext,
}

/// The checks of `drillsim uq` and its drawn runs of the rows `rows(plan)` (bad input: exit 2).
pub(super) fn prepare(
    args: &UqArgs,
    rows: impl FnOnce(&UqPlan) -> Result<std::ops::Range<u64>, CliError>,
) -> Result<UqPrepared, CliError> {
    let (case, source) = match &args.case {
        Some(_) => load_case(args.case.as_ref())?,
        None => parse_case(DEFAULT_CASE_NAME, DEFAULT_CASE_TOML)
            .map_err(|e| CliError::Input(miette::Report::new(e)))?,
    };
    if case.uncertain.is_empty() {
        return Err(input_error(format!(
            "case `{}` has no [[uncertain]] entries: give at least one uncertain value (see \
             docs/case-format.md, `[[uncertain]]`)",
            source.name
        )));
    }
    let model = super::build_model(&case, &source)?;
    let windows: Vec<Window> = args.window.into_iter().collect();
    let req = super::request_with_overrides(
        &model,
        &case,
        &source,
        args.duration,
        args.integrator,
        args.dt,
        &windows,
    )?;
    super::check_step_count(&req, args.dt.is_some(), args.duration.is_some())?;
    let s0 = case.noise.intensity;
    if s0 != 0.0 && req.integrator == IntegratorKind::Dopri45 {
        return Err(input_error(
            "--integrator dopri45: dopri45 is a deterministic reference and the case has a random \
             bit torque (noise.intensity > 0); use paper or central",
        ));
    }
    let seed = args.seed.or(case.monte_carlo.seed).unwrap_or(0);
    let plan = UqPlan {
        samples: args.samples,
        sobol: args.sobol,
        inputs: case.uncertain.len(),
        seed,
    };
    let rows = rows(&plan)?;
    let samplers = distributions::samplers(&case.uncertain).map_err(input_error)?;
    let doc = UncertainDoc::new(&source.text, &case.uncertain).map_err(input_error)?;
    let paths: Vec<String> = case.uncertain.iter().map(|u| u.path.clone()).collect();
    let prepared = prepare_runs(&doc, &paths, &plan, &samplers, rows.clone())
        .map_err(|bad| input_error(format!("case `{}`: {bad}", source.name)))?;
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let window = req.windows[0];
    let context = UqContext {
        title: case.title.clone(),
        case_sha256: sha256_hex(&source.text),
        plan,
        inputs: case.uncertain.clone(),
        s0,
        integrator: req.integrator.name().to_string(),
        dt_s: req.dt,
        duration_s: req.duration,
        window_s: [window.t0, window.t1],
    };
    Ok(UqPrepared {
        source,
        model,
        req,
        seed,
        plan,
        rows,
        paths,
        runs: prepared,
        threads,
        context,
    })
}

/// Runs `drillsim uq`.
pub fn run(args: UqArgs) -> Result<(), CliError> {
    let UqPrepared {
        source,
        model,
        req,
        seed,
        plan,
        rows,
        paths,
        runs: prepared,
        threads,
        context,
        ..
    } = prepare(&args, |plan| match args.part {
        None => Ok(0..plan.samples),
        Some((k, p)) => plan.part_rows(k - 1, p).ok_or_else(|| {
            input_error(format!(
                "--part {k}/{p}: there are only {} rows (samples) to split; use at most {} parts",
                plan.samples, plan.samples
            ))
        }),
    })?;
    let dir = super::durable::prepare_output(&args.out, false)?;
    let window = req.windows[0];
    println!(
        "drillsim uq: {} — {} inputs ({}), {} {} → {} runs{} of {} s (step {} s, {}), window \
         {}–{} s, seed {seed}, {threads} threads",
        source.name,
        plan.inputs,
        paths.join(", "),
        plan.samples,
        if plan.sobol {
            "Saltelli rows"
        } else {
            "samples"
        },
        prepared.len(),
        match args.part {
            Some((k, p)) => format!(" (part {k}/{p}: rows {}..{})", rows.start, rows.end),
            None => String::new(),
        },
        fmt_num(req.duration),
        fmt_num(req.dt),
        req.integrator.name(),
        fmt_num(window.t0),
        fmt_num(window.t1),
    );
    let mut progress = super::progress::Progress::new("drillsim uq", prepared.len() as u64, "runs");
    let interrupt = super::durable::Interrupt::install()?;
    let start = Instant::now();
    let runs = run_uq(
        &model,
        &prepared,
        &req,
        seed,
        threads,
        interrupt.flag(),
        &mut |done, _| progress.update(done),
    )
    .map_err(|e| CliError::Failure(miette::miette!("{e}")))?;
    progress.finish();
    if interrupt.raised() {
        let done = runs.len();
        dir.discard();
        return Err(interrupt.error(format!(
            "{done} of {} runs had finished; nothing was written to {} (run the command again)",
            prepared.len(),
            args.out.display()
        )));
    }
    let wall = start.elapsed().as_secs_f64();
    let reused = runs.iter().filter(|r| r.reused_matrices).count();
    let fail = |e: std::io::Error| {
        CliError::Failure(miette::miette!(
            "cannot write into {}: {e}",
            args.out.display()
        ))
    };
    let staging = dir.staging().to_path_buf();
    println!(
        "{} runs in {wall:.2} s wall time; {reused} reused the nominal matrices and factorisation, \
         {} were assembled and factorised anew",
        runs.len(),
        runs.len() - reused
    );
    if let Some((k, p)) = args.part {
        let part = UqPart {
            format: PART_FORMAT.to_string(),
            context: context.clone(),
            part: k,
            parts: p,
            row_start: rows.start,
            row_end: rows.end,
            runs: runs.clone(),
        };
        drillsim::output::files::write_json(&staging.join(PART_FILE), &part).map_err(fail)?;
        std::fs::write(staging.join("samples.csv"), samples_csv(&context, &runs)).map_err(fail)?;
        commit(dir, &args.out)?;
        println!(
            "part {k}/{p}: rows {}..{} written to {} for `drillsim uq-merge`",
            rows.start,
            rows.end,
            args.out.join(PART_FILE).display()
        );
        return Ok(());
    }
    let summary = write_outputs(&staging, &context, &runs).map_err(fail)?;
    commit(dir, &args.out)?;
    print_summary(&summary);
    println!("wrote {}/samples.csv and summary.json", args.out.display());
    if args.plots {
        super::plot::write_plots(&args.out, &drillsim::plot::PlotOptions::default())?;
    }
    Ok(())
}

pub(super) fn commit(
    dir: drillsim::output::staging::OutputDir,
    out: &std::path::Path,
) -> Result<(), CliError> {
    dir.commit().map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot move the finished output into {}: {e}",
            out.display()
        ))
    })
}

/// Runs `drillsim uq-merge`.
pub fn run_merge(args: UqMergeArgs) -> Result<(), CliError> {
    let mut parts = Vec::new();
    for dir in &args.parts {
        let path = dir.join(PART_FILE);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| input_error(format!("{}: cannot read the part: {e}", path.display())))?;
        let part: UqPart = serde_json::from_str(&text)
            .map_err(|e| input_error(format!("{}: not a uq part file: {e}", path.display())))?;
        parts.push(part);
    }
    let (context, runs) = merge_parts(parts).map_err(input_error)?;
    let dir = super::durable::prepare_output(&args.out, false)?;
    let summary = write_outputs(dir.staging(), &context, &runs).map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot write into {}: {e}",
            args.out.display()
        ))
    })?;
    commit(dir, &args.out)?;
    print_summary(&summary);
    println!(
        "merged {} parts ({} runs) into {}/samples.csv and summary.json",
        args.parts.len(),
        runs.len(),
        args.out.display()
    );
    if args.plots {
        super::plot::write_plots(&args.out, &drillsim::plot::PlotOptions::default())?;
    }
    Ok(())
}

fn g(v: Option<f64>) -> String {
    v.map_or("—".to_string(), |x| format!("{x:.4}"))
}

/// The console lines of a summary.
pub fn print_summary(s: &UqSummary) {
    let pr = |name: &str, p: &drillsim::uncertainty::stats::Proportion| {
        println!(
            "P({name}) = {} ({} of {}), Wilson 95 % [{:.4}, {:.4}]",
            g(p.p),
            p.count,
            p.n,
            p.wilson95[0],
            p.wilson95[1]
        );
    };
    pr("stick-slip", &s.p_stick_slip);
    pr("bit bounce", &s.p_bit_bounce);
    if s.runs_diverged > 0 {
        println!(
            "{} runs diverged (left out of the statistics)",
            s.runs_diverged
        );
    }
    println!(
        "{:<22} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "output", "mean", "σ", "5 %", "50 %", "95 %"
    );
    for (name, sp) in &s.outputs {
        if name == "stick_slip" {
            continue;
        }
        println!(
            "{name:<22} {:>12} {:>12} {:>12} {:>12} {:>12}",
            g(sp.mean),
            g(sp.std),
            g(sp.q05),
            g(sp.q50),
            g(sp.q95)
        );
    }
    if let Some(sobol) = &s.sobol {
        println!("Sobol indices (bootstrap 95 % intervals):");
        for o in sobol {
            for (i, input) in s.context.inputs.iter().enumerate() {
                let (f, t) = (&o.indices.first[i], &o.indices.total[i]);
                println!(
                    "  {:<22} {:<26} S = {} [{}, {}]  S_T = {} [{}, {}]",
                    o.output,
                    input.path,
                    g(f.value),
                    g(f.ci95[0]),
                    g(f.ci95[1]),
                    g(t.value),
                    g(t.ci95[0]),
                    g(t.ci95[1])
                );
            }
        }
    }
    if let Some(m) = &s.most_influential_on_ssi {
        println!("most influential input on the SSI: {m}");
    }
}
