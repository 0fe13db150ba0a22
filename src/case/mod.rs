//! Case description: everything docs/model.md §15 lists, in SI units, as plain data.
//!
//! A case is read from TOML ([`load_case_file`], [`parse_case`]); every key carries its unit in its
//! name (`_m`, `_pa`, `_kg_m3`, …) or, for dimensionless values, says so in its doc comment. Unknown
//! keys are refused. After parsing, [`validate`] checks the physical rules and reports each
//! violation with the key path, so [`diagnostics`] can point at the line in the file.

pub mod diagnostics;
pub mod formulas;
pub mod keys;
pub mod template;
pub mod uncertain;
pub mod units;
pub mod validate;

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use diagnostics::{CaseError, CaseSource, Problem, load_case_file, parse_case};
pub use formulas::{buoyancy_factor, rate_of_penetration, tube_area};
pub use validate::{PathSeg, Violation};

/// The built-in paper case (Qiu & Yang 2013, Fig. 3: ω_d = 15 rad/s, r_h = 0.6, 80 s).
pub const BUILTIN_CASE_NAME: &str = "qiu-yang-2013/stick-slip-15";
/// Text of the built-in case, embedded from `examples/qiu-yang-2013/stick-slip-15.toml`.
pub const BUILTIN_CASE_TOML: &str = include_str!("../../examples/qiu-yang-2013/stick-slip-15.toml");

/// A complete simulation case.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Free-text title of the case.
    #[serde(default)]
    pub title: String,
    /// Named materials, referenced by `sections[].material`.
    pub materials: BTreeMap<String, Material>,
    /// String sections, top to bottom (docs/model.md §2).
    pub sections: Vec<Section>,
    /// Gravity and other environment values.
    pub environment: Environment,
    /// Rayleigh damping `C = α M + β K` (docs/model.md §4).
    pub damping: Damping,
    /// Top boundary conditions (docs/model.md §4).
    #[serde(default)]
    pub top: TopBoundary,
    /// Stabilizers (docs/model.md §5).
    #[serde(default)]
    pub stabilizers: Vec<Stabilizer>,
    /// Borehole wall contact (docs/model.md §8).
    pub borehole: Borehole,
    /// Drilling fluid (docs/model.md §21). Absent means the string hangs in air.
    #[serde(default)]
    pub fluid: Fluid,
    /// Rock under the bit (docs/model.md §7).
    pub rock: Rock,
    /// Bit–rock law (docs/model.md §7).
    pub bit: Bit,
    /// DC-motor top drive (docs/model.md §9).
    pub top_drive: TopDrive,
    /// Set points and their timed changes (docs/model.md §11).
    pub operation: Operation,
    /// Random bit torque (docs/model.md §10). Absent means deterministic (`S₀ = 0`).
    #[serde(default)]
    pub noise: Noise,
    /// Monte Carlo settings for `drillsim mc` (docs/model.md §14); ignored by deterministic runs.
    #[serde(default)]
    pub monte_carlo: MonteCarlo,
    /// Simulation settings.
    pub simulation: Simulation,
    /// Model options beyond the paper (docs/model.md §17–§21); all off when absent.
    #[serde(default)]
    pub model: ModelOptions,
    /// Uncertain case values for `drillsim uq` (docs/model.md §20); ignored by other commands.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub uncertain: Vec<uncertain::Uncertain>,
}

/// Model options beyond the paper; every one defaults to the paper's model.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModelOptions {
    /// Geometric stiffness of the axial force (docs/model.md §17).
    #[serde(default)]
    pub geometric_stiffness: GeometricStiffness,
}

/// How the lateral stiffness of the axial force enters the model (docs/model.md §17).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GeometricStiffness {
    /// No geometric stiffness (the paper).
    #[default]
    Off,
    /// `K_G` of the static state of the set point in force, added to `K`.
    Static,
    /// `K_G` of the current axial strain, every step.
    Dynamic,
}

impl GeometricStiffness {
    /// The name used in case files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            GeometricStiffness::Off => "off",
            GeometricStiffness::Static => "static",
            GeometricStiffness::Dynamic => "dynamic",
        }
    }
}

/// Isotropic linear-elastic material.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Young's modulus E [Pa].
    #[serde(deserialize_with = "units::pressure")]
    pub youngs_modulus_pa: f64,
    /// Shear modulus G [Pa].
    #[serde(deserialize_with = "units::pressure")]
    pub shear_modulus_pa: f64,
    /// Density ρ [kg/m³].
    #[serde(deserialize_with = "units::density")]
    pub density_kg_m3: f64,
}

