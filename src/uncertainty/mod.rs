//! Uncertain parameters (docs/model.md §20): the probability of stick-slip and what drives it.
//!
//! A case's `[[uncertain]]` entries ([`crate::case::uncertain`]) give case values distributions.
//! [`UqPlan`] lays out the runs: `N` independent samples, or the Saltelli design of `N` rows
//! (`N (d + 2)` runs, [`sobol`]); the values of row `j` are drawn from their own stream of
//! (seed, `j`) ([`distributions`]), and run `r` takes the case's noise (if any) from the noise
//! stream of (seed, `r`) as `drillsim mc` does. Every drawn case is read and validated like a case
//! file before any run ([`prepare_runs`]). [`run_uq`] runs them on a thread pool: a run's model
//! reuses the nominal model's mesh and matrices when the drawn values leave everything they depend
//! on unchanged ([`crate::model::structure_equals`]), and then also the worker's factorised
//! integrator (formed once per thread from the nominal model); otherwise it is assembled and
//! factorised anew. Each run records the window metrics of docs/model.md §13; [`summarize`] gives
//! the probabilities of stick-slip and bit bounce (Wilson 95 % intervals, [`stats`]), the spread of
//! the outputs and, for the Saltelli design, the Sobol indices. Results depend only on the case,
//! the seed and the plan, never on the thread count.

pub mod distributions;
pub mod files;
pub mod sobol;
pub mod stats;

use crate::case::uncertain::{DrawError, UncertainDoc};
use crate::case::validate::Violation;
use crate::case::{Case, IntegratorKind};
use crate::model::{Model, structure_equals};
use crate::monte_carlo::WhiteNoise;
use crate::output::{Window, WindowAccumulator, WindowMetrics};
use crate::simulation::{RunRequest, check_request, initial_velocity};
use crate::solvers::{FixedStep, NoNoise, solve_static};
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// How the runs are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct UqPlan {
    /// `N`: samples, or rows of the Saltelli design.
    pub samples: u64,
    /// The Saltelli design (`N (d + 2)` runs) instead of `N` independent samples.
    pub sobol: bool,
    /// Number of uncertain inputs `d`.
    pub inputs: usize,
    /// Seed of the parameter and noise streams.
    pub seed: u64,
}

impl UqPlan {
    /// Runs per row: 1, or `d + 2` for the Saltelli design.
    pub fn runs_per_row(&self) -> u64 {
        if self.sobol {
            self.inputs as u64 + 2
        } else {
            1
        }
    }

    /// Total runs.
    pub fn runs(&self) -> u64 {
        self.samples * self.runs_per_row()
    }

    /// The design label of run `t` of a row: `sample`, `A`, `B`, or `AB<i>` (1-based input).
    pub fn design(&self, t: u64) -> String {
        match (self.sobol, t) {
            (false, _) => "sample".into(),
            (true, 0) => "A".into(),
            (true, 1) => "B".into(),
            (true, t) => format!("AB{}", t - 1),
        }
    }

    /// The rows of part `k` (0-based) of `parts`: `⌊k N/P⌋ … ⌊(k + 1) N/P⌋ − 1`; `None` when
    /// `k ≥ parts` or there are more parts than rows.
    pub fn part_rows(&self, k: u64, parts: u64) -> Option<std::ops::Range<u64>> {
        if parts == 0 || k >= parts || parts > self.samples {
            return None;
        }
        let n = self.samples as u128;
        let (k, p) = (k as u128, parts as u128);
        Some((k * n / p) as u64..((k + 1) * n / p) as u64)
    }
}

/// One run to make: where it sits in the plan, its input values and its case.
#[derive(Debug, Clone)]
pub struct PreparedRun {
    /// Run index `r` (also its noise stream).
    pub index: u64,
    /// Row `j`.
    pub row: u64,
    /// `sample`, `A`, `B` or `AB<i>`.
    pub design: String,
    /// The uncertain values, in the entries' order.
    pub inputs: Vec<f64>,
    /// The drawn case, validated, set points resolved.
    pub case: Case,
}

/// A drawn case that is not a valid case.
#[derive(Debug, Clone, PartialEq)]
pub struct BadDraw {
    /// Run index.
    pub index: u64,
    /// Design label.
    pub design: String,
    /// `(path, value)` of every uncertain input.
    pub inputs: Vec<(String, f64)>,
    /// The rules it breaks (or why it could not be read).
    pub problems: Vec<String>,
}

impl std::fmt::Display for BadDraw {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let drawn: Vec<String> = self
            .inputs
            .iter()
            .map(|(p, v)| format!("`{p}` = {}", crate::case::validate::fmt_num(*v)))
            .collect();
        write!(
            f,
            "run {} ({}) drew {}, which is not a valid case: {}",
            self.index,
            self.design,
            drawn.join(", "),
            self.problems.join("; ")
        )
    }
}

