//! `drillsim._drillsim`: the Python binding of the drillsim library (pyo3).
//!
//! A thin layer: every number comes from the `drillsim` crate, called as the command line calls
//! it (`src/cli/*.rs`). This module turns Python arguments into the library's requests (refusing
//! bad ones with `ValueError`, bad cases with `drillsim.CaseError` located in the case text),
//! runs the work on a thread without the GIL while the calling thread polls for Ctrl-C and feeds
//! a progress callback, and hands results back as numpy arrays (moved, not copied) and JSON texts
//! of the structures the command line writes to `summary.json`. The pure-Python package
//! `drillsim` (python/drillsim/__init__.py) wraps these functions with docstrings, progress bars
//! and the result classes.

// `!(x > 0.0)` is used on purpose throughout: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use drillsim::case::validate::{PathSeg, fmt_num};
use drillsim::case::{
    BUILTIN_CASE_NAME, BUILTIN_CASE_TOML, Case, CaseSource, IntegratorKind, StepSize,
    load_case_file, parse_case,
};
use drillsim::geometric::GeometricStiffness;
use drillsim::model::{Model, ModelError};
use drillsim::monte_carlo::{
    EnsembleHooks, EnsemblePlan, EnsembleStatus, MC_CHANNELS, McError, McRequest, check_mc_request,
    run_monte_carlo_with,
};
use drillsim::output::Window;
use drillsim::output::files::{LimitsSummary, StaticSummary};
use drillsim::simulation::{RunError, RunRequest, default_window, last_change_time};
use drillsim::solvers::StabilityLimits;
use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::{
    PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

pyo3::create_exception!(
    _drillsim,
    CaseError,
    PyValueError,
    "A case that breaks a rule of the case format: `field`, `value`, `rule` and `line` (1-based, \
     in the case text) of the first problem, `problems` (a list of dicts with the same keys) of \
     all; `str(e)` is the command line's message."
);

/// The cases shipped with drillsim (the paper's, docs/model.md §16), by name.
const BUILTIN_CASES: [(&str, &str); 8] = [
    (BUILTIN_CASE_NAME, BUILTIN_CASE_TOML),
    (
        "qiu-yang-2013/steady-30",
        include_str!("../../examples/qiu-yang-2013/steady-30.toml"),
    ),
    (
        "qiu-yang-2013/speed-up-30",
        include_str!("../../examples/qiu-yang-2013/speed-up-30.toml"),
    ),
    (
        "qiu-yang-2013/hook-load-0.8",
        include_str!("../../examples/qiu-yang-2013/hook-load-0.8.toml"),
    ),
    (
        "qiu-yang-2013/mc-s0-200",
        include_str!("../../examples/qiu-yang-2013/mc-s0-200.toml"),
    ),
    (
        "qiu-yang-2013/mc-s0-2000",
        include_str!("../../examples/qiu-yang-2013/mc-s0-2000.toml"),
    ),
    (
        "qiu-yang-2013/uq-stick-slip-15",
        include_str!("../../examples/qiu-yang-2013/uq-stick-slip-15.toml"),
    ),
    (
        "field/well-3000m",
        include_str!("../../examples/field/well-3000m.toml"),
    ),
];

// ---------------------------------------------------------------------------------------------
// Errors

fn value_error(msg: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(msg.to_string())
}

fn failure(msg: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(msg.to_string())
}

/// A `drillsim::case::CaseError` as a Python `CaseError` with the first problem's parts.
fn case_error(py: Python<'_>, e: &drillsim::case::CaseError) -> PyErr {
    let err = CaseError::new_err(e.to_string());
    let problems = PyList::empty(py);
    for p in e.problems() {
        let d = PyDict::new(py);
        let _ = d.set_item("field", p.field.clone());
        let _ = d.set_item("value", p.value.clone());
        let _ = d.set_item("rule", p.rule.clone());
        let _ = d.set_item("line", p.line);
        let _ = d.set_item("column", p.column);
        let _ = problems.append(d);
    }
    let v = err.value(py);
    let first = e.problems().first();
    let _ = v.setattr("field", first.and_then(|p| p.field.clone()));
    let _ = v.setattr("value", first.and_then(|p| p.value.clone()));
    let _ = v.setattr(
        "rule",
        first.map_or_else(|| e.to_string(), |p| p.rule.clone()),
    );
    let _ = v.setattr("line", first.and_then(|p| p.line));
    let _ = v.setattr("column", first.and_then(|p| p.column));
    let _ = v.setattr("problems", problems);
    err
}

/// The model of a case; unusable derived quantities are refused at their case fields.
fn build_model(py: Python<'_>, case: &Case, source: &CaseSource) -> PyResult<Model> {
    Model::new(case).map_err(|e| match e {
        ModelError::Invalid(v) => case_error(py, &source.error_for(&v)),
        other => value_error(format!("{}: {other}", source.name)),
    })
}

fn located(py: Python<'_>, source: &CaseSource, v: drillsim::case::Violation) -> PyErr {
    case_error(py, &source.error_for(&[v]))
}

fn to_json<T: serde::Serialize>(v: &T) -> PyResult<String> {
    serde_json::to_string(v).map_err(failure)
}

// ---------------------------------------------------------------------------------------------
// Running long work: off the GIL, on a thread, with Ctrl-C and progress

/// Progress shared by the worker and the polling thread: `done` of `total` (f64 bits).
#[derive(Default)]
struct Progress {
    done: AtomicU64,
    total: AtomicU64,
}

impl Progress {
    fn set(&self, done: f64, total: f64) {
        self.done.store(done.to_bits(), Ordering::Relaxed);
        self.total.store(total.to_bits(), Ordering::Relaxed);
    }
    fn get(&self) -> (f64, f64) {
        (
            f64::from_bits(self.done.load(Ordering::Relaxed)),
            f64::from_bits(self.total.load(Ordering::Relaxed)),
        )
    }
}

/// How often the calling thread looks for Ctrl-C and updates the progress callback.
const POLL: Duration = Duration::from_millis(20);

/// Runs `work` on a thread of its own with the GIL released. The calling thread checks for
/// signals (Ctrl-C: `KeyboardInterrupt`) every [`POLL`] and calls `callback(done, total)` when the
/// progress changed; a signal (or an exception from the callback) raises `stop`, which the work
/// honours within a time step, and is re-raised once the work has ended.
fn interruptible<T: Send>(
    py: Python<'_>,
    stop: &AtomicBool,
    progress: &Progress,
    callback: Option<Py<PyAny>>,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    py.detach(|| {
        std::thread::scope(|s| {
            let handle = std::thread::Builder::new()
                .name("drillsim-py".into())
                .spawn_scoped(s, work)
                .map_err(|e| failure(format!("cannot start a worker thread: {e}")))?;
            let mut raised: Option<PyErr> = None;
            let mut shown = (f64::NAN, f64::NAN);
            let mut report = |py: Python<'_>| -> PyResult<()> {
                let now = progress.get();
                if let Some(cb) = &callback
                    && now != shown
                    && now.1 > 0.0
                {
                    shown = now;
                    cb.call1(py, now)?;
                }
                Ok(())
            };
            while !handle.is_finished() {
                std::thread::sleep(POLL);
                let polled = Python::attach(|py| {
                    py.check_signals()?;
                    report(py)
                });
                if let Err(e) = polled {
                    stop.store(true, Ordering::Relaxed);
                    raised = Some(e);
                    break;
                }
            }
            let out = handle.join();
            if let Some(e) = raised {
                return Err(e);
            }
            Python::attach(report)?;
            out.map_err(|_| failure("the drillsim worker thread panicked"))
        })
    })
}

fn interrupted_error(what: &str) -> PyErr {
    PyKeyboardInterrupt::new_err(format!("{what} interrupted; no result was kept"))
}

// ---------------------------------------------------------------------------------------------
// Cases

/// A validated case: its TOML text (the single source of truth; `with_` edits it) and name.
#[pyclass(module = "drillsim._drillsim", name = "Case", frozen)]
struct PyCase {
    case: Case,
    source: CaseSource,
}

/// Whether a one-line `s` that names no file reads as TOML text rather than a path.
fn looks_like_toml(s: &str) -> bool {
    s.contains('=') || s.contains('[')
}

impl PyCase {
    fn parse(py: Python<'_>, name: &str, text: &str) -> PyResult<Self> {
        let (case, source) = parse_case(name, text).map_err(|e| case_error(py, &e))?;
        Ok(Self { case, source })
    }
}

