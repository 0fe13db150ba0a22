//! Monte Carlo under random bit torque (docs/model.md §10, §14; the paper's Figs. 10–18).
//!
//! [`noise`] draws the white-noise bit torque, one ChaCha stream per (seed, sample); [`engine`]
//! runs the samples through the paper's scheme on a thread pool and merges them in sample order
//! into the streaming statistics of [`stats`] (in fixed blocks of [`BLOCK`] samples, so that parts
//! of a split run, [`part_range`], merge bit-identically); this module strings them together for
//! the drill string: checks, static state, initial conditions, the seven channels and the window
//! figures, and the files of a run ([`files`]).

pub mod engine;
pub mod files;
pub mod noise;
pub mod stats;

pub use engine::{
    EnsembleError, EnsembleHooks, EnsemblePlan, EnsembleResult, EnsembleSpec, EnsembleStatus,
    NoHooks, Probe,
};
pub use noise::WhiteNoise;
pub use stats::{Accumulator, BLOCK, CellStats, EnsembleStats};

use crate::model::Model;
use crate::output::Window;
use crate::simulation::{RunError, RunRequest, check_request, initial_velocity};
use crate::solvers::stability::StabilityLimits;
use crate::solvers::{StaticState, StepView, solve_static};
use serde::Serialize;

/// The channels of the Monte Carlo statistics, in column order (docs/model.md §13 names).
pub const MC_CHANNELS: [&str; 7] = [
    "bit_speed_rad_s",
    "top_speed_rad_s",
    "bit_axial_displacement_m",
    "bit_lateral_v_m",
    "bit_lateral_w_m",
    "wob_n",
    "tob_nm",
];

/// Records [`MC_CHANNELS`] of the drill-string model: bit and top speed `θ̇u`, bit `u`, `v`, `w`
/// (0 if the bit node has no lateral DOFs; top speed 0 if the top's twist is clamped), WOB and the
/// bit–rock torque TOB (the deterministic law of §7, without the random torque).
#[derive(Debug, Clone, Copy)]
pub struct DrillStringProbe {
    top_theta: Option<usize>,
    bit_u: usize,
    bit_theta: usize,
    bit_lateral: Option<(usize, usize)>,
    /// The DOFs [`Probe::record`] reads, the first `n_reads` of them.
    reads: [usize; 5],
    n_reads: usize,
}

impl DrillStringProbe {
    /// The probe of `model`'s key DOFs.
    pub fn new(model: &Model) -> Self {
        let d = &model.dofs;
        let mut reads = [0; 5];
        let mut n_reads = 0;
        let lateral = d.bit_lateral.map(|(a, b)| [a, b]);
        for dof in [Some(d.bit_theta), d.top_theta, Some(d.bit_u)]
            .into_iter()
            .flatten()
            .chain(lateral.into_iter().flatten())
        {
            reads[n_reads] = dof;
            n_reads += 1;
        }
        Self {
            top_theta: d.top_theta,
            bit_u: d.bit_u,
            bit_theta: d.bit_theta,
            bit_lateral: d.bit_lateral,
            reads,
            n_reads,
        }
    }
}

impl Probe for DrillStringProbe {
    fn channels(&self) -> &[&'static str] {
        &MC_CHANNELS
    }

    fn reads(&self) -> Option<&[usize]> {
        Some(&self.reads[..self.n_reads])
    }

    #[inline]
    fn record(&self, v: &StepView<'_>, out: &mut [f64]) {
        let (bv, bw) = self
            .bit_lateral
            .map_or((0.0, 0.0), |(a, b)| (v.q[a], v.q[b]));
        out.copy_from_slice(&[
            v.q_dot[self.bit_theta],
            self.top_theta.map_or(0.0, |t| v.q_dot[t]),
            v.q[self.bit_u],
            bv,
            bw,
            v.forces.wob,
            v.forces.tob,
        ]);
    }
}

/// A Monte Carlo run of the drill string.
#[derive(Debug, Clone, PartialEq)]
pub struct McRequest {
    /// Duration, step, output interval and windows (as for a deterministic run).
    pub run: RunRequest,
    /// Number of samples N.
    pub samples: u64,
    /// Noise intensity S₀ [(N·m)²·s].
    pub s0: f64,
    /// Seed of the noise streams.
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// Sample paths to keep (the first ones).
    pub keep_paths: u64,
}

impl McRequest {
    /// The engine's view of the request.
    pub fn spec(&self) -> EnsembleSpec {
        EnsembleSpec {
            samples: self.samples,
            s0: self.s0,
            seed: self.seed,
            threads: self.threads,
            integrator: self.run.integrator,
            dt: self.run.dt,
            n_steps: self.run.n_steps(),
            output_every: self.run.output_every(),
            keep_paths: self.keep_paths,
        }
    }
}

