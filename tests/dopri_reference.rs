//! The adaptive reference integrator (`Dopri45`, docs/model.md §12.2) against independent references:
//!
//! - its coefficients against the Runge–Kutta order conditions (order 5 for the propagated
//!   solution, 4 for the embedded one and for the continuous extension);
//! - polynomial solutions it must reproduce exactly;
//! - a damped two-DOF oscillator under harmonic forcing with its closed-form solution: observed
//!   order 5 under step halving (fixed-step mode), local order of the dense output, and the
//!   global error under error control proportional to the tolerance, at samples between steps;
//! - a DC-motor-driven rotor with a voltage step (closed-form piecewise solution): the current
//!   as a state and the restart at a set-point change;
//! - divergence detection;
//! - the paper case (`stick-slip-15.toml`): the paper's own check of its scheme against a
//!   Runge–Kutta solver — bit speed over the first 10 s within 1 % of its range.
//!
//! Measured numbers are printed (`cargo test --release --test dopri_reference -- --nocapture`);
//! the full 80-s runs are `#[ignore]`d tests (`-- --ignored --nocapture`).

use drillsim::forces::top_drive::TopDrive;
use drillsim::linalg::{CsrMatrix, TripletBuilder};
use drillsim::model::{ForceReport, Model};
use drillsim::output::{Window, WindowAccumulator, WindowMetrics};
use drillsim::solvers::dormand_prince::{AdaptiveStats, Dopri45, Tolerances, tableau::*};
use drillsim::solvers::{Divergence, Dynamics, PaperScheme, StepView};
use std::ops::ControlFlow;
use std::time::Instant;

// ---------------------------------------------------------------------------------------------
// Test systems.

fn diagonal(values: &[f64]) -> CsrMatrix {
    let mut b = TripletBuilder::new(values.len());
    for (i, &v) in values.iter().enumerate() {
        b.add(i, i, v);
    }
    b.build()
}

fn dense(rows: &[&[f64]]) -> CsrMatrix {
    let mut b = TripletBuilder::new(rows.len());
    for (i, r) in rows.iter().enumerate() {
        for (j, &v) in r.iter().enumerate() {
            if v != 0.0 {
                b.add(i, j, v);
            }
        }
    }
    b.build()
}

/// What the test systems share: matrices, one set point (or a switch at `switch_time`), names.
struct Matrices {
    m: CsrMatrix,
    k: CsrMatrix,
    c: CsrMatrix,
}

macro_rules! matrices_and_names {
    () => {
        fn mass(&self) -> &CsrMatrix {
            &self.mats.m
        }
        fn stiffness(&self) -> &CsrMatrix {
            &self.mats.k
        }
        fn damping(&self) -> &CsrMatrix {
            &self.mats.c
        }
        fn describe_dof(&self, dof: usize) -> String {
            format!("test DOF {dof}")
        }
    };
}

/// DOF 0 is a clock (`q̈₀ = 0`, `q₀(0) = 0`, `q̇₀(0) = 1`, so `q₀ = t` exactly in every stage);
/// DOF 1 is driven by `F₁ = q₀^p`: `q̇₁ = t^{p+1}/(p+1)`, `q₁ = t^{p+2}/((p+1)(p+2))`.
struct Polynomial {
    mats: Matrices,
    power: i32,
}

impl Polynomial {
    fn new(power: i32) -> Self {
        Self {
            mats: Matrices {
                m: diagonal(&[1.0, 1.0]),
                k: diagonal(&[0.0, 0.0]),
                c: diagonal(&[0.0, 0.0]),
            },
            power,
        }
    }
    fn exact(&self, t: f64) -> (f64, f64) {
        let p = self.power as f64;
        (
            t.powi(self.power + 2) / ((p + 1.0) * (p + 2.0)),
            t.powi(self.power + 1) / (p + 1.0),
        )
    }
}

impl Dynamics for Polynomial {
    matrices_and_names!();
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        None
    }
    fn set_point_at_step(&self, _: u64, _: f64) -> usize {
        0
    }
    fn command_voltage(&self, _: usize) -> f64 {
        0.0
    }
    fn forces(&self, _: usize, q: &[f64], _: &[f64], _: f64, _: f64, f: &mut [f64]) -> ForceReport {
        f[0] = 0.0;
        f[1] = q[0].powi(self.power);
        ForceReport::default()
    }
}

/// Two coupled masses `m` with springs `k` (wall–mass–mass–wall), Rayleigh damping
/// `C = a M + b K`, and a harmonic force `F₀ cos Ωt` on mass 0. The force's time dependence comes
/// from DOF 2, an undamped exciter `q̈₂ + Ω² q₂ = 0` started at `q₂ = 1`, `q̇₂ = 0` (so
/// `q₂ = cos Ωt`), since `forces()` sees only the state.
struct Oscillator {
    mats: Matrices,
    mass: f64,
    spring: f64,
    alpha: f64,
    beta: f64,
    omega_f: f64,
    f0: f64,
}

impl Oscillator {
    fn new() -> Self {
        let (m, k, a, b, w) = (2.0, 3.0, 0.05, 0.02, 1.7);
        let kk = [[2.0 * k, -k], [-k, 2.0 * k]];
        let c = |i: usize, j: usize| a * if i == j { m } else { 0.0 } + b * kk[i][j];
        Self {
            mats: Matrices {
                m: diagonal(&[m, m, 1.0]),
                k: dense(&[
                    &[kk[0][0], kk[0][1], 0.0],
                    &[kk[1][0], kk[1][1], 0.0],
                    &[0.0, 0.0, w * w],
                ]),
                c: dense(&[
                    &[c(0, 0), c(0, 1), 0.0],
                    &[c(1, 0), c(1, 1), 0.0],
                    &[0.0, 0.0, 0.0],
                ]),
            },
            mass: m,
            spring: k,
            alpha: a,
            beta: b,
            omega_f: w,
            f0: 1.0,
        }
    }

