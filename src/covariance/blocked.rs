//! The covariance recursion of docs/model.md §19 in the real modal basis, block by block.
//!
//! [`super::discrete::Recursion`] carries the whole complex `m × m` covariance `X̃` in the
//! eigenbasis of `L` and adds a dense update of `2s + 1` columns every step. This is the same
//! recursion with three savings, none of which drops a term:
//!
//! 1. **Real coordinates.** A conjugate pair `λ, λ̄` with eigenvectors `v, v̄` becomes the real pair
//!    `Re v, Im v` on which `L` acts as `[[a, b], [−b, a]]` (`λ = a + ib`), a real eigenvalue its
//!    real eigenvector. The covariance `Z` is then real: one multiply–add per term instead of four.
//! 2. **Blocks.** `L` decouples into components (in the drill string: axial, torsion with the
//!    motor, the two bending planes); every read of the time-varying Jacobian `G` lies in a few of
//!    them, the *core*. The update adds `Ū R̄ + R̄ᵀ Ūᵀ + q c̄ c̄ᵀ`, whose write columns `Ū` live on one
//!    component each, so each block of `Z` gets only the terms of its own components. A block
//!    between two non-core components is never read by any update; it is kept only when an output
//!    reads it (σ of a channel is `hᵀ X h`). In the paper case the cross block of the two bending
//!    planes is never formed.
//! 3. **Two threads.** Every kept sub-block (a component of the rows against one of the
//!    columns) is updated from the same step quantities (`R̄`, `Ū`, `c̄`, formed from the reads
//!    of the last step), and writes its own columns of the next reads. [`BlockRecursion::run`]
//!    shares the sub-blocks out between two threads that meet at a barrier after each step; the
//!    arithmetic of each sub-block is the same whichever thread does it, so the results are
//!    bit-identical for any thread count.
//!
//! In the rotating frame `X = Λᵉ Z Λᵉᵀ` (as in [`super::discrete::Recursion`]) a step is, with the
//! reads `Y = W X`:
//!
//! `Ŵ = W Λᵉ`, `Ŷ = Ŵ Z`, `T = Ŷ Ŵᵀ`, `S = G T Gᵀ`, `Ū = Λ^{−e−1} U`, `c̄ = Λ^{−e−1} c`,
//! `R̄ᵀ = Ŷᵀ Gᵀ + ½ Ū S`, `Z ← Z + Ū R̄ + R̄ᵀ Ūᵀ + q c̄ c̄ᵀ`,
//!
//! which is `X ← Φ X Φᵀ + q c cᵀ` with `Φ = Λ + U G W` (expand `Φ X Φᵀ` with `W X = Y`). Every
//! [`BlockRecursion::anchor_every`] steps `Z` is mapped back to `X` and `e` reset.

use super::discrete::TangentMap;
use faer::c64;
use std::ops::Range;

/// What one real coordinate is in terms of the complex eigenbasis.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Coord {
    /// A real eigenvalue: the eigenvector `v = e^{iφ} r`, `r` real; the coordinate `e^{iφ} x̃`.
    Real { mode: usize, phase: c64 },
    /// `Re v` of a pair (`λ` with positive imaginary part): the coordinate `2 Re x̃`.
    PairRe { mode: usize },
    /// `Im v` of the same pair: the coordinate `−2 Im x̃`.
    PairIm { mode: usize },
}

/// A column vector restricted to one component (a write column of `U`, the noise column).
#[derive(Debug, Clone)]
struct Piece {
    /// Row of `G` (for a write) or unused (noise).
    row: usize,
    /// Component.
    comp: usize,
    /// Entries over the component's range.
    v: Vec<f64>,
}

/// The tangent map in the real modal basis, blocked by components (built once per run).
#[derive(Debug, Clone)]
pub struct RealBasis {
    /// States.
    pub m: usize,
    coords: Vec<Coord>,
    /// The multiplier of each real coordinate (a pair's two coordinates carry `λ` with positive
    /// imaginary part).
    lambda: Vec<c64>,
    /// Whether coordinate `i` starts a pair (`i`, `i + 1`).
    pair_start: Vec<bool>,
    /// `1/λ` per coordinate, and masks of the pairs' first (`Re v`) and second (`Im v`)
    /// coordinates (1 there, 0 elsewhere), for the frame's powers without branches.
    lambda_inv: Vec<c64>,
    px: Vec<f64>,
    py: Vec<f64>,
    /// Component ranges, the core's components first.
    comps: Vec<Range<usize>>,
    /// The core: the components holding the reads, `0..core_end`.
    core_end: usize,
    /// The component each read lies in (a read is one state's, so one component's).
    read_comp: Vec<usize>,
    /// Reads `W` (row-major `s × m`, real coordinates).
    w: Vec<f64>,
    /// The write columns of `U`, split by component.
    writes: Vec<Piece>,
    /// The noise column `c`, split by component.
    noise: Vec<Piece>,
    /// The column of the first step (`Λ d + c`: the noise of step 0 also enters `q₋₁`).
    start: Vec<Piece>,
    /// `r` (rows of `G`) and `s` (columns).
    r: usize,
    s: usize,
    /// The eigenvectors (row-major `m × m`, complex modes) for output maps.
    v: Vec<c64>,
}

/// Why the real basis could not be formed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the eigenvalues of a component of the linearised step do not come in conjugate pairs")]
pub struct UnpairedEigenvalues;

impl RealBasis {
    /// The real form of `map`'s eigenbasis, its coordinates ordered by component with the core
    /// (the components of the read states) first.
    pub fn new(map: &TangentMap) -> Result<Self, UnpairedEigenvalues> {
        let bs = &map.basis;
        let m = bs.m;
        let (r, s) = (map.writes.len(), map.reads.len());
        // Components of the modes: mode j belongs to the component of state j (EigenBasis
        // diagonalises each component on its own states).
        let mut comp_of_mode = vec![usize::MAX; m];
        for (b, block) in bs.blocks.iter().enumerate() {
            for &j in block {
                comp_of_mode[j] = b;
            }
        }
        let nb = bs.blocks.len();
        // The core: components of the read states.
        let mut is_core = vec![false; nb];
        for &rd in &map.reads {
            is_core[comp_of_mode[rd]] = true;
        }
        let order: Vec<usize> = (0..nb)
            .filter(|&b| is_core[b])
            .chain((0..nb).filter(|&b| !is_core[b]))
            .collect();
        let mut coords = Vec::with_capacity(m);
        let mut lambda = Vec::with_capacity(m);
        let mut pair_start = Vec::with_capacity(m);
        let mut comps = Vec::with_capacity(nb);
        let mut core_end = 0;
        for &b in &order {
            let start = coords.len();
            let (mut pos, mut neg) = (0usize, 0usize);
            for &j in &bs.blocks[b] {
                let l = bs.lambda[j];
                if l.im > 0.0 {
                    pos += 1;
                    coords.push(Coord::PairRe { mode: j });
                    coords.push(Coord::PairIm { mode: j });
                    lambda.extend([l, l]);
                    pair_start.extend([true, false]);
                } else if l.im < 0.0 {
                    neg += 1;
                } else {
                    // The phase of the largest entry of the eigenvector.
                    let mut best = c64::new(1.0, 0.0);
                    let mut big = -1.0;
                    for i in 0..m {
                        let x = bs.v[i * m + j];
                        if x.norm() > big {
                            big = x.norm();
                            best = x;
                        }
                    }
                    let phase = if big > 0.0 {
                        best / best.norm()
                    } else {
                        c64::new(1.0, 0.0)
                    };
                    coords.push(Coord::Real { mode: j, phase });
                    lambda.push(l);
                    pair_start.push(false);
                }
            }
            if pos != neg {
                return Err(UnpairedEigenvalues);
            }
            comps.push(start..coords.len());
            if is_core[b] {
                core_end = coords.len();
            }
        }
        debug_assert_eq!(coords.len(), m);
        // Column vectors (complex modal coordinates → real coordinates).
        let column = |x: &dyn Fn(usize) -> c64| -> Vec<f64> {
            coords
                .iter()
                .map(|c| match *c {
                    Coord::Real { mode, phase } => (x(mode) * phase).re,
                    Coord::PairRe { mode } => 2.0 * x(mode).re,
                    Coord::PairIm { mode } => -2.0 * x(mode).im,
                })
                .collect()
        };
        let split = |v: &[f64], row: usize| -> Vec<Piece> {
            comps
                .iter()
                .enumerate()
                .filter(|(_, rg)| v[(*rg).clone()].iter().any(|&x| x != 0.0))
                .map(|(ci, rg)| Piece {
                    row,
                    comp: ci,
                    v: v[rg.clone()].to_vec(),
                })
                .collect()
        };
        let mut writes = Vec::new();
        for l in 0..r {
            let col = column(&|j| bs.u[j * (r + 1) + l]);
            writes.extend(split(&col, l));
        }
        let noise = split(&column(&|j| bs.b[j]), 0);
        let start = split(
            &column(&|j| bs.lambda[j] * bs.u[j * (r + 1) + r] + bs.b[j]),
            0,
        );
        let mut w = vec![0.0; s * m];
        for k in 0..s {
            let row = Self::functional(&coords, &|j| bs.w[k * m + j]);
            w[k * m..(k + 1) * m].copy_from_slice(&row);
        }
        let read_comp = (0..s)
            .map(|k| {
                let row = &w[k * m..(k + 1) * m];
                comps
                    .iter()
                    .position(|rg| row[rg.clone()].iter().any(|&x| x != 0.0))
                    .unwrap_or(0)
            })
            .collect();
        let lambda_inv = lambda.iter().map(|l| c64::new(1.0, 0.0) / l).collect();
        let px: Vec<f64> = pair_start.iter().map(|&p| f64::from(u8::from(p))).collect();
        let py: Vec<f64> = (0..m)
            .map(|i| f64::from(u8::from(i > 0 && pair_start[i - 1])))
            .collect();
        Ok(Self {
            m,
            coords,
            lambda,
            pair_start,
            lambda_inv,
            px,
            py,
            comps,
            core_end,
            read_comp,
            w,
            writes,
            noise,
            start,
            r,
            s,
            v: bs.v.clone(),
        })
    }

