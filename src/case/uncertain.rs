//! Uncertain case values (docs/model.md §20): the `[[uncertain]]` list of a case.
//!
//! Each entry names a real-valued case key by its dotted path (`bit.mu0`,
//! `sections[1].outer_diameter_m`, `materials.steel.youngs_modulus_pa`) and gives it a
//! distribution. [`check`] refuses, at load time and located in the file, a path that is not a
//! real-valued key of the case (with the closest key as a suggestion), parameters that do not
//! define the distribution, and a distribution whose support leaves the key's rule (a normal on a
//! positive-only value, say); it also checks the case with every uncertain value at its
//! distribution's centre. [`UncertainDoc::case_with`] writes drawn values into the case text and
//! reads and validates the result like any case file.

use super::keys::{KEYS, KeyType, Rule, key_doc};
use super::validate::{self, PathSeg, Violation, display_path, fmt_num};
use super::{Case, diagnostics::closest_name};
use serde::{Deserialize, Serialize};

/// One uncertain case value.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Uncertain {
    /// Dotted path of a real-valued case key, e.g. `bit.mu0` or `sections[1].outer_diameter_m`.
    pub path: String,
    /// The distribution.
    pub distribution: DistributionKind,
    /// Mean (normal, lognormal) or mean of the parent normal (truncated-normal), in the key's SI
    /// unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean: Option<f64>,
    /// Standard deviation (normal, lognormal) or that of the parent normal (truncated-normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub std: Option<f64>,
    /// Lower bound (uniform, truncated-normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low: Option<f64>,
    /// Upper bound (uniform, truncated-normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub high: Option<f64>,
}

/// The distributions an uncertain value may have.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum DistributionKind {
    /// Normal with `mean` and `std`.
    Normal,
    /// Lognormal with the given `mean` and `std` of the value itself.
    Lognormal,
    /// Uniform on `[low, high]`.
    Uniform,
    /// Normal with `mean` and `std` restricted to `[low, high]` (one bound may be left out).
    TruncatedNormal,
}

/// Names of the distributions (`uncertain[].distribution`).
pub const DISTRIBUTION_NAMES: &[&str] = &["normal", "lognormal", "uniform", "truncated-normal"];

impl DistributionKind {
    /// The name used in case files.
    pub fn name(self) -> &'static str {
        match self {
            DistributionKind::Normal => "normal",
            DistributionKind::Lognormal => "lognormal",
            DistributionKind::Uniform => "uniform",
            DistributionKind::TruncatedNormal => "truncated-normal",
        }
    }
}

impl Uncertain {
    /// The centre of the distribution: the mean (clamped into the bounds of a truncated normal),
    /// or the midpoint of a uniform. `None` if the parameters are missing.
    pub fn centre(&self) -> Option<f64> {
        match self.distribution {
            DistributionKind::Normal | DistributionKind::Lognormal => self.mean,
            DistributionKind::Uniform => Some(0.5 * (self.low? + self.high?)),
            DistributionKind::TruncatedNormal => {
                let m = self.mean?;
                Some(
                    m.max(self.low.unwrap_or(f64::NEG_INFINITY))
                        .min(self.high.unwrap_or(f64::INFINITY)),
                )
            }
        }
    }
}

