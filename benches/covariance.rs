//! Speed of the linear covariance (issue 11, docs/model.md §19) on the paper's S₀ = 200 case
//! (`examples/qiu-yang-2013/mc-s0-200.toml`: 80 s, Δt = 2e-4 s, 400,000 steps). Target: under
//! 5 s on two cores. Run with `cargo bench --bench covariance` (without
//! `CARGO_PROFILE_RELEASE_INCREMENTAL`).
//!
//! Reports, in order:
//! 1. `--stationary` on the full 80 s case (the deterministic run, then the final revolution:
//!    its monodromy, its noise covariance and the periodic Lyapunov equation);
//! 2. the transient recursion (real blocks, two threads) over the first 2 s (10,000 steps), the
//!    median of three runs, and its cost per step, with the projected time of the full 80 s;
//!    then the same over 1 s with the reference step (the complex recursion without the
//!    rotating frame, `run_covariance_reference`) for the speed-up;
//! 3. the full 80 s transient (skip with `DRILLSIM_BENCH_QUICK=1`).

use drillsim::case::parse_case;
use drillsim::covariance::{CovarianceRequest, run_covariance, run_covariance_reference};
use drillsim::model::Model;
use drillsim::output::Window;
use drillsim::simulation::RunRequest;
use std::time::Instant;

mod common;

fn main() {
    println!("{}", common::host_line());
    let text = include_str!("../examples/qiu-yang-2013/mc-s0-200.toml");
    let (case, _) = parse_case("mc-s0-200.toml", text).expect("the example parses");
    let model = Model::new(&case).expect("the model builds");
    let full = RunRequest::from_model(&model);
    let threads = rayon::current_num_threads();
    println!("linear covariance of the paper case (S0 = 200), {threads} threads");

    let start = Instant::now();
    let st = run_covariance(
        &model,
        &CovarianceRequest {
            run: full.clone(),
            s0: 200.0,
            stationary: true,
            modes: drillsim::covariance::Modes::All,
        },
    )
    .expect("stationary covariance");
    let w = st.windows[0];
    println!(
        "1. stationary, 80 s: {:.2} s wall ({:.2} s deterministic); window {}-{} s: σ bit speed {:.4} rad/s, bit axial {:.3e} m, y {:.3e} m, z {:.3e} m, WOB {:.3e} N, TOB {:.3e} N·m",
        start.elapsed().as_secs_f64(),
        st.deterministic_time_s,
        w.t0,
        w.t1,
        w.std_bit_speed,
        w.std_bit_axial_m,
        w.std_bit_y_m,
        w.std_bit_z_m,
        w.std_wob_n,
        w.std_tob_nm
    );

    let mut short = full.clone();
    short.duration = 2.0;
    short.windows = vec![Window { t0: 1.0, t1: 2.0 }];
    let short_req = CovarianceRequest {
        run: short.clone(),
        s0: 200.0,
        stationary: false,
        modes: drillsim::covariance::Modes::All,
    };
    let mut runs: Vec<(f64, f64)> = (0..3)
        .map(|_| {
            let start = Instant::now();
            let tr = run_covariance(&model, &short_req).expect("transient covariance");
            (start.elapsed().as_secs_f64(), tr.covariance_time_s)
        })
        .collect();
    runs.sort_by(|a, b| a.1.total_cmp(&b.1));
    let (wall, cov_time) = runs[1];
    let per_step = cov_time / short.n_steps() as f64;
    let tr = run_covariance(&model, &short_req).expect("transient covariance");
    println!(
        "2. transient, 2 s, median of 3: {:.2} s wall, {:.3} ms per step ({} states, {} nonlinear DOFs, runs {:.2}/{:.2}/{:.2} s); projected 80 s: {:.0} s",
        wall,
        1e3 * per_step,
        tr.states,
        tr.nonlinear_dofs,
        runs[0].1,
        runs[1].1,
        runs[2].1,
        per_step * full.n_steps() as f64
    );
    let mut one = short.clone();
    one.duration = 1.0;
    one.windows = vec![Window { t0: 0.5, t1: 1.0 }];
    let reference = run_covariance_reference(
        &model,
        &CovarianceRequest {
            run: one.clone(),
            s0: 200.0,
            stationary: false,
            modes: drillsim::covariance::Modes::All,
        },
    )
    .expect("reference covariance");
    let ref_step = reference.covariance_time_s / one.n_steps() as f64;
    println!(
        "2b. reference step (complex, no rotating frame), 1 s: {:.3} ms per step, {:.2}x the fast step",
        1e3 * ref_step,
        ref_step / per_step
    );

    if std::env::var("DRILLSIM_BENCH_QUICK").is_ok() {
        return;
    }
    let start = Instant::now();
    let tr = run_covariance(
        &model,
        &CovarianceRequest {
            run: full,
            s0: 200.0,
            stationary: false,
            modes: drillsim::covariance::Modes::All,
        },
    )
    .expect("transient covariance");
    let w = tr.windows[0];
    println!(
        "3. transient, 80 s: {:.1} s wall; window {}-{} s: σ bit speed {:.4} rad/s, bit axial {:.3e} m, y {:.3e} m, z {:.3e} m, WOB {:.3e} N, TOB {:.3e} N·m",
        start.elapsed().as_secs_f64(),
        w.t0,
        w.t1,
        w.std_bit_speed,
        w.std_bit_axial_m,
        w.std_bit_y_m,
        w.std_bit_z_m,
        w.std_wob_n,
        w.std_tob_nm
    );
}
