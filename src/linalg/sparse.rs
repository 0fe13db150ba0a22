//! Compressed sparse row storage for the assembled `M`, `K`, `C` (docs/model.md §4).
//!
//! The global matrices are symmetric and stored in full (both triangles), so a row is also a column
//! and the product `y = A x` is a plain gather loop with no allocation.

use faer::Mat;
use faer::sparse::{SparseColMat, Triplet};

/// Accumulates `(row, col, value)` entries; duplicates are summed.
#[derive(Debug, Clone, Default)]
pub struct TripletBuilder {
    n: usize,
    entries: Vec<(usize, usize, f64)>,
}

impl TripletBuilder {
    /// An empty `n × n` builder.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            entries: Vec::new(),
        }
    }

    /// Adds `value` at `(row, col)`.
    pub fn add(&mut self, row: usize, col: usize, value: f64) {
        debug_assert!(row < self.n && col < self.n);
        self.entries.push((row, col, value));
    }

    /// Adds a dense symmetric element block `block` (row-major, `dofs.len()²`) at the global
    /// indices `dofs`; entries whose DOF is `None` (absent or clamped) are skipped.
    pub fn add_block(&mut self, dofs: &[Option<usize>], block: &[f64]) {
        let k = dofs.len();
        debug_assert_eq!(block.len(), k * k);
        for (a, da) in dofs.iter().enumerate() {
            let Some(i) = *da else { continue };
            for (b, db) in dofs.iter().enumerate() {
                let Some(j) = *db else { continue };
                let v = block[a * k + b];
                if v != 0.0 {
                    self.add(i, j, v);
                }
            }
        }
    }

    /// Compresses into CSR, summing duplicates and sorting columns within each row.
    pub fn build(mut self) -> CsrMatrix {
        self.entries.sort_by_key(|a| (a.0, a.1));
        let mut row_ptr = vec![0usize; self.n + 1];
        let mut col_idx = Vec::with_capacity(self.entries.len());
        let mut values: Vec<f64> = Vec::with_capacity(self.entries.len());
        let mut last: Option<(usize, usize)> = None;
        for &(i, j, v) in &self.entries {
            if last == Some((i, j)) {
                *values.last_mut().expect("a previous entry exists") += v;
            } else {
                col_idx.push(j);
                values.push(v);
                row_ptr[i + 1] += 1;
                last = Some((i, j));
            }
        }
        for i in 0..self.n {
            row_ptr[i + 1] += row_ptr[i];
        }
        CsrMatrix {
            n: self.n,
            row_ptr,
            col_idx,
            values,
        }
    }
}

/// Square sparse matrix in compressed sparse row form.
#[derive(Debug, Clone, PartialEq)]
pub struct CsrMatrix {
    n: usize,
    row_ptr: Vec<usize>,
    col_idx: Vec<usize>,
    values: Vec<f64>,
}

impl CsrMatrix {
    /// Dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// The same pattern and the same bits in every entry (`==` would take `−0` for `+0`).
    pub fn same_bits(&self, other: &Self) -> bool {
        self.n == other.n
            && self.row_ptr == other.row_ptr
            && self.col_idx == other.col_idx
            && self.values.len() == other.values.len()
            && self
                .values
                .iter()
                .zip(&other.values)
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// Entry `(i, j)` (zero if not stored).
    pub fn get(&self, i: usize, j: usize) -> f64 {
        let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
        match self.col_idx[s..e].binary_search(&j) {
            Ok(p) => self.values[s + p],
            Err(_) => 0.0,
        }
    }

    /// Iterates over the stored `(row, col, value)` entries.
    pub fn entries(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.n).flat_map(move |i| {
            (self.row_ptr[i]..self.row_ptr[i + 1])
                .map(move |p| (i, self.col_idx[p], self.values[p]))
        })
    }

