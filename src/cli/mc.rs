//! `drillsim mc`: Monte Carlo under random bit torque (docs/model.md §10, §14).

use super::{CliError, input_error, load_case, parse_window};
use clap::Args;
use drillsim::case::validate::fmt_num;
use drillsim::case::{IntegratorKind, parse_case};
use drillsim::linalg::memory::human_bytes;
use drillsim::monte_carlo::files::{
    CheckedBlock, McDivergence, McIdentity, McPartial, McSummary, PARTIAL_FORMAT, checkpoint_dir,
    has_checkpoint, paths_header, read_checkpoint, write_checkpoint_block, write_checkpoint_run,
    write_partial_json, write_path_rows, write_stats_csv,
};
use drillsim::monte_carlo::{
    Accumulator, BLOCK, EnsembleError, EnsembleHooks, EnsemblePlan, EnsembleStatus, MC_CHANNELS,
    McError, McRequest, check_mc_memory, check_mc_request, run_monte_carlo_with,
};
use drillsim::output::Window;
use drillsim::output::files::{LimitsSummary, StaticSummary, write_json};
use drillsim::output::staging::{disk_free_bytes, staging_path};
use drillsim::simulation::RunError;
use indicatif::{ProgressBar, ProgressState, ProgressStyle};
use std::io::IsTerminal;
use std::io::{Seek, Write};
use std::path::PathBuf;
use std::time::Instant;

/// Name of the case used when none is given.
const DEFAULT_CASE_NAME: &str = "qiu-yang-2013/mc-s0-200";
/// The paper's Monte Carlo case (ω_d = 30 rad/s, r_h = 0.6, S₀ = 200, 100 samples, 80 s).
const DEFAULT_CASE_TOML: &str = include_str!("../../examples/qiu-yang-2013/mc-s0-200.toml");
/// Samples when neither the command line nor the case says (the paper's count).
const DEFAULT_SAMPLES: u64 = 100;

/// Arguments of `drillsim mc`.
#[derive(Debug, Args)]
pub struct McArgs {
    /// Case file (TOML); the paper's Monte Carlo case (ω_d = 30 rad/s, S₀ = 200) when omitted.
    pub case: Option<PathBuf>,
    /// Number of samples N (≥ 2). Default: the case's `monte_carlo.samples`, else 100.
    #[arg(long, value_parser = parse_samples, allow_hyphen_values = true)]
    pub samples: Option<u64>,
    /// Noise intensity S₀ [(N·m)²·s] (≥ 0). Default: the case's `noise.intensity`.
    #[arg(long, allow_hyphen_values = true)]
    pub s0: Option<f64>,
    /// Seed of the noise streams. Default: the case's `monte_carlo.seed`, else 0.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (1 to 256). Default: all cores. The output does not depend on it.
    #[arg(long, value_parser = super::parse_threads, allow_hyphen_values = true)]
    pub threads: Option<usize>,
    /// Output folder (created if needed).
    #[arg(long, default_value = "drillsim-mc-out")]
    pub out: PathBuf,
    /// Window `T0:T1` in seconds for the summary figures; repeat for several. Default: the second
    /// half of the run after its last set-point change (of the whole run when there is none).
    #[arg(long = "window", value_parser = parse_window, allow_hyphen_values = true)]
    pub windows: Vec<Window>,
    /// Keep the paths of the first P samples in `paths.csv`.
    #[arg(long, default_value_t = 0)]
    pub keep_paths: u64,
    /// Override the simulated time per sample [s].
    #[arg(long, allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Override the time step: seconds, or `auto` for a safe step of the integrator.
    #[arg(long, value_parser = super::parse_step, allow_hyphen_values = true)]
    pub dt: Option<drillsim::case::StepSize>,
    /// Override the integrator: `paper` (the paper's scheme) or `central` (second order, larger
    /// stable steps); `dopri45` is deterministic and is refused.
    #[arg(long, value_parser = super::parse_integrator)]
    pub integrator: Option<IntegratorKind>,
    /// Also draw the figures into `OUT/plots/` (as `drillsim plot OUT` does).
    #[arg(long)]
    pub plots: bool,
    /// Run only part K of P (`K/P`, 1 ≤ K ≤ P): contiguous whole blocks of 16 samples, written to
    /// `OUT/partial.json` for `drillsim mc-merge` instead of the statistics.
    #[arg(long, value_parser = parse_part)]
    pub part: Option<(u64, u64)>,
    /// Continue the interrupted run of the same command from its checkpoint (finished blocks of
    /// 16 samples, kept beside `--out`); the result is bit-identical to an uninterrupted run.
    /// The thread count may differ.
    #[arg(long)]
    pub resume: bool,
    /// Geometric stiffness (docs/model.md §17): `off` (the paper), `static` (K_G of the static
    /// state of the set point in force) or `dynamic` (K_G of the current axial strain, every step).
    /// Overrides the case's `[model] geometric_stiffness`.
    #[arg(long, value_enum)]
    pub geometric_stiffness: Option<super::GeometricArg>,
    /// Units of the console lines: `si` (default) or `field` (bit speed in rpm, displacements in
    /// inches, WOB in klbf, TOB in kft·lbf); the CSV and JSON files stay SI.
    #[arg(long, value_enum, default_value = "si")]
    pub units: super::UnitsArg,
    /// Also run every sample's linearised response on the same noise and report the
    /// control-variate estimators of mean and σ, their standard errors and the variance
    /// reduction per channel (docs/model.md §19) in `summary.json` and on the console. The plain
    /// statistics (`stats.csv`) are unchanged. Needs the paper integrator.
    #[arg(long)]
    pub control_variate: bool,
}

