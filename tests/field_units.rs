//! Issue 10, items 3 and 4: values with units, and the operating inputs (rpm, WOB, ramps, off
//! bottom).
//!
//! References: the defining constants of the customary units (1 in = 0.0254 m, 1 ft = 0.3048 m,
//! 1 lb = 0.45359237 kg, 1 lbf = 1 lb × 9.80665 m/s² = 4.4482216152605 N, 1 US gal =
//! 3.785411784e-3 m³, 1 rpm = 2π/60 rad/s); the closed-form weight `W = Σ ρ g A L + Σ m_s g` of
//! the paper case; `r_h = 1 − WOB/W`; linear interpolation on a ramp.

use drillsim::case::units::Quantity;
use drillsim::case::{BUILTIN_CASE_TOML, parse_case};
use drillsim::model::Model;
use drillsim::solvers::solve_static;
use std::f64::consts::PI;
use std::process::Command;

const IN: f64 = 0.0254;
const FT: f64 = 0.3048;
const LB: f64 = 0.453_592_37;
const LBF: f64 = LB * 9.806_65;
const GAL: f64 = 3.785_411_784e-3;
const RPM: f64 = 2.0 * PI / 60.0;
/// `uom` states lb, lbf, kip and gal to 7 significant digits (see src/case/units.rs).
const UOM_CUSTOMARY: f64 = 2e-7;
const EXACT: f64 = 1e-15;

#[test]
fn every_accepted_unit_converts_to_its_si_value() {
    use Quantity::*;
    #[rustfmt::skip]
    let table: &[(Quantity, &str, f64, f64)] = &[
        (Length, "5 in", 5.0 * IN, EXACT),
        (Length, "12.25 in", 12.25 * IN, EXACT),
        (Length, "1000 ft", 1000.0 * FT, EXACT),
        (Length, "1000ft", 1000.0 * FT, EXACT),
        (Length, "3 yd", 3.0 * 3.0 * FT, EXACT),
        (Length, "2 mi", 2.0 * 5280.0 * FT, EXACT),
        (Length, "127 mm", 0.127, EXACT),
        (Length, "3 km", 3000.0, EXACT),
        (Length, "1.5 m", 1.5, EXACT),
        (Force, "30 klbf", 30e3 * LBF, UOM_CUSTOMARY),
        (Force, "30 klb", 30e3 * LBF, UOM_CUSTOMARY),
        (Force, "30 kip", 30e3 * LBF, UOM_CUSTOMARY),
        (Force, "45000 lbf", 45e3 * LBF, UOM_CUSTOMARY),
        (Force, "200 kN", 200e3, EXACT),
        (Force, "1 MN", 1e6, EXACT),
        (Force, "10 kgf", 10.0 * 9.806_65, EXACT),
        (Torque, "25 kft.lbf", 25e3 * LBF * FT, UOM_CUSTOMARY),
        (Torque, "25 kft·lbf", 25e3 * LBF * FT, UOM_CUSTOMARY),
        (Torque, "1000 ft.lbf", 1e3 * LBF * FT, UOM_CUSTOMARY),
        (Torque, "1000 lbf.ft", 1e3 * LBF * FT, UOM_CUSTOMARY),
        (Torque, "30 kN.m", 30e3, EXACT),
        (Torque, "300 N.m", 300.0, EXACT),
        (Pressure, "30 Mpsi", 30e6 * LBF / (IN * IN), UOM_CUSTOMARY),
        (Pressure, "5000 psi", 5000.0 * LBF / (IN * IN), UOM_CUSTOMARY),
        (Pressure, "60 ksi", 60e3 * LBF / (IN * IN), UOM_CUSTOMARY),
        (Pressure, "210 GPa", 210e9, EXACT),
        (Pressure, "200 bar", 200e5, EXACT),
        (Density, "8.5 ppg", 8.5 * LB / GAL, UOM_CUSTOMARY),
        (Density, "10 lb/gal", 10.0 * LB / GAL, UOM_CUSTOMARY),
        (Density, "490 lb/ft3", 490.0 * LB / (FT * FT * FT), UOM_CUSTOMARY),
        (Density, "1.2 g/cc", 1200.0, EXACT),
        (Density, "1.2 g/cm³", 1200.0, EXACT),
        (Density, "7850 kg/m3", 7850.0, EXACT),
        (AngularVelocity, "120 rpm", 120.0 * RPM, EXACT),
        (AngularVelocity, "120 RPM", 120.0 * RPM, EXACT),
        (AngularVelocity, "2 rps", 2.0 * 2.0 * PI, EXACT),
        (AngularVelocity, "12.5 rad/s", 12.5, EXACT),
        (Mass, "1000 lb", 1000.0 * LB, UOM_CUSTOMARY),
        (Mass, "2 t", 2000.0, EXACT),
        (Mass, "500 kg", 500.0, EXACT),
        (Stiffness, "100 klbf/in", 100e3 * LBF / IN, UOM_CUSTOMARY),
        (Stiffness, "10 MN/m", 10e6, EXACT),
        (Time, "2 min", 120.0, EXACT),
        (Time, "1 h", 3600.0, EXACT),
        (Time, "200 ms", 0.2, EXACT),
        (Acceleration, "32.174 ft/s²", 32.174 * FT, EXACT),
        (Acceleration, "32.174 ft/s2", 32.174 * FT, EXACT),
        (Acceleration, "9.81 m/s²", 9.81, EXACT),
    ];
    for &(q, text, si, rtol) in table {
        let got = q
            .parse(text)
            .unwrap_or_else(|e| panic!("{text} as {q:?}: {e}"));
        assert!(
            (got - si).abs() <= rtol * si.abs(),
            "{text}: {got} vs {si} (relative {:e})",
            (got / si - 1.0).abs()
        );
    }
}

