//! Figures of `drillsim uq` (docs/model.md §20): histograms of the SSI and of the mean bit speed
//! over the runs, the most influential input against the SSI coloured by stick-slip, and (for
//! the Saltelli design) the first-order and total Sobol indices of the SSI with their bootstrap
//! intervals.

use super::Figure;
use super::draw::{
    BLUE, DESC_PX, DrawResult, GRID, LEGEND_PX, LegendMark, ORANGE, RED, TICK_PX, X_LABEL_AREA,
    Y_LABEL_AREA, de, draw_titles, fmt_sig, text,
};
use super::{PlotError, data::read_json};
use crate::uncertainty::files::UqSummary;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Histograms file stem.
pub const HIST_NAME: &str = "uq_histograms";
/// Scatter file stem.
pub const SCATTER_NAME: &str = "uq_scatter";
/// Sobol bar chart file stem.
pub const SOBOL_NAME: &str = "uq_sobol";

/// A `drillsim uq` folder: its summary and, from `samples.csv`, the runs of the statistics
/// (every sample, or the A and B rows of the Saltelli design).
#[derive(Debug, Clone)]
pub struct UqOutput {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: UqSummary,
    /// Input values, one vector per input.
    pub inputs: Vec<Vec<f64>>,
    /// SSI (NaN where undefined or diverged).
    pub ssi: Vec<f64>,
    /// Mean bit speed [rad/s] (NaN where diverged).
    pub mean_speed: Vec<f64>,
    /// Stick-slip flags.
    pub stick: Vec<bool>,
}

/// Reads a `drillsim uq` folder.
pub fn read_uq(dir: &Path, summary: serde_json::Value) -> Result<UqOutput, PlotError> {
    let summary_path = dir.join("summary.json");
    let summary: UqSummary =
        serde_json::from_value(summary).map_err(|e| PlotError::parse(&summary_path, e))?;
    let path = dir.join("samples.csv");
    let mut rd = csv::Reader::from_path(&path).map_err(|e| PlotError::io(&path, e))?;
    let headers = rd
        .headers()
        .map_err(|e| PlotError::parse(&path, e))?
        .clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| PlotError::MissingColumn {
                path: path.clone(),
                column: name.to_string(),
            })
    };
    let d = summary.context.inputs.len();
    let design = col("design")?;
    let input_cols: Vec<usize> = (0..d).map(|i| 3 + i).collect();
    let (ssi_c, speed_c, stick_c) = (
        col("ssi")?,
        col("bit_speed_mean_rad_s")?,
        col("stick_slip")?,
    );
    let mut out = UqOutput {
        dir: dir.to_path_buf(),
        summary,
        inputs: vec![Vec::new(); d],
        ssi: Vec::new(),
        mean_speed: Vec::new(),
        stick: Vec::new(),
    };
    let num = |s: &str| s.parse::<f64>().unwrap_or(f64::NAN);
    for rec in rd.records() {
        let rec = rec.map_err(|e| PlotError::parse(&path, e))?;
        if !matches!(&rec[design], "sample" | "A" | "B") {
            continue;
        }
        for (i, &c) in input_cols.iter().enumerate() {
            out.inputs[i].push(num(&rec[c]));
        }
        out.ssi.push(num(&rec[ssi_c]));
        out.mean_speed.push(num(&rec[speed_c]));
        out.stick.push(&rec[stick_c] == "1");
    }
    Ok(out)
}

/// Reads `summary.json` of `dir` as a uq summary if it is one.
pub fn is_uq_summary(value: &serde_json::Value) -> bool {
    value.get("format").and_then(|f| f.as_str()) == Some(crate::uncertainty::files::SUMMARY_FORMAT)
}

/// Reads `dir` if it is a uq folder.
pub fn try_read(dir: &Path) -> Option<Result<UqOutput, PlotError>> {
    let value = read_json(&dir.join("summary.json")).ok()?;
    is_uq_summary(&value).then(|| read_uq(dir, value))
}

fn title_of(s: &UqSummary) -> String {
    if s.context.title.is_empty() {
        "uncertain parameters".into()
    } else {
        s.context.title.clone()
    }
}

fn subtitle_of(s: &UqSummary) -> String {
    let p = &s.p_stick_slip;
    format!(
        "{} runs, window {}–{} s; P(stick-slip) = {} (Wilson 95 % [{:.3}, {:.3}])",
        p.n,
        fmt_sig(s.context.window_s[0], 4),
        fmt_sig(s.context.window_s[1], 4),
        p.p.map_or("—".into(), |v| format!("{v:.3}")),
        p.wilson95[0],
        p.wilson95[1]
    )
}

