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

/// Records every `every`-th step of every lane.
struct Recorder {
    steps: Vec<Vec<Vec<u64>>>,
    every: u64,
}

impl LaneObserver for Recorder {
    fn wants(&mut self, step: u64) -> bool {
        step.is_multiple_of(self.every)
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

/// Runs `LANES` noise streams batched and one by one, and asserts equal bits: once observing
/// every step and once every 7th (what a step computes only for an observer must not feed back).
fn compare<S: Dynamics>(
    system: &S,
    kind: IntegratorKind,
    dt: f64,
    q0: &[f64],
    v0: &[f64],
    n_steps: u64,
    mut noise: impl FnMut(usize) -> Poisoned,
) -> Vec<Result<(), Divergence>> {
    let every_step = compare_every(system, kind, dt, q0, v0, n_steps, &mut noise, 1);
    let some_steps = compare_every(system, kind, dt, q0, v0, n_steps, &mut noise, 7);
    assert_eq!(every_step, some_steps);
    every_step
}

#[allow(clippy::too_many_arguments)]
fn compare_every<S: Dynamics>(
    system: &S,
    kind: IntegratorKind,
    dt: f64,
    q0: &[f64],
    v0: &[f64],
    n_steps: u64,
    noise: &mut impl FnMut(usize) -> Poisoned,
    every: u64,
) -> Vec<Result<(), Divergence>> {
    let mut scheme = FixedStep::new(kind, system, dt).expect("scheme");
    let mut noises: [Poisoned; LANES] = std::array::from_fn(&mut *noise);
    let mut rec = Recorder {
        steps: vec![Vec::new(); LANES],
        every,
    };
    let outcome = scheme.run_lanes(system, q0, v0, n_steps, &mut noises, &mut rec);
    assert!(!outcome.stopped);
    for (l, batched) in rec.steps.iter().enumerate() {
        let mut single = Vec::new();
        let mut one = noise(l);
        let result = scheme.run(system, q0, v0, n_steps, &mut one, &mut |v: &StepView<
            '_,
        >| {
            if v.step.is_multiple_of(every) {
                single.push(fingerprint(v));
            }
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
    let st = solve_static(&model, model.schedule.initial()).expect("static state");
    let v0 = initial_velocity(&model);
    (model, st.q0, v0)
}

/// The PI-controlled field well of examples/field/well-3000m-tuned.toml.
fn tuned_well() -> drillsim::case::Case {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/field/well-3000m-tuned.toml"
    );
    drillsim::case::parse_case("well", &std::fs::read_to_string(path).unwrap())
        .unwrap()
        .0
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
        // Every lane must run its 800 steps: a lane that diverged early would be compared
        // only up to its divergence.
        let lanes = compare(
            &model,
            IntegratorKind::Paper,
            2e-4,
            &q0,
            &v0,
            800,
            white(2000.0, 2e-4, None),
        );
        assert!(lanes.iter().all(Result::is_ok), "{geometric:?}: {lanes:?}");
    }
    let mut case = tuned_well();
    case.model.geometric_stiffness = GeometricStiffness::Off;
    let model = Model::new(&case).expect("model");
    let st = solve_static(&model, model.schedule.initial()).expect("static");
    let v0 = initial_velocity(&model);
    let dt = drillsim::solvers::paper_limits(&model)
        .expect("limits")
        .dt_max()
        * 0.5;
    let lanes = compare(
        &model,
        IntegratorKind::Paper,
        dt,
        &st.q0,
        &v0,
        800,
        white(500.0, dt, None),
    );
    assert!(lanes.iter().all(Result::is_ok), "PI well: {lanes:?}");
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
        let lanes = compare(
            &chain,
            kind,
            1e-3,
            &[0.1, -0.2],
            &[0.0, 1.0],
            5000,
            white(0.5, 1e-3, None),
        );
        assert!(lanes.iter().all(Result::is_ok), "{kind:?}: {lanes:?}");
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

#[test]
fn the_explicit_forces_read_only_the_rates_they_declare() {
    // `central` extrapolates only the rates of `explicit_rate_dofs`; any other rate must leave
    // every explicit force unchanged, bit for bit, in every state (here: states that put the
    // lateral nodes at the wall too).
    for name in ["mc-s0-200.toml", "hook-load-0.8.toml", "stick-slip-15.toml"] {
        let (model, q0, v0) = drill_string(name, |_| {});
        let read = Dynamics::explicit_rate_dofs(&model).expect("the model declares its rates");
        let n = q0.len();
        assert!(read.len() < n, "{name}: {} of {n} rates", read.len());
        for trial in 0..20u64 {
            let wiggle =
                |i: usize, k: u64| ((i as f64 + 1.0) * 0.618 * (k + trial + 1) as f64).sin();
            let q: Vec<f64> = (0..n).map(|i| q0[i] + 0.05 * wiggle(i, 1)).collect();
            let v: Vec<f64> = (0..n).map(|i| v0[i] + 3.0 * wiggle(i, 2)).collect();
            let mut other = v.clone();
            for (i, x) in other.iter_mut().enumerate() {
                if !read.contains(&i) {
                    *x = 1e3 * wiggle(i, 3);
                }
            }
            let (mut f, mut g) = (vec![0.0; n], vec![0.0; n]);
            model.explicit_forces(0, &q, &v, 1.5, &mut f);
            model.explicit_forces(0, &q, &other, 1.5, &mut g);
            let bits = |x: &[f64]| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&f), bits(&g), "{name}: trial {trial}");
            // And the declared rates do matter (the test can fail).
            let mut declared = v.clone();
            for &i in &read {
                declared[i] += 2.0;
            }
            model.explicit_forces(0, &q, &declared, 1.5, &mut g);
            assert_ne!(bits(&f), bits(&g), "{name}: trial {trial}");
        }
    }
}

/// Single runs in the lane-interleaved storage (linalg::interleaved, docs/model.md §2) against
/// the banded storage they replace: every step's bits, with noise, with geometric stiffness, with
/// PI speed control (the tuned field well), and on runs that diverge.
#[test]
fn single_runs_give_the_same_bits_in_the_interleaved_and_the_banded_storage() {
    let mut systems = vec![
        (
            "the paper case",
            drill_string("mc-s0-200.toml", |_| {}),
            2e-4,
        ),
        (
            "geometric stiffness dynamic",
            drill_string("mc-s0-200.toml", |c| {
                c.model.geometric_stiffness = GeometricStiffness::Dynamic;
            }),
            2e-4,
        ),
    ];
    let case = tuned_well();
    assert_eq!(
        case.top_drive.control,
        drillsim::case::TopDriveControl::PiSpeed
    );
    let model = Model::new(&case).expect("model");
    let st = solve_static(&model, model.schedule.initial()).expect("static");
    let v0 = initial_velocity(&model);
    let dt = drillsim::solvers::paper_limits(&model)
        .expect("limits")
        .dt_max()
        * 0.5;
    systems.push(("PI speed control", (model, st.q0, v0), dt));
    for (what, (model, q0, v0), dt) in &systems {
        for kind in [IntegratorKind::Paper, IntegratorKind::Central] {
            for poison in [None, Some((0, 1500))] {
                let run = |banded: bool| {
                    let mut scheme = FixedStep::new(kind, model, *dt).expect("scheme");
                    assert!(scheme.uses_interleaved_storage(), "{what}: interleaved");
                    if banded {
                        scheme.keep_banded_storage();
                        assert!(!scheme.uses_interleaved_storage());
                    }
                    let mut noise = white(200.0, *dt, poison)(0);
                    let mut steps = Vec::new();
                    let mut record = |v: &StepView<'_>| {
                        steps.push(fingerprint(v));
                        ControlFlow::Continue(())
                    };
                    let end = scheme.run(model, q0, v0, 3000, &mut noise, &mut record);
                    (steps, end)
                };
                let (lanes, end_lanes) = run(false);
                let (banded, end_banded) = run(true);
                let case = format!("{what}, {kind:?}, poison {poison:?}");
                assert_eq!(lanes.len(), banded.len(), "{case}: steps");
                for (k, (a, b)) in lanes.iter().zip(&banded).enumerate() {
                    assert!(a == b, "{case}: step {k} differs");
                }
                assert_eq!(end_lanes, end_banded, "{case}: end");
                assert_eq!(end_lanes.is_err(), poison.is_some(), "{case}");
            }
        }
    }
}

/// The fixed-step single runs evaluate the drill string's forces through its force laws over
/// lanes (one lane, read from the storage), so those laws must give the natural-order laws'
/// bits: `forces_lanes` against `forces`, `explicit_forces_lanes` against `explicit_forces`
/// and `implicit_law_lane` against `implicit_law`, lane by lane, in states that put lateral
/// nodes at the wall and the bit on and off the rock, with the rows stored in a scrambled order.
#[test]
fn the_drill_strings_force_laws_over_lanes_give_its_natural_laws_bits() {
    use drillsim::model::Lanes;
    let mut systems = vec![
        drill_string("mc-s0-200.toml", |_| {}),
        drill_string("hook-load-0.8.toml", |_| {}),
        drill_string("stick-slip-15.toml", |_| {}),
        drill_string("mc-s0-200.toml", |c| {
            c.model.geometric_stiffness = GeometricStiffness::Dynamic;
        }),
    ];
    let model = Model::new(&tuned_well()).expect("model");
    let st = solve_static(&model, model.schedule.initial()).expect("static");
    let v0 = initial_velocity(&model);
    systems.push((model, st.q0, v0));
    let bits = |x: &[f64]| x.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
    let report_bits = |r: &ForceReport| [r.wob, r.tob, r.motor_torque].map(f64::to_bits);
    let mut contacts = 0;
    for (k, (model, q0, v0)) in systems.iter().enumerate() {
        let n = q0.len();
        // Row of DOF d: a fixed scramble (n + 3 rows, the last three unused).
        let map: Vec<usize> = (0..n).map(|d| (d * 37 + 11) % n).collect();
        assert!(map.iter().collect::<std::collections::HashSet<_>>().len() == n);
        let op = Dynamics::set_point_at_step(model, 0, 1e-3);
        for trial in 0..6u64 {
            let wiggle = |i: usize, l: usize, s: u64| {
                ((i as f64 + 1.0) * 0.618 * (s + trial + l as u64 + 1) as f64).sin()
            };
            // Lane l: displacements up to 10 cm off the static state (beyond the wall's
            // clearance), rates up to 5 rad/s or m/s.
            let states: Vec<(Vec<f64>, Vec<f64>)> = (0..LANES)
                .map(|l| {
                    let q = (0..n).map(|i| q0[i] + 0.1 * wiggle(i, l, 1)).collect();
                    let v = (0..n).map(|i| v0[i] + 5.0 * wiggle(i, l, 2)).collect();
                    (q, v)
                })
                .collect();
            let mut rows_q = vec![[0.0; LANES]; n + 3];
            let mut rows_v = vec![[0.0; LANES]; n + 3];
            for (l, (q, v)) in states.iter().enumerate() {
                for d in 0..n {
                    rows_q[map[d]][l] = q[d];
                    rows_v[map[d]][l] = v[d];
                }
            }
            let lanes = |rows| Lanes { map: &map, rows };
            let current: [f64; LANES] = std::array::from_fn(|l| 100.0 + 10.0 * l as f64);
            let noise: [f64; LANES] = std::array::from_fn(|l| 50.0 * wiggle(0, l, 3));
            let mut scratch = vec![0.0; 3 * n];
            let mut f = vec![[0.0; LANES]; n + 3];
            let mut reports = [ForceReport::default(); LANES];
            Dynamics::forces_lanes(
                model,
                op,
                lanes(&rows_q[..]),
                lanes(&rows_v[..]),
                &current,
                &noise,
                &mut f,
                false,
                &mut reports,
                &mut scratch,
            );
            let mut g = vec![[0.0; LANES]; n + 3];
            model.explicit_forces_lanes(
                op,
                lanes(&rows_q[..]),
                lanes(&rows_v[..]),
                &noise,
                &mut g,
                false,
                &mut scratch,
            );
            // The same with the weights copied in first (`weighted`, as the step loops do).
            let weights = model.weight_rows::<LANES>(&map, n + 3).expect("weights");
            let (mut fw, mut gw) = (weights.clone(), weights);
            let mut reports_w = [ForceReport::default(); LANES];
            Dynamics::forces_lanes(
                model,
                op,
                lanes(&rows_q[..]),
                lanes(&rows_v[..]),
                &current,
                &noise,
                &mut fw,
                true,
                &mut reports_w,
                &mut scratch,
            );
            model.explicit_forces_lanes(
                op,
                lanes(&rows_q[..]),
                lanes(&rows_v[..]),
                &noise,
                &mut gw,
                true,
                &mut scratch,
            );
            let rows_bits = |x: &[[f64; LANES]]| bits(x.as_flattened());
            assert_eq!(rows_bits(&fw), rows_bits(&f), "system {k}: weighted forces");
            assert_eq!(
                rows_bits(&gw),
                rows_bits(&g),
                "system {k}: weighted explicit forces"
            );
            for l in 0..LANES {
                assert_eq!(report_bits(&reports_w[l]), report_bits(&reports[l]));
            }
            for (l, (q, v)) in states.iter().enumerate() {
                let case = format!("system {k}, trial {trial}, lane {l}");
                let mut f_nat = vec![0.0; n];
                let r = Dynamics::forces(model, op, q, v, current[l], noise[l], &mut f_nat);
                let lane: Vec<f64> = (0..n).map(|d| f[map[d]][l]).collect();
                assert_eq!(bits(&lane), bits(&f_nat), "{case}: forces");
                assert_eq!(report_bits(&reports[l]), report_bits(&r), "{case}: report");
                // One lane (`W = 1`, what the single runs call), weighted and not.
                let one = |x: &[f64]| {
                    let mut rows = vec![[0.0; 1]; n + 3];
                    for d in 0..n {
                        rows[map[d]] = [x[d]];
                    }
                    rows
                };
                let (q1, v1) = (one(q), one(v));
                for weighted in [false, true] {
                    let mut f1 = if weighted {
                        model.weight_rows::<1>(&map, n + 3).expect("weights")
                    } else {
                        vec![[0.0; 1]; n + 3]
                    };
                    let mut r1 = [ForceReport::default(); 1];
                    Dynamics::forces_lanes(
                        model,
                        op,
                        Lanes {
                            map: &map,
                            rows: &q1,
                        },
                        Lanes {
                            map: &map,
                            rows: &v1,
                        },
                        &[current[l]],
                        &[noise[l]],
                        &mut f1,
                        weighted,
                        &mut r1,
                        &mut scratch,
                    );
                    let lane1: Vec<f64> = (0..n).map(|d| f1[map[d]][0]).collect();
                    assert_eq!(
                        bits(&lane1),
                        bits(&f_nat),
                        "{case}: one lane, weighted {weighted}"
                    );
                    assert_eq!(
                        report_bits(&r1[0]),
                        report_bits(&r),
                        "{case}: one lane's report"
                    );
                }
                model.explicit_forces(op, q, v, noise[l], &mut f_nat);
                let lane: Vec<f64> = (0..n).map(|d| g[map[d]][l]).collect();
                assert_eq!(bits(&lane), bits(&f_nat), "{case}: explicit forces");
                // The implicit law at a few rates of the bit.
                let mut law = model.implicit_law(op, q);
                let mut law_lane = model.implicit_law_lane(op, lanes(&rows_q[..]), l, &mut scratch);
                for rates in [
                    [v[model.dofs.bit_u], v[model.dofs.bit_theta]],
                    [0.3, -2.0],
                    [-0.1, 25.0],
                ] {
                    let (mut fa, mut da) = (vec![0.0; 2], vec![0.0; 4]);
                    let (mut fb, mut db) = (vec![0.0; 2], vec![0.0; 4]);
                    let ra = law(&rates, &mut fa, &mut da);
                    let rb = law_lane(&rates, &mut fb, &mut db);
                    assert_eq!(bits(&fa), bits(&fb), "{case}: implicit forces");
                    assert_eq!(bits(&da), bits(&db), "{case}: their derivatives");
                    assert_eq!(
                        report_bits(&ra),
                        report_bits(&rb),
                        "{case}: implicit report"
                    );
                }
                // The states reach the wall (the contact laws are exercised).
                contacts += model
                    .lateral_nodes
                    .iter()
                    .filter(|nd| q[nd.v].hypot(q[nd.w]) > nd.clearance)
                    .count();
            }
        }
    }
    assert!(contacts > 0, "no state reached the wall");
}

/// The drill string's explicit forces over lanes of their own systems
/// (`Dynamics::explicit_forces_lanes_each`, a stability map's batches): each lane the natural law
/// of its own system at its own set point, bit for bit — systems that differ in hook load and
/// static WOB (one law over the lanes; the static geometric stiffness, whose axial force is
/// `hanging − static WOB`, makes the static WOB matter), and systems whose laws differ (wall
/// friction: each lane its own law).
#[test]
fn explicit_forces_over_lanes_of_their_own_systems_are_each_systems_own() {
    use drillsim::model::Lanes;
    for (edit_last, same_laws) in [(false, true), (true, false)] {
        let systems: Vec<(Model, Vec<f64>, Vec<f64>)> = (0..LANES)
            .map(|l| {
                drill_string("mc-s0-200.toml", |c| {
                    // Static: the axial force of the geometric stiffness is the set point's
                    // (`hanging − static WOB`), so each lane's static WOB enters its forces.
                    c.model.geometric_stiffness = GeometricStiffness::Static;
                    c.operation.hook_load_ratio = 0.5 + 0.05 * l as f64;
                    if edit_last && l == LANES - 1 {
                        c.borehole.friction_coefficient *= 2.0;
                    }
                })
            })
            .collect();
        let refs: [&Model; LANES] = std::array::from_fn(|l| &systems[l].0);
        let same = refs.iter().all(|m| refs[0].same_explicit_laws(m));
        assert_eq!(same, same_laws);
        let hooks: Vec<u64> = refs
            .iter()
            .map(|m| m.schedule.point(0).hook_load.to_bits())
            .collect();
        assert!(hooks.windows(2).all(|w| w[0] != w[1]), "hook loads differ");
        let n = systems[0].1.len();
        let map: Vec<usize> = (0..n).map(|d| (d * 37 + 11) % n).collect();
        let wiggle = |i: usize, l: usize, s: u64| {
            ((i as f64 + 1.0) * 0.618 * (s + l as u64 + 1) as f64).sin()
        };
        let mut rows_q = vec![[0.0; LANES]; n];
        let mut rows_v = vec![[0.0; LANES]; n];
        for (l, (_, q0, v0)) in systems.iter().enumerate() {
            for d in 0..n {
                rows_q[map[d]][l] = q0[d] + 0.1 * wiggle(d, l, 1);
                rows_v[map[d]][l] = v0[d] + 5.0 * wiggle(d, l, 2);
            }
        }
        let noise: [f64; LANES] = std::array::from_fn(|l| 30.0 * wiggle(0, l, 3));
        let index = [0usize; LANES];
        let mut f = vec![[0.0; LANES]; n];
        let mut scratch = vec![0.0; 3 * n];
        Model::explicit_forces_lanes_each(
            &refs,
            &index,
            Lanes {
                map: &map,
                rows: &rows_q,
            },
            Lanes {
                map: &map,
                rows: &rows_v,
            },
            &noise,
            &mut f,
            &mut scratch,
        );
        for l in 0..LANES {
            let q: Vec<f64> = (0..n).map(|d| rows_q[map[d]][l]).collect();
            let v: Vec<f64> = (0..n).map(|d| rows_v[map[d]][l]).collect();
            let mut want = vec![0.0; n];
            refs[l].explicit_forces(0, &q, &v, noise[l], &mut want);
            for d in 0..n {
                assert_eq!(
                    f[map[d]][l].to_bits(),
                    want[d].to_bits(),
                    "same laws {same_laws}, lane {l}, DOF {d}"
                );
            }
        }
    }
}

/// An observer that reads a few DOFs between its full steps ([`drillsim::solvers::ReadsBetween`])
/// is shown those DOFs' values at every step and everything at its full steps, as a run that
/// shows everything every step; the run itself does not change.
#[test]
fn an_observer_reading_a_few_dofs_sees_them_as_a_full_view_does() {
    use drillsim::solvers::ReadsBetween;
    let (model, q0, v0) = drill_string("mc-s0-200.toml", |_| {});
    let dofs = vec![model.dofs.bit_theta, model.dofs.bit_u, 7, 40];
    for (kind, dt, banded) in [
        (IntegratorKind::Paper, 2e-4, false),
        (IntegratorKind::Central, 7.69e-4, false),
        (IntegratorKind::Paper, 2e-4, true),
        (IntegratorKind::Central, 7.69e-4, true),
    ] {
        let mut scheme = FixedStep::new(kind, &model, dt).expect("scheme");
        if banded {
            scheme.keep_banded_storage();
        }
        let mut full = Vec::new();
        let mut noise = white(200.0, dt, None)(0);
        let end_full = scheme.run(&model, &q0, &v0, 2000, &mut noise, &mut |v: &StepView<
            '_,
        >| {
            full.push(fingerprint(v));
            ControlFlow::Continue(())
        });
        let mut partial = Vec::new();
        let mut noise = white(200.0, dt, None)(0);
        let mut observer = ReadsBetween {
            observe: |v: &StepView<'_>| {
                let mut seen = vec![v.step, v.current.to_bits(), v.forces.wob.to_bits()];
                if v.step.is_multiple_of(9) {
                    seen.extend(v.q.iter().chain(v.q_dot).map(|x| x.to_bits()));
                } else {
                    seen.extend(
                        dofs.iter()
                            .flat_map(|&d| [v.q[d], v.q_dot[d]])
                            .map(f64::to_bits),
                    );
                }
                partial.push(seen);
                ControlFlow::Continue(())
            },
            dofs: dofs.clone(),
            every: 9,
        };
        let end_partial = scheme.run(&model, &q0, &v0, 2000, &mut noise, &mut observer);
        assert_eq!(end_full, end_partial, "{kind:?}");
        assert_eq!(full.len(), partial.len());
        let n = q0.len();
        for (k, (a, b)) in full.iter().zip(&partial).enumerate() {
            let (q, v) = (&a[7..7 + n], &a[7 + n..]);
            let mut expected = vec![a[0], a[2], a[4]];
            if k % 9 == 0 {
                expected.extend(q.iter().chain(v));
            } else {
                expected.extend(dofs.iter().flat_map(|&d| [q[d], v[d]]));
            }
            assert_eq!(&expected, b, "{kind:?}: step {k}");
        }
    }
}

