//! Physical and numerical rules a parsed [`Case`] must satisfy before a run.
//!
//! [`validate`] returns every rule that is broken, each as a [`Violation`] carrying the key path of
//! the offending value, so [`super::diagnostics`] can point at the line of the case file. The rules
//! follow docs/model.md: the string and mesh (§2), Rayleigh damping (§4), stabilizers (§5), loads (§6),
//! bit–rock law (§7), wall contact (§8), top drive (§9), noise (§10), set points (§11) and time
//! integration (§12). Every number must also be finite.

use super::{Case, Section, StepSize};
use std::fmt;

/// One step of a key path into the case file: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum PathSeg {
    /// A key of a table (or inline table).
    Key(String),
    /// An index into an array or array of tables.
    Index(usize),
}

impl PathSeg {
    /// A [`PathSeg::Key`].
    pub fn key(k: &str) -> Self {
        PathSeg::Key(k.to_owned())
    }
}

/// Writes a key path the way a reader finds it in the file: `sections[1].inner_diameter_m`.
/// Keys that are not bare TOML keys are quoted (`materials."high strength".density_kg_m3`).
pub fn display_path(path: &[PathSeg]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            PathSeg::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                let bare = !k.is_empty()
                    && k.chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
                if bare {
                    out.push_str(k);
                } else {
                    out.push_str(&format!("{k:?}"));
                }
            }
            PathSeg::Index(i) => out.push_str(&format!("[{i}]")),
        }
    }
    out
}

/// A broken rule: where (key path), what (the value as text) and which rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Key path of the offending value (or of the table/entry the rule is about).
    pub path: Vec<PathSeg>,
    /// The offending value, as text.
    pub value: String,
    /// The rule, phrased to follow the value: "must be > 0".
    pub rule: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "`{}` = {}: {}",
            display_path(&self.path),
            self.value,
            self.rule
        )
    }
}

/// Tolerance [m] within which a depth coincides with a node (docs/model.md §5): 1e-6 of the string
/// length, and never less than 1 µm.
pub fn node_depth_tolerance_m(total_length_m: f64) -> f64 {
    1e-6 * total_length_m.abs().max(1.0)
}

/// Where a depth falls on the mesh of docs/model.md §2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NodeLookup {
    /// The depth coincides with this node (0 = top); `lateral` tells whether it carries `v, w, θv, θw`.
    Node {
        /// Global node index, top = 0.
        index: usize,
        /// Node depth [m].
        depth_m: f64,
        /// Whether the node carries the lateral DOFs (node of, or shared with, a lateral section).
        lateral: bool,
    },
    /// The depth lies between two nodes at these depths [m].
    Between(f64, f64),
    /// The depth is above the top or below the bit; the string spans `[0, total]` [m].
    Outside(f64),
}

/// Locates `depth_m` on the mesh of `sections` (docs/model.md §2: cumulative section lengths, each split
/// into equal elements; node depths are computed from the section start as in the mesh builder).
/// Returns `None` if a section has a non-positive or non-finite length, no elements, or more
/// elements than [`MAX_ELEMENTS`] in all. For many lookups build a [`NodeLocator`] once.
pub fn node_at_depth(sections: &[Section], depth_m: f64) -> Option<NodeLookup> {
    NodeLocator::new(sections).map(|l| l.locate(depth_m))
}

/// The most elements a case may have, over all its sections (docs/model.md §2). A mesh this fine is far
/// beyond any drill string's needs (1 mm elements over 10 km); the memory the model then needs is
/// checked against the machine when the model is built.
pub const MAX_ELEMENTS: usize = 10_000_000;

/// The most time steps (`duration_s / dt_s`) a run may take: 10⁹ (hours of computing even for the
/// paper's 106-DOF model, which takes about 2 µs a step).
pub const MAX_STEPS: f64 = 1e9;

/// The most samples a Monte Carlo run may have: 2⁵³, up to which every count is exact in the
/// double precision of the statistics (docs/model.md §14).
pub const MAX_SAMPLES: u64 = 1 << 53;

/// The smallest relative tolerance of the adaptive integrator: below it the error control asks for
/// more than double precision resolves.
pub const MIN_RTOL: f64 = 1e-14;

/// Node lookups on one mesh in `O(log sections)` each (see [`node_at_depth`]).
#[derive(Debug, Clone)]
pub struct NodeLocator<'a> {
    sections: &'a [Section],
    /// Depth of each section's start [m] (accumulated as the mesh builder does).
    starts: Vec<f64>,
    /// Index of each section's first node.
    first_nodes: Vec<usize>,
    total: f64,
    tol: f64,
}

impl<'a> NodeLocator<'a> {
    /// `None` if a section has a non-positive or non-finite length, no elements, or the sections
    /// hold more than [`MAX_ELEMENTS`] elements.
    pub fn new(sections: &'a [Section]) -> Option<Self> {
        if sections.is_empty()
            || sections
                .iter()
                .any(|s| !(s.length_m.is_finite() && s.length_m > 0.0) || s.elements == 0)
        {
            return None;
        }
        let mut starts = Vec::with_capacity(sections.len());
        let mut first_nodes = Vec::with_capacity(sections.len());
        let (mut start, mut first_node) = (0.0, 0usize);
        for s in sections {
            starts.push(start);
            first_nodes.push(first_node);
            start += s.length_m;
            first_node = first_node.checked_add(s.elements)?;
        }
        if first_node > MAX_ELEMENTS {
            return None;
        }
        let total: f64 = sections.iter().map(|s| s.length_m).sum();
        Some(Self {
            sections,
            starts,
            first_nodes,
            total,
            tol: node_depth_tolerance_m(total),
        })
    }

