//! Time-series channels of MODEL.md §13, recorded every `k` steps into a buffer sized before the
//! run.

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

/// Records a row every `every` steps.
#[derive(Debug, Clone)]
pub struct TimeSeriesRecorder {
    every: u64,
    stress: StressMap,
    series: TimeSeries,
    top_theta: Option<usize>,
    bit_u: usize,
    bit_theta: usize,
    bit_lateral: Option<(usize, usize)>,
}

impl TimeSeriesRecorder {
    /// A recorder for `model` writing one row every `every` steps of a run of `n_steps` steps.
    pub fn new(model: &Model, every: u64, n_steps: u64) -> Self {
        let mut columns: Vec<String> = FIXED_CHANNELS.iter().map(|s| s.to_string()).collect();
        for k in 0..model.mesh.elements.len() {
            columns.push(format!("stress_e{}_pa", k + 1));
        }
        let rows = (n_steps / every.max(1) + 1) as usize;
        let data = Vec::with_capacity(rows * columns.len());
        Self {
            every: every.max(1),
            stress: StressMap::new(&model.mesh),
            series: TimeSeries { columns, data },
            top_theta: model.dofs.top_theta,
            bit_u: model.dofs.bit_u,
            bit_theta: model.dofs.bit_theta,
            bit_lateral: model.dofs.bit_lateral,
        }
    }

    /// Records the step if it is an output step.
    #[inline]
    pub fn observe(&mut self, v: &StepView<'_>, torque_constant: f64) {
        if !v.step.is_multiple_of(self.every) {
            return;
        }
        let (bv, bw) = self
            .bit_lateral
            .map_or((0.0, 0.0), |(a, b)| (v.q[a], v.q[b]));
        let d = &mut self.series.data;
        d.extend_from_slice(&[
            v.time,
            v.q_dot[self.bit_theta],
            self.top_theta.map_or(0.0, |t| v.q_dot[t]),
            v.q[self.bit_u],
            v.q_dot[self.bit_u],
            bv,
            bw,
            v.forces.wob,
            v.forces.tob,
            v.current,
            torque_constant * v.current,
        ]);
        let theta = |dof: Option<usize>| dof.map_or(0.0, |i| v.q[i]);
        for &(a, b, c) in &self.stress.terms {
            d.push(c * (theta(b) - theta(a)));
        }
    }

    /// The recorded series.
    pub fn finish(self) -> TimeSeries {
        self.series
    }

    /// The recorded series so far.
    pub fn series(&self) -> &TimeSeries {
        &self.series
    }
}
