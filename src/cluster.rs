//! The Monte Carlo of [`crate::monte_carlo`] over MPI ranks (cargo feature `mpi`; docs/cluster.md).
//!
//! A thin transport over the standard MPI bindings (the `mpi` crate): rank `r` of `P` runs the
//! contiguous whole blocks [`part_range`]`(N, r, P)` of the ensemble exactly as
//! `drillsim mc --part r+1/P` would (the same engine, the same blocks of [`BLOCK`] samples), tells
//! rank 0 how many samples it has done while it runs (a heartbeat at least every second), and
//! when its part is done sends rank 0 its block summaries in block order, serialised as the part
//! files store them ([`CheckedBlock`]: count, means, sums of squared deviations and a SHA-256
//! checksum). Rank 0 merges its own blocks, then those of rank 1, 2, … — the canonical block order
//! — so the merged statistics are bit-identical to a single run for any `P`, and it holds only
//! the running total and one block in flight. Communication per rank: one block summary per 16
//! samples, plus a 16-byte progress message per second.
//!
//! [`run_items_mpi`] is the same transport for a job of independent work items (the runs of
//! `drillsim uq`, the points of `drillsim map`): contiguous shares ([`share`]), the same progress
//! and silence limit, and the items gathered on rank 0 in rank order.
//!
//! Failure: a rank that fails (divergence, a bad block, a silent rank) ends the whole job through
//! the caller's `fatal` (which prints and calls `MPI_Abort`); rank 0 waits for a rank that is still
//! running at most the silence limit between two of its messages, so a stopped or hung rank ends
//! the job too. A killed rank is noticed by the MPI launcher (`mpirun`, `srun`), which ends the job.

use crate::model::Model;
use crate::monte_carlo::files::CheckedBlock;
use crate::monte_carlo::{
    Accumulator, BLOCK, EnsemblePlan, EnsembleStats, EnsembleStatus, MC_CHANNELS, McError,
    McRequest, McResult, NoHooks, part_range, run_monte_carlo_with,
};
use crate::solvers::Divergence;
use mpi::traits::*;
use std::convert::Infallible;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Tag of the progress messages (`[samples done, threads]` as two `u64`).
const TAG_PROGRESS: i32 = 11;
/// Tag of the block summaries (the JSON of a [`CheckedBlock`]).
const TAG_BLOCK: i32 = 12;
/// Tag of the result batches of [`run_items_mpi`] (a JSON array of items).
const TAG_ITEMS: i32 = 13;
/// Items per result message of [`run_items_mpi`].
const ITEMS_PER_MESSAGE: usize = 256;
/// A running rank tells rank 0 its progress at least this often.
const HEARTBEAT: Duration = Duration::from_secs(1);
/// Bytes of a fingerprint exchanged by [`Cluster::agree`] (a SHA-256 in hex).
pub const FINGERPRINT_LEN: usize = 64;

/// Whether this process was started by an MPI launcher: Open MPI's `mpirun` (or `srun` with
/// Open MPI) sets `OMPI_COMM_WORLD_SIZE`, PMIx launchers `PMIX_RANK`, PMI-1/2 ones (`srun
/// --mpi=pmi2`, MPICH's Hydra) `PMI_RANK`. A process started otherwise never touches MPI.
pub fn launched_by_mpi() -> bool {
    ["OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"]
        .iter()
        .any(|v| std::env::var_os(v).is_some())
}

/// The MPI environment of this process: initialised by [`Cluster::init`], finalised on drop.
pub struct Cluster {
    world: mpi::topology::SimpleCommunicator,
    // Dropped after `world`: finalises MPI.
    _universe: mpi::environment::Universe,
}

impl Cluster {
    /// Initialises MPI (thread level "funneled": only this thread calls MPI; the engine's worker
    /// threads never do).
    pub fn init() -> Result<Self, String> {
        let (universe, level) = mpi::initialize_with_threading(mpi::Threading::Funneled)
            .ok_or_else(|| "MPI is already initialised".to_string())?;
        if level < mpi::Threading::Funneled {
            return Err(format!(
                "the MPI library offers thread level {level:?}; drillsim needs Funneled"
            ));
        }
        let world = universe.world();
        Ok(Self {
            world,
            _universe: universe,
        })
    }

