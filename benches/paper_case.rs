//! Speed of the deterministic paper case (issue 2): 106 DOFs, Δt = 2e-4 s, 80 s = 400,000 steps
//! of the paper's central-difference scheme on one core. Run with `cargo bench --bench paper_case`.
//!
//! Reports the integration wall time (`RunResult::wall_time_s`: the step loop with recording and
//! window metrics) and the whole `simulate` call (adds the static solve, the stability limits and
//! the factorizations), best and median of several runs.
//!
//! Then the same case with `[model] geometric_stiffness = "static"` and `"dynamic"` (docs/model.md §17,
//! issue 9: `dynamic` should cost at most 1.3× `off`), the three interleaved run by run so a
//! change of the machine's load affects them alike. `DRILLSIM_BENCH_GEOMETRIC=0` skips them.

use drillsim::case::{BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, GeometricStiffness, parse_case};
use drillsim::model::Model;
use drillsim::simulation::{RunRequest, simulate};
use std::time::Instant;

fn stats(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

mod common;

fn main() {
    println!("{}", common::host_line());
    let runs: usize = std::env::var("DRILLSIM_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(7);
    let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).expect("built-in case parses");
    let model = Model::new(&case).expect("model builds");
    let req = RunRequest::from_model(&model);
    let mut loop_times = Vec::new();
    let mut total_times = Vec::new();
    for _ in 0..runs {
        let start = Instant::now();
        let r = simulate(&model, &req).expect("run");
        total_times.push(start.elapsed().as_secs_f64());
        loop_times.push(r.wall_time_s);
        assert_eq!(r.steps, 400_000);
    }
    let (best_loop, med_loop) = stats(&mut loop_times);
    let (best_total, med_total) = stats(&mut total_times);
    let steps = req.n_steps() as f64;
    println!(
        "paper case ({} DOFs, dt = {} s, {} s, {} steps), {runs} runs, one thread:",
        model.n_dofs(),
        req.dt,
        req.duration,
        steps
    );
    println!(
        "  integration: best {best_loop:.3} s, median {med_loop:.3} s ({:.2} µs/step)",
        1e6 * best_loop / steps
    );
    println!("  simulate():  best {best_total:.3} s, median {med_total:.3} s");

    if std::env::var("DRILLSIM_BENCH_GEOMETRIC").is_ok_and(|v| v == "0") {
        return;
    }
    let modes = [
        GeometricStiffness::Off,
        GeometricStiffness::Static,
        GeometricStiffness::Dynamic,
    ];
    let models: Vec<Model> = modes
        .iter()
        .map(|&g| {
            let mut c = case.clone();
            c.model.geometric_stiffness = g;
            Model::new(&c).expect("model builds")
        })
        .collect();
    let mut times = vec![Vec::new(); modes.len()];
    for _ in 0..runs {
        for (m, t) in models.iter().zip(times.iter_mut()) {
            let r = simulate(m, &req).expect("run");
            assert_eq!(r.steps, 400_000);
            t.push(r.wall_time_s);
        }
    }
    println!(
        "geometric stiffness (docs/model.md §17), integration time, {runs} runs each, interleaved:"
    );
    let (_, off_median) = stats(&mut times[0].clone());
    for (g, t) in modes.iter().zip(times.iter_mut()) {
        let (best, median) = stats(t);
        println!(
            "  {:<8} best {best:.3} s, median {median:.3} s ({:.2}× off)",
            g.name(),
            median / off_median
        );
    }
    // The force evaluation alone (the step's share that K_G adds to), at a state with lateral
    // motion, best of 5 batches of 10⁶ calls each.
    let q: Vec<f64> = (0..models[0].n_dofs())
        .map(|i| 1e-3 * ((i as f64) * 0.37).sin())
        .collect();
    let q_dot = q.clone();
    let mut f = vec![0.0; q.len()];
    let op = *models[0].schedule.initial();
    let mut per_call = Vec::new();
    for m in &models {
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let start = Instant::now();
            let mut sink = 0.0;
            for _ in 0..1_000_000 {
                sink += m.forces(&op, &q, &q_dot, 500.0, 0.0, &mut f).wob;
            }
            std::hint::black_box(sink);
            best = best.min(start.elapsed().as_secs_f64());
        }
        per_call.push(1e3 * best);
    }
    println!(
        "  force evaluation alone: off {:.0} ns, static {:.0} ns, dynamic {:.0} ns per call",
        per_call[0], per_call[1], per_call[2]
    );
}