    /// A row functional in real coordinates from its complex modal form `w̃_j = w · v_j`.
    fn functional(coords: &[Coord], x: &dyn Fn(usize) -> c64) -> Vec<f64> {
        coords
            .iter()
            .map(|c| match *c {
                Coord::Real { mode, phase } => (x(mode) * phase.conj()).re,
                Coord::PairRe { mode } => x(mode).re,
                Coord::PairIm { mode } => x(mode).im,
            })
            .collect()
    }

    /// The real coordinates of a sparse physical output map `h` (entries `(state, coefficient)`).
    pub fn project_output(&self, h: &[(usize, f64)], out: &mut [f64]) {
        let m = self.m;
        let row = Self::functional(&self.coords, &|j| {
            let mut acc = c64::new(0.0, 0.0);
            for &(idx, coef) in h {
                acc += self.v[idx * m + j] * coef;
            }
            acc
        });
        out.copy_from_slice(&row);
    }

    /// One step of the tangent map on a single state `x` in real coordinates (the control
    /// variate's linear response, docs/model.md §19): `x ← Λ x + U G (W x) + c w`, with the
    /// column of the first step when `first`. Costs `O(m)`: the reads lie in the core, each
    /// write column in one component.
    pub fn tangent_step(&self, x: &mut [f64], g: &[f64], w: f64, first: bool) {
        let (m, r, s) = (self.m, self.r, self.s);
        let nc = self.core_end;
        let mut reads = [0.0; 64];
        assert!(s <= 64 && r <= 64, "at most 64 reads and writes");
        for (k, rd) in reads.iter_mut().enumerate().take(s) {
            *rd = self.w[k * m..k * m + nc]
                .iter()
                .zip(&x[..nc])
                .map(|(a, b)| a * b)
                .sum();
        }
        // Λ x: a column vector, so the transposed row form.
        self.row_times_power_t(x, 0..m, &self.lambda);
        for p in &self.writes {
            let f: f64 = (0..s).map(|k| g[p.row * s + k] * reads[k]).sum();
            if f != 0.0 {
                for (xi, ui) in x[self.comps[p.comp].clone()].iter_mut().zip(&p.v) {
                    *xi += ui * f;
                }
            }
        }
        let sources = if first { &self.start } else { &self.noise };
        for p in sources {
            for (xi, ci) in x[self.comps[p.comp].clone()].iter_mut().zip(&p.v) {
                *xi += ci * w;
            }
        }
    }

    /// Component ranges (the core's first).
    pub fn components(&self) -> &[Range<usize>] {
        &self.comps
    }

    /// `x ← x Λᵖ` for a row vector over `range` (`pw` the powers `λᵖ` per coordinate).
    #[inline(always)]
    fn row_times_power(&self, x: &mut [f64], range: Range<usize>, pw: &[c64]) {
        self.apply_power(x, range, pw, false);
    }

    /// `x ← x Λᵖᵀ` for a row vector over `range` (a row of `Z` or `Ŷ` when the frame is
    /// anchored); also `Λᵖ x` for a column vector.
    #[inline(always)]
    fn row_times_power_t(&self, x: &mut [f64], range: Range<usize>, pw: &[c64]) {
        self.apply_power(x, range, pw, true);
    }

    /// The two above: on a pair `(a, b)` with `λᵖ = c + id`, `(a c − b σ, a σ + b c)` with
    /// `σ = d` (or `−d` for the transpose); a real coordinate times `c`.
    #[inline(always)]
    fn apply_power(&self, x: &mut [f64], range: Range<usize>, pw: &[c64], transpose: bool) {
        let mut i = range.start;
        while i < range.end {
            let p = pw[i];
            let k = i - range.start;
            if self.pair_start[i] {
                let sigma = if transpose { -p.im } else { p.im };
                let (a, b) = (x[k], x[k + 1]);
                x[k] = a * p.re - b * sigma;
                x[k + 1] = a * sigma + b * p.re;
                i += 2;
            } else {
                x[k] *= p.re;
                i += 1;
            }
        }
    }
}

/// Which sub-blocks of `Z` a run keeps, as (row component, column component, multiplicity):
/// every pair of core components; each other component that an output reads against every core
/// component (stored once, counted twice in a variance) and against itself; and two such
/// components against each other when one output reads both.
fn kept_pairs(basis: &RealBasis, outputs: &[Vec<f64>]) -> Vec<(usize, usize, f64)> {
    let nc = basis.comps.len();
    let core_comps = basis
        .comps
        .iter()
        .take_while(|r| r.end <= basis.core_end)
        .count();
    let touches = |h: &Vec<f64>, c: usize| h[basis.comps[c].clone()].iter().any(|&x| x != 0.0);
    let outer: Vec<usize> = (core_comps..nc)
        .filter(|&c| outputs.iter().any(|h| touches(h, c)))
        .collect();
    let mut pairs = Vec::new();
    for a in 0..core_comps {
        for b in 0..core_comps {
            pairs.push((a, b, 1.0));
        }
    }
    for &c in &outer {
        for a in 0..core_comps {
            pairs.push((a, c, 2.0));
        }
        pairs.push((c, c, 1.0));
    }
    for (i, &ca) in outer.iter().enumerate() {
        for &cb in outer.iter().skip(i + 1) {
            if outputs.iter().any(|h| touches(h, ca) && touches(h, cb)) {
                pairs.push((ca, cb, 2.0));
            }
        }
    }
    pairs
}

/// Largest `|λ|^{−2e}` allowed in the rotating frame.
const MAX_FRAME_GROWTH: f64 = 1e200;

/// Longest stretch between anchorings.
const MAX_ANCHOR_EVERY: usize = 128;

/// Most terms of one sub-block's update, and most reads in one component.
const MAX_TERMS: usize = 12;
const MAX_READS: usize = 8;

/// A kept sub-block of `Z`: the rows of one component against the columns of another.
#[derive(Debug, Clone)]
struct Sub {
    rows: Range<usize>,
    cols: Range<usize>,
    rcomp: usize,
    ccomp: usize,
    /// 1 for a block on or across the diagonal stored both ways, 2 for one stored once.
    mult: f64,
    /// The reads that lie in the row component (their columns of the next reads accumulate
    /// here).
    reads: Vec<usize>,
    /// Row-major `rows × cols`.
    z: Vec<f64>,
}

impl Sub {
    /// Instructions per step of the update, roughly (for sharing the sub-blocks out between
    /// threads): per row, each chunk of two vectors of columns costs its loads, stores and
    /// loop (about 6) and three per term or read (a broadcast and two multiply–adds); a chunk
    /// of one vector and single columns somewhat more per column.
    fn cost(&self, basis: &RealBasis) -> usize {
        let count = |c: usize| basis.writes.iter().filter(|p| p.comp == c).count();
        let noise = usize::from(
            basis.noise.iter().any(|p| p.comp == self.rcomp)
                && basis.noise.iter().any(|p| p.comp == self.ccomp),
        );
        let tr = count(self.rcomp) + count(self.ccomp) + noise + self.reads.len();
        let nc = self.cols.len();
        let per_row = (nc / 8) * (6 + 3 * tr)
            + usize::from(nc % 8 >= 4) * (4 + 2 * tr)
            + (nc % 4) * (3 + 2 * tr);
        self.rows.len() * per_row
    }
}

/// The frame's factors for every exponent `e = 0..=E` (`E` the longest stretch between
/// anchorings): `λᵉ`, `Ŵ(e) = W Λᵉ` over the core, `Ū(e) = Λ^{−e−1} U`, `c̄(e) = Λ^{−e−1} c`
/// and `q c̄(e)`. They depend on `e` alone, so they are formed once (by the same products, in
/// the same order, as a step would form them) and a step only reads them.
#[derive(Debug, Clone)]
struct FrameTable {
    e_max: usize,
    /// `λᵉ` (row `e`, `m` each).
    pw: Vec<c64>,
    /// `Ŵ(e)` (rows `e s + k`, the core's `nc` coordinates each).
    what: Vec<f64>,
    /// `Ū(e)`, `c̄(e)` and `q c̄(e)` pieces (as the basis' writes and noise), each row `e` the
    /// pieces one after another at `uoff`, `coff`.
    ubar: Vec<f64>,
    uoff: Vec<usize>,
    ulen: usize,
    cbar: Vec<f64>,
    qcbar: Vec<f64>,
    coff: Vec<usize>,
    clen: usize,
    /// `c̄(0)` and `q c̄(0)` of the first step's column.
    start: Vec<Vec<f64>>,
    qstart: Vec<Vec<f64>>,
}