    /// This process's rank (0-based).
    pub fn rank(&self) -> u64 {
        self.world.rank() as u64
    }

    /// Number of ranks P.
    pub fn size(&self) -> u64 {
        self.world.size() as u64
    }

    /// Waits until every rank has called it.
    pub fn barrier(&self) {
        self.world.barrier();
    }

    /// Ends every rank of the job (`MPI_Abort`) with exit status `code`.
    pub fn abort(&self, code: i32) -> ! {
        self.world.abort(code)
    }

    /// Every rank's `code` (0: ready) and `fingerprint` (of the settings it will run; at most
    /// [`FINGERPRINT_LEN`] bytes, zero-padded), in rank order, on every rank. Collective: every
    /// rank must call it once, whether its preparation succeeded or not.
    pub fn agree(&self, code: u8, fingerprint: &[u8]) -> Vec<(u8, Vec<u8>)> {
        let width = 1 + FINGERPRINT_LEN;
        let mut send = vec![0u8; width];
        send[0] = code;
        let n = fingerprint.len().min(FINGERPRINT_LEN);
        send[1..1 + n].copy_from_slice(&fingerprint[..n]);
        let mut recv = vec![0u8; width * self.size() as usize];
        self.world.all_gather_into(&send[..], &mut recv[..]);
        recv.chunks(width)
            .map(|c| (c[0], c[1..].to_vec()))
            .collect()
    }
}

/// Why a rank's share of the ensemble failed.
#[derive(Debug, thiserror::Error)]
pub enum ClusterError {
    /// More ranks than blocks: some rank would have no sample to run.
    #[error(
        "{samples} samples make {blocks} blocks of {BLOCK}, fewer than the {ranks} MPI ranks \
         (rank {rank} would have no sample to run): start at most {blocks} ranks, or give more \
         samples"
    )]
    NoSamples {
        /// This rank.
        rank: u64,
        /// Ranks P.
        ranks: u64,
        /// Samples N.
        samples: u64,
        /// Blocks of N.
        blocks: u64,
    },
    /// The run could not start or failed (refusal, static state, output).
    #[error(transparent)]
    Mc(#[from] McError),
    /// A sample of this rank's part diverged.
    #[error(
        "sample {sample} diverged: {divergence}; over MPI no statistics are written for a \
         diverged ensemble (a single run writes those of the samples before it)"
    )]
    Diverged {
        /// The first diverged sample of the part.
        sample: u64,
        /// Where and what.
        divergence: Divergence,
    },
    /// The engine stopped before the part was done, or its thread ended without a result.
    #[error("the samples stopped before the part was done: {0}")]
    Stopped(String),
    /// A running rank sent nothing for longer than the silence limit.
    #[error(
        "MPI rank {rank} has sent nothing for {secs:.0} s while running its samples (stopped, \
         hung or unreachable); ending the job (the limit is DRILLSIM_MPI_SILENCE_S)"
    )]
    Silent {
        /// The silent rank.
        rank: u64,
        /// Seconds since its last message.
        secs: f64,
    },
    /// A block summary that does not fit the ensemble.
    #[error("MPI rank {rank} sent a bad block summary: {what}")]
    BadBlock {
        /// The sender.
        rank: u64,
        /// What is wrong.
        what: String,
    },
    /// Results of [`run_items_mpi`] that do not fit the rank's share.
    #[error("MPI rank {rank} sent bad results: {what}")]
    BadItems {
        /// The sender.
        rank: u64,
        /// What is wrong.
        what: String,
    },
    /// This rank's share of a [`run_items_mpi`] job failed.
    #[error("{0}")]
    Failed(String),
}