/// The input values of every run of `rows`, in run order: `(run index, row, design, values)`.
pub fn draw_inputs(
    plan: &UqPlan,
    samplers: &[distributions::Sampler],
    rows: std::ops::Range<u64>,
) -> Vec<(u64, u64, String, Vec<f64>)> {
    let per = plan.runs_per_row();
    let mut out = Vec::new();
    for j in rows {
        let mut rng = distributions::parameter_rng(plan.seed, j);
        let a = distributions::draw_all(samplers, &mut rng);
        if !plan.sobol {
            out.push((j, j, plan.design(0), a));
            continue;
        }
        let b = distributions::draw_all(samplers, &mut rng);
        out.push((j * per, j, plan.design(0), a.clone()));
        out.push((j * per + 1, j, plan.design(1), b.clone()));
        for i in 0..samplers.len() {
            let mut ab = a.clone();
            ab[i] = b[i];
            out.push((j * per + 2 + i as u64, j, plan.design(2 + i as u64), ab));
        }
    }
    out
}

/// Draws the runs of `rows` and reads each drawn case; the first drawn case that is not valid is
/// refused ([`BadDraw`]) before any run.
pub fn prepare_runs(
    doc: &UncertainDoc,
    paths: &[String],
    plan: &UqPlan,
    samplers: &[distributions::Sampler],
    rows: std::ops::Range<u64>,
) -> Result<Vec<PreparedRun>, Box<BadDraw>> {
    draw_inputs(plan, samplers, rows)
        .into_iter()
        .map(
            |(index, row, design, inputs)| match doc.case_with(&inputs) {
                Ok(case) => Ok(PreparedRun {
                    index,
                    row,
                    design,
                    inputs,
                    case,
                }),
                Err(e) => Err(Box::new(BadDraw {
                    index,
                    design,
                    inputs: paths.iter().cloned().zip(inputs.iter().copied()).collect(),
                    problems: match e {
                        DrawError::Parse(m) => vec![m],
                        DrawError::Invalid(vs) => vs.iter().map(Violation::to_string).collect(),
                    },
                })),
            },
        )
        .collect()
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UqRun {
    /// Run index.
    pub index: u64,
    /// Row.
    pub row: u64,
    /// `sample`, `A`, `B` or `AB<i>`.
    pub design: String,
    /// The uncertain values.
    pub inputs: Vec<f64>,
    /// The window metrics (docs/model.md §13); null when the run diverged.
    pub metrics: Option<WindowMetrics>,
    /// Time at which the run diverged [s], if it did.
    pub diverged_at_s: Option<f64>,
    /// Whether the model reused the nominal matrices and factorisation.
    #[serde(skip)]
    pub reused_matrices: bool,
}

/// Why the runs could not be made.
#[derive(Debug, thiserror::Error)]
pub enum UqError {
    /// A run's model, stability check or static state failed.
    #[error("run {index} ({design}, inputs {inputs}): {message}")]
    Run {
        /// Run index.
        index: u64,
        /// Design label.
        design: String,
        /// The inputs, as `path = value` text.
        inputs: String,
        /// What failed.
        message: String,
    },
    /// The thread pool could not start.
    #[error("cannot start {threads} worker threads: {message}")]
    Threads {
        /// Threads asked for.
        threads: usize,
        /// Why.
        message: String,
    },
}

/// Makes run `p` with the request `req` (one window) and the noise intensity of its drawn case
/// (which may itself be uncertain).
fn run_one(
    nominal: &Model,
    scheme: &mut Option<FixedStep>,
    p: &PreparedRun,
    req: &RunRequest,
    seed: u64,
) -> Result<UqRun, String> {
    let s0 = p.case.noise.intensity;
    let reuse = structure_equals(&p.case, &nominal.case);
    let model = if reuse {
        Model::reusing_matrices(&p.case, nominal)
    } else {
        Model::new(&p.case)
    }
    .map_err(|e| e.to_string())?;
    check_request(&model, req).map_err(|e| e.to_string())?;
    let st = solve_static(&model, model.schedule.initial()).map_err(|e| e.to_string())?;
    let q_dot0 = initial_velocity(&model);
    let window = req.windows[0];
    let mut acc = WindowAccumulator::new(window, req.dt);
    let dofs = model.dofs;
    let mut observer = |v: &crate::solvers::StepView<'_>| {
        acc.push(
            v.time,
            v.q_dot[dofs.bit_theta],
            v.forces.wob,
            v.forces.tob,
            || dofs.bit_lateral_displacement(v.q),
        );
        ControlFlow::Continue(())
    };
    let n_steps = req.n_steps();
    let outcome = match req.integrator {
        IntegratorKind::Paper | IntegratorKind::Central => {
            let mut own;
            let s: &mut FixedStep = if reuse {
                if scheme.is_none() {
                    *scheme = Some(
                        FixedStep::new(req.integrator, nominal, req.dt)
                            .map_err(|e| e.to_string())?,
                    );
                }
                scheme.as_mut().expect("formed above")
            } else {
                own = FixedStep::new(req.integrator, &model, req.dt).map_err(|e| e.to_string())?;
                &mut own
            };
            if s0 == 0.0 {
                s.run(
                    &model,
                    &st.q0,
                    &q_dot0,
                    n_steps,
                    &mut NoNoise,
                    &mut observer,
                )
            } else {
                let mut noise = WhiteNoise::new(s0, req.dt, seed, p.index);
                s.run(&model, &st.q0, &q_dot0, n_steps, &mut noise, &mut observer)
            }
            .map(|_| ())
            .map_err(|d| d.step as f64 * req.dt)
        }
        IntegratorKind::Dopri45 => {
            if s0 != 0.0 {
                return Err(
                    "dopri45 is a deterministic reference: it does not take a random bit \
                            torque; use the paper or central integrator"
                        .into(),
                );
            }
            let r = crate::simulation::simulate(&model, req).map_err(|e| e.to_string())?;
            return Ok(UqRun {
                index: p.index,
                row: p.row,
                design: p.design.clone(),
                inputs: p.inputs.clone(),
                diverged_at_s: match &r.status {
                    crate::simulation::RunStatus::Ok => None,
                    crate::simulation::RunStatus::Diverged(d) => Some(d.step as f64 * req.dt),
                },
                metrics: r.windows.into_iter().next(),
                reused_matrices: false,
            });
        }
    };
    let (metrics, diverged_at_s) = match outcome {
        Ok(()) => (
            Some(acc.finish(model.schedule.at(window.t1).desired_speed)),
            None,
        ),
        Err(t) => (None, Some(t)),
    };
    Ok(UqRun {
        index: p.index,
        row: p.row,
        design: p.design.clone(),
        inputs: p.inputs.clone(),
        metrics,
        diverged_at_s,
        reused_matrices: reuse,
    })
}

