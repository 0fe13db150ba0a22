//! `drillsim mc-merge`: merge the parts of a split Monte Carlo run (`drillsim mc --part K/P`) into
//! the `stats.csv` and `summary.json` a single run would write, bit for bit.

use super::{CliError, input_error};
use clap::Args;
use drillsim::monte_carlo::files::{McPartial, read_partial_json, write_stats_csv};
use drillsim::monte_carlo::{
    Accumulator, BLOCK, EnsembleResult, EnsembleStats, EnsembleStatus, MC_CHANNELS, window_figures,
};
use drillsim::output::Window;
use drillsim::output::files::write_json;
use std::path::PathBuf;

/// Arguments of `drillsim mc-merge`.
#[derive(Debug, Args)]
pub struct McMergeArgs {
    /// Output folders of the parts (each holding `partial.json`), in any order.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Output folder for the merged `stats.csv` and `summary.json` (created if needed).
    #[arg(long)]
    pub out: PathBuf,
}

/// The first setting in which `b` differs from `a` (they must describe one ensemble).
fn mismatch(a: &McPartial, b: &McPartial) -> Option<&'static str> {
    let (x, y) = (&a.summary, &b.summary);
    [
        (a.case_text != b.case_text, "case text"),
        (x.integrator != y.integrator, "integrator"),
        (x.dt.to_bits() != y.dt.to_bits(), "time step"),
        (x.duration_s.to_bits() != y.duration_s.to_bits(), "duration"),
        (x.steps_per_sample != y.steps_per_sample, "steps per sample"),
        (x.samples != y.samples, "sample count N"),
        (x.s0.to_bits() != y.s0.to_bits(), "noise intensity S₀"),
        (x.seed != y.seed, "seed"),
        (a.times != b.times, "output times"),
        (a.windows != b.windows, "windows"),
        (a.channels != b.channels, "channels"),
        (a.block_size != b.block_size, "block size"),
    ]
    .into_iter()
    .find_map(|(differs, what)| differs.then_some(what))
}

/// Runs `drillsim mc-merge`.
pub fn run(args: McMergeArgs) -> Result<(), CliError> {
    let mut parts = Vec::with_capacity(args.parts.len());
    for dir in &args.parts {
        let p = read_partial_json(&dir.join("partial.json")).map_err(input_error)?;
        parts.push((dir.clone(), p));
    }
    parts.sort_by_key(|(_, p)| p.sample_start);
    let (dir0, first) = &parts[0];
    if first.block_size != BLOCK || first.channels != MC_CHANNELS {
        return Err(input_error(format!(
            "{}: written with blocks of {} samples and channels {:?}; this drillsim uses {BLOCK} and {:?}",
            dir0.display(),
            first.block_size,
            first.channels,
            MC_CHANNELS
        )));
    }
    for (dir, p) in &parts[1..] {
        if let Some(what) = mismatch(first, p) {
            return Err(input_error(format!(
                "{} and {} are parts of different ensembles: the {what} differs",
                dir0.display(),
                dir.display()
            )));
        }
    }
    let n = first.summary.samples;
    // Each part's blocks were checked on reading (checksums, counts, finite means, sums of
    // squares ≥ 0); here only how the parts fit together.
    for (dir, p) in &parts {
        if p.sample_end > n || p.sample_start >= p.sample_end {
            return Err(input_error(format!(
                "{}: inconsistent part (samples {}..{} of {n}, {} blocks)",
                dir.display(),
                p.sample_start,
                p.sample_end,
                p.blocks.len()
            )));
        }
    }
    let mut next = 0u64;
    for (dir, p) in &parts {
        if p.sample_start != next {
            let what = if p.sample_start < next {
                "covered twice"
            } else {
                "missing"
            };
            return Err(input_error(format!(
                "samples {}..{} are {what}: {} starts at sample {} (parts must cover samples 0..{n} \
                 exactly once)",
                next.min(p.sample_start),
                next.max(p.sample_start),
                dir.display(),
                p.sample_start
            )));
        }
        next = p.sample_end;
    }
    if next != n {
        return Err(input_error(format!(
            "samples {next}..{n} are missing: no part covers them"
        )));
    }

    let blocks: Vec<Accumulator> = parts
        .iter()
        .flat_map(|(_, p)| {
            p.blocks.iter().map(|b| Accumulator {
                count: b.count,
                mean: b.mean.clone(),
                m2: b.m2.clone(),
            })
        })
        .collect();
    let stats = EnsembleStats::from_blocks(first.times.len(), first.channels.len(), &blocks);
    let result = EnsembleResult {
        times: first.times.clone(),
        channels: MC_CHANNELS.to_vec(),
        stats,
        paths: Vec::new(),
        wall_time_s: parts.iter().map(|(_, p)| p.summary.wall_time_s).sum(),
        status: EnsembleStatus::Ok,
    };
    let dt = first.summary.dt;
    let windows: Vec<_> = first
        .windows
        .iter()
        .map(|&[t0, t1]| window_figures(&result.stats, &result.times, &Window { t0, t1 }, dt))
        .collect();
    let mut summary = first.summary.clone();
    summary.samples_completed = result.stats.count();
    summary.threads = parts.iter().map(|(_, p)| p.summary.threads).sum();
    summary.wall_time_s = result.wall_time_s;
    summary.status = "ok".to_string();
    summary.windows = windows;

    let same = |p: &PathBuf| matches!((std::fs::canonicalize(p), std::fs::canonicalize(&args.out)), (Ok(a), Ok(b)) if a == b);
    if let Some((p, _)) = parts.iter().find(|(p, _)| same(p)) {
        return Err(input_error(format!(
            "--out {}: is the part folder {}; the merged output replaces --out as a whole, so \
             give another folder",
            args.out.display(),
            p.display()
        )));
    }
    let dir = super::durable::prepare_output(&args.out, false)?;
    let io_err = |e: std::io::Error| {
        CliError::Failure(miette::miette!(
            "cannot write output in {}: {e}; the previous contents of {} are untouched",
            dir.staging().display(),
            args.out.display()
        ))
    };
    let written = write_stats_csv(&dir.staging().join("stats.csv"), &result)
        .and_then(|()| write_json(&dir.staging().join("summary.json"), &summary));
    if let Err(e) = written {
        let err = io_err(e);
        dir.discard();
        return Err(err);
    }
    dir.commit().map_err(|e| {
        CliError::Failure(miette::miette!(
            "cannot move the merged output into {}: {e}",
            args.out.display()
        ))
    })?;
    println!(
        "merged {} parts: {n} samples ({} blocks of {BLOCK}) in {:.2} s wall time on {} threads; \
         outputs in {}",
        parts.len(),
        blocks.len(),
        summary.wall_time_s,
        summary.threads,
        args.out.display()
    );
    super::mc::print_windows(&summary.windows, Default::default());
    Ok(())
}