impl FrameTable {
    fn new(basis: &RealBasis, q: f64, e_max: usize) -> Self {
        let (m, s) = (basis.m, basis.s);
        let nc = basis.core_end;
        let offsets = |pieces: &[Piece]| {
            let mut off = Vec::with_capacity(pieces.len());
            let mut at = 0;
            for p in pieces {
                off.push(at);
                at += p.v.len();
            }
            (off, at)
        };
        let (uoff, ulen) = offsets(&basis.writes);
        let (coff, clen) = offsets(&basis.noise);
        let rows = e_max + 1;
        let mut tab = Self {
            e_max,
            pw: vec![c64::new(1.0, 0.0); rows * m],
            what: vec![0.0; rows * s * nc],
            ubar: vec![0.0; rows * ulen],
            uoff,
            ulen,
            cbar: vec![0.0; rows * clen],
            qcbar: vec![0.0; rows * clen],
            coff,
            clen,
            start: basis.start.iter().map(|p| p.v.clone()).collect(),
            qstart: basis.start.iter().map(|p| p.v.clone()).collect(),
        };
        let (mut ca, mut cp, mut cm) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        let mut tmp = vec![0.0; m + 2];
        let mut pw = vec![c64::new(1.0, 0.0); m];
        let mut ipw = vec![c64::new(1.0, 0.0); m];
        for k in 0..s {
            tab.what[k * nc..(k + 1) * nc].copy_from_slice(&basis.w[k * m..k * m + nc]);
        }
        for e in 0..rows {
            // λ^{−e−1}: Ū(e), c̄(e) (and the first column at e = 0).
            for (p, l) in ipw.iter_mut().zip(&basis.lambda_inv) {
                *p *= l;
            }
            power_coeffs(basis, &ipw, true, &mut ca, &mut cp, &mut cm);
            let column = |out: &mut [f64], p: &Piece, tmp: &mut [f64]| {
                let rg = basis.comps[p.comp].clone();
                three_term(out, &p.v, &ca[rg.clone()], &cp[rg.clone()], &cm[rg], tmp);
            };
            for (i, p) in basis.writes.iter().enumerate() {
                let at = e * ulen + tab.uoff[i];
                column(&mut tab.ubar[at..at + p.v.len()], p, &mut tmp);
            }
            for (i, p) in basis.noise.iter().enumerate() {
                let at = e * clen + tab.coff[i];
                column(&mut tab.cbar[at..at + p.v.len()], p, &mut tmp);
                for j in at..at + p.v.len() {
                    tab.qcbar[j] = q * tab.cbar[j];
                }
            }
            if e == 0 {
                for (i, p) in basis.start.iter().enumerate() {
                    column(&mut tab.start[i], p, &mut tmp);
                    for (a, b) in tab.qstart[i].iter_mut().zip(&tab.start[i]) {
                        *a = q * b;
                    }
                }
            }
            // λ^{e+1}: the next row's powers and Ŵ(e + 1).
            if e + 1 < rows {
                for (p, l) in pw.iter_mut().zip(&basis.lambda) {
                    *p *= l;
                }
                tab.pw[(e + 1) * m..(e + 2) * m].copy_from_slice(&pw);
                power_coeffs(basis, &pw, false, &mut ca, &mut cp, &mut cm);
                for k in 0..s {
                    let at = ((e + 1) * s + k) * nc;
                    three_term(
                        &mut tab.what[at..at + nc],
                        &basis.w[k * m..k * m + nc],
                        &ca[..nc],
                        &cp[..nc],
                        &cm[..nc],
                        &mut tmp,
                    );
                }
            }
        }
        tab
    }

    fn pw(&self, m: usize, e: usize) -> &[c64] {
        &self.pw[e * m..(e + 1) * m]
    }

    /// `Ŵ(e)` of read `k` over the core.
    fn what(&self, s: usize, nc: usize, e: usize, k: usize) -> &[f64] {
        &self.what[(e * s + k) * nc..(e * s + k + 1) * nc]
    }

    /// Pieces of the step's noise column: the first step's column at the run's step 0, else
    /// the noise's.
    fn columns(&self, bs: &RealBasis, first: bool) -> usize {
        if first {
            bs.start.len()
        } else {
            bs.noise.len()
        }
    }

    /// Piece `i` of the step's noise column in frame `e`: the piece, `c̄(e)` and `q c̄(e)` on it.
    fn column<'t>(
        &'t self,
        bs: &'t RealBasis,
        first: bool,
        e: usize,
        i: usize,
    ) -> (&'t Piece, &'t [f64], &'t [f64]) {
        if first {
            (&bs.start[i], &self.start[i], &self.qstart[i])
        } else {
            let p = &bs.noise[i];
            let at = e * self.clen + self.coff[i];
            (
                p,
                &self.cbar[at..at + p.v.len()],
                &self.qcbar[at..at + p.v.len()],
            )
        }
    }

    fn ubar(&self, e: usize, i: usize, len: usize) -> &[f64] {
        let at = e * self.ulen + self.uoff[i];
        &self.ubar[at..at + len]
    }
}

/// The quantities of one step that every sub-block's update uses, besides the frame's factors:
/// computed from the reads `Ŷ` and `G` alone, so each thread forms its own copy, bit for bit the
/// same.
#[derive(Debug, Clone)]
struct Frame {
    /// The frame's exponent `e`.
    e: usize,
    /// `R̄` (row-major `r × m`).
    rbar: Vec<f64>,
    t: Vec<f64>,
    gt: Vec<f64>,
    s_mat: Vec<f64>,
    active: bool,
}

impl Frame {
    fn new(basis: &RealBasis) -> Self {
        let (m, r, s) = (basis.m, basis.r, basis.s);
        Self {
            e: 0,
            rbar: vec![0.0; r * m],
            t: vec![0.0; s * s],
            gt: vec![0.0; r * s],
            s_mat: vec![0.0; r * r],
            active: false,
        }
    }

    /// From the reads `yhat` of frame `e` and `g`: `T`, `S` and `R̄`; the update then reads in
    /// frame `e + 1`.
    #[inline(always)]
    fn prepare<S: pulp::Simd>(
        &mut self,
        simd: S,
        basis: &RealBasis,
        tab: &FrameTable,
        g: &[f64],
        yhat: &[f64],
        need: &[bool],
    ) {
        let (m, r, s) = (basis.m, basis.r, basis.s);
        let nc = basis.core_end;
        let e = self.e;
        // T = Ŷ Ŵᵀ over each read's component (its Ŵ is zero elsewhere), S = G T Gᵀ.
        for k in 0..s {
            for l in 0..s {
                let rg = basis.comps[basis.read_comp[l]].clone();
                self.t[k * s + l] = dot_simd(
                    simd,
                    &yhat[k * m + rg.start..k * m + rg.end],
                    &tab.what(s, nc, e, l)[rg],
                );
            }
        }
        for a in 0..r {
            for l in 0..s {
                let mut acc = 0.0;
                for k in 0..s {
                    acc += g[a * s + k] * self.t[k * s + l];
                }
                self.gt[a * s + l] = acc;
            }
        }
        for a in 0..r {
            for b in 0..r {
                let mut acc = 0.0;
                for l in 0..s {
                    acc += self.gt[a * s + l] * g[b * s + l];
                }
                self.s_mat[a * r + b] = acc;
            }
        }
        self.active = g.iter().any(|&v| v != 0.0);
        // R̄_l = Σ_k G_lk Ŷ_k + ½ Σ_l' Ū_l' S_l'l, over the components this thread's sub-blocks
        // take it on (`need`).
        self.active = self.active && need.iter().any(|&x| x);
        if self.active {
            for l in 0..r {
                for (c, rg) in basis.comps.iter().enumerate() {
                    if !need[c] {
                        continue;
                    }
                    let row = &mut self.rbar[l * m + rg.start..l * m + rg.end];
                    row.fill(0.0);
                    for k in 0..s {
                        let gv = g[l * s + k];
                        if gv != 0.0 {
                            axpy(gv, &yhat[k * m + rg.start..k * m + rg.end], row);
                        }
                    }
                    for (i, p) in basis.writes.iter().enumerate() {
                        let sv = 0.5 * self.s_mat[p.row * r + l];
                        if sv != 0.0 && p.comp == c {
                            axpy(sv, tab.ubar(e, i, p.v.len()), row);
                        }
                    }
                }
            }
        }
    }
}

/// The covariance recursion in the real modal basis by sub-blocks, with its buffers (allocated
/// once). Results are bit-identical for any number of threads: each sub-block's update is the
/// same arithmetic whichever thread does it, and the shared quantities of a step are formed
/// from the same data in every thread.
#[derive(Debug, Clone)]
pub struct BlockRecursion<'a> {
    basis: &'a RealBasis,
    /// Noise variance per step `2π S₀ / Δt`.
    pub q: f64,
    subs: Vec<Sub>,
    tab: FrameTable,
    /// Every component (one thread takes `R̄` on all).
    every_comp: Vec<bool>,
    lane: Lane,
    /// The reads `Ŷ` and the look-ahead `Ŷ'` (row-major `2s × m`) of the present step, and the
    /// buffer the next are accumulated in.
    yhat: Vec<f64>,
    ynext: Vec<f64>,
    since_anchor: usize,
    anchor_every: usize,
    steps: u64,
    /// Whether the look-ahead reads are up to date (lone steps leave them out).
    look_valid: bool,
}

/// How [`BlockRecursion::run_until`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunUntil {
    /// At its end step.
    Finished,
    /// Where `pause` asked it to.
    Paused,
    /// Stopped (`stop` raised, or a thread panicked); the recursion is not to be used again.
    Stopped,
}

/// Which sub-blocks, reads and buffers a step touches: the shared state of the two threads of
/// [`BlockRecursion::run`], behind raw pointers whose use the barriers order.
struct Shared {
    subs: *mut Sub,
    n_subs: usize,
    yhat: *mut f64,
    ynext: *mut f64,
    len: usize,
}

// SAFETY: the threads of `run` write disjoint sub-blocks and disjoint ranges of `ynext`, and
// read `yhat` (and, at output steps, the main thread reads everything) only between barriers.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// A spinning barrier for two threads stepping together (a step is tens of microseconds, a
/// sleeping barrier's wake-up is as long); `abort` releases a thread whose partner stopped.
struct SpinBarrier {
    arrived: std::sync::atomic::AtomicUsize,
    generation: std::sync::atomic::AtomicUsize,
    abort: std::sync::atomic::AtomicBool,
    n: usize,
}

