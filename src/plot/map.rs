//! The stick-slip stability map of `drillsim map`: the stick-slip severity SSI of every grid
//! point as a heat map over desired table speed ω_d and hook-load ratio r_h, with the points
//! that stick-slip (bit speed below 0.1 ω_d) marked.

use super::Figure;
use super::data::MapOutput;
use super::draw::{
    DESC_PX, DrawResult, INK, LEGEND_PX, LegendMark, TICK_PX, X_LABEL_AREA, Y_LABEL_AREA, de,
    draw_titles, fmt_secs, fmt_tick, text,
};
use super::stress::colour_map;
use crate::output::format::{fmt_sig, fmt_step};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// File stem.
pub const NAME: &str = "stability_map";
/// Size [px].
pub const SIZE: (u32, u32) = (1400, 900);

/// Grey of diverged points.
const DIVERGED: RGBColor = RGBColor(200, 200, 200);

/// The figure.
#[derive(Debug, Clone)]
pub struct StabilityMap<'a> {
    map: &'a MapOutput,
}

impl<'a> StabilityMap<'a> {
    /// The figure of `map`.
    pub fn new(map: &'a MapOutput) -> Self {
        Self { map }
    }
}

impl Figure for StabilityMap<'_> {
    fn name(&self) -> &'static str {
        NAME
    }

    fn caption(&self) -> String {
        "Stick-slip stability map: SSI = (max − min)/(2 mean) of the bit speed at every grid point \
         of table speed ω_d and hook-load ratio r_h; a black ring marks stick-slip (bit speed below \
         0.1 ω_d)."
            .to_string()
    }

    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, _vector: bool) -> DrawResult {
        let s = &self.map.summary;
        let (x_axis, y_axis) = s.axes();
        let (speeds, ratios) = (x_axis.values, y_axis.values);
        if speeds.is_empty() || ratios.is_empty() || s.points.len() != speeds.len() * ratios.len() {
            return Err(format!(
                "the map has {} points for {} × {} set points",
                s.points.len(),
                speeds.len(),
                ratios.len()
            ));
        }
        let ssi: Vec<Option<f64>> = s
            .points
            .iter()
            .map(|p| p.metrics.as_ref().and_then(|m| m.ssi))
            .collect();
        let top = ssi
            .iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max);
        let top = if top > 0.0 { top } else { 1.0 };
        let stick = s
            .points
            .iter()
            .filter(|p| p.metrics.as_ref().is_some_and(|m| m.stick_slip))
            .count();
        let title = format!(
            "{} — stick-slip stability map",
            if s.title.is_empty() {
                &s.case
            } else {
                &s.title
            }
        );
        let subtitle = format!(
            "SSI over {}–{} s of {} s runs, integrator {}, Δt = {}; {} of {} points stick-slip",
            fmt_secs(s.window.t0),
            fmt_secs(s.window.t1),
            fmt_secs(s.duration_s),
            s.integrator,
            s.dt.map_or("auto".to_string(), |d| format!("{} s", fmt_step(d))),
            stick,
            s.points.len()
        );
        let body = draw_titles(root, &title, &subtitle)?;
        let (legend_area, body) = body.split_vertically(40);
        super::draw::draw_legend(
            &legend_area,
            &[
                (
                    LegendMark::Ring(INK),
                    "stick-slip: bit speed below 0.1 ω_d".to_string(),
                ),
                (LegendMark::Box(DIVERGED, 1.0), "diverged".to_string()),
            ],
        )?;
        let body = body.margin(6, 6, 8, 8);
        let (bw, _) = body.dim_in_pixel();
        let (main, bar) = body.split_horizontally(bw.saturating_sub(190));

        let (nx, ny) = (speeds.len() as i32, ratios.len() as i32);
        let mut chart = ChartBuilder::on(&main)
            .margin_top(10)
            .margin_right(16)
            .y_label_area_size(Y_LABEL_AREA)
            .x_label_area_size(X_LABEL_AREA)
            .build_cartesian_2d(-0.5..nx as f64 - 0.5, -0.5..ny as f64 - 0.5)
            .map_err(de)?;
        // One cell per grid point (the grid is evenly spaced), centred on its index; ticks at
        // whole indices are labelled with the grid value.
        let label = |grid: &[f64], v: &f64| {
            let k = v.round();
            if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < grid.len() {
                fmt_sig(grid[k as usize], 4)
            } else {
                String::new()
            }
        };
        let xf = |v: &f64| label(speeds, v);
        let yf = |v: &f64| label(ratios, v);
        chart
            .configure_mesh()
            .disable_mesh()
            .axis_style(BLACK.stroke_width(1))
            .set_all_tick_mark_size(super::draw::TICK_MARK)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .x_desc(x_axis.description)
            .y_desc(y_axis.description)
            .x_labels(speeds.len().clamp(2, 12))
            .y_labels(ratios.len().clamp(2, 12))
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .draw()
            .map_err(de)?;
        let (px, py) = chart.plotting_area().get_pixel_range();
        let cell_px = ((px.end - px.start) as usize / speeds.len())
            .min((py.end - py.start) as usize / ratios.len());
        let label_cells = cell_px >= 56;
        for i in 0..speeds.len() {
            for j in 0..ratios.len() {
                let p = &s.points[i * ratios.len() + j];
                let v = ssi[i * ratios.len() + j];
                let colour = match v {
                    Some(v) if v.is_finite() => colour_map(v / top),
                    _ => DIVERGED,
                };
                let (xi, yj) = (i as f64, j as f64);
                let corners = [(xi - 0.5, yj - 0.5), (xi + 0.5, yj + 0.5)];
                chart
                    .draw_series(std::iter::once(Rectangle::new(corners, colour.filled())))
                    .map_err(de)?;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        corners,
                        WHITE.stroke_width(1),
                    )))
                    .map_err(de)?;
                let centre = (xi, yj);
                if p.metrics.as_ref().is_some_and(|m| m.stick_slip) {
                    let r = (0.36 * cell_px as f64).clamp(4.0, 40.0) as i32;
                    chart
                        .draw_series(std::iter::once(Circle::new(
                            centre,
                            r,
                            BLACK.stroke_width(3),
                        )))
                        .map_err(de)?;
                }
                if label_cells {
                    let text_of = match v {
                        Some(v) => format!("{v:.2}"),
                        None if p.status != "ok" => "div".to_string(),
                        None => "—".to_string(),
                    };
                    // Dark text on the light end of the colour map, white on the dark end.
                    let light = v.is_none_or(|v| v / top > 0.6);
                    let ink = if light { BLACK } else { WHITE };
                    chart
                        .draw_series(std::iter::once(Text::new(
                            text_of,
                            centre,
                            text(LEGEND_PX)
                                .color(&ink)
                                .pos(Pos::new(HPos::Center, VPos::Center)),
                        )))
                        .map_err(de)?;
                }
            }
        }

        // The colour bar.
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(10)
            .margin_right(70)
            .margin_left(8)
            .y_label_area_size(90)
            .x_label_area_size(X_LABEL_AREA)
            .build_cartesian_2d(0.0..1.0, 0.0..top)
            .map_err(de)?;
        let cf = move |v: &f64| fmt_tick(*v, top);
        let nf = |_: &f64| String::new();
        cb.configure_mesh()
            .disable_mesh()
            .axis_style(BLACK.stroke_width(1))
            .set_all_tick_mark_size(super::draw::TICK_MARK)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .y_desc("SSI")
            .x_labels(0)
            .x_label_formatter(&nf)
            .y_label_formatter(&cf)
            .y_labels(8)
            .draw()
            .map_err(de)?;
        let steps = 200;
        cb.draw_series((0..steps).map(|k| {
            let a = top * k as f64 / steps as f64;
            let b = top * (k + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                colour_map((k as f64 + 0.5) / steps as f64).filled(),
            )
        }))
        .map_err(de)?;
        cb.draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (1.0, top)],
            BLACK.stroke_width(1),
        )))
        .map_err(de)?;
        Ok(())
    }
}
