//! Issue 10, item 4 (outputs): `drillsim plot/report --units field` against the SI figures and
//! report of the same folder, the `units` entry of a run's `summary.json`, and the report's
//! per-section clearances of a case given by its hole size.
//!
//! References: the defining constants, written out here (1 rpm = 2π/60 rad/s, 1 klbf =
//! 4448.2216152605 N, 1 kft·lbf = 1355.8179483314 N·m, 1 ft = 0.3048 m, 1 in = 0.0254 m), and the
//! clearance `(hole − OD)/2` computed from the case's numbers.

use std::path::Path;
use std::process::{Command, Output};

const RAD_S_TO_RPM: f64 = 60.0 / (2.0 * std::f64::consts::PI);
const N_PER_KLBF: f64 = 4448.2216152605;
const NM_PER_KFT_LBF: f64 = 1355.8179483314;
const M_PER_FT: f64 = 0.3048;
const M_PER_IN: f64 = 0.0254;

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

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_file() {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// The text of every `<text>` element of an SVG figure (axis descriptions, labels).
fn svg_texts(path: &Path) -> Vec<String> {
    let svg = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    let mut rest = svg.as_str();
    while let Some(i) = rest.find("<text") {
        rest = &rest[i..];
        let open = rest.find('>').unwrap();
        let close = rest.find("</text>").unwrap();
        out.push(rest[open + 1..close].trim().to_string());
        rest = &rest[close..];
    }
    out
}

/// The cells of the table row whose first cell is `first`, after the heading `h2`.
fn row_after(html: &str, h2: &str, first: &str) -> Vec<String> {
    let start = html.find(&format!("<h2>{h2}</h2>")).expect(h2);
    let part = &html[start..];
    let key = format!("<td class=\"k\">{first}</td>");
    let i = part
        .find(&key)
        .unwrap_or_else(|| panic!("row {first} under {h2}"));
    let row = &part[i..part[i..].find("</tr>").unwrap() + i];
    row.split("<td")
        .skip(1)
        .map(|c| {
            let c = &c[c.find('>').unwrap() + 1..];
            c[..c.find("</td>").unwrap()].to_string()
        })
        .collect()
}

/// The header cells of the first table after `h2`.
fn head_after(html: &str, h2: &str) -> Vec<String> {
    let start = html.find(&format!("<h2>{h2}</h2>")).expect(h2);
    let part = &html[start..];
    let head = &part[..part.find("</thead>").unwrap()];
    head.split("<th")
        .skip(1)
        .filter(|c| !c.starts_with("ead"))
        .map(|c| {
            let c = &c[c.find('>').unwrap() + 1..];
            c[..c.find("</th>").unwrap()].to_string()
        })
        .collect()
}

/// `"401.8 kN"` → (401.8e3, "N"): a number with an SI-prefixed unit in base units.
fn si_value(cell: &str, unit: &str) -> f64 {
    let (num, u) = cell.split_once(' ').unwrap();
    let prefix = u
        .strip_suffix(unit)
        .unwrap_or_else(|| panic!("{cell}: not in {unit}"));
    let f = match prefix {
        "G" => 1e9,
        "M" => 1e6,
        "k" => 1e3,
        "" => 1.0,
        "m" => 1e-3,
        "µ" => 1e-6,
        "n" => 1e-9,
        p => panic!("prefix {p}"),
    };
    num.parse::<f64>().unwrap() * f
}

/// `"90.32 klbf"` → 90.32, checking the unit.
fn field_value(cell: &str, unit: &str) -> f64 {
    let (num, u) = cell.split_once(' ').unwrap();
    assert_eq!(u, unit, "{cell}");
    num.parse().unwrap()
}

fn close(a: f64, b: f64, rel: f64, what: &str) {
    assert!(
        (a - b).abs() <= rel * b.abs().max(1e-300),
        "{what}: {a} vs {b} (rel. tolerance {rel})"
    );
}

#[test]
fn field_report_and_figures_are_the_si_ones_in_field_units() {
    let tmp = tempfile::tempdir().unwrap();
    let si_dir = tmp.path().join("si");
    drillsim(&[
        "run",
        "--out",
        &s(&si_dir),
        "--duration",
        "2",
        "--window",
        "1:2",
        "--profile",
    ]);
    let field_dir = tmp.path().join("field");
    copy_dir(&si_dir, &field_dir);
    drillsim(&["report", &s(&si_dir)]);
    drillsim(&["report", &s(&field_dir), "--units", "field"]);
    let si = std::fs::read_to_string(si_dir.join("report.html")).unwrap();
    let field = std::fs::read_to_string(field_dir.join("report.html")).unwrap();

    // Window metrics: speeds in rpm, WOB in klbf, TOB in kft·lbf (4 significant digits).
    let (hs, hf) = (
        head_after(&si, "Window metrics"),
        head_after(&field, "Window metrics"),
    );
    assert_eq!(hs[1], "bit speed min [rad/s]");
    assert_eq!(hf[1], "bit speed min [rpm]");
    let (rs, rf) = (
        row_after(&si, "Window metrics", "1–2 s"),
        row_after(&field, "Window metrics", "1–2 s"),
    );
    for k in 1..=3 {
        let w: f64 = rs[k].parse().unwrap();
        let rpm: f64 = rf[k].parse().unwrap();
        close(rpm, w * RAD_S_TO_RPM, 1e-3, &hs[k]);
    }
    for k in 7..=9 {
        close(
            field_value(&rf[k], "klbf") * N_PER_KLBF,
            si_value(&rs[k], "N"),
            1e-3,
            &hs[k],
        );
    }
    close(
        field_value(&rf[10], "kft·lbf") * NM_PER_KFT_LBF,
        si_value(&rs[10], "N·m"),
        1e-3,
        "TOB mean",
    );
    close(
        field_value(&rf[12], "in") * M_PER_IN,
        si_value(&rs[12], "m"),
        1e-3,
        "max lateral",
    );

    // Static state: forces in klbf, the neutral point in ft.
    for key in [
        "total weight W",
        "hook load",
        "static weight on bit WOB_static",
    ] {
        close(
            field_value(&row_after(&field, "Static state", key)[1], "klbf") * N_PER_KLBF,
            si_value(&row_after(&si, "Static state", key)[1], "N"),
            1e-3,
            key,
        );
    }
    let key = "neutral-point depth";
    close(
        field_value(&row_after(&field, "Static state", key)[1], "ft") * M_PER_FT,
        field_value(&row_after(&si, "Static state", key)[1], "m"),
        1e-4,
        key,
    );

    // The case: section lengths in ft, diameters and the clearance in inches, ω_d in rpm.
    let (cs, cf) = (
        row_after(&si, "Case", "drill pipe"),
        row_after(&field, "Case", "drill pipe"),
    );
    close(
        field_value(&cf[1], "ft") * M_PER_FT,
        field_value(&cs[1], "m"),
        1e-4,
        "pipe length",
    );
    close(
        field_value(&cf[2], "in") * M_PER_IN,
        field_value(&cs[2], "mm") * 1e-3,
        1e-3,
        "pipe OD",
    );
    let g = row_after(&field, "Case", "borehole clearance")[1].clone();
    close(field_value(&g, "in") * M_PER_IN, 0.05, 1e-3, "clearance");
    let sp = row_after(&field, "Case", "set points")[1].clone();
    let rpm: f64 = sp["ω_d = ".len()..sp.find(" rpm").expect(&sp)]
        .parse()
        .unwrap();
    close(rpm, 15.0 * RAD_S_TO_RPM, 1e-3, "ω_d");

    // Figures: the axis descriptions name the units; SI ones are as they were.
    let texts = |dir: &Path, name: &str| svg_texts(&dir.join("plots").join(format!("{name}.svg")));
    let tf = texts(&field_dir, "time_response");
    for d in [
        "bit speed [rpm]",
        "top speed [rpm]",
        "WOB [klbf]",
        "TOB [kft·lbf]",
    ] {
        assert!(
            tf.iter().any(|t| t == d),
            "field time figure lacks {d}: {tf:?}"
        );
    }
    let ts = texts(&si_dir, "time_response");
    for d in [
        "bit speed [rad/s]",
        "top speed [rad/s]",
        "WOB [kN]",
        "TOB [kN·m]",
    ] {
        assert!(
            ts.iter().any(|t| t == d),
            "SI time figure lacks {d}: {ts:?}"
        );
    }
    let ef = texts(&field_dir, "along_string_envelope");
    for d in ["depth [ft]", "[in]", "[klbf]", "[ksi]"] {
        assert!(
            ef.iter().any(|t| t == d),
            "field envelope lacks {d}: {ef:?}"
        );
    }
    assert!(texts(&si_dir, "along_string_envelope").contains(&"depth [m]".to_string()));
    let jf = texts(&field_dir, "bit_trajectory");
    assert!(jf.contains(&"bit lateral y = v [in]".to_string()), "{jf:?}");

    // The plotted values: the field curves are the SI ones times the defining constants.
    let out = drillsim::plot::read_output(&si_dir).unwrap();
    let drillsim::plot::Output::Run(run) = &out else {
        panic!("not a run folder")
    };
    let fig = drillsim::plot::time_series::TimeResponse::new(run, 10.0);
    let p_si = fig.panels().unwrap();
    let p_field = fig
        .with_units(drillsim::case::units::DisplayUnits::Field)
        .panels()
        .unwrap();
    // SI panels: rad/s, kN, kN·m. Field per SI display unit:
    let factors = [RAD_S_TO_RPM, 1e3 / N_PER_KLBF, 1e3 / NM_PER_KFT_LBF];
    for (k, f) in [
        (0, factors[0]),
        (1, factors[0]),
        (2, factors[1]),
        (3, factors[2]),
    ] {
        let (a, b) = (&p_si[k].curves[0].y, &p_field[k].curves[0].y);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!(
                (y - x * f).abs() <= 1e-12 * (x * f).abs().max(1e-9),
                "panel {}: {y} vs {x} × {f}",
                p_si[k].y_desc
            );
        }
    }
}