/// Why a Monte Carlo run could not start.
#[derive(Debug, thiserror::Error)]
pub enum McError {
    /// Step past the stability limit, a window outside the run, or a numerical failure.
    #[error(transparent)]
    Run(#[from] RunError),
    /// Bad sample count, intensity, threads or kept paths.
    #[error(transparent)]
    Ensemble(#[from] EnsembleError),
    /// The statistics (and kept paths, blocks) would not fit in memory.
    #[error(
        "the Monte Carlo statistics need {needed} of memory ({rows} output times × {channels} \
         channels: {detail}); this machine has {available} available (MemAvailable): shorten \
         --duration, raise simulation.output_interval_s{more}",
        needed = crate::linalg::memory::human_bytes(*needed),
        available = crate::linalg::memory::human_bytes(*available as f64),
    )]
    Memory {
        /// Bytes needed.
        needed: f64,
        /// Bytes available.
        available: u64,
        /// Output times per sample.
        rows: f64,
        /// Channels.
        channels: usize,
        /// What the bytes are for.
        detail: String,
        /// Further ways out (fewer threads, kept paths, blocks per part).
        more: String,
    },
    /// A window that holds no output time, so no statistics can be averaged over it.
    #[error(
        "window {t0}:{t1} contains no output time (outputs every {interval} s); widen it or lower \
         simulation.output_interval_s"
    )]
    WindowWithoutOutput {
        /// Start [s].
        t0: f64,
        /// End [s].
        t1: f64,
        /// Output interval [s].
        interval: f64,
    },
}

/// Window figures of docs/model.md §14: time averages over the window's output times of the ensemble
/// mean and standard deviation curves. The `se_*` values are averages of the per-time standard
/// errors: an upper bound on the standard error of the window average (correlated estimates
/// average to no more than their mean standard error; equal only if the estimates at different
/// times were perfectly correlated), with the Gaussian `σ/√(2(N − 1))` for the standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct McWindow {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Output times averaged.
    pub rows: usize,
    /// Mean bit speed [rad/s].
    pub mean_bit_speed: f64,
    /// Standard deviation of bit speed [rad/s].
    pub std_bit_speed: f64,
    /// Standard deviation of top speed [rad/s].
    pub std_top_speed: f64,
    /// Standard deviation of the bit's axial displacement [m].
    pub std_bit_axial_m: f64,
    /// Standard deviation of the bit's lateral `v` (y) [m].
    pub std_bit_y_m: f64,
    /// Standard deviation of the bit's lateral `w` (z) [m].
    pub std_bit_z_m: f64,
    /// Standard deviation of WOB [N].
    pub std_wob_n: f64,
    /// Standard deviation of TOB [N·m].
    pub std_tob_nm: f64,
    /// Standard error bound of `mean_bit_speed` [rad/s].
    pub se_mean_bit_speed: f64,
    /// Standard error bound of `std_bit_speed` [rad/s].
    pub se_std_bit_speed: f64,
    /// Standard error bound of `std_bit_axial_m` [m].
    pub se_std_bit_axial_m: f64,
    /// Standard error bound of `std_bit_y_m` [m].
    pub se_std_bit_y_m: f64,
    /// Standard error bound of `std_bit_z_m` [m].
    pub se_std_bit_z_m: f64,
}

/// Output rows whose time lies in `w` (a thousandth of a step of tolerance at the ends).
pub fn rows_in_window(times: &[f64], w: &Window, dt: f64) -> std::ops::Range<usize> {
    let eps = 1e-3 * dt;
    let first = times.partition_point(|&t| t < w.t0 - eps);
    let end = times.partition_point(|&t| t <= w.t1 + eps);
    first..end.max(first)
}

/// The window figures of `stats` (channels in [`MC_CHANNELS`] order) over `w`.
pub fn window_figures(stats: &EnsembleStats, times: &[f64], w: &Window, dt: f64) -> McWindow {
    let rows = rows_in_window(times, w, dt);
    let k = rows.len().max(1) as f64;
    let avg = |ch: usize, f: fn(&CellStats) -> f64| {
        rows.clone().map(|r| f(&stats.cell(r, ch))).sum::<f64>() / k
    };
    let std = |ch: usize| avg(ch, |c| c.std);
    let se_std = |ch: usize| avg(ch, |c| c.se_std);
    McWindow {
        t0: w.t0,
        t1: w.t1,
        rows: rows.len(),
        mean_bit_speed: avg(0, |c| c.mean),
        std_bit_speed: std(0),
        std_top_speed: std(1),
        std_bit_axial_m: std(2),
        std_bit_y_m: std(3),
        std_bit_z_m: std(4),
        std_wob_n: std(5),
        std_tob_nm: std(6),
        se_mean_bit_speed: avg(0, |c| c.se_mean),
        se_std_bit_speed: se_std(0),
        se_std_bit_axial_m: se_std(2),
        se_std_bit_y_m: se_std(3),
        se_std_bit_z_m: se_std(4),
    }
}

