//! `mpirun -n P drillsim mc …`: the Monte Carlo over MPI ranks (cargo feature `mpi`;
//! docs/cluster.md). Every rank checks the same command line and case (as `drillsim mc` does);
//! the ranks agree that all of them are ready and run the same settings before any work; each runs
//! its blocks ([`drillsim::cluster`]), and rank 0 alone writes `--out`: the `stats.csv` of a single
//! run, bit for bit, and `summary.json` last, only once every block has arrived.

use super::mc::{McArgs, Prepared, prepare};
use super::{CliError, input_error};
use drillsim::cluster::{Cluster, ClusterError, rank_range, run_monte_carlo_mpi};
use drillsim::linalg::memory::human_bytes;
use drillsim::monte_carlo::files::{McIdentity, McSummary, canonical_sha256, write_stats_csv};
use drillsim::monte_carlo::{
    BLOCK, EnsembleResult, EnsembleStatus, MC_CHANNELS, check_mc_memory, window_figures,
};
use drillsim::output::files::{LimitsSummary, StaticSummary, write_json};
use drillsim::output::staging::{OutputDir, disk_free_bytes};
use std::time::Duration;

/// How long rank 0 waits for a message from a rank that is still running, unless
/// `DRILLSIM_MPI_SILENCE_S` says otherwise [s]. Ranks send one at least every second.
const DEFAULT_SILENCE_S: f64 = 120.0;

/// The silence limit: `DRILLSIM_MPI_SILENCE_S` (seconds > 0) or [`DEFAULT_SILENCE_S`].
pub(super) fn silence_limit() -> Result<Duration, CliError> {
    match std::env::var("DRILLSIM_MPI_SILENCE_S") {
        Err(_) => Ok(Duration::from_secs_f64(DEFAULT_SILENCE_S)),
        Ok(s) => match s.trim().parse::<f64>() {
            Ok(v) if (1.0..=1e6).contains(&v) => Ok(Duration::from_secs_f64(v)),
            _ => Err(input_error(format!(
                "DRILLSIM_MPI_SILENCE_S = {s}: must be a number of seconds from 1 to 1000000 (how \
                 long rank 0 waits for a message from a running rank)"
            ))),
        },
    }
}

/// Ends a job refused before any work: the rank with `message` prints it, every rank waits for
/// that (a rank that left at once could have the launcher kill the job before it is printed),
/// then all leave MPI and exit with `code`.
pub(super) fn end_together(cluster: Cluster, message: Option<String>, code: i32) -> ! {
    if let Some(m) = message {
        eprintln!("{m}");
    }
    cluster.barrier();
    drop(cluster);
    std::process::exit(code)
}

/// What a rank has settled before any work.
struct Ready {
    prepared: Prepared,
    /// SHA-256 (hex) of the settings that fix the statistics and the summary.
    fingerprint: String,
    /// Rank 0's staging folder for `--out`.
    dir: Option<OutputDir>,
    silence: Duration,
}