/// Splits `a.b[2].c` into key and index segments.
fn parse_dotted(path: &str) -> PyResult<Vec<PathSeg>> {
    let bad = || {
        value_error(format!(
            "case key `{path}`: must be a dotted key path such as `operation.desired_speed_rad_s` \
             or `sections[1].inner_diameter_m`"
        ))
    };
    let mut segs = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if key.is_empty() {
            return Err(bad());
        }
        segs.push(PathSeg::key(key));
        while !rest.is_empty() {
            let end = rest.find(']').ok_or_else(bad)?;
            let idx: usize = rest[1..end].trim().parse().map_err(|_| bad())?;
            segs.push(PathSeg::Index(idx));
            rest = &rest[end + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(bad());
            }
        }
    }
    Ok(segs)
}

/// A Python value as a TOML value (bool, int, float, str, list, dict).
fn toml_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml_edit::Value> {
    use pyo3::types::{PyBool, PyFloat, PyInt, PyTuple};
    if v.is_instance_of::<PyBool>() {
        return Ok(v.extract::<bool>()?.into());
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| value_error(format!("{key} = {v}: an integer beyond the 64-bit range")))?;
        return Ok(i.into());
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(v.extract::<f64>()?.into());
    }
    if let Ok(s) = v.cast::<PyString>() {
        return Ok(s.to_cow()?.as_ref().into());
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let mut arr = toml_edit::Array::new();
        for item in v.try_iter()? {
            arr.push(toml_value(key, &item?)?);
        }
        return Ok(arr.into());
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml_edit::InlineTable::new();
        for (k, item) in d.iter() {
            let k: String = k.extract()?;
            t.insert(&k, toml_value(key, &item)?);
        }
        return Ok(t.into());
    }
    // numpy scalars and other numbers
    if let Ok(f) = v.extract::<f64>() {
        return Ok(f.into());
    }
    Err(value_error(format!(
        "{key} = {}: a case value must be a bool, int, float, str, list or dict",
        v.repr().map_or_else(|_| "?".into(), |r| r.to_string())
    )))
}

/// Sets (or, with `None`, removes) the value at `segs` (which starts with a key) in `table`,
/// creating tables as needed.
fn set_in_table(
    table: &mut dyn toml_edit::TableLike,
    key: &str,
    segs: &[PathSeg],
    value: Option<toml_edit::Value>,
) -> PyResult<()> {
    let Some((PathSeg::Key(k), rest)) = segs.split_first() else {
        return Err(value_error(format!(
            "case key `{key}`: indexes something that is not a list"
        )));
    };
    if rest.is_empty() {
        match value {
            None => {
                table.remove(k);
            }
            Some(mut v) => {
                if let Some(old) = table.get(k).and_then(|i| i.as_value()) {
                    // Keep the comment after the old value.
                    *v.decor_mut() = old.decor().clone();
                }
                table.insert(k, toml_edit::Item::Value(v));
            }
        }
        return Ok(());
    }
    if table.get(k).is_none() {
        if value.is_none() {
            return Ok(());
        }
        table.insert(k, toml_edit::Item::Table(toml_edit::Table::new()));
    }
    let child = table.get_mut(k).expect("present");
    set_in_item(child, key, rest, value)
}

/// [`set_in_table`] below an item: a table (by key) or a list (by index).
fn set_in_item(
    item: &mut toml_edit::Item,
    key: &str,
    segs: &[PathSeg],
    value: Option<toml_edit::Value>,
) -> PyResult<()> {
    let past = |i: usize, len: usize| {
        value_error(format!(
            "case key `{key}`: index {i} is past the list's {len} entries"
        ))
    };
    match segs.first() {
        Some(PathSeg::Key(_)) => {
            let t = item.as_table_like_mut().ok_or_else(|| {
                value_error(format!("case key `{key}`: its parent is not a table"))
            })?;
            set_in_table(t, key, segs, value)
        }
        Some(PathSeg::Index(i)) => {
            let rest = &segs[1..];
            match item {
                toml_edit::Item::ArrayOfTables(a) => {
                    let len = a.len();
                    let t = a.get_mut(*i).ok_or_else(|| past(*i, len))?;
                    if rest.is_empty() {
                        return Err(value_error(format!(
                            "case key `{key}`: names a whole table; give one of its keys"
                        )));
                    }
                    set_in_table(t, key, rest, value)
                }
                toml_edit::Item::Value(toml_edit::Value::Array(arr)) => {
                    let len = arr.len();
                    if *i >= len {
                        return Err(past(*i, len));
                    }
                    if rest.is_empty() {
                        match value {
                            None => {
                                arr.remove(*i);
                            }
                            Some(v) => {
                                arr.replace(*i, v);
                            }
                        }
                        return Ok(());
                    }
                    match arr.get_mut(*i) {
                        Some(toml_edit::Value::InlineTable(t)) => set_in_table(t, key, rest, value),
                        _ => Err(value_error(format!(
                            "case key `{key}`: entry {i} of the list is not a table"
                        ))),
                    }
                }
                _ => Err(value_error(format!(
                    "case key `{key}`: indexes something that is not a list"
                ))),
            }
        }
        None => Err(value_error(format!("case key `{key}`: empty"))),
    }
}

#[pymethods]
impl PyCase {
    /// Case.from_toml(path_or_text, name=None)
    ///
    /// Reads and validates a case: a path (str or os.PathLike) of a TOML case file, or the TOML
    /// text itself (a str with a newline, or one line with `=` or `[` that names no file).
    /// Raises CaseError naming the field, value, rule and line of each problem (the same rules
    /// and messages as the command line), FileNotFoundError/OSError for a file it cannot read.
    #[staticmethod]
    #[pyo3(signature = (path_or_text, name=None))]
    fn from_toml(
        py: Python<'_>,
        path_or_text: &Bound<'_, PyAny>,
        name: Option<String>,
    ) -> PyResult<Self> {
        let is_path = path_or_text.hasattr("__fspath__")?;
        let s: String = if is_path {
            path_or_text.call_method0("__fspath__")?.extract()?
        } else {
            path_or_text.extract().map_err(|_| {
                value_error("path_or_text: must be a str (a path or TOML text) or os.PathLike")
            })?
        };
        let text = !is_path
            && (s.contains('\n') || (!std::path::Path::new(&s).exists() && looks_like_toml(&s)));
        if text {
            return Self::parse(py, name.as_deref().unwrap_or("<string>"), &s);
        }
        let path = std::path::PathBuf::from(&s);
        let (case, mut source) = load_case_file(&path).map_err(|e| match &e {
            drillsim::case::CaseError::Io { source, .. } => {
                if source.kind() == std::io::ErrorKind::NotFound {
                    PyFileNotFoundError::new_err(e.to_string())
                } else {
                    PyOSError::new_err(e.to_string())
                }
            }
            _ => case_error(py, &e),
        })?;
        if let Some(n) = name {
            source.name = n;
        }
        Ok(Self { case, source })
    }

