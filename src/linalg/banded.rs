//! Banded storage for the time-step loop.
//!
//! The assembled matrices are sparse with small bandwidth once the DOFs are renumbered by reverse
//! Cuthill–McKee: in the paper's model the axial, torsional and the two bending fields do not
//! couple in `M`, `K`, `C`, so RCM puts each field in its own contiguous block and the half-bandwidth
//! falls to 3 (from 11 in the node-major order of docs/model.md §2). In that order the products and the
//! Cholesky solves are short dense loops without index indirection. The renumbering is internal: the
//! public vectors stay in the node-major order.

use super::CsrMatrix;
use pulp::Simd;

/// A symmetric renumbering: `new_to_old[k]` is the original index of position `k`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ordering {
    new_to_old: Vec<usize>,
}

impl Ordering {
    /// The identity ordering of size `n`.
    pub fn identity(n: usize) -> Self {
        Self {
            new_to_old: (0..n).collect(),
        }
    }

    /// Reverse Cuthill–McKee ordering of the union of the patterns of `matrices`.
    pub fn reverse_cuthill_mckee(matrices: &[&CsrMatrix]) -> Self {
        let n = matrices.first().map_or(0, |m| m.n());
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
        for m in matrices {
            for (i, j, v) in m.entries() {
                if i != j && v != 0.0 {
                    adj[i].push(j);
                }
            }
        }
        for a in adj.iter_mut() {
            a.sort_unstable();
            a.dedup();
        }
        let degree: Vec<usize> = adj.iter().map(Vec::len).collect();
        let mut visited = vec![false; n];
        let mut order = Vec::with_capacity(n);
        // Start each component at an unvisited node of minimum degree (lowest index on ties).
        while let Some(start) = (0..n)
            .filter(|&i| !visited[i])
            .min_by_key(|&i| (degree[i], i))
        {
            visited[start] = true;
            let mut head = order.len();
            order.push(start);
            while head < order.len() {
                let node = order[head];
                head += 1;
                let mut next: Vec<usize> =
                    adj[node].iter().copied().filter(|&j| !visited[j]).collect();
                next.sort_by_key(|&j| (degree[j], j));
                for j in next {
                    visited[j] = true;
                    order.push(j);
                }
            }
        }
        order.reverse();
        Self { new_to_old: order }
    }

    /// Size.
    pub fn len(&self) -> usize {
        self.new_to_old.len()
    }

    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.new_to_old.is_empty()
    }

    /// Original index of position `k`.
    #[inline]
    pub fn old(&self, k: usize) -> usize {
        self.new_to_old[k]
    }

    /// Inverse map: position of original index `i`.
    pub fn old_to_new(&self) -> Vec<usize> {
        let mut inv = vec![0; self.len()];
        for (k, &i) in self.new_to_old.iter().enumerate() {
            inv[i] = k;
        }
        inv
    }

    /// `out[k] = x[old(k)]`.
    #[inline(always)]
    pub fn gather(&self, x: &[f64], out: &mut [f64]) {
        for (o, &i) in out.iter_mut().zip(&self.new_to_old) {
            *o = x[i];
        }
    }

    /// `out[old(k)] = x[k]`.
    #[inline(always)]
    pub fn scatter(&self, x: &[f64], out: &mut [f64]) {
        for (&v, &i) in x.iter().zip(&self.new_to_old) {
            out[i] = v;
        }
    }

    /// Half-bandwidth of `m` in this ordering.
    pub fn bandwidth(&self, m: &CsrMatrix) -> usize {
        let inv = self.old_to_new();
        m.entries()
            .filter(|e| e.2 != 0.0)
            .map(|(i, j, _)| inv[i].abs_diff(inv[j]))
            .max()
            .unwrap_or(0)
    }
}

/// A square matrix in diagonal-major band storage: `2b + 1` diagonals of length `n`, so a
/// product is `2b + 1` contiguous, vectorizable multiply-adds over the whole vector.
#[derive(Debug, Clone, PartialEq)]
pub struct BandedMatrix {
    n: usize,
    b: usize,
    /// Diagonal `k` (0 ..= 2b) holds `A[i, i + k − b]` at `diags[k * n + i]`; out-of-range
    /// entries are zero.
    diags: Vec<f64>,
    /// The same entries row by row: `A[i, i + k − b]` at `by_row[i * (2b + 1) + k]`.
    by_row: Vec<f64>,
    /// Runs of rows whose nonzero entries lie within a narrower band (see [`BandSegment`]).
    segments: Vec<BandSegment>,
    /// For diagonal `k`, the rows `lo..hi` between its first and last nonzero entry.
    diag_rows: Vec<(usize, usize)>,
}

/// Rows `start..end` of a band matrix whose nonzero entries all lie within `b` of the diagonal
/// (`b` at most the matrix's half-bandwidth): in the paper's model the axial and torsional blocks
/// are tridiagonal inside a band of 3 set by the bending blocks, so their products and
/// substitutions skip the entries that are zero by structure. Skipping an exact zero changes no
/// finite result: `s + 0·x = s` for `s ≠ 0`, and a sum that starts from `+0` stays `+0`.
#[derive(Debug, Clone, PartialEq)]
struct BandSegment {
    start: usize,
    end: usize,
    b: usize,
    /// The rows' `2b + 1` (products) or `b` (substitutions) coefficients, row by row.
    coeffs: Vec<f64>,
}

/// Groups rows `0..n` into runs of equal reach, `reach(i)` the number of coefficients row `i`
/// needs counted from the diagonal outwards. A run shorter than [`MIN_SEGMENT`] rows joins the
/// neighbour of wider reach (the previous one on a tie), which takes the wider of the two, so a
/// long run of narrow reach is not widened by a single row at a block's edge.
fn segments_of(n: usize, reach: impl Fn(usize) -> usize) -> Vec<(usize, usize, usize)> {
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    let push =
        |runs: &mut Vec<(usize, usize, usize)>, run: (usize, usize, usize)| match runs.last_mut() {
            Some(last) if last.2 == run.2 => last.1 = run.1,
            _ => runs.push(run),
        };
    for i in 0..n {
        push(&mut runs, (i, i + 1, reach(i)));
    }
    while runs.len() > 1 {
        let Some(k) = runs.iter().position(|r| r.1 - r.0 < MIN_SEGMENT) else {
            break;
        };
        let into = match (k.checked_sub(1), runs.get(k + 1)) {
            (Some(l), Some(right)) if right.2 > runs[l].2 => k + 1,
            (Some(l), _) => l,
            (None, _) => k + 1,
        };
        let short = runs.remove(k);
        let t = if into > k { into - 1 } else { into };
        let target = &mut runs[t];
        *target = (
            target.0.min(short.0),
            target.1.max(short.1),
            target.2.max(short.2),
        );
        // Neighbours of equal reach become one run.
        let merged = std::mem::take(&mut runs);
        for run in merged {
            push(&mut runs, run);
        }
    }
    runs
}

/// Shortest run of rows given its own band (a shorter one costs more in loop overhead than it
/// saves).
const MIN_SEGMENT: usize = 4;

