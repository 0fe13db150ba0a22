//! Time-series channels of docs/model.md §13, recorded every `k` steps into memory or streamed to a
//! file as the run goes.

use crate::fe::{Dof, Mesh};
use crate::model::Model;
use crate::solvers::StepView;

/// Names of the fixed channels, in column order (element stresses follow).
pub const FIXED_CHANNELS: [&str; 11] = [
    "time_s",
    "bit_speed_rad_s",
    "top_speed_rad_s",
    "bit_axial_displacement_m",
    "bit_axial_velocity_m_s",
    "bit_lateral_v_m",
    "bit_lateral_w_m",
    "wob_n",
    "tob_nm",
    "motor_current_a",
    "motor_torque_nm",
];

/// Recorded rows: `columns` names and row-major `data`.
#[derive(Debug, Clone, PartialEq)]
pub struct TimeSeries {
    /// Column names.
    pub columns: Vec<String>,
    /// Row-major values.
    pub data: Vec<f64>,
}

impl TimeSeries {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        if self.columns.is_empty() {
            0
        } else {
            self.data.len() / self.columns.len()
        }
    }

    /// Row `r`.
    pub fn row(&self, r: usize) -> &[f64] {
        let c = self.columns.len();
        &self.data[r * c..(r + 1) * c]
    }

    /// Index of a column by name.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// A whole column by name.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let j = self.column_index(name)?;
        Some((0..self.rows()).map(|r| self.row(r)[j]).collect())
    }
}

/// Element torsional stress map: `τₑ = G r_o (θu,2 − θu,1) / l` (Fig. 5).
#[derive(Debug, Clone)]
struct StressMap {
    /// Per element: (θu DOF above, θu DOF below, `G r_o / l`).
    terms: Vec<(Option<usize>, Option<usize>, f64)>,
}

impl StressMap {
    fn new(mesh: &Mesh) -> Self {
        let terms = mesh
            .elements
            .iter()
            .map(|e| {
                (
                    mesh.dof(e.nodes[0], Dof::ThetaU),
                    mesh.dof(e.nodes[1], Dof::ThetaU),
                    e.props.g * e.props.outer_radius / e.length,
                )
            })
            .collect();
        Self { terms }
    }
}

/// Where recorded rows go: kept in memory ([`TimeSeries`]) or streamed to a file ([`CsvSink`]).
pub trait RowSink {
    /// Takes one row (the recorder's columns, in order). An error stops the run that records.
    fn row(&mut self, values: &[f64]) -> std::io::Result<()>;
}

impl RowSink for TimeSeries {
    #[inline]
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        self.data.extend_from_slice(values);
        Ok(())
    }
}

/// Streams rows as CSV lines (numbers in shortest round-trip form, `{:e}`) to a writer, so a
/// run's memory does not grow with its duration. Writing a row allocates nothing.
#[derive(Debug)]
pub struct CsvSink<W: std::io::Write> {
    w: W,
    rows: u64,
}

impl<W: std::io::Write> CsvSink<W> {
    /// A sink writing the header line `columns` to `w` first.
    pub fn new(mut w: W, columns: &[String]) -> std::io::Result<Self> {
        w.write_all(columns.join(",").as_bytes())?;
        w.write_all(b"\n")?;
        Ok(Self { w, rows: 0 })
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.w.flush()?;
        Ok(self.w)
    }
}

impl<W: std::io::Write> RowSink for CsvSink<W> {
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        let mut first = true;
        for v in values {
            if !first {
                self.w.write_all(b",")?;
            }
            first = false;
            write!(self.w, "{v:e}")?;
        }
        self.w.write_all(b"\n")?;
        self.rows += 1;
        Ok(())
    }
}

/// Values reserved up front by an in-memory recorder at most (128 MiB); a longer series grows
/// as it is recorded, so an absurd duration fails as it runs, not with one huge allocation.
const MAX_RESERVED_VALUES: usize = 1 << 24;