/// One section of the string: uniform tube meshed with equal elements.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// Name for reports (e.g. "drill pipe").
    #[serde(default)]
    pub name: String,
    /// Length [m].
    #[serde(deserialize_with = "units::length")]
    pub length_m: f64,
    /// Outer diameter D [m].
    #[serde(deserialize_with = "units::length")]
    pub outer_diameter_m: f64,
    /// Inner (bore) diameter d [m]; 0 for a solid shaft.
    #[serde(deserialize_with = "units::length")]
    pub inner_diameter_m: f64,
    /// Number of equal elements.
    pub elements: usize,
    /// Key into `[materials]`.
    pub material: String,
    /// Whether the section's nodes carry the lateral DOFs `v, w, θv, θw` (docs/model.md §2).
    pub lateral: bool,
    /// Radial clearance of this section to the wall [m]; absent: `(hole − D)/2` with
    /// `borehole.hole_diameter_m`, else `borehole.clearance_m` (docs/model.md §8).
    #[serde(
        default,
        deserialize_with = "units::length_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub clearance_m: Option<f64>,
}

/// Environment.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    /// Gravitational acceleration g [m/s²].
    #[serde(deserialize_with = "units::acceleration")]
    pub gravity_m_s2: f64,
}

/// Rayleigh damping coefficients.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Damping {
    /// Mass-proportional coefficient α [1/s].
    pub alpha_per_s: f64,
    /// Stiffness-proportional coefficient β [s].
    #[serde(deserialize_with = "units::time")]
    pub beta_s: f64,
}

/// Which DOFs of the top node are clamped. Default: all free (the paper case).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TopBoundary {
    /// Clamp the top's axial displacement `u`.
    #[serde(default)]
    pub fix_axial: bool,
    /// Clamp the top's twist `θu`.
    #[serde(default)]
    pub fix_torsion: bool,
    /// Clamp the top's lateral DOFs `v, w, θv, θw` (where the top node has them).
    #[serde(default)]
    pub fix_lateral: bool,
}

impl TopBoundary {
    /// Every DOF of the top node clamped ("top fixed").
    pub fn fixed() -> Self {
        Self {
            fix_axial: true,
            fix_torsion: true,
            fix_lateral: true,
        }
    }
}

/// A stabilizer at a node (docs/model.md §5).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Stabilizer {
    /// Depth below the top node [m]; between nodes, the mesh puts a node there.
    #[serde(deserialize_with = "units::length")]
    pub depth_m: f64,
    /// Mass m_s [kg].
    #[serde(deserialize_with = "units::mass")]
    pub mass_kg: f64,
    /// Lateral spring k_st on `v` and `w` [N/m].
    #[serde(default, deserialize_with = "units::stiffness")]
    pub lateral_stiffness_n_m: f64,
    /// Tilt spring k_tilt on `θv` and `θw` [N·m/rad].
    #[serde(default)]
    pub tilt_stiffness_nm_rad: f64,
    /// Mass eccentricity e of the unbalance [m]; 0 means no unbalance.
    #[serde(default, deserialize_with = "units::length")]
    pub eccentricity_m: f64,
    /// Whether the stabilizer rubs the wall, giving a friction torque (docs/model.md §5).
    #[serde(default)]
    pub wall_contact: bool,
    /// Blade (gauge) diameter [m]: the wall clearance at its node is `(hole − blade)/2`.
    #[serde(
        default,
        deserialize_with = "units::length_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub blade_diameter_m: Option<f64>,
}

/// Borehole wall contact (docs/model.md §8).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Borehole {
    /// Radial clearance g_c between string and wall [m], for every section without its own;
    /// NaN when absent (then `hole_diameter_m` or every section's `clearance_m` gives it).
    #[serde(default = "absent", deserialize_with = "units::length")]
    pub clearance_m: f64,
    /// Hole diameter [m]: each section's clearance is `(hole − D)/2` unless it gives its own.
    #[serde(
        default,
        deserialize_with = "units::length_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub hole_diameter_m: Option<f64>,
    /// Wall contact stiffness k_w [N/m]; absent means the rock stiffness k_c.
    #[serde(default, deserialize_with = "units::stiffness_opt")]
    pub wall_stiffness_n_m: Option<f64>,
    /// Wall friction coefficient μ_w (dimensionless).
    pub friction_coefficient: f64,
    /// Friction radius R_w [m].
    #[serde(deserialize_with = "units::length")]
    pub friction_radius_m: f64,
}

/// The value of a key that was left out and is given another way (NaN; see the key's docs).
fn absent() -> f64 {
    f64::NAN
}

/// Drilling fluid (docs/model.md §21).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    /// Mud density ρ_m [kg/m³]; 0 (the default) is the string in air.
    #[serde(default, deserialize_with = "units::density")]
    pub density_kg_m3: f64,
}