/// The histograms of SSI and mean bit speed.
#[derive(Debug, Clone)]
pub struct UqHistograms<'a>(pub &'a UqOutput);

fn histogram<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    values: &[f64],
    label: &str,
    colour: RGBColor,
) -> DrawResult {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return Ok(());
    }
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let bins = ((v.len() as f64).sqrt().ceil() as usize).clamp(5, 40);
    let width = if hi > lo {
        (hi - lo) / bins as f64
    } else {
        1.0
    };
    let lo = if hi > lo { lo } else { lo - 0.5 * bins as f64 };
    let mut counts = vec![0u32; bins];
    for x in &v {
        let k = (((x - lo) / width) as usize).min(bins - 1);
        counts[k] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64 * 1.1;
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(lo..lo + bins as f64 * width, 0.0..top)
        .map_err(de)?;
    chart
        .configure_mesh()
        .light_line_style(GRID)
        .bold_line_style(GRID)
        .label_style(text(TICK_PX))
        .axis_desc_style(text(DESC_PX))
        .x_desc(label)
        .y_desc("runs")
        .draw()
        .map_err(de)?;
    chart
        .draw_series(counts.iter().enumerate().map(|(k, &c)| {
            let x0 = lo + k as f64 * width;
            Rectangle::new(
                [(x0, 0.0), (x0 + width, c as f64)],
                colour.mix(0.8).filled(),
            )
        }))
        .map_err(de)?;
    Ok(())
}

impl Figure for UqHistograms<'_> {
    fn name(&self) -> &'static str {
        HIST_NAME
    }
    fn caption(&self) -> String {
        "Histograms over the uncertain-parameter runs of the stick-slip severity SSI and of the \
         mean bit speed in the metrics window."
            .into()
    }
    fn size(&self) -> (u32, u32) {
        (1400, 700)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, _vector: bool) -> DrawResult {
        let s = &self.0.summary;
        let body = draw_titles(root, &title_of(s), &subtitle_of(s))?;
        let (w, _) = body.dim_in_pixel();
        let (left, right) = body.split_horizontally(w / 2);
        histogram(
            &left,
            &self.0.ssi,
            "SSI = (max − min)/(2 mean) of bit speed",
            BLUE,
        )?;
        histogram(&right, &self.0.mean_speed, "mean bit speed [rad/s]", ORANGE)?;
        Ok(())
    }
}

/// The most influential input against the SSI, coloured by stick-slip.
#[derive(Debug, Clone)]
pub struct UqScatter<'a>(pub &'a UqOutput, pub usize);

impl<'a> UqScatter<'a> {
    /// The scatter of the summary's most influential input (the first input if none).
    pub fn new(out: &'a UqOutput) -> Self {
        let s = &out.summary;
        let i = s
            .most_influential_on_ssi
            .as_ref()
            .and_then(|m| s.context.inputs.iter().position(|u| &u.path == m))
            .unwrap_or(0);
        Self(out, i)
    }
}

impl Figure for UqScatter<'_> {
    fn name(&self) -> &'static str {
        SCATTER_NAME
    }
    fn caption(&self) -> String {
        format!(
            "SSI against the most influential uncertain input, `{}`; red: the run stick-slips \
             (bit speed below 0.1 ω_d), blue: it does not.",
            self.0.summary.context.inputs[self.1].path
        )
    }
    fn size(&self) -> (u32, u32) {
        (1200, 800)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, _vector: bool) -> DrawResult {
        let (o, i) = (self.0, self.1);
        let s = &o.summary;
        let body = draw_titles(root, &title_of(s), &subtitle_of(s))?;
        let (legend, body) = body.split_vertically(40);
        super::draw::draw_legend(
            &legend,
            &[
                (LegendMark::Box(RED, 1.0), "stick-slip".to_string()),
                (LegendMark::Box(BLUE, 1.0), "no stick-slip".to_string()),
            ],
        )?;
        let pts: Vec<(f64, f64, bool)> = (0..o.ssi.len())
            .filter(|&k| o.ssi[k].is_finite() && o.inputs[i][k].is_finite())
            .map(|k| (o.inputs[i][k], o.ssi[k], o.stick[k]))
            .collect();
        let (x0, x1) = super::draw::padded_range(pts.iter().map(|p| p.0));
        let (y0, y1) = super::draw::padded_range(pts.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(&body)
            .margin(14)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(de)?;
        chart
            .configure_mesh()
            .light_line_style(GRID)
            .bold_line_style(GRID)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .x_desc(s.context.inputs[i].path.as_str())
            .y_desc("SSI")
            .draw()
            .map_err(de)?;
        chart
            .draw_series(pts.iter().map(|&(x, y, st)| {
                Circle::new((x, y), 4, if st { RED } else { BLUE }.mix(0.8).filled())
            }))
            .map_err(de)?;
        Ok(())
    }
}

