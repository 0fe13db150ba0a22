//! How far a rounding-level change moves drillsim's results (issue 13 asks that faster code keep
//! "every window metric and Monte Carlo window figure within 1e-9 relative of today's, or say
//! which reordering of sums changes them and by how much"). Any reordering of a sum, a fused
//! multiply-add or a different factorization changes the last bit of some intermediate values;
//! this measures what such a change does to the figures, by making the smallest change there is
//! to the input: the gravitational acceleration one unit in the last place larger (9.84 →
//! 9.840000000000002, relative 1.8e-16), which moves every weight by about an ulp.
//!
//! It runs, as given and so perturbed: the deterministic 30-rad/s case (`steady-30.toml`, 80 s,
//! paper scheme) and the paper's Monte Carlo case (`mc-s0-200.toml`, 16 samples × 80 s, the
//! paper scheme and `central` at its automatic step), and prints the largest relative change of
//! each figure of the first window. Run with `cargo bench --bench sensitivity` (about 20 s).

use drillsim::case::{IntegratorKind, parse_case};
use drillsim::model::Model;
use drillsim::monte_carlo::{McRequest, run_monte_carlo};
use drillsim::simulation::{RunRequest, resolve_auto_step, simulate};

fn case(name: &str, g: f64) -> Model {
    let path = format!(
        "{}/examples/qiu-yang-2013/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).expect("example case exists");
    let (mut case, _) = parse_case(&path, &text).expect("example case parses");
    case.environment.gravity_m_s2 = g;
    Model::new(&case).expect("model")
}

/// Every number in `v`, by its path.
fn numbers(v: &serde_json::Value, path: String, out: &mut Vec<(String, f64)>) {
    match v {
        serde_json::Value::Number(n) => out.push((path, n.as_f64().unwrap_or(f64::NAN))),
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                numbers(x, format!("{path}.{k}"), out);
            }
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                numbers(x, format!("{path}[{i}]"), out);
            }
        }
        _ => {}
    }
}

/// Prints each figure's relative change between `a` and `b` and returns the largest.
fn compare(what: &str, a: serde_json::Value, b: serde_json::Value) -> f64 {
    let (mut x, mut y) = (Vec::new(), Vec::new());
    numbers(&a, String::new(), &mut x);
    numbers(&b, String::new(), &mut y);
    println!("\n{what}");
    println!("| figure | as given | g + 1 ulp | relative change |");
    println!("|---|---|---|---|");
    let mut worst: f64 = 0.0;
    for ((name, u), (_, v)) in x.iter().zip(&y) {
        if *u == 0.0 && *v == 0.0 || name.ends_with(".t0") || name.ends_with(".t1") {
            continue;
        }
        let rel = (u - v).abs() / u.abs().max(v.abs());
        worst = worst.max(rel);
        println!("| {} | {u:.10e} | {v:.10e} | {rel:.1e} |", &name[1..]);
    }
    println!("largest relative change: {worst:.1e}");
    worst
}

mod common;

fn main() {
    println!("{}", common::host_line());
    let g0 = 9.84_f64;
    let g1 = f64::from_bits(g0.to_bits() + 1);
    assert_eq!(g1, 9.840000000000002);

    // The deterministic run: every window metric.
    let run = |g: f64| {
        let model = case("steady-30.toml", g);
        let req = RunRequest::from_model(&model);
        let r = simulate(&model, &req).expect("the run");
        serde_json::to_value(&r.windows[0]).expect("metrics serialize")
    };
    let det = compare(
        "steady-30.toml, paper scheme, 80 s: window metrics",
        run(g0),
        run(g1),
    );

    // The Monte Carlo window figures.
    let mc = |g: f64, integrator: IntegratorKind| {
        let model = case("mc-s0-200.toml", g);
        let mut run = RunRequest::from_model(&model);
        run.integrator = integrator;
        if integrator == IntegratorKind::Central {
            run.dt = resolve_auto_step(&model, integrator).expect("automatic step");
        }
        let req = McRequest {
            run,
            samples: 16,
            s0: 200.0,
            seed: 0,
            threads: 2,
            keep_paths: 0,
        };
        let r = run_monte_carlo(&model, &req, &mut |_, _| {}).expect("Monte Carlo runs");
        serde_json::to_value(r.windows[0]).expect("figures serialize")
    };
    let paper = compare(
        "mc-s0-200.toml, 16 samples × 80 s, paper scheme: window figures",
        mc(g0, IntegratorKind::Paper),
        mc(g1, IntegratorKind::Paper),
    );
    let central = compare(
        "mc-s0-200.toml, 16 samples × 80 s, central at its automatic step: window figures",
        mc(g0, IntegratorKind::Central),
        mc(g1, IntegratorKind::Central),
    );
    println!(
        "\nA one-ulp change of g moves the figures by up to: deterministic run {det:.1e}, \
         Monte Carlo paper scheme {paper:.1e}, central {central:.1e} (relative)."
    );
}
