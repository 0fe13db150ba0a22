//! Values with units in case files: `length_m = "1000 ft"`, `desired_speed_rpm = 120`,
//! `density_kg_m3 = "8.5 ppg"`.
//!
//! Every dimensional key takes either a plain number, in the SI unit its name carries (`_m`,
//! `_n`, `_kg_m3`, …), or a string `"<number> <unit>"`. The string is converted once, when the case
//! is read, by the [`uom`] crate's parser of quantities (`"5 in"`, `"120 rpm"`, `"30 kip"`,
//! `"8.5 lb/gal"`: every unit `uom` knows for the quantity, by abbreviation, singular or plural
//! name), after a thin map of drilling spellings (`klbf` → `kip`, `ppg` → `lb/gal`,
//! `kft.lbf` → 1000 `lbf · ft`, …; [`ALIASES`]). From then on the case holds the SI value only.
//!
//! `uom` 0.38 states the customary units to the 7 significant digits of the NIST tables: its pound
//! is 0.4535924 kg (exactly 0.45359237), its pound-force 4.448222 N (exactly 4.4482216152605), its
//! US gallon 3.785412 L (exactly 3.785411784): values in lb, lbf, kip, gal and their compounds
//! carry a relative error below 1e-7, far below the accuracy of any drilling datum. Inches, feet,
//! rpm and every metric unit are exact.

use std::fmt;

/// The kind of a dimensional value, with its SI unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// Length [m].
    Length,
    /// Force [N].
    Force,
    /// Torque [N·m].
    Torque,
    /// Pressure or elastic modulus [Pa].
    Pressure,
    /// Mass density [kg/m³].
    Density,
    /// Angular velocity [rad/s].
    AngularVelocity,
    /// Mass [kg].
    Mass,
    /// Stiffness, force per length [N/m].
    Stiffness,
    /// Time [s].
    Time,
    /// Acceleration [m/s²].
    Acceleration,
}

/// Every quantity kind, in the order of the documentation.
pub const QUANTITIES: &[Quantity] = &[
    Quantity::Length,
    Quantity::Force,
    Quantity::Torque,
    Quantity::Pressure,
    Quantity::Density,
    Quantity::AngularVelocity,
    Quantity::Mass,
    Quantity::Stiffness,
    Quantity::Time,
    Quantity::Acceleration,
];

/// Drilling spellings of units and what they mean in `uom`'s terms: `(quantity, spelling, factor,
/// uom unit)`: `"<x> <spelling>"` is `"<x · factor> <uom unit>"`.
pub const ALIASES: &[(Quantity, &str, f64, &str)] = &[
    (Quantity::Force, "klbf", 1.0, "kip"),
    (Quantity::Force, "klb", 1.0, "kip"),
    (Quantity::Force, "kips", 1.0, "kip"),
    (Quantity::Torque, "N.m", 1.0, "N · m"),
    (Quantity::Torque, "N·m", 1.0, "N · m"),
    (Quantity::Torque, "Nm", 1.0, "N · m"),
    (Quantity::Torque, "kN.m", 1.0, "kN · m"),
    (Quantity::Torque, "kN·m", 1.0, "kN · m"),
    (Quantity::Torque, "kNm", 1.0, "kN · m"),
    (Quantity::Torque, "ft.lbf", 1.0, "lbf · ft"),
    (Quantity::Torque, "ft·lbf", 1.0, "lbf · ft"),
    (Quantity::Torque, "ft-lbf", 1.0, "lbf · ft"),
    (Quantity::Torque, "lbf.ft", 1.0, "lbf · ft"),
    (Quantity::Torque, "lbf·ft", 1.0, "lbf · ft"),
    (Quantity::Torque, "kft.lbf", 1e3, "lbf · ft"),
    (Quantity::Torque, "kft·lbf", 1e3, "lbf · ft"),
    (Quantity::Torque, "kft-lbf", 1e3, "lbf · ft"),
    (Quantity::Torque, "klbf.ft", 1e3, "lbf · ft"),
    (Quantity::Torque, "klbf·ft", 1e3, "lbf · ft"),
    (Quantity::Pressure, "ksi", 1.0, "kip/in²"),
    (Quantity::Pressure, "Mpsi", 1e3, "kip/in²"),
    (Quantity::Density, "ppg", 1.0, "lb/gal"),
    (Quantity::Density, "lbm/gal", 1.0, "lb/gal"),
    (Quantity::Density, "g/cc", 1.0, "g/cm³"),
    (Quantity::Density, "g/cm3", 1.0, "g/cm³"),
    (Quantity::Density, "kg/m3", 1.0, "kg/m³"),
    (Quantity::Density, "lb/ft3", 1.0, "lb/ft³"),
    (Quantity::Density, "pcf", 1.0, "lb/ft³"),
    (Quantity::AngularVelocity, "RPM", 1.0, "rpm"),
    (Quantity::AngularVelocity, "rev/min", 1.0, "rpm"),
    (Quantity::Stiffness, "lbf/in", 1.0, "lbf/in"),
    (Quantity::Stiffness, "klbf/in", 1e3, "lbf/in"),
    (Quantity::Acceleration, "m/s2", 1.0, "m/s²"),
    (Quantity::Acceleration, "ft/s2", 1.0, "ft/s²"),
];

