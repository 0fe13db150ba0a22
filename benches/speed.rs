//! Speed at the hardware's limit (issue 13): per-step cost against model size, ensemble size
//! and threads, and the whole-process workloads of the table. Run with
//! `cargo bench --bench speed` (`DRILLSIM_BENCH_QUICK=1` skips part 3, `DRILLSIM_BENCH_RUNS`
//! sets the repetitions of part 3, default 5).
//!
//! 1. Cost per step against DOFs (the paper mesh with every section's element count × 1, 2, 4,
//!    8): one run at a time (`FixedStep::run`) and eight runs side by side (`run_lanes`, per
//!    sample), paper scheme at 0.9 of its stability limit and `central` at its automatic step,
//!    one thread, median of 5.
//! 2. The Monte Carlo engine on the paper case (`mc-s0-200.toml`, 1 s per sample): wall time per
//!    sample-step for 1 (a single run), 8, 100 and 1000 samples on 1 and 2 threads.
//! 3. Whole processes (`drillsim …`, the binary cargo built for this bench), median of
//!    `DRILLSIM_BENCH_RUNS`: the rows of the target table.
//!
//! Medians, not bests: this machine is shared, and the numbers say so when it is loaded.

use drillsim::case::{IntegratorKind, parse_case};
use drillsim::model::Model;
use drillsim::monte_carlo::noise::WhiteNoise;
use drillsim::monte_carlo::{McRequest, run_monte_carlo};
use drillsim::simulation::{RunRequest, default_window, initial_velocity};
use drillsim::solvers::lanes::{LANES, LaneObserver};
use drillsim::solvers::stability::limits;
use drillsim::solvers::{FixedStep, StepView, solve_static};
use std::ops::ControlFlow;
use std::process::Command;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn example(name: &str) -> String {
    format!(
        "{}/examples/qiu-yang-2013/{name}",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn model_refined(factor: usize) -> Model {
    let path = example("mc-s0-200.toml");
    let text = std::fs::read_to_string(&path).expect("example case exists");
    let (mut case, _) = parse_case(&path, &text).expect("example case parses");
    for s in &mut case.sections {
        s.elements *= factor;
    }
    Model::new(&case).expect("model builds")
}

struct Nothing;

impl LaneObserver for Nothing {
    fn wants(&mut self, _step: u64) -> bool {
        false
    }
    fn observe(&mut self, _lane: usize, _view: &StepView<'_>) {}
}

/// (µs per step of one run, µs per sample-step of a batch of `LANES`).
fn per_step(model: &Model, kind: IntegratorKind, steps: u64) -> (f64, f64) {
    let lim = limits(model, kind).expect("limits");
    let dt = match kind {
        IntegratorKind::Central => RunRequest::from_model(model).dt.min(lim.dt_max()),
        _ => 0.9 * lim.dt_max(),
    };
    let st = solve_static(model, model.schedule.initial()).expect("static state");
    let v0 = initial_velocity(model);
    let mut scheme = FixedStep::new(kind, model, dt).expect("scheme");
    let (mut single, mut batched) = (Vec::new(), Vec::new());
    for _ in 0..5 {
        let mut noise = WhiteNoise::new(200.0, dt, 0, 0);
        let start = Instant::now();
        scheme
            .run(
                model,
                &st.q0,
                &v0,
                steps,
                &mut noise,
                &mut |_: &StepView<'_>| ControlFlow::Continue(()),
            )
            .expect("run");
        single.push(start.elapsed().as_secs_f64() * 1e6 / steps as f64);
        let mut noises: [WhiteNoise; LANES] =
            std::array::from_fn(|l| WhiteNoise::new(200.0, dt, 0, l as u64));
        let start = Instant::now();
        let out = scheme.run_lanes(model, &st.q0, &v0, steps, &mut noises, &mut Nothing);
        assert!(out.lanes.iter().all(Result::is_ok));
        batched.push(start.elapsed().as_secs_f64() * 1e6 / (steps * LANES as u64) as f64);
    }
    (median(single), median(batched))
}

fn mc_wall(model: &Model, samples: u64, threads: usize, duration: f64) -> f64 {
    let mut run = RunRequest::from_model(model);
    run.duration = duration;
    run.windows = vec![default_window(duration, 0.0)];
    let req = McRequest {
        run,
        samples,
        s0: 200.0,
        seed: 0,
        threads,
        keep_paths: 0,
    };
    let r = run_monte_carlo(model, &req, &mut |_, _| {}).expect("Monte Carlo runs");
    r.ensemble.wall_time_s
}

fn whole(args: &[&str], runs: usize) -> f64 {
    let bin = env!("CARGO_BIN_EXE_drillsim");
    let out = std::env::temp_dir().join(format!("drillsim-bench-speed-{}", std::process::id()));
    let mut times = Vec::new();
    for _ in 0..runs {
        let _ = std::fs::remove_dir_all(&out);
        let start = Instant::now();
        let status = Command::new(bin)
            .args(args)
            .arg("--out")
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()
            .expect("drillsim runs");
        times.push(start.elapsed().as_secs_f64());
        assert!(status.success(), "drillsim {args:?} failed");
    }
    let _ = std::fs::remove_dir_all(&out);
    median(times)
}

mod common;

fn main() {
    println!("{}", common::host_line());
    let quick = std::env::var_os("DRILLSIM_BENCH_QUICK").is_some();
    let runs: usize = std::env::var("DRILLSIM_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5);

    println!(
        "1. µs per step against DOFs (one thread, median of 5; batch = {LANES} runs side by side):"
    );
    println!(
        "| DOFs | paper: one run | paper: per sample in a batch | central: one run | central: per sample in a batch |"
    );
    println!("|---|---|---|---|---|");
    for factor in [1, 2, 4, 8] {
        let model = model_refined(factor);
        let steps = 20_000 / factor as u64;
        let (p1, p8) = per_step(&model, IntegratorKind::Paper, steps);
        let (c1, c8) = per_step(&model, IntegratorKind::Central, steps);
        println!(
            "| {} | {p1:.2} | {p8:.3} ({:.1}×) | {c1:.2} | {c8:.3} ({:.1}×) |",
            model.n_dofs(),
            p1 / p8,
            c1 / c8
        );
    }

    println!();
    println!(
        "2. Monte Carlo engine, mc-s0-200.toml, paper scheme, 1 s per sample: µs of wall time per sample-step:"
    );
    println!("| samples | 1 thread | 2 threads |");
    println!("|---|---|---|");
    let model = model_refined(1);
    let steps_per_sample = 1.0 / 2e-4;
    {
        let (one, _) = per_step(&model, IntegratorKind::Paper, steps_per_sample as u64);
        println!("| 1 (one run) | {one:.3} | — |");
    }
    for samples in [8u64, 100, 1000] {
        let cells: Vec<String> = [1usize, 2]
            .iter()
            .map(|&t| {
                let w = mc_wall(&model, samples, t, 1.0);
                format!("{:.3}", 1e6 * w / (samples as f64 * steps_per_sample))
            })
            .collect();
        println!("| {samples} | {} | {} |", cells[0], cells[1]);
    }
    if quick {
        return;
    }

    println!();
    println!("3. Whole processes, median of {runs} (the issue's targets):");
    println!("| workload | command | median [s] | target [s] |");
    println!("|---|---|---|---|");
    let mc = example("mc-s0-200.toml");
    let rows: Vec<(&str, Vec<&str>, f64, usize)> = vec![
        ("paper case, paper scheme, Δt 2e-4", vec!["run"], 0.25, runs),
        (
            "paper case, central, auto step",
            vec!["run", "--integrator", "central", "--dt", "auto"],
            0.10,
            runs,
        ),
        (
            "Monte Carlo 100 × 80 s, paper scheme, 2 threads",
            vec!["mc", &mc, "--threads", "2"],
            6.0,
            runs.min(3),
        ),
        (
            "Monte Carlo 100 × 80 s, central auto, 2 threads",
            vec![
                "mc",
                &mc,
                "--integrator",
                "central",
                "--dt",
                "auto",
                "--threads",
                "2",
            ],
            1.5,
            runs.min(3),
        ),
        (
            "map 8 × 5, central",
            vec![
                "map",
                "--integrator",
                "central",
                "--speeds",
                "5:40:8",
                "--hook-load-ratios",
                "0.5:0.9:5",
                "--threads",
                "2",
            ],
            1.5,
            runs.min(3),
        ),
    ];
    for (what, args, target, n) in rows {
        let t = whole(&args, n);
        println!(
            "| {what} | `drillsim {}` | {t:.2} | ≤ {target} {} |",
            args.iter()
                .map(|a| a.rsplit('/').next().unwrap_or(a))
                .collect::<Vec<_>>()
                .join(" "),
            if t <= target { "(met)" } else { "(not met)" }
        );
    }
}
