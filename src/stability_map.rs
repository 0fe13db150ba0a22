//! Stick-slip stability maps: the window metrics of docs/model.md §13 over a grid of desired table speed
//! ω_d and hook-load ratio r_h (hence static weight on bit `WOB_static = (1 − r_h) W`), each point a
//! deterministic run of the case with those set points held from t = 0 (docs/model.md §11).
//!
//! The paper shows two remedies for stick-slip — a faster table (Fig. 4) and less weight on bit
//! (Fig. 6); a map shows where the boundary lies. Points run in parallel on a rayon pool and are
//! returned in grid order, so the result does not depend on the thread count.

use crate::case::validate::{display_path, validate};
use crate::case::{Case, IntegratorKind};
use crate::model::Model;
use crate::output::{Window, WindowMetrics};
use crate::simulation::{RunError, RunRequest, RunStatus, resolve_auto_step, simulate_streaming};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The grid and run settings of a map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapRequest {
    /// Desired table speeds ω_d [rad/s].
    pub speeds: Vec<f64>,
    /// Hook-load ratios r_h.
    pub hook_load_ratios: Vec<f64>,
    /// Simulated time of every point [s].
    pub duration: f64,
    /// Metrics window (default: the second half of the run).
    pub window: Window,
    /// Integrator of every point.
    pub integrator: IntegratorKind,
    /// Time step [s]; `None` for the integrator's automatic safe step.
    pub dt: Option<f64>,
    /// Worker threads.
    pub threads: usize,
    /// A map over the PI speed controller's gains instead of the set points (docs/model.md §18):
    /// `k_p` outer, `k_i` inner, at the case's first set point (`speeds` and `hook_load_ratios`
    /// are then ignored).
    pub gains: Option<GainGrid>,
}

/// The gain axes of a map over the PI speed controller (docs/model.md §18).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainGrid {
    /// Proportional gains `k_p` [N·m·s/rad] (outer).
    pub kp_nm_s_rad: Vec<f64>,
    /// Integral gains `k_i` [N·m/rad] (inner).
    pub ki_nm_rad: Vec<f64>,
    /// Top-drive inertia `J_td` of every point [kg·m²].
    pub inertia_kg_m2: f64,
    /// For a sweep of `--factor`: the factors `F` of `k_p = F ζ`, one per `k_p` (empty otherwise).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub factors: Vec<f64>,
}

/// One axis of a map's grid, for tables and figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis<'a> {
    /// Short symbol ("ω_d", "k_p").
    pub symbol: &'static str,
    /// Description with unit, for a figure.
    pub description: &'static str,
    /// The values.
    pub values: &'a [f64],
}

/// One point of the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapPoint {
    /// ω_d [rad/s].
    pub desired_speed_rad_s: f64,
    /// r_h.
    pub hook_load_ratio: f64,
    /// `WOB_static = (1 − r_h) W` [N].
    pub wob_static_n: f64,
    /// `"ok"` or `"diverged"`.
    pub status: String,
    /// Window metrics (absent when the point diverged).
    pub metrics: Option<WindowMetrics>,
    /// `k_p` of a gain map's point [N·m·s/rad].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp_nm_s_rad: Option<f64>,
    /// `k_i` of a gain map's point [N·m/rad].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ki_nm_rad: Option<f64>,
}

/// Why a map cannot run.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// A grid point makes the case invalid (e.g. a non-positive rate of penetration).
    #[error("grid point ω_d = {speed} rad/s, r_h = {ratio}: `{field}` = {value}: {rule}")]
    InvalidPoint {
        /// ω_d.
        speed: f64,
        /// r_h.
        ratio: f64,
        /// The offending field.
        field: String,
        /// Its value.
        value: String,
        /// The broken rule.
        rule: String,
    },
    /// An empty grid or bad settings.
    #[error("{0}")]
    Settings(String),
    /// A run could not start.
    #[error("grid point ω_d = {speed} rad/s, r_h = {ratio}: {source}")]
    Run {
        /// ω_d.
        speed: f64,
        /// r_h.
        ratio: f64,
        /// Why.
        source: RunError,
    },
}

/// The case with set points `(ω_d, r_h)` held from t = 0.
pub fn case_at(case: &Case, speed: f64, ratio: f64, duration: f64) -> Case {
    let mut c = case.clone();
    c.operation.desired_speed_rad_s = speed;
    c.operation.hook_load_ratio = ratio;
    c.operation.changes.clear();
    c.simulation.duration_s = duration;
    c
}

