//! The assembled drill-string model: mesh, matrices, loads and force laws, ready for the static
//! solve and the integrators. Built from a validated [`Case`].

use crate::case::validate::{PathSeg, Violation, fmt_derived, fmt_num};
use crate::case::{Case, tube_area};
use crate::fe::assembly::{PlacedStabilizer, place_stabilizers};
use crate::fe::{Dof, GlobalMatrices, Mesh, assemble};
use crate::forces::bit_rock::{BitLaw, RockContact};
use crate::forces::borehole::{WallContact, contact_onset_sq, off_wall};
use crate::forces::geometric::GeometricForce;
use crate::forces::gravity::{GravityLoads, gravity_loads};
use crate::forces::stabilizer::{unbalance_force, wall_friction_torque};
use crate::forces::top_drive::TopDrive;
use crate::linalg::memory;
use crate::operation::{OperatingPoint, Schedule};
use crate::solvers::modal::ModalError;
use crate::solvers::static_state::StaticError;

/// DOFs the nonlinear forces and outputs use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyDofs {
    /// Top `u` (None if clamped).
    pub top_u: Option<usize>,
    /// Top `θu` (None if clamped).
    pub top_theta: Option<usize>,
    /// Bit `u`.
    pub bit_u: usize,
    /// Bit `θu`.
    pub bit_theta: usize,
    /// Bit `v`, `w` if the bit node is lateral.
    pub bit_lateral: Option<(usize, usize)>,
}

impl KeyDofs {
    /// The bit's lateral displacement `√(v² + w²)` in the state `q` (0 when the bit node has no
    /// lateral DOFs): the window metrics' maximum lateral excursion (docs/model.md §13).
    #[inline]
    pub fn bit_lateral_displacement(&self, q: &[f64]) -> f64 {
        self.bit_lateral.map_or(0.0, |(a, b)| q[a].hypot(q[b]))
    }
}

/// A lateral node in the wall-contact loop: `(v, w, θu)` global DOFs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LateralNode {
    /// Node index.
    pub node: usize,
    /// `v` DOF.
    pub v: usize,
    /// `w` DOF.
    pub w: usize,
    /// `θu` DOF.
    pub theta: usize,
    /// Wall clearance at the node [m] (docs/model.md §8).
    pub clearance: f64,
    /// [`crate::forces::borehole::contact_onset_sq`] of `clearance`: the force loops skip the
    /// wall law's square root below it, with the law's result.
    pub contact_onset_sq: f64,
}

/// An unbalanced stabilizer in the force loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unbalance {
    /// `v`, `w`, `θu` DOFs of its node.
    pub dofs: LateralNode,
    /// `m_s e` [kg·m].
    pub mass: f64,
    /// Eccentricity [m].
    pub eccentricity: f64,
    /// Whether it rubs the wall.
    pub wall_contact: bool,
}

/// Forces reported by a force evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceReport {
    /// Weight on bit [N].
    pub wob: f64,
    /// Torque on bit (deterministic part) [N·m].
    pub tob: f64,
    /// Top-drive torque [N·m].
    pub motor_torque: f64,
}

/// The complete model.
#[derive(Debug, Clone)]
pub struct Model {
    /// The case it was built from.
    pub case: Case,
    /// Mesh and DOF map.
    pub mesh: Mesh,
    /// Stabilizers at their nodes.
    pub stabilizers: Vec<PlacedStabilizer>,
    /// `M`, `K`, `C`.
    pub matrices: GlobalMatrices,
    /// Gravity loads and total weight.
    pub gravity: GravityLoads,
    /// Rock contact constants.
    pub rock: RockContact,
    /// Bit torque law.
    pub bit: BitLaw,
    /// Wall contact law.
    pub wall: WallContact,
    /// Top drive.
    pub top_drive: TopDrive,
    /// Set points over time.
    pub schedule: Schedule,
    /// Key DOFs.
    pub dofs: KeyDofs,
    /// Nodes with lateral DOFs (wall contact is checked at each).
    pub lateral_nodes: Vec<LateralNode>,
    /// Unbalanced stabilizers.
    pub unbalances: Vec<Unbalance>,
    /// The geometric stiffness of `[model] geometric_stiffness` as the internal force `−K_G q`
    /// (docs/model.md §17; nothing when `off`).
    pub geometric: GeometricForce,
}

/// Whether two cases have the same mesh, stabilizers and matrices `M`, `K`, `C`: equal values
/// of everything [`Mesh::from_case`], [`place_stabilizers`] and [`assemble`] read (materials,
/// sections, stabilizers, top clamps, fluid density, Rayleigh damping, top-drive inertia, and
/// the borehole's clearance and hole size, which set the nodes' clearances).
pub fn structure_equals(a: &Case, b: &Case) -> bool {
    let same_f64 = |x: f64, y: f64| x.to_bits() == y.to_bits();
    a.materials == b.materials
        && a.sections == b.sections
        && a.stabilizers == b.stabilizers
        && a.top == b.top
        && same_f64(a.fluid.density_kg_m3, b.fluid.density_kg_m3)
        && same_f64(a.damping.alpha_per_s, b.damping.alpha_per_s)
        && same_f64(a.damping.beta_s, b.damping.beta_s)
        && same_f64(a.top_drive.inertia_kg_m2, b.top_drive.inertia_kg_m2)
        && same_f64(a.borehole.clearance_m, b.borehole.clearance_m)
        && a.borehole.hole_diameter_m.map(f64::to_bits)
            == b.borehole.hole_diameter_m.map(f64::to_bits)
}

/// Why a model cannot be built from a case.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    /// The bit's axial or torsional DOF is missing (e.g. a one-element string with a clamped top).
    #[error("the bit node has no free {0} DOF")]
    MissingBitDof(&'static str),
    /// Derived quantities that are not finite or not usable, or a model too large for the
    /// machine's memory: each located at the input field that sets it ([`derived_violations`]).
    #[error("{}", .0.iter().map(|v| v.to_string()).collect::<Vec<_>>().join("; "))]
    Invalid(Vec<Violation>),
}

impl Model {
    /// Builds the model of a validated case.
    pub fn new(case: &Case) -> Result<Self, ModelError> {
        Self::build(case, None)
    }

