//! The lane-interleaved layout of a single run's banded system (docs/model.md §2).
//!
//! After reverse Cuthill–McKee the paper's model is four decoupled field blocks of half-bandwidth
//! 3, which a [`BandedCholesky`] deals to [`LANES`] substitution lanes. Here the vectors
//! themselves are stored that way: slot `g · LANES + l` holds the `g`-th row of lane `l`, so the
//! `g`-th rows of all lanes sit side by side in one vector register. A row's band neighbours in
//! its own lane are then whole groups away, so
//!
//! - a band product is, per group of rows, up to seven whole-vector multiplies and adds (one per
//!   diagonal; no fused multiply-add, and none for a diagonal that is zero in every lane), two
//!   products into the same vector share one pass ([`LanePair`]), and with AVX2 the groups of
//!   `x` a row reads stay in registers for the next rows; and
//! - a substitution sweep loads and stores one vector per group instead of gathering its rows
//!   from the field blocks and scattering them back.
//!
//! Every row's sum is formed as [`BandedMatrix::mul_add_padded`] and
//! [`BandedCholesky::solve_padded`] form it: the same nonzero terms in the same order (diagonal
//! by diagonal, the farthest on the left first; the substitution row by row, farthest neighbour
//! first). The layout may add terms with an exactly zero coefficient where the banded product
//! skips them (and skip some it adds): for finite values that changes nothing but, at most, the
//! sign of a sum that is exactly zero (non-finite values can spread differently: a `0 · ∞` term
//! stays in its lane here). [`LaneBand::new`] refuses a matrix unless every nonzero entry lies
//! within three groups of its row in the same lane, and [`LaneFactor::new`] a factor whose lanes
//! hold other rows; the step loop then keeps the banded storage.

use super::banded::{LANES, lane_row};
use super::{BandedCholesky, BandedMatrix, Ordering};

/// Zero groups at each end of a [`LaneVector`]: a product reads three groups either side.
const PAD: usize = 3;

/// Diagonals of a half-bandwidth-3 band.
const DIAGS: usize = 2 * PAD + 1;

/// Which row of the system each slot holds, from the substitution lanes of a factor.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneLayout {
    groups: usize,
    /// Internal (banded) row at each slot; `n` for padding.
    rows: Vec<usize>,
    /// Slot of each DOF in the natural order.
    slot_of: Vec<usize>,
}

impl LaneLayout {
    /// The layout of `factor`'s substitution lanes (`None` unless its half-bandwidth is 3), for
    /// the DOFs renumbered by `ord`.
    pub fn new(ord: &Ordering, factor: &BandedCholesky) -> Option<Self> {
        let (rows, ..) = factor.lane_parts()?;
        let n = ord.len();
        let mut slot_of = vec![usize::MAX; n];
        for (s, &r) in rows.iter().enumerate() {
            if r < n {
                slot_of[ord.old(r)] = s;
            }
        }
        if slot_of.contains(&usize::MAX) {
            return None;
        }
        Some(Self {
            groups: rows.len() / LANES,
            rows: rows.to_vec(),
            slot_of,
        })
    }

    /// A zero vector in this layout.
    pub fn zeros(&self) -> LaneVector {
        LaneVector {
            data: vec![[0.0; LANES]; self.groups + 2 * PAD],
        }
    }

    /// Writes `x` (natural order) into its slots of `v`; padding slots are left as they are.
    #[inline(always)]
    pub fn gather(&self, x: &[f64], v: &mut LaneVector) {
        let flat = v.values_mut();
        for (&xi, &s) in x.iter().zip(&self.slot_of) {
            flat[s] = xi;
        }
    }

    /// `out[dof] = v` at the DOF's slot, every DOF.
    #[inline(always)]
    pub fn scatter(&self, v: &LaneVector, out: &mut [f64]) {
        let flat = v.values();
        for (o, &s) in out.iter_mut().zip(&self.slot_of) {
            *o = flat[s];
        }
    }

    /// Slot of `dof` (natural order).
    pub fn slot_of(&self, dof: usize) -> usize {
        self.slot_of[dof]
    }
}

/// A vector in a [`LaneLayout`], with [`PAD`] zero groups at each end (kept zero).
#[derive(Debug, Clone, PartialEq)]
pub struct LaneVector {
    data: Vec<[f64; LANES]>,
}

impl LaneVector {
    /// The slots (padding slots included), group by group.
    #[inline(always)]
    pub fn values(&self) -> &[f64] {
        self.data[PAD..self.data.len() - PAD].as_flattened()
    }

    /// The slots, mutable; padding slots must stay zero.
    #[inline(always)]
    pub fn values_mut(&mut self) -> &mut [f64] {
        let end = self.data.len() - PAD;
        self.data[PAD..end].as_flattened_mut()
    }
}

