//! Figures of `drillsim run --plots`, `drillsim mc --plots` and `drillsim plot DIR`: each file
//! exists, decodes as an image of the expected size, and is not blank.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn drillsim(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("drillsim starts");
    assert!(
        out.status.success(),
        "drillsim {args:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn example(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/qiu-yang-2013")
        .join(name)
        .display()
        .to_string()
}

/// Luminance variance and the share of clearly coloured pixels of a PNG, with its size.
struct PixelStats {
    width: u32,
    height: u32,
    variance: f64,
    coloured: f64,
}

fn pixel_stats(path: &Path) -> PixelStats {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{} does not decode as an image: {e}", path.display()))
        .to_rgb8();
    let (width, height) = img.dimensions();
    let n = (width as f64) * (height as f64);
    let (mut sum, mut sum2, mut coloured) = (0.0, 0.0, 0usize);
    for p in img.pixels() {
        let [r, g, b] = p.0;
        let y = 0.299 * r as f64 + 0.587 * g as f64 + 0.114 * b as f64;
        sum += y;
        sum2 += y * y;
        let (hi, lo) = (r.max(g).max(b), r.min(g).min(b));
        if hi - lo > 60 {
            coloured += 1;
        }
    }
    let mean = sum / n;
    PixelStats {
        width,
        height,
        variance: sum2 / n - mean * mean,
        coloured: coloured as f64 / n,
    }
}

/// Checks `dir/plots/NAME.{png,svg}` for every `(NAME, width, height)`.
fn check_figures(dir: &Path, expected: &[(&str, u32, u32)]) {
    let plots = dir.join("plots");
    for &(name, w, h) in expected {
        let png = plots.join(format!("{name}.png"));
        assert!(png.is_file(), "{} is missing", png.display());
        let s = pixel_stats(&png);
        assert_eq!(
            (s.width, s.height),
            (w, h),
            "{} has the wrong size",
            png.display()
        );
        assert!(
            s.variance > 200.0,
            "{} looks blank: luminance variance {:.1}",
            png.display(),
            s.variance
        );
        assert!(
            s.coloured > 0.004,
            "{} has almost no data drawn: {:.4} % coloured pixels",
            png.display(),
            100.0 * s.coloured
        );

        let svg = plots.join(format!("{name}.svg"));
        let text = std::fs::read_to_string(&svg)
            .unwrap_or_else(|e| panic!("{} is missing: {e}", svg.display()));
        assert!(
            text.trim_start().starts_with("<svg") || text.trim_start().starts_with("<?xml"),
            "{} is not an SVG document",
            svg.display()
        );
        assert!(
            text.contains(&format!("width=\"{w}\"")) && text.contains(&format!("height=\"{h}\"")),
            "{} does not declare {w}×{h}",
            svg.display()
        );
        assert!(
            text.contains("<polyline") || text.contains("<rect"),
            "{} draws nothing",
            svg.display()
        );
        assert!(
            text.trim_end().ends_with("</svg>"),
            "{} is cut short",
            svg.display()
        );
        // No partial files left behind.
        assert!(!plots.join(format!("{name}.partial.png")).exists());
        assert!(!plots.join(format!("{name}.partial.svg")).exists());
    }
}

const RUN_FIGURES: [(&str, u32, u32); 3] = [
    ("time_response", 1600, 1300),
    ("stress_heatmap", 1500, 820),
    ("bit_trajectory", 1000, 1060),
];