/// A Monte Carlo probe that names the DOFs it reads (`Probe::reads`: the views of a batch are
/// filled with those only) records the same paths and statistics, bit for bit, as the same probe
/// shown whole views, on both schemes and under mild and violent noise.
#[test]
fn a_probe_naming_its_dofs_records_what_it_records_from_whole_views() {
    use drillsim::monte_carlo::engine::run_ensemble;
    use drillsim::monte_carlo::{DrillStringProbe, EnsembleSpec, EnsembleStatus, Probe};
    /// The drill string's probe, shown every DOF (the trait's default `reads`).
    struct Whole(DrillStringProbe);
    impl Probe for Whole {
        fn channels(&self) -> &[&'static str] {
            self.0.channels()
        }
        fn record(&self, v: &StepView<'_>, out: &mut [f64]) {
            self.0.record(v, out);
        }
    }
    let (model, q0, v0) = drill_string("mc-s0-200.toml", |_| {});
    let probe = DrillStringProbe::new(&model);
    let reads = probe.reads().expect("the probe names its DOFs");
    assert!(reads.len() <= 5 && reads.len() < q0.len());
    for (integrator, dt, s0) in [
        (IntegratorKind::Paper, 2e-4, 200.0),
        (IntegratorKind::Central, 7.69e-4, 200.0),
        // Violent noise: bit bounce and wall contact in most samples.
        (IntegratorKind::Paper, 2e-4, 2e12),
    ] {
        let spec = EnsembleSpec {
            samples: 11,
            s0,
            seed: 3,
            threads: 2,
            integrator,
            dt,
            n_steps: 1500,
            output_every: 7,
            keep_paths: 11,
        };
        let named = run_ensemble(&model, &q0, &v0, &spec, &probe, &mut |_, _| {});
        let whole = run_ensemble(
            &model,
            &q0,
            &v0,
            &spec,
            &Whole(DrillStringProbe::new(&model)),
            &mut |_, _| {},
        );
        match (named, whole) {
            (Ok(a), Ok(b)) => {
                let case = format!("{integrator:?}, S0 {s0}");
                assert_eq!(a.status, b.status, "{case}");
                if s0 < 1e3 {
                    assert_eq!(a.status, EnsembleStatus::Ok, "{case}");
                }
                assert_eq!(a.paths.len(), 11, "{case}");
                let bits = |p: &[Vec<f64>]| -> Vec<u64> {
                    p.iter().flatten().map(|x| x.to_bits()).collect()
                };
                let (pa, pb) = (bits(&a.paths), bits(&b.paths));
                assert_eq!(pa.len(), pb.len(), "{case}: path lengths");
                let first_diff = pa.iter().zip(&pb).position(|(x, y)| x != y);
                assert_eq!(
                    first_diff, None,
                    "{case}: paths differ (first at this entry)"
                );
                assert_eq!(
                    format!("{:?}", a.stats),
                    format!("{:?}", b.stats),
                    "{case}: statistics"
                );
                // The paths move (the comparison is not between constants).
                let first = &a.paths[0];
                assert!(first.iter().any(|&x| x != first[0]), "{case}");
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("one ran, one did not: {:?} / {:?}", a.err(), b.err()),
        }
    }
}

/// A run with a second observer (`simulate_streaming_with(…, Some(extra), …)`, as `run --profile`
/// does: every DOF shown at every step) records the same time series and window metrics, bit for
/// bit, as the run without one, which fills only the DOFs its window metrics read between output
/// steps; and the second observer sees every step with every DOF current (its `q` at each step
/// is the displacement a full-view run shows).
#[test]
fn a_run_with_a_second_observer_records_what_it_records_without() {
    use drillsim::output::RowSink;
    use drillsim::output::Window;
    use drillsim::simulation::{RunRequest, simulate_streaming_with};
    use std::sync::atomic::AtomicBool;
    #[derive(Default)]
    struct Rows(Vec<u64>, usize);
    impl RowSink for Rows {
        fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
            self.0.extend(values.iter().map(|x| x.to_bits()));
            self.1 += 1;
            Ok(())
        }
    }
    let (model, q0, v0) = drill_string("mc-s0-200.toml", |_| {});
    let never = AtomicBool::new(false);
    for (kind, dt) in [
        (IntegratorKind::Paper, 2e-4),
        (IntegratorKind::Central, 7.69e-4),
    ] {
        let mut req = RunRequest::from_model(&model);
        req.integrator = kind;
        req.dt = dt;
        req.duration = 2.0;
        req.output_interval = 50.0 * dt;
        req.windows = vec![Window { t0: 0.5, t1: 2.0 }, Window { t0: 1.0, t1: 1.5 }];
        let mut quiet = WhiteNoise::new(200.0, dt, 7, 0);
        let (plain, plain_rows) = simulate_streaming_with(
            &model,
            &req,
            &mut quiet,
            Rows::default(),
            None,
            |_| {},
            &never,
        )
        .expect("run");
        let mut seen: Vec<Vec<u64>> = Vec::new();
        let mut extra = |v: &StepView<'_>| -> std::io::Result<()> {
            seen.push(
                v.q.iter()
                    .chain(v.q_dot.iter())
                    .map(|x| x.to_bits())
                    .collect(),
            );
            Ok(())
        };
        let mut noisy = WhiteNoise::new(200.0, dt, 7, 0);
        let (with, with_rows) = simulate_streaming_with(
            &model,
            &req,
            &mut noisy,
            Rows::default(),
            Some(&mut extra),
            |_| {},
            &never,
        )
        .expect("run");
        let case = format!("{kind:?}");
        assert_eq!(plain.status, with.status, "{case}");
        assert_eq!(plain.steps, with.steps, "{case}");
        assert!(plain_rows.1 > 10, "{case}: rows");
        assert_eq!(plain_rows.1, with_rows.1, "{case}: rows");
        assert!(
            plain_rows.0 == with_rows.0,
            "{case}: the time series differ"
        );
        assert_eq!(
            format!("{:?}", serde_json::to_value(&plain.windows).unwrap()),
            format!("{:?}", serde_json::to_value(&with.windows).unwrap()),
            "{case}: window metrics"
        );
        // The second observer saw every step, each with the full state of a full-view run.
        assert_eq!(seen.len() as u64, with.steps + 1, "{case}: steps seen");
        let mut scheme = FixedStep::new(kind, &model, dt).expect("scheme");
        let mut full = Vec::new();
        let mut noise = WhiteNoise::new(200.0, dt, 7, 0);
        scheme
            .run(
                &model,
                &q0,
                &v0,
                with.steps,
                &mut noise,
                &mut |v: &StepView<'_>| {
                    full.push(
                        v.q.iter()
                            .chain(v.q_dot.iter())
                            .map(|x| x.to_bits())
                            .collect::<Vec<u64>>(),
                    );
                    ControlFlow::Continue(())
                },
            )
            .expect("full-view run");
        assert_eq!(full.len(), seen.len(), "{case}");
        let first_diff = full.iter().zip(&seen).position(|(a, b)| a != b);
        assert_eq!(
            first_diff, None,
            "{case}: the second observer's views (first differing step)"
        );
    }
}
