//! Monte Carlo figures: kept sample paths against the ensemble mean (the paper's Figs. 9–11) and
//! the mean and standard deviation of bit speed, axial, y and z displacement against time with
//! ± standard-error bands (Figs. 12–18).

use super::data::{McOutput, Table};
use super::draw::{
    BLUE, Band, Curve, DrawResult, LegendMark, MEAN_GREY, PATH_COLOURS, PURPLE, Panel, RED, Stroke,
    columns, draw_column, draw_columns, draw_legend, draw_titles, fmt_secs, max_abs, si_scale,
};
use super::time_series::{set_point_events, set_point_events_in};
use super::{Figure, PlotError};
use crate::case::units::DisplayUnits;
use plotters::coord::Shift;
use plotters::prelude::*;

/// File stem of the sample-path figure.
pub const PATHS_NAME: &str = "mc_paths";
/// Size of the sample-path figure [px]: three columns (whole run, its last 10 s, and the
/// random part over the last 10 s).
pub const PATHS_SIZE: (u32, u32) = (2100, 1300);
/// Size of each mean/σ figure [px].
pub const STATS_SIZE: (u32, u32) = (1600, 900);

/// Sample paths named one by one in the legend (more are summed up in one entry).
const NAMED_PATHS: usize = 5;

/// A Monte Carlo channel with its own figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Bit speed `θ̇u` (Figs. 12–15).
    BitSpeed,
    /// Bit axial displacement `u` (Fig. 16).
    Axial,
    /// Bit lateral `y = v` (Fig. 17).
    LateralY,
    /// Bit lateral `z = w` (Fig. 18).
    LateralZ,
}

impl Quantity {
    /// The four, in figure order.
    pub const ALL: [Quantity; 4] = [
        Quantity::BitSpeed,
        Quantity::Axial,
        Quantity::LateralY,
        Quantity::LateralZ,
    ];

    /// Channel name in `stats.csv` / `paths.csv`.
    pub fn channel(self) -> &'static str {
        match self {
            Quantity::BitSpeed => "bit_speed_rad_s",
            Quantity::Axial => "bit_axial_displacement_m",
            Quantity::LateralY => "bit_lateral_v_m",
            Quantity::LateralZ => "bit_lateral_w_m",
        }
    }

    /// File stem of its mean/σ figure.
    pub fn name(self) -> &'static str {
        match self {
            Quantity::BitSpeed => "mc_bit_speed",
            Quantity::Axial => "mc_axial",
            Quantity::LateralY => "mc_lateral_y",
            Quantity::LateralZ => "mc_lateral_z",
        }
    }

    /// Words for it.
    pub fn label(self) -> &'static str {
        match self {
            Quantity::BitSpeed => "bit speed",
            Quantity::Axial => "bit axial displacement u",
            Quantity::LateralY => "bit lateral y = v",
            Quantity::LateralZ => "bit lateral z = w",
        }
    }

    /// Short words for it (axis descriptions of differences).
    pub fn short_label(self) -> &'static str {
        match self {
            Quantity::BitSpeed => "bit speed",
            Quantity::Axial => "bit u",
            Quantity::LateralY => "bit y",
            Quantity::LateralZ => "bit z",
        }
    }

    /// SI unit.
    pub fn unit(self) -> &'static str {
        match self {
            Quantity::BitSpeed => "rad/s",
            _ => "m",
        }
    }

    /// The paper's figures for it.
    pub fn paper_figures(self) -> &'static str {
        match self {
            Quantity::BitSpeed => "Figs. 12–15",
            Quantity::Axial => "Fig. 16",
            Quantity::LateralY => "Fig. 17",
            Quantity::LateralZ => "Fig. 18",
        }
    }

    /// Display factor and unit for values of magnitude `m` in `units`: SI keeps speeds in rad/s
    /// and gives lengths an SI prefix of m; field: rpm and inches.
    pub fn scale_in(self, m: f64, units: DisplayUnits) -> (f64, String) {
        match (self, units) {
            (Quantity::BitSpeed, DisplayUnits::Si) => (1.0, "rad/s".to_string()),
            (_, DisplayUnits::Si) => si_scale(m, "m"),
            (Quantity::BitSpeed, u) => {
                let (f, n) = u.speed_axis();
                (f, n.to_string())
            }
            (_, u) => u.small_length_axis(m),
        }
    }
}

