//! Torsional surface stress of every element against time as a heat map (the paper's Fig. 5):
//! element index (1 = top) down the side, time along the bottom, colour = `τₑ` with a colour bar.

use super::Figure;
use super::data::{RunOutput, Table};
use super::draw::{
    DESC_PX, DrawResult, TICK_PX, X_LABEL_AREA, Y_LABEL_AREA, de, draw_titles, fmt_tick,
    index_range, si_scale, text,
};
use plotters::coord::Shift;
use plotters::prelude::*;

/// File stem.
pub const NAME: &str = "stress_heatmap";
/// Size [px].
pub const SIZE: (u32, u32) = (1500, 820);

/// Time cells of the SVG version (the PNG uses one per pixel column).
const SVG_CELLS: usize = 360;

/// The `stress_eK_pa` columns of `series`, in element order, or `None` if there are none.
pub fn element_columns(series: &Table) -> Option<Vec<&[f64]>> {
    let mut cols = Vec::new();
    for k in 1.. {
        match series.col(&format!("stress_e{k}_pa")) {
            Ok(c) => cols.push(c),
            Err(_) => break,
        }
    }
    (!cols.is_empty()).then_some(cols)
}

/// Viridis, sampled at nine points.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// The colour of `x ∈ [0, 1]` (clamped) on the viridis map.
pub fn colour_map(x: f64) -> RGBColor {
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let s = x * (VIRIDIS.len() - 1) as f64;
    let i = (s.floor() as usize).min(VIRIDIS.len() - 2);
    let f = s - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let lerp = |p: u8, q: u8| (p as f64 + f * (q as f64 - p as f64)).round() as u8;
    RGBColor(lerp(a.0, b.0), lerp(a.1, b.1), lerp(a.2, b.2))
}

/// The figure.
#[derive(Debug, Clone)]
pub struct StressHeatmap<'a> {
    run: &'a RunOutput,
    time: &'a [f64],
    elements: Vec<&'a [f64]>,
}

impl<'a> StressHeatmap<'a> {
    /// The figure of `run`, or `None` if it has no stress columns.
    pub fn new(run: &'a RunOutput) -> Option<Self> {
        let time = run.series.col("time_s").ok()?;
        let elements = element_columns(&run.series)?;
        Some(Self {
            run,
            time,
            elements,
        })
    }
}