    /// Where `depth_m` falls on the mesh.
    pub fn locate(&self, depth_m: f64) -> NodeLookup {
        let (sections, tol, total) = (self.sections, self.tol, self.total);
        if !depth_m.is_finite() || depth_m < -tol || depth_m > total + tol {
            return NodeLookup::Outside(total);
        }
        let end_of = |si: usize| self.starts[si] + sections[si].length_m;
        // The first section whose end (plus the tolerance) is at or below the depth; ends grow.
        let (mut lo, mut hi) = (0, sections.len());
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if depth_m > end_of(mid) + tol {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let si = lo.min(sections.len() - 1);
        let (s, start, end) = (&sections[si], self.starts[si], end_of(si));
        let first_node = self.first_nodes[si];
        let is_last = si + 1 == sections.len();
        {
            let n = s.elements;
            let h = s.length_m / n as f64;
            let node_depth = |k: usize| {
                if k == n { end } else { start + k as f64 * h }
            };
            let rel = ((depth_m - start) / h).clamp(0.0, n as f64);
            let below = (rel.floor() as usize).min(n);
            let above = (rel.ceil() as usize).min(n);
            for k in [below, above] {
                let d = node_depth(k);
                if (d - depth_m).abs() <= tol {
                    // The section's first node is shared with the section above, its last with
                    // the one below; such a node is lateral if either neighbour is.
                    let lateral = s.lateral
                        || (k == 0 && si > 0 && sections[si - 1].lateral)
                        || (k == n && !is_last && sections[si + 1].lateral);
                    return NodeLookup::Node {
                        index: first_node + k,
                        depth_m: d,
                        lateral,
                    };
                }
            }
            NodeLookup::Between(node_depth(below), node_depth(above))
        }
    }
}

/// Cross-section area `A = π/4 (D² − d²)` [m²] (docs/model.md §2).
pub fn section_area_m2(section: &Section) -> f64 {
    super::formulas::tube_area(section.outer_diameter_m, section.inner_diameter_m)
}

/// Total (buoyed) weight `W = Σ ρ g A L (1 − ρ_m/ρ) + Σ m_s g (1 − ρ_m/ρ_s)` [N] of string and
/// stabilizers (docs/model.md §6, §21), `ρ_s` the density of the section a stabilizer sits in.
/// `None` if a section names a material that is not defined.
pub fn total_weight_n(case: &Case) -> Option<f64> {
    let g = case.environment.gravity_m_s2;
    let rho_m = case.fluid.density_kg_m3;
    let mut w = 0.0;
    for s in &case.sections {
        let m = case.materials.get(&s.material)?;
        w += m.density_kg_m3
            * g
            * section_area_m2(s)
            * s.length_m
            * super::buoyancy_factor(m.density_kg_m3, rho_m);
    }
    for st in &case.stabilizers {
        w += st.mass_kg * g * stabilizer_buoyancy(case, st.depth_m)?;
    }
    Some(w)
}

/// Index of the section a depth lies in: the first whose span `[start, end)` holds it (the last
/// section also holds its end, the bit), so a node on a boundary belongs to the section below.
pub fn section_index_at(sections: &[Section], depth_m: f64) -> usize {
    let mut start = 0.0;
    for (i, s) in sections.iter().enumerate() {
        let end = start + s.length_m;
        if depth_m < end {
            return i;
        }
        start = end;
    }
    sections.len().saturating_sub(1)
}

/// Buoyancy factor of a stabilizer at `depth_m`: that of the material of the section it sits in
/// (docs/model.md §21). `None` if that section names an undefined material.
pub fn stabilizer_buoyancy(case: &Case, depth_m: f64) -> Option<f64> {
    if case.fluid.density_kg_m3 == 0.0 || case.sections.is_empty() {
        return Some(1.0);
    }
    let s = &case.sections[section_index_at(&case.sections, depth_m)];
    let m = case.materials.get(&s.material)?;
    Some(super::buoyancy_factor(
        m.density_kg_m3,
        case.fluid.density_kg_m3,
    ))
}

/// Rate of penetration `ROP = c₁ F₀ √ω_d + c₂` [m/s] at the set point (ω_d, r_h), with
/// `F₀ = WOB_static = (1 − r_h) W` (docs/model.md §6–§7).
pub fn rate_of_penetration_m_s(case: &Case, weight_n: f64, omega_d: f64, r_h: f64) -> f64 {
    super::formulas::rate_of_penetration(
        case.bit.rop_c1,
        case.bit.rop_c2_m_s,
        (1.0 - r_h) * weight_n,
        omega_d,
    )
}

/// Formats a number for a message: plain for ordinary magnitudes (`0.127`, `1000`), exponent
/// notation for very large or small ones (`2.1e11`, `-1.9e-4`).
pub fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".to_owned()
    } else if !v.is_finite() {
        format!("{v}")
    } else if !(1e-3..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A derived value for a message, rounded to 6 significant digits.
pub fn fmt_derived(v: f64) -> String {
    let rounded = format!("{v:.5e}").parse::<f64>().unwrap_or(v);
    fmt_num(rounded)
}

/// Radial wall clearance of section `i` [m] (docs/model.md §8): its own `clearance_m`, else
/// `(hole − D)/2` with `borehole.hole_diameter_m`, else `borehole.clearance_m`.
pub fn section_clearance_m(case: &Case, i: usize) -> f64 {
    let s = &case.sections[i];
    s.clearance_m.unwrap_or_else(|| {
        case.borehole
            .hole_diameter_m
            .map_or(case.borehole.clearance_m, |h| {
                0.5 * (h - s.outer_diameter_m)
            })
    })
}

/// Radial wall clearance at stabilizer `i` [m], if its blade diameter is given:
/// `(hole − blade)/2` (docs/model.md §8).
pub fn stabilizer_clearance_m(case: &Case, i: usize) -> Option<f64> {
    let st = &case.stabilizers[i];
    Some(0.5 * (case.borehole.hole_diameter_m? - st.blade_diameter_m?))
}

/// Builds a key path from a base and one more key.
fn at(base: &[PathSeg], key: &str) -> Vec<PathSeg> {
    let mut p = base.to_vec();
    p.push(PathSeg::key(key));
    p
}

/// Builds a key path from a base and one more index.
fn idx(base: &[PathSeg], i: usize) -> Vec<PathSeg> {
    let mut p = base.to_vec();
    p.push(PathSeg::Index(i));
    p
}

/// Collects violations; each check returns whether the value passed.
#[derive(Default)]
struct Checker {
    out: Vec<Violation>,
}

impl Checker {
    fn push(&mut self, path: Vec<PathSeg>, value: String, rule: impl Into<String>) {
        self.out.push(Violation {
            path,
            value,
            rule: rule.into(),
        });
    }

    fn finite(&mut self, path: Vec<PathSeg>, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.push(path, fmt_num(v), "must be a finite number");
            false
        }
    }

    fn positive(&mut self, path: Vec<PathSeg>, v: f64) -> bool {
        if !self.finite(path.clone(), v) {
            return false;
        }
        if v > 0.0 {
            true
        } else {
            self.push(path, fmt_num(v), "must be > 0");
            false
        }
    }

    fn non_negative(&mut self, path: Vec<PathSeg>, v: f64) -> bool {
        if !self.finite(path.clone(), v) {
            return false;
        }
        if v >= 0.0 {
            true
        } else {
            self.push(path, fmt_num(v), "must be ≥ 0");
            false
        }
    }

    /// `lo < v < hi`.
    fn open_interval(&mut self, path: Vec<PathSeg>, v: f64, lo: f64, hi: f64) -> bool {
        if !self.finite(path.clone(), v) {
            return false;
        }
        if lo < v && v < hi {
            true
        } else {
            let rule = format!(
                "must lie strictly between {} and {} ({} < value < {})",
                fmt_num(lo),
                fmt_num(hi),
                fmt_num(lo),
                fmt_num(hi)
            );
            self.push(path, fmt_num(v), rule);
            false
        }
    }

    /// The hook-load ratio r_h of docs/model.md §6 lies in (0, 1): the hook carries part of the weight,
    /// the bit the rest.
    fn hook_load_ratio(&mut self, path: Vec<PathSeg>, v: f64) -> bool {
        self.open_interval(path, v, 0.0, 1.0)
    }
}

