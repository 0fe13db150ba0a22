//! docs/verification.md, "The paper's published results" (deterministic part) on the four example cases
//! of `examples/qiu-yang-2013/` (docs/model.md §15). Each run is the full 80 s of the paper with its
//! Δt = 2e-4 s (about a second each in a release build).

mod common;

use drillsim::model::Model;
use drillsim::output::{TimeSeries, Window, WindowMetrics};
use drillsim::simulation::{RunRequest, RunResult, RunStatus, simulate};

fn run(name: &str, windows: &[(f64, f64)]) -> (Model, RunResult) {
    let model = common::example_model(name);
    let mut req = RunRequest::from_model(&model);
    req.windows = windows.iter().map(|&(t0, t1)| Window { t0, t1 }).collect();
    let result = simulate(&model, &req).expect("run starts");
    assert_eq!(result.status, RunStatus::Ok, "{name} diverged");
    assert_eq!(result.steps, 400_000);
    (model, result)
}

/// Torsional stick-slip mode estimate of docs/verification.md:
/// `ω ≈ √(G J_pipe / (L_pipe (ρ J_collar L_collar + ρ J_pipe L_pipe / 3)))`.
fn stick_slip_mode_estimate(model: &Model) -> f64 {
    let case = &model.case;
    let (pipe, collar) = (&case.sections[0], &case.sections[1]);
    let steel = &case.materials[&pipe.material];
    let j = |d: f64, di: f64| std::f64::consts::PI / 32.0 * (d.powi(4) - di.powi(4));
    let jp = j(pipe.outer_diameter_m, pipe.inner_diameter_m);
    let jc = j(collar.outer_diameter_m, collar.inner_diameter_m);
    let rho = steel.density_kg_m3;
    (steel.shear_modulus_pa * jp
        / (pipe.length_m * (rho * jc * collar.length_m + rho * jp * pipe.length_m / 3.0)))
        .sqrt()
}

fn window(r: &RunResult, t0: f64) -> &WindowMetrics {
    r.windows
        .iter()
        .find(|w| w.t0 == t0)
        .expect("window exists")
}

#[test]
fn stick_slip_at_15_rad_s_fig_3() {
    let (model, r) = run("stick-slip-15.toml", &[(40.0, 80.0)]);
    let w = window(&r, 40.0);
    let omega_d = 15.0;
    // The bit nearly stops and swings up to about twice the table speed (≈ 30 rad/s).
    assert!(w.stick_slip, "stick-slip expected: {w:?}");
    assert!(
        w.bit_speed.min < 0.1 * omega_d,
        "min bit speed {}",
        w.bit_speed.min
    );
    assert!(
        (25.0..35.0).contains(&w.bit_speed.max),
        "max bit speed {}",
        w.bit_speed.max
    );
    assert!(w.ssi.unwrap() > 0.8, "SSI {}", w.ssi.unwrap());
    // A period of a few seconds, near the stick-slip mode's natural period.
    let period = w.period_s.expect("periodic");
    let natural = 2.0 * std::f64::consts::PI / stick_slip_mode_estimate(&model);
    assert!((2.0..6.0).contains(&period), "period {period}");
    assert!(
        (period / natural - 1.0).abs() < 0.25,
        "period {period} vs natural {natural}"
    );
    // WOB fluctuates around the static 4e5 N; the bit stays on the rock.
    let wob_static = model.schedule.initial().static_wob;
    assert!(
        (w.wob.mean / wob_static - 1.0).abs() < 0.02,
        "mean WOB {}",
        w.wob.mean
    );
    assert_eq!(w.bit_bounce_fraction, 0.0);
}

#[test]
fn steady_drilling_at_30_rad_s_has_no_stick_slip() {
    let (model, r) = run("steady-30.toml", &[(60.0, 80.0)]);
    let w = window(&r, 60.0);
    assert!(!w.stick_slip, "{w:?}");
    assert!(w.ssi.unwrap() < 0.1, "SSI {}", w.ssi.unwrap());
    assert!((w.bit_speed.mean / 30.0 - 1.0).abs() < 0.02);
    assert!(
        w.wob.min > 0.0 && w.bit_bounce_fraction == 0.0,
        "WOB must never be zero"
    );
    assert!((w.wob.mean / model.schedule.initial().static_wob - 1.0).abs() < 0.02);
    // Outside stick-slip the period is about once per revolution (2π/30 s).
    let p = w.period_s.expect("crossings");
    assert!(
        (p / (2.0 * std::f64::consts::PI / 30.0) - 1.0).abs() < 0.2,
        "period {p}"
    );
}

