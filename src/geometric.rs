//! Geometric stiffness of the axially loaded string (docs/model.md §17).
//!
//! An element under axial force `N` (tension positive) stores the extra bending energy
//! `½ N ∫ v'² dx`; with the Hermite cubics of §3 this gives the consistent element matrix
//!
//! ```text
//! K_G = N/(30 l) [ 36   3l  −36   3l
//!                  3l  4l²  −3l  −l²
//!                 −36  −3l   36  −3l
//!                  3l  −l²  −3l  4l² ]      in (v₁, θw₁, v₂, θw₂),
//! ```
//!
//! and the same with the translation–rotation signs flipped in (w₁, θv₁, w₂, θv₂), exactly as the
//! material bending stiffness. Tension stiffens the string laterally, compression softens it; where
//! the compression wins, the string buckles (see [`crate::buckling`]).
//!
//! In a vertical well the axial force is `N(x) = W_below(x) − WOB`: the weight of the string and
//! stabilizers below `x` minus the weight on bit. It is affine in the weight on bit, so
//! `K_G(N) = K_G(N⁽⁰⁾) − WOB · K_G(1)` with `N⁽⁰⁾ = W_below` (the string hanging free, WOB = 0) and
//! `K_G(1)` the matrix with `N = 1` in every lateral element.

use crate::fe::element::flip_rotation_sign;
use crate::fe::{Dof, Mesh};
use crate::linalg::{CsrMatrix, TripletBuilder};
use crate::model::Model;

pub use crate::case::GeometricStiffness;

/// Element geometric stiffness in the (v, θw) plane for axial force `n` [N] (tension positive) on
/// an element of length `l` [m], row-major (docs/model.md §17).
pub fn element_vy(n: f64, l: f64) -> [f64; 16] {
    let k = n / (30.0 * l);
    let (l1, l2) = (l, l * l);
    [
        36.0 * k,
        3.0 * l1 * k,
        -36.0 * k,
        3.0 * l1 * k,
        3.0 * l1 * k,
        4.0 * l2 * k,
        -3.0 * l1 * k,
        -l2 * k,
        -36.0 * k,
        -3.0 * l1 * k,
        36.0 * k,
        -3.0 * l1 * k,
        3.0 * l1 * k,
        -l2 * k,
        -3.0 * l1 * k,
        4.0 * l2 * k,
    ]
}

/// Element geometric stiffness in the (w, θv) plane: [`element_vy`] with the sign of every
/// translation–rotation term flipped (the `−N4`, `−N6` of §3).
pub fn element_wz(n: f64, l: f64) -> [f64; 16] {
    flip_rotation_sign(element_vy(n, l))
}

/// Axial force `N = EA (u₂ − u₁)/l` [N] of every element for the displacement `q` (tension
/// positive; one entry per element, top to bit). With the consistent gravity loads of §6 the
/// constant-strain force of the static state equals the exact force at the element's midpoint.
pub fn element_axial_forces_from(mesh: &Mesh, q: &[f64], out: &mut [f64]) {
    assert_eq!(out.len(), mesh.elements.len(), "one force per element");
    for (el, n) in mesh.elements.iter().zip(out.iter_mut()) {
        let [a, b] = el.nodes;
        let u = |node: usize| mesh.dof(node, Dof::U).map_or(0.0, |d| q[d]);
        *n = el.props.e * el.props.area * (u(b) - u(a)) / el.length;
    }
}

/// The hanging axial force `N⁽⁰⁾ = W_below(x_mid)` of every element [N]: the (buoyed, docs/model.md
/// §21: effective tension) weight of the string below the element's midpoint plus the
/// stabilizers below it (those at the element's lower node
/// and deeper), with no weight on bit. Computed from the section data alone, independently of `K`.
pub fn hanging_axial_forces(model: &Model) -> Vec<f64> {
    let mesh = &model.mesh;
    let g = model.case.environment.gravity_m_s2;
    let mut stab_weight_at = vec![0.0; mesh.nodes.len()];
    for s in &model.stabilizers {
        stab_weight_at[s.node] += s.weight(g); // buoyed (docs/model.md §21)
    }
    let mut out = vec![0.0; mesh.elements.len()];
    let mut below = 0.0; // weight below the current element's lower node
    for (e, el) in mesh.elements.iter().enumerate().rev() {
        below += stab_weight_at[el.nodes[1]];
        let w = el.props.weight_per_length(g) * el.length;
        out[e] = below + 0.5 * w;
        below += w;
    }
    out
}

/// Element forces `N = N⁽⁰⁾ − WOB_static` of the static state with weight on bit `wob` [N].
pub fn static_axial_forces(model: &Model, wob: f64) -> Vec<f64> {
    hanging_axial_forces(model)
        .into_iter()
        .map(|n| n - wob)
        .collect()
}

