//! A single run's storage (docs/model.md §2, §12): the vectors of a fixed-step loop with the
//! scheme's band products and solves on them, either banded in the internal (reverse
//! Cuthill–McKee) order ([`Banded`]) or lane-interleaved ([`Interleaved`], see
//! [`crate::linalg::interleaved`]). Both give the same finite numbers; the interleaved storage runs the
//! products and substitutions as whole-vector operations without gathering rows, and is used
//! wherever the model's fields fit the factors' lanes (the paper's model does).

use super::central_difference::Dynamics;
use crate::linalg::banded::NotPositiveDefinite;
use crate::linalg::interleaved::{LaneBand, LaneFactor, LaneLayout, LanePair, LaneVector};
use crate::linalg::{BandedCholesky, BandedMatrix, Ordering, PaddedVector, SolveWork};

/// A fixed-step scheme's matrices in the internal (banded) order — `A = M + Δt/2 C` and `M`
/// factored, `2M − Δt² K`, `Δt/2 C − M`, `C` and `K` — and the same lane-interleaved for single
/// runs where the model's fields fit the factors' lanes. The paper and the `central` scheme
/// both step with these.
#[derive(Debug, Clone)]
pub(super) struct SchemeMatrices {
    pub(super) ord: Ordering,
    pub(super) a_factor: BandedCholesky,
    pub(super) m_factor: BandedCholesky,
    /// `2M − Δt² K`.
    pub(super) b_current: BandedMatrix,
    /// `Δt/2 C − M`.
    pub(super) b_previous: BandedMatrix,
    pub(super) damping: BandedMatrix,
    pub(super) stiffness: BandedMatrix,
    interleaved: Option<Interleaved>,
}

impl SchemeMatrices {
    /// Renumbers `system`'s DOFs by reverse Cuthill–McKee, forms the matrices for step `dt` and
    /// factors `A`, then `M`.
    pub(super) fn new(system: &impl Dynamics, dt: f64) -> Result<Self, NotPositiveDefinite> {
        let (m, k, c) = (system.mass(), system.stiffness(), system.damping());
        let ord = Ordering::reverse_cuthill_mckee(&[m, k, c]);
        let b = ord.bandwidth(m).max(ord.bandwidth(k)).max(ord.bandwidth(c));
        let a = m.linear_combination(1.0, c, 0.5 * dt);
        let a_factor = BandedCholesky::new(&a, &ord, b)?;
        let m_factor = BandedCholesky::new(m, &ord, b)?;
        let mut matrices = Self {
            a_factor,
            m_factor,
            b_current: BandedMatrix::new(&m.linear_combination(2.0, k, -dt * dt), &ord, b),
            b_previous: BandedMatrix::new(&c.linear_combination(0.5 * dt, m, -1.0), &ord, b),
            damping: BandedMatrix::new(c, &ord, b),
            stiffness: BandedMatrix::new(k, &ord, b),
            ord,
            interleaved: None,
        };
        matrices.interleaved = Interleaved::new(&matrices);
        Ok(matrices)
    }

    /// Half-bandwidth of the internal order.
    pub(super) fn bandwidth(&self) -> usize {
        self.stiffness.bandwidth()
    }

    /// The banded storage, with its solves' workspaces.
    pub(super) fn banded(&self) -> Banded<'_> {
        Banded {
            m: self,
            a_work: self.a_factor.solve_work(),
            m_work: self.m_factor.solve_work(),
        }
    }

    /// The lane-interleaved storage, where the model's fields fit the lanes.
    pub(super) fn interleaved(&self) -> Option<&Interleaved> {
        self.interleaved.as_ref()
    }

    /// Keeps single runs in the banded storage (the same numbers; to compare the two).
    pub(super) fn keep_banded(&mut self) {
        self.interleaved = None;
    }
}

