//! Every key of the case file, with its type, unit, default and rule: the one table from which
//! `docs/case-format.md` ([`case_format_markdown`]) and the comments of `drillsim init`
//! ([`super::template`]) are generated.
//!
//! `tests/case_format_doc.rs` checks this table against the parser (serde derives of
//! [`super::Case`] and [`super::validate::validate`]): the keys accepted at every level, the
//! types, the defaults and the simple rules. A key added to the case structs without an entry
//! here, or an entry the parser does not accept, fails that test.

use super::units::Quantity;
use std::fmt::Write as _;

/// TOML type of a key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyType {
    /// A floating-point number (TOML integers are accepted too).
    Float,
    /// A number in the key's SI unit, or a string with a unit of this quantity (`"5 in"`).
    Measure(Quantity),
    /// A non-negative integer.
    Integer,
    /// `true` or `false`.
    Bool,
    /// A string.
    String,
    /// A time step: a number of seconds or the string `"auto"`.
    Step,
    /// One of the listed strings.
    Choice(&'static [&'static str]),
    /// A table of keys.
    Table,
    /// An array of tables (`[[name]]`).
    TableArray,
    /// A table of named tables (`[materials.NAME]`), any names.
    NamedTables,
}

impl KeyType {
    /// The type as written in the documentation.
    pub fn describe(self) -> String {
        match self {
            KeyType::Float => "float".into(),
            KeyType::Measure(q) => format!("float or string with unit ({})", q.name()),
            KeyType::Integer => "integer".into(),
            KeyType::Bool => "boolean".into(),
            KeyType::String => "string".into(),
            KeyType::Step => "float or `\"auto\"`".into(),
            KeyType::Choice(names) => names
                .iter()
                .map(|n| format!("`\"{n}\"`"))
                .collect::<Vec<_>>()
                .join(" \\| "),
            KeyType::Table => "table".into(),
            KeyType::TableArray => "array of tables".into(),
            KeyType::NamedTables => "tables, one per name".into(),
        }
    }

    /// Whether the key holds a table (or tables) of further keys.
    pub fn is_table(self) -> bool {
        matches!(
            self,
            KeyType::Table | KeyType::TableArray | KeyType::NamedTables
        )
    }
}

/// What a case gets when a key is left out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyDefault {
    /// The key must be given.
    Required,
    /// Leaving the key out is the same as writing this TOML value.
    Value(&'static str),
    /// The key may be left out; what that means, in words.
    Absent(&'static str),
}

impl KeyDefault {
    /// Whether the key may be left out.
    pub fn is_optional(self) -> bool {
        !matches!(self, KeyDefault::Required)
    }

    fn describe(self) -> String {
        match self {
            KeyDefault::Required => "required".into(),
            KeyDefault::Value(v) => format!("`{v}`"),
            KeyDefault::Absent(what) => format!("absent: {what}"),
        }
    }
}

/// The rule `validate` applies to a value on its own (rules between keys are in
/// [`KeyDoc::also`]). Every float must also be finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// No rule beyond the type (and finiteness for floats).
    Any,
    /// `> 0`.
    Positive,
    /// `≥ 0`.
    NonNegative,
    /// `≥ n` (integers).
    AtLeast(u64),
    /// Strictly between the two bounds.
    Between(f64, f64),
}

impl Rule {
    /// The rule as written in the documentation.
    pub fn describe(self) -> String {
        match self {
            Rule::Any => String::new(),
            Rule::Positive => "> 0".into(),
            Rule::NonNegative => "≥ 0".into(),
            Rule::AtLeast(n) => format!("≥ {n}"),
            Rule::Between(a, b) => format!("{a} < value < {b}"),
        }
    }
}

/// One key of the case file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyDoc {
    /// Path of the key: `simulation.dt_s`, `sections[].length_m` (`[]`: every entry of an array of
    /// tables), `materials.<name>.density_kg_m3` (`<name>`: any name).
    pub path: &'static str,
    /// TOML type.
    pub ty: KeyType,
    /// Unit (SI); `1` for dimensionless, empty for strings, booleans and tables.
    pub unit: &'static str,
    /// Default.
    pub default: KeyDefault,
    /// Rule on the value alone.
    pub rule: Rule,
    /// Further rules, involving other keys, in words (empty if none).
    pub also: &'static str,
    /// What the key means, with the symbol of docs/model.md and its section.
    pub meaning: &'static str,
    /// A value to show, commented out, in `drillsim init` files that leave the key out (empty:
    /// not shown).
    pub example: &'static str,
}

