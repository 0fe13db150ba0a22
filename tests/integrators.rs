//! docs/verification.md "Numerics" and issue 3: observed orders, step halving, agreement between the
//! integrators, the motor-current stability that distinguishes them, and refusal past the limit.

mod common;

use drillsim::case::IntegratorKind;
use drillsim::forces::top_drive::TopDrive;
use drillsim::linalg::{CsrMatrix, TripletBuilder};
use drillsim::model::{ForceReport, Model};
use drillsim::output::Window;
use drillsim::simulation::{RunRequest, RunStatus, initial_velocity, simulate};
use drillsim::solvers::{CentralScheme, Dynamics, NoNoise, PaperScheme, StepView, solve_static};
use std::ops::ControlFlow;

/// Bit speed and bit axial displacement at the end of a short run of `model` from its static
/// state, with a fixed-step integrator.
fn end_state(model: &Model, kind: IntegratorKind, dt: f64, duration: f64) -> (f64, f64) {
    let st = solve_static(model, model.schedule.initial()).unwrap();
    let v0 = initial_velocity(model);
    let n = (duration / dt).round() as u64;
    let mut last = (0.0, 0.0);
    let (bt, bu) = (model.dofs.bit_theta, model.dofs.bit_u);
    let mut obs = |v: &StepView<'_>| {
        if v.step == n {
            last = (v.q_dot[bt], v.q[bu]);
        }
        ControlFlow::Continue(())
    };
    match kind {
        IntegratorKind::Paper => {
            PaperScheme::new(model, dt)
                .unwrap()
                .run(model, &st.q0, &v0, n, &mut NoNoise, &mut obs)
                .unwrap();
        }
        IntegratorKind::Central => {
            CentralScheme::new(model, dt)
                .unwrap()
                .run(model, &st.q0, &v0, n, &mut NoNoise, &mut obs)
                .unwrap();
        }
        IntegratorKind::Dopri45 => unreachable!("fixed-step integrators only"),
    }
    last
}