/// A band matrix of half-bandwidth 3 in a [`LaneLayout`]: `c[g][j][l]` multiplies slot
/// `(g + j − 3, l)` in row `(g, l)`.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneBand {
    c: Vec<[[f64; LANES]; DIAGS]>,
}

impl LaneBand {
    /// `m` (in the internal order of the layout's factor) laid out by `layout`; `None` if an
    /// entry of `m` couples rows that are not within three groups in one lane.
    pub fn new(m: &BandedMatrix, layout: &LaneLayout) -> Option<Self> {
        let n = m.n();
        let (g_count, rows) = (layout.groups, &layout.rows);
        let mut captured = 0;
        let c = (0..g_count)
            .map(|g| {
                std::array::from_fn(|j| {
                    std::array::from_fn(|l| {
                        let (r, g2) = (rows[g * LANES + l], (g + j).wrapping_sub(PAD));
                        if r >= n || g2 >= g_count {
                            return 0.0;
                        }
                        let r2 = rows[g2 * LANES + l];
                        let v = if r2 < n { m.entry(r, r2) } else { 0.0 };
                        captured += usize::from(v != 0.0);
                        v
                    })
                })
            })
            .collect();
        (captured == m.nonzeros()).then_some(Self { c })
    }

    /// The diagonals `lo..hi` of group `g` outside which every coefficient is zero (`(3, 3)`
    /// for a group without any).
    fn nonzero_diagonals(&self, g: usize) -> (usize, usize) {
        let nonzero = |j: &usize| self.c[g][*j].iter().any(|&v| v != 0.0);
        match (0..DIAGS).find(nonzero) {
            Some(lo) => (lo, (0..DIAGS).rfind(nonzero).unwrap_or(lo) + 1),
            None => (PAD, PAD),
        }
    }
}

/// The diagonals a group's rows of a [`LanePair`] go through: every coefficient of both bands
/// outside them is zero, so their terms are left out. The four cover the paper model's groups:
/// its lateral rows alternate between reaching three rows back and two ahead and the reverse
/// (`From1`, `To6`), its axial and torsional rows are tridiagonal (`Mid`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Span {
    /// Diagonals 0..7.
    All,
    /// 1..7.
    From1,
    /// 0..6.
    To6,
    /// 2..5.
    Mid,
}

impl Span {
    /// The narrowest span holding the diagonals `lo..hi`.
    fn holding(lo: usize, hi: usize) -> Self {
        if lo >= 2 && hi <= 5 {
            Span::Mid
        } else if lo >= 1 {
            Span::From1
        } else if hi <= 6 {
            Span::To6
        } else {
            Span::All
        }
    }

    /// The diagonals themselves (the one place they are written; the AVX2 kernel takes them as
    /// constants from here).
    const fn range(self) -> std::ops::Range<usize> {
        match self {
            Span::All => 0..7,
            Span::From1 => 1..7,
            Span::To6 => 0..6,
            Span::Mid => 2..5,
        }
    }
}

/// Two [`LaneBand`]s of one layout applied together ([`Self::onto`]), each group's rows going
/// through the diagonals where either band has a nonzero coefficient.
#[derive(Debug, Clone, PartialEq)]
pub struct LanePair {
    a: LaneBand,
    b: LaneBand,
    spans: Vec<Span>,
}

impl LanePair {
    /// `a` and `b` together; `None` if they are of layouts with different numbers of groups.
    pub fn new(a: LaneBand, b: LaneBand) -> Option<Self> {
        (a.c.len() == b.c.len()).then(|| {
            let spans = (0..a.c.len())
                .map(|g| {
                    let ((l1, h1), (l2, h2)) = (a.nonzero_diagonals(g), b.nonzero_diagonals(g));
                    Span::holding(l1.min(l2), h1.max(h2))
                })
                .collect();
            Self { a, b, spans }
        })
    }

