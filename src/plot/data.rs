//! Reading a finished output folder: `summary.json` with `timeseries.csv` (a deterministic run) or
//! `stats.csv` and `paths.csv` (a Monte Carlo run).

use super::PlotError;
use crate::monte_carlo::files::McSummary;
use crate::output::files::RunSummary;
use std::path::{Path, PathBuf};

/// A CSV file of numbers, stored column by column.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    /// Where it was read from (for messages).
    pub path: PathBuf,
    /// Column names.
    pub columns: Vec<String>,
    /// Values, one vector per column.
    pub values: Vec<Vec<f64>>,
}

impl Table {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.values.first().map_or(0, Vec::len)
    }

    /// A column by name, or an error naming the file and the column.
    pub fn col(&self, name: &str) -> Result<&[f64], PlotError> {
        self.columns
            .iter()
            .position(|c| c == name)
            .map(|j| self.values[j].as_slice())
            .ok_or_else(|| PlotError::MissingColumn {
                path: self.path.clone(),
                column: name.to_string(),
            })
    }

    /// Whether the table has a column `name`.
    pub fn has(&self, name: &str) -> bool {
        self.columns.iter().any(|c| c == name)
    }
}

fn parse_field(path: &Path, line: usize, s: &str) -> Result<f64, PlotError> {
    s.trim().parse::<f64>().map_err(|_| PlotError::Parse {
        path: path.to_path_buf(),
        message: format!("line {line}: `{s}` is not a number"),
    })
}

/// Reads a CSV file of numbers with a header row.
pub fn read_table(path: &Path) -> Result<Table, PlotError> {
    let file = std::fs::File::open(path).map_err(|e| PlotError::io(path, e))?;
    let mut reader = csv::Reader::from_reader(std::io::BufReader::new(file));
    let columns: Vec<String> = reader
        .headers()
        .map_err(|e| PlotError::parse(path, e))?
        .iter()
        .map(str::to_string)
        .collect();
    let mut values = vec![Vec::new(); columns.len()];
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| PlotError::parse(path, e))?;
        for (j, field) in record.iter().enumerate().take(columns.len()) {
            values[j].push(parse_field(path, i + 2, field)?);
        }
    }
    Ok(Table {
        path: path.to_path_buf(),
        columns,
        values,
    })
}

/// Reads `paths.csv` (long form `sample,time_s,<channels>`) into one table per kept sample, in
/// sample order.
pub fn read_paths(path: &Path) -> Result<Vec<(u64, Table)>, PlotError> {
    let long = read_table(path)?;
    let sample = long.col("sample")?.to_vec();
    let mut out: Vec<(u64, Table)> = Vec::new();
    for (r, &s) in sample.iter().enumerate() {
        let id = s as u64;
        if out.last().is_none_or(|(k, _)| *k != id) {
            out.push((
                id,
                Table {
                    path: path.to_path_buf(),
                    columns: long.columns[1..].to_vec(),
                    values: vec![Vec::new(); long.columns.len() - 1],
                },
            ));
        }
        let table = &mut out.last_mut().expect("pushed above").1;
        for (j, col) in table.values.iter_mut().enumerate() {
            col.push(long.values[j + 1][r]);
        }
    }
    Ok(out)
}

/// A deterministic run's folder, read.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: RunSummary,
    /// `timeseries.csv`.
    pub series: Table,
    /// `profile_envelope.csv` (`run --profile`): each node's extremes over each window.
    pub envelope: Option<Table>,
}

/// A Monte Carlo run's folder, read.
#[derive(Debug, Clone)]
pub struct McOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: McSummary,
    /// `stats.csv`.
    pub stats: Table,
    /// `paths.csv`, one table per kept sample (empty when no paths were kept).
    pub paths: Vec<(u64, Table)>,
    /// `linear_stats.csv` (`mc --control-variate`): the linear covariance in the columns of
    /// `stats.csv`, drawn beside the sampled σ.
    pub linear: Option<Table>,
}

/// A stability map's folder, read.
#[derive(Debug, Clone)]
pub struct MapOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: crate::stability_map::MapSummary,
}

/// A Campbell diagram's folder (`drillsim campbell --out`), read.
#[derive(Debug, Clone)]
pub struct CampbellOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `campbell.json`.
    pub report: crate::campbell::CampbellReport,
}

/// A buckling analysis's folder (`drillsim buckling --out`), read.
#[derive(Debug, Clone)]
pub struct BucklingOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `buckling.json`.
    pub file: super::buckling::BucklingFile,
}

/// A finished output folder of any kind.
#[derive(Debug, Clone)]
pub enum Output {
    /// `drillsim run`.
    Run(RunOutput),
    /// `drillsim mc`.
    MonteCarlo(McOutput),
    /// `drillsim map`.
    Map(MapOutput),
    /// `drillsim campbell --out`.
    Campbell(CampbellOutput),
    /// `drillsim buckling --out`.
    Buckling(BucklingOutput),
    /// `drillsim uq` (docs/model.md §20).
    Uncertainty(super::uncertainty::UqOutput),
}

impl Output {
    /// The folder.
    pub fn dir(&self) -> &Path {
        match self {
            Output::Run(r) => &r.dir,
            Output::MonteCarlo(m) => &m.dir,
            Output::Map(m) => &m.dir,
            Output::Campbell(c) => &c.dir,
            Output::Buckling(b) => &b.dir,
            Output::Uncertainty(u) => &u.dir,
        }
    }
}

