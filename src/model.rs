//! The assembled drill-string model: mesh, matrices, loads and force laws, ready for the static
//! solve and the integrators. Built from a validated [`Case`].

use crate::case::Case;
use crate::fe::assembly::{PlacedStabilizer, place_stabilizers};
use crate::fe::{Dof, GlobalMatrices, Mesh, assemble};
use crate::forces::bit_rock::{BitLaw, RockContact};
use crate::forces::borehole::WallContact;
use crate::forces::gravity::{GravityLoads, gravity_loads};
use crate::forces::stabilizer::{unbalance_force, wall_friction_torque};
use crate::forces::top_drive::TopDrive;
use crate::operation::{OperatingPoint, Schedule};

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
}

/// Why a model cannot be built from a case.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ModelError {
    /// The bit's axial or torsional DOF is missing (e.g. a one-element string with a clamped top).
    #[error("the bit node has no free {0} DOF")]
    MissingBitDof(&'static str),
}

impl Model {
    /// Builds the model of a validated case.
    pub fn new(case: &Case) -> Result<Self, ModelError> {
        let mesh = Mesh::from_case(case);
        let stabilizers = place_stabilizers(case, &mesh);
        let matrices = assemble(case, &mesh, &stabilizers);
        let gravity = gravity_loads(&mesh, &stabilizers, case.environment.gravity_m_s2);
        let rock = RockContact::new(&case.rock);
        let bit = BitLaw::new(&case.bit);
        let top_drive = TopDrive::new(&case.top_drive);
        let schedule = Schedule::new(case, gravity.total_weight, &bit, &top_drive);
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
        let wall = WallContact {
            clearance: case.borehole.clearance_m,
            stiffness: case.borehole.wall_stiffness_n_m.unwrap_or(rock.stiffness),
            friction: case.borehole.friction_coefficient,
            radius: case.borehole.friction_radius_m,
        };
        Ok(Self {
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
        })
    }

    /// Number of free DOFs.
    pub fn n_dofs(&self) -> usize {
        self.mesh.n_dofs
    }

    /// Evaluates `F(q, q̇, I, t)` of eq. 16 into `f` for the operating point `op`, with a random bit
    /// torque `noise_torque` (MODEL.md §10; 0 for deterministic runs). Does not allocate.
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
        let motor_torque = self.top_drive.torque(current);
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
    /// hook load (§6), stabilizer unbalance and friction (§5), wall contact (§8) and the random bit
    /// torque (§10), into `f`.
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
            let c = self.wall.force(q[n.v], q[n.w], q_dot[n.theta]);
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
        let (x, phi) = (q[d.bit_u], q[d.bit_theta]);
        let wob = self.rock.weight_on_bit(x, x_dot, phi, phi_dot);
        let tob = self.bit.torque_on_bit(wob, phi_dot, op.cutting_term);
        let (dwob_dx_dot, dwob_dphi_dot) = self
            .rock
            .weight_on_bit_rate_derivatives(x, x_dot, phi, phi_dot);
        let friction = self.bit.friction(phi_dot) + op.cutting_term;
        let r = self.bit.radius;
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

/// Bit–rock forces and their rate derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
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