    /// Builds the model of `case` with the mesh, stabilizers and matrices of `base`, without
    /// assembling them again: only for a case whose [`structure_equals`] `base.case`'s (the
    /// uncertain-parameter runs of docs/model.md §20 share them this way).
    pub fn reusing_matrices(case: &Case, base: &Model) -> Result<Self, ModelError> {
        debug_assert!(structure_equals(case, &base.case));
        Self::build(case, Some(base))
    }

    fn build(case: &Case, base: Option<&Model>) -> Result<Self, ModelError> {
        let violations = derived_violations(case);
        if !violations.is_empty() {
            return Err(ModelError::Invalid(violations));
        }
        let (mesh, stabilizers, matrices) = match base {
            Some(b) => (b.mesh.clone(), b.stabilizers.clone(), b.matrices.clone()),
            None => {
                let mesh = Mesh::from_case(case);
                let stabilizers = place_stabilizers(case, &mesh);
                let matrices = assemble(case, &mesh, &stabilizers);
                (mesh, stabilizers, matrices)
            }
        };
        let gravity = gravity_loads(&mesh, &stabilizers, case.environment.gravity_m_s2);
        let rock = RockContact::new(&case.rock);
        let bit = BitLaw::new(&case.bit);
        let mut top_drive = TopDrive::new(&case.top_drive);
        let schedule = Schedule::new(case, gravity.total_weight, &bit, &top_drive);
        if let Some(pi) = top_drive.speed_control.as_mut() {
            pi.initial_integral = starting_torque(&bit, schedule.initial());
        }
        let b = mesh.bit_node();
        let dofs = KeyDofs {
            top_u: mesh.dof(0, Dof::U),
            top_theta: mesh.dof(0, Dof::ThetaU),
            bit_u: mesh
                .dof(b, Dof::U)
                .ok_or(ModelError::MissingBitDof("axial"))?,
            bit_theta: mesh
                .dof(b, Dof::ThetaU)
                .ok_or(ModelError::MissingBitDof("torsional"))?,
            bit_lateral: mesh.dof(b, Dof::V).zip(mesh.dof(b, Dof::W)),
        };
        let lateral_nodes: Vec<LateralNode> = mesh
            .nodes
            .iter()
            .enumerate()
            .filter_map(|(i, n)| {
                Some(LateralNode {
                    node: i,
                    v: n.dof(Dof::V)?,
                    w: n.dof(Dof::W)?,
                    theta: n.dof(Dof::ThetaU)?,
                    clearance: n.clearance,
                    contact_onset_sq: contact_onset_sq(n.clearance),
                })
            })
            .collect();
        let unbalances = stabilizers
            .iter()
            .filter(|s| s.eccentricity > 0.0 || s.wall_contact)
            .filter_map(|s| {
                let dofs = *lateral_nodes.iter().find(|l| l.node == s.node)?;
                Some(Unbalance {
                    dofs,
                    mass: s.mass,
                    eccentricity: s.eccentricity,
                    wall_contact: s.wall_contact,
                })
            })
            .collect();
        // Without one clearance for the whole string (hole size or per-section clearances), the
        // law's own clearance is the smallest of the nodes'; the force loop uses each node's.
        let default_clearance = if case.borehole.clearance_m.is_nan() {
            mesh.nodes
                .iter()
                .map(|n| n.clearance)
                .fold(f64::INFINITY, f64::min)
        } else {
            case.borehole.clearance_m
        };
        let wall = WallContact {
            clearance: default_clearance,
            stiffness: case.borehole.wall_stiffness_n_m.unwrap_or(rock.stiffness),
            friction: case.borehole.friction_coefficient,
            radius: case.borehole.friction_radius_m,
        };
        let mut model = Self {
            case: case.clone(),
            mesh,
            stabilizers,
            matrices,
            gravity,
            rock,
            bit,
            wall,
            top_drive,
            schedule,
            dofs,
            lateral_nodes,
            unbalances,
            geometric: GeometricForce::off(),
        };
        model.geometric = GeometricForce::new(
            case.model.geometric_stiffness,
            &model.mesh,
            &crate::geometric::hanging_axial_forces(&model),
        );
        Ok(model)
    }

    /// Number of free DOFs.
    pub fn n_dofs(&self) -> usize {
        self.mesh.n_dofs
    }

    /// Evaluates `F(q, q̇, I, t)` of eq. 16 into `f` for the operating point `op`, with a random bit
    /// torque `noise_torque` (docs/model.md §10; 0 for deterministic runs). Does not allocate.
    #[inline]
    pub fn forces(
        &self,
        op: &OperatingPoint,
        q: &[f64],
        q_dot: &[f64],
        current: f64,
        noise_torque: f64,
        f: &mut [f64],
    ) -> ForceReport {
        self.forces_except_bit_and_motor(op, q, q_dot, noise_torque, f);
        let d = &self.dofs;
        let bit = self.bit_rock(op, q, q_dot[d.bit_u], q_dot[d.bit_theta]);
        f[d.bit_u] += bit.force_u;
        f[d.bit_theta] += bit.torque;
        let top_speed = d.top_theta.map_or(0.0, |t| q_dot[t]);
        let motor_torque = self
            .top_drive
            .drive_torque(current, op.command_voltage, top_speed);
        if let Some(top) = d.top_theta {
            f[top] += motor_torque;
        }
        ForceReport {
            wob: bit.wob,
            tob: bit.tob,
            motor_torque,
        }
    }

