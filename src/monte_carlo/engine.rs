//! The Monte Carlo engine: N noise samples of one system on T threads (docs/model.md §14).
//!
//! Every sample starts from the same `q₀`, `q̇₀` (and motor current) and differs only in its noise
//! stream, which depends on (seed, sample index) alone ([`super::noise`]). Each worker thread of a
//! rayon pool factors the fixed-step integrator ([`FixedStep`]) once and reuses it for all the samples it runs; a sample
//! records its channels at the output times into a path buffer (recycled, so steady state
//! allocates nothing per sample either), and the calling thread merges the finished paths into
//! [`EnsembleStats`] strictly in sample order. A worker claims a new sample only while it is fewer
//! than `2 T` samples ahead of the merge, so memory stays at a few paths of `rows × channels`
//! values whatever N is, and the statistics are bit-identical for any thread count.

use super::noise::WhiteNoise;
use super::stats::{Accumulator, BLOCK, EnsembleStats};
use crate::solvers::lanes::{LANES, LaneObserver};
use crate::solvers::{Divergence, Dynamics, FixedStep, StepView};
use std::collections::BTreeMap;
use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Condvar, Mutex};
use std::time::Instant;

/// What a sample records at each output time.
pub trait Probe: Sync {
    /// Channel names, in the order [`Probe::record`] writes them.
    fn channels(&self) -> &[&'static str];
    /// Writes the channels of `view` into `out` (length `channels().len()`).
    fn record(&self, view: &StepView<'_>, out: &mut [f64]);
    /// The DOFs whose `q` and `q̇` [`Probe::record`] reads, when it reads only a few: a batched
    /// run then copies just those into the views it shows ([`LaneObserver::reads`]). `None`:
    /// all.
    fn reads(&self) -> Option<&[usize]> {
        None
    }
}

/// The ensemble to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnsembleSpec {
    /// Number of samples N (≥ 2).
    pub samples: u64,
    /// Two-sided noise intensity S₀ [(N·m)²·s] (≥ 0).
    pub s0: f64,
    /// Seed of the noise streams.
    pub seed: u64,
    /// Worker threads (≥ 1).
    pub threads: usize,
    /// Fixed-step integrator (`paper` or `central`).
    pub integrator: crate::case::IntegratorKind,
    /// Time step [s].
    pub dt: f64,
    /// Steps per sample.
    pub n_steps: u64,
    /// Steps between output rows (≥ 1); rows are at steps 0, k, 2k, … ≤ `n_steps`.
    pub output_every: u64,
    /// How many of the first samples' paths to keep.
    pub keep_paths: u64,
}

impl EnsembleSpec {
    /// Output rows per sample.
    pub fn rows(&self) -> usize {
        (self.n_steps / self.output_every.max(1) + 1) as usize
    }

    /// The output times [s].
    pub fn times(&self) -> Vec<f64> {
        (0..self.rows())
            .map(|r| (r as u64 * self.output_every) as f64 * self.dt)
            .collect()
    }
}

/// Why an ensemble could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnsembleError {
    /// Fewer than two samples: no standard deviation.
    #[error(
        "the sample count must be at least 2 (got {0}): a standard deviation needs two samples"
    )]
    TooFewSamples(u64),
    /// A negative or non-finite intensity.
    #[error("the noise intensity S₀ must be a finite number ≥ 0 (got {0})")]
    BadIntensity(f64),
    /// No threads.
    #[error("the thread count must be at least 1")]
    NoThreads,
    /// More kept paths than samples.
    #[error("cannot keep {keep} sample paths of {samples} samples")]
    TooManyPaths {
        /// Requested.
        keep: u64,
        /// Samples.
        samples: u64,
    },
    /// A non-positive step, no output interval, or mismatched initial vectors.
    #[error("{0}")]
    BadSetup(String),
    /// The scheme's matrices could not be factored.
    #[error("cannot factor the scheme's matrices: {0}")]
    Factor(String),
    /// A checkpoint or a kept path could not be written.
    #[error("{0}")]
    Output(String),
    /// The thread pool could not be built.
    #[error("cannot start {threads} worker threads: {message}")]
    ThreadPool {
        /// Requested threads.
        threads: usize,
        /// The error.
        message: String,
    },
}