/// Records a row every `every` steps into a [`RowSink`]; [`TimeSeriesRecorder`] keeps them in
/// memory.
#[derive(Debug, Clone)]
pub struct Recorder<S> {
    every: u64,
    stress: StressMap,
    columns: Vec<String>,
    row: Vec<f64>,
    sink: S,
    top_theta: Option<usize>,
    bit_u: usize,
    bit_theta: usize,
    bit_lateral: Option<(usize, usize)>,
    /// The top drive is the PI speed controller of docs/model.md §18.
    controlled: bool,
}

/// Records the time series in memory.
pub type TimeSeriesRecorder = Recorder<TimeSeries>;

/// The column names of `model`'s time series: [`FIXED_CHANNELS`], then one stress per element.
pub fn series_columns(model: &Model) -> Vec<String> {
    let mut columns: Vec<String> = FIXED_CHANNELS.iter().map(|s| s.to_string()).collect();
    for k in 0..model.mesh.elements.len() {
        columns.push(format!("stress_e{}_pa", k + 1));
    }
    columns
}

impl Recorder<TimeSeries> {
    /// A recorder for `model` writing one row every `every` steps of a run of `n_steps` steps.
    pub fn new(model: &Model, every: u64, n_steps: u64) -> Self {
        let columns = series_columns(model);
        let rows = (n_steps / every.max(1)).saturating_add(1);
        let reserve = usize::try_from(rows)
            .unwrap_or(usize::MAX)
            .saturating_mul(columns.len())
            .min(MAX_RESERVED_VALUES);
        let series = TimeSeries {
            columns: columns.clone(),
            data: Vec::with_capacity(reserve),
        };
        Self::with_sink(model, every, series)
    }

    /// The recorded series.
    pub fn finish(self) -> TimeSeries {
        self.sink
    }

    /// The recorded series so far.
    pub fn series(&self) -> &TimeSeries {
        &self.sink
    }
}

impl<S: RowSink> Recorder<S> {
    /// A recorder for `model` sending one row every `every` steps to `sink`.
    pub fn with_sink(model: &Model, every: u64, sink: S) -> Self {
        let columns = series_columns(model);
        Self {
            every: every.max(1),
            stress: StressMap::new(&model.mesh),
            row: vec![0.0; columns.len()],
            columns,
            sink,
            top_theta: model.dofs.top_theta,
            bit_u: model.dofs.bit_u,
            bit_theta: model.dofs.bit_theta,
            bit_lateral: model.dofs.bit_lateral,
            controlled: model.top_drive.speed_control.is_some(),
        }
    }

    /// Column names.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The sink.
    pub fn into_sink(self) -> S {
        self.sink
    }

    /// Records the step if it is an output step. `torque_constant` is the DC motor's `K_m n`
    /// (docs/model.md §9). With the PI speed controller of §18 the torque is the force
    /// evaluation's, and `motor_current_a` holds the current a motor of that constant would draw
    /// for it, `T / (K_m n)`.
    #[inline]
    pub fn observe(&mut self, v: &StepView<'_>, torque_constant: f64) -> std::io::Result<()> {
        if !v.step.is_multiple_of(self.every) {
            return Ok(());
        }
        let (current, torque) = if self.controlled {
            (
                v.forces.motor_torque / torque_constant,
                v.forces.motor_torque,
            )
        } else {
            (v.current, torque_constant * v.current)
        };
        let (bv, bw) = self
            .bit_lateral
            .map_or((0.0, 0.0), |(a, b)| (v.q[a], v.q[b]));
        let fixed = [
            v.time,
            v.q_dot[self.bit_theta],
            self.top_theta.map_or(0.0, |t| v.q_dot[t]),
            v.q[self.bit_u],
            v.q_dot[self.bit_u],
            bv,
            bw,
            v.forces.wob,
            v.forces.tob,
            current,
            torque,
        ];
        let n = fixed.len();
        self.row[..n].copy_from_slice(&fixed);
        let theta = |dof: Option<usize>| dof.map_or(0.0, |i| v.q[i]);
        for (slot, &(a, b, c)) in self.row[n..].iter_mut().zip(&self.stress.terms) {
            *slot = c * (theta(b) - theta(a));
        }
        self.sink.row(&self.row)
    }
}