/// The storage of a single run's vectors with the scheme's products and solves on it.
pub(super) trait StepAlgebra {
    /// A vector in this storage.
    type V;
    /// A zero vector.
    fn zeros(&self) -> Self::V;
    /// `x` (natural order) into `v`.
    fn gather(&self, x: &[f64], v: &mut Self::V);
    /// The stored values (with the padding slots a storage keeps among them).
    fn values(v: &Self::V) -> &[f64];
    /// The stored values, mutable; padding slots must stay zero.
    fn values_mut(v: &mut Self::V) -> &mut [f64];
    /// The position of DOF `dof` (natural order) in [`Self::values`].
    fn position(&self, dof: usize) -> usize;
    /// The first DOF (natural order) whose value is not finite, in the internal order (so
    /// both storages name the same DOF for the same non-finite values).
    fn first_not_finite(&self, v: &Self::V) -> Option<usize>;
    /// `q̈ = M⁻¹ (F − C q̇ − K q)` into `acc`.
    fn acceleration(&mut self, f: &Self::V, q: &Self::V, q_dot: &Self::V, acc: &mut Self::V);
    /// The linear part of eq. 43, `A⁻¹ (Δt² F + (2M − Δt² K) q_i + (Δt/2 C − M) q_{i−1})`,
    /// into `out`.
    fn next_displacement(
        &mut self,
        dt2: f64,
        f: &Self::V,
        q: &Self::V,
        q_prev: &Self::V,
        out: &mut Self::V,
    );
    /// [`Self::acceleration`] into `acc` and [`Self::next_displacement`] into `out`, with the
    /// same bits; a storage may run the two solves side by side.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn acceleration_and_next_displacement(
        &mut self,
        dt2: f64,
        f: &Self::V,
        [q, q_dot, q_prev]: [&Self::V; 3],
        acc: &mut Self::V,
        out: &mut Self::V,
    ) {
        self.acceleration(f, q, q_dot, acc);
        self.next_displacement(dt2, f, q, q_prev, out);
    }
}

/// The banded storage in the internal order, with the solves' workspaces
/// ([`SchemeMatrices::banded`]).
pub(super) struct Banded<'a> {
    m: &'a SchemeMatrices,
    a_work: SolveWork,
    m_work: SolveWork,
}

impl StepAlgebra for Banded<'_> {
    type V = PaddedVector;

    fn zeros(&self) -> PaddedVector {
        PaddedVector::zeros(self.m.ord.len(), self.m.stiffness.bandwidth())
    }

    #[inline(always)]
    fn gather(&self, x: &[f64], v: &mut PaddedVector) {
        self.m.ord.gather(x, v.inner_mut());
    }

    #[inline(always)]
    fn values(v: &PaddedVector) -> &[f64] {
        v.inner()
    }

    #[inline(always)]
    fn values_mut(v: &mut PaddedVector) -> &mut [f64] {
        v.inner_mut()
    }

    fn position(&self, dof: usize) -> usize {
        self.m.ord.old_to_new()[dof]
    }

    fn first_not_finite(&self, v: &PaddedVector) -> Option<usize> {
        let k = v.inner().iter().position(|x| !x.is_finite())?;
        Some(self.m.ord.old(k))
    }

    #[inline(always)]
    fn acceleration(
        &mut self,
        f: &PaddedVector,
        q: &PaddedVector,
        q_dot: &PaddedVector,
        acc: &mut PaddedVector,
    ) {
        let m = &self.m;
        let a = acc.inner_mut();
        a.copy_from_slice(f.inner());
        m.damping.mul_add_padded(-1.0, q_dot.padded(), a);
        m.stiffness.mul_add_padded(-1.0, q.padded(), a);
        m.m_factor.solve_padded_with(acc, &mut self.m_work);
    }

    #[inline(always)]
    fn next_displacement(
        &mut self,
        dt2: f64,
        f: &PaddedVector,
        q: &PaddedVector,
        q_prev: &PaddedVector,
        out: &mut PaddedVector,
    ) {
        let m = &self.m;
        let r = out.inner_mut();
        for (ri, fi) in r.iter_mut().zip(f.inner()) {
            *ri = dt2 * fi;
        }
        m.b_current.mul_add_padded(1.0, q.padded(), r);
        m.b_previous.mul_add_padded(1.0, q_prev.padded(), r);
        m.a_factor.solve_padded_with(out, &mut self.a_work);
    }
}

