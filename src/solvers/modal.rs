//! Generalized symmetric eigenproblem `K x = λ M x`, reduced with a Cholesky factor of `M`
//! (`L⁻¹ K L⁻ᵀ y = λ y`, `x = L⁻ᵀ y`) and solved densely with faer's self-adjoint eigensolver.
//! The string models are small (hundreds of DOFs), so a dense reduction is exact and cheap; no
//! inverse is formed.

use crate::linalg::CsrMatrix;
use faer::{Mat, Side};

/// Why an eigenproblem failed.
#[derive(Debug, thiserror::Error)]
pub enum ModalError {
    /// `M` is not positive definite.
    #[error("the mass matrix is not positive definite")]
    MassNotPositiveDefinite,
    /// The eigensolver did not converge.
    #[error("the eigensolver did not converge")]
    NoConvergence,
}

/// Eigenvalues (ascending) and, optionally, `M`-orthonormal eigenvectors (columns).
#[derive(Debug, Clone)]
pub struct Eigen {
    /// λ, ascending.
    pub values: Vec<f64>,
    /// Eigenvectors `x` as columns, normalized so that `xᵀ M x = 1`.
    pub vectors: Option<Mat<f64>>,
}

/// `L⁻¹ A L⁻ᵀ` for the Cholesky factor `L` of `m`.
fn reduce(a: &CsrMatrix, m: &CsrMatrix) -> Result<(Mat<f64>, Mat<f64>), ModalError> {
    let md = m.to_dense();
    let llt = md
        .llt(Side::Lower)
        .map_err(|_| ModalError::MassNotPositiveDefinite)?;
    let l = llt.L().to_owned();
    let mut x = a.to_dense();
    l.solve_lower_triangular_in_place(x.as_mut()); // L⁻¹ A
    let mut y = x.transpose().to_owned(); // (L⁻¹ A)ᵀ = A L⁻ᵀ
    l.solve_lower_triangular_in_place(y.as_mut()); // L⁻¹ A L⁻ᵀ
    // Symmetrize against rounding.
    let n = y.nrows();
    let sym = Mat::from_fn(n, n, |i, j| 0.5 * (y[(i, j)] + y[(j, i)]));
    Ok((sym, l))
}

/// Solves `A x = λ M x` for symmetric `A` and symmetric positive definite `M`.
pub fn generalized_eigen(
    a: &CsrMatrix,
    m: &CsrMatrix,
    with_vectors: bool,
) -> Result<Eigen, ModalError> {
    let (s, l) = reduce(a, m)?;
    if !with_vectors {
        let values = s
            .self_adjoint_eigenvalues(Side::Lower)
            .map_err(|_| ModalError::NoConvergence)?;
        return Ok(Eigen {
            values,
            vectors: None,
        });
    }
    let evd = s
        .self_adjoint_eigen(Side::Lower)
        .map_err(|_| ModalError::NoConvergence)?;
    let n = s.nrows();
    let values: Vec<f64> = (0..n).map(|i| evd.S()[i]).collect();
    // x = L⁻ᵀ y: solve Lᵀ x = y.
    let mut x = evd.U().to_owned();
    l.transpose().solve_upper_triangular_in_place(x.as_mut());
    Ok(Eigen {
        values,
        vectors: Some(x),
    })
}

/// Largest eigenvalue of `M⁻¹ A`.
pub fn largest_eigenvalue(a: &CsrMatrix, m: &CsrMatrix) -> Result<f64, ModalError> {
    let e = generalized_eigen(a, m, false)?;
    Ok(e.values.last().copied().unwrap_or(0.0))
}
