//! The fixed-step integrators behind one type, for pipelines that run either (deterministic runs,
//! Monte Carlo): `paper` (docs/model.md §12.1) or `central` (§12.2).

use super::central::CentralScheme;
use super::central_difference::{Divergence, Dynamics, NoiseSource, Observer, PaperScheme, RunEnd};
use crate::case::IntegratorKind;
use crate::linalg::banded::NotPositiveDefinite;

/// A fixed-step integrator factored for one system and step.
#[derive(Debug)]
pub enum FixedStep {
    /// The paper's scheme.
    Paper(PaperScheme),
    /// Central difference with the consistent velocity.
    Central(CentralScheme),
}

/// Why a fixed-step integrator could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FixedStepError {
    /// The integrator is not a fixed-step one.
    #[error("{0} is not a fixed-step integrator")]
    NotFixedStep(&'static str),
    /// A matrix to factor is not positive definite.
    #[error(transparent)]
    Factor(#[from] NotPositiveDefinite),
}

impl FixedStep {
    /// Forms and factors `kind` for `system` and step `dt`.
    pub fn new(
        kind: IntegratorKind,
        system: &impl Dynamics,
        dt: f64,
    ) -> Result<Self, FixedStepError> {
        Ok(match kind {
            IntegratorKind::Paper => FixedStep::Paper(PaperScheme::new(system, dt)?),
            IntegratorKind::Central => FixedStep::Central(CentralScheme::new(system, dt)?),
            IntegratorKind::Dopri45 => return Err(FixedStepError::NotFixedStep(kind.name())),
        })
    }

    /// Whether single runs use the lane-interleaved storage (docs/model.md §2): wherever the
    /// model's fields fit the factors' lanes, as the paper's do.
    pub fn uses_interleaved_storage(&self) -> bool {
        match self {
            FixedStep::Paper(s) => s.uses_interleaved_storage(),
            FixedStep::Central(s) => s.uses_interleaved_storage(),
        }
    }

    /// Keeps single runs in the banded storage (the same numbers; to compare the two).
    pub fn keep_banded_storage(&mut self) {
        match self {
            FixedStep::Paper(s) => s.keep_banded_storage(),
            FixedStep::Central(s) => s.keep_banded_storage(),
        }
    }

    /// Integrates `n_steps` steps; see [`PaperScheme::run`] and [`CentralScheme::run`].
    pub fn run<S: Dynamics>(
        &mut self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut impl NoiseSource,
        observer: &mut impl Observer,
    ) -> Result<RunEnd, Divergence> {
        match self {
            FixedStep::Paper(s) => s.run(system, q0, q_dot0, n_steps, noise, observer),
            FixedStep::Central(s) => s.run(system, q0, q_dot0, n_steps, noise, observer),
        }
    }
}
