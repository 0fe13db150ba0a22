//! Monte Carlo under random bit torque (issue 4; docs/model.md §10, §14; docs/verification.md "White-noise
//! scaling", "Reproducibility" and the paper's Monte Carlo figures).
//!
//! Standard errors of window figures (time averages of an ensemble curve) are computed by the
//! delete-one jackknife over samples from the kept sample paths: it accounts for the correlation
//! of the curve over time, which the per-time formulas `σ/√(2(N − 1))` do not.

mod common;

use drillsim::case::parse_case;
use drillsim::forces::top_drive::TopDrive;
use drillsim::linalg::{CsrMatrix, TripletBuilder};
use drillsim::model::{ForceReport, Model};
use drillsim::monte_carlo::engine::run_ensemble;
use drillsim::monte_carlo::{
    EnsembleResult, EnsembleSpec, EnsembleStatus, MC_CHANNELS, McRequest, Probe, rows_in_window,
    run_monte_carlo,
};
use drillsim::output::Window;
use drillsim::simulation::RunRequest;
use drillsim::solvers::{Dynamics, StepView};
use std::f64::consts::PI;
use std::path::Path;
use std::process::{Command, Output};

// ---------------------------------------------------------------------------------------------
// Jackknife standard errors from kept paths.

/// Window average over `rows` of the ensemble variance (divisor N − 1) of `channel`, with sample
/// `skip` left out (`None`: all samples).
fn window_variance(
    paths: &[Vec<f64>],
    width: usize,
    channel: usize,
    rows: std::ops::Range<usize>,
    skip: Option<usize>,
) -> f64 {
    let k = rows.len() as f64;
    let mut total = 0.0;
    for r in rows {
        let xs = paths
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != skip)
            .map(|(_, p)| p[r * width + channel]);
        let n = xs.clone().count() as f64;
        let mean = xs.clone().sum::<f64>() / n;
        total += xs.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    }
    total / k
}

/// Window average over `rows` of the ensemble standard deviation of `channel` (what the summary
/// reports), with sample `skip` left out.
fn window_std(
    paths: &[Vec<f64>],
    width: usize,
    channel: usize,
    rows: std::ops::Range<usize>,
    skip: Option<usize>,
) -> f64 {
    let k = rows.len() as f64;
    let mut total = 0.0;
    for r in rows {
        let xs = paths
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != skip)
            .map(|(_, p)| p[r * width + channel]);
        let n = xs.clone().count() as f64;
        let mean = xs.clone().sum::<f64>() / n;
        total += (xs.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    }
    total / k
}

/// Delete-one jackknife standard error of a statistic of the N samples.
fn jackknife_se(n: usize, stat: impl Fn(Option<usize>) -> f64) -> f64 {
    let loo: Vec<f64> = (0..n).map(|i| stat(Some(i))).collect();
    let mean = loo.iter().sum::<f64>() / n as f64;
    ((n as f64 - 1.0) / n as f64 * loo.iter().map(|x| (x - mean).powi(2)).sum::<f64>()).sqrt()
}

// ---------------------------------------------------------------------------------------------
// 1. White-noise scaling on a single-DOF oscillator.

/// `m ẍ + c ẋ + k x = w(t)`, the noise entering on DOF 0 as the bit torque does on the drill
/// string's bit `θu`.
struct Oscillator {
    m: CsrMatrix,
    k: CsrMatrix,
    c: CsrMatrix,
}

impl Oscillator {
    fn new(m: f64, c: f64, k: f64) -> Self {
        let one = |v: f64| {
            let mut t = TripletBuilder::new(1);
            t.add(0, 0, v);
            t.build()
        };
        Self {
            m: one(m),
            k: one(k),
            c: one(c),
        }
    }
}

impl Dynamics for Oscillator {
    fn mass(&self) -> &CsrMatrix {
        &self.m
    }
    fn stiffness(&self) -> &CsrMatrix {
        &self.k
    }
    fn damping(&self) -> &CsrMatrix {
        &self.c
    }
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        None
    }
    fn set_point_at_step(&self, _step: u64, _dt: f64) -> usize {
        0
    }
    fn command_voltage(&self, _index: usize) -> f64 {
        0.0
    }
    fn forces(
        &self,
        _index: usize,
        _q: &[f64],
        _q_dot: &[f64],
        _current: f64,
        noise_torque: f64,
        f: &mut [f64],
    ) -> ForceReport {
        f[0] = noise_torque;
        ForceReport::default()
    }
    fn describe_dof(&self, _dof: usize) -> String {
        "x".to_string()
    }
}

