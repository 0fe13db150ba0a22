//! Uncertain parameters (docs/model.md §20): Sobol estimators on the Ishigami function, Wilson
//! coverage, the distributions' moments, load-time refusals, the degenerate distribution against
//! the deterministic run, and thread-count and part/merge bit-identity of `drillsim uq`.

mod common;

use drillsim::case::uncertain::{DistributionKind, Uncertain, UncertainDoc};
use drillsim::case::{BUILTIN_CASE_TOML, parse_case};
use drillsim::model::Model;
use drillsim::simulation::{RunRequest, simulate};
use drillsim::uncertainty::distributions::{Sampler, parameter_rng};
use drillsim::uncertainty::sobol::{SaltelliOutputs, sobol_indices};
use drillsim::uncertainty::stats::{Z95, wilson_interval};
use drillsim::uncertainty::{UqPlan, draw_inputs, prepare_runs, run_uq};
use rand::{RngExt, SeedableRng};
use std::f64::consts::PI;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::AtomicBool;

fn entry(path: &str, kind: DistributionKind, p: [Option<f64>; 4]) -> Uncertain {
    Uncertain {
        path: path.into(),
        distribution: kind,
        mean: p[0],
        std: p[1],
        low: p[2],
        high: p[3],
    }
}

#[test]
fn sobol_estimators_recover_the_ishigami_indices() {
    // Ishigami f = sin x1 + a sin² x2 + b x3⁴ sin x1, x ~ U(−π, π)³, a = 7, b = 0.1. Closed form
    // (Ishigami & Homma 1990): V1 = (1 + bπ⁴/5)²/2, V2 = a²/8, V13 = b²π⁸ (1/18 − 1/50),
    // V = V1 + V2 + V13.
    let (a, b) = (7.0_f64, 0.1_f64);
    let v1 = 0.5 * (1.0 + b * PI.powi(4) / 5.0).powi(2);
    let v2 = a * a / 8.0;
    let v13 = b * b * PI.powi(8) * (1.0 / 18.0 - 1.0 / 50.0);
    let v = v1 + v2 + v13;
    let first = [v1 / v, v2 / v, 0.0];
    let total = [(v1 + v13) / v, v2 / v, v13 / v];
    // The values, to four digits.
    for (x, want) in first
        .iter()
        .chain(&total)
        .zip([0.3139, 0.4424, 0.0, 0.5576, 0.4424, 0.2437])
    {
        assert!((x - want).abs() < 1e-4, "{x} vs {want}");
    }
    let u = Some(PI);
    let entries: Vec<Uncertain> = (0..3)
        .map(|i| {
            entry(
                &format!("x{i}"),
                DistributionKind::Uniform,
                [None, None, u.map(|v| -v), u],
            )
        })
        .collect();
    let samplers: Vec<Sampler> = entries.iter().map(|e| Sampler::new(e).unwrap()).collect();
    let n = 20_000;
    let plan = UqPlan {
        samples: n,
        sobol: true,
        inputs: 3,
        seed: 0,
    };
    let f = |x: &[f64]| x[0].sin() + a * x[1].sin().powi(2) + b * x[2].powi(4) * x[0].sin();
    let mut out = SaltelliOutputs {
        fa: vec![],
        fb: vec![],
        fab: vec![vec![]; 3],
    };
    for (_, _, design, x) in draw_inputs(&plan, &samplers, 0..n) {
        match design.as_str() {
            "A" => out.fa.push(f(&x)),
            "B" => out.fb.push(f(&x)),
            d => out.fab[d[2..].parse::<usize>().unwrap() - 1].push(f(&x)),
        }
    }
    let idx = sobol_indices(&out, 1000, 0, 0);
    for i in 0..3 {
        let (s, st) = (&idx.first[i], &idx.total[i]);
        let inside = |e: &drillsim::uncertainty::sobol::Estimate, want: f64| {
            let [lo, hi] = e.ci95;
            lo.unwrap() <= want && want <= hi.unwrap()
        };
        assert!(
            inside(s, first[i]),
            "S{} = {:?}, closed form {}",
            i + 1,
            s,
            first[i]
        );
        assert!(
            inside(st, total[i]),
            "ST{} = {:?}, closed form {}",
            i + 1,
            st,
            total[i]
        );
        // The estimates themselves are close: the Saltelli/Jansen estimators' standard errors at
        // N = 20000 are below 0.01 for the Ishigami function (Saltelli et al. 2010, Comput. Phys.
        // Commun. 181), so 0.02 is at least two of them.
        for (e, want, name) in [(s, first[i], "S"), (st, total[i], "ST")] {
            let got = e.value.unwrap();
            assert!(
                (got - want).abs() < 0.02,
                "{name}{} = {got}, closed form {want}",
                i + 1
            );
            // The intervals are informative: narrower than 0.05 at N = 20000 (about four
            // standard errors).
            assert!(
                e.ci95[1].unwrap() - e.ci95[0].unwrap() < 0.05,
                "{name}{}: {:?}",
                i + 1,
                e.ci95
            );
        }
    }
}

