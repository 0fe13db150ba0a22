//! The `drillsim` command: outputs of `run` and `static`, and the refusals of issue 2 point 6
//! (bad input exits with status 2 before any work; a diverging run exits non-zero and says so).

mod common;

use std::path::Path;
use std::process::{Command, Output};

fn drillsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn write_case(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

fn line_of(text: &str, needle: &str) -> usize {
    1 + text
        .lines()
        .position(|l| l.trim_start().starts_with(needle))
        .expect("needle in text")
}

#[test]
fn builtin_run_writes_outputs_and_reports_stick_slip() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = drillsim(&["run", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("STICK-SLIP"), "{}", stdout(&o));

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "case",
        "dofs",
        "dt",
        "integrator",
        "steps",
        "wall_time_s",
        "status",
        "static",
        "windows",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    for key in [
        "total_weight_n",
        "hook_load_n",
        "wob_static_n",
        "bit_axial_displacement_m",
        "top_axial_displacement_m",
        "neutral_point_depth_m",
    ] {
        assert!(summary["static"].get(key).is_some(), "static lacks {key}");
    }
    assert_eq!(summary["status"], "ok");
    assert_eq!(summary["dofs"], 106);
    assert_eq!(summary["steps"], 400_000);
    assert_eq!(summary["integrator"], "paper");
    let w = &summary["windows"][0];
    for key in [
        "t0",
        "t1",
        "bit_speed",
        "ssi",
        "stick_slip",
        "period_s",
        "cycles",
        "wob",
        "tob",
        "bit_bounce_fraction",
        "max_lateral_m",
    ] {
        assert!(w.get(key).is_some(), "window lacks {key}");
    }
    for group in ["bit_speed", "wob", "tob"] {
        for key in ["min", "max", "mean"] {
            assert!(w[group][key].is_f64(), "{group}.{key}");
        }
    }
    assert_eq!(w["t0"], 40.0); // default window: the second half of 80 s
    assert_eq!(w["t1"], 80.0);
    assert_eq!(w["stick_slip"], true);
    // 40 s of a cycle of about 3.7 s: cycles = window / period, and no warning.
    let (period, cycles) = (
        w["period_s"].as_f64().unwrap(),
        w["cycles"].as_f64().unwrap(),
    );
    assert!((3.0..4.5).contains(&period), "period {period}");
    assert!((cycles - 40.0 / period).abs() < 1e-9, "cycles {cycles}");
    assert_eq!(summary["warnings"], serde_json::json!([]));
    assert!(
        stdout(&o).contains(&format!("period {period:.2} s ({cycles:.1} cycles)")),
        "{}",
        stdout(&o)
    );

    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for c in [
        "time_s",
        "bit_speed_rad_s",
        "top_speed_rad_s",
        "bit_axial_displacement_m",
        "bit_axial_velocity_m_s",
        "bit_lateral_v_m",
        "bit_lateral_w_m",
        "wob_n",
        "tob_nm",
        "motor_current_a",
        "motor_torque_nm",
        "stress_e1_pa",
        "stress_e30_pa",
    ] {
        assert!(header.contains(&c), "missing column {c}");
    }
    assert_eq!(header.len(), 11 + 30);
    assert_eq!(lines.count(), 8001, "one row per 0.01 s over 80 s");
    assert!(!out.join("timeseries.csv.partial").exists());
}

#[test]
fn windows_and_overrides_are_honoured() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let o = drillsim(&[
        "run",
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "2",
        "--dt",
        "1e-4",
        "--window",
        "0:1",
        "--window",
        "1:2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["steps"], 20_000);
    assert_eq!(s["dt"], 1e-4);
    assert_eq!(s["windows"].as_array().unwrap().len(), 2);
    assert_eq!(s["windows"][1]["t0"], 1.0);
}

#[test]
fn at_most_64_windows_are_taken_and_more_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let case = "examples/qiu-yang-2013/mc-s0-200.toml";
    let windows = |count: usize| -> Vec<String> {
        (0..count)
            .flat_map(|k| {
                [
                    "--window".to_string(),
                    format!("0:{}", 0.1 + 0.001 * k as f64),
                ]
            })
            .collect()
    };
    for (cmd, extra) in [("run", vec![]), ("mc", vec![case, "--samples", "2"])] {
        let out = dir.path().join(format!("{cmd}-65"));
        let mut args = vec![cmd];
        args.extend(extra.iter().copied());
        let many = windows(65);
        args.extend(["--duration", "0.2", "--out", out.to_str().unwrap()]);
        args.extend(many.iter().map(String::as_str));
        let o = drillsim(&args);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("--window given 65 times: at most 64 windows"),
            "{cmd}: {}",
            stderr(&o)
        );
        assert!(!out.exists(), "{cmd}: nothing is written");
    }
    let out = dir.path().join("run-64");
    let many = windows(64);
    let mut args = vec!["run", "--duration", "0.2", "--out", out.to_str().unwrap()];
    args.extend(many.iter().map(String::as_str));
    let o = drillsim(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["windows"].as_array().unwrap().len(), 64);
}