    /// Case.builtin(name="qiu-yang-2013/stick-slip-15")
    ///
    /// A case shipped with drillsim; `Case.builtin_names()` lists them. The default is the
    /// paper's stick-slip case (Fig. 3: ω_d = 15 rad/s, r_h = 0.6, 80 s).
    #[staticmethod]
    #[pyo3(signature = (name=None))]
    fn builtin(py: Python<'_>, name: Option<&str>) -> PyResult<Self> {
        let name = name.unwrap_or(BUILTIN_CASE_NAME);
        let (n, text) = BUILTIN_CASES
            .iter()
            .find(|(n, _)| *n == name || n.rsplit('/').next() == Some(name))
            .ok_or_else(|| {
                value_error(format!(
                    "name = {name:?}: not a built-in case; use one of {}",
                    BUILTIN_CASES
                        .iter()
                        .map(|(n, _)| format!("{n:?}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        Self::parse(py, n, text)
    }

    /// The names of the built-in cases.
    #[staticmethod]
    fn builtin_names() -> Vec<&'static str> {
        BUILTIN_CASES.iter().map(|(n, _)| *n).collect()
    }

    /// The case's TOML text (what `Case.from_toml` reads back to an equal case).
    fn to_toml(&self) -> String {
        self.source.text.clone()
    }

    /// The name messages use (the file path, or the built-in case's name).
    #[getter]
    fn name(&self) -> String {
        self.source.name.clone()
    }

    /// The case's title.
    #[getter]
    fn title(&self) -> String {
        self.case.title.clone()
    }

    /// case.with_(**edits) -> Case
    ///
    /// A new case with the values at dotted key paths replaced, e.g.
    /// `case.with_(**{"operation.desired_speed_rad_s": 30.0, "sections[1].elements": 12})`
    /// (a value of None removes the key). The edited TOML text is validated by the same rules
    /// as a case file; a problem raises CaseError with the line in the edited text.
    #[pyo3(signature = (**edits))]
    fn with_(&self, py: Python<'_>, edits: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut doc: toml_edit::DocumentMut = self
            .source
            .text
            .parse()
            .map_err(|e| failure(format!("the case text cannot be edited: {e}")))?;
        if let Some(edits) = edits {
            for (k, v) in edits.iter() {
                let key: String = k.extract()?;
                let segs = parse_dotted(&key)?;
                let value = if v.is_none() {
                    None
                } else {
                    Some(toml_value(&key, &v)?)
                };
                set_in_table(doc.as_table_mut(), &key, &segs, value)?;
            }
        }
        Self::parse(py, &self.source.name, &doc.to_string())
    }

    fn __repr__(&self) -> String {
        format!("Case({:?}: {:?})", self.source.name, self.case.title)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.case == other.case
    }
}

// ---------------------------------------------------------------------------------------------
// Arguments

fn parse_integrator(s: Option<&str>) -> PyResult<Option<IntegratorKind>> {
    s.map(|s| match s {
        "paper" => Ok(IntegratorKind::Paper),
        "central" => Ok(IntegratorKind::Central),
        "dopri45" => Ok(IntegratorKind::Dopri45),
        _ => Err(value_error(format!(
            "integrator = {s:?}: unknown integrator; use \"paper\", \"central\" or \"dopri45\""
        ))),
    })
    .transpose()
}

fn parse_geometric(s: Option<&str>) -> PyResult<Option<GeometricStiffness>> {
    s.map(|s| match s {
        "off" => Ok(GeometricStiffness::Off),
        "static" => Ok(GeometricStiffness::Static),
        "dynamic" => Ok(GeometricStiffness::Dynamic),
        _ => Err(value_error(format!(
            "geometric_stiffness = {s:?}: use \"off\", \"static\" or \"dynamic\" (docs/model.md §17)"
        ))),
    })
    .transpose()
}

/// `dt`: seconds (a finite number > 0) or "auto".
fn parse_dt(dt: Option<&Bound<'_, PyAny>>) -> PyResult<Option<StepSize>> {
    let Some(dt) = dt else { return Ok(None) };
    if let Ok(s) = dt.extract::<String>() {
        if s == "auto" {
            return Ok(Some(StepSize::Auto));
        }
        return Err(value_error(format!(
            "dt = {s:?}: must be a number of seconds or \"auto\""
        )));
    }
    let v: f64 = dt
        .extract()
        .map_err(|_| value_error("dt: must be a number of seconds or \"auto\""))?;
    if !(v > 0.0) || !v.is_finite() {
        return Err(value_error(format!(
            "dt = {}: must be a finite number > 0 (seconds) or \"auto\"",
            fmt_num(v)
        )));
    }
    Ok(Some(StepSize::Seconds(v)))
}

fn positive(name: &str, v: Option<f64>, unit: &str) -> PyResult<Option<f64>> {
    match v {
        Some(x) if !(x > 0.0) || !x.is_finite() => Err(value_error(format!(
            "{name} = {}: must be a finite number > 0 ({unit})",
            fmt_num(x)
        ))),
        v => Ok(v),
    }
}

fn threads_arg(threads: Option<i64>) -> PyResult<usize> {
    const MAX_THREADS: i64 = 256;
    match threads {
        None => Ok(std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(MAX_THREADS as usize)),
        Some(t) if (1..=MAX_THREADS).contains(&t) => Ok(t as usize),
        Some(t) => Err(value_error(format!(
            "threads = {t}: must be a whole number from 1 to {MAX_THREADS} (the output does not \
             depend on the count)"
        ))),
    }
}

/// `windows`: a list of `(t0, t1)` pairs [s].
fn windows_arg(windows: Option<Vec<(f64, f64)>>) -> Vec<Window> {
    windows
        .unwrap_or_default()
        .into_iter()
        .map(|(t0, t1)| Window { t0, t1 })
        .collect()
}

/// The rule of a step past the stability limit (the words of `drillsim run`).
fn unstable_rule(limits: &StabilityLimits) -> String {
    format!(
        "must be below the {} integrator's stability limit {:.4e} s, set by {} (2/ω_max = {:.4e} s, \
         ω_max = {:.2} rad/s; 2/λ_max(M⁻¹C) = {:.4e} s; with contacts 2/ω_max = {:.4e} s); a safe step is {} s",
        limits.integrator.name(),
        limits.dt_max(),
        limits.binding(),
        limits.dt_displacement,
        limits.omega_max,
        limits.dt_velocity,
        limits.dt_contact,
        drillsim::output::format::fmt_step(limits.suggested_dt())
    )
}

/// The refusal of a request by [`drillsim::simulation::check_request`], naming the argument or
/// the case key.
fn run_refusal(py: Python<'_>, e: RunError, from_args: bool, source: &CaseSource) -> PyErr {
    match e {
        RunError::UnstableStep { dt, limits } => {
            let rule = unstable_rule(&limits);
            if from_args {
                value_error(format!("dt = {}: {rule}", fmt_num(dt)))
            } else {
                case_error(
                    py,
                    &source.error_at(
                        &[PathSeg::key("simulation"), PathSeg::key("dt_s")],
                        "simulation.dt_s",
                        fmt_num(dt),
                        rule,
                    ),
                )
            }
        }
        RunError::TooManyWindows { count } => value_error(format!(
            "windows: {count} given, at most {} (each is tracked at every step)",
            drillsim::simulation::MAX_WINDOWS
        )),
        RunError::WindowOutsideRun { t0, t1, duration } => value_error(format!(
            "windows ({}, {}): must satisfy 0 ≤ t0 < t1 ≤ duration = {} s",
            fmt_num(t0),
            fmt_num(t1),
            fmt_num(duration)
        )),
        e => failure(e),
    }
}

/// The run request of a case with the call's overrides: the checks of the command line's
/// `request_with_overrides` and `check_step_count` (src/cli/mod.rs), naming the Python arguments.
#[allow(clippy::too_many_arguments)]
fn request(
    py: Python<'_>,
    model: &Model,
    case: &Case,
    source: &CaseSource,
    duration: Option<f64>,
    integrator: Option<IntegratorKind>,
    dt: Option<StepSize>,
    windows: &[Window],
) -> PyResult<RunRequest> {
    let mut req = RunRequest::from_model(model);
    if let Some(d) = positive("duration", duration, "seconds")? {
        req.duration = d;
    }
    if let Some(kind) = integrator {
        req.integrator = kind;
    }
    // The numerics before any work, blamed on the case field that causes a failure.
    drillsim::solvers::limits(model, req.integrator)
        .map_err(|e| located(py, source, model.blame_modal(&e)))?;
    drillsim::solvers::solve_static(model, model.schedule.initial())
        .map_err(|e| located(py, source, model.blame_static(&e)))?;
    req.dt = match dt.unwrap_or(case.simulation.dt_s) {
        StepSize::Seconds(dt) => dt,
        StepSize::Auto => {
            drillsim::simulation::resolve_auto_step(model, req.integrator).map_err(failure)?
        }
    };
    let dt_name = if dt.is_some() {
        "dt"
    } else {
        "simulation.dt_s"
    };
    let duration_name = if duration.is_some() {
        "duration"
    } else {
        "simulation.duration_s"
    };
    if req.dt >= req.duration {
        return Err(value_error(format!(
            "time step {} s must be smaller than the duration {} s",
            fmt_num(req.dt),
            fmt_num(req.duration)
        )));
    }
    if let Some(StepSize::Seconds(step)) = dt
        && step > req.output_interval
    {
        return Err(value_error(format!(
            "dt = {}: must be ≤ the case's simulation.output_interval_s = {} s (the output \
             interval holds whole steps)",
            fmt_num(step),
            fmt_num(req.output_interval)
        )));
    }
    let given = !windows.is_empty();
    req.windows = if given {
        windows.to_vec()
    } else {
        vec![default_window(req.duration, last_change_time(model))]
    };
    drillsim::case::validate::steps_rule(req.duration, req.dt).map_err(|rule| {
        value_error(format!(
            "{dt_name} = {} s with {duration_name} = {} s: the time step {rule}",
            fmt_num(req.dt),
            fmt_num(req.duration)
        ))
    })?;
    let n_steps = req.n_steps();
    for w in &req.windows {
        let inside = w.t0.is_finite()
            && w.t1.is_finite()
            && w.t0 >= 0.0
            && w.t1 > w.t0
            && w.t1 <= req.duration * (1.0 + 1e-12);
        if !inside {
            return Err(value_error(format!(
                "windows ({}, {}): must satisfy 0 ≤ t0 < t1 ≤ duration = {} s",
                fmt_num(w.t0),
                fmt_num(w.t1),
                fmt_num(req.duration)
            )));
        }
        if drillsim::case::validate::steps_in_window(w.t0, w.t1, req.dt, n_steps) == 0 {
            let rule = format!(
                "holds no time step (steps every {} s); the window's metrics would be empty",
                fmt_num(req.dt)
            );
            return Err(value_error(if given {
                format!(
                    "windows ({}, {}): {rule}; widen it to at least one step",
                    fmt_num(w.t0),
                    fmt_num(w.t1)
                )
            } else {
                format!(
                    "{duration_name} = {} s: the default window {}:{} (the second half of the \
                     run after its last set-point change) {rule}; give windows",
                    fmt_num(req.duration),
                    fmt_num(w.t0),
                    fmt_num(w.t1)
                )
            }));
        }
    }
    Ok(req)
}

/// Refuses a clamped top for a run (the words of `drillsim run`).
fn check_top(case: &Case, source: &CaseSource) -> PyResult<()> {
    if case.top.fix_axial || case.top.fix_torsion {
        return Err(value_error(format!(
            "{}: `top.fix_axial` and `top.fix_torsion` must be false for a run: the top carries the \
             hook load and the top-drive torque (docs/model.md §4, §9); clamped tops are for modal analysis",
            source.name
        )));
    }
    Ok(())
}

fn case_with_geometric(c: &PyCase, g: Option<&str>) -> PyResult<Case> {
    let mut case = c.case.clone();
    if let Some(g) = parse_geometric(g)? {
        case.model.geometric_stiffness = g;
    }
    Ok(case)
}

// ---------------------------------------------------------------------------------------------
// run

/// Rows kept column by column, so each channel becomes a contiguous numpy array without a copy.
struct Columns {
    cols: Vec<Vec<f64>>,
}

impl drillsim::output::RowSink for Columns {
    #[inline]
    fn row(&mut self, values: &[f64]) -> std::io::Result<()> {
        for (c, v) in self.cols.iter_mut().zip(values) {
            c.push(*v);
        }
        Ok(())
    }
}

/// _drillsim.run(case, duration, dt, integrator, windows, rtol, atol, geometric_stiffness,
/// progress) -> (columns, arrays, summary_json)
#[pyfunction]
#[pyo3(signature = (case, duration=None, dt=None, integrator=None, windows=None, rtol=None,
                    atol=None, geometric_stiffness=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn run<'py>(
    py: Python<'py>,
    case: &PyCase,
    duration: Option<f64>,
    dt: Option<&Bound<'py, PyAny>>,
    integrator: Option<&str>,
    windows: Option<Vec<(f64, f64)>>,
    rtol: Option<f64>,
    atol: Option<f64>,
    geometric_stiffness: Option<&str>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(Vec<String>, Vec<Bound<'py, PyAny>>, String)> {
    let source = &case.source;
    let c = case_with_geometric(case, geometric_stiffness)?;
    let dt = parse_dt(dt)?;
    let integrator = parse_integrator(integrator)?;
    check_top(&c, source)?;
    let model = build_model(py, &c, source)?;
    let windows = windows_arg(windows);
    let mut req = request(py, &model, &c, source, duration, integrator, dt, &windows)?;
    for (name, given) in [("rtol", rtol), ("atol", atol)] {
        if let Some(v) = given
            && req.integrator != IntegratorKind::Dopri45
        {
            return Err(value_error(format!(
                "{name} = {}: only the adaptive integrator dopri45 takes a tolerance; the {} \
                 integrator has a fixed step",
                fmt_num(v),
                req.integrator.name()
            )));
        }
    }
    if let Some(r) = rtol {
        drillsim::case::validate::rtol_rule(r)
            .map_err(|rule| value_error(format!("rtol = {}: {rule}", fmt_num(r))))?;
        req.rtol = r;
    }
    if let Some(a) = positive("atol", atol, "absolute tolerance")? {
        req.atol = a;
    }
    drillsim::simulation::check_request(&model, &req)
        .map_err(|e| run_refusal(py, e, dt.is_some() || integrator.is_some(), source))?;
    let columns = drillsim::output::channels::series_columns(&model);
    let rows = usize::try_from(req.n_steps() / req.output_every() + 1).unwrap_or(usize::MAX);
    // Memory of the arrays, refused before any work when it cannot fit.
    let bytes = rows as f64 * columns.len() as f64 * 8.0;
    let (available, _) = drillsim::linalg::memory::available();
    if bytes > available as f64 {
        return Err(value_error(format!(
            "the time series would take {} ({rows} rows × {} columns) and this machine has {} \
             available: shorten duration or raise simulation.output_interval_s",
            drillsim::linalg::memory::human_bytes(bytes),
            columns.len(),
            drillsim::linalg::memory::human_bytes(available as f64)
        )));
    }
    let sink = Columns {
        cols: (0..columns.len())
            .map(|_| Vec::with_capacity(rows))
            .collect(),
    };
    let stop = AtomicBool::new(false);
    let prog = Progress::default();
    let total = req.duration;
    let outcome = interruptible(py, &stop, &prog, progress, || {
        drillsim::simulation::simulate_streaming(
            &model,
            &req,
            &mut drillsim::solvers::NoNoise,
            sink,
            |t| prog.set(t, total),
            &stop,
        )
    })?;
    let (result, sink) = match outcome {
        Ok(r) => r,
        Err(RunError::Interrupted { .. }) => return Err(interrupted_error("run")),
        Err(e) => return Err(failure(e)),
    };
    prog.set(total, total);
    // The same summary as `drillsim run`'s (the files are SI, each column's unit named).
    let summary = drillsim::simulation::run_summary(
        &source.name,
        &c.title,
        &model,
        &req,
        &result,
        drillsim::case::units::DisplayUnits::Si
            .summary()
            .with_columns("timeseries.csv", &columns),
        None,
    );
    let arrays = sink
        .cols
        .into_iter()
        .map(|v| v.into_pyarray(py).into_any())
        .collect();
    Ok((columns, arrays, to_json(&summary)?))
}

// ---------------------------------------------------------------------------------------------
// static, modes, buckling, campbell

/// _drillsim.static_state(case, geometric_stiffness) -> json (`drillsim static --json`)
#[pyfunction]
#[pyo3(signature = (case, geometric_stiffness=None))]
fn static_state(
    py: Python<'_>,
    case: &PyCase,
    geometric_stiffness: Option<&str>,
) -> PyResult<String> {
    let c = case_with_geometric(case, geometric_stiffness)?;
    let gs = c.model.geometric_stiffness;
    let model = build_model(py, &c, &case.source)?;
    let st = py
        .detach(|| drillsim::solvers::solve_static(&model, model.schedule.initial()))
        .map_err(|e| located(py, &case.source, model.blame_static(&e)))?;
    #[derive(serde::Serialize)]
    struct Out<'a> {
        case: &'a str,
        geometric_stiffness: GeometricStiffness,
        #[serde(flatten)]
        state: &'a drillsim::solvers::StaticState,
    }
    to_json(&Out {
        case: &case.source.name,
        geometric_stiffness: gs,
        state: &st,
    })
}

fn parse_bit(bit: &str) -> PyResult<(drillsim::solvers::modal::BitSupport, &'static str)> {
    use drillsim::solvers::modal::BitSupport;
    match bit {
        "on-bottom" | "on_bottom" => Ok((BitSupport::OnBottom, "on-bottom")),
        "off-bottom" | "off_bottom" => Ok((BitSupport::OffBottom, "off-bottom")),
        _ => Err(value_error(format!(
            "bit = {bit:?}: use \"on-bottom\" (the rock spring k_c on the bit's axial DOF) or \
             \"off-bottom\""
        ))),
    }
}

fn count_arg(name: &str, count: Option<i64>) -> PyResult<Option<usize>> {
    match count {
        Some(n) if n < 1 => Err(value_error(format!("{name} = {n}: must be at least 1"))),
        Some(n) => Ok(Some(n as usize)),
        None => Ok(None),
    }
}

/// _drillsim.modes(case, count, top, bit, geometric_stiffness) -> json (`drillsim modes --json`)
#[pyfunction]
#[pyo3(signature = (case, count=10, top=None, bit="on-bottom", geometric_stiffness=None))]
fn modes(
    py: Python<'_>,
    case: &PyCase,
    count: i64,
    top: Option<&str>,
    bit: &str,
    geometric_stiffness: Option<&str>,
) -> PyResult<String> {
    use drillsim::case::TopBoundary;
    use drillsim::solvers::modal::{Mode, ShapePoint, modes_prestressed};
    let count = count_arg("count", Some(count))?.unwrap_or(10);
    let mut c = case.case.clone();
    match top {
        Some("fixed") => c.top = TopBoundary::fixed(),
        Some("free") => c.top = TopBoundary::default(),
        None => {}
        Some(t) => {
            return Err(value_error(format!(
                "top = {t:?}: use \"free\" or \"fixed\" (or None for the case's [top] table)"
            )));
        }
    }
    let t = &c.top;
    let top_desc = match (t.fix_axial, t.fix_torsion, t.fix_lateral) {
        (true, true, true) => "fixed".to_owned(),
        (false, false, false) => "free".to_owned(),
        (a, t, l) => {
            let names: Vec<&str> = [(a, "axial"), (t, "torsion"), (l, "lateral")]
                .iter()
                .filter(|(f, _)| *f)
                .map(|(_, n)| *n)
                .collect();
            format!("{} fixed", names.join(", "))
        }
    };
    let (bit, bit_desc) = parse_bit(bit)?;
    let gs = parse_geometric(geometric_stiffness)?.unwrap_or(c.model.geometric_stiffness);
    let model = build_model(py, &c, &case.source)?;
    let result = py
        .detach(|| {
            let k_g = (gs != GeometricStiffness::Off).then(|| {
                drillsim::geometric::static_geometric_stiffness(&model, model.schedule.initial())
            });
            modes_prestressed(&model, k_g.as_ref(), bit, Some(count))
        })
        .map_err(|e| located(py, &case.source, model.blame_modal(&e)))?;
    #[derive(serde::Serialize)]
    struct ModeOut<'a> {
        #[serde(flatten)]
        mode: &'a Mode,
        shape: &'a [ShapePoint],
    }
    #[derive(serde::Serialize)]
    struct Out<'a> {
        case: &'a str,
        top: &'a str,
        bit: &'a str,
        dofs: usize,
        geometric_stiffness: GeometricStiffness,
        omega_max: f64,
        modes: Vec<ModeOut<'a>>,
    }
    to_json(&Out {
        case: &case.source.name,
        top: &top_desc,
        bit: bit_desc,
        dofs: model.n_dofs(),
        geometric_stiffness: gs,
        omega_max: result.omega_max,
        modes: result
            .modes
            .iter()
            .zip(&result.shapes)
            .map(|(mode, shape)| ModeOut { mode, shape })
            .collect(),
    })
}

/// _drillsim.buckling(case, count) -> json (`drillsim buckling --json`)
#[pyfunction]
#[pyo3(signature = (case, count=3))]
fn buckling(py: Python<'_>, case: &PyCase, count: i64) -> PyResult<String> {
    let count = count_arg("count", Some(count))?;
    let model =
        Model::new(&case.case).map_err(|e| value_error(format!("{}: {e}", case.source.name)))?;
    let b = py
        .detach(|| drillsim::buckling::buckling(&model, count))
        .map_err(|e| value_error(format!("{}: {e}", case.source.name)))?;
    #[derive(serde::Serialize)]
    struct Out<'a> {
        case: &'a str,
        title: &'a str,
        clearance_m: f64,
        stabilizer_depths_m: Vec<f64>,
        #[serde(flatten)]
        analysis: &'a drillsim::buckling::BucklingAnalysis,
    }
    to_json(&Out {
        case: &case.source.name,
        title: &case.case.title,
        clearance_m: model.wall.clearance,
        stabilizer_depths_m: model
            .stabilizers
            .iter()
            .map(|s| model.mesh.nodes[s.node].depth)
            .collect(),
        analysis: &b,
    })
}

/// _drillsim.campbell(case, speeds, orders, count, geometric_stiffness, time, bit) -> json
/// (`drillsim campbell --json`)
#[pyfunction]
#[pyo3(signature = (case, speeds, orders=None, count=None, geometric_stiffness=None, time=0.0,
                    bit="on-bottom"))]