/// The rule on the number of steps `duration / dt` (at most [`MAX_STEPS`]); `Err` holds the rule
/// as it follows the step's value in a message. For `duration` and `dt` both > 0.
pub fn steps_rule(duration: f64, dt: f64) -> Result<(), String> {
    let steps = duration / dt;
    if steps <= MAX_STEPS {
        Ok(())
    } else {
        Err(format!(
            "must be ≥ {} s (or the duration ≤ {} s): a run takes at most {} time steps \
             (duration / dt), and {} s / {} s is {} steps",
            fmt_derived(duration / MAX_STEPS),
            fmt_derived(dt * MAX_STEPS),
            fmt_num(MAX_STEPS),
            fmt_num(duration),
            fmt_num(dt),
            fmt_derived(steps)
        ))
    }
}

/// Number of the steps `k Δt`, `k = 0 … n_steps`, a window `[t0, t1]` holds (with the window
/// metrics' tolerance of `10⁻³ Δt` at each end, docs/model.md §13).
pub fn steps_in_window(t0: f64, t1: f64, dt: f64, n_steps: u64) -> u64 {
    let eps = 1e-3 * dt;
    let first = ((t0 - eps) / dt).ceil().max(0.0);
    let last = ((t1 + eps) / dt).floor().min(n_steps as f64);
    if last >= first {
        (last - first) as u64 + 1
    } else {
        0
    }
}

/// The rule on the relative tolerance of the adaptive integrator: `MIN_RTOL ≤ rtol < 1`.
pub fn rtol_rule(rtol: f64) -> Result<(), String> {
    if !rtol.is_finite() {
        Err("must be a finite number".into())
    } else if !(rtol > 0.0) {
        Err("must be > 0".into())
    } else if rtol >= 1.0 {
        Err("must be < 1".into())
    } else if rtol < MIN_RTOL {
        Err(format!(
            "must be ≥ {MIN_RTOL:e}: a smaller relative tolerance is below the resolution of \
             double precision"
        ))
    } else {
        Ok(())
    }
}