use drillsim::case::validate::MAX_SAMPLES;

/// Parses `--samples`: a whole number from 2 to [`MAX_SAMPLES`].
fn parse_samples(s: &str) -> Result<u64, String> {
    super::whole_count(s, 2, MAX_SAMPLES).ok_or_else(|| {
        format!(
            "--samples = {s}: must be a whole number from 2 (a standard deviation needs two \
             samples) to {MAX_SAMPLES} (2^53, the largest count exact in double precision)"
        )
    })
}

use super::parse_part;

/// Reports merged samples: a bar on a terminal (with the rate), plain lines every few seconds
/// otherwise ([`super::progress::LineProgress`]).
pub(super) struct Progress {
    bar: Option<ProgressBar>,
    lines: super::progress::LineProgress,
    start: Instant,
}

impl Progress {
    pub(super) fn new(total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total);
            let style = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} samples, {rate}, {eta} left",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .with_key("rate", |s: &ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = write!(w, "{:.2} samples/s", s.per_sec());
            })
            .progress_chars("=> ");
            bar.set_style(style);
            bar
        });
        Self {
            bar,
            lines: super::progress::LineProgress::new("drillsim mc"),
            start: Instant::now(),
        }
    }

    pub(super) fn update(&mut self, done: u64, total: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(done);
            return;
        }
        let rate = done as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
        self.lines.report(done as f64 / total.max(1) as f64, || {
            format!("{done}/{total} samples, {rate:.2} samples/s")
        });
    }

    pub(super) fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// Maps a refusal of the request to an input error naming the flag or the case key.
fn refusal(e: McError, args: &McArgs, source: &drillsim::case::CaseSource) -> CliError {
    match e {
        McError::Run(RunError::UnstableStep { dt, limits }) => super::unstable_step(
            dt,
            &limits,
            args.dt.is_some() || args.integrator.is_some(),
            source,
        ),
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
        McError::Run(
            e @ (RunError::Numerical(_) | RunError::Interrupted { .. } | RunError::Output(_)),
        ) => CliError::Failure(miette::miette!("{e}")),
        e @ McError::Memory { .. } => input_error(e),
        McError::Ensemble(e) => input_error(e),
    }
}

