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
        gains: None,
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
        // Refused before the banner: nothing says the map started.
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("drillsim map:"), "{args:?}: {err}");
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

/// The printed grid is an aligned table with readable headers for non-integer speeds, progress
/// lines go to stderr when it is not a terminal, and windows too short for two cycles are listed
/// in `warnings` (issue 8 items 4–6).
#[test]
fn map_prints_an_aligned_table_progress_and_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    let o = Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args([
            "map",
            "--integrator",
            "central",
            "--speeds",
            "15:40:4",
            "--hook-load-ratios",
            "0.6:0.7:2",
            "--duration",
            "3",
            "--threads",
            "2",
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    let header = lines[1];
    // 15, 23.33, 31.67, 40 as separate, 4-digit headers.
    let heads: Vec<&str> = header.split_whitespace().collect();
    assert_eq!(
        heads,
        ["r_h", "\\", "ω_d", "15", "23.33", "31.67", "40"],
        "{stdout}"
    );
    // Each number ends under the end of its header (a stick-slip `*` follows it).
    let token_ends = |line: &str| -> Vec<(usize, String)> {
        let chars: Vec<char> = line.chars().collect();
        let mut ends = Vec::new();
        for i in 0..chars.len() {
            if !chars[i].is_whitespace() && (i + 1 == chars.len() || chars[i + 1].is_whitespace()) {
                let start = (0..=i)
                    .rev()
                    .take_while(|&j| !chars[j].is_whitespace())
                    .last()
                    .unwrap();
                ends.push((i + 1, chars[start..=i].iter().collect()));
            }
        }
        ends
    };
    let head_ends = token_ends(header);
    for row in &lines[2..4] {
        let cells = token_ends(row);
        assert_eq!(cells.len(), 5, "{row}");
        for k in 0..4 {
            let (end, cell) = &cells[k + 1];
            let number_end = end - usize::from(cell.ends_with('*'));
            assert_eq!(
                number_end,
                head_ends[k + 3].0,
                "column {k} misaligned:\n{header}\n{row}"
            );
            assert!(cell.trim_end_matches('*').parse::<f64>().is_ok(), "{cell}");
        }
    }
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("drillsim map: 8/8 points"), "{err}");
    // 3-s runs: windows of 1.5 s hold no two stick-slip cycles at 15 rad/s.
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let warnings = s["warnings"].as_array().unwrap();
    assert!(
        warnings.iter().any(|w| w
            .as_str()
            .unwrap()
            .starts_with("ω_d = 15 rad/s, r_h = 0.6: window 1.5–3 s")),
        "{warnings:?}"
    );
    assert!(err.contains("warning:"), "{err}");
}

/// Points report progress as they finish, and the result does not depend on it.
#[test]
fn map_progress_counts_every_point() {
    use std::sync::Mutex;
    let case = common::example_case("stick-slip-15.toml");
    let mut req = request(2);
    req.duration = 2.0;
    req.window = Window { t0: 1.0, t1: 2.0 };
    let seen = Mutex::new(Vec::new());
    let with = drillsim::stability_map::run_map_with_progress(&case, &req, &|done, total| {
        seen.lock().unwrap().push((done, total));
    })
    .unwrap();
    let mut seen = seen.into_inner().unwrap();
    seen.sort();
    assert_eq!(seen, vec![(1, 2), (2, 2)]);
    assert_eq!(with, run_map(&case, &req).unwrap());
}

