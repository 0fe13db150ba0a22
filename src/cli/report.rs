//! `drillsim report DIR`: `DIR/report.html`, one self-contained page with the case, the static
//! state, the window metrics, the verdict and every figure.

use super::CliError;
use super::plot::{FigureProgress, PlotArgs, plot_error};
use clap::Args;
use drillsim::case::{BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, Case, load_case_file, parse_case};
use drillsim::report::{CaseInfo, write_report};
use std::path::{Path, PathBuf};

/// Cases embedded in the binary, by the name their runs record in `summary.json`.
const EMBEDDED_CASES: [(&str, &str); 3] = [
    (BUILTIN_CASE_NAME, BUILTIN_CASE_TOML),
    (
        "qiu-yang-2013/mc-s0-200",
        include_str!("../../examples/qiu-yang-2013/mc-s0-200.toml"),
    ),
    (
        "qiu-yang-2013/mc-s0-2000",
        include_str!("../../examples/qiu-yang-2013/mc-s0-2000.toml"),
    ),
];

/// Arguments of `drillsim report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Figures: the output folder and its options.
    #[command(flatten)]
    pub plot: PlotArgs,
    /// The case file of the run, when the path recorded in summary.json does not reach it.
    #[arg(long)]
    pub case: Option<PathBuf>,
}

/// The case a folder's `summary.json` names: the given file, the recorded path, or an embedded
/// case of that name; `None` (with a note on stderr) when none of these can be read.
fn resolve_case(dir: &Path, given: Option<&PathBuf>) -> Result<Option<(Case, String)>, CliError> {
    if let Some(p) = given {
        let (case, source) =
            load_case_file(p).map_err(|e| CliError::Input(miette::Report::new(e)))?;
        return Ok(Some((case, source.text)));
    }
    let name = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("case").and_then(|c| c.as_str()).map(str::to_string));
    let Some(name) = name else {
        return Ok(None);
    };
    let path = Path::new(&name);
    if path.is_file()
        && let Ok((case, source)) = load_case_file(path)
    {
        return Ok(Some((case, source.text)));
    }
    if let Some((n, text)) = EMBEDDED_CASES.iter().find(|(n, _)| *n == name)
        && let Ok((case, _)) = parse_case(n, text)
    {
        return Ok(Some((case, text.to_string())));
    }
    eprintln!(
        "drillsim report: case `{name}` not found (give it with --case FILE); the report shows the \
         summary's values only"
    );
    Ok(None)
}

/// Runs `drillsim report`.
pub fn run(args: ReportArgs) -> Result<(), CliError> {
    let opts = args.plot.options()?;
    let dir = &args.plot.dir;
    let case = resolve_case(dir, args.case.as_ref())?;
    let info = case.as_ref().map(|(case, text)| CaseInfo { case, text });
    let total = drillsim::plot::read_output(dir)
        .map(|o| drillsim::plot::figure_names(&o).len())
        .map_err(plot_error)?;
    let progress = FigureProgress::new(total, "figures");
    let written = write_report(dir, &opts, info, &mut |done, _, name| {
        progress.update(done, name)
    });
    progress.finish();
    let path = written.map_err(plot_error)?;
    println!("report: {}", path.display());
    Ok(())
}
