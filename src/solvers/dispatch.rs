//! Run-time choice of the instruction set for the step loops (docs/model.md §12, §14): a
//! scheme's loop is inlined into a function compiled for the vector width `pulp` detects (AVX2
//! where present, the baseline otherwise), so one binary runs on any x86-64. The loops use no
//! fused multiply-adds, so every choice gives the same bits.

use super::central_difference::{Divergence, Dynamics, NoiseSource, Observer, RunEnd};
use super::lanes::{LaneObserver, LaneOutcome};

/// A fixed-step scheme's single-run step loop.
pub(super) trait StepLoop {
    /// The loop of `run`; inlined into the dispatched function.
    fn run_body<S: Dynamics>(
        &self,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noise: &mut impl NoiseSource,
        observer: &mut impl Observer,
    ) -> Result<RunEnd, Divergence>;
}

/// A fixed-step scheme's loop over `W` runs side by side.
pub(super) trait LaneLoop {
    /// The loop of `run_lanes`, with the detected instruction set `simd`; inlined into the
    /// dispatched function.
    #[allow(clippy::too_many_arguments)]
    fn run_lanes_body<Sm: pulp::Simd, S: Dynamics, N: NoiseSource, const W: usize>(
        &self,
        simd: Sm,
        system: &S,
        q0: &[f64],
        q_dot0: &[f64],
        n_steps: u64,
        noises: &mut [N; W],
        observer: &mut impl LaneObserver,
    ) -> LaneOutcome;
}

/// The arguments of a run, for [`pulp::Arch::dispatch`].
struct Run<'a, Sc, S, N, O> {
    scheme: &'a Sc,
    system: &'a S,
    q0: &'a [f64],
    q_dot0: &'a [f64],
    n_steps: u64,
    noise: &'a mut N,
    observer: &'a mut O,
}

impl<Sc: StepLoop, S: Dynamics, N: NoiseSource, O: Observer> pulp::WithSimd
    for Run<'_, Sc, S, N, O>
{
    type Output = Result<RunEnd, Divergence>;

    #[inline(always)]
    fn with_simd<Simd: pulp::Simd>(self, _simd: Simd) -> Self::Output {
        self.scheme.run_body(
            self.system,
            self.q0,
            self.q_dot0,
            self.n_steps,
            self.noise,
            self.observer,
        )
    }
}

/// The arguments of a batched run, for [`pulp::Arch::dispatch`].
struct Batch<'a, Sc, S, N, O, const W: usize> {
    scheme: &'a Sc,
    system: &'a S,
    q0: &'a [f64],
    q_dot0: &'a [f64],
    n_steps: u64,
    noises: &'a mut [N; W],
    observer: &'a mut O,
}

impl<Sc: LaneLoop, S: Dynamics, N: NoiseSource, O: LaneObserver, const W: usize> pulp::WithSimd
    for Batch<'_, Sc, S, N, O, W>
{
    type Output = LaneOutcome;

    #[inline(always)]
    fn with_simd<Simd: pulp::Simd>(self, simd: Simd) -> LaneOutcome {
        self.scheme.run_lanes_body(
            simd,
            self.system,
            self.q0,
            self.q_dot0,
            self.n_steps,
            self.noises,
            self.observer,
        )
    }
}

/// Runs `scheme`'s single-run loop compiled for this machine.
pub(super) fn run<Sc: StepLoop, S: Dynamics>(
    scheme: &Sc,
    system: &S,
    q0: &[f64],
    q_dot0: &[f64],
    n_steps: u64,
    noise: &mut impl NoiseSource,
    observer: &mut impl Observer,
) -> Result<RunEnd, Divergence> {
    pulp::Arch::new().dispatch(Run {
        scheme,
        system,
        q0,
        q_dot0,
        n_steps,
        noise,
        observer,
    })
}

/// Runs `scheme`'s batched loop compiled for this machine.
pub(super) fn run_lanes<Sc: LaneLoop, S: Dynamics, N: NoiseSource, const W: usize>(
    scheme: &Sc,
    system: &S,
    q0: &[f64],
    q_dot0: &[f64],
    n_steps: u64,
    noises: &mut [N; W],
    observer: &mut impl LaneObserver,
) -> LaneOutcome {
    pulp::Arch::new().dispatch(Batch {
        scheme,
        system,
        q0,
        q_dot0,
        n_steps,
        noises,
        observer,
    })
}

/// The vectors the step loops run with on this machine, as [`run`] and [`run_lanes`] pick them
/// (on x86-64: AVX2 where the processor has AVX2 and FMA, plain scalar code otherwise). Every
/// choice gives the same bits; benchmarks print it beside their times.
pub fn vector_path() -> &'static str {
    struct Name;
    impl pulp::WithSimd for Name {
        type Output = &'static str;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _simd: S) -> &'static str {
            match S::F64_LANES {
                1 => "scalar",
                2 => "128-bit vectors",
                4 if cfg!(target_arch = "x86_64") => "256-bit vectors (AVX2, x86-64-v3)",
                4 => "256-bit vectors",
                _ => "512-bit vectors",
            }
        }
    }
    pulp::Arch::new().dispatch(Name)
}

#[cfg(test)]
mod tests {
    use super::vector_path;

    /// The name follows the processor's own report of AVX2 and FMA (x86-64), which is what
    /// pulp's `x86-v3` level needs.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_vector_path_follows_the_processor() {
        let v3 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        let want = if v3 {
            "256-bit vectors (AVX2, x86-64-v3)"
        } else {
            "scalar"
        };
        assert_eq!(vector_path(), want);
    }
}