/// Rock under the bit (docs/model.md §7).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Rock {
    /// Young's modulus E₀ [Pa].
    #[serde(deserialize_with = "units::pressure")]
    pub youngs_modulus_pa: f64,
    /// Poisson ratio ν (dimensionless).
    pub poisson_ratio: f64,
    /// Density ρ₀ [kg/m³].
    #[serde(deserialize_with = "units::density")]
    pub density_kg_m3: f64,
    /// Foundation radius r₀ [m].
    #[serde(deserialize_with = "units::length")]
    pub foundation_radius_m: f64,
    /// Amplitude s₀ of the formation surface `s = s₀ sin(n_b φ)` [m].
    #[serde(deserialize_with = "units::length")]
    pub surface_amplitude_m: f64,
    /// Number of surface lobes per revolution n_b (dimensionless).
    pub surface_lobes: f64,
}

/// Bit–rock law (docs/model.md §7).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Bit {
    /// Bit radius r_b [m].
    #[serde(deserialize_with = "units::length")]
    pub radius_m: f64,
    /// Friction scale μ₀ (dimensionless).
    pub mu0: f64,
    /// α₁ of μ(φ̇) [s/rad].
    pub alpha1_s_rad: f64,
    /// α₂ of μ(φ̇) [s²/rad²].
    pub alpha2_s2_rad2: f64,
    /// Viscous term ν_f of μ(φ̇) [s/rad].
    pub nu_f_s_rad: f64,
    /// Cutting coefficient ξ₀ (dimensionless).
    pub xi0: f64,
    /// ROP coefficient c₁ in `ROP = c₁ F₀ √ω̄ + c₂` [m/s per N·(rad/s)^½].
    pub rop_c1: f64,
    /// ROP offset c₂ [m/s].
    pub rop_c2_m_s: f64,
}

/// DC-motor top drive through a gearbox (docs/model.md §9).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TopDrive {
    /// Armature inductance L [H].
    pub inductance_h: f64,
    /// Armature resistance R_m [Ω].
    pub resistance_ohm: f64,
    /// Motor constant K_m [V·s/rad = N·m/A].
    pub motor_constant_v_s_rad: f64,
    /// Gear ratio n (dimensionless).
    pub gear_ratio: f64,
    /// Initial current I₀ [A].
    pub initial_current_a: f64,
    /// Lumped top-drive inertia J_td on the top `θu` [kg·m²].
    #[serde(default)]
    pub inertia_kg_m2: f64,
    /// How the top drive's torque is made (docs/model.md §18): the paper's DC motor, or a PI
    /// speed controller.
    #[serde(default)]
    pub control: TopDriveControl,
    /// Proportional gain `k_p` of `pi_speed` [N·m·s/rad].
    #[serde(default)]
    pub kp_nm_s_rad: Option<f64>,
    /// Integral gain `k_i` of `pi_speed` [N·m/rad].
    #[serde(default)]
    pub ki_nm_rad: Option<f64>,
    /// Torque limit `T_max` of `pi_speed` [N·m]; none when absent.
    #[serde(default, deserialize_with = "units::torque_opt")]
    pub torque_limit_nm: Option<f64>,
}

/// The top drive's torque source (docs/model.md §9, §18).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TopDriveControl {
    /// The paper's DC motor driven by a constant command voltage (docs/model.md §9).
    #[default]
    DcMotor,
    /// A PI speed controller on the top-drive inertia (docs/model.md §18).
    PiSpeed,
}

impl TopDriveControl {
    /// The name used in case files.
    pub fn name(self) -> &'static str {
        match self {
            TopDriveControl::DcMotor => "dc_motor",
            TopDriveControl::PiSpeed => "pi_speed",
        }
    }
}

/// Set points and their timed changes (docs/model.md §11).
///
/// The speed may be given as `desired_speed_rad_s` or `desired_speed_rpm`, the load as
/// `hook_load_ratio` or `wob_n` (`r_h = 1 − WOB/W`), exactly one of each pair. A case read by
/// [`parse_case`] holds the resolved SI form only: `desired_speed_rad_s` and `hook_load_ratio` set,
/// `desired_speed_rpm` and `wob_n` `None` (see [`resolve_set_points`]).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Operation {
    /// Desired table speed ω_d at t = 0 [rad/s]; NaN when given as `desired_speed_rpm`.
    #[serde(default = "absent", deserialize_with = "units::angular_velocity")]
    pub desired_speed_rad_s: f64,
    /// Desired table speed at t = 0 in rpm (input only; resolved into `desired_speed_rad_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub desired_speed_rpm: Option<f64>,
    /// Hook-load ratio r_h at t = 0 (dimensionless, in (0, 1)); NaN when given as `wob_n` or
    /// off bottom (then 1 after resolution).
    #[serde(default = "absent")]
    pub hook_load_ratio: f64,
    /// Static weight on bit at t = 0 [N] (input only; resolved into `hook_load_ratio`).
    #[serde(
        default,
        deserialize_with = "units::force_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub wob_n: Option<f64>,
    /// The bit is lifted off the bottom at t = 0: no rock contact, the hook carries the weight.
    #[serde(default)]
    pub off_bottom: bool,
    /// Timed changes, in increasing time order.
    #[serde(default)]
    pub changes: Vec<SetPointChange>,
}