impl BandedMatrix {
    /// `m` renumbered by `ord`, stored with half-bandwidth `b` (at least the matrix's own).
    pub fn new(m: &CsrMatrix, ord: &Ordering, b: usize) -> Self {
        let n = m.n();
        let inv = ord.old_to_new();
        let mut diags = vec![0.0; (2 * b + 1) * n];
        for (i, j, v) in m.entries() {
            let (r, c) = (inv[i], inv[j]);
            assert!(r.abs_diff(c) <= b, "entry outside the band");
            diags[(c + b - r) * n + r] += v;
        }
        let nd = 2 * b + 1;
        let mut by_row = vec![0.0; n * nd];
        for k in 0..nd {
            for i in 0..n {
                by_row[i * nd + k] = diags[k * n + i];
            }
        }
        let segments: Vec<BandSegment> = segments_of(n, |i| {
            let row = &by_row[i * nd..(i + 1) * nd];
            (0..nd)
                .filter(|&k| row[k] != 0.0)
                .map(|k| k.abs_diff(b))
                .max()
                .unwrap_or(0)
        })
        .into_iter()
        .map(|(start, end, sb)| BandSegment {
            start,
            end,
            b: sb,
            coeffs: (start..end)
                .flat_map(|i| by_row[i * nd + b - sb..i * nd + b + sb + 1].iter().copied())
                .collect(),
        })
        .collect();
        let diag_rows = diags
            .chunks_exact(n.max(1))
            .take(nd)
            .map(|d| {
                let lo = d.iter().position(|&v| v != 0.0).unwrap_or(0);
                let hi = d.iter().rposition(|&v| v != 0.0).map_or(lo, |h| h + 1);
                (lo, hi)
            })
            .collect();
        Self {
            n,
            b,
            diags,
            by_row,
            segments,
            diag_rows,
        }
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth.
    pub fn bandwidth(&self) -> usize {
        self.b
    }

    /// Entry `(r, c)` in the internal order (zero outside the band).
    pub(crate) fn entry(&self, r: usize, c: usize) -> f64 {
        if r.abs_diff(c) > self.b {
            return 0.0;
        }
        self.diags[(c + self.b - r) * self.n + r]
    }

    /// Number of nonzero entries.
    pub(crate) fn nonzeros(&self) -> usize {
        self.diags.iter().filter(|&&v| v != 0.0).count()
    }

    /// `y += a · A x`, with `x` given padded by `b` zeros at each end (see [`PaddedVector`]).
    #[inline(always)]
    pub fn mul_add_padded(&self, a: f64, x_padded: &[f64], y: &mut [f64]) {
        let n = self.n;
        debug_assert_eq!(x_padded.len(), n + 2 * self.b);
        debug_assert_eq!(y.len(), n);
        // Diagonal by diagonal, each over the rows between its first and last nonzero entry:
        // over one vector the long loops vectorize, and the segments of `mul_add_lanes` would
        // only add loop overhead. The exact scales ±1 add or subtract `d x` without the
        // multiplication by `a` (the same bits).
        for (k, d) in self.diags.chunks_exact(n).enumerate() {
            let (lo, hi) = self.diag_rows[k];
            // Row i uses x[i + k − b], i.e. padded index i + k.
            let (d, xs, ys) = (&d[lo..hi], &x_padded[k + lo..k + hi], &mut y[lo..hi]);
            if a == 1.0 {
                for ((yi, &di), &xi) in ys.iter_mut().zip(d).zip(xs) {
                    *yi += di * xi;
                }
            } else if a == -1.0 {
                for ((yi, &di), &xi) in ys.iter_mut().zip(d).zip(xs) {
                    *yi -= di * xi;
                }
            } else {
                for ((yi, &di), &xi) in ys.iter_mut().zip(d).zip(xs) {
                    *yi += a * di * xi;
                }
            }
        }
    }
}

impl BandedMatrix {
    /// `y += a · A x` for `W` independent vectors side by side (structure of arrays: row `i` of
    /// vector `l` at `x[i][l]`), `x` padded by `b` zero rows at each end, in the vector registers
    /// of `simd` (`W` a multiple of its width). Each vector gets exactly the operations of
    /// [`Self::mul_add_padded`] (row `i` adds its diagonals' terms `(a A_ik) x_k` in the same
    /// order, without fused multiply-adds), so the results are bit-identical to `W` separate
    /// products.
    #[inline(always)]
    pub fn mul_add_lanes<S: Simd, const W: usize>(
        &self,
        simd: S,
        a: f64,
        x_padded: &[[f64; W]],
        y: &mut [[f64; W]],
    ) {
        debug_assert_eq!(x_padded.len(), self.n + 2 * self.b);
        debug_assert_eq!(y.len(), self.n);
        let b = self.b;
        match b {
            0..=4 => {
                for seg in &self.segments {
                    // Row i's window starts at padded index i + b − seg.b.
                    let xs = &x_padded[seg.start + b - seg.b..seg.end + b + seg.b];
                    let ys = &mut y[seg.start..seg.end];
                    match seg.b {
                        0 => mul_add_lanes_of::<S, W, 1>(simd, a, &seg.coeffs, xs, ys),
                        1 => mul_add_lanes_of::<S, W, 3>(simd, a, &seg.coeffs, xs, ys),
                        2 => mul_add_lanes_of::<S, W, 5>(simd, a, &seg.coeffs, xs, ys),
                        3 => mul_add_lanes_of::<S, W, 7>(simd, a, &seg.coeffs, xs, ys),
                        _ => mul_add_lanes_of::<S, W, 9>(simd, a, &seg.coeffs, xs, ys),
                    }
                }
            }
            _ => {
                let nd = 2 * self.b + 1;
                for ((yi, row), xs) in y
                    .iter_mut()
                    .zip(self.by_row.chunks_exact(nd))
                    .zip(x_padded.windows(nd))
                {
                    let mut acc = *yi;
                    for (&d, xk) in row.iter().zip(xs) {
                        let c = a * d;
                        for l in 0..W {
                            acc[l] += c * xk[l];
                        }
                    }
                    *yi = acc;
                }
            }
        }
    }
}

/// Where the rows of [`BandedMatrix::mul_add_pair_lanes`] start.
#[derive(Debug, Clone, Copy)]
pub enum PairStart<'a, const W: usize> {
    /// From `y` as it is: `y += …`.
    Y,
    /// From `f`, one row per row of `y`: `y = f + …` (copied, no arithmetic).
    Copy(&'a [[f64; W]]),
    /// From `s · f`: `y = s f + …`, each start the one product `s · f_i`.
    Scaled(f64, &'a [[f64; W]]),
}

impl<const W: usize> PairStart<'_, W> {
    /// Writes the start rows into `y` (nothing for [`PairStart::Y`]).
    fn write(self, y: &mut [[f64; W]]) {
        match self {
            PairStart::Y => {}
            PairStart::Copy(f) => y.copy_from_slice(f),
            PairStart::Scaled(s, f) => {
                for (r, fi) in y.iter_mut().zip(f) {
                    *r = fi.map(|v| s * v);
                }
            }
        }
    }
}

impl BandedMatrix {
    /// `y += a · A x₁` then `y += a · B x₂` ([`Self::mul_add_lanes`] twice, `B = other`) in one
    /// pass over the rows, each row starting from `start` (`y` itself, or `f` or `s f` as
    /// [`PairStart::write`] would put it there), bit-identical to writing the start and the two
    /// calls: each row adds the same terms in the same order. With `a = ±1` the scale is exact,
    /// so `(a A_ik) x_k` is added or subtracted as `A_ik x_k` without the multiplication. Falls
    /// back to the start written first and the two calls when the band structures differ or `a`
    /// is another number.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn mul_add_pair_lanes<S: Simd, const W: usize>(
        &self,
        simd: S,
        a: f64,
        start: PairStart<'_, W>,
        x1: &[[f64; W]],
        other: &BandedMatrix,
        x2: &[[f64; W]],
        y: &mut [[f64; W]],
    ) {
        let b = self.b;
        let same = b == other.b
            && b <= 4
            && self.segments.len() == other.segments.len()
            && self
                .segments
                .iter()
                .zip(&other.segments)
                .all(|(p, q)| (p.start, p.end, p.b) == (q.start, q.end, q.b));
        if !same || !(a == 1.0 || a == -1.0) {
            start.write(y);
            self.mul_add_lanes(simd, a, x1, y);
            other.mul_add_lanes(simd, a, x2, y);
            return;
        }
        for (s1, s2) in self.segments.iter().zip(&other.segments) {
            let window = s1.start + b - s1.b..s1.end + b + s1.b;
            let (w1, w2) = (&x1[window.clone()], &x2[window]);
            let ys = &mut y[s1.start..s1.end];
            let (c1, c2) = (&s1.coeffs[..], &s2.coeffs[..]);
            let (scale, from) = match start {
                PairStart::Y => (1.0, &[][..]),
                PairStart::Copy(f) => (1.0, &f[s1.start..s1.end]),
                PairStart::Scaled(sc, f) => (sc, &f[s1.start..s1.end]),
            };
            macro_rules! call {
                ($nd:literal, $neg:literal, $start:literal) => {
                    mul_add_pair_lanes_of::<S, W, $nd, $neg, $start>(
                        simd, scale, from, c1, w1, c2, w2, ys,
                    )
                };
            }
            macro_rules! pair {
                ($nd:literal) => {
                    match (a < 0.0, start) {
                        (true, PairStart::Y) => call!($nd, true, 0),
                        (true, PairStart::Copy(_)) => call!($nd, true, 1),
                        (true, PairStart::Scaled(..)) => call!($nd, true, 2),
                        (false, PairStart::Y) => call!($nd, false, 0),
                        (false, PairStart::Copy(_)) => call!($nd, false, 1),
                        (false, PairStart::Scaled(..)) => call!($nd, false, 2),
                    }
                };
            }
            match s1.b {
                0 => pair!(1),
                1 => pair!(3),
                2 => pair!(5),
                3 => pair!(7),
                _ => pair!(9),
            }
        }
    }
}