/// `summary.json` of a map: the grid, the run settings and every point (speeds outer, ratios
/// inner).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSummary {
    /// Case name (file path or built-in name).
    pub case: String,
    /// Case title.
    #[serde(default)]
    pub title: String,
    /// Integrator of every point.
    pub integrator: String,
    /// Time step [s]; `None` (null) for the integrator's automatic safe step.
    pub dt: Option<f64>,
    /// Simulated time of every point [s].
    pub duration_s: f64,
    /// Metrics window.
    pub window: Window,
    /// ω_d of the grid [rad/s].
    pub speeds_rad_s: Vec<f64>,
    /// r_h of the grid.
    pub hook_load_ratios: Vec<f64>,
    /// Worker threads.
    pub threads: usize,
    /// Wall-clock time [s].
    pub wall_time_s: f64,
    /// `"ok"`, or `"diverged"` when some point diverged.
    pub status: String,
    /// Warnings about points' windows (see [`WindowMetrics::warning`]), each naming its point.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// The gain axes of a map over the PI speed controller's gains (docs/model.md §18); then the
    /// points are `k_p` outer, `k_i` inner, all at the one set point of `speeds_rad_s` and
    /// `hook_load_ratios`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<GainGrid>,
    /// The points, speeds outer, ratios inner.
    pub points: Vec<MapPoint>,
}

impl MapSummary {
    /// The point at outer index `i` and inner index `j`.
    pub fn point(&self, i: usize, j: usize) -> &MapPoint {
        &self.points[i * self.axes().1.values.len() + j]
    }

    /// The outer (x) and inner (y) axes of the grid.
    pub fn axes(&self) -> (Axis<'_>, Axis<'_>) {
        match &self.gains {
            None => (
                Axis {
                    symbol: "ω_d",
                    description: "desired table speed ω_d [rad/s]",
                    values: &self.speeds_rad_s,
                },
                Axis {
                    symbol: "r_h",
                    description: "hook-load ratio r_h (WOB_static = (1 − r_h) W)",
                    values: &self.hook_load_ratios,
                },
            ),
            Some(g) => (
                if g.factors.is_empty() {
                    Axis {
                        symbol: "k_p",
                        description: "proportional gain k_p [N·m·s/rad]",
                        values: &g.kp_nm_s_rad,
                    }
                } else {
                    Axis {
                        symbol: "F",
                        description: "factor F of k_p = F ζ (ζ: the top section's impedance)",
                        values: &g.factors,
                    }
                },
                Axis {
                    symbol: "k_i",
                    description: "integral gain k_i [N·m/rad]",
                    values: &g.ki_nm_rad,
                },
            ),
        }
    }
}

/// The window warnings of every point, each prefixed with its set points.
pub fn map_warnings(points: &[MapPoint]) -> Vec<String> {
    points
        .iter()
        .filter_map(|p| {
            let w = p.metrics.as_ref()?.warning()?;
            if let (Some(kp), Some(ki)) = (p.kp_nm_s_rad, p.ki_nm_rad) {
                return Some(format!(
                    "k_p = {} N·m·s/rad, k_i = {} N·m/rad: {w}",
                    crate::output::format::fmt_sig(kp, 4),
                    crate::output::format::fmt_sig(ki, 4)
                ));
            }
            Some(format!(
                "ω_d = {} rad/s, r_h = {}: {w}",
                crate::output::format::fmt_sig(p.desired_speed_rad_s, 4),
                crate::output::format::fmt_sig(p.hook_load_ratio, 4)
            ))
        })
        .collect()
}

/// A grid point: ω_d, r_h and, for a gain map, `(k_p, k_i)`.
pub type GridPoint = (f64, f64, Option<(f64, f64)>);

/// Runs every point of the map; points come back in grid order (speeds outer, ratios inner).
pub fn run_map(case: &Case, req: &MapRequest) -> Result<Vec<MapPoint>, MapError> {
    run_map_with_progress(case, req, &|_, _| {})
}