/// Everything a Monte Carlo run of the drill string produces.
#[derive(Debug, Clone)]
pub struct McResult {
    /// The shared static state.
    pub static_state: StaticState,
    /// The scheme's stability limits.
    pub limits: StabilityLimits,
    /// Times, statistics and kept paths.
    pub ensemble: EnsembleResult,
    /// Window figures (over the merged samples; all N unless a sample diverged).
    pub windows: Vec<McWindow>,
}

/// The memory a Monte Carlo run holds besides the model, as (bytes, what for, ways out): per
/// output time and channel the running statistics (total and block in flight, means and sums of
/// squares), the paths in flight (at most `2T + 1` for `T` threads), the kept paths when
/// `paths_in_memory`, and the kept blocks of `part_blocks` (a part file).
pub fn mc_memory(
    req: &McRequest,
    paths_in_memory: bool,
    part_blocks: u64,
) -> (f64, String, String) {
    let spec = req.spec();
    let rows = (spec.n_steps / spec.output_every.max(1)) as f64 + 1.0;
    let cell = rows * MC_CHANNELS.len() as f64 * 8.0;
    let fmt = crate::linalg::memory::human_bytes;
    let in_flight = 2.0 * spec.threads as f64 + 1.0;
    let kept = if paths_in_memory {
        spec.keep_paths as f64
    } else {
        0.0
    };
    let blocks = 2.0 * part_blocks as f64;
    let bytes = cell * (4.0 + in_flight + kept + blocks) + rows * 8.0;
    let mut detail = format!(
        "{} for the statistics, {} for {in_flight} paths in flight on {} threads",
        fmt(4.0 * cell),
        fmt(in_flight * cell),
        spec.threads
    );
    let mut more = ", or lower --threads".to_string();
    if kept > 0.0 {
        detail += &format!(", {} for {kept} kept paths", fmt(kept * cell));
        more += " or --keep-paths";
    }
    if blocks > 0.0 {
        detail += &format!(
            ", {} for the part's {part_blocks} blocks",
            fmt(blocks * cell)
        );
        more += " or split into more parts";
    }
    (bytes, detail, more)
}

/// Refuses a request whose [`mc_memory`] exceeds the memory available (`MemAvailable`, or the
/// fallback bound of [`crate::linalg::memory::available`] where it cannot be read).
pub fn check_mc_memory(
    req: &McRequest,
    paths_in_memory: bool,
    part_blocks: u64,
) -> Result<(), McError> {
    let (available, _) = crate::linalg::memory::available();
    let (needed, detail, more) = mc_memory(req, paths_in_memory, part_blocks);
    if needed > available as f64 {
        let spec = req.spec();
        return Err(McError::Memory {
            needed,
            available,
            rows: (spec.n_steps / spec.output_every.max(1)) as f64 + 1.0,
            channels: MC_CHANNELS.len(),
            detail,
            more,
        });
    }
    Ok(())
}

/// Checks a request before any work: sample count, intensity, threads, kept paths, the memory of
/// the statistics and paths in flight ([`check_mc_memory`], kept paths not counted: they may be
/// streamed), windows inside the run and each holding an output time, and the step below the
/// stability limit.
pub fn check_mc_request(model: &Model, req: &McRequest) -> Result<StabilityLimits, McError> {
    let spec = req.spec();
    spec.check()?;
    check_mc_memory(req, false, 0)?;
    let limits = check_request(model, &req.run)?;
    let times = spec.times();
    for w in &req.run.windows {
        if rows_in_window(&times, w, req.run.dt).is_empty() {
            return Err(McError::WindowWithoutOutput {
                t0: w.t0,
                t1: w.t1,
                interval: req.run.output_every() as f64 * req.run.dt,
            });
        }
    }
    Ok(limits)
}

