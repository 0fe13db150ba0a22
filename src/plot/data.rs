//! Reading a finished output folder: `summary.json` with `timeseries.csv` (a deterministic run) or
//! `stats.csv` and `paths.csv` (a Monte Carlo run).

use super::PlotError;
use crate::monte_carlo::McWindow;
use serde::Deserialize;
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

/// Min, max and mean of a quantity over a window.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
pub struct MinMaxMean {
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

/// One window of a deterministic run's `summary.json`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct RunWindow {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Bit speed [rad/s].
    pub bit_speed: MinMaxMean,
    /// Stick-slip severity.
    pub ssi: f64,
    /// Stick-slip flag.
    pub stick_slip: bool,
    /// Stick-slip (or revolution) period [s].
    pub period_s: Option<f64>,
    /// WOB [N].
    pub wob: MinMaxMean,
    /// TOB [N·m].
    pub tob: MinMaxMean,
    /// Share of the window with WOB = 0.
    pub bit_bounce_fraction: f64,
    /// Maximum lateral bit excursion [m].
    pub max_lateral_m: f64,
}

/// The static state as written in `summary.json`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct StaticInfo {
    /// Total weight [N].
    pub total_weight_n: f64,
    /// Hook load [N].
    pub hook_load_n: f64,
    /// Static weight on bit [N].
    pub wob_static_n: f64,
    /// Bit axial displacement [m].
    pub bit_axial_displacement_m: f64,
    /// Top axial displacement [m].
    pub top_axial_displacement_m: f64,
    /// Neutral-point depth [m].
    pub neutral_point_depth_m: Option<f64>,
}

/// Stability limits as written in `summary.json`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct StabilityInfo {
    /// ω_max [rad/s].
    pub omega_max_rad_s: f64,
    /// `2/ω_max` [s].
    pub dt_displacement_s: f64,
    /// `2/λ_max(M⁻¹C)` [s].
    pub dt_velocity_s: f64,
    /// Binding limit [s].
    pub dt_max_s: f64,
}

/// Where a run (or a Monte Carlo sample) diverged.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct DivergenceInfo {
    /// Sample (Monte Carlo only).
    #[serde(default)]
    pub sample: Option<u64>,
    /// Time [s].
    pub time_s: f64,
    /// Step.
    pub step: u64,
    /// The non-finite quantity.
    pub quantity: String,
}

/// `summary.json` of a deterministic run (the fields the figures and the report use).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct RunInfo {
    /// Case name.
    pub case: String,
    /// Case title.
    pub title: String,
    /// Free DOFs.
    pub dofs: usize,
    /// Time step [s].
    pub dt: f64,
    /// Duration [s].
    pub duration_s: f64,
    /// Integrator.
    pub integrator: String,
    /// Steps taken.
    pub steps: u64,
    /// Wall time [s].
    pub wall_time_s: f64,
    /// `"ok"` or `"diverged"`.
    pub status: String,
    /// Divergence details.
    pub divergence: Option<DivergenceInfo>,
    /// Static state.
    #[serde(rename = "static")]
    pub static_state: StaticInfo,
    /// Stability limits.
    pub stability: StabilityInfo,
    /// Window metrics.
    pub windows: Vec<RunWindow>,
}

/// `summary.json` of a Monte Carlo run (the fields the figures and the report use).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct McInfo {
    /// Case name.
    pub case: String,
    /// Case title.
    pub title: String,
    /// Free DOFs.
    pub dofs: usize,
    /// Integrator.
    pub integrator: String,
    /// Time step [s].
    pub dt: f64,
    /// Duration per sample [s].
    pub duration_s: f64,
    /// Output interval [s].
    pub output_interval_s: f64,
    /// Steps per sample.
    pub steps_per_sample: u64,
    /// Requested samples.
    pub samples: u64,
    /// Samples in the statistics.
    pub samples_completed: u64,
    /// Noise intensity S₀ [(N·m)²·s].
    pub s0: f64,
    /// Seed.
    pub seed: u64,
    /// Noise generator.
    pub generator: String,
    /// Worker threads.
    pub threads: usize,
    /// Wall time [s].
    pub wall_time_s: f64,
    /// `"ok"` or `"diverged"`.
    pub status: String,
    /// Divergence details.
    pub divergence: Option<DivergenceInfo>,
    /// Static state.
    #[serde(rename = "static")]
    pub static_state: StaticInfo,
    /// Stability limits.
    pub stability: StabilityInfo,
    /// Window figures.
    pub windows: Vec<McWindowInfo>,
}

