//! Stopping long library calls at once (for callers without checkpoints, e.g. the Python
//! package's Ctrl-C): the Monte Carlo engine's abort flag ([`EnsembleHooks::abort_flag`]) and
//! the map's stop flag ([`run_map_with_stop`]) end the work within a few time steps of being
//! raised, and, left down, change no number.

mod common;

use drillsim::case::{IntegratorKind, parse_case};
use drillsim::model::Model;
use drillsim::monte_carlo::{
    EnsembleHooks, EnsemblePlan, EnsembleStatus, McRequest, run_monte_carlo, run_monte_carlo_with,
};
use drillsim::output::Window;
use drillsim::simulation::{RunError, RunRequest};
use drillsim::stability_map::{MapError, MapRequest, run_map, run_map_with_stop};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

struct Abort(Arc<AtomicBool>);

impl EnsembleHooks for Abort {
    fn abort_flag(&self) -> Option<Arc<AtomicBool>> {
        Some(Arc::clone(&self.0))
    }
}

fn mc_request(samples: u64, duration: f64) -> (Model, McRequest) {
    let text = common::example_text("mc-s0-200.toml");
    let (c, _) = parse_case("mc-s0-200", &text).unwrap();
    let model = Model::new(&c).unwrap();
    let mut run = RunRequest::from_model(&model);
    run.duration = duration;
    run.windows = vec![Window {
        t0: duration / 2.0,
        t1: duration,
    }];
    let req = McRequest {
        run,
        samples,
        s0: c.noise.intensity,
        seed: 11,
        threads: 2,
        keep_paths: 0,
    };
    (model, req)
}

/// Raises `flag` after `after`; returns when it was raised.
fn raise_later(flag: Arc<AtomicBool>, after: Duration) -> std::thread::JoinHandle<Instant> {
    std::thread::spawn(move || {
        std::thread::sleep(after);
        flag.store(true, Ordering::Relaxed);
        Instant::now()
    })
}

#[test]
fn the_abort_flag_stops_a_long_ensemble_within_a_fraction_of_a_second() {
    // 2000 samples × 80 s: about half an hour of work on two threads; a block of 16 samples
    // (where `stop_requested` would stop) takes some 7 s.
    let (model, req) = mc_request(2000, 80.0);
    let flag = Arc::new(AtomicBool::new(false));
    let raiser = raise_later(Arc::clone(&flag), Duration::from_millis(300));
    let plan = EnsemblePlan {
        range: 0..req.samples,
        keep_blocks: false,
        resume: &[],
    };
    let res = run_monte_carlo_with(
        &model,
        &req,
        &plan,
        &mut Abort(Arc::clone(&flag)),
        &mut |_, _| {},
    )
    .expect("runs");
    let raised = raiser.join().unwrap();
    let took = raised.elapsed();
    assert!(
        took < Duration::from_millis(500),
        "stopped {took:?} after the flag"
    );
    match res.ensemble.status {
        EnsembleStatus::Interrupted { samples } => assert!(samples < 16, "{samples} merged"),
        other => panic!("expected an interrupted ensemble, got {other:?}"),
    }
    assert!(
        res.windows.is_empty(),
        "no window figures of an interrupted run"
    );
}

#[test]
fn an_abort_flag_left_down_changes_no_number() {
    let (model, req) = mc_request(20, 2.0);
    let plain = run_monte_carlo(&model, &req, &mut |_, _| {}).unwrap();
    let plan = EnsemblePlan {
        range: 0..req.samples,
        keep_blocks: false,
        resume: &[],
    };
    let flagged = run_monte_carlo_with(
        &model,
        &req,
        &plan,
        &mut Abort(Arc::new(AtomicBool::new(false))),
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(flagged.ensemble.status, EnsembleStatus::Ok);
    assert_eq!(flagged.windows, plain.windows);
    let (a, b) = (&flagged.ensemble.stats, &plain.ensemble.stats);
    for r in 0..a.rows() {
        for c in 0..a.channels() {
            assert_eq!(a.cell(r, c), b.cell(r, c));
        }
    }
}

fn map_request(duration: f64) -> MapRequest {
    MapRequest {
        speeds: vec![15.0, 30.0],
        hook_load_ratios: vec![0.5, 0.6],
        duration,
        window: Window {
            t0: duration / 2.0,
            t1: duration,
        },
        integrator: IntegratorKind::Central,
        dt: None,
        threads: 2,
        gains: None,
    }
}

#[test]
fn the_stop_flag_ends_a_map_at_once_and_left_down_changes_no_number() {
    let case = common::example_case("stick-slip-15.toml");
    // Four points of 20 000 s: minutes of work.
    let flag = Arc::new(AtomicBool::new(false));
    let raiser = raise_later(Arc::clone(&flag), Duration::from_millis(300));
    let res = run_map_with_stop(&case, &map_request(20_000.0), &|_, _| {}, &flag);
    let took = raiser.join().unwrap().elapsed();
    assert!(
        took < Duration::from_millis(500),
        "stopped {took:?} after the flag"
    );
    assert!(matches!(
        res,
        Err(MapError::Run {
            source: RunError::Interrupted { .. },
            ..
        })
    ));
    // The same points through `run_map` (no flag) and with the flag down.
    let req = map_request(10.0);
    let down = run_map_with_stop(&case, &req, &|_, _| {}, &AtomicBool::new(false)).unwrap();
    assert_eq!(down, run_map(&case, &req).unwrap());
}