impl SpinBarrier {
    fn new(n: usize) -> Self {
        Self {
            arrived: 0.into(),
            generation: 0.into(),
            abort: false.into(),
            n,
        }
    }

    /// Waits for every thread; `false` if the run was aborted.
    fn wait(&self) -> bool {
        use std::sync::atomic::Ordering::{AcqRel, Acquire, Relaxed, Release};
        let generation = self.generation.load(Acquire);
        if self.arrived.fetch_add(1, AcqRel) + 1 == self.n {
            self.arrived.store(0, Relaxed);
            self.generation.fetch_add(1, Release);
        } else {
            let mut spins = 0u32;
            while self.generation.load(Acquire) == generation {
                if self.abort.load(Relaxed) {
                    return false;
                }
                spins = spins.wrapping_add(1);
                if spins.is_multiple_of(4096) {
                    std::thread::yield_now();
                } else {
                    std::hint::spin_loop();
                }
            }
        }
        !self.abort.load(Relaxed)
    }
}

impl<'a> BlockRecursion<'a> {
    /// `P₀ = 0` with noise intensity `s0`; `outputs` the real output maps the run will read
    /// (they decide which sub-blocks are kept).
    pub fn new(basis: &'a RealBasis, dt: f64, s0: f64, outputs: &[Vec<f64>]) -> Self {
        let m = basis.m;
        let subs = kept_pairs(basis, outputs)
            .into_iter()
            .map(|(a, b, mult)| {
                let (rows, cols) = (basis.comps[a].clone(), basis.comps[b].clone());
                let m = basis.m;
                let reads = (0..basis.s)
                    .filter(|&k| {
                        rows.end <= basis.core_end
                            && basis.w[k * m + rows.start..k * m + rows.end]
                                .iter()
                                .any(|&x| x != 0.0)
                    })
                    .collect();
                Sub {
                    reads,
                    z: vec![0.0; rows.len() * cols.len()],
                    rows,
                    cols,
                    rcomp: a,
                    ccomp: b,
                    mult,
                }
            })
            .collect();
        let anchor_every =
            super::discrete::anchor_interval(&basis.lambda, MAX_FRAME_GROWTH, MAX_ANCHOR_EVERY);
        let q = 2.0 * std::f64::consts::PI * s0 / dt;
        Self {
            basis,
            q,
            subs,
            tab: FrameTable::new(basis, q, anchor_every + 1),
            every_comp: vec![true; basis.comps.len()],
            lane: Lane::new(basis),
            yhat: vec![0.0; 2 * basis.s * m],
            ynext: vec![0.0; 2 * basis.s * m],
            since_anchor: 0,
            anchor_every,
            steps: 0,
            look_valid: true,
        }
    }

    /// Steps between anchorings of the rotating frame.
    pub fn anchor_every(&self) -> usize {
        self.anchor_every
    }

    /// Sets the steps between anchorings (at least 1; for tests of the frame). Takes effect
    /// from the present frame on.
    pub fn set_anchor_every(&mut self, k: usize) {
        self.anchor_every = k.max(1);
        if self.anchor_every + 1 > self.tab.e_max {
            self.tab = FrameTable::new(self.basis, self.q, self.anchor_every + 1);
        }
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The kept sub-blocks as (row component, column component).
    pub fn kept(&self) -> Vec<(usize, usize)> {
        self.subs.iter().map(|s| (s.rcomp, s.ccomp)).collect()
    }

    /// One step `P ← Φ P Φᵀ + q c cᵀ` with the time-varying Jacobian `g` (row-major `r × s`,
    /// without its constant part), on this thread: a lone step, without the look-ahead (a
    /// following [`Self::run`] starts with one step to gather it).
    pub fn step(&mut self, g: &[f64]) {
        let gl = g.len();
        self.lane.g[..gl].copy_from_slice(g);
        let due = self.since_anchor + 1 >= self.anchor_every;
        let pass = Pass {
            basis: self.basis,
            tab: &self.tab,
            e: self.since_anchor,
            len: 1,
            need: &self.every_comp,
            first: self.steps == 0,
            due,
            look: false,
        };
        let subs = self.subs.iter_mut();
        pass.run(&mut self.lane, &self.yhat, &mut self.ynext, subs);
        std::mem::swap(&mut self.yhat, &mut self.ynext);
        self.look_valid = false;
        self.steps += 1;
        self.since_anchor = if due { 0 } else { self.since_anchor + 1 };
    }

    /// `n` steps, the time-varying Jacobian of step `i` written by `g_of(i, g)` (called on
    /// every thread, so it must give the same `g` each time), on up to two threads (`threads`).
    /// The steps are taken two at a time (one pass over `Z` for both, docs/model.md §19 "Pairs
    /// of steps"), one at a time before an output step and at an anchoring; the sub-blocks are
    /// shared out by their cost, and the threads meet at a barrier after every pass. Before
    /// step `i` when `is_output(i)` (and after the last), `out(i, view)` is called on this
    /// thread with every sub-block up to date. Stops early, returning `false`, when `stop` is
    /// raised. The step indices are counted from the recursion's present step.
    pub fn run(
        &mut self,
        n: u64,
        threads: usize,
        g_of: &(dyn Fn(u64, &mut [f64]) + Sync),
        is_output: &(dyn Fn(u64) -> bool + Sync),
        out: &mut dyn FnMut(u64, &CovView<'_>),
        stop: &std::sync::atomic::AtomicBool,
    ) -> bool {
        let s0 = self.steps;
        let end = self.run_until(
            s0 + n,
            threads,
            &|i, g| g_of(i - s0, g),
            &|i| is_output(i - s0),
            &mut |i, view| out(i - s0, view),
            stop,
            &|_| false,
        );
        end == RunUntil::Finished
    }

    /// [`Self::run`] up to step `end`, with the step indices counted from the start of the
    /// recursion, on one thread that can be paused: before every pass (at step `i`) `pause(i)`
    /// is asked, and `true` ends the call there ([`RunUntil::Paused`]), the recursion at step
    /// `i` with its look-ahead gathered. The passes do not depend on where the calls start or
    /// pause (a pass is the same whichever call takes it: its length follows from `i`, `end`
    /// and the anchoring alone), so a run paused and taken up again with the same `end`, on
    /// any number of threads, gives the bits of one uninterrupted run. Pausing is for one
    /// thread only: with two, `pause` is not asked.
    #[allow(clippy::too_many_arguments)]
    pub fn run_until(
        &mut self,
        end: u64,
        threads: usize,
        g_of: &(dyn Fn(u64, &mut [f64]) + Sync),
        is_output: &(dyn Fn(u64) -> bool + Sync),
        out: &mut dyn FnMut(u64, &CovView<'_>),
        stop: &std::sync::atomic::AtomicBool,
        pause: &dyn Fn(u64) -> bool,
    ) -> RunUntil {
        use std::sync::atomic::Ordering::Relaxed;
        let n = end;
        let two = threads >= 2 && self.subs.len() >= 2;
        let ncomp = self.basis.comps.len();
        // Share the sub-blocks out: largest first to the less loaded thread.
        let mut owner = vec![0usize; self.subs.len()];
        if two {
            let mut order: Vec<usize> = (0..self.subs.len()).collect();
            order.sort_by_key(|&i| std::cmp::Reverse(self.subs[i].cost(self.basis)));
            let mut load = [0usize; 2];
            for i in order {
                let t = usize::from(load[1] < load[0]);
                owner[i] = t;
                load[t] += self.subs[i].cost(self.basis);
            }
        }
        // The components each thread takes R̄ on: its sub-blocks' and the reads'.
        let mut need = [vec![false; ncomp], vec![false; ncomp]];
        for (sub, &t) in self.subs.iter().zip(&owner) {
            need[t][sub.rcomp] = true;
            need[t][sub.ccomp] = true;
        }
        for nd in need.iter_mut() {
            for &c in &self.basis.read_comp {
                nd[c] = true;
            }
        }
        let shared = Shared {
            subs: self.subs.as_mut_ptr(),
            n_subs: self.subs.len(),
            yhat: self.yhat.as_mut_ptr(),
            ynext: self.ynext.as_mut_ptr(),
            len: self.yhat.len(),
        };
        let (basis, tab, anchor_every) = (self.basis, &self.tab, self.anchor_every);
        let (since0, steps0) = (self.since_anchor, self.steps);
        let gl = basis.r * basis.s;
        // Two steps in a pass unless the first is an anchoring or the second an output step (or
        // the look-ahead is stale after lone steps: then one step first, which gathers it).
        let look0 = self.look_valid;
        let len_at = |i: u64, since: usize| -> usize {
            if (i > steps0 || look0) && i + 1 < n && since + 1 < anchor_every && !is_output(i + 1) {
                2
            } else {
                1
            }
        };
        // One thread's share of the pass from step `i`; `flip` selects which buffer holds the
        // present reads. Returns the frame's exponent after it.
        let work = |lane: &mut Lane, who: usize, i: u64, len: usize, since: usize, flip: bool| {
            for j in 0..len {
                g_of(i + j as u64, &mut lane.g[j * gl..(j + 1) * gl]);
            }
            let due = since + len >= anchor_every;
            let pass = Pass {
                basis,
                tab,
                e: since,
                len,
                need: &need[who],
                first: i == 0,
                due,
                look: true,
            };
            let sh = &shared;
            // SAFETY: between barriers the present reads are only read, each thread writes the
            // sub-blocks it owns and their ranges of the next reads.
            let (cur, nxt) = if flip {
                (sh.ynext, sh.yhat)
            } else {
                (sh.yhat, sh.ynext)
            };
            let yhat = unsafe { std::slice::from_raw_parts(cur, sh.len) };
            let ynext = unsafe { std::slice::from_raw_parts_mut(nxt, sh.len) };
            let mine = (0..sh.n_subs)
                .filter(|&k| owner[k] == who)
                .map(|k| unsafe { &mut *sh.subs.add(k) });
            pass.run(lane, yhat, ynext, mine);
            if due { 0 } else { since + len }
        };
        let barrier = SpinBarrier::new(2);
        let mut finished = true;
        let mut main_lane = self.lane.clone();
        let (mut since_end, mut passes) = (since0, 0u64);
        let mut paused_at = None;
        /// Releases the other thread when this one unwinds.
        struct AbortOnUnwind<'b>(&'b SpinBarrier);
        impl Drop for AbortOnUnwind<'_> {
            fn drop(&mut self) {
                if std::thread::panicking() {
                    self.0.abort.store(true, Relaxed);
                }
            }
        }
        std::thread::scope(|scope| {
            let worker = two.then(|| {
                let mut lane = self.lane.clone();
                let (barrier, work, len_at) = (&barrier, &work, &len_at);
                scope.spawn(move || {
                    let _guard = AbortOnUnwind(barrier);
                    let (mut i, mut since, mut pass) = (steps0, since0, 0u64);
                    while i < n {
                        // At an output step the main thread reads every sub-block first.
                        if is_output(i) && !barrier.wait() {
                            return;
                        }
                        let len = len_at(i, since);
                        since = work(&mut lane, 1, i, len, since, pass % 2 == 1);
                        if !barrier.wait() {
                            return;
                        }
                        i += len as u64;
                        pass += 1;
                    }
                })
            });
            let _guard = AbortOnUnwind(&barrier);
            let (mut i, mut since) = (steps0, since0);
            while i < n {
                if stop.load(Relaxed) {
                    finished = false;
                    barrier.abort.store(true, Relaxed);
                    break;
                }
                if !two && pause(i) {
                    paused_at = Some(i);
                    break;
                }
                if is_output(i) {
                    // The worker waits at the barrier: every sub-block is up to date and only
                    // read here.
                    let subs = unsafe { std::slice::from_raw_parts(shared.subs, shared.n_subs) };
                    out(
                        i,
                        &CovView {
                            basis,
                            subs,
                            pw: tab.pw(basis.m, since),
                        },
                    );
                    if two && !barrier.wait() {
                        finished = false;
                        break;
                    }
                }
                let len = len_at(i, since);
                since = work(&mut main_lane, 0, i, len, since, passes % 2 == 1);
                if two && !barrier.wait() {
                    finished = false;
                    break;
                }
                i += len as u64;
                passes += 1;
            }
            since_end = since;
            if let Some(w) = worker
                && w.join().is_err()
            {
                finished = false;
            }
        });
        if !finished {
            return RunUntil::Stopped;
        }
        if passes % 2 == 1 {
            std::mem::swap(&mut self.yhat, &mut self.ynext);
        }
        self.lane = main_lane;
        // A run that took no pass leaves the look-ahead as it found it.
        self.look_valid = self.look_valid || passes > 0;
        self.since_anchor = since_end;
        if let Some(i) = paused_at {
            self.steps = i;
            return RunUntil::Paused;
        }
        self.steps = n.max(steps0);
        if is_output(n) {
            out(n, &self.view());
        }
        RunUntil::Finished
    }

    /// A read-only view for variances.
    pub fn view(&self) -> CovView<'_> {
        CovView {
            basis: self.basis,
            subs: &self.subs,
            pw: self.tab.pw(self.basis.m, self.since_anchor),
        }
    }

