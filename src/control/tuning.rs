//! Soft-torque tuning of the PI speed controller and the linear stability of the torsional chain
//! (docs/model.md §18).
//!
//! - [`impedance`]: the torsional impedance `ζ = J_p √(G ρ)` of the top section;
//! - [`stick_slip_frequency`]: `ω_s`, the first torsional natural frequency with the top's twist
//!   fixed (the modal solver of §4 on the torsional DOFs below the top);
//! - [`tune`]: `k_p = F ζ`, `k_i = ω_s² J_td`;
//! - [`reflection_coefficient`]: a torsional wave meeting the top, whose impedance is
//!   `Z(iω) = k_p + i (ω J_td − k_i / ω)`, reflects with `r = (ζ − Z) / (ζ + Z)`;
//! - [`linear_stability`]: the eigenvalues of the torsional chain linearised at an operating point:
//!   the bit law's slope `∂TOB/∂φ̇ = WOB_static r_b μ'(ω_d)` as a damper on the bit, the stabilizer
//!   friction's slope `2 μ_w R_w m_s e ω_d` on each rubbing stabilizer, the top drive as a damper
//!   `k_p` and spring `k_i` on the top (or the DC motor with its current as a state). The largest
//!   real part is the growth rate of the stick-slip mode. Axial–torsional coupling through the
//!   formation surface and wall contact (the string at rest laterally is not in contact) are left
//!   out.

use crate::fe::Dof;
use crate::forces::top_drive::TopDrive;
use crate::model::Model;
use crate::operation::OperatingPoint;
use crate::solvers::modal::{ModalError, generalized_eigen};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

/// Torsional impedance `ζ = J_p √(G ρ)` of the top section of the model [N·m·s/rad].
pub fn impedance(model: &Model) -> f64 {
    let case = &model.case;
    let s = &case.sections[0];
    let mat = &case.materials[&s.material];
    let jp =
        std::f64::consts::PI / 32.0 * (s.outer_diameter_m.powi(4) - s.inner_diameter_m.powi(4));
    jp * (mat.shear_modulus_pa * mat.density_kg_m3).sqrt()
}

/// The model's torsional (`θu`) DOFs, top to bottom.
fn torsional_dofs(model: &Model) -> Vec<usize> {
    (0..model.n_dofs())
        .filter(|&d| model.mesh.dof_owner[d].1 == Dof::ThetaU)
        .collect()
}

/// `ω_s`: the first torsional natural frequency with the top's twist fixed [rad/s] (the bit free
/// in torsion; the top-drive inertia, on the fixed top, plays no part).
pub fn stick_slip_frequency(model: &Model) -> Result<f64, ModalError> {
    let mut dofs = torsional_dofs(model);
    if let Some(top) = model.dofs.top_theta {
        dofs.retain(|&d| d != top);
    }
    let k = model.matrices.stiffness.principal_submatrix(&dofs);
    let m = model.matrices.mass.principal_submatrix(&dofs);
    let eig = generalized_eigen(&k, &m, false)?;
    let lambda = eig.values.first().copied().unwrap_or(f64::NAN);
    if !(lambda > 0.0) || !lambda.is_finite() {
        return Err(ModalError::NotFinite {
            what: "ω_s² of the first torsional mode with the top fixed".to_string(),
            value: lambda,
        });
    }
    Ok(lambda.sqrt())
}

/// The soft-torque gains of a model (docs/model.md §18).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tuning {
    /// `ζ = J_p √(G ρ)` of the top section [N·m·s/rad].
    pub impedance: f64,
    /// `ω_s` [rad/s].
    pub omega_s: f64,
    /// The factor `F` of `k_p = F ζ`.
    pub factor: f64,
    /// Top-drive inertia `J_td` [kg·m²].
    pub inertia: f64,
    /// `k_p = F ζ` [N·m·s/rad].
    pub kp: f64,
    /// `k_i = ω_s² J_td` [N·m/rad].
    pub ki: f64,
}

