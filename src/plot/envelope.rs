//! The along-string envelope of a run with `--profile`: for every node, the largest lateral
//! excursion (with the wall clearance), wall contact force and bending stress over every time step
//! of the metrics window (`profile_envelope.csv`, the last window), against depth.
//!
//! The depth axis covers the nodes with lateral DOFs (where all three quantities live; the
//! non-lateral pipe above has none), or the whole string when there are none.

use super::Figure;
use super::data::{RunOutput, Table};
use super::draw::{
    BLUE, DESC_PX, DrawResult, LegendMark, RED, Stroke, TICK_PX, X_LABEL_AREA, Y_LABEL_AREA, de,
    draw_centred, draw_legend, draw_titles, fmt_secs, fmt_sig, fmt_tick, si_scale, text,
};
use crate::case::units::DisplayUnits;
use plotters::coord::Shift;
use plotters::prelude::*;

/// File stem.
pub const NAME: &str = "along_string_envelope";
/// Size [px].
pub const SIZE: (u32, u32) = (1500, 1000);

/// The figure.
#[derive(Debug, Clone)]
pub struct AlongStringEnvelope<'a> {
    run: &'a RunOutput,
    t0: f64,
    t1: f64,
    depth: Vec<f64>,
    excursion: Vec<f64>,
    contact: Vec<f64>,
    stress: Vec<f64>,
    units: DisplayUnits,
}

fn last_window(env: &Table) -> Option<(f64, Vec<usize>)> {
    let w = env.col("window").ok()?;
    let last = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let rows: Vec<usize> = (0..w.len()).filter(|&i| w[i] == last).collect();
    (!rows.is_empty()).then_some((last, rows))
}

impl<'a> AlongStringEnvelope<'a> {
    /// The figure of `run`, or `None` when it has no `profile_envelope.csv` (no `--profile`).
    pub fn new(run: &'a RunOutput) -> Option<Self> {
        let env = run.envelope.as_ref()?;
        let (_, rows) = last_window(env)?;
        let pick = |name: &str| -> Option<Vec<f64>> {
            let c = env.col(name).ok()?;
            Some(rows.iter().map(|&i| c[i]).collect())
        };
        let t0 = pick("t0_s")?[0];
        let t1 = pick("t1_s")?[0];
        Some(Self {
            run,
            t0,
            t1,
            depth: pick("depth_m")?,
            excursion: pick("max_excursion_m")?,
            contact: pick("max_contact_force_n")?,
            stress: pick("max_bending_stress_pa")?,
            units: DisplayUnits::Si,
        })
    }

    /// The same figure with its axes in `units` (SI by default).
    pub fn with_units(mut self, units: DisplayUnits) -> Self {
        self.units = units;
        self
    }

    /// Factor and unit of panel `k` (0 excursion [m], 1 contact force [N], 2 stress [Pa]) for
    /// values up to `vmax`, in the figure's units.
    fn panel_scale(&self, k: usize, vmax: f64) -> (f64, String) {
        match (self.units, k) {
            (DisplayUnits::Si, 0) => si_scale(vmax, "m"),
            (DisplayUnits::Si, 1) => si_scale(vmax, "N"),
            (DisplayUnits::Si, _) => si_scale(vmax, "Pa"),
            (u, 0) => u.small_length_axis(vmax),
            (u, 1) => {
                let (f, n) = u.force_axis();
                (f, n.to_string())
            }
            (u, _) => {
                let (f, n) = u.stress_axis();
                (f, n.to_string())
            }
        }
    }
}