    /// The variance `hᵀ X h` of an output with real map `h` (from [`RealBasis::project_output`]);
    /// `scratch` of length `m`.
    pub fn variance(&self, h: &[f64], scratch: &mut [f64]) -> f64 {
        self.view().variance(h, scratch)
    }
}

/// A read-only view of the sub-blocks and the frame: what a variance needs.
pub struct CovView<'r> {
    basis: &'r RealBasis,
    subs: &'r [Sub],
    pw: &'r [c64],
}

impl CovView<'_> {
    /// The variance `hᵀ X h` of an output with real map `h` (from
    /// [`RealBasis::project_output`]); `scratch` of length `m`.
    pub fn variance(&self, h: &[f64], scratch: &mut [f64]) -> f64 {
        struct Op<'r, 'v> {
            view: &'r CovView<'v>,
            h: &'r [f64],
            scratch: &'r mut [f64],
        }
        impl pulp::WithSimd for Op<'_, '_> {
            type Output = f64;
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, simd: S) -> f64 {
                let v = self.view;
                let bs = v.basis;
                self.scratch.copy_from_slice(self.h);
                // ĥ = Λᵉᵀ h, i.e. the row functional hᵀ Λᵉ.
                bs.row_times_power(self.scratch, 0..bs.m, v.pw);
                let hs = &*self.scratch;
                let mut total = 0.0;
                for sub in v.subs {
                    let hc = &hs[sub.cols.clone()];
                    let hr = &hs[sub.rows.clone()];
                    if hc.iter().all(|&x| x == 0.0) || hr.iter().all(|&x| x == 0.0) {
                        continue;
                    }
                    let nj = sub.cols.len();
                    let mut part = 0.0;
                    for (row, &hi) in sub.z.chunks(nj).zip(hr) {
                        if hi != 0.0 {
                            part += hi * dot_simd(simd, row, hc);
                        }
                    }
                    total += sub.mult * part;
                }
                total.max(0.0)
            }
        }
        pulp::Arch::new().dispatch(Op {
            view: self,
            h,
            scratch,
        })
    }
}

/// One thread's working state of a pass: the quantities of its one or two steps, the second
/// step's reads, and the Jacobians.
#[derive(Debug, Clone)]
struct Lane {
    frames: [Frame; 2],
    /// `Ŷ` of the second step of a pair (`s × m`).
    ymid: Vec<f64>,
    /// `G` of the pass' steps (row-major `r × s` each).
    g: Vec<f64>,
}

impl Lane {
    fn new(basis: &RealBasis) -> Self {
        Self {
            frames: [Frame::new(basis), Frame::new(basis)],
            ymid: vec![0.0; basis.s * basis.m],
            g: vec![0.0; 2 * basis.r * basis.s],
        }
    }
}

/// One pass of one or two steps over the given sub-blocks (docs/model.md §19 "Pairs of
/// steps"). The reads come in two sets of `s` rows: `Ŷ_i = Ŵ(e) Z_i` and the look-ahead
/// `Ŷ'_{i+1} = Ŵ(e+1) Z_i`. The second step's reads are the look-ahead plus the first step's
/// terms seen through `Ŵ(e+1)`, so both steps' terms are known before the pass, which adds them
/// and gathers the next two sets of reads in one sweep over `Z`.
struct Pass<'r> {
    basis: &'r RealBasis,
    tab: &'r FrameTable,
    /// The frame's exponent at the first step.
    e: usize,
    /// Steps in the pass (1 or 2).
    len: usize,
    /// The components the given sub-blocks take `R̄` on (and the reads').
    need: &'r [bool],
    /// Whether the first step is the run's step 0.
    first: bool,
    /// Whether the frame is anchored after the pass.
    due: bool,
    /// Whether the pass gathers the look-ahead (a lone step, which no pair follows, need not).
    look: bool,
}

impl Pass<'_> {
    fn run<'s>(
        &self,
        lane: &mut Lane,
        yhat: &[f64],
        ynext: &mut [f64],
        subs: impl Iterator<Item = &'s mut Sub>,
    ) {
        struct Op<'p, 'r, 'y, I> {
            pass: &'p Pass<'r>,
            lane: &'y mut Lane,
            yhat: &'y [f64],
            ynext: &'y mut [f64],
            subs: I,
        }
        impl<'s, I: Iterator<Item = &'s mut Sub>> pulp::WithSimd for Op<'_, '_, '_, I> {
            type Output = ();
            #[inline(always)]
            fn with_simd<S: pulp::Simd>(self, simd: S) {
                let p = self.pass;
                let (bs, tab) = (p.basis, p.tab);
                let (m, s) = (bs.m, bs.s);
                let rs = bs.r * s;
                let lane = self.lane;
                let [f0, f1] = &mut lane.frames;
                f0.e = p.e;
                f0.prepare(simd, bs, tab, &lane.g[..rs], &self.yhat[..s * m], p.need);
                if p.len == 2 {
                    look_ahead(
                        simd,
                        bs,
                        tab,
                        f0,
                        p.first,
                        p.need,
                        &self.yhat[s * m..2 * s * m],
                        &mut lane.ymid,
                    );
                    f1.e = p.e + 1;
                    f1.prepare(simd, bs, tab, &lane.g[rs..2 * rs], &lane.ymid, p.need);
                }
                let frames = &lane.frames[..p.len];
                let end = tab.pw(m, p.e + p.len);
                for sub in self.subs {
                    update_sub(simd, bs, tab, frames, sub, p.first, p.look, self.ynext);
                    if p.due {
                        anchor_sub(bs, end, sub, p.look, self.ynext);
                    }
                }
            }
        }
        pulp::Arch::new().dispatch(Op {
            pass: self,
            lane,
            yhat,
            ynext,
            subs,
        });
    }
}

