//! Control-variate Monte Carlo (docs/model.md §19): every sample also integrates the tangent
//! map of the paper scheme ([`super::discrete`]) on the same noise, and the linear part, whose σ
//! the covariance gives exactly, is taken out of the sampling error.
//!
//! With `x` a channel of a sample, `l` the same channel of its linear response `δx_lin`, `x̄` the
//! deterministic response and `σ²_lin` the covariance's variance, over `N` samples:
//!
//! - mean: `x̄ + mean(x − x̄ − l)`, standard error `sd(x − x̄ − l)/√N`;
//! - variance: `σ²_lin + s²(x) − s²(l)`, standard error `sd((x − m_x)² − (l − m_l)²)/√N` (the
//!   plain `s²(x)` gets `sd((x − m_x)²)/√N` the same way, so the two are compared alike);
//! - σ is the square root, its standard error that of the variance over `2σ`;
//! - the variance-reduction factor of σ is `(SE_plain / SE_cv)²`: how many times more samples
//!   plain sampling needs for the same error.
//!
//! The samples are those of `drillsim mc` (same noise streams: seed and sample index); the
//! result does not depend on the thread count.

#[cfg(test)]
use super::discrete::TangentMap;
use super::jacobian::ForceJacobian;
use super::{CovarianceError, CovarianceRequest, Setup, integrate_deterministic, run_covariance};
use crate::model::Model;
use crate::monte_carlo::noise::WhiteNoise;
use crate::monte_carlo::{DrillStringProbe, MC_CHANNELS, McRequest, Probe, rows_in_window};
use crate::simulation::{RunError, initial_velocity};
use crate::solvers::{FixedStep, StepView};
#[cfg(test)]
use faer::c64;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;

/// Window figures of one channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CvChannel {
    /// Channel name (as in `stats.csv`).
    pub channel: String,
    /// Linear-covariance σ.
    pub std_linear: f64,
    /// Plain sample σ.
    pub std_plain: f64,
    /// Its standard error (from the samples' fourth moment).
    pub se_std_plain: f64,
    /// Control-variate σ.
    pub std_cv: f64,
    /// Its standard error.
    pub se_std_cv: f64,
    /// `(se_std_plain / se_std_cv)²`.
    pub variance_reduction: f64,
    /// `(std_plain − std_linear) / std_linear`: how far the nonlinear response is from linear.
    pub plain_vs_linear: f64,
    /// Plain mean.
    pub mean_plain: f64,
    /// Its standard error.
    pub se_mean_plain: f64,
    /// Control-variate mean.
    pub mean_cv: f64,
    /// Its standard error.
    pub se_mean_cv: f64,
}

/// The control-variate figures of one window (time averages over its output times).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CvWindow {
    /// Start [s].
    pub t0: f64,
    /// End [s].
    pub t1: f64,
    /// Per channel of [`MC_CHANNELS`].
    pub channels: Vec<CvChannel>,
}

/// The `control_variate` object of a Monte Carlo `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CvSummary {
    /// `"control-variate"`.
    pub method: String,
    /// Samples.
    pub samples: u64,
    /// Per window.
    pub windows: Vec<CvWindow>,
    /// Wall-clock time of the covariance and the paired samples [s].
    pub wall_time_s: f64,
}

/// Per (row, channel) estimates.
#[derive(Debug, Clone)]
pub struct CvResult {
    /// Output times.
    pub times: Vec<f64>,
    /// Estimates per row × channel, in this order: linear σ, plain σ, its SE, cv σ, its SE,
    /// plain mean, its SE, cv mean, its SE.
    pub cells: Vec<[f64; 9]>,
    /// Window figures.
    pub summary: CvSummary,
    /// The linear covariance it used.
    pub covariance: super::CovarianceResult,
}

