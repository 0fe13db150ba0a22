//! Bit speed, top speed, WOB and TOB against time (the paper's Figs. 3, 4 and 6): four panels
//! stacked on a shared time axis, the whole run on the left and its last 10 s on the right.

use super::Figure;
use super::data::RunOutput;
use super::draw::{
    BLUE, Curve, DrawResult, GREEN, ORANGE, Panel, RED, Stroke, columns, draw_columns, draw_titles,
    fmt_secs,
};
use crate::case::units::DisplayUnits;
use plotters::coord::Shift;
use plotters::prelude::*;

/// File stem.
pub const NAME: &str = "time_response";
/// Size [px].
pub const SIZE: (u32, u32) = (1600, 1300);

/// The figure.
#[derive(Debug, Clone)]
pub struct TimeResponse<'a> {
    run: &'a RunOutput,
    zoom_s: f64,
    units: DisplayUnits,
}

impl<'a> TimeResponse<'a> {
    /// The figure of `run`, zoomed on its last `zoom_s` seconds on the right.
    pub fn new(run: &'a RunOutput, zoom_s: f64) -> Self {
        Self {
            run,
            zoom_s,
            units: DisplayUnits::Si,
        }
    }

    /// The same figure with its axes in `units` (SI by default).
    pub fn with_units(mut self, units: DisplayUnits) -> Self {
        self.units = units;
        self
    }

    /// The four panels (bit speed, top speed, WOB, TOB), in the figure's units.
    pub fn panels(&self) -> Result<Vec<Panel<'a>>, String> {
        let series = &self.run.series;
        let col = |name: &str| series.col(name).map_err(|e| e.to_string());
        let t = col("time_s")?;
        let curve = |y: &[f64], scale: f64, colour: RGBColor| Curve {
            t,
            y: y.iter().map(|v| v * scale).collect(),
            colour,
            alpha: 1.0,
            width: 2,
            stroke: Stroke::Solid,
        };
        let focus = self.run.summary.windows.last().map(|w| (w.t0, w.t1));
        let u = self.units;
        let events = set_point_events_in(&self.run.summary.set_point_changes, u);
        let panel = |desc: String, c| Panel {
            y_desc: desc,
            bands: Vec::new(),
            curves: vec![c],
            focus,
            events: events.iter().map(|(t, _)| (*t, String::new())).collect(),
        };
        let (ws, wu) = u.speed_axis();
        let (fs, fu) = u.force_axis();
        let (ts, tu) = u.torque_axis();
        let mut panels = vec![
            panel(
                format!("bit speed [{wu}]"),
                curve(col("bit_speed_rad_s")?, ws, BLUE),
            ),
            panel(
                format!("top speed [{wu}]"),
                curve(col("top_speed_rad_s")?, ws, ORANGE),
            ),
            panel(format!("WOB [{fu}]"), curve(col("wob_n")?, fs, GREEN)),
            panel(format!("TOB [{tu}]"), curve(col("tob_nm")?, ts, RED)),
        ];
        // The set points are named once, in the top panel.
        panels[0].events = events;
        Ok(panels)
    }
}

/// The verdict line of the last window of a run's summary.
pub fn verdict_line(run: &RunOutput) -> String {
    verdict_line_in(run, DisplayUnits::Si)
}

/// [`verdict_line`] with the bit speed in `units`.
pub fn verdict_line_in(run: &RunOutput, units: DisplayUnits) -> String {
    let s = &run.summary;
    let (ws, wu) = units.speed_axis();
    let mut line = match s.windows.last() {
        Some(w) => {
            let period = match (w.period_s, w.cycles) {
                (Some(p), Some(c)) => format!(", period {p:.2} s ({c:.1} cycles)"),
                _ => ", no period".to_string(),
            };
            format!(
                "window {}–{} s: {}, SSI = {:.3}, bit speed {:.2}…{:.2} {wu}{}",
                fmt_secs(w.t0),
                fmt_secs(w.t1),
                if w.stick_slip {
                    "STICK-SLIP"
                } else {
                    "no stick-slip"
                },
                w.ssi.map_or(f64::NAN, |s| s),
                w.bit_speed.min * ws,
                w.bit_speed.max * ws,
                period
            )
        }
        None => "no window metrics".to_string(),
    };
    if s.status != "ok" {
        line.push_str(&format!(" — run {}", s.status));
        if let Some(d) = &s.divergence {
            line.push_str(&format!(
                " at t = {} s ({})",
                fmt_secs(d.time_s),
                d.quantity
            ));
        }
    }
    line
}

/// Vertical lines at set-point changes, labelled with the set points from then on.
pub fn set_point_events(changes: &[crate::output::files::SetPointChange]) -> Vec<(f64, String)> {
    set_point_events_in(changes, DisplayUnits::Si)
}

/// [`set_point_events`] with ω_d in `units`.
pub fn set_point_events_in(
    changes: &[crate::output::files::SetPointChange],
    units: DisplayUnits,
) -> Vec<(f64, String)> {
    let (ws, wu) = units.speed_axis();
    changes
        .iter()
        .map(|c| {
            (
                c.time_s,
                format!(
                    "set points: ω_d = {} {wu}, r_h = {}",
                    crate::output::format::fmt_sig(c.desired_speed_rad_s * ws, 4),
                    crate::output::format::fmt_sig(c.hook_load_ratio, 4)
                ),
            )
        })
        .collect()
}

impl Figure for TimeResponse<'_> {
    fn name(&self) -> &'static str {
        NAME
    }

    fn caption(&self) -> String {
        format!(
            "Bit speed, top speed, weight on bit and torque on bit against time (cf. the paper's \
             Figs. 3, 4, 6); right: the last {} s.",
            fmt_secs(self.zoom_s)
        )
    }

    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, vector: bool) -> DrawResult {
        let t = self.run.series.col("time_s").map_err(|e| e.to_string())?;
        let panels = self.panels()?;
        let title = format!("{} — bit and top speed, WOB, TOB", self.run.summary.title);
        let body = draw_titles(root, &title, &verdict_line_in(self.run, self.units))?;
        let body = body.margin(4, 4, 8, 8);
        draw_columns(&body, &panels, &columns(t, self.zoom_s), vector)?;
        Ok(())
    }
}