fn ensemble_line(mc: &McOutput) -> String {
    let s = &mc.summary;
    if s.samples == 0 {
        // `drillsim covariance`: σ without sampling (standard errors 0).
        return format!(
            "S₀ = {} (N·m)²·s, linear covariance (no sampling; mean = the deterministic run), Δt = {} s",
            s.s0,
            crate::output::format::fmt_step(s.dt)
        );
    }
    let mut line = format!(
        "S₀ = {} (N·m)²·s, N = {} samples{}, seed {}, Δt = {} s",
        s.s0,
        s.samples_completed,
        if s.samples_completed < s.samples {
            format!(" of {}", s.samples)
        } else {
            String::new()
        },
        s.seed,
        crate::output::format::fmt_step(s.dt)
    );
    if s.status != "ok" {
        line.push_str(&format!(" — {}", s.status));
    }
    line
}

/// Kept sample paths against the ensemble mean (and a deterministic run, if given).
#[derive(Debug, Clone)]
pub struct McPaths<'a> {
    mc: &'a McOutput,
    reference: Option<&'a Table>,
    zoom_s: f64,
    units: DisplayUnits,
}

impl<'a> McPaths<'a> {
    /// The figure of `mc`, checking its columns; the middle and right columns show the last
    /// `zoom_s` seconds.
    pub fn new(
        mc: &'a McOutput,
        reference: Option<&'a Table>,
        zoom_s: f64,
    ) -> Result<Self, PlotError> {
        mc.stats.col("time_s")?;
        for q in Quantity::ALL {
            mc.stats.col(&format!("{}_mean", q.channel()))?;
            for (_, p) in &mc.paths {
                p.col(q.channel())?;
            }
            if let Some(r) = reference {
                r.col(q.channel())?;
            }
        }
        Ok(Self {
            mc,
            reference,
            zoom_s,
            units: DisplayUnits::Si,
        })
    }

    /// The same figure with its axes in `units` (SI by default).
    pub fn with_units(mut self, units: DisplayUnits) -> Self {
        self.units = units;
        self
    }
}