impl Figure for AlongStringEnvelope<'_> {
    fn name(&self) -> &'static str {
        NAME
    }

    fn caption(&self) -> String {
        format!(
            "Along-string envelope over the window {}–{} s (every time step): the largest lateral \
             excursion √(v² + w²) of each node with the wall clearance g_c, the largest wall contact \
             force k_w (ρ − g_c) and the largest bending stress E r_o |κ|, against depth.",
            fmt_secs(self.t0),
            fmt_secs(self.t1)
        )
    }

    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, _vector: bool) -> DrawResult {
        let s = &self.run.summary;
        let along = s.along_string.as_ref();
        let clearance = along.map(|a| a.clearance_m);
        let peak = along.and_then(|a| {
            a.windows
                .iter()
                .find(|w| w.t0 == self.t0 && w.t1 == self.t1)
                .or(a.windows.last())
        });
        let title = format!("{} — along-string envelope", s.title);
        let (dsc, du) = self.units.depth_axis();
        let at = |d: Option<f64>| {
            d.map_or(String::new(), |d| {
                format!(" at {} {du}", fmt_sig(d * dsc, 4))
            })
        };
        // Depths in the figure's unit (× 1 in SI).
        let depth: Vec<f64> = self.depth.iter().map(|d| d * dsc).collect();
        let subtitle = match peak {
            Some(p) => {
                // SI as it always was (mm, kN, MPa); field: in, klbf, ksi.
                let field = self.units == DisplayUnits::Field;
                let (fs, fu) = self.units.force_axis();
                let (ss, su) = self.units.stress_axis();
                let xu = if field { "in" } else { "mm" };
                let excursion = |m: f64| {
                    if field {
                        m / super::units::INCH_M
                    } else {
                        m * 1e3
                    }
                };
                let force = |n: f64| if field { n * fs } else { n / 1e3 };
                let stress = |pa: f64| if field { pa * ss } else { pa / 1e6 };
                format!(
                    "window {}–{} s: max excursion {} {xu}{}, {}, bending stress {} {su}{}",
                    fmt_secs(self.t0),
                    fmt_secs(self.t1),
                    fmt_sig(excursion(p.max_excursion_m), 3),
                    at(p.max_excursion_depth_m),
                    if p.max_contact_force_n > 0.0 {
                        format!(
                            "contact force {} {fu}{}",
                            fmt_sig(force(p.max_contact_force_n), 3),
                            at(p.max_contact_force_depth_m)
                        )
                    } else {
                        "no wall contact".to_string()
                    },
                    fmt_sig(stress(p.max_bending_stress_pa), 3),
                    at(p.max_bending_stress_depth_m),
                )
            }
            None => format!("window {}–{} s", fmt_secs(self.t0), fmt_secs(self.t1)),
        };
        let body = draw_titles(root, &title, &subtitle)?;
        let (legend_area, body) = body.split_vertically(40);
        let mut legend = vec![
            (
                LegendMark::Line(BLUE, 3, Stroke::Solid),
                "largest over the window".to_string(),
            ),
            (
                LegendMark::Line(RED, 2, Stroke::Dashed),
                "wall clearance g_c".to_string(),
            ),
        ];
        if clearance.is_none() {
            legend.pop();
        }
        draw_legend(&legend_area, &legend)?;

        // Depth range: the nodes that move laterally or bend, else all.
        let lateral: Vec<f64> = (0..depth.len())
            .filter(|&i| self.excursion[i] > 0.0 || self.stress[i] > 0.0)
            .map(|i| depth[i])
            .collect();
        let range_of = |v: &[f64]| {
            v.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &d| {
                    (a.min(d), b.max(d))
                })
        };
        let (mut d0, mut d1) = if lateral.len() >= 2 {
            range_of(&lateral)
        } else {
            range_of(&depth)
        };
        if !(d1 > d0) {
            d0 -= 1.0;
            d1 += 1.0;
        }
        let pad = 0.02 * (d1 - d0);
        let (y0, y1) = (-(d1 + pad), -(d0 - pad));
        let body = body.margin(6, 6, 8, 16);
        let parts = body.split_evenly((1, 3));
        type PanelSpec<'p> = (&'p str, &'p [f64], &'p str, RGBColor, Option<f64>);
        let panels: [PanelSpec<'_>; 3] = [
            (
                "lateral excursion √(v² + w²)",
                &self.excursion,
                "m",
                BLUE,
                clearance,
            ),
            ("wall contact force", &self.contact, "N", BLUE, None),
            ("bending stress E r_o |κ|", &self.stress, "Pa", BLUE, None),
        ];
        for (k, (part, (name, values, _si_unit, colour, line))) in
            parts.iter().zip(panels).enumerate()
        {
            let (head, area) = part.split_vertically(34);
            draw_centred(&head, name, super::draw::SUBTITLE_PX)?;
            let data_max = values
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            // The clearance line is drawn when the excursion reaches a quarter of it; below that
            // the axis fits the excursion and the clearance is written in the panel instead.
            let line_drawn = line.filter(|g| data_max >= 0.25 * g || data_max == 0.0);
            let vmax = data_max.max(line_drawn.unwrap_or(0.0));
            let (scale, unit_s) = self.panel_scale(k, vmax);
            let x1 = if vmax > 0.0 { 1.08 * vmax * scale } else { 1.0 };
            let y_area = if k == 0 { Y_LABEL_AREA } else { 40 };
            let mut chart = ChartBuilder::on(&area)
                .margin_top(6)
                .margin_right(24)
                .y_label_area_size(y_area)
                .x_label_area_size(X_LABEL_AREA)
                .build_cartesian_2d(0.0..x1, y0..y1)
                .map_err(de)?;
            let xf = move |v: &f64| fmt_tick(*v, x1);
            let dspan = d1 - d0;
            let yf = move |v: &f64| {
                if k == 0 {
                    fmt_tick(-*v, dspan)
                } else {
                    String::new()
                }
            };
            let mut mesh = chart.configure_mesh();
            mesh.bold_line_style(super::draw::GRID.stroke_width(1))
                .light_line_style(TRANSPARENT)
                .axis_style(BLACK.stroke_width(1))
                .set_all_tick_mark_size(super::draw::TICK_MARK)
                .label_style(text(TICK_PX))
                .axis_desc_style(text(DESC_PX))
                .x_desc(format!("[{unit_s}]"))
                .x_labels(5)
                .y_labels(10)
                .x_label_formatter(&xf)
                .y_label_formatter(&yf);
            if k == 0 {
                mesh.y_desc(format!("depth [{du}]"));
            }
            mesh.draw().map_err(de)?;
            if let (Some(g), None) = (line, line_drawn) {
                let (gs, gu) = self.panel_scale(k, g);
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at((x1, y1))
                            + Text::new(
                                format!("wall at g_c = {} {gu}, off scale →", fmt_sig(g * gs, 3)),
                                (-8, 8),
                                text(TICK_PX).color(&RED).pos(
                                    plotters::style::text_anchor::Pos::new(
                                        plotters::style::text_anchor::HPos::Right,
                                        plotters::style::text_anchor::VPos::Top,
                                    ),
                                ),
                            ),
                    ))
                    .map_err(de)?;
            }
            if let Some(g) = line_drawn {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(g * scale, y0), (g * scale, y1)],
                        10,
                        6,
                        RED.stroke_width(2),
                    ))
                    .map_err(de)?;
            }
            let pts: Vec<(f64, f64)> = depth
                .iter()
                .zip(values.iter())
                .filter(|(d, v)| v.is_finite() && -**d >= y0 && -**d <= y1)
                .map(|(d, v)| (v * scale, -d))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(3)))
                .map_err(de)?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(de)?;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y0), (x1, y1)],
                    BLACK.stroke_width(1),
                )))
                .map_err(de)?;
        }
        Ok(())
    }
}
