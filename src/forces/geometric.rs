//! Geometric stiffness as an internal force (docs/model.md §17): `−K_G(N) q` on the lateral DOFs.
//!
//! The option `geometric_stiffness` of the case acts in a run through this force law, so the
//! integrators keep their factored matrices of the material `K` (Rayleigh damping stays
//! `αM + βK`, §17):
//!
//! - `static`: the element forces are those of the static state of the set point in force,
//!   `N = N⁽⁰⁾ − WOB_static(op)` ([`crate::geometric::static_axial_forces`]); a change of `r_h`
//!   changes them from the step it takes effect. In the explicit displacement recursions (`paper`,
//!   `central`) and in `dopri45`'s right-hand side this is exactly `K + K_G(N_op)`.
//! - `dynamic`: `N = EA (u₂ − u₁)/l` of the current `q` at every evaluation, so a fluctuation of
//!   the axial strain (the WOB) changes the lateral stiffness: the axial–lateral (parametric)
//!   coupling.
//!
//! The force is applied element by element with the 4×4 blocks of
//! [`crate::geometric::element_vy`] and [`crate::geometric::element_wz`] on the element's local
//! DOFs; no matrix is assembled and nothing is allocated per evaluation.

use crate::fe::{Dof, Mesh};
use crate::geometric::{GeometricStiffness, element_vy, element_wz};

/// One element of a lateral section in the force loop.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LateralElement {
    /// `(v₁, θw₁, v₂, θw₂)`; `None` for a clamped DOF (its displacement is zero).
    vy: [Option<usize>; 4],
    /// `(w₁, θv₁, w₂, θv₂)`.
    wz: [Option<usize>; 4],
    /// `vy` then `wz` when all eight DOFs are free (the fast path).
    free: Option<[usize; 8]>,
    /// `u₁`, `u₂`.
    u: [Option<usize>; 2],
    /// `E A / l` [N/m].
    axial_stiffness: f64,
    /// `N⁽⁰⁾`, the element force with the string hanging free (WOB = 0) [N].
    hanging: f64,
    /// `K_G` of the (v, θw) plane for `N = 1` [1/m], row-major.
    unit_vy: [f64; 16],
    /// `K_G` of the (w, θv) plane for `N = 1` [1/m], row-major.
    unit_wz: [f64; 16],
}

/// The geometric-stiffness force law of a model (docs/model.md §17).
#[derive(Debug, Clone, PartialEq)]
pub struct GeometricForce {
    mode: GeometricStiffness,
    elements: Vec<LateralElement>,
}

impl GeometricForce {
    /// The force law of `mode` on `mesh`, with the hanging element forces `hanging` (one per
    /// element of the mesh, [`crate::geometric::hanging_axial_forces`]).
    pub fn new(mode: GeometricStiffness, mesh: &Mesh, hanging: &[f64]) -> Self {
        assert_eq!(hanging.len(), mesh.elements.len(), "one force per element");
        let elements = if mode == GeometricStiffness::Off {
            Vec::new()
        } else {
            mesh.elements
                .iter()
                .zip(hanging)
                .filter(|(el, _)| el.props.lateral)
                .map(|(el, &n0)| {
                    let (a, b) = (&mesh.nodes[el.nodes[0]], &mesh.nodes[el.nodes[1]]);
                    let all = [
                        a.dof(Dof::V),
                        a.dof(Dof::ThetaW),
                        b.dof(Dof::V),
                        b.dof(Dof::ThetaW),
                        a.dof(Dof::W),
                        a.dof(Dof::ThetaV),
                        b.dof(Dof::W),
                        b.dof(Dof::ThetaV),
                    ];
                    let free = all
                        .iter()
                        .all(Option::is_some)
                        .then(|| all.map(|d| d.unwrap_or(0)));
                    LateralElement {
                        free,
                        vy: [
                            a.dof(Dof::V),
                            a.dof(Dof::ThetaW),
                            b.dof(Dof::V),
                            b.dof(Dof::ThetaW),
                        ],
                        wz: [
                            a.dof(Dof::W),
                            a.dof(Dof::ThetaV),
                            b.dof(Dof::W),
                            b.dof(Dof::ThetaV),
                        ],
                        u: [a.dof(Dof::U), b.dof(Dof::U)],
                        axial_stiffness: el.props.e * el.props.area / el.length,
                        hanging: n0,
                        unit_vy: element_vy(1.0, el.length),
                        unit_wz: element_wz(1.0, el.length),
                    }
                })
                .collect()
        };
        Self { mode, elements }
    }