impl ClusterError {
    /// Exit status for the job: 2 for a refusal before any work, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            ClusterError::NoSamples { .. } => 2,
            ClusterError::Mc(
                McError::Memory { .. } | McError::WindowWithoutOutput { .. } | McError::Ensemble(_),
            ) => 2,
            _ => 1,
        }
    }
}

/// The samples of rank `rank` of `ranks`, or why it has none.
pub fn rank_range(
    samples: u64,
    rank: u64,
    ranks: u64,
) -> Result<std::ops::Range<u64>, ClusterError> {
    part_range(samples, rank, ranks).ok_or(ClusterError::NoSamples {
        rank,
        ranks,
        samples,
        blocks: samples.div_ceil(BLOCK),
    })
}

/// What a rank ran.
#[derive(Debug)]
pub struct ClusterRun {
    /// This rank's own part (its static state and stability limits are those of every rank).
    pub local: McResult,
    /// On rank 0: the statistics of all N samples merged in canonical block order (bit-identical
    /// to a single run); `None` on the other ranks.
    pub merged: Option<EnsembleStats>,
    /// On rank 0: the worker threads of all ranks together; this rank's otherwise.
    pub threads: u64,
    /// Wall-clock time of the run on this rank [s].
    pub wall_time_s: f64,
}

/// What the engine thread tells the communicating thread.
enum Event<R> {
    /// Samples (work items) of the part done so far.
    Done(u64),
    /// The part finished (or failed).
    Finished(Box<R>),
}