#[allow(clippy::too_many_arguments)]
fn campbell(
    py: Python<'_>,
    case: &PyCase,
    speeds: (f64, f64, i64),
    orders: Option<Vec<f64>>,
    count: Option<i64>,
    geometric_stiffness: Option<&str>,
    time: f64,
    bit: &str,
) -> PyResult<String> {
    use drillsim::campbell::{CampbellReport, speed_grid};
    let (a, b, n) = speeds;
    if !(a >= 0.0 && b > a && b.is_finite() && (2..=100_000).contains(&n)) {
        return Err(value_error(format!(
            "speeds = ({}, {}, {n}): must be (a, b, n) with 0 ≤ a < b finite speeds [rad/s] and \
             2 ≤ n ≤ 100000 speeds",
            fmt_num(a),
            fmt_num(b)
        )));
    }
    if let Some(o) = &orders {
        for &v in o {
            if !(v > 0.0) || !v.is_finite() {
                return Err(value_error(format!(
                    "orders: order {} must be a finite number > 0 (a multiple of the rotary speed)",
                    fmt_num(v)
                )));
            }
        }
    }
    let count = count_arg("count", count)?;
    if !(time >= 0.0) || !time.is_finite() {
        return Err(value_error(format!(
            "time = {}: must be a finite time ≥ 0 [s] (the set point in force then gives the prestress)",
            fmt_num(time)
        )));
    }
    let (bit, bit_desc) = parse_bit(bit)?;
    let model = build_model(py, &case.case, &case.source)?;
    let gs = parse_geometric(geometric_stiffness)?.unwrap_or(case.case.model.geometric_stiffness);
    let op = model.schedule.at(time);
    let orders = drillsim::campbell::orders(&model, orders.as_deref());
    let diagram = py
        .detach(|| {
            drillsim::campbell::campbell(
                &model,
                gs,
                &op,
                bit,
                speed_grid(a, b, n as usize),
                orders,
                count,
            )
        })
        .map_err(|e| located(py, &case.source, model.blame_modal(&e)))?;
    to_json(&CampbellReport {
        case: case.source.name.clone(),
        title: case.case.title.clone(),
        geometric_stiffness: gs,
        time_s: time,
        hook_load_ratio: op.hook_load_ratio,
        wob_static_n: op.static_wob,
        bit: bit_desc.to_string(),
        dofs: model.n_dofs(),
        campbell: diagram,
    })
}

