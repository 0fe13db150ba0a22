//! `drillsim tune`: soft-torque tuning of the PI speed controller (docs/model.md §18).

use super::{CliError, input_error, load_case};
use clap::Args;
use drillsim::case::TopDriveControl;
use drillsim::control::tuning::{
    LinearStability, TopLaw, Tuning, linear_stability, reflection_coefficient, tune,
};
use drillsim::forces::top_drive::TopDrive;
use drillsim::model::Model;
use std::path::PathBuf;

/// How much stiffer than the tuned one the "very stiff" top drive of the comparison is (both
/// gains).
pub const STIFF_FACTOR: f64 = 100.0;

/// Arguments of `drillsim tune`.
#[derive(Debug, Args)]
#[command(after_help = "\
Soft-torque tuning (docs/model.md §18): the top drive becomes a PI speed controller that acts, at \
the stick-slip frequency ω_s, as a damper matched to the string: k_p = F ζ with ζ = J_p √(G ρ) the \
torsional impedance of the top section, and k_i = ω_s² J_td, which cancels the inertia J_td at ω_s. \
ω_s is the first torsional natural frequency with the top's twist fixed. Printed with the \
reflection coefficient |(ζ − Z)/(ζ + Z)| of a torsional wave at ω_s (Z = k_p + i(ω J_td − k_i/ω)) \
and the growth rate of the stick-slip mode: the largest real part of the eigenvalues of the \
torsional chain linearised at the first set point (bit-law slope ∂TOB/∂φ̇, stabilizer friction \
slope, the top drive as a damper k_p and a spring k_i on J_td), for the tuned top drive, for one \
100 times stiffer (both gains), and for the case's own top drive. Positive: the steady rotation is \
unstable (stick-slip grows from any small disturbance); negative: small disturbances decay (a large \
one may still reach a stick-slip limit cycle).")]
pub struct TuneArgs {
    /// Case file (TOML); the built-in paper case when omitted.
    pub case: Option<PathBuf>,
    /// Factor F of k_p = F ζ (1 matches the string's impedance).
    #[arg(long, default_value_t = 1.0, value_parser = parse_positive)]
    pub factor: f64,
    /// Top-drive inertia J_td [kg·m²]; required when the case has none (`[top_drive]
    /// inertia_kg_m2` absent or 0), overrides the case's otherwise.
    #[arg(long, value_name = "J_TD", value_parser = parse_positive)]
    pub inertia: Option<f64>,
    /// Write the tuned case (the case file with `[top_drive] control = "pi_speed"`, the gains and
    /// the inertia set; its comments kept).
    #[arg(long, value_name = "TUNED.toml")]
    pub out: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

fn parse_positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} must be a finite number > 0")),
        Err(_) => Err(format!("`{s}` is not a number")),
    }
}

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
    case: &drillsim::case::Case,
    name: &str,
    factor: f64,
    inertia: f64,
) -> Result<(TuneReport, drillsim::case::Case), String> {
    let given = Model::new(case).map_err(|e| e.to_string())?;
    let mut tuned_case = case.clone();
    let td = &mut tuned_case.top_drive;
    td.inertia_kg_m2 = inertia;
    td.control = TopDriveControl::PiSpeed;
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

fn tuned_case_with_gains(case: &drillsim::case::Case, kp: f64, ki: f64) -> drillsim::case::Case {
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

/// Runs `drillsim tune`.
pub fn run(args: TuneArgs) -> Result<(), CliError> {
    let (case, source) = load_case(args.case.as_ref())?;
    let inertia = match args.inertia {
        Some(j) => j,
        None if case.top_drive.inertia_kg_m2 > 0.0 => case.top_drive.inertia_kg_m2,
        None => {
            return Err(input_error(format!(
                "--inertia: {} has no top-drive inertia ([top_drive] inertia_kg_m2 = {} kg·m²); the \
                 speed controller drives an inertia J_td > 0 and k_i = ω_s² J_td needs it: give \
                 --inertia J_TD in kg·m² (e.g. --inertia 500)",
                source.name, case.top_drive.inertia_kg_m2
            )));
        }
    };
    // The case itself must build (refusals located in its file).
    super::build_model(&case, &source)?;
    let (report, _) = tune_case(&case, &source.name, args.factor, inertia)
        .map_err(|e| CliError::Failure(miette::miette!("{}: {e}", source.name)))?;
    if let Some(out) = &args.out {
        let text = tuned_text(&source.text, &report.tuning)
            .map_err(|e| CliError::Failure(miette::miette!("{}: {e}", source.name)))?;
        std::fs::write(out, text).map_err(|e| {
            CliError::Failure(miette::miette!("cannot write {}: {e}", out.display()))
        })?;
    }
    if args.json {
        let text = serde_json::to_string_pretty(&report)
            .map_err(|e| CliError::Failure(miette::miette!("{e}")))?;
        println!("{text}");
    } else {
        print_report(&report, args.out.as_ref());
    }
    Ok(())
}

fn verdict(l: &LinearStability) -> &'static str {
    if l.growth_rate > 0.0 {
        "unstable"
    } else {
        "stable"
    }
}

fn print_report(r: &TuneReport, out: Option<&PathBuf>) {
    let t = &r.tuning;
    println!(
        "drillsim tune: {} — soft-torque tuning (docs/model.md §18)",
        r.case
    );
    println!(
        "  top section impedance ζ = J_p √(G ρ) = {:.4e} N·m·s/rad",
        t.impedance
    );
    println!(
        "  stick-slip frequency ω_s (first torsional mode, top fixed) = {:.4} rad/s (period {:.3} s)",
        t.omega_s,
        2.0 * std::f64::consts::PI / t.omega_s
    );
    println!(
        "  top-drive inertia J_td = {} kg·m², factor F = {}",
        t.inertia, t.factor
    );
    println!("  k_p = F ζ = {:.4e} N·m·s/rad", t.kp);
    println!("  k_i = ω_s² J_td = {:.4e} N·m/rad", t.ki);
    println!(
        "  reflection coefficient at ω_s: {:.4} tuned, {:.4} with a top drive {STIFF_FACTOR}× stiffer",
        r.reflection_tuned, r.reflection_stiff
    );
    println!(
        "  linear stability at the first set point (bit-law slope ∂TOB/∂φ̇ = {:.4e} N·m·s/rad, \
         stabilizer friction slope {:.4e} N·m·s/rad):",
        r.tuned.bit_slope, r.tuned.stabilizer_slope
    );
    for (what, l) in [
        ("tuned".to_string(), &r.tuned),
        (format!("{STIFF_FACTOR}× stiffer"), &r.stiff),
        (r.as_given_top.clone(), &r.as_given),
    ] {
        println!(
            "    {what}: growth rate {:+.4e} 1/s at {:.4} rad/s — {}",
            l.growth_rate,
            l.frequency,
            verdict(l)
        );
    }
    if let Some(p) = out {
        println!("  tuned case written to {}", p.display());
    }
}