/// The scheme's matrices and factors lane-interleaved ([`crate::linalg::interleaved`]).
#[derive(Debug, Clone)]
pub(super) struct Interleaved {
    layout: LaneLayout,
    /// Slots and DOFs in the internal order (for [`StepAlgebra::first_not_finite`]).
    internal: Vec<(usize, usize)>,
    a_factor: LaneFactor,
    m_factor: LaneFactor,
    /// `2M − Δt² K` and `Δt/2 C − M`, applied to `q` and `q₋`.
    updates: LanePair,
    /// `C` and `K`, applied to `q̇` and `q`.
    forces: LanePair,
}

impl Interleaved {
    /// `m` interleaved, if every matrix fits the factors' lanes.
    fn new(m: &SchemeMatrices) -> Option<Self> {
        let layout = LaneLayout::new(&m.ord, &m.a_factor)?;
        let internal = (0..m.ord.len())
            .map(|r| (layout.slot_of(m.ord.old(r)), m.ord.old(r)))
            .collect();
        Some(Self {
            a_factor: LaneFactor::new(&m.a_factor, &layout)?,
            m_factor: LaneFactor::new(&m.m_factor, &layout)?,
            updates: LanePair::new(
                LaneBand::new(&m.b_current, &layout)?,
                LaneBand::new(&m.b_previous, &layout)?,
            )?,
            forces: LanePair::new(
                LaneBand::new(&m.damping, &layout)?,
                LaneBand::new(&m.stiffness, &layout)?,
            )?,
            internal,
            layout,
        })
    }
}

impl StepAlgebra for &Interleaved {
    type V = LaneVector;

    fn zeros(&self) -> LaneVector {
        self.layout.zeros()
    }

    #[inline(always)]
    fn gather(&self, x: &[f64], v: &mut LaneVector) {
        self.layout.gather(x, v);
    }

    #[inline(always)]
    fn values(v: &LaneVector) -> &[f64] {
        v.values()
    }

    #[inline(always)]
    fn values_mut(v: &mut LaneVector) -> &mut [f64] {
        v.values_mut()
    }

    fn position(&self, dof: usize) -> usize {
        self.layout.slot_of(dof)
    }

    fn first_not_finite(&self, v: &LaneVector) -> Option<usize> {
        let vals = v.values();
        self.internal
            .iter()
            .find(|&&(s, _)| !vals[s].is_finite())
            .map(|&(_, d)| d)
    }

    #[inline(always)]
    fn acceleration(
        &mut self,
        f: &LaneVector,
        q: &LaneVector,
        q_dot: &LaneVector,
        acc: &mut LaneVector,
    ) {
        self.forces.onto::<true, false>(0.0, f, q_dot, q, acc);
        self.m_factor.solve(acc);
    }

    #[inline(always)]
    fn next_displacement(
        &mut self,
        dt2: f64,
        f: &LaneVector,
        q: &LaneVector,
        q_prev: &LaneVector,
        out: &mut LaneVector,
    ) {
        self.updates.onto::<false, true>(dt2, f, q, q_prev, out);
        self.a_factor.solve(out);
    }

    #[inline(always)]
    fn acceleration_and_next_displacement(
        &mut self,
        dt2: f64,
        f: &LaneVector,
        [q, q_dot, q_prev]: [&LaneVector; 3],
        acc: &mut LaneVector,
        out: &mut LaneVector,
    ) {
        self.forces.onto::<true, false>(0.0, f, q_dot, q, acc);
        self.updates.onto::<false, true>(dt2, f, q, q_prev, out);
        self.m_factor.solve_with(acc, &self.a_factor, out);
    }
}
