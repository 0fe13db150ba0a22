//! Files of an uncertain-parameter run (docs/model.md §20): `samples.csv` (one row per run: the
//! drawn values and every window metric of §13), `summary.json` ([`UqSummary`]), and the part
//! files of a split run ([`UqPart`]), which merge into files bit-identical to a single run's.

use super::sobol::{SaltelliOutputs, SobolIndices, sobol_indices};
use super::stats::{Proportion, Spread};
use super::{UqPlan, UqRun};
use crate::case::uncertain::Uncertain;
use crate::output::WindowMetrics;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// What a set of runs is of: everything the summary depends on besides the runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UqContext {
    /// The case's title.
    pub title: String,
    /// SHA-256 of the case text.
    pub case_sha256: String,
    /// The plan.
    pub plan: UqPlan,
    /// The uncertain entries.
    pub inputs: Vec<Uncertain>,
    /// Noise intensity S₀ [(N·m)²·s].
    pub s0: f64,
    /// Integrator.
    pub integrator: String,
    /// Time step [s].
    pub dt_s: f64,
    /// Simulated time per run [s].
    pub duration_s: f64,
    /// Metrics window `[t0, t1]` [s].
    pub window_s: [f64; 2],
}

/// The outputs summarised, with how each is read from a run's metrics.
pub const OUTPUTS: [&str; 7] = [
    "ssi",
    "mean_bit_speed_rad_s",
    "mean_wob_n",
    "mean_tob_nm",
    "max_lateral_m",
    "bit_bounce_fraction",
    "stick_slip",
];

/// Output `name` of [`OUTPUTS`] from a run's metrics (`None` where undefined).
pub fn output_value(m: &WindowMetrics, name: &str) -> Option<f64> {
    match name {
        "ssi" => m.ssi,
        "mean_bit_speed_rad_s" => Some(m.bit_speed.mean),
        "mean_wob_n" => Some(m.wob.mean),
        "mean_tob_nm" => Some(m.tob.mean),
        "max_lateral_m" => Some(m.max_lateral_m),
        "bit_bounce_fraction" => Some(m.bit_bounce_fraction),
        "stick_slip" => Some(f64::from(u8::from(m.stick_slip))),
        _ => None,
    }
}

/// Sobol indices of one output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SobolOutput {
    /// Output name ([`OUTPUTS`]).
    pub output: String,
    /// Indices of each input (in the entries' order).
    #[serde(flatten)]
    pub indices: SobolIndices,
}

/// One uncertain input as summarised.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputSummary {
    /// The entry.
    #[serde(flatten)]
    pub entry: Uncertain,
    /// Spread of the drawn values.
    pub drawn: Spread,
}

/// `summary.json` of `drillsim uq`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UqSummary {
    /// Format tag.
    pub format: String,
    /// What the runs are of.
    pub context: UqContext,
    /// Runs made.
    pub runs: u64,
    /// Runs that diverged (no metrics; left out of every statistic).
    pub runs_diverged: u64,
    /// Runs the statistics are over: all samples, or the `A` and `B` rows of the Saltelli design.
    pub statistics_over: String,
    /// The uncertain inputs with the spread of their draws.
    pub inputs: Vec<InputSummary>,
    /// Probability of stick-slip (docs/model.md §13 flag) with its Wilson 95 % interval.
    pub p_stick_slip: Proportion,
    /// Probability of bit bounce (some of the window with WOB = 0).
    pub p_bit_bounce: Proportion,
    /// Mean, σ and 5/50/95 % quantiles of each output of [`OUTPUTS`].
    pub outputs: Vec<(String, Spread)>,
    /// The input most influential on the SSI: largest total Sobol index, else largest squared
    /// rank-free (Pearson) correlation with the SSI.
    pub most_influential_on_ssi: Option<String>,
    /// Sobol indices of each output (Saltelli design only).
    pub sobol: Option<Vec<SobolOutput>>,
}

/// Format tag of [`UqSummary`].
pub const SUMMARY_FORMAT: &str = "drillsim-uq-summary-1";