impl Figure for StressHeatmap<'_> {
    fn name(&self) -> &'static str {
        NAME
    }

    fn caption(&self) -> String {
        format!(
            "Torsional surface stress τₑ = G r_o (θu,2 − θu,1)/l of each of the {} elements \
             against time (cf. the paper's Fig. 5); element 1 is at the top, element {} at the bit.",
            self.elements.len(),
            self.elements.len()
        )
    }

    fn size(&self) -> (u32, u32) {
        SIZE
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, vector: bool) -> DrawResult {
        let n = self.elements.len();
        let t = self.time;
        let (t0, t1) = match (t.first(), t.last()) {
            (Some(&a), Some(&b)) if b > a => (a, b),
            _ => return Err("the time series has fewer than two rows".into()),
        };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for c in &self.elements {
            for &v in c.iter().filter(|v| v.is_finite()) {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !lo.is_finite() {
            lo = -1.0;
            hi = 1.0;
        }
        if hi - lo <= 0.0 {
            hi = lo + 1.0;
        }
        let (scale, unit) = si_scale(lo.abs().max(hi.abs()), "Pa");
        let title = format!(
            "{} — torsional surface stress of every element",
            self.run.summary.title
        );
        let subtitle = format!(
            "τ from {} to {} {unit}; {} elements, {} output times",
            fmt_tick(lo * scale, (hi - lo) * scale),
            fmt_tick(hi * scale, (hi - lo) * scale),
            n,
            t.len()
        );
        let body = draw_titles(root, &title, &subtitle)?.margin(6, 6, 8, 8);
        let (bw, _) = body.dim_in_pixel();
        let (main, bar) = body.split_horizontally(bw.saturating_sub(200));

        // The map.
        let mut chart = ChartBuilder::on(&main)
            .margin_top(10)
            .margin_right(16)
            .y_label_area_size(Y_LABEL_AREA)
            .x_label_area_size(X_LABEL_AREA)
            .build_cartesian_2d(t0..t1, -(n as f64 + 0.5)..-0.5)
            .map_err(de)?;
        let xspan = t1 - t0;
        let xf = move |v: &f64| fmt_tick(*v, xspan);
        let yf = |v: &f64| {
            let k = -v.round();
            if (v + k).abs() < 1e-6 && k >= 1.0 {
                format!("{k:.0}")
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .axis_style(BLACK.stroke_width(1))
            .set_all_tick_mark_size(super::draw::TICK_MARK)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .x_desc("time t [s]")
            .y_desc("element (1 = top, last = bit)")
            .x_labels(10)
            .y_labels(n.min(12))
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .draw()
            .map_err(de)?;
        let (px, _) = chart.plotting_area().get_pixel_range();
        let cells = if vector {
            SVG_CELLS
        } else {
            (px.end - px.start).max(1) as usize
        }
        .min(t.len());
        let mut rects = Vec::with_capacity(cells * n);
        for j in 0..cells {
            let a = t0 + (t1 - t0) * j as f64 / cells as f64;
            let b = t0 + (t1 - t0) * (j + 1) as f64 / cells as f64;
            let mut r = index_range(t, a, b);
            if r.is_empty() {
                // Nearest row.
                let i = r.start.min(t.len() - 1);
                r = i..i + 1;
            }
            for (k, c) in self.elements.iter().enumerate() {
                let vals = &c[r.clone()];
                let (sum, cnt) = vals
                    .iter()
                    .filter(|v| v.is_finite())
                    .fold((0.0, 0usize), |(s, m), &v| (s + v, m + 1));
                let mean = if cnt > 0 { sum / cnt as f64 } else { f64::NAN };
                let y = -((k + 1) as f64);
                let colour = if mean.is_finite() {
                    colour_map((mean - lo) / (hi - lo))
                } else {
                    RGBColor(255, 255, 255)
                };
                rects.push(Rectangle::new(
                    [(a, y - 0.5), (b, y + 0.5)],
                    colour.filled(),
                ));
            }
        }
        chart.draw_series(rects).map_err(de)?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(t0, -(n as f64 + 0.5)), (t1, -0.5)],
                BLACK.stroke_width(1),
            )))
            .map_err(de)?;

        // The colour bar.
        let (lo_s, hi_s) = (lo * scale, hi * scale);
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(10)
            .margin_right(70)
            .margin_left(8)
            .y_label_area_size(100)
            .x_label_area_size(X_LABEL_AREA)
            .build_cartesian_2d(0.0..1.0, lo_s..hi_s)
            .map_err(de)?;
        let yspan = hi_s - lo_s;
        let cf = move |v: &f64| fmt_tick(*v, yspan);
        let nf = |_: &f64| String::new();
        cb.configure_mesh()
            .disable_mesh()
            .axis_style(BLACK.stroke_width(1))
            .set_all_tick_mark_size(super::draw::TICK_MARK)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .y_desc(format!("τ [{unit}]"))
            .x_labels(0)
            .x_label_formatter(&nf)
            .y_label_formatter(&cf)
            .y_labels(8)
            .draw()
            .map_err(de)?;
        let steps = 200;
        cb.draw_series((0..steps).map(|i| {
            let a = lo_s + yspan * i as f64 / steps as f64;
            let b = lo_s + yspan * (i + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                colour_map((i as f64 + 0.5) / steps as f64).filled(),
            )
        }))
        .map_err(de)?;
        cb.draw_series(std::iter::once(Rectangle::new(
            [(0.0, lo_s), (1.0, hi_s)],
            BLACK.stroke_width(1),
        )))
        .map_err(de)?;
        Ok(())
    }
}
