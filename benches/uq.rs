//! Speed of `drillsim uq` (issue 12): 200 samples × 80 s of the paper's stick-slip case with μ₀
//! and the rock's Young's modulus uncertain (`examples/qiu-yang-2013/uq-stick-slip-15.toml`: the
//! central integrator at Δt = 5e-4 s, 160,000 steps per run), on two threads; target under 60 s.
//! Run with `cargo bench --bench uq`; `DRILLSIM_BENCH_SAMPLES` sets the sample count (default 200).
//!
//! Prints the wall time, the CPU time per run on one thread (from a short single-thread batch) and
//! how many runs reused the nominal matrices and factorisation.

use drillsim::case::parse_case;
use drillsim::case::uncertain::UncertainDoc;
use drillsim::model::Model;
use drillsim::simulation::RunRequest;
use drillsim::uncertainty::{UqPlan, distributions, prepare_runs, run_uq};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

mod common;

fn main() {
    println!("{}", common::host_line());
    let text = include_str!("../examples/qiu-yang-2013/uq-stick-slip-15.toml");
    let (case, source) = parse_case("uq-stick-slip-15", text).expect("example parses");
    let nominal = Model::new(&case).expect("model");
    let req = RunRequest::from_model(&nominal);
    let samples: u64 = std::env::var("DRILLSIM_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let plan = UqPlan {
        samples,
        sobol: false,
        inputs: case.uncertain.len(),
        seed: 0,
    };
    let samplers = distributions::samplers(&case.uncertain).expect("samplers");
    let doc = UncertainDoc::new(&source.text, &case.uncertain).expect("doc");
    let paths: Vec<String> = case.uncertain.iter().map(|u| u.path.clone()).collect();
    let runs = prepare_runs(&doc, &paths, &plan, &samplers, 0..samples).expect("draws");
    let never = AtomicBool::new(false);

    let few = &runs[..4.min(runs.len())];
    let start = Instant::now();
    run_uq(&nominal, few, &req, 0, 1, &never, &mut |_, _| {}).expect("runs");
    let per_run = start.elapsed().as_secs_f64() / few.len() as f64;
    println!(
        "one thread: {per_run:.3} s per 80-s run ({} steps)",
        req.n_steps()
    );

    let start = Instant::now();
    let out = run_uq(&nominal, &runs, &req, 0, 2, &never, &mut |_, _| {}).expect("runs");
    let wall = start.elapsed().as_secs_f64();
    let reused = out.iter().filter(|r| r.reused_matrices).count();
    let stick = out
        .iter()
        .filter(|r| r.metrics.as_ref().is_some_and(|m| m.stick_slip))
        .count();
    println!(
        "{samples} samples on 2 threads: {wall:.1} s wall time (target < 60 s); {reused} reused the \
         nominal matrices; {stick} stick-slip"
    );
}