/// What `drillsim mc` settles before any work (shared with the MPI run, `super::mc_mpi`).
pub(super) struct Prepared {
    /// The case.
    pub case: drillsim::case::Case,
    /// Its source text and name (with the command line's overrides appended).
    pub source: drillsim::case::CaseSource,
    /// The model.
    pub model: drillsim::model::Model,
    /// The request.
    pub req: McRequest,
    /// The samples of `--part`, if given.
    pub range: Option<std::ops::Range<u64>>,
}

/// Checks the command line and the case and builds the model and the request, refusing bad
/// input (exit 2) before any work.
pub(super) fn prepare(args: &McArgs) -> Result<Prepared, CliError> {
    let (mut case, source) = match &args.case {
        Some(_) => load_case(args.case.as_ref())?,
        None => parse_case(DEFAULT_CASE_NAME, DEFAULT_CASE_TOML)
            .map_err(|e| CliError::Input(miette::Report::new(e)))?,
    };
    // The override is part of what the samples are (a resumed or merged run must have the same).
    let mut source = source;
    if let Some(g) = args.geometric_stiffness {
        case.model.geometric_stiffness = g.into();
        source.text.push_str(&format!(
            "\n# drillsim mc --geometric-stiffness {}\n",
            case.model.geometric_stiffness.name()
        ));
    }
    if case.top.fix_axial || case.top.fix_torsion {
        return Err(input_error(format!(
            "{}: `top.fix_axial` and `top.fix_torsion` must be false for a run: the top carries the \
             hook load and the top-drive torque (docs/model.md §4, §9); clamped tops are for modal analysis",
            source.name
        )));
    }
    let integrator = args.integrator.unwrap_or(case.simulation.integrator);
    if integrator == IntegratorKind::Dopri45 {
        return Err(input_error(format!(
            "{}: integrator \"dopri45\" is a deterministic reference and cannot take the random bit \
             torque; use \"paper\" (the paper's scheme) or \"central\" for Monte Carlo",
            source.name
        )));
    }
    if args.control_variate && integrator != IntegratorKind::Paper {
        return Err(input_error(format!(
            "--control-variate: the linearised samples are the tangent map of the paper scheme \
             (docs/model.md §19); integrator \"{}\" is in force: use --integrator paper",
            integrator.name()
        )));
    }
    if args.control_variate && args.part.is_some() {
        return Err(input_error(
            "--control-variate with --part: the control variate needs every sample in one run",
        ));
    }
    let model = super::build_model(&case, &source)?;

    // The request: the case's settings with the command line's overrides.
    let run = super::request_with_overrides(
        &model,
        &case,
        &source,
        args.duration,
        Some(integrator),
        args.dt,
        &args.windows,
    )?;
    let samples = match (args.samples, case.monte_carlo.samples) {
        (Some(n), _) if n < 2 => {
            return Err(input_error(format!(
                "--samples = {n}: must be ≥ 2 (a standard deviation needs two samples)"
            )));
        }
        (Some(n), _) | (None, Some(n)) => n,
        (None, None) => DEFAULT_SAMPLES,
    };
    let s0 = match args.s0 {
        Some(s) if !(s.is_finite() && s >= 0.0) => {
            return Err(input_error(format!(
                "--s0 = {s}: the noise intensity must be a finite number ≥ 0 [(N·m)²·s]"
            )));
        }
        Some(s) => s,
        None if case.noise.intensity == 0.0 => {
            return Err(input_error(format!(
                "{}: noise.intensity = 0: without a random bit torque every sample is the same \
                 deterministic run (standard deviations 0); give --s0 S with S > 0, or --s0 0 to \
                 run identical samples anyway",
                source.name
            )));
        }
        None => case.noise.intensity,
    };
    let threads = match args.threads {
        Some(t) => t,
        None => std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(super::MAX_THREADS),
    };
    if args.keep_paths > samples {
        return Err(input_error(format!(
            "--keep-paths = {}: must be ≤ the sample count {samples}",
            args.keep_paths
        )));
    }
    let range = match args.part {
        None => None,
        Some((k, p)) => {
            if args.keep_paths > 0 || args.plots {
                return Err(input_error(
                    "--part: --keep-paths and --plots need a single run (a part has no paths and \
                     no final statistics; merge the parts with `drillsim mc-merge` and plot that)",
                ));
            }
            Some(
                drillsim::monte_carlo::part_range(samples, k - 1, p).ok_or_else(|| {
                    input_error(format!(
                        "--part {k}/{p}: {samples} samples make {} blocks of {}; P must not exceed it",
                        samples.div_ceil(drillsim::monte_carlo::BLOCK),
                        drillsim::monte_carlo::BLOCK
                    ))
                })?,
            )
        }
    };
    let req = McRequest {
        run,
        samples,
        s0,
        seed: args.seed.or(case.monte_carlo.seed).unwrap_or(0),
        threads,
        keep_paths: args.keep_paths,
    };
    // Refuse before any work: windows, the stability limit, memory and disk.
    check_mc_request(&model, &req).map_err(|e| refusal(e, args, &source))?;
    if args.control_variate {
        drillsim::covariance::check_covariance_request(&model, &req.run)
            .map_err(|e| input_error(format!("--control-variate: {e}")))?;
    }
    let part_blocks = range
        .as_ref()
        .map_or(0, |r| (r.end - r.start).div_ceil(BLOCK));
    check_mc_memory(&req, false, part_blocks).map_err(|e| refusal(e, args, &source))?;
    super::check_step_count(&req.run, args.dt.is_some(), args.duration.is_some())?;
    Ok(Prepared {
        case,
        source,
        model,
        req,
        range,
    })
}