/// Records `x` and `ẋ`.
struct OscillatorProbe;

impl Probe for OscillatorProbe {
    fn channels(&self) -> &[&'static str] {
        &["x", "x_dot"]
    }
    fn record(&self, v: &StepView<'_>, out: &mut [f64]) {
        out[0] = v.q[0];
        out[1] = v.q_dot[0];
    }
}

#[test]
fn white_noise_scaling_of_a_single_dof_oscillator() {
    white_noise_scaling(drillsim::case::IntegratorKind::Paper);
}

#[test]
fn white_noise_scaling_with_the_central_integrator() {
    white_noise_scaling(drillsim::case::IntegratorKind::Central);
}

fn white_noise_scaling(integrator: drillsim::case::IntegratorKind) {
    // Period 1 s, damping ratio 0.2: the variance transient decays as e^{−2ζω t} (rate 2.5/s), so
    // from t = 10 s on the response is stationary to e^{−25}. Δt = 1e-3 s gives ω Δt = 0.0063:
    // the central-difference displacement bias is O((ωΔt)²) ~ 1e-5 and the forward-Euler velocity
    // bias of the paper scheme O(c Δt / 2m) ~ 1.3e-3, both far below the ~1.5 % sampling error.
    let (m, k) = (1.0, (2.0 * PI).powi(2));
    let zeta = 0.2;
    let c = 2.0 * zeta * (k * m).sqrt();
    let s0 = 0.7;
    let dt = 1e-3;
    let spec = EnsembleSpec {
        samples: 300,
        s0,
        seed: 11,
        threads: 2,
        integrator,
        dt,
        n_steps: 40_000,
        output_every: 20,
        keep_paths: 300,
    };
    let sys = Oscillator::new(m, c, k);
    let res = run_ensemble(
        &sys,
        &[0.0],
        &[0.0],
        &spec,
        &OscillatorProbe,
        &mut |_, _| {},
    )
    .expect("ensemble runs");
    assert_eq!(res.status, EnsembleStatus::Ok);
    assert_eq!(res.stats.count(), 300);
    let rows = rows_in_window(&res.times, &Window { t0: 10.0, t1: 40.0 }, dt);
    assert!(rows.len() > 1000);
    let n = res.paths.len();
    for (channel, expected, name) in [
        (0, PI * s0 / (c * k), "E[x²] = π S₀/(c k)"),
        (1, PI * s0 / (c * m), "E[ẋ²] = π S₀/(c m)"),
    ] {
        let var = |skip| window_variance(&res.paths, 2, channel, rows.clone(), skip);
        let measured = var(None);
        let se = jackknife_se(n, var);
        // The kept paths are all the samples: the engine's statistics must agree with them.
        let from_stats = rows
            .clone()
            .map(|r| res.stats.variance(r, channel))
            .sum::<f64>()
            / rows.len() as f64;
        assert!((from_stats / measured - 1.0).abs() < 1e-9);
        eprintln!(
            "{integrator:?} {name}: measured {measured:.5e} ± {se:.2e}, expected {expected:.5e}"
        );
        assert!(
            se < 0.03 * expected,
            "{name}: standard error {se:.3e} too large to test"
        );
        assert!(
            (measured - expected).abs() < 3.0 * se,
            "{name}: measured {measured:.5e} ± {se:.2e}, expected {expected:.5e}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// 2–4. The command line.

fn drillsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn example(name: &str) -> String {
    common::example_path(name).display().to_string()
}

#[test]
fn stats_are_bit_identical_on_any_thread_count() {
    // 21 samples: two full groups of eight and a tail (docs/model.md §14), shared out unevenly
    // over 2, 3 and (on a larger host) every logical CPU.
    let dir = tempfile::tempdir().unwrap();
    let case = example("mc-s0-2000.toml");
    let mut outs = Vec::new();
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut counts = vec![1, 2, 3];
    if all > 3 {
        counts.push(all);
    }
    let counts: Vec<String> = counts.iter().map(|t| t.to_string()).collect();
    for threads in &counts {
        let out = dir.path().join(format!("t{threads}"));
        let o = drillsim(&[
            "mc",
            &case,
            "--samples",
            "21",
            "--duration",
            "3",
            "--seed",
            "42",
            "--threads",
            threads,
            "--keep-paths",
            "2",
            "--window",
            "1:3",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        outs.push(out);
    }
    let read = |p: &Path| std::fs::read(p).unwrap();
    let summaries: Vec<_> = outs.iter().map(|o| summary(o)).collect();
    for (k, out) in outs.iter().enumerate().skip(1) {
        for file in ["stats.csv", "paths.csv"] {
            assert!(
                read(&outs[0].join(file)) == read(&out.join(file)),
                "{file} differs between 1 and {} threads",
                counts[k]
            );
        }
        assert_eq!(summaries[0]["windows"], summaries[k]["windows"]);
    }
    for (s, threads) in summaries.iter().zip(&counts) {
        assert_eq!(s["threads"].as_u64(), Some(threads.parse().unwrap()));
    }
    for s in &summaries {
        assert_eq!(s["status"], "ok");
        assert_eq!(s["samples"], 21);
        assert_eq!(s["samples_completed"], 21);
        assert_eq!(s["seed"], 42);
        assert_eq!(s["s0"], 2000.0);
        assert!(s["wall_time_s"].as_f64().unwrap() > 0.0);
        let w = &s["windows"][0];
        for key in [
            "t0",
            "t1",
            "mean_bit_speed",
            "std_bit_speed",
            "std_bit_axial_m",
            "std_bit_y_m",
            "std_bit_z_m",
            "std_wob_n",
            "std_tob_nm",
        ] {
            assert!(w[key].is_number(), "window lacks {key}");
        }
    }

    // Layout: time, then mean/std/se_mean/se_std per channel; 301 output times (0.01 s over 3 s).
    let stats = String::from_utf8(read(&outs[0].join("stats.csv"))).unwrap();
    let header: Vec<&str> = stats.lines().next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 4 * MC_CHANNELS.len());
    assert_eq!(header[0], "time_s");
    assert_eq!(
        &header[1..5],
        &[
            "bit_speed_rad_s_mean",
            "bit_speed_rad_s_std",
            "bit_speed_rad_s_se_mean",
            "bit_speed_rad_s_se_std"
        ]
    );
    assert_eq!(stats.lines().count(), 1 + 301);
    let paths = String::from_utf8(read(&outs[0].join("paths.csv"))).unwrap();
    assert_eq!(paths.lines().count(), 1 + 2 * 301);

    // A sample depends only on (seed, index): more samples leave the first paths unchanged.
    let out = dir.path().join("more");
    let o = drillsim(&[
        "mc",
        &case,
        "--samples",
        "27",
        "--duration",
        "3",
        "--seed",
        "42",
        "--threads",
        "2",
        "--keep-paths",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        read(&out.join("paths.csv")),
        read(&outs[0].join("paths.csv"))
    );
}

#[test]
fn zero_intensity_reproduces_the_deterministic_run() {
    // S₀ = 0: every sample is the deterministic run, so the mean is its time series exactly and
    // the standard deviation is zero.
    let dir = tempfile::tempdir().unwrap();
    let case = example("mc-s0-200.toml");
    let (mc, det) = (dir.path().join("mc"), dir.path().join("det"));
    let o = drillsim(&[
        "mc",
        &case,
        "--s0",
        "0",
        "--samples",
        "3",
        "--duration",
        "2",
        "--out",
        mc.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = drillsim(&[
        "run",
        &case,
        "--duration",
        "2",
        "--out",
        det.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = |p: &Path| -> (Vec<String>, Vec<Vec<f64>>) {
        let text = std::fs::read_to_string(p).unwrap();
        let mut lines = text.lines();
        let head = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        (head, rows)
    };
    let (mh, mrows) = table(&mc.join("stats.csv"));
    let (dh, drows) = table(&det.join("timeseries.csv"));
    assert_eq!(mrows.len(), drows.len());
    for ch in MC_CHANNELS {
        let mi = mh.iter().position(|h| *h == format!("{ch}_mean")).unwrap();
        let si = mh.iter().position(|h| *h == format!("{ch}_std")).unwrap();
        let di = dh.iter().position(|h| h == ch).unwrap();
        for (m, d) in mrows.iter().zip(&drows) {
            assert_eq!(m[0], d[0]);
            assert_eq!(m[mi], d[di], "{ch} at t = {}", m[0]);
            assert_eq!(m[si], 0.0, "{ch} at t = {}", m[0]);
        }
    }
}

fn expect_refusal(args: &[&str], needle: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut all: Vec<&str> = args.to_vec();
    all.extend(["--out", out.to_str().unwrap()]);
    let o = drillsim(&all);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    assert!(
        !out.exists(),
        "{args:?}: refused input must not start any work"
    );
}

#[test]
fn bad_input_is_refused_with_status_2() {
    let case = example("mc-s0-200.toml");
    expect_refusal(&["mc", &case, "--samples", "1"], "--samples = 1");
    expect_refusal(&["mc", &case, "--s0", "-5"], "--s0 = -5");
    expect_refusal(&["mc", &case, "--window", "70:90"], "--window 70:90");
    expect_refusal(&["mc", &case, "--window", "30:20"], "--window 30:20");
    expect_refusal(
        &["mc", &case, "--duration", "10", "--window", "0:11"],
        "duration = 10",
    );
    expect_refusal(&["mc", &case, "--dt", "3e-4"], "stability limit");
    expect_refusal(
        &["mc", &case, "--samples", "3", "--keep-paths", "4"],
        "--keep-paths = 4",
    );
    expect_refusal(&["mc", &case, "--threads", "0"], "--threads = 0");

    // The same rules in the case file, located in it.
    let dir = tempfile::tempdir().unwrap();
    let text = common::example_text("mc-s0-200.toml");
    for (from, to, needle) in [
        ("samples = 100", "samples = 1", "monte_carlo.samples"),
        ("intensity = 200.0", "intensity = -1.0", "noise.intensity"),
        ("dt_s = 2e-4", "dt_s = 5e-4", "simulation.dt_s"),
    ] {
        assert!(text.contains(from));
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, text.replace(from, to)).unwrap();
        let line = 1 + text
            .lines()
            .position(|l| l.trim_start().starts_with(from))
            .unwrap();
        let out = dir.path().join("out");
        let o = drillsim(&["mc", path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{to}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(needle), "{to}: {err}");
        assert!(
            err.contains(&format!("line {line}")) || err.contains(&format!(":{line}:")),
            "{to}: {err}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn a_diverging_sample_marks_the_run_diverged() {
    // S₀ = 1e300 is a valid intensity whose torque (~1e152 N·m per step) overflows at once.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = drillsim(&[
        "mc",
        &example("mc-s0-200.toml"),
        "--s0",
        "1e300",
        "--samples",
        "4",
        "--duration",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("diverged"), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["status"], "diverged");
    assert_eq!(s["divergence"]["sample"], 0);
    assert_eq!(s["samples_completed"], 0);
}

// ---------------------------------------------------------------------------------------------
// 3. The paper's Monte Carlo figures at reduced cost.

/// Runs `samples` samples of `case` for `duration` s with every path kept.
fn paper_ensemble(
    case: &str,
    samples: u64,
    duration: f64,
    window: Window,
) -> (Model, EnsembleResult) {
    let text = common::example_text(case);
    let (c, _) = parse_case(case, &text).unwrap();
    let model = Model::new(&c).unwrap();
    let mut run = RunRequest::from_model(&model);
    run.duration = duration;
    run.windows = vec![window];
    let req = McRequest {
        run,
        samples,
        s0: c.noise.intensity,
        seed: 7,
        threads: 2,
        keep_paths: samples,
    };
    let res = run_monte_carlo(&model, &req, &mut |_, _| {}).expect("Monte Carlo runs");
    assert_eq!(res.ensemble.status, EnsembleStatus::Ok);
    (model, res.ensemble)
}

/// A window figure (time-averaged ensemble standard deviation) with its jackknife standard error.
fn std_with_se(res: &EnsembleResult, channel: usize, rows: std::ops::Range<usize>) -> (f64, f64) {
    let w = res.channels.len();
    let f = |skip| window_std(&res.paths, w, channel, rows.clone(), skip);
    (f(None), jackknife_se(res.paths.len(), f))
}

/// Allowance for the paper's imprecision: half a unit in the last digit it states, plus its own
/// sampling error — 100 samples give a per-time relative standard error of the standard
/// deviation of 1/√(2·99) = 7.1 %, and the paper reads its values off such curves ("fluctuate
/// around").
fn paper_allowance(value: f64, last_digit: f64) -> f64 {
    0.5 * last_digit + value / (2.0f64 * 99.0).sqrt()
}

#[test]
fn paper_monte_carlo_standard_deviations() {
    // ω_d = 30 rad/s, r_h = 0.6. The torsional transient from the uniform start decays over
    // ~40 s in the deterministic run, but the noise-driven spread is steady well before: a
    // 100-sample, 80-s run gives σ(bit speed) = 0.1436, 0.1439, 0.1369 in 20–40, 40–60, 60–80 s at
    // S₀ = 200 (README, "Monte Carlo"). 40 samples of 40 s with the window 20–40 s keep the cost
    // at ~20 s on two cores.
    let window = Window { t0: 20.0, t1: 40.0 };
    let n = 40;
    let (_, low) = paper_ensemble("mc-s0-200.toml", n, 40.0, window);
    let (_, high) = paper_ensemble("mc-s0-2000.toml", n, 40.0, window);
    let rows = rows_in_window(&low.times, &window, 2e-4);
    let (speed, axial, y, z) = (0, 2, 3, 4);

    let check = |name: &str, (value, se): (f64, f64), paper: f64, digit: f64| {
        let allowance = paper_allowance(paper, digit);
        assert!(
            (value - paper).abs() <= 3.0 * se + allowance,
            "{name}: model {value:.4e} ± {se:.2e} (jackknife), paper about {paper:e} \
             (allowance {allowance:.2e})"
        );
        eprintln!("{name}: model {value:.4e} ± {se:.2e}, paper about {paper:e}");
    };
    let speed_low = std_with_se(&low, speed, rows.clone());
    let speed_high = std_with_se(&high, speed, rows.clone());
    check("σ bit speed, S₀ = 200 [rad/s]", speed_low, 0.14, 0.01);
    check("σ bit speed, S₀ = 2000 [rad/s]", speed_high, 0.45, 0.01);
    // The model's own 100 × 80 s value is 4.8e-5 m, 20 % above the paper's "around 4e-5 m" and
    // close to the edge of the allowance (see the README): a real difference, reported, not
    // hidden by a wider tolerance here.
    check(
        "σ bit axial, S₀ = 200 [m]",
        std_with_se(&low, axial, rows.clone()),
        4e-5,
        1e-5,
    );

    // "Equivalent influences in bit y and z directions": equal within sampling error.
    let width = low.channels.len();
    let diff = |skip| {
        window_std(&low.paths, width, y, rows.clone(), skip)
            - window_std(&low.paths, width, z, rows.clone(), skip)
    };
    let (d, d_se) = (diff(None), jackknife_se(n as usize, diff));
    let y_std = window_std(&low.paths, width, y, rows.clone(), None);
    assert!(
        d.abs() <= 3.0 * d_se,
        "σ_y − σ_z = {d:.3e} ± {d_se:.2e} (σ_y = {y_std:.3e})"
    );

    // The two intensities used the same seed, so the two ensembles share their U_i: for a
    // response linear in the noise the ratio of standard deviations is exactly √10. The paper's
    // own figures give 0.45 / 0.14 = 3.2.
    let ratio = speed_high.0 / speed_low.0;
    assert!(
        (ratio / 10f64.sqrt() - 1.0).abs() < 0.05,
        "σ(2000)/σ(200) = {ratio:.4}, √10 = {:.4}",
        10f64.sqrt()
    );

    // The mean bit speed stays at the set point (Figs. 12, 14).
    for res in [&low, &high] {
        let mean = rows
            .clone()
            .map(|r| res.stats.cell(r, speed).mean)
            .sum::<f64>()
            / rows.len() as f64;
        assert!((mean - 30.0).abs() < 0.5, "mean bit speed {mean}");
    }
}