impl Figure for McPaths<'_> {
    fn name(&self) -> &'static str {
        PATHS_NAME
    }

    fn caption(&self) -> String {
        format!(
            "{} kept sample paths of bit speed, bit axial, y and z displacement against the \
             ensemble mean{} (cf. the paper's Figs. 9–11), over the whole run and its last {} s; \
             right: their random part, path − mean, over the last {} s.",
            self.mc.paths.len(),
            if self.reference.is_some() {
                " and the deterministic run"
            } else {
                ""
            },
            fmt_secs(self.zoom_s),
            fmt_secs(self.zoom_s)
        )
    }

    fn size(&self) -> (u32, u32) {
        PATHS_SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, vector: bool) -> DrawResult {
        let e = |e: PlotError| e.to_string();
        let stats = &self.mc.stats;
        let t = stats.col("time_s").map_err(e)?;
        let colour = |k: usize| PATH_COLOURS[k % PATH_COLOURS.len()];
        let events: Vec<(f64, String)> = set_point_events(&self.mc.summary.set_point_changes)
            .into_iter()
            .map(|(t, _)| (t, String::new()))
            .collect();
        let (mut left, mut right) = (Vec::new(), Vec::new());
        for q in Quantity::ALL {
            let mean = stats.col(&format!("{}_mean", q.channel())).map_err(e)?;
            let paths: Vec<(&[f64], &[f64])> = self
                .mc
                .paths
                .iter()
                .map(|(_, p)| Ok((p.col("time_s")?, p.col(q.channel())?)))
                .collect::<Result<_, PlotError>>()
                .map_err(e)?;
            let reference = match self.reference {
                Some(r) => Some((r.col("time_s").map_err(e)?, r.col(q.channel()).map_err(e)?)),
                None => None,
            };
            // Deviations from the ensemble mean, at the paths' own times.
            let deviation = |tp: &[f64], yp: &[f64]| -> Vec<f64> {
                tp.iter()
                    .zip(yp)
                    .map(|(&x, &y)| y - interpolate(t, mean, x))
                    .collect()
            };
            let path_dev: Vec<Vec<f64>> = paths.iter().map(|(tp, yp)| deviation(tp, yp)).collect();
            let ref_dev = reference.map(|(tr, yr)| deviation(tr, yr));

            let mut m = max_abs(mean.iter().copied());
            for (_, y) in &paths {
                m = m.max(max_abs(y.iter().copied()));
            }
            let (scale, unit) = q.scale_in(m, self.units);
            let line = |tt, y: &[f64], scale: f64, colour, width, stroke| Curve {
                t: tt,
                y: y.iter().map(|v| v * scale).collect(),
                colour,
                alpha: 1.0,
                width,
                stroke,
            };
            // Left: the mean as a broad grey line, the deterministic run dashed over it, the
            // paths on top.
            let mut curves = vec![line(t, mean, scale, MEAN_GREY, 6, Stroke::Solid)];
            if let Some((tr, yr)) = reference {
                curves.push(line(tr, yr, scale, RED, 2, Stroke::Dashed));
            }
            for (k, (tp, yp)) in paths.iter().enumerate() {
                curves.push(line(tp, yp, scale, colour(k), 1, Stroke::Solid));
            }
            left.push(Panel {
                y_desc: format!("{} [{unit}]", q.label()),
                bands: Vec::new(),
                curves,
                focus: None,
                events: events.clone(),
            });
            // Right: the random part, path − mean.
            let dm = path_dev
                .iter()
                .chain(ref_dev.iter())
                .map(|d| max_abs(d.iter().copied()))
                .fold(0.0, f64::max);
            let (dscale, dunit) = q.scale_in(dm, self.units);
            let mut curves = vec![line(
                t,
                &vec![0.0; t.len()],
                1.0,
                MEAN_GREY,
                2,
                Stroke::Solid,
            )];
            for (k, ((tp, _), d)) in paths.iter().zip(&path_dev).enumerate() {
                curves.push(line(tp, d, dscale, colour(k), 1, Stroke::Solid));
            }
            if let (Some((tr, _)), Some(d)) = (reference, &ref_dev) {
                curves.push(line(tr, d, dscale, RED, 2, Stroke::Dashed));
            }
            right.push(Panel {
                y_desc: format!("{} − mean [{dunit}]", q.short_label()),
                bands: Vec::new(),
                curves,
                focus: None,
                events: events.clone(),
            });
        }
        let title = format!("{} — sample paths", self.mc.summary.title);
        let body = draw_titles(root, &title, &ensemble_line(self.mc))?;
        let (legend_area, body) = body.split_vertically(40);
        let mut legend = Vec::new();
        for (k, (id, _)) in self.mc.paths.iter().enumerate().take(NAMED_PATHS) {
            legend.push((
                LegendMark::Line(colour(k), 2, Stroke::Solid),
                format!("sample {id}"),
            ));
        }
        if self.mc.paths.len() > NAMED_PATHS {
            legend.push((
                LegendMark::Line(colour(NAMED_PATHS), 2, Stroke::Solid),
                format!("… {} more samples", self.mc.paths.len() - NAMED_PATHS),
            ));
        }
        legend.push((
            LegendMark::Line(MEAN_GREY, 6, Stroke::Solid),
            format!("ensemble mean (N = {})", self.mc.summary.samples_completed),
        ));
        if self.reference.is_some() {
            legend.push((
                LegendMark::Line(RED, 2, Stroke::Dashed),
                "deterministic run".to_string(),
            ));
        }
        draw_legend(&legend_area, &legend)?;
        let (t0, t1) = match (t.first(), t.last()) {
            (Some(&a), Some(&b)) if b > a => (a, b),
            _ => return Err("the statistics have fewer than two output times".into()),
        };
        let cols = columns(t, self.zoom_s);
        let (z0, z1) = (cols[1].0, cols[1].1);
        let parts = body.margin(0, 4, 8, 8).split_evenly((1, 3));
        draw_column(
            &parts[0],
            &left,
            t0,
            t1,
            &format!("paths and mean, {}", cols[0].2),
            vector,
        )?;
        draw_column(
            &parts[1],
            &left,
            z0,
            z1,
            &format!("paths and mean, {}", cols[1].2),
            vector,
        )?;
        draw_column(
            &parts[2],
            &right,
            z0,
            z1,
            &format!("path − mean, {}", cols[1].2),
            vector,
        )
    }
}

/// `y(x)` by linear interpolation in the sorted `t` (constant beyond the ends).
fn interpolate(t: &[f64], y: &[f64], x: f64) -> f64 {
    let n = t.len().min(y.len());
    if n == 0 {
        return f64::NAN;
    }
    let i = t[..n].partition_point(|&s| s < x);
    if i == 0 {
        return y[0];
    }
    if i >= n {
        return y[n - 1];
    }
    let (t0, t1) = (t[i - 1], t[i]);
    if t1 - t0 <= 0.0 || (x - t1).abs() <= 1e-12 * t1.abs().max(1.0) {
        return y[i];
    }
    y[i - 1] + (y[i] - y[i - 1]) * (x - t0) / (t1 - t0)
}

/// Mean and standard deviation of one quantity with ± standard-error bands.
#[derive(Debug, Clone)]
pub struct McStats<'a> {
    mc: &'a McOutput,
    q: Quantity,
    zoom_s: f64,
    units: DisplayUnits,
}