/// [`run_map`], calling `progress(done, total)` from the worker threads as each point finishes
/// (in completion order, which depends on the threads; the points do not).
pub fn run_map_with_progress(
    case: &Case,
    req: &MapRequest,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Vec<MapPoint>, MapError> {
    run_map_with_stop(case, req, progress, &AtomicBool::new(false))
}

/// Drops the rows of a map point's run: a point keeps only its window metrics.
struct NoRows;

impl crate::output::RowSink for NoRows {
    fn row(&mut self, _values: &[f64]) -> std::io::Result<()> {
        Ok(())
    }
}

/// [`run_map_with_progress`] that can be stopped: raising `stop` (e.g. on Ctrl-C) ends the
/// points running at their next time step, starts no other, and returns
/// [`MapError::Run`] with [`RunError::Interrupted`]. The points' metrics are those of
/// [`crate::simulation::simulate`] (the run's rows are not kept).
pub fn run_map_with_stop(
    case: &Case,
    req: &MapRequest,
    progress: &(dyn Fn(usize, usize) + Sync),
    stop: &AtomicBool,
) -> Result<Vec<MapPoint>, MapError> {
    let jobs = prepare_map_share(case, req, 0..usize::MAX)?;
    run_map_jobs(&jobs, req, progress, stop)
}

/// The grid points of a map in grid order (speeds outer, ratios inner; for a gain map `k_p` outer,
/// `k_i` inner).
pub fn map_grid(case: &Case, req: &MapRequest) -> Vec<GridPoint> {
    match &req.gains {
        None => req
            .speeds
            .iter()
            .flat_map(|&s| req.hook_load_ratios.iter().map(move |&r| (s, r, None)))
            .collect(),
        Some(g) => {
            let (s, r) = (
                case.operation.desired_speed_rad_s,
                case.operation.hook_load_ratio,
            );
            g.kp_nm_s_rad
                .iter()
                .flat_map(|&kp| g.ki_nm_rad.iter().map(move |&ki| (s, r, Some((kp, ki)))))
                .collect()
        }
    }
}

/// The points `share` of a map's grid (clipped to the grid; e.g. one MPI rank's share of
/// `drillsim map`), each built and checked, ready for [`run_map_jobs`].
pub struct MapJobs(Vec<MapJob>);

/// A point ready to run: ω_d, r_h, the gains of a gain map, its model and run request.
type MapJob = (f64, f64, Option<(f64, f64)>, Model, RunRequest);

impl MapJobs {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there is no point.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Builds and checks the points `share` (indices in grid order, clipped to the grid) of the map
/// `req` before any run; the settings are checked for the whole grid.
pub fn prepare_map_share(
    case: &Case,
    req: &MapRequest,
    share: std::ops::Range<usize>,
) -> Result<MapJobs, MapError> {
    let grid = map_grid(case, req);
    if grid.is_empty() {
        return Err(MapError::Settings(
            "the grid needs at least one speed and one hook-load ratio".into(),
        ));
    }
    if req.threads == 0 {
        return Err(MapError::Settings("--threads must be at least 1".into()));
    }
    if req.integrator == IntegratorKind::Dopri45 && req.dt.is_none() {
        return Err(MapError::Settings(
            "dopri45 needs an explicit sampling step (--dt)".into(),
        ));
    }
    // Build and check every point before any work.
    let share = share.start.min(grid.len())..share.end.min(grid.len());
    let mut jobs = Vec::new();
    for &(speed, ratio, gains) in &grid[share] {
        {
            let mut c = case_at(case, speed, ratio, req.duration);
            if let (Some((kp, ki)), Some(g)) = (gains, &req.gains) {
                let td = &mut c.top_drive;
                td.control = crate::case::TopDriveControl::PiSpeed;
                td.inertia_kg_m2 = g.inertia_kg_m2;
                td.kp_nm_s_rad = Some(kp);
                td.ki_nm_rad = Some(ki);
            }
            if let Some(v) = validate(&c).into_iter().next() {
                return Err(MapError::InvalidPoint {
                    speed,
                    ratio,
                    field: display_path(&v.path),
                    value: v.value,
                    rule: v.rule,
                });
            }
            let model = Model::new(&c).map_err(|e| MapError::Settings(e.to_string()))?;
            let mut run = RunRequest::from_model(&model);
            run.integrator = req.integrator;
            run.dt = match req.dt {
                Some(dt) => dt,
                None => {
                    resolve_auto_step(&model, req.integrator).map_err(|source| MapError::Run {
                        speed,
                        ratio,
                        source,
                    })?
                }
            };
            run.duration = req.duration;
            run.windows = vec![req.window];
            crate::simulation::check_request(&model, &run).map_err(|source| MapError::Run {
                speed,
                ratio,
                source,
            })?;
            jobs.push((speed, ratio, gains, model, run));
        }
    }
    Ok(MapJobs(jobs))
}

/// Runs the points `jobs` (from [`prepare_map_share`]) of the map `req` on `req.threads` threads;
/// the points come back in grid order; `progress` and `stop` as in [`run_map_with_stop`].
pub fn run_map_jobs(
    jobs: &MapJobs,
    req: &MapRequest,
    progress: &(dyn Fn(usize, usize) + Sync),
    stop: &AtomicBool,
) -> Result<Vec<MapPoint>, MapError> {
    let jobs = &jobs.0;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(req.threads)
        .thread_name(|i| format!("drillsim-map-{i}"))
        .build()
        .map_err(|e| MapError::Settings(format!("cannot start {} threads: {e}", req.threads)))?;
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let width = batch_width(jobs.len(), req.threads);
    let groups = batches(jobs, req, width);
    let run_group = |group: &Vec<usize>| -> Result<Vec<MapPoint>, MapError> {
        if group.len() > 1 {
            let points = if width == 8 {
                run_batch::<8>(jobs, group, req, stop)?
            } else {
                run_batch::<4>(jobs, group, req, stop)?
            };
            for _ in group {
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            }
            return Ok(points);
        }
        let one = &jobs[group[0]];
        run_single(one, stop)
            .inspect(|_| {
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            })
            .map(|p| vec![p])
    };
    pool.install(|| {
        groups
            .par_iter()
            .map(run_group)
            .collect::<Result<Vec<_>, _>>()
            .map(|g| g.into_iter().flatten().collect())
    })
}

/// Points side by side in a batch: 8, or 4 where that shares `points` out more evenly over
/// `threads` (a batch costs about the same however many of its lanes are used, and one of 8
/// lanes about 1.76 times one of 4, measured on the README's 8 × 5 map with one thread).
fn batch_width(points: usize, threads: usize) -> usize {
    let t = threads.max(1);
    let rounds = |w: usize| points.div_ceil(w).div_ceil(t) as f64;
    if rounds(8) * 1.76 <= rounds(4) { 8 } else { 4 }
}

/// The points run side by side ([`crate::solvers::CentralScheme::run_lanes_each`]): runs of
/// consecutive points (grid order) of up to `width` that `central` integrates with the same
/// step and the same matrices (a map over set points; a gain map or another integrator runs point
/// by point). Each point's results are bit-identical either way.
fn batches(jobs: &[MapJob], req: &MapRequest, width: usize) -> Vec<Vec<usize>> {
    use crate::solvers::Dynamics;
    let batchable = req.integrator == IntegratorKind::Central && req.gains.is_none();
    let same = |a: &MapJob, b: &MapJob| {
        let (ma, mb) = (&a.3, &b.3);
        a.4.dt.to_bits() == b.4.dt.to_bits()
            && a.4.n_steps() == b.4.n_steps()
            && ma.mass().same_bits(mb.mass())
            && ma.stiffness().same_bits(mb.stiffness())
            && ma.damping().same_bits(mb.damping())
            && ma.top_drive == mb.top_drive
            && ma.implicit_dofs() == mb.implicit_dofs()
            && ma.explicit_rate_dofs() == mb.explicit_rate_dofs()
    };
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, job) in jobs.iter().enumerate() {
        match groups.last_mut() {
            Some(g) if batchable && g.len() < width && same(&jobs[g[0]], job) => g.push(i),
            _ => groups.push(vec![i]),
        }
    }
    groups
}

/// One point on its own.
fn run_single(job: &MapJob, stop: &AtomicBool) -> Result<MapPoint, MapError> {
    let (speed, ratio, _, model, run) = job;
    let fail = |source| MapError::Run {
        speed: *speed,
        ratio: *ratio,
        source,
    };
    if stop.load(Ordering::Relaxed) {
        return Err(fail(RunError::Interrupted { time_s: 0.0 }));
    }
    let r = simulate_streaming(
        model,
        run,
        &mut crate::solvers::NoNoise,
        NoRows,
        |_| {},
        stop,
    )
    .map(|(r, _)| r)
    .map_err(fail)?;
    Ok(map_point(
        job,
        match r.status {
            RunStatus::Ok => r.windows.into_iter().next(),
            RunStatus::Diverged(_) => None,
        },
    ))
}

/// The point of `job` with the metrics of its window (`None`: the run diverged).
fn map_point(job: &MapJob, metrics: Option<WindowMetrics>) -> MapPoint {
    let (speed, ratio, gains, model, _) = job;
    MapPoint {
        desired_speed_rad_s: *speed,
        hook_load_ratio: *ratio,
        wob_static_n: model.schedule.initial().static_wob,
        status: if metrics.is_some() { "ok" } else { "diverged" }.to_string(),
        metrics,
        kp_nm_s_rad: gains.map(|g| g.0),
        ki_nm_rad: gains.map(|g| g.1),
    }
}

/// The window metrics of each lane of a batch, pushed as a single run's observer pushes them.
struct MapLanes<'a> {
    accs: Vec<crate::output::metrics::WindowAccumulator>,
    dt: f64,
    /// The run's key DOFs (the bit's twist and lateral DOFs are what the metrics read).
    dofs: crate::model::KeyDofs,
    kept: usize,
    stop: &'a AtomicBool,
    last_time: f64,
    /// The bit's twist and lateral DOFs: all the metrics read.
    reads: Vec<usize>,
}

