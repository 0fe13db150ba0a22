//! Batched integration (src/solvers/lanes.rs): `W` runs stepped side by side must give, lane by
//! lane and step by step, the bits of `W` separate runs of the single-run integrator, so an
//! ensemble's statistics cannot depend on how its samples are grouped (docs/model.md §14).
//!
//! The reference here is the single-run integrator itself run once per noise stream: the batched
//! code is a reimplementation of its arithmetic over lanes, and this checks the two agree exactly
//! on every DOF, rate, current and force at every step, including on lanes that diverge, on the
//! geometric stiffness and PI-control options and on a system that uses the trait's default
//! (per-lane) force evaluation.

mod common;

use common::example_case;
use drillsim::case::{GeometricStiffness, IntegratorKind};
use drillsim::forces::top_drive::TopDrive;
use drillsim::linalg::{CsrMatrix, TripletBuilder};
use drillsim::model::{ForceReport, Model};
use drillsim::monte_carlo::noise::WhiteNoise;
use drillsim::simulation::initial_velocity;
use drillsim::solvers::lanes::{LANES, LaneObserver};
use drillsim::solvers::{Divergence, Dynamics, FixedStep, NoiseSource, StepView, solve_static};
use std::ops::ControlFlow;

/// Everything a step shows, as bits.
fn fingerprint(v: &StepView<'_>) -> Vec<u64> {
    let mut out = vec![
        v.step,
        v.time.to_bits(),
        v.current.to_bits(),
        v.noise_torque.to_bits(),
    ];
    out.extend([v.forces.wob, v.forces.tob, v.forces.motor_torque].map(f64::to_bits));
    out.extend(v.q.iter().map(|x| x.to_bits()));
    out.extend(v.q_dot.iter().map(|x| x.to_bits()));
    out
}

/// Records every step of every lane.
struct Recorder {
    steps: Vec<Vec<Vec<u64>>>,
}

impl LaneObserver for Recorder {
    fn wants(&mut self, _step: u64) -> bool {
        true
    }
    fn observe(&mut self, lane: usize, view: &StepView<'_>) {
        self.steps[lane].push(fingerprint(view));
    }
}

/// White noise that turns NaN at a given step (to make one lane diverge).
#[derive(Clone)]
struct Poisoned {
    inner: WhiteNoise,
    at: Option<u64>,
    step: u64,
}

impl NoiseSource for Poisoned {
    fn next_torque(&mut self) -> f64 {
        let t = self.inner.next_torque();
        let poisoned = self.at == Some(self.step);
        self.step += 1;
        if poisoned { f64::NAN } else { t }
    }
}

/// Runs `LANES` noise streams once batched and once one by one, and asserts equal bits.
fn compare<S: Dynamics>(
    system: &S,
    kind: IntegratorKind,
    dt: f64,
    q0: &[f64],
    v0: &[f64],
    n_steps: u64,
    mut noise: impl FnMut(usize) -> Poisoned,
) -> Vec<Result<(), Divergence>> {
    let mut scheme = FixedStep::new(kind, system, dt).expect("scheme");
    let mut noises: [Poisoned; LANES] = std::array::from_fn(&mut noise);
    let mut rec = Recorder {
        steps: vec![Vec::new(); LANES],
    };
    let outcome = scheme.run_lanes(system, q0, v0, n_steps, &mut noises, &mut rec);
    assert!(!outcome.stopped);
    for (l, batched) in rec.steps.iter().enumerate() {
        let mut single = Vec::new();
        let mut one = noise(l);
        let result = scheme.run(system, q0, v0, n_steps, &mut one, &mut |v: &StepView<
            '_,
        >| {
            single.push(fingerprint(v));
            ControlFlow::Continue(())
        });
        assert_eq!(batched.len(), single.len(), "lane {l}: steps observed");
        for (k, (b, s)) in batched.iter().zip(&single).enumerate() {
            assert!(
                b == s,
                "lane {l}: step {k} differs between the batched and the single run"
            );
        }
        match (&outcome.lanes[l], result) {
            (Ok(()), Ok(end)) => assert_eq!(end.steps, n_steps),
            (Err(a), Err(b)) => assert_eq!(*a, b, "lane {l}: divergence"),
            (a, b) => panic!("lane {l}: batched {a:?}, single {b:?}"),
        }
    }
    outcome.lanes
}

fn drill_string(
    case_name: &str,
    edit: impl FnOnce(&mut drillsim::case::Case),
) -> (Model, Vec<f64>, Vec<f64>) {
    let mut case = example_case(case_name);
    edit(&mut case);
    let model = Model::new(&case).expect("model");
    let st = solve_static(&model, &model.schedule.initial()).expect("static state");
    let v0 = initial_velocity(&model);
    (model, st.q0, v0)
}

fn white(s0: f64, dt: f64, poison: Option<(usize, u64)>) -> impl FnMut(usize) -> Poisoned {
    move |l| Poisoned {
        inner: WhiteNoise::new(s0, dt, 7, l as u64),
        at: poison.and_then(|(lane, step)| (lane == l).then_some(step)),
        step: 0,
    }
}