/// Checks every rule on `case` and returns all violations (empty when the case is valid).
pub fn validate(case: &Case) -> Vec<Violation> {
    let mut c = Checker::default();

    // Materials (docs/model.md §2).
    let materials_before = c.out.len();
    for (name, m) in &case.materials {
        let base = vec![PathSeg::key("materials"), PathSeg::key(name)];
        c.positive(at(&base, "youngs_modulus_pa"), m.youngs_modulus_pa);
        c.positive(at(&base, "shear_modulus_pa"), m.shear_modulus_pa);
        c.positive(at(&base, "density_kg_m3"), m.density_kg_m3);
    }
    let materials_ok = c.out.len() == materials_before;

    // Sections (docs/model.md §2).
    let sections_path = vec![PathSeg::key("sections")];
    if case.sections.is_empty() {
        c.push(
            sections_path.clone(),
            "[]".into(),
            "must list at least one section",
        );
    }
    let mut sections_ok = !case.sections.is_empty();
    let mut elements_before = 0usize;
    for (i, s) in case.sections.iter().enumerate() {
        let base = idx(&sections_path, i);
        let before = c.out.len();
        c.positive(at(&base, "length_m"), s.length_m);
        let outer_ok = c.positive(at(&base, "outer_diameter_m"), s.outer_diameter_m);
        if c.non_negative(at(&base, "inner_diameter_m"), s.inner_diameter_m)
            && outer_ok
            && s.inner_diameter_m >= s.outer_diameter_m
        {
            c.push(
                at(&base, "inner_diameter_m"),
                fmt_num(s.inner_diameter_m),
                format!(
                    "must be less than outer_diameter_m = {}",
                    fmt_num(s.outer_diameter_m)
                ),
            );
        }
        if s.elements < 1 {
            c.push(at(&base, "elements"), s.elements.to_string(), "must be ≥ 1");
        } else if elements_before <= MAX_ELEMENTS && s.elements > MAX_ELEMENTS - elements_before {
            let rule = if elements_before == 0 {
                format!("must be ≤ {MAX_ELEMENTS} (the most elements a case may have)")
            } else {
                format!(
                    "must be ≤ {} (a case may have at most {MAX_ELEMENTS} elements in all; the \
                     sections above hold {elements_before})",
                    MAX_ELEMENTS - elements_before
                )
            };
            c.push(at(&base, "elements"), s.elements.to_string(), rule);
        }
        elements_before = elements_before.saturating_add(s.elements);
        if !case.materials.contains_key(&s.material) {
            let known = if case.materials.is_empty() {
                "none are defined".to_owned()
            } else {
                let names: Vec<String> =
                    case.materials.keys().map(|k| format!("\"{k}\"")).collect();
                format!("defined: {}", names.join(", "))
            };
            c.push(
                at(&base, "material"),
                format!("\"{}\"", s.material),
                format!("must name a material under [materials] ({known})"),
            );
        }
        sections_ok &= c.out.len() == before;
    }

    // Environment (docs/model.md §6) and damping (docs/model.md §4).
    let gravity_ok = c.non_negative(
        vec![PathSeg::key("environment"), PathSeg::key("gravity_m_s2")],
        case.environment.gravity_m_s2,
    );
    let damping = vec![PathSeg::key("damping")];
    c.non_negative(at(&damping, "alpha_per_s"), case.damping.alpha_per_s);
    c.non_negative(at(&damping, "beta_s"), case.damping.beta_s);

    // Stabilizers (docs/model.md §5).
    let stabilizers_path = vec![PathSeg::key("stabilizers")];
    let mut masses_ok = true;
    let locator = if sections_ok {
        NodeLocator::new(&case.sections)
    } else {
        None
    };
    for (i, st) in case.stabilizers.iter().enumerate() {
        let base = idx(&stabilizers_path, i);
        masses_ok &= c.non_negative(at(&base, "mass_kg"), st.mass_kg);
        c.non_negative(at(&base, "lateral_stiffness_n_m"), st.lateral_stiffness_n_m);
        c.non_negative(at(&base, "tilt_stiffness_nm_rad"), st.tilt_stiffness_nm_rad);
        c.non_negative(at(&base, "eccentricity_m"), st.eccentricity_m);
        let depth_path = at(&base, "depth_m");
        if !c.finite(depth_path.clone(), st.depth_m) {
            continue;
        }
        let Some(locator) = &locator else {
            continue;
        };
        match locator.locate(st.depth_m) {
            NodeLookup::Outside(total) => c.push(
                depth_path,
                fmt_num(st.depth_m),
                format!(
                    "must lie on the string, between 0 and its length {} m",
                    fmt_num(total)
                ),
            ),
            lookup @ (NodeLookup::Between(..) | NodeLookup::Node { lateral: false, .. }) => {
                let node = match lookup {
                    NodeLookup::Node { index, depth_m, .. } => format!(
                        "the node at {} m (node {index}) has no lateral DOFs (it belongs only to \
                         sections with lateral = false)",
                        fmt_num(depth_m)
                    ),
                    _ => {
                        let si = section_index_at(&case.sections, st.depth_m);
                        if case.sections[si].lateral {
                            continue;
                        }
                        format!(
                            "the node placed at {} m lies in sections[{si}], which has \
                             lateral = false",
                            fmt_num(st.depth_m)
                        )
                    }
                };
                let lateral_uses = [
                    (
                        "lateral_stiffness_n_m",
                        st.lateral_stiffness_n_m != 0.0,
                        fmt_num(st.lateral_stiffness_n_m),
                    ),
                    (
                        "tilt_stiffness_nm_rad",
                        st.tilt_stiffness_nm_rad != 0.0,
                        fmt_num(st.tilt_stiffness_nm_rad),
                    ),
                    (
                        "eccentricity_m",
                        st.eccentricity_m != 0.0,
                        fmt_num(st.eccentricity_m),
                    ),
                    ("wall_contact", st.wall_contact, st.wall_contact.to_string()),
                ];
                for (key, used, value) in lateral_uses {
                    if used {
                        c.push(
                            at(&base, key),
                            value,
                            format!("needs a node with lateral DOFs, but {node}"),
                        );
                    }
                }
            }
            NodeLookup::Node { .. } => {}
        }
    }

    // Borehole wall contact (docs/model.md §8): each section's clearance, from its own key, the hole
    // diameter or the borehole's clearance; a stabilizer's blade gauge.
    let bh = vec![PathSeg::key("borehole")];
    check_clearances(&mut c, case, &bh);
    if let Some(kw) = case.borehole.wall_stiffness_n_m {
        c.positive(at(&bh, "wall_stiffness_n_m"), kw);
    }
    c.non_negative(
        at(&bh, "friction_coefficient"),
        case.borehole.friction_coefficient,
    );
    c.non_negative(
        at(&bh, "friction_radius_m"),
        case.borehole.friction_radius_m,
    );

    // Rock (docs/model.md §7): G₀ = E₀/(2(1+ν)) and k_c = G₀ r₀/(1−ν) need −1 < ν < 0.5.
    let rock = vec![PathSeg::key("rock")];
    c.positive(at(&rock, "youngs_modulus_pa"), case.rock.youngs_modulus_pa);
    c.open_interval(
        at(&rock, "poisson_ratio"),
        case.rock.poisson_ratio,
        -1.0,
        0.5,
    );
    c.positive(at(&rock, "density_kg_m3"), case.rock.density_kg_m3);
    c.positive(
        at(&rock, "foundation_radius_m"),
        case.rock.foundation_radius_m,
    );
    c.non_negative(
        at(&rock, "surface_amplitude_m"),
        case.rock.surface_amplitude_m,
    );
    c.non_negative(at(&rock, "surface_lobes"), case.rock.surface_lobes);

    // Bit (docs/model.md §7).
    let bit = vec![PathSeg::key("bit")];
    let bit_before = c.out.len();
    c.positive(at(&bit, "radius_m"), case.bit.radius_m);
    c.non_negative(at(&bit, "mu0"), case.bit.mu0);
    c.finite(at(&bit, "alpha1_s_rad"), case.bit.alpha1_s_rad);
    c.non_negative(at(&bit, "alpha2_s2_rad2"), case.bit.alpha2_s2_rad2);
    c.finite(at(&bit, "nu_f_s_rad"), case.bit.nu_f_s_rad);
    c.non_negative(at(&bit, "xi0"), case.bit.xi0);
    c.finite(at(&bit, "rop_c1"), case.bit.rop_c1);
    c.finite(at(&bit, "rop_c2_m_s"), case.bit.rop_c2_m_s);
    let bit_ok = c.out.len() == bit_before;

    // Top drive (docs/model.md §9).
    let td = vec![PathSeg::key("top_drive")];
    c.positive(at(&td, "inductance_h"), case.top_drive.inductance_h);
    c.positive(at(&td, "resistance_ohm"), case.top_drive.resistance_ohm);
    c.positive(
        at(&td, "motor_constant_v_s_rad"),
        case.top_drive.motor_constant_v_s_rad,
    );
    c.positive(at(&td, "gear_ratio"), case.top_drive.gear_ratio);
    c.finite(
        at(&td, "initial_current_a"),
        case.top_drive.initial_current_a,
    );
    c.non_negative(at(&td, "inertia_kg_m2"), case.top_drive.inertia_kg_m2);
    // Speed control (docs/model.md §18).
    let tdc = &case.top_drive;
    for (key, v) in [
        ("kp_nm_s_rad", tdc.kp_nm_s_rad),
        ("ki_nm_rad", tdc.ki_nm_rad),
    ] {
        if let Some(v) = v {
            c.non_negative(at(&td, key), v);
        }
    }
    if let Some(v) = tdc.torque_limit_nm {
        c.positive(at(&td, "torque_limit_nm"), v);
    }
    if tdc.control == crate::case::TopDriveControl::PiSpeed {
        if tdc.inertia_kg_m2 == 0.0 {
            c.push(
                at(&td, "inertia_kg_m2"),
                fmt_num(tdc.inertia_kg_m2),
                "must be > 0 with control = \"pi_speed\" (the controller drives the top-drive \
                 inertia J_td; docs/model.md §18)",
            );
        }
        for (key, v) in [
            ("kp_nm_s_rad", tdc.kp_nm_s_rad),
            ("ki_nm_rad", tdc.ki_nm_rad),
        ] {
            if v.is_none() {
                c.push(
                    at(&td, key),
                    "(missing)".to_string(),
                    "is required with control = \"pi_speed\" (docs/model.md §18; `drillsim tune` \
                     computes it)",
                );
            }
        }
    }

    // Noise (docs/model.md §10).
    c.non_negative(
        vec![PathSeg::key("noise"), PathSeg::key("intensity")],
        case.noise.intensity,
    );

    // Monte Carlo (docs/model.md §14): a standard deviation needs two samples.
    if let Some(n) = case.monte_carlo.samples {
        let path = vec![PathSeg::key("monte_carlo"), PathSeg::key("samples")];
        if n < 2 {
            c.push(
                path,
                n.to_string(),
                "must be ≥ 2 (a standard deviation needs two samples)",
            );
        } else if n > MAX_SAMPLES {
            c.push(
                path,
                n.to_string(),
                format!(
                    "must be ≤ {MAX_SAMPLES} (2^53, the largest count exact in double precision)"
                ),
            );
        }
    }

    // Simulation (docs/model.md §12).
    let sim = vec![PathSeg::key("simulation")];
    let s = &case.simulation;
    let duration_ok = c.positive(at(&sim, "duration_s"), s.duration_s);
    match s.dt_s {
        StepSize::Seconds(dt) if c.positive(at(&sim, "dt_s"), dt) => {
            if duration_ok && dt >= s.duration_s {
                c.push(
                    at(&sim, "dt_s"),
                    fmt_num(dt),
                    format!("must be less than duration_s = {}", fmt_num(s.duration_s)),
                );
            } else if duration_ok && let Err(rule) = steps_rule(s.duration_s, dt) {
                c.push(at(&sim, "dt_s"), fmt_num(dt), rule);
            }
            if c.finite(at(&sim, "output_interval_s"), s.output_interval_s)
                && s.output_interval_s < dt
            {
                c.push(
                    at(&sim, "output_interval_s"),
                    fmt_num(s.output_interval_s),
                    format!("must be ≥ dt_s = {}", fmt_num(dt)),
                );
            }
        }
        _ => {
            c.positive(at(&sim, "output_interval_s"), s.output_interval_s);
        }
    }
    if let Some(rtol) = s.rtol
        && c.finite(at(&sim, "rtol"), rtol)
        && let Err(rule) = rtol_rule(rtol)
    {
        c.push(at(&sim, "rtol"), fmt_num(rtol), rule);
    }
    if let Some(atol) = s.atol {
        c.positive(at(&sim, "atol"), atol);
    }

    // Drilling fluid (docs/model.md §21): lighter than every material, or the string floats.
    let fluid_path = vec![PathSeg::key("fluid"), PathSeg::key("density_kg_m3")];
    let rho_m = case.fluid.density_kg_m3;
    let mut fluid_ok = c.non_negative(fluid_path.clone(), rho_m);
    if fluid_ok && rho_m > 0.0 {
        for (name, m) in &case.materials {
            if m.density_kg_m3.is_finite() && rho_m >= m.density_kg_m3 {
                c.push(
                    fluid_path.clone(),
                    fmt_num(rho_m),
                    format!(
                        "must be less than the density of every material (materials.{name} has \
                         {} kg/m³): the buoyed weight ρ g A (1 − ρ_m/ρ) must be > 0 (docs/model.md §21)",
                        fmt_num(m.density_kg_m3)
                    ),
                );
                fluid_ok = false;
                break;
            }
        }
    }

    // Operation: set points and their changes (docs/model.md §11).
    let op = vec![PathSeg::key("operation")];
    let ops_before = c.out.len();
    let weight = if sections_ok && materials_ok && gravity_ok && masses_ok && fluid_ok {
        total_weight_n(case).filter(|w| w.is_finite() && *w > 0.0)
    } else {
        None
    };
    let o = &case.operation;
    check_speed(
        &mut c,
        &op,
        o.desired_speed_rad_s,
        o.desired_speed_rpm,
        true,
    );
    if o.off_bottom {
        check_off_bottom_load(&mut c, &op, Some(o.hook_load_ratio), o.wob_n);
    } else {
        check_load(&mut c, &op, Some(o.hook_load_ratio), o.wob_n, weight, true);
    }
    let mut off_bottom = o.off_bottom;
    let changes_path = at(&op, "changes");
    let mut previous_time: Option<(usize, f64)> = None;
    for (i, ch) in case.operation.changes.iter().enumerate() {
        let base = idx(&changes_path, i);
        let time_path = at(&base, "time_s");
        if c.non_negative(time_path.clone(), ch.time_s) {
            if duration_ok && ch.time_s >= s.duration_s {
                c.push(
                    time_path.clone(),
                    fmt_num(ch.time_s),
                    format!(
                        "must be less than simulation.duration_s = {}",
                        fmt_num(s.duration_s)
                    ),
                );
            }
            if let Some((j, prev)) = previous_time
                && ch.time_s <= prev
            {
                c.push(
                    time_path,
                    fmt_num(ch.time_s),
                    format!(
                        "must be later than the previous change \
                         (operation.changes[{j}].time_s = {})",
                        fmt_num(prev)
                    ),
                );
            }
            previous_time = Some((i, ch.time_s));
        }
        let sets_speed = ch.desired_speed_rad_s.is_some() || ch.desired_speed_rpm.is_some();
        let sets_load = ch.hook_load_ratio.is_some() || ch.wob_n.is_some();
        if !sets_speed && !sets_load && ch.off_bottom.is_none() {
            c.push(
                base.clone(),
                format!("{{ time_s = {} }}", fmt_num(ch.time_s)),
                "must set desired_speed_rad_s (or desired_speed_rpm), hook_load_ratio (or wob_n) \
                 or off_bottom",
            );
        }
        if sets_speed {
            check_speed(
                &mut c,
                &base,
                ch.desired_speed_rad_s.unwrap_or(f64::NAN),
                ch.desired_speed_rpm,
                ch.desired_speed_rad_s.is_some(),
            );
        }
        if c.non_negative(at(&base, "ramp_s"), ch.ramp_s) && ch.ramp_s > 0.0 {
            let end = ch.time_s + ch.ramp_s;
            if let Some(next) = case.operation.changes.get(i + 1)
                && next.time_s.is_finite()
                && end > next.time_s
            {
                c.push(
                    at(&base, "ramp_s"),
                    fmt_num(ch.ramp_s),
                    format!(
                        "must end by the next change: time_s + ramp_s = {} s is later than \
                         operation.changes[{}].time_s = {} s",
                        fmt_num(end),
                        i + 1,
                        fmt_num(next.time_s)
                    ),
                );
            }
        }
        match ch.off_bottom {
            Some(true) => {
                check_off_bottom_load(&mut c, &base, ch.hook_load_ratio, ch.wob_n);
                off_bottom = true;
            }
            Some(false) | None if sets_load => {
                check_load(&mut c, &base, ch.hook_load_ratio, ch.wob_n, weight, false);
                off_bottom = false;
            }
            Some(false) => {
                if off_bottom {
                    c.push(
                        at(&base, "off_bottom"),
                        "false".into(),
                        "sets the bit back on bottom, so the change must also give wob_n or \
                         hook_load_ratio",
                    );
                }
                off_bottom = false;
            }
            None => {}
        }
    }
    let ops_ok = c.out.len() == ops_before;

    // Rate of penetration at every set point (docs/model.md §7): δ_c = 2π ROP/ω_d enters √(δ_c/r_b).
    if bit_ok
        && ops_ok
        && let Some(weight) = weight
    {
        check_rop_at_set_points(&mut c, case, weight, &op, &changes_path);
    }

    // Uncertain values (docs/model.md §20).
    c.out.extend(super::uncertain::check_entries(case));
    c.out
}