/// `k_p = F ζ`, `k_i = ω_s² J_td` for the model's string and top-drive inertia `inertia`.
pub fn tune(model: &Model, factor: f64, inertia: f64) -> Result<Tuning, ModalError> {
    let impedance = impedance(model);
    let omega_s = stick_slip_frequency(model)?;
    Ok(Tuning {
        impedance,
        omega_s,
        factor,
        inertia,
        kp: factor * impedance,
        ki: omega_s * omega_s * inertia,
    })
}

/// Magnitude of the reflection coefficient `|(ζ − Z)/(ζ + Z)|` of a torsional wave of frequency
/// `omega` meeting a top of impedance `Z = k_p + i (ω J_td − k_i / ω)` on a pipe of impedance `ζ`.
pub fn reflection_coefficient(zeta: f64, kp: f64, ki: f64, inertia: f64, omega: f64) -> f64 {
    let x = omega * inertia - ki / omega;
    let num = ((zeta - kp).powi(2) + x * x).sqrt();
    let den = ((zeta + kp).powi(2) + x * x).sqrt();
    num / den
}

/// How the top drive enters the linearised chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TopLaw {
    /// PI speed control: a damper `kp` and a spring `ki` on the top `θu` (the model's mass matrix
    /// holds `J_td`).
    Pi {
        /// `k_p` [N·m·s/rad].
        kp: f64,
        /// `k_i` [N·m/rad].
        ki: f64,
    },
    /// The DC motor of docs/model.md §9, its current one more state.
    Motor(TopDrive),
}

/// The linearised torsional chain's eigenvalues and its least stable one.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LinearStability {
    /// Largest real part of the eigenvalues, rigid-body ones (|λ| ≈ 0) left out [1/s]: the growth
    /// rate of the least stable mode (> 0: unstable).
    pub growth_rate: f64,
    /// Its angular frequency |Im λ| [rad/s].
    pub frequency: f64,
    /// The bit law's slope `∂TOB/∂φ̇` at the operating point [N·m·s/rad].
    pub bit_slope: f64,
    /// The stabilizers' friction slope, summed [N·m·s/rad].
    pub stabilizer_slope: f64,
}

