//! The bit's lateral trajectory, `y = v` against `z = w` on equal axes (the paper's Figs. 7–8).

use super::data::RunOutput;
use super::draw::{
    BLUE, DESC_PX, DrawResult, LegendMark, RED, Stroke, TICK_PX, X_LABEL_AREA, Y_LABEL_AREA, de,
    draw_legend, draw_titles, fmt_secs, fmt_sig, fmt_tick, index_range, max_abs, text,
};
use super::{Figure, PlotError};
use plotters::coord::Shift;
use plotters::prelude::*;

/// File stem.
pub const NAME: &str = "bit_trajectory";
/// Size [px].
pub const SIZE: (u32, u32) = (1000, 1060);

/// The whole run, under the window.
const LIGHT_BLUE: RGBColor = RGBColor(165, 195, 230);

/// Most points drawn per curve (longer series are strided).
const MAX_POINTS: usize = 40_000;

/// The figure.
#[derive(Debug, Clone)]
pub struct BitTrajectory<'a> {
    run: &'a RunOutput,
    t: &'a [f64],
    v: &'a [f64],
    w: &'a [f64],
    units: crate::case::units::DisplayUnits,
}

impl<'a> BitTrajectory<'a> {
    /// The figure of `run`.
    pub fn new(run: &'a RunOutput) -> Result<Self, PlotError> {
        Ok(Self {
            run,
            t: run.series.col("time_s")?,
            v: run.series.col("bit_lateral_v_m")?,
            w: run.series.col("bit_lateral_w_m")?,
            units: crate::case::units::DisplayUnits::Si,
        })
    }

    /// The same figure with its axes in `units` (SI by default: an SI prefix of m; field: in).
    pub fn with_units(mut self, units: crate::case::units::DisplayUnits) -> Self {
        self.units = units;
        self
    }
}

impl Figure for BitTrajectory<'_> {
    fn name(&self) -> &'static str {
        NAME
    }

    fn caption(&self) -> String {
        "The bit's lateral trajectory: y (v) against z (w) on equal scales (cf. the paper's \
         Figs. 7–8)."
            .to_string()
    }

    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, _vector: bool) -> DrawResult {
        let (t, v, w) = (self.t, self.v, self.w);
        let radius = |r: std::ops::Range<usize>| {
            r.map(|i| v[i].hypot(w[i]))
                .filter(|x| x.is_finite())
                .fold(0.0, f64::max)
        };
        let r_run = radius(0..t.len());
        let window = self.run.summary.windows.last();
        // The headline is the window's maximum, as the paper's 1–1.5 mm are (the start-up
        // transient can swing wider): the summary's value over every step in the window, or
        // the output rows' when the summary has none.
        let r_window = window.map(|m| {
            if m.max_lateral_m.is_finite() && m.max_lateral_m > 0.0 {
                m.max_lateral_m
            } else {
                radius(index_range(t, m.t0, m.t1))
            }
        });
        let r_max = r_window.unwrap_or(r_run);
        let extent = max_abs(v.iter().chain(w).copied()).max(r_run);
        let (scale, unit) = self.units.small_length_axis(extent);
        let half = if extent > 0.0 {
            1.08 * extent * scale
        } else {
            1.0
        };
        let title = format!("{} — bit lateral trajectory", self.run.summary.title);
        let t_end = fmt_secs(t.last().copied().unwrap_or(0.0));
        let subtitle = match window {
            _ if r_run <= 0.0 => {
                "the bit has no lateral displacement (no lateral DOFs at the bit?)".to_string()
            }
            Some(m) => format!(
                "max √(v² + w²) = {} {unit} in the window {}–{} s (whole run 0–{t_end} s: {} {unit})",
                fmt_sig(r_max * scale, 3),
                fmt_secs(m.t0),
                fmt_secs(m.t1),
                fmt_sig(r_run * scale, 3)
            ),
            None => format!(
                "max √(v² + w²) = {} {unit} over 0–{t_end} s",
                fmt_sig(r_run * scale, 3)
            ),
        };
        let body = draw_titles(root, &title, &subtitle)?;
        let (legend_area, body) = body.split_vertically(40);
        let window = window.map(|w| (w.t0, w.t1));
        let mut legend = vec![(
            LegendMark::Line(LIGHT_BLUE, 2, Stroke::Solid),
            "whole run".to_string(),
        )];
        if let Some((a, b)) = window {
            legend.push((
                LegendMark::Line(BLUE, 2, Stroke::Solid),
                format!("window {}–{} s", fmt_secs(a), fmt_secs(b)),
            ));
        }
        legend.push((
            LegendMark::Line(RED, 2, Stroke::Dashed),
            if window.is_some() {
                "window's max excursion".to_string()
            } else {
                "max excursion".to_string()
            },
        ));
        draw_legend(&legend_area, &legend)?;

        // A square plotting area, centred.
        let (bw, bh) = body.dim_in_pixel();
        let side = (bw.saturating_sub(Y_LABEL_AREA + 40)).min(bh.saturating_sub(X_LABEL_AREA + 20));
        let extra_w = bw - Y_LABEL_AREA - side;
        let extra_h = bh - X_LABEL_AREA - side;
        let mut chart = ChartBuilder::on(&body)
            .margin_left(extra_w / 2)
            .margin_right(extra_w - extra_w / 2)
            .margin_top(extra_h)
            .y_label_area_size(Y_LABEL_AREA)
            .x_label_area_size(X_LABEL_AREA)
            .build_cartesian_2d(-half..half, -half..half)
            .map_err(de)?;
        let span = 2.0 * half;
        let f = move |x: &f64| fmt_tick(*x, span);
        chart
            .configure_mesh()
            .bold_line_style(super::draw::GRID.stroke_width(1))
            .light_line_style(TRANSPARENT)
            .axis_style(BLACK.stroke_width(1))
            .set_all_tick_mark_size(super::draw::TICK_MARK)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .x_desc(format!("bit lateral z = w [{unit}]"))
            .y_desc(format!("bit lateral y = v [{unit}]"))
            .x_labels(9)
            .y_labels(9)
            .x_label_formatter(&f)
            .y_label_formatter(&f)
            .draw()
            .map_err(de)?;
        let stride = (t.len() / MAX_POINTS).max(1);
        let pts = |r: std::ops::Range<usize>| {
            r.step_by(stride)
                .filter(|&i| v[i].is_finite() && w[i].is_finite())
                .map(|i| (w[i] * scale, v[i] * scale))
                .collect::<Vec<_>>()
        };
        chart
            .draw_series(LineSeries::new(pts(0..t.len()), LIGHT_BLUE.stroke_width(1)))
            .map_err(de)?;
        if let Some((a, b)) = window {
            chart
                .draw_series(LineSeries::new(
                    pts(index_range(t, a, b)),
                    BLUE.stroke_width(1),
                ))
                .map_err(de)?;
        }
        if r_max > 0.0 {
            let r = r_max * scale;
            let circle: Vec<(f64, f64)> = (0..=360)
                .map(|k| {
                    let a = (k as f64).to_radians();
                    (r * a.cos(), r * a.sin())
                })
                .collect();
            chart
                .draw_series(DashedLineSeries::new(circle, 8, 6, RED.stroke_width(2)))
                .map_err(de)?;
        }
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(-half, -half), (half, half)],
                BLACK.stroke_width(1),
            )))
            .map_err(de)?;
        Ok(())
    }
}