#[test]
fn a_unit_of_another_quantity_is_refused_with_the_field_unit_and_accepted_units() {
    let text = BUILTIN_CASE_TOML.replace("length_m = 1000.0", "length_m = \"1000 lbf\"");
    let err = parse_case("bad.toml", &text).expect_err("refused");
    let msg = err.to_string();
    let line = 1 + BUILTIN_CASE_TOML[..BUILTIN_CASE_TOML.find("length_m = 1000.0").unwrap()]
        .matches('\n')
        .count();
    for fragment in [
        "sections[0].length_m",
        "unit `lbf` is not a unit of length",
        "a number in m or a string with a length unit",
        "in, ft",
        &format!("at line {line}"),
    ] {
        assert!(msg.contains(fragment), "{fragment:?} missing in: {msg}");
    }
}

/// The paper case with the lines `from` replaced by `to`.
fn edited(edits: &[(&str, &str)]) -> String {
    let mut t = BUILTIN_CASE_TOML.to_owned();
    for (from, to) in edits {
        assert!(t.contains(from), "{from}");
        t = t.replacen(from, to, 1);
    }
    t
}

/// The paper case in field units: the same values written with units, each converted here with
/// the defining constants through the same factor (`x ft` = x · 0.3048 m).
fn field_and_si() -> (String, String) {
    let field = edited(&[
        ("length_m = 1000.0", "length_m = \"3280 ft\""),
        ("outer_diameter_m = 0.127", "outer_diameter_m = \"5 in\""),
        ("inner_diameter_m = 0.095", "inner_diameter_m = \"3.75 in\""),
        ("length_m = 200.0", "length_m = \"656 ft\""),
        ("outer_diameter_m = 0.2286", "outer_diameter_m = \"9 in\""),
        ("inner_diameter_m = 0.0762", "inner_diameter_m = \"3 in\""),
        ("depth_m = 1000.0", "depth_m = \"3280 ft\""),
        ("clearance_m = 0.05", "clearance_m = \"2 in\""),
        ("desired_speed_rad_s = 15.0", "desired_speed_rpm = 140.0"),
        (
            "[borehole]",
            "[fluid]\ndensity_kg_m3 = \"1.2 g/cc\"\n\n[borehole]",
        ),
    ]);
    let f = |x: f64| format!("{x:?}");
    let si = edited(&[
        (
            "length_m = 1000.0",
            &format!("length_m = {}", f(3280.0 * FT)),
        ),
        (
            "outer_diameter_m = 0.127",
            &format!("outer_diameter_m = {}", f(5.0 * IN)),
        ),
        (
            "inner_diameter_m = 0.095",
            &format!("inner_diameter_m = {}", f(3.75 * IN)),
        ),
        ("length_m = 200.0", &format!("length_m = {}", f(656.0 * FT))),
        (
            "outer_diameter_m = 0.2286",
            &format!("outer_diameter_m = {}", f(9.0 * IN)),
        ),
        (
            "inner_diameter_m = 0.0762",
            &format!("inner_diameter_m = {}", f(3.0 * IN)),
        ),
        ("depth_m = 1000.0", &format!("depth_m = {}", f(3280.0 * FT))),
        ("depth_m = 1200.0", &format!("depth_m = {}", f(3936.0 * FT))),
        (
            "clearance_m = 0.05",
            &format!("clearance_m = {}", f(2.0 * IN)),
        ),
        (
            "desired_speed_rad_s = 15.0",
            &format!("desired_speed_rad_s = {}", f(140.0 * RPM)),
        ),
        (
            "[borehole]",
            "[fluid]\ndensity_kg_m3 = 1200.0\n\n[borehole]",
        ),
    ]);
    // The field case's second stabilizer sits at the bit: 3936 ft.
    let field = field.replacen("depth_m = 1200.0", "depth_m = \"3936 ft\"", 1);
    (field, si)
}