// ---------------------------------------------------------------------------------------------
// mc

/// Paths in memory, and an abort flag the engine honours within a step (Ctrl-C).
struct AbortHooks {
    abort: Arc<AtomicBool>,
}

impl EnsembleHooks for AbortHooks {
    fn abort_flag(&self) -> Option<Arc<AtomicBool>> {
        Some(Arc::clone(&self.abort))
    }
}

/// Worker for [`interruptible`]: it needs `&AtomicBool`; the engine takes an `Arc`.
fn mc_refusal(py: Python<'_>, e: McError, from_args: bool, source: &CaseSource) -> PyErr {
    match e {
        McError::Run(r) => run_refusal(py, r, from_args, source),
        McError::WindowWithoutOutput { t0, t1, interval } => value_error(format!(
            "windows ({}, {}): holds no output time (outputs every {} s); widen it",
            fmt_num(t0),
            fmt_num(t1),
            fmt_num(interval)
        )),
        e @ (McError::Memory { .. } | McError::Ensemble(_)) => value_error(e),
    }
}

/// _drillsim.mc(case, samples, s0, seed, threads, windows, duration, dt, integrator,
/// keep_paths, geometric_stiffness, progress) -> (times, channels, stats, paths, summary_json)
#[pyfunction]
#[pyo3(signature = (case=None, samples=None, s0=None, seed=None, threads=None, windows=None,
                    duration=None, dt=None, integrator=None, keep_paths=0,
                    geometric_stiffness=None, progress=None, control_variate=false))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn mc<'py>(
    py: Python<'py>,
    case: Option<&PyCase>,
    samples: Option<i64>,
    s0: Option<f64>,
    seed: Option<u64>,
    threads: Option<i64>,
    windows: Option<Vec<(f64, f64)>>,
    duration: Option<f64>,
    dt: Option<&Bound<'py, PyAny>>,
    integrator: Option<&str>,
    keep_paths: i64,
    geometric_stiffness: Option<&str>,
    progress: Option<Py<PyAny>>,
    control_variate: bool,
) -> PyResult<(
    Bound<'py, PyAny>,
    Vec<&'static str>,
    Vec<Bound<'py, PyAny>>,
    Vec<Bound<'py, PyAny>>,
    String,
)> {
    let default;
    let case = match case {
        Some(c) => c,
        None => {
            default = PyCase::builtin(py, Some("qiu-yang-2013/mc-s0-200"))?;
            &default
        }
    };
    let source = &case.source;
    let c = case_with_geometric(case, geometric_stiffness)?;
    let dt = parse_dt(dt)?;
    let integrator_arg = parse_integrator(integrator)?;
    check_top(&c, source)?;
    let integrator = integrator_arg.unwrap_or(c.simulation.integrator);
    if integrator == IntegratorKind::Dopri45 {
        return Err(value_error(format!(
            "{}: integrator \"dopri45\" is a deterministic reference and cannot take the random bit \
             torque; use \"paper\" (the paper's scheme) or \"central\" for Monte Carlo",
            source.name
        )));
    }
    if control_variate && integrator != IntegratorKind::Paper {
        return Err(value_error(format!(
            "control_variate: the linearised samples are the tangent map of the paper scheme \
             (docs/model.md §19); integrator \"{}\" is in force: use integrator=\"paper\"",
            integrator.name()
        )));
    }
    let samples = match (samples, c.monte_carlo.samples) {
        (Some(n), _)
            if !(2..=drillsim::case::validate::MAX_SAMPLES as i128).contains(&(n as i128)) =>
        {
            return Err(value_error(format!(
                "samples = {n}: must be a whole number from 2 (a standard deviation needs two \
                 samples) to {}",
                drillsim::case::validate::MAX_SAMPLES
            )));
        }
        (Some(n), _) => n as u64,
        (None, Some(n)) => n,
        (None, None) => 100,
    };
    let s0 = match s0 {
        Some(s) if !(s.is_finite() && s >= 0.0) => {
            return Err(value_error(format!(
                "s0 = {}: the noise intensity must be a finite number ≥ 0 [(N·m)²·s]",
                fmt_num(s)
            )));
        }
        Some(s) => s,
        None if c.noise.intensity == 0.0 => {
            return Err(value_error(format!(
                "{}: noise.intensity = 0: without a random bit torque every sample is the same \
                 deterministic run (standard deviations 0); give s0 > 0, or s0=0 to run identical \
                 samples anyway",
                source.name
            )));
        }
        None => c.noise.intensity,
    };
    let threads = threads_arg(threads)?;
    if keep_paths < 0 || keep_paths as u64 > samples {
        return Err(value_error(format!(
            "keep_paths = {keep_paths}: must be from 0 to the sample count {samples}"
        )));
    }
    let model = build_model(py, &c, source)?;
    let run = request(
        py,
        &model,
        &c,
        source,
        duration,
        Some(integrator),
        dt,
        &windows_arg(windows),
    )?;
    let req = McRequest {
        run,
        samples,
        s0,
        seed: seed.or(c.monte_carlo.seed).unwrap_or(0),
        threads,
        keep_paths: keep_paths as u64,
    };
    let from_args = dt.is_some() || integrator_arg.is_some();
    check_mc_request(&model, &req).map_err(|e| mc_refusal(py, e, from_args, source))?;
    if control_variate {
        drillsim::covariance::check_covariance_request(&model, &req.run)
            .map_err(|e| value_error(format!("control_variate: {e}")))?;
    }
    drillsim::monte_carlo::check_mc_memory(&req, true, 0)
        .map_err(|e| mc_refusal(py, e, from_args, source))?;
    let abort = Arc::new(AtomicBool::new(false));
    let prog = Progress::default();
    let plan = EnsemblePlan {
        range: 0..req.samples,
        keep_blocks: false,
        resume: &[],
    };
    let outcome = interruptible(py, &abort, &prog, progress, || {
        let mut hooks = AbortHooks {
            abort: Arc::clone(&abort),
        };
        let mut report = |done: u64, total: u64| prog.set(done as f64, total as f64);
        run_monte_carlo_with(&model, &req, &plan, &mut hooks, &mut report)
    })?;
    let result = outcome.map_err(|e| mc_refusal(py, e, from_args, source))?;
    let ens = &result.ensemble;
    if let EnsembleStatus::Interrupted { .. } = ens.status {
        return Err(interrupted_error("mc"));
    }
    let (status, divergence) = match &ens.status {
        EnsembleStatus::Ok | EnsembleStatus::Interrupted { .. } => ("ok", None),
        EnsembleStatus::Diverged { sample, divergence } => (
            "diverged",
            Some(drillsim::monte_carlo::files::McDivergence {
                sample: *sample,
                time_s: divergence.time,
                step: divergence.step,
                quantity: divergence.what.clone(),
            }),
        ),
    };
    let mut summary = drillsim::monte_carlo::files::McSummary {
        case: source.name.clone(),
        title: c.title.clone(),
        dofs: model.n_dofs(),
        integrator: req.run.integrator.name().to_string(),
        dt: req.run.dt,
        duration_s: req.run.duration,
        output_interval_s: req.run.output_every() as f64 * req.run.dt,
        steps_per_sample: req.run.n_steps(),
        samples: req.samples,
        samples_completed: ens.stats.count(),
        s0: req.s0,
        seed: req.seed,
        generator: "ChaCha8 (rand_chacha), key from seed, stream = sample index; \
                    rand_distr StandardNormal"
            .to_string(),
        threads: req.threads,
        wall_time_s: ens.wall_time_s,
        status: status.to_string(),
        divergence,
        static_state: StaticSummary::from(&result.static_state),
        stability: LimitsSummary::from(&result.limits),
        windows: result.windows.clone(),
        set_point_changes: drillsim::output::files::set_point_changes(
            &model.schedule,
            req.run.duration,
        ),
        control_variate: None,
    };
    if control_variate && matches!(ens.status, EnsembleStatus::Ok) {
        // The linear covariance and the paired linear samples (docs/model.md §19), off the GIL.
        let cv = interruptible(py, &abort, &prog, None, || {
            drillsim::covariance::control::run_control_variate(&model, &req)
        })?
        .map_err(|e| failure(format!("control_variate: {e}")))?;
        summary.control_variate = serde_json::to_value(&cv.summary).ok();
    }
    // Statistics in the column order of stats.csv: per channel mean, std, se_mean, se_std.
    let stats = &ens.stats;
    let rows = ens.times.len();
    let mut cols: Vec<Vec<f64>> = vec![Vec::with_capacity(rows); 4 * MC_CHANNELS.len()];
    for r in 0..rows {
        for ch in 0..stats.channels() {
            let s = stats.cell(r, ch);
            for (k, v) in [s.mean, s.std, s.se_mean, s.se_std].into_iter().enumerate() {
                cols[4 * ch + k].push(v);
            }
        }
    }
    let width = MC_CHANNELS.len();
    let paths = ens
        .paths
        .iter()
        .map(|p| {
            let a = p.clone().into_pyarray(py);
            a.reshape([rows, width]).map(|a| a.into_any())
        })
        .collect::<PyResult<Vec<_>>>()?;
    Ok((
        ens.times.clone().into_pyarray(py).into_any(),
        MC_CHANNELS.to_vec(),
        cols.into_iter()
            .map(|v| v.into_pyarray(py).into_any())
            .collect(),
        paths,
        to_json(&summary)?,
    ))
}

