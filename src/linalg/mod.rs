//! Linear algebra for the FE model: a compressed sparse symmetric matrix for the hot-loop
//! products and a sparse Cholesky factor (faer) formed once and solved without allocation.

pub mod banded;
pub mod cholesky;
pub mod extremal;
pub mod interleaved;
pub mod memory;
pub mod sparse;

pub use banded::{BandedCholesky, BandedMatrix, Ordering, PaddedVector, PairStart, SolveWork};
pub use cholesky::SparseCholesky;
pub use sparse::{CsrMatrix, TripletBuilder};