/// Makes the runs `runs` (from [`prepare_runs`]) of the nominal model `nominal` on `threads`
/// worker threads with the request `req` (its first window is the metrics window), each with the
/// noise intensity of its drawn case; `progress(done, total)` is called on the calling thread a few times a second.
/// Results are in run order and do not depend on `threads`; raising `stop` ends the runs early
/// (the result then holds the runs finished in order before the first one not made).
pub fn run_uq(
    nominal: &Model,
    runs: &[PreparedRun],
    req: &RunRequest,
    seed: u64,
    threads: usize,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<Vec<UqRun>, UqError> {
    let total = runs.len() as u64;
    let next = AtomicU64::new(0);
    let done = AtomicU64::new(0);
    let failed = AtomicBool::new(false);
    let results: Mutex<Vec<Option<Result<UqRun, String>>>> = Mutex::new(vec![None; runs.len()]);
    let threads = threads.max(1).min(runs.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                let mut scheme: Option<FixedStep> = None;
                loop {
                    if stop.load(Ordering::Relaxed) || failed.load(Ordering::Relaxed) {
                        break;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    if k >= total {
                        break;
                    }
                    let r = run_one(nominal, &mut scheme, &runs[k as usize], req, seed);
                    if r.is_err() {
                        failed.store(true, Ordering::Relaxed);
                    }
                    results.lock().expect("results lock")[k as usize] = Some(r);
                    done.fetch_add(1, Ordering::Relaxed);
                }
            });
        }
        loop {
            let d = done.load(Ordering::Relaxed);
            progress(d, total);
            if d >= total || stop.load(Ordering::Relaxed) || failed.load(Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    });
    let results = results.into_inner().expect("results lock");
    let mut out = Vec::with_capacity(results.len());
    for (k, r) in results.into_iter().enumerate() {
        match r {
            Some(Ok(run)) => out.push(run),
            Some(Err(message)) => {
                let p = &runs[k];
                return Err(UqError::Run {
                    index: p.index,
                    design: p.design.clone(),
                    inputs: format!("{:?}", p.inputs),
                    message,
                });
            }
            None => break,
        }
    }
    Ok(out)
}

/// The nominal window of a run request: its first window.
pub fn window_of(req: &RunRequest) -> Window {
    req.windows[0]
}
