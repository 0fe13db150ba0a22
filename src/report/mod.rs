//! `report.html`: one self-contained page for a finished output folder — the case, the static
//! state, the window metrics, the verdict (stick-slip or not, with SSI) and every figure, embedded
//! as base64 PNG data URIs, so the single file can be mailed or archived.
//!
//! The page needs no network and no other file. A small inline script marks `<body>` with
//! `data-images-loaded="N/M"` (images decoded / images in the page) once the page has loaded, for
//! automated checks in a browser.

use crate::case::Case;
use crate::case::units::DisplayUnits;
use crate::monte_carlo::files::McSummary;
use crate::output::files::{LimitsSummary, RunSummary, StaticSummary};
use crate::plot::data::{BucklingOutput, CampbellOutput, MapOutput, McOutput, Output, RunOutput};
use crate::plot::draw::{fmt_secs, fmt_sig, index_range, si_scale};
use crate::plot::{PlotError, PlotOptions, WrittenFigure, plot_output, read_output};
use base64::Engine;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The case a report describes: the parsed case and its TOML text.
#[derive(Debug, Clone, Copy)]
pub struct CaseInfo<'a> {
    /// The parsed case.
    pub case: &'a Case,
    /// Its TOML text.
    pub text: &'a str,
}

/// Desired table speed ω_d in force at `t` under the case's schedule [rad/s] (changes at or before
/// `t` applied in order).
pub fn desired_speed_at(case: &Case, t: f64) -> f64 {
    let mut w = case.operation.desired_speed_rad_s;
    for c in &case.operation.changes {
        if c.time_s <= t
            && let Some(v) = c.desired_speed_rad_s
        {
            w = v;
        }
    }
    w
}

/// Writes `dir/report.html` (drawing the figures into `dir/plots/` first); returns its path.
/// `progress(done, total, name)` is called after each figure.
pub fn write_report(
    dir: &Path,
    opts: &PlotOptions,
    case: Option<CaseInfo<'_>>,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<PathBuf, PlotError> {
    let output = read_output(dir)?;
    let figures = plot_output(&output, opts, progress)?;
    let html = render_html_in(&output, &figures, case, opts.units)?;
    let path = dir.join("report.html");
    let tmp = dir.join("report.html.partial");
    std::fs::write(&tmp, html).map_err(|e| PlotError::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| PlotError::io(&path, e))?;
    Ok(path)
}

/// Escapes text for HTML.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// `v` in `unit` with an SI prefix and four significant digits, e.g. `401.8 kN`.
pub fn si(v: f64, unit: &str) -> String {
    if !v.is_finite() {
        return format!("{v} {unit}");
    }
    if v == 0.0 {
        return format!("0 {unit}");
    }
    let prefixes: [(f64, &str); 7] = [
        (1e9, "G"),
        (1e6, "M"),
        (1e3, "k"),
        (1.0, ""),
        (1e-3, "m"),
        (1e-6, "µ"),
        (1e-9, "n"),
    ];
    let (p, name) = prefixes
        .iter()
        .find(|(p, _)| v.abs() >= *p)
        .copied()
        .unwrap_or((1e-9, "n"));
    format!("{} {name}{unit}", fmt_sig(v / p, 4))
}

fn num(v: f64, digits: i32) -> String {
    if v.is_finite() && v != 0.0 && (v.abs() >= 1e5 || v.abs() < 1e-3) {
        format!("{:.*e}", (digits - 1).max(0) as usize, v)
    } else {
        fmt_sig(v, digits)
    }
}

/// A force in the report's units: SI with a prefix (`401.8 kN`), field in klbf.
fn force_u(u: DisplayUnits, n: f64) -> String {
    match u {
        DisplayUnits::Si => si(n, "N"),
        DisplayUnits::Field => format!("{} klbf", fmt_sig(u.force(n).0, 4)),
    }
}

/// A torque in the report's units: SI with a prefix, field in kft·lbf.
fn torque_u(u: DisplayUnits, nm: f64) -> String {
    match u {
        DisplayUnits::Si => si(nm, "N·m"),
        DisplayUnits::Field => format!("{} kft·lbf", fmt_sig(u.torque(nm).0, 4)),
    }
}

/// A small length (displacement, excursion) in the report's units: SI with a prefix of m,
/// field in inches.
fn length_u(u: DisplayUnits, m: f64) -> String {
    match u {
        DisplayUnits::Si => si(m, "m"),
        DisplayUnits::Field => format!("{} in", fmt_sig(m / crate::plot::units::INCH_M, 4)),
    }
}

/// A stress in the report's units: SI with a prefix of Pa, field in ksi.
fn stress_u(u: DisplayUnits, pa: f64) -> String {
    match u {
        DisplayUnits::Si => si(pa, "Pa"),
        DisplayUnits::Field => format!("{} ksi", fmt_sig(pa * u.stress_axis().0, 4)),
    }
}

/// A depth or section length with `digits` significant digits and its unit (m or ft).
fn depth_u(u: DisplayUnits, m: f64, digits: i32) -> String {
    let (v, unit) = u.depth(m);
    format!("{} {unit}", fmt_sig(v, digits))
}

/// A diameter or clearance: mm in SI, inches in field units.
fn diameter_u(u: DisplayUnits, m: f64) -> String {
    match u {
        DisplayUnits::Si => format!("{} mm", fmt_sig(1e3 * m, 4)),
        DisplayUnits::Field => format!("{} in", fmt_sig(m / crate::plot::units::INCH_M, 4)),
    }
}

/// An angular velocity [rad/s] as a number in the report's units (rad/s or rpm).
fn speed_n(u: DisplayUnits, w: f64, digits: i32) -> String {
    fmt_sig(u.angular_velocity(w).0, digits)
}

/// The unit of [`speed_n`].
fn speed_unit(u: DisplayUnits) -> &'static str {
    u.angular_velocity(0.0).1
}