#[test]
fn field_and_si_versions_give_identical_summaries() {
    let (field, si) = field_and_si();
    let (cf, _) = parse_case("field", &field).expect("field case");
    let (cs, _) = parse_case("si", &si).expect("SI case");
    assert_eq!(cf, cs, "the resolved cases differ");
    let dir = tempfile::tempdir().unwrap();
    let mut summaries = Vec::new();
    for (name, text) in [("field", &field), ("si", &si)] {
        let path = dir.path().join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        let out = dir.path().join(name);
        let status = Command::new(env!("CARGO_BIN_EXE_drillsim"))
            .args(["run", path.to_str().unwrap(), "--duration", "0.5", "--out"])
            .arg(&out)
            .args(["--units", if name == "field" { "field" } else { "si" }])
            .output()
            .unwrap();
        assert!(
            status.status.success(),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let units = v["units"]["console"].as_str().unwrap().to_owned();
        assert_eq!(units, name);
        assert_eq!(v["units"]["files"], "si");
        let obj = v.as_object_mut().unwrap();
        for k in ["case", "wall_time_s", "units"] {
            obj.remove(k);
        }
        summaries.push(v);
    }
    assert_eq!(summaries[0], summaries[1]);
}

/// `W = Σ ρ g A L + Σ m_s g` of the paper case [N], from docs/model.md §15's values.
fn paper_weight() -> f64 {
    let area = |d: f64, di: f64| PI / 4.0 * (d * d - di * di);
    let g = 9.84;
    7850.0 * g * (area(0.127, 0.095) * 1000.0 + area(0.2286, 0.0762) * 200.0) + 2.0 * 500.0 * g
}

#[test]
fn wob_and_hook_load_ratio_are_the_same_set_point() {
    let w = paper_weight();
    let wob = 0.4 * w;
    let text = edited(&[("hook_load_ratio = 0.6", &format!("wob_n = {wob:?}"))]);
    let (case, _) = parse_case("wob", &text).unwrap();
    assert!((case.operation.hook_load_ratio - 0.6).abs() < 1e-12);
    assert_eq!(case.operation.wob_n, None);
    let model = Model::new(&case).unwrap();
    let st = solve_static(&model, model.schedule.initial()).unwrap();
    assert!((st.wob_static_n - wob).abs() < 1e-9 * wob);
    // In klbf, through the units.
    let text = edited(&[("hook_load_ratio = 0.6", "wob_n = \"45 klbf\"")]);
    let (case, _) = parse_case("klbf", &text).unwrap();
    let expected = 1.0 - 45e3 * LBF / w;
    assert!((case.operation.hook_load_ratio - expected).abs() < 1e-6);
    // rpm.
    let text = edited(&[("desired_speed_rad_s = 15.0", "desired_speed_rpm = 120")]);
    let (case, _) = parse_case("rpm", &text).unwrap();
    assert!((case.operation.desired_speed_rad_s - 4.0 * PI).abs() < 1e-14);
}

/// The line of the first occurrence of `needle` in `text` (1-based).
fn line_of(text: &str, needle: &str) -> usize {
    1 + text[..text.find(needle).unwrap()].matches('\n').count()
}

#[test]
fn set_points_take_exactly_one_of_each_pair() {
    let cases = [
        (
            edited(&[(
                "hook_load_ratio = 0.6",
                "hook_load_ratio = 0.6\nwob_n = 1e5",
            )]),
            "operation.wob_n",
            "exactly one of hook_load_ratio, wob_n",
            "wob_n = 1e5",
        ),
        (
            edited(&[(
                "desired_speed_rad_s = 15.0",
                "desired_speed_rad_s = 15.0\ndesired_speed_rpm = 120",
            )]),
            "operation.desired_speed_rpm",
            "exactly one of desired_speed_rad_s, desired_speed_rpm",
            "desired_speed_rpm",
        ),
        (
            edited(&[("hook_load_ratio = 0.6", "wob_n = \"2000 kN\"")]),
            "operation.wob_n",
            "must be less than the total (buoyed) weight of the string W =",
            "wob_n",
        ),
        (
            edited(&[("hook_load_ratio = 0.6", "wob_n = -1.0")]),
            "operation.wob_n",
            "must be > 0",
            "wob_n",
        ),
        (
            edited(&[("hook_load_ratio = 0.6", "")]),
            "operation.hook_load_ratio",
            "is required on bottom: give hook_load_ratio",
            "[operation]",
        ),
        (
            edited(&[(
                "hook_load_ratio = 0.6",
                "hook_load_ratio = 0.6\noff_bottom = true",
            )]),
            "operation.hook_load_ratio",
            "must be left out with off_bottom = true",
            "hook_load_ratio = 0.6",
        ),
    ];
    for (text, field, rule, at) in cases {
        let err = parse_case("bad", &text).expect_err(field);
        let p = err
            .problems()
            .iter()
            .find(|p| p.field.as_deref() == Some(field))
            .unwrap_or_else(|| panic!("no problem on {field}: {err}"));
        assert!(p.rule.contains(rule), "{field}: {}", p.rule);
        assert_eq!(p.line, Some(line_of(&text, at)), "{field}: {err}");
    }
}

#[test]
fn a_ramp_interpolates_the_operating_point() {
    // r_h 0.6 → 0.8 and ω_d 15 → 25 rad/s over 2 s from t = 1 s; the midpoint is at t = 2 s.
    let text = format!(
        "{}\n[[operation.changes]]\ntime_s = 1.0\nramp_s = 2.0\nhook_load_ratio = 0.8\n\
         desired_speed_rad_s = 25.0\n",
        BUILTIN_CASE_TOML
    );
    let (case, _) = parse_case("ramp", &text).unwrap();
    let model = Model::new(&case).unwrap();
    let s = &model.schedule;
    let dt = 2e-4;
    let w = paper_weight();
    let mid = s.point(s.index_at_step(10_000, dt));
    assert!((mid.desired_speed - 20.0).abs() < 1e-12);
    assert!((mid.hook_load_ratio - 0.7).abs() < 1e-12);
    assert!((mid.static_wob - 0.3 * w).abs() < 1e-9 * w);
    assert!((mid.hook_load - 0.7 * w).abs() < 1e-9 * w);
    assert!((mid.command_voltage - 6.0 * 7.2 * 20.0).abs() < 1e-9);
    let rop = 1.35e-8 * 0.3 * w * 20f64.sqrt() - 1.9e-4;
    assert!((mid.rate_of_penetration - rop).abs() < 1e-12);
    assert!((mid.depth_of_cut - 2.0 * PI * rop / 20.0).abs() < 1e-12);
    // Before the ramp and after it: the stored points, stepped keys.
    assert_eq!(s.index_at_step(4_999, dt), 0);
    let end = s.index_at_step(15_000, dt);
    assert_eq!(end, 1);
    assert_eq!(s.point(end).hook_load_ratio, 0.8);
    // Each ramp step is interpolated at its own time.
    let a = s.point(s.index_at_step(7_500, dt));
    assert!((a.hook_load_ratio - 0.65).abs() < 1e-12);
}

#[test]
fn off_bottom_means_no_rock_contact_and_the_hook_carries_the_weight() {
    let text = edited(&[("hook_load_ratio = 0.6", "off_bottom = true")]);
    let (case, _) = parse_case("off", &text).unwrap();
    let model = Model::new(&case).unwrap();
    let w = paper_weight();
    let op = model.schedule.initial();
    assert!(op.off_bottom);
    assert!((op.hook_load - w).abs() < 1e-9 * w);
    assert_eq!(op.static_wob, 0.0);
    let mut wob_max: f64 = 0.0;
    let mut tob_max: f64 = 0.0;
    let q0 = solve_static(&model, op).unwrap().q0;
    let v0 = drillsim::simulation::initial_velocity(&model);
    let mut scheme = drillsim::solvers::PaperScheme::new(&model, 2e-4).unwrap();
    scheme
        .run(
            &model,
            &q0,
            &v0,
            1000,
            &mut drillsim::solvers::NoNoise,
            &mut |v: &drillsim::solvers::StepView<'_>| {
                wob_max = wob_max.max(v.forces.wob.abs());
                tob_max = tob_max.max(v.forces.tob.abs());
                std::ops::ControlFlow::Continue(())
            },
        )
        .unwrap();
    assert_eq!(wob_max, 0.0);
    assert_eq!(tob_max, 0.0);
    // Lifting later with a ramp: the WOB falls to 0 by the end.
    let text = format!(
        "{}\n[[operation.changes]]\ntime_s = 1.0\nramp_s = 1.0\noff_bottom = true\n",
        BUILTIN_CASE_TOML
    );
    let (case, _) = parse_case("lift", &text).unwrap();
    let model = Model::new(&case).unwrap();
    let s = &model.schedule;
    assert!((s.point(s.index_at_step(7_500, 2e-4)).hook_load_ratio - 0.8).abs() < 1e-12);
    let end = s.point(s.index_at_step(10_000, 2e-4));
    assert!(end.off_bottom && end.static_wob == 0.0);
}