impl Quantity {
    /// The SI unit a plain number is in.
    pub fn si_unit(self) -> &'static str {
        match self {
            Quantity::Length => "m",
            Quantity::Force => "N",
            Quantity::Torque => "N·m",
            Quantity::Pressure => "Pa",
            Quantity::Density => "kg/m³",
            Quantity::AngularVelocity => "rad/s",
            Quantity::Mass => "kg",
            Quantity::Stiffness => "N/m",
            Quantity::Time => "s",
            Quantity::Acceleration => "m/s²",
        }
    }

    /// Its name in messages ("a length").
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Length => "a length",
            Quantity::Force => "a force",
            Quantity::Torque => "a torque",
            Quantity::Pressure => "a pressure or modulus",
            Quantity::Density => "a density",
            Quantity::AngularVelocity => "an angular velocity",
            Quantity::Mass => "a mass",
            Quantity::Stiffness => "a stiffness (force per length)",
            Quantity::Time => "a time",
            Quantity::Acceleration => "an acceleration",
        }
    }

    /// The common units it accepts, as listed in messages and the documentation (every other unit
    /// `uom` knows for the quantity is accepted too).
    pub fn common_units(self) -> &'static [&'static str] {
        match self {
            Quantity::Length => &["m", "mm", "cm", "km", "in", "ft", "yd", "mi"],
            Quantity::Force => &["N", "kN", "MN", "lbf", "kip", "klbf", "kgf"],
            Quantity::Torque => &["N.m", "kN.m", "ft.lbf", "kft.lbf", "lbf · in"],
            Quantity::Pressure => &["Pa", "kPa", "MPa", "GPa", "bar", "psi", "ksi", "Mpsi"],
            Quantity::Density => &["kg/m³", "g/cm³", "ppg", "lb/gal", "lb/ft³"],
            Quantity::AngularVelocity => &["rad/s", "rpm", "rps", "°/s"],
            Quantity::Mass => &["kg", "g", "t", "lb"],
            Quantity::Stiffness => &["N/m", "kN/m", "MN/m", "lbf/in", "klbf/in"],
            Quantity::Time => &["s", "ms", "min", "h"],
            Quantity::Acceleration => &["m/s²", "ft/s²", "g₀"],
        }
    }

    /// An example value with a unit, for the documentation and the tests ("12.25 in").
    pub fn example(self) -> &'static str {
        match self {
            Quantity::Length => "12.25 in",
            Quantity::Force => "30 klbf",
            Quantity::Torque => "25 kft.lbf",
            Quantity::Pressure => "30 Mpsi",
            Quantity::Density => "8.5 ppg",
            Quantity::AngularVelocity => "120 rpm",
            Quantity::Mass => "1000 lb",
            Quantity::Stiffness => "100 klbf/in",
            Quantity::Time => "2 min",
            Quantity::Acceleration => "32.174 ft/s²",
        }
    }

    /// The phrase saying what a key of this kind takes, for messages.
    pub fn accepts(self) -> String {
        format!(
            "a number in {} or a string with {} unit, e.g. \"{}\" (units: {}, and every other unit \
             of the `uom` crate for {})",
            self.si_unit(),
            self.name(),
            self.example(),
            self.common_units().join(", "),
            &self.name()[self.name().find(' ').map_or(0, |i| i + 1)..]
        )
    }

    /// Converts `"<number> <unit>"` to the SI value (see the module documentation).
    pub fn parse(self, text: &str) -> Result<f64, UnitError> {
        let t = text.trim();
        let split = number_end(t);
        let (number, unit) = (t[..split].trim(), t[split..].trim());
        let err = |kind| UnitError {
            quantity: self,
            text: text.to_owned(),
            unit: unit.to_owned(),
            kind,
        };
        if number.is_empty() {
            return Err(err(UnitErrorKind::NoNumber));
        }
        let value: f64 = number.parse().map_err(|_| err(UnitErrorKind::NoNumber))?;
        if unit.is_empty() {
            return Err(err(UnitErrorKind::NoUnit));
        }
        let (factor, uom_unit) = ALIASES
            .iter()
            .find(|(q, spelling, _, _)| *q == self && *spelling == unit)
            .map_or((1.0, unit), |&(_, _, f, u)| (f, u));
        let scaled = value * factor;
        let converted = match self {
            Quantity::Length => uom_value::<uom::si::f64::Length>(scaled, uom_unit),
            Quantity::Force => uom_value::<uom::si::f64::Force>(scaled, uom_unit),
            Quantity::Torque => uom_value::<uom::si::f64::Torque>(scaled, uom_unit),
            Quantity::Pressure => uom_value::<uom::si::f64::Pressure>(scaled, uom_unit),
            Quantity::Density => uom_value::<uom::si::f64::MassDensity>(scaled, uom_unit),
            Quantity::AngularVelocity => {
                uom_value::<uom::si::f64::AngularVelocity>(scaled, uom_unit)
            }
            Quantity::Mass => uom_value::<uom::si::f64::Mass>(scaled, uom_unit),
            Quantity::Stiffness => uom_value::<uom::si::f64::SurfaceTension>(scaled, uom_unit),
            Quantity::Time => uom_value::<uom::si::f64::Time>(scaled, uom_unit),
            Quantity::Acceleration => uom_value::<uom::si::f64::Acceleration>(scaled, uom_unit),
        };
        converted.ok_or_else(|| err(UnitErrorKind::UnknownUnit))
    }
}