/// Runs this rank's share of the Monte Carlo `req` (see the module documentation). The engine
/// runs on a thread of its own; this thread does all the MPI calls. On rank 0, `progress(done,
/// total)` reports the samples done across all ranks. `silence` bounds rank 0's wait for a
/// message from a rank still running. An error that leaves other ranks waiting calls `fatal`
/// (which must end the job, e.g. print and [`Cluster::abort`]; it never returns); the errors returned are this
/// rank's own (the caller ends the job with them too).
pub fn run_monte_carlo_mpi(
    cluster: &Cluster,
    model: &Model,
    req: &McRequest,
    silence: Duration,
    progress: &mut dyn FnMut(u64, u64),
    fatal: &dyn Fn(ClusterError) -> Infallible,
) -> Result<ClusterRun, ClusterError> {
    let (rank, ranks) = (cluster.rank(), cluster.size());
    let range = rank_range(req.samples, rank, ranks)?;
    let start = Instant::now();
    let (tx, rx) = mpsc::channel::<Event<Result<McResult, McError>>>();
    let engine_range = range.clone();
    let (outcome, peers) = std::thread::scope(|s| {
        s.spawn(move || {
            let plan = EnsemblePlan {
                range: engine_range,
                keep_blocks: true,
                resume: &[],
            };
            let done_tx = tx.clone();
            let mut report = move |done: u64, _total: u64| {
                let _ = done_tx.send(Event::Done(done));
            };
            let r = run_monte_carlo_with(model, req, &plan, &mut NoHooks, &mut report);
            let _ = tx.send(Event::Finished(Box::new(r)));
        });
        let lens = (0..ranks)
            .map(|r| part_range(req.samples, r, ranks).map_or(0, |p| p.end - p.start))
            .collect();
        let peers = Peers::new(lens, silence);
        let info = (req.samples, req.threads as u64);
        follow_engine(cluster, info, peers, &rx, progress, fatal)
    });
    let local = outcome.and_then(|r| r.map_err(ClusterError::from))?;
    match &local.ensemble.status {
        EnsembleStatus::Ok => {}
        EnsembleStatus::Diverged { sample, divergence } => {
            return Err(ClusterError::Diverged {
                sample: *sample,
                divergence: divergence.clone(),
            });
        }
        EnsembleStatus::Interrupted { samples } => {
            return Err(ClusterError::Stopped(format!(
                "{samples} of {} samples done",
                range.end - range.start
            )));
        }
    }
    let blocks = local.ensemble.stats.blocks();
    let first_block = range.start / BLOCK;
    if rank != 0 {
        // Done: say so (rank 0 no longer expects heartbeats), then hand over the blocks in order.
        let me = cluster.world.process_at_rank(0);
        me.send_with_tag(
            &[range.end - range.start, req.threads as u64][..],
            TAG_PROGRESS,
        );
        for (i, b) in blocks.iter().enumerate() {
            let bytes = serde_json::to_vec(&CheckedBlock::new(first_block + i as u64, b))
                .map_err(|e| ClusterError::Stopped(format!("cannot serialise a block: {e}")))?;
            send_politely(&me, &bytes, TAG_BLOCK);
        }
        return Ok(ClusterRun {
            local,
            merged: None,
            threads: req.threads as u64,
            wall_time_s: start.elapsed().as_secs_f64(),
        });
    }
    // Rank 0: own blocks, then every other rank's, in canonical block order.
    let spec = req.spec();
    let (times, rows) = (spec.times(), spec.rows());
    let channels: Vec<String> = MC_CHANNELS.iter().map(|c| c.to_string()).collect();
    let mut total = Accumulator::new(rows * channels.len());
    for b in &blocks {
        total.merge(b);
    }
    let mut peers = peers;
    for r in 1..ranks {
        let part = part_range(req.samples, r, ranks).expect("every rank agreed on its range");
        let mut index = part.start / BLOCK;
        while index * BLOCK < part.end {
            let count = BLOCK.min(part.end - index * BLOCK);
            let probe = cluster.world.process_at_rank(r as i32);
            match probe.immediate_matched_probe_with_tag(TAG_BLOCK) {
                Some(matched) => {
                    let (bytes, _) = matched.matched_receive_vec::<u8>();
                    let acc = serde_json::from_slice::<CheckedBlock>(&bytes)
                        .map_err(|e| e.to_string())
                        .and_then(|b| b.verify(index, count, &times, &channels))
                        .unwrap_or_else(|what| {
                            match fatal(ClusterError::BadBlock { rank: r, what }) {}
                        });
                    total.merge(&acc);
                    index += 1;
                }
                None => {
                    peers.listen(cluster).unwrap_or_else(|e| match fatal(e) {});
                    progress(peers.done_total() + (range.end - range.start), req.samples);
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }
    progress(req.samples, req.samples);
    Ok(ClusterRun {
        local,
        merged: Some(EnsembleStats::from_blocks(rows, channels.len(), &[total])),
        threads: peers.threads() + req.threads as u64,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

/// Sends `bytes` to `to` as a block summary, testing for completion every few milliseconds
/// instead of spinning in a blocking send (rank 0 may still be running its own samples).
fn send_politely(to: &mpi::topology::Process<'_>, bytes: &[u8], tag: i32) {
    mpi::request::scope(|scope| {
        let mut req = to.immediate_send_with_tag(scope, bytes, tag);
        loop {
            match req.test() {
                Ok(_) => break,
                Err(r) => {
                    req = r;
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        }
    });
}

/// What rank 0 knows of the other ranks while they run.
struct Peers {
    /// Samples done per rank (index 0 unused).
    done: Vec<u64>,
    /// Threads per rank.
    threads: Vec<u64>,
    /// Samples of each rank's part.
    len: Vec<u64>,
    /// When each rank was last heard from.
    heard: Vec<Instant>,
    silence: Duration,
}

impl Peers {
    /// Peers running `len[r]` samples (work items) each, rank order.
    fn new(len: Vec<u64>, silence: Duration) -> Self {
        let n = len.len();
        Self {
            done: vec![0; n],
            threads: vec![0; n],
            len,
            heard: vec![Instant::now(); n],
            silence,
        }
    }

    /// Takes every progress message waiting; a running rank silent for too long is an error.
    fn listen(&mut self, cluster: &Cluster) -> Result<(), ClusterError> {
        while let Some(matched) = cluster
            .world
            .any_process()
            .immediate_matched_probe_with_tag(TAG_PROGRESS)
        {
            let (v, status) = matched.matched_receive_vec::<u64>();
            let r = status.source_rank() as usize;
            if let [done, threads] = v[..] {
                self.done[r] = done;
                self.threads[r] = threads;
            }
            self.heard[r] = Instant::now();
        }
        for r in 1..self.done.len() {
            let quiet = self.heard[r].elapsed();
            if self.done[r] < self.len[r] && quiet > self.silence {
                return Err(ClusterError::Silent {
                    rank: r as u64,
                    secs: quiet.as_secs_f64(),
                });
            }
        }
        Ok(())
    }

    fn done_total(&self) -> u64 {
        self.done[1..].iter().sum()
    }

    fn threads(&self) -> u64 {
        self.threads[1..].iter().sum()
    }
}

/// The communicating thread while this rank's engine runs: forwards progress (other ranks) or
/// collects it (rank 0) until the engine finishes; returns the engine's result and, on rank 0,
/// what it knows of the others. `(total, threads)`: the samples (work items) of the whole job and
/// this rank's worker threads.
fn follow_engine<R>(
    cluster: &Cluster,
    (total, threads): (u64, u64),
    mut peers: Peers,
    rx: &mpsc::Receiver<Event<R>>,
    progress: &mut dyn FnMut(u64, u64),
    fatal: &dyn Fn(ClusterError) -> Infallible,
) -> (Result<R, ClusterError>, Peers) {
    let rank = cluster.rank();
    let mut done = 0u64;
    let mut sent: Option<(u64, Instant)> = None;
    let wait = if rank == 0 {
        Duration::from_millis(20)
    } else {
        Duration::from_millis(200)
    };
    loop {
        match rx.recv_timeout(wait) {
            Ok(Event::Done(d)) => done = d,
            Ok(Event::Finished(r)) => return (Ok(*r), peers),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return (
                    Err(ClusterError::Stopped(
                        "the engine thread ended without a result".to_string(),
                    )),
                    peers,
                );
            }
        }
        if rank == 0 {
            peers.listen(cluster).unwrap_or_else(|e| match fatal(e) {});
            progress(peers.done_total() + done, total);
        } else {
            let due = sent.is_none_or(|(d, at)| {
                at.elapsed() >= HEARTBEAT || (d != done && at.elapsed() >= wait)
            });
            if due {
                cluster
                    .world
                    .process_at_rank(0)
                    .send_with_tag(&[done, threads][..], TAG_PROGRESS);
                sent = Some((done, Instant::now()));
            }
        }
    }
}

/// What [`run_items_mpi`] gives a rank.
#[derive(Debug)]
pub struct ItemsRun<T> {
    /// On rank 0: the items of every rank in rank order (its own first), as one process would
    /// have made them; on the other ranks: their own.
    pub items: Vec<T>,
    /// On rank 0: the worker threads of all ranks together; this rank's otherwise.
    pub threads: u64,
    /// Wall-clock time of the run on this rank [s].
    pub wall_time_s: f64,
}

/// Runs this rank's share of a job of independent work items (the runs of `drillsim uq`, the
/// points of `drillsim map`) with the transport of [`run_monte_carlo_mpi`]: `work(report)` makes
/// this rank's `counts[rank]` items on a thread of its own, calling `report(done)` (from any
/// thread) as they finish,
/// while this thread forwards the progress to rank 0 (a heartbeat at least every second); a
/// finished rank sends rank 0 its items (JSON, whose numbers read back to the same doubles), in
/// batches of [`ITEMS_PER_MESSAGE`], and rank 0 gathers them in rank order, so its items are those
/// of one process running all of them in the same order. `counts` (items per rank, rank order)
/// must be the same on every rank. On rank 0, `progress(done, total)` reports the items done
/// across all ranks. Failures are handled as in [`run_monte_carlo_mpi`]: `silence` bounds rank 0's
/// wait for a running rank, and an error that leaves other ranks waiting calls `fatal`.
#[allow(clippy::too_many_arguments)]
pub fn run_items_mpi<T, W>(
    cluster: &Cluster,
    counts: &[u64],
    threads: u64,
    silence: Duration,
    work: W,
    progress: &mut dyn FnMut(u64, u64),
    fatal: &dyn Fn(ClusterError) -> Infallible,
) -> Result<ItemsRun<T>, ClusterError>
where
    T: serde::Serialize + serde::de::DeserializeOwned + Send,
    W: FnOnce(&(dyn Fn(u64) + Sync)) -> Result<Vec<T>, ClusterError> + Send,
{
    let (rank, ranks) = (cluster.rank(), cluster.size());
    if counts.len() as u64 != ranks {
        return Err(ClusterError::Failed(format!(
            "{} shares for {ranks} MPI ranks",
            counts.len()
        )));
    }
    let mine = counts[rank as usize];
    let total: u64 = counts.iter().sum();
    let start = Instant::now();
    let (tx, rx) = mpsc::channel::<Event<Result<Vec<T>, ClusterError>>>();
    let (outcome, mut peers) = std::thread::scope(|s| {
        s.spawn(move || {
            let done_tx = tx.clone();
            let report = move |done: u64| {
                let _ = done_tx.send(Event::Done(done));
            };
            let r = work(&report);
            let _ = tx.send(Event::Finished(Box::new(r)));
        });
        let peers = Peers::new(counts.to_vec(), silence);
        follow_engine(cluster, (total, threads), peers, &rx, progress, fatal)
    });
    let mut items = outcome.and_then(|r| r)?;
    if items.len() as u64 != mine {
        return Err(ClusterError::Stopped(format!(
            "{} of {mine} done",
            items.len()
        )));
    }
    if rank != 0 {
        let me = cluster.world.process_at_rank(0);
        me.send_with_tag(&[mine, threads][..], TAG_PROGRESS);
        for batch in items.chunks(ITEMS_PER_MESSAGE) {
            let bytes = serde_json::to_vec(batch)
                .map_err(|e| ClusterError::Failed(format!("cannot serialise the results: {e}")))?;
            send_politely(&me, &bytes, TAG_ITEMS);
        }
        return Ok(ItemsRun {
            items,
            threads,
            wall_time_s: start.elapsed().as_secs_f64(),
        });
    }
    // Rank 0: every other rank's items, in rank order.
    for r in 1..ranks {
        let want = counts[r as usize];
        let mut got = 0u64;
        while got < want {
            let from = cluster.world.process_at_rank(r as i32);
            match from.immediate_matched_probe_with_tag(TAG_ITEMS) {
                Some(matched) => {
                    let (bytes, _) = matched.matched_receive_vec::<u8>();
                    let batch = serde_json::from_slice::<Vec<T>>(&bytes)
                        .map_err(|e| e.to_string())
                        .and_then(|b| match b.len() as u64 {
                            0 => Err("an empty batch".to_string()),
                            n if got + n > want => {
                                Err(format!("{} results for a share of {want}", got + n))
                            }
                            _ => Ok(b),
                        })
                        .unwrap_or_else(|what| {
                            match fatal(ClusterError::BadItems { rank: r, what }) {}
                        });
                    got += batch.len() as u64;
                    items.extend(batch);
                }
                None => {
                    peers.listen(cluster).unwrap_or_else(|e| match fatal(e) {});
                    progress(peers.done_total() + mine, total);
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }
    progress(total, total);
    Ok(ItemsRun {
        items,
        threads: peers.threads() + threads,
        wall_time_s: start.elapsed().as_secs_f64(),
    })
}

/// The contiguous share of rank `rank` of `ranks` in `n` items: `⌊r n/P⌋ … ⌊(r + 1) n/P⌋ − 1`
/// (balanced to one item, deterministic); `None` when a rank would have none (`P > n`).
pub fn share(n: u64, rank: u64, ranks: u64) -> Option<std::ops::Range<u64>> {
    if ranks == 0 || rank >= ranks || ranks > n {
        return None;
    }
    let (n, r, p) = (n as u128, rank as u128, ranks as u128);
    Some((r * n / p) as u64..((r + 1) * n / p) as u64)
}