/// Eigenvalues of the torsional chain of `model` linearised at operating point `op` with the top
/// drive `top` (docs/model.md §18).
pub fn linear_stability(
    model: &Model,
    op: &OperatingPoint,
    top_law: TopLaw,
) -> Result<LinearStability, ModalError> {
    let dofs = torsional_dofs(model);
    let n = dofs.len();
    let pos = |d: usize| dofs.iter().position(|&x| x == d);
    let (m_s, k_s, c_s) = (
        model.matrices.mass.principal_submatrix(&dofs),
        model.matrices.stiffness.principal_submatrix(&dofs),
        model.matrices.damping.principal_submatrix(&dofs),
    );
    let dense = |a: &crate::linalg::CsrMatrix| {
        let mut x = Mat::<f64>::zeros(n, n);
        for (i, j, v) in a.entries() {
            x[(i, j)] += v;
        }
        x
    };
    let (m, mut k, mut c) = (dense(&m_s), dense(&k_s), dense(&c_s));
    let omega = op.desired_speed;
    // The bit law's slope: −TOB linearised is −(WOB r_b μ'(ω_d)) δφ̇, a damper.
    let bit_slope = if op.off_bottom {
        0.0
    } else {
        op.static_wob * model.bit.radius * model.bit.friction_slope(omega)
    };
    let b = pos(model.dofs.bit_theta).expect("the bit has a torsional DOF");
    c[(b, b)] += bit_slope;
    // Rubbing stabilizers: T = −μ_w R_w m_s e θ̇² sign θ̇, slope 2 μ_w R_w m_s e |ω_d|.
    let mut stabilizer_slope = 0.0;
    for s in model.unbalances.iter().filter(|s| s.wall_contact) {
        let slope =
            2.0 * model.wall.friction * model.wall.radius * s.mass * s.eccentricity * omega.abs();
        if let Some(p) = pos(s.dofs.theta) {
            c[(p, p)] += slope;
            stabilizer_slope += slope;
        }
    }
    let top = model.dofs.top_theta.and_then(pos);
    let mut motor = None;
    match top_law {
        TopLaw::Pi { kp, ki } => {
            if let Some(t) = top {
                c[(t, t)] += kp;
                k[(t, t)] += ki;
            }
        }
        TopLaw::Motor(td) => motor = Some(td),
    }
    // First-order form x = (θ, θ̇[, I]): ẋ = A x with M θ̈ = −K θ − C θ̇ (+ K_m n I e_top).
    let dim = 2 * n + usize::from(motor.is_some());
    let llt = m
        .llt(Side::Lower)
        .map_err(|_| ModalError::MassNotPositiveDefinite)?;
    let mk = llt.solve(&k);
    let mc = llt.solve(&c);
    let mut a = Mat::<f64>::zeros(dim, dim);
    for i in 0..n {
        a[(i, n + i)] = 1.0;
        for j in 0..n {
            a[(n + i, j)] = -mk[(i, j)];
            a[(n + i, n + j)] = -mc[(i, j)];
        }
    }
    if let Some(td) = motor {
        let km = td.torque_constant();
        if let Some(t) = top {
            let mut e = Mat::<f64>::zeros(n, 1);
            e[(t, 0)] = km;
            let me = llt.solve(&e);
            for i in 0..n {
                a[(n + i, 2 * n)] = me[(i, 0)];
            }
            a[(2 * n, n + t)] = -km / td.inductance;
        }
        a[(2 * n, 2 * n)] = -td.resistance / td.inductance;
    }
    let values = a.eigenvalues().map_err(|_| ModalError::NoConvergence)?;
    // Rigid-body eigenvalues (a free top without a spring) are 0 to rounding: left out.
    let scale = values.iter().map(|z| z.norm()).fold(0.0, f64::max);
    let mut best: Option<(f64, f64)> = None;
    for z in &values {
        if z.norm() <= 1e-9 * scale.max(1.0) {
            continue;
        }
        if best.is_none_or(|(re, _)| z.re > re) {
            best = Some((z.re, z.im.abs()));
        }
    }
    let (growth_rate, frequency) = best.unwrap_or((0.0, 0.0));
    if !growth_rate.is_finite() {
        return Err(ModalError::NotFinite {
            what: "the growth rate of the linearised torsional chain".to_string(),
            value: growth_rate,
        });
    }
    Ok(LinearStability {
        growth_rate,
        frequency,
        bit_slope,
        stabilizer_slope,
    })
}

// ---------------------------------------------------------------------------------------------
// The report of `drillsim tune` (and of the Python package's `tune`)

/// How much stiffer than the tuned one the "very stiff" top drive of the comparison is (both
/// gains).
pub const STIFF_FACTOR: f64 = 100.0;

/// Everything `tune` reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TuneReport {
    /// Case name.
    pub case: String,
    /// The gains.
    #[serde(flatten)]
    pub tuning: Tuning,
    /// `|r|` at ω_s with the tuned gains.
    pub reflection_tuned: f64,
    /// `|r|` at ω_s with the stiff gains.
    pub reflection_stiff: f64,
    /// The linearised chain with the tuned top drive.
    pub tuned: LinearStability,
    /// ... with a top drive [`STIFF_FACTOR`] times stiffer.
    pub stiff: LinearStability,
    /// ... with the case's own top drive (its DC motor, or its PI gains).
    pub as_given: LinearStability,
    /// The case's own top drive, in words.
    pub as_given_top: String,
}

