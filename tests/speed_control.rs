//! Top-drive speed control and soft-torque tuning (docs/model.md §18; docs/verification.md §13).
//!
//! - A torsional pulse sent up a uniform pipe to a top of pure damping `k_p` (PI with `k_i = 0` on a
//!   negligible inertia) returns with the wave-reflection ratio `(ζ − k_p)/(ζ + k_p)`.
//! - PI on a rigid inertia under a constant load: zero steady speed error with every integrator;
//!   P only: the closed-form droop. Anti-windup against an unclamped integral, both measured.
//! - The cure: the paper's string at ω_d = 8 rad/s, r_h = 0.6, J_td = 500 kg·m². Linear stability
//!   says tuned stable, stiff unstable; runs from the equilibrium with a small disturbance decay and
//!   grow at the predicted rates.

mod common;

use drillsim::case::{TopDriveControl, parse_case};
use drillsim::control::PiSpeed;
use drillsim::control::tuning::{TopLaw, impedance, linear_stability, tune};
use drillsim::fe::Dof;
use drillsim::forces::top_drive::TopDrive;
use drillsim::linalg::{CsrMatrix, TripletBuilder};
use drillsim::model::{ForceReport, Model};
use drillsim::solvers::dormand_prince::{Dopri45, Tolerances};
use drillsim::solvers::{CentralScheme, Dynamics, NoNoise, PaperScheme, StepView, solve_static};
use std::ops::ControlFlow;

// ---------------------------------------------------------------------------------------------
// Reflection at a controlled top.

/// A 1000 m uniform pipe (torsion and axial only) of 400 elements, off bottom, no damping, top
/// driven by `pi_speed` with `k_p = kp`, `k_i = 0` and a negligible inertia.
fn pipe_case(kp: f64) -> String {
    format!(
        r#"
[materials.steel]
youngs_modulus_pa = 210e9
shear_modulus_pa = 7.6923e10
density_kg_m3 = 7850.0

[[sections]]
length_m = 1000.0
outer_diameter_m = 0.127
inner_diameter_m = 0.095
elements = 400
material = "steel"
lateral = false

[environment]
gravity_m_s2 = 9.81

[damping]
alpha_per_s = 0.0
beta_s = 0.0

[top]
fix_axial = false
fix_torsion = false
fix_lateral = false

[borehole]
clearance_m = 0.05
friction_coefficient = 0.0
friction_radius_m = 0.1

[rock]
youngs_modulus_pa = 4e10
poisson_ratio = 0.25
density_kg_m3 = 2100.0
foundation_radius_m = 0.2
surface_amplitude_m = 0.0
surface_lobes = 1.0

[bit]
radius_m = 0.22
mu0 = 0.06
alpha1_s_rad = 2.0
alpha2_s2_rad2 = 1.0
nu_f_s_rad = 0.01
xi0 = 1.0
rop_c1 = 1.35e-8
rop_c2_m_s = -1.9e-4

[top_drive]
inductance_h = 0.005
resistance_ohm = 0.01
motor_constant_v_s_rad = 6.0
gear_ratio = 7.2
initial_current_a = 0.0
inertia_kg_m2 = 1e-4
control = "pi_speed"
kp_nm_s_rad = {kp}
ki_nm_rad = 0.0

[operation]
desired_speed_rad_s = 1.0
off_bottom = true

[simulation]
duration_s = 1.0
dt_s = 1e-4
integrator = "central"
output_interval_s = 0.01
"#
    )
}

