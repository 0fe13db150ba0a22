//! `drillsim plot DIR`: the figures of a finished output folder, as PNG and SVG in `DIR/plots/`.

use super::CliError;
use clap::Args;
use drillsim::plot::{PlotError, PlotOptions, WrittenFigure, plot_output, read_output};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Arguments of `drillsim plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Output folder of `drillsim run` (summary.json + timeseries.csv) or `drillsim mc`
    /// (summary.json + stats.csv [+ paths.csv]).
    pub dir: PathBuf,
    /// A deterministic run (its output folder or timeseries.csv) drawn under the Monte Carlo
    /// sample paths.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Length of the zoomed right-hand column: the last ZOOM seconds of the run.
    #[arg(long, default_value_t = 10.0)]
    pub zoom: f64,
    /// Units of the figure axes (and of the report's tables): `field` gives rpm, klbf, kft·lbf,
    /// ft for depths and inches for displacements and clearances; the files stay SI.
    #[arg(long, value_enum, default_value_t = super::UnitsArg::Si)]
    pub units: super::UnitsArg,
}

impl PlotArgs {
    /// The library's options, checked.
    pub fn options(&self) -> Result<PlotOptions, CliError> {
        if !(self.zoom.is_finite() && self.zoom > 0.0) {
            return Err(super::input_error(format!(
                "--zoom = {}: must be a finite number of seconds > 0",
                self.zoom
            )));
        }
        Ok(PlotOptions {
            reference: self.reference.clone(),
            zoom_s: self.zoom,
            units: self.units.into(),
        })
    }
}

/// Exit status of a plotting failure: 2 for a folder or file that is not what it should be, 1
/// for a failure to draw or write.
pub fn plot_error(e: PlotError) -> CliError {
    match e {
        PlotError::NotAnOutput { .. }
        | PlotError::PartialMonteCarlo { .. }
        | PlotError::Parse { .. }
        | PlotError::MissingColumn { .. } => CliError::Input(miette::miette!("{e}")),
        PlotError::Io { .. } | PlotError::Draw { .. } => CliError::Failure(miette::miette!("{e}")),
    }
}

/// A progress bar on a terminal; nothing in pipes and CI.
pub struct FigureProgress {
    bar: Option<ProgressBar>,
}

impl FigureProgress {
    /// A bar for `total` figures, if stderr is a terminal.
    pub fn new(total: usize, what: &str) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total as u64);
            let style = ProgressStyle::with_template(&format!(
                "{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {what} {{msg}}"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
            bar.set_style(style);
            bar
        });
        Self { bar }
    }

    /// One figure done.
    pub fn update(&self, done: usize, name: &str) {
        if let Some(bar) = &self.bar {
            bar.set_position(done as u64);
            bar.set_message(name.to_string());
        }
    }

    /// All done.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// Draws the figures of `dir` into `dir/plots/` with a progress bar on a terminal, and prints
/// what was written. `drillsim run --plots` and `drillsim mc --plots` call this after writing
/// their outputs.
pub fn write_plots(dir: &Path, opts: &PlotOptions) -> Result<Vec<WrittenFigure>, CliError> {
    write_plots_shown(dir, dir, opts)
}

/// [`write_plots`] into a staging folder `dir` that will become `shown` (the message names
/// `shown`, where the figures will be once the output is in place).
pub fn write_plots_shown(
    dir: &Path,
    shown: &Path,
    opts: &PlotOptions,
) -> Result<Vec<WrittenFigure>, CliError> {
    let output = read_output(dir).map_err(plot_error)?;
    let total = drillsim::plot::figure_names(&output).len();
    let progress = FigureProgress::new(total, "figures");
    let written = plot_output(&output, opts, &mut |done, _, name| {
        progress.update(done, name)
    });
    progress.finish();
    let written = written.map_err(plot_error)?;
    println!(
        "{} figures (PNG and SVG) in {}: {}",
        written.len(),
        shown.join("plots").display(),
        written
            .iter()
            .map(|w| w.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(written)
}

/// Runs `drillsim plot`.
pub fn run(args: PlotArgs) -> Result<(), CliError> {
    let opts = args.options()?;
    write_plots(&args.dir, &opts).map(|_| ())
}