impl crate::solvers::lanes::LaneObserver for MapLanes<'_> {
    fn wants(&mut self, step: u64) -> bool {
        // The window's steps alone (the accumulators take no other).
        let time = step as f64 * self.dt;
        self.last_time = time;
        self.accs[0].covers(time)
    }

    fn observe(&mut self, lane: usize, v: &crate::solvers::StepView<'_>) {
        let dofs = self.dofs;
        self.accs[lane].push(
            v.time,
            v.q_dot[dofs.bit_theta],
            v.forces.wob,
            v.forces.tob,
            || dofs.bit_lateral_displacement(v.q),
        );
    }

    fn stop(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    fn lanes_kept(&self) -> usize {
        self.kept
    }

    fn reads(&self) -> Option<&[usize]> {
        Some(&self.reads)
    }
}

/// The points `group` of `jobs` in one batch of `W` lanes (padded with its last point, whose
/// copies are not kept).
fn run_batch<const W: usize>(
    jobs: &[MapJob],
    group: &[usize],
    req: &MapRequest,
    stop: &AtomicBool,
) -> Result<Vec<MapPoint>, MapError> {
    use crate::simulation::initial_velocity;
    use crate::solvers::{CentralScheme, NoNoise, solve_static};
    let lane_job = |l: usize| &jobs[group[l.min(group.len() - 1)]];
    let fail = |l: usize, source: RunError| {
        let j = lane_job(l);
        MapError::Run {
            speed: j.0,
            ratio: j.1,
            source,
        }
    };
    // The points' own starts; the padding lanes share the last one's.
    let mut starts = Vec::with_capacity(group.len());
    for l in 0..group.len() {
        let model = &lane_job(l).3;
        let st = solve_static(model, model.schedule.initial())
            .map_err(|e| fail(l, RunError::Numerical(e.to_string())))?;
        starts.push((st.q0, initial_velocity(model)));
    }
    let (first, run) = (&lane_job(0).3, &lane_job(0).4);
    let mut scheme = CentralScheme::new(first, run.dt)
        .map_err(|e| fail(0, RunError::Numerical(e.to_string())))?;
    let systems: [&Model; W] = std::array::from_fn(|l| &lane_job(l).3);
    let start_refs: [(&[f64], &[f64]); W] = std::array::from_fn(|l| {
        let (q0, v0) = &starts[l.min(group.len() - 1)];
        (q0.as_slice(), v0.as_slice())
    });
    let mut observer = MapLanes {
        accs: (0..W)
            .map(|_| crate::output::metrics::WindowAccumulator::new(req.window, run.dt))
            .collect(),
        dt: run.dt,
        dofs: first.dofs,
        kept: group.len(),
        stop,
        last_time: 0.0,
        reads: std::iter::once(first.dofs.bit_theta)
            .chain(first.dofs.bit_lateral.into_iter().flat_map(|(a, b)| [a, b]))
            .collect(),
    };
    let mut noises = [NoNoise; W];
    let outcome = scheme.run_lanes_each(
        &systems,
        &start_refs,
        run.n_steps(),
        &mut noises,
        &mut observer,
    );
    if outcome.stopped {
        return Err(fail(
            0,
            RunError::Interrupted {
                time_s: observer.last_time,
            },
        ));
    }
    Ok(group
        .iter()
        .enumerate()
        .map(|(l, &i)| {
            let model = &jobs[i].3;
            let metrics = outcome.lanes[l]
                .is_ok()
                .then(|| observer.accs[l].finish(model.schedule.at(req.window.t1).desired_speed));
            map_point(&jobs[i], metrics)
        })
        .collect())
}

/// `n` evenly spaced values from `a` to `b` inclusive (`n = 1` gives `a`).
pub fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    match n {
        0 => Vec::new(),
        1 => vec![a],
        _ => (0..n)
            .map(|k| a + (b - a) * k as f64 / (n - 1) as f64)
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::linspace;

    #[test]
    fn linspace_includes_both_ends() {
        assert_eq!(linspace(10.0, 30.0, 3), vec![10.0, 20.0, 30.0]);
        assert_eq!(linspace(5.0, 9.0, 1), vec![5.0]);
    }
}