/// Two products into `y` over the lanes, row by row: the `ND` terms `c1_k x1[i + k]` then the
/// `ND` terms `c2_k x2[i + k]`, each added (or, with `NEG`, subtracted) in order, onto `y[i]`
/// (`START` 0), `from[i]` (1) or `scale · from[i]` (2).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn mul_add_pair_lanes_of<
    S: Simd,
    const W: usize,
    const ND: usize,
    const NEG: bool,
    const START: u8,
>(
    simd: S,
    scale: f64,
    from: &[[f64; W]],
    c1: &[f64],
    x1: &[[f64; W]],
    c2: &[f64],
    x2: &[[f64; W]],
    y: &mut [[f64; W]],
) {
    let nv = W / S::F64_LANES;
    assert_eq!(nv * S::F64_LANES, W, "the lanes fill whole vectors");
    assert!(START == 0 || from.len() == y.len(), "a start row per row");
    let s = simd.splat_f64s(scale);
    for (i, ((((yi, r1), r2), w1), w2)) in y
        .iter_mut()
        .zip(c1.as_chunks::<ND>().0)
        .zip(c2.as_chunks::<ND>().0)
        .zip(x1.windows(ND))
        .zip(x2.windows(ND))
        .enumerate()
    {
        let mut acc = [simd.splat_f64s(0.0); W];
        let (yv, _) = S::as_mut_simd_f64s(&mut yi[..]);
        match START {
            0 => acc[..nv].copy_from_slice(&yv[..nv]),
            _ => {
                let (fv, _) = S::as_simd_f64s(&from[i][..]);
                for j in 0..nv {
                    acc[j] = if START == 1 {
                        fv[j]
                    } else {
                        simd.mul_f64s(s, fv[j])
                    };
                }
            }
        }
        for (row, xs) in [(r1, w1), (r2, w2)] {
            for k in 0..ND {
                let c = simd.splat_f64s(row[k]);
                let (xv, _) = S::as_simd_f64s(&xs[k][..]);
                for j in 0..nv {
                    let p = simd.mul_f64s(c, xv[j]);
                    acc[j] = if NEG {
                        simd.sub_f64s(acc[j], p)
                    } else {
                        simd.add_f64s(acc[j], p)
                    };
                }
            }
        }
        yv[..nv].copy_from_slice(&acc[..nv]);
    }
}

/// `y += a · A x` over the lanes for rows whose `ND` coefficients (`coeffs`, row by row) apply to
/// the windows `x[i..i + ND]`.
#[inline(always)]
fn mul_add_lanes_of<S: Simd, const W: usize, const ND: usize>(
    simd: S,
    a: f64,
    coeffs: &[f64],
    x: &[[f64; W]],
    y: &mut [[f64; W]],
) {
    let nv = W / S::F64_LANES;
    assert_eq!(nv * S::F64_LANES, W, "the lanes fill whole vectors");
    for ((yi, row), xs) in y
        .iter_mut()
        .zip(coeffs.as_chunks::<ND>().0)
        .zip(x.windows(ND))
    {
        let mut acc = [simd.splat_f64s(0.0); W];
        let (yv, _) = S::as_mut_simd_f64s(&mut yi[..]);
        acc[..nv].copy_from_slice(&yv[..nv]);
        for k in 0..ND {
            let c = simd.splat_f64s(a * row[k]);
            let (xv, _) = S::as_simd_f64s(&xs[k][..]);
            for j in 0..nv {
                acc[j] = simd.add_f64s(acc[j], simd.mul_f64s(c, xv[j]));
            }
        }
        yv[..nv].copy_from_slice(&acc[..nv]);
    }
}

/// A row of `W` lanes in the registers of `simd` (the first `W / width` entries).
#[inline(always)]
fn load_lanes<S: Simd, const W: usize>(simd: S, row: &[f64; W]) -> [S::f64s; W] {
    let nv = W / S::F64_LANES;
    let mut r = [simd.splat_f64s(0.0); W];
    r[..nv].copy_from_slice(&S::as_simd_f64s(&row[..]).0[..nv]);
    r
}

/// One substitution row over the lanes: `x_i ← x_i / L_ii − Σ_p c_p w_p`, `p` farthest first
/// (the order of the single-vector sums); returns the new row.
#[inline(always)]
fn substitute_row<S: Simd, const W: usize, const B: usize>(
    simd: S,
    xi: &mut [f64; W],
    row: &[f64; B],
    d: f64,
    w: &[[S::f64s; W]; B],
) -> [S::f64s; W] {
    let nv = W / S::F64_LANES;
    let mut s = load_lanes(simd, xi);
    let dv = simd.splat_f64s(d);
    for j in 0..nv {
        s[j] = simd.mul_f64s(s[j], dv);
    }
    for p in 0..B {
        let c = simd.splat_f64s(row[p]);
        for j in 0..nv {
            s[j] = simd.sub_f64s(s[j], simd.mul_f64s(c, w[p][j]));
        }
    }
    S::as_mut_simd_f64s(&mut xi[..]).0[..nv].copy_from_slice(&s[..nv]);
    s
}