#[test]
fn static_command_prints_the_state_and_json() {
    let o = drillsim(&["static"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for needle in [
        "total weight",
        "hook load",
        "WOB_static",
        "neutral point",
        "axial force",
    ] {
        assert!(text.contains(needle), "missing {needle}");
    }
    let o = drillsim(&["static", "--json"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["axial_force_below_n"].as_array().unwrap().len(), 31);
    let wob = v["wob_static_n"].as_f64().unwrap();
    assert!((wob / 4.0178e5 - 1.0).abs() < 1e-4);
}

#[test]
fn a_time_step_past_the_stability_limit_is_refused_with_the_limit_and_a_safe_step() {
    let dir = tempfile::tempdir().unwrap();
    let text = common::example_text("stick-slip-15.toml").replace("dt_s = 2e-4", "dt_s = 3e-4");
    let case = write_case(dir.path(), "unstable.toml", &text);
    let out = dir.path().join("out");
    let o = drillsim(&["run", &case, "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("simulation.dt_s") && err.contains("3e-4"),
        "{err}"
    );
    assert!(
        err.contains("stability limit") && err.contains("2.589"),
        "limit 2.589e-4 s expected: {err}"
    );
    assert!(err.contains("a safe step is"), "{err}");
    // The safe step is printed with 4 significant digits.
    let safe = err.split("a safe step is ").nth(1).unwrap();
    let safe = safe.split(" s").next().unwrap();
    let mantissa = safe.split('e').next().unwrap().replace(['.', '-'], "");
    assert!(
        mantissa.trim_start_matches('0').len() <= 4 && safe.parse::<f64>().is_ok(),
        "safe step `{safe}` should have at most 4 significant digits: {err}"
    );
    assert!(
        err.contains(&format!("line {}", line_of(&text, "dt_s"))),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written for refused input");

    let o = drillsim(&["run", "--dt", "5e-4", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--dt") && stderr(&o).contains("stability limit"));
}

#[test]
fn bad_windows_durations_and_cases_are_refused_with_status_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o_str = out.to_str().unwrap();
    for args in [
        vec!["run", "--out", o_str, "--window", "70:90"],
        vec!["run", "--out", o_str, "--window", "5:3"],
        vec!["run", "--out", o_str, "--window", "-1:3"],
        vec!["run", "--out", o_str, "--window", "abc"],
        vec!["run", "--out", o_str, "--duration", "-1"],
        vec!["run", "--out", o_str, "--dt", "0"],
    ] {
        let o = drillsim(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} wrote output");
    }
    let o = drillsim(&["run", "--out", o_str, "--window", "70:90"]);
    assert!(
        stderr(&o).contains("70:90") && stderr(&o).contains("duration"),
        "{}",
        stderr(&o)
    );

    let text = common::example_text("stick-slip-15.toml").replacen(
        "inner_diameter_m = 0.095",
        "inner_diameter_m = 0.2",
        1,
    );
    let case = write_case(dir.path(), "bad.toml", &text);
    let o = drillsim(&["run", &case, "--out", o_str]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("inner_diameter_m")
            && err.contains("0.2")
            && err.contains(&format!("line {}", line_of(&text, "inner_diameter_m"))),
        "{err}"
    );
    assert!(!out.exists());

    let o = drillsim(&["run", "/nonexistent/case.toml", "--out", o_str]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/case.toml"));

    let fixed = common::example_text("stick-slip-15.toml")
        .replace("fix_torsion = false", "fix_torsion = true");
    let case = write_case(dir.path(), "fixed.toml", &fixed);
    let o = drillsim(&["run", &case, "--out", o_str]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("top.fix_torsion"));
}

#[test]
fn a_diverging_run_stops_names_time_and_dof_and_says_diverged() {
    let dir = tempfile::tempdir().unwrap();
    // A wall far stiffer than the step can resolve, touched from the start.
    let text = common::example_text("stick-slip-15.toml")
        .replace("clearance_m = 0.05", "clearance_m = 1e-7")
        .replace(
            "# wall_stiffness_n_m omitted: k_w = k_c of the rock",
            "wall_stiffness_n_m = 1e14",
        );
    let case = write_case(dir.path(), "stiff-wall.toml", &text);
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("summary.json"), r#"{"status": "ok"}"#).unwrap(); // stale
    let o = drillsim(&[
        "run",
        &case,
        "--out",
        out.to_str().unwrap(),
        "--duration",
        "5",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("diverged at t =") && err.contains("node"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["status"], "diverged");
    assert!(s["divergence"]["time_s"].as_f64().unwrap() < 5.0);
    assert!(
        s["divergence"]["quantity"]
            .as_str()
            .unwrap()
            .contains("node")
    );
    assert!((s["steps"].as_u64().unwrap()) < 25_000);
    assert!(s["windows"].as_array().unwrap().is_empty());
}

/// Time steps print with 4 significant digits in the banners of `run` and `mc` and in the
/// Monte Carlo figures' subtitles (issue 8 item 6), not 16.
#[test]
fn time_steps_print_with_four_significant_digits() {
    let dir = tempfile::tempdir().unwrap();
    let dt = "3.225806451612903e-4";
    let run = dir.path().join("run");
    let o = drillsim(&[
        "run",
        "--integrator",
        "central",
        "--dt",
        dt,
        "--duration",
        "0.5",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("Δt = 3.226e-4 s,"), "{}", stderr(&o));
    assert!(!stderr(&o).contains("3.2258"), "{}", stderr(&o));
    let mc = dir.path().join("mc");
    let o = drillsim(&[
        "mc",
        "--integrator",
        "central",
        "--dt",
        dt,
        "--duration",
        "0.5",
        "--samples",
        "2",
        "--threads",
        "1",
        "--out",
        mc.to_str().unwrap(),
        "--plots",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("Δt = 3.226e-4 s,"), "{}", stderr(&o));
    let svg = std::fs::read_to_string(mc.join("plots/mc_bit_speed.svg")).unwrap();
    assert!(
        svg.contains("Δt = 3.226e-4 s"),
        "subtitle of mc_bit_speed.svg"
    );
    assert!(!svg.contains("3.2258"), "16 digits in mc_bit_speed.svg");
}

/// A window holding fewer than two periods is warned about on stderr and in summary.json
/// (issue 8 item 4).
#[test]
fn a_window_without_two_cycles_is_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = drillsim(&[
        "run",
        "--integrator",
        "central",
        "--dt",
        "auto",
        "--duration",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let w = &summary["windows"][0];
    assert_eq!((w["t0"].as_f64(), w["t1"].as_f64()), (Some(4.0), Some(8.0)));
    assert_eq!(w["stick_slip"], true);
    assert!(w["period_s"].is_null() && w["cycles"].is_null(), "{w}");
    let warnings = summary["warnings"].as_array().unwrap();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    let text = warnings[0].as_str().unwrap();
    assert!(
        text.contains("window 4–8 s") && text.contains("widen"),
        "{text}"
    );
    assert!(
        stderr(&o).contains(&format!("warning: {text}")),
        "{}",
        stderr(&o)
    );
}

#[test]
fn the_default_window_is_the_second_half_after_the_last_set_point_change() {
    // speed-up-30 switches from 15 to 30 rad/s at 40 s: run to 48 s, the window is 44–48 s
    // (half of the 8 s after the switch), not 24–48 s, which would straddle the switch's
    // transient. Without a change inside the run (cut at 30 s) it is the run's second half.
    let dir = tempfile::tempdir().unwrap();
    let case = common::example_path("speed-up-30.toml");
    for (duration, t0) in [("48", 44.0), ("30", 15.0)] {
        let out = dir.path().join(format!("out-{duration}"));
        let o = drillsim(&[
            "run",
            case.to_str().unwrap(),
            "--integrator",
            "central",
            "--dt",
            "auto",
            "--duration",
            duration,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let w = &s["windows"][0];
        assert_eq!(w["t0"].as_f64(), Some(t0), "{w}");
        assert_eq!(w["t1"].as_f64(), Some(duration.parse().unwrap()));
        // A change the shortened run never reaches is not listed as applied, and is warned about.
        let changes = s["set_point_changes"].as_array().unwrap().len();
        let warned = s["warnings"].as_array().unwrap().iter().any(|w| {
            w.as_str()
                .unwrap()
                .contains("operation.changes[0] at 40 s lies beyond")
        });
        if duration == "30" {
            assert_eq!(changes, 0);
            assert!(warned, "{}", s["warnings"]);
            assert!(stderr(&o).contains("warning: operation.changes[0] at 40 s"));
        } else {
            assert_eq!(changes, 1);
            assert!(!warned);
        }
    }
}

#[test]
fn central_is_refused_past_its_own_limit_with_the_contacts_and_runs_below_it() {
    // `central`'s limit is 2/ω_max with the rock and wall springs engaged (docs/model.md §12);
    // tests/stability_limits.rs checks that value against a dense eigensolution.
    let model = common::example_model("stick-slip-15.toml");
    let l = drillsim::solvers::limits(&model, drillsim::case::IntegratorKind::Central).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o_str = out.to_str().unwrap();
    let case = common::example_path("stick-slip-15.toml");
    let case = case.to_str().unwrap();
    let run = |dt: f64| {
        let dt = format!("{dt:e}");
        drillsim(&[
            "run",
            case,
            "--integrator",
            "central",
            "--dt",
            &dt,
            "--duration",
            "0.5",
            "--out",
            o_str,
        ])
    };
    let o = run(1.01 * l.dt_contact);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("--dt") && err.contains("central"), "{err}");
    assert!(
        err.contains(&format!("stability limit {:.4e} s", l.dt_contact)),
        "the limit {:.4e} s expected: {err}",
        l.dt_contact
    );
    assert!(err.contains("rock and wall springs"), "{err}");
    assert!(!out.exists(), "nothing is written for refused input");

    let o = run(0.99 * l.dt_contact);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.join("summary.json").exists());
}
