//! Figures of a finished output folder (the paper's Figs. 3–18), as PNG and SVG in `DIR/plots/`.
//!
//! A deterministic run (`summary.json` + `timeseries.csv`) gives
//! - [`time_series`]: bit speed, top speed, WOB and TOB against time, stacked on a shared time axis,
//!   the whole run beside its last 10 s (Figs. 3, 4, 6);
//! - [`stress`]: the torsional surface stress of every element as a heat map (Fig. 5);
//! - [`trajectory`]: the bit's lateral trajectory `y = v` against `z = w` on equal axes (Figs. 7–8).
//!
//! A run with `--profile` also gives [`envelope`]: the largest lateral excursion (with the wall
//! clearance), wall contact force and bending stress of every node over the metrics window,
//! against depth.
//!
//! A stability map (`drillsim map`: `summary.json` with its points) gives [`map`]: SSI over table
//! speed and hook-load ratio as a heat map, stick-slip points marked. A Campbell folder
//! (`drillsim campbell --out`: `campbell.json`) gives [`campbell`]; a buckling folder
//! (`drillsim buckling --out`: `buckling.json`) gives [`buckling`]: the first buckling-mode shapes
//! against depth inside the borehole wall.
//!
//! A Monte Carlo run (`summary.json` + `stats.csv` [+ `paths.csv`]) gives, in [`monte_carlo`], the
//! kept sample paths against the ensemble mean (and, if given, a deterministic run) (Figs. 9–11),
//! and the mean and standard deviation of bit speed, axial, y and z displacement with ± standard
//! error bands (Figs. 12–18).
//!
//! A `drillsim uq` folder (`summary.json` + `samples.csv`) gives, in [`uncertainty`], histograms
//! of the SSI and the mean bit speed, the most influential input against the SSI coloured by
//! stick-slip and, for the Saltelli design, a bar chart of the Sobol indices of the SSI.
//!
//! Text uses DejaVu Sans, embedded in the binary and rasterised by `ab_glyph`: no system font
//! library is involved, so the figures look the same on every machine.

pub mod buckling;
pub mod campbell;
pub mod data;
pub mod draw;
pub mod envelope;
pub mod map;
pub mod monte_carlo;
pub mod stress;
pub mod time_series;
pub mod trajectory;
pub mod uncertainty;
pub mod units;

pub use data::{
    BucklingOutput, CampbellOutput, MapOutput, McOutput, Output, RunOutput, Table, read_output,
};

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Why figures could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The folder has no `summary.json`.
    #[error(
        "{dir} has no summary.json (nor campbell.json or buckling.json): not a finished drillsim output folder (run `drillsim run --out DIR`, `drillsim mc --out DIR`, `drillsim campbell --out DIR` or `drillsim buckling --out DIR` first)"
    )]
    NotAnOutput {
        /// The folder.
        dir: PathBuf,
    },
    /// The folder holds one part of a split Monte Carlo run, which has no statistics to draw.
    #[error(
        "{dir} holds part {part} of a split Monte Carlo run (`drillsim mc --part`), which has no \
         statistics of its own: merge the parts first (drillsim mc-merge PART_DIR... --out DIR) \
         and plot the merged folder"
    )]
    PartialMonteCarlo {
        /// The folder.
        dir: PathBuf,
        /// `K/P`.
        part: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A file could not be parsed.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A CSV file lacks a column.
    #[error("{path}: no column `{column}`")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
    },
    /// Drawing failed.
    #[error("drawing {figure}: {message}")]
    Draw {
        /// The figure.
        figure: String,
        /// What went wrong.
        message: String,
    },
}

impl PlotError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, e: impl std::fmt::Display) -> Self {
        PlotError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }

    /// A parse error in `path`.
    pub fn parse(path: &Path, e: impl std::fmt::Display) -> Self {
        PlotError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

/// Options of the figures.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotOptions {
    /// A deterministic run (its folder or its `timeseries.csv`) drawn under the Monte Carlo paths.
    pub reference: Option<PathBuf>,
    /// Length of the zoomed column at the end of the run [s] (the "last 10 s").
    pub zoom_s: f64,
    /// Units of the axes (`--units`); the files stay SI.
    pub units: crate::case::units::DisplayUnits,
}

impl Default for PlotOptions {
    fn default() -> Self {
        Self {
            reference: None,
            zoom_s: 10.0,
            units: crate::case::units::DisplayUnits::Si,
        }
    }
}

/// A figure written to disk.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenFigure {
    /// File stem (`time_response`, …).
    pub name: String,
    /// One-line caption naming the paper's figures it corresponds to.
    pub caption: String,
    /// The PNG file.
    pub png: PathBuf,
    /// The SVG file.
    pub svg: PathBuf,
    /// Width [px].
    pub width: u32,
    /// Height [px].
    pub height: u32,
}

/// A figure that can be drawn on any plotters backend.
pub trait Figure {
    /// File stem.
    fn name(&self) -> &'static str;
    /// One-line caption.
    fn caption(&self) -> String;
    /// Size [px].
    fn size(&self) -> (u32, u32);
    /// Draws the figure on `root` (already filled white); `vector` is true for SVG, where heat
    /// maps use coarser cells to keep the file small.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        vector: bool,
    ) -> draw::DrawResult;
}