#[test]
fn plot_units_field_draws_the_mc_figures_in_rpm_and_inches() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("mc");
    drillsim(&[
        "mc",
        "--samples",
        "4",
        "--duration",
        "0.5",
        "--window",
        "0.25:0.5",
        "--out",
        &s(&dir),
    ]);
    drillsim(&["plot", &s(&dir), "--units", "field"]);
    let plots = dir.join("plots");
    let speed = svg_texts(&plots.join("mc_bit_speed.svg"));
    assert!(
        speed.iter().any(|t| t == "mean bit speed [rpm]"),
        "{speed:?}"
    );
    let axial = svg_texts(&plots.join("mc_axial.svg"));
    assert!(
        axial
            .iter()
            .any(|t| t == "mean bit axial displacement u [in]"),
        "{axial:?}"
    );
    drillsim(&["report", &s(&dir), "--units", "field"]);
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let h = head_after(&html, "Window metrics");
    assert_eq!(h[2], "mean bit speed");
    let r = row_after(&html, "Window metrics", "0.25–0.5 s");
    assert!(r[2].ends_with(" rpm"), "{r:?}");
    assert!(
        r[8].ends_with(" klbf") && r[9].ends_with(" kft·lbf"),
        "{r:?}"
    );
}

#[test]
fn run_summary_names_the_si_unit_of_every_column() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    drillsim(&[
        "run",
        "--out",
        &s(&dir),
        "--duration",
        "0.2",
        "--profile",
        "--units",
        "field",
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let u = &v["units"];
    assert_eq!(u["files"], "si");
    assert_eq!(u["console"], "field");
    assert_eq!(u["console_units"]["angular_velocity"], "rpm");
    for (file, expected) in [
        (
            "timeseries.csv",
            &[
                ("time_s", "s"),
                ("bit_speed_rad_s", "rad/s"),
                ("bit_axial_velocity_m_s", "m/s"),
                ("bit_lateral_v_m", "m"),
                ("wob_n", "N"),
                ("tob_nm", "N·m"),
                ("motor_current_a", "A"),
                ("stress_e1_pa", "Pa"),
            ][..],
        ),
        (
            "profile.csv",
            &[
                ("node", "1"),
                ("depth_m", "m"),
                ("theta_u_rad", "rad"),
                ("theta_u_dot_rad_s", "rad/s"),
                ("contact_force_n", "N"),
                ("bending_stress_pa", "Pa"),
            ][..],
        ),
        (
            "profile_envelope.csv",
            &[("window", "1"), ("t0_s", "s"), ("max_excursion_m", "m")][..],
        ),
    ] {
        let cols = &u["columns"][file];
        // Every column of the file's header is named, and nothing else.
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let named = cols.as_object().expect(file);
        assert_eq!(named.len(), header.len(), "{file}");
        for h in &header {
            assert!(named.contains_key(*h), "{file}: column {h} has no unit");
        }
        for (c, unit) in expected {
            assert_eq!(cols[*c], *unit, "{file}: {c}");
        }
    }
}

#[test]
fn report_shows_each_sections_clearance_from_the_hole_size() {
    let tmp = tempfile::tempdir().unwrap();
    let case_text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/qiu-yang-2013/stick-slip-15.toml"),
    )
    .unwrap();
    let hole = 0.3;
    assert!(case_text.contains("clearance_m = 0.05\n"));
    let case_text = case_text.replace(
        "clearance_m = 0.05\n",
        &format!("hole_diameter_m = {hole}\n"),
    );
    let case = tmp.path().join("hole.toml");
    std::fs::write(&case, &case_text).unwrap();
    let dir = tmp.path().join("run");
    drillsim(&["run", &s(&case), "--out", &s(&dir), "--duration", "0.2"]);
    let field_dir = tmp.path().join("field");
    copy_dir(&dir, &field_dir);
    drillsim(&["report", &s(&dir)]);
    drillsim(&["report", &s(&field_dir), "--units", "field"]);
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let field = std::fs::read_to_string(field_dir.join("report.html")).unwrap();
    let case_part =
        |h: &str| h[h.find("<h2>Case</h2>").unwrap()..h.find("<details>").unwrap()].to_string();
    assert!(!case_part(&html).contains("NaN"), "{}", case_part(&html));
    let head = head_after(&html, "Case");
    assert_eq!(head.last().unwrap(), "wall clearance (hole − OD)/2");
    // OD of the pipe and the collar, from the case.
    for (name, od) in [("drill pipe", 0.127), ("drill collar", 0.2286)] {
        let g = (hole - od) / 2.0;
        let row = row_after(&html, "Case", name);
        close(field_value(row.last().unwrap(), "mm") * 1e-3, g, 1e-3, name);
        let row = row_after(&field, "Case", name);
        close(
            field_value(row.last().unwrap(), "in") * M_PER_IN,
            g,
            1e-3,
            name,
        );
    }
    let b = row_after(&html, "Case", "borehole")[1].clone();
    assert!(b.starts_with("hole diameter 300.0 mm"), "{b}");
}