/// The second step's reads `Ŷ_{i+1} = Ŷ'_{i+1} + Ŵ(e+1) (Ū R̄ + R̄ᵀ Ūᵀ + q c̄ c̄ᵀ)` from the
/// look-ahead `ylook` and the first step's quantities `fr` (frame `e`), over the components in
/// `need`: `(Ŵ Ū) R̄` where a write lies in a read's component, `(Ŵ R̄ᵀ) Ūᵀ`, `(Ŵ c̄) q c̄ᵀ`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn look_ahead<S: pulp::Simd>(
    simd: S,
    bs: &RealBasis,
    tab: &FrameTable,
    fr: &Frame,
    first: bool,
    need: &[bool],
    ylook: &[f64],
    ymid: &mut [f64],
) {
    let (m, s, nc, e) = (bs.m, bs.s, bs.core_end, fr.e);
    for k in 0..s {
        for (c, rg) in bs.comps.iter().enumerate() {
            if need[c] {
                ymid[k * m + rg.start..k * m + rg.end]
                    .copy_from_slice(&ylook[k * m + rg.start..k * m + rg.end]);
            }
        }
    }
    let n_sources = tab.columns(bs, first);
    for k in 0..s {
        let ck = bs.read_comp[k];
        let rg = bs.comps[ck].clone();
        let wk = &tab.what(s, nc, e + 1, k)[rg.clone()];
        let yk = &mut ymid[k * m..(k + 1) * m];
        if fr.active {
            for (i, p) in bs.writes.iter().enumerate() {
                let u = tab.ubar(e, i, p.v.len());
                let rrow = &fr.rbar[p.row * m..(p.row + 1) * m];
                if p.comp == ck {
                    let cv = dot_simd(simd, wk, u);
                    for (c, rg2) in bs.comps.iter().enumerate() {
                        if need[c] {
                            axpy(cv, &rrow[rg2.clone()], &mut yk[rg2.clone()]);
                        }
                    }
                }
                if need[p.comp] {
                    let dv = dot_simd(simd, wk, &rrow[rg.clone()]);
                    axpy(dv, u, &mut yk[bs.comps[p.comp].clone()]);
                }
            }
        }
        let mut ev = 0.0;
        for i in 0..n_sources {
            let (p, c, _) = tab.column(bs, first, e, i);
            if p.comp == ck {
                ev += dot_simd(simd, wk, c);
            }
        }
        if ev != 0.0 {
            for i in 0..n_sources {
                let (p, _, qc) = tab.column(bs, first, e, i);
                if need[p.comp] {
                    axpy(ev, qc, &mut yk[bs.comps[p.comp].clone()]);
                }
            }
        }
    }
}

/// Adds the pass' terms (each step's in turn) to `sub` and accumulates its rows' share of the
/// next two sets of reads (its columns of the reads that lie in its row component).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn update_sub<S: pulp::Simd>(
    simd: S,
    bs: &RealBasis,
    tab: &FrameTable,
    frames: &[Frame],
    sub: &mut Sub,
    first: bool,
    look: bool,
    ynext: &mut [f64],
) {
    let (m, s, nc) = (bs.m, bs.s, bs.core_end);
    let (rc, cc) = (sub.rcomp, sub.ccomp);
    let (rr, cr) = (sub.rows.clone(), sub.cols.clone());
    let mut alpha: [&[f64]; MAX_TERMS] = [&[]; MAX_TERMS];
    let mut beta: [&[f64]; MAX_TERMS] = [&[]; MAX_TERMS];
    let mut nt = 0;
    for (j, fr) in frames.iter().enumerate() {
        let e = fr.e;
        let first = first && j == 0;
        if fr.active {
            for (i, p) in bs.writes.iter().enumerate() {
                let u = tab.ubar(e, i, p.v.len());
                if p.comp == rc {
                    assert!(nt < MAX_TERMS, "more terms than a sub-block update takes");
                    alpha[nt] = u;
                    beta[nt] = &fr.rbar[p.row * m + cr.start..p.row * m + cr.end];
                    nt += 1;
                }
                if p.comp == cc {
                    assert!(nt < MAX_TERMS, "more terms than a sub-block update takes");
                    alpha[nt] = &fr.rbar[p.row * m + rr.start..p.row * m + rr.end];
                    beta[nt] = u;
                    nt += 1;
                }
            }
        }
        // The step's noise column.
        let n_sources = tab.columns(bs, first);
        for ia in 0..n_sources {
            let (pa, _, qa) = tab.column(bs, first, e, ia);
            for ib in 0..n_sources {
                let (pb, cb, _) = tab.column(bs, first, e, ib);
                if pa.comp == rc && pb.comp == cc {
                    assert!(nt < MAX_TERMS, "more terms than a sub-block update takes");
                    alpha[nt] = qa;
                    beta[nt] = cb;
                    nt += 1;
                }
            }
        }
    }
    // Reads lying in the rows' component accumulate over these columns: the next reads with
    // Ŵ(e + len), the look-ahead with Ŵ(e + len + 1).
    let e_end = frames[0].e + frames.len();
    let mut wr: [&[f64]; MAX_READS] = [&[]; MAX_READS];
    let mut acc_at = [0usize; MAX_READS];
    let mut nr = 0;
    assert!(
        2 * sub.reads.len() <= MAX_READS,
        "more reads in a component than an update takes"
    );
    for set in 0..1 + usize::from(look) {
        for &k in &sub.reads {
            wr[nr] = &tab.what(s, nc, e_end + set, k)[rr.start..rr.end];
            acc_at[nr] = (set * s + k) * m + cr.start;
            nr += 1;
        }
    }
    let mut accs: [&mut [f64]; MAX_READS] = Default::default();
    {
        let mut rest: &mut [f64] = ynext;
        let mut offset = 0;
        for (slot, &at) in accs.iter_mut().zip(&acc_at[..nr]) {
            let (_, tail) = rest.split_at_mut(at - offset);
            let (mine, tail2) = tail.split_at_mut(cr.len());
            *slot = mine;
            rest = tail2;
            offset = at + cr.len();
        }
    }
    let nj = cr.len();
    sub_dispatch(
        simd,
        &mut sub.z,
        nj,
        0..rr.len(),
        0..nj,
        &alpha[..nt],
        &beta[..nt],
        &wr[..nr],
        &mut accs[..nr],
    );
}

/// `Z ← Λᵉ Z Λᵉᵀ` on one sub-block, and `Ŷ ← Ŷ Λᵉᵀ` on its columns of the next two sets of
/// reads.
#[inline(always)]
fn anchor_sub(bs: &RealBasis, pw: &[c64], sub: &mut Sub, look: bool, ynext: &mut [f64]) {
    anchor_block(bs, pw, &sub.rows, &sub.cols, &mut sub.z);
    let (m, s) = (bs.m, bs.s);
    for set in 0..1 + usize::from(look) {
        for &k in &sub.reads {
            let at = (set * s + k) * m;
            let row = &mut ynext[at + sub.cols.start..at + sub.cols.end];
            bs.row_times_power_t(row, sub.cols.clone(), pw);
        }
    }
}

/// `Z ← Λᵉ Z Λᵉᵀ` on a block with the given global row and column ranges: each row times
/// `Λᵉᵀ` as `z'_j = a_j z_j + b⁺_j z_{j+1} + b⁻_j z_{j−1}` (a pair's two coordinates mix, a real
/// one is scaled), then pairs of rows mixed by `Λᵉ`.
#[inline(always)]
fn anchor_block(
    bs: &RealBasis,
    pw: &[c64],
    rows: &Range<usize>,
    cols: &Range<usize>,
    z: &mut [f64],
) {
    let nj = cols.len();
    let (mut a, mut bp, mut bm) = (vec![0.0; bs.m], vec![0.0; bs.m], vec![0.0; bs.m]);
    power_coeffs(bs, pw, true, &mut a, &mut bp, &mut bm);
    let (a, bp, bm) = (&a[cols.clone()], &bp[cols.clone()], &bm[cols.clone()]);
    // The row with a zero on either side, so the shifted reads stay inside.
    let mut tmp = vec![0.0; nj + 2];
    for row in z.chunks_mut(nj) {
        tmp[1..=nj].copy_from_slice(row);
        let (mid, up, down) = (&tmp[1..=nj], &tmp[2..nj + 2], &tmp[..nj]);
        for k in 0..nj {
            row[k] = bm[k].mul_add(down[k], bp[k].mul_add(up[k], a[k] * mid[k]));
        }
    }
    let mut i = rows.start;
    while i < rows.end {
        let p = pw[i];
        let k = i - rows.start;
        if bs.pair_start[i] {
            let (top, bot) = z[k * nj..(k + 2) * nj].split_at_mut(nj);
            for (x, y) in top.iter_mut().zip(bot.iter_mut()) {
                let (u, v) = (*x, *y);
                *x = p.im.mul_add(v, p.re * u);
                *y = p.re.mul_add(v, -p.im * u);
            }
            i += 2;
        } else {
            for x in &mut z[k * nj..(k + 1) * nj] {
                *x *= p.re;
            }
            i += 1;
        }
    }
}

/// The checks every sub-block kernel makes before its raw loops (`z` holds the rows and columns,
/// one `α`, `β` per term and one `ŵ`, accumulator per read, each long enough), and the
/// pointers the loops read through.
struct KernelPointers<const T: usize, const R: usize> {
    ap: [*const f64; T],
    bp: [*const f64; T],
    wp: [*const f64; R],
    cp: [*mut f64; R],
}

impl<const T: usize, const R: usize> KernelPointers<T, R> {
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn checked(
        z: &[f64],
        nj: usize,
        rows: &Range<usize>,
        cols: &Range<usize>,
        alpha: &[&[f64]],
        beta: &[&[f64]],
        w: &[&[f64]],
        acc: &mut [&mut [f64]],
    ) -> Self {
        let (nr, nc) = (rows.len(), cols.len());
        assert!(rows.end.saturating_sub(1) * nj + cols.end <= z.len() && cols.end <= nj);
        assert!(alpha.len() == T && beta.len() == T && w.len() == R && acc.len() == R);
        assert!(alpha.iter().all(|a| a.len() >= nr) && beta.iter().all(|b| b.len() >= nc));
        assert!(w.iter().all(|a| a.len() >= nr) && acc.iter().all(|b| b.len() >= nc));
        let mut it = acc.iter_mut();
        Self {
            ap: std::array::from_fn(|t| alpha[t].as_ptr()),
            bp: std::array::from_fn(|t| beta[t].as_ptr()),
            wp: std::array::from_fn(|k| w[k].as_ptr()),
            cp: std::array::from_fn(|_| it.next().expect("one accumulator per read").as_mut_ptr()),
        }
    }
}