/// Parses a dotted key path: keys separated by `.`, array indices as `[i]`, keys that are not
/// bare TOML keys in double quotes (`materials."high strength".density_kg_m3`).
pub fn parse_path(s: &str) -> Result<Vec<PathSeg>, String> {
    let mut out = Vec::new();
    let chars: Vec<char> = s.chars().collect();
    let mut i = 0;
    let bad = |why: &str| {
        Err(format!(
            "`{s}` is not a key path ({why}); write e.g. `bit.mu0` or `sections[1].outer_diameter_m`"
        ))
    };
    if chars.is_empty() {
        return bad("empty");
    }
    let mut expect_key = true;
    while i < chars.len() {
        let c = chars[i];
        if expect_key {
            let mut key = String::new();
            if c == '"' {
                i += 1;
                while i < chars.len() && chars[i] != '"' {
                    key.push(chars[i]);
                    i += 1;
                }
                if i >= chars.len() {
                    return bad("unclosed quote");
                }
                i += 1;
            } else {
                while i < chars.len()
                    && (chars[i].is_ascii_alphanumeric() || chars[i] == '_' || chars[i] == '-')
                {
                    key.push(chars[i]);
                    i += 1;
                }
            }
            if key.is_empty() {
                return bad("empty key");
            }
            out.push(PathSeg::Key(key));
            expect_key = false;
        } else if c == '.' {
            i += 1;
            expect_key = true;
            if i >= chars.len() {
                return bad("ends with `.`");
            }
        } else if c == '[' {
            let close = chars[i..].iter().position(|&c| c == ']');
            let Some(close) = close else {
                return bad("unclosed `[`");
            };
            let digits: String = chars[i + 1..i + close].iter().collect();
            let Ok(n) = digits.trim().parse::<usize>() else {
                return bad("an index must be a whole number");
            };
            out.push(PathSeg::Index(n));
            i += close + 1;
        } else {
            return bad(&format!("unexpected `{c}`"));
        }
    }
    Ok(out)
}

/// The registry form of a path: indices as `[]`, the material name as `<name>`
/// (`sections[].outer_diameter_m`, `materials.<name>.youngs_modulus_pa`).
pub fn generic_path(path: &[PathSeg]) -> String {
    let mut out = String::new();
    for (i, seg) in path.iter().enumerate() {
        match seg {
            PathSeg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                if i == 1 && matches!(&path[0], PathSeg::Key(m) if m == "materials") {
                    out.push_str("<name>");
                } else {
                    out.push_str(k);
                }
            }
            PathSeg::Index(_) => out.push_str("[]"),
        }
    }
    out
}

/// Tables whose keys are numerical settings rather than physical or operating values.
const SETTINGS: &[&str] = &["simulation", "monte_carlo", "uncertain"];

/// Registry paths of the keys that may be uncertain: the real-valued keys outside [`SETTINGS`].
pub fn uncertain_key_paths() -> Vec<&'static str> {
    KEYS.iter()
        .filter(|k| matches!(k.ty, KeyType::Float | KeyType::Measure(_)))
        .filter(|k| !SETTINGS.iter().any(|s| k.path.starts_with(s)))
        .map(|k| k.path)
        .collect()
}

/// The (lower, upper, lower inclusive, upper inclusive) range a key's rule allows.
fn allowed_range(rule: Rule) -> (f64, f64, bool, bool) {
    match rule {
        Rule::Positive => (0.0, f64::INFINITY, false, false),
        Rule::NonNegative => (0.0, f64::INFINITY, true, false),
        Rule::Between(a, b) => (a, b, false, false),
        Rule::Any | Rule::AtLeast(_) => (f64::NEG_INFINITY, f64::INFINITY, false, false),
    }
}

fn seg(base: &[PathSeg], key: &str) -> Vec<PathSeg> {
    let mut p = base.to_vec();
    p.push(PathSeg::key(key));
    p
}

/// The case text as a TOML table, and the parsed paths of its uncertain values.
#[derive(Debug, Clone)]
pub struct UncertainDoc {
    table: toml::Table,
    /// The key path of each `[[uncertain]]` entry, in order.
    pub paths: Vec<Vec<PathSeg>>,
}

/// Why [`UncertainDoc::case_with`] could not give a case.
#[derive(Debug, Clone, PartialEq)]
pub enum DrawError {
    /// The drawn values make the case unreadable (should not happen for checked entries).
    Parse(String),
    /// The drawn case breaks rules of the case (docs/model.md §2–§12).
    Invalid(Vec<Violation>),
}

