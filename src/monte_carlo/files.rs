//! Files of a Monte Carlo run: `stats.csv`, `paths.csv` (when asked) and `summary.json`.
//!
//! Each file is written to a `.partial` name and renamed into place; the caller writes
//! `summary.json` — the file that says whether the run is complete — last.

use super::{EnsembleResult, McWindow};
use crate::output::files::{LimitsSummary, StaticSummary};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::path::Path;

/// Column names of `stats.csv`: `time_s`, then for each channel its mean, standard deviation and
/// their standard errors.
pub fn stats_columns(channels: &[&str]) -> Vec<String> {
    let mut cols = vec!["time_s".to_string()];
    for ch in channels {
        for suffix in ["mean", "std", "se_mean", "se_std"] {
            cols.push(format!("{ch}_{suffix}"));
        }
    }
    cols
}

/// Writes through `fill` to `path` via `path.partial`, then renames into place.
fn write_atomically(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".partial");
    let tmp = path.with_file_name(name);
    {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        fill(&mut w)?;
        w.flush()?;
    }
    std::fs::rename(&tmp, path)
}

/// Writes one CSV line of numbers (shortest round-trip form, so the text is as reproducible as
/// the values).
fn write_row(w: &mut dyn Write, values: impl Iterator<Item = f64>) -> std::io::Result<()> {
    let mut line = Vec::new();
    crate::output::channels::push_csv_line(&mut line, values);
    w.write_all(&line)
}

/// Writes `stats.csv`: one row per output time.
pub fn write_stats_csv(path: &Path, result: &EnsembleResult) -> std::io::Result<()> {
    write_atomically(path, |w| {
        writeln!(w, "{}", stats_columns(&result.channels).join(","))?;
        let stats = &result.stats;
        for (r, &t) in result.times.iter().enumerate() {
            let cells = (0..stats.channels()).flat_map(|c| {
                let s = stats.cell(r, c);
                [s.mean, s.std, s.se_mean, s.se_std]
            });
            write_row(w, std::iter::once(t).chain(cells))?;
        }
        Ok(())
    })
}

/// Writes `paths.csv` in long form: `sample,time_s,<channels>`, the kept samples one after another.
pub fn write_paths_csv(path: &Path, result: &EnsembleResult) -> std::io::Result<()> {
    write_atomically(path, |w| {
        w.write_all(paths_header(&result.channels).as_bytes())?;
        for (k, p) in result.paths.iter().enumerate() {
            write_path_rows(w, k as u64, &result.times, p)?;
        }
        Ok(())
    })
}

/// Where and why a sample diverged.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct McDivergence {
    /// Sample index (the first diverged one in sample order).
    pub sample: u64,
    /// Time [s].
    pub time_s: f64,
    /// Step.
    pub step: u64,
    /// The non-finite quantity.
    pub quantity: String,
}

/// `summary.json` of a Monte Carlo run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct McSummary {
    /// Case name (file path or built-in name).
    pub case: String,
    /// Case title.
    pub title: String,
    /// Free DOFs.
    pub dofs: usize,
    /// Integrator name.
    pub integrator: String,
    /// Time step [s].
    pub dt: f64,
    /// Simulated time per sample [s].
    pub duration_s: f64,
    /// Interval between output times [s].
    pub output_interval_s: f64,
    /// Steps per sample.
    pub steps_per_sample: u64,
    /// Requested samples N.
    pub samples: u64,
    /// Samples in the statistics (N unless one diverged).
    pub samples_completed: u64,
    /// Noise intensity S₀ [(N·m)²·s].
    pub s0: f64,
    /// Seed of the noise streams.
    pub seed: u64,
    /// Noise generator (stream = sample index).
    pub generator: String,
    /// Worker threads.
    pub threads: usize,
    /// Wall-clock time of the samples [s].
    pub wall_time_s: f64,
    /// `"ok"` or `"diverged"`.
    pub status: String,
    /// Divergence details, when diverged.
    pub divergence: Option<McDivergence>,
    /// Static state shared by the samples.
    #[serde(rename = "static")]
    pub static_state: StaticSummary,
    /// Stability limits of the integrator.
    pub stability: LimitsSummary,
    /// Window figures.
    pub windows: Vec<McWindow>,
    /// The case's set-point changes (drawn on the time figures).
    #[serde(default)]
    pub set_point_changes: Vec<crate::output::files::SetPointChange>,
    /// The control-variate estimators (`mc --control-variate`, docs/model.md §19), when asked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub control_variate: Option<serde_json::Value>,
}