/// One sub-block's update with its fused reads: `z_i += Σ_t α_t[i] β_t` for each row `i`
/// (the terms added in order), then `acc_k = Σ_i ŵ_k[i] z_i` (rows in order, from `+0` in the
/// registers: the accumulators are written, not read, so they need no clearing beforehand). The columns are
/// taken three vectors at a time (two when the terms and reads need the registers) down all the
/// rows, so `β` and the read accumulators stay in registers; each entry is loaded and stored
/// once.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sub_block<S: pulp::Simd, const T: usize, const R: usize>(
    simd: S,
    z: &mut [f64],
    nj: usize,
    rows: Range<usize>,
    cols: Range<usize>,
    alpha: &[&[f64]],
    beta: &[&[f64]],
    w: &[&[f64]],
    acc: &mut [&mut [f64]],
) {
    let (nr, nc) = (rows.len(), cols.len());
    let KernelPointers { ap, bp, wp, cp } =
        KernelPointers::<T, R>::checked(z, nj, &rows, &cols, alpha, beta, w, acc);
    let lanes = std::mem::size_of::<S::f64s>() / std::mem::size_of::<f64>();
    let zp = z.as_mut_ptr();
    // SAFETY: every pointer below stays inside the slices checked above: rows
    // `rows.start + ii < rows.end`, columns `cols.start + c + j < cols.end` (the vector chunks
    // end at or before `nc`), `α`, `ŵ` indexed by `ii < nr`, `β`, `acc` by columns `< nc`.
    unsafe {
        let ld = |p: *const f64| std::ptr::read_unaligned(p as *const S::f64s);
        let st = |p: *mut f64, v: S::f64s| std::ptr::write_unaligned(p as *mut S::f64s, v);
        let mut c = 0;
        // V vectors of columns at a time: three when the terms and reads leave the registers
        // for it (16 vector registers: 3T + 3R + 3 + 1), two when 2T + 2R + 2 + 1 fit, else
        // one.
        macro_rules! chunks {
            ($v:literal) => {
                while c + $v * lanes <= nc {
                    let bt: [[S::f64s; $v]; T] =
                        std::array::from_fn(|t| std::array::from_fn(|j| ld(bp[t].add(c + j * lanes))));
                    let mut ak: [[S::f64s; $v]; R] = [[simd.splat_f64s(0.0); $v]; R];
                    let mut p = zp.add(rows.start * nj + cols.start + c);
                    for ii in 0..nr {
                        let mut zv: [S::f64s; $v] = std::array::from_fn(|j| ld(p.add(j * lanes)));
                        for t in 0..T {
                            let a = simd.splat_f64s(*ap[t].add(ii));
                            for j in 0..$v {
                                zv[j] = simd.mul_add_f64s(a, bt[t][j], zv[j]);
                            }
                        }
                        for j in 0..$v {
                            st(p.add(j * lanes), zv[j]);
                        }
                        for k in 0..R {
                            let wv = simd.splat_f64s(*wp[k].add(ii));
                            for j in 0..$v {
                                ak[k][j] = simd.mul_add_f64s(wv, zv[j], ak[k][j]);
                            }
                        }
                        p = p.add(nj);
                    }
                    for k in 0..R {
                        for j in 0..$v {
                            st(cp[k].add(c + j * lanes), ak[k][j]);
                        }
                    }
                    c += $v * lanes;
                }
            };
        }
        if T + R <= 4 {
            chunks!(3);
        }
        if T + R <= 6 {
            chunks!(2);
        }
        while c + lanes <= nc {
            let bt: [S::f64s; T] = std::array::from_fn(|t| ld(bp[t].add(c)));
            let mut ak: [S::f64s; R] = [simd.splat_f64s(0.0); R];
            for ii in 0..nr {
                let p = zp.add((rows.start + ii) * nj + cols.start + c);
                let mut z0 = ld(p);
                for t in 0..T {
                    z0 = simd.mul_add_f64s(simd.splat_f64s(*ap[t].add(ii)), bt[t], z0);
                }
                st(p, z0);
                for k in 0..R {
                    ak[k] = simd.mul_add_f64s(simd.splat_f64s(*wp[k].add(ii)), z0, ak[k]);
                }
            }
            for k in 0..R {
                st(cp[k].add(c), ak[k]);
            }
            c += lanes;
        }
        while c < nc {
            let bt: [f64; T] = std::array::from_fn(|t| *bp[t].add(c));
            let mut ak: [f64; R] = [0.0; R];
            for ii in 0..nr {
                let p = zp.add((rows.start + ii) * nj + cols.start + c);
                let mut v = *p;
                for t in 0..T {
                    v = (*ap[t].add(ii)).mul_add(bt[t], v);
                }
                *p = v;
                for k in 0..R {
                    ak[k] = (*wp[k].add(ii)).mul_add(v, ak[k]);
                }
            }
            for k in 0..R {
                *cp[k].add(c) = ak[k];
            }
            c += 1;
        }
    }
}

/// [`sub_block`] for the term and read counts that occur; row by row otherwise (the same sums).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sub_dispatch<S: pulp::Simd>(
    simd: S,
    z: &mut [f64],
    nj: usize,
    rows: Range<usize>,
    cols: Range<usize>,
    alpha: &[&[f64]],
    beta: &[&[f64]],
    w: &[&[f64]],
    acc: &mut [&mut [f64]],
) {
    let wide = wide_kernel();
    macro_rules! arms {
        ($(($t:literal, $r:literal)),*) => {
            match (alpha.len(), w.len()) {
                $(($t, $r) => {
                    #[cfg(target_arch = "x86_64")]
                    if wide {
                        avx512::sub_block::<$t, $r>(z, nj, rows, cols, alpha, beta, w, acc);
                        return;
                    }
                    let _ = wide;
                    sub_block::<S, $t, $r>(simd, z, nj, rows, cols, alpha, beta, w, acc)
                })*
                _ => {
                    for ak in acc.iter_mut() {
                        ak[..cols.len()].fill(0.0);
                    }
                    for (ii, i) in rows.enumerate() {
                        let row = &mut z[i * nj + cols.start..i * nj + cols.end];
                        for c in 0..row.len() {
                            let mut v = row[c];
                            for (a, b) in alpha.iter().zip(beta) {
                                v = a[ii].mul_add(b[c], v);
                            }
                            row[c] = v;
                            for (wk, ak) in w.iter().zip(acc.iter_mut()) {
                                ak[c] = wk[ii].mul_add(v, ak[c]);
                            }
                        }
                    }
                }
            }
        };
    }
    arms!(
        (0, 0),
        (0, 2),
        (0, 4),
        (1, 0),
        (1, 2),
        (1, 4),
        (2, 0),
        (2, 2),
        (2, 4),
        (3, 0),
        (3, 2),
        (3, 4),
        (4, 0),
        (4, 2),
        (4, 4),
        (5, 0),
        (5, 2),
        (5, 4),
        (6, 0),
        (6, 2),
        (6, 4)
    )
}

/// The coefficients `a`, `u`, `d` of a frame power `λᵖ = c + id` for [`three_term`]: the row
/// form `x Λᵖ` mixes a pair `(x, y)` into `(c x − d y, d x + c y)`, the transposed form (`x Λᵖᵀ`,
/// or `Λᵖ` on a column) into `(c x + d y, −d x + c y)`; a real coordinate is scaled by `c`.
/// Over the length of `a`.
#[inline(always)]
fn power_coeffs(
    bs: &RealBasis,
    pw: &[c64],
    transpose: bool,
    a: &mut [f64],
    u: &mut [f64],
    d: &mut [f64],
) {
    let sign = if transpose { 1.0 } else { -1.0 };
    for (((((a, u), dn), p), mx), my) in a
        .iter_mut()
        .zip(u.iter_mut())
        .zip(d.iter_mut())
        .zip(pw)
        .zip(&bs.px)
        .zip(&bs.py)
    {
        *a = p.re;
        *u = sign * p.im * mx;
        *dn = -sign * p.im * my;
    }
}

/// `out_j = d_j x_{j−1} + a_j x_j + u_j x_{j+1}` (zero beyond the ends), through `tmp` (at least
/// `x.len() + 2`): a frame power on a row or a column, with the pairs' mixing in `u`, `d`.
#[inline(always)]
fn three_term(out: &mut [f64], x: &[f64], a: &[f64], u: &[f64], d: &[f64], tmp: &mut [f64]) {
    let n = x.len();
    tmp[0] = 0.0;
    tmp[n + 1] = 0.0;
    tmp[1..=n].copy_from_slice(x);
    let (mid, up, down) = (&tmp[1..=n], &tmp[2..n + 2], &tmp[..n]);
    for (((((o, a), u), d), x), (xu, xd)) in out[..n]
        .iter_mut()
        .zip(&a[..n])
        .zip(&u[..n])
        .zip(&d[..n])
        .zip(mid)
        .zip(up.iter().zip(down))
    {
        *o = d.mul_add(*xd, a.mul_add(*x, u * xu));
    }
}