const MC_FIGURES: [(&str, u32, u32); 5] = [
    ("mc_paths", 2100, 1300),
    ("mc_bit_speed", 1600, 900),
    ("mc_axial", 1600, 900),
    ("mc_lateral_y", 1600, 900),
    ("mc_lateral_z", 1600, 900),
];

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn run_with_plots_then_plot_dir_draws_every_run_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let dir: PathBuf = tmp.path().join("run");
    let out = drillsim(&["run", "--duration", "4", "--out", &s(&dir), "--plots"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("3 figures"),
        "run --plots should say what it drew:\n{stdout}"
    );
    check_figures(&dir, &RUN_FIGURES);

    // `drillsim plot DIR` redraws them from the folder alone.
    for (name, _, _) in RUN_FIGURES {
        std::fs::remove_file(dir.join("plots").join(format!("{name}.png"))).unwrap();
    }
    let out = drillsim(&["plot", &s(&dir)]);
    assert!(
        out.stderr.is_empty(),
        "plot must stay quiet when stderr is not a terminal, got:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    check_figures(&dir, &RUN_FIGURES);
}

#[test]
fn mc_with_plots_and_plot_dir_with_reference_draw_every_mc_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let mc = tmp.path().join("mc");
    let reference = tmp.path().join("ref");
    drillsim(&[
        "mc",
        "--samples",
        "4",
        "--duration",
        "2",
        "--keep-paths",
        "3",
        "--threads",
        "2",
        "--out",
        &s(&mc),
        "--plots",
    ]);
    check_figures(&mc, &MC_FIGURES);

    // The deterministic run of the same case, drawn under the paths.
    drillsim(&[
        "run",
        &example("mc-s0-200.toml"),
        "--duration",
        "2",
        "--out",
        &s(&reference),
    ]);
    let out = drillsim(&["plot", &s(&mc), "--reference", &s(&reference)]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("5 figures"));
    check_figures(&mc, &MC_FIGURES);
}

#[test]
fn mc_without_kept_paths_skips_only_the_path_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let mc = tmp.path().join("mc");
    drillsim(&[
        "mc",
        "--samples",
        "3",
        "--duration",
        "1",
        "--threads",
        "1",
        "--out",
        &s(&mc),
    ]);
    drillsim(&["plot", &s(&mc)]);
    check_figures(&mc, &MC_FIGURES[1..]);
    assert!(!mc.join("plots/mc_paths.png").exists());
}

#[test]
fn plot_and_report_refuse_a_time_series_cut_short_at_a_line_end() {
    // A finished 2-s run, then its timeseries.csv cut after 30 of its rows (whole lines, so the
    // CSV itself reads cleanly): both commands must refuse it, exit 2, name the file and the
    // time it ends at, and write nothing; the whole file plots.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    drillsim(&["run", "--duration", "2", "--out", &s(&dir)]);
    let path = dir.join("timeseries.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() > 40, "rows: {}", lines.len());
    let cut: String = lines[..31].iter().map(|l| format!("{l}\n")).collect();
    let last_time = lines[30].split(',').next().unwrap().parse::<f64>().unwrap();
    std::fs::write(&path, cut).unwrap();
    for cmd in ["plot", "report"] {
        let out = Command::new(env!("CARGO_BIN_EXE_drillsim"))
            .args([cmd, &s(&dir)])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{cmd}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("timeseries.csv") && err.contains("cut short"),
            "{cmd}: the message names the file and says why: {err}"
        );
        assert!(
            err.contains(&format!("t = {last_time} s")),
            "{cmd}: the message gives where it ends ({last_time}): {err}"
        );
    }
    assert!(!dir.join("plots").exists() && !dir.join("report.html").exists());
    std::fs::write(&path, &text).unwrap();
    drillsim(&["plot", &s(&dir)]);
}

#[test]
fn plot_refuses_a_folder_that_is_not_an_output() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(["plot", &s(tmp.path())])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("summary.json"),
        "message should name the file: {err}"
    );
}

#[test]
fn bundled_font_is_used_without_system_fonts() {
    // The library registers the embedded DejaVu Sans; drawing text into a buffer must not need
    // any font installed on the machine.
    use plotters::prelude::*;
    drillsim::plot::draw::register_font();
    let mut buf = vec![255u8; 200 * 60 * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (200, 60)).into_drawing_area();
        root.draw_text("ω = 15 rad/s", &drillsim::plot::draw::text(24.0), (5, 15))
            .unwrap();
        root.present().unwrap();
    }
    let dark = buf.chunks(3).filter(|p| p[0] < 128).count();
    assert!(dark > 100, "text was not rasterised ({dark} dark pixels)");
}