/// Checks `ROP > 0` at the initial set point and after every change (docs/model.md §7, §11).
fn check_rop_at_set_points(
    c: &mut Checker,
    case: &Case,
    weight: f64,
    op: &[PathSeg],
    changes_path: &[PathSeg],
) {
    for (i, p) in set_points(case, weight).into_iter().enumerate() {
        if p.off_bottom {
            continue;
        }
        let path = if i == 0 {
            op.to_vec()
        } else {
            idx(changes_path, i - 1)
        };
        check_rop(
            c,
            case,
            weight,
            path,
            p.time_s,
            p.desired_speed_rad_s,
            p.hook_load_ratio,
        );
    }
}

/// One set point of a case in SI, resolved from whichever keys gave it (docs/model.md §11).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResolvedSetPoint {
    /// Start of the change (0 for the initial set point) [s].
    pub time_s: f64,
    /// Ramp from the previous set point [s]; 0 is a step.
    pub ramp_s: f64,
    /// ω_d [rad/s].
    pub desired_speed_rad_s: f64,
    /// r_h (1 off bottom).
    pub hook_load_ratio: f64,
    /// The bit is off bottom.
    pub off_bottom: bool,
}

/// `rpm` in rad/s (by `uom`'s revolution per minute, 2π/60 rad/s).
pub fn rpm_to_rad_s(rpm: f64) -> f64 {
    super::units::Quantity::AngularVelocity
        .parse(&format!("{rpm:?} rpm"))
        .unwrap_or(f64::NAN)
}