    /// The law of `off`: no force.
    pub fn off() -> Self {
        Self {
            mode: GeometricStiffness::Off,
            elements: Vec::new(),
        }
    }

    /// The option in force.
    pub fn mode(&self) -> GeometricStiffness {
        self.mode
    }

    /// Whether the force is identically zero (`off`, or no lateral element).
    pub fn is_off(&self) -> bool {
        self.elements.is_empty()
    }

    /// Adds `−K_G(N) q` to `f`: `N = N⁽⁰⁾ − static_wob` for `static`, `N = EA (u₂ − u₁)/l` of `q`
    /// for `dynamic`; nothing for `off`. Does not allocate.
    #[inline]
    pub fn add_to(&self, static_wob: f64, q: &[f64], f: &mut [f64]) {
        let dynamic = self.mode == GeometricStiffness::Dynamic;
        let at = |d: Option<usize>| d.map_or(0.0, |i| q[i]);
        for el in &self.elements {
            let n = if dynamic {
                el.axial_stiffness * (at(el.u[1]) - at(el.u[0]))
            } else {
                el.hanging - static_wob
            };
            match el.free {
                Some(d) => {
                    apply_free_block(&el.unit_vy, n, &d[..4], q, f);
                    apply_free_block(&el.unit_wz, n, &d[4..], q, f);
                }
                None => {
                    apply_block(&el.unit_vy, n, &el.vy, q, f);
                    apply_block(&el.unit_wz, n, &el.wz, q, f);
                }
            }
        }
    }
}

impl GeometricForce {
    /// [`Self::add_to`] for `W` states side by side ([`crate::model::Lanes`]; `f` in the same
    /// numbering), lane `l` at the static WOB `static_wob[l]`, bit-identical lane by lane.
    #[inline]
    pub fn add_to_lanes<const W: usize>(
        &self,
        static_wob: &[f64; W],
        q: crate::model::Lanes<'_, W>,
        f: &mut [[f64; W]],
    ) {
        if self.elements.is_empty() {
            return;
        }
        let dynamic = self.mode == GeometricStiffness::Dynamic;
        let map = q.map;
        for l in 0..W {
            let at = |d: Option<usize>| d.map_or(0.0, |i| q.at(i, l));
            for el in &self.elements {
                let n = if dynamic {
                    el.axial_stiffness * (at(el.u[1]) - at(el.u[0]))
                } else {
                    el.hanging - static_wob[l]
                };
                for (b, dofs) in [(&el.unit_vy, &el.vy), (&el.unit_wz, &el.wz)] {
                    // The same sums as `apply_free_block` and `apply_block`: a clamped DOF
                    // contributes a zero displacement and receives no force.
                    let x = dofs.map(at);
                    for (r, d) in dofs.iter().enumerate() {
                        if let Some(i) = *d {
                            let row = &b[4 * r..4 * r + 4];
                            let s = row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3] * x[3];
                            f[map[i]][l] -= n * s;
                        }
                    }
                }
            }
        }
    }
}