    /// Every force of eq. 16 except the bit–rock interaction and the top-drive torque: gravity and
    /// hook load (§6), the geometric stiffness `−K_G q` of §17 (when on), stabilizer unbalance and
    /// friction (§5), wall contact (§8) and the random bit torque (§10), into `f`.
    #[inline]
    pub fn forces_except_bit_and_motor(
        &self,
        op: &OperatingPoint,
        q: &[f64],
        q_dot: &[f64],
        noise_torque: f64,
        f: &mut [f64],
    ) {
        f.copy_from_slice(&self.gravity.vector);
        let d = &self.dofs;
        if let Some(top_u) = d.top_u {
            f[top_u] -= op.hook_load;
        }
        f[d.bit_theta] += noise_torque;
        // Geometric stiffness (§17): −K_G(N) q.
        self.geometric.add_to(op.static_wob, q, f);
        // Stabilizer unbalance and its wall friction (§5).
        for s in &self.unbalances {
            let (theta, theta_dot) = (q[s.dofs.theta], q_dot[s.dofs.theta]);
            let (fv, fw) = unbalance_force(s.mass, s.eccentricity, theta, theta_dot);
            f[s.dofs.v] += fv;
            f[s.dofs.w] += fw;
            if s.wall_contact {
                f[s.dofs.theta] += wall_friction_torque(
                    self.wall.friction,
                    self.wall.radius,
                    s.mass,
                    s.eccentricity,
                    theta_dot,
                );
            }
        }
        // Borehole wall (§8).
        for n in &self.lateral_nodes {
            let c = self.wall.force_at_node(
                n.clearance,
                n.contact_onset_sq,
                q[n.v],
                q[n.w],
                q_dot[n.theta],
            );
            f[n.v] += c.f_v;
            f[n.w] += c.f_w;
            f[n.theta] += c.torque;
        }
    }

    /// Bit–rock interaction (§7) at the bit's displacement and twist in `q` and the given axial
    /// and twist rates, with the derivatives of the two generalized forces with respect to those
    /// rates (for implicit integrators).
    #[inline]
    pub fn bit_rock(
        &self,
        op: &OperatingPoint,
        q: &[f64],
        x_dot: f64,
        phi_dot: f64,
    ) -> BitRockForces {
        let d = &self.dofs;
        self.bit_rock_at(op, q[d.bit_u], q[d.bit_theta], x_dot, phi_dot)
    }
}

/// `W` states side by side (structure of arrays) in a renumbering of the DOFs: DOF `d` of
/// lane `l` at `x[map[d]][l]`. The batched integrators (docs/model.md §12) keep their banded
/// order and hand the forces this view instead of gathering each lane back to node-major order.
#[derive(Debug, Clone, Copy)]
pub struct Lanes<'a, const W: usize> {
    /// `map[d]`: the row of natural DOF `d`.
    pub map: &'a [usize],
    /// The rows.
    pub rows: &'a [[f64; W]],
}

impl<const W: usize> Lanes<'_, W> {
    /// DOF `d` of lane `l`.
    #[inline(always)]
    pub fn at(&self, d: usize, l: usize) -> f64 {
        self.rows[self.map[d]][l]
    }
}