/// Reads a JSON file.
pub(crate) fn read_json(path: &Path) -> Result<serde_json::Value, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|e| PlotError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| PlotError::parse(path, e))
}

/// Reads a finished output folder: a Campbell diagram if it has `campbell.json`, a buckling
/// analysis if it has `buckling.json`; otherwise from its `summary.json`, a stability map if that
/// has `points` and `speeds_rad_s`, a Monte Carlo one if it has `samples` (refused when it is one
/// part of a split run), a deterministic one otherwise.
pub fn read_output(dir: &Path) -> Result<Output, PlotError> {
    let summary_path = dir.join("summary.json");
    let campbell_path = dir.join("campbell.json");
    let buckling_path = dir.join("buckling.json");
    if !summary_path.is_file() && campbell_path.is_file() {
        let report = serde_json::from_value(read_json(&campbell_path)?)
            .map_err(|e| PlotError::parse(&campbell_path, e))?;
        return Ok(Output::Campbell(CampbellOutput {
            dir: dir.to_path_buf(),
            report,
        }));
    }
    if !summary_path.is_file() && buckling_path.is_file() {
        let file = serde_json::from_value(read_json(&buckling_path)?)
            .map_err(|e| PlotError::parse(&buckling_path, e))?;
        return Ok(Output::Buckling(BucklingOutput {
            dir: dir.to_path_buf(),
            file,
        }));
    }
    if !summary_path.is_file() {
        return Err(PlotError::NotAnOutput {
            dir: dir.to_path_buf(),
        });
    }
    let value = read_json(&summary_path)?;
    if super::uncertainty::is_uq_summary(&value) {
        return Ok(Output::Uncertainty(super::uncertainty::read_uq(
            dir, value,
        )?));
    }
    if value.get("points").is_some() && value.get("speeds_rad_s").is_some() {
        let summary =
            serde_json::from_value(value).map_err(|e| PlotError::parse(&summary_path, e))?;
        return Ok(Output::Map(MapOutput {
            dir: dir.to_path_buf(),
            summary,
        }));
    }
    if value.get("samples").is_some()
        && value.get("status").and_then(|s| s.as_str()) == Some("partial")
    {
        // A part of `mc --part K/P`: partial.json beside it says which.
        let part = read_json(&dir.join("partial.json"))
            .ok()
            .and_then(|p| Some(format!("{}/{}", p.get("part")?, p.get("parts")?)))
            .unwrap_or_else(|| "K/P".to_string());
        return Err(PlotError::PartialMonteCarlo {
            dir: dir.to_path_buf(),
            part,
        });
    }
    if value.get("samples").is_some() {
        let summary: McSummary =
            serde_json::from_value(value).map_err(|e| PlotError::parse(&summary_path, e))?;
        let stats = read_table(&dir.join("stats.csv"))?;
        let paths_path = dir.join("paths.csv");
        let paths = if paths_path.is_file() {
            read_paths(&paths_path)?
        } else {
            Vec::new()
        };
        Ok(Output::MonteCarlo(McOutput {
            dir: dir.to_path_buf(),
            summary,
            stats,
            paths,
            linear: {
                let p = dir.join("linear_stats.csv");
                if p.is_file() {
                    Some(read_table(&p)?)
                } else {
                    None
                }
            },
        }))
    } else {
        let summary: RunSummary =
            serde_json::from_value(value).map_err(|e| PlotError::parse(&summary_path, e))?;
        let series = read_table(&dir.join("timeseries.csv"))?;
        check_complete(&series, &summary)?;
        let envelope_path = dir.join("profile_envelope.csv");
        let envelope = if envelope_path.is_file() {
            Some(read_table(&envelope_path)?)
        } else {
            None
        };
        Ok(Output::Run(RunOutput {
            dir: dir.to_path_buf(),
            summary,
            series,
            envelope,
        }))
    }
}

/// Refuses a `timeseries.csv` that ends before the run its `summary.json` records as finished
/// (`status` `"ok"`): a run writes a row at least every output interval up to its end, so a
/// last row more than one interval (the spacing of the first two rows) before `duration_s`
/// means the file was cut short after the run — at a line's end, where the CSV reader sees
/// nothing wrong. Figures of the part would look complete.
fn check_complete(series: &Table, summary: &RunSummary) -> Result<(), PlotError> {
    if summary.status != "ok" {
        return Ok(());
    }
    let time = series.col("time_s")?;
    let truncated = match time {
        [] => summary.duration_s > 0.0,
        [_] => false,
        [t0, t1, ..] => {
            let (spacing, last) = (t1 - t0, time[time.len() - 1]);
            last < summary.duration_s - spacing * (1.0 + 1e-9) - 1e-12 * summary.duration_s
        }
    };
    if truncated {
        return Err(PlotError::Parse {
            path: series.path.clone(),
            message: format!(
                "ends at t = {} s after {} rows, but summary.json records a finished run of {} s \
                 (status ok): the file was cut short; run the case again",
                time.last()
                    .map_or("(no rows)".to_string(), |t| t.to_string()),
                time.len(),
                summary.duration_s
            ),
        });
    }
    Ok(())
}

/// Reads a deterministic run's `timeseries.csv` from `dir` (a reference for Monte Carlo figures).
pub fn read_reference(dir: &Path) -> Result<Table, PlotError> {
    let path = if dir.is_file() {
        dir.to_path_buf()
    } else {
        dir.join("timeseries.csv")
    };
    read_table(&path)
}