#[test]
fn paper_scheme_lanes_are_bit_identical_to_single_runs() {
    let (model, q0, v0) = drill_string("mc-s0-200.toml", |_| {});
    let dt = 2e-4;
    // 3000 steps from the static state: the bit is rocking, the stabilizers rub the wall.
    let lanes = compare(
        &model,
        IntegratorKind::Paper,
        dt,
        &q0,
        &v0,
        3000,
        white(200.0, dt, None),
    );
    assert!(lanes.iter().all(Result::is_ok));
}

#[test]
fn a_diverging_lane_stops_alone_and_reports_what_the_single_run_reports() {
    let (model, q0, v0) = drill_string("mc-s0-200.toml", |_| {});
    let dt = 2e-4;
    let lanes = compare(
        &model,
        IntegratorKind::Paper,
        dt,
        &q0,
        &v0,
        400,
        white(200.0, dt, Some((3, 120))),
    );
    for (l, r) in lanes.iter().enumerate() {
        assert_eq!(r.is_err(), l == 3, "lane {l}: {r:?}");
    }
}

#[test]
fn options_geometric_stiffness_and_pi_control_stay_bit_identical() {
    for geometric in [GeometricStiffness::Static, GeometricStiffness::Dynamic] {
        let (model, q0, v0) = drill_string("mc-s0-200.toml", |c| {
            c.model.geometric_stiffness = geometric;
        });
        compare(
            &model,
            IntegratorKind::Paper,
            2e-4,
            &q0,
            &v0,
            800,
            white(2000.0, 2e-4, None),
        );
    }
    let mut case = drillsim::case::parse_case(
        "well",
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/examples/field/well-3000m-tuned.toml"
        ))
        .unwrap(),
    )
    .unwrap()
    .0;
    case.model.geometric_stiffness = GeometricStiffness::Off;
    let model = Model::new(&case).expect("model");
    let st = solve_static(&model, &model.schedule.initial()).expect("static");
    let v0 = initial_velocity(&model);
    let dt = drillsim::solvers::paper_limits(&model)
        .expect("limits")
        .dt_max()
        * 0.5;
    compare(
        &model,
        IntegratorKind::Paper,
        dt,
        &st.q0,
        &v0,
        800,
        white(500.0, dt, None),
    );
}

/// A damped two-mass chain with a motor on mass 1 and a cubic spring: it has no lane-wise force
/// laws of its own, so the batched scheme uses `Dynamics::forces_lanes`' per-lane default.
struct Chain {
    m: CsrMatrix,
    k: CsrMatrix,
    c: CsrMatrix,
}

impl Chain {
    fn new() -> Self {
        let build = |entries: &[(usize, usize, f64)]| {
            let mut t = TripletBuilder::new(2);
            for &(i, j, v) in entries {
                t.add(i, j, v);
            }
            t.build()
        };
        Self {
            m: build(&[(0, 0, 2.0), (1, 1, 1.0)]),
            k: build(&[(0, 0, 300.0), (0, 1, -100.0), (1, 0, -100.0), (1, 1, 100.0)]),
            c: build(&[(0, 0, 0.3), (1, 1, 0.1)]),
        }
    }
}

impl Dynamics for Chain {
    fn mass(&self) -> &CsrMatrix {
        &self.m
    }
    fn stiffness(&self) -> &CsrMatrix {
        &self.k
    }
    fn damping(&self) -> &CsrMatrix {
        &self.c
    }
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        None
    }
    fn set_point_at_step(&self, _step: u64, _dt: f64) -> usize {
        0
    }
    fn command_voltage(&self, _index: usize) -> f64 {
        0.0
    }
    fn forces(
        &self,
        _index: usize,
        q: &[f64],
        q_dot: &[f64],
        _current: f64,
        noise_torque: f64,
        f: &mut [f64],
    ) -> ForceReport {
        f[0] = -50.0 * q[0] * q[0] * q[0];
        f[1] = noise_torque - 0.05 * q_dot[1].abs() * q_dot[1];
        ForceReport {
            wob: q[1],
            tob: 0.0,
            motor_torque: 0.0,
        }
    }
    fn describe_dof(&self, dof: usize) -> String {
        format!("mass {}", dof + 1)
    }
}

#[test]
fn the_default_per_lane_forces_of_any_system_are_bit_identical() {
    let chain = Chain::new();
    for kind in [IntegratorKind::Paper, IntegratorKind::Central] {
        compare(
            &chain,
            kind,
            1e-3,
            &[0.1, -0.2],
            &[0.0, 1.0],
            5000,
            white(0.5, 1e-3, None),
        );
    }
}

#[test]
fn central_scheme_lanes_are_bit_identical_to_single_runs() {
    let (model, q0, v0) = drill_string("mc-s0-200.toml", |_| {});
    let dt = 7.69e-4;
    let lanes = compare(
        &model,
        IntegratorKind::Central,
        dt,
        &q0,
        &v0,
        1500,
        white(200.0, dt, Some((5, 300))),
    );
    for (l, r) in lanes.iter().enumerate() {
        assert_eq!(r.is_err(), l == 5, "lane {l}: {r:?}");
    }
}