    /// `y ← f − A x − B x₂` (`NEG`) or `y ← f + A x + B x₂`, with `f` scaled by `s` first when
    /// `SCALED`: per row the start, then the terms of `A`, then those of `B`, each diagonal by
    /// diagonal from the farthest left, as [`BandedMatrix::mul_add_padded`] adds them with the
    /// scales `∓1` (the step loop's `F − C q̇ − K q` and `Δt² F + (2M − Δt² K) q + (Δt/2 C − M)
    /// q₋`), leaving out the diagonals outside the group's span (their coefficients are zero in
    /// every lane of both bands). Where the processor has AVX2 the rows are formed with the
    /// seven groups of `x` and of `x₂` each row reads carried in registers from row to row
    /// (`pair_windowed_v3`), otherwise by [`Self::onto_portable`]; the same operations in the
    /// same order either way.
    #[inline(always)]
    pub fn onto<const NEG: bool, const SCALED: bool>(
        &self,
        s: f64,
        f: &LaneVector,
        x: &LaneVector,
        x2: &LaneVector,
        y: &mut LaneVector,
    ) {
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = pulp::x86::V3::try_new() {
            let groups = self.groups_of([f, x, x2, y]);
            v3.vectorize(PairWindowed::<NEG, SCALED> {
                v3,
                s,
                from: &f.data[PAD..PAD + groups],
                c: [&self.a.c, &self.b.c],
                spans: &self.spans,
                x: [&x.data, &x2.data],
                y: &mut y.data[PAD..PAD + groups],
            });
            return;
        }
        self.onto_portable::<NEG, SCALED>(s, f, x, x2, y);
    }

    /// The number of groups, checking that the vectors `vs` are of this pair's layout.
    #[inline(always)]
    fn groups_of(&self, vs: [&LaneVector; 4]) -> usize {
        let groups = self.spans.len();
        assert!(
            vs.iter().all(|v| v.data.len() == groups + 2 * PAD),
            "a vector of another layout"
        );
        groups
    }

    /// [`Self::onto`] in plain code (the compiler's vectorisation, `x` read from memory for
    /// every term).
    #[inline(always)]
    pub fn onto_portable<const NEG: bool, const SCALED: bool>(
        &self,
        s: f64,
        f: &LaneVector,
        x: &LaneVector,
        x2: &LaneVector,
        y: &mut LaneVector,
    ) {
        let groups = self.groups_of([f, x, x2, y]);
        let body = &mut y.data[PAD..PAD + groups];
        for (g, (yg, span)) in body.iter_mut().zip(&self.spans).enumerate() {
            let fg = &f.data[PAD + g];
            let mut acc: [f64; LANES] = if SCALED {
                std::array::from_fn(|l| s * fg[l])
            } else {
                *fg
            };
            terms::<NEG>(&mut acc, &self.a.c[g], &x.data[g..g + DIAGS], span.range());
            terms::<NEG>(&mut acc, &self.b.c[g], &x2.data[g..g + DIAGS], span.range());
            *yg = acc;
        }
    }
}

/// The rows of [`LanePair::onto`] in AVX2 registers (`pair_windowed_v3`): `from` and `y` are the
/// body groups, `x` the padded vectors (three zero groups either side).
#[cfg(target_arch = "x86_64")]
struct PairWindowed<'a, const NEG: bool, const SCALED: bool> {
    v3: pulp::x86::V3,
    s: f64,
    from: &'a [[f64; LANES]],
    c: [&'a [[[f64; LANES]; DIAGS]]; 2],
    spans: &'a [Span],
    x: [&'a [[f64; LANES]]; 2],
    y: &'a mut [[f64; LANES]],
}

#[cfg(target_arch = "x86_64")]
impl<const NEG: bool, const SCALED: bool> pulp::NullaryFnOnce for PairWindowed<'_, NEG, SCALED> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        pair_windowed_v3::<NEG, SCALED>(self);
    }
}

/// A group of four doubles as one AVX2 vector (the same bits).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn ld(a: &[f64; LANES]) -> pulp::f64x4 {
    pulp::cast(*a)
}

