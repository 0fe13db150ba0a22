//! Drawing uncertain case values (docs/model.md §20).
//!
//! Each `[[uncertain]]` entry becomes a [`Sampler`] over `rand_distr`'s distributions: `Normal`,
//! `LogNormal` (its `μ`, `σ` from the entry's mean `m` and standard deviation `s`:
//! `σ² = ln(1 + s²/m²)`, `μ = ln m − σ²/2`), `Uniform` on `[low, high]`, and a truncated normal
//! drawn by rejection from `Normal` (the case check makes the bounds hold at least 1e-3 of its
//! probability). A zero-width distribution (`std = 0`, `low = high`) gives its value exactly.
//!
//! The draws of row `j` (a sample, or a row of the Saltelli design) come from
//! [`parameter_rng`]`(seed, j)`: ChaCha8 keyed by SHA-256 of a tag and the seed, with `j` as the
//! stream number. The key differs from the noise streams' key (`ChaCha8Rng::seed_from_u64(seed)`,
//! `crate::monte_carlo::noise::sample_rng`), so parameter draws and noise are independent, and
//! both depend only on (seed, index), never on thread or process count.

use crate::case::uncertain::{DistributionKind, Uncertain};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, LogNormal, Normal, Uniform};
use sha2::{Digest, Sha256};

/// A ChaCha8 generator keyed by SHA-256 of `tag` and `seed`, on stream `stream`.
pub fn tagged_rng(tag: &str, seed: u64, stream: u64) -> ChaCha8Rng {
    let mut h = Sha256::new();
    h.update(tag.as_bytes());
    h.update(seed.to_le_bytes());
    let key: [u8; 32] = h.finalize().into();
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(stream);
    rng
}

/// The stream of the parameter draws of row `row` under `seed` (see the module doc).
pub fn parameter_rng(seed: u64, row: u64) -> ChaCha8Rng {
    tagged_rng("drillsim uncertain parameters", seed, row)
}

/// A distribution ready to draw from.
#[derive(Debug, Clone)]
pub enum Sampler {
    /// Always this value (zero width).
    Fixed(f64),
    /// Normal.
    Normal(Normal<f64>),
    /// Lognormal.
    LogNormal(LogNormal<f64>),
    /// Uniform on `[low, high]`.
    Uniform(Uniform<f64>),
    /// Normal restricted to `[low, high]`, by rejection.
    Truncated {
        /// The parent normal.
        normal: Normal<f64>,
        /// Lower bound (−∞ for none).
        low: f64,
        /// Upper bound (+∞ for none).
        high: f64,
    },
}

impl Sampler {
    /// The sampler of a checked entry (docs/case-format.md `[[uncertain]]`).
    pub fn new(u: &Uncertain) -> Result<Self, String> {
        let need = |v: Option<f64>, name: &str| {
            v.ok_or_else(|| format!("{}: `{name}` is missing", u.path))
        };
        Ok(match u.distribution {
            DistributionKind::Normal => {
                let (m, s) = (need(u.mean, "mean")?, need(u.std, "std")?);
                if s == 0.0 {
                    Sampler::Fixed(m)
                } else {
                    Sampler::Normal(Normal::new(m, s).map_err(|e| format!("{}: {e}", u.path))?)
                }
            }
            DistributionKind::Lognormal => {
                let (m, s) = (need(u.mean, "mean")?, need(u.std, "std")?);
                if s == 0.0 {
                    Sampler::Fixed(m)
                } else {
                    let (mu, sigma) = lognormal_parameters(m, s);
                    Sampler::LogNormal(
                        LogNormal::new(mu, sigma).map_err(|e| format!("{}: {e}", u.path))?,
                    )
                }
            }
            DistributionKind::Uniform => {
                let (l, h) = (need(u.low, "low")?, need(u.high, "high")?);
                if l == h {
                    Sampler::Fixed(l)
                } else {
                    Sampler::Uniform(
                        Uniform::new_inclusive(l, h).map_err(|e| format!("{}: {e}", u.path))?,
                    )
                }
            }
            DistributionKind::TruncatedNormal => {
                let (m, s) = (need(u.mean, "mean")?, need(u.std, "std")?);
                Sampler::Truncated {
                    normal: Normal::new(m, s).map_err(|e| format!("{}: {e}", u.path))?,
                    low: u.low.unwrap_or(f64::NEG_INFINITY),
                    high: u.high.unwrap_or(f64::INFINITY),
                }
            }
        })
    }

    /// One draw.
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match self {
            Sampler::Fixed(v) => *v,
            Sampler::Normal(d) => d.sample(rng),
            Sampler::LogNormal(d) => d.sample(rng),
            Sampler::Uniform(d) => d.sample(rng),
            Sampler::Truncated { normal, low, high } => loop {
                let x = normal.sample(rng);
                if x >= *low && x <= *high {
                    return x;
                }
            },
        }
    }
}

/// `(μ, σ)` of the logarithm of a lognormal value of mean `m` and standard deviation `s`.
pub fn lognormal_parameters(m: f64, s: f64) -> (f64, f64) {
    let sigma2 = (1.0 + (s / m).powi(2)).ln();
    (m.ln() - 0.5 * sigma2, sigma2.sqrt())
}

/// The samplers of a case's `[[uncertain]]` entries.
pub fn samplers(entries: &[Uncertain]) -> Result<Vec<Sampler>, String> {
    entries.iter().map(Sampler::new).collect()
}

/// One draw of every sampler from `rng`, in order.
pub fn draw_all<R: Rng + ?Sized>(samplers: &[Sampler], rng: &mut R) -> Vec<f64> {
    samplers.iter().map(|s| s.draw(rng)).collect()
}