/// A vector with `b` zeros of padding at each end, for band products and solves without bounds
/// branches.
#[derive(Debug, Clone, PartialEq)]
pub struct PaddedVector {
    b: usize,
    data: Vec<f64>,
}

impl PaddedVector {
    /// Zero vector of length `n` with padding `b`.
    pub fn zeros(n: usize, b: usize) -> Self {
        Self {
            b,
            data: vec![0.0; n + 2 * b],
        }
    }

    /// The padded storage.
    #[inline(always)]
    pub fn padded(&self) -> &[f64] {
        &self.data
    }

    /// The padded storage, mutable; the caller must keep the padding zero.
    #[inline(always)]
    pub fn padded_mut(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// The vector itself.
    #[inline(always)]
    pub fn inner(&self) -> &[f64] {
        let n = self.data.len() - 2 * self.b;
        &self.data[self.b..self.b + n]
    }

    /// The vector itself, mutable (the padding stays zero).
    #[inline(always)]
    pub fn inner_mut(&mut self) -> &mut [f64] {
        let n = self.data.len() - 2 * self.b;
        &mut self.data[self.b..self.b + n]
    }
}

/// Why a banded factorization failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("matrix is not positive definite (pivot {pivot} is {value:e})")]
pub struct NotPositiveDefinite {
    /// Position of the failing pivot.
    pub pivot: usize,
    /// Its value.
    pub value: f64,
}

/// Banded Cholesky factor `A = L Lᵀ` (`L` lower banded with the same half-bandwidth: no fill
/// outside the band), stored for substitution with one multiply-add on the critical path per row.
#[derive(Debug, Clone, PartialEq)]
pub struct BandedCholesky {
    n: usize,
    b: usize,
    /// Forward rows: `fwd[i*b + p] = L[i, i−b+p] / L[i,i]` (p = 0..b; zero before row 0).
    fwd: Vec<f64>,
    /// Backward rows: `bwd[i*b + p] = L[i+b−p, i] / L[i,i]` (p = 0..b, farthest first; zero
    /// past row n−1).
    bwd: Vec<f64>,
    /// `1 / L[i,i]`.
    inv_diag: Vec<f64>,
    /// Substitution lanes for half-bandwidth 3 (see [`Lanes`]).
    lanes: Option<Lanes>,
    /// Runs of rows of the forward and the backward sweep that reach fewer than `b` unknowns
    /// (coefficients of `fwd`, `bwd` compacted to the segment's `b` per row).
    fwd_segments: Vec<BandSegment>,
    bwd_segments: Vec<BandSegment>,
}

/// Independent diagonal blocks of a factor (the decoupled fields of the model after RCM) grouped
/// into `LANES` lanes that are swept side by side, so the substitution's dependency chains overlap
/// instead of running one after the other. `rows[k * LANES + l]` is the `k`-th row of lane `l`;
/// shorter lanes are padded with the dummy row `n`, whose coefficients are zero.
#[derive(Debug, Clone, PartialEq)]
struct Lanes {
    len: usize,
    rows: Vec<usize>,
    /// The rows' coefficients lane by lane, `[k][p][l]` for row `rows[k * LANES + l]`: the
    /// forward and backward sweep's three (farthest first) and `1 / L_ii`, so each step of
    /// the sweep is a few whole-vector operations.
    fwd: Vec<[[f64; LANES]; 3]>,
    bwd: Vec<[[f64; LANES]; 3]>,
    inv: Vec<[f64; LANES]>,
}

pub(crate) const LANES: usize = 4;

/// The forward and the backward substitution sweep of half-bandwidth 3 over the lanes: row `i`
/// becomes `x_i / L_ii − Σ_p c[i,p] w_p` with `w` the lane's three previous unknowns (farthest
/// first), carried in registers. The forward sweep gathers its rows from `body` and leaves them
/// in `stage[k]` (the lanes' rows side by side), where the backward sweep reads them before it
/// scatters its own back to `body`: one gather and one scatter per row, not two of each. Each
/// lane reads only its own rows (padding rows included), so a NaN in one lane no longer reaches
/// the others through the shared dummy row `n`; finite values are unchanged to the bit.
#[inline(always)]
fn sweep_lanes_staged(body: &mut [f64], lanes: &Lanes, stage: &mut [[f64; LANES]]) {
    let stage = &mut stage[..lanes.len];
    let (mut w0, mut w1, mut w2) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
    for (k, out) in stage.iter_mut().enumerate() {
        let rows: &[usize; LANES] = lanes.rows[k * LANES..(k + 1) * LANES]
            .try_into()
            .expect("LANES rows");
        let x: [f64; LANES] = std::array::from_fn(|l| body[rows[l]]);
        let s = lane_row(&x, &lanes.fwd[k], &lanes.inv[k], [&w0, &w1, &w2]);
        *out = s;
        (w0, w1, w2) = (w1, w2, s);
    }
    let (mut w0, mut w1, mut w2) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
    for (k, x) in stage.iter().enumerate().rev() {
        let rows: &[usize; LANES] = lanes.rows[k * LANES..(k + 1) * LANES]
            .try_into()
            .expect("LANES rows");
        let s = lane_row(x, &lanes.bwd[k], &lanes.inv[k], [&w0, &w1, &w2]);
        for l in 0..LANES {
            body[rows[l]] = s[l];
        }
        (w0, w1, w2) = (w1, w2, s);
    }
}

/// One row of a lane sweep: `x_l d_l − r₀ w₀ − r₁ w₁ − r₂ w₂` on every lane, farthest neighbour
/// first.
#[inline(always)]
pub(crate) fn lane_row(
    x: &[f64; LANES],
    r: &[[f64; LANES]; 3],
    d: &[f64; LANES],
    [w0, w1, w2]: [&[f64; LANES]; 3],
) -> [f64; LANES] {
    std::array::from_fn(|l| x[l] * d[l] - r[0][l] * w0[l] - r[1][l] * w1[l] - r[2][l] * w2[l])
}

/// Workspace of [`BandedCholesky::solve_padded_with`] (made by [`BandedCholesky::solve_work`]),
/// so a step loop's solves allocate nothing.
#[derive(Debug, Clone, Default)]
pub struct SolveWork {
    stage: Vec<[f64; LANES]>,
}

impl Lanes {
    /// Splits rows `0..n` at every boundary no coefficient of `fwd` (half-bandwidth `b`) crosses,
    /// and deals the blocks to `LANES` lanes, longest first, each to the shortest lane.
    fn new(n: usize, b: usize, fwd: &[f64]) -> Self {
        let mut starts = vec![0];
        for i in 1..n {
            // Row r's coefficient p refers to column r − b + p, which lies before i when p < i + b − r.
            let crosses =
                (i..(i + b).min(n)).any(|r| (0..b).any(|p| r + p < i + b && fwd[r * b + p] != 0.0));
            if !crosses {
                starts.push(i);
            }
        }
        let mut blocks: Vec<(usize, usize)> = starts
            .iter()
            .enumerate()
            .map(|(k, &s)| (s, starts.get(k + 1).copied().unwrap_or(n)))
            .collect();
        blocks.sort_by_key(|&(s, e)| (std::cmp::Reverse(e - s), s));
        let mut lanes: Vec<Vec<(usize, usize)>> = vec![Vec::new(); LANES];
        for blk in blocks {
            let shortest = (0..LANES)
                .min_by_key(|&l| lanes[l].iter().map(|(s, e)| e - s).sum::<usize>())
                .expect("LANES > 0");
            lanes[shortest].push(blk);
        }
        let lane_rows: Vec<Vec<usize>> = lanes
            .iter_mut()
            .map(|l| {
                l.sort();
                l.iter().flat_map(|&(s, e)| s..e).collect()
            })
            .collect();
        let len = lane_rows.iter().map(Vec::len).max().unwrap_or(0);
        let mut rows = vec![n; len * LANES];
        for (l, lr) in lane_rows.iter().enumerate() {
            for (k, &r) in lr.iter().enumerate() {
                rows[k * LANES + l] = r;
            }
        }
        Self {
            len,
            rows,
            fwd: Vec::new(),
            bwd: Vec::new(),
            inv: Vec::new(),
        }
    }