/// The checks of `drillsim mc`, those of a run over `P` ranks, and on rank 0 the output folder.
fn ready(cluster: &Cluster, args: &McArgs) -> Result<Ready, CliError> {
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let silence = silence_limit()?;
    if args.part.is_some() {
        return Err(input_error(
            "--part: under MPI the ranks split the ensemble themselves; run the parts without \
             mpirun (e.g. as a job array, docs/cluster.md), or drop --part",
        ));
    }
    if args.resume {
        return Err(input_error(
            "--resume: a run over MPI keeps no checkpoint; run it again without --resume",
        ));
    }
    if args.keep_paths > 0 {
        return Err(input_error(
            "--keep-paths: a run over MPI keeps no sample paths; keep them in a single run \
             (without mpirun)",
        ));
    }
    if args.control_variate {
        return Err(input_error(
            "--control-variate: a run over MPI does not run the linearised samples; run it \
             without mpirun",
        ));
    }
    let prepared = prepare(args)?;
    let req = &prepared.req;
    rank_range(req.samples, rank, ranks).map_err(input_error)?;
    // A rank holds its part's blocks until it hands them over (as a part file does).
    let part = drillsim::monte_carlo::part_range(req.samples, rank, ranks).unwrap_or(0..0);
    check_mc_memory(req, false, (part.end - part.start).div_ceil(BLOCK))
        .map_err(|e| input_error(format!("MPI rank {rank}: {e}, or start more ranks")))?;
    let spec = req.spec();
    let identity = McIdentity {
        version: env!("CARGO_PKG_VERSION").to_string(),
        case_text: prepared.source.text.clone(),
        samples: req.samples,
        sample_start: 0,
        sample_end: req.samples,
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
    let windows: Vec<[f64; 2]> = req.run.windows.iter().map(|w| [w.t0, w.t1]).collect();
    let fingerprint = canonical_sha256(&(&identity, &windows, &prepared.source.name));
    let dir = if rank == 0 {
        let dir = super::durable::prepare_output(&args.out, false)?;
        let disk = (4 * MC_CHANNELS.len() + 1) as f64 * spec.rows() as f64 * 20.0;
        if let Some(free) = disk_free_bytes(dir.staging())
            && disk > free as f64
        {
            dir.discard();
            return Err(input_error(format!(
                "--out {}: stats.csv would take about {}; the file system has {} free",
                args.out.display(),
                human_bytes(disk),
                human_bytes(free as f64)
            )));
        }
        Some(dir)
    } else {
        None
    };
    Ok(Ready {
        prepared,
        fingerprint,
        dir,
        silence,
    })
}

/// Runs `drillsim mc` as one rank of an MPI job.
pub fn run(args: McArgs) -> Result<(), CliError> {
    let cluster = Cluster::init()
        .map_err(|e| CliError::Failure(miette::miette!("drillsim mc: cannot start MPI: {e}")))?;
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let who = format!("MPI rank {rank} of {ranks}");

    // Every rank ready, on the same settings, before any work.
    let outcome = ready(&cluster, &args);
    let (code, fingerprint) = match &outcome {
        Ok(r) => (0u8, r.fingerprint.clone()),
        Err(e) => (e.exit_code().clamp(1, 255) as u8, String::new()),
    };
    let all = cluster.agree(code, fingerprint.as_bytes());
    if let Some(first) = all.iter().position(|(c, _)| *c != 0) {
        let worst = all.iter().map(|(c, _)| *c as i32).max().unwrap_or(1);
        match outcome {
            // The lowest failing rank says why (the others would mostly repeat it).
            Err(e) if first as u64 == rank => {
                let head = if ranks > 1 {
                    format!("drillsim mc: {who}:\n")
                } else {
                    String::new()
                };
                end_together(cluster, Some(format!("{head}{:?}", e.report())), worst)
            }
            Ok(Ready { dir: Some(dir), .. }) => dir.discard(),
            _ => {}
        }
        end_together(cluster, None, worst);
    }
    let Ok(Ready {
        prepared,
        dir,
        silence,
        ..
    }) = outcome
    else {
        unreachable!("every rank reported ready");
    };
    let differing: Vec<String> = all
        .iter()
        .enumerate()
        .filter(|(_, (_, f))| *f != all[0].1)
        .map(|(r, _)| r.to_string())
        .collect();
    if !differing.is_empty() {
        if let Some(dir) = dir {
            dir.discard();
        }
        let e = input_error(format!(
            "MPI rank(s) {} given other settings than rank 0 (case, samples, S₀, seed, step, \
             duration, windows or integrator differ); give every rank the same command",
            differing.join(", ")
        ));
        end_together(cluster, (rank == 0).then(|| format!("{:?}", e.report())), 2);
    }

    let Prepared {
        case,
        source,
        model,
        req,
        ..
    } = prepared;
    let staging = dir.as_ref().map(|d| d.staging().to_path_buf());
    let fatal = |e: ClusterError| -> std::convert::Infallible {
        eprintln!("drillsim mc: {who}: error: {e}; nothing was written to --out");
        if let Some(s) = &staging {
            let _ = std::fs::remove_dir_all(s);
        }
        cluster.abort(e.exit_code())
    };
    if rank == 0 {
        eprintln!(
            "drillsim mc: {} — {} DOFs, Δt = {} s, {} s ({} steps) per sample, {} samples \
             ({} blocks of {BLOCK}) over {ranks} MPI ranks, S₀ = {}, seed {}, {} threads per rank",
            source.name,
            model.n_dofs(),
            drillsim::output::format::fmt_step(req.run.dt),
            drillsim::case::validate::fmt_num(req.run.duration),
            req.run.n_steps(),
            req.samples,
            req.samples.div_ceil(BLOCK),
            drillsim::case::validate::fmt_num(req.s0),
            req.seed,
            req.threads
        );
    }
    let mut bar = (rank == 0).then(|| super::mc::Progress::new(req.samples));
    let mut report = |done, total| {
        if let Some(b) = &mut bar {
            b.update(done, total);
        }
    };
    let ran = run_monte_carlo_mpi(&cluster, &model, &req, silence, &mut report, &fatal)
        .unwrap_or_else(|e| match fatal(e) {});
    if let Some(b) = &bar {
        b.finish();
    }
    let (Some(merged), Some(dir)) = (ran.merged, dir) else {
        return Ok(());
    };

    // Rank 0: every block arrived; write stats.csv, then summary.json, then move them into place.
    let result = EnsembleResult {
        times: req.spec().times(),
        channels: MC_CHANNELS.to_vec(),
        stats: merged,
        paths: Vec::new(),
        wall_time_s: ran.wall_time_s,
        status: EnsembleStatus::Ok,
    };
    let windows: Vec<_> = req
        .run
        .windows
        .iter()
        .map(|w| window_figures(&result.stats, &result.times, w, req.run.dt))
        .collect();
    let local = &ran.local;
    let summary = McSummary {
        case: source.name.clone(),
        title: case.title.clone(),
        dofs: model.n_dofs(),
        integrator: req.run.integrator.name().to_string(),
        dt: req.run.dt,
        duration_s: req.run.duration,
        output_interval_s: req.run.output_every() as f64 * req.run.dt,
        steps_per_sample: req.run.n_steps(),
        samples: req.samples,
        samples_completed: result.stats.count(),
        s0: req.s0,
        seed: req.seed,
        generator: "ChaCha8 (rand_chacha), key from seed, stream = sample index; \
                    rand_distr StandardNormal"
            .to_string(),
        threads: ran.threads as usize,
        wall_time_s: ran.wall_time_s,
        status: "ok".to_string(),
        divergence: None,
        static_state: StaticSummary::from(&local.static_state),
        stability: LimitsSummary::from(&local.limits),
        windows: windows.clone(),
        set_point_changes: drillsim::output::files::set_point_changes(
            &model.schedule,
            req.run.duration,
        ),
        control_variate: None,
    };
    let staging = dir.staging().to_path_buf();
    let written = write_stats_csv(&staging.join("stats.csv"), &result)
        .and_then(|()| write_json(&staging.join("summary.json"), &summary));
    if let Err(e) = written {
        dir.discard();
        return Err(CliError::Failure(miette::miette!(
            "cannot write in {}: {e}; the previous contents of {} are untouched",
            staging.display(),
            args.out.display()
        )));
    }
    dir.commit().map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot move the finished output into {}: {e}",
            args.out.display()
        ))
    })?;
    println!(
        "{} samples × {} steps in {:.2} s wall time on {ranks} MPI ranks ({} threads in all); \
         outputs in {}",
        req.samples,
        req.run.n_steps(),
        ran.wall_time_s,
        ran.threads,
        args.out.display()
    );
    super::mc::print_windows(&windows, args.units.into());
    drop(cluster);
    if args.plots {
        super::plot::write_plots(&args.out, &drillsim::plot::PlotOptions::default())?;
    }
    Ok(())
}

