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

#[test]
#[ignore]
fn probe_timing() {
    let model = example_model("mc-s0-200.toml");
    let run = request(&model, 0.5, 2e-4, (0.25, 0.5));
    let req = CovarianceRequest {
        run,
        s0: 200.0,
        stationary: false,
    };
    let t = std::time::Instant::now();
    let res = run_covariance(&model, &req).unwrap();
    eprintln!(
        "states {} nonlinear {} cond {:.3e} det {:.2}s cov {:.2}s total {:.2}s",
        res.states,
        res.nonlinear_dofs,
        res.condition,
        res.deterministic_time_s,
        res.covariance_time_s,
        t.elapsed().as_secs_f64()
    );
    for row in [10, 25, 50] {
        eprintln!(
            "t={} std {:?}",
            res.times[row],
            &res.std[row * 7..row * 7 + 7]
        );
    }
    eprintln!("{:?}", res.windows[0]);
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