const fn key(
    path: &'static str,
    ty: KeyType,
    unit: &'static str,
    default: KeyDefault,
    rule: Rule,
    meaning: &'static str,
) -> KeyDoc {
    KeyDoc {
        path,
        ty,
        unit,
        default,
        rule,
        also: "",
        meaning,
        example: "",
    }
}

impl KeyDoc {
    const fn also(mut self, also: &'static str) -> Self {
        self.also = also;
        self
    }

    const fn example(mut self, example: &'static str) -> Self {
        self.example = example;
        self
    }

    /// The table path of the key (`sections[]` for `sections[].length_m`; empty at the top).
    pub fn parent(&self) -> &'static str {
        self.path.rsplit_once('.').map_or("", |(p, _)| p)
    }

    /// The key's own name (`length_m`).
    pub fn name(&self) -> &'static str {
        self.path.rsplit_once('.').map_or(self.path, |(_, k)| k)
    }

    /// The rule and the further rules, as one phrase ("finite and > 0; less than …").
    pub fn rule_text(&self) -> String {
        let finite = matches!(
            self.ty,
            KeyType::Float | KeyType::Step | KeyType::Measure(_)
        );
        let r = self.rule.describe();
        let mut s = match (finite, r.is_empty()) {
            (true, true) => "finite".to_owned(),
            (true, false) => format!("finite and {r}"),
            (false, _) => r,
        };
        if !self.also.is_empty() {
            if !s.is_empty() {
                s.push_str("; ");
            }
            s.push_str(self.also);
        }
        s
    }
}

use KeyDefault::{Absent, Required, Value};
use KeyType::{Bool, Choice, Float, Integer, Measure, NamedTables, Step, Table, TableArray};

const LEN: KeyType = Measure(Quantity::Length);
const PRESSURE: KeyType = Measure(Quantity::Pressure);
const DENSITY: KeyType = Measure(Quantity::Density);
const FORCE: KeyType = Measure(Quantity::Force);
const SPEED: KeyType = Measure(Quantity::AngularVelocity);
const MASS: KeyType = Measure(Quantity::Mass);
const STIFFNESS: KeyType = Measure(Quantity::Stiffness);
const TIME: KeyType = Measure(Quantity::Time);
const ACCEL: KeyType = Measure(Quantity::Acceleration);
use Rule::{Any, AtLeast, Between, NonNegative, Positive};

/// Names of the integrators (`simulation.integrator`).
pub const INTEGRATOR_NAMES: &[&str] = &["paper", "central", "dopri45"];

/// Names of the top-drive torque sources (`top_drive.control`).
pub const TOP_DRIVE_CONTROL_NAMES: &[&str] = &["dc_motor", "pi_speed"];

/// Names of the geometric-stiffness options (`model.geometric_stiffness`).
pub const GEOMETRIC_STIFFNESS_NAMES: &[&str] = &["off", "static", "dynamic"];