impl UncertainDoc {
    /// The document of a case `text` whose `[[uncertain]]` entries passed [`check`].
    pub fn new(text: &str, entries: &[Uncertain]) -> Result<Self, String> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        table.remove("uncertain");
        let paths = entries
            .iter()
            .map(|u| parse_path(&u.path))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { table, paths })
    }

    /// The case with the uncertain values set to `values` (in the entries' order), read and
    /// validated like a case file, with its set points resolved (docs/model.md §11).
    pub fn case_with(&self, values: &[f64]) -> Result<Case, DrawError> {
        let mut t = self.table.clone();
        for (path, &v) in self.paths.iter().zip(values) {
            set_path(&mut t, path, v).map_err(DrawError::Parse)?;
        }
        let mut case: Case = toml::Value::Table(t)
            .try_into()
            .map_err(|e: toml::de::Error| DrawError::Parse(e.to_string()))?;
        let violations = validate::validate(&case);
        if !violations.is_empty() {
            return Err(DrawError::Invalid(violations));
        }
        validate::resolve_set_points(&mut case);
        Ok(case)
    }
}

/// Sets the value at `path` (creating missing plain tables on the way).
fn set_path(t: &mut toml::Table, path: &[PathSeg], v: f64) -> Result<(), String> {
    let mut root = toml::Value::Table(std::mem::take(t));
    let r = set_value(&mut root, path, v);
    if let toml::Value::Table(back) = root {
        *t = back;
    }
    r
}

fn set_value(node: &mut toml::Value, path: &[PathSeg], v: f64) -> Result<(), String> {
    match path {
        [] => Err("empty path".into()),
        [PathSeg::Key(k)] => match node {
            toml::Value::Table(t) => {
                t.insert(k.clone(), toml::Value::Float(v));
                Ok(())
            }
            _ => Err(format!("`{k}` is not in a table")),
        },
        [PathSeg::Key(k), rest @ ..] => match node {
            toml::Value::Table(t) => {
                let child = t
                    .entry(k.clone())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                set_value(child, rest, v)
            }
            _ => Err(format!("`{k}` is not in a table")),
        },
        [PathSeg::Index(n), rest @ ..] => match node {
            toml::Value::Array(a) => match a.get_mut(*n) {
                Some(child) => set_value(child, rest, v),
                None => Err(format!("no entry [{n}]")),
            },
            _ => Err(format!("[{n}] is not an array entry")),
        },
    }
}

/// Looks `path` up in the case text's table: `Ok(true)` if the key is there, `Ok(false)` if only
/// its last key (or plain tables on the way) is missing, `Err(i)` if segment `i` (an array entry
/// or a named table) does not exist.
fn lookup(t: &toml::Table, path: &[PathSeg]) -> Result<bool, usize> {
    let mut cur = Some(toml::Value::Table(t.clone()));
    for (i, s) in path.iter().enumerate() {
        let Some(v) = cur.take() else {
            // A plain table on the way is missing: only allowed for Key segments of tables.
            return match s {
                PathSeg::Key(_) => Ok(false),
                PathSeg::Index(_) => Err(i),
            };
        };
        cur = match (s, v) {
            (PathSeg::Key(k), toml::Value::Table(tab)) => match tab.get(k) {
                Some(x) => Some(x.clone()),
                None => {
                    // Named tables (materials.<name>) and arrays of tables must exist.
                    let registry = generic_path(&path[..=i]);
                    let must_exist = i == 1 && registry.starts_with("materials.")
                        || key_doc(&registry).is_some_and(|d| d.ty == KeyType::TableArray)
                        || path
                            .get(i + 1)
                            .is_some_and(|n| matches!(n, PathSeg::Index(_)));
                    if must_exist && i + 1 < path.len() {
                        return Err(i);
                    }
                    None
                }
            },
            (PathSeg::Index(n), toml::Value::Array(a)) => match a.get(*n) {
                Some(x) => Some(x.clone()),
                None => return Err(i),
            },
            _ => return Err(i),
        };
    }
    Ok(cur.is_some())
}

