//! Solvers: the static state (docs/model.md §6), generalized eigenproblems (modal analysis and
//! stability limits, §12.1) and the time integrators (§12).

pub mod central;
pub mod central_difference;
mod dispatch;
pub mod dormand_prince;
pub mod fixed_step;
pub mod lanes;
pub mod modal;
pub mod stability;
pub mod static_state;
mod storage;

pub use central::CentralScheme;
pub use central_difference::{
    Divergence, Dynamics, NoNoise, NoiseSource, Observer, PaperScheme, ReadsBetween, RunEnd,
    StepView,
};
pub use dispatch::vector_path;
pub use fixed_step::FixedStep;
pub use stability::{StabilityLimits, limits, paper_limits};
pub use static_state::{StaticState, solve_static};