/// `--units field` on the console: every displacement (the static axial displacements, the
/// buckled lateral table, the window's largest lateral excursion) in inches and the bending stress
/// in psi, each the SI console value converted with 1 in = 0.0254 m and 1 psi = 1 lbf/in²
/// (to the printed digits: five significant ones at the least); depths in ft and forces in klbf
/// as before.
#[test]
fn field_console_gives_displacements_in_inches_and_stress_in_psi() {
    let console = |args: &[&str]| -> String {
        let o = Command::new(env!("CARGO_BIN_EXE_drillsim"))
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // The number after `key` on the first line holding it, and the word after that number.
    let after = |text: &str, key: &str| -> (f64, String) {
        let rest = text
            .lines()
            .find_map(|l| l.split_once(key).map(|(_, r)| r.to_owned()))
            .unwrap_or_else(|| panic!("no `{key}` in\n{text}"));
        let mut words = rest.split_whitespace();
        let v = words.next().unwrap().trim_end_matches([',', ';']);
        let unit = words.next().unwrap_or("").trim_end_matches([',', ';']);
        (v.parse().unwrap(), unit.to_owned())
    };
    let close = |field: f64, si: f64, factor: f64, what: &str| {
        assert!(
            (field - si * factor).abs() <= 1e-4 * (si * factor).abs(),
            "{what}: {field} against {si} × {factor}"
        );
    };
    let psi = LBF / (IN * IN);
    let st = ["static", "--geometric-stiffness", "static"];
    let (si, field) = (
        console(&[&st[..], &["--units", "si"]].concat()),
        console(&[&st[..], &["--units", "field"]].concat()),
    );
    for key in ["bit axial displacement", "top axial displacement"] {
        let ((s, su), (f, fu)) = (after(&si, key), after(&field, key));
        assert_eq!((su.as_str(), fu.as_str()), ("m", "in"), "{key}");
        close(f, s, 1.0 / IN, key);
    }
    let ((s, su), (f, fu)) = (
        after(&si, "largest bending stress"),
        after(&field, "largest bending stress"),
    );
    assert_eq!((su.as_str(), fu.as_str()), ("Pa", "psi"));
    close(f, s, 1.0 / psi, "bending stress");
    // The lateral table: header units, then node 24's row (depth, v, w, contact force).
    assert!(si.contains("depth [m]") && si.contains("v [m]") && si.contains("w [m]"));
    assert!(field.contains("depth [ft]") && field.contains("v [in]") && field.contains("w [in]"));
    let row = |text: &str| -> Vec<f64> {
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with("24 "))
            .unwrap_or_else(|| panic!("no row of node 24 in\n{text}"));
        line.split_whitespace()
            .skip(1)
            .take(4)
            .map(|w| w.parse().unwrap())
            .collect()
    };
    let (rs, rf) = (row(&si), row(&field));
    // Depths are printed to 0.01.
    assert!(
        (rf[0] - rs[0] / FT).abs() <= 0.006,
        "depth {} against {}",
        rf[0],
        rs[0]
    );
    close(rf[1], rs[1], 1.0 / IN, "v");
    close(rf[2], rs[2], 1.0 / IN, "w");
    close(rf[3], rs[3], 1.0 / (1e3 * LBF), "contact force");

    let dir = tempfile::tempdir().unwrap();
    let run = |units: &str| {
        let out = dir.path().join(units);
        console(&[
            "run",
            "--duration",
            "1",
            "--window",
            "0:1",
            "--units",
            units,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let ((s, su), (f, fu)) = (
        after(&run("si"), "max lateral"),
        after(&run("field"), "max lateral"),
    );
    assert_eq!((su.as_str(), fu.as_str()), ("m", "in"));
    // Printed to four significant digits.
    assert!(
        (f - s / IN).abs() <= 1e-3 * (s / IN).abs(),
        "max lateral {f} in against {s} m"
    );
}