/// Every key of the case file, tables before their keys, in the order of the paper case file.
#[rustfmt::skip]
pub const KEYS: &[KeyDoc] = &[
    key("title", KeyType::String, "", Value("\"\""), Any, "Free-text title of the case, shown in reports."),
    key("materials", NamedTables, "", Required, Any, "Named materials; sections refer to them by name (docs/model.md §2)."),
    key("materials.<name>.youngs_modulus_pa", PRESSURE, "Pa", Required, Positive, "Young's modulus E."),
    key("materials.<name>.shear_modulus_pa", PRESSURE, "Pa", Required, Positive, "Shear modulus G."),
    key("materials.<name>.density_kg_m3", DENSITY, "kg/m³", Required, Positive, "Density ρ."),
    key("sections", TableArray, "", Required, Any, "String sections, top to bottom, each a uniform tube meshed with equal elements (docs/model.md §2).")
        .also("at least one section"),
    key("sections[].name", KeyType::String, "", Value("\"\""), Any, "Name for reports (e.g. \"drill pipe\")."),
    key("sections[].length_m", LEN, "m", Required, Positive, "Length of the section."),
    key("sections[].outer_diameter_m", LEN, "m", Required, Positive, "Outer diameter D."),
    key("sections[].inner_diameter_m", LEN, "m", Required, NonNegative, "Inner (bore) diameter d; 0 for a solid shaft.")
        .also("less than `outer_diameter_m`"),
    key("sections[].elements", Integer, "1", Required, AtLeast(1), "Number of equal elements.")
        .also("at most 10 000 000 over all sections; the model must fit in the machine's memory (checked when it is built)"),
    key("sections[].material", KeyType::String, "", Required, Any, "Name of a material under `[materials]`.")
        .also("must name a material under `[materials]`"),
    key("sections[].lateral", Bool, "", Required, Any, "Whether the section's nodes carry the lateral DOFs v, w, θv, θw (docs/model.md §2); `false` is the paper's drill-pipe simplification."),
    key("sections[].clearance_m", LEN, "m", Absent("(hole − D)/2 with `borehole.hole_diameter_m`, else `borehole.clearance_m`"), Positive, "Radial clearance g_c of this section to the wall (docs/model.md §8).")
        .example("0.054"),
    key("environment", Table, "", Required, Any, "Environment."),
    key("environment.gravity_m_s2", ACCEL, "m/s²", Required, NonNegative, "Gravitational acceleration g (docs/model.md §6)."),
    key("damping", Table, "", Required, Any, "Rayleigh damping C = α M + β K (docs/model.md §4)."),
    key("damping.alpha_per_s", Float, "1/s", Required, NonNegative, "Mass-proportional coefficient α."),
    key("damping.beta_s", TIME, "s", Required, NonNegative, "Stiffness-proportional coefficient β."),
    key("top", Table, "", Absent("every DOF of the top node free (the paper case)"), Any, "Which DOFs of the top node are clamped (docs/model.md §4)."),
    key("top.fix_axial", Bool, "", Value("false"), Any, "Clamp the top's axial displacement u (then no hook load acts)."),
    key("top.fix_torsion", Bool, "", Value("false"), Any, "Clamp the top's twist θu (the motor torque then has no DOF to act on)."),
    key("top.fix_lateral", Bool, "", Value("false"), Any, "Clamp the top's lateral DOFs v, w, θv, θw, where the top node has them."),
    key("stabilizers", TableArray, "", Absent("no stabilizers"), Any, "Stabilizers, each at a node (docs/model.md §5)."),
    key("stabilizers[].depth_m", LEN, "m", Required, Any, "Depth below the top node. Between the nodes of a section's equal elements the mesh places a node there, splitting that element (`drillsim static` lists such nodes).")
        .also("on the string (0 … its length); within 1e-6 of the string length of a node it sits on that node"),
    key("stabilizers[].mass_kg", MASS, "kg", Required, NonNegative, "Mass m_s, added to the node's translations and to the weight."),
    key("stabilizers[].lateral_stiffness_n_m", STIFFNESS, "N/m", Value("0.0"), NonNegative, "Lateral spring k_st on v and w.")
        .also("nonzero only at a node with lateral DOFs"),
    key("stabilizers[].tilt_stiffness_nm_rad", Float, "N·m/rad", Value("0.0"), NonNegative, "Tilt spring k_tilt on θv and θw.")
        .also("nonzero only at a node with lateral DOFs"),
    key("stabilizers[].eccentricity_m", LEN, "m", Value("0.0"), NonNegative, "Mass eccentricity e of the rotating unbalance; 0: no unbalance.")
        .also("nonzero only at a node with lateral DOFs"),
    key("stabilizers[].blade_diameter_m", LEN, "m", Absent("the clearance of the section it sits in"), Positive, "Blade (gauge) diameter: the wall clearance at its node is (hole − blade)/2 (docs/model.md §8).")
        .also("needs `borehole.hole_diameter_m`, and at most that"),
    key("stabilizers[].wall_contact", Bool, "", Value("false"), Any, "Whether the stabilizer rubs the wall: friction torque −μ_w R_w m_s e θ̇u² sign(θ̇u).")
        .also("`true` only at a node with lateral DOFs"),
    key("borehole", Table, "", Required, Any, "Borehole wall contact (docs/model.md §8)."),
    key("borehole.clearance_m", LEN, "m", Absent("`hole_diameter_m` or each section's `clearance_m` gives the clearances"), Positive, "Radial clearance g_c between string and wall, for every section without its own `clearance_m`.")
        .also("required unless `hole_diameter_m` is given or every section gives `clearance_m`"),
    key("borehole.hole_diameter_m", LEN, "m", Absent("the clearances come from `clearance_m`"), Positive, "Hole diameter: each section's clearance is (hole − D)/2 unless it gives its own (docs/model.md §8).")
        .also("not together with `clearance_m`; larger than the outer diameter of every section without its own clearance"),
    key("borehole.wall_stiffness_n_m", STIFFNESS, "N/m", Absent("k_w = k_c, the rock stiffness"), Positive, "Wall contact stiffness k_w.")
        .example("4.2667e9"),
    key("borehole.friction_coefficient", Float, "1", Required, NonNegative, "Wall friction coefficient μ_w."),
    key("borehole.friction_radius_m", LEN, "m", Required, NonNegative, "Friction radius R_w."),
    key("fluid", Table, "", Absent("the string hangs in air (the paper)"), Any, "Drilling fluid (docs/model.md §21): weights are buoyed."),
    key("fluid.density_kg_m3", DENSITY, "kg/m³", Value("0.0"), NonNegative, "Mud density ρ_m: gravity loads, the weight W, the hook load, WOB_static and the axial force use the buoyed weight ρ g A l (1 − ρ_m/ρ); masses are unchanged.")
        .also("less than the density of every material")
        .example("\"10 ppg\""),
    key("rock", Table, "", Required, Any, "Rock under the bit (docs/model.md §7)."),
    key("rock.youngs_modulus_pa", PRESSURE, "Pa", Required, Positive, "Young's modulus E₀ of the rock."),
    key("rock.poisson_ratio", Float, "1", Required, Between(-1.0, 0.5), "Poisson ratio ν of the rock."),
    key("rock.density_kg_m3", DENSITY, "kg/m³", Required, Positive, "Density ρ₀ of the rock."),
    key("rock.foundation_radius_m", LEN, "m", Required, Positive, "Foundation radius r₀ of the contact stiffness and damping."),
    key("rock.surface_amplitude_m", LEN, "m", Required, NonNegative, "Amplitude s₀ of the formation surface s = s₀ sin(n_b φ)."),
    key("rock.surface_lobes", Float, "1", Required, NonNegative, "Number n_b of surface lobes per revolution."),
    key("bit", Table, "", Required, Any, "Bit–rock torque law (docs/model.md §7)."),
    key("bit.radius_m", LEN, "m", Required, Positive, "Bit radius r_b."),
    key("bit.mu0", Float, "1", Required, NonNegative, "Friction scale μ₀ of μ(φ̇)."),
    key("bit.alpha1_s_rad", Float, "s/rad", Required, Any, "α₁ of μ(φ̇)."),
    key("bit.alpha2_s2_rad2", Float, "s²/rad²", Required, NonNegative, "α₂ of μ(φ̇)."),
    key("bit.nu_f_s_rad", Float, "s/rad", Required, Any, "Viscous term ν_f of μ(φ̇)."),
    key("bit.xi0", Float, "1", Required, NonNegative, "Cutting coefficient ξ₀."),
    key("bit.rop_c1", Float, "m/s per N·(rad/s)^½", Required, Any, "Coefficient c₁ of ROP = c₁ F₀ √ω_d + c₂.")
        .also("ROP > 0 at every set point"),
    key("bit.rop_c2_m_s", Float, "m/s", Required, Any, "Offset c₂ of ROP = c₁ F₀ √ω_d + c₂.")
        .also("ROP > 0 at every set point"),
    key("top_drive", Table, "", Required, Any, "DC-motor top drive through a gearbox (docs/model.md §9)."),
    key("top_drive.inductance_h", Float, "H", Required, Positive, "Armature inductance L."),
    key("top_drive.resistance_ohm", Float, "Ω", Required, Positive, "Armature resistance R_m."),
    key("top_drive.motor_constant_v_s_rad", Float, "V·s/rad", Required, Positive, "Motor constant K_m (V·s/rad = N·m/A)."),
    key("top_drive.gear_ratio", Float, "1", Required, Positive, "Gear ratio n."),
    key("top_drive.initial_current_a", Float, "A", Required, Any, "Motor current I₀ at t = 0."),
    key("top_drive.inertia_kg_m2", Float, "kg·m²", Value("0.0"), NonNegative, "Lumped top-drive inertia J_td on the top θu (paper: none).")
        .also("> 0 with `control = \"pi_speed\"`"),
    key("top_drive.control", Choice(TOP_DRIVE_CONTROL_NAMES), "", Value("\"dc_motor\""), Any, "Torque source of the top drive: the paper's DC motor at a constant command voltage K_m n ω_d (docs/model.md §9), or a PI speed controller T = k_p (ω_d − φ̇_top) + k_i ∫ (ω_d − φ̇_top) dt on the inertia J_td, limited to |T| ≤ T_max with the integral frozen at the limit and started at the steady drilling torque (docs/model.md §18). With `pi_speed` the motor keys above are not used."),
    key("top_drive.kp_nm_s_rad", Float, "N·m·s/rad", Absent("required with `control = \"pi_speed\"`, unused otherwise"), NonNegative, "Proportional gain k_p of `pi_speed` (a damper on the top; `drillsim tune` gives k_p = ζ, the string's torsional impedance).")
        .example("4000.0"),
    key("top_drive.ki_nm_rad", Float, "N·m/rad", Absent("required with `control = \"pi_speed\"`, unused otherwise"), NonNegative, "Integral gain k_i of `pi_speed` (a spring on the top; `drillsim tune` gives k_i = ω_s² J_td).")
        .example("2000.0"),
    key("top_drive.torque_limit_nm", Measure(Quantity::Torque), "N·m", Absent("no torque limit"), Positive, "Torque limit T_max of `pi_speed`: |T| ≤ T_max, the integral frozen while the limit holds (anti-windup).")
        .also("at least the starting torque TOB(ω_d, WOB_static) with `pi_speed`")
        .example("\"40 kN.m\""),
    key("operation", Table, "", Required, Any, "Set points and their timed changes (docs/model.md §11)."),
    key("operation.desired_speed_rad_s", SPEED, "rad/s", Absent("`desired_speed_rpm` gives it"), Positive, "Desired table speed ω_d at t = 0.")
        .also("exactly one of `desired_speed_rad_s`, `desired_speed_rpm`"),
    key("operation.desired_speed_rpm", Float, "rpm", Absent("`desired_speed_rad_s` gives it"), Positive, "Desired table speed at t = 0 in revolutions per minute (ω_d = 2π/60 · rpm).")
        .also("exactly one of `desired_speed_rad_s`, `desired_speed_rpm`"),
    key("operation.hook_load_ratio", Float, "1", Absent("`wob_n` gives it, or the bit is off bottom"), Between(0.0, 1.0), "Hook-load ratio r_h at t = 0: the hook carries r_h W, the bit (1 − r_h) W.")
        .also("exactly one of `hook_load_ratio`, `wob_n` on bottom; neither with `off_bottom = true`"),
    key("operation.wob_n", FORCE, "N", Absent("`hook_load_ratio` gives the load"), Positive, "Static weight on bit at t = 0: r_h = 1 − WOB/W, W the total buoyed weight of string and stabilizers.")
        .also("less than W; exactly one of `hook_load_ratio`, `wob_n` on bottom"),
    key("operation.off_bottom", Bool, "", Value("false"), Any, "The bit starts lifted off bottom: no rock contact (WOB = TOB = 0), the hook carries the whole weight W."),
    key("operation.changes", TableArray, "", Absent("the set points never change"), Any, "Timed changes of the set points, in increasing time order."),
    key("operation.changes[].time_s", TIME, "s", Required, NonNegative, "Time of the change; it applies from the first step at or after it.")
        .also("less than `simulation.duration_s`; later than the previous change")
        .example("40.0"),
    key("operation.changes[].ramp_s", TIME, "s", Value("0.0"), NonNegative, "Duration of a linear ramp from the set points before the change to the new ones (ω_d and r_h interpolated; ROP, δ_c and the command voltage follow); 0 is a step.")
        .also("the ramp ends by the next change's `time_s`")
        .example("5.0"),
    key("operation.changes[].desired_speed_rad_s", SPEED, "rad/s", Absent("unchanged"), Positive, "New desired table speed ω_d.")
        .also("a change sets a speed, a load or `off_bottom`; at most one of `desired_speed_rad_s`, `desired_speed_rpm`")
        .example("30.0"),
    key("operation.changes[].desired_speed_rpm", Float, "rpm", Absent("unchanged"), Positive, "New desired table speed in revolutions per minute.")
        .also("at most one of `desired_speed_rad_s`, `desired_speed_rpm`"),
    key("operation.changes[].hook_load_ratio", Float, "1", Absent("unchanged"), Between(0.0, 1.0), "New hook-load ratio r_h; puts the bit back on bottom if it was off.")
        .also("at most one of `hook_load_ratio`, `wob_n`; neither with `off_bottom = true`")
        .example("0.8"),
    key("operation.changes[].wob_n", FORCE, "N", Absent("unchanged"), Positive, "New static weight on bit (r_h = 1 − WOB/W); puts the bit back on bottom if it was off.")
        .also("less than W; at most one of `hook_load_ratio`, `wob_n`"),
    key("operation.changes[].off_bottom", Bool, "", Absent("unchanged"), Any, "`true` lifts the bit off bottom (WOB = TOB = 0, hook load W); `false` sets it back, with a new `wob_n` or `hook_load_ratio`."),
    key("noise", Table, "", Absent("no random torque (S₀ = 0)"), Any, "Random bit torque (docs/model.md §10)."),
    key("noise.intensity", Float, "(N·m)²·s", Value("0.0"), NonNegative, "Two-sided spectral intensity S₀ of the white-noise bit torque; 0: deterministic.")
        .example("200.0"),
    key("model", Table, "", Absent("the paper's model"), Any, "Model options beyond the paper (docs/model.md §17–§21); each defaults to the paper."),
    key("model.geometric_stiffness", Choice(GEOMETRIC_STIFFNESS_NAMES), "", Value("\"off\""), Any, "Lateral stiffness of the axial force (docs/model.md §17): none (the paper), `K_G` of the static state of the set point in force, or `K_G` of the current axial strain at every step.")
        .example("\"static\""),
    key("uncertain", TableArray, "", Absent("no uncertain values"), Any, "Uncertain case values for `drillsim uq` (docs/model.md §20), one entry per value; other commands use the values as written."),
    key("uncertain[].path", KeyType::String, "", Required, Any, "Dotted path of a real-valued case key: `bit.mu0`, `rock.youngs_modulus_pa`, `sections[1].outer_diameter_m`, `materials.steel.density_kg_m3`, `operation.changes[0].desired_speed_rad_s`.")
        .also("a key of this table that is in the case (or optional), not under `[simulation]` or `[monte_carlo]`; each key at most once"),
    key("uncertain[].distribution", Choice(super::uncertain::DISTRIBUTION_NAMES), "", Required, Any, "Distribution of the value: `normal` (`mean`, `std`), `lognormal` (`mean`, `std` of the value itself), `uniform` (`low`, `high`), `truncated-normal` (`mean`, `std` of the parent normal, `low` and/or `high`).")
        .also("its values must satisfy the key's own rule: a normal only on keys without a bound, a lognormal only on keys bounded below by 0"),
    key("uncertain[].mean", Float, "key's unit", Absent("required by normal, lognormal, truncated-normal"), Any, "Mean (of the parent normal for `truncated-normal`), in the key's SI unit.")
        .also("> 0 for lognormal"),
    key("uncertain[].std", Float, "key's unit", Absent("required by normal, lognormal, truncated-normal"), Any, "Standard deviation (of the parent normal for `truncated-normal`); 0 gives the mean every time.")
        .also("≥ 0; > 0 for truncated-normal"),
    key("uncertain[].low", Float, "key's unit", Absent("no lower bound (truncated-normal); required by uniform"), Any, "Lower bound (uniform, truncated-normal).")
        .also("≤ `high` (uniform; equal gives that value every time), < `high` (truncated-normal); the bounds must hold at least 1e-3 of a truncated normal's probability"),
    key("uncertain[].high", Float, "key's unit", Absent("no upper bound (truncated-normal); required by uniform"), Any, "Upper bound (uniform, truncated-normal)."),
    key("monte_carlo", Table, "", Absent("the defaults below"), Any, "Settings of `drillsim mc` (docs/model.md §14); the command line overrides each; deterministic runs ignore them."),
    key("monte_carlo.samples", Integer, "1", Absent("100, the paper's count"), AtLeast(2), "Number of samples N.")
        .also("at most 2^53")
        .example("100"),
    key("monte_carlo.seed", Integer, "1", Absent("0"), Any, "Seed of the noise streams.")
        .example("0"),
    key("simulation", Table, "", Required, Any, "Time integration (docs/model.md §12) and output."),
    key("simulation.duration_s", TIME, "s", Required, Positive, "Simulated time."),
    key("simulation.dt_s", Step, "s", Required, Positive, "Time step Δt, or `\"auto\"`: 90 % of the integrator's stability limit, trimmed to divide `output_interval_s`. For `dopri45`, the sampling step of outputs and metrics.")
        .also("less than `duration_s`; at most 1e9 steps (`duration_s / dt_s`); below the integrator's stability limit (checked before the run)"),
    key("simulation.integrator", Choice(INTEGRATOR_NAMES), "", Value("\"central\""), Any, "Time integrator: the paper's scheme, central difference with implicit bit and motor forces, or adaptive Dormand–Prince (docs/model.md §12)."),
    key("simulation.output_interval_s", TIME, "s", Required, Any, "Interval between rows of `timeseries.csv` and Monte Carlo statistics, rounded to whole steps.")
        .also("≥ `dt_s` (> 0 with `dt_s = \"auto\"`)"),
    key("simulation.rtol", Float, "1", Absent("1e-6"), Positive, "Relative error tolerance of `dopri45`.")
        .also("≥ 1e-14 and < 1")
        .example("1e-6"),
    key("simulation.atol", Float, "state units", Absent("1e-9"), Positive, "Absolute error tolerance of `dopri45`, in each state's units.")
        .example("1e-9"),
];