/// Observed order `log2(e(h)/e(h/2))` of the bit speed at T against a reference with the same
/// scheme at h/32, for steps h, h/2, h/4.
fn observed_orders(kind: IntegratorKind, h: f64) -> Vec<f64> {
    // Steady drilling at 30 rad/s: the bit stays on the rock and away from φ̇ = 0, so every force
    // is smooth over the first 0.2 s.
    let model = common::example_model("steady-30.toml");
    let t = 0.2;
    let reference = end_state(&model, kind, h / 32.0, t).0;
    let errors: Vec<f64> = [h, h / 2.0, h / 4.0]
        .iter()
        .map(|&dt| (end_state(&model, kind, dt, t).0 - reference).abs())
        .collect();
    println!("{kind:?}: errors {errors:?}");
    errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn the_central_scheme_is_second_order() {
    let orders = observed_orders(IntegratorKind::Central, 4e-4);
    println!("central observed orders {orders:?}");
    for p in orders {
        assert!((1.8..2.3).contains(&p), "observed order {p}");
    }
}

#[test]
fn the_paper_scheme_is_first_order_through_its_forward_euler_velocity() {
    // Eq. 48 is forward Euler: with velocity-dependent forces (TOB through μ(φ̇), rock damping)
    // the whole scheme is first order, although eq. 43 alone is second order.
    let orders = observed_orders(IntegratorKind::Paper, 2e-4);
    println!("paper observed orders {orders:?}");
    for p in orders {
        assert!((0.8..1.3).contains(&p), "observed order {p}");
    }
}

#[test]
fn both_fixed_step_schemes_converge_to_the_same_solution() {
    let model = common::example_model("steady-30.toml");
    let (a, ua) = end_state(&model, IntegratorKind::Paper, 2e-4 / 32.0, 0.2);
    let (b, ub) = end_state(&model, IntegratorKind::Central, 2e-4 / 32.0, 0.2);
    println!("paper {a} {ua}, central {b} {ub}");
    assert!((a - b).abs() < 1e-3 * a.abs(), "bit speed {a} vs {b}");
    assert!(
        (ua - ub).abs() < 1e-3 * ua.abs(),
        "bit displacement {ua} vs {ub}"
    );
}

fn metrics(
    name: &str,
    kind: IntegratorKind,
    dt: f64,
    window: Window,
) -> drillsim::output::WindowMetrics {
    let model = common::example_model(name);
    let mut req = RunRequest::from_model(&model);
    req.integrator = kind;
    req.dt = dt;
    req.output_interval = 0.01;
    req.windows = vec![window];
    let r = simulate(&model, &req).unwrap();
    assert_eq!(r.status, RunStatus::Ok);
    r.windows[0].clone()
}

/// Largest relative change between two window metrics; quantities that can be near zero (the
/// minimum bit speed and WOB) are compared relative to the window's range instead.
fn metric_change(a: &drillsim::output::WindowMetrics, b: &drillsim::output::WindowMetrics) -> f64 {
    let speed_range = (a.bit_speed.max - a.bit_speed.min)
        .abs()
        .max(a.bit_speed.mean.abs());
    let rel = |x: f64, y: f64, scale: f64| (x - y).abs() / scale.max(1e-300);
    let mut worst: f64 = 0.0;
    worst = worst.max(rel(
        a.bit_speed.mean,
        b.bit_speed.mean,
        a.bit_speed.mean.abs(),
    ));
    worst = worst.max(rel(a.bit_speed.max, b.bit_speed.max, a.bit_speed.max.abs()));
    worst = worst.max(rel(a.bit_speed.min, b.bit_speed.min, speed_range));
    let (sa, sb) = (a.ssi.unwrap_or(0.0), b.ssi.unwrap_or(0.0));
    worst = worst.max(rel(sa, sb, sa.abs().max(1e-2)));
    worst = worst.max(rel(a.wob.mean, b.wob.mean, a.wob.mean.abs()));
    worst = worst.max(rel(a.wob.max, b.wob.max, a.wob.max.abs()));
    worst = worst.max(rel(a.wob.min, b.wob.min, a.wob.max - a.wob.min));
    worst = worst.max(rel(a.tob.mean, b.tob.mean, a.tob.mean.abs()));
    if let (Some(p), Some(q)) = (a.period_s, b.period_s) {
        worst = worst.max(rel(p, q, p));
    }
    worst = worst.max(rel(a.max_lateral_m, b.max_lateral_m, a.max_lateral_m));
    worst
}

#[test]
fn step_halving_changes_the_paper_case_metrics_by_less_than_one_percent() {
    let w = Window { t0: 40.0, t1: 80.0 };
    for (kind, dt) in [
        (IntegratorKind::Paper, 2e-4),
        (IntegratorKind::Central, 4e-4),
    ] {
        for name in ["stick-slip-15.toml", "steady-30.toml"] {
            let (a, b) = (metrics(name, kind, dt, w), metrics(name, kind, dt / 2.0, w));
            let change = metric_change(&a, &b);
            println!(
                "{kind:?} {name}: dt {dt} → {}: largest change {:.3} %",
                dt / 2.0,
                100.0 * change
            );
            assert!(change < 0.01, "{kind:?} {name}: {change}\n{a:?}\n{b:?}");
            assert_eq!(a.stick_slip, b.stick_slip);
        }
    }
}

#[test]
fn the_central_scheme_at_its_default_step_agrees_with_the_paper_scheme() {
    let w = Window { t0: 40.0, t1: 80.0 };
    for name in ["stick-slip-15.toml", "steady-30.toml"] {
        let paper = metrics(name, IntegratorKind::Paper, 2e-4, w);
        let central = metrics(name, IntegratorKind::Central, 5e-4, w);
        let change = metric_change(&paper, &central);
        println!(
            "{name}: paper (2e-4) vs central (5e-4): largest difference {:.3} %",
            100.0 * change
        );
        assert!(change < 0.01, "{name}: {change}\n{paper:?}\n{central:?}");
    }
}

/// A single rigid inertia on the motor: the current's only feedback is through the top speed.
struct MotorOnInertia {
    m: CsrMatrix,
    zero: CsrMatrix,
    drive: TopDrive,
}

impl MotorOnInertia {
    fn new(inertia: f64) -> Self {
        let mut m = TripletBuilder::new(1);
        m.add(0, 0, inertia);
        let mut z = TripletBuilder::new(1);
        z.add(0, 0, 0.0);
        let drive = TopDrive {
            inductance: 0.005,
            resistance: 0.01,
            motor_constant: 6.0,
            gear_ratio: 7.2,
            initial_current: 500.0,
            speed_control: None,
        };
        Self {
            m: m.build(),
            zero: z.build(),
            drive,
        }
    }
}

impl Dynamics for MotorOnInertia {
    fn mass(&self) -> &CsrMatrix {
        &self.m
    }
    fn stiffness(&self) -> &CsrMatrix {
        &self.zero
    }
    fn damping(&self) -> &CsrMatrix {
        &self.zero
    }
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        Some((self.drive, Some(0)))
    }
    fn set_point_at_step(&self, _: u64, _: f64) -> usize {
        0
    }
    fn command_voltage(&self, _: usize) -> f64 {
        self.drive.command_voltage(30.0)
    }
    fn forces(
        &self,
        _: usize,
        _: &[f64],
        _: &[f64],
        current: f64,
        _: f64,
        f: &mut [f64],
    ) -> ForceReport {
        // A constant load torque balancing the initial motor torque.
        let torque = self.drive.torque(current);
        f[0] = torque - self.drive.torque(500.0);
        ForceReport {
            wob: 0.0,
            tob: 0.0,
            motor_torque: torque,
        }
    }
    fn describe_dof(&self, _: usize) -> String {
        "top θu".into()
    }
}