/// The agreement before any work of a command over MPI ranks (`uq`, `map`; `mc` does the same
/// in [`run`]): every rank's `outcome` of its checks and the fingerprint of its settings are
/// gathered; if some rank failed, the lowest failing rank prints why (headed `drillsim
/// {command}: MPI rank r of P` when P > 1) and every rank exits with the worst status; if some
/// rank's settings differ from rank 0's, rank 0 names them (`differ` says which settings) and the
/// job exits 2. `discard` undoes a ready rank's preparation (rank 0's staging folder) before it
/// exits. Returns the ready outcome when every rank is ready on the same settings.
pub(super) fn all_ready<R>(
    cluster: &Cluster,
    command: &str,
    outcome: Result<R, CliError>,
    fingerprint: impl Fn(&R) -> String,
    discard: impl Fn(R),
    differ: &str,
) -> Result<R, (Option<String>, i32)> {
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let (code, print) = match &outcome {
        Ok(r) => (0u8, fingerprint(r)),
        Err(e) => (e.exit_code().clamp(1, 255) as u8, String::new()),
    };
    let all = cluster.agree(code, print.as_bytes());
    if let Some(first) = all.iter().position(|(c, _)| *c != 0) {
        let worst = all.iter().map(|(c, _)| *c as i32).max().unwrap_or(1);
        return Err(match outcome {
            Err(e) if first as u64 == rank => {
                let head = if ranks > 1 {
                    format!("drillsim {command}: MPI rank {rank} of {ranks}:\n")
                } else {
                    String::new()
                };
                (Some(format!("{head}{:?}", e.report())), worst)
            }
            Ok(r) => {
                discard(r);
                (None, worst)
            }
            Err(_) => (None, worst),
        });
    }
    let differing: Vec<String> = all
        .iter()
        .enumerate()
        .filter(|(_, (_, f))| *f != all[0].1)
        .map(|(r, _)| r.to_string())
        .collect();
    let ready = outcome.unwrap_or_else(|_| unreachable!("every rank reported ready"));
    if !differing.is_empty() {
        discard(ready);
        let e = input_error(format!(
            "MPI rank(s) {} given other settings than rank 0 ({differ} differ); give every rank \
             the same command",
            differing.join(", ")
        ));
        return Err(((rank == 0).then(|| format!("{:?}", e.report())), 2));
    }
    Ok(ready)
}

/// Under an MPI launcher, a command other than `mc`: with one rank it runs as usual; with more,
/// every rank would do the same work into the same output, so the job is refused (exit 2, said
/// once by rank 0) before any work.
pub fn refuse_other_command(name: &str) -> Result<(), CliError> {
    let cluster = Cluster::init()
        .map_err(|e| CliError::Failure(miette::miette!("drillsim: cannot start MPI: {e}")))?;
    let ranks = cluster.size();
    if ranks == 1 {
        return Ok(());
    }
    let message = (cluster.rank() == 0).then(|| {
        let e = input_error(format!(
            "drillsim {name}: only `drillsim mc`, `uq` and `map` run over MPI ranks ({ranks} were \
             started); run `drillsim {name}` without mpirun/srun"
        ));
        format!("{:?}", e.report())
    });
    end_together(cluster, message, 2)
}
