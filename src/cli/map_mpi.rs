//! `mpirun -n P drillsim map …`: the points of a stability map over MPI ranks (cargo feature
//! `mpi`; docs/cluster.md). The M grid points, in grid order, are split into contiguous shares
//! (rank r: points ⌊r M/P⌋ … ⌊(r+1) M/P⌋ − 1, [`drillsim::cluster::share`]); every rank checks
//! the command line, the case and the points of its share before any work, and the ranks agree
//! that all are ready on the same settings; each runs its points
//! ([`drillsim::cluster::run_items_mpi`]) and rank 0 gathers them in grid order and alone writes
//! `--out`: the `map.csv` of a single run byte for byte, and its `summary.json` but for `threads`
//! (all ranks' together) and `wall_time_s`.

use super::map::{MapArgs, finish, map_error, prepare};
use super::mc_mpi::{all_ready, end_together, silence_limit};
use super::{CliError, input_error};
use drillsim::case::validate::fmt_num;
use drillsim::cluster::{Cluster, ClusterError, run_items_mpi, share};
use drillsim::monte_carlo::files::canonical_sha256;
use drillsim::output::format::fmt_step;
use drillsim::output::staging::OutputDir;
use drillsim::stability_map::{
    MapJobs, MapPoint, MapRequest, map_grid, prepare_map_share, run_map_jobs,
};
use std::sync::atomic::AtomicBool;

/// What a rank has settled before any work.
struct Ready {
    case: drillsim::case::Case,
    source: drillsim::case::CaseSource,
    req: MapRequest,
    jobs: MapJobs,
    /// Rank 0's staging folder for `--out`.
    dir: Option<OutputDir>,
}

fn ready(cluster: &Cluster, args: &MapArgs) -> Result<Ready, CliError> {
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let (case, source, req) = prepare(args)?;
    let m = map_grid(&case, &req).len() as u64;
    let mine = share(m, rank, ranks).ok_or_else(|| {
        input_error(format!(
            "the map has {m} points, fewer than the {ranks} MPI ranks (every rank needs a point \
             to run): start at most {m} ranks, or give more points"
        ))
    })?;
    let jobs = prepare_map_share(&case, &req, mine.start as usize..mine.end as usize)
        .map_err(map_error)?;
    let dir = if rank == 0 {
        Some(super::durable::prepare_output(&args.out, false)?)
    } else {
        None
    };
    Ok(Ready {
        case,
        source,
        req,
        jobs,
        dir,
    })
}

/// SHA-256 of everything the map's points and files depend on.
fn fingerprint(r: &Ready) -> String {
    let q = &r.req;
    canonical_sha256(&(
        format!("{:?}", r.case),
        &r.source.name,
        &q.speeds,
        &q.hook_load_ratios,
        q.duration,
        [q.window.t0, q.window.t1],
        q.integrator.name(),
        q.dt,
        &q.gains,
    ))
}

/// Runs `drillsim map` as one rank of an MPI job.
pub fn run(args: MapArgs) -> Result<(), CliError> {
    let cluster = Cluster::init()
        .map_err(|e| CliError::Failure(miette::miette!("drillsim map: cannot start MPI: {e}")))?;
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let who = format!("MPI rank {rank} of {ranks}");
    let outcome = silence_limit().and_then(|s| ready(&cluster, &args).map(|r| (r, s)));
    let agreed = all_ready(
        &cluster,
        "map",
        outcome,
        |(r, _)| fingerprint(r),
        |(r, _)| {
            if let Some(d) = r.dir {
                d.discard();
            }
        },
        "case, grid, duration, window, step, integrator or gains",
    );
    let (
        Ready {
            case,
            source,
            mut req,
            jobs,
            dir,
        },
        silence,
    ) = match agreed {
        Ok(r) => r,
        Err((message, code)) => end_together(cluster, message, code),
    };
    let grid = map_grid(&case, &req);
    let m = grid.len() as u64;
    let counts: Vec<u64> = (0..ranks)
        .map(|r| share(m, r, ranks).map_or(0, |p| p.end - p.start))
        .collect();
    if rank == 0 {
        eprintln!(
            "drillsim map: {} — {m} points, {} s each, integrator {}, Δt = {}, over {ranks} MPI \
             ranks, {} threads per rank",
            source.name,
            fmt_num(req.duration),
            req.integrator.name(),
            req.dt
                .map_or("auto".to_string(), |dt| format!("{} s", fmt_step(dt))),
            req.threads
        );
    }
    let staging = dir.as_ref().map(|d| d.staging().to_path_buf());
    let fatal = |e: ClusterError| -> std::convert::Infallible {
        eprintln!("drillsim map: {who}: error: {e}; nothing was written to --out");
        if let Some(s) = &staging {
            let _ = std::fs::remove_dir_all(s);
        }
        cluster.abort(e.exit_code())
    };
    let mut bar = (rank == 0).then(|| super::progress::Progress::new("drillsim map", m, "points"));
    let mut report = |done, _total| {
        if let Some(b) = &mut bar {
            b.update(done);
        }
    };
    let never = AtomicBool::new(false);
    let work = |done: &(dyn Fn(u64) + Sync)| {
        run_map_jobs(&jobs, &req, &|d, _| done(d as u64), &never)
            .map_err(|e| ClusterError::Failed(e.to_string()))
    };
    let ran = run_items_mpi::<MapPoint, _>(
        &cluster,
        &counts,
        req.threads as u64,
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
    // Rank 0: every point, in grid order.
    for (i, (p, g)) in ran.items.iter().zip(&grid).enumerate() {
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let fits = same(p.desired_speed_rad_s, g.0)
            && same(p.hook_load_ratio, g.1)
            && p.kp_nm_s_rad.map(f64::to_bits) == g.2.map(|k| k.0.to_bits())
            && p.ki_nm_rad.map(f64::to_bits) == g.2.map(|k| k.1.to_bits());
        if !fits {
            let from = (0..ranks)
                .find(|&r| share(m, r, ranks).is_some_and(|s| s.contains(&(i as u64))))
                .unwrap_or(0);
            dir.discard();
            return Err(CliError::Failure(miette::miette!(
                "{}; nothing was written to --out",
                ClusterError::BadItems {
                    rank: from,
                    what: format!("point {i} is not the grid's point {i}"),
                }
            )));
        }
    }
    drop(cluster);
    req.threads = ran.threads as usize;
    finish(&args, &case, &source, &req, ran.items, ran.wall_time_s, dir)
}