/// The `format` of `partial.json` (2: blocks and file carry SHA-256 checksums).
pub const PARTIAL_FORMAT: &str = "drillsim-mc-partial/2";

/// Feeds written bytes to a SHA-256 hasher (to hash a serialization without holding it).
struct HashWriter(Sha256);

impl Write for HashWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.update(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 (hex) of the canonical bytes of `value`: its compact JSON (fields in declaration
/// order, numbers in shortest round-trip form). Values read back with serde_json's
/// `float_roundtrip` serialize to the same bytes, so any change to a number, a count or a
/// setting changes the digest, while reformatting the file does not.
pub fn canonical_sha256<T: Serialize>(value: &T) -> String {
    let mut w = HashWriter(Sha256::new());
    serde_json::to_writer(&mut w, value).expect("serializing to a hasher cannot fail");
    hex(&w.0.finalize())
}

/// One finished block of [`super::BLOCK`] samples as stored in `partial.json` and in a
/// checkpoint: its absolute index, the accumulator and a SHA-256 of them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckedBlock {
    /// Block index `b` (samples `b·BLOCK …`).
    pub index: u64,
    /// Samples in the block.
    pub count: u64,
    /// Means per (output time, channel), row-major.
    pub mean: Vec<f64>,
    /// Sums of squared deviations per (output time, channel).
    pub m2: Vec<f64>,
    /// SHA-256 (hex) of the little-endian bytes of `index`, `count`, the lengths and the bits of
    /// every mean and sum, in that order.
    pub sha256: String,
}

/// The digest of [`CheckedBlock::sha256`].
fn block_digest(index: u64, count: u64, mean: &[f64], m2: &[f64]) -> String {
    let mut h = Sha256::new();
    h.update(b"drillsim-block/1");
    for v in [index, count, mean.len() as u64, m2.len() as u64] {
        h.update(v.to_le_bytes());
    }
    for v in mean.iter().chain(m2) {
        h.update(v.to_bits().to_le_bytes());
    }
    hex(&h.finalize())
}

impl CheckedBlock {
    /// Block `index` holding `acc`.
    pub fn new(index: u64, acc: &super::Accumulator) -> Self {
        Self {
            index,
            count: acc.count,
            mean: acc.mean.clone(),
            m2: acc.m2.clone(),
            sha256: block_digest(index, acc.count, &acc.mean, &acc.m2),
        }
    }

    /// Checks the block is block `index` of `count` samples over `times.len()` output times ×
    /// `channels`, that every mean and sum is finite and every sum of squares ≥ 0, and that the
    /// numbers match the checksum; returns the accumulator, or what is wrong (naming the block,
    /// and the cell for a broken invariant).
    pub fn verify(
        &self,
        index: u64,
        count: u64,
        times: &[f64],
        channels: &[String],
    ) -> Result<super::Accumulator, String> {
        let first = index * super::BLOCK;
        let name = format!("block {index} (samples {first}..{})", first + count);
        if self.index != index {
            return Err(format!("{name}: found block {} in its place", self.index));
        }
        if self.count != count {
            return Err(format!(
                "{name}: holds {} samples, expected {count}",
                self.count
            ));
        }
        let width = times.len() * channels.len();
        if self.mean.len() != width || self.m2.len() != width {
            return Err(format!(
                "{name}: has {} means and {} sums of squares, expected {width} ({} output times × {} channels)",
                self.mean.len(),
                self.m2.len(),
                times.len(),
                channels.len()
            ));
        }
        let cell = |i: usize| {
            format!(
                "{} at t = {} s",
                channels[i % channels.len()],
                times[i / channels.len()]
            )
        };
        if let Some(i) = self.mean.iter().position(|m| !m.is_finite()) {
            return Err(format!(
                "{name}: the mean of {} is {} (must be finite)",
                cell(i),
                self.mean[i]
            ));
        }
        if let Some(i) = self.m2.iter().position(|s| !(s.is_finite() && *s >= 0.0)) {
            return Err(format!(
                "{name}: the sum of squared deviations of {} is {} (must be finite and ≥ 0)",
                cell(i),
                self.m2[i]
            ));
        }
        if block_digest(self.index, self.count, &self.mean, &self.m2) != self.sha256 {
            return Err(format!(
                "{name}: its numbers do not match its checksum (the file was edited or damaged)"
            ));
        }
        Ok(super::Accumulator {
            count: self.count,
            mean: self.mean.clone(),
            m2: self.m2.clone(),
        })
    }
}

/// `partial.json` of one part of a split Monte Carlo run (`drillsim mc --part K/P`): what
/// `drillsim mc-merge` needs to check that parts belong to one ensemble and to rebuild its
/// statistics bit for bit. Numbers are written in shortest round-trip form and read back exactly
/// (serde_json's `float_roundtrip`). Each block carries its checksum and the file one of its
/// whole content ([`McPartial::checksum`]).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct McPartial {
    /// [`PARTIAL_FORMAT`].
    pub format: String,
    /// The case's full TOML text.
    pub case_text: String,
    /// The run's summary (status `"partial"`, no window figures).
    pub summary: McSummary,
    /// The requested windows `[t0, t1]` [s].
    pub windows: Vec<[f64; 2]>,
    /// Samples per block ([`super::BLOCK`]).
    pub block_size: u64,
    /// This part, 1-based.
    pub part: u64,
    /// Parts the run was split into.
    pub parts: u64,
    /// First sample of the part.
    pub sample_start: u64,
    /// One past the last sample of the part.
    pub sample_end: u64,
    /// Output times [s].
    pub times: Vec<f64>,
    /// Channel names.
    pub channels: Vec<String>,
    /// The part's blocks in block order: count, means and sums of squared deviations per
    /// (output time, channel), row-major, each with its checksum.
    pub blocks: Vec<CheckedBlock>,
    /// [`canonical_sha256`] of this value with `checksum` empty.
    pub checksum: String,
}

