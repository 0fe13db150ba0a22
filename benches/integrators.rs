//! Accuracy for cost of the integrators on the paper cases (issue 3): wall time of the full 80-s
//! run and the error of the bit speed against a tight `dopri45` reference (rtol 1e-9), as the
//! largest deviation over every 0.01-s output of the run in % of the bit-speed range, and the
//! largest change of the 40–80 s window metrics. Run with `cargo bench --bench integrators`.

use drillsim::case::{IntegratorKind, parse_case};
use drillsim::model::Model;
use drillsim::output::{Window, WindowMetrics};
use drillsim::simulation::{RunRequest, RunResult, simulate};

fn run(model: &Model, kind: IntegratorKind, dt: f64, rtol: f64) -> (RunResult, f64) {
    let mut req = RunRequest::from_model(model);
    req.integrator = kind;
    req.dt = dt;
    req.rtol = rtol;
    req.atol = 1e-12;
    req.output_interval = 0.01;
    req.windows = vec![Window { t0: 40.0, t1: 80.0 }];
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..3 {
        let r = simulate(model, &req).expect("run");
        best = best.min(r.wall_time_s);
        last = Some(r);
    }
    (last.unwrap(), best)
}

fn metric_change(a: &WindowMetrics, b: &WindowMetrics) -> f64 {
    let range = a.bit_speed.max - a.bit_speed.min;
    let pairs = [
        (a.bit_speed.mean, b.bit_speed.mean, a.bit_speed.mean.abs()),
        (a.bit_speed.max, b.bit_speed.max, a.bit_speed.max.abs()),
        (
            a.bit_speed.min,
            b.bit_speed.min,
            range.max(a.bit_speed.mean.abs()),
        ),
        (
            a.ssi.unwrap_or(0.0),
            b.ssi.unwrap_or(0.0),
            a.ssi.unwrap_or(0.0).abs().max(1e-2),
        ),
        (a.wob.mean, b.wob.mean, a.wob.mean.abs()),
        (a.tob.mean, b.tob.mean, a.tob.mean.abs()),
        (
            a.period_s.unwrap_or(0.0),
            b.period_s.unwrap_or(0.0),
            a.period_s.unwrap_or(1.0),
        ),
    ];
    pairs
        .iter()
        .map(|(x, y, s)| (x - y).abs() / s)
        .fold(0.0, f64::max)
}

mod common;

fn main() {
    println!("{}", common::host_line());
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/qiu-yang-2013");
    for name in ["stick-slip-15.toml", "steady-30.toml"] {
        let text = std::fs::read_to_string(dir.join(name)).unwrap();
        let (case, _) = parse_case(name, &text).unwrap();
        let model = Model::new(&case).unwrap();
        let (reference, _) = run(&model, IntegratorKind::Dopri45, 2e-4, 1e-9);
        let ref_speed = reference.series.column("bit_speed_rad_s").unwrap();
        let range = ref_speed.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
            - ref_speed.iter().cloned().fold(f64::INFINITY, f64::min);
        println!("\n{name} (reference: dopri45 rtol 1e-9; bit-speed range {range:.2} rad/s)\n");
        println!(
            "| integrator | step / tolerance | wall time 80 s | bit speed error (% of range) | window metrics 40–80 s |"
        );
        println!("|---|---|---|---|---|");
        let central_auto =
            drillsim::simulation::resolve_auto_step(&model, IntegratorKind::Central).unwrap();
        let cases = [
            (IntegratorKind::Paper, 2e-4, 0.0, "Δt = 2e-4 s".to_string()),
            (IntegratorKind::Paper, 1e-4, 0.0, "Δt = 1e-4 s".to_string()),
            (
                IntegratorKind::Central,
                central_auto,
                0.0,
                format!("Δt = {central_auto:.3e} s (auto)"),
            ),
            (
                IntegratorKind::Central,
                5e-4,
                0.0,
                "Δt = 5e-4 s".to_string(),
            ),
            (
                IntegratorKind::Central,
                2e-4,
                0.0,
                "Δt = 2e-4 s".to_string(),
            ),
            (IntegratorKind::Dopri45, 2e-4, 1e-6, "rtol 1e-6".to_string()),
        ];
        for (kind, dt, rtol, label) in cases {
            let (r, wall) = run(&model, kind, dt, if rtol > 0.0 { rtol } else { 1e-6 });
            let speed = r.series.column("bit_speed_rad_s").unwrap();
            let t_a = reference.series.column("time_s").unwrap();
            let t_b = r.series.column("time_s").unwrap();
            // Compare at common output times (both on the 0.01-s grid).
            let mut worst: f64 = 0.0;
            let mut j = 0;
            for (k, &t) in t_a.iter().enumerate() {
                while j < t_b.len() && t_b[j] < t - 1e-9 {
                    j += 1;
                }
                if j < t_b.len() && (t_b[j] - t).abs() < 1e-9 {
                    worst = worst.max((speed[j] - ref_speed[k]).abs());
                }
            }
            println!(
                "| {} | {label} | {wall:.2} s | {:.3} % | {:.3} % |",
                kind.name(),
                100.0 * worst / range,
                100.0 * metric_change(&reference.windows[0], &r.windows[0])
            );
        }
    }
}