impl EnsembleSpec {
    /// Checks the spec before any work.
    pub fn check(&self) -> Result<(), EnsembleError> {
        if self.samples < 2 {
            return Err(EnsembleError::TooFewSamples(self.samples));
        }
        if !(self.s0.is_finite() && self.s0 >= 0.0) {
            return Err(EnsembleError::BadIntensity(self.s0));
        }
        if self.threads == 0 {
            return Err(EnsembleError::NoThreads);
        }
        if self.keep_paths > self.samples {
            return Err(EnsembleError::TooManyPaths {
                keep: self.keep_paths,
                samples: self.samples,
            });
        }
        if !(self.dt.is_finite() && self.dt > 0.0) || self.output_every == 0 {
            return Err(EnsembleError::BadSetup(format!(
                "time step {} s and output every {} steps must both be positive",
                self.dt, self.output_every
            )));
        }
        Ok(())
    }
}

/// How an ensemble ended.
#[derive(Debug, Clone, PartialEq)]
pub enum EnsembleStatus {
    /// All samples completed.
    Ok,
    /// Stopped on request ([`EnsembleHooks::stop_requested`]) after the block in flight: the
    /// statistics hold whole blocks, `samples` of the range's samples (resumed ones included).
    Interrupted {
        /// Samples merged, counted from the range's start.
        samples: u64,
    },
    /// Sample `sample` diverged; the statistics hold the samples before it.
    Diverged {
        /// The first diverged sample in sample order.
        sample: u64,
        /// Where and what.
        divergence: Divergence,
    },
}

/// What an ensemble produced.
#[derive(Debug, Clone)]
pub struct EnsembleResult {
    /// Output times [s].
    pub times: Vec<f64>,
    /// Channel names.
    pub channels: Vec<&'static str>,
    /// Statistics over the merged samples.
    pub stats: EnsembleStats,
    /// Paths of the first `keep_paths` samples (each `rows × channels`, row-major).
    pub paths: Vec<Vec<f64>>,
    /// Wall-clock time [s].
    pub wall_time_s: f64,
    /// Completion status.
    pub status: EnsembleStatus,
}

/// What the caller does with an ensemble while it runs: checkpoint the finished blocks, stream
/// the kept paths, ask it to stop. Every call is on the merging thread, in sample order.
pub trait EnsembleHooks {
    /// Whether the first `keep_paths` paths are kept in [`EnsembleResult::paths`] (default); when
    /// not, they are only handed to [`Self::path`].
    fn keep_paths_in_memory(&self) -> bool {
        true
    }
    /// Kept sample `sample`'s path (`rows × channels`, row-major), in sample order.
    fn path(&mut self, _sample: u64, _path: &[f64]) -> Result<(), String> {
        Ok(())
    }
    /// Block `index` (samples `index·BLOCK …`) is complete; called after the paths of its kept
    /// samples. An error stops the ensemble with [`EnsembleError::Output`].
    fn block(&mut self, _index: u64, _block: &Accumulator) -> Result<(), String> {
        Ok(())
    }
    /// Polled after each finished sample: `true` stops the ensemble once the block in flight is
    /// complete ([`EnsembleStatus::Interrupted`]).
    fn stop_requested(&self) -> bool {
        false
    }
    /// A flag that abandons the ensemble at once when raised: every sample in flight stops at
    /// its next time step, unfinished samples are dropped, and the run ends as
    /// [`EnsembleStatus::Interrupted`] with the samples merged so far (not whole blocks). For
    /// callers that keep no checkpoint and must stop within a step (the Python package's
    /// Ctrl-C); `None` (the default) leaves stopping to [`Self::stop_requested`].
    fn abort_flag(&self) -> Option<Arc<AtomicBool>> {
        None
    }
}

/// No checkpoints, paths in memory, never stops early.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoHooks;

impl EnsembleHooks for NoHooks {}