/// The SI value of `value` in `unit`, by `uom`'s parser of the quantity `Q`.
fn uom_value<Q: std::str::FromStr + SiValue>(value: f64, unit: &str) -> Option<f64> {
    // `uom` parses "<value> <unit>"; `{value:?}` round-trips the number exactly.
    format!("{value:?} {unit}")
        .parse::<Q>()
        .ok()
        .map(|q| q.si_value())
}

/// The SI value of a `uom` quantity.
trait SiValue {
    fn si_value(&self) -> f64;
}

macro_rules! si_value {
    ($($t:ty),*) => {$(
        impl SiValue for $t {
            fn si_value(&self) -> f64 {
                self.value
            }
        }
    )*};
}
si_value!(
    uom::si::f64::Length,
    uom::si::f64::Force,
    uom::si::f64::Torque,
    uom::si::f64::Pressure,
    uom::si::f64::MassDensity,
    uom::si::f64::AngularVelocity,
    uom::si::f64::Mass,
    uom::si::f64::SurfaceTension,
    uom::si::f64::Time,
    uom::si::f64::Acceleration
);

/// Byte index where the leading number of `t` ends (sign, digits, decimal point, exponent).
fn number_end(t: &str) -> usize {
    let b = t.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
        i += 1;
    }
    while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
        i += 1;
    }
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let mut j = i + 1;
        if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
            j += 1;
        }
        if j < b.len() && b[j].is_ascii_digit() {
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            i = j;
        }
    }
    i
}

/// What is wrong with a value written with a unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnitErrorKind {
    /// The text does not start with a number.
    NoNumber,
    /// A number without a unit, written as a string.
    NoUnit,
    /// The unit is not one of the quantity's.
    UnknownUnit,
}

/// A value with a unit that cannot be converted.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitError {
    /// The quantity the key holds.
    pub quantity: Quantity,
    /// The text given.
    pub text: String,
    /// The unit part of it.
    pub unit: String,
    /// What is wrong.
    pub kind: UnitErrorKind,
}

impl fmt::Display for UnitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let q = self.quantity;
        match self.kind {
            UnitErrorKind::NoNumber => write!(
                f,
                "\"{}\" does not start with a number; this key takes {}",
                self.text,
                q.accepts()
            ),
            UnitErrorKind::NoUnit => write!(
                f,
                "\"{}\" has no unit; write a plain number for {} or add a unit; this key takes {}",
                self.text,
                q.si_unit(),
                q.accepts()
            ),
            UnitErrorKind::UnknownUnit => write!(
                f,
                "unit `{}` is not a unit of {}; this key takes {}",
                self.unit,
                &q.name()[q.name().find(' ').map_or(0, |i| i + 1)..],
                q.accepts()
            ),
        }
    }
}

/// A serde visitor for "a number or a string with a unit" of one quantity.
struct MeasureVisitor(Quantity);

