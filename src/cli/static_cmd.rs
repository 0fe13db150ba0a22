//! `drillsim static`: the static state of docs/model.md §6 and, with geometric stiffness on and the
//! string buckled, its lateral state against the wall (docs/model.md §17).

use super::{CliError, load_case};
use clap::Args;
use drillsim::case::units::DisplayUnits;
use drillsim::geometric::GeometricStiffness;
use drillsim::solvers::solve_static;
use std::path::PathBuf;

/// Arguments of `drillsim static`.
#[derive(Debug, Args)]
pub struct StaticArgs {
    /// Case file (TOML); the built-in paper case when omitted.
    pub case: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Units of the table: `si` (default) or `field` (ft for depths, in for displacements, klbf,
    /// psi); JSON stays SI.
    #[arg(long, value_enum, default_value = "si")]
    pub units: super::UnitsArg,
    /// Geometric stiffness of the axial force (docs/model.md §17): with `static` or `dynamic`, a
    /// buckled string's static state is its equilibrium against the borehole wall. When omitted,
    /// the case's `[model] geometric_stiffness` applies (off in the paper case).
    #[arg(long, value_enum)]
    pub geometric_stiffness: Option<super::GeometricArg>,
}

/// Runs `drillsim static`.
pub fn run(args: StaticArgs) -> Result<(), CliError> {
    let (mut case, source) = load_case(args.case.as_ref())?;
    if let Some(g) = args.geometric_stiffness {
        case.model.geometric_stiffness = GeometricStiffness::from(g);
    }
    let gs = case.model.geometric_stiffness;
    let model = super::build_model(&case, &source)?;
    let op = model.schedule.initial();
    let st =
        solve_static(&model, op).map_err(|e| super::located(&source, model.blame_static(&e)))?;
    if args.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            case: &'a str,
            geometric_stiffness: GeometricStiffness,
            #[serde(flatten)]
            state: &'a drillsim::solvers::StaticState,
        }
        let text = serde_json::to_string_pretty(&Out {
            case: &source.name,
            geometric_stiffness: gs,
            state: &st,
        })
        .map_err(|e| CliError::Failure(miette::miette!("{e}")))?;
        println!("{text}");
        return Ok(());
    }
    let u: DisplayUnits = args.units.into();
    let force = |n: f64| {
        let (v, unit) = u.force(n);
        format!("{v:>14.6e} {unit}")
    };
    let depth = |m: f64| u.depth(m).0;
    let depth_unit = u.depth(0.0).1;
    println!(
        "Static state of {} (r_h = {})",
        source.name, op.hook_load_ratio
    );
    if case.fluid.density_kg_m3 > 0.0 {
        let (rho, unit) = u.density(case.fluid.density_kg_m3);
        println!("  in drilling fluid of {rho:.4} {unit}: weights and forces are buoyed");
    }
    println!("  total weight W          {}", force(st.total_weight_n));
    println!("  hook load F_h           {}", force(st.hook_load_n));
    println!("  WOB_static              {}", force(st.wob_static_n));
    let (disp, disp_unit) = (|m: f64| u.displacement(m).0, u.displacement(0.0).1);
    println!(
        "  bit axial displacement  {:>14.6e} {disp_unit}",
        disp(st.bit_axial_displacement_m)
    );
    println!(
        "  top axial displacement  {:>14.6e} {disp_unit}",
        disp(st.top_axial_displacement_m)
    );
    match st.neutral_point_depth_m {
        Some(d) => println!("  neutral point depth     {:>14.3} {depth_unit}", depth(d)),
        None => println!("  neutral point depth     none (no tension-to-compression change)"),
    }
    // Nodes the mesh placed for stabilizers between a section's equal elements (issue 10).
    for p in &model.mesh.placed_nodes {
        println!(
            "  note: node {} placed at {:.3} {depth_unit} for a stabilizer, splitting the element \
             {:.3}–{:.3} {depth_unit} of sections[{}]",
            p.node,
            depth(p.depth),
            depth(p.between.0),
            depth(p.between.1),
            p.section
        );
    }
    println!();
    print!("{}", describe_lateral(gs, &st, u));
    println!();
    let fu = u.force(0.0).1;
    println!(
        "  node   depth [{depth_unit}]   axial force above [{fu}]   axial force below [{fu}]   (tension > 0)"
    );
    for (j, d) in st.node_depth_m.iter().enumerate() {
        println!(
            "  {j:>4} {:>11.2} {:>23.6e} {:>23.6e}",
            depth(*d),
            u.force(st.axial_force_above_n[j]).0,
            u.force(st.axial_force_below_n[j]).0
        );
    }
    Ok(())
}