impl McPartial {
    /// The checksum of the content (everything but `checksum`).
    pub fn content_sha256(&self) -> String {
        // Hash a view with an empty checksum, without cloning the blocks.
        #[derive(Serialize)]
        struct View<'a> {
            format: &'a str,
            case_text: &'a str,
            summary: &'a McSummary,
            windows: &'a [[f64; 2]],
            block_size: u64,
            part: u64,
            parts: u64,
            sample_start: u64,
            sample_end: u64,
            times: &'a [f64],
            channels: &'a [String],
            blocks: &'a [CheckedBlock],
            checksum: &'a str,
        }
        canonical_sha256(&View {
            format: &self.format,
            case_text: &self.case_text,
            summary: &self.summary,
            windows: &self.windows,
            block_size: self.block_size,
            part: self.part,
            parts: self.parts,
            sample_start: self.sample_start,
            sample_end: self.sample_end,
            times: &self.times,
            channels: &self.channels,
            blocks: &self.blocks,
            checksum: "",
        })
    }

    /// Sets [`Self::checksum`].
    pub fn seal(&mut self) {
        self.checksum = self.content_sha256();
    }
}

/// Writes `partial.json` (compact), sealing it first.
pub fn write_partial_json(path: &Path, partial: &mut McPartial) -> std::io::Result<()> {
    partial.seal();
    write_atomically(path, |w| {
        serde_json::to_writer(&mut *w, &*partial).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

/// Reads `partial.json` and checks its format, every block (index, count, finite means, sums of
/// squares finite and ≥ 0, checksum) and the file's checksum; the message names the file and
/// the block.
pub fn read_partial_json(path: &Path) -> Result<McPartial, String> {
    let file =
        std::fs::File::open(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let partial: McPartial =
        serde_json::from_reader(std::io::BufReader::new(file)).map_err(|e| {
            format!(
                "{}: not a Monte Carlo part file of this drillsim: {e}",
                path.display()
            )
        })?;
    if partial.format != PARTIAL_FORMAT {
        return Err(format!(
            "{}: format {:?}, expected {PARTIAL_FORMAT:?} (run the part again with this drillsim)",
            path.display(),
            partial.format
        ));
    }
    let b = super::BLOCK;
    if partial.block_size != b || !partial.sample_start.is_multiple_of(b) {
        return Err(format!(
            "{}: blocks of {} samples from sample {}; this drillsim uses whole blocks of {b}",
            path.display(),
            partial.block_size,
            partial.sample_start
        ));
    }
    let expected = partial
        .sample_end
        .saturating_sub(partial.sample_start)
        .div_ceil(b);
    if partial.blocks.len() as u64 != expected {
        return Err(format!(
            "{}: samples {}..{} need {expected} blocks, the file has {}",
            path.display(),
            partial.sample_start,
            partial.sample_end,
            partial.blocks.len()
        ));
    }
    for (i, blk) in partial.blocks.iter().enumerate() {
        let index = partial.sample_start / b + i as u64;
        let count = b.min(partial.sample_end - index * b);
        blk.verify(index, count, &partial.times, &partial.channels)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    if partial.content_sha256() != partial.checksum {
        return Err(format!(
            "{}: its settings, times or block list do not match the file's checksum (the file \
             was edited or damaged)",
            path.display()
        ));
    }
    Ok(partial)
}

/// The `format` of a checkpoint's `run.json`.
pub const CHECKPOINT_FORMAT: &str = "drillsim-mc-checkpoint/1";

/// What a checkpoint belongs to: everything that decides the statistics and the kept paths. A
/// run is resumed only with the same identity (threads and windows may differ: they do not
/// change `stats.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct McIdentity {
    /// drillsim's version.
    pub version: String,
    /// The case's full TOML text.
    pub case_text: String,
    /// Samples N.
    pub samples: u64,
    /// First sample of the run (0, or a part's start).
    pub sample_start: u64,
    /// One past its last sample.
    pub sample_end: u64,
    /// Noise intensity S₀.
    pub s0: f64,
    /// Seed.
    pub seed: u64,
    /// Integrator name.
    pub integrator: String,
    /// Time step [s].
    pub dt: f64,
    /// Steps per sample.
    pub n_steps: u64,
    /// Steps between output times.
    pub output_every: u64,
    /// Kept paths.
    pub keep_paths: u64,
    /// Samples per block.
    pub block_size: u64,
    /// Channels.
    pub channels: Vec<String>,
}

impl McIdentity {
    /// The first setting in which `other` differs (floats compared bit for bit).
    pub fn difference(&self, other: &McIdentity) -> Option<&'static str> {
        [
            (self.version != other.version, "drillsim version"),
            (self.case_text != other.case_text, "case file's text"),
            (self.samples != other.samples, "sample count (--samples)"),
            (
                (self.sample_start, self.sample_end) != (other.sample_start, other.sample_end),
                "part (--part)",
            ),
            (
                self.s0.to_bits() != other.s0.to_bits(),
                "noise intensity (--s0)",
            ),
            (self.seed != other.seed, "seed (--seed)"),
            (
                self.integrator != other.integrator,
                "integrator (--integrator)",
            ),
            (self.dt.to_bits() != other.dt.to_bits(), "time step (--dt)"),
            (self.n_steps != other.n_steps, "duration (--duration)"),
            (self.output_every != other.output_every, "output interval"),
            (
                self.keep_paths != other.keep_paths,
                "kept paths (--keep-paths)",
            ),
            (self.block_size != other.block_size, "block size"),
            (self.channels != other.channels, "channels"),
        ]
        .into_iter()
        .find_map(|(d, what)| d.then_some(what))
    }
}

/// `checkpoint/run.json` of an interrupted Monte Carlo run: what it was.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointRun {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// The run.
    pub identity: McIdentity,
    /// Output times [s].
    pub times: Vec<f64>,
    /// [`canonical_sha256`] of this value with `checksum` empty.
    pub checksum: String,
}

/// `checkpoint/block-NNNNNNNNNN.json`: one finished block, with the state of the files that grow
/// with it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointBlock {
    /// The block.
    pub block: CheckedBlock,
    /// Bytes of the streamed `paths.csv` once this block's kept paths were written.
    pub paths_bytes: u64,
    /// Wall-clock time of the run up to this block, all sessions [s].
    pub wall_time_s: f64,
    /// [`canonical_sha256`] of this value with `checksum` empty.
    pub checksum: String,
}

/// The checkpoint folder of a Monte Carlo run built in `staging`.
pub fn checkpoint_dir(staging: &Path) -> std::path::PathBuf {
    staging.join("checkpoint")
}

fn block_file(dir: &Path, index: u64) -> std::path::PathBuf {
    dir.join(format!("block-{index:010}.json"))
}

/// Writes `value` to `path` durably: a temporary file, synced, renamed into place.
fn write_durably<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        serde_json::to_writer(&mut w, value).map_err(std::io::Error::other)?;
        w.write_all(b"\n")?;
        w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

/// Starts a checkpoint in `dir` (created) for `identity` and `times`.
pub fn write_checkpoint_run(
    dir: &Path,
    identity: &McIdentity,
    times: &[f64],
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut run = CheckpointRun {
        format: CHECKPOINT_FORMAT.to_string(),
        identity: identity.clone(),
        times: times.to_vec(),
        checksum: String::new(),
    };
    run.checksum = canonical_sha256(&run);
    write_durably(&dir.join("run.json"), &run)
}

/// Most bytes a checkpoint of `blocks` blocks over `rows` output times takes on disk: `run.json`
/// with the times and the case (`case_bytes` of TOML, at most six characters each once escaped
/// in JSON), and per block the mean and the sum of squared deviations of every (output time,
/// channel), each number at most 24 characters and a comma in JSON, with a kilobyte of identity
/// and digests per file (a test writes the longest numbers and checks the bound).
pub fn checkpoint_bytes_bound(blocks: u64, rows: usize, case_bytes: usize) -> f64 {
    const PER_NUMBER: f64 = 25.0;
    const PER_FILE: f64 = 1024.0;
    let cells = (rows * super::MC_CHANNELS.len()) as f64;
    let run = rows as f64 * PER_NUMBER + 6.0 * case_bytes as f64 + PER_FILE;
    run + blocks as f64 * (2.0 * cells * PER_NUMBER + PER_FILE)
}

/// Writes block `index` of a checkpoint.
pub fn write_checkpoint_block(
    dir: &Path,
    index: u64,
    acc: &super::Accumulator,
    paths_bytes: u64,
    wall_time_s: f64,
) -> std::io::Result<()> {
    let mut b = CheckpointBlock {
        block: CheckedBlock::new(index, acc),
        paths_bytes,
        wall_time_s,
        checksum: String::new(),
    };
    b.checksum = canonical_sha256(&b);
    write_durably(&block_file(dir, index), &b)
}

/// The readable part of a checkpoint.
#[derive(Debug, Clone)]
pub struct LoadedCheckpoint {
    /// What the run was.
    pub identity: McIdentity,
    /// The finished blocks from the run's first, in order (each full), verified.
    pub blocks: Vec<super::Accumulator>,
    /// Bytes of `paths.csv` that belong to those blocks.
    pub paths_bytes: u64,
    /// Wall-clock time spent on them [s].
    pub wall_time_s: f64,
    /// Blocks after the first missing or damaged one, removed (normally 0).
    pub discarded: usize,
}

/// Whether `dir` holds a checkpoint.
pub fn has_checkpoint(dir: &Path) -> bool {
    dir.join("run.json").is_file()
}

/// Reads the checkpoint in `dir`: `run.json` (format and checksum), then the blocks from the
/// run's first while each is present, whole (checksum, counts, invariants) and full. A damaged
/// or missing block ends the list; the blocks after it are removed, to be run again.
pub fn read_checkpoint(dir: &Path) -> Result<LoadedCheckpoint, String> {
    let path = dir.join("run.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mut run: CheckpointRun = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a checkpoint of this drillsim: {e}", path.display()))?;
    if run.format != CHECKPOINT_FORMAT {
        return Err(format!(
            "{}: format {:?}, expected {CHECKPOINT_FORMAT:?}",
            path.display(),
            run.format
        ));
    }
    let stored = std::mem::take(&mut run.checksum);
    if canonical_sha256(&run) != stored {
        return Err(format!(
            "{}: does not match its checksum (edited or damaged)",
            path.display()
        ));
    }
    let id = &run.identity;
    let b = super::BLOCK;
    let channels = &id.channels;
    let mut blocks = Vec::new();
    let (mut paths_bytes, mut wall_time_s) = (0, 0.0);
    let mut index = id.sample_start / b;
    while index * b < id.sample_end {
        let count = b.min(id.sample_end - index * b);
        let Ok(text) = std::fs::read_to_string(block_file(dir, index)) else {
            break;
        };
        let Ok(mut cb) = serde_json::from_str::<CheckpointBlock>(&text) else {
            break;
        };
        let stored = std::mem::take(&mut cb.checksum);
        if count != b || canonical_sha256(&cb) != stored {
            break;
        }
        let Ok(acc) = cb.block.verify(index, count, &run.times, channels) else {
            break;
        };
        blocks.push(acc);
        paths_bytes = cb.paths_bytes;
        wall_time_s = cb.wall_time_s;
        index += 1;
    }
    let mut discarded = 0;
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let keep = name == "run.json"
                || name
                    .strip_prefix("block-")
                    .and_then(|n| n.strip_suffix(".json"))
                    .and_then(|n| n.parse::<u64>().ok())
                    .is_some_and(|i| i < index);
            if !keep {
                discarded += usize::from(name.starts_with("block-") && name.ends_with(".json"));
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    Ok(LoadedCheckpoint {
        identity: run.identity,
        blocks,
        paths_bytes,
        wall_time_s,
        discarded,
    })
}

/// The header line of `paths.csv`.
pub fn paths_header(channels: &[&str]) -> String {
    format!("sample,time_s,{}\n", channels.join(","))
}

/// Writes sample `sample`'s path as `paths.csv` lines (as [`write_paths_csv`] does).
pub fn write_path_rows(
    w: &mut dyn Write,
    sample: u64,
    times: &[f64],
    path: &[f64],
) -> std::io::Result<()> {
    let width = path.len() / times.len().max(1);
    for (r, &t) in times.iter().enumerate() {
        write!(w, "{sample},")?;
        let row = &path[r * width..(r + 1) * width];
        write_row(w, std::iter::once(t).chain(row.iter().copied()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checkpoint_bound_holds_for_the_longest_numbers() {
        // A checkpoint written by the real writers with numbers of the most characters JSON
        // needs (a sign, seventeen digits, a three-digit negative exponent) and a case text of
        // quotes, backslashes and control characters: its files must fit the bound, and the
        // bound must not be loose by more than a fifth.
        let dir = tempfile::tempdir().unwrap();
        let rows = 57;
        let cells = rows * crate::monte_carlo::MC_CHANNELS.len();
        let long = -1.2345678901234567e-300;
        let case_text = "\"\\\u{1}\n".repeat(50);
        let identity = McIdentity {
            version: "0.1.0".into(),
            case_text: case_text.clone(),
            samples: 1_000_000,
            sample_start: 999_000,
            sample_end: 1_000_000,
            s0: long,
            seed: u64::MAX,
            integrator: "central".into(),
            dt: long,
            n_steps: u64::MAX,
            output_every: u64::MAX,
            keep_paths: u64::MAX,
            block_size: 16,
            channels: crate::monte_carlo::MC_CHANNELS
                .iter()
                .map(|c| c.to_string())
                .collect(),
        };
        let times = vec![long; rows];
        write_checkpoint_run(dir.path(), &identity, &times).unwrap();
        let blocks = 3;
        for b in 0..blocks {
            let acc = crate::monte_carlo::stats::Accumulator {
                count: 16,
                mean: vec![long; cells],
                m2: vec![long; cells],
            };
            write_checkpoint_block(dir.path(), u64::MAX - b, &acc, u64::MAX, long).unwrap();
        }
        let written: u64 = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().metadata().unwrap().len())
            .sum();
        let bound = checkpoint_bytes_bound(blocks, rows, case_text.len());
        assert!(written as f64 <= bound, "{written} bytes > bound {bound}");
        assert!(
            written as f64 >= 0.8 * bound - 6.0 * case_text.len() as f64,
            "{written} vs {bound}"
        );
    }
}