/// The signed peak of the returning velocity pulse at mid-pipe over the incident one's.
fn reflected_ratio(kp_over_zeta: f64) -> (f64, f64) {
    // ζ from the section, independently of the library.
    let jp = std::f64::consts::PI / 32.0 * (0.127f64.powi(4) - 0.095f64.powi(4));
    let (g, rho) = (7.6923e10f64, 7850.0f64);
    let zeta = jp * (g * rho).sqrt();
    let c = (g / rho).sqrt();
    let kp = kp_over_zeta * zeta;
    let case = parse_case("pipe", &pipe_case(kp)).unwrap().0;
    let model = Model::new(&case).unwrap();
    let st = solve_static(&model, model.schedule.initial()).unwrap();
    // An upward wave θ = f(x + c t): θ̇_rel(x, 0) = V exp(−((x − x₀)/w)²) and θ(x, 0) = ∫ θ̇/c dx.
    // w = 50 m spans 20 elements of 2.5 m (the pulse ±2w, 80).
    let (v_amp, x0, w) = (0.01, 500.0, 50.0);
    let omega = 1.0;
    let mut q0 = st.q0.clone();
    let mut v0 = vec![0.0; model.n_dofs()];
    let mut probe = None;
    for node in &model.mesh.nodes {
        if let Some(d) = node.dof(Dof::ThetaU) {
            let s = (node.depth - x0) / w;
            v0[d] = omega + v_amp * (-s * s).exp();
            q0[d] = v_amp / c * w * std::f64::consts::PI.sqrt() / 2.0 * (1.0 + erf(s));
            if (node.depth - x0).abs() < 1e-9 {
                probe = Some(d);
            }
        }
    }
    let probe = probe.expect("a node at mid-pipe");
    let dt = 1e-4;
    // The reflection passes mid-pipe at 2 x₀ / c ≈ 0.32 s (the pulse lasts ±2w/c ≈ ±0.03 s); the
    // one from the bottom at 2 L / c ≈ 0.64 s.
    let (t_lo, t_hi) = (0.2, 0.5);
    let n = (t_hi / dt) as u64;
    let mut peak = 0.0f64;
    let mut obs = |v: &StepView<'_>| {
        let rel = v.q_dot[probe] - omega;
        if v.time >= t_lo && v.time <= t_hi && rel.abs() > peak.abs() {
            peak = rel;
        }
        ControlFlow::Continue(())
    };
    CentralScheme::new(&model, dt)
        .unwrap()
        .run(&model, &q0, &v0, n, &mut NoNoise, &mut obs)
        .unwrap();
    let expected = (zeta - kp) / (zeta + kp);
    (peak / v_amp, expected)
}

/// Abramowitz–Stegun 7.1.26 (|error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.3275911 * x.abs());
    let y = 1.0
        - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
            + 0.254829592)
            * t
            * (-x * x).exp();
    if x >= 0.0 { y } else { -y }
}