/// The lateral verdict in words: straight or buckled, the nodes on the wall, the largest contact
/// force and bending stress, then the lateral state at every lateral node when buckled.
pub fn describe_lateral(
    gs: GeometricStiffness,
    st: &drillsim::solvers::StaticState,
    u: DisplayUnits,
) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let (du, fu) = (u.depth(0.0).1, u.force(0.0).1);
    let (xu, su) = (u.displacement(0.0).1, u.stress(0.0).1);
    if st.lateral.is_empty() {
        let _ = writeln!(s, "  lateral: the string has no lateral DOFs");
        return s;
    }
    if gs == GeometricStiffness::Off {
        let _ = writeln!(
            s,
            "  lateral: straight (geometric stiffness off, so the string cannot buckle; \
             --geometric-stiffness static gives its buckled state, docs/model.md §17)"
        );
        return s;
    }
    let Some(plane) = st.buckled_plane else {
        let _ = writeln!(
            s,
            "  lateral: straight, not buckled (K_lat + K_G is positive definite at this weight on \
             bit)"
        );
        return s;
    };
    let (force, at) = st
        .lateral
        .iter()
        .map(|p| (p.contact_force_n, p.depth_m))
        .fold((0.0, f64::NAN), |b, p| if p.0 > b.0 { p } else { b });
    let n = st.contact_nodes.len();
    let shape = match st.buckled_shape {
        Some("spatial") => format!(
            "winding around the well (its planar equilibrium is unstable; the {plane} plane holds \
             the node where the first buckling mode peaks)"
        ),
        _ => format!("in the {plane} plane"),
    };
    let _ = writeln!(
        s,
        "  lateral: BUCKLED and held by the wall, {shape}: {n} node{} touch{} it; largest \
         contact force {:.4e} {fu} at {:.1} {du}; largest bending stress {} at {:.1} {du}",
        if n == 1 { "" } else { "s" },
        if n == 1 { "es" } else { "" },
        u.force(force).0,
        u.depth(at).0,
        match u {
            DisplayUnits::Si => format!(
                "{:.4e} Pa = {:.1} MPa",
                st.max_bending_stress_pa,
                st.max_bending_stress_pa / 1e6
            ),
            DisplayUnits::Field => format!("{:.4e} {su}", u.stress(st.max_bending_stress_pa).0),
        },
        u.depth(st.max_bending_stress_depth_m.unwrap_or(f64::NAN)).0,
    );
    let _ = writeln!(
        s,
        "  node   depth [{du}]{:>15}{:>15}   contact force [{fu}]",
        format!("v [{xu}]"),
        format!("w [{xu}]")
    );
    let lateral_nodes = st
        .node_depth_m
        .iter()
        .enumerate()
        .filter(|(_, d)| st.lateral.iter().any(|p| p.depth_m == **d));
    for ((j, _), p) in lateral_nodes.zip(&st.lateral) {
        let mark = if st.contact_nodes.contains(&j) {
            "  on the wall"
        } else {
            ""
        };
        let _ = writeln!(
            s,
            "  {j:>4} {:>11.2} {:>14.6e} {:>14.6e} {:>19.6e}{mark}",
            u.depth(p.depth_m).0,
            u.displacement(p.v_m).0,
            u.displacement(p.w_m).0,
            u.force(p.contact_force_n).0
        );
    }
    s
}