/// Checks each `[[uncertain]]` entry on its own (called by [`validate::validate`]): the path is a
/// real-valued key of the case (a suggestion when it is not), once; the parameters define the
/// distribution; its support lies inside the key's rule. Each violation is located at
/// `uncertain[i].path`, `.distribution` or the offending parameter.
pub fn check_entries(case: &Case) -> Vec<Violation> {
    let mut out = Vec::new();
    let mut seen: Vec<(String, usize)> = Vec::new();
    for (i, u) in case.uncertain.iter().enumerate() {
        let base = vec![PathSeg::key("uncertain"), PathSeg::Index(i)];
        check_entry(u, &base, &mut seen, i, &mut out);
    }
    out
}

/// Checks the entries of a valid `case` against its `text` (called by
/// [`super::parse_case`]): every path names an entry that is in the case (a section, material or
/// set-point change that exists), and the case with every uncertain value at its distribution's
/// centre ([`Uncertain::centre`]) is a valid case.
pub fn check_in_text(case: &Case, text: &str) -> Vec<Violation> {
    let mut out = Vec::new();
    if case.uncertain.is_empty() {
        return out;
    }
    let Ok(table) = toml::from_str::<toml::Table>(text) else {
        return out;
    };
    for (i, u) in case.uncertain.iter().enumerate() {
        let Ok(path) = parse_path(&u.path) else {
            continue;
        };
        if let Err(at) = lookup(&table, &path) {
            out.push(Violation {
                path: vec![
                    PathSeg::key("uncertain"),
                    PathSeg::Index(i),
                    PathSeg::key("path"),
                ],
                value: format!("{:?}", u.path),
                rule: format!(
                    "names `{}`, which is not in the case",
                    display_path(&path[..=at])
                ),
            });
        }
    }
    if out.is_empty() {
        let centres: Vec<f64> = case
            .uncertain
            .iter()
            .map(|u| u.centre().unwrap_or(f64::NAN))
            .collect();
        match UncertainDoc::new(text, &case.uncertain).map(|d| d.case_with(&centres)) {
            Ok(Ok(_)) => {}
            Ok(Err(DrawError::Invalid(vs))) => {
                for v in vs {
                    let shown = display_path(&v.path);
                    let entry = case
                        .uncertain
                        .iter()
                        .position(|u| parse_path(&u.path).is_ok_and(|p| p == v.path));
                    let path = match entry {
                        Some(i) => vec![PathSeg::key("uncertain"), PathSeg::Index(i)],
                        None => v.path.clone(),
                    };
                    out.push(Violation {
                        path,
                        value: v.value.clone(),
                        rule: format!(
                            "with every uncertain value at its distribution's centre, `{shown}` = \
                             {}: {}",
                            v.value, v.rule
                        ),
                    });
                }
            }
            Ok(Err(DrawError::Parse(e))) | Err(e) => out.push(Violation {
                path: vec![PathSeg::key("uncertain")],
                value: String::new(),
                rule: format!("the case with the uncertain values set cannot be read: {e}"),
            }),
        }
    }
    out
}