/// Which samples to run and from where: the general form of [`run_ensemble`] and
/// [`run_ensemble_part`].
#[derive(Debug, Clone)]
pub struct EnsemblePlan<'a> {
    /// The samples (all, or a part of whole blocks).
    pub range: Range<u64>,
    /// Keep every block's accumulator ([`EnsembleStats::blocks`]), for a part file.
    pub keep_blocks: bool,
    /// Finished blocks of the range from a checkpoint, in order from the range's first block
    /// (each full): the run continues after them, bit-identically to an uninterrupted one.
    pub resume: &'a [Accumulator],
}

/// Scheduling state shared by the workers and the merging thread.
#[derive(Debug)]
struct Schedule {
    /// Next sample to hand out.
    next: u64,
    /// Hand out no sample from this one on (the range's end, or the end of the block in flight
    /// once a stop is requested).
    end: u64,
    /// Samples merged so far (all samples below this index).
    merged: u64,
    /// Stop handing out samples.
    cancelled: bool,
}

/// A worker's report.
enum Message {
    /// Sample finished (path) or diverged.
    Sample(u64, Result<Vec<f64>, Divergence>),
    /// The worker could not set up its scheme.
    SetupFailed(String),
}

/// Sets `cancelled` if a worker unwinds, so no one waits for a sample that will never come.
struct CancelOnPanic<'a>(&'a (Mutex<Schedule>, Condvar));

impl Drop for CancelOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let (lock, cond) = self.0;
            if let Ok(mut s) = lock.lock() {
                s.cancelled = true;
            }
            cond.notify_all();
        }
    }
}

/// What every sample of an ensemble shares.
struct Job<'a, S, P> {
    system: &'a S,
    probe: &'a P,
    q0: &'a [f64],
    q_dot0: &'a [f64],
    spec: &'a EnsembleSpec,
}

/// How many samples a worker claims when `remaining` are left for `threads` workers: a full
/// batch of [`LANES`] while there are enough for every worker, then the rest shared out in
/// batches of half width (which cost about half as much), so the last batches keep every
/// thread busy instead of leaving one padded batch to one thread.
fn batch_width(remaining: u64, threads: usize) -> u64 {
    let (full, half) = (LANES as u64, (LANES / 2) as u64);
    let threads = threads.max(1) as u64;
    if remaining >= full * threads {
        full
    } else {
        (remaining.div_ceil(threads).div_ceil(half) * half).min(full)
    }
}

impl<S: Dynamics, P: Probe> Job<'_, S, P> {
    /// Runs samples `first .. first + paths.len()` (at most [`LANES`]) side by side on `scheme`,
    /// each into its path (`rows × channels`, overwritten): every sample bit-identical to a run
    /// of its own ([`crate::solvers::lanes`]).
    fn run_batch(
        &self,
        scheme: &mut FixedStep,
        first: u64,
        paths: &mut [Vec<f64>],
        abort: Option<&AtomicBool>,
    ) -> Vec<Result<(), Divergence>> {
        let count = paths.len();
        debug_assert!((1..=LANES).contains(&count));
        if count <= LANES / 2 {
            self.run_batch_of::<{ LANES / 2 }>(scheme, first, paths, abort)
        } else {
            self.run_batch_of::<LANES>(scheme, first, paths, abort)
        }
    }

    /// [`Self::run_batch`] `W` lanes wide.
    fn run_batch_of<const W: usize>(
        &self,
        scheme: &mut FixedStep,
        first: u64,
        paths: &mut [Vec<f64>],
        abort: Option<&AtomicBool>,
    ) -> Vec<Result<(), Divergence>> {
        let spec = self.spec;
        let count = paths.len();
        debug_assert!((1..=W).contains(&count));
        // Lanes past the batch's samples repeat its first sample's noise; their results are
        // dropped.
        let mut noises: [WhiteNoise; W] = std::array::from_fn(|l| {
            let sample = if l < count { first + l as u64 } else { first };
            WhiteNoise::new(spec.s0, spec.dt, spec.seed, sample)
        });
        let mut observer = PathRecorder {
            probe: self.probe,
            width: self.probe.channels().len(),
            every: spec.output_every,
            paths,
            abort,
        };
        let outcome = scheme.run_lanes(
            self.system,
            self.q0,
            self.q_dot0,
            spec.n_steps,
            &mut noises,
            &mut observer,
        );
        outcome.lanes.into_iter().take(count).collect()
    }
}