/// The initial set point and one per change, resolved: speeds from rad/s or rpm, loads from r_h or
/// `wob_n` (`r_h = 1 − WOB/W` for the total buoyed weight `weight`), `r_h = 1` off bottom.
pub fn set_points(case: &Case, weight: f64) -> Vec<ResolvedSetPoint> {
    let o = &case.operation;
    let speed = |rad_s: Option<f64>, rpm: Option<f64>| match rpm {
        Some(r) => Some(rpm_to_rad_s(r)),
        None => rad_s,
    };
    let load = |r_h: Option<f64>, wob: Option<f64>| match wob {
        Some(w) => Some(1.0 - w / weight),
        None => r_h,
    };
    let initial_speed = speed(
        Some(o.desired_speed_rad_s).filter(|w| !w.is_nan()),
        o.desired_speed_rpm,
    );
    let mut p = ResolvedSetPoint {
        time_s: 0.0,
        ramp_s: 0.0,
        desired_speed_rad_s: initial_speed.unwrap_or(f64::NAN),
        hook_load_ratio: if o.off_bottom {
            1.0
        } else {
            load(Some(o.hook_load_ratio), o.wob_n).unwrap_or(f64::NAN)
        },
        off_bottom: o.off_bottom,
    };
    let mut out = vec![p];
    for ch in &o.changes {
        p.time_s = ch.time_s;
        p.ramp_s = ch.ramp_s;
        if let Some(w) = speed(ch.desired_speed_rad_s, ch.desired_speed_rpm) {
            p.desired_speed_rad_s = w;
        }
        let new_load = load(ch.hook_load_ratio, ch.wob_n);
        match ch.off_bottom {
            Some(true) => p.off_bottom = true,
            Some(false) => p.off_bottom = false,
            None if new_load.is_some() => p.off_bottom = false,
            None => {}
        }
        if p.off_bottom {
            p.hook_load_ratio = 1.0;
        } else if let Some(r) = new_load {
            p.hook_load_ratio = r;
        }
        out.push(p);
    }
    out
}

