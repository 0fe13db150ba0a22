//! `drillsim tune`: soft-torque tuning of the PI speed controller (docs/model.md §18).

use super::{CliError, input_error, load_case};
use clap::Args;
use drillsim::control::tuning::LinearStability;
pub use drillsim::control::tuning::{STIFF_FACTOR, TuneReport, tune_case, tuned_text};
use std::path::PathBuf;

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