/// The entry of `path` in [`KEYS`].
pub fn key_doc(path: &str) -> Option<&'static KeyDoc> {
    KEYS.iter().find(|k| k.path == path)
}

/// The entries directly under table path `parent` (`""` for the top level).
pub fn keys_under(parent: &str) -> impl Iterator<Item = &'static KeyDoc> + '_ {
    KEYS.iter().filter(move |k| k.parent() == parent)
}

const INTRO: &str = "\
# Case file format

<!-- Generated from src/case/keys.rs by `DRILLSIM_UPDATE_DOCS=1 cargo test --release --test
case_format_doc`; edit that table, not this file. tests/case_format_doc.rs checks the table against
the parser and this file against the table. -->

A case is a TOML file. Every key names its SI unit (`length_m`, `youngs_modulus_pa`,
`density_kg_m3`, `dt_s`, …): a plain number is in that unit; the **unit** column says `1` for
dimensionless values. The equations the keys enter are in [model.md](model.md) (section numbers
below refer to it).

A key of type *float or string with unit* also takes a string with a unit of its quantity,
converted to SI once when the case is read (by the `uom` crate): `length_m = \"1000 ft\"`,
`outer_diameter_m = \"5 in\"`, `wob_n = \"45 klbf\"`, `density_kg_m3 = \"10 ppg\"`,
`desired_speed_rad_s = \"120 rpm\"`, `time_s = \"2 min\"`. Every unit `uom` knows for the quantity
is accepted (abbreviation, name or plural), plus the drilling spellings `klbf`, `klb` (kip), `ppg`
(lb/gal), `ft.lbf`, `kft.lbf`, `N.m`, `kN.m`, `ksi`, `Mpsi`, `g/cc`, `pcf`, `lbf/in`, `klbf/in`.
A unit that is not one of the quantity's is refused with the units it takes. `uom` states lb,
lbf, kip and gal to 7 significant digits (relative error below 1e-7); in, ft, rpm and the metric
units are exact.