    fn initial(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.1, -0.2, 1.0], vec![0.0, 0.3, 0.0])
    }

    /// Exact `(q, q̇)` of the two masses at `t` from `initial()`, by modal superposition:
    /// modes `(1, 1)/√2`, `(1, −1)/√2` with `ω² = k/m, 3k/m`, modal damping `a + b ω²`.
    fn exact(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        let (q0, v0) = self.initial();
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let modes = [
            ([s, s], self.spring / self.mass),
            ([s, -s], 3.0 * self.spring / self.mass),
        ];
        let w = self.omega_f;
        let (mut q, mut v) = ([0.0; 2], [0.0; 2]);
        for (phi, w2) in modes {
            let c = self.alpha + self.beta * w2;
            let g = self.f0 * phi[0] / self.mass;
            let eta0 = phi[0] * q0[0] + phi[1] * q0[1];
            let deta0 = phi[0] * v0[0] + phi[1] * v0[1];
            // Particular: P cos Ωt + Q sin Ωt.
            let d = (w2 - w * w).powi(2) + (c * w).powi(2);
            let (p, qq) = (g * (w2 - w * w) / d, g * c * w / d);
            // Homogeneous: e^{−ct/2} (A cos ω_d t + B sin ω_d t).
            let wd = (w2 - c * c / 4.0).sqrt();
            let a = eta0 - p;
            let b = (deta0 - qq * w + 0.5 * c * a) / wd;
            let e = (-0.5 * c * t).exp();
            let (sn, cs) = (wd * t).sin_cos();
            let eta = e * (a * cs + b * sn) + p * (w * t).cos() + qq * (w * t).sin();
            let deta = e * ((-0.5 * c * a + b * wd) * cs + (-0.5 * c * b - a * wd) * sn)
                - p * w * (w * t).sin()
                + qq * w * (w * t).cos();
            for i in 0..2 {
                q[i] += phi[i] * eta;
                v[i] += phi[i] * deta;
            }
        }
        (q, v)
    }
}

impl Dynamics for Oscillator {
    matrices_and_names!();
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        None
    }
    fn set_point_at_step(&self, _: u64, _: f64) -> usize {
        0
    }
    fn command_voltage(&self, _: usize) -> f64 {
        0.0
    }
    fn forces(&self, _: usize, q: &[f64], _: &[f64], _: f64, _: f64, f: &mut [f64]) -> ForceReport {
        f[0] = self.f0 * q[2];
        f[1] = 0.0;
        f[2] = 0.0;
        ForceReport::default()
    }
}

/// A rotor `J θ̈ + c θ̇ = K_m n I` driven by the DC motor `L İ + R I + K_m n θ̇ = V_c`, with
/// `V_c` stepping from `v[0]` to `v[1]` at `switch_time` (taking effect at the first sample time
/// `t_k ≥ switch_time`, docs/model.md §12.1).
struct Rotor {
    mats: Matrices,
    inertia: f64,
    damping: f64,
    motor: TopDrive,
    voltages: [f64; 2],
    switch_time: f64,
}

impl Rotor {
    fn new() -> Self {
        let (j, c) = (1.0, 0.5);
        Self {
            mats: Matrices {
                m: diagonal(&[j]),
                k: diagonal(&[0.0]),
                c: diagonal(&[c]),
            },
            inertia: j,
            damping: c,
            motor: TopDrive {
                inductance: 0.05,
                resistance: 0.5,
                motor_constant: 0.5,
                gear_ratio: 4.0,
                initial_current: 0.2,
                speed_control: None,
            },
            voltages: [1.0, 3.0],
            switch_time: 0.3037,
        }
    }

    /// Exact `(θ̇, I)` at `t` with the switch at `t_switch`: `x' = A x + b` on each piece,
    /// `x(t) = x_eq + e^{A t}(x(0) − x_eq)` with the 2×2 exponential in closed form.
    fn exact(&self, t: f64, t_switch: f64, omega0: f64) -> (f64, f64) {
        let kt = self.motor.torque_constant();
        let (l, r) = (self.motor.inductance, self.motor.resistance);
        let a = [
            [-self.damping / self.inertia, kt / self.inertia],
            [-kt / l, -r / l],
        ];
        let piece = |x0: [f64; 2], v: f64, tau: f64| -> [f64; 2] {
            // Equilibrium: A x_eq + (0, v/L) = 0.
            let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
            let rhs = [0.0, -v / l];
            let xeq = [
                (rhs[0] * a[1][1] - a[0][1] * rhs[1]) / det,
                (a[0][0] * rhs[1] - a[1][0] * rhs[0]) / det,
            ];
            let tr = a[0][0] + a[1][1];
            let disc = tr * tr / 4.0 - det;
            assert!(disc < 0.0, "the test rotor is underdamped");
            let mu = (-disc).sqrt();
            // e^{Aτ} = e^{trτ/2} [cos μτ I + sin μτ / μ (A − tr/2 I)].
            let (sn, cs) = (mu * tau).sin_cos();
            let e = (0.5 * tr * tau).exp();
            let d = [x0[0] - xeq[0], x0[1] - xeq[1]];
            let mut x = xeq;
            for i in 0..2 {
                for j in 0..2 {
                    let n = a[i][j] - if i == j { 0.5 * tr } else { 0.0 };
                    let eij = e * (if i == j { cs } else { 0.0 } + sn / mu * n);
                    x[i] += eij * d[j];
                }
            }
            x
        };
        let x0 = [omega0, self.motor.initial_current];
        let x = if t <= t_switch {
            piece(x0, self.voltages[0], t)
        } else {
            let xs = piece(x0, self.voltages[0], t_switch);
            piece(xs, self.voltages[1], t - t_switch)
        };
        (x[0], x[1])
    }
}