#[test]
fn a_pulse_reflects_at_the_controlled_top_with_the_impedance_ratio() {
    for f in [1.0 / 3.0, 1.0, 3.0] {
        let (measured, expected) = reflected_ratio(f);
        println!(
            "k_p = {f:.3} ζ: reflected/incident {measured:.4}, (ζ − k_p)/(ζ + k_p) = {expected:.4}"
        );
        assert!(
            (measured - expected).abs() < 0.05,
            "k_p = {f} ζ: measured {measured}, expected {expected}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// PI on a rigid inertia.

/// A rigid inertia `J` with viscous drag `c` under a load torque that depends on the set point
/// index (phases in time), driven by a PI controller.
struct Rotor {
    m: CsrMatrix,
    c: CsrMatrix,
    zero: CsrMatrix,
    drive: TopDrive,
    reference: f64,
    /// (start time, load torque) phases.
    loads: Vec<(f64, f64)>,
}

impl Rotor {
    fn new(inertia: f64, drag: f64, pi: PiSpeed, reference: f64, loads: Vec<(f64, f64)>) -> Self {
        let one = |v: f64| {
            let mut b = TripletBuilder::new(1);
            b.add(0, 0, v);
            b.build()
        };
        Self {
            m: one(inertia),
            c: one(drag),
            zero: one(0.0),
            drive: TopDrive {
                inductance: 1.0,
                resistance: 1.0,
                motor_constant: 1.0,
                gear_ratio: 1.0,
                initial_current: 0.0,
                speed_control: Some(pi),
            },
            reference,
            loads,
        }
    }
}

impl Dynamics for Rotor {
    fn mass(&self) -> &CsrMatrix {
        &self.m
    }
    fn stiffness(&self) -> &CsrMatrix {
        &self.zero
    }
    fn damping(&self) -> &CsrMatrix {
        &self.c
    }
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        Some((self.drive, Some(0)))
    }
    fn set_point_at_step(&self, step: u64, dt: f64) -> usize {
        let t = step as f64 * dt;
        self.loads.iter().rposition(|&(t0, _)| t >= t0).unwrap_or(0)
    }
    fn command_voltage(&self, _: usize) -> f64 {
        self.reference
    }
    fn forces(
        &self,
        index: usize,
        _: &[f64],
        q_dot: &[f64],
        state: f64,
        _: f64,
        f: &mut [f64],
    ) -> ForceReport {
        let torque = self.drive.drive_torque(state, self.reference, q_dot[0]);
        f[0] = torque - self.loads[index].1;
        ForceReport {
            wob: 0.0,
            tob: 0.0,
            motor_torque: torque,
        }
    }
    fn explicit_forces(&self, index: usize, _: &[f64], _: &[f64], _: f64, f: &mut [f64]) {
        // Everything but the drive torque, which `central` adds implicitly.
        f[0] = -self.loads[index].1;
    }
    fn describe_dof(&self, _: usize) -> String {
        "rotor θ".into()
    }
}

/// Speeds at every step of a run of `sys` from rest at speed `v0` for `duration`.
fn speeds(sys: &Rotor, integrator: &str, v0: f64, duration: f64) -> Vec<(f64, f64)> {
    let dt = 1e-3;
    let n = (duration / dt).round() as u64;
    let mut out = Vec::new();
    let mut obs = |v: &StepView<'_>| {
        out.push((v.time, v.q_dot[0]));
        ControlFlow::Continue(())
    };
    let (q0, qd0) = ([0.0], [v0]);
    match integrator {
        "paper" => {
            PaperScheme::new(sys, dt)
                .unwrap()
                .run(sys, &q0, &qd0, n, &mut NoNoise, &mut obs)
                .unwrap();
        }
        "central" => {
            CentralScheme::new(sys, dt)
                .unwrap()
                .run(sys, &q0, &qd0, n, &mut NoNoise, &mut obs)
                .unwrap();
        }
        _ => {
            Dopri45::new(sys)
                .unwrap()
                .run(sys, &q0, &qd0, dt, n, Tolerances::default(), &mut obs)
                .unwrap();
        }
    }
    out
}

fn pi(kp: f64, ki: f64, limit: f64, s0: f64) -> PiSpeed {
    PiSpeed {
        kp,
        ki,
        torque_limit: limit,
        initial_integral: s0,
        anti_windup: true,
    }
}

#[test]
fn pi_control_has_no_steady_error_under_a_constant_load_and_p_control_the_closed_form_droop() {
    // J = 100 kg·m², drag 5 N·m·s/rad, load 800 N·m, reference 10 rad/s, integral started at 300.
    // PI: the integral takes up the load and the drag, 800 + 5·10 = 850 N·m, and the error → 0.
    // P only: k_p e + s₀ = T_load + c (ω_ref − e), so e = (T_load + c ω_ref − s₀) / (k_p + c).
    let (j, c, load, w) = (100.0, 5.0, 800.0, 10.0);
    for integrator in ["paper", "central", "dopri45"] {
        let sys = Rotor::new(
            j,
            c,
            pi(400.0, 800.0, f64::INFINITY, 300.0),
            w,
            vec![(0.0, load)],
        );
        let run = speeds(&sys, integrator, w, 30.0);
        let end = run.last().unwrap().1;
        println!("{integrator}: PI end speed {end}");
        assert!(
            (end - w).abs() < 1e-5,
            "{integrator}: PI steady error {}",
            w - end
        );

        let (kp, s0) = (400.0, 300.0);
        let sys = Rotor::new(j, c, pi(kp, 0.0, f64::INFINITY, s0), w, vec![(0.0, load)]);
        let end = speeds(&sys, integrator, w, 30.0).last().unwrap().1;
        let droop = (load + c * w - s0) / (kp + c);
        println!("{integrator}: P end error {}, closed form {droop}", w - end);
        assert!(
            ((w - end) - droop).abs() < 1e-5 * droop,
            "{integrator}: P droop {} against {droop}",
            w - end
        );
    }
}

#[test]
fn anti_windup_recovers_without_the_overshoot_of_an_unclamped_integral() {
    // J = 100, k_p = 200, k_i = 400 (ω_n = 2 rad/s, damping ratio 0.5), T_max = 1000 N·m. The load
    // is 500 N·m, then 1200 N·m (beyond the limit: the rotor slows by 2 rad/s² for 4 s), then 500.
    let loads = vec![(0.0, 500.0), (2.0, 1200.0), (6.0, 500.0)];
    let overshoot = |anti_windup: bool, integrator: &str| {
        let mut c = pi(200.0, 400.0, 1000.0, 500.0);
        c.anti_windup = anti_windup;
        let sys = Rotor::new(100.0, 0.0, c, 10.0, loads.clone());
        let run = speeds(&sys, integrator, 10.0, 20.0);
        let slowest = run
            .iter()
            .filter(|p| p.0 <= 6.0)
            .map(|p| p.1)
            .fold(f64::INFINITY, f64::min);
        let over = run
            .iter()
            .filter(|p| p.0 > 6.0)
            .map(|p| p.1 - 10.0)
            .fold(f64::NEG_INFINITY, f64::max);
        let end = run.last().unwrap().1;
        (slowest, over, end)
    };
    for integrator in ["paper", "central", "dopri45"] {
        let (slow_a, over_a, end_a) = overshoot(true, integrator);
        let (slow_w, over_w, end_w) = overshoot(false, integrator);
        println!(
            "{integrator}: anti-windup: slowest {slow_a:.3}, overshoot {over_a:.3} rad/s, end \
             {end_a:.4}; unclamped: slowest {slow_w:.3}, overshoot {over_w:.3} rad/s, end {end_w:.4}"
        );
        // Both saturate alike (the torque is at its limit either way): the rotor slows by about
        // 2 rad/s² for 4 s.
        assert!(
            (slow_a - slow_w).abs() < 1e-3 && slow_a < 3.0,
            "{slow_a} {slow_w}"
        );
        // An unclamped integral has grown by k_i ∫ e dt ≈ 400 · 16 = 6400 N·m and overshoots by
        // far more than the speed lost; the frozen one recovers with a small overshoot.
        assert!(over_w > 8.0, "{integrator}: unclamped overshoot {over_w}");
        assert!(over_a < 0.25 * over_w, "{integrator}: {over_a} vs {over_w}");
        assert!((end_a - 10.0).abs() < 1e-3, "{integrator}: end {end_a}");
    }
}

// ---------------------------------------------------------------------------------------------
// The cure, linear stability first.

/// The paper's string at ω_d = 8 rad/s, r_h = 0.6, a flat formation (s₀ = 0: no axial forcing of
/// the bit torque), top driven by `pi_speed` with J_td = 500 kg·m² and gains `kp`, `ki`.
fn cure_model(kp: f64, ki: f64, inertia: f64) -> Model {
    let text = common::example_text("stick-slip-15.toml")
        .replace("desired_speed_rad_s = 15.0", "desired_speed_rad_s = 8.0")
        .replace("surface_amplitude_m = 0.001", "surface_amplitude_m = 0.0")
        .replace(
            "inertia_kg_m2 = 0.0",
            &format!(
                "inertia_kg_m2 = {inertia:?}\ncontrol = \"pi_speed\"\nkp_nm_s_rad = {kp:?}\nki_nm_rad = {ki:?}"
            ),
        );
    let case = parse_case("cure", &text).unwrap().0;
    assert_eq!(case.top_drive.control, TopDriveControl::PiSpeed);
    Model::new(&case).unwrap()
}

/// Growth rate of the bit-speed deviation of a run from the equilibrium of steady rotation with a
/// small disturbance: the slope of ln(peak |φ̇ − ω_d|) per half-cycle against time over [t0, t1].
fn measured_rate(model: &mut Model, frequency: f64, t0: f64, t1: f64) -> f64 {
    let op = *model.schedule.initial();
    let omega = op.desired_speed;
    let st = solve_static(model, &op).unwrap();
    // The equilibrium twist, independently: every θu turns at ω_d; the torques on the torsional
    // DOFs are −α M 1 ω_d (mass-proportional damping), −TOB(ω_d) at the bit, the rubbing
    // stabilizer's −μ_w R_w m_s e ω_d², and the top torque that balances them; K θ = f with the
    // top's twist 0.
    let dofs: Vec<usize> = (0..model.n_dofs())
        .filter(|&d| model.mesh.dof_owner[d].1 == Dof::ThetaU)
        .collect();
    let n = model.n_dofs();
    let mut f = vec![0.0; n];
    let mut ones = vec![0.0; n];
    for &d in &dofs {
        ones[d] = omega;
    }
    let mut c1 = vec![0.0; n];
    model.matrices.damping.mul_vec(&ones, &mut c1);
    for &d in &dofs {
        f[d] -= c1[d];
    }
    let tob = model
        .bit
        .torque_on_bit(op.static_wob, omega, op.cutting_term);
    f[model.dofs.bit_theta] -= tob;
    for s in model.unbalances.iter().filter(|s| s.wall_contact) {
        f[s.dofs.theta] -=
            model.wall.friction * model.wall.radius * s.mass * s.eccentricity * omega * omega;
    }
    let top = model.dofs.top_theta.unwrap();
    let t_eq: f64 = -dofs.iter().map(|&d| f[d]).sum::<f64>();
    f[top] += t_eq;
    let free: Vec<usize> = dofs.iter().copied().filter(|&d| d != top).collect();
    let k = model.matrices.stiffness.principal_submatrix(&free);
    let mut kd = faer::Mat::<f64>::zeros(free.len(), free.len());
    for (i, j, v) in k.entries() {
        kd[(i, j)] += v;
    }
    let mut rhs = faer::Mat::<f64>::zeros(free.len(), 1);
    for (r, &d) in free.iter().enumerate() {
        rhs[(r, 0)] = f[d];
    }
    use faer::linalg::solvers::Solve;
    let theta = kd.partial_piv_lu().solve(&rhs);
    let mut q0 = st.q0.clone();
    for (r, &d) in free.iter().enumerate() {
        q0[d] += theta[(r, 0)];
    }
    // The controller holds T_eq at zero error.
    model
        .top_drive
        .speed_control
        .as_mut()
        .unwrap()
        .initial_integral = t_eq;
    // Disturbance: the bit turns 0.1 rad/s faster.
    let mut v0 = ones.clone();
    v0[model.dofs.bit_theta] += 0.1;
    let dt = 2e-4;
    let steps = (t1 / dt) as u64;
    let bt = model.dofs.bit_theta;
    // The envelope: the largest |φ̇ − ω_d| in each half period π/ω of the mode.
    let bin = std::f64::consts::PI / frequency;
    let n_bins = ((t1 - t0) / bin) as usize;
    let mut env = vec![0.0f64; n_bins];
    let mut obs = |v: &StepView<'_>| {
        if v.time >= t0 {
            let k = ((v.time - t0) / bin) as usize;
            if k < n_bins {
                env[k] = env[k].max((v.q_dot[bt] - omega).abs());
            }
        }
        ControlFlow::Continue(())
    };
    CentralScheme::new(&*model, dt)
        .unwrap()
        .run(&*model, &q0, &v0, steps, &mut NoNoise, &mut obs)
        .unwrap();
    let env: Vec<(f64, f64)> = env
        .iter()
        .enumerate()
        .map(|(k, &a)| (t0 + (k as f64 + 0.5) * bin, a.ln()))
        .collect();
    assert!(env.len() >= 8, "too few half cycles: {}", env.len());
    let m = env.len() as f64;
    let (st_, sy) = env.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0, b + p.1));
    let (mt, my) = (st_ / m, sy / m);
    let (num, den) = env.iter().fold((0.0, 0.0), |(a, b), p| {
        (a + (p.0 - mt) * (p.1 - my), b + (p.0 - mt).powi(2))
    });
    num / den
}

