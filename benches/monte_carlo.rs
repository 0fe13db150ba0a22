//! Speed of the paper's Monte Carlo (issue 4): 100 samples × 80 s × Δt = 2e-4 s (400,000 steps
//! each) at S₀ = 200 and 2000, target under 60 s on this 2-core machine. Run with
//! `cargo bench --bench monte_carlo`.
//!
//! Reports, in order:
//! 1. the noise generator's cost per draw (ChaCha8, ChaCha12, ChaCha20 with `StandardNormal`),
//! 2. per-sample cost on one thread and the scaling to all threads (a short ensemble),
//! 3. the full 100-sample runs with their window figures (skip with `DRILLSIM_BENCH_QUICK=1`).
//!
//! `DRILLSIM_BENCH_THREADS` sets the thread count of parts 2–3 (default: all cores).

use drillsim::case::parse_case;
use drillsim::model::Model;
use drillsim::monte_carlo::{McRequest, McResult, run_monte_carlo};
use drillsim::output::Window;
use drillsim::simulation::{RunRequest, default_window};
use rand::{Rng, SeedableRng};
use rand_chacha::{ChaCha8Rng, ChaCha12Rng, ChaCha20Rng};
use rand_distr::{Distribution, StandardNormal};
use std::hint::black_box;
use std::time::Instant;

const DRAWS: usize = 4_000_000;

/// Nanoseconds per `StandardNormal` draw from `rng` (best of three).
fn ns_per_draw<R: Rng>(mut rng: R) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let start = Instant::now();
        let mut acc = 0.0f64;
        for _ in 0..DRAWS {
            let u: f64 = StandardNormal.sample(&mut rng);
            acc += u;
        }
        black_box(acc);
        best = best.min(start.elapsed().as_secs_f64() * 1e9 / DRAWS as f64);
    }
    best
}

fn model_of(name: &str) -> Model {
    let path = format!(
        "{}/examples/qiu-yang-2013/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).expect("example case exists");
    let (case, _) = parse_case(&path, &text).expect("example case parses");
    Model::new(&case).expect("model builds")
}

fn run(
    model: &Model,
    samples: u64,
    duration: f64,
    threads: usize,
    windows: Vec<Window>,
) -> McResult {
    let mut run = RunRequest::from_model(model);
    run.duration = duration;
    run.windows = windows;
    let req = McRequest {
        run,
        samples,
        s0: model.case.noise.intensity,
        seed: model.case.monte_carlo.seed.unwrap_or(0),
        threads,
        keep_paths: 0,
    };
    run_monte_carlo(model, &req, &mut |_, _| {}).expect("Monte Carlo runs")
}

mod common;

fn main() {
    println!("{}", common::host_line());
    let threads: usize = std::env::var("DRILLSIM_BENCH_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let quick = std::env::var_os("DRILLSIM_BENCH_QUICK").is_some();

    println!("noise: rand_distr StandardNormal, ns per draw (400,000 draws per 80-s sample):");
    for (name, ns) in [
        ("ChaCha8 ", ns_per_draw(ChaCha8Rng::seed_from_u64(1))),
        ("ChaCha12", ns_per_draw(ChaCha12Rng::seed_from_u64(1))),
        ("ChaCha20", ns_per_draw(ChaCha20Rng::seed_from_u64(1))),
    ] {
        println!(
            "  {name}: {ns:.2} ns/draw = {:.2} ms per sample",
            ns * 400_000.0 * 1e-6
        );
    }

    let model = model_of("mc-s0-200.toml");
    let (samples, duration) = (8, 20.0);
    let steps = samples as f64 * duration / 2e-4;
    let one = run(
        &model,
        samples,
        duration,
        1,
        vec![default_window(duration, 0.0)],
    );
    let t1 = one.ensemble.wall_time_s;
    let all = run(
        &model,
        samples,
        duration,
        threads,
        vec![default_window(duration, 0.0)],
    );
    let tn = all.ensemble.wall_time_s;
    println!(
        "per sample ({samples} samples × {duration} s): 1 thread {:.3} s per 80-s sample ({:.2} µs/step); \
         {threads} threads {:.3} s wall per 80-s sample, speed-up {:.2}",
        t1 / samples as f64 * 80.0 / duration,
        1e6 * t1 / steps,
        tn / samples as f64 * 80.0 / duration,
        t1 / tn
    );
    if quick {
        return;
    }

    let windows = vec![
        Window { t0: 20.0, t1: 40.0 },
        Window { t0: 40.0, t1: 60.0 },
        Window { t0: 60.0, t1: 80.0 },
        Window { t0: 50.0, t1: 80.0 },
    ];
    for name in ["mc-s0-200.toml", "mc-s0-2000.toml"] {
        let model = model_of(name);
        let start = Instant::now();
        let r = run(&model, 100, 80.0, threads, windows.clone());
        let total = start.elapsed().as_secs_f64();
        println!(
            "{name}: 100 samples × 80 s on {threads} threads: {:.1} s samples, {total:.1} s in all \
             (target < 60 s: {})",
            r.ensemble.wall_time_s,
            if total < 60.0 { "met" } else { "MISSED" }
        );
        for w in &r.windows {
            println!(
                "  window {:>2}–{:>2} s: mean speed {:.3}, σ speed {:.4} rad/s, σ axial {:.3e} m, \
                 σ y {:.3e} m, σ z {:.3e} m, σ WOB {:.3e} N, σ TOB {:.3e} N·m",
                w.t0,
                w.t1,
                w.mean_bit_speed,
                w.std_bit_speed,
                w.std_bit_axial_m,
                w.std_bit_y_m,
                w.std_bit_z_m,
                w.std_wob_n,
                w.std_tob_nm
            );
        }
    }
}