/// One window of a Monte Carlo `summary.json` (the fields of [`McWindow`]).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
pub struct McWindowInfo {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Output times averaged.
    pub rows: usize,
    /// Mean bit speed [rad/s].
    pub mean_bit_speed: f64,
    /// σ of bit speed [rad/s].
    pub std_bit_speed: f64,
    /// σ of top speed [rad/s].
    pub std_top_speed: f64,
    /// σ of bit axial displacement [m].
    pub std_bit_axial_m: f64,
    /// σ of bit y [m].
    pub std_bit_y_m: f64,
    /// σ of bit z [m].
    pub std_bit_z_m: f64,
    /// σ of WOB [N].
    pub std_wob_n: f64,
    /// σ of TOB [N·m].
    pub std_tob_nm: f64,
    /// Standard error of `mean_bit_speed`.
    pub se_mean_bit_speed: f64,
    /// Standard error of `std_bit_speed`.
    pub se_std_bit_speed: f64,
    /// Standard error of `std_bit_axial_m`.
    pub se_std_bit_axial_m: f64,
    /// Standard error of `std_bit_y_m`.
    pub se_std_bit_y_m: f64,
    /// Standard error of `std_bit_z_m`.
    pub se_std_bit_z_m: f64,
}

impl From<McWindow> for McWindowInfo {
    fn from(w: McWindow) -> Self {
        Self {
            t0: w.t0,
            t1: w.t1,
            rows: w.rows,
            mean_bit_speed: w.mean_bit_speed,
            std_bit_speed: w.std_bit_speed,
            std_top_speed: w.std_top_speed,
            std_bit_axial_m: w.std_bit_axial_m,
            std_bit_y_m: w.std_bit_y_m,
            std_bit_z_m: w.std_bit_z_m,
            std_wob_n: w.std_wob_n,
            std_tob_nm: w.std_tob_nm,
            se_mean_bit_speed: w.se_mean_bit_speed,
            se_std_bit_speed: w.se_std_bit_speed,
            se_std_bit_axial_m: w.se_std_bit_axial_m,
            se_std_bit_y_m: w.se_std_bit_y_m,
            se_std_bit_z_m: w.se_std_bit_z_m,
        }
    }
}

/// A deterministic run's folder, read.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: RunInfo,
    /// `timeseries.csv`.
    pub series: Table,
}

/// A Monte Carlo run's folder, read.
#[derive(Debug, Clone)]
pub struct McOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: McInfo,
    /// `stats.csv`.
    pub stats: Table,
    /// `paths.csv`, one table per kept sample (empty when no paths were kept).
    pub paths: Vec<(u64, Table)>,
}

/// A finished output folder of either kind.
#[derive(Debug, Clone)]
pub enum Output {
    /// `drillsim run`.
    Run(RunOutput),
    /// `drillsim mc`.
    MonteCarlo(McOutput),
}

impl Output {
    /// The folder.
    pub fn dir(&self) -> &Path {
        match self {
            Output::Run(r) => &r.dir,
            Output::MonteCarlo(m) => &m.dir,
        }
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|e| PlotError::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| PlotError::parse(path, e))
}

/// Reads a finished output folder: a Monte Carlo one if its `summary.json` has `samples`, a
/// deterministic one otherwise.
pub fn read_output(dir: &Path) -> Result<Output, PlotError> {
    let summary_path = dir.join("summary.json");
    if !summary_path.is_file() {
        return Err(PlotError::NotAnOutput {
            dir: dir.to_path_buf(),
        });
    }
    let value = read_json(&summary_path)?;
    if value.get("samples").is_some() {
        let summary: McInfo =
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
        }))
    } else {
        let summary: RunInfo =
            serde_json::from_value(value).map_err(|e| PlotError::parse(&summary_path, e))?;
        let series = read_table(&dir.join("timeseries.csv"))?;
        Ok(Output::Run(RunOutput {
            dir: dir.to_path_buf(),
            summary,
            series,
        }))
    }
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