impl serde::de::Visitor<'_> for MeasureVisitor {
    type Value = f64;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0.accepts())
    }
    fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<f64, E> {
        Ok(v)
    }
    fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<f64, E> {
        Ok(v as f64)
    }
    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<f64, E> {
        Ok(v as f64)
    }
    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<f64, E> {
        self.0.parse(v).map_err(|e| E::custom(e.to_string()))
    }
}

/// Deserializes "a number in SI or a string with a unit" of quantity `q`.
pub fn deserialize_measure<'de, D: serde::Deserializer<'de>>(
    d: D,
    q: Quantity,
) -> Result<f64, D::Error> {
    d.deserialize_any(MeasureVisitor(q))
}

/// `deserialize_with` functions, one per quantity, for `f64` and `Option<f64>` fields.
macro_rules! measure_fns {
    ($($name:ident, $opt:ident => $q:expr;)*) => {$(
        #[doc = concat!("Deserializes a number or a string with a unit of `", stringify!($q), "`.")]
        pub fn $name<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
            deserialize_measure(d, $q)
        }
        #[doc = concat!("As [`", stringify!($name), "`], for an optional key.")]
        pub fn $opt<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
            deserialize_measure(d, $q).map(Some)
        }
    )*};
}

measure_fns! {
    length, length_opt => Quantity::Length;
    force, force_opt => Quantity::Force;
    torque, torque_opt => Quantity::Torque;
    pressure, pressure_opt => Quantity::Pressure;
    density, density_opt => Quantity::Density;
    angular_velocity, angular_velocity_opt => Quantity::AngularVelocity;
    mass, mass_opt => Quantity::Mass;
    stiffness, stiffness_opt => Quantity::Stiffness;
    time, time_opt => Quantity::Time;
    acceleration, acceleration_opt => Quantity::Acceleration;
}

/// The units console output uses (`--units`): SI (the default) or field units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DisplayUnits {
    /// SI: m, N, N·m, rad/s.
    #[default]
    Si,
    /// Field units: ft for depths, in for displacements, klbf, kft·lbf, psi, rpm (and ppg for
    /// densities, in for diameters).
    Field,
}

impl DisplayUnits {
    /// The name on the command line and in summaries.
    pub fn name(self) -> &'static str {
        match self {
            DisplayUnits::Si => "si",
            DisplayUnits::Field => "field",
        }
    }

    /// The unit of each kind of console value, as a JSON-ready list of `(what, unit)`.
    pub fn table(self) -> &'static [(&'static str, &'static str)] {
        match self {
            DisplayUnits::Si => &[
                ("depth", "m"),
                ("displacement", "m"),
                ("force", "N"),
                ("torque", "N·m"),
                ("stress", "Pa"),
                ("angular_velocity", "rad/s"),
                ("density", "kg/m³"),
            ],
            DisplayUnits::Field => &[
                ("depth", "ft"),
                ("displacement", "in"),
                ("force", "klbf"),
                ("torque", "kft·lbf"),
                ("stress", "psi"),
                ("angular_velocity", "rpm"),
                ("density", "ppg"),
            ],
        }
    }

    /// A depth or length [m] in these units, with the unit.
    pub fn depth(self, m: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (m, "m"),
            DisplayUnits::Field => (m / FOOT_M, "ft"),
        }
    }

    /// A displacement [m] (axial, lateral, an excursion) in these units, with the unit.
    pub fn displacement(self, m: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (m, "m"),
            DisplayUnits::Field => (m / INCH_M, "in"),
        }
    }

    /// A stress [Pa] in these units, with the unit.
    pub fn stress(self, pa: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (pa, "Pa"),
            DisplayUnits::Field => (pa / PSI_PA, "psi"),
        }
    }

    /// A force [N] in these units, with the unit.
    pub fn force(self, n: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (n, "N"),
            DisplayUnits::Field => (n / (1e3 * POUND_FORCE_N), "klbf"),
        }
    }

    /// A torque [N·m] in these units, with the unit.
    pub fn torque(self, nm: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (nm, "N·m"),
            DisplayUnits::Field => (nm / (1e3 * POUND_FORCE_N * FOOT_M), "kft·lbf"),
        }
    }

    /// An angular velocity [rad/s] in these units, with the unit.
    pub fn angular_velocity(self, rad_s: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (rad_s, "rad/s"),
            DisplayUnits::Field => (rad_s * 60.0 / std::f64::consts::TAU, "rpm"),
        }
    }

    /// A density [kg/m³] in these units, with the unit.
    pub fn density(self, kg_m3: f64) -> (f64, &'static str) {
        match self {
            DisplayUnits::Si => (kg_m3, "kg/m³"),
            DisplayUnits::Field => (kg_m3 * US_GALLON_M3 / POUND_KG, "ppg"),
        }
    }
}