fn check_entry(
    u: &Uncertain,
    base: &[PathSeg],
    seen: &mut Vec<(String, usize)>,
    i: usize,
    out: &mut Vec<Violation>,
) {
    let push = |out: &mut Vec<Violation>, key: &str, value: String, rule: String| {
        out.push(Violation {
            path: seg(base, key),
            value,
            rule,
        });
    };
    let quoted = format!("{:?}", u.path);
    let path = match parse_path(&u.path) {
        Ok(p) => p,
        Err(e) => return push(out, "path", quoted, e),
    };
    let generic = generic_path(&path);
    let candidates = uncertain_key_paths();
    let Some(doc) = key_doc(&generic) else {
        let hint = closest_name(&generic, &candidates)
            .map(|c| format!("; did you mean `{c}`?"))
            .unwrap_or_default();
        return push(
            out,
            "path",
            quoted,
            format!("is not a key of the case{hint} (see docs/case-format.md)"),
        );
    };
    if SETTINGS.iter().any(|s| generic.starts_with(s)) {
        return push(
            out,
            "path",
            quoted,
            "is a numerical setting, not a physical or operating value: it cannot be uncertain"
                .into(),
        );
    }
    if !matches!(doc.ty, KeyType::Float | KeyType::Measure(_)) {
        return push(
            out,
            "path",
            quoted,
            format!(
                "is a {} key; only real-valued keys can be uncertain",
                doc.ty.describe()
            ),
        );
    }
    let shown = display_path(&path);
    if let Some((_, j)) = seen.iter().find(|(p, _)| *p == shown) {
        return push(
            out,
            "path",
            quoted,
            format!("is uncertain already in uncertain[{j}]"),
        );
    }
    seen.push((shown.clone(), i));

    // Parameters.
    use DistributionKind as D;
    let (needs, forbids): (&[&str], &[&str]) = match u.distribution {
        D::Normal | D::Lognormal => (&["mean", "std"], &["low", "high"]),
        D::Uniform => (&["low", "high"], &["mean", "std"]),
        D::TruncatedNormal => (&["mean", "std"], &[]),
    };
    let get = |k: &str| match k {
        "mean" => u.mean,
        "std" => u.std,
        "low" => u.low,
        _ => u.high,
    };
    let name = u.distribution.name();
    let mut ok = true;
    for k in needs {
        if get(k).is_none() {
            push(
                out,
                k,
                String::new(),
                format!("is required by a {name} distribution"),
            );
            ok = false;
        }
    }
    for k in forbids {
        if let Some(v) = get(k) {
            let hint = if *k == "low" || *k == "high" {
                "; for bounds use `truncated-normal`"
            } else {
                ""
            };
            push(
                out,
                k,
                fmt_num(v),
                format!("is not a parameter of a {name} distribution{hint}"),
            );
            ok = false;
        }
    }
    for k in ["mean", "std", "low", "high"] {
        if let Some(v) = get(k)
            && !v.is_finite()
        {
            push(out, k, fmt_num(v), "must be finite".into());
            ok = false;
        }
    }
    if !ok {
        return;
    }
    if let Some(s) = u.std {
        let positive = u.distribution == D::TruncatedNormal;
        if positive && !(s > 0.0) {
            return push(
                out,
                "std",
                fmt_num(s),
                "must be > 0 for a truncated-normal distribution".into(),
            );
        }
        if !(s >= 0.0) {
            return push(out, "std", fmt_num(s), "must be ≥ 0".into());
        }
    }
    let (lo, hi) = (u.low, u.high);
    match u.distribution {
        D::Uniform => {
            let (l, h) = (lo.unwrap_or(0.0), hi.unwrap_or(0.0));
            if !(l <= h) {
                return push(
                    out,
                    "high",
                    fmt_num(h),
                    format!("must be ≥ `low` = {}", fmt_num(l)),
                );
            }
        }
        D::TruncatedNormal => {
            if lo.is_none() && hi.is_none() {
                return push(
                    out,
                    "distribution",
                    format!("{name:?}"),
                    "needs at least one bound, `low` or `high`".into(),
                );
            }
            if let (Some(l), Some(h)) = (lo, hi)
                && !(l < h)
            {
                return push(
                    out,
                    "high",
                    fmt_num(h),
                    format!("must be > `low` = {}", fmt_num(l)),
                );
            }
            let (m, s) = (u.mean.unwrap_or(0.0), u.std.unwrap_or(1.0));
            let a = lo.map_or(f64::NEG_INFINITY, |l| (l - m) / s);
            let b = hi.map_or(f64::INFINITY, |h| (h - m) / s);
            let mass = normal_cdf(b) - normal_cdf(a);
            if !(mass >= MIN_TRUNCATED_MASS) {
                return push(
                    out,
                    "distribution",
                    format!("{name:?}"),
                    format!(
                        "the bounds hold {mass:.3e} of the normal's probability (at least {MIN_TRUNCATED_MASS:e} is needed for draws by rejection): move the bounds or the mean"
                    ),
                );
            }
        }
        D::Lognormal => {
            let m = u.mean.unwrap_or(0.0);
            if !(m > 0.0) {
                return push(
                    out,
                    "mean",
                    fmt_num(m),
                    "must be > 0 for a lognormal distribution".into(),
                );
            }
        }
        D::Normal => {}
    }

    // Support against the key's rule.
    let (a, b, a_in, b_in) = allowed_range(doc.rule);
    let rule_text = doc.rule.describe();
    let degenerate = u.std == Some(0.0);
    let (s_lo, s_hi) = match u.distribution {
        D::Normal if degenerate => (u.mean.unwrap_or(0.0), u.mean.unwrap_or(0.0)),
        D::Normal => (f64::NEG_INFINITY, f64::INFINITY),
        D::Lognormal if degenerate => (u.mean.unwrap_or(0.0), u.mean.unwrap_or(0.0)),
        D::Lognormal => (0.0, f64::INFINITY),
        D::Uniform => (lo.unwrap_or(0.0), hi.unwrap_or(0.0)),
        D::TruncatedNormal => (lo.unwrap_or(f64::NEG_INFINITY), hi.unwrap_or(f64::INFINITY)),
    };
    // A lognormal's support (0, ∞) is open at 0.
    let open_low = u.distribution == D::Lognormal && !degenerate;
    let low_ok = if a == f64::NEG_INFINITY {
        true
    } else if a_in || open_low {
        s_lo >= a
    } else {
        s_lo > a
    };
    let high_ok = if b == f64::INFINITY {
        true
    } else if b_in {
        s_hi <= b
    } else {
        s_hi < b
    };
    if !(low_ok && high_ok) {
        let support = format!("[{}, {}]", fmt_num(s_lo), fmt_num(s_hi))
            .replace("-inf", "−∞")
            .replace("inf", "∞");
        let fix = match u.distribution {
            D::Normal => "use lognormal, uniform or truncated-normal with bounds inside the rule",
            D::Lognormal => "use uniform or truncated-normal with bounds inside the rule",
            _ => "move the bounds inside the rule",
        };
        push(
            out,
            "distribution",
            format!("{name:?}"),
            format!("can give values in {support}, but `{shown}` must be {rule_text}: {fix}"),
        );
    }
}