impl Model {
    /// [`Self::forces`] for `W` independent states side by side ([`Lanes`]; `f` in the same
    /// numbering): lane `l` gets exactly the operations of `forces` on its own state, in the same
    /// order, so the result is bit-identical to `W` separate calls. With `weighted` true, `f`
    /// holds the weights already (`Dynamics::weight_rows`) and they are not written again.
    /// Does not allocate.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub fn forces_lanes<const W: usize>(
        &self,
        op: &OperatingPoint,
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        current: &[f64; W],
        noise_torque: &[f64; W],
        (f, weighted): (&mut [[f64; W]], bool),
        report: &mut [ForceReport; W],
    ) {
        self.forces_except_bit_and_motor_lanes(op, q, q_dot, noise_torque, (f, weighted));
        let d = &self.dofs;
        let map = q.map;
        let (bu, bt) = (map[d.bit_u], map[d.bit_theta]);
        for l in 0..W {
            let bit = self.bit_rock_at(
                op,
                q.at(d.bit_u, l),
                q.at(d.bit_theta, l),
                q_dot.at(d.bit_u, l),
                q_dot.at(d.bit_theta, l),
            );
            f[bu][l] += bit.force_u;
            f[bt][l] += bit.torque;
            let top_speed = d.top_theta.map_or(0.0, |t| q_dot.at(t, l));
            let motor_torque =
                self.top_drive
                    .drive_torque(current[l], op.command_voltage, top_speed);
            if let Some(top) = d.top_theta {
                f[map[top]][l] += motor_torque;
            }
            report[l] = ForceReport {
                wob: bit.wob,
                tob: bit.tob,
                motor_torque,
            };
        }
    }

    /// The DOFs whose rates [`Self::forces_except_bit_and_motor`] reads: the twist of every
    /// stabilizer with an unbalance (its wall friction) and of every lateral node (wall friction,
    /// docs/model.md §8–§9), sorted.
    pub fn explicit_rate_dofs(&self) -> Vec<usize> {
        let mut d: Vec<usize> = self
            .unbalances
            .iter()
            .map(|s| s.dofs.theta)
            .chain(self.lateral_nodes.iter().map(|n| n.theta))
            .collect();
        d.sort_unstable();
        d.dedup();
        d
    }

    /// [`Self::forces_except_bit_and_motor`] for `W` states side by side ([`Lanes`]),
    /// bit-identical lane by lane (`weighted` as for [`Self::forces_lanes`]).
    #[inline(always)]
    pub fn forces_except_bit_and_motor_lanes<const W: usize>(
        &self,
        op: &OperatingPoint,
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        noise_torque: &[f64; W],
        f: (&mut [[f64; W]], bool),
    ) {
        let loads = ([op.hook_load; W], [op.static_wob; W]);
        self.forces_except_bit_and_motor_lanes_at(loads, q, q_dot, noise_torque, f);
    }

    /// [`Self::forces_except_bit_and_motor_lanes`] with each lane at an operating point of its
    /// own, of which these forces read the hook load and the static WOB (`loads`: per lane):
    /// lane `l` is bit-identical to `forces_except_bit_and_motor` at an operating point with
    /// those two. For models with the same force laws ([`Self::same_explicit_laws`]), e.g. the
    /// points of a stability map.
    #[inline(always)]
    pub fn forces_except_bit_and_motor_lanes_at<const W: usize>(
        &self,
        (hook_load, static_wob): ([f64; W], [f64; W]),
        q: Lanes<'_, W>,
        q_dot: Lanes<'_, W>,
        noise_torque: &[f64; W],
        (f, weighted): (&mut [[f64; W]], bool),
    ) {
        let map = q.map;
        // With `weighted` the caller has copied the weights in (`Dynamics::weight_rows`).
        if !weighted {
            for (&g, &r) in self.gravity.vector.iter().zip(map) {
                f[r] = [g; W];
            }
        }
        let d = &self.dofs;
        if let Some(top_u) = d.top_u {
            let r = map[top_u];
            for l in 0..W {
                f[r][l] -= hook_load[l];
            }
        }
        let bt = map[d.bit_theta];
        for l in 0..W {
            f[bt][l] += noise_torque[l];
        }
        self.geometric.add_to_lanes(&static_wob, q, f);
        for s in &self.unbalances {
            let (rv, rw, rt) = (map[s.dofs.v], map[s.dofs.w], map[s.dofs.theta]);
            for l in 0..W {
                let (theta, theta_dot) = (q.rows[rt][l], q_dot.rows[rt][l]);
                let (fv, fw) = unbalance_force(s.mass, s.eccentricity, theta, theta_dot);
                f[rv][l] += fv;
                f[rw][l] += fw;
                if s.wall_contact {
                    f[rt][l] += wall_friction_torque(
                        self.wall.friction,
                        self.wall.radius,
                        s.mass,
                        s.eccentricity,
                        theta_dot,
                    );
                }
            }
        }
        for n in &self.lateral_nodes {
            let (rv, rw, rt) = (map[n.v], map[n.w], map[n.theta]);
            let (v, w, td) = (q.rows[rv], q.rows[rw], q_dot.rows[rt]);
            // Off the wall in every lane (the common case, decided over the lanes together
            // without square roots): the law's zeros, added as the law's result would be.
            let mut c = [[0.0; W]; 3];
            let mut touches = false;
            for l in 0..W {
                touches |= !off_wall(n.contact_onset_sq, v[l], w[l]);
            }
            if touches {
                for l in 0..W {
                    let fc = self.wall.force_at(n.clearance, v[l], w[l], td[l]);
                    c[0][l] = fc.f_v;
                    c[1][l] = fc.f_w;
                    c[2][l] = fc.torque;
                }
            }
            for l in 0..W {
                f[rv][l] += c[0][l];
                f[rw][l] += c[1][l];
                f[rt][l] += c[2][l];
            }
        }
    }

    /// Whether `other`'s forces except the bit's and the motor's are this model's at every
    /// state, given the same hook load and static WOB: the same weights, key DOFs, geometric
    /// stiffness, unbalances, wall and lateral nodes (everything
    /// [`Self::forces_except_bit_and_motor_lanes_at`] reads besides the operating point).
    pub fn same_explicit_laws(&self, other: &Model) -> bool {
        std::ptr::eq(self, other)
            || (self.gravity.vector == other.gravity.vector
                && self.dofs == other.dofs
                && self.geometric == other.geometric
                && self.unbalances == other.unbalances
                && self.wall == other.wall
                && self.lateral_nodes == other.lateral_nodes)
    }

    /// [`Self::bit_rock`] at the bit's displacement `x`, twist `phi` and their rates.
    #[inline(always)]
    pub fn bit_rock_at(
        &self,
        op: &OperatingPoint,
        x: f64,
        phi: f64,
        x_dot: f64,
        phi_dot: f64,
    ) -> BitRockForces {
        self.bit_rock_on(op, x, phi).forces(x_dot, phi_dot)
    }

    /// The bit–rock law at the bit's displacement `x` and twist `phi`, as a law of their rates
    /// ([`BitRockOn::forces`]): the formation's surface phase `sin, cos(n_b φ)` is formed here,
    /// once, for the Newton iterates of a step that share `x` and `φ`.
    #[inline(always)]
    pub fn bit_rock_on(&self, op: &OperatingPoint, x: f64, phi: f64) -> BitRockOn<'_> {
        BitRockOn {
            rock: &self.rock,
            bit: &self.bit,
            off_bottom: op.off_bottom,
            cutting_term: op.cutting_term,
            x,
            phase: if op.off_bottom {
                (0.0, 0.0)
            } else {
                self.rock.surface_phase(phi)
            },
        }
    }
}

/// The bit–rock law at fixed displacements ([`Model::bit_rock_on`]).
#[derive(Debug, Clone, Copy)]
pub struct BitRockOn<'a> {
    rock: &'a RockContact,
    bit: &'a BitLaw,
    off_bottom: bool,
    cutting_term: f64,
    x: f64,
    phase: (f64, f64),
}

impl BitRockOn<'_> {
    /// [`Self::forces`] at the bit's rates `v = (ẋ, φ̇)` into the implicit solve's `f` and
    /// `∂f/∂v` ([`BitRockForces::implicit_into`]).
    #[inline(always)]
    pub fn implicit_into(&self, v: &[f64], f: &mut [f64], dfdv: &mut [f64]) -> ForceReport {
        self.forces(v[0], v[1]).implicit_into(f, dfdv)
    }

    /// WOB, TOB and their rate derivatives at the rates `x_dot`, `phi_dot` (eqs. 21–27).
    #[inline(always)]
    pub fn forces(&self, x_dot: f64, phi_dot: f64) -> BitRockForces {
        if self.off_bottom {
            return BitRockForces::default();
        }
        // The surface phase and the friction once for all the laws that read them (the same
        // values, and `tob` the same product, as `weight_on_bit` and `torque_on_bit` form).
        let (x, phase) = (self.x, self.phase);
        let wob = self.rock.weight_on_bit_on(x, x_dot, phase, phi_dot);
        let friction = self.bit.friction(phi_dot) + self.cutting_term;
        let r = self.bit.radius;
        let tob = wob * r * friction;
        let (dwob_dx_dot, dwob_dphi_dot) = self
            .rock
            .weight_on_bit_rate_derivatives_on(x, x_dot, phase, phi_dot);
        BitRockForces {
            wob,
            tob,
            force_u: -wob,
            torque: -tob,
            dforce_u: [-dwob_dx_dot, -dwob_dphi_dot],
            dtorque: [
                -r * friction * dwob_dx_dot,
                -(r * friction * dwob_dphi_dot + wob * r * self.bit.friction_slope(phi_dot)),
            ],
        }
    }
}