/// Runs `drillsim mc`.
pub fn run(args: McArgs) -> Result<(), CliError> {
    let Prepared {
        case,
        source,
        model,
        req,
        range,
    } = prepare(&args)?;

    // The output folder: checked before any work; the new files (and the checkpoint) are built
    // beside it and replace it only when complete.
    let had_checkpoint = !args.resume
        && staging_path(&args.out).is_some_and(|s| has_checkpoint(&checkpoint_dir(&s)));
    let dir = super::durable::prepare_output(&args.out, args.resume)?;
    if had_checkpoint {
        eprintln!(
            "drillsim mc: removed the checkpoint of an earlier interrupted run (to continue one, \
             give the same command with --resume)"
        );
    }
    let spec = req.spec();
    let rows = spec.rows();
    // The checkpoint is kept until the run ends: one block per BLOCK samples of this process. A
    // part writes partial.json (its blocks' statistics again) instead of stats.csv and paths.
    let own_samples = range.as_ref().map_or(req.samples, |r| r.end - r.start);
    let blocks = own_samples.div_ceil(drillsim::monte_carlo::stats::BLOCK);
    let checkpoint =
        drillsim::monte_carlo::files::checkpoint_bytes_bound(blocks, rows, source.text.len());
    let outputs = if range.is_some() {
        checkpoint
    } else {
        (req.keep_paths as f64 * (MC_CHANNELS.len() + 2) as f64
            + (4 * MC_CHANNELS.len() + 1) as f64)
            * rows as f64
            * 24.0
    };
    // On --resume the finished blocks and paths are on the disk already (and out of its free
    // space).
    let present = if args.resume {
        drillsim::output::staging::tree_bytes(dir.staging()) as f64
    } else {
        0.0
    };
    let disk = (outputs + checkpoint - present).max(0.0);
    if let Some(free) = disk_free_bytes(dir.staging())
        && disk > free as f64
    {
        if !args.resume {
            dir.discard();
        }
        let what = if range.is_some() {
            "partial.json".to_string()
        } else {
            format!("stats.csv, the {} kept paths of paths.csv", req.keep_paths)
        };
        let advice = if args.resume {
            "free space (the run's settings are fixed once it has started)"
        } else {
            "lower --keep-paths or --samples, shorten --duration, raise \
             simulation.output_interval_s or free space"
        };
        return Err(input_error(format!(
            "--out {}: {what} and the checkpoint of {blocks} blocks of {} samples would take \
             about {}{} ({rows} output times over --duration {} s); the file system has {} \
             free: {advice}",
            args.out.display(),
            drillsim::monte_carlo::stats::BLOCK,
            human_bytes(disk),
            if args.resume {
                " beyond what is already written"
            } else {
                ""
            },
            fmt_num(req.run.duration),
            human_bytes(free as f64)
        )));
    }
    let times = spec.times();
    let sample_range = range.clone().unwrap_or(0..req.samples);
    let identity = McIdentity {
        version: env!("CARGO_PKG_VERSION").to_string(),
        case_text: source.text.clone(),
        samples: req.samples,
        sample_start: sample_range.start,
        sample_end: sample_range.end,
        s0: req.s0,
        seed: req.seed,
        integrator: req.run.integrator.name().to_string(),
        dt: req.run.dt,
        n_steps: spec.n_steps,
        output_every: spec.output_every,
        keep_paths: req.keep_paths,
        block_size: BLOCK,
        channels: MC_CHANNELS.iter().map(|c| c.to_string()).collect(),
    };
    let ckdir = checkpoint_dir(dir.staging());
    let fail = |e: std::io::Error| {
        CliError::Failure(miette::miette!(
            "cannot write in {}: {e}; the previous contents of {} are untouched",
            dir.staging().display(),
            args.out.display()
        ))
    };
    let paths_file = dir.staging().join("paths.csv");
    let header = paths_header(&MC_CHANNELS);
    let (resume_blocks, paths_bytes, wall_before) = if args.resume {
        if !has_checkpoint(&ckdir) {
            dir.discard();
            return Err(input_error(format!(
                "--resume: there is no interrupted run to continue for --out {} (no checkpoint \
                 in {}); run without --resume",
                args.out.display(),
                ckdir.display()
            )));
        }
        let loaded = read_checkpoint(&ckdir).map_err(|e| {
            input_error(format!(
                "--resume: {e}; run without --resume to start afresh"
            ))
        })?;
        if let Some(what) = loaded.identity.difference(&identity) {
            return Err(input_error(format!(
                "--resume: the checkpoint in {} is of another run: the {what} differs; give the \
                 interrupted run's settings, or run without --resume to start afresh",
                ckdir.display()
            )));
        }
        if loaded.discarded > 0 {
            eprintln!(
                "drillsim mc: {} damaged or out-of-order checkpoint blocks removed; they are run again",
                loaded.discarded
            );
        }
        if req.keep_paths > 0 && !loaded.blocks.is_empty() {
            let len = std::fs::metadata(&paths_file).map_or(0, |m| m.len());
            if len < loaded.paths_bytes {
                return Err(input_error(format!(
                    "--resume: {} is shorter than the checkpoint records ({len} < {} bytes); run \
                     without --resume to start afresh",
                    paths_file.display(),
                    loaded.paths_bytes
                )));
            }
        }
        eprintln!(
            "drillsim mc: resuming after {} checkpointed blocks ({} of {} samples)",
            loaded.blocks.len(),
            (loaded.blocks.len() as u64 * BLOCK).min(sample_range.end - sample_range.start),
            sample_range.end - sample_range.start
        );
        (loaded.blocks, loaded.paths_bytes, loaded.wall_time_s)
    } else {
        write_checkpoint_run(&ckdir, &identity, &times).map_err(fail)?;
        (Vec::new(), 0, 0.0)
    };
    // paths.csv is streamed into the staging folder as the kept samples are merged.
    let paths = if req.keep_paths > 0 {
        let opened = if resume_blocks.is_empty() {
            std::fs::File::create(&paths_file).and_then(|mut f| {
                f.write_all(header.as_bytes())?;
                Ok((f, header.len() as u64))
            })
        } else {
            std::fs::OpenOptions::new()
                .write(true)
                .open(&paths_file)
                .and_then(|mut f| {
                    f.set_len(paths_bytes)?;
                    f.seek(std::io::SeekFrom::End(0))?;
                    Ok((f, paths_bytes))
                })
        };
        let (f, n) = opened.map_err(fail)?;
        Some(Counting {
            inner: std::io::BufWriter::with_capacity(1 << 16, f),
            bytes: n,
        })
    } else {
        None
    };
    let interrupt = super::durable::Interrupt::install()?;

    let part_note = match (&range, args.part) {
        (Some(r), Some((k, p))) => format!(" (part {k}/{p}: samples {}..{})", r.start, r.end),
        _ => String::new(),
    };
    eprintln!(
        "drillsim mc: {} — {} DOFs, Δt = {} s, {} s ({} steps) per sample, {} samples{part_note}, S₀ = {}, seed {}, {} threads",
        source.name,
        model.n_dofs(),
        drillsim::output::format::fmt_step(req.run.dt),
        fmt_num(req.run.duration),
        req.run.n_steps(),
        req.samples,
        fmt_num(req.s0),
        req.seed,
        req.threads
    );
    let mut checkpoint = Checkpointer {
        dir: ckdir.clone(),
        paths,
        times: &times,
        interrupt: &interrupt,
        wall_before,
        start: Instant::now(),
    };
    let plan = EnsemblePlan {
        range: sample_range.clone(),
        keep_blocks: range.is_some(),
        resume: &resume_blocks,
    };
    let mut progress = Progress::new(sample_range.end - sample_range.start);
    let mut report = |done, total| progress.update(done, total);
    let result = run_monte_carlo_with(&model, &req, &plan, &mut checkpoint, &mut report);
    progress.finish();
    let resume_hint = super::durable::resume_command();
    let result = match result {
        Ok(r) => r,
        Err(McError::Ensemble(EnsembleError::Output(e))) => {
            eprintln!("drillsim mc: once the problem is fixed, continue with:\n  {resume_hint}");
            return Err(CliError::Failure(miette::miette!(
                "cannot write the checkpoint in {}: {e}; the previous contents of {} are \
                 untouched; continue with the command above",
                ckdir.display(),
                args.out.display()
            )));
        }
        Err(e) => {
            dir.discard();
            return Err(CliError::Failure(miette::miette!("{e}")));
        }
    };
    let ens = &result.ensemble;
    if let EnsembleStatus::Interrupted { samples } = ens.status {
        eprintln!("drillsim mc: to continue this run, give:\n  {resume_hint}");
        return Err(interrupt.error(format!(
            "{samples} of {} samples done and checkpointed ({} blocks of {BLOCK} in {}); the \
             previous contents of {} are untouched; continue with the command above",
            sample_range.end - sample_range.start,
            samples.div_ceil(BLOCK),
            ckdir.display(),
            args.out.display()
        )));
    }
    if let Some(w) = checkpoint.paths.take() {
        w.inner
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .map_err(fail)?;
    }
    let wall_time_s = wall_before + ens.wall_time_s;
    let staging = dir.staging().to_path_buf();
    if range.is_none() {
        write_stats_csv(&staging.join("stats.csv"), ens).map_err(fail)?;
    }
    let (status, divergence) = match &ens.status {
        EnsembleStatus::Ok | EnsembleStatus::Interrupted { .. } => ("ok", None),
        EnsembleStatus::Diverged { sample, divergence } => (
            "diverged",
            Some(McDivergence {
                sample: *sample,
                time_s: divergence.time,
                step: divergence.step,
                quantity: divergence.what.clone(),
            }),
        ),
    };
    let mut summary = McSummary {
        case: source.name.clone(),
        title: case.title.clone(),
        dofs: model.n_dofs(),
        integrator: req.run.integrator.name().to_string(),
        dt: req.run.dt,
        duration_s: req.run.duration,
        output_interval_s: req.run.output_every() as f64 * req.run.dt,
        steps_per_sample: req.run.n_steps(),
        samples: req.samples,
        samples_completed: ens.stats.count(),
        s0: req.s0,
        seed: req.seed,
        generator: "ChaCha8 (rand_chacha), key from seed, stream = sample index; \
                    rand_distr StandardNormal"
            .to_string(),
        threads: req.threads,
        wall_time_s,
        status: status.to_string(),
        divergence,
        static_state: StaticSummary::from(&result.static_state),
        stability: LimitsSummary::from(&result.limits),
        windows: result.windows.clone(),
        set_point_changes: drillsim::output::files::set_point_changes(
            &model.schedule,
            req.run.duration,
        ),
        control_variate: None,
    };
    let mut cv_summary = None;
    if args.control_variate && range.is_none() && matches!(ens.status, EnsembleStatus::Ok) {
        eprintln!(
            "drillsim mc: control variate: the linear covariance and the paired linear samples"
        );
        let cv = drillsim::covariance::control::run_control_variate(&model, &req)
            .map_err(|e| CliError::Failure(miette::miette!("--control-variate: {e}")))?;
        summary.control_variate = serde_json::to_value(&cv.summary).ok();
        drillsim::covariance::write_stats_csv(&staging.join("linear_stats.csv"), &cv.covariance)
            .map_err(fail)?;
        cv_summary = Some(cv.summary);
    }
    let commit = |dir: drillsim::output::staging::OutputDir| {
        let _ = std::fs::remove_dir_all(&ckdir);
        dir.commit().map_err(|e| {
            CliError::Failure(miette::miette!(
                "cannot move the finished output into {}: {e}",
                args.out.display()
            ))
        })
    };
    if let (Some(r), Some((k, p)), EnsembleStatus::Ok) = (&range, args.part, &ens.status) {
        summary.status = "partial".to_string();
        let first_block = r.start / BLOCK;
        let mut partial = McPartial {
            format: PARTIAL_FORMAT.to_string(),
            case_text: source.text.clone(),
            summary: summary.clone(),
            windows: req.run.windows.iter().map(|w| [w.t0, w.t1]).collect(),
            block_size: BLOCK,
            part: k,
            parts: p,
            sample_start: r.start,
            sample_end: r.end,
            times: ens.times.clone(),
            channels: ens.channels.iter().map(|c| c.to_string()).collect(),
            blocks: ens
                .stats
                .blocks()
                .iter()
                .enumerate()
                .map(|(i, b)| CheckedBlock::new(first_block + i as u64, b))
                .collect(),
            checksum: String::new(),
        };
        write_partial_json(&staging.join("partial.json"), &mut partial).map_err(fail)?;
        write_json(&staging.join("summary.json"), &summary).map_err(fail)?;
        commit(dir)?;
        println!(
            "part {k}/{p}: samples {}..{} × {} steps in {:.2} s wall time on {} threads; {} for \
             `drillsim mc-merge`",
            r.start,
            r.end,
            req.run.n_steps(),
            wall_time_s,
            req.threads,
            args.out.join("partial.json").display()
        );
        return Ok(());
    }
    write_json(&staging.join("summary.json"), &summary).map_err(fail)?;
    commit(dir)?;

    if let EnsembleStatus::Diverged { sample, divergence } = &ens.status {
        return Err(CliError::Failure(miette::miette!(
            "sample {sample} diverged: {divergence}; statistics of the {} samples before it and \
             status \"diverged\" written to {}",
            ens.stats.count(),
            args.out.display()
        )));
    }
    println!(
        "{} samples × {} steps in {:.2} s wall time on {} threads; outputs in {}",
        req.samples,
        req.run.n_steps(),
        wall_time_s,
        req.threads,
        args.out.display()
    );
    print_windows(&result.windows, args.units.into());
    if let Some(cv) = &cv_summary {
        print_control_variate(cv);
    }
    if args.plots {
        let opts = drillsim::plot::PlotOptions {
            units: args.units.into(),
            ..Default::default()
        };
        super::plot::write_plots(&args.out, &opts)?;
    }
    Ok(())
}

