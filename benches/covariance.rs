//! Speed of the linear covariance (issue 11, docs/model.md §19) on the paper's S₀ = 200 case
//! (`examples/qiu-yang-2013/mc-s0-200.toml`: 80 s, Δt = 2e-4 s, 400,000 steps). Target: under
//! 5 s on two cores. Run with `cargo bench --bench covariance` (without
//! `CARGO_PROFILE_RELEASE_INCREMENTAL`).
//!
//! Reports, in order:
//! 1. `--stationary` on the full 80 s case (the deterministic run, then the final revolution:
//!    its monodromy, its noise covariance and the periodic Lyapunov equation);
//! 2. the transient recursion over the first 2 s (10,000 steps) and its cost per step, with the
//!    projected time of the full 80 s;
//! 3. the full 80 s transient (skip with `DRILLSIM_BENCH_QUICK=1`).

use drillsim::case::parse_case;
use drillsim::covariance::{CovarianceRequest, run_covariance};
use drillsim::model::Model;
use drillsim::output::Window;
use drillsim::simulation::RunRequest;
use std::time::Instant;

fn main() {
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
    let start = Instant::now();
    let tr = run_covariance(
        &model,
        &CovarianceRequest {
            run: short.clone(),
            s0: 200.0,
            stationary: false,
            modes: drillsim::covariance::Modes::All,
        },
    )
    .expect("transient covariance");
    let per_step = tr.covariance_time_s / short.n_steps() as f64;
    println!(
        "2. transient, 2 s: {:.2} s wall, {:.3} ms per step ({} states, {} nonlinear DOFs); projected 80 s: {:.0} s",
        start.elapsed().as_secs_f64(),
        1e3 * per_step,
        tr.states,
        tr.nonlinear_dofs,
        per_step * full.n_steps() as f64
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