/// The steady drilling torque `TOB(ω_d, WOB_static)` of docs/model.md §7 at operating point `op`
/// (0 off bottom): where the PI speed controller's integral starts (§18).
pub fn starting_torque(bit: &BitLaw, op: &OperatingPoint) -> f64 {
    if op.off_bottom {
        0.0
    } else {
        bit.torque_on_bit(op.static_wob, op.desired_speed, op.cutting_term)
    }
}

/// Bit–rock forces and their rate derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BitRockForces {
    /// Weight on bit [N].
    pub wob: f64,
    /// Torque on bit [N·m].
    pub tob: f64,
    /// Force on the bit's `u`: `−WOB` [N].
    pub force_u: f64,
    /// Torque on the bit's `θu`: `−TOB` [N·m].
    pub torque: f64,
    /// `∂(−WOB)/∂(ẋ, φ̇)`.
    pub dforce_u: [f64; 2],
    /// `∂(−TOB)/∂(ẋ, φ̇)`.
    pub dtorque: [f64; 2],
}

impl BitRockForces {
    /// The bit's generalized forces `(f_u, f_θ)` into `f` and their rate derivatives (row-major
    /// 2×2) into `dfdv`, for the implicit solve of the `central` scheme (docs/model.md §12.2).
    #[inline]
    pub fn implicit_into(&self, f: &mut [f64], dfdv: &mut [f64]) -> ForceReport {
        f[0] = self.force_u;
        f[1] = self.torque;
        dfdv[..2].copy_from_slice(&self.dforce_u);
        dfdv[2..4].copy_from_slice(&self.dtorque);
        ForceReport {
            wob: self.wob,
            tob: self.tob,
            motor_torque: 0.0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Checks of the derived quantities, before the model is built.

/// Memory the model of one DOF needs at most while it is built and integrated [bytes]: mesh,
/// assembly triplets, the CSR and banded `M`, `K`, `C` and the integrators' factors (about 500 B
/// per DOF measured for the static solve of a 2-million-DOF mesh, four times that for a run).
pub const MODEL_BYTES_PER_DOF: f64 = 2048.0;

/// Number of free DOFs of the mesh of a validated case, without building it (docs/model.md §2): two
/// per node (`u`, `θu`), four more per node of (or shared with) a lateral section, minus the
/// clamped DOFs of the top node (§4).
pub fn dof_count(case: &Case) -> usize {
    // Nodes placed for stabilizers between equal-division nodes count too.
    let (placed, placed_lateral) = crate::fe::mesh::placed_node_count(case);
    let nodes = 1 + placed + case.sections.iter().map(|s| s.elements).sum::<usize>();
    let mut lateral_nodes = placed_lateral;
    let mut prev_lateral = false;
    for (i, s) in case.sections.iter().enumerate() {
        if s.lateral {
            // The section's nodes below its first; the first too unless the section above
            // already counted it.
            lateral_nodes += s.elements + usize::from(i == 0 || !prev_lateral);
        }
        prev_lateral = s.lateral;
    }
    let top_lateral = case.sections.first().is_some_and(|s| s.lateral);
    let mut n = 2 * nodes + 4 * lateral_nodes;
    n -= usize::from(case.top.fix_axial) + usize::from(case.top.fix_torsion);
    if top_lateral && case.top.fix_lateral {
        n -= 4;
    }
    n
}

fn key_path(keys: &[&str]) -> Vec<PathSeg> {
    keys.iter().map(|k| PathSeg::key(k)).collect()
}

fn section_path(i: usize, key: &str) -> Vec<PathSeg> {
    vec![
        PathSeg::key("sections"),
        PathSeg::Index(i),
        PathSeg::key(key),
    ]
}

fn material_path(name: &str, key: &str) -> Vec<PathSeg> {
    vec![
        PathSeg::key("materials"),
        PathSeg::key(name),
        PathSeg::key(key),
    ]
}

/// Index of the suspect whose value is farthest, in orders of magnitude, from its ordinary value.
fn most_extreme(suspects: &[(Vec<PathSeg>, f64, f64)]) -> usize {
    let distance = |v: f64, typical: f64| (v.abs() / typical).log10().abs();
    (0..suspects.len())
        .max_by(|&a, &b| {
            let (da, db) = (
                distance(suspects[a].1, suspects[a].2),
                distance(suspects[b].1, suspects[b].2),
            );
            da.total_cmp(&db).then(b.cmp(&a))
        })
        .unwrap_or(0)
}

/// A positive, finite number that is not subnormal: the matrices and their ratios stay exact to
/// rounding.
fn normal_positive(x: f64) -> bool {
    x.is_finite() && x >= f64::MIN_POSITIVE
}

/// The index of the section with the most elements (the one to blame for the mesh's size).
fn finest_section(case: &Case) -> usize {
    (0..case.sections.len())
        .max_by_key(|&i| (case.sections[i].elements, std::cmp::Reverse(i)))
        .unwrap_or(0)
}

/// Every derived quantity of a validated case that the model needs finite (and, for stiffnesses
/// and masses, positive and normal), each refused at the input field that sets it; and the memory
/// the model needs, against the machine's.
pub fn derived_violations(case: &Case) -> Vec<Violation> {
    let mut out = Vec::new();
    fn push_to(out: &mut Vec<Violation>, path: Vec<PathSeg>, value: f64, rule: String) {
        out.push(Violation {
            path,
            value: fmt_num(value),
            rule,
        });
    }

    // Memory of the model (docs/model.md §2, §4).
    let dofs = dof_count(case);
    let needed = dofs as f64 * MODEL_BYTES_PER_DOF;
    let (avail, source) = memory::available();
    if needed > avail as f64 {
        let i = finest_section(case);
        out.push(Violation {
            path: section_path(i, "elements"),
            value: case.sections[i].elements.to_string(),
            rule: format!(
                "the mesh has {} DOFs and needs {} to build and integrate; at most {} DOFs fit in \
                 this machine's memory ({})",
                memory::with_commas(dofs as u64),
                memory::human_bytes(needed),
                memory::with_commas((avail as f64 / MODEL_BYTES_PER_DOF) as u64),
                memory::describe_available(avail, source)
            ),
        });
        return out;
    }

    let g = case.environment.gravity_m_s2;
    let (alpha, beta) = (case.damping.alpha_per_s, case.damping.beta_s);
    let mut weight = 0.0;
    let mut min_lateral_mass = f64::INFINITY;
    for (i, s) in case.sections.iter().enumerate() {
        let Some(mat) = case.materials.get(&s.material) else {
            continue;
        };
        let name = s.material.as_str();
        let (e, gm, rho) = (
            mat.youngs_modulus_pa,
            mat.shear_modulus_pa,
            mat.density_kg_m3,
        );
        let (d_out, d_in) = (s.outer_diameter_m, s.inner_diameter_m);
        let l = s.length_m / s.elements as f64;
        let area = tube_area(d_out, d_in);
        let i2 = std::f64::consts::PI / 64.0 * (d_out.powi(4) - d_in.powi(4));
        let sec = format!("sections[{i}]");
        if !normal_positive(l) {
            push_to(
                &mut out,
                section_path(i, "length_m"),
                s.length_m,
                format!(
                    "the element length length_m / elements = {} m must be a normal positive \
                     number (≥ {:e})",
                    fmt_derived(l),
                    f64::MIN_POSITIVE
                ),
            );
            continue;
        }
        if !normal_positive(area) || !normal_positive(i2) {
            push_to(
                &mut out,
                section_path(i, "outer_diameter_m"),
                d_out,
                format!(
                    "the cross-section area π/4 (D² − d²) = {} m² and second moment π/64 (D⁴ − d⁴) \
                     = {} m⁴ (d = inner_diameter_m = {} m) must be finite positive normal numbers",
                    fmt_derived(area),
                    fmt_derived(i2),
                    fmt_derived(d_in)
                ),
            );
            continue;
        }
        let mass = rho * area * l;
        let rotary = rho * 2.0 * i2 * l;
        if !normal_positive(mass) || !normal_positive(rotary) {
            push_to(
                &mut out,
                material_path(name, "density_kg_m3"),
                rho,
                format!(
                    "the element mass ρ A l = {} kg and rotary inertia ρ J l = {} kg·m² of {sec} \
                     (docs/model.md §4) must be finite positive normal numbers",
                    fmt_derived(mass),
                    fmt_derived(rotary)
                ),
            );
            continue;
        }
        let axial = e * area / l;
        let bending = 12.0 * e * i2 / (l * l * l);
        if !normal_positive(axial) || (s.lateral && !normal_positive(bending)) {
            push_to(
                &mut out,
                material_path(name, "youngs_modulus_pa"),
                e,
                format!(
                    "the element stiffnesses E A / l = {} N/m and 12 E I / l³ = {} N/m of {sec} \
                     (docs/model.md §4) must be finite positive normal numbers",
                    fmt_derived(axial),
                    fmt_derived(bending)
                ),
            );
            continue;
        }
        let torsion = gm * 2.0 * i2 / l;
        if !normal_positive(torsion) {
            push_to(
                &mut out,
                material_path(name, "shear_modulus_pa"),
                gm,
                format!(
                    "the element torsional stiffness G J / l = {} N·m/rad of {sec} (docs/model.md §4) \
                     must be a finite positive normal number",
                    fmt_derived(torsion)
                ),
            );
            continue;
        }
        // Squared frequency scales of the element: they bound the eigenvalues of M⁻¹K.
        let scales = [axial / mass, torsion / rotary, bending / mass];
        if scales.iter().any(|x| !x.is_finite()) {
            // Blame the input farthest from an ordinary drill string's (steel, 10 m elements).
            let suspects = [
                (material_path(name, "density_kg_m3"), rho, 7850.0),
                (material_path(name, "youngs_modulus_pa"), e, 2.1e11),
                (material_path(name, "shear_modulus_pa"), gm, 8e10),
                (
                    section_path(i, "length_m"),
                    s.length_m,
                    10.0 * s.elements as f64,
                ),
            ];
            let (path, v, _) = suspects[most_extreme(&suspects)].clone();
            push_to(
                &mut out,
                path,
                v,
                format!(
                    "the squared frequencies of the elements of {sec}, E A / (l · ρ A l) = {} 1/s², \
                     G J / (l · ρ J l) = {} 1/s², 12 E I / (l³ · ρ A l) = {} 1/s² (E = {} Pa, \
                     l = {} m), must be finite: the eigenproblem of docs/model.md §4 overflows",
                    fmt_derived(scales[0]),
                    fmt_derived(scales[1]),
                    fmt_derived(scales[2]),
                    fmt_derived(e),
                    fmt_derived(l)
                ),
            );
            continue;
        }
        if !(alpha * mass).is_finite() || !(beta * axial.max(bending)).is_finite() {
            let (key, v) = if !(alpha * mass).is_finite() {
                ("alpha_per_s", alpha)
            } else {
                ("beta_s", beta)
            };
            push_to(
                &mut out,
                key_path(&["damping", key]),
                v,
                format!(
                    "the Rayleigh damping α M + β K of {sec} (docs/model.md §4) must be finite \
                     (α M ≈ {} kg/s, β K ≈ {} N·s/m)",
                    fmt_derived(alpha * mass),
                    fmt_derived(beta * axial.max(bending))
                ),
            );
        }
        if !(beta * scales[0].max(scales[2])).is_finite() {
            push_to(
                &mut out,
                key_path(&["damping", "beta_s"]),
                beta,
                format!(
                    "the damping rate β ω² of {sec} must be finite (ω² up to {} 1/s²)",
                    fmt_derived(scales[0].max(scales[2]))
                ),
            );
        }
        weight += rho * g * area * s.length_m;
        if !weight.is_finite() {
            push_to(
                &mut out,
                material_path(name, "density_kg_m3"),
                rho,
                "the weight of the string Σ ρ g A L (docs/model.md §6) must be finite".to_string(),
            );
        }
        if s.lateral {
            min_lateral_mass = min_lateral_mass.min(mass);
        }
    }
    if !out.is_empty() {
        return out;
    }

    // Rock contact (docs/model.md §7) and wall (§8).
    let rock = &case.rock;
    let contact = RockContact::new(rock);
    let bit_section = case.sections.len() - 1;
    let bit_mass = case
        .sections
        .last()
        .and_then(|s| {
            let m = case.materials.get(&s.material)?;
            Some(
                m.density_kg_m3 * tube_area(s.outer_diameter_m, s.inner_diameter_m) * s.length_m
                    / s.elements as f64,
            )
        })
        .unwrap_or(1.0);
    let rock_suspects = [
        (
            key_path(&["rock", "foundation_radius_m"]),
            rock.foundation_radius_m,
            0.2,
        ),
        (
            key_path(&["rock", "youngs_modulus_pa"]),
            rock.youngs_modulus_pa,
            4e10,
        ),
        (
            key_path(&["rock", "density_kg_m3"]),
            rock.density_kg_m3,
            2100.0,
        ),
    ];
    if !normal_positive(contact.stiffness) || !(contact.stiffness / bit_mass).is_finite() {
        let (path, v, _) = rock_suspects[most_extreme(&rock_suspects[..2])].clone();
        push_to(
            &mut out,
            path,
            v,
            format!(
                "the rock contact stiffness k_c = G₀ r₀ / (1 − ν) = {} N/m (G₀ = E₀ / (2 (1 + ν)) = \
                 {} Pa; docs/model.md §7) must be a finite positive normal number, and k_c over the mass \
                 of an element of sections[{bit_section}] ({} kg) finite",
                fmt_derived(contact.stiffness),
                fmt_derived(contact.shear_modulus),
                fmt_derived(bit_mass)
            ),
        );
    }
    if !contact.damping.is_finite() || !(contact.damping / bit_mass).is_finite() {
        let (path, v, _) = rock_suspects[most_extreme(&rock_suspects)].clone();
        push_to(
            &mut out,
            path,
            v,
            format!(
                "the rock contact damping c = 3.4 r₀² √(G₀ ρ₀) / (1 − ν) = {} N·s/m (docs/model.md §7) \
                 must be finite, and c over the mass of an element of sections[{bit_section}] too",
                fmt_derived(contact.damping)
            ),
        );
    }
    let wall = case
        .borehole
        .wall_stiffness_n_m
        .unwrap_or(contact.stiffness);
    if min_lateral_mass.is_finite() && !(wall / min_lateral_mass).is_finite() {
        let path = match case.borehole.wall_stiffness_n_m {
            Some(_) => key_path(&["borehole", "wall_stiffness_n_m"]),
            None => key_path(&["rock", "foundation_radius_m"]),
        };
        push_to(
            &mut out,
            path,
            wall,
            format!(
                "the wall stiffness k_w = {} N/m over the lightest lateral element ({} kg) must be \
                 finite (docs/model.md §8)",
                fmt_derived(wall),
                fmt_derived(min_lateral_mass)
            ),
        );
    }
    for (i, st) in case.stabilizers.iter().enumerate() {
        for (key, k) in [
            ("lateral_stiffness_n_m", st.lateral_stiffness_n_m),
            ("tilt_stiffness_nm_rad", st.tilt_stiffness_nm_rad),
        ] {
            if min_lateral_mass.is_finite() && !(k / min_lateral_mass).is_finite() {
                push_to(
                    &mut out,
                    vec![
                        PathSeg::key("stabilizers"),
                        PathSeg::Index(i),
                        PathSeg::key(key),
                    ],
                    k,
                    format!(
                        "the spring over the lightest lateral element's mass ({} kg) must be \
                         finite (docs/model.md §5)",
                        fmt_derived(min_lateral_mass)
                    ),
                );
            }
        }
    }

    // Top drive (docs/model.md §9) and the set points (§11).
    let td = TopDrive::new(&case.top_drive);
    if !td.torque_constant().is_finite() || !(td.torque_constant() / td.inductance).is_finite() {
        let suspects = [
            (
                key_path(&["top_drive", "motor_constant_v_s_rad"]),
                td.motor_constant,
                6.0,
            ),
            (key_path(&["top_drive", "gear_ratio"]), td.gear_ratio, 7.2),
            (
                key_path(&["top_drive", "inductance_h"]),
                td.inductance,
                0.005,
            ),
        ];
        let (path, v, _) = suspects[most_extreme(&suspects)].clone();
        push_to(
            &mut out,
            path,
            v,
            format!(
                "K_m n = {} N·m/A and K_m n / L must be finite (docs/model.md §9)",
                fmt_derived(td.torque_constant())
            ),
        );
    }
    let law = BitLaw::new(&case.bit);
    if let (Some(limit), crate::case::TopDriveControl::PiSpeed) =
        (case.top_drive.torque_limit_nm, case.top_drive.control)
    {
        let weight = crate::case::validate::total_weight_n(case).unwrap_or(weight);
        let op = &case.operation;
        let r_h = if op.off_bottom {
            1.0
        } else {
            op.hook_load_ratio
        };
        let wob = (1.0 - r_h) * weight;
        let omega = op.desired_speed_rad_s;
        let start = if r_h < 1.0 {
            law.torque_on_bit(wob, omega, law.cutting_term(wob, omega))
        } else {
            0.0
        };
        if start.is_finite() && limit < start {
            push_to(
                &mut out,
                key_path(&["top_drive", "torque_limit_nm"]),
                limit,
                format!(
                    "must be at least the starting torque TOB(ω_d, WOB_static) = {} N·m of the \
                     first set point (ω_d = {} rad/s, WOB_static = {} N; docs/model.md §18): a \
                     smaller limit cannot turn the bit",
                    fmt_derived(start),
                    fmt_derived(omega),
                    fmt_derived(wob)
                ),
            );
        }
    }
    let (mut omega, mut r_h) = (
        case.operation.desired_speed_rad_s,
        case.operation.hook_load_ratio,
    );
    let mut points = vec![(key_path(&["operation"]), omega, r_h)];
    for (i, ch) in case.operation.changes.iter().enumerate() {
        omega = ch.desired_speed_rad_s.unwrap_or(omega);
        r_h = ch.hook_load_ratio.unwrap_or(r_h);
        points.push((
            vec![
                PathSeg::key("operation"),
                PathSeg::key("changes"),
                PathSeg::Index(i),
            ],
            omega,
            r_h,
        ));
    }
    let weight = crate::case::validate::total_weight_n(case).unwrap_or(weight);
    for (base, omega, r_h) in points {
        let cutting = law.cutting_term((1.0 - r_h) * weight, omega);
        // Off bottom (r_h = 1) the bit cuts nothing and the cutting term is not used.
        if r_h < 1.0 && !cutting.is_finite() {
            let depth = law.depth_of_cut((1.0 - r_h) * weight, omega);
            let rop = law.rate_of_penetration((1.0 - r_h) * weight, omega);
            let (path, v) = if !depth.is_finite() && rop.is_finite() {
                let mut p = base.clone();
                p.push(PathSeg::key("desired_speed_rad_s"));
                (p, omega)
            } else if !depth.is_finite() {
                (key_path(&["bit", "rop_c1"]), case.bit.rop_c1)
            } else if (depth / case.bit.radius_m).sqrt().is_finite() {
                (key_path(&["bit", "xi0"]), case.bit.xi0)
            } else {
                (key_path(&["bit", "radius_m"]), case.bit.radius_m)
            };
            push_to(
                &mut out,
                path,
                v,
                format!(
                    "the cutting term ξ₀ √(δ_c / r_b) = {} at the set point {} (ω_d = {} rad/s, \
                     δ_c = {} m; docs/model.md §7) must be finite",
                    fmt_derived(cutting),
                    crate::case::validate::display_path(&base),
                    fmt_derived(omega),
                    fmt_derived(law.depth_of_cut((1.0 - r_h) * weight, omega))
                ),
            );
        }
        if !td.command_voltage(omega).is_finite() {
            let mut path = base.clone();
            path.push(PathSeg::key("desired_speed_rad_s"));
            push_to(
                &mut out,
                path,
                omega,
                format!(
                    "the command voltage K_m n ω_d = {} V (docs/model.md §9) must be finite",
                    fmt_derived(td.command_voltage(omega))
                ),
            );
        }
    }
    out
}

impl Model {
    /// The softest section: the one with the smallest axial stiffness `E A / l` of an element.
    fn softest_section(&self) -> usize {
        let mut best = (f64::INFINITY, 0);
        for el in &self.mesh.elements {
            let k = el.props.e * el.props.area / el.length;
            if k < best.0 {
                best = (k, el.section);
            }
        }
        best.1
    }

    /// The section with the largest squared frequency scale `E / (ρ l²)` of an element.
    fn stiffest_section(&self) -> usize {
        let mut best = (f64::NEG_INFINITY, 0);
        for el in &self.mesh.elements {
            let w2 = el.props.e / (el.props.rho * el.length * el.length);
            if w2.total_cmp(&best.0).is_gt() {
                best = (w2, el.section);
            }
        }
        best.1
    }

    /// The input field to blame for a failure of the static solve (docs/model.md §6), which is the
    /// axial stiffness against the weight: the Young's modulus of the softest section; for the
    /// buckled state against the wall (§17), the field [`crate::buckling::buckled::blame`] names.
    pub fn blame_static(&self, e: &StaticError) -> Violation {
        if let StaticError::Buckled(b) = e {
            return crate::buckling::buckled::blame(self, b);
        }
        let i = self.softest_section();
        let s = &self.case.sections[i];
        let mat = &self.case.materials[&s.material];
        let el = self
            .mesh
            .elements
            .iter()
            .find(|el| el.section == i)
            .expect("every section has elements");
        Violation {
            path: material_path(&s.material, "youngs_modulus_pa"),
            value: fmt_num(mat.youngs_modulus_pa),
            rule: format!(
                "{e}: the static state (docs/model.md §6) must be finite; the axial stiffness of an \
                 element of sections[{i}], E A / l = {} N/m, is too small for the weight {} N \
                 the string carries",
                fmt_derived(el.props.e * el.props.area / el.length),
                fmt_derived(self.gravity.total_weight)
            ),
        }
    }

    /// The input field to blame for a failure of an eigenproblem (the modal analysis or the
    /// stability limits): the mesh size for a problem too large for memory, the density of the
    /// lightest section for a mass matrix that is not positive definite, otherwise the density of
    /// the section with the highest element frequency.
    pub fn blame_modal(&self, e: &ModalError) -> Violation {
        match e {
            ModalError::TooLarge { .. } => {
                let i = finest_section(&self.case);
                Violation {
                    path: section_path(i, "elements"),
                    value: self.case.sections[i].elements.to_string(),
                    rule: e.to_string(),
                }
            }
            _ => {
                let i = match e {
                    ModalError::MassNotPositiveDefinite => {
                        let mut best = (f64::INFINITY, 0);
                        for el in &self.mesh.elements {
                            let m = el.props.rho * el.props.area * el.length;
                            if m < best.0 {
                                best = (m, el.section);
                            }
                        }
                        best.1
                    }
                    _ => self.stiffest_section(),
                };
                let s = &self.case.sections[i];
                let mat = &self.case.materials[&s.material];
                Violation {
                    path: material_path(&s.material, "density_kg_m3"),
                    value: fmt_num(mat.density_kg_m3),
                    rule: format!(
                        "{e} (the eigenproblem K x = ω² M x of docs/model.md §4, whose extreme \
                         frequencies are set by the elements of sections[{i}]); the mass and \
                         stiffness of the case are too far apart for double precision"
                    ),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::KeyDofs;

    #[test]
    fn bit_lateral_displacement_is_the_radius_of_v_and_w() {
        let mut dofs = KeyDofs {
            top_u: None,
            top_theta: None,
            bit_u: 0,
            bit_theta: 1,
            bit_lateral: Some((2, 4)),
        };
        // √(3² + 4²) = 5, read from the bit's v and w only.
        assert_eq!(
            dofs.bit_lateral_displacement(&[9.0, 9.0, -3.0, 9.0, 4.0]),
            5.0
        );
        dofs.bit_lateral = None;
        assert_eq!(
            dofs.bit_lateral_displacement(&[9.0, 9.0, -3.0, 9.0, 4.0]),
            0.0
        );
    }
}