impl Dynamics for Rotor {
    matrices_and_names!();
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        Some((self.motor, Some(0)))
    }
    fn set_point_at_step(&self, step: u64, dt: f64) -> usize {
        usize::from(step as f64 * dt + 1e-6 * dt >= self.switch_time)
    }
    fn command_voltage(&self, index: usize) -> f64 {
        self.voltages[index]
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
        f[0] = self.motor.torque(current);
        ForceReport {
            motor_torque: f[0],
            ..ForceReport::default()
        }
    }
}

/// `q̈ = 50 q̇` (negative damping): grows like e^{50 t} until it overflows near t ≈ 14 s; or, with
/// `nan_after`, a force that turns NaN once `q` exceeds it.
struct Runaway {
    mats: Matrices,
    nan_after: Option<f64>,
}

impl Runaway {
    fn new(nan_after: Option<f64>) -> Self {
        Self {
            mats: Matrices {
                m: diagonal(&[1.0]),
                k: diagonal(&[0.0]),
                c: diagonal(&[-50.0]),
            },
            nan_after,
        }
    }
}

impl Dynamics for Runaway {
    matrices_and_names!();
    fn motor(&self) -> Option<(TopDrive, Option<usize>)> {
        None
    }
    fn set_point_at_step(&self, _: u64, _: f64) -> usize {
        0
    }
    fn command_voltage(&self, _: usize) -> f64 {
        0.0
    }
    fn forces(&self, _: usize, q: &[f64], _: &[f64], _: f64, _: f64, f: &mut [f64]) -> ForceReport {
        f[0] = match self.nan_after {
            Some(limit) if q[0] > limit => f64::NAN,
            _ => 0.0,
        };
        ForceReport::default()
    }
}

/// Records `(t, q, q̇, I)` of every sample.
#[derive(Default)]
struct Recorder {
    t: Vec<f64>,
    q: Vec<Vec<f64>>,
    v: Vec<Vec<f64>>,
    current: Vec<f64>,
    ops: Vec<usize>,
    steps: Vec<u64>,
}

impl drillsim::solvers::Observer for Recorder {
    fn observe(&mut self, view: &StepView<'_>) -> ControlFlow<()> {
        self.t.push(view.time);
        self.q.push(view.q.to_vec());
        self.v.push(view.q_dot.to_vec());
        self.current.push(view.current);
        self.ops.push(view.operating_point);
        self.steps.push(view.step);
        ControlFlow::Continue(())
    }
}

fn sci(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.3e}")).collect();
    format!("[{}]", parts.join(", "))
}

fn order(e_coarse: f64, e_fine: f64) -> f64 {
    (e_coarse / e_fine).log2()
}

// ---------------------------------------------------------------------------------------------
// Coefficients.

const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [A21, 0.0, 0.0, 0.0, 0.0, 0.0],
    [A31, A32, 0.0, 0.0, 0.0, 0.0],
    [A41, A42, A43, 0.0, 0.0, 0.0],
    [A51, A52, A53, A54, 0.0, 0.0],
    [A61, A62, A63, A64, A65, 0.0],
    [B1, 0.0, B3, B4, B5, B6],
];
const C: [f64; 7] = [0.0, C2, C3, C4, C5, 1.0, 1.0];
const B: [f64; 7] = [B1, 0.0, B3, B4, B5, B6, 0.0];
const E: [f64; 7] = [E1, 0.0, E3, E4, E5, E6, E7];

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-14 * (1.0 + b.abs())
}

fn a_times(v: &[f64]) -> Vec<f64> {
    (0..7)
        .map(|i| (0..6).map(|j| A[i][j] * v[j]).sum())
        .collect()
}

/// `(Φ(w), 1/γ)` for the rooted trees of order ≤ `order` (1, 1, 2, 4, 9 of orders 1..5).
fn tree_conditions(w: &[f64], order: usize) -> Vec<(f64, f64)> {
    let dot = |v: &[f64]| w.iter().zip(v).map(|(x, y)| x * y).sum::<f64>();
    let mul = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(x, y)| x * y).collect::<Vec<f64>>();
    let pw = |p: i32| C.iter().map(|x| x.powi(p)).collect::<Vec<f64>>();
    let ac = a_times(&C);
    let mut list = vec![(dot(&[1.0; 7]), 1.0)];
    if order >= 2 {
        list.push((dot(&C), 1.0 / 2.0));
    }
    if order >= 3 {
        list.push((dot(&pw(2)), 1.0 / 3.0));
        list.push((dot(&ac), 1.0 / 6.0));
    }
    if order >= 4 {
        list.push((dot(&pw(3)), 1.0 / 4.0));
        list.push((dot(&mul(&C, &ac)), 1.0 / 8.0));
        list.push((dot(&a_times(&pw(2))), 1.0 / 12.0));
        list.push((dot(&a_times(&ac)), 1.0 / 24.0));
    }
    if order >= 5 {
        list.push((dot(&pw(4)), 1.0 / 5.0));
        list.push((dot(&mul(&pw(2), &ac)), 1.0 / 10.0));
        list.push((dot(&mul(&C, &a_times(&pw(2)))), 1.0 / 15.0));
        list.push((dot(&mul(&C, &a_times(&ac))), 1.0 / 30.0));
        list.push((dot(&mul(&ac, &ac)), 1.0 / 20.0));
        list.push((dot(&a_times(&pw(3))), 1.0 / 20.0));
        list.push((dot(&a_times(&mul(&C, &ac))), 1.0 / 40.0));
        list.push((dot(&a_times(&a_times(&pw(2)))), 1.0 / 60.0));
        list.push((dot(&a_times(&a_times(&ac))), 1.0 / 120.0));
    }
    list
}

#[test]
fn tableau_rows_sum_to_the_nodes() {
    for (row, c) in A.iter().zip(C) {
        assert!(close(row.iter().sum(), c), "{row:?} vs {c}");
    }
}