/// A change of set points at a given time; absent values stay as they were.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SetPointChange {
    /// Time of the change [s].
    #[serde(deserialize_with = "units::time")]
    pub time_s: f64,
    /// Duration of a linear ramp from the set points before to these [s]; 0 is a step.
    #[serde(default, deserialize_with = "units::time")]
    pub ramp_s: f64,
    /// New desired speed [rad/s].
    #[serde(default, deserialize_with = "units::angular_velocity_opt")]
    pub desired_speed_rad_s: Option<f64>,
    /// New desired speed in rpm (input only; resolved into `desired_speed_rad_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub desired_speed_rpm: Option<f64>,
    /// New hook-load ratio (dimensionless).
    #[serde(default)]
    pub hook_load_ratio: Option<f64>,
    /// New static weight on bit [N] (input only; resolved into `hook_load_ratio`).
    #[serde(
        default,
        deserialize_with = "units::force_opt",
        skip_serializing_if = "Option::is_none"
    )]
    pub wob_n: Option<f64>,
    /// `true` lifts the bit off bottom, `false` sets it back (with a new `wob_n` or
    /// `hook_load_ratio`); absent: unchanged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_bottom: Option<bool>,
}

/// Random bit torque (docs/model.md §10).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Noise {
    /// Two-sided spectral intensity S₀ of the white-noise bit torque [(N·m)²·s].
    #[serde(default)]
    pub intensity: f64,
}

/// Monte Carlo settings (docs/model.md §14); the command line overrides each.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MonteCarlo {
    /// Number of samples N (≥ 2); absent means 100, the paper's count.
    #[serde(default)]
    pub samples: Option<u64>,
    /// Seed of the noise streams; absent means 0.
    #[serde(default)]
    pub seed: Option<u64>,
}

/// Time-integration scheme (docs/model.md §12).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum IntegratorKind {
    /// The paper's central-difference scheme, docs/model.md §12.1, step for step.
    Paper,
    /// Central difference with the consistent central velocity `(q_{i+1} − q_{i−1})/(2Δt)`; the
    /// velocity-dependent bit forces and the motor current are solved implicitly at each step
    /// (docs/model.md §12.2, the default for new cases).
    #[default]
    Central,
    /// Adaptive Dormand–Prince 5(4) with error control on the first-order form (reference).
    Dopri45,
}

impl IntegratorKind {
    /// The name used in case files and summaries.
    pub fn name(self) -> &'static str {
        match self {
            IntegratorKind::Paper => "paper",
            IntegratorKind::Central => "central",
            IntegratorKind::Dopri45 => "dopri45",
        }
    }
}

/// A time step: seconds, or `"auto"` (a safe step from the integrator's stability limits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSize {
    /// Fixed step [s].
    Seconds(f64),
    /// Chosen from the stability limits of the case's integrator.
    Auto,
}

impl StepSize {
    /// The step in seconds, if fixed.
    pub fn seconds(self) -> Option<f64> {
        match self {
            StepSize::Seconds(s) => Some(s),
            StepSize::Auto => None,
        }
    }
}

impl Serialize for StepSize {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            StepSize::Seconds(v) => s.serialize_f64(*v),
            StepSize::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for StepSize {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = StepSize;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a time step in seconds or \"auto\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<StepSize, E> {
                Ok(StepSize::Seconds(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<StepSize, E> {
                Ok(StepSize::Seconds(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<StepSize, E> {
                Ok(StepSize::Seconds(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<StepSize, E> {
                if v == "auto" {
                    Ok(StepSize::Auto)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// Simulation settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// Simulated time [s].
    #[serde(deserialize_with = "units::time")]
    pub duration_s: f64,
    /// Time step Δt [s], or `"auto"`. For `dopri45` it is the sampling step of outputs and
    /// window metrics (the integrator chooses its own steps).
    pub dt_s: StepSize,
    /// Integrator; `central` when absent.
    #[serde(default)]
    pub integrator: IntegratorKind,
    /// Interval between rows of the time-series output [s] (rounded to a whole number of steps).
    #[serde(deserialize_with = "units::time")]
    pub output_interval_s: f64,
    /// Relative error tolerance of the adaptive integrator (dimensionless); default 1e-6.
    #[serde(default)]
    pub rtol: Option<f64>,
    /// Absolute error tolerance of the adaptive integrator (in each state's units); default 1e-9.
    #[serde(default)]
    pub atol: Option<f64>,
}