| quantity | SI | common units |
|---|---|---|

- **Required** keys must be given. Leaving out an optional key with a value as default is the same
  as writing that value; the others say what their absence means.
- **Rule**: what the value must satisfy; every number must also be finite (`nan` and `inf` are
  refused). A broken rule, an unknown key or table (with a suggestion of the closest accepted
  name), a wrong type or a missing key is refused before any work with exit status 2, naming the
  key, the value, the rule and the line.
- Paths: `sections[].length_m` is the key `length_m` of every `[[sections]]` entry;
  `materials.<name>.density_kg_m3` is the key of the material `[materials.<name>]`, any name.
- `drillsim init FILE` writes the paper case with a comment on every key; the paper's cases are in
  `examples/qiu-yang-2013/`.
";

/// Escapes `|` for a Markdown table cell.
fn cell(s: &str) -> String {
    s.replace('|', "\\|")
}

/// The text of `docs/case-format.md`, generated from [`KEYS`].
pub fn case_format_markdown() -> String {
    let mut out = String::from(INTRO);
    for q in super::units::QUANTITIES {
        let name = q.name();
        let _ = writeln!(
            out,
            "| {} | {} | {} |",
            &name[name.find(' ').map_or(0, |i| i + 1)..],
            q.si_unit(),
            cell(&q.common_units().join(", "))
        );
    }
    let tables: Vec<&KeyDoc> = KEYS.iter().filter(|k| k.ty.is_table()).collect();
    let header = "| key | type | unit | default | rule | meaning |\n|---|---|---|---|---|---|\n";
    let row = |out: &mut String, k: &KeyDoc| {
        let rule = k.rule_text();
        let _ = writeln!(
            out,
            "| `{}` | {} | {} | {} | {} | {} |",
            k.path,
            cell(&k.ty.describe()),
            if k.unit.is_empty() { "—" } else { k.unit },
            cell(&k.default.describe()),
            if rule.is_empty() {
                "—".to_owned()
            } else {
                cell(&rule)
            },
            cell(k.meaning)
        );
    };
    out.push_str("\n## Top level\n\n");
    out.push_str(header);
    for k in keys_under("") {
        row(&mut out, k);
    }
    for t in &tables {
        let inner = match t.ty {
            KeyType::NamedTables => format!("{}.<name>", t.path),
            KeyType::TableArray => format!("{}[]", t.path),
            _ => t.path.to_owned(),
        };
        let children: Vec<&KeyDoc> = keys_under(&inner).collect();
        if children.is_empty() {
            continue;
        }
        let head = match t.ty {
            KeyType::NamedTables => format!("[{}.<name>]", t.path),
            KeyType::TableArray => format!("[[{}]]", t.path),
            _ => format!("[{}]", t.path),
        };
        let _ = write!(out, "\n## `{head}`\n\n{} ", t.meaning);
        let _ = writeln!(
            out,
            "{}.\n",
            match t.default {
                KeyDefault::Required if t.ty == KeyType::TableArray => {
                    format!(
                        "Required{}",
                        if t.also.is_empty() {
                            String::new()
                        } else {
                            format!(" ({})", t.also)
                        }
                    )
                }
                KeyDefault::Required => "Required".to_owned(),
                KeyDefault::Value(v) => format!("Optional, default {v}"),
                KeyDefault::Absent(what) => format!("Optional; absent: {what}"),
            }
        );
        out.push_str(header);
        for k in children {
            row(&mut out, k);
        }
    }
    out
}