// ---------------------------------------------------------------------------------------------
// map

/// _drillsim.stability_map(case, speeds, hook_load_ratios, duration, window, integrator, dt,
/// threads, geometric_stiffness, progress) -> summary_json (`drillsim map`'s summary.json)
#[pyfunction]
#[pyo3(signature = (case, speeds=None, hook_load_ratios=None, duration=None, window=None,
                    integrator=None, dt=None, threads=None, geometric_stiffness=None,
                    progress=None, kp=None, ki=None, factor=None, inertia=None))]
#[allow(clippy::too_many_arguments)]
fn stability_map(
    py: Python<'_>,
    case: &PyCase,
    speeds: Option<Vec<f64>>,
    hook_load_ratios: Option<Vec<f64>>,
    duration: Option<f64>,
    window: Option<(f64, f64)>,
    integrator: Option<&str>,
    dt: Option<f64>,
    threads: Option<i64>,
    geometric_stiffness: Option<&str>,
    progress: Option<Py<PyAny>>,
    kp: Option<Vec<f64>>,
    ki: Option<Vec<f64>>,
    factor: Option<Vec<f64>>,
    inertia: Option<f64>,
) -> PyResult<String> {
    use drillsim::stability_map::{MapError, MapRequest, MapSummary, map_warnings};
    const MAX_POINTS: usize = 10_000;
    let c = case_with_geometric(case, geometric_stiffness)?;
    let source = &case.source;
    let gains = gain_grid(py, &c, source, kp, ki, factor, inertia)?;
    let (speeds, hook_load_ratios) = match (&gains, speeds, hook_load_ratios) {
        (None, Some(s), Some(r)) => (s, r),
        (None, _, _) => {
            return Err(value_error(
                "speeds and hook_load_ratios: a set-point map needs both lists (or give kp and \
                 ki, or factor, for a map over the speed controller's gains)",
            ));
        }
        (Some(_), None, None) => (
            vec![c.operation.desired_speed_rad_s],
            vec![c.operation.hook_load_ratio],
        ),
        (Some(_), _, _) => {
            return Err(value_error(
                "speeds, hook_load_ratios: a gain map (kp and ki, or factor) runs at the case's \
                 first set point; give no speeds or hook-load ratios with it",
            ));
        }
    };
    for (name, v) in [("speeds", &speeds), ("hook_load_ratios", &hook_load_ratios)] {
        if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
            return Err(value_error(format!(
                "{name}: must be a non-empty list of finite numbers"
            )));
        }
    }
    let points = match &gains {
        Some(g) => g.kp_nm_s_rad.len().saturating_mul(g.ki_nm_rad.len()),
        None => speeds.len().saturating_mul(hook_load_ratios.len()),
    };
    if points > MAX_POINTS {
        return Err(value_error(format!(
            "{} = {points} points: a map holds at most {MAX_POINTS} points (each is a full run)",
            if gains.is_some() {
                "kp × ki"
            } else {
                "speeds × hook_load_ratios"
            }
        )));
    }
    let duration = positive("duration", duration, "seconds")?.unwrap_or(c.simulation.duration_s);
    let dt = positive("dt", dt, "seconds")?;
    let window = window.map_or(default_window(duration, 0.0), |(t0, t1)| Window { t0, t1 });
    if !(window.t0 >= 0.0 && window.t1 > window.t0 && window.t1 <= duration) {
        return Err(value_error(format!(
            "window ({}, {}): must satisfy 0 ≤ t0 < t1 ≤ duration = {} s",
            fmt_num(window.t0),
            fmt_num(window.t1),
            fmt_num(duration)
        )));
    }
    if let Some(dt) = dt {
        drillsim::case::validate::steps_rule(duration, dt).map_err(|rule| {
            value_error(format!(
                "dt = {} s with a duration of {} s: the time step {rule}",
                fmt_num(dt),
                fmt_num(duration)
            ))
        })?;
        let n_steps = (duration / dt).round() as u64;
        if drillsim::case::validate::steps_in_window(window.t0, window.t1, dt, n_steps) == 0 {
            return Err(value_error(format!(
                "window ({}, {}): holds no time step (steps every {} s); widen it",
                fmt_num(window.t0),
                fmt_num(window.t1),
                fmt_num(dt)
            )));
        }
    }
    let threads = threads_arg(threads)?;
    let req = MapRequest {
        speeds,
        hook_load_ratios,
        duration,
        window,
        integrator: parse_integrator(integrator)?.unwrap_or(c.simulation.integrator),
        dt,
        threads,
        gains,
    };
    let stop = AtomicBool::new(false);
    let prog = Progress::default();
    let start = std::time::Instant::now();
    let outcome = interruptible(py, &stop, &prog, progress, || {
        let report = |done: usize, total: usize| prog.set(done as f64, total as f64);
        drillsim::stability_map::run_map_with_stop(&c, &req, &report, &stop)
    })?;
    let points = outcome.map_err(|e| match e {
        MapError::Run {
            source: RunError::Interrupted { .. },
            ..
        } => interrupted_error("map"),
        MapError::Run {
            source: RunError::Numerical(_),
            ..
        } => failure(e),
        other => value_error(other),
    })?;
    let diverged = points.iter().any(|p| p.status != "ok");
    to_json(&MapSummary {
        case: source.name.clone(),
        title: c.title.clone(),
        integrator: req.integrator.name().to_string(),
        dt: req.dt,
        duration_s: duration,
        window,
        speeds_rad_s: req.speeds.clone(),
        hook_load_ratios: req.hook_load_ratios.clone(),
        threads,
        wall_time_s: start.elapsed().as_secs_f64(),
        status: if diverged { "diverged" } else { "ok" }.to_string(),
        warnings: map_warnings(&points),
        gains: req.gains.clone(),
        points,
    })
}