/// The least probability a truncated normal's bounds must hold (draws are by rejection).
pub const MIN_TRUNCATED_MASS: f64 = 1e-3;

/// The standard normal distribution function Φ(x) = erfc(−x/√2)/2.
pub fn normal_cdf(x: f64) -> f64 {
    if x == f64::INFINITY {
        return 1.0;
    }
    if x == f64::NEG_INFINITY {
        return 0.0;
    }
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// The complementary error function, by the Chebyshev fit of Numerical Recipes (`erfcc`,
/// relative error below 1.2e-7 everywhere).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_parse_and_generalise() {
        let p = parse_path("sections[1].outer_diameter_m").unwrap();
        assert_eq!(
            p,
            vec![
                PathSeg::key("sections"),
                PathSeg::Index(1),
                PathSeg::key("outer_diameter_m")
            ]
        );
        assert_eq!(generic_path(&p), "sections[].outer_diameter_m");
        let m = parse_path("materials.\"high strength\".density_kg_m3").unwrap();
        assert_eq!(generic_path(&m), "materials.<name>.density_kg_m3");
        assert!(parse_path("bit..mu0").is_err());
        assert!(parse_path("sections[x].length_m").is_err());
    }

    #[test]
    fn erfc_matches_known_values() {
        // erfc(0) = 1, erfc(1) = 0.157299207050285, erfc(2) = 0.004677734981047.
        assert!((erfc(0.0) - 1.0).abs() < 1e-7);
        assert!((erfc(1.0) - 0.157_299_207_050_285).abs() < 1e-7);
        assert!((erfc(2.0) - 0.004_677_734_981_047).abs() < 1e-8);
        assert!((normal_cdf(1.959_963_984_540_054) - 0.975).abs() < 1e-7);
    }
}