/// The console lines of the window figures (also printed by `drillsim mc-merge`), in `units`
/// (speeds, forces and torques; displacements stay in m).
pub fn print_windows(
    windows: &[drillsim::monte_carlo::McWindow],
    units: drillsim::case::units::DisplayUnits,
) {
    let w_unit = units.angular_velocity(0.0).1;
    let (f_unit, t_unit) = (units.force(0.0).1, units.torque(0.0).1);
    let sp = |x: f64| units.angular_velocity(x).0;
    let (x, x_unit) = (|m: f64| units.displacement(m).0, units.displacement(0.0).1);
    for w in windows {
        println!(
            "window {}–{} s: bit speed mean {:.4} {w_unit}, std {:.4} ± {:.4} {w_unit}; std of bit axial {:.3e} {x_unit}, \
             y {:.3e} {x_unit}, z {:.3e} {x_unit}; std of WOB {:.3e} {f_unit}, TOB {:.3e} {t_unit}",
            fmt_num(w.t0),
            fmt_num(w.t1),
            sp(w.mean_bit_speed),
            sp(w.std_bit_speed),
            sp(w.se_std_bit_speed),
            x(w.std_bit_axial_m),
            x(w.std_bit_y_m),
            x(w.std_bit_z_m),
            units.force(w.std_wob_n).0,
            units.torque(w.std_tob_nm).0
        );
    }
}