/// `f[dofs] −= n · B q[dofs]` for a 4×4 row-major block `B` on four free DOFs.
#[inline(always)]
fn apply_free_block(b: &[f64; 16], n: f64, dofs: &[usize], q: &[f64], f: &mut [f64]) {
    let x = [q[dofs[0]], q[dofs[1]], q[dofs[2]], q[dofs[3]]];
    for (r, &i) in dofs.iter().enumerate() {
        let row = &b[4 * r..4 * r + 4];
        f[i] -= n * (row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3] * x[3]);
    }
}

/// `f[dofs] −= n · B q[dofs]` for a 4×4 row-major block `B`.
#[inline(always)]
fn apply_block(b: &[f64; 16], n: f64, dofs: &[Option<usize>; 4], q: &[f64], f: &mut [f64]) {
    let x = dofs.map(|d| d.map_or(0.0, |i| q[i]));
    for (r, d) in dofs.iter().enumerate() {
        if let Some(i) = *d {
            let row = &b[4 * r..4 * r + 4];
            let s = row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3] * x[3];
            f[i] -= n * s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, parse_case};
    use crate::geometric::{Planes, assemble, hanging_axial_forces};
    use crate::model::Model;

    fn paper_model(mode: GeometricStiffness, fix_lateral: bool) -> Model {
        let (mut case, _) = parse_case(BUILTIN_CASE_NAME, BUILTIN_CASE_TOML).unwrap();
        case.model.geometric_stiffness = mode;
        case.top.fix_lateral = fix_lateral;
        if fix_lateral {
            // A lateral top node, so the clamped lateral DOFs are exercised.
            for s in &mut case.sections {
                s.lateral = true;
            }
        }
        Model::new(&case).unwrap()
    }

    fn random_vector(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            })
            .collect()
    }

    /// `static`: the force equals `−K_G(N⁽⁰⁾ − WOB) q` with `K_G` assembled by
    /// [`crate::geometric::assemble`]; `dynamic`: `−K_G(N(q)) q` with the element forces of
    /// [`crate::geometric::element_axial_forces_from`], for a random `q`.
    #[test]
    fn force_equals_the_assembled_matrix_product() {
        for fix_lateral in [false, true] {
            for mode in [GeometricStiffness::Static, GeometricStiffness::Dynamic] {
                let model = paper_model(mode, fix_lateral);
                let mesh = &model.mesh;
                let law = GeometricForce::new(mode, mesh, &hanging_axial_forces(&model));
                let n = model.n_dofs();
                let q: Vec<f64> = random_vector(n, 0x9e37_79b9_7f4a_7c15)
                    .iter()
                    .map(|x| 1e-2 * x)
                    .collect();
                let wob = 3.3e5;
                let forces: Vec<f64> = match mode {
                    GeometricStiffness::Dynamic => {
                        let mut out = vec![0.0; mesh.elements.len()];
                        crate::geometric::element_axial_forces_from(mesh, &q, &mut out);
                        out
                    }
                    _ => crate::geometric::static_axial_forces(&model, wob),
                };
                let kg = assemble(mesh, &forces, Planes::Both);
                let mut expected = vec![0.0; n];
                kg.mul_vec(&q, &mut expected);
                let base = random_vector(n, 7);
                let mut f = base.clone();
                law.add_to(wob, &q, &mut f);
                let scale = expected.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                assert!(scale > 0.0);
                for i in 0..n {
                    let got = f[i] - base[i];
                    assert!(
                        (got + expected[i]).abs() <= 1e-12 * scale,
                        "{mode:?} fix_lateral {fix_lateral} dof {i}: {got} vs {}",
                        -expected[i]
                    );
                }
            }
        }
    }

    #[test]
    fn off_adds_nothing() {
        let model = paper_model(GeometricStiffness::Off, false);
        let law = GeometricForce::new(
            GeometricStiffness::Off,
            &model.mesh,
            &hanging_axial_forces(&model),
        );
        assert!(law.is_off());
        let q = random_vector(model.n_dofs(), 3);
        let mut f = q.clone();
        law.add_to(4e5, &q, &mut f);
        assert_eq!(f, q);
    }
}