/// b satisfies all 17 order conditions up to order 5; b̂ = b − e those up to 4 and not all of 5.
#[test]
fn tableau_order_conditions() {
    for (k, (got, want)) in tree_conditions(&B, 5).into_iter().enumerate() {
        assert!(close(got, want), "b, tree {k}: {got} vs {want}");
    }
    let bhat: Vec<f64> = B.iter().zip(E).map(|(b, e)| b - e).collect();
    let conds = tree_conditions(&bhat, 5);
    for (k, &(got, want)) in conds.iter().take(8).enumerate() {
        assert!(close(got, want), "b̂, tree {k}: {got} vs {want}");
    }
    assert!(conds[8..].iter().any(|&(g, w)| !close(g, w)));
}

/// The continuous extension `y(t + s h) = y + h Σ bᵢ(s) kᵢ` written as weights: the order-4 tree
/// conditions `Φ(b(s)) = s^ρ/γ` hold at every `s`, and `b(1) = b`.
#[test]
fn dense_output_weights_have_order_4() {
    let d = [D1, 0.0, D3, D4, D5, D6, D7];
    let weights = |s: f64| -> Vec<f64> {
        (0..7)
            .map(|i| {
                let r2 = B[i];
                let r3 = f64::from(i == 0) - r2;
                let r4 = r2 - f64::from(i == 6) - r3;
                s * (r2 + (1.0 - s) * (r3 + s * (r4 + (1.0 - s) * d[i])))
            })
            .collect()
    };
    let orders = [1, 2, 3, 3, 4, 4, 4, 4];
    for s in [0.1, 0.25, 0.5, 0.77, 1.0] {
        for (k, ((got, inv_gamma), rho)) in tree_conditions(&weights(s), 4)
            .into_iter()
            .zip(orders)
            .enumerate()
        {
            let want = inv_gamma * s.powi(rho);
            assert!(
                (got - want).abs() < 1e-14,
                "s = {s}, tree {k}: {got} vs {want}"
            );
        }
    }
    for (w, b) in weights(1.0).iter().zip(B) {
        assert!((w - b).abs() < 1e-14);
    }
}

// ---------------------------------------------------------------------------------------------
// Polynomials.

/// Degree-5 solutions are exact at the step points (order 5), any step.
#[test]
fn polynomial_of_degree_5_is_exact_at_steps() {
    let sys = Polynomial::new(3);
    let mut dp = Dopri45::new(&sys).unwrap();
    let h = 0.37;
    let mut rec = Recorder::default();
    dp.run_fixed(&sys, &[0.0, 0.0], &[1.0, 0.0], h, h, 10, &mut rec)
        .unwrap();
    for (k, t) in rec.t.iter().enumerate() {
        let (q, v) = sys.exact(*t);
        assert!((rec.q[k][0] - t).abs() < 1e-13 * (1.0 + t));
        assert!(
            (rec.q[k][1] - q).abs() < 1e-13 * (1.0 + q.abs()),
            "t = {t}: {} vs {q}",
            rec.q[k][1]
        );
        assert!(
            (rec.v[k][1] - v).abs() < 1e-13 * (1.0 + v.abs()),
            "t = {t}: {} vs {v}",
            rec.v[k][1]
        );
    }
}

/// Degree-4 solutions are exact everywhere through the continuous extension (order 4); degree 5
/// is not (so the extension is of order 4 exactly).
#[test]
fn dense_output_is_exact_for_degree_4_only() {
    let h = 0.37;
    let run = |power: i32| -> f64 {
        let sys = Polynomial::new(power);
        let mut dp = Dopri45::new(&sys).unwrap();
        let mut rec = Recorder::default();
        dp.run_fixed(&sys, &[0.0, 0.0], &[1.0, 0.0], h, 0.05, 74, &mut rec)
            .unwrap();
        let mut worst: f64 = 0.0;
        for (k, t) in rec.t.iter().enumerate() {
            let (q, v) = sys.exact(*t);
            worst = worst
                .max((rec.q[k][1] - q).abs() / (1.0 + q.abs()))
                .max((rec.v[k][1] - v).abs() / (1.0 + v.abs()));
        }
        worst
    };
    let e4 = run(2);
    let e5 = run(3);
    assert!(e4 < 1e-13, "degree 4 through the dense output: {e4:e}");
    assert!(
        e5 > 1e-6,
        "degree 5 should show the O(h⁵) interpolation error: {e5:e}"
    );
}

// ---------------------------------------------------------------------------------------------
// The oscillator.

/// Largest error of the two masses' q and q̇ over the recorded samples.
fn oscillator_error(sys: &Oscillator, rec: &Recorder) -> f64 {
    let mut worst: f64 = 0.0;
    for (k, &t) in rec.t.iter().enumerate() {
        let (q, v) = sys.exact(t);
        for i in 0..2 {
            worst = worst
                .max((rec.q[k][i] - q[i]).abs())
                .max((rec.v[k][i] - v[i]).abs());
        }
    }
    worst
}

#[test]
fn the_exact_oscillator_solution_satisfies_its_equations() {
    // Guards the reference itself: the closed form starts at the initial state and satisfies
    // M q̈ + C q̇ + K q = F (by central differences of the exact q̇).
    let sys = Oscillator::new();
    let (q0, v0) = sys.initial();
    let (q, v) = sys.exact(0.0);
    for i in 0..2 {
        assert!((q[i] - q0[i]).abs() < 1e-14 && (v[i] - v0[i]).abs() < 1e-14);
    }
    let (k, c) = (&sys.mats.k, &sys.mats.c);
    for t in [0.3, 2.0, 7.1] {
        let e = 1e-5;
        let (q, v) = sys.exact(t);
        let (_, vp) = sys.exact(t + e);
        let (_, vm) = sys.exact(t - e);
        for i in 0..2 {
            let acc = (vp[i] - vm[i]) / (2.0 * e);
            let f = if i == 0 {
                sys.f0 * (sys.omega_f * t).cos()
            } else {
                0.0
            };
            let mut r = sys.mass * acc - f;
            for j in 0..2 {
                r += c.get(i, j) * v[j] + k.get(i, j) * q[j];
            }
            assert!(r.abs() < 1e-8, "residual {r:e} at t = {t}");
        }
    }
}