/// The `units` entry of `summary.json`: what the console lines and figures of the run use, and
/// that the CSV columns and every number in the JSON files are SI (their names carry the unit).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct UnitsSummary {
    /// `"si"` or `"field"` (`--units`).
    pub console: String,
    /// Unit of each kind of console value.
    pub console_units: std::collections::BTreeMap<String, String>,
    /// Always `"si"`: CSV columns and JSON numbers keep SI, named in each column or key.
    pub files: String,
    /// The SI unit of every column of each CSV file the run wrote (`"timeseries.csv"` →
    /// `"bit_speed_rad_s"` → `"rad/s"`; `"1"` for counts and indices), from the column names'
    /// suffixes ([`column_unit`]).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub columns: std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>,
}

impl UnitsSummary {
    /// This entry with the units of `file`'s `columns` added.
    pub fn with_columns<S: AsRef<str>>(mut self, file: &str, columns: &[S]) -> Self {
        self.columns.insert(
            file.to_owned(),
            columns
                .iter()
                .map(|c| (c.as_ref().to_owned(), column_unit(c.as_ref()).to_owned()))
                .collect(),
        );
        self
    }
}

/// The SI unit a column name carries in its suffix: `_rad_s` rad/s, `_m_s` m/s, `_nm` N·m,
/// `_pa` Pa, `_rad` rad, `_m` m, `_n` N, `_a` A, `_s` s; `"1"` for anything else (node and window
/// indices, counts).
pub fn column_unit(name: &str) -> &'static str {
    const SUFFIXES: [(&str, &str); 9] = [
        ("_rad_s", "rad/s"),
        ("_m_s", "m/s"),
        ("_nm", "N·m"),
        ("_pa", "Pa"),
        ("_rad", "rad"),
        ("_m", "m"),
        ("_n", "N"),
        ("_a", "A"),
        ("_s", "s"),
    ];
    // Statistics columns carry the channel's unit: `bit_speed_rad_s_mean`, `…_se_std`.
    let base = ["_se_mean", "_se_std", "_mean", "_std"]
        .iter()
        .find_map(|s| name.strip_suffix(s))
        .unwrap_or(name);
    SUFFIXES
        .iter()
        .find(|(s, _)| base.ends_with(s))
        .map_or("1", |(_, u)| u)
}

impl Default for UnitsSummary {
    fn default() -> Self {
        DisplayUnits::Si.summary()
    }
}

impl DisplayUnits {
    /// The `units` entry of `summary.json` for console output in these units.
    pub fn summary(self) -> UnitsSummary {
        UnitsSummary {
            console: self.name().to_owned(),
            console_units: self
                .table()
                .iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
            files: "si".to_owned(),
            columns: Default::default(),
        }
    }
}

/// The foot, exactly [m] (display only; input goes through `uom`).
pub const FOOT_M: f64 = 0.3048;
/// The pound-force, exactly [N] (display only).
pub const POUND_FORCE_N: f64 = 4.448_221_615_260_5;
/// The pound, exactly [kg] (display only).
pub const POUND_KG: f64 = 0.453_592_37;
/// The US gallon, exactly [m³] (display only).
pub const US_GALLON_M3: f64 = 3.785_411_784e-3;
/// The inch, exactly [m] (display only).
pub const INCH_M: f64 = 0.0254;
/// The psi (lbf/in²) [Pa] (display only).
pub const PSI_PA: f64 = POUND_FORCE_N / (INCH_M * INCH_M);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_number_and_unit() {
        assert_eq!(Quantity::Length.parse("5 in").unwrap(), 5.0 * 0.0254);
        assert_eq!(Quantity::Length.parse("5in").unwrap(), 5.0 * 0.0254);
        assert_eq!(Quantity::Length.parse(" 1e3 ft ").unwrap(), 1e3 * 0.3048);
        assert_eq!(
            Quantity::Length.parse("5 furlong").unwrap_err().kind,
            UnitErrorKind::UnknownUnit
        );
        assert_eq!(
            Quantity::Length.parse("5").unwrap_err().kind,
            UnitErrorKind::NoUnit
        );
        assert_eq!(
            Quantity::Length.parse("in").unwrap_err().kind,
            UnitErrorKind::NoNumber
        );
        // A unit of another quantity is refused.
        assert!(Quantity::Length.parse("5 kg").is_err());
    }
}