/// Draws `fig` into `plots/NAME.png` and `plots/NAME.svg` (each via a temporary name).
pub fn render<F: Figure>(fig: &F, plots: &Path) -> Result<WrittenFigure, PlotError> {
    draw::register_font();
    let (w, h) = fig.size();
    let name = fig.name();
    let fail = |message: String| PlotError::Draw {
        figure: name.to_string(),
        message,
    };
    let png = plots.join(format!("{name}.png"));
    let svg = plots.join(format!("{name}.svg"));
    let png_tmp = plots.join(format!("{name}.partial.png"));
    let svg_tmp = plots.join(format!("{name}.partial.svg"));
    {
        let root = BitMapBackend::new(&png_tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        fig.draw(&root, false).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    std::fs::rename(&png_tmp, &png).map_err(|e| PlotError::io(&png, e))?;
    {
        let root = SVGBackend::new(&svg_tmp, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        fig.draw(&root, true).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    std::fs::rename(&svg_tmp, &svg).map_err(|e| PlotError::io(&svg, e))?;
    Ok(WrittenFigure {
        name: name.to_string(),
        caption: fig.caption(),
        png,
        svg,
        width: w,
        height: h,
    })
}

/// The figure stems a folder of this kind gets, in order.
pub fn figure_names(output: &Output) -> Vec<&'static str> {
    match output {
        Output::Run(r) if r.series.rows() < 2 => Vec::new(),
        Output::Run(r) => {
            let mut v = vec![time_series::NAME];
            if stress::element_columns(&r.series).is_some() {
                v.push(stress::NAME);
            }
            v.push(trajectory::NAME);
            if envelope::AlongStringEnvelope::new(r).is_some() {
                v.push(envelope::NAME);
            }
            v
        }
        Output::Map(_) => vec![map::NAME],
        Output::Campbell(_) => vec![campbell::NAME],
        Output::Buckling(_) => vec![buckling::NAME],
        Output::Uncertainty(u) => {
            let mut v = vec![uncertainty::HIST_NAME, uncertainty::SCATTER_NAME];
            if u.summary.sobol.is_some() {
                v.push(uncertainty::SOBOL_NAME);
            }
            v
        }
        Output::MonteCarlo(m) => {
            let mut v = Vec::new();
            if !m.paths.is_empty() {
                v.push(monte_carlo::PATHS_NAME);
            }
            v.extend(monte_carlo::Quantity::ALL.iter().map(|q| q.name()));
            v
        }
    }
}

/// Draws every figure of `output` into `output.dir()/plots/`; `progress(done, total, name)` is
/// called after each figure.
pub fn plot_output(
    output: &Output,
    opts: &PlotOptions,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Vec<WrittenFigure>, PlotError> {
    let plots = output.dir().join("plots");
    std::fs::create_dir_all(&plots).map_err(|e| PlotError::io(&plots, e))?;
    let total = figure_names(output).len();
    let mut written = Vec::with_capacity(total);
    let mut emit = |w: WrittenFigure, written: &mut Vec<WrittenFigure>| {
        progress(written.len() + 1, total, &w.name);
        written.push(w);
    };
    match output {
        // A run that diverged before its second output row has no curve to draw.
        Output::Run(run) if run.series.rows() < 2 => {}
        Output::Run(run) => {
            let fig = time_series::TimeResponse::new(run, opts.zoom_s).with_units(opts.units);
            emit(render(&fig, &plots)?, &mut written);
            if let Some(fig) = stress::StressHeatmap::new(run) {
                emit(render(&fig, &plots)?, &mut written);
            }
            let fig = trajectory::BitTrajectory::new(run)?.with_units(opts.units);
            emit(render(&fig, &plots)?, &mut written);
            if let Some(fig) = envelope::AlongStringEnvelope::new(run) {
                let fig = fig.with_units(opts.units);
                emit(render(&fig, &plots)?, &mut written);
            }
        }
        Output::Map(m) => {
            emit(render(&map::StabilityMap::new(m), &plots)?, &mut written);
        }
        Output::Campbell(c) => {
            let fig = campbell::CampbellFigure::new(&c.report);
            emit(render(&fig, &plots)?, &mut written);
        }
        Output::Buckling(b) => {
            let fig = buckling::BucklingModes::new(&b.file);
            emit(render(&fig, &plots)?, &mut written);
        }
        Output::Uncertainty(u) => {
            emit(render(&uncertainty::UqHistograms(u), &plots)?, &mut written);
            emit(
                render(&uncertainty::UqScatter::new(u), &plots)?,
                &mut written,
            );
            if u.summary.sobol.is_some() {
                emit(render(&uncertainty::UqSobol(u), &plots)?, &mut written);
            }
        }
        Output::MonteCarlo(mc) => {
            let reference = match &opts.reference {
                Some(p) => Some(data::read_reference(p)?),
                None => None,
            };
            if !mc.paths.is_empty() {
                let fig = monte_carlo::McPaths::new(mc, reference.as_ref(), opts.zoom_s)?
                    .with_units(opts.units);
                emit(render(&fig, &plots)?, &mut written);
            }
            for q in monte_carlo::Quantity::ALL {
                let fig = monte_carlo::McStats::new(mc, q, opts.zoom_s)?.with_units(opts.units);
                emit(render(&fig, &plots)?, &mut written);
            }
        }
    }
    Ok(written)
}

/// Reads the output folder `dir` and draws its figures into `dir/plots/`.
pub fn plot_dir(
    dir: &Path,
    opts: &PlotOptions,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Vec<WrittenFigure>, PlotError> {
    let output = read_output(dir)?;
    plot_output(&output, opts, progress)
}