/// Largest step-to-step jump of the current over the last `tail` steps of a run.
fn current_jitter(kind: IntegratorKind, inertia: f64, steps: u64, tail: u64) -> f64 {
    let sys = MotorOnInertia::new(inertia);
    let dt = 2e-4;
    let (mut prev, mut worst) = (f64::NAN, 0.0f64);
    let mut obs = |v: &StepView<'_>| {
        if v.step + tail >= steps && prev.is_finite() {
            worst = worst.max((v.current - prev).abs());
        }
        prev = v.current;
        ControlFlow::Continue(())
    };
    let q0 = [0.0];
    let v0 = [30.0];
    match kind {
        IntegratorKind::Paper => {
            PaperScheme::new(&sys, dt)
                .unwrap()
                .run(&sys, &q0, &v0, steps, &mut NoNoise, &mut obs)
        }
        IntegratorKind::Central => {
            CentralScheme::new(&sys, dt)
                .unwrap()
                .run(&sys, &q0, &v0, steps, &mut NoNoise, &mut obs)
        }
        IntegratorKind::Dopri45 => unreachable!(),
    }
    .map(|_| worst)
    .unwrap_or(f64::INFINITY)
}

#[test]
fn the_paper_leapfrog_current_is_weakly_unstable_and_the_central_one_is_not() {
    // docs/model.md §12.1: the leapfrog eq. 51 has a parasitic root −(1 + R_m Δt / L); with almost no
    // velocity feedback (a huge inertia) the current's step-to-step oscillation grows like
    // (1 + R_m Δt/L)^n = (1.0004)^n. A one-part-in-10¹⁶ seed grows by e^(0.0004 n).
    let steps = 100_000; // growth factor e^40 ≈ 2e17
    let paper = current_jitter(IntegratorKind::Paper, 1e12, steps, 1000);
    let central = current_jitter(IntegratorKind::Central, 1e12, steps, 1000);
    println!("current jitter over the last 1000 steps: paper {paper:e} A, central {central:e} A");
    assert!(
        paper > 1.0,
        "the paper's parasitic mode should have grown: {paper}"
    );
    assert!(
        central < 1e-6,
        "the trapezoidal current must stay smooth: {central}"
    );
}

/// The paper's own verification (issue 3): the paper scheme, the default `central` scheme at its
/// automatic step and the adaptive `dopri45` reference agree on the two paper cases — window
/// metrics within 1 %, and the bit speed over the first 10 s within 1 % of its range at every
/// output time.
#[test]
fn paper_central_and_reference_agree_on_the_paper_cases() {
    for name in ["stick-slip-15.toml", "steady-30.toml"] {
        let model = common::example_model(name);
        let run = |kind: IntegratorKind, dt: f64| {
            let mut req = RunRequest::from_model(&model);
            req.integrator = kind;
            req.dt = dt;
            req.output_interval = 0.01;
            req.windows = vec![Window { t0: 40.0, t1: 80.0 }, Window { t0: 60.0, t1: 80.0 }];
            let r = simulate(&model, &req).unwrap();
            assert_eq!(r.status, RunStatus::Ok, "{kind:?}");
            r
        };
        let auto =
            drillsim::simulation::resolve_auto_step(&model, IntegratorKind::Central).unwrap();
        let reference = run(IntegratorKind::Dopri45, 2e-4);
        for (kind, dt) in [
            (IntegratorKind::Paper, 2e-4),
            (IntegratorKind::Central, auto),
        ] {
            let r = run(kind, dt);
            for (a, b) in reference.windows.iter().zip(&r.windows) {
                let change = metric_change(a, b);
                println!(
                    "{name} {kind:?} (dt {dt:.3e}) vs dopri45, window {}–{}: {:.3} %",
                    a.t0,
                    a.t1,
                    100.0 * change
                );
                assert!(change < 0.01, "{name} {kind:?}: {change}\n{a:?}\n{b:?}");
                assert_eq!(a.stick_slip, b.stick_slip);
            }
            let (sa, sb) = (&reference.series, &r.series);
            let (ta, va) = (
                sa.column("time_s").unwrap(),
                sa.column("bit_speed_rad_s").unwrap(),
            );
            let (tb, vb) = (
                sb.column("time_s").unwrap(),
                sb.column("bit_speed_rad_s").unwrap(),
            );
            let first: Vec<usize> = (0..ta.len()).filter(|&k| ta[k] <= 10.0 + 1e-9).collect();
            let range = first
                .iter()
                .map(|&k| va[k])
                .fold(f64::NEG_INFINITY, f64::max)
                - first.iter().map(|&k| va[k]).fold(f64::INFINITY, f64::min);
            let mut worst: f64 = 0.0;
            for &k in &first {
                assert!(
                    (ta[k] - tb[k]).abs() < 1e-9,
                    "output times differ: {} vs {}",
                    ta[k],
                    tb[k]
                );
                worst = worst.max((va[k] - vb[k]).abs());
            }
            println!(
                "{name} {kind:?}: bit speed over 0–10 s within {:.3} % of its range ({range:.2} rad/s)",
                100.0 * worst / range
            );
            assert!(
                worst < 0.01 * range,
                "{name} {kind:?}: {worst} vs range {range}"
            );
        }
    }
}