/// The summary of the runs `runs` (all of them, in run order) of `context`.
pub fn summarize(context: &UqContext, runs: &[UqRun]) -> UqSummary {
    let plan = &context.plan;
    let iid: Vec<&UqRun> = runs
        .iter()
        .filter(|r| !plan.sobol || r.design == "A" || r.design == "B")
        .collect();
    let ok: Vec<&WindowMetrics> = iid.iter().filter_map(|r| r.metrics.as_ref()).collect();
    let inputs = context
        .inputs
        .iter()
        .enumerate()
        .map(|(i, e)| InputSummary {
            entry: e.clone(),
            drawn: Spread::of(iid.iter().map(|r| r.inputs[i])),
        })
        .collect();
    let outputs = OUTPUTS
        .iter()
        .map(|&name| {
            (
                name.to_string(),
                Spread::of(ok.iter().filter_map(|m| output_value(m, name))),
            )
        })
        .collect();
    let sobol = plan.sobol.then(|| {
        OUTPUTS
            .iter()
            .enumerate()
            .map(|(k, &name)| SobolOutput {
                output: name.to_string(),
                indices: sobol_indices(
                    &saltelli_outputs(plan, runs, name),
                    super::sobol::BOOTSTRAP_RESAMPLES,
                    plan.seed,
                    k as u64,
                ),
            })
            .collect::<Vec<_>>()
    });
    let names: Vec<String> = context.inputs.iter().map(|u| u.path.clone()).collect();
    let most = match &sobol {
        Some(s) => s
            .iter()
            .find(|o| o.output == "ssi")
            .and_then(|o| argmax(o.indices.total.iter().map(|e| e.value))),
        None => argmax((0..names.len()).map(|i| {
            let pairs: Vec<(f64, f64)> = iid
                .iter()
                .filter_map(|r| Some((r.inputs[i], r.metrics.as_ref()?.ssi?)))
                .collect();
            correlation(&pairs).map(|c| c * c)
        })),
    }
    .map(|i| names[i].clone());
    UqSummary {
        format: SUMMARY_FORMAT.into(),
        context: context.clone(),
        runs: runs.len() as u64,
        runs_diverged: runs.iter().filter(|r| r.metrics.is_none()).count() as u64,
        statistics_over: if plan.sobol {
            "the A and B rows of the Saltelli design (2N independent samples)".into()
        } else {
            "every sample".into()
        },
        inputs,
        p_stick_slip: Proportion::of(ok.iter().map(|m| m.stick_slip)),
        p_bit_bounce: Proportion::of(ok.iter().map(|m| m.bit_bounce_fraction > 0.0)),
        outputs,
        most_influential_on_ssi: most,
        sobol,
    }
}