#[test]
fn map_checks_its_grid_and_output_folder_before_any_work() {
    let bin = env!("CARGO_BIN_EXE_drillsim");
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let o = Command::new(bin).args(args).output().unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // A grid past the bound: refused, naming the flag and the bound, not a 34-GB allocation.
    for (speeds, ratios) in [
        ("10:20:4294967296", "0.5:0.9:2"),
        ("10:20:18446744073709551615", "0.5:0.9:2"),
        ("10:20:200", "0.5:0.9:200"),
    ] {
        let out = dir.path().join("big");
        let (code, err) = run(&[
            "map",
            "--speeds",
            speeds,
            "--hook-load-ratios",
            ratios,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, Some(2), "{speeds} × {ratios}: {err}");
        assert!(err.contains("10000"), "{err}");
        assert!(!out.exists());
    }
    // One point of a range (COUNT 1 with FIRST ≠ LAST) is ambiguous: refused, not mapped at FIRST.
    let out = dir.path().join("one");
    let (code, err) = run(&[
        "map",
        "--speeds",
        "10:20:1",
        "--hook-load-ratios",
        "0.6:0.6:1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--speeds") && err.contains("10:20:1") && err.contains("COUNT 1"),
        "{err}"
    );
    assert!(!out.exists());
    // An --out that is a file, or holds someone else's files: refused before the first point.
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let foreign = dir.path().join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    for out in [&file, &foreign] {
        let started = std::time::Instant::now();
        let (code, err) = run(&[
            "map",
            "--speeds",
            "10:30:2",
            "--hook-load-ratios",
            "0.6:0.7:2",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, Some(2), "{err}");
        assert!(err.contains("--out"), "{err}");
        assert!(!err.contains("drillsim map:"), "work started: {err}");
        assert!(started.elapsed().as_secs_f64() < 5.0);
    }
    assert_eq!(
        std::fs::read_to_string(foreign.join("notes.txt")).unwrap(),
        "mine"
    );
    // A finished map is replaced as a whole by the next one: no staging folder is left beside it.
    let out = dir.path().join("map");
    for speeds in ["10:30:2", "12:30:2"] {
        let (code, err) = run(&[
            "map",
            "--speeds",
            speeds,
            "--hook-load-ratios",
            "0.6:0.7:2",
            "--duration",
            "2",
            "--integrator",
            "central",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, Some(0), "{err}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["speeds_rad_s"][0].as_f64(), Some(12.0));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("drillsim-new"))
        .collect();
    assert!(leftovers.is_empty());
}

/// The points of a `central` map over set points run side by side, up to eight in a batch
/// (`CentralScheme::run_lanes_each`, docs/model.md §14): every point's metrics equal, to the
/// last bit, those of the same point run on its own (`drillsim::simulation::simulate`), for
/// ten points (five speeds × two hook loads) on one thread and on two.
#[test]
fn batched_map_points_equal_single_runs_bit_for_bit() {
    use drillsim::model::Model;
    use drillsim::simulation::{RunRequest, resolve_auto_step, simulate_streaming};
    use drillsim::stability_map::case_at;
    let case = common::example_case("stick-slip-15.toml");
    let mut req = request(1);
    req.speeds = vec![8.0, 15.0, 22.0, 30.0, 45.0];
    // Two hook loads: a batch's points differ in hook load and static WOB too (the explicit
    // forces run over the lanes at each point's own operating point).
    req.hook_load_ratios = vec![0.6, 0.8];
    req.duration = 6.0;
    req.window = Window { t0: 3.0, t1: 6.0 };
    let one = run_map(&case, &req).unwrap();
    req.threads = 2;
    let two = run_map(&case, &req).unwrap();
    assert_eq!(one, two);
    assert_eq!(one.len(), 10);
    let bits = |m: &drillsim::output::WindowMetrics| format!("{:?}", serde_json::to_value(m));
    for p in &one {
        let c = case_at(
            &case,
            p.desired_speed_rad_s,
            p.hook_load_ratio,
            req.duration,
        );
        let model = Model::new(&c).unwrap();
        let mut run = RunRequest::from_model(&model);
        run.integrator = IntegratorKind::Central;
        run.dt = resolve_auto_step(&model, IntegratorKind::Central).unwrap();
        run.duration = req.duration;
        run.windows = vec![req.window];
        struct NoRows;
        impl drillsim::output::RowSink for NoRows {
            fn row(&mut self, _: &[f64]) -> std::io::Result<()> {
                Ok(())
            }
        }
        let (single, _) = simulate_streaming(
            &model,
            &run,
            &mut drillsim::solvers::NoNoise,
            NoRows,
            |_| {},
            &std::sync::atomic::AtomicBool::new(false),
        )
        .unwrap();
        let want = &single.windows[0];
        let got = p.metrics.as_ref().expect("the point ran");
        assert_eq!(got, want, "ω_d = {}", p.desired_speed_rad_s);
        assert_eq!(bits(got), bits(want), "ω_d = {}", p.desired_speed_rad_s);
        let (a, b) = (got.bit_speed.mean, want.bit_speed.mean);
        assert_eq!(a.to_bits(), b.to_bits());
    }
}