/// Rewrites the set points of a validated case in the resolved SI form (docs/model.md §11): every speed
/// in `desired_speed_rad_s`, every load in `hook_load_ratio` (1 off bottom), `desired_speed_rpm`
/// and `wob_n` cleared. A case that gave them in SI is unchanged.
pub fn resolve_set_points(case: &mut Case) {
    let Some(weight) = total_weight_n(case) else {
        return;
    };
    let points = set_points(case, weight);
    let o = &mut case.operation;
    o.desired_speed_rad_s = points[0].desired_speed_rad_s;
    o.hook_load_ratio = points[0].hook_load_ratio;
    o.desired_speed_rpm = None;
    o.wob_n = None;
    for (ch, p) in o.changes.iter_mut().zip(&points[1..]) {
        if let Some(rpm) = ch.desired_speed_rpm.take() {
            ch.desired_speed_rad_s = Some(rpm_to_rad_s(rpm));
        }
        if ch.wob_n.take().is_some() || (p.off_bottom && ch.off_bottom == Some(true)) {
            ch.hook_load_ratio = Some(p.hook_load_ratio);
        }
    }
}

/// The speed of a set point: exactly one of `desired_speed_rad_s` (`rad_s`, NaN when absent at
/// the top level; `has_rad_s` whether it was written) and `desired_speed_rpm`, > 0.
fn check_speed(c: &mut Checker, base: &[PathSeg], rad_s: f64, rpm: Option<f64>, has_rad_s: bool) {
    let given_rad_s = has_rad_s && !rad_s.is_nan();
    match (given_rad_s, rpm) {
        (true, Some(r)) => c.push(
            at(base, "desired_speed_rpm"),
            fmt_num(r),
            format!(
                "give the speed once: desired_speed_rad_s = {} is given too (exactly one of \
                 desired_speed_rad_s, desired_speed_rpm)",
                fmt_num(rad_s)
            ),
        ),
        (false, Some(r)) => {
            c.positive(at(base, "desired_speed_rpm"), r);
        }
        (true, None) => {
            c.positive(at(base, "desired_speed_rad_s"), rad_s);
        }
        (false, None) => c.push(
            at(base, "desired_speed_rad_s"),
            "nan (absent)".into(),
            "is required: give desired_speed_rad_s or desired_speed_rpm (a finite number > 0)",
        ),
    }
}