#[test]
fn wilson_interval_covers_p_about_95_percent() {
    // 4000 experiments of 400 Bernoulli(p) trials; the exact coverage of the Wilson interval at
    // n = 400 is 0.9502 (p = 0.05) and 0.9490 (p = 0.5) (binomial sums), and the Monte Carlo
    // standard error of the estimated coverage is √(0.95·0.05/4000) = 0.0034: allow 3 of them.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    for p in [0.05, 0.5] {
        let experiments = 4000;
        let mut covered = 0;
        for _ in 0..experiments {
            let k = (0..400).filter(|_| rng.random::<f64>() < p).count() as u64;
            let (lo, hi) = wilson_interval(k, 400, Z95);
            covered += u32::from(lo <= p && p <= hi);
        }
        let coverage = covered as f64 / experiments as f64;
        let se = (0.95 * 0.05 / experiments as f64).sqrt();
        assert!(
            (coverage - 0.95).abs() < 3.0 * se,
            "p = {p}: coverage {coverage}"
        );
    }
}

/// Φ by Simpson's rule on the standard normal density (independent of the library's erfc).
fn phi_cdf(x: f64) -> f64 {
    let lo = -12.0;
    let n = 20_000;
    let h = (x - lo) / n as f64;
    let pdf = |t: f64| (-0.5 * t * t).exp() / (2.0 * PI).sqrt();
    let mut s = pdf(lo) + pdf(x);
    for i in 1..n {
        s += pdf(lo + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

#[test]
fn each_distribution_has_its_closed_form_mean_and_variance() {
    let pdf = |t: f64| (-0.5 * t * t).exp() / (2.0 * PI).sqrt();
    let (mu, sigma, lo, hi) = (1.0_f64, 2.0_f64, 0.0_f64, 2.5_f64);
    let (al, be) = ((lo - mu) / sigma, (hi - mu) / sigma);
    let z = phi_cdf(be) - phi_cdf(al);
    let tr_mean = mu + sigma * (pdf(al) - pdf(be)) / z;
    let tr_var = sigma
        * sigma
        * (1.0 + (al * pdf(al) - be * pdf(be)) / z - ((pdf(al) - pdf(be)) / z).powi(2));
    let cases = [
        (
            entry(
                "x",
                DistributionKind::Normal,
                [Some(3.0), Some(0.5), None, None],
            ),
            3.0,
            0.25,
        ),
        (
            entry(
                "x",
                DistributionKind::Lognormal,
                [Some(2.0), Some(0.8), None, None],
            ),
            2.0,
            0.64,
        ),
        (
            entry(
                "x",
                DistributionKind::Uniform,
                [None, None, Some(-1.0), Some(5.0)],
            ),
            2.0,
            3.0,
        ),
        (
            entry(
                "x",
                DistributionKind::TruncatedNormal,
                [Some(mu), Some(sigma), Some(lo), Some(hi)],
            ),
            tr_mean,
            tr_var,
        ),
    ];
    for (e, mean, var) in cases {
        let s = Sampler::new(&e).unwrap();
        let mut rng = parameter_rng(5, 0);
        let n = 400_000;
        let x: Vec<f64> = (0..n).map(|_| s.draw(&mut rng)).collect();
        let m = x.iter().sum::<f64>() / n as f64;
        let v = x.iter().map(|t| (t - m).powi(2)).sum::<f64>() / (n - 1) as f64;
        // Standard errors: √(var/n) for the mean; for the variance √((μ4 − σ⁴)/n), estimated.
        let m4 = x.iter().map(|t| (t - m).powi(4)).sum::<f64>() / n as f64;
        let se_m = (var / n as f64).sqrt();
        let se_v = ((m4 - v * v) / n as f64).sqrt();
        assert!(
            (m - mean).abs() < 5.0 * se_m,
            "{:?}: mean {m} vs {mean}",
            e.distribution
        );
        assert!(
            (v - var).abs() < 5.0 * se_v,
            "{:?}: variance {v} vs {var}",
            e.distribution
        );
        if e.distribution == DistributionKind::TruncatedNormal {
            assert!(x.iter().all(|&t| (lo..=hi).contains(&t)));
        }
        if e.distribution == DistributionKind::Lognormal {
            assert!(x.iter().all(|&t| t > 0.0));
        }
    }
}

/// The built-in paper case with the `[[uncertain]]` entries `entries` appended, shortened to
/// `duration` seconds.
fn case_text(entries: &str, duration: f64) -> String {
    let base =
        BUILTIN_CASE_TOML.replace("duration_s = 80.0", &format!("duration_s = {duration:?}"));
    format!("{base}\n{entries}")
}

fn line_of(text: &str, needle: &str) -> usize {
    1 + text[..text.find(needle).expect("needle")]
        .matches('\n')
        .count()
}

#[test]
fn bad_uncertain_entries_are_refused_at_load_with_field_and_line() {
    let cases: [(&str, &str, &str); 6] = [
        (
            "[[uncertain]]\npath = \"bit.mu\"\ndistribution = \"uniform\"\nlow = 0.05\nhigh = 0.07\n",
            "path = \"bit.mu\"",
            "`uncertain[0].path` = \"bit.mu\" at line {L}, column 8: is not a key of the case; did you mean `bit.mu0`? (see docs/case-format.md)",
        ),
        (
            "[[uncertain]]\npath = \"bit.mu0\"\ndistribution = \"normal\"\nmean = 0.06\nstd = 0.01\n",
            "distribution = \"normal\"",
            "`uncertain[0].distribution` = \"normal\" at line {L}, column 16: can give values in [−∞, ∞], but `bit.mu0` must be ≥ 0: use lognormal, uniform or truncated-normal with bounds inside the rule",
        ),
        (
            "[[uncertain]]\npath = \"sections[5].outer_diameter_m\"\ndistribution = \"uniform\"\nlow = 0.1\nhigh = 0.2\n",
            "path = \"sections[5]",
            "`uncertain[0].path` = \"sections[5].outer_diameter_m\" at line {L}, column 8: names `sections[5]`, which is not in the case",
        ),
        (
            "[[uncertain]]\npath = \"rock.youngs_modulus_pa\"\ndistribution = \"uniform\"\nlow = 5e10\nhigh = 3e10\n",
            "high = 3e10",
            "`uncertain[0].high` = 3e10 at line {L}, column 8: must be ≥ `low` = 5e10",
        ),
        (
            "[[uncertain]]\npath = \"damping.beta_s\"\ndistribution = \"truncated-normal\"\nmean = 0.01\nstd = 0.002\n",
            "distribution = \"truncated-normal\"",
            "`uncertain[0].distribution` = \"truncated-normal\" at line {L}, column 16: needs at least one bound, `low` or `high`",
        ),
        (
            "[[uncertain]]\npath = \"sections[0].elements\"\ndistribution = \"uniform\"\nlow = 10\nhigh = 20\n",
            "path = \"sections[0].elements\"",
            "`uncertain[0].path` = \"sections[0].elements\" at line {L}, column 8: is a integer key; only real-valued keys can be uncertain",
        ),
    ];
    for (entries, at, want) in cases {
        let text = case_text(entries, 80.0);
        let err = parse_case("c.toml", &text).expect_err(entries);
        let want = format!(
            "case `c.toml` is invalid: {}",
            want.replace("{L}", &line_of(&text, at).to_string())
        );
        assert_eq!(err.to_string(), want);
    }
}

fn drillsim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_drillsim"))
}

fn write_case(dir: &Path, text: &str) -> std::path::PathBuf {
    let p = dir.join("case.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn cli_refusals_exit_2_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    // A load-time refusal.
    let bad = write_case(
        tmp.path(),
        &case_text(
            "[[uncertain]]\npath = \"bit.mu0\"\ndistribution = \"normal\"\nmean = 0.06\nstd = 0.01\n",
            2.0,
        ),
    );
    let out = drillsim()
        .arg("uq")
        .arg(&bad)
        .arg("--out")
        .arg(tmp.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`uncertain[0].distribution`"));
    assert!(!tmp.path().join("o").exists());
    // A draw that breaks a rule between keys: the inner diameter above the outer one (0.127 m).
    let draw = write_case(
        tmp.path(),
        &case_text(
            "[[uncertain]]\npath = \"sections[0].inner_diameter_m\"\ndistribution = \"uniform\"\nlow = 0.09\nhigh = 0.16\n",
            2.0,
        ),
    );
    let out = drillsim()
        .args(["uq", "--samples", "40", "--out"])
        .arg(tmp.path().join("o"))
        .arg(&draw)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    // miette wraps the message: compare it with the frame and the line breaks taken out.
    let err: String = String::from_utf8_lossy(&out.stderr)
        .replace(['│', '×'], " ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    assert!(
        err.contains("(sample) drew `sections[0].inner_diameter_m` = "),
        "{err}"
    );
    assert!(err.contains("which is not a valid case"), "{err}");
    assert!(!tmp.path().join("o").exists());
    // A case without uncertain values.
    let plain = write_case(tmp.path(), &case_text("", 2.0));
    let out = drillsim()
        .arg("uq")
        .arg(&plain)
        .arg("--out")
        .arg(tmp.path().join("o"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("has no [[uncertain]] entries"));
}

#[test]
fn a_zero_width_distribution_reproduces_the_deterministic_run() {
    // μ₀ fixed at the paper's 0.06 (uniform of zero width, matrices reused) and β fixed at the
    // paper's 0.01 by a normal of zero std (a matrix input: the model is assembled anew).
    let entries = "[[uncertain]]\npath = \"bit.mu0\"\ndistribution = \"uniform\"\nlow = 0.06\nhigh = 0.06\n\n\
                   [[uncertain]]\npath = \"damping.beta_s\"\ndistribution = \"normal\"\nmean = 0.011\nstd = 0.0\n";
    let text = case_text(entries, 2.0);
    let (case, source) = parse_case("c.toml", &text).unwrap();
    let nominal = Model::new(&case).unwrap();
    let req = RunRequest::from_model(&nominal);
    let doc = UncertainDoc::new(&source.text, &case.uncertain).unwrap();
    let samplers: Vec<Sampler> = case
        .uncertain
        .iter()
        .map(|e| Sampler::new(e).unwrap())
        .collect();
    let plan = UqPlan {
        samples: 2,
        sobol: false,
        inputs: 2,
        seed: 3,
    };
    let paths = vec!["bit.mu0".to_string(), "damping.beta_s".to_string()];
    let runs = prepare_runs(&doc, &paths, &plan, &samplers, 0..2).unwrap();
    let never = AtomicBool::new(false);
    let out = run_uq(&nominal, &runs, &req, 3, 2, &never, &mut |_, _| {}).unwrap();
    // The deterministic run of the case as written, with β = 0.011 written into it.
    let det_text = text.replace("beta_s = 0.01\n", "beta_s = 0.011\n");
    let (det_case, _) = parse_case("d.toml", &det_text).unwrap();
    let det = simulate(&Model::new(&det_case).unwrap(), &req).unwrap();
    for r in &out {
        assert_eq!(r.inputs, vec![0.06, 0.011]);
        assert!(
            !r.reused_matrices,
            "β changes C: the matrices must be assembled anew"
        );
        assert_eq!(r.metrics.as_ref(), det.windows.first());
    }
    // μ₀ alone: the nominal matrices and factorisation are reused, same metrics as the run.
    let text = case_text(&entries[..entries.find("\n\n").unwrap() + 1], 2.0);
    let (case, source) = parse_case("c.toml", &text).unwrap();
    let nominal = Model::new(&case).unwrap();
    let doc = UncertainDoc::new(&source.text, &case.uncertain).unwrap();
    let plan = UqPlan {
        samples: 2,
        sobol: false,
        inputs: 1,
        seed: 3,
    };
    let runs = prepare_runs(&doc, &paths[..1], &plan, &samplers[..1], 0..2).unwrap();
    let out = run_uq(&nominal, &runs, &req, 3, 1, &never, &mut |_, _| {}).unwrap();
    let det = simulate(&nominal, &req).unwrap();
    for r in &out {
        assert!(r.reused_matrices);
        assert_eq!(r.metrics.as_ref(), det.windows.first());
    }
}

fn run_uq_cli(case: &Path, out: &Path, extra: &[&str]) {
    let o = drillsim()
        .arg("uq")
        .arg(case)
        .args(["--samples", "4", "--duration", "1.5", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn files_of(dir: &Path) -> (Vec<u8>, Vec<u8>) {
    (
        std::fs::read(dir.join("samples.csv")).unwrap(),
        std::fs::read(dir.join("summary.json")).unwrap(),
    )
}

#[test]
fn uq_is_bit_identical_for_any_thread_count_and_part_merge() {
    let tmp = tempfile::tempdir().unwrap();
    // Noise on, so that the noise streams are exercised too.
    let text = case_text(
        "[noise]\nintensity = 200.0\n\n[[uncertain]]\npath = \"bit.mu0\"\ndistribution = \"truncated-normal\"\nmean = 0.06\nstd = 0.01\nlow = 0.02\nhigh = 0.1\n\n\
         [[uncertain]]\npath = \"rock.youngs_modulus_pa\"\ndistribution = \"lognormal\"\nmean = 4e10\nstd = 1e10\n",
        1.5,
    );
    let case = write_case(tmp.path(), &text);
    let t = tmp.path();
    run_uq_cli(&case, &t.join("t1"), &["--threads", "1", "--sobol"]);
    run_uq_cli(&case, &t.join("t2"), &["--threads", "2", "--sobol"]);
    assert_eq!(files_of(&t.join("t1")), files_of(&t.join("t2")));
    run_uq_cli(
        &case,
        &t.join("p1"),
        &["--threads", "2", "--sobol", "--part", "1/2"],
    );
    run_uq_cli(
        &case,
        &t.join("p2"),
        &["--threads", "1", "--sobol", "--part", "2/2"],
    );
    let o = drillsim()
        .arg("uq-merge")
        .arg(t.join("p2"))
        .arg(t.join("p1"))
        .arg("--out")
        .arg(t.join("m"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(files_of(&t.join("t1")), files_of(&t.join("m")));
    // 4 rows × (2 + 2) runs, and the summary's counts.
    let csv = String::from_utf8(files_of(&t.join("m")).0).unwrap();
    assert_eq!(csv.lines().count(), 1 + 16);
    let s: serde_json::Value = serde_json::from_slice(&files_of(&t.join("m")).1).unwrap();
    assert_eq!(s["p_stick_slip"]["n"], 8);
    // Merging an incomplete set is refused.
    let o = drillsim()
        .arg("uq-merge")
        .arg(t.join("p1"))
        .arg("--out")
        .arg(t.join("m2"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing part(s) 2/2"));
    // The figures and the report of the merged folder: three figures at their size, not blank.
    let o = drillsim().arg("report").arg(t.join("m")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for (name, size) in [
        ("uq_histograms", (1400, 700)),
        ("uq_scatter", (1200, 800)),
        ("uq_sobol", (1200, 800)),
    ] {
        let img = image::open(t.join("m/plots").join(format!("{name}.png")))
            .unwrap()
            .to_rgb8();
        assert_eq!(img.dimensions(), size, "{name}");
        let dark = img
            .pixels()
            .filter(|p| p.0.iter().all(|&c| c < 100))
            .count();
        assert!(dark > 1000, "{name} looks blank");
    }
    let html = std::fs::read_to_string(t.join("m/report.html")).unwrap();
    assert!(html.contains("Probability of stick-slip"));
    assert!(html.contains("Sobol indices"));
}

#[test]
fn an_uncertain_noise_intensity_is_the_runs_noise() {
    // The case as written has no noise; S₀ drawn on [100, 200] must drive each run: its metrics
    // equal a run of `mc`'s noise stream of (seed, run) at the drawn S₀, not the deterministic run.
    let text = case_text(
        "[[uncertain]]\npath = \"noise.intensity\"\ndistribution = \"uniform\"\nlow = 100.0\nhigh = 200.0\n",
        1.0,
    );
    let (case, source) = parse_case("c.toml", &text).unwrap();
    let nominal = Model::new(&case).unwrap();
    let req = RunRequest::from_model(&nominal);
    let doc = UncertainDoc::new(&source.text, &case.uncertain).unwrap();
    let samplers: Vec<Sampler> = case
        .uncertain
        .iter()
        .map(|e| Sampler::new(e).unwrap())
        .collect();
    let plan = UqPlan {
        samples: 2,
        sobol: false,
        inputs: 1,
        seed: 9,
    };
    let runs = prepare_runs(&doc, &["noise.intensity".into()], &plan, &samplers, 0..2).unwrap();
    let never = AtomicBool::new(false);
    let out = run_uq(&nominal, &runs, &req, 9, 2, &never, &mut |_, _| {}).unwrap();
    let det = simulate(&nominal, &req).unwrap();
    for r in &out {
        let s0 = r.inputs[0];
        assert!((100.0..=200.0).contains(&s0));
        let mut noise = drillsim::monte_carlo::WhiteNoise::new(s0, req.dt, 9, r.index);
        let with = drillsim::simulation::simulate_with_noise(&nominal, &req, &mut noise).unwrap();
        assert_eq!(r.metrics.as_ref(), with.windows.first());
        assert_ne!(r.metrics.as_ref(), det.windows.first());
    }
}