fn argmax(values: impl Iterator<Item = Option<f64>>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values.enumerate() {
        if let Some(v) = v.filter(|v| v.is_finite())
            && best.is_none_or(|(_, b)| v > b)
        {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

/// Pearson correlation of pairs (`None` when either side does not vary).
pub fn correlation(pairs: &[(f64, f64)]) -> Option<f64> {
    let n = pairs.len() as f64;
    if pairs.len() < 2 {
        return None;
    }
    let (mx, my) = pairs
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// The Saltelli outputs of `name`: the rows whose `d + 2` runs all give it.
pub fn saltelli_outputs(plan: &UqPlan, runs: &[UqRun], name: &str) -> SaltelliOutputs {
    let per = plan.runs_per_row() as usize;
    let d = plan.inputs;
    let mut out = SaltelliOutputs {
        fa: Vec::new(),
        fb: Vec::new(),
        fab: vec![Vec::new(); d],
    };
    for row in runs.chunks(per) {
        if row.len() < per {
            break;
        }
        let vals: Option<Vec<f64>> = row
            .iter()
            .map(|r| r.metrics.as_ref().and_then(|m| output_value(m, name)))
            .collect();
        if let Some(v) = vals {
            out.fa.push(v[0]);
            out.fb.push(v[1]);
            for i in 0..d {
                out.fab[i].push(v[2 + i]);
            }
        }
    }
    out
}

/// Columns of `samples.csv` after the inputs.
pub const METRIC_COLUMNS: [&str; 19] = [
    "status",
    "bit_speed_min_rad_s",
    "bit_speed_max_rad_s",
    "bit_speed_mean_rad_s",
    "ssi",
    "stick_slip",
    "period_s",
    "cycles",
    "wob_min_n",
    "wob_max_n",
    "wob_mean_n",
    "tob_min_nm",
    "tob_max_nm",
    "tob_mean_nm",
    "bit_bounce_fraction",
    "bit_bounce",
    "max_lateral_m",
    "steps",
    "diverged_at_s",
];

fn num(v: f64) -> String {
    format!("{v:?}")
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

/// The text of `samples.csv`: `run,row,design,<input paths>,` then [`METRIC_COLUMNS`]; numbers
/// in the shortest form that reads back to the same double, empty cells where undefined.
pub fn samples_csv(context: &UqContext, runs: &[UqRun]) -> String {
    let mut s = String::from("run,row,design");
    for u in &context.inputs {
        s.push(',');
        s.push_str(&u.path);
    }
    for c in METRIC_COLUMNS {
        s.push(',');
        s.push_str(c);
    }
    s.push('\n');
    for r in runs {
        let _ = write!(s, "{},{},{}", r.index, r.row, r.design);
        for v in &r.inputs {
            let _ = write!(s, ",{}", num(*v));
        }
        match &r.metrics {
            Some(m) => {
                let cells = [
                    "ok".to_string(),
                    num(m.bit_speed.min),
                    num(m.bit_speed.max),
                    num(m.bit_speed.mean),
                    opt(m.ssi),
                    u8::from(m.stick_slip).to_string(),
                    opt(m.period_s),
                    opt(m.cycles),
                    num(m.wob.min),
                    num(m.wob.max),
                    num(m.wob.mean),
                    num(m.tob.min),
                    num(m.tob.max),
                    num(m.tob.mean),
                    num(m.bit_bounce_fraction),
                    u8::from(m.bit_bounce_fraction > 0.0).to_string(),
                    num(m.max_lateral_m),
                    m.steps.to_string(),
                    String::new(),
                ];
                for c in cells {
                    s.push(',');
                    s.push_str(&c);
                }
            }
            None => {
                s.push_str(",diverged");
                for _ in 1..METRIC_COLUMNS.len() - 1 {
                    s.push(',');
                }
                let _ = write!(s, ",{}", opt(r.diverged_at_s));
            }
        }
        s.push('\n');
    }
    s
}

/// Writes `samples.csv` and `summary.json` of `runs` into `dir`; returns the summary.
pub fn write_outputs(
    dir: &Path,
    context: &UqContext,
    runs: &[UqRun],
) -> std::io::Result<UqSummary> {
    std::fs::write(dir.join("samples.csv"), samples_csv(context, runs))?;
    let summary = summarize(context, runs);
    crate::output::files::write_json(&dir.join("summary.json"), &summary)?;
    Ok(summary)
}

/// The part file of `drillsim uq --part K/P` (`uq-part.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UqPart {
    /// Format tag.
    pub format: String,
    /// What the runs are of (equal in every part of one run).
    pub context: UqContext,
    /// Part `K` (1-based).
    pub part: u64,
    /// Parts `P`.
    pub parts: u64,
    /// First row.
    pub row_start: u64,
    /// One past the last row.
    pub row_end: u64,
    /// The runs of the rows, in run order.
    pub runs: Vec<UqRun>,
}

/// Format tag of [`UqPart`].
pub const PART_FORMAT: &str = "drillsim-uq-part-1";

/// Name of the part file in a part's output folder.
pub const PART_FILE: &str = "uq-part.json";

/// Merges parts (any order) into the runs of the whole plan: the parts must be of one context,
/// one part count, each part once, covering every row.
pub fn merge_parts(mut parts: Vec<UqPart>) -> Result<(UqContext, Vec<UqRun>), String> {
    let Some(first) = parts.first().cloned() else {
        return Err("no part given".into());
    };
    for p in &parts {
        if p.format != PART_FORMAT {
            return Err(format!(
                "part {}/{}: format `{}` is not {PART_FORMAT}",
                p.part, p.parts, p.format
            ));
        }
        if p.context != first.context {
            return Err(format!(
                "part {}/{} is of another run than part {}/{} (case, seed, samples, design, \
                 step, duration, window or inputs differ)",
                p.part, p.parts, first.part, first.parts
            ));
        }
        if p.parts != first.parts {
            return Err(format!(
                "part {}/{} and part {}/{} split the run differently",
                p.part, p.parts, first.part, first.parts
            ));
        }
    }
    parts.sort_by_key(|p| p.part);
    for w in parts.windows(2) {
        if w[0].part == w[1].part {
            return Err(format!("part {}/{} is given twice", w[0].part, w[0].parts));
        }
    }
    let have: Vec<u64> = parts.iter().map(|p| p.part).collect();
    let missing: Vec<String> = (1..=first.parts)
        .filter(|k| !have.contains(k))
        .map(|k| format!("{k}/{}", first.parts))
        .collect();
    if !missing.is_empty() {
        return Err(format!("missing part(s) {}", missing.join(", ")));
    }
    let mut expected = 0;
    let mut runs = Vec::new();
    for p in parts {
        if p.row_start != expected {
            return Err(format!(
                "part {}/{} starts at row {} instead of {expected}",
                p.part, p.parts, p.row_start
            ));
        }
        let n = (p.row_end - p.row_start) * p.context.plan.runs_per_row();
        if p.runs.len() as u64 != n {
            return Err(format!(
                "part {}/{} holds {} runs instead of {n} (an interrupted part?)",
                p.part,
                p.parts,
                p.runs.len()
            ));
        }
        expected = p.row_end;
        runs.extend(p.runs);
    }
    if expected != first.context.plan.samples {
        return Err(format!(
            "the parts cover rows 0..{expected} of {}",
            first.context.plan.samples
        ));
    }
    Ok((first.context, runs))
}