    /// Lays out the coefficients lane by lane (`fwd`, `bwd`, `inv` with the dummy row `n`).
    fn pack(&mut self, fwd: &[f64], bwd: &[f64], inv: &[f64]) {
        let rows = |k: usize| &self.rows[k * LANES..(k + 1) * LANES];
        let pack3 = |c: &[f64], k: usize| {
            let r = rows(k);
            std::array::from_fn(|p| std::array::from_fn(|l| c[3 * r[l] + p]))
        };
        let (f, b, v) = (
            (0..self.len).map(|k| pack3(fwd, k)).collect(),
            (0..self.len).map(|k| pack3(bwd, k)).collect(),
            (0..self.len)
                .map(|k| std::array::from_fn(|l| inv[rows(k)[l]]))
                .collect(),
        );
        (self.fwd, self.bwd, self.inv) = (f, b, v);
    }
}

impl BandedCholesky {
    /// Factors `m` (symmetric positive definite) renumbered by `ord` with half-bandwidth `b`.
    pub fn new(m: &CsrMatrix, ord: &Ordering, b: usize) -> Result<Self, NotPositiveDefinite> {
        let n = m.n();
        let inv = ord.old_to_new();
        let w = b + 1;
        // Lower band, row-wise: A[r, c] (c ≤ r) at l[r * w + (c + b − r)].
        let mut l = vec![0.0; n * w];
        for (i, j, v) in m.entries() {
            let (r, c) = (inv[i], inv[j]);
            if c <= r {
                assert!(r - c <= b, "entry outside the band");
                l[r * w + (c + b - r)] += v;
            }
        }
        for j in 0..n {
            let mut d = l[j * w + b];
            for k in j.saturating_sub(b)..j {
                let ljk = l[j * w + (k + b - j)];
                d -= ljk * ljk;
            }
            if !(d > 0.0) || !d.is_finite() {
                return Err(NotPositiveDefinite { pivot: j, value: d });
            }
            let ljj = d.sqrt();
            l[j * w + b] = ljj;
            for i in (j + 1)..(j + b + 1).min(n) {
                let mut s = l[i * w + (j + b - i)];
                for k in i.saturating_sub(b)..j {
                    s -= l[i * w + (k + b - i)] * l[j * w + (k + b - j)];
                }
                l[i * w + (j + b - i)] = s / ljj;
            }
        }
        let lij = |i: usize, k: usize| l[i * w + (k + b - i)];
        let inv_diag: Vec<f64> = (0..n).map(|i| 1.0 / lij(i, i)).collect();
        let mut fwd = vec![0.0; n * b];
        let mut bwd = vec![0.0; n * b];
        for i in 0..n {
            for p in 0..b {
                // Forward: column k = i − b + p.
                if i + p >= b {
                    let k = i + p - b;
                    fwd[i * b + p] = lij(i, k) * inv_diag[i];
                }
                // Backward: row r = i + b − p.
                let r = i + b - p;
                if r < n {
                    bwd[i * b + p] = lij(r, i) * inv_diag[i];
                }
            }
        }
        let lanes = (b == 3).then(|| Lanes::new(n, b, &fwd));
        let sweep_segments = |c: &[f64]| -> Vec<BandSegment> {
            segments_of(n, |i| {
                (0..b).find(|&p| c[i * b + p] != 0.0).map_or(0, |p| b - p)
            })
            .into_iter()
            .map(|(start, end, sb)| BandSegment {
                start,
                end,
                b: sb,
                coeffs: (start..end)
                    .flat_map(|i| c[i * b + b - sb..(i + 1) * b].iter().copied())
                    .collect(),
            })
            .collect()
        };
        let (fwd_segments, bwd_segments) = (sweep_segments(&fwd), sweep_segments(&bwd));
        // A dummy row `n` with zero coefficients, the padding target of the lanes.
        let (mut fwd, mut bwd, mut inv_diag) = (fwd, bwd, inv_diag);
        fwd.extend(std::iter::repeat_n(0.0, b));
        bwd.extend(std::iter::repeat_n(0.0, b));
        inv_diag.push(0.0);
        let mut lanes = lanes;
        if let Some(l) = lanes.as_mut() {
            l.pack(&fwd, &bwd, &inv_diag);
        }
        Ok(Self {
            n,
            b,
            fwd,
            bwd,
            inv_diag,
            lanes,
            fwd_segments,
            bwd_segments,
        })
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Half-bandwidth.
    pub fn bandwidth(&self) -> usize {
        self.b
    }

    /// The substitution lanes (half-bandwidth 3 only): the row at each lane position
    /// (`rows[k * LANES + l]`, `n` for padding) and the packed forward, backward and `1 / L_ii`
    /// coefficients of [`Lanes`].
    #[allow(clippy::type_complexity)]
    pub(crate) fn lane_parts(
        &self,
    ) -> Option<(
        &[usize],
        &[[[f64; LANES]; 3]],
        &[[[f64; LANES]; 3]],
        &[[f64; LANES]],
    )> {
        self.lanes
            .as_ref()
            .map(|l| (&l.rows[..], &l.fwd[..], &l.bwd[..], &l.inv[..]))
    }

    /// Overwrites the vector with `A⁻¹ x`; `x` is padded by exactly `b` zeros at each end.
    /// Allocates its workspace; a step loop uses [`Self::solve_padded_with`].
    pub fn solve_padded(&self, x: &mut PaddedVector) {
        self.solve_padded_with(x, &mut self.solve_work());
    }

    /// The workspace of [`Self::solve_padded_with`] for this factor.
    pub fn solve_work(&self) -> SolveWork {
        SolveWork {
            stage: vec![[0.0; LANES]; self.lanes.as_ref().map_or(0, |l| l.len)],
        }
    }

    /// [`Self::solve_padded`] with the workspace `work` (from [`Self::solve_work`]).
    #[inline(always)]
    pub fn solve_padded_with(&self, x: &mut PaddedVector, work: &mut SolveWork) {
        debug_assert_eq!(x.b, self.b);
        let data = x.padded_mut();
        match self.b {
            0 => {
                for (v, d) in data.iter_mut().zip(&self.inv_diag) {
                    *v *= d * d;
                }
            }
            3 => self.solve_b3(data, work),
            _ => self.solve_dynamic(data),
        }
    }

    /// Substitution for half-bandwidth 3 (the paper's model after renumbering). The decoupled
    /// blocks are swept side by side in [`LANES`] lanes so their dependency chains overlap; each
    /// lane carries its three most recent unknowns in registers, not memory (re-loading a
    /// just-stored value stalls store forwarding), and each sum runs from the farthest to the
    /// nearest neighbour so only the last multiply-add waits for the previous row.
    #[inline(always)]
    fn solve_b3(&self, x: &mut [f64], work: &mut SolveWork) {
        let n = self.n;
        let lanes = self
            .lanes
            .as_ref()
            .expect("lanes exist for half-bandwidth 3");
        // Rows 0..n and the dummy row n (the first trailing padding zero, kept zero).
        let body = &mut x[3..3 + n + 1];
        assert!(
            work.stage.len() >= lanes.len,
            "the workspace of another factor"
        );
        sweep_lanes_staged(body, lanes, &mut work.stage);
    }

    /// Overwrites `W` vectors side by side (structure of arrays, padded by `b` zero rows at each
    /// end) with `A⁻¹ x`. Each vector gets exactly the operations of [`Self::solve_padded`] (the
    /// lane sweep of half-bandwidth 3 computes each row as the general substitution does), so the
    /// results are bit-identical to `W` separate solves; the loop over `l` vectorizes and the
    /// `W` dependency chains run side by side.
    #[inline(always)]
    pub fn solve_lanes<S: Simd, const W: usize>(&self, simd: S, x: &mut [[f64; W]]) {
        let (n, b) = (self.n, self.b);
        assert_eq!(x.len(), n + 2 * b);
        match b {
            0 => {
                for (v, d) in x.iter_mut().zip(&self.inv_diag[..n]) {
                    let dd = d * d;
                    for l in 0..W {
                        v[l] *= dd;
                    }
                }
            }
            1..=4 => {
                let inv = &self.inv_diag[..n];
                for seg in &self.fwd_segments {
                    match seg.b {
                        0 => scale_rows(simd, x, b, seg, inv),
                        1 => sweep::<S, W, 1, true>(simd, x, b, seg, inv),
                        2 => sweep::<S, W, 2, true>(simd, x, b, seg, inv),
                        3 => sweep::<S, W, 3, true>(simd, x, b, seg, inv),
                        _ => sweep::<S, W, 4, true>(simd, x, b, seg, inv),
                    }
                }
                for seg in self.bwd_segments.iter().rev() {
                    match seg.b {
                        0 => scale_rows(simd, x, b, seg, inv),
                        1 => sweep::<S, W, 1, false>(simd, x, b, seg, inv),
                        2 => sweep::<S, W, 2, false>(simd, x, b, seg, inv),
                        3 => sweep::<S, W, 3, false>(simd, x, b, seg, inv),
                        _ => sweep::<S, W, 4, false>(simd, x, b, seg, inv),
                    }
                }
            }
            _ => {
                for i in 0..n {
                    self.substitute_row_dynamic(x, i, true);
                }
                for i in (0..n).rev() {
                    self.substitute_row_dynamic(x, i, false);
                }
            }
        }
    }

    /// Row `i` of the forward (`x_i / L_ii − Σ_p c_p x_{i−b+p}`) or backward
    /// (`x_i / L_ii − Σ_p c_p x_{i+b−p}`) substitution over `W` lanes, any half-bandwidth: the
    /// operations of [`Self::solve_dynamic`] lane by lane.
    #[inline(always)]
    fn substitute_row_dynamic<const W: usize>(&self, x: &mut [[f64; W]], i: usize, forward: bool) {
        let b = self.b;
        let coeffs = if forward { &self.fwd } else { &self.bwd };
        let row = &coeffs[i * b..(i + 1) * b];
        let inv = self.inv_diag[i];
        let mut s = x[i + b];
        for v in s.iter_mut() {
            *v *= inv;
        }
        for (p, &c) in row.iter().enumerate() {
            let xp = x[if forward { i + p } else { i + 2 * b - p }];
            for (v, &y) in s.iter_mut().zip(&xp) {
                *v -= c * y;
            }
        }
        x[i + b] = s;
    }

    #[inline(always)]
    fn solve_dynamic(&self, x: &mut [f64]) {
        let (n, b) = (self.n, self.b);
        for i in 0..n {
            let row = &self.fwd[i * b..(i + 1) * b];
            let mut s = x[i + b] * self.inv_diag[i];
            for p in 0..b {
                s -= row[p] * x[i + p];
            }
            x[i + b] = s;
        }
        for i in (0..n).rev() {
            let row = &self.bwd[i * b..(i + 1) * b];
            let mut s = x[i + b] * self.inv_diag[i];
            for p in 0..b {
                s -= row[p] * x[i + 2 * b - p];
            }
            x[i + b] = s;
        }
    }
}

/// The rows of a segment that reach no other unknown: `x_i ← x_i / L_ii`.
#[inline(always)]
fn scale_rows<S: Simd, const W: usize>(
    simd: S,
    x: &mut [[f64; W]],
    pad: usize,
    seg: &BandSegment,
    inv: &[f64],
) {
    let nv = W / S::F64_LANES;
    for (xi, &d) in x[pad + seg.start..pad + seg.end]
        .iter_mut()
        .zip(&inv[seg.start..seg.end])
    {
        let dv = simd.splat_f64s(d);
        let (v, _) = S::as_mut_simd_f64s(&mut xi[..]);
        for j in 0..nv {
            v[j] = simd.mul_f64s(v[j], dv);
        }
    }
}

/// A sweep over a segment (forward: its rows reach the `B` unknowns before them; backward: the
/// `B` after them), those unknowns carried in registers (row `i ∓ B ± p` at `w[p]`, farthest
/// first: the order of the single-vector sums); row `r` of the system is `x[pad + r]`.
#[inline(always)]
fn sweep<S: Simd, const W: usize, const B: usize, const FORWARD: bool>(
    simd: S,
    x: &mut [[f64; W]],
    pad: usize,
    seg: &BandSegment,
    inv: &[f64],
) {
    let nv = W / S::F64_LANES;
    assert_eq!(nv * S::F64_LANES, W, "the lanes fill whole vectors");
    let (lo, hi) = (pad + seg.start, pad + seg.end);
    let w: [[S::f64s; W]; B] = std::array::from_fn(|p| {
        load_lanes(simd, &x[if FORWARD { lo - B + p } else { hi + B - 1 - p }])
    });
    let rows = x[lo..hi]
        .iter_mut()
        .zip(seg.coeffs.as_chunks::<B>().0)
        .zip(&inv[seg.start..seg.end]);
    if FORWARD {
        chain(simd, w, rows);
    } else {
        chain(simd, w, rows.rev());
    }
}

/// The substitution rows `rows` in turn, each with the window `w` of the last `B` unknowns.
#[inline(always)]
fn chain<'a, S: Simd, const W: usize, const B: usize>(
    simd: S,
    mut w: [[S::f64s; W]; B],
    rows: impl Iterator<Item = ((&'a mut [f64; W], &'a [f64; B]), &'a f64)>,
) {
    for ((xi, row), &d) in rows {
        let s = substitute_row(simd, xi, row, d, &w);
        w = std::array::from_fn(|p| if p + 1 < B { w[p + 1] } else { s });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::{SparseCholesky, TripletBuilder};

    /// Two decoupled chains interleaved: bandwidth 2 in the natural order, 1 after RCM.
    fn interleaved() -> CsrMatrix {
        let n = 10;
        let mut t = TripletBuilder::new(n);
        for i in 0..n {
            t.add(i, i, 4.0 + i as f64);
            if i + 2 < n {
                t.add(i, i + 2, -1.0);
                t.add(i + 2, i, -1.0);
            }
        }
        t.build()
    }

    #[test]
    fn rcm_separates_decoupled_chains() {
        let a = interleaved();
        let ord = Ordering::reverse_cuthill_mckee(&[&a]);
        assert_eq!(Ordering::identity(10).bandwidth(&a), 2);
        assert_eq!(ord.bandwidth(&a), 1);
        let mut seen = ord.old_to_new();
        seen.sort();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
    }

    #[test]
    fn banded_product_and_solve_match_sparse() {
        let a = interleaved();
        let ord = Ordering::reverse_cuthill_mckee(&[&a]);
        let b = ord.bandwidth(&a);
        let x: Vec<f64> = (0..10).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut y_ref = vec![0.0; 10];
        a.mul_vec(&x, &mut y_ref);

        let band = BandedMatrix::new(&a, &ord, b);
        let mut xp = PaddedVector::zeros(10, b);
        ord.gather(&x, xp.inner_mut());
        let mut yp = vec![0.0; 10];
        band.mul_add_padded(1.0, xp.padded(), &mut yp);
        let mut y = vec![0.0; 10];
        ord.scatter(&yp, &mut y);
        for (u, v) in y.iter().zip(&y_ref) {
            assert!((u - v).abs() < 1e-12);
        }

        let chol = BandedCholesky::new(&a, &ord, b).unwrap();
        let mut s = PaddedVector::zeros(10, b);
        ord.gather(&y_ref, s.inner_mut());
        chol.solve_padded(&mut s);
        let mut sol = vec![0.0; 10];
        ord.scatter(s.inner(), &mut sol);
        let mut sparse = SparseCholesky::new(&a).unwrap();
        let mut sol_ref = y_ref.clone();
        sparse.solve_in_place(&mut sol_ref);
        for ((u, v), e) in sol.iter().zip(&sol_ref).zip(&x) {
            assert!((u - v).abs() < 1e-12 && (u - e).abs() < 1e-12);
        }
    }

    #[test]
    fn every_bandwidth_path_solves_a_wide_band_system() {
        // A dense-ish SPD band matrix of half-bandwidth up to 7 (covers the unrolled paths and
        // the dynamic fallback).
        for bw in 0..=7usize {
            let n = 12;
            let mut t = TripletBuilder::new(n);
            for i in 0..n {
                t.add(i, i, 10.0 + i as f64);
                for k in 1..=bw {
                    if i + k < n {
                        let v = 0.5 / k as f64;
                        t.add(i, i + k, v);
                        t.add(i + k, i, v);
                    }
                }
            }
            let a = t.build();
            let ord = Ordering::identity(n);
            let x: Vec<f64> = (0..n).map(|i| 1.0 + i as f64 * 0.25).collect();
            let mut rhs = vec![0.0; n];
            a.mul_vec(&x, &mut rhs);
            let chol = BandedCholesky::new(&a, &ord, bw).unwrap();
            let mut v = PaddedVector::zeros(n, bw);
            v.inner_mut().copy_from_slice(&rhs);
            chol.solve_padded(&mut v);
            for (u, e) in v.inner().iter().zip(&x) {
                assert!((u - e).abs() < 1e-12, "bandwidth {bw}: {u} vs {e}");
            }
            assert!(
                v.padded()[..bw]
                    .iter()
                    .chain(&v.padded()[bw + n..])
                    .all(|&p| p == 0.0)
            );
        }
    }

    #[test]
    fn lanes_solve_several_decoupled_blocks_of_half_bandwidth_3() {
        // Five decoupled blocks of different sizes, each banded with half-bandwidth 3.
        let sizes = [7usize, 3, 11, 1, 6];
        let n: usize = sizes.iter().sum();
        let mut t = TripletBuilder::new(n);
        let mut start = 0;
        for &m in &sizes {
            for i in 0..m {
                t.add(start + i, start + i, 8.0 + i as f64);
                for k in 1..=3 {
                    if i + k < m {
                        let v = 1.0 / (k as f64 + 0.5);
                        t.add(start + i, start + i + k, v);
                        t.add(start + i + k, start + i, v);
                    }
                }
            }
            start += m;
        }
        let a = t.build();
        let ord = Ordering::identity(n);
        let chol = BandedCholesky::new(&a, &ord, 3).unwrap();
        assert_eq!(chol.lanes.as_ref().unwrap().len, 11);
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).cos()).collect();
        let mut rhs = vec![0.0; n];
        a.mul_vec(&x, &mut rhs);
        let mut v = PaddedVector::zeros(n, 3);
        v.inner_mut().copy_from_slice(&rhs);
        chol.solve_padded(&mut v);
        for (u, e) in v.inner().iter().zip(&x) {
            assert!((u - e).abs() < 1e-12, "{u} vs {e}");
        }
        assert!(
            v.padded()[..3]
                .iter()
                .chain(&v.padded()[3 + n..])
                .all(|&p| p == 0.0)
        );
    }