/// `pair_windowed_v3`: row `g` is the start (`from[g]`, or `s · from[g]`), then `∓ c₁[g][j] ·
/// x₁[g + j]` for the diagonals `j` of the group's span, then the same with `c₂` and `x₂`, one
/// multiply and one add (or subtract) per term, as [`LanePair::onto_portable`] forms it. Row
/// `g + 1` reads six of the seven groups of each vector row `g` read: they stay in registers
/// (fourteen of the sixteen) and only the seventh of each is loaded, so a row makes up to 14
/// coefficient loads and 2 of `x` instead of 14 and 14. On processors whose loads of four
/// doubles are two operations (128-bit load ports) the loads set the pace of this loop.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn pair_windowed_v3<const NEG: bool, const SCALED: bool>(k: PairWindowed<'_, NEG, SCALED>) {
    let PairWindowed {
        v3,
        s,
        from,
        c: [c1, c2],
        spans,
        x: [x1, x2],
        y,
    } = k;
    let groups = y.len();
    assert!(from.len() == groups && c1.len() == groups && c2.len() == groups);
    assert!(spans.len() == groups);
    assert!(x1.len() == groups + 2 * PAD && x2.len() == groups + 2 * PAD);
    let sv = v3.splat_f64x4(s);
    // The windows: row `g` reads `x[g + j]` from slot `(g + j) % 7`, so six of its seven slots
    // hold what row `g − 1` loaded, and it loads `x[g + 6]` into the seventh. Seven rows at a
    // time with the slots named at compile time (`row::<R, ..>` for `g % 7 = R`), so nothing
    // moves between registers; the span of each row picks one of four bodies.
    let mut w1: [pulp::f64x4; DIAGS] = std::array::from_fn(|j| ld(&x1[j.min(DIAGS - 2)]));
    let mut w2: [pulp::f64x4; DIAGS] = std::array::from_fn(|j| ld(&x2[j.min(DIAGS - 2)]));
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn row<
        const NEG: bool,
        const SCALED: bool,
        const R: usize,
        const LO: usize,
        const HI: usize,
    >(
        v3: pulp::x86::V3,
        sv: pulp::f64x4,
        g: usize,
        from: &[[f64; LANES]],
        [c1, c2]: [&[[[f64; LANES]; DIAGS]]; 2],
        [x1, x2]: [&[[f64; LANES]]; 2],
        [w1, w2]: [&mut [pulp::f64x4; DIAGS]; 2],
        y: &mut [[f64; LANES]],
    ) {
        w1[(R + DIAGS - 1) % DIAGS] = ld(&x1[g + DIAGS - 1]);
        w2[(R + DIAGS - 1) % DIAGS] = ld(&x2[g + DIAGS - 1]);
        let mut acc = if SCALED {
            v3.mul_f64x4(sv, ld(&from[g]))
        } else {
            ld(&from[g])
        };
        for (cg, w) in [(&c1[g], &*w1), (&c2[g], &*w2)] {
            for j in LO..HI {
                let p = v3.mul_f64x4(ld(&cg[j]), w[(R + j) % DIAGS]);
                acc = if NEG {
                    v3.sub_f64x4(acc, p)
                } else {
                    v3.add_f64x4(acc, p)
                };
            }
        }
        y[g] = pulp::cast(acc);
    }
    let (c, x) = ([c1, c2], [x1, x2]);
    macro_rules! row_at {
        ($g:expr, $r:literal) => {{
            let g = $g;
            let w = [&mut w1, &mut w2];
            const ALL: std::ops::Range<usize> = Span::All.range();
            const FROM1: std::ops::Range<usize> = Span::From1.range();
            const TO6: std::ops::Range<usize> = Span::To6.range();
            const MID: std::ops::Range<usize> = Span::Mid.range();
            match spans[g] {
                Span::All => {
                    row::<NEG, SCALED, $r, { ALL.start }, { ALL.end }>(v3, sv, g, from, c, x, w, y)
                }
                Span::From1 => row::<NEG, SCALED, $r, { FROM1.start }, { FROM1.end }>(
                    v3, sv, g, from, c, x, w, y,
                ),
                Span::To6 => {
                    row::<NEG, SCALED, $r, { TO6.start }, { TO6.end }>(v3, sv, g, from, c, x, w, y)
                }
                Span::Mid => {
                    row::<NEG, SCALED, $r, { MID.start }, { MID.end }>(v3, sv, g, from, c, x, w, y)
                }
            }
        }};
    }
    let mut g = 0;
    while g + DIAGS <= groups {
        macro_rules! rows {
            ($($r:literal)*) => {
                $(row_at!(g + $r, $r);)*
            };
        }
        rows!(0 1 2 3 4 5 6);
        g += DIAGS;
    }
    macro_rules! rest {
        ($($r:literal)*) => {
            $(if g + $r < groups {
                row_at!(g + $r, $r);
            })*
        };
    }
    rest!(0 1 2 3 4 5);
}

/// `acc ∓= Σ_j c_j x_j` on every lane over the diagonals `js`, ascending, one multiply and one add
/// (or subtract) per term.
#[inline(always)]
fn terms<const NEG: bool>(
    acc: &mut [f64; LANES],
    c: &[[f64; LANES]; DIAGS],
    x: &[[f64; LANES]],
    js: std::ops::Range<usize>,
) {
    for j in js {
        for l in 0..LANES {
            if NEG {
                acc[l] -= c[j][l] * x[j][l];
            } else {
                acc[l] += c[j][l] * x[j][l];
            }
        }
    }
}

/// A [`BandedCholesky`] factor's substitution in a [`LaneLayout`]: per group the forward and
/// the backward sweep's three coefficients (farthest first) and `1 / L_ii` of every lane.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneFactor {
    fwd: Vec<[[f64; LANES]; 3]>,
    bwd: Vec<[[f64; LANES]; 3]>,
    inv: Vec<[f64; LANES]>,
}