/// The gain axes of a map over the PI speed controller (docs/model.md §18): `kp` × `ki`, or the
/// soft-torque factors `factor` (k_p = F ζ, k_i = ω_s² J_td); the checks of `drillsim map --kp
/// --ki / --factor --inertia`.
#[allow(clippy::too_many_arguments)]
fn gain_grid(
    py: Python<'_>,
    case: &Case,
    source: &CaseSource,
    kp: Option<Vec<f64>>,
    ki: Option<Vec<f64>>,
    factor: Option<Vec<f64>>,
    inertia: Option<f64>,
) -> PyResult<Option<drillsim::stability_map::GainGrid>> {
    use drillsim::stability_map::GainGrid;
    if kp.is_none() && ki.is_none() && factor.is_none() {
        if let Some(j) = inertia {
            return Err(value_error(format!(
                "inertia = {}: only a gain map (kp and ki, or factor) takes a top-drive inertia",
                fmt_num(j)
            )));
        }
        return Ok(None);
    }
    if factor.is_some() && (kp.is_some() || ki.is_some()) {
        return Err(value_error(
            "factor: give either kp and ki, or factor (k_p = F ζ, k_i = ω_s² J_td), not both",
        ));
    }
    let inertia = inertia_arg(
        case,
        source,
        inertia,
        "a gain map drives an inertia J_td > 0",
    )?;
    let list = |name: &str, v: &[f64], what: &str| -> PyResult<()> {
        if v.is_empty() || v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
            return Err(value_error(format!(
                "{name}: must be a non-empty list of finite {what} ≥ 0"
            )));
        }
        Ok(())
    };
    match (kp, ki, factor) {
        (Some(kp), Some(ki), None) => {
            list("kp", &kp, "gains [N·m·s/rad]")?;
            list("ki", &ki, "gains [N·m/rad]")?;
            Ok(Some(GainGrid {
                kp_nm_s_rad: kp,
                ki_nm_rad: ki,
                inertia_kg_m2: inertia,
                factors: Vec::new(),
            }))
        }
        (None, None, Some(f)) => {
            list("factor", &f, "factors")?;
            let model = build_model(py, case, source)?;
            let t = drillsim::control::tuning::tune(&model, 1.0, inertia)
                .map_err(|e| located(py, source, model.blame_modal(&e)))?;
            Ok(Some(GainGrid {
                kp_nm_s_rad: f.iter().map(|x| x * t.impedance).collect(),
                ki_nm_rad: vec![t.ki],
                inertia_kg_m2: inertia,
                factors: f,
            }))
        }
        (kp, _, _) => Err(value_error(format!(
            "{}: kp and ki go together (k_p outer, k_i inner)",
            if kp.is_some() { "ki" } else { "kp" }
        ))),
    }
}

/// The top-drive inertia J_td [kg·m²]: the argument, else the case's, else refused.
fn inertia_arg(case: &Case, source: &CaseSource, inertia: Option<f64>, why: &str) -> PyResult<f64> {
    match inertia {
        Some(j) if j.is_finite() && j > 0.0 => Ok(j),
        Some(j) => Err(value_error(format!(
            "inertia = {}: must be a finite number > 0 (kg·m²)",
            fmt_num(j)
        ))),
        None if case.top_drive.inertia_kg_m2 > 0.0 => Ok(case.top_drive.inertia_kg_m2),
        None => Err(value_error(format!(
            "inertia: {} has no top-drive inertia ([top_drive] inertia_kg_m2 = {} kg·m²); {why}: \
             give inertia=J_td in kg·m² (e.g. inertia=500.0)",
            source.name,
            fmt_num(case.top_drive.inertia_kg_m2)
        ))),
    }
}

// ---------------------------------------------------------------------------------------------
// tune

/// _drillsim.tune(case, factor, inertia) -> (json, tuned case) (`drillsim tune --json`, and the
/// case `drillsim tune --out` writes)
#[pyfunction]
#[pyo3(signature = (case, factor=1.0, inertia=None))]
fn tune(
    py: Python<'_>,
    case: &PyCase,
    factor: f64,
    inertia: Option<f64>,
) -> PyResult<(String, PyCase)> {
    if !(factor.is_finite() && factor > 0.0) {
        return Err(value_error(format!(
            "factor = {}: must be a finite number > 0 (k_p = F ζ; 1 matches the string's impedance)",
            fmt_num(factor)
        )));
    }
    let source = &case.source;
    let inertia = inertia_arg(
        &case.case,
        source,
        inertia,
        "the speed controller drives an inertia J_td > 0 and k_i = ω_s² J_td needs it",
    )?;
    build_model(py, &case.case, source)?;
    let c = &case.case;
    let (report, _) = py
        .detach(|| drillsim::control::tuning::tune_case(c, &source.name, factor, inertia))
        .map_err(|e| failure(format!("{}: {e}", source.name)))?;
    let text = drillsim::control::tuning::tuned_text(&source.text, &report.tuning)
        .map_err(|e| failure(format!("{}: {e}", source.name)))?;
    let tuned = PyCase::parse(py, &source.name, &text)?;
    Ok((to_json(&report)?, tuned))
}

// ---------------------------------------------------------------------------------------------
// covariance

