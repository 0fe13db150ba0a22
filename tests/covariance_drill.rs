//! The drill-string linear covariance of docs/model.md §19 (`drillsim covariance`) against the
//! plain Monte Carlo, under step refinement and in its scaling with S₀.

mod common;

use common::example_model;
use drillsim::covariance::{CovarianceRequest, run_covariance};
use drillsim::model::Model;
use drillsim::monte_carlo::{McRequest, run_monte_carlo};
use drillsim::output::Window;
use drillsim::simulation::RunRequest;

fn request(model: &Model, duration: f64, dt: f64, window: (f64, f64)) -> RunRequest {
    let mut run = RunRequest::from_model(model);
    run.duration = duration;
    run.dt = dt;
    run.output_interval = 0.01;
    run.windows = vec![Window {
        t0: window.0,
        t1: window.1,
    }];
    run
}

/// Drill string, linear regime (S₀ = 2, σ of bit speed ≈ 0.01 rad/s): the covariance σ of bit
/// speed, bit axial and bit y agree with a plain Monte Carlo of 400 samples within 3 standard
/// errors. Shortened for CI: 1 s of the paper's S₀ = 200 case (at S₀ = 2) with the window
/// 0.5–1 s, instead of 80 s with 60–80 s; the covariance is exact for the Monte Carlo's own
/// discretisation at any duration, so the comparison tests the same thing.
#[test]
fn linear_regime_matches_a_400_sample_monte_carlo() {
    let model = example_model("mc-s0-200.toml");
    let run = request(&model, 1.0, 2e-4, (0.5, 1.0));
    let cov = run_covariance(
        &model,
        &CovarianceRequest {
            run: run.clone(),
            s0: 2.0,
            stationary: false,
            modes: drillsim::covariance::Modes::All,
        },
    )
    .unwrap();
    let mc = run_monte_carlo(
        &model,
        &McRequest {
            run,
            samples: 400,
            s0: 2.0,
            seed: 11,
            threads: 2,
            keep_paths: 0,
        },
        &mut |_, _| {},
    )
    .unwrap();
    let (c, m) = (&cov.windows[0], &mc.windows[0]);
    for (name, lin, plain, se) in [
        (
            "bit speed",
            c.std_bit_speed,
            m.std_bit_speed,
            m.se_std_bit_speed,
        ),
        (
            "bit axial",
            c.std_bit_axial_m,
            m.std_bit_axial_m,
            m.se_std_bit_axial_m,
        ),
        ("bit y", c.std_bit_y_m, m.std_bit_y_m, m.se_std_bit_y_m),
    ] {
        eprintln!("{name}: linear {lin:.6e}, Monte Carlo {plain:.6e} ± {se:.2e}");
        assert!(lin > 0.0 && se > 0.0);
        assert!(
            (lin - plain).abs() < 3.0 * se,
            "{name}: linear {lin:e} vs Monte Carlo {plain:e} ± {se:e}"
        );
    }
}

fn covariance(model: &Model, run: &RunRequest, s0: f64) -> drillsim::covariance::CovarianceResult {
    run_covariance(
        model,
        &CovarianceRequest {
            run: run.clone(),
            s0,
            stationary: false,
            modes: drillsim::covariance::Modes::All,
        },
    )
    .unwrap()
}