impl<'a> McStats<'a> {
    /// The figure of `q` in `mc`, checking its columns.
    pub fn new(mc: &'a McOutput, q: Quantity, zoom_s: f64) -> Result<Self, PlotError> {
        mc.stats.col("time_s")?;
        for suffix in ["mean", "std", "se_mean", "se_std"] {
            mc.stats.col(&format!("{}_{suffix}", q.channel()))?;
        }
        Ok(Self {
            mc,
            q,
            zoom_s,
            units: DisplayUnits::Si,
        })
    }

    /// The same figure with its axes in `units` (SI by default).
    pub fn with_units(mut self, units: DisplayUnits) -> Self {
        self.units = units;
        self
    }
}

impl Figure for McStats<'_> {
    fn name(&self) -> &'static str {
        self.q.name()
    }

    fn caption(&self) -> String {
        format!(
            "Ensemble mean and standard deviation σ of the {} against time, shaded ± one \
             standard error (cf. the paper's {}); right: the last {} s.",
            self.q.label(),
            self.q.paper_figures(),
            fmt_secs(self.zoom_s)
        )
    }

    fn size(&self) -> (u32, u32) {
        STATS_SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, vector: bool) -> DrawResult {
        let e = |e: PlotError| e.to_string();
        let stats = &self.mc.stats;
        let ch = self.q.channel();
        let col = |s: &str| stats.col(&format!("{ch}_{s}")).map_err(e);
        let t = stats.col("time_s").map_err(e)?;
        let (mean, std, se_mean, se_std) =
            (col("mean")?, col("std")?, col("se_mean")?, col("se_std")?);
        let panel = |value: &[f64], se: &[f64], colour: RGBColor, desc: &str| {
            let (scale, unit) = self.q.scale_in(max_abs(value.iter().copied()), self.units);
            Panel {
                y_desc: format!("{desc} [{unit}]"),
                bands: vec![Band {
                    t,
                    lo: value.iter().zip(se).map(|(v, s)| (v - s) * scale).collect(),
                    hi: value.iter().zip(se).map(|(v, s)| (v + s) * scale).collect(),
                    colour,
                    alpha: 0.25,
                }],
                curves: vec![Curve {
                    t,
                    y: value.iter().map(|v| v * scale).collect(),
                    colour,
                    alpha: 1.0,
                    width: 2,
                    stroke: Stroke::Solid,
                }],
                focus: None,
                events: set_point_events_in(&self.mc.summary.set_point_changes, self.units),
            }
        };
        let label = self.q.label();
        let mut panels = vec![
            panel(mean, se_mean, BLUE, &format!("mean {label}")),
            panel(std, se_std, PURPLE, &format!("σ of {label}")),
        ];
        // The linear covariance's σ (`mc --control-variate`), on the σ panel's scale.
        let linear = self
            .mc
            .linear
            .as_ref()
            .and_then(|l| Some((l.col("time_s").ok()?, l.col(&format!("{ch}_std")).ok()?)));
        if let Some((tl, sl)) = linear {
            let (scale, _) = self.q.scale_in(max_abs(std.iter().copied()), self.units);
            // Thin and translucent: where σ swings within each revolution (bit axial, WOB) the
            // curves fill the panel, and an opaque line of width 2 hid the sampled σ beneath it.
            panels[1].curves.push(Curve {
                t: tl,
                y: sl.iter().map(|v| v * scale).collect(),
                colour: BLACK,
                alpha: 0.85,
                width: 1,
                stroke: Stroke::Dashed,
            });
        }
        let title = format!(
            "{} — mean and standard deviation of the {label}",
            self.mc.summary.title
        );
        let body = draw_titles(root, &title, &ensemble_line(self.mc))?;
        let (legend_area, body) = body.split_vertically(40);
        draw_legend(
            &legend_area,
            &[
                (
                    LegendMark::Line(BLUE, 3, Stroke::Solid),
                    "ensemble mean".to_string(),
                ),
                (LegendMark::Box(BLUE, 0.25), "± σ/√N".to_string()),
                (
                    LegendMark::Line(PURPLE, 3, Stroke::Solid),
                    "standard deviation σ (divisor N − 1)".to_string(),
                ),
                (LegendMark::Box(PURPLE, 0.25), "± σ/√(2(N − 1))".to_string()),
            ]
            .into_iter()
            .chain(linear.map(|_| {
                (
                    LegendMark::Line(BLACK, 3, Stroke::Dashed),
                    "σ of the linear covariance".to_string(),
                )
            }))
            .collect::<Vec<_>>(),
        )?;
        draw_columns(
            &body.margin(0, 4, 8, 8),
            &panels,
            &columns(t, self.zoom_s),
            vector,
        )
    }
}