impl LaneFactor {
    /// `factor`'s substitution in `layout`; `None` if its lanes hold other rows.
    pub fn new(factor: &BandedCholesky, layout: &LaneLayout) -> Option<Self> {
        let (rows, fwd, bwd, inv) = factor.lane_parts()?;
        (rows == &layout.rows[..]).then(|| Self {
            fwd: fwd.to_vec(),
            bwd: bwd.to_vec(),
            inv: inv.to_vec(),
        })
    }

    /// Overwrites `x` with `A⁻¹ x`: the forward then the backward sweep, one group at a time,
    /// each lane's three most recent unknowns in registers (the rows of
    /// [`BandedCholesky::solve_padded`]'s lane sweep, the same operations).
    #[inline(always)]
    pub fn solve(&self, x: &mut LaneVector) {
        let groups = self.inv.len();
        debug_assert_eq!(x.data.len(), groups + 2 * PAD, "a vector of another layout");
        let body = &mut x.data[PAD..PAD + groups];
        let (mut w0, mut w1, mut w2) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
        for ((xg, r), d) in body.iter_mut().zip(&self.fwd).zip(&self.inv) {
            let s = lane_row(xg, r, d, [&w0, &w1, &w2]);
            *xg = s;
            (w0, w1, w2) = (w1, w2, s);
        }
        let (mut w0, mut w1, mut w2) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
        for ((xg, r), d) in body.iter_mut().zip(&self.bwd).zip(&self.inv).rev() {
            let s = lane_row(xg, r, d, [&w0, &w1, &w2]);
            *xg = s;
            (w0, w1, w2) = (w1, w2, s);
        }
    }