#[test]
fn the_implicit_law_prepared_once_per_step_gives_the_bits_of_the_implicit_forces() {
    // `implicit_law` (single runs) and `implicit_law_lane` (batched runs) form the formation's
    // surface phase once per step; at every rate they must return exactly what
    // `implicit_forces` returns, and that must be the bit–rock law of docs/model.md §7 written
    // out here: WOB = max(0, k_c (x − s) + c_r (ẋ − ṡ)) with s = s₀ sin(n_b φ), zero above
    // the surface, and TOB = WOB r_b (μ(φ̇) + ξ).
    use drillsim::case::{BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, parse_case};
    use drillsim::model::Lanes;
    let (case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
    let m = Model::new(&case).unwrap();
    let n = m.n_dofs();
    let (du, dt) = (m.dofs.bit_u, m.dofs.bit_theta);
    let rock = &m.rock;
    let op = 0usize;
    let cutting = m.schedule.point(op).cutting_term;
    let mut state = 12345u64;
    let mut uniform = |a: f64, b: f64| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        a + (b - a) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    const W: usize = 4;
    let map: Vec<usize> = (0..n).map(|d| (d * 7) % n).collect();
    let mut rows = vec![[0.0; W]; n];
    for _ in 0..50 {
        let mut q = vec![0.0; n];
        let phi = uniform(-6.0, 6.0);
        let s = rock.surface_amplitude * (rock.lobes * phi).sin();
        // On the rock, just above it, and deep in it.
        q[du] = s + uniform(-2e-4, 4e-4);
        q[dt] = phi;
        let lane = (phi.abs() * 10.0) as usize % W;
        for (d, &r) in map.iter().enumerate() {
            rows[r][lane] = q[d];
        }
        let lanes = Lanes {
            map: &map,
            rows: &rows,
        };
        let mut scratch = vec![0.0; n];
        let mut law = m.implicit_law(op, &q);
        for _ in 0..5 {
            let v = [uniform(-0.02, 0.02), uniform(-5.0, 40.0)];
            let (mut f0, mut d0) = ([0.0; 2], [0.0; 4]);
            let r0 = m.implicit_forces(op, &q, &v, &mut f0, &mut d0);
            let (mut f1, mut d1) = ([0.0; 2], [0.0; 4]);
            let r1 = law(&v, &mut f1, &mut d1);
            let (mut f2, mut d2) = ([0.0; 2], [0.0; 4]);
            let r2 = m.implicit_law_lane(op, lanes, lane, &mut scratch)(&v, &mut f2, &mut d2);
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!((bits(&f1), bits(&d1), r1), (bits(&f0), bits(&d0), r0));
            assert_eq!((bits(&f2), bits(&d2), r2), (bits(&f0), bits(&d0), r0));
            // The law itself.
            let (x, xd) = (q[du], v[0]);
            let s_dot = rock.surface_amplitude * rock.lobes * (rock.lobes * phi).cos() * v[1];
            let wob = if x < s {
                0.0
            } else {
                (rock.stiffness * (x - s) + rock.damping * (xd - s_dot)).max(0.0)
            };
            let tob = wob * m.bit.radius * (m.bit.friction(v[1]) + cutting);
            assert!((r0.wob - wob).abs() <= 1e-12 * wob.abs().max(1.0), "wob");
            assert!((r0.tob - tob).abs() <= 1e-12 * tob.abs().max(1.0), "tob");
            assert_eq!((f0[0], f0[1]), (-r0.wob, -r0.tob));
        }
    }
}