/// Which bending planes to assemble.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Planes {
    /// Both (v, θw) and (w, θv): the global matrix.
    Both,
    /// The (v, θw) plane only (the buckling problem; the (w, θv) one is its mirror).
    Vy,
}

/// Global geometric stiffness `K_G` of the lateral elements for element forces `n` (one per
/// element, tension positive), on the model's DOFs. Elements of non-lateral sections contribute
/// nothing (they carry no bending DOFs).
pub fn assemble(mesh: &Mesh, n: &[f64], planes: Planes) -> CsrMatrix {
    assert_eq!(n.len(), mesh.elements.len(), "one force per element");
    let mut k = TripletBuilder::new(mesh.n_dofs);
    for (el, &ne) in mesh.elements.iter().zip(n) {
        if !el.props.lateral {
            continue;
        }
        let (a, b) = (&mesh.nodes[el.nodes[0]], &mesh.nodes[el.nodes[1]]);
        let vy = [
            a.dof(Dof::V),
            a.dof(Dof::ThetaW),
            b.dof(Dof::V),
            b.dof(Dof::ThetaW),
        ];
        k.add_block(&vy, &element_vy(ne, el.length));
        if planes == Planes::Both {
            let wz = [
                a.dof(Dof::W),
                a.dof(Dof::ThetaV),
                b.dof(Dof::W),
                b.dof(Dof::ThetaV),
            ];
            k.add_block(&wz, &element_wz(ne, el.length));
        }
    }
    k.build()
}

/// `K_G` of the static state at the operating point `op` (both bending planes): the prestress of
/// the `static` option and of the modal analysis with prestress.
pub fn static_geometric_stiffness(
    model: &Model,
    op: &crate::operation::OperatingPoint,
) -> CsrMatrix {
    assemble(
        &model.mesh,
        &static_axial_forces(model, op.static_wob),
        Planes::Both,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(m: &[f64; 16], x: &[f64; 4]) -> f64 {
        (0..4)
            .map(|r| (0..4).map(|c| x[r] * m[r * 4 + c] * x[c]).sum::<f64>())
            .sum()
    }

    #[test]
    fn element_is_symmetric_and_blind_to_rigid_translation() {
        let (n, l) = (-3.7e5, 2.5);
        for m in [element_vy(n, l), element_wz(n, l)] {
            for r in 0..4 {
                for c in 0..4 {
                    assert_eq!(m[r * 4 + c], m[c * 4 + r]);
                }
                // Rigid translation v1 = v2 = 1, no rotation.
                let f = m[r * 4] + m[r * 4 + 2];
                assert!(f.abs() <= 1e-12 * n.abs(), "row {r}: {f}");
            }
        }
    }

    /// `xᵀ K_G x = N ∫₀ˡ v'(s)² ds` for the Hermite interpolant of random end values, integrated
    /// by 5-point Gauss–Legendre quadrature (exact for the quartic v'²).
    #[test]
    fn energy_equals_n_times_the_integral_of_slope_squared() {
        let gauss = [
            (0.0, 128.0 / 225.0),
            (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
            (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
            (0.906_179_845_938_664, 0.236_926_885_056_189_1),
            (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
        ];
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..20 {
            let (n, l) = (1e5 * rnd(), 0.5 + 3.0 * rnd().abs());
            let (v1, t1, v2, t2) = (rnd(), rnd(), rnd(), rnd());
            // Slope of v(s) = v1 N3 + t1 N4 + v2 N5 + t2 N6 with ξ = s/l; dv/ds.
            let slope = |xi: f64| {
                let dn3 = (-6.0 * xi + 6.0 * xi * xi) / l;
                let dn4 = 1.0 - 4.0 * xi + 3.0 * xi * xi;
                let dn5 = (6.0 * xi - 6.0 * xi * xi) / l;
                let dn6 = -2.0 * xi + 3.0 * xi * xi;
                v1 * dn3 + t1 * dn4 + v2 * dn5 + t2 * dn6
            };
            let integral: f64 = gauss
                .iter()
                .map(|&(x, w)| {
                    let xi = 0.5 * (x + 1.0);
                    0.5 * l * w * slope(xi).powi(2)
                })
                .sum();
            let e = quad(&element_vy(n, l), &[v1, t1, v2, t2]);
            assert!(
                (e - n * integral).abs() <= 1e-10 * (n * integral).abs().max(1e-300),
                "{e} vs {}",
                n * integral
            );
            // The (w, θv) plane: θv = −dw/dx, so the same energy with the rotations negated.
            let e_wz = quad(&element_wz(n, l), &[v1, -t1, v2, -t2]);
            assert!((e_wz - e).abs() <= 1e-10 * e.abs().max(1e-300));
        }
    }
}
