//! drillsim — finite-element simulation of drill-string vibrations (Qiu & Yang 2013 model).
//!
//! The physics follows `docs/model.md`: a case ([`case`]) becomes a [`model::Model`] (mesh, matrices,
//! force laws), whose static state, stability limits and time response the [`solvers`] compute;
//! [`simulation`] strings them together for a run and [`output`] writes what it produced.

// `!(x > 0.0)` is used on purpose throughout: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// The kernels index several arrays (lanes, rows, diagonals) with one loop index, in the shape the
// vectoriser and the bit-identity of their sums were measured in (docs/performance.md).
#![allow(clippy::needless_range_loop)]

pub mod buckling;
pub mod campbell;
pub mod case;
#[cfg(feature = "mpi")]
pub mod cluster;
pub mod control;
pub mod covariance;
pub mod fe;
pub mod forces;
pub mod geometric;
pub mod linalg;
pub mod model;
pub mod monte_carlo;
pub mod operation;
pub mod output;
pub mod plot;
pub mod report;
pub mod simulation;
pub mod solvers;
pub mod stability_map;
pub mod uncertainty;