    #[test]
    fn lanes_give_the_bits_of_separate_products_and_solves() {
        // Half-bandwidths 0 (diagonal), 3 (the lane sweep of decoupled blocks) and 5 (general),
        // each with W = 8 different right-hand sides side by side: every vector's product and
        // solve must equal, bit for bit, the single-vector routine's.
        // The last case has tridiagonal rows 0..8 and 20..23 around a block of half-bandwidth 3
        // (the axial and torsional blocks of the paper's model beside a bending block), so the
        // products and sweeps run in segments of their own, narrower band.
        const W: usize = 8;
        for (bw, narrow) in [(0usize, false), (3, false), (5, false), (3, true)] {
            let n = 23;
            let mut t = TripletBuilder::new(n);
            for i in 0..n {
                t.add(i, i, 10.0 + (i as f64 * 1.3).sin());
                let wide = |r: usize| (8..20).contains(&r);
                for k in 1..=bw {
                    let within = !narrow || k == 1 || (wide(i) && wide(i + k));
                    let blocks = if narrow {
                        !(i < 8 && i + k >= 8 || i < 20 && i + k >= 20)
                    } else {
                        // Break the band at row 11 so half-bandwidth 3 has two decoupled blocks.
                        !(i < 11 && i + k >= 11)
                    };
                    if i + k < n && within && blocks {
                        let v = 0.7 / k as f64 + 0.01 * i as f64;
                        t.add(i, i + k, v);
                        t.add(i + k, i, v);
                    }
                }
            }
            let a = t.build();
            let ord = Ordering::identity(n);
            let band = BandedMatrix::new(&a, &ord, bw);
            let chol = BandedCholesky::new(&a, &ord, bw).unwrap();
            if narrow {
                let reach = |v: &[BandSegment]| v.iter().map(|g| (g.start, g.end, g.b)).collect();
                let (m, f, r): (Vec<_>, Vec<_>, Vec<_>) = (
                    reach(&band.segments),
                    reach(&chol.fwd_segments),
                    reach(&chol.bwd_segments),
                );
                assert_eq!(m, [(0, 8, 1), (8, 23, 3)], "products");
                assert_eq!(f, [(0, 10, 1), (10, 23, 3)], "forward sweep");
                assert_eq!(r, [(0, 7, 1), (7, 23, 3)], "backward sweep");
            }
            let mut xl = vec![[0.0; W]; n + 2 * bw];
            let mut yl = vec![[0.0; W]; n];
            for i in 0..n {
                for l in 0..W {
                    xl[i + bw][l] = ((i * W + l) as f64 * 0.37).cos() * (1.0 + l as f64);
                    yl[i][l] = (l as f64 - 3.5) * 1e-3 * i as f64;
                }
            }
            let y0 = yl.clone();
            // Every instruction set of this machine the dispatcher could pick, and the scalar path.
            let mut yl_scalar = yl.clone();
            band.mul_add_lanes(pulp::Scalar::new(), -1.0, &xl, &mut yl_scalar);
            let mut sl_scalar = xl.clone();
            chol.solve_lanes(pulp::Scalar::new(), &mut sl_scalar);
            struct Both<'a, const W: usize>(
                &'a BandedMatrix,
                &'a BandedCholesky,
                &'a [[f64; W]],
                Vec<[f64; W]>,
            );
            impl<const W: usize> pulp::WithSimd for Both<'_, W> {
                type Output = (Vec<[f64; W]>, Vec<[f64; W]>);
                #[inline(always)]
                fn with_simd<S: Simd>(self, simd: S) -> Self::Output {
                    let Both(band, chol, x, mut y) = self;
                    band.mul_add_lanes(simd, -1.0, x, &mut y);
                    let mut s = x.to_vec();
                    chol.solve_lanes(simd, &mut s);
                    (y, s)
                }
            }
            let (yl, sl) = pulp::Arch::new().dispatch(Both(&band, &chol, &xl, yl.clone()));
            assert_eq!(yl, yl_scalar);
            assert_eq!(sl, sl_scalar);
            // Two products in one pass: the bits of the two calls, for a = ±1 (the exact scales)
            // and another a (the fallback); the second matrix is the first scaled by 0.3.
            let other = BandedMatrix::new(&a.linear_combination(0.3, &a, 0.0), &ord, bw);
            let x2: Vec<[f64; W]> = xl.iter().map(|r| r.map(|v| 1.7 - 0.9 * v)).collect();
            // Each start (y itself, a copy of f, s · f) against the start written row by row
            // first, on the scalar path and on the one the dispatcher picks.
            let f: Vec<[f64; W]> = (0..n)
                .map(|i| std::array::from_fn(|l| ((i + 3 * l) as f64 * 0.61).sin() - 0.25))
                .collect();
            struct Pair<'a, const W: usize> {
                band: &'a BandedMatrix,
                other: &'a BandedMatrix,
                scale: f64,
                start: PairStart<'a, W>,
                x: [&'a [[f64; W]]; 2],
                y: Vec<[f64; W]>,
            }
            impl<const W: usize> pulp::WithSimd for Pair<'_, W> {
                type Output = Vec<[f64; W]>;
                #[inline(always)]
                fn with_simd<S: Simd>(mut self, simd: S) -> Self::Output {
                    let [x1, x2] = self.x;
                    let (a, start) = (self.scale, self.start);
                    self.band
                        .mul_add_pair_lanes(simd, a, start, x1, self.other, x2, &mut self.y);
                    self.y
                }
            }
            let bits = |v: &[[f64; W]]| {
                v.iter()
                    .flat_map(|r| r.map(f64::to_bits))
                    .collect::<Vec<_>>()
            };
            for scale in [1.0, -1.0, 0.5] {
                for start in [
                    PairStart::Y,
                    PairStart::Copy(&f),
                    PairStart::Scaled(0.37, &f),
                    PairStart::Scaled(-4e-8, &f),
                ] {
                    let mut two = match start {
                        PairStart::Y => y0.clone(),
                        PairStart::Copy(f) => f.to_vec(),
                        PairStart::Scaled(s, f) => f
                            .iter()
                            .map(|r| std::array::from_fn(|l| s * r[l]))
                            .collect(),
                    };
                    band.mul_add_lanes(pulp::Scalar::new(), scale, &xl, &mut two);
                    other.mul_add_lanes(pulp::Scalar::new(), scale, &x2, &mut two);
                    let pair = |arch: Option<pulp::Arch>| {
                        let op = Pair {
                            band: &band,
                            other: &other,
                            scale,
                            start,
                            x: [&xl, &x2],
                            y: y0.clone(),
                        };
                        match arch {
                            Some(arch) => arch.dispatch(op),
                            None => pulp::WithSimd::with_simd(op, pulp::Scalar::new()),
                        }
                    };
                    for (path, got) in [
                        ("scalar", pair(None)),
                        ("dispatched", pair(Some(pulp::Arch::new()))),
                    ] {
                        assert_eq!(
                            bits(&got),
                            bits(&two),
                            "b {bw} a {scale} {start:?} {path}: pair of products"
                        );
                    }
                }
            }
            for l in 0..W {
                let mut x = PaddedVector::zeros(n, bw);
                for i in 0..n {
                    x.inner_mut()[i] = xl[i + bw][l];
                }
                let mut y: Vec<f64> = (0..n).map(|i| y0[i][l]).collect();
                band.mul_add_padded(-1.0, x.padded(), &mut y);
                for i in 0..n {
                    assert_eq!(
                        y[i].to_bits(),
                        yl[i][l].to_bits(),
                        "b {bw} product row {i} lane {l}"
                    );
                }
                chol.solve_padded(&mut x);
                for i in 0..n {
                    assert_eq!(
                        x.inner()[i].to_bits(),
                        sl[i + bw][l].to_bits(),
                        "b {bw} solve row {i} lane {l}"
                    );
                }
                // And it is a solve: A (A⁻¹ x) = x.
                let mut back = vec![0.0; n];
                let sol: Vec<f64> = (0..n).map(|i| sl[i + bw][l]).collect();
                a.mul_vec(&sol, &mut back);
                for i in 0..n {
                    assert!((back[i] - xl[i + bw][l]).abs() < 1e-12 * (1.0 + l as f64));
                }
            }
        }
    }

    #[test]
    fn indefinite_matrix_is_refused() {
        let mut t = TripletBuilder::new(2);
        t.add(0, 0, 1.0);
        t.add(0, 1, 2.0);
        t.add(1, 0, 2.0);
        t.add(1, 1, 1.0);
        let a = t.build();
        assert!(BandedCholesky::new(&a, &Ordering::identity(2), 1).is_err());
    }
}
