//! Sparse Cholesky factor `A = L Lᵀ` (faer, AMD ordering), formed once per matrix and solved in
//! place with a workspace allocated at construction, so time-step loops never allocate.

use super::CsrMatrix;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::{Conj, MatMut, Par, Side};

/// Why a matrix could not be factored.
#[derive(Debug, thiserror::Error)]
pub enum FactorError {
    /// The matrix is not numerically symmetric positive definite.
    #[error("matrix is not positive definite")]
    NotPositiveDefinite,
    /// faer refused the symbolic analysis.
    #[error("sparse symbolic analysis failed: {0}")]
    Symbolic(String),
}

/// A sparse Cholesky factor with its solve workspace.
pub struct SparseCholesky {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    workspace: MemBuffer,
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseCholesky")
            .field("n", &self.symbolic.nrows())
            .finish()
    }
}

impl SparseCholesky {
    /// Factors the symmetric positive definite matrix `a`.
    pub fn new(a: &CsrMatrix) -> Result<Self, FactorError> {
        let fa = a.to_faer();
        let symbolic = factorize_symbolic_cholesky(
            fa.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| FactorError::Symbolic(format!("{e:?}")))?;
        let mut values = vec![0.0; symbolic.len_val()];
        let factor_req =
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let mut factor_mem = MemBuffer::new(factor_req);
        symbolic
            .factorize_numeric_llt::<f64>(
                &mut values,
                fa.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut factor_mem),
                Default::default(),
            )
            .map_err(|_| FactorError::NotPositiveDefinite)?;
        let workspace = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        Ok(Self {
            symbolic,
            values,
            workspace,
        })
    }

    /// Dimension.
    pub fn n(&self) -> usize {
        self.symbolic.nrows()
    }

    /// Overwrites `x` with `A⁻¹ x`. Does not allocate.
    #[inline]
    pub fn solve_in_place(&mut self, x: &mut [f64]) {
        let n = x.len();
        debug_assert_eq!(n, self.n());
        let rhs = MatMut::from_column_major_slice_mut(x, n, 1);
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            rhs,
            Par::Seq,
            MemStack::new(&mut self.workspace),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::TripletBuilder;

    #[test]
    fn solves_a_tridiagonal_system() {
        let n = 5;
        let mut t = TripletBuilder::new(n);
        for i in 0..n {
            t.add(i, i, 2.0);
            if i + 1 < n {
                t.add(i, i + 1, -1.0);
                t.add(i + 1, i, -1.0);
            }
        }
        let a = t.build();
        let mut chol = SparseCholesky::new(&a).unwrap();
        let x_true = [1.0, -2.0, 3.0, 0.5, 4.0];
        let mut b = [0.0; 5];
        a.mul_vec(&x_true, &mut b);
        chol.solve_in_place(&mut b);
        for (x, e) in b.iter().zip(x_true) {
            assert!((x - e).abs() < 1e-12);
        }
    }

    #[test]
    fn refuses_an_indefinite_matrix() {
        let mut t = TripletBuilder::new(2);
        t.add(0, 0, 1.0);
        t.add(1, 1, -1.0);
        assert!(SparseCholesky::new(&t.build()).is_err());
    }
}