/// Runs the Monte Carlo of `model`: all samples from the static state `q₀` with `q̇₀` and `I₀` of
/// docs/model.md §11, differing only in their noise. `progress(done, total)` reports merged samples.
pub fn run_monte_carlo(
    model: &Model,
    req: &McRequest,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<McResult, McError> {
    run_mc(model, req, None, progress)
}

/// The samples of part `k` (0-based) of `parts` of an ensemble of `samples`: the contiguous whole
/// blocks `⌊k·nblocks/parts⌋ … ⌊(k+1)·nblocks/parts⌋ − 1` of [`BLOCK`] samples. `None` if
/// `k ≥ parts` or there are more parts than blocks (a part would be empty).
pub fn part_range(samples: u64, k: u64, parts: u64) -> Option<std::ops::Range<u64>> {
    let nblocks = samples.div_ceil(BLOCK);
    if parts == 0 || k >= parts || parts > nblocks {
        return None;
    }
    // In 128 bits: (k + 1) · nblocks and b · BLOCK overflow 64 bits for huge sample counts.
    let (k, nblocks, parts) = (k as u128, nblocks as u128, parts as u128);
    let b0 = k * nblocks / parts;
    let b1 = (k + 1) * nblocks / parts;
    let (start, end) = (
        b0 * BLOCK as u128,
        (b1 * BLOCK as u128).min(samples as u128),
    );
    Some(start as u64..end as u64)
}

/// Runs only the samples `range` (from [`part_range`]) of the Monte Carlo `req`; the ensemble's
/// statistics keep their per-block accumulators, and no window figures are computed (they need
/// the whole ensemble: merge the parts with [`EnsembleStats::from_blocks`] first).
pub fn run_monte_carlo_part(
    model: &Model,
    req: &McRequest,
    range: std::ops::Range<u64>,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<McResult, McError> {
    run_mc(model, req, Some(range), progress)
}

/// Runs the samples `plan.range` of the Monte Carlo `req` (all of them: `0..N`, or a part from
/// [`part_range`]), continuing after the checkpointed blocks `plan.resume`, with `hooks`
/// checkpointing the blocks, streaming the kept paths and asking to stop. Window figures are
/// computed when the whole ensemble ran to the end.
pub fn run_monte_carlo_with(
    model: &Model,
    req: &McRequest,
    plan: &EnsemblePlan<'_>,
    hooks: &mut dyn EnsembleHooks,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<McResult, McError> {
    let whole = plan.range == (0..req.samples);
    let part_blocks = if plan.keep_blocks {
        (plan.range.end - plan.range.start).div_ceil(BLOCK)
    } else {
        0
    };
    check_mc_memory(req, hooks.keep_paths_in_memory(), part_blocks)?;
    let limits = check_mc_request(model, req)?;
    let static_state = solve_static(model, model.schedule.initial())
        .map_err(|e| RunError::Numerical(e.to_string()))?;
    let q_dot0 = initial_velocity(model);
    let probe = DrillStringProbe::new(model);
    let ensemble = engine::run_ensemble_with(
        model,
        &static_state.q0,
        &q_dot0,
        &req.spec(),
        plan,
        &probe,
        hooks,
        progress,
    )?;
    let windows = if whole
        && !plan.keep_blocks
        && ensemble.stats.count() >= 2
        && !matches!(ensemble.status, EnsembleStatus::Interrupted { .. })
    {
        req.run
            .windows
            .iter()
            .map(|w| window_figures(&ensemble.stats, &ensemble.times, w, req.run.dt))
            .collect()
    } else {
        Vec::new()
    };
    Ok(McResult {
        static_state,
        limits,
        ensemble,
        windows,
    })
}

fn run_mc(
    model: &Model,
    req: &McRequest,
    range: Option<std::ops::Range<u64>>,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<McResult, McError> {
    check_mc_memory(
        req,
        true,
        range
            .as_ref()
            .map_or(0, |r| (r.end - r.start).div_ceil(BLOCK)),
    )?;
    let limits = check_mc_request(model, req)?;
    let static_state = solve_static(model, model.schedule.initial())
        .map_err(|e| RunError::Numerical(e.to_string()))?;
    let q_dot0 = initial_velocity(model);
    let probe = DrillStringProbe::new(model);
    let ensemble = match &range {
        None => engine::run_ensemble(
            model,
            &static_state.q0,
            &q_dot0,
            &req.spec(),
            &probe,
            progress,
        )?,
        Some(r) => engine::run_ensemble_part(
            model,
            &static_state.q0,
            &q_dot0,
            &req.spec(),
            r.clone(),
            &probe,
            progress,
        )?,
    };
    // Window figures need standard deviations, so at least two merged samples (a run whose first
    // samples diverged has none).
    let windows = if range.is_none() && ensemble.stats.count() >= 2 {
        req.run
            .windows
            .iter()
            .map(|w| window_figures(&ensemble.stats, &ensemble.times, w, req.run.dt))
            .collect()
    } else {
        Vec::new()
    };
    Ok(McResult {
        static_state,
        limits,
        ensemble,
        windows,
    })
}