/// Counts the bytes written through it.
struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Checkpoints finished blocks and streams kept paths into the staging folder; asks the
/// ensemble to stop on SIGINT/SIGTERM.
struct Checkpointer<'a> {
    dir: PathBuf,
    paths: Option<Counting<std::io::BufWriter<std::fs::File>>>,
    times: &'a [f64],
    interrupt: &'a super::durable::Interrupt,
    wall_before: f64,
    start: Instant,
}

impl EnsembleHooks for Checkpointer<'_> {
    fn keep_paths_in_memory(&self) -> bool {
        false
    }

    fn path(&mut self, sample: u64, path: &[f64]) -> Result<(), String> {
        let Some(w) = &mut self.paths else {
            return Ok(());
        };
        write_path_rows(w, sample, self.times, path).map_err(|e| format!("paths.csv: {e}"))
    }

    fn block(&mut self, index: u64, block: &Accumulator) -> Result<(), String> {
        let mut paths_bytes = 0;
        if let Some(w) = &mut self.paths {
            w.flush()
                .and_then(|()| w.inner.get_ref().sync_data())
                .map_err(|e| format!("paths.csv: {e}"))?;
            paths_bytes = w.bytes;
        }
        let wall = self.wall_before + self.start.elapsed().as_secs_f64();
        write_checkpoint_block(&self.dir, index, block, paths_bytes, wall)
            .map_err(|e| format!("block {index}: {e}"))
    }

    fn stop_requested(&self) -> bool {
        self.interrupt.raised()
    }
}