/// `a · b` in whole vectors (summed lane-wise, then the lanes and the tail in a fixed order).
#[inline(always)]
fn dot_simd<S: pulp::Simd>(simd: S, a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (av, at) = S::as_simd_f64s(&a[..n]);
    let (bv, bt) = S::as_simd_f64s(&b[..n]);
    let nv = av.len();
    let (av, bv) = (&av[..nv], &bv[..nv]);
    let mut acc = simd.splat_f64s(0.0);
    for c in 0..nv {
        acc = simd.mul_add_f64s(av[c], bv[c], acc);
    }
    let mut s = simd.reduce_sum_f64s(acc);
    for (x, y) in at.iter().zip(bt) {
        s = x.mul_add(*y, s);
    }
    s
}

#[inline(always)]
fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (yv, xv) in y.iter_mut().zip(x) {
        *yv = a.mul_add(*xv, *yv);
    }
}

/// Whether the sub-block kernel runs in AVX-512 (detected once; `DRILLSIM_NO_AVX512` turns it
/// off). Its sums are the same fused multiply–adds in the same order as the AVX2 and scalar
/// kernels', so the results are bit-identical either way.
fn wide_kernel() -> bool {
    static WIDE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *WIDE.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx512f")
                && std::env::var_os("DRILLSIM_NO_AVX512").is_none()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    })
}

/// The sub-block kernel in AVX-512: 32 vector registers hold two vectors of columns of every
/// term's `β` and every read's accumulator, and the broadcasts of `α` and `ŵ` fold into the
/// multiply–adds, so a pair of steps (four terms and four reads) takes about a third of the
/// instructions of the AVX2 kernel per multiply–add.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;
    use std::ops::Range;

    /// [`super::sub_block`] in AVX-512 (the same sums in the same order).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn sub_block<const T: usize, const R: usize>(
        z: &mut [f64],
        nj: usize,
        rows: Range<usize>,
        cols: Range<usize>,
        alpha: &[&[f64]],
        beta: &[&[f64]],
        w: &[&[f64]],
        acc: &mut [&mut [f64]],
    ) {
        let (nr, nc) = (rows.len(), cols.len());
        assert!(std::arch::is_x86_feature_detected!("avx512f"));
        let super::KernelPointers { ap, bp, wp, cp } =
            super::KernelPointers::<T, R>::checked(z, nj, &rows, &cols, alpha, beta, w, acc);
        let z0 = z.as_mut_ptr();
        // SAFETY: AVX-512F is present (checked above); every access stays inside the slices
        // checked above (rows `< nr`, columns `< nc`, the last chunk masked to them).
        unsafe {
            let base = z0.add(rows.start * nj + cols.start);
            let mut c = 0;
            // Three vectors where 3T + 3R + 3 + 1 registers fit in 32, else two.
            if T + R <= 9 {
                while c + 24 <= nc {
                    chunk::<T, R, 3>(base, nj, nr, c, [0xff; 3], &ap, &bp, &wp, &cp);
                    c += 24;
                }
            }
            while c + 16 <= nc {
                chunk::<T, R, 2>(base, nj, nr, c, [0xff, 0xff], &ap, &bp, &wp, &cp);
                c += 16;
            }
            while c < nc {
                let rem = (nc - c).min(8);
                let mask = if rem == 8 { 0xff } else { (1u8 << rem) - 1 };
                chunk::<T, R, 1>(base, nj, nr, c, [mask], &ap, &bp, &wp, &cp);
                c += rem;
            }
        }
    }

    /// `V` vectors of columns from `c` down all `nr` rows, the lanes masked by `masks`.
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn chunk<const T: usize, const R: usize, const V: usize>(
        base: *mut f64,
        nj: usize,
        nr: usize,
        c: usize,
        masks: [u8; V],
        ap: &[*const f64; T],
        bp: &[*const f64; T],
        wp: &[*const f64; R],
        cp: &[*mut f64; R],
    ) {
        unsafe {
            let ld = |p: *const f64, v: usize| _mm512_maskz_loadu_pd(masks[v], p.add(c + 8 * v));
            let bt: [[__m512d; V]; T] =
                std::array::from_fn(|t| std::array::from_fn(|v| ld(bp[t], v)));
            let mut ak: [[__m512d; V]; R] = [[_mm512_setzero_pd(); V]; R];
            let mut p = base.add(c);
            for ii in 0..nr {
                let mut zv: [__m512d; V] =
                    std::array::from_fn(|v| _mm512_maskz_loadu_pd(masks[v], p.add(8 * v)));
                for t in 0..T {
                    let a = _mm512_set1_pd(*ap[t].add(ii));
                    for v in 0..V {
                        zv[v] = _mm512_fmadd_pd(a, bt[t][v], zv[v]);
                    }
                }
                for v in 0..V {
                    _mm512_mask_storeu_pd(p.add(8 * v), masks[v], zv[v]);
                }
                for k in 0..R {
                    let wv = _mm512_set1_pd(*wp[k].add(ii));
                    for v in 0..V {
                        ak[k][v] = _mm512_fmadd_pd(wv, zv[v], ak[k][v]);
                    }
                }
                p = p.add(nj);
            }
            for k in 0..R {
                for v in 0..V {
                    _mm512_mask_storeu_pd(cp[k].add(c + 8 * v), masks[v], ak[k][v]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sub-block kernels against the loop that defines them (each entry: its terms added in
    /// order by fused multiply–adds, then each read's accumulator by one more): the AVX2 kernel
    /// and, where the machine has it, the AVX-512 kernel, bit for bit, for every term and read
    /// count the dispatch lists and column counts that leave every tail.
    #[test]
    fn kernels_match_the_defining_loop_bit_for_bit() {
        let mut seed = 11u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let wide = cfg!(target_arch = "x86_64") && std::arch::is_x86_feature_detected!("avx512f");
        for &(t, r) in &[(0, 0), (2, 4), (3, 2), (4, 4), (6, 4), (4, 0), (1, 2)] {
            for &(nr, nc, nj) in &[(7, 5, 9), (13, 37, 40), (5, 96, 96), (3, 17, 20)] {
                let z0: Vec<f64> = (0..(nr + 1) * nj).map(|_| rnd()).collect();
                let alpha: Vec<Vec<f64>> =
                    (0..t).map(|_| (0..nr).map(|_| rnd()).collect()).collect();
                let beta: Vec<Vec<f64>> =
                    (0..t).map(|_| (0..nc).map(|_| rnd()).collect()).collect();
                let w: Vec<Vec<f64>> = (0..r).map(|_| (0..nr).map(|_| rnd()).collect()).collect();
                let acc0: Vec<Vec<f64>> =
                    (0..r).map(|_| (0..nc).map(|_| rnd()).collect()).collect();
                // Rows 1..=nr, columns 2..2+nc of a wider block.
                let (rows, cols) = (1..nr + 1, 2..2 + nc.min(nj - 2));
                let nc = cols.len();
                let mut want = z0.clone();
                // The kernels write the accumulators (their old contents are not read).
                let mut want_acc = vec![vec![0.0; nc]; r];
                for (ii, i) in rows.clone().enumerate() {
                    for c in 0..nc {
                        let mut v = want[i * nj + cols.start + c];
                        for k in 0..t {
                            v = alpha[k][ii].mul_add(beta[k][c], v);
                        }
                        want[i * nj + cols.start + c] = v;
                        for k in 0..r {
                            want_acc[k][c] = w[k][ii].mul_add(v, want_acc[k][c]);
                        }
                    }
                }
                fn refs(v: &[Vec<f64>]) -> Vec<&[f64]> {
                    v.iter().map(|x| x.as_slice()).collect()
                }
                let (a, b, ww) = (refs(&alpha), refs(&beta), refs(&w));
                for kernel in 0..2 {
                    if kernel == 1 && !wide {
                        continue;
                    }
                    let mut z = z0.clone();
                    let mut acc = acc0.clone();
                    let mut accs: Vec<&mut [f64]> = acc.iter_mut().map(|x| &mut x[..nc]).collect();
                    struct Op<'a> {
                        kernel: usize,
                        z: &'a mut [f64],
                        nj: usize,
                        rows: Range<usize>,
                        cols: Range<usize>,
                        a: &'a [&'a [f64]],
                        b: &'a [&'a [f64]],
                        w: &'a [&'a [f64]],
                        acc: &'a mut [&'a mut [f64]],
                    }
                    impl pulp::WithSimd for Op<'_> {
                        type Output = ();
                        #[inline(always)]
                        fn with_simd<S: pulp::Simd>(self, simd: S) {
                            macro_rules! go {
                                ($(($t:literal, $r:literal)),*) => {
                                    match (self.a.len(), self.w.len(), self.kernel) {
                                        $(($t, $r, 0) => sub_block::<S, $t, $r>(simd, self.z, self.nj, self.rows, self.cols, self.a, self.b, self.w, self.acc),
                                        #[cfg(target_arch = "x86_64")]
                                        ($t, $r, _) => avx512::sub_block::<$t, $r>(self.z, self.nj, self.rows, self.cols, self.a, self.b, self.w, self.acc),)*
                                        _ => unreachable!(),
                                    }
                                };
                            }
                            go!((0, 0), (2, 4), (3, 2), (4, 4), (6, 4), (4, 0), (1, 2))
                        }
                    }
                    pulp::Arch::new().dispatch(Op {
                        kernel,
                        z: &mut z,
                        nj,
                        rows: rows.clone(),
                        cols: cols.clone(),
                        a: &a,
                        b: &b,
                        w: &ww,
                        acc: &mut accs,
                    });
                    assert_eq!(
                        z, want,
                        "kernel {kernel}, {t} terms, {r} reads, {nr} × {nc}"
                    );
                    for k in 0..r {
                        assert_eq!(acc[k][..nc], want_acc[k][..nc], "kernel {kernel} read {k}");
                    }
                }
            }
        }
    }
}
