//! `drillsim map`: the stick-slip map reproduces the paper's two deterministic verdicts at its grid
//! points (stick-slip at 15 rad/s, none at 30 rad/s with r_h = 0.6; Figs. 3, 4, 8), is independent
//! of the thread count, and refuses bad grids before any work.

mod common;

use drillsim::case::IntegratorKind;
use drillsim::output::Window;
use drillsim::stability_map::{MapRequest, run_map};
use std::process::Command;

fn request(threads: usize) -> MapRequest {
    MapRequest {
        speeds: vec![15.0, 30.0],
        hook_load_ratios: vec![0.6],
        duration: 40.0,
        window: Window { t0: 30.0, t1: 40.0 },
        integrator: IntegratorKind::Central,
        dt: None,
        threads,
    }
}

#[test]
fn map_points_reproduce_the_papers_verdicts_and_ignore_thread_count() {
    let case = common::example_case("stick-slip-15.toml");
    let one = run_map(&case, &request(1)).unwrap();
    let two = run_map(&case, &request(2)).unwrap();
    assert_eq!(one, two, "the map must not depend on the thread count");
    let (slow, fast) = (
        one[0].metrics.as_ref().unwrap(),
        one[1].metrics.as_ref().unwrap(),
    );
    assert!(
        slow.stick_slip && slow.ssi.unwrap() > 0.8,
        "15 rad/s: {slow:?}"
    );
    assert!(
        !fast.stick_slip && fast.ssi.unwrap() < 0.1,
        "30 rad/s: {fast:?}"
    );
    // WOB_static = (1 − r_h) W at every point.
    let w = common::example_model("stick-slip-15.toml")
        .gravity
        .total_weight;
    assert!((one[0].wob_static_n - 0.4 * w).abs() < 1e-6 * w);
}

#[test]
fn map_command_writes_the_grid_and_refuses_bad_points() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    let bin = env!("CARGO_BIN_EXE_drillsim");
    let o = Command::new(bin)
        .args([
            "map",
            "--integrator",
            "central",
            "--speeds",
            "15:30:2",
            "--hook-load-ratios",
            "0.6:0.8:2",
        ])
        .args(["--duration", "8", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("map.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4);
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .starts_with("desired_speed_rad_s,hook_load_ratio,wob_static_n,status,ssi")
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["status"], "ok");
    assert_eq!(s["points"].as_array().unwrap().len(), 4);

    let bad = dir.path().join("bad");
    for args in [
        vec!["--hook-load-ratios", "0.6:1.0:3"],
        vec!["--speeds", "15:30:0"],
        vec!["--window", "5:90"],
    ] {
        let o = Command::new(bin)
            .arg("map")
            .args(&args)
            .args(["--out", bad.to_str().unwrap()])
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!bad.exists(), "{args:?} wrote output");
    }
    let o = Command::new(bin)
        .args([
            "map",
            "--hook-load-ratios",
            "0.6:1.0:3",
            "--out",
            bad.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("operation.hook_load_ratio") && err.contains("r_h = 1"),
        "{err}"
    );
}