    /// [`Self::solve`] of `x` and `other`'s of `y` in one pass, group by group, so the two
    /// sweeps' dependency chains overlap (each vector gets exactly the operations of its
    /// `solve`). Both factors are of one layout.
    #[inline(always)]
    pub fn solve_with(&self, x: &mut LaneVector, other: &LaneFactor, y: &mut LaneVector) {
        let groups = self.inv.len();
        debug_assert_eq!(other.inv.len(), groups, "factors of another layout");
        debug_assert_eq!(x.data.len(), groups + 2 * PAD, "a vector of another layout");
        debug_assert_eq!(y.data.len(), groups + 2 * PAD, "a vector of another layout");
        let xb = &mut x.data[PAD..PAD + groups];
        let yb = &mut y.data[PAD..PAD + groups];
        let zero = [0.0f64; LANES];
        let (mut a0, mut a1, mut a2) = (zero, zero, zero);
        let (mut b0, mut b1, mut b2) = (zero, zero, zero);
        for (((xg, yg), (rx, dx)), (ry, dy)) in xb
            .iter_mut()
            .zip(yb.iter_mut())
            .zip(self.fwd.iter().zip(&self.inv))
            .zip(other.fwd.iter().zip(&other.inv))
        {
            let s = lane_row(xg, rx, dx, [&a0, &a1, &a2]);
            let t = lane_row(yg, ry, dy, [&b0, &b1, &b2]);
            (*xg, *yg) = (s, t);
            (a0, a1, a2) = (a1, a2, s);
            (b0, b1, b2) = (b1, b2, t);
        }
        let (mut a0, mut a1, mut a2) = (zero, zero, zero);
        let (mut b0, mut b1, mut b2) = (zero, zero, zero);
        for (((xg, yg), (rx, dx)), (ry, dy)) in xb
            .iter_mut()
            .zip(yb.iter_mut())
            .zip(self.bwd.iter().zip(&self.inv))
            .zip(other.bwd.iter().zip(&other.inv))
            .rev()
        {
            let s = lane_row(xg, rx, dx, [&a0, &a1, &a2]);
            let t = lane_row(yg, ry, dy, [&b0, &b1, &b2]);
            (*xg, *yg) = (s, t);
            (a0, a1, a2) = (a1, a2, s);
            (b0, b1, b2) = (b1, b2, t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{CsrMatrix, PaddedVector, TripletBuilder};

    /// Five decoupled blocks of half-bandwidth 3 (sizes 7, 3, 11, 1, 6), their DOFs scattered
    /// over the natural order as a drill string's fields are (`dof(i) = 5 i mod 28`); `sym`
    /// makes the entries symmetric, `seed` varies them.
    fn blocks(sym: bool, seed: f64) -> CsrMatrix {
        blocks_of(&[(7, 3), (3, 3), (11, 3), (1, 3), (6, 3)], sym, seed)
    }

    /// Decoupled blocks of the given sizes and half-bandwidths (at most 3), scattered as in
    /// [`blocks`] (`dof(i) = 5 i mod n`, which needs `n` prime to 5). A half-bandwidth of 0
    /// stands for the paper's lateral blocks: rows that reach three rows on one side and two on
    /// the other, alternately.
    fn blocks_of(sizes: &[(usize, usize)], sym: bool, seed: f64) -> CsrMatrix {
        let n: usize = sizes.iter().map(|b| b.0).sum();
        assert_ne!(n % 5, 0);
        let dof = |i: usize| (5 * i) % n;
        let mut t = TripletBuilder::new(n);
        let mut start = 0;
        for &(m, hb) in sizes {
            for i in 0..m {
                let r = start + i;
                t.add(dof(r), dof(r), 8.0 + (seed * r as f64).sin());
                for k in 1..=3 {
                    // Alternating: even rows reach 3 ahead (and so odd rows 3 back), odd rows 2.
                    let reaches = if hb == 0 {
                        k <= 2 || i % 2 == 0
                    } else {
                        k <= hb
                    };
                    if i + k < m && reaches {
                        let v = 1.0 / (k as f64 + 0.5) + 0.1 * (seed * (r + 3 * k) as f64).cos();
                        let w = if sym { v } else { v - 0.05 * k as f64 };
                        t.add(dof(r), dof(r + k), v);
                        t.add(dof(r + k), dof(r), w);
                    }
                }
            }
            start += m;
        }
        t.build()
    }

    fn dense_product(m: &CsrMatrix, x: &[f64]) -> Vec<f64> {
        let n = m.n();
        let mut y = vec![0.0; n];
        for (i, j, v) in m.entries() {
            y[i] += v * x[j];
        }
        y
    }

    #[test]
    fn products_and_solves_in_lanes_are_the_banded_ones_bit_for_bit_and_the_dense_ones() {
        let (a, b1, b2) = (blocks(true, 0.7), blocks(false, 1.3), blocks(false, 2.9));
        let n = a.n();
        let ord = Ordering::reverse_cuthill_mckee(&[&a, &b1, &b2]);
        let bw = ord.bandwidth(&a).max(ord.bandwidth(&b1));
        assert_eq!(bw, 3);
        let chol = BandedCholesky::new(&a, &ord, bw).unwrap();
        let layout = LaneLayout::new(&ord, &chol).expect("the blocks fit the lanes");
        // The longest lane holds the 11-row block; every DOF has a slot of its own.
        assert_eq!(layout.groups, 11);
        let mut slots: Vec<usize> = (0..n).map(|d| layout.slot_of(d)).collect();
        slots.sort_unstable();
        slots.dedup();
        assert_eq!(slots.len(), n);
        let inv = ord.old_to_new();
        assert!((0..n).all(|d| layout.rows[layout.slot_of(d)] == inv[d]));
        let pair = LanePair::new(
            LaneBand::new(&BandedMatrix::new(&b1, &ord, bw), &layout).unwrap(),
            LaneBand::new(&BandedMatrix::new(&b2, &ord, bw), &layout).unwrap(),
        )
        .unwrap();
        let (m1, m2) = (
            BandedMatrix::new(&b1, &ord, bw),
            BandedMatrix::new(&b2, &ord, bw),
        );
        let nat = |k: f64| -> Vec<f64> { (0..n).map(|i| (k * i as f64 + 0.3).sin()).collect() };
        let (f, x1, x2) = (nat(0.37), nat(1.1), nat(2.3));
        let lanes = |v: &[f64]| {
            let mut l = layout.zeros();
            layout.gather(v, &mut l);
            l
        };
        let (fl, x1l, x2l) = (lanes(&f), lanes(&x1), lanes(&x2));
        let padded = |v: &[f64]| {
            let mut p = PaddedVector::zeros(n, bw);
            ord.gather(v, p.inner_mut());
            p
        };
        let (x1p, x2p) = (padded(&x1), padded(&x2));
        let (d1, d2) = (dense_product(&b1, &x1), dense_product(&b2, &x2));
        for (neg, scaled) in [(false, true), (true, false)] {
            let s = 0.25;
            let mut y = layout.zeros();
            let mut portable = layout.zeros();
            if neg {
                pair.onto::<true, false>(s, &fl, &x1l, &x2l, &mut y);
                pair.onto_portable::<true, false>(s, &fl, &x1l, &x2l, &mut portable);
            } else {
                pair.onto::<false, true>(s, &fl, &x1l, &x2l, &mut y);
                pair.onto_portable::<false, true>(s, &fl, &x1l, &x2l, &mut portable);
            }
            let mut got = vec![0.0; n];
            layout.scatter(&y, &mut got);
            let mut got_portable = vec![0.0; n];
            layout.scatter(&portable, &mut got_portable);
            // The banded products, as the step loop forms them.
            let mut r = PaddedVector::zeros(n, bw);
            ord.gather(&f, r.inner_mut());
            if scaled {
                r.inner_mut().iter_mut().for_each(|v| *v *= s);
            }
            let sign = if neg { -1.0 } else { 1.0 };
            m1.mul_add_padded(sign, x1p.padded(), r.inner_mut());
            m2.mul_add_padded(sign, x2p.padded(), r.inner_mut());
            let mut want = vec![0.0; n];
            ord.scatter(r.inner(), &mut want);
            for i in 0..n {
                assert_eq!(got[i].to_bits(), want[i].to_bits(), "row {i}, neg {neg}");
                assert_eq!(
                    got_portable[i].to_bits(),
                    want[i].to_bits(),
                    "portable, row {i}, neg {neg}"
                );
                let start = if scaled { s * f[i] } else { f[i] };
                let dense = start + sign * (d1[i] + d2[i]);
                assert!((got[i] - dense).abs() < 1e-12, "{} vs {dense}", got[i]);
            }
            // Padding slots stay zero.
            let vals = y.values();
            assert!((0..vals.len()).all(|k| layout.rows[k] < n || vals[k] == 0.0));
            assert!(
                y.data[..PAD]
                    .iter()
                    .chain(&y.data[PAD + 11..])
                    .all(|g| *g == [0.0; LANES])
            );
        }
        // The solve: the banded factor's bits, and A x = rhs.
        let factor = LaneFactor::new(&chol, &layout).unwrap();
        let rhs = dense_product(&a, &x1);
        let mut v = lanes(&rhs);
        factor.solve(&mut v);
        let mut got = vec![0.0; n];
        layout.scatter(&v, &mut got);
        let mut p = padded(&rhs);
        chol.solve_padded(&mut p);
        let mut want = vec![0.0; n];
        ord.scatter(p.inner(), &mut want);
        for i in 0..n {
            assert_eq!(got[i].to_bits(), want[i].to_bits(), "solve, row {i}");
            assert!((got[i] - x1[i]).abs() < 1e-12, "{} vs {}", got[i], x1[i]);
        }
        let vals = v.values();
        assert!((0..vals.len()).all(|k| layout.rows[k] < n || vals[k] == 0.0));
        // Two solves in one pass: each vector its own solve's bits.
        let other = BandedCholesky::new(&blocks(true, 1.9), &ord, bw).unwrap();
        let other = LaneFactor::new(&other, &layout).expect("a factor of the same structure");
        let rhs2 = dense_product(&a, &x1.iter().map(|x| 1.0 - x).collect::<Vec<_>>());
        let (mut v1, mut v2) = (lanes(&rhs), lanes(&rhs2));
        factor.solve_with(&mut v1, &other, &mut v2);
        let mut w2 = lanes(&rhs2);
        other.solve(&mut w2);
        let bits = |v: &LaneVector| v.values().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&v1), bits(&v));
        assert_eq!(bits(&v2), bits(&w2));
        assert_ne!(bits(&v1), bits(&v2));
    }

    #[test]
    fn pair_products_of_any_length_and_span_are_the_full_sums_bit_for_bit() {
        // The longest lane 1 to 16 groups long (shorter than the seven rows the window kernel
        // takes at a time, a multiple of them, and every remainder), its block of each kind:
        // half-bandwidth 3, alternating 3 and 2 (the paper's lateral rows), 2 and 1.
        for longest in 1..=16usize {
            for hb in [3, 0, 2, 1] {
                let mut sizes = vec![(longest, hb), (longest.div_ceil(2), 1), (1, 3), (1, 1)];
                if sizes.iter().map(|b| b.0).sum::<usize>() % 5 == 0 {
                    sizes.push((1, 1));
                }
                let (a, b1, b2) = (
                    blocks_of(&sizes, true, 0.7),
                    blocks_of(&sizes, false, 1.3),
                    blocks_of(&sizes, false, 2.9),
                );
                let n = a.n();
                let ord = Ordering::reverse_cuthill_mckee(&[&a, &b1, &b2]);
                let chol = BandedCholesky::new(&a, &ord, 3).unwrap();
                let layout = LaneLayout::new(&ord, &chol).expect("the blocks fit the lanes");
                assert_eq!(layout.groups, longest);
                let band = |m: &CsrMatrix| LaneBand::new(&BandedMatrix::new(m, &ord, 3), &layout);
                let (l1, l2) = (band(&b1).unwrap(), band(&b2).unwrap());
                let pair = LanePair::new(l1.clone(), l2.clone()).unwrap();
                if hb == 1 && longest > 2 {
                    assert!(pair.spans.contains(&Span::Mid), "tridiagonal rows");
                }
                if hb == 0 && longest > 6 {
                    assert!(pair.spans.contains(&Span::From1) && pair.spans.contains(&Span::To6));
                }
                let lanes = |k: f64| {
                    let v: Vec<f64> = (0..n).map(|i| (k * i as f64 + 0.3).sin()).collect();
                    let mut l = layout.zeros();
                    layout.gather(&v, &mut l);
                    l
                };
                let (f, x1, x2) = (lanes(0.37), lanes(1.1), lanes(2.3));
                let bits = |v: &LaneVector| -> Vec<u64> {
                    v.data.iter().flatten().map(|x| x.to_bits()).collect()
                };
                for (neg, s) in [(true, 0.0), (false, -0.3)] {
                    // The reference: every row through all seven diagonals, zeros included.
                    let mut want = layout.zeros();
                    for g in 0..longest {
                        let mut acc: [f64; LANES] = if neg {
                            f.data[PAD + g]
                        } else {
                            f.data[PAD + g].map(|v| s * v)
                        };
                        for (c, x) in [(&l1.c[g], &x1), (&l2.c[g], &x2)] {
                            for j in 0..DIAGS {
                                for l in 0..LANES {
                                    let p = c[j][l] * x.data[g + j][l];
                                    acc[l] = if neg { acc[l] - p } else { acc[l] + p };
                                }
                            }
                        }
                        want.data[PAD + g] = acc;
                    }
                    let (mut got, mut portable) = (layout.zeros(), layout.zeros());
                    if neg {
                        pair.onto::<true, false>(s, &f, &x1, &x2, &mut got);
                        pair.onto_portable::<true, false>(s, &f, &x1, &x2, &mut portable);
                    } else {
                        pair.onto::<false, true>(s, &f, &x1, &x2, &mut got);
                        pair.onto_portable::<false, true>(s, &f, &x1, &x2, &mut portable);
                    }
                    let what = format!("{longest} groups, half-bandwidth {hb}, neg {neg}");
                    assert_eq!(bits(&got), bits(&want), "{what}");
                    assert_eq!(bits(&portable), bits(&want), "portable, {what}");
                    assert!(
                        bits(&got).iter().any(|&b| b != 0),
                        "a product that is not zero"
                    );
                }
            }
        }
    }

    #[test]
    fn a_span_holds_the_diagonals_it_is_asked_for_and_no_wider_one_would_do() {
        for lo in 0..=DIAGS {
            for hi in lo..=DIAGS {
                let r = Span::holding(lo, hi).range();
                if lo < hi {
                    assert!(r.start <= lo && hi <= r.end, "{lo}..{hi} in {r:?}");
                }
                // No narrower span of the four would hold them.
                for other in [Span::All, Span::From1, Span::To6, Span::Mid] {
                    let o = other.range();
                    if lo < hi && o.start <= lo && hi <= o.end {
                        assert!(r.len() <= o.len(), "{lo}..{hi}: {r:?} but {o:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_matrix_coupling_two_lanes_or_another_factor_is_refused() {
        let a = blocks(true, 0.7);
        let n = a.n();
        let ord = Ordering::reverse_cuthill_mckee(&[&a]);
        let chol = BandedCholesky::new(&a, &ord, 3).unwrap();
        let layout = LaneLayout::new(&ord, &chol).unwrap();
        assert!(LaneBand::new(&BandedMatrix::new(&a, &ord, 3), &layout).is_some());
        // One entry between the last row of a block and the first of the next (in the internal
        // order, so it lies inside the band but across two lanes): not representable.
        let inv = ord.old_to_new();
        let (r, c) = (0..n - 1)
            .map(|r| (r, r + 1))
            .find(|&(r, c)| {
                let (sr, sc) = (layout.slot_of(ord.old(r)), layout.slot_of(ord.old(c)));
                sr % LANES != sc % LANES
            })
            .expect("two blocks meet somewhere");
        let mut t = TripletBuilder::new(n);
        for (i, j, v) in a.entries() {
            t.add(i, j, v);
        }
        t.add(ord.old(r), ord.old(c), 0.01);
        t.add(ord.old(c), ord.old(r), 0.01);
        let coupled = t.build();
        assert_eq!(inv[ord.old(r)], r);
        assert!(LaneBand::new(&BandedMatrix::new(&coupled, &ord, 3), &layout).is_none());
        // A factor whose lanes hold other rows: refused.
        let other = BandedCholesky::new(&coupled, &ord, 3).unwrap();
        assert!(LaneFactor::new(&other, &layout).is_none());
        // Half-bandwidth other than 3: no lanes, no layout.
        let wide = BandedCholesky::new(&a, &ord, 4).unwrap();
        assert!(LaneLayout::new(&ord, &wide).is_none());
    }
}