/// The tuning of a case for top-drive inertia `inertia` and factor `factor`: the gains, the
/// reflection coefficients and the linear stability of tuned, stiff and given top drives.
pub fn tune_case(
    case: &crate::case::Case,
    name: &str,
    factor: f64,
    inertia: f64,
) -> Result<(TuneReport, crate::case::Case), String> {
    let given = Model::new(case).map_err(|e| e.to_string())?;
    let mut tuned_case = case.clone();
    let td = &mut tuned_case.top_drive;
    td.inertia_kg_m2 = inertia;
    td.control = crate::case::TopDriveControl::PiSpeed;
    let probe =
        Model::new(&tuned_case_with_gains(&tuned_case, 0.0, 0.0)).map_err(|e| e.to_string())?;
    let tuning = tune(&probe, factor, inertia).map_err(|e| e.to_string())?;
    tuned_case = tuned_case_with_gains(&tuned_case, tuning.kp, tuning.ki);
    let model = Model::new(&tuned_case).map_err(|e| e.to_string())?;
    let op = *model.schedule.initial();
    let lin = |m: &Model, law| linear_stability(m, &op, law).map_err(|e| e.to_string());
    let tuned = lin(
        &model,
        TopLaw::Pi {
            kp: tuning.kp,
            ki: tuning.ki,
        },
    )?;
    let stiff = lin(
        &model,
        TopLaw::Pi {
            kp: STIFF_FACTOR * tuning.kp,
            ki: STIFF_FACTOR * tuning.ki,
        },
    )?;
    let (as_given, as_given_top) = match given.top_drive.speed_control {
        Some(pi) => (
            lin(
                &given,
                TopLaw::Pi {
                    kp: pi.kp,
                    ki: pi.ki,
                },
            )?,
            format!(
                "the case's PI controller (k_p = {:.4e} N·m·s/rad, k_i = {:.4e} N·m/rad, J_td = {} kg·m²)",
                pi.kp, pi.ki, case.top_drive.inertia_kg_m2
            ),
        ),
        None => (
            lin(&given, TopLaw::Motor(TopDrive::new(&case.top_drive)))?,
            format!(
                "the case's DC motor (R_m = {} Ω, K_m n = {} N·m/A, J_td = {} kg·m²)",
                case.top_drive.resistance_ohm,
                case.top_drive.motor_constant_v_s_rad * case.top_drive.gear_ratio,
                case.top_drive.inertia_kg_m2
            ),
        ),
    };
    let r = |kp: f64, ki: f64| {
        reflection_coefficient(tuning.impedance, kp, ki, inertia, tuning.omega_s)
    };
    Ok((
        TuneReport {
            case: name.to_string(),
            tuning,
            reflection_tuned: r(tuning.kp, tuning.ki),
            reflection_stiff: r(STIFF_FACTOR * tuning.kp, STIFF_FACTOR * tuning.ki),
            tuned,
            stiff,
            as_given,
            as_given_top,
        },
        tuned_case,
    ))
}

fn tuned_case_with_gains(case: &crate::case::Case, kp: f64, ki: f64) -> crate::case::Case {
    let mut c = case.clone();
    c.top_drive.kp_nm_s_rad = Some(kp);
    c.top_drive.ki_nm_rad = Some(ki);
    c
}

/// The case text with the tuned top drive, comments and layout kept.
pub fn tuned_text(text: &str, tuning: &Tuning) -> Result<String, String> {
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    let td = doc
        .get_mut("top_drive")
        .and_then(|t| t.as_table_like_mut())
        .ok_or("the case has no [top_drive] table")?;
    let set = |t: &mut dyn toml_edit::TableLike, key: &str, v: toml_edit::Value| match t
        .get_mut(key)
        .and_then(|i| i.as_value_mut())
    {
        Some(old) => {
            let decor = old.decor().clone();
            *old = v;
            *old.decor_mut() = decor;
        }
        None => {
            t.insert(key, toml_edit::Item::Value(v));
        }
    };
    set(td, "inertia_kg_m2", tuning.inertia.into());
    set(td, "control", "pi_speed".into());
    set(td, "kp_nm_s_rad", tuning.kp.into());
    set(td, "ki_nm_rad", tuning.ki.into());
    Ok(doc.to_string())
}