/// The linear response of one sample in the complex eigenbasis:
/// `x̃_{i+1} = Λ x̃_i + Ũ G_i W̃ x̃_i + c̃ w_i` (the reference [`super::blocked::RealBasis::tangent_step`]
/// is tested against).
#[cfg(test)]
#[allow(clippy::needless_range_loop)]
fn linear_step(map: &TangentMap, x: &mut [c64], g: &[f64], w: f64, first: bool, start: &[c64]) {
    let bs = &map.basis;
    let (m, r, s) = (map.m, map.writes.len(), map.reads.len());
    let mut reads = [c64::new(0.0, 0.0); 64];
    let mut force = [c64::new(0.0, 0.0); 64];
    for k in 0..s {
        let row = &bs.w[k * m..(k + 1) * m];
        reads[k] = row.iter().zip(x.iter()).map(|(a, b)| a * b).sum();
    }
    for l in 0..r {
        force[l] = (0..s).map(|k| reads[k] * g[l * s + k]).sum();
    }
    let c = if first { start } else { &bs.b };
    for i in 0..m {
        let mut v = bs.lambda[i] * x[i] + c[i] * w;
        for l in 0..r {
            v += bs.u[i * (r + 1) + l] * force[l];
        }
        x[i] = v;
    }
}

/// Runs the control-variate Monte Carlo of `model` (docs/model.md §19).
pub fn run_control_variate(model: &Model, req: &McRequest) -> Result<CvResult, CovarianceError> {
    let started = std::time::Instant::now();
    let run = &req.run;
    let cov = run_covariance(
        model,
        &CovarianceRequest {
            run: run.clone(),
            s0: req.s0,
            stationary: false,
            modes: super::Modes::All,
        },
    )?;
    let su: Setup = super::setup(model, run)?;
    let map = &su.map;
    let (m, r, s) = (map.m, map.writes.len(), map.reads.len());
    if s > 64 || r > 64 {
        return Err(CovarianceError::Integrator(format!(
            "the control variate handles at most 64 nonlinear DOFs ({r} touch a nonlinear force)"
        )));
    }
    let n = model.n_dofs();
    let n_steps = run.n_steps();
    let every = run.output_every();
    let rows = (n_steps / every) as usize + 1;
    // The Jacobians and output maps along the deterministic run: from the setup's record when
    // it kept one, else from a second pass.
    let mut gseq = vec![0.0; n_steps as usize * r * s];
    let mut hrows: Vec<[Vec<(usize, f64)>; 7]> = Vec::with_capacity(rows);
    if let Some(rp) = &su.replay {
        for (k, g) in gseq.chunks_mut(r * s).enumerate() {
            rp.jacobian(k, &su.wpos, &su.rpos, s, &su.g_const, g);
        }
        hrows.extend(rp.all_maps().cloned());
    } else {
        let mut jac = ForceJacobian::new();
        let mut maps: [Vec<(usize, f64)>; 7] = Default::default();
        integrate_deterministic(model, run, &su.static_state, &mut |v: &StepView<'_>| {
            let op = model.schedule.point(v.operating_point);
            if v.step < n_steps {
                let k = v.step as usize;
                super::jacobian_block(
                    model,
                    &op,
                    v.q,
                    v.q_dot,
                    &mut jac,
                    &su.wpos,
                    &su.rpos,
                    n,
                    s,
                    &su.g_const,
                    &mut gseq[k * r * s..(k + 1) * r * s],
                );
            }
            if v.step.is_multiple_of(every) {
                super::output_maps(model, &op, v.q, v.q_dot, &mut maps);
                hrows.push(maps.clone());
            }
        })?;
    }
    // The linear responses step in the real modal basis (blocked.rs); each output reads the
    // physical tangent state entries it names, as rows of the real basis.
    let real = super::blocked::RealBasis::new(map)
        .map_err(|e| CovarianceError::Integrator(e.to_string()))?;
    let mut state_rows: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
    for row in &hrows {
        for ch in row {
            for &(idx, _) in ch {
                state_rows.entry(idx).or_insert_with(|| {
                    let mut out = vec![0.0; m];
                    real.project_output(&[(idx, 1.0)], &mut out);
                    out
                });
            }
        }
    }
    let q_dot0 = initial_velocity(model);
    let probe = DrillStringProbe::new(model);
    // Each sample: 7 nonlinear then 7 linear channel values per row.
    let one = |sample: u64| -> Result<Vec<f64>, CovarianceError> {
        let mut out = vec![0.0; rows * 14];
        let mut x = vec![0.0; m];
        let mut noise = WhiteNoise::new(req.s0, run.dt, req.seed, sample);
        let mut obs = |v: &StepView<'_>| {
            if v.step.is_multiple_of(every) {
                let row = (v.step / every) as usize;
                probe.record(v, &mut out[row * 14..row * 14 + 7]);
                for ch in 0..7 {
                    let mut y = 0.0;
                    for &(idx, c) in &hrows[row][ch] {
                        let trow = &state_rows[&idx];
                        let z: f64 = trow.iter().zip(&x).map(|(a, b)| a * b).sum();
                        y += c * z;
                    }
                    out[row * 14 + 7 + ch] = y;
                }
            }
            if v.step < n_steps {
                let k = v.step as usize;
                real.tangent_step(
                    &mut x,
                    &gseq[k * r * s..(k + 1) * r * s],
                    v.noise_torque,
                    v.step == 0,
                );
            }
            ControlFlow::Continue(())
        };
        FixedStep::new(run.integrator, model, run.dt)
            .map_err(|e| RunError::Numerical(e.to_string()))?
            .run(
                model,
                &su.static_state.q0,
                &q_dot0,
                n_steps,
                &mut noise,
                &mut obs,
            )
            .map_err(|e| CovarianceError::Diverged(format!("sample {sample}: {e}")))?;
        Ok(out)
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(req.threads.max(1))
        .build()
        .map_err(|e| CovarianceError::Integrator(e.to_string()))?;
    let samples: Vec<Vec<f64>> = pool.install(|| {
        (0..req.samples)
            .into_par_iter()
            .map(one)
            .collect::<Result<Vec<_>, _>>()
    })?;
    let nn = samples.len() as f64;
    let mut cells = vec![[0.0; 9]; rows * 7];
    for row in 0..rows {
        for ch in 0..7 {
            let xs = |k: usize| samples[k][row * 14 + ch];
            let ls = |k: usize| samples[k][row * 14 + 7 + ch];
            let det = su.mean[row * 7 + ch];
            let mean = |f: &dyn Fn(usize) -> f64| (0..samples.len()).map(f).sum::<f64>() / nn;
            let mx = mean(&xs);
            let ml = mean(&ls);
            let var = |f: &dyn Fn(usize) -> f64, mu: f64| {
                (0..samples.len()).map(|k| (f(k) - mu).powi(2)).sum::<f64>() / (nn - 1.0)
            };
            let vx = var(&xs, mx);
            let vl = var(&ls, ml);
            let dres = |k: usize| xs(k) - det - ls(k);
            let md = mean(&dres);
            let vd = var(&dres, md);
            let sq_x = |k: usize| (xs(k) - mx).powi(2);
            let sq_diff = |k: usize| (xs(k) - mx).powi(2) - (ls(k) - ml).powi(2);
            let se_var_plain = (var(&sq_x, mean(&sq_x)) / nn).sqrt();
            let se_var_cv = (var(&sq_diff, mean(&sq_diff)) / nn).sqrt();
            let lin = cov.std[row * 7 + ch];
            let var_cv = lin * lin + vx - vl;
            let (sp, sc) = (vx.max(0.0).sqrt(), var_cv.max(0.0).sqrt());
            let se_of = |se_var: f64, sigma: f64| {
                if sigma > 0.0 {
                    se_var / (2.0 * sigma)
                } else {
                    0.0
                }
            };
            cells[row * 7 + ch] = [
                lin,
                sp,
                se_of(se_var_plain, sp),
                sc,
                se_of(se_var_cv, sc),
                mx,
                (vx / nn).sqrt(),
                det + md,
                (vd / nn).sqrt(),
            ];
        }
    }
    let times = cov.times.clone();
    let covariance = cov;
    let windows = run
        .windows
        .iter()
        .map(|w| {
            let rr = rows_in_window(&times, w, run.dt);
            let k = rr.len().max(1) as f64;
            let avg =
                |ch: usize, j: usize| rr.clone().map(|r| cells[r * 7 + ch][j]).sum::<f64>() / k;
            CvWindow {
                t0: w.t0,
                t1: w.t1,
                channels: (0..7)
                    .map(|ch| {
                        let (sep, sec) = (avg(ch, 2), avg(ch, 4));
                        let lin = avg(ch, 0);
                        CvChannel {
                            channel: MC_CHANNELS[ch].to_string(),
                            std_linear: lin,
                            std_plain: avg(ch, 1),
                            se_std_plain: sep,
                            std_cv: avg(ch, 3),
                            se_std_cv: sec,
                            variance_reduction: if sec > 0.0 {
                                (sep / sec).powi(2)
                            } else {
                                f64::INFINITY
                            },
                            plain_vs_linear: if lin > 0.0 {
                                (avg(ch, 1) - lin) / lin
                            } else {
                                0.0
                            },
                            mean_plain: avg(ch, 5),
                            se_mean_plain: avg(ch, 6),
                            mean_cv: avg(ch, 7),
                            se_mean_cv: avg(ch, 8),
                        }
                    })
                    .collect(),
            }
        })
        .collect();
    Ok(CvResult {
        times,
        cells,
        summary: CvSummary {
            method: "control-variate".to_string(),
            samples: req.samples,
            windows,
            wall_time_s: started.elapsed().as_secs_f64(),
        },
        covariance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::parse_case;
    use crate::output::Window;
    use crate::simulation::RunRequest;

    /// The real-basis tangent step against the complex one: 40 steps of the paper case's map
    /// with random Jacobians and noise give the same physical tangent state (`V x̃` against
    /// `T x`, `T` the real basis) to 1e-9 of its largest entry (the eigenvectors' condition
    /// number, 2e5, times the rounding of the steps).
    #[test]
    fn real_tangent_step_matches_the_complex_one() {
        let text = std::fs::read_to_string("examples/qiu-yang-2013/mc-s0-200.toml").unwrap();
        let (case, _) = parse_case("mc-s0-200.toml", &text).unwrap();
        let model = Model::new(&case).unwrap();
        let mut run = RunRequest::from_model(&model);
        run.duration = 0.002;
        run.windows = vec![Window { t0: 0.0, t1: 0.002 }];
        let su = super::super::setup(&model, &run).unwrap();
        let map = &su.map;
        let (m, r, s) = (map.m, map.writes.len(), map.reads.len());
        let real = super::super::blocked::RealBasis::new(map).unwrap();
        let start: Vec<c64> = (0..m)
            .map(|i| map.basis.lambda[i] * map.basis.u[i * (r + 1) + r] + map.basis.b[i])
            .collect();
        let rows: Vec<Vec<f64>> = (0..m)
            .map(|idx| {
                let mut out = vec![0.0; m];
                real.project_output(&[(idx, 1.0)], &mut out);
                out
            })
            .collect();
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let (mut xc, mut xr) = (vec![c64::new(0.0, 0.0); m], vec![0.0; m]);
        for step in 0..40 {
            let g: Vec<f64> = (0..r * s).map(|_| 2e6 * rnd()).collect();
            let w = 1e3 * rnd();
            linear_step(map, &mut xc, &g, w, step == 0, &start);
            real.tangent_step(&mut xr, &g, w, step == 0);
            let zc: Vec<f64> = (0..m)
                .map(|i| {
                    let row = &map.basis.v[i * m..(i + 1) * m];
                    row.iter().zip(&xc).map(|(a, b)| (a * b).re).sum()
                })
                .collect();
            let zr: Vec<f64> = rows
                .iter()
                .map(|t| t.iter().zip(&xr).map(|(a, b)| a * b).sum())
                .collect();
            let scale = zc.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(scale > 0.0);
            for i in 0..m {
                assert!(
                    (zc[i] - zr[i]).abs() <= 1e-9 * scale,
                    "step {step}, state {i}: {} vs {}",
                    zc[i],
                    zr[i]
                );
            }
        }
    }
}