#[test]
fn the_soft_torque_cure_stabilises_the_paper_string_where_linear_stability_says_so() {
    let j_td = 500.0;
    let probe = cure_model(0.0, 0.0, j_td);
    let g = tune(&probe, 1.0, j_td).unwrap();
    // ζ = J_p √(G ρ) of the drill pipe, independently.
    let jp = std::f64::consts::PI / 32.0 * (0.127f64.powi(4) - 0.095f64.powi(4));
    assert!((impedance(&probe) - jp * (7.6923e10f64 * 7850.0).sqrt()).abs() < 1e-9 * g.kp);
    assert!((g.ki - g.omega_s.powi(2) * j_td).abs() < 1e-9 * g.ki);
    let op = *probe.schedule.initial();
    let stiff = (100.0 * g.kp, 100.0 * g.ki);
    let lt = linear_stability(&probe, &op, TopLaw::Pi { kp: g.kp, ki: g.ki }).unwrap();
    let ls = linear_stability(
        &probe,
        &op,
        TopLaw::Pi {
            kp: stiff.0,
            ki: stiff.1,
        },
    )
    .unwrap();
    let (lin_tuned, lin_stiff) = (lt.growth_rate, ls.growth_rate);
    println!("linear growth rates: tuned {lin_tuned:.5} 1/s, stiff {lin_stiff:.5} 1/s");
    assert!(lin_tuned < 0.0 && lin_stiff > 0.0);

    let mut tuned = cure_model(g.kp, g.ki, j_td);
    let mut stiff_model = cure_model(stiff.0, stiff.1, j_td);
    let run_tuned = measured_rate(&mut tuned, lt.frequency, 8.0, 40.0);
    let run_stiff = measured_rate(&mut stiff_model, ls.frequency, 8.0, 40.0);
    println!("measured growth rates: tuned {run_tuned:.5} 1/s, stiff {run_stiff:.5} 1/s");
    assert!(run_tuned < 0.0, "the tuned top must damp: {run_tuned}");
    assert!(
        run_stiff > 0.0,
        "the stiff top must let it grow: {run_stiff}"
    );
    for (measured, predicted) in [(run_tuned, lin_tuned), (run_stiff, lin_stiff)] {
        assert!(
            (measured - predicted).abs() < 0.15 * predicted.abs(),
            "measured {measured} against predicted {predicted}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// The command line: refusals, `tune`, gain maps.

fn drillsim(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_drillsim"))
        .args(args)
        .output()
        .expect("drillsim runs")
}

/// The paper case with `extra` lines after `inertia_kg_m2 = …` (whose value becomes `inertia`).
fn paper_with_top(inertia: &str, extra: &str) -> String {
    common::example_text("stick-slip-15.toml").replace(
        "inertia_kg_m2 = 0.0",
        &format!("inertia_kg_m2 = {inertia}\n{extra}"),
    )
}

#[test]
fn pi_speed_refuses_a_missing_inertia_or_gain_and_a_limit_below_the_drilling_torque() {
    let dir = tempfile::tempdir().unwrap();
    let text = paper_with_top("0.0", "control = \"pi_speed\"\nkp_nm_s_rad = 431.0");
    let line = |key: &str| 1 + text.lines().position(|l| l.starts_with(key)).unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, &text).unwrap();
    let o = drillsim(&["run", path.to_str().unwrap(), "--check"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "`top_drive.inertia_kg_m2` = 0 at line {}",
            line("inertia_kg_m2")
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "`top_drive.ki_nm_rad` = (missing) at line {}",
            line("[top_drive]")
        )),
        "{err}"
    );

    // TOB(ω_d, WOB_static) of docs/model.md §7 at 15 rad/s, r_h = 0.6, independently: W from the
    // sections and stabilizers, δ_c = 2π ROP / ω_d, ROP = c₁ WOB √ω_d + c₂.
    let area = |d: f64, i: f64| std::f64::consts::PI / 4.0 * (d * d - i * i);
    let w = 7850.0 * 9.84 * (area(0.127, 0.095) * 1000.0 + area(0.2286, 0.0762) * 200.0)
        + 1000.0 * 9.84;
    let wob = 0.4 * w;
    let rop = 1.35e-8 * wob * 15f64.sqrt() - 1.9e-4;
    let depth = 2.0 * std::f64::consts::PI * rop / 15.0;
    let mu = 0.06 * (15f64.tanh() + 2.0 * 15.0 / (1.0 + 225.0) + 0.01 * 15.0);
    let tob = wob * 0.22 * (mu + (depth / 0.22).sqrt());
    let limit = (0.9 * tob).round();
    let text = paper_with_top(
        "500.0",
        &format!(
            "control = \"pi_speed\"\nkp_nm_s_rad = 431.0\nki_nm_rad = 1453.0\ntorque_limit_nm = {limit:?}"
        ),
    );
    std::fs::write(&path, &text).unwrap();
    let o = drillsim(&["run", path.to_str().unwrap(), "--check"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    // Located at the key's line (miette's source label: `FILE:LINE:COLUMN`).
    let at = format!(
        "bad.toml:{}:19]",
        1 + text
            .lines()
            .position(|l| l.starts_with("torque_limit_nm"))
            .unwrap()
    );
    assert!(
        err.contains("`top_drive.torque_limit_nm` =") && err.contains(&at),
        "{err}"
    );
    let shown: f64 = err
        .split("TOB(ω_d,")
        .nth(1)
        .and_then(|s| s.split("= ").nth(1))
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("the starting torque in the message");
    assert!((shown - tob).abs() < 1e-4 * tob, "{shown} vs {tob}");
}

#[test]
fn tune_needs_an_inertia_and_writes_the_tuned_case_with_its_comments() {
    let o = drillsim(&["tune"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--inertia"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tuned.toml");
    let o = drillsim(&[
        "tune",
        "--inertia",
        "500",
        "--factor",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let tuned = std::fs::read_to_string(&out).unwrap();
    // The paper case's comments are kept.
    let original = common::example_text("stick-slip-15.toml");
    for comment in original.lines().filter(|l| l.trim_start().starts_with('#')) {
        assert!(tuned.contains(comment), "lost comment {comment}");
    }
    let case = parse_case("tuned", &tuned).unwrap().0;
    let td = &case.top_drive;
    assert_eq!(td.control, TopDriveControl::PiSpeed);
    assert_eq!(td.inertia_kg_m2, 500.0);
    // k_p = F ζ with ζ = J_p √(G ρ) of the drill pipe.
    let jp = std::f64::consts::PI / 32.0 * (0.127f64.powi(4) - 0.095f64.powi(4));
    let zeta = jp * (7.6923e10f64 * 7850.0).sqrt();
    assert!((td.kp_nm_s_rad.unwrap() - 2.0 * zeta).abs() < 1e-9 * zeta);
    // k_i = ω_s² J_td, ω_s near the lumped estimate √(G J_p / (L_p (ρ J_c L_c + ρ J_p L_p / 3))).
    let jc = std::f64::consts::PI / 32.0 * (0.2286f64.powi(4) - 0.0762f64.powi(4));
    let estimate =
        (7.6923e10 * jp / (1000.0 * (7850.0 * jc * 200.0 + 7850.0 * jp * 1000.0 / 3.0))).sqrt();
    let omega_s = (td.ki_nm_rad.unwrap() / 500.0).sqrt();
    assert!(
        (omega_s - estimate).abs() < 0.03 * estimate,
        "{omega_s} vs {estimate}"
    );
    // The printed reflection coefficient at ω_s is |(ζ − 2ζ)/(ζ + 2ζ)| = 1/3.
    assert!(
        text.contains("reflection coefficient at ω_s: 0.3333 tuned"),
        "{text}"
    );
    // The tuned case runs.
    let o = drillsim(&["run", out.to_str().unwrap(), "--check"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_factor_map_runs_every_gain_and_records_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map");
    let o = drillsim(&[
        "map",
        "--factor",
        "1:3:2",
        "--inertia",
        "500",
        "--duration",
        "4",
        "--integrator",
        "central",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let jp = std::f64::consts::PI / 32.0 * (0.127f64.powi(4) - 0.095f64.powi(4));
    let zeta = jp * (7.6923e10f64 * 7850.0).sqrt();
    let kp: Vec<f64> = summary["gains"]["kp_nm_s_rad"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(kp.len(), 2);
    assert!((kp[0] - zeta).abs() < 1e-9 * zeta && (kp[1] - 3.0 * zeta).abs() < 1e-9 * zeta);
    let points = summary["points"].as_array().unwrap();
    assert_eq!(points.len(), 2);
    assert!((points[1]["kp_nm_s_rad"].as_f64().unwrap() - 3.0 * zeta).abs() < 1e-9 * zeta);
    let csv = std::fs::read_to_string(out.join("map.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .ends_with("kp_nm_s_rad,ki_nm_rad")
    );
    // Without an inertia in the case or on the command line: refused.
    let o = drillsim(&[
        "map",
        "--kp",
        "0:1:2",
        "--ki",
        "0:1:2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--inertia"));
}

#[test]
fn dopri45_and_central_follow_a_ramped_speed_set_point_under_pi_control() {
    // The paper case with the soft-torque top (J_td = 500 kg·m², F = 1), ω_d ramped 15 → 20 rad/s
    // over 2–6 s: ω_ref follows the ramp (docs/model.md §11, §18). Both integrators agree on the
    // top speed through the ramp and on the mean bit speed after it, which is the new set point.
    let probe = cure_model(0.0, 0.0, 500.0);
    let g = tune(&probe, 1.0, 500.0).unwrap();
    let text = paper_with_top(
        "500.0",
        &format!(
            "control = \"pi_speed\"\nkp_nm_s_rad = {:?}\nki_nm_rad = {:?}",
            g.kp, g.ki
        ),
    )
    .replace(
        "[simulation]",
        "[[operation.changes]]\ntime_s = 2.0\nramp_s = 4.0\ndesired_speed_rad_s = 20.0\n\n[simulation]",
    );
    let case = parse_case("ramp", &text).unwrap().0;
    let model = Model::new(&case).unwrap();
    let run = |integrator| {
        let mut req = drillsim::simulation::RunRequest::from_model(&model);
        req.integrator = integrator;
        req.duration = 20.0;
        req.dt = 2e-4;
        // Two periods of the stick-slip mode (3.7 s) after the ramp.
        req.windows = vec![drillsim::output::Window { t0: 12.6, t1: 20.0 }];
        drillsim::simulation::simulate(&model, &req).unwrap()
    };
    let d = run(drillsim::case::IntegratorKind::Dopri45);
    let c = run(drillsim::case::IntegratorKind::Central);
    let (dm, cm) = (d.windows[0].bit_speed.mean, c.windows[0].bit_speed.mean);
    println!("mean bit speed over 12.6–20 s: dopri45 {dm:.5}, central {cm:.5} rad/s");
    assert!((dm - cm).abs() < 2e-3 * cm, "{dm} vs {cm}");
    assert!((dm - 20.0).abs() < 0.02 * 20.0, "{dm}");
    let times = d.series.column("time_s").unwrap();
    let top_d = d.series.column("top_speed_rad_s").unwrap();
    let top_c = c.series.column("top_speed_rad_s").unwrap();
    for (k, &t) in times.iter().enumerate() {
        if (2.0..=8.0).contains(&t) {
            assert!(
                (top_d[k] - top_c[k]).abs() < 0.01,
                "t = {t}: {} vs {}",
                top_d[k],
                top_c[k]
            );
        }
    }
    // The controller's reference on the ramp is ω_d(t) (its command, docs/model.md §18).
    let dt = 2e-4;
    for step in [10_000u64, 20_000, 25_000, 30_000, 40_000] {
        let t = step as f64 * dt;
        let op = model.schedule.point(model.schedule.index_at_step(step, dt));
        let expected = 15.0 + 1.25 * (t - 2.0).clamp(0.0, 4.0);
        assert!(
            (op.command_voltage - expected).abs() < 1e-9,
            "t = {t}: {}",
            op.command_voltage
        );
    }
}

#[test]
fn mc_prints_field_units_on_request_and_keeps_its_files_si() {
    // Issue 10 item 4 for `mc`: the console line in rpm, klbf, kft·lbf; the files unchanged.
    let dir = tempfile::tempdir().unwrap();
    let number = |line: &str, before: &str| -> f64 {
        line.split(before)
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.trim_end_matches(',').parse().ok())
            .unwrap_or_else(|| panic!("no number after `{before}` in {line}"))
    };
    let mut lines = Vec::new();
    for units in ["si", "field"] {
        let out = dir.path().join(units);
        let o = drillsim(&[
            "mc",
            "--samples",
            "4",
            "--duration",
            "2",
            "--units",
            units,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        let line = text
            .lines()
            .find(|l| l.starts_with("window"))
            .unwrap()
            .to_string();
        lines.push((line, std::fs::read(out.join("stats.csv")).unwrap()));
    }
    let (si, field) = (&lines[0].0, &lines[1].0);
    assert!(field.contains(" rpm") && field.contains(" klbf") && field.contains(" kft·lbf"));
    assert!(
        field.contains(" in, y ") && si.contains(" m, y "),
        "{field}\n{si}"
    );
    assert_eq!(
        lines[0].1, lines[1].1,
        "stats.csv must not depend on --units"
    );
    let rpm = 60.0 / (2.0 * std::f64::consts::PI);
    let (lbf, ft) = (4.4482216152605, 0.3048);
    let pairs = [
        (
            number(si, "bit speed mean "),
            number(field, "bit speed mean "),
            rpm,
        ),
        (
            number(si, "std of bit axial "),
            number(field, "std of bit axial "),
            1.0 / 0.0254,
        ),
        (number(si, " z "), number(field, " z "), 1.0 / 0.0254),
        (
            number(si, "std of WOB "),
            number(field, "std of WOB "),
            1.0 / (1e3 * lbf),
        ),
        (
            number(si, "TOB "),
            number(field, "TOB "),
            1.0 / (1e3 * lbf * ft),
        ),
    ];
    for (s, f, factor) in pairs {
        assert!(
            (f - s * factor).abs() < 1e-3 * f.abs(),
            "{f} vs {s} × {factor}"
        );
    }
}

#[test]
fn the_paper_schemes_step_limit_counts_the_proportional_gain() {
    // k_p is a damper on the top's twist that the paper's forward-Euler velocity feels: its limit
    // 2/λ_max(M⁻¹C) is taken with k_p in C (docs/model.md §18). A stiff gain on a light top drive
    // (J_td = 1 kg·m², k_p = 1e5 N·m·s/rad) binds it; λ_max from a dense eigen-solve in the test.
    let text = paper_with_top(
        "1.0",
        "control = \"pi_speed\"\nkp_nm_s_rad = 1e5\nki_nm_rad = 0.0",
    );
    let model = Model::new(&parse_case("stiff", &text).unwrap().0).unwrap();
    let n = model.n_dofs();
    let mut m = faer::Mat::<f64>::zeros(n, n);
    let mut c = faer::Mat::<f64>::zeros(n, n);
    for (i, j, v) in model.matrices.mass.entries() {
        m[(i, j)] += v;
    }
    for (i, j, v) in model.matrices.damping.entries() {
        c[(i, j)] += v;
    }
    let top = model.dofs.top_theta.unwrap();
    c[(top, top)] += 1e5;
    use faer::linalg::solvers::Solve;
    let mc = m.llt(faer::Side::Lower).unwrap().solve(&c);
    let lambda = mc
        .eigenvalues()
        .unwrap()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let limits = drillsim::solvers::limits(&model, drillsim::case::IntegratorKind::Paper).unwrap();
    println!(
        "λ_max(M⁻¹(C + k_p e eᵀ)) = {lambda:.6e} (dense), {:.6e} (limits)",
        limits.damping_rate_max
    );
    assert!((limits.damping_rate_max - lambda).abs() < 1e-6 * lambda);
    // The paper case's own limit is 2.589e-4 s; this one is far below it, and the run is refused.
    assert!(limits.dt_velocity < 1e-4, "{}", limits.dt_velocity);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("stiff.toml");
    std::fs::write(&path, &text).unwrap();
    let o = drillsim(&[
        "run",
        path.to_str().unwrap(),
        "--duration",
        "0.1",
        "--out",
        dir.path().join("o").to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