/// Fixed steps h, h/2, h/4, h/8 over 10 s: observed order of the global error ≈ 5.
#[test]
fn observed_order_is_5_under_step_halving() {
    let sys = Oscillator::new();
    let (q0, v0) = sys.initial();
    let t_end: f64 = 10.0;
    let mut errors = Vec::new();
    for h in [0.2, 0.1, 0.05, 0.025] {
        let mut dp = Dopri45::new(&sys).unwrap();
        let mut rec = Recorder::default();
        let n = (t_end / h).round() as u64;
        let stats = dp.run_fixed(&sys, &q0, &v0, h, h, n, &mut rec).unwrap();
        assert_eq!(stats.accepted, n);
        assert_eq!(stats.rejected, 0);
        errors.push(oscillator_error(&sys, &rec));
    }
    let orders: Vec<f64> = errors.windows(2).map(|w| order(w[0], w[1])).collect();
    eprintln!(
        "fixed-step global errors {}, observed orders {orders:.3?}",
        sci(&errors)
    );
    for p in &orders {
        assert!(
            (4.5..5.5).contains(p),
            "observed order {p} (errors {})",
            sci(&errors)
        );
    }
}

/// One step from the exact state: the error at the midpoint (continuous extension, local order
/// p* + 1 = 5) and at the end (local order p + 1 = 6).
#[test]
fn dense_output_local_order_is_4() {
    let sys = Oscillator::new();
    let (q0, v0) = sys.initial();
    let mut mid = Vec::new();
    let mut end = Vec::new();
    for h in [0.4, 0.2, 0.1, 0.05] {
        let mut dp = Dopri45::new(&sys).unwrap();
        let mut rec = Recorder::default();
        dp.run_fixed(&sys, &q0, &v0, h, 0.5 * h, 2, &mut rec)
            .unwrap();
        assert_eq!(rec.t.len(), 3);
        let err_at = |k: usize| {
            let (q, v) = sys.exact(rec.t[k]);
            (0..2)
                .map(|i| (rec.q[k][i] - q[i]).abs().max((rec.v[k][i] - v[i]).abs()))
                .fold(0.0, f64::max)
        };
        mid.push(err_at(1));
        end.push(err_at(2));
    }
    let p_mid: Vec<f64> = mid.windows(2).map(|w| order(w[0], w[1])).collect();
    let p_end: Vec<f64> = end.windows(2).map(|w| order(w[0], w[1])).collect();
    eprintln!(
        "one step: midpoint errors {} (local orders {p_mid:.3?}), end {} ({p_end:.3?})",
        sci(&mid),
        sci(&end)
    );
    for p in &p_mid {
        assert!((4.5..5.6).contains(p), "dense-output local order {p}");
    }
    for p in &p_end {
        assert!((5.5..6.6).contains(p), "step local order {p}");
    }
}