/// The load of a set point on bottom: exactly one of `hook_load_ratio` (in (0, 1)) and `wob_n`
/// (in (0, W)); `r_h` NaN or `None` when absent.
fn check_load(
    c: &mut Checker,
    base: &[PathSeg],
    r_h: Option<f64>,
    wob: Option<f64>,
    weight: Option<f64>,
    initial: bool,
) {
    // At the top level NaN is the absent key; in a change, `None` is.
    let r_h = r_h.filter(|r| !(initial && r.is_nan()));
    match (r_h, wob) {
        (Some(r), Some(w)) => c.push(
            at(base, "wob_n"),
            fmt_num(w),
            format!(
                "give the load once: hook_load_ratio = {} is given too (exactly one of \
                 hook_load_ratio, wob_n)",
                fmt_num(r)
            ),
        ),
        (None, Some(w)) => {
            if c.positive(at(base, "wob_n"), w)
                && let Some(weight) = weight
                && w >= weight
            {
                c.push(
                    at(base, "wob_n"),
                    fmt_num(w),
                    format!(
                        "must be less than the total (buoyed) weight of the string W = {} N: the \
                         hook carries r_h W with r_h = 1 − WOB/W > 0",
                        fmt_derived(weight)
                    ),
                );
            }
        }
        (Some(r), None) => {
            c.hook_load_ratio(at(base, "hook_load_ratio"), r);
        }
        (None, None) if initial => c.push(
            at(base, "hook_load_ratio"),
            "nan (absent)".into(),
            "is required on bottom: give hook_load_ratio (0 < r_h < 1) or wob_n (0 < WOB < W), \
             or off_bottom = true",
        ),
        (None, None) => {}
    }
}

/// Off bottom the hook carries the whole weight: no `wob_n`, and `hook_load_ratio` absent or 1.
fn check_off_bottom_load(c: &mut Checker, base: &[PathSeg], r_h: Option<f64>, wob: Option<f64>) {
    if let Some(w) = wob {
        c.push(
            at(base, "wob_n"),
            fmt_num(w),
            "must be left out with off_bottom = true (the bit is lifted: WOB = 0)",
        );
    }
    if let Some(r) = r_h.filter(|r| !r.is_nan() && *r != 1.0) {
        c.push(
            at(base, "hook_load_ratio"),
            fmt_num(r),
            "must be left out with off_bottom = true (the hook carries the whole weight, r_h = 1)",
        );
    }
}

/// Each section's wall clearance (its own `clearance_m`, else `(hole − D)/2`, else
/// `borehole.clearance_m`) must be > 0; a stabilizer's blade needs the hole diameter and must fit.
fn check_clearances(c: &mut Checker, case: &Case, bh: &[PathSeg]) {
    let b = &case.borehole;
    let default_given = !b.clearance_m.is_nan();
    if default_given {
        c.positive(at(bh, "clearance_m"), b.clearance_m);
    }
    if let Some(hole) = b.hole_diameter_m {
        if default_given {
            c.push(
                at(bh, "hole_diameter_m"),
                fmt_num(hole),
                format!(
                    "give the clearance once: borehole.clearance_m = {} is given too (each \
                     section's clearance is (hole − D)/2 with the hole diameter)",
                    fmt_num(b.clearance_m)
                ),
            );
        } else if c.positive(at(bh, "hole_diameter_m"), hole) {
            for (i, s) in case.sections.iter().enumerate() {
                if s.clearance_m.is_none()
                    && s.outer_diameter_m.is_finite()
                    && s.outer_diameter_m >= hole
                {
                    c.push(
                        at(bh, "hole_diameter_m"),
                        fmt_num(hole),
                        format!(
                            "must be larger than the outer diameter of sections[{i}] ({} m), \
                             or that section must give its own clearance_m",
                            fmt_num(s.outer_diameter_m)
                        ),
                    );
                }
            }
        }
    }
    let sections = vec![PathSeg::key("sections")];
    let mut missing = false;
    for (i, s) in case.sections.iter().enumerate() {
        match s.clearance_m {
            Some(g) => {
                c.positive(at(&idx(&sections, i), "clearance_m"), g);
            }
            None => missing |= !default_given && b.hole_diameter_m.is_none(),
        }
    }
    if missing {
        c.push(
            at(bh, "clearance_m"),
            "nan (absent)".into(),
            "is required: give borehole.clearance_m, borehole.hole_diameter_m, or clearance_m \
             in every section",
        );
    }
    let stabilizers = vec![PathSeg::key("stabilizers")];
    for (i, st) in case.stabilizers.iter().enumerate() {
        let Some(blade) = st.blade_diameter_m else {
            continue;
        };
        let path = at(&idx(&stabilizers, i), "blade_diameter_m");
        if !c.positive(path.clone(), blade) {
            continue;
        }
        match b.hole_diameter_m {
            None => c.push(
                path,
                fmt_num(blade),
                "needs borehole.hole_diameter_m (the clearance at the stabilizer is \
                 (hole − blade)/2)",
            ),
            Some(hole) if hole.is_finite() && blade > hole => c.push(
                path,
                fmt_num(blade),
                format!(
                    "must not exceed borehole.hole_diameter_m = {} m",
                    fmt_num(hole)
                ),
            ),
            Some(_) => {}
        }
    }
}

/// Checks `ROP > 0` at one set point (ω_d, r_h) in force from time `t` [s].
fn check_rop(
    c: &mut Checker,
    case: &Case,
    weight: f64,
    path: Vec<PathSeg>,
    t: f64,
    omega: f64,
    r_h: f64,
) {
    let rop = rate_of_penetration_m_s(case, weight, omega, r_h);
    if rop.is_finite() && rop > 0.0 {
        return;
    }
    let f0 = (1.0 - r_h) * weight;
    let rule = format!(
        "the rate of penetration ROP = c₁ F₀ √ω_d + c₂ must be > 0 at the set point from t = {} s \
         (ω_d = {} rad/s, r_h = {}, F₀ = (1 − r_h) W = {} N, c₁ = {}, c₂ = {} m/s), because the \
         depth of cut δ_c = 2π ROP/ω_d goes under a square root (docs/model.md §7)",
        fmt_num(t),
        fmt_num(omega),
        fmt_num(r_h),
        fmt_derived(f0),
        fmt_num(case.bit.rop_c1),
        fmt_num(case.bit.rop_c2_m_s)
    );
    c.push(path, format!("ROP = {} m/s", fmt_derived(rop)), rule);
}