const STYLE: &str = r#"
body { font-family: "DejaVu Sans", Verdana, Arial, sans-serif; margin: 0 auto; max-width: 1240px;
       padding: 16px 24px 40px; color: #1a1a1a; background: #fff; line-height: 1.4; }
h1 { font-size: 1.6em; margin: 0.4em 0 0.1em; }
h2 { font-size: 1.25em; margin: 1.4em 0 0.5em; border-bottom: 1px solid #ccc; padding-bottom: 3px; }
p.sub { color: #555; margin: 0 0 1em; }
table { border-collapse: collapse; margin: 0.3em 0 0.8em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 4px 9px; text-align: right; }
td { white-space: nowrap; }
th { background: #f1f3f6; }
td.k, th.k { text-align: left; }
table.kv td { text-align: left; }
.verdict { border-radius: 6px; padding: 12px 18px; margin: 1em 0; font-size: 1.1em; }
.verdict.stick { background: #fdecea; border: 2px solid #c62828; }
.verdict.smooth { background: #e8f5e9; border: 2px solid #2e7d32; }
.verdict.unknown { background: #fff8e1; border: 2px solid #f9a825; }
.verdict strong { font-size: 1.15em; }
.bad { color: #b71c1c; font-weight: bold; }
figure { margin: 1.2em 0 2em; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; display: block; }
figcaption { color: #333; margin-top: 0.4em; }
details pre { background: #f7f7f7; padding: 10px; overflow-x: auto; font-size: 0.85em; }
footer { color: #777; font-size: 0.85em; margin-top: 3em; }
"#;

const SCRIPT: &str = r#"
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
  }
  document.body.setAttribute('data-images-loaded', ok + '/' + imgs.length);
});
"#;

fn table(out: &mut String, head: &[&str], rows: &[Vec<String>]) {
    table_with_class(out, "grid", head, rows);
}

fn table_with_class(out: &mut String, class: &str, head: &[&str], rows: &[Vec<String>]) {
    let _ = write!(out, "<table class=\"{class}\"><thead><tr>");
    for (i, h) in head.iter().enumerate() {
        let class = if i == 0 { " class=\"k\"" } else { "" };
        let _ = write!(out, "<th{class}>{}</th>", esc(h));
    }
    out.push_str("</tr></thead><tbody>");
    for r in rows {
        out.push_str("<tr>");
        for (i, c) in r.iter().enumerate() {
            let class = if i == 0 { " class=\"k\"" } else { "" };
            // Cells are pre-escaped (they may hold markup).
            let _ = write!(out, "<td{class}>{c}</td>");
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table>\n");
}

fn kv(out: &mut String, rows: &[(&str, String)]) {
    let rows: Vec<Vec<String>> = rows.iter().map(|(k, v)| vec![esc(k), v.clone()]).collect();
    table_with_class(out, "kv", &["quantity", "value"], &rows);
}

fn static_section(out: &mut String, s: &StaticSummary, u: DisplayUnits) {
    out.push_str("<h2>Static state</h2>\n");
    kv(
        out,
        &[
            ("total weight W", esc(&force_u(u, s.total_weight_n))),
            ("hook load", esc(&force_u(u, s.hook_load_n))),
            (
                "static weight on bit WOB_static",
                esc(&force_u(u, s.wob_static_n)),
            ),
            (
                "bit axial displacement",
                esc(&length_u(u, s.bit_axial_displacement_m)),
            ),
            (
                "top axial displacement",
                esc(&length_u(u, s.top_axial_displacement_m)),
            ),
            (
                "neutral-point depth",
                s.neutral_point_depth_m
                    .map_or("—".to_string(), |d| esc(&depth_u(u, d, 5))),
            ),
        ],
    );
}

fn stability_section(out: &mut String, s: &LimitsSummary, dt: f64) {
    out.push_str("<h2>Time step and stability limits</h2>\n");
    kv(
        out,
        &[
            ("time step Δt", esc(&format!("{} s", num(dt, 4)))),
            (
                "ω_max",
                esc(&format!("{} rad/s", fmt_sig(s.omega_max_rad_s, 5))),
            ),
            (
                "2/ω_max",
                esc(&format!("{} s", num(s.dt_displacement_s, 4))),
            ),
            (
                "2/λ_max(M⁻¹C)",
                esc(&format!("{} s", num(s.dt_velocity_s, 4))),
            ),
            (
                "binding limit",
                esc(&s.dt_max_s.map_or("none (adaptive step)".to_string(), |d| {
                    format!("{} s", num(d, 4))
                })),
            ),
        ],
    );
}

fn case_section(
    out: &mut String,
    name: &str,
    title: &str,
    case: Option<CaseInfo<'_>>,
    u: DisplayUnits,
) {
    out.push_str("<h2>Case</h2>\n");
    let Some(c) = case else {
        let _ = writeln!(
            out,
            "<p>Case <code>{}</code> — {}. (The case file was not found, so only the summary's \
             values are shown.)</p>",
            esc(name),
            esc(title)
        );
        return;
    };
    let case = c.case;
    let _ = writeln!(
        out,
        "<p>Case <code>{}</code> — {}.</p>",
        esc(name),
        esc(title)
    );
    // Per-section clearances (a hole size or a section's own clearance, docs/model.md §8): a
    // column of the section table; one clearance for the whole string: a line below it.
    let per_section = case.borehole.hole_diameter_m.is_some()
        || case.sections.iter().any(|s| s.clearance_m.is_some());
    let rows: Vec<Vec<String>> = case
        .sections
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let mut row = vec![
                esc(&s.name),
                esc(&depth_u(u, s.length_m, 5)),
                esc(&diameter_u(u, s.outer_diameter_m)),
                esc(&diameter_u(u, s.inner_diameter_m)),
                s.elements.to_string(),
                if s.lateral { "yes" } else { "no" }.to_string(),
            ];
            if per_section {
                let g = crate::case::validate::section_clearance_m(case, i);
                row.push(esc(&diameter_u(u, g)));
            }
            row
        })
        .collect();
    let mut head = vec![
        "section (top to bottom)",
        "length",
        "outer diameter",
        "inner diameter",
        "elements",
        "lateral DOFs",
    ];
    if per_section {
        head.push("wall clearance (hole − OD)/2");
    }
    table(out, &head, &rows);
    let op = &case.operation;
    let mut sched = format!(
        "ω_d = {} {}, r_h = {} from t = 0",
        speed_n(u, op.desired_speed_rad_s, 4),
        speed_unit(u),
        fmt_sig(op.hook_load_ratio, 3)
    );
    for ch in &op.changes {
        let mut parts = Vec::new();
        if let Some(w) = ch.desired_speed_rad_s {
            parts.push(format!("ω_d → {} {}", speed_n(u, w, 4), speed_unit(u)));
        }
        if let Some(r) = ch.hook_load_ratio {
            parts.push(format!("r_h → {}", fmt_sig(r, 3)));
        }
        let _ = write!(
            sched,
            "; at {} s: {}",
            fmt_secs(ch.time_s),
            parts.join(", ")
        );
    }
    kv(
        out,
        &[
            ("set points", esc(&sched)),
            (
                "stabilizers",
                esc(&format!("{} (depths {})", case.stabilizers.len(), {
                    let d: Vec<String> = case
                        .stabilizers
                        .iter()
                        .map(|s| depth_u(u, s.depth_m, 5))
                        .collect();
                    d.join(", ")
                })),
            ),
            borehole_row(case, u),
        ],
    );
    let _ = writeln!(
        out,
        "<details><summary>Case file (TOML)</summary><pre>{}</pre></details>",
        esc(c.text)
    );
}

/// The borehole line of the case table: the one clearance of the whole string, or the hole size
/// (the sections' clearances are in the section table) and the stabilizers' own gauge clearances.
fn borehole_row(case: &Case, u: DisplayUnits) -> (&'static str, String) {
    let b = &case.borehole;
    let per_section =
        b.hole_diameter_m.is_some() || case.sections.iter().any(|s| s.clearance_m.is_some());
    if !per_section {
        return ("borehole clearance", esc(&diameter_u(u, b.clearance_m)));
    }
    let mut text = match b.hole_diameter_m {
        Some(h) => format!(
            "hole diameter {}; each section's clearance in the section table",
            diameter_u(u, h)
        ),
        None => "each section's clearance in the section table".to_string(),
    };
    let blades: Vec<String> = (0..case.stabilizers.len())
        .filter_map(|i| {
            crate::case::validate::stabilizer_clearance_m(case, i).map(|g| {
                format!(
                    "{} at {}",
                    diameter_u(u, g),
                    depth_u(u, case.stabilizers[i].depth_m, 5)
                )
            })
        })
        .collect();
    if !blades.is_empty() {
        let _ = write!(text, "; stabilizer gauge clearances {}", blades.join(", "));
    }
    ("borehole", esc(&text))
}

fn figures_section(out: &mut String, figures: &[WrittenFigure]) -> Result<(), PlotError> {
    out.push_str("<h2>Figures</h2>\n");
    for (k, f) in figures.iter().enumerate() {
        let bytes = std::fs::read(&f.png).map_err(|e| PlotError::io(&f.png, e))?;
        let b64 = base64::engine::general_purpose::STANDARD.encode(bytes);
        let _ = writeln!(
            out,
            "<figure id=\"fig-{name}\"><img src=\"data:image/png;base64,{b64}\" width=\"{w}\" \
             height=\"{h}\" alt=\"{alt}\"><figcaption><b>Figure {n}.</b> {cap} \
             <span style=\"color:#777\">(plots/{name}.png, plots/{name}.svg)</span></figcaption></figure>",
            name = esc(&f.name),
            w = f.width,
            h = f.height,
            alt = esc(&f.caption),
            n = k + 1,
            cap = esc(&f.caption),
        );
    }
    Ok(())
}

/// The status of a run; `d` is where it diverged: the sample (Monte Carlo only), time [s], step
/// and the non-finite quantity.
fn status_line(status: &str, d: Option<(Option<u64>, f64, u64, &str)>) -> String {
    if status == "ok" {
        return "ok".to_string();
    }
    let mut s = format!("<span class=\"bad\">{}</span>", esc(status));
    if let Some((sample, time_s, step, quantity)) = d {
        let sample = sample.map_or(String::new(), |k| format!("sample {k}, "));
        let _ = write!(
            s,
            " ({sample}t = {} s, step {}, {})",
            fmt_secs(time_s),
            step,
            esc(quantity)
        );
    }
    s
}

fn run_status(s: &RunSummary) -> String {
    let d = s.divergence.as_ref();
    status_line(
        &s.status,
        d.map(|d| (None, d.time_s, d.step, d.quantity.as_str())),
    )
}

fn mc_status(s: &McSummary) -> String {
    let d = s.divergence.as_ref();
    status_line(
        &s.status,
        d.map(|d| (Some(d.sample), d.time_s, d.step, d.quantity.as_str())),
    )
}

fn run_body(out: &mut String, run: &RunOutput, case: Option<CaseInfo<'_>>, u: DisplayUnits) {
    let s = &run.summary;
    // Verdict.
    match s.windows.last() {
        Some(w) => {
            let class = if w.stick_slip { "stick" } else { "smooth" };
            let head = if w.stick_slip {
                "Stick-slip"
            } else {
                "No stick-slip"
            };
            let period = w
                .period_s
                .map_or(String::new(), |p| format!(", period {} s", fmt_sig(p, 3)));
            let _ = writeln!(
                out,
                "<div class=\"verdict {class}\" id=\"verdict\"><strong>{head}</strong> in the window \
                 {}–{} s: SSI = (max − min)/(2 mean) = <strong>{:.3}</strong>; bit speed {}…{} {} \
                 (mean {}){}. Stick-slip means the bit speed fell below 0.1 ω_d in the window.</div>",
                fmt_secs(w.t0),
                fmt_secs(w.t1),
                w.ssi.map_or(f64::NAN, |s| s),
                speed_n(u, w.bit_speed.min, 3),
                speed_n(u, w.bit_speed.max, 3),
                speed_unit(u),
                speed_n(u, w.bit_speed.mean, 3),
                esc(&period)
            );
        }
        None => {
            let _ = writeln!(
                out,
                "<div class=\"verdict unknown\" id=\"verdict\"><strong>No verdict</strong>: the run \
                 has no window metrics (status {}).</div>",
                run_status(s)
            );
        }
    }
    case_section(out, &s.case, &s.title, case, u);
    out.push_str("<h2>Run</h2>\n");
    kv(
        out,
        &[
            ("kind", "deterministic run (drillsim run)".to_string()),
            ("status", run_status(s)),
            ("free DOFs", s.dofs.to_string()),
            ("integrator", esc(&s.integrator)),
            ("duration", esc(&format!("{} s", fmt_secs(s.duration_s)))),
            ("steps", s.steps.to_string()),
            (
                "wall time of the integration",
                esc(&format!("{} s", fmt_sig(s.wall_time_s, 3))),
            ),
        ],
    );
    static_section(out, &s.static_state, u);
    stability_section(out, &s.stability, s.dt);
    out.push_str("<h2>Window metrics</h2>\n");
    let rows: Vec<Vec<String>> = s
        .windows
        .iter()
        .map(|w| {
            vec![
                format!("{}–{} s", fmt_secs(w.t0), fmt_secs(w.t1)),
                speed_n(u, w.bit_speed.min, 4),
                speed_n(u, w.bit_speed.max, 4),
                speed_n(u, w.bit_speed.mean, 4),
                w.ssi.map_or("—".to_string(), |s| format!("{s:.3}")),
                if w.stick_slip {
                    "<span class=\"bad\">yes</span>".to_string()
                } else {
                    "no".to_string()
                },
                w.period_s.map_or("—".to_string(), |p| fmt_sig(p, 3)),
                esc(&force_u(u, w.wob.min)),
                esc(&force_u(u, w.wob.mean)),
                esc(&force_u(u, w.wob.max)),
                esc(&torque_u(u, w.tob.mean)),
                format!("{:.1} %", 100.0 * w.bit_bounce_fraction),
                esc(&length_u(u, w.max_lateral_m)),
            ]
        })
        .collect();
    let su = speed_unit(u);
    let heads = [
        format!("bit speed min [{su}]"),
        format!("max [{su}]"),
        format!("mean [{su}]"),
    ];
    table(
        out,
        &[
            "window",
            &heads[0],
            &heads[1],
            &heads[2],
            "SSI",
            "stick-slip",
            "period [s]",
            "WOB min",
            "WOB mean",
            "WOB max",
            "TOB mean",
            "bit bounce",
            "max lateral",
        ],
        &rows,
    );
    if let Some(a) = &s.along_string {
        along_string_section(out, a, u);
    }
}

/// The along-string maxima of a run with `--profile`.
fn along_string_section(
    out: &mut String,
    a: &crate::output::profile::AlongStringSummary,
    u: DisplayUnits,
) {
    out.push_str(
        "<h2>Along the string</h2>
",
    );
    let _ = writeln!(
        out,
        "<p class=\"sub\">Largest values of any of the {} nodes over {} (wall clearance {}); \
         every node at every output time is in <code>{}</code>, each node's extremes per window in \
         <code>{}</code>.</p>",
        a.nodes,
        esc(&a.accumulated_over),
        esc(&length_u(u, a.clearance_m)),
        esc(&a.profile_file),
        esc(&a.envelope_file)
    );
    let at = |v: String, d: Option<f64>, t: Option<f64>| match (d, t) {
        (Some(d), Some(t)) => esc(&format!(
            "{v} at {}, t = {} s",
            depth_u(u, d, 5),
            fmt_secs(t)
        )),
        _ => esc(&v),
    };
    let rows: Vec<Vec<String>> = a
        .windows
        .iter()
        .map(|w| {
            vec![
                format!("{}–{} s", fmt_secs(w.t0), fmt_secs(w.t1)),
                at(
                    length_u(u, w.max_excursion_m),
                    w.max_excursion_depth_m,
                    w.max_excursion_time_s,
                ),
                at(
                    force_u(u, w.max_contact_force_n),
                    w.max_contact_force_depth_m,
                    w.max_contact_force_time_s,
                ),
                at(
                    stress_u(u, w.max_bending_stress_pa),
                    w.max_bending_stress_depth_m,
                    w.max_bending_stress_time_s,
                ),
            ]
        })
        .collect();
    table(
        out,
        &[
            "window",
            "largest excursion √(v² + w²)",
            "largest wall contact force",
            "largest bending stress E r_o |κ|",
        ],
        &rows,
    );
}

fn campbell_body(
    out: &mut String,
    c: &CampbellOutput,
    case: Option<CaseInfo<'_>>,
    u: DisplayUnits,
) {
    let r = &c.report;
    let d = &r.campbell;
    let n = d.crossings.len();
    let (a, b) = (
        d.speeds_rad_s.first().copied().unwrap_or(0.0),
        d.speeds_rad_s.last().copied().unwrap_or(0.0),
    );
    let first = d.crossings.first().map_or(String::new(), |x| {
        format!(
            "; the lowest is {} rad/s ({} rpm): {}× on {} mode {}",
            crate::output::format::fmt_sig(x.speed_rad_s, 4),
            crate::output::format::fmt_sig(x.speed_rpm, 4),
            crate::output::format::fmt_sig(x.order, 4),
            x.kind.name(),
            x.mode_index
        )
    });
    let _ = writeln!(
        out,
        "<div class=\"verdict {}\" id=\"verdict\"><strong>{n} critical speed{}</strong> in {}–{} \
         rad/s{}.{}</div>",
        if n > 0 { "stick" } else { "smooth" },
        if n == 1 { "" } else { "s" },
        crate::output::format::fmt_sig(a, 4),
        crate::output::format::fmt_sig(b, 4),
        esc(&first),
        if d.buckled.is_empty() {
            String::new()
        } else {
            format!(
                " {} buckled mode{} (ω² &lt; 0) left out.",
                d.buckled.len(),
                if d.buckled.len() == 1 { "" } else { "s" }
            )
        }
    );
    case_section(out, &r.case, &r.title, case, u);
    out.push_str(
        "<h2>Campbell diagram</h2>
",
    );
    let _ = writeln!(out, "<p class=\"sub\">Note: {}.</p>", esc(&d.note));
    kv(
        out,
        &[
            ("kind", "critical speeds (drillsim campbell)".to_string()),
            (
                "geometric stiffness",
                esc(&format!("{:?}", r.geometric_stiffness).to_lowercase()),
            ),
            (
                "prestress set point",
                esc(&format!(
                    "r_h = {}, WOB_static = {}",
                    crate::output::format::fmt_sig(r.hook_load_ratio, 4),
                    force_u(u, r.wob_static_n)
                )),
            ),
            ("bit", esc(&r.bit)),
            (
                "orders",
                esc(&d
                    .orders
                    .iter()
                    .map(|o| {
                        format!(
                            "{}× ({})",
                            crate::output::format::fmt_sig(o.order, 4),
                            o.source
                        )
                    })
                    .collect::<Vec<_>>()
                    .join(", ")),
            ),
        ],
    );
    let rows: Vec<Vec<String>> = d
        .crossings
        .iter()
        .map(|x| {
            vec![
                crate::output::format::fmt_sig(x.speed_rad_s, 5),
                crate::output::format::fmt_sig(x.speed_rpm, 5),
                format!("{}×", crate::output::format::fmt_sig(x.order, 4)),
                x.mode_index.to_string(),
                x.kind.name().to_string(),
                crate::output::format::fmt_sig(x.omega_rad_s, 5),
            ]
        })
        .collect();
    table(
        out,
        &[
            "critical speed [rad/s]",
            "[rpm]",
            "order",
            "mode",
            "kind",
            "ω_n [rad/s]",
        ],
        &rows,
    );
    let rows: Vec<Vec<String>> = d
        .modes
        .iter()
        .map(|m| {
            vec![
                m.index.to_string(),
                m.kind.name().to_string(),
                crate::output::format::fmt_sig(m.omega_rad_s, 6),
                crate::output::format::fmt_sig(m.frequency_hz, 6),
                if m.rigid { "rigid body" } else { "" }.to_string(),
            ]
        })
        .chain(d.buckled.iter().map(|m| {
            vec![
                m.index.to_string(),
                m.kind.name().to_string(),
                "<span class=\"bad\">buckled</span>".to_string(),
                esc(&format!("ω² = {}", num(m.omega_squared, 4))),
                String::new(),
            ]
        }))
        .collect();
    table(out, &["mode", "kind", "ω_n [rad/s]", "f_n [Hz]", ""], &rows);
}

fn buckling_body(
    out: &mut String,
    b: &BucklingOutput,
    case: Option<CaseInfo<'_>>,
    u: DisplayUnits,
) {
    let f = &b.file;
    match f.critical_wob_static_n {
        Some(c) => {
            let _ = writeln!(
                out,
                "<div class=\"verdict {}\" id=\"verdict\"><strong>{}</strong>: the case's weight \
                 on bit {} is {} times the critical weight on bit {} (hook-load ratio r_h = \
                 {}).</div>",
                if f.buckled { "stick" } else { "smooth" },
                if f.buckled { "Buckled" } else { "Not buckled" },
                esc(&force_u(u, f.wob_static_n)),
                fmt_sig(f.wob_static_n / c, 3),
                esc(&force_u(u, c)),
                f.critical_hook_load_ratio
                    .map_or("—".to_string(), |r| fmt_sig(r, 4))
            );
        }
        None => {
            let _ = writeln!(
                out,
                "<div class=\"verdict unknown\" id=\"verdict\"><strong>Nothing can buckle</strong>: \
                 the string has no lateral DOFs.</div>"
            );
        }
    }
    case_section(out, &f.case, &f.title, case, u);
    out.push_str(
        "<h2>Buckling modes</h2>
",
    );
    let rows: Vec<Vec<String>> = f
        .modes
        .iter()
        .map(|m| {
            vec![
                m.index.to_string(),
                esc(&force_u(u, m.critical_wob_static_n)),
                fmt_sig(m.critical_wob_static_n / f.wob_static_n, 4),
            ]
        })
        .collect();
    table(
        out,
        &["mode", "critical WOB", "critical / case's WOB"],
        &rows,
    );
}

/// Stick-slip verdict of a Monte Carlo window from the ensemble-mean bit speed and the kept paths.
struct McVerdict {
    t0: f64,
    t1: f64,
    min: f64,
    max: f64,
    mean: f64,
    ssi: f64,
    omega_d: Option<f64>,
    mean_sticks: Option<bool>,
    paths_sticking: Option<(usize, usize)>,
}

fn mc_verdict(mc: &McOutput, t0: f64, t1: f64, case: Option<CaseInfo<'_>>) -> Option<McVerdict> {
    let t = mc.stats.col("time_s").ok()?;
    let mean_curve = mc.stats.col("bit_speed_rad_s_mean").ok()?;
    let r = index_range(t, t0 - 1e-9, t1 + 1e-9);
    if r.is_empty() {
        return None;
    }
    let v = &mean_curve[r.clone()];
    let min = v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let omega_d = case.map(|c| desired_speed_at(c.case, t1));
    let mean_sticks = omega_d.map(|w| min < 0.1 * w);
    let paths_sticking = omega_d.and_then(|w| {
        if mc.paths.is_empty() {
            return None;
        }
        let mut n = 0;
        for (_, p) in &mc.paths {
            let (tp, sp) = (p.col("time_s").ok()?, p.col("bit_speed_rad_s").ok()?);
            let r = index_range(tp, t0 - 1e-9, t1 + 1e-9);
            if sp[r].iter().any(|&s| s < 0.1 * w) {
                n += 1;
            }
        }
        Some((n, mc.paths.len()))
    });
    Some(McVerdict {
        t0,
        t1,
        min,
        max,
        mean,
        ssi: (max - min) / (2.0 * mean),
        omega_d,
        mean_sticks,
        paths_sticking,
    })
}

fn mc_body(out: &mut String, mc: &McOutput, case: Option<CaseInfo<'_>>, u: DisplayUnits) {
    let s = &mc.summary;
    let verdicts: Vec<McVerdict> = s
        .windows
        .iter()
        .filter_map(|w| mc_verdict(mc, w.t0, w.t1, case))
        .collect();
    match verdicts.last() {
        Some(v) => {
            let (class, head) = match v.mean_sticks {
                Some(true) => ("stick", "Stick-slip"),
                Some(false) => ("smooth", "No stick-slip"),
                None => ("unknown", "Stick-slip not judged"),
            };
            let omega = v.omega_d.map_or(
                " (ω_d unknown: the case file was not found)".to_string(),
                |w| {
                    format!(
                        " against 0.1 ω_d = {} {}",
                        speed_n(u, 0.1 * w, 3),
                        speed_unit(u)
                    )
                },
            );
            let paths = v.paths_sticking.map_or(String::new(), |(n, m)| {
                format!(" {n} of the {m} kept sample paths fall below 0.1 ω_d in the window.")
            });
            let _ = writeln!(
                out,
                "<div class=\"verdict {class}\" id=\"verdict\"><strong>{head}</strong> in the \
                 ensemble-mean bit speed over {}–{} s{}: SSI of the mean curve = <strong>{:.3}</strong>; \
                 mean bit speed {}…{} {} (time average {}).{}</div>",
                fmt_secs(v.t0),
                fmt_secs(v.t1),
                esc(&omega),
                v.ssi,
                speed_n(u, v.min, 3),
                speed_n(u, v.max, 3),
                speed_unit(u),
                speed_n(u, v.mean, 4),
                esc(&paths)
            );
        }
        None => {
            let _ = writeln!(
                out,
                "<div class=\"verdict unknown\" id=\"verdict\"><strong>No verdict</strong>: no \
                 window holds output times (status {}).</div>",
                mc_status(s)
            );
        }
    }
    case_section(out, &s.case, &s.title, case, u);
    out.push_str("<h2>Monte Carlo run</h2>\n");
    kv(
        out,
        &[
            (
                "kind",
                "Monte Carlo under random bit torque (drillsim mc)".to_string(),
            ),
            ("status", mc_status(s)),
            (
                "samples",
                format!("{} of {} requested", s.samples_completed, s.samples),
            ),
            ("noise intensity S₀", esc(&format!("{} (N·m)²·s", s.s0))),
            ("seed", s.seed.to_string()),
            ("noise generator", esc(&s.generator)),
            ("free DOFs", s.dofs.to_string()),
            ("integrator", esc(&s.integrator)),
            (
                "duration per sample",
                esc(&format!("{} s", fmt_secs(s.duration_s))),
            ),
            ("steps per sample", s.steps_per_sample.to_string()),
            (
                "output interval",
                esc(&format!("{} s", num(s.output_interval_s, 3))),
            ),
            ("kept sample paths", mc.paths.len().to_string()),
            ("threads", s.threads.to_string()),
            (
                "wall time",
                esc(&format!("{} s", fmt_sig(s.wall_time_s, 3))),
            ),
        ],
    );
    static_section(out, &s.static_state, u);
    stability_section(out, &s.stability, s.dt);
    out.push_str(
        "<h2>Window metrics</h2>\n<p>Time averages over the window of the ensemble mean and \
         standard-deviation curves (docs/model.md §14), ± the average standard error.</p>\n",
    );
    let pm = |v: f64, se: f64, unit: &str| {
        let (f, unit) = match (u, unit) {
            (DisplayUnits::Si, _) => si_scale(v.abs().max(se.abs()), unit),
            (_, "rad/s") => (u.speed_axis().0, u.speed_axis().1.to_string()),
            _ => u.small_length_axis(v.abs().max(se.abs())),
        };
        esc(&format!(
            "{} ± {} {unit}",
            fmt_sig(v * f, 4),
            fmt_sig(se * f, 2)
        ))
    };
    let speed_u = |w: f64| match u {
        DisplayUnits::Si => si(w, "rad/s"),
        _ => format!("{} {}", speed_n(u, w, 4), speed_unit(u)),
    };
    let rows: Vec<Vec<String>> = s
        .windows
        .iter()
        .map(|w| {
            vec![
                format!("{}–{} s", fmt_secs(w.t0), fmt_secs(w.t1)),
                w.rows.to_string(),
                pm(w.mean_bit_speed, w.se_mean_bit_speed, "rad/s"),
                pm(w.std_bit_speed, w.se_std_bit_speed, "rad/s"),
                pm(w.std_bit_axial_m, w.se_std_bit_axial_m, "m"),
                pm(w.std_bit_y_m, w.se_std_bit_y_m, "m"),
                pm(w.std_bit_z_m, w.se_std_bit_z_m, "m"),
                esc(&speed_u(w.std_top_speed)),
                esc(&force_u(u, w.std_wob_n)),
                esc(&torque_u(u, w.std_tob_nm)),
            ]
        })
        .collect();
    table(
        out,
        &[
            "window",
            "output times",
            "mean bit speed",
            "σ bit speed",
            "σ bit axial",
            "σ bit y",
            "σ bit z",
            "σ top speed",
            "σ WOB",
            "σ TOB",
        ],
        &rows,
    );
    random_response_section(out, mc);
    if !verdicts.is_empty() {
        out.push_str("<p>Stick-slip check of the ensemble-mean bit speed per window:</p>\n");
        let rows: Vec<Vec<String>> = verdicts
            .iter()
            .map(|v| {
                vec![
                    format!("{}–{} s", fmt_secs(v.t0), fmt_secs(v.t1)),
                    speed_n(u, v.min, 4),
                    speed_n(u, v.max, 4),
                    speed_n(u, v.mean, 4),
                    format!("{:.3}", v.ssi),
                    v.omega_d.map_or("—".to_string(), |w| speed_n(u, w, 4)),
                    match v.mean_sticks {
                        Some(true) => "<span class=\"bad\">yes</span>".to_string(),
                        Some(false) => "no".to_string(),
                        None => "—".to_string(),
                    },
                    v.paths_sticking
                        .map_or("—".to_string(), |(n, m)| format!("{n} of {m}")),
                ]
            })
            .collect();
        let su = speed_unit(u);
        let heads = [
            format!("mean-curve min [{su}]"),
            format!("max [{su}]"),
            format!("mean [{su}]"),
            format!("ω_d [{su}]"),
        ];
        table(
            out,
            &[
                "window",
                &heads[0],
                &heads[1],
                &heads[2],
                "SSI",
                &heads[3],
                "stick-slip",
                "kept paths below 0.1 ω_d",
            ],
            &rows,
        );
    }
}

/// Whether a Monte Carlo-format folder holds a linear covariance (`drillsim covariance`:
/// no samples) rather than samples.
/// A variance-reduction factor: three digits, in powers of ten from 10⁴ on.
fn factor(v: f64) -> String {
    if v.is_finite() && v >= 1e4 {
        format!("{v:.1e}")
    } else {
        fmt_sig(v, 3)
    }
}

fn is_linear_covariance(mc: &McOutput) -> bool {
    mc.summary.samples == 0 && mc.summary.generator.starts_with("none: linear covariance")
}

/// The paragraph (and, for `mc --control-variate`, the table) that explains what the σ of the
/// folder are: the linear covariance alone (docs/model.md §19), or the Monte Carlo against it.
fn random_response_section(out: &mut String, mc: &McOutput) {
    if is_linear_covariance(mc) {
        let extra: Option<serde_json::Value> = std::fs::read_to_string(mc.dir.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        let stationary = extra
            .as_ref()
            .and_then(|v| v["stationary"].as_bool())
            .unwrap_or(false);
        let note = extra
            .as_ref()
            .and_then(|v| v["validity"]["note"].as_str().map(str::to_owned))
            .unwrap_or_else(|| "summary.json gives no validity note".to_string());
        let _ = writeln!(
            out,
            "<h2>Linear covariance</h2>\n<p id=\"random-response\">These curves come from no \
             samples: the mean is the deterministic response (S₀ = 0) and σ the linearised \
             random response about it (docs/model.md §19), {}. They carry no sampling error, so \
             the standard errors are 0 and the figures show no band; they are what a Monte \
             Carlo of the same case would give if the response were linear in the noise, and \
             the error of the linearisation itself is not in them. Validity: {}. To see how far \
             the real response is from linear, run <code>drillsim mc … --control-variate</code> \
             on the same case.</p>",
            if stationary {
                "the periodic steady state of the final revolution of the bit \
                 (<code>--stationary</code>), written at every output time at its phase"
            } else {
                "propagated along the whole run from P = 0 (the transient σ(t))"
            },
            esc(&note)
        );
        return;
    }
    let (Some(_), Some(cv)) = (&mc.linear, &mc.summary.control_variate) else {
        return;
    };
    let Ok(cv) = serde_json::from_value::<crate::covariance::control::CvSummary>(cv.clone()) else {
        return;
    };
    let Some(w) = cv.windows.last() else {
        return;
    };
    let agree: Vec<&str> = w
        .channels
        .iter()
        .filter(|c| (c.std_plain - c.std_linear).abs() <= 2.0 * c.se_std_plain)
        .map(|c| c.channel.as_str())
        .collect();
    let differ: Vec<String> = w
        .channels
        .iter()
        .filter(|c| (c.std_plain - c.std_linear).abs() > 2.0 * c.se_std_plain)
        .map(|c| format!("{} ({:+.1} %)", c.channel, 100.0 * c.plain_vs_linear))
        .collect();
    let (lo, hi) = w
        .channels
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), c| {
            (a.min(c.variance_reduction), b.max(c.variance_reduction))
        });
    let _ = writeln!(
        out,
        "<h2>Monte Carlo against the linear covariance</h2>\n<p id=\"random-response\">Each σ \
         figure shows the sampled σ of the {} samples with its ± standard-error band and, \
         dashed, the linear-covariance σ of the same case (docs/model.md §19: the noise-driven \
         response linearised about the deterministic run, no sampling error). Where the dashed \
         curve runs inside the band the response is linear in the noise to within the sampling \
         error, and the linear σ is the sharper estimate; a curve outside the band measures the \
         nonlinearity (sticking, bouncing, contact). Over {}–{} s the two agree within two \
         standard errors for {}{}. The control-variate estimate pairs every sample with its \
         linear response on the same noise and keeps only their difference as sampling error: \
         its standard error of σ is smaller than plain sampling's by a variance-reduction \
         factor of {} to {} over the channels (one paired sample does the work of that many plain \
         ones), so it is the estimate to quote; the plain σ stay in <code>stats.csv</code> \
         unchanged.</p>",
        cv.samples,
        fmt_secs(w.t0),
        fmt_secs(w.t1),
        if agree.is_empty() {
            "no channel".to_string()
        } else {
            esc(&agree.join(", "))
        },
        if differ.is_empty() {
            String::new()
        } else {
            esc(&format!(
                "; they differ by more for {} (plain against linear)",
                differ.join(", ")
            ))
        },
        factor(lo),
        factor(hi)
    );
    let rows: Vec<Vec<String>> = w
        .channels
        .iter()
        .map(|c| {
            vec![
                esc(&c.channel),
                esc(&format!(
                    "{} ± {}",
                    fmt_sig(c.std_plain, 4),
                    fmt_sig(c.se_std_plain, 2)
                )),
                esc(&fmt_sig(c.std_linear, 4)),
                esc(&format!(
                    "{} ± {}",
                    fmt_sig(c.std_cv, 4),
                    fmt_sig(c.se_std_cv, 2)
                )),
                esc(&factor(c.variance_reduction)),
                format!("{:+.1} %", 100.0 * c.plain_vs_linear),
            ]
        })
        .collect();
    table(
        out,
        &[
            "channel (SI)",
            "plain σ ± SE",
            "linear σ",
            "control-variate σ ± SE",
            "variance reduction",
            "plain vs linear",
        ],
        &rows,
    );
}

fn map_body(out: &mut String, map: &MapOutput, case: Option<CaseInfo<'_>>, u: DisplayUnits) {
    let s = &map.summary;
    let stick = s
        .points
        .iter()
        .filter(|p| p.metrics.as_ref().is_some_and(|m| m.stick_slip))
        .count();
    let _ = writeln!(
        out,
        "<div class=\"verdict {}\" id=\"verdict\"><strong>{stick} of {} points stick-slip</strong> \
         (bit speed below 0.1 ω_d in the window {}–{} s).</div>",
        if stick > 0 { "stick" } else { "smooth" },
        s.points.len(),
        fmt_secs(s.window.t0),
        fmt_secs(s.window.t1)
    );
    case_section(out, &s.case, &s.title, case, u);
    out.push_str("<h2>Map</h2>\n");
    kv(
        out,
        &[
            ("kind", "stability map (drillsim map)".to_string()),
            ("status", esc(&s.status)),
            ("integrator", esc(&s.integrator)),
            (
                "time step Δt",
                esc(&s.dt.map_or("auto".to_string(), |d| {
                    format!("{} s", crate::output::format::fmt_step(d))
                })),
            ),
            (
                "duration of every point",
                esc(&format!("{} s", fmt_secs(s.duration_s))),
            ),
            (
                "wall time",
                esc(&format!("{} s", fmt_sig(s.wall_time_s, 3))),
            ),
        ],
    );
    let rows: Vec<Vec<String>> = s
        .points
        .iter()
        .map(|p| {
            let m = p.metrics.as_ref();
            vec![
                speed_n(u, p.desired_speed_rad_s, 4),
                fmt_sig(p.hook_load_ratio, 4),
                esc(&force_u(u, p.wob_static_n)),
                esc(&p.status),
                m.and_then(|m| m.ssi)
                    .map_or("—".to_string(), |v| format!("{v:.3}")),
                match m {
                    Some(m) if m.stick_slip => "<span class=\"bad\">yes</span>".to_string(),
                    Some(_) => "no".to_string(),
                    None => "—".to_string(),
                },
                m.and_then(|m| m.period_s)
                    .map_or("—".to_string(), |v| fmt_sig(v, 3)),
            ]
        })
        .collect();
    let omega_head = format!("ω_d [{}]", speed_unit(u));
    table(
        out,
        &[
            &omega_head,
            "r_h",
            "WOB_static",
            "status",
            "SSI",
            "stick-slip",
            "period [s]",
        ],
        &rows,
    );
    for w in &s.warnings {
        let _ = writeln!(out, "<p class=\"sub\">warning: {}</p>", esc(w));
    }
}

/// The body of a `drillsim uq` folder (docs/model.md §20): probabilities with their Wilson
/// intervals, the spread of the outputs, the inputs and the Sobol indices.
fn uq_body(out: &mut String, u: &crate::plot::uncertainty::UqOutput) {
    let s = &u.summary;
    let p = &s.p_stick_slip;
    let class = match p.p {
        Some(v) if v >= 0.5 => "stick",
        Some(_) => "smooth",
        None => "unknown",
    };
    let _ = writeln!(
        out,
        "<div class=\"verdict {class}\" id=\"verdict\">Probability of stick-slip \
         <strong>{}</strong> ({} of {} runs; Wilson 95 % interval {:.3}–{:.3}); of bit bounce {} \
         ({:.3}–{:.3}).</div>",
        p.p.map_or("—".to_string(), |v| format!("{v:.3}")),
        p.count,
        p.n,
        p.wilson95[0],
        p.wilson95[1],
        s.p_bit_bounce
            .p
            .map_or("—".to_string(), |v| format!("{v:.3}")),
        s.p_bit_bounce.wilson95[0],
        s.p_bit_bounce.wilson95[1],
    );
    let c = &s.context;
    kv(
        out,
        &[
            ("runs", format!("{} ({} diverged)", s.runs, s.runs_diverged)),
            (
                "design",
                if c.plan.sobol {
                    format!(
                        "Saltelli, N = {} rows, N (d + 2) = {} runs",
                        c.plan.samples, s.runs
                    )
                } else {
                    format!("{} independent samples", c.plan.samples)
                },
            ),
            ("seed", c.plan.seed.to_string()),
            (
                "integrator, step",
                format!("{}, {} s", esc(&c.integrator), num(c.dt_s, 4)),
            ),
            (
                "window",
                format!(
                    "{}–{} s of {} s",
                    fmt_secs(c.window_s[0]),
                    fmt_secs(c.window_s[1]),
                    fmt_secs(c.duration_s)
                ),
            ),
            ("noise S₀", num(c.s0, 4)),
        ],
    );
    out.push_str("<h2>Uncertain inputs</h2>\n");
    let rows: Vec<Vec<String>> = s
        .inputs
        .iter()
        .map(|i| {
            let e = &i.entry;
            let o = |v: Option<f64>| v.map_or("—".to_string(), |x| num(x, 4));
            vec![
                format!("<code>{}</code>", esc(&e.path)),
                esc(e.distribution.name()),
                o(e.mean),
                o(e.std),
                o(e.low),
                o(e.high),
                o(i.drawn.mean),
                o(i.drawn.std),
            ]
        })
        .collect();
    table(
        out,
        &[
            "path",
            "distribution",
            "mean",
            "std",
            "low",
            "high",
            "drawn mean",
            "drawn σ",
        ],
        &rows,
    );
    out.push_str("<h2>Outputs over the runs</h2>\n");
    let o = |v: Option<f64>| v.map_or("—".to_string(), |x| num(x, 4));
    let rows: Vec<Vec<String>> = s
        .outputs
        .iter()
        .map(|(name, sp)| {
            vec![
                esc(name),
                sp.n.to_string(),
                o(sp.mean),
                o(sp.std),
                o(sp.q05),
                o(sp.q50),
                o(sp.q95),
            ]
        })
        .collect();
    table(
        out,
        &["output", "n", "mean", "σ", "5 %", "50 %", "95 %"],
        &rows,
    );
    if let Some(sobol) = &s.sobol {
        out.push_str("<h2>Sobol indices (bootstrap 95 % intervals)</h2>\n");
        let mut rows = Vec::new();
        for so in sobol {
            for (k, input) in c.inputs.iter().enumerate() {
                let (f, t) = (&so.indices.first[k], &so.indices.total[k]);
                rows.push(vec![
                    esc(&so.output),
                    format!("<code>{}</code>", esc(&input.path)),
                    format!("{} [{}, {}]", o(f.value), o(f.ci95[0]), o(f.ci95[1])),
                    format!("{} [{}, {}]", o(t.value), o(t.ci95[0]), o(t.ci95[1])),
                ]);
            }
        }
        table(
            out,
            &["output", "input", "first order S", "total S_T"],
            &rows,
        );
    }
}

/// The page for `output` with its `figures`.
pub fn render_html(
    output: &Output,
    figures: &[WrittenFigure],
    case: Option<CaseInfo<'_>>,
) -> Result<String, PlotError> {
    render_html_in(output, figures, case, DisplayUnits::Si)
}

/// [`render_html`] with the tables in `units` (`report --units field`: rpm, klbf, kft·lbf, ft,
/// inches for diameters, clearances and displacements; the files stay SI).
pub fn render_html_in(
    output: &Output,
    figures: &[WrittenFigure],
    case: Option<CaseInfo<'_>>,
    u: DisplayUnits,
) -> Result<String, PlotError> {
    let (title, kind) = match output {
        Output::Run(r) => (r.summary.title.clone(), "deterministic run"),
        Output::MonteCarlo(m) => (m.summary.title.clone(), "Monte Carlo run"),
        Output::Map(m) => (m.summary.title.clone(), "stability map"),
        Output::Campbell(c) => (c.report.title.clone(), "Campbell diagram"),
        Output::Buckling(b) => (b.file.title.clone(), "buckling analysis"),
        Output::Uncertainty(u) => (
            u.summary.context.title.clone(),
            "run with uncertain parameters",
        ),
    };
    let mut out = String::with_capacity(1 << 20);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>drillsim report — {}</title>\n<style>{STYLE}</style>\n</head>\n\
         <body data-images-loaded=\"pending\">\n<h1>{}</h1>\n<p class=\"sub\">drillsim {} report of a \
         {kind} · output folder <code>{}</code></p>\n",
        esc(&title),
        esc(&title),
        env!("CARGO_PKG_VERSION"),
        esc(&output.dir().display().to_string()),
    );
    match output {
        Output::Run(r) => run_body(&mut out, r, case, u),
        Output::MonteCarlo(m) => mc_body(&mut out, m, case, u),
        Output::Map(m) => map_body(&mut out, m, case, u),
        Output::Campbell(c) => campbell_body(&mut out, c, case, u),
        Output::Buckling(b) => buckling_body(&mut out, b, case, u),
        Output::Uncertainty(u) => uq_body(&mut out, u),
    }
    figures_section(&mut out, figures)?;
    let _ = write!(
        out,
        "<footer>Written by drillsim {} (Qiu &amp; Yang 2013 model, docs/model.md). Figures are embedded; \
         the same figures are in <code>plots/</code> as PNG and SVG.</footer>\n\
         <script>{SCRIPT}</script>\n</body>\n</html>\n",
        env!("CARGO_PKG_VERSION")
    );
    Ok(out)
}