/// The console lines of the control-variate estimators.
pub fn print_control_variate(cv: &drillsim::covariance::control::CvSummary) {
    for w in &cv.windows {
        println!(
            "control variate, window {}–{} s ({} samples, {:.2} s):",
            fmt_num(w.t0),
            fmt_num(w.t1),
            cv.samples,
            cv.wall_time_s
        );
        for c in &w.channels {
            println!(
                "  {}: σ {:.4e} ± {:.2e} (plain {:.4e} ± {:.2e}, linear {:.4e}; plain − linear {:+.1} %), variance reduction {:.1}×",
                c.channel,
                c.std_cv,
                c.se_std_cv,
                c.std_plain,
                c.se_std_plain,
                c.std_linear,
                100.0 * c.plain_vs_linear,
                c.variance_reduction
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sample counts: whole numbers, in scientific notation too when exact; the rule's bounds.
    #[test]
    fn sample_counts_take_whole_numbers_in_either_notation() {
        assert_eq!(parse_samples("100"), Ok(100));
        assert_eq!(parse_samples(" 1e3 "), Ok(1000));
        assert_eq!(parse_samples("2.5E4"), Ok(25_000));
        assert_eq!(parse_samples("9007199254740992"), Ok(MAX_SAMPLES));
        for bad in [
            "1", "0", "-5", "1.5e0", "2.5", "1e-3", "1e300", "inf", "NaN", "ten", "",
        ] {
            let err = parse_samples(bad).unwrap_err();
            assert!(
                err.contains("--samples") && err.contains("whole number"),
                "{bad}: {err}"
            );
        }
    }
}