/// Records a batch's channels at the output times into the samples' paths.
struct PathRecorder<'a, P> {
    probe: &'a P,
    width: usize,
    every: u64,
    paths: &'a mut [Vec<f64>],
    abort: Option<&'a AtomicBool>,
}

impl<P: Probe> LaneObserver for PathRecorder<'_, P> {
    #[inline]
    fn wants(&mut self, step: u64) -> bool {
        step.is_multiple_of(self.every)
    }

    fn observe(&mut self, lane: usize, view: &StepView<'_>) {
        if let Some(path) = self.paths.get_mut(lane) {
            let row = (view.step / self.every) as usize;
            self.probe
                .record(view, &mut path[row * self.width..(row + 1) * self.width]);
        }
    }

    #[inline]
    fn stop(&self) -> bool {
        self.abort.is_some_and(|a| a.load(Ordering::Relaxed))
    }

    fn lanes_kept(&self) -> usize {
        self.paths.len()
    }

    fn reads(&self) -> Option<&[usize]> {
        self.probe.reads()
    }
}

/// Runs the ensemble `spec` of `system` from `q0`, `q_dot0`, recording `probe` at the output
/// times; `progress(done, total)` is called on the calling thread after each merged sample.
pub fn run_ensemble<S, P>(
    system: &S,
    q0: &[f64],
    q_dot0: &[f64],
    spec: &EnsembleSpec,
    probe: &P,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<EnsembleResult, EnsembleError>
where
    S: Dynamics + Sync,
    P: Probe,
{
    let plan = EnsemblePlan {
        range: 0..spec.samples,
        keep_blocks: false,
        resume: &[],
    };
    run_ensemble_with(
        system,
        q0,
        q_dot0,
        spec,
        &plan,
        probe,
        &mut NoHooks,
        progress,
    )
}

/// Runs only the samples `range` of the ensemble `spec` (a part of a split run: `range.start` a
/// multiple of [`BLOCK`], `range.end` one too or N); the statistics keep every block's
/// accumulator ([`EnsembleStats::blocks`]) for merging. `progress(done, total)` counts the part's
/// samples.
pub fn run_ensemble_part<S, P>(
    system: &S,
    q0: &[f64],
    q_dot0: &[f64],
    spec: &EnsembleSpec,
    range: Range<u64>,
    probe: &P,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<EnsembleResult, EnsembleError>
where
    S: Dynamics + Sync,
    P: Probe,
{
    if !range.start.is_multiple_of(BLOCK)
        || (!range.end.is_multiple_of(BLOCK) && range.end != spec.samples)
        || range.start >= range.end
        || range.end > spec.samples
    {
        return Err(EnsembleError::BadSetup(format!(
            "samples {}..{} of {} are not a non-empty range of whole blocks of {BLOCK}",
            range.start, range.end, spec.samples
        )));
    }
    let plan = EnsemblePlan {
        range,
        keep_blocks: true,
        resume: &[],
    };
    run_ensemble_with(
        system,
        q0,
        q_dot0,
        spec,
        &plan,
        probe,
        &mut NoHooks,
        progress,
    )
}

/// Runs the samples `plan.range` of the ensemble `spec`, continuing after `plan.resume`'s blocks,
/// with `hooks` told of every finished block and kept path and polled for a stop.
/// `progress(done, total)` counts the range's samples (resumed ones included).
#[allow(clippy::too_many_arguments)]
pub fn run_ensemble_with<S, P>(
    system: &S,
    q0: &[f64],
    q_dot0: &[f64],
    spec: &EnsembleSpec,
    plan: &EnsemblePlan<'_>,
    probe: &P,
    hooks: &mut dyn EnsembleHooks,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<EnsembleResult, EnsembleError>
where
    S: Dynamics + Sync,
    P: Probe,
{
    spec.check()?;
    let range = plan.range.clone();
    let keep_blocks = plan.keep_blocks;
    if !range.start.is_multiple_of(BLOCK)
        || (!range.end.is_multiple_of(BLOCK) && range.end != spec.samples)
        || range.start >= range.end
        || range.end > spec.samples
    {
        return Err(EnsembleError::BadSetup(format!(
            "samples {}..{} of {} are not a non-empty range of whole blocks of {BLOCK}",
            range.start, range.end, spec.samples
        )));
    }
    if keep_blocks && spec.keep_paths > 0 {
        return Err(EnsembleError::BadSetup(
            "a part of a split run keeps no sample paths".to_string(),
        ));
    }
    let width = probe.channels().len();
    for (i, b) in plan.resume.iter().enumerate() {
        let first = range.start + i as u64 * BLOCK;
        if first >= range.end
            || b.count != BLOCK.min(range.end - first)
            || b.mean.len() != spec.rows() * width
            || b.m2.len() != b.mean.len()
        {
            return Err(EnsembleError::BadSetup(format!(
                "resumed block {} does not fit samples {}..{} of {} output times × {width} channels",
                first / BLOCK,
                range.start,
                range.end,
                spec.rows()
            )));
        }
    }
    let resumed = (plan.resume.len() as u64 * BLOCK).min(range.end - range.start);
    let part_len = range.end - range.start;
    let n = system.mass().n();
    if q0.len() != n || q_dot0.len() != n {
        return Err(EnsembleError::BadSetup(format!(
            "initial vectors have {} and {} entries; the system has {n} DOFs",
            q0.len(),
            q_dot0.len()
        )));
    }
    let channels: Vec<&'static str> = probe.channels().to_vec();
    let rows = spec.rows();
    let path_len = rows * channels.len();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(spec.threads)
        .thread_name(|i| format!("drillsim-mc-{i}"))
        .build()
        .map_err(|e| EnsembleError::ThreadPool {
            threads: spec.threads,
            message: e.to_string(),
        })?;

    let start = Instant::now();
    let shared = (
        Mutex::new(Schedule {
            next: range.start + resumed,
            end: range.end,
            merged: range.start + resumed,
            cancelled: false,
        }),
        Condvar::new(),
    );
    let ahead = 2 * spec.threads as u64 * LANES as u64;
    let recycled: Mutex<Vec<Vec<f64>>> = Mutex::new(Vec::new());
    let mut stats = EnsembleStats::resumed(rows, channels.len(), plan.resume, keep_blocks);
    let paths_in_memory = hooks.keep_paths_in_memory();
    let mut paths: Vec<Vec<f64>> = Vec::new();
    let mut output_error: Option<String> = None;
    let mut limit = range.end;
    let mut status = EnsembleStatus::Ok;
    let mut setup_error: Option<String> = None;
    let job = Job {
        system,
        probe,
        q0,
        q_dot0,
        spec,
    };
    let abort = hooks.abort_flag();
    let abort = abort.as_deref();

    pool.in_place_scope(|scope| {
        let (tx, rx) = mpsc::channel::<Message>();
        for _ in 0..spec.threads {
            let tx = tx.clone();
            let (shared, recycled, job) = (&shared, &recycled, &job);
            scope.spawn(move |_| {
                let _guard = CancelOnPanic(shared);
                let mut scheme = match FixedStep::new(spec.integrator, system, spec.dt) {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = tx.send(Message::SetupFailed(e.to_string()));
                        return;
                    }
                };
                loop {
                    let batch = {
                        let (lock, cond) = shared;
                        let mut s = lock.lock().expect("scheduler lock poisoned");
                        while !s.cancelled && s.next < s.end && s.next >= s.merged + ahead {
                            s = cond.wait(s).expect("scheduler lock poisoned");
                        }
                        if s.cancelled || s.next >= s.end {
                            break;
                        }
                        let first = s.next;
                        s.next = (first + batch_width(s.end - first, spec.threads)).min(s.end);
                        first..s.next
                    };
                    let mut paths: Vec<Vec<f64>> = {
                        let mut pool = recycled.lock().expect("buffer pool poisoned");
                        batch
                            .clone()
                            .map(|_| pool.pop().unwrap_or_else(|| vec![0.0; path_len]))
                            .collect()
                    };
                    let outcomes = job.run_batch(&mut scheme, batch.start, &mut paths, abort);
                    if abort.is_some_and(|a| a.load(Ordering::Relaxed)) {
                        // Abandoned: the samples may be cut short; wake the waiting workers.
                        let (lock, cond) = shared;
                        lock.lock().expect("scheduler lock poisoned").cancelled = true;
                        cond.notify_all();
                        break;
                    }
                    let mut sent = true;
                    for ((sample, outcome), path) in batch.zip(outcomes).zip(paths) {
                        if tx
                            .send(Message::Sample(sample, outcome.map(|()| path)))
                            .is_err()
                        {
                            sent = false;
                            break;
                        }
                    }
                    if !sent {
                        break;
                    }
                }
            });
        }
        drop(tx);

        // Merge in sample order on this thread.
        let mut pending: BTreeMap<u64, Result<Vec<f64>, Divergence>> = BTreeMap::new();
        let cancel = || {
            let (lock, cond) = &shared;
            lock.lock().expect("scheduler lock poisoned").cancelled = true;
            cond.notify_all();
        };
        let mut stopped = false;
        for message in rx {
            match message {
                Message::SetupFailed(e) => {
                    setup_error.get_or_insert(e);
                    stopped = true;
                    cancel();
                }
                Message::Sample(k, outcome) => {
                    pending.insert(k, outcome);
                }
            }
            while !stopped {
                let next = range.start + stats.count();
                if next >= limit {
                    break;
                }
                let Some(outcome) = pending.remove(&next) else {
                    break;
                };
                match outcome {
                    Ok(path) => {
                        if next < spec.keep_paths {
                            if paths_in_memory {
                                paths.push(path.clone());
                            } else if let Err(e) = hooks.path(next, &path) {
                                output_error.get_or_insert(e);
                            }
                        }
                        let mut block_error = None;
                        stats.push_path_then(&path, |b| {
                            if let Err(e) = hooks.block(next / BLOCK, b) {
                                block_error = Some(e);
                            }
                        });
                        if let Some(e) = block_error {
                            output_error.get_or_insert(e);
                        }
                        recycled.lock().expect("buffer pool poisoned").push(path);
                        if output_error.is_some() {
                            stopped = true;
                            cancel();
                            break;
                        }
                        let done = next + 1;
                        {
                            let (lock, cond) = &shared;
                            lock.lock().expect("scheduler lock poisoned").merged = done;
                            cond.notify_all();
                        }
                        progress(done - range.start, part_len);
                    }
                    Err(divergence) => {
                        status = EnsembleStatus::Diverged {
                            sample: next,
                            divergence,
                        };
                        stopped = true;
                        cancel();
                    }
                }
            }
            if !stopped && limit == range.end && hooks.stop_requested() {
                // Finish the block in flight, hand out nothing after it.
                let merged = range.start + stats.count();
                limit = (merged.div_ceil(BLOCK) * BLOCK).min(range.end);
                let (lock, cond) = &shared;
                let mut s = lock.lock().expect("scheduler lock poisoned");
                s.end = s.end.min(limit);
                drop(s);
                cond.notify_all();
            }
        }
    });
    if let Some(e) = setup_error {
        return Err(EnsembleError::Factor(e));
    }
    if let Some(e) = output_error {
        return Err(EnsembleError::Output(e));
    }
    let merged = stats.count();
    if status == EnsembleStatus::Ok && range.start + merged < range.end {
        status = EnsembleStatus::Interrupted { samples: merged };
    }
    Ok(EnsembleResult {
        times: spec.times(),
        channels,
        stats,
        paths,
        wall_time_s: start.elapsed().as_secs_f64(),
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_batches_are_shared_out_at_half_width() {
        // 100 samples on two threads: twelve full batches, then one of four.
        let mut left = 100u64;
        let mut widths = Vec::new();
        while left > 0 {
            let w = batch_width(left, 2).min(left);
            widths.push(w);
            left -= w;
        }
        assert_eq!(widths, [[8u64; 12].as_slice(), &[4]].concat());
        // Eight samples on two threads: two batches of four, not one of eight on one thread.
        assert_eq!(batch_width(8, 2), 4);
        assert_eq!(batch_width(8, 1), 8);
        assert_eq!(batch_width(3, 4), 4);
        assert_eq!(batch_width(16, 2), 8);
        assert_eq!(batch_width(12, 2), 8);
    }
}