/// A run that diverges before its second output row and a Monte Carlo whose first sample diverges
/// still get a report that says so (no figures to draw, no window figures).
#[test]
fn reports_of_runs_that_diverged_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("examples/qiu-yang-2013/stick-slip-15.toml"),
    )
    .unwrap()
    .replace("clearance_m = 0.05", "clearance_m = 1e-7")
    .replace(
        "# wall_stiffness_n_m omitted: k_w = k_c of the rock",
        "wall_stiffness_n_m = 1e14",
    );
    let case = dir.path().join("stiff-wall.toml");
    std::fs::write(&case, text).unwrap();
    let bin = env!("CARGO_BIN_EXE_drillsim");
    let run_dir = dir.path().join("run");
    let mc_dir = dir.path().join("mc");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).output().unwrap();
    let o = run(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        run_dir.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let o = run(&[
        "mc",
        "--samples",
        "3",
        "--duration",
        "1",
        "--s0",
        "1e300",
        "--out",
        mc_dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    for (d, extra) in [
        (&run_dir, vec!["--case", case.to_str().unwrap()]),
        (&mc_dir, vec![]),
    ] {
        let mut args = vec!["report", d.to_str().unwrap()];
        args.extend(extra);
        let o = run(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let html = std::fs::read_to_string(d.join("report.html")).unwrap();
        assert!(html.contains("diverged"), "{}", d.display());
    }
}

/// Every integrator's output folder can be plotted and reported (the adaptive one has no fixed
/// stability limit: `dt_max_s` is null).
#[test]
fn reports_of_every_integrator() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_drillsim");
    for integrator in ["paper", "central", "dopri45"] {
        let out = dir.path().join(integrator);
        let o = Command::new(bin)
            .args([
                "run",
                "--duration",
                "2",
                "--integrator",
                integrator,
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{integrator}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let o = Command::new(bin)
            .args(["report", out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{integrator}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let html = std::fs::read_to_string(out.join("report.html")).unwrap();
        assert!(html.contains(integrator), "{integrator}");
    }
}

fn rgb(path: &Path) -> image::RgbImage {
    image::open(path).unwrap().to_rgb8()
}

fn summary_of(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// `map --plots` and `plot DIR` on a map folder draw the SSI heat map (issue 8 item 5).
#[test]
fn map_folders_get_a_stability_map_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("map");
    let out = drillsim(&[
        "map",
        "--integrator",
        "central",
        "--speeds",
        "10:30:3",
        "--hook-load-ratios",
        "0.6:0.8:2",
        "--duration",
        "2",
        "--threads",
        "2",
        "--out",
        &s(&dir),
        "--plots",
    ]);
    // The message names where the figures are, not the staging folder they were drawn in.
    let said = format!(
        "1 figures (PNG and SVG) in {}:",
        dir.join("plots").display()
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(&said), "{stdout}");
    check_figures(&dir, &[("stability_map", 1400, 900)]);
    std::fs::remove_dir_all(dir.join("plots")).unwrap();
    drillsim(&["plot", &s(&dir)]);
    check_figures(&dir, &[("stability_map", 1400, 900)]);
    // The cell of the highest SSI takes the top colour of the scale (viridis yellow), the
    // others darker ones; a 3 × 2 grid on about 1000 × 650 px gives cells of ~300 × 300 px.
    let img = rgb(&dir.join("plots/stability_map.png"));
    let top = img.pixels().filter(|p| p.0 == [253, 231, 37]).count();
    assert!(top > 20_000, "{top} pixels of the top colour");
}

/// `plot` on one part of a split Monte Carlo run says to merge first, with status 2.
#[test]
fn plot_refuses_a_part_folder_and_says_to_merge_first() {
    let tmp = tempfile::tempdir().unwrap();
    let part = tmp.path().join("part1");
    drillsim(&[
        "mc",
        "--samples",
        "32",
        "--part",
        "1/2",
        "--duration",
        "0.2",
        "--threads",
        "1",
        "--out",
        &s(&part),
    ]);
    let out = Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(["plot", &s(&part)])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("merge the parts first")
            && err.contains("drillsim mc-merge")
            && err.contains("1/2"),
        "{err}"
    );
    assert!(!part.join("plots").exists());
}

/// The whole-run top-speed panel is scaled to the metrics window, not to the start-up spike
/// (which is marked as off scale), and the trajectory headline reports the window's maximum
/// (issue 8 item 7).
#[test]
fn time_panels_fit_the_window_and_the_trajectory_reports_its_maximum() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    drillsim(&["run", "--duration", "20", "--out", &s(&dir), "--plots"]);
    let img = rgb(&dir.join("plots/time_response.png"));
    // Orange is the top-speed curve only; in the left (whole-run) column, past the first 5 %
    // of the time axis, the curve (±0.1 rad/s around 14.9) must span much of the panel's
    // ~250 px height, not the few rows it gets when the axis spans the 7–18 rad/s spike.
    let (w, h) = img.dimensions();
    let orange: Vec<(u32, u32)> = (0..h)
        .flat_map(|y| (0..w / 2).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let [r, g, b] = img.get_pixel(x, y).0;
            r > 200 && (90..150).contains(&g) && b < 60
        })
        .collect();
    let x0 = orange.iter().map(|p| p.0).min().unwrap();
    let x1 = orange.iter().map(|p| p.0).max().unwrap();
    let cut = x0 + (x1 - x0) / 20;
    let mut rows: Vec<u32> = orange.iter().filter(|p| p.0 > cut).map(|p| p.1).collect();
    rows.sort();
    rows.dedup();
    assert!(rows.len() > 120, "top speed spans {} rows", rows.len());
    let svg = std::fs::read_to_string(dir.join("plots/time_response.svg")).unwrap();
    assert!(svg.contains("off scale"), "the clipped spike is marked");

    let summary = summary_of(&dir);
    let window_max = summary["windows"][0]["max_lateral_m"].as_f64().unwrap();
    let svg = std::fs::read_to_string(dir.join("plots/bit_trajectory.svg")).unwrap();
    let expected = format!(
        "= {} mm in the window 10–20 s (whole run 0–20 s:",
        drillsim::plot::draw::fmt_sig(window_max * 1e3, 3)
    );
    assert!(svg.contains(&expected), "headline should hold `{expected}`");
}

/// Set-point changes are drawn as vertical lines on the time figures (issue 8 item 7).
#[test]
fn set_point_changes_are_marked_on_the_time_figure() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    drillsim(&[
        "run",
        &example("speed-up-30.toml"),
        "--duration",
        "44",
        "--integrator",
        "central",
        "--dt",
        "auto",
        "--out",
        &s(&dir),
        "--plots",
    ]);
    let changes = &summary_of(&dir)["set_point_changes"];
    assert_eq!(changes[0]["time_s"], 40.0);
    assert_eq!(changes[0]["desired_speed_rad_s"], 30.0);
    let img = rgb(&dir.join("plots/time_response.png"));
    let (w, h) = img.dimensions();
    // The dashed event line is the only thing of its grey: one pixel column holds it through
    // the four panels.
    let grey = drillsim::plot::draw::EVENT_GREY;
    let tallest = (0..w / 2)
        .map(|x| {
            (0..h)
                .filter(|&y| img.get_pixel(x, y).0 == [grey.0, grey.1, grey.2])
                .count()
        })
        .max()
        .unwrap();
    assert!(tallest > 300, "event line of {tallest} px");
    let svg = std::fs::read_to_string(dir.join("plots/time_response.svg")).unwrap();
    assert!(svg.contains("set points: ω_d = 30 rad/s, r_h = 0.6"));
}