/// _drillsim.covariance(case, s0, windows, stationary, duration, dt, progress) -> (times,
/// channels, stats columns, summary_json) (`drillsim covariance`'s stats.csv and summary.json)
#[pyfunction]
#[pyo3(signature = (case=None, s0=None, windows=None, stationary=false, duration=None, dt=None,
                    progress=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn covariance<'py>(
    py: Python<'py>,
    case: Option<&PyCase>,
    s0: Option<f64>,
    windows: Option<Vec<(f64, f64)>>,
    stationary: bool,
    duration: Option<f64>,
    dt: Option<&Bound<'py, PyAny>>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(
    Bound<'py, PyAny>,
    Vec<&'static str>,
    Vec<Bound<'py, PyAny>>,
    String,
)> {
    use drillsim::covariance::{
        CovarianceError, CovarianceRequest, CovarianceSummary, check_covariance_request,
        run_covariance_until,
    };
    let default;
    let case = match case {
        Some(c) => c,
        None => {
            default = PyCase::builtin(py, Some("qiu-yang-2013/mc-s0-200"))?;
            &default
        }
    };
    let source = &case.source;
    let c = &case.case;
    let dt = parse_dt(dt)?;
    check_top(c, source)?;
    if c.simulation.integrator != IntegratorKind::Paper {
        return Err(value_error(format!(
            "{}: simulation.integrator = \"{}\": the linear covariance is the tangent map of the \
             paper scheme (docs/model.md §19); set integrator = \"paper\"",
            source.name,
            c.simulation.integrator.name()
        )));
    }
    let model = build_model(py, c, source)?;
    let run = request(
        py,
        &model,
        c,
        source,
        duration,
        Some(IntegratorKind::Paper),
        dt,
        &windows_arg(windows),
    )?;
    let s0 = match s0 {
        Some(s) if !(s.is_finite() && s >= 0.0) => {
            return Err(value_error(format!(
                "s0 = {}: the noise intensity must be a finite number ≥ 0 [(N·m)²·s]",
                fmt_num(s)
            )));
        }
        Some(s) => s,
        None => c.noise.intensity,
    };
    check_covariance_request(&model, &run)
        .map_err(|e| value_error(format!("{}: {e}", source.name)))?;
    let check = McRequest {
        run: run.clone(),
        samples: 2,
        s0,
        seed: 0,
        threads: 1,
        keep_paths: 0,
    };
    check_mc_request(&model, &check).map_err(|e| mc_refusal(py, e, dt.is_some(), source))?;
    let threads = threads_arg(None)?;
    let req = CovarianceRequest {
        run,
        s0,
        stationary,
        modes: drillsim::covariance::Modes::All,
    };
    let stop = AtomicBool::new(false);
    let prog = Progress::default();
    prog.set(0.0, 1.0);
    let outcome = interruptible(py, &stop, &prog, progress, || {
        let r = run_covariance_until(&model, &req, &stop);
        prog.set(1.0, 1.0);
        r
    })?;
    let res = outcome.map_err(|e| match e {
        CovarianceError::Integrator(msg) => value_error(msg),
        CovarianceError::Run(RunError::Interrupted { .. }) => interrupted_error("covariance"),
        e => failure(e),
    })?;
    let summary = CovarianceSummary::of_run(&source.name, &c.title, &model, &req, &res, threads);
    // The stats.csv columns: per channel mean, std, se_mean (0), se_std (0).
    let rows = res.times.len();
    let mut cols: Vec<Vec<f64>> = vec![Vec::with_capacity(rows); 4 * MC_CHANNELS.len()];
    for r in 0..rows {
        for ch in 0..MC_CHANNELS.len() {
            let (m, s) = (res.mean[r * 7 + ch], res.std[r * 7 + ch]);
            for (k, v) in [m, s, 0.0, 0.0].into_iter().enumerate() {
                cols[4 * ch + k].push(v);
            }
        }
    }
    Ok((
        res.times.clone().into_pyarray(py).into_any(),
        MC_CHANNELS.to_vec(),
        cols.into_iter()
            .map(|v| v.into_pyarray(py).into_any())
            .collect(),
        to_json(&summary)?,
    ))
}

// ---------------------------------------------------------------------------------------------
// uq

fn sha256_hex(text: &str) -> String {
    use sha2::{Digest, Sha256};
    Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// _drillsim.uq(case, samples, seed, threads, window, sobol, duration, dt, integrator, progress)
/// -> (samples_csv, summary_json) (`drillsim uq`'s samples.csv and summary.json)
#[pyfunction]
#[pyo3(signature = (case=None, samples=100, seed=None, threads=None, window=None, sobol=false,
                    duration=None, dt=None, integrator=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn uq<'py>(
    py: Python<'py>,
    case: Option<&PyCase>,
    samples: i64,
    seed: Option<u64>,
    threads: Option<i64>,
    window: Option<(f64, f64)>,
    sobol: bool,
    duration: Option<f64>,
    dt: Option<&Bound<'py, PyAny>>,
    integrator: Option<&str>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(String, String)> {
    use drillsim::case::uncertain::UncertainDoc;
    use drillsim::uncertainty::files::{UqContext, samples_csv, summarize};
    use drillsim::uncertainty::{UqPlan, distributions, prepare_runs, run_uq};
    let default;
    let case = match case {
        Some(c) => c,
        None => {
            default = PyCase::builtin(py, Some("qiu-yang-2013/uq-stick-slip-15"))?;
            &default
        }
    };
    let source = &case.source;
    let c = &case.case;
    if c.uncertain.is_empty() {
        return Err(value_error(format!(
            "case `{}` has no [[uncertain]] entries: give at least one uncertain value (see \
             docs/case-format.md, `[[uncertain]]`)",
            source.name
        )));
    }
    if !(2..=10_000_000).contains(&samples) {
        return Err(value_error(format!(
            "samples = {samples}: must be a whole number from 2 to 10000000"
        )));
    }
    let dt = parse_dt(dt)?;
    let integrator = parse_integrator(integrator)?;
    let threads = threads_arg(threads)?;
    let model = build_model(py, c, source)?;
    let windows = windows_arg(window.map(|w| vec![w]));
    let req = request(py, &model, c, source, duration, integrator, dt, &windows)?;
    let s0 = c.noise.intensity;
    if s0 != 0.0 && req.integrator == IntegratorKind::Dopri45 {
        return Err(value_error(
            "integrator = \"dopri45\": dopri45 is a deterministic reference and the case has a \
             random bit torque (noise.intensity > 0); use \"paper\" or \"central\"",
        ));
    }
    let seed = seed.or(c.monte_carlo.seed).unwrap_or(0);
    let plan = UqPlan {
        samples: samples as u64,
        sobol,
        inputs: c.uncertain.len(),
        seed,
    };
    let samplers = distributions::samplers(&c.uncertain).map_err(value_error)?;
    let doc = UncertainDoc::new(&source.text, &c.uncertain).map_err(value_error)?;
    let paths: Vec<String> = c.uncertain.iter().map(|u| u.path.clone()).collect();
    let prepared = prepare_runs(&doc, &paths, &plan, &samplers, 0..plan.samples)
        .map_err(|bad| value_error(format!("case `{}`: {bad}", source.name)))?;
    let w = req.windows[0];
    let context = UqContext {
        title: c.title.clone(),
        case_sha256: sha256_hex(&source.text),
        plan,
        inputs: c.uncertain.clone(),
        s0,
        integrator: req.integrator.name().to_string(),
        dt_s: req.dt,
        duration_s: req.duration,
        window_s: [w.t0, w.t1],
    };
    let stop = AtomicBool::new(false);
    let prog = Progress::default();
    let outcome = interruptible(py, &stop, &prog, progress, || {
        run_uq(
            &model,
            &prepared,
            &req,
            seed,
            threads,
            &stop,
            &mut |done, total| prog.set(done as f64, total as f64),
        )
    })?;
    let runs = outcome.map_err(failure)?;
    if runs.len() < prepared.len() {
        return Err(interrupted_error("uq"));
    }
    Ok((
        samples_csv(&context, &runs),
        to_json(&summarize(&context, &runs))?,
    ))
}

/// drillsim's version (the Rust crate's).
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

/// The compiled part of the drillsim Python package (see the `drillsim` package for the API).
#[pymodule]
fn _drillsim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("CaseError", m.py().get_type::<CaseError>())?;
    m.add_class::<PyCase>()?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(static_state, m)?)?;
    m.add_function(wrap_pyfunction!(modes, m)?)?;
    m.add_function(wrap_pyfunction!(buckling, m)?)?;
    m.add_function(wrap_pyfunction!(campbell, m)?)?;
    m.add_function(wrap_pyfunction!(mc, m)?)?;
    m.add_function(wrap_pyfunction!(stability_map, m)?)?;
    m.add_function(wrap_pyfunction!(tune, m)?)?;
    m.add_function(wrap_pyfunction!(covariance, m)?)?;
    m.add_function(wrap_pyfunction!(uq, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    Ok(())
}
