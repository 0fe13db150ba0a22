//! `mpirun -n P drillsim uq …`: the runs of an uncertain-parameter study over MPI ranks (cargo
//! feature `mpi`; docs/cluster.md). Rank r of P runs the rows of `drillsim uq --part r+1/P`
//! (contiguous, balanced to one row); every rank checks the command line, the case and the drawn
//! cases of its rows before any work, and the ranks agree that all are ready on the same settings;
//! each runs its rows ([`drillsim::cluster::run_items_mpi`]) and rank 0 gathers the runs in run
//! order and alone writes `--out`: the `samples.csv` and `summary.json` of a single run, byte for
//! byte, only once every run has arrived.

use super::mc_mpi::{all_ready, end_together, silence_limit};
use super::uq::{UqArgs, UqPrepared, commit, prepare, print_summary};
use super::{CliError, input_error};
use drillsim::case::validate::fmt_num;
use drillsim::cluster::{Cluster, ClusterError, run_items_mpi};
use drillsim::monte_carlo::files::canonical_sha256;
use drillsim::output::staging::OutputDir;
use drillsim::uncertainty::files::write_outputs;
use drillsim::uncertainty::{UqRun, run_uq};
use std::sync::atomic::AtomicBool;

/// What a rank has settled before any work.
struct Ready {
    prepared: UqPrepared,
    /// Rank 0's staging folder for `--out`.
    dir: Option<OutputDir>,
}

fn ready(cluster: &Cluster, args: &UqArgs) -> Result<Ready, CliError> {
    let (rank, ranks) = (cluster.rank(), cluster.size());
    if args.part.is_some() {
        return Err(input_error(
            "--part: under MPI the ranks split the rows themselves; run the parts without \
             mpirun (e.g. as a job array and `drillsim uq-merge`, docs/cluster.md), or drop --part",
        ));
    }
    let prepared = prepare(args, |plan| {
        plan.part_rows(rank, ranks).ok_or_else(|| {
            input_error(format!(
                "{} rows (--samples) are fewer than the {ranks} MPI ranks (every rank needs a row \
                 to run): start at most {} ranks, or give more samples",
                plan.samples, plan.samples
            ))
        })
    })?;
    let dir = if rank == 0 {
        Some(super::durable::prepare_output(&args.out, false)?)
    } else {
        None
    };
    Ok(Ready { prepared, dir })
}

/// Runs `drillsim uq` as one rank of an MPI job.
pub fn run(args: UqArgs) -> Result<(), CliError> {
    let cluster = Cluster::init()
        .map_err(|e| CliError::Failure(miette::miette!("drillsim uq: cannot start MPI: {e}")))?;
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let who = format!("MPI rank {rank} of {ranks}");
    let outcome = silence_limit().and_then(|s| ready(&cluster, &args).map(|r| (r, s)));
    let agreed = all_ready(
        &cluster,
        "uq",
        outcome,
        |(r, _)| canonical_sha256(&(&r.prepared.context, &r.prepared.source.name)),
        |(r, _)| {
            if let Some(d) = r.dir {
                d.discard();
            }
        },
        "case, samples, --sobol, seed, step, duration, window or integrator",
    );
    let (Ready { prepared, dir }, silence) = match agreed {
        Ok(r) => r,
        Err((message, code)) => end_together(cluster, message, code),
    };
    let UqPrepared {
        source,
        model,
        req,
        seed,
        plan,
        paths,
        runs,
        threads,
        context,
        ..
    } = prepared;
    // Runs per rank, in rank order (every rank computes the same).
    let counts: Vec<u64> = (0..ranks)
        .map(|r| {
            plan.part_rows(r, ranks)
                .map_or(0, |p| (p.end - p.start) * plan.runs_per_row())
        })
        .collect();
    let window = req.windows[0];
    if rank == 0 {
        println!(
            "drillsim uq: {} — {} inputs ({}), {} {} → {} runs of {} s (step {} s, {}), window \
             {}–{} s, seed {seed}, over {ranks} MPI ranks, {threads} threads per rank",
            source.name,
            plan.inputs,
            paths.join(", "),
            plan.samples,
            if plan.sobol {
                "Saltelli rows"
            } else {
                "samples"
            },
            plan.runs(),
            fmt_num(req.duration),
            fmt_num(req.dt),
            req.integrator.name(),
            fmt_num(window.t0),
            fmt_num(window.t1),
        );
    }
    let staging = dir.as_ref().map(|d| d.staging().to_path_buf());
    let fatal = |e: ClusterError| -> std::convert::Infallible {
        eprintln!("drillsim uq: {who}: error: {e}; nothing was written to --out");
        if let Some(s) = &staging {
            let _ = std::fs::remove_dir_all(s);
        }
        cluster.abort(e.exit_code())
    };
    let mut bar =
        (rank == 0).then(|| super::progress::Progress::new("drillsim uq", plan.runs(), "runs"));
    let mut report = |done, _total| {
        if let Some(b) = &mut bar {
            b.update(done);
        }
    };
    let never = AtomicBool::new(false);
    let work = |done: &(dyn Fn(u64) + Sync)| {
        run_uq(&model, &runs, &req, seed, threads, &never, &mut |d, _| {
            done(d)
        })
        .map_err(|e| ClusterError::Failed(e.to_string()))
    };
    let ran = run_items_mpi::<UqRun, _>(
        &cluster,
        &counts,
        threads as u64,
        silence,
        work,
        &mut report,
        &fatal,
    )
    .unwrap_or_else(|e| match fatal(e) {});
    if let Some(b) = &bar {
        b.finish();
    }
    let Some(dir) = dir else {
        return Ok(());
    };
    // Rank 0: every run, in run order (the rows are contiguous from 0 in rank order).
    if let Some((i, r)) = ran
        .items
        .iter()
        .enumerate()
        .find(|(i, r)| r.index != *i as u64)
    {
        let from = (0..ranks)
            .find(|&k| {
                plan.part_rows(k, ranks).is_some_and(|rows| {
                    let per = plan.runs_per_row();
                    (rows.start * per..rows.end * per).contains(&(i as u64))
                })
            })
            .unwrap_or(0);
        dir.discard();
        return Err(CliError::Failure(miette::miette!(
            "{}; nothing was written to --out",
            ClusterError::BadItems {
                rank: from,
                what: format!("run {} where run {i} belongs", r.index),
            }
        )));
    }
    println!(
        "{} runs in {:.2} s wall time on {ranks} MPI ranks ({} threads in all)",
        ran.items.len(),
        ran.wall_time_s,
        ran.threads
    );
    let summary = match write_outputs(dir.staging(), &context, &ran.items) {
        Ok(s) => s,
        Err(e) => {
            let staging = dir.staging().display().to_string();
            dir.discard();
            return Err(CliError::Failure(miette::miette!(
                "cannot write into {staging}: {e}; the previous contents of {} are untouched",
                args.out.display()
            )));
        }
    };
    commit(dir, &args.out)?;
    print_summary(&summary);
    println!("wrote {}/samples.csv and summary.json", args.out.display());
    drop(cluster);
    if args.plots {
        super::plot::write_plots(&args.out, &drillsim::plot::PlotOptions::default())?;
    }
    Ok(())
}