/// First-order and total Sobol indices of the SSI with bootstrap intervals.
#[derive(Debug, Clone)]
pub struct UqSobol<'a>(pub &'a UqOutput);

impl Figure for UqSobol<'_> {
    fn name(&self) -> &'static str {
        SOBOL_NAME
    }
    fn caption(&self) -> String {
        "Sobol indices of the SSI: first order S (Saltelli 2010, blue) and total S_T (Jansen, \
         orange) of each uncertain input, with bootstrap 95 % intervals."
            .into()
    }
    fn size(&self) -> (u32, u32) {
        (1200, 800)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>, _vector: bool) -> DrawResult {
        let s = &self.0.summary;
        let Some(ssi) = s
            .sobol
            .as_ref()
            .and_then(|v| v.iter().find(|o| o.output == "ssi"))
        else {
            return Err("the summary has no Sobol indices of the SSI".into());
        };
        let body = draw_titles(
            root,
            &title_of(s),
            &format!(
                "Sobol indices of the SSI over {} Saltelli rows",
                ssi.indices.rows
            ),
        )?;
        let (legend, body) = body.split_vertically(40);
        super::draw::draw_legend(
            &legend,
            &[
                (LegendMark::Box(BLUE, 1.0), "first order S".to_string()),
                (LegendMark::Box(ORANGE, 1.0), "total S_T".to_string()),
            ],
        )?;
        let d = s.context.inputs.len();
        let hi = ssi
            .indices
            .first
            .iter()
            .chain(&ssi.indices.total)
            .flat_map(|e| [e.value, e.ci95[1]])
            .flatten()
            .fold(1.0_f64, f64::max);
        let lo = ssi
            .indices
            .first
            .iter()
            .flat_map(|e| [e.value, e.ci95[0]])
            .flatten()
            .fold(0.0_f64, f64::min);
        let names: Vec<String> = s.context.inputs.iter().map(|u| u.path.clone()).collect();
        let xf = |v: &f64| {
            let k = v.round();
            if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
                names[k as usize].clone()
            } else {
                String::new()
            }
        };
        let mut chart = ChartBuilder::on(&body)
            .margin(14)
            .x_label_area_size(X_LABEL_AREA)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(-0.5..d as f64 - 0.5, lo..hi * 1.05)
            .map_err(de)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(GRID)
            .bold_line_style(GRID)
            .label_style(text(TICK_PX))
            .axis_desc_style(text(DESC_PX))
            .x_labels(d.max(2))
            .x_label_formatter(&xf)
            .y_desc("Sobol index")
            .draw()
            .map_err(de)?;
        for (k, (list, colour, off)) in [
            (&ssi.indices.first, BLUE, -0.2),
            (&ssi.indices.total, ORANGE, 0.2),
        ]
        .into_iter()
        .enumerate()
        {
            let _ = k;
            for (i, e) in list.iter().enumerate() {
                let x = i as f64 + off;
                if let Some(v) = e.value {
                    chart
                        .draw_series(std::iter::once(Rectangle::new(
                            [(x - 0.17, 0.0), (x + 0.17, v)],
                            colour.mix(0.85).filled(),
                        )))
                        .map_err(de)?;
                }
                if let [Some(a), Some(b)] = e.ci95 {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(x, a), (x, b)],
                            BLACK.stroke_width(2),
                        )))
                        .map_err(de)?;
                    for y in [a, b] {
                        chart
                            .draw_series(std::iter::once(PathElement::new(
                                vec![(x - 0.05, y), (x + 0.05, y)],
                                BLACK.stroke_width(2),
                            )))
                            .map_err(de)?;
                    }
                }
            }
        }
        let _ = LEGEND_PX;
        Ok(())
    }
}