#[test]
fn raising_the_table_speed_cures_stick_slip_fig_4() {
    let (model, r) = run("speed-up-30.toml", &[(20.0, 40.0), (60.0, 80.0)]);
    let (before, after) = (window(&r, 20.0), window(&r, 60.0));
    assert!(
        before.stick_slip && !after.stick_slip,
        "before {before:?}\nafter {after:?}"
    );
    assert!(after.ssi.unwrap() < 0.25 * before.ssi.unwrap());
    // WOB stays around 4e5 N and never reaches zero.
    let wob_static = model.schedule.initial().static_wob;
    assert!(after.wob.min > 0.0 && after.bit_bounce_fraction == 0.0);
    assert!((after.wob.mean / wob_static - 1.0).abs() < 0.02);
    // The fluctuations decay after the switch: the last 10 s are calmer than the 10 s after it.
    let bit = bit_speed(&r.series);
    let (early, late) = (spread(&bit, 40.0, 50.0), spread(&bit, 70.0, 80.0));
    assert!(late < early, "late spread {late} vs early {early}");
}

#[test]
fn more_hook_load_alleviates_stick_slip_and_halves_the_wob_fig_6() {
    let (model, r) = run("hook-load-0.8.toml", &[(20.0, 40.0), (60.0, 80.0)]);
    let (before, after) = (window(&r, 20.0), window(&r, 60.0));
    assert!(before.stick_slip, "{before:?}");
    assert!(
        after.ssi.unwrap() < 0.85 * before.ssi.unwrap(),
        "SSI {} → {}",
        before.ssi.unwrap(),
        after.ssi.unwrap()
    );
    assert!(after.bit_speed.min > before.bit_speed.min);
    // The paper's Fig. 6: the hook load ratio goes from 0.6 to 0.8 at 40 s, so the bit carries
    // (1 − 0.8)/(1 − 0.6) = 0.5 of its earlier share of the weight.
    let pts = model.schedule.points();
    assert_eq!(pts.len(), 2, "one change of hook load");
    let expected = (1.0 - 0.8) / (1.0 - 0.6);
    let ratio = after.wob.mean / before.wob.mean;
    assert!(
        (ratio / expected - 1.0).abs() < 0.03,
        "WOB ratio {ratio} vs {expected}"
    );
}

#[test]
fn torsional_stress_jumps_at_the_pipe_collar_joint_by_the_section_ratio_fig_5() {
    let (model, r) = run("stick-slip-15.toml", &[(60.0, 80.0)]);
    let pipe_elements = model.case.sections[0].elements;
    let last_pipe = format!("stress_e{}_pa", pipe_elements);
    let first_collar = format!("stress_e{}_pa", pipe_elements + 1);
    let s = &r.series;
    let mean = |name: &str| {
        let col = s.column(name).unwrap();
        let t = s.column("time_s").unwrap();
        let v: Vec<f64> = col
            .iter()
            .zip(&t)
            .filter(|(_, t)| **t >= 60.0)
            .map(|(v, _)| *v)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (a, b) = (mean(&last_pipe), mean(&first_collar));
    // Torque T is continuous at the joint and τ = T r_o / J, so τ_pipe / τ_collar is the ratio of J/r_o.
    let props = |k: usize| model.mesh.elements[k].props;
    let (p, c) = (props(pipe_elements - 1), props(pipe_elements));
    let expected = (c.j / c.outer_radius) / (p.j / p.outer_radius);
    // τₑ = G r_o (θu,2 − θu,1)/l with node 2 below: negative while the bit lags the driven top.
    assert!(a < 0.0 && b < 0.0, "the bit lags the top: {a}, {b}");
    assert!(
        (a / b / expected - 1.0).abs() < 0.02,
        "stress ratio {} vs {expected}",
        a / b
    );
}

#[test]
fn lateral_bit_excursion_is_of_order_a_millimetre_figs_7_8() {
    for name in ["stick-slip-15.toml", "steady-30.toml"] {
        let (model, r) = run(name, &[(40.0, 80.0)]);
        let w = window(&r, 40.0);
        assert!(
            (3e-4..3e-3).contains(&w.max_lateral_m),
            "{name}: {}",
            w.max_lateral_m
        );
        // Inside the clearance: no wall contact at the bit in the paper case.
        assert!(w.max_lateral_m < model.case.borehole.clearance_m);
    }
}

fn bit_speed(s: &TimeSeries) -> Vec<(f64, f64)> {
    let t = s.column("time_s").unwrap();
    let v = s.column("bit_speed_rad_s").unwrap();
    t.into_iter().zip(v).collect()
}

fn spread(x: &[(f64, f64)], t0: f64, t1: f64) -> f64 {
    let v: Vec<f64> = x
        .iter()
        .filter(|(t, _)| *t >= t0 && *t <= t1)
        .map(|p| p.1)
        .collect();
    v.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - v.iter().cloned().fold(f64::INFINITY, f64::min)
}