    /// `y = A x`.
    #[inline]
    pub fn mul_vec(&self, x: &[f64], y: &mut [f64]) {
        debug_assert!(x.len() == self.n && y.len() == self.n);
        for (i, yi) in y.iter_mut().enumerate() {
            let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
            let mut acc = 0.0;
            for p in s..e {
                acc += self.values[p] * x[self.col_idx[p]];
            }
            *yi = acc;
        }
    }

    /// `y += a · A x`.
    #[inline]
    pub fn mul_vec_add(&self, a: f64, x: &[f64], y: &mut [f64]) {
        debug_assert!(x.len() == self.n && y.len() == self.n);
        for (i, yi) in y.iter_mut().enumerate() {
            let (s, e) = (self.row_ptr[i], self.row_ptr[i + 1]);
            let mut acc = 0.0;
            for p in s..e {
                acc += self.values[p] * x[self.col_idx[p]];
            }
            *yi += a * acc;
        }
    }

    /// `a · self + b · other` on the union of the two patterns.
    pub fn linear_combination(&self, a: f64, other: &CsrMatrix, b: f64) -> CsrMatrix {
        assert_eq!(self.n, other.n, "matrix dimensions differ");
        let mut t = TripletBuilder::new(self.n);
        for (i, j, v) in self.entries() {
            t.add(i, j, a * v);
        }
        for (i, j, v) in other.entries() {
            t.add(i, j, b * v);
        }
        t.build()
    }

    /// Adds `value` on the diagonal entry `i`, returning the new matrix.
    pub fn with_diagonal_added(&self, i: usize, value: f64) -> CsrMatrix {
        let mut t = TripletBuilder::new(self.n);
        for (r, c, v) in self.entries() {
            t.add(r, c, v);
        }
        t.add(i, i, value);
        t.build()
    }

    /// The principal submatrix on the indices `keep` (in that order).
    pub fn principal_submatrix(&self, keep: &[usize]) -> CsrMatrix {
        let mut map = vec![usize::MAX; self.n];
        for (k, &i) in keep.iter().enumerate() {
            map[i] = k;
        }
        let mut t = TripletBuilder::new(keep.len());
        for (i, j, v) in self.entries() {
            if map[i] != usize::MAX && map[j] != usize::MAX {
                t.add(map[i], map[j], v);
            }
        }
        t.build()
    }

    /// Largest absolute asymmetry `max |A_ij − A_ji|`.
    pub fn max_asymmetry(&self) -> f64 {
        self.entries()
            .map(|(i, j, v)| (v - self.get(j, i)).abs())
            .fold(0.0, f64::max)
    }

    /// Frobenius norm.
    pub fn frobenius_norm(&self) -> f64 {
        self.values.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    /// As a faer sparse column matrix (the same entries; symmetric, so CSR = CSC).
    pub fn to_faer(&self) -> SparseColMat<usize, f64> {
        let triplets: Vec<_> = self
            .entries()
            .map(|(i, j, v)| Triplet::new(i, j, v))
            .collect();
        SparseColMat::try_new_from_triplets(self.n, self.n, &triplets)
            .expect("indices are in range by construction")
    }

    /// As a dense faer matrix (for small modal problems and tests only).
    pub fn to_dense(&self) -> Mat<f64> {
        let mut m = Mat::<f64>::zeros(self.n, self.n);
        for (i, j, v) in self.entries() {
            m[(i, j)] += v;
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_are_summed_and_product_matches_dense() {
        let mut t = TripletBuilder::new(3);
        t.add(0, 0, 1.0);
        t.add(0, 0, 1.0);
        t.add(0, 2, 3.0);
        t.add(2, 0, 3.0);
        t.add(1, 1, 4.0);
        let a = t.build();
        assert_eq!(a.get(0, 0), 2.0);
        assert_eq!(a.nnz(), 4);
        let mut y = [0.0; 3];
        a.mul_vec(&[1.0, 2.0, 3.0], &mut y);
        assert_eq!(y, [11.0, 8.0, 3.0]);
        a.mul_vec_add(2.0, &[1.0, 0.0, 0.0], &mut y);
        assert_eq!(y, [15.0, 8.0, 9.0]);
    }
}