/// Under error control the global error at the samples — nearly all between steps, through the
/// continuous extension — falls in proportion to the tolerance and stays within a modest factor
/// of it.
#[test]
fn adaptive_error_follows_the_tolerance() {
    let sys = Oscillator::new();
    let (q0, v0) = sys.initial();
    let (sample_dt, n) = (0.01, 1000);
    let mut results: Vec<(f64, f64, AdaptiveStats)> = Vec::new();
    for tol in [1e-4, 1e-6, 1e-8, 1e-10] {
        let mut dp = Dopri45::new(&sys).unwrap();
        let mut rec = Recorder::default();
        let stats = dp
            .run(
                &sys,
                &q0,
                &v0,
                sample_dt,
                n,
                Tolerances {
                    rtol: tol,
                    atol: tol,
                },
                &mut rec,
            )
            .unwrap();
        assert_eq!(rec.t.len(), n as usize + 1);
        for (k, &t) in rec.t.iter().enumerate() {
            assert_eq!(t, k as f64 * sample_dt);
            assert_eq!(rec.steps[k], k as u64);
        }
        results.push((tol, oscillator_error(&sys, &rec), stats));
    }
    for (tol, err, s) in &results {
        eprintln!(
            "tol {tol:.0e}: max sample error {err:.3e} ({:.2} × tol), {} accepted, {} rejected, {} f-evals, h in [{:.3e}, {:.3e}]",
            err / tol,
            s.accepted,
            s.rejected,
            s.f_evals,
            s.min_step,
            s.max_step
        );
        // Samples far outnumber steps: the error is the dense output's.
        assert!(s.accepted < 500, "{s:?}");
        assert!(*err < 30.0 * tol, "error {err:e} at tolerance {tol:e}");
    }
    for w in results.windows(2) {
        let ratio = w[0].1 / w[1].1;
        assert!(
            (20.0..500.0).contains(&ratio),
            "100× tighter tolerance reduced the error {ratio:.1}×"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Motor current and set-point changes.

#[test]
fn motor_current_and_a_voltage_step_match_the_closed_form() {
    let sys = Rotor::new();
    let (sample_dt, n) = (0.01, 200);
    // The switch at 0.3037 s takes effect at the first sample time ≥ it: 0.31 s.
    let t_switch = 0.31;
    let omega0 = 0.7;
    let mut dp = Dopri45::new(&sys).unwrap();
    assert_eq!(dp.dim(), 3);
    let mut rec = Recorder::default();
    let stats = dp
        .run(
            &sys,
            &[0.0],
            &[omega0],
            sample_dt,
            n,
            Tolerances {
                rtol: 1e-9,
                atol: 1e-12,
            },
            &mut rec,
        )
        .unwrap();
    assert_eq!(rec.current[0], sys.motor.initial_current);
    let mut worst: f64 = 0.0;
    for (k, &t) in rec.t.iter().enumerate() {
        assert_eq!(rec.ops[k], usize::from(k >= 31), "set point at sample {k}");
        let (w, i) = sys.exact(t, t_switch, omega0);
        worst = worst
            .max((rec.v[k][0] - w).abs() / (1.0 + w.abs()))
            .max((rec.current[k] - i).abs() / (1.0 + i.abs()));
    }
    eprintln!("rotor with a voltage step: max relative error {worst:.3e}, {stats:?}");
    assert!(worst < 1e-7, "max relative error {worst:e}");

    // Integrating across the change instead of stopping at it is visibly wrong: the same
    // tolerance with the switch placed at the true t_s = 0.3037 s differs by far more.
    let (w_wrong, _) = sys.exact(0.5, sys.switch_time, omega0);
    let (w_right, _) = sys.exact(0.5, t_switch, omega0);
    assert!((w_wrong - w_right).abs() > 1e3 * worst);
}

// ---------------------------------------------------------------------------------------------
// Divergence.

#[test]
fn exponential_growth_ends_in_divergence_not_a_hang() {
    let sys = Runaway::new(None);
    let mut dp = Dopri45::new(&sys).unwrap();
    let start = Instant::now();
    let err: Divergence = dp
        .run(
            &sys,
            &[0.0],
            &[1.0],
            0.01,
            2000,
            Tolerances {
                rtol: 1e-6,
                atol: 1e-9,
            },
            &mut |_: &StepView<'_>| ControlFlow::Continue(()),
        )
        .unwrap_err();
    eprintln!("{err} ({:.3} s)", start.elapsed().as_secs_f64());
    // q̈ = 50 e^{50 t} overflows f64 near t = (709.8 − ln 50) / 50 ≈ 14.1 s.
    assert!((13.0..15.0).contains(&err.time), "{err}");
    assert!(err.what.contains("test DOF 0"), "{err}");
    assert_eq!(err.step, (err.time / 0.01).floor() as u64);
    assert!(start.elapsed().as_secs_f64() < 5.0);
}

#[test]
fn a_nan_force_ends_in_divergence_naming_the_dof() {
    let sys = Runaway::new(Some(10.0));
    for fixed in [false, true] {
        let mut dp = Dopri45::new(&sys).unwrap();
        let mut observe = |_: &StepView<'_>| ControlFlow::Continue(());
        let tol = Tolerances {
            rtol: 1e-6,
            atol: 1e-9,
        };
        let err = if fixed {
            dp.run_fixed(&sys, &[0.0], &[1.0], 1e-3, 0.01, 200, &mut observe)
        } else {
            dp.run(&sys, &[0.0], &[1.0], 0.01, 200, tol, &mut observe)
        }
        .unwrap_err();
        eprintln!("fixed = {fixed}: {err}");
        // q = (e^{50t} − 1)/50 passes 10 at t = ln(501)/50 ≈ 0.1243 s.
        assert!((0.12..0.13).contains(&err.time), "{err}");
        assert!(err.what.contains("test DOF 0"), "{err}");
    }
}

#[test]
fn observer_can_stop_the_run() {
    let sys = Oscillator::new();
    let (q0, v0) = sys.initial();
    let mut dp = Dopri45::new(&sys).unwrap();
    let mut seen = 0;
    let stats = dp
        .run(
            &sys,
            &q0,
            &v0,
            0.01,
            1000,
            Tolerances {
                rtol: 1e-8,
                atol: 1e-8,
            },
            &mut |v: &StepView<'_>| {
                seen += 1;
                if v.step == 250 {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            },
        )
        .unwrap();
    assert!(stats.stopped_early);
    assert_eq!(seen, 251);
}

// ---------------------------------------------------------------------------------------------
// The paper case.

fn paper_model(name: &str) -> Model {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/qiu-yang-2013")
        .join(name);
    let text = std::fs::read_to_string(path).expect("example exists");
    let case = drillsim::case::parse_case(name, &text)
        .expect("example parses")
        .0;
    Model::new(&case).expect("model builds")
}

fn initial_state(model: &Model) -> (Vec<f64>, Vec<f64>) {
    let q0 = drillsim::solvers::solve_static(model, model.schedule.initial())
        .expect("static state")
        .q0;
    (q0, drillsim::simulation::initial_velocity(model))
}

/// What a paper-case run records: the bit speed at every sample and the window metrics.
struct PaperCaseRun {
    bit_speed: Vec<f64>,
    windows: Vec<WindowMetrics>,
    stats: Option<AdaptiveStats>,
    wall_s: f64,
}

/// Observer recording the bit speed and feeding window accumulators.
fn recording_observer<'a>(
    model: &'a Model,
    speed: &'a mut Vec<f64>,
    accs: &'a mut [WindowAccumulator],
) -> impl FnMut(&StepView<'_>) -> ControlFlow<()> + 'a {
    let dofs = model.dofs;
    move |v: &StepView<'_>| {
        speed.push(v.q_dot[dofs.bit_theta]);
        let lat = dofs.bit_lateral_displacement(v.q);
        for a in accs.iter_mut() {
            a.push(
                v.time,
                v.q_dot[dofs.bit_theta],
                v.forces.wob,
                v.forces.tob,
                || lat,
            );
        }
        ControlFlow::Continue(())
    }
}

fn finish_windows(model: &Model, accs: &[WindowAccumulator]) -> Vec<WindowMetrics> {
    accs.iter()
        .map(|a| a.finish(model.schedule.at(a.window().t1).desired_speed))
        .collect()
}

/// The paper scheme with step `dt`, observed at every step.
fn paper_run(model: &Model, duration: f64, dt: f64, windows: &[Window]) -> PaperCaseRun {
    let (q0, v0) = initial_state(model);
    let mut accs: Vec<WindowAccumulator> = windows
        .iter()
        .map(|&w| WindowAccumulator::new(w, dt))
        .collect();
    let mut speed = Vec::new();
    let start = Instant::now();
    PaperScheme::new(model, dt)
        .unwrap()
        .run(
            model,
            &q0,
            &v0,
            (duration / dt).round() as u64,
            &mut drillsim::solvers::NoNoise,
            &mut recording_observer(model, &mut speed, &mut accs),
        )
        .expect("the paper scheme completes");
    let wall_s = start.elapsed().as_secs_f64();
    PaperCaseRun {
        bit_speed: speed,
        windows: finish_windows(model, &accs),
        stats: None,
        wall_s,
    }
}

/// The reference, sampled every `sample_dt`.
fn reference_run(
    model: &Model,
    duration: f64,
    sample_dt: f64,
    tol: Tolerances,
    windows: &[Window],
) -> PaperCaseRun {
    let (q0, v0) = initial_state(model);
    let mut accs: Vec<WindowAccumulator> = windows
        .iter()
        .map(|&w| WindowAccumulator::new(w, sample_dt))
        .collect();
    let mut speed = Vec::new();
    let start = Instant::now();
    let stats = Dopri45::new(model)
        .unwrap()
        .run(
            model,
            &q0,
            &v0,
            sample_dt,
            (duration / sample_dt).round() as u64,
            tol,
            &mut recording_observer(model, &mut speed, &mut accs),
        )
        .expect("the reference run completes");
    let wall_s = start.elapsed().as_secs_f64();
    PaperCaseRun {
        bit_speed: speed,
        windows: finish_windows(model, &accs),
        stats: Some(stats),
        wall_s,
    }
}

fn describe(r: &PaperCaseRun) -> String {
    let s = r.stats.expect("a reference run");
    format!(
        "{} accepted / {} rejected steps, {} f-evals, h in [{:.3e}, {:.3e}] s, {:.2} s wall",
        s.accepted, s.rejected, s.f_evals, s.min_step, s.max_step, r.wall_s
    )
}

/// Largest |a − b| over the samples with index ≡ 0 mod `every`, relative to the range of `b`,
/// and where.
fn deviation(a: &[f64], b: &[f64], every: usize) -> (f64, f64, usize) {
    assert_eq!(a.len(), b.len());
    let range = b.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - b.iter().cloned().fold(f64::INFINITY, f64::min);
    let (mut worst, mut at) = (0.0, 0);
    for (k, (x, y)) in a.iter().zip(b).enumerate().step_by(every) {
        let d = (x - y).abs();
        if d > worst {
            worst = d;
            at = k;
        }
    }
    (worst / range, range, at)
}

/// The tolerances of the reference runs.
const PAPER_TOL: Tolerances = Tolerances {
    rtol: 1e-6,
    atol: 1e-9,
};
const TIGHT_TOL: Tolerances = Tolerances {
    rtol: 1e-8,
    atol: 1e-11,
};

/// The paper's verification of its scheme against a Runge–Kutta solver: bit speed over the
/// first 10 s within 1 % of its range at every output time (0.01 s; also reported at every
/// 2e-4-s step). Also: the reference is converged (a 100× tighter tolerance moves it by far
/// less), and the deviation is the paper scheme's own error (it shrinks when Δt is halved).
fn check_first_10_s(name: &str) {
    let model = paper_model(name);
    let dt = 2e-4;
    let paper = paper_run(&model, 10.0, dt, &[]);
    let r = reference_run(&model, 10.0, dt, PAPER_TOL, &[]);
    let (dev_out, range, at_out) = deviation(&r.bit_speed, &paper.bit_speed, 50);
    let (dev_all, _, at_all) = deviation(&r.bit_speed, &paper.bit_speed, 1);
    eprintln!(
        "{name}, first 10 s: bit-speed range {range:.3} rad/s; reference (rtol {:e}, atol {:e}) vs \
         paper scheme (Δt = 2e-4 s): max deviation {:.3} % of the range at the 0.01-s output times \
         (t = {:.2} s), {:.3} % at every 2e-4-s step (t = {:.4} s)\n  reference: {}; paper scheme \
         {:.2} s wall",
        PAPER_TOL.rtol,
        PAPER_TOL.atol,
        100.0 * dev_out,
        at_out as f64 * dt,
        100.0 * dev_all,
        at_all as f64 * dt,
        describe(&r),
        paper.wall_s,
    );
    assert!(
        dev_out < 0.01,
        "{name}: bit speed deviates {:.3} % of its range",
        100.0 * dev_out
    );
    assert!(r.wall_s < 60.0, "10 s took {:.1} s", r.wall_s);

    // The reference is converged: tightening its tolerance 100× changes it by much less.
    let tight = reference_run(&model, 10.0, dt, TIGHT_TOL, &[]);
    let (dev_tight, _, _) = deviation(&r.bit_speed, &tight.bit_speed, 1);
    eprintln!(
        "  rtol {:e} vs {:e}: max difference {:.2e} % of the range; tight run: {}",
        PAPER_TOL.rtol,
        TIGHT_TOL.rtol,
        100.0 * dev_tight,
        describe(&tight)
    );
    assert!(
        dev_tight < 0.05 * dev_all,
        "reference not converged: {dev_tight:e}"
    );

    // The deviation is the paper scheme's discretization error: it falls with Δt.
    let half = paper_run(&model, 10.0, 0.5 * dt, &[]);
    let half_speed: Vec<f64> = half.bit_speed.iter().step_by(2).copied().collect();
    let (dev_half, _, _) = deviation(&half_speed, &tight.bit_speed, 1);
    let (dev_paper, _, _) = deviation(&paper.bit_speed, &tight.bit_speed, 1);
    eprintln!(
        "  paper scheme vs tight reference: {:.3} % at Δt = 2e-4 s, {:.3} % at Δt = 1e-4 s \
         (ratio {:.2})",
        100.0 * dev_paper,
        100.0 * dev_half,
        dev_paper / dev_half
    );
    assert!(dev_half < 0.75 * dev_paper);
}

#[test]
fn paper_case_first_10_s_agrees_with_the_paper_scheme() {
    check_first_10_s("stick-slip-15.toml");
}

#[test]
fn steady_case_first_10_s_agrees_with_the_paper_scheme() {
    check_first_10_s("steady-30.toml");
}

/// The full 80-s case (with its set-point switch, if any): wall time, steps, and the window
/// metrics over 40–80 s and 60–80 s against the paper scheme's (and against a reference at a
/// 100× tighter tolerance, for the reference's own uncertainty); with `within`, every metric
/// must agree with the paper scheme's to that relative difference.
fn full_run(name: &str, within: Option<f64>) {
    let model = paper_model(name);
    let windows = [Window { t0: 40.0, t1: 80.0 }, Window { t0: 60.0, t1: 80.0 }];
    let r = reference_run(&model, 80.0, 2e-4, PAPER_TOL, &windows);
    eprintln!("{name}, 80 s, rtol {:e}: {}", PAPER_TOL.rtol, describe(&r));
    let tight = reference_run(&model, 80.0, 2e-4, TIGHT_TOL, &windows);
    eprintln!(
        "{name}, 80 s, rtol {:e}: {}",
        TIGHT_TOL.rtol,
        describe(&tight)
    );
    let paper = paper_run(&model, 80.0, 2e-4, &windows);
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1e-300);
    for ((a, t), p) in r.windows.iter().zip(&tight.windows).zip(&paper.windows) {
        eprintln!(
            "  window {}–{} s: relative difference reference − paper scheme (reference rtol 1e-6 − 1e-8)",
            a.t0, a.t1
        );
        let rows = [
            (
                "bit speed min",
                a.bit_speed.min,
                t.bit_speed.min,
                p.bit_speed.min,
            ),
            (
                "bit speed max",
                a.bit_speed.max,
                t.bit_speed.max,
                p.bit_speed.max,
            ),
            (
                "bit speed mean",
                a.bit_speed.mean,
                t.bit_speed.mean,
                p.bit_speed.mean,
            ),
            ("SSI", a.ssi.unwrap(), t.ssi.unwrap(), p.ssi.unwrap()),
            (
                "period",
                a.period_s.unwrap_or(f64::NAN),
                t.period_s.unwrap_or(f64::NAN),
                p.period_s.unwrap_or(f64::NAN),
            ),
            ("WOB min", a.wob.min, t.wob.min, p.wob.min),
            ("WOB max", a.wob.max, t.wob.max, p.wob.max),
            ("WOB mean", a.wob.mean, t.wob.mean, p.wob.mean),
            ("TOB mean", a.tob.mean, t.tob.mean, p.tob.mean),
            (
                "max lateral",
                a.max_lateral_m,
                t.max_lateral_m,
                p.max_lateral_m,
            ),
        ];
        for (what, a, t, p) in rows {
            eprintln!(
                "  {what:>15}: {a:.6e} vs {p:.6e}: {:.2e} ({:.2e})",
                rel(a, p),
                rel(a, t)
            );
        }
        assert_eq!(a.stick_slip, p.stick_slip);
        if let Some(limit) = within {
            for (what, a, _, p) in rows {
                assert!(rel(a, p) < limit, "{what}: {a:e} vs {p:e}");
            }
        }
    }
    assert!(r.wall_s < 300.0, "80 s took {:.1} s", r.wall_s);
}

#[test]
#[ignore = "full 80-s runs (about 20 s in all); run with --ignored"]
fn full_80_s_stick_slip_15() {
    full_run("stick-slip-15.toml", Some(0.01));
}

#[test]
#[ignore = "full 80-s runs (about 20 s in all); run with --ignored"]
fn full_80_s_steady_30() {
    full_run("steady-30.toml", Some(0.01));
}

#[test]
#[ignore = "full 80-s runs (about 20 s in all); run with --ignored"]
fn full_80_s_speed_up_30() {
    // The paper scheme is off by at most 1.1 % here (SSI, 40–80 s; measured 2026-12-25).
    full_run("speed-up-30.toml", Some(0.02));
}

#[test]
#[ignore = "full 80-s runs (about 20 s in all); run with --ignored"]
fn full_80_s_hook_load_0_8() {
    // After the hook load rises at 40 s the string leaves stick-slip slowly and its extremes are
    // the most sensitive figures: the paper scheme (first order in its velocity) is off by 7.4 %
    // on the least bit speed of 60–80 s, 2.8 % on its SSI and 2.5 % on the lateral maximum, and
    // by under 1.2 % on everything else (measured 2026-12-25; the two references agree to 1e-7).
    full_run("hook-load-0.8.toml", Some(0.1));
}

#[test]
fn tolerances_are_validated() {
    let t = |rtol, atol| Tolerances { rtol, atol }.validate();
    assert!(t(1e-6, 1e-9).is_ok());
    assert!(t(0.0, 1e-9).is_ok());
    assert!(Tolerances::default().validate().is_ok());
    for (rtol, atol) in [
        (1e-6, 0.0),
        (-1e-6, 1e-9),
        (1e-6, f64::NAN),
        (f64::INFINITY, 1e-9),
        (1e-16, 1e-9),
    ] {
        assert!(t(rtol, atol).is_err(), "rtol {rtol}, atol {atol}");
    }
}