/// Linear theory: P ∝ S₀, so every σ scales with √S₀ exactly (checked at S₀ = 200 and 2000 on
/// every channel and output time of a short run).
#[test]
fn sigma_scales_with_the_square_root_of_s0() {
    let model = example_model("mc-s0-200.toml");
    let run = request(&model, 0.2, 2e-4, (0.1, 0.2));
    let a = covariance(&model, &run, 200.0);
    let b = covariance(&model, &run, 2000.0);
    let ratio = 10f64.sqrt();
    let mut checked = 0;
    // The top speed (channel 1) is left out: the torsional wave reaches the top after 0.38 s, so
    // over 0.2 s its σ is the rounding of a cancelling quadratic form, not a response.
    for ch in [0, 2, 3, 4, 5, 6] {
        // Values below a hundredth of the channel's largest (the first output times) likewise.
        let max = a
            .std
            .iter()
            .skip(ch)
            .step_by(7)
            .fold(0.0f64, |m, v| m.max(*v));
        for (x, y) in a.std.iter().zip(&b.std).skip(ch).step_by(7) {
            if *x > 1e-2 * max {
                assert!((y / x / ratio - 1.0).abs() < 1e-7, "{y} / {x} is not √10");
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "{checked}");
    // The deterministic response does not depend on S₀.
    assert_eq!(a.mean, b.mean);
}

/// Convergence under step refinement: the window σ of every channel that the noise has reached
/// at Δt = 2e-4, 1e-4, 5e-5 s
/// (0.1–0.2 s of the paper's S₀ = 200 case): the change from the second to the third step is
/// at most 0.6 of the change from the first to the second (first order or better: the paper
/// scheme's velocity recursion is forward Euler), and at most 3 % of σ.
#[test]
fn sigma_converges_under_step_refinement() {
    let model = example_model("mc-s0-200.toml");
    let sig = |dt: f64| {
        let w = covariance(&model, &request(&model, 0.2, dt, (0.1, 0.2)), 200.0).windows[0];
        [
            w.std_bit_speed,
            w.std_top_speed,
            w.std_bit_axial_m,
            w.std_bit_y_m,
            w.std_bit_z_m,
            w.std_wob_n,
            w.std_tob_nm,
        ]
    };
    let (s1, s2, s3) = (sig(2e-4), sig(1e-4), sig(5e-5));
    // The top speed (channel 1) is left out, as above: over 0.2 s the torsional wave has not
    // reached the top, and its σ (about 3e-8 rad/s against 1e-3 once it has) is rounding.
    for ch in [0, 2, 3, 4, 5, 6] {
        let (d12, d23) = ((s1[ch] - s2[ch]).abs(), (s2[ch] - s3[ch]).abs());
        eprintln!(
            "channel {ch}: {:.6e} {:.6e} {:.6e}  changes {:.3e} {:.3e}",
            s1[ch], s2[ch], s3[ch], d12, d23
        );
        assert!(s3[ch] > 0.0);
        assert!(
            d23 <= 0.6 * d12 + 1e-12 * s3[ch],
            "channel {ch}: {d12:e} then {d23:e}"
        );
        assert!(
            d23 <= 0.03 * s3[ch],
            "channel {ch}: {d23:e} of {:e}",
            s3[ch]
        );
    }
}

/// Control-variate Monte Carlo on the paper's S₀ = 200 case with 100 samples: the standard error
/// of σ of bit speed is at least 3× smaller than plain sampling's (both from the same samples'
/// fourth moments), and the two estimates agree within 3 plain standard errors. Shortened for
/// CI: 1 s with the window 0.5–1 s instead of 80 s with 40–80 s.
#[test]
fn control_variate_cuts_the_standard_error_of_sigma() {
    let model = example_model("mc-s0-200.toml");
    let run = request(&model, 1.0, 2e-4, (0.5, 1.0));
    let req = McRequest {
        run,
        samples: 100,
        s0: 200.0,
        seed: 2013,
        threads: 2,
        keep_paths: 0,
    };
    let cv = drillsim::covariance::control::run_control_variate(&model, &req).unwrap();
    let w = &cv.summary.windows[0];
    let bit = &w.channels[0];
    eprintln!("{bit:?}");
    assert!(bit.se_std_cv > 0.0);
    assert!(
        bit.se_std_plain >= 3.0 * bit.se_std_cv,
        "SE plain {:e} vs control variate {:e}",
        bit.se_std_plain,
        bit.se_std_cv
    );
    assert!(
        (bit.std_cv - bit.std_plain).abs() <= 3.0 * bit.se_std_plain,
        "{} vs {} ± {}",
        bit.std_cv,
        bit.std_plain,
        bit.se_std_plain
    );
    // The plain σ is the Monte Carlo's: the same samples (seed, sample index) as `drillsim mc`.
    let mc = run_monte_carlo(&model, &req, &mut |_, _| {}).unwrap();
    let rel = (mc.windows[0].std_bit_speed / bit.std_plain - 1.0).abs();
    assert!(
        rel < 1e-9,
        "plain σ {} vs mc {}",
        bit.std_plain,
        mc.windows[0].std_bit_speed
    );
}

fn drillsim(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("drillsim runs")
}

/// Without the deterministic pass' record (`DRILLSIM_REPLAY_LIMIT_BYTES=0`, as for a run whose
/// record would pass 512 MB) the run is integrated again beside the recursion, one lone step at
/// a time: every σ of `stats.csv` equals the recorded path's (in pairs of steps, on two
/// threads) within 1e-8 relative.
#[test]
fn the_path_without_a_record_gives_the_same_sigma() {
    let base = std::env::temp_dir().join(format!("drillsim-cov-norec-{}", std::process::id()));
    let read = |dir: &std::path::Path| -> Vec<Vec<f64>> {
        std::fs::read_to_string(dir.join("stats.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let mut runs = Vec::new();
    for limit in [None, Some("0")] {
        let dir = base.join(if limit.is_some() { "none" } else { "record" });
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_drillsim"));
        cmd.args([
            "covariance",
            "--duration",
            "0.3",
            "--out",
            dir.to_str().unwrap(),
        ]);
        if let Some(l) = limit {
            cmd.env("DRILLSIM_REPLAY_LIMIT_BYTES", l);
        }
        let o = cmd.output().expect("drillsim runs");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        runs.push(read(&dir));
    }
    assert_eq!(runs[0].len(), runs[1].len());
    let mut compared = 0;
    for (a, b) in runs[0].iter().zip(&runs[1]) {
        for ch in 0..7 {
            let (x, y) = (a[1 + 4 * ch + 1], b[1 + 4 * ch + 1]);
            // The top speed before the torsional wave reaches it is rounding (about 3e-8 of
            // its later σ): left out, as in the refinement tests.
            if ch == 1 && a[0] < 0.25 {
                continue;
            }
            assert!(
                (x - y).abs() <= 1e-8 * x.abs().max(1e-300),
                "t = {} channel {ch}: {x:e} with the record, {y:e} without",
                a[0]
            );
            compared += usize::from(x != 0.0);
        }
    }
    assert!(compared > 100, "{compared} nonzero σ compared");
    let _ = std::fs::remove_dir_all(&base);
}

/// On two threads the recursion starts beside the deterministic pass, on one thread after it
/// (docs/model.md §19 "The deterministic pass beside the recursion"): `stats.csv` is
/// byte-identical, wherever the pass ended relative to the recursion (2 s of the paper case:
/// five parts of the record, the recursion paused on one thread and taken up on two). With a
/// clearance of 1 mm the string reaches the wall after step 0, so the pattern the recursion
/// started on is short of the wall's columns: its work is dropped and the recursion runs after
/// the pass, again with the bits of one thread.
#[test]
fn the_recursion_beside_the_pass_gives_the_bits_of_the_one_after_it() {
    let base = std::env::temp_dir().join(format!("drillsim-cov-beside-{}", std::process::id()));
    std::fs::create_dir_all(&base).unwrap();
    let tight = base.join("tight.toml");
    let paper = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/qiu-yang-2013/mc-s0-200.toml"
    ))
    .unwrap();
    assert!(paper.contains("\nclearance_m = 0.05\n"));
    std::fs::write(
        &tight,
        paper.replace("\nclearance_m = 0.05\n", "\nclearance_m = 0.001\n"),
    )
    .unwrap();
    for (case, wall) in [(None, false), (Some(&tight), true)] {
        let mut runs = Vec::new();
        for threads in ["1", "2", "2"] {
            let dir = base.join(format!("{wall}-t{threads}-{}", runs.len()));
            let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_drillsim"));
            cmd.arg("covariance");
            if let Some(c) = case {
                cmd.arg(c);
            }
            let o = cmd
                .args(["--duration", "2", "--out", dir.to_str().unwrap()])
                .env("RAYON_NUM_THREADS", threads)
                .output()
                .expect("drillsim runs");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success(), "{err}");
            assert!(err.contains(&format!("{threads} threads")), "{err}");
            // The recursion begun on step 0's pattern stops where the pass finds it grew,
            // before it reads a step it cannot map (no panic caught and swallowed).
            assert!(!err.contains("panicked"), "{err}");
            let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap();
            assert_eq!(summary.contains("touches the wall"), wall, "{summary}");
            runs.push(std::fs::read(dir.join("stats.csv")).unwrap());
        }
        assert!(runs[0].len() > 1000);
        assert!(
            runs[0] == runs[1] && runs[1] == runs[2],
            "stats.csv differs with the thread count (wall contact: {wall})"
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}

/// `drillsim covariance` writes `stats.csv` in the Monte Carlo's columns (standard errors 0) and a
/// `summary.json` with `"method": "linear-covariance"` and the validity; `plot` reads the folder
/// as a Monte Carlo's.
#[test]
fn cli_writes_the_monte_carlo_format() {
    let dir = std::env::temp_dir().join(format!("drillsim-cov-cli-{}", std::process::id()));
    let out = dir.to_str().unwrap();
    let o = drillsim(&[
        "covariance",
        "--duration",
        "0.06",
        "--window",
        "0.03:0.06",
        "--out",
        out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stats = std::fs::read_to_string(dir.join("stats.csv")).unwrap();
    let mut lines = stats.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let expected = drillsim::monte_carlo::files::stats_columns(&drillsim::monte_carlo::MC_CHANNELS);
    assert_eq!(header, expected);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 7);
    for r in &rows {
        for ch in 0..7 {
            assert_eq!(r[1 + 4 * ch + 2], 0.0);
            assert_eq!(r[1 + 4 * ch + 3], 0.0);
        }
    }
    assert!(rows[6][2] > 0.0, "σ of bit speed at the end");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["method"], "linear-covariance");
    assert_eq!(summary["windows"][0]["t0"], 0.03);
    assert_eq!(summary["windows"][0]["se_std_bit_speed"], 0.0);
    assert!(summary["validity"]["windows"][0]["linear"].is_boolean());
    let p = drillsim(&["plot", out]);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `drillsim report` explains the σ of a folder: for a covariance folder, that they are the
/// linear covariance with no sampling error (and its validity); for `mc --control-variate`, the
/// Monte Carlo against the linear covariance in one paragraph (band, dashed curve, agreement,
/// variance reduction) with the per-channel table. A plain `mc` folder has neither.
#[test]
fn report_explains_the_linear_covariance_and_the_control_variate() {
    let base = std::env::temp_dir().join(format!("drillsim-cov-report-{}", std::process::id()));
    let read = |dir: &std::path::Path| std::fs::read_to_string(dir.join("report.html")).unwrap();
    let cov = base.join("cov");
    let o = drillsim(&[
        "covariance",
        "--duration",
        "0.06",
        "--window",
        "0.03:0.06",
        "--out",
        cov.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = drillsim(&["report", cov.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let html = read(&cov);
    assert!(
        html.contains("<h2>Linear covariance</h2>"),
        "covariance heading"
    );
    assert!(html.contains("id=\"random-response\""));
    assert!(html.contains("come from no samples"));
    assert!(html.contains("transient σ(t)"));
    assert!(html.contains("Validity: "));
    assert!(!html.contains("Monte Carlo against the linear covariance"));

    let cv = base.join("cv");
    let o = drillsim(&[
        "mc",
        "--duration",
        "0.06",
        "--window",
        "0.03:0.06",
        "--samples",
        "8",
        "--control-variate",
        "--out",
        cv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(cv.join("linear_stats.csv").is_file());
    let r = drillsim(&["report", cv.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let html = read(&cv);
    let at = html
        .find("<h2>Monte Carlo against the linear covariance</h2>")
        .expect("control-variate heading");
    let para = &html[at..];
    let end = para.find("</p>").unwrap();
    let para = &para[..end];
    for phrase in [
        "sampled σ of the 8 samples",
        "standard-error band",
        "dashed",
        "Over 0.03–0.06 s",
        "variance-reduction factor of",
    ] {
        assert!(para.contains(phrase), "missing {phrase:?} in {para}");
    }
    assert!(html.contains("<th>variance reduction</th>"));
    assert!(!html.contains("<h2>Linear covariance</h2>"));

    let plain = base.join("plain");
    let o = drillsim(&[
        "mc",
        "--duration",
        "0.06",
        "--window",
        "0.03:0.06",
        "--samples",
        "4",
        "--out",
        plain.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = drillsim(&["report", plain.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(!read(&plain).contains("id=\"random-response\""));
    let _ = std::fs::remove_dir_all(&base);
}

/// Refusals before any work, exit 2 naming the flag: a negative `--s0`; `--control-variate` with
/// a scheme other than the paper's.
#[test]
fn cli_refuses_bad_input() {
    let o = drillsim(&["covariance", "--s0", "-1", "--out", "/nonexistent/x"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--s0 = -1"));
    let o = drillsim(&[
        "mc",
        "--control-variate",
        "--integrator",
        "central",
        "--out",
        "/nonexistent/x",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--control-variate") && err.contains("central"),
        "{err}"
    );
}

/// The periodic steady state of `--stationary`: the eigendecomposition solution of
/// `X = Φ X Φᴴ + Q` against Smith's doubling (an independent algorithm) on a stable 6 × 6 map,
/// and a neutral multiplier (|μ| = 1) left out: `Φ = diag(1, ½)`, `Q = I` gives
/// `X = diag(0, 1/(1 − ¼))` with the neutral modulus reported.
#[test]
fn periodic_lyapunov_matches_smith_and_leaves_out_neutral_modes() {
    use drillsim::covariance::{periodic_lyapunov, smith};
    use faer::c64;
    let m = 6;
    let mut seed = 7u64;
    let mut rnd = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let phi: Vec<c64> = (0..m * m).map(|_| c64::new(0.3 * rnd(), 0.0)).collect();
    let b: Vec<f64> = (0..m).map(|_| rnd()).collect();
    let q: Vec<c64> = (0..m * m)
        .map(|k| {
            c64::new(
                b[k / m] * b[k % m] + if k / m == k % m { 0.1 } else { 0.0 },
                0.0,
            )
        })
        .collect();
    let (x, neutral) = periodic_lyapunov(&phi, &q, m).unwrap();
    let y = smith(&phi, &q, m).unwrap();
    assert!(neutral.is_empty());
    let scale = y.iter().map(|v| v.norm()).fold(0.0, f64::max);
    for (a, b) in x.iter().zip(&y) {
        assert!((a - b).norm() < 1e-10 * scale, "{a} vs {b}");
    }
    let phi = [1.0, 0.0, 0.0, 0.5].map(|v| c64::new(v, 0.0));
    let q = [1.0, 0.0, 0.0, 1.0].map(|v| c64::new(v, 0.0));
    let (x, neutral) = periodic_lyapunov(&phi, &q, 2).unwrap();
    assert_eq!(neutral.len(), 1);
    assert!((neutral[0] - 1.0).abs() < 1e-12);
    let expected = [0.0, 0.0, 0.0, 1.0 / 0.75];
    for (a, e) in x.iter().zip(expected) {
        assert!((a - c64::new(e, 0.0)).norm() < 1e-12, "{a} vs {e}");
    }
}

/// What docs/model.md §19 says the covariance does not cover is refused, and only that: the PI
/// speed controller, `dynamic` geometric stiffness, `static` with a change of hook load; `static`
/// at a constant hook load and the paper case are accepted.
#[test]
fn the_cases_the_tangent_map_does_not_cover_are_refused() {
    use drillsim::case::IntegratorKind;
    use drillsim::covariance::check_covariance_request;
    use drillsim::geometric::GeometricStiffness;
    let check = |case: &drillsim::case::Case| {
        let model = Model::new(case).expect("model");
        let mut run = RunRequest::from_model(&model);
        run.integrator = IntegratorKind::Paper;
        run.dt = 2e-4;
        check_covariance_request(&model, &run).map_err(|e| e.to_string())
    };
    let paper = common::example_case("mc-s0-200.toml");
    assert_eq!(check(&paper), Ok(()));

    let mut tuned = drillsim::case::parse_case(
        "well",
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/field/well-3000m-tuned.toml"
        ))
        .unwrap(),
    )
    .unwrap()
    .0;
    tuned.simulation.integrator = IntegratorKind::Paper;
    let err = check(&tuned).unwrap_err();
    assert!(err.contains("pi_speed"), "{err}");

    let mut dynamic = paper.clone();
    dynamic.model.geometric_stiffness = GeometricStiffness::Dynamic;
    let err = check(&dynamic).unwrap_err();
    assert!(err.contains("dynamic"), "{err}");

    let mut fixed = paper.clone();
    fixed.model.geometric_stiffness = GeometricStiffness::Static;
    assert_eq!(check(&fixed), Ok(()), "static K_G at a constant hook load");
    let mut changing = common::example_case("hook-load-0.8.toml");
    changing.model.geometric_stiffness = GeometricStiffness::Static;
    let err = check(&changing).unwrap_err();
    assert!(err.contains("hook load"), "{err}");
}
