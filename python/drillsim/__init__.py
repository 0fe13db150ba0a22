"""drillsim — drill-string vibrations (finite elements, Qiu & Yang 2013) from Python.

The same Rust library as the ``drillsim`` command line, called through pyo3: every number
comes from it. Units are SI throughout (m, s, N, N·m, rad/s, Pa, kg).

Quick start::

    import drillsim
    case = drillsim.Case.builtin()                # the paper's stick-slip case (Fig. 3)
    r = drillsim.run(case)                        # 80 s, the paper's integrator
    r.time, r.bit_speed_rad_s                     # numpy arrays
    r.summary["windows"][0]["stick_slip"]         # True: the paper's verdict
    fast = case.with_(**{"operation.desired_speed_rad_s": 30.0})
    m = drillsim.mc(samples=16, seed=1)           # Monte Carlo under random bit torque

Functions: :func:`run`, :func:`static`, :func:`modes`, :func:`mc`, :func:`map`,
:func:`buckling`, :func:`campbell`, :func:`covariance`, :func:`uq`, :func:`tune`. Long calls release the GIL, stop on Ctrl-C
(``KeyboardInterrupt`` within a fraction of a second, nothing half-written: they write no
files) and take ``progress=True`` for a progress bar (tqdm's, in Jupyter too, when tqdm is
installed; plain text lines otherwise) or a callable ``progress(done, total)``.
"""

from __future__ import annotations

import json
import sys
import time as _time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

from . import _drillsim
from ._drillsim import Case, CaseError

__all__ = [
    "Case",
    "CaseError",
    "RunResult",
    "McResult",
    "UqResult",
    "run",
    "static",
    "modes",
    "mc",
    "stability_map",
    "buckling",
    "campbell",
    "covariance",
    "uq",
    "tune",
    "__version__",
]

__version__ = _drillsim.version()

Window = Tuple[float, float]
Progress = Union[None, bool, Callable[[float, float], Any]]


# ------------------------------------------------------------------------------------------
# Progress bars


class _PlainBar:
    """A text progress line on stderr, at most every 2 s (when tqdm is not installed)."""

    def __init__(self, what: str, unit: str):
        self.what, self.unit = what, unit
        self.last = 0.0
        self.start = _time.monotonic()

    def __call__(self, done: float, total: float) -> None:
        now = _time.monotonic()
        if now - self.last < 2.0 and done < total:
            return
        self.last = now
        pct = 100.0 * done / total if total > 0 else 100.0
        print(
            f"drillsim {self.what}: {done:.6g} of {total:.6g} {self.unit} ({pct:.1f} %), "
            f"{now - self.start:.1f} s elapsed",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        pass


class _TqdmBar:
    """A tqdm bar (the notebook widget in Jupyter, through tqdm.auto), made at the first report."""

    def __init__(self, tqdm, what: str, unit: str):
        self.tqdm, self.desc, self.unit = tqdm, f"drillsim {what}", unit
        self.bar = None
        self.n = 0.0

    def __call__(self, done: float, total: float) -> None:
        if self.bar is None:
            self.bar = self.tqdm(total=total, desc=self.desc, unit=self.unit)
        elif self.bar.total != total:
            self.bar.total = total
        self.bar.update(done - self.n)
        self.n = done

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _bar(progress: Progress, what: str, unit: str):
    """The callback for ``progress`` (True: a bar; a callable: itself; None/False: none)."""
    if progress is None or progress is False:
        return None, None
    if callable(progress):
        return progress, None
    if progress is not True:
        raise ValueError(
            f"progress = {progress!r}: must be True, False, None or a callable(done, total)"
        )
    try:
        from tqdm.auto import tqdm  # type: ignore
    except ImportError:
        bar = _PlainBar(what, unit)
    else:
        bar = _TqdmBar(tqdm, what, unit)
    return bar, bar


def _with_bar(progress: Progress, what: str, unit: str, call: Callable[[Any], Any]):
    cb, bar = _bar(progress, what, unit)
    try:
        return call(cb)
    finally:
        if bar is not None:
            bar.close()


def _windows(windows: Optional[Sequence[Window]], window: Optional[Window] = None):
    if windows is not None and window is not None:
        raise ValueError("give windows=[(t0, t1), ...] or window=(t0, t1), not both")
    if window is not None:
        windows = [window]
    if windows is None:
        return None
    out = []
    for w in windows:
        try:
            t0, t1 = w
            out.append((float(t0), float(t1)))
        except (TypeError, ValueError):
            raise ValueError(
                f"windows: {w!r} is not a (t0, t1) pair of times in seconds"
            ) from None
    return out


def _check_case(case: Any, name: str = "case") -> None:
    if not isinstance(case, Case):
        raise ValueError(
            f"{name}: must be a drillsim.Case (Case.builtin(), Case.from_toml(...)), "
            f"not {type(case).__name__}"
        )


# ------------------------------------------------------------------------------------------
# Results


class RunResult:
    """The outputs of :func:`run`.

    Attributes:
        time: output times [s] (numpy float64 array, one entry per output row).
        columns: the channel names in ``timeseries.csv`` order (``time_s`` first).
        summary: the content of the command line's ``summary.json`` as a dict: static state,
            stability limits, ``windows`` (the window metrics: bit speed [rad/s], SSI,
            ``stick_slip``, period [s], WOB [N], TOB [N·m], …), warnings.
        <channel>: every channel as an attribute, e.g. ``bit_speed_rad_s`` [rad/s], ``wob_n``
            [N], ``tob_nm`` [N·m], ``bit_axial_displacement_m`` [m], ``motor_current_a`` [A],
            ``stress_e1_pa`` … [Pa] (also ``result["wob_n"]``).

    The arrays own their memory (moved from Rust without a copy); they outlive the case and
    the result.
    """

    def __init__(self, columns: List[str], arrays: list, summary_json: str):
        self.columns = list(columns)
        self._arrays = dict(zip(self.columns, arrays))
        self.summary: Dict[str, Any] = json.loads(summary_json)

    @property
    def time(self):
        """Output times [s]."""
        return self._arrays["time_s"]

    @property
    def windows(self) -> List[Dict[str, Any]]:
        """The window metrics (``summary["windows"]``)."""
        return self.summary["windows"]

    @property
    def stick_slip(self) -> bool:
        """Whether any metrics window shows stick-slip (bit speed below 0.1 ω_d)."""
        return any(w["stick_slip"] for w in self.summary["windows"])

    def __getitem__(self, name: str):
        try:
            return self._arrays[name]
        except KeyError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join(self.columns)}") from None

    def __getattr__(self, name: str):
        arrays = self.__dict__.get("_arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"RunResult has no attribute or channel {name!r}")

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self._arrays))

    def to_pandas(self):
        """A pandas DataFrame of every channel, indexed by ``time_s`` (needs pandas)."""
        try:
            import pandas as pd  # type: ignore
        except ImportError:
            raise ImportError("to_pandas() needs pandas: pip install pandas") from None
        df = pd.DataFrame({c: self._arrays[c] for c in self.columns}, copy=False)
        return df.set_index("time_s")

    def __repr__(self) -> str:
        w = self.summary.get("windows") or []
        verdict = ""
        if w:
            verdict = ", stick-slip" if self.stick_slip else ", no stick-slip"
        return (
            f"RunResult({self.summary.get('case')!r}, {len(self.time)} rows × "
            f"{len(self.columns)} columns, status {self.summary.get('status')!r}{verdict})"
        )


class McResult:
    """The outputs of :func:`mc` (and of :func:`covariance`, in the same shape).

    Attributes:
        time: output times [s].
        channels: the seven channels (``bit_speed_rad_s`` [rad/s], ``top_speed_rad_s``,
            ``bit_axial_displacement_m`` [m], ``bit_lateral_v_m``, ``bit_lateral_w_m``,
            ``wob_n`` [N], ``tob_nm`` [N·m]).
        stats: dict of the ``stats.csv`` columns, ``<channel>_mean``, ``_std``, ``_se_mean``,
            ``_se_std`` (ensemble mean, standard deviation and their standard errors at every
            output time), each a numpy array.
        mean, std: dicts channel → array (the same arrays as in ``stats``).
        paths: the kept sample paths (``keep_paths``), each an array of shape
            (len(time), 7) in ``channels`` order.
        summary: the command line's ``summary.json`` as a dict (``windows``: window averages of
            the mean and standard deviation curves, docs/model.md §14; ``control_variate`` with
            ``mc(..., control_variate=True)``; ``method``, ``validity`` … for :func:`covariance`).
    """

    def __init__(self, times, channels, stat_arrays, paths, summary_json):
        self.time = times
        self.channels = list(channels)
        names = [f"{c}_{s}" for c in self.channels for s in ("mean", "std", "se_mean", "se_std")]
        self.stats = dict(zip(names, stat_arrays))
        self.mean = {c: self.stats[f"{c}_mean"] for c in self.channels}
        self.std = {c: self.stats[f"{c}_std"] for c in self.channels}
        self.paths = list(paths)
        self.summary: Dict[str, Any] = json.loads(summary_json)

    @property
    def windows(self) -> List[Dict[str, Any]]:
        """The window figures (``summary["windows"]``)."""
        return self.summary["windows"]

    def to_pandas(self):
        """A pandas DataFrame of the statistics (the ``stats.csv`` columns) by ``time_s``."""
        try:
            import pandas as pd  # type: ignore
        except ImportError:
            raise ImportError("to_pandas() needs pandas: pip install pandas") from None
        df = pd.DataFrame(self.stats, copy=False)
        df.index = pd.Index(self.time, name="time_s")
        return df

    def __repr__(self) -> str:
        if self.summary.get("method") == "linear-covariance":
            return (
                f"McResult({self.summary.get('case')!r}, linear covariance × {len(self.time)} "
                f"output times, S0 {self.summary.get('s0')})"
            )
        return (
            f"McResult({self.summary.get('case')!r}, {self.summary.get('samples_completed')} "
            f"samples × {len(self.time)} output times, seed {self.summary.get('seed')})"
        )


# ------------------------------------------------------------------------------------------
# The API


def run(
    case: Case,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    integrator: Optional[str] = None,
    windows: Optional[Sequence[Window]] = None,
    *,
    window: Optional[Window] = None,
    rtol: Optional[float] = None,
    atol: Optional[float] = None,
    geometric_stiffness: Optional[str] = None,
    progress: Progress = None,
) -> RunResult:
    """Simulates a case (``drillsim run``): docs/model.md §11–§13.

    Args:
        case: the case (:class:`Case`).
        duration: simulated time [s]; the case's ``simulation.duration_s`` when None.
        dt: time step [s], or ``"auto"`` for the integrator's safe step (90 % of its stability
            limit); the case's ``simulation.dt_s`` when None. For ``dopri45`` the sampling step.
        integrator: ``"paper"`` (the paper's scheme, docs/model.md §12.1), ``"central"`` or
            ``"dopri45"`` (adaptive reference); the case's when None.
        windows: metrics windows ``[(t0, t1), ...]`` [s]; default: the second half of the run
            after its last set-point change. ``window=(t0, t1)`` gives one.
        rtol, atol: tolerances of ``dopri45`` (defaults 1e-6, 1e-9).
        geometric_stiffness: ``"off"``, ``"static"`` or ``"dynamic"`` (docs/model.md §17);
            the case's ``[model] geometric_stiffness`` when None.
        progress: True for a progress bar (simulated seconds), or a callable(done, total).

    Returns:
        :class:`RunResult`: ``.time`` [s] and every channel as numpy float64 arrays,
        ``.summary`` (the ``summary.json`` dict), ``.to_pandas()``.

    Raises:
        CaseError: the case (or a value derived from it, e.g. ``simulation.dt_s`` past the
            stability limit) breaks a rule; names the field, value, rule and line.
        ValueError: a bad argument (e.g. ``duration=-1``, a window outside the run).
        KeyboardInterrupt: Ctrl-C; the run stops within a time step and nothing is kept.
        RuntimeError: a numerical failure before the run.
    """
    _check_case(case)
    w = _windows(windows, window)
    cols, arrays, summary = _with_bar(
        progress,
        "run",
        "s",
        lambda cb: _drillsim.run(
            case, duration, dt, integrator, w, rtol, atol, geometric_stiffness, cb
        ),
    )
    return RunResult(cols, arrays, summary)


def static(case: Case, geometric_stiffness: Optional[str] = None) -> Dict[str, Any]:
    """The static state of a case (``drillsim static --json``): docs/model.md §6 (and §17).

    Returns a dict: ``total_weight_n``, ``hook_load_n``, ``wob_static_n`` [N], bit and top
    axial displacements [m], ``neutral_point_depth_m``, the axial force above and below every
    node [N] (tension > 0) at ``node_depth_m`` [m], and the lateral state when buckled.
    """
    _check_case(case)
    return json.loads(_drillsim.static_state(case, geometric_stiffness))


def modes(
    case: Case,
    count: int = 10,
    top: Optional[str] = None,
    bit: str = "on-bottom",
    geometric_stiffness: Optional[str] = None,
) -> Dict[str, Any]:
    """Natural modes of a case (``drillsim modes --json``): K x = ω² M x.

    Args:
        count: number of modes, lowest first.
        top: ``"free"`` or ``"fixed"`` (every DOF of the top node); the case's ``[top]`` when None.
        bit: ``"on-bottom"`` (rock spring k_c on the bit's axial DOF) or ``"off-bottom"``.
        geometric_stiffness: ``"off"``, ``"static"`` or ``"dynamic"`` (K + K_G of the static state).

    Returns a dict with ``omega_max`` [rad/s] and ``modes``: each with ``omega_rad_s``,
    ``frequency_hz``, ``kind`` (axial, torsional, lateral), energy ``shares`` and the unit-modal-
    mass ``shape`` at every node.
    """
    _check_case(case)
    return json.loads(_drillsim.modes(case, count, top, bit, geometric_stiffness))


def buckling(case: Case, count: int = 3) -> Dict[str, Any]:
    """Linear buckling under the weight on bit (``drillsim buckling --json``), docs/model.md §17.

    Returns a dict: ``critical_wob_static_n`` [N], ``critical_hook_load_ratio``, the verdict at
    every set point (``set_points``) and the first ``count`` buckling ``modes`` with shapes.
    """
    _check_case(case)
    return json.loads(_drillsim.buckling(case, count))


def campbell(
    case: Case,
    speeds: Tuple[float, float, int],
    orders: Optional[Sequence[float]] = None,
    count: Optional[int] = None,
    geometric_stiffness: Optional[str] = None,
    time: float = 0.0,
    bit: str = "on-bottom",
) -> Dict[str, Any]:
    """Critical speeds (``drillsim campbell --json``): natural frequencies against rotary speed.

    Args:
        speeds: ``(a, b, n)``: n evenly spaced rotary speeds from a to b [rad/s].
        orders: excitation orders (multiples of the rotary speed); default 1 and the bit lobes.
        count: modes in the diagram; default every mode an excitation line can cross.
        time: the prestress is that of the set point in force at this time [s].

    Returns the ``campbell.json`` dict: ``modes`` (ω_n [rad/s], f_n [Hz], kind),
    ``crossings`` (critical speeds in rad/s and rpm, order, mode), ``buckled``, ``orders``,
    ``speeds_rad_s``.
    """
    _check_case(case)
    o = None if orders is None else [float(x) for x in orders]
    return json.loads(
        _drillsim.campbell(case, tuple(speeds), o, count, geometric_stiffness, time, bit)
    )


def mc(
    case: Optional[Case] = None,
    samples: Optional[int] = None,
    s0: Optional[float] = None,
    seed: Optional[int] = None,
    threads: Optional[int] = None,
    window: Optional[Window] = None,
    *,
    windows: Optional[Sequence[Window]] = None,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    integrator: Optional[str] = None,
    keep_paths: int = 0,
    geometric_stiffness: Optional[str] = None,
    control_variate: bool = False,
    progress: Progress = None,
) -> McResult:
    """Monte Carlo under random bit torque (``drillsim mc``): docs/model.md §10, §14.

    Args:
        case: the case; the paper's Monte Carlo case (ω_d = 30 rad/s, r_h = 0.6, S₀ = 200,
            ``Case.builtin("mc-s0-200")``) when None.
        samples: number of samples N (≥ 2); the case's ``monte_carlo.samples``, else 100.
        s0: noise intensity S₀ [(N·m)²·s] (≥ 0); the case's ``noise.intensity`` when None.
        seed: seed of the noise streams; the case's ``monte_carlo.seed``, else 0.
        threads: worker threads (1–256); all cores when None. The result does not depend on it.
        window: one window ``(t0, t1)`` [s] for the summary figures (or ``windows=[...]``);
            default: the second half of the run after its last set-point change.
        duration, dt, integrator: as for :func:`run` (``dopri45`` is refused).
        keep_paths: keep the paths of the first P samples (``McResult.paths``).
        control_variate: also run every sample's linearised response on the same noise and
            report the control-variate estimators of mean and σ, their standard errors and the
            variance reduction per channel and window (docs/model.md §19) in
            ``summary["control_variate"]`` (``drillsim mc --control-variate``); the plain
            statistics are unchanged. Needs the paper integrator.
        progress: True for a progress bar (samples), or a callable(done, total).

    Returns:
        :class:`McResult`: ``.time``, ``.stats`` (the ``stats.csv`` columns), ``.mean``,
        ``.std``, ``.paths``, ``.summary`` (``summary.json``), ``.to_pandas()``; bit-identical
        to ``drillsim mc`` with the same seed, for any thread count.

    Raises:
        CaseError, ValueError, KeyboardInterrupt (Ctrl-C stops every sample within a time step;
        nothing is kept), RuntimeError.
    """
    if case is not None:
        _check_case(case)
    w = _windows(windows, window)
    out = _with_bar(
        progress,
        "mc",
        "samples",
        lambda cb: _drillsim.mc(
            case, samples, s0, seed, threads, w, duration, dt, integrator, keep_paths,
            geometric_stiffness, cb, bool(control_variate),
        ),
    )
    return McResult(*out)


def stability_map(
    case: Case,
    speeds: Optional[Sequence[float]] = None,
    hook_load_ratios: Optional[Sequence[float]] = None,
    duration: Optional[float] = None,
    window: Optional[Window] = None,
    integrator: Optional[str] = None,
    dt: Optional[float] = None,
    threads: Optional[int] = None,
    geometric_stiffness: Optional[str] = None,
    progress: Progress = None,
    *,
    kp: Optional[Sequence[float]] = None,
    ki: Optional[Sequence[float]] = None,
    factor: Optional[Sequence[float]] = None,
    inertia: Optional[float] = None,
) -> Dict[str, Any]:
    """Stick-slip stability map (``drillsim map``) over table speed and hook-load ratio, or over
    the PI speed controller's gains.

    Every point is a deterministic run of the case with ω_d and r_h held from t = 0.

    Args:
        speeds: desired table speeds ω_d [rad/s] (e.g. ``numpy.linspace(5, 40, 8)``).
        hook_load_ratios: hook-load ratios r_h (WOB_static = (1 − r_h) W).
        duration: simulated time of every point [s]; the case's when None.
        window: metrics window (t0, t1) [s]; the second half of the run when None.
        integrator: of every point; the case's when None.
        dt: time step [s]; the integrator's automatic safe step when None.
        threads: worker threads; all cores when None (the result does not depend on it).
        progress: True for a progress bar (points), or a callable(done, total).
        kp, ki: a map over the PI speed controller's gains instead (docs/model.md §18,
            ``drillsim map --kp --ki``): proportional gains k_p [N·m·s/rad] (outer) and integral
            gains k_i [N·m/rad] (inner), every point at the case's first set point; give no
            speeds or hook-load ratios with them.
        factor: a map over the soft-torque factor F instead (``--factor``): k_p = F ζ,
            k_i = ω_s² J_td (the tuning of :func:`tune`).
        inertia: top-drive inertia J_td [kg·m²] of a gain or factor map; the case's
            ``[top_drive] inertia_kg_m2`` when None (required when the case has none).

    Returns the ``summary.json`` dict of ``drillsim map``: ``points`` (speeds outer, ratios
    inner; or k_p outer, k_i inner), each with ``desired_speed_rad_s``, ``hook_load_ratio``,
    ``wob_static_n``, ``status`` and the window ``metrics`` (``ssi``, ``stick_slip``, …), and
    ``gains`` for a gain map; plus ``ssi`` as a numpy array of shape (len(hook_load_ratios),
    len(speeds)) — (len(k_i), len(k_p)) for a gain map — (NaN where undefined or diverged).
    """
    _check_case(case)
    f = lambda xs: None if xs is None else [float(x) for x in xs]  # noqa: E731
    sp, hl = f(speeds), f(hook_load_ratios)
    w = None if window is None else tuple(float(x) for x in window)
    text = _with_bar(
        progress,
        "map",
        "points",
        lambda cb: _drillsim.stability_map(
            case, sp, hl, duration, w, integrator, dt, threads, geometric_stiffness, cb,
            f(kp), f(ki), f(factor), inertia,
        ),
    )
    out = json.loads(text)
    g = out.get("gains")
    if g:
        nx, ny = len(g["kp_nm_s_rad"]), len(g["ki_nm_rad"])
    else:
        nx, ny = len(out["speeds_rad_s"]), len(out["hook_load_ratios"])
    try:
        import numpy as np

        ssi = np.full((ny, nx), np.nan)
        for k, p in enumerate(out["points"]):
            i, j = divmod(k, ny)
            m = p.get("metrics")
            if m and m.get("ssi") is not None:
                ssi[j, i] = m["ssi"]
        out["ssi"] = ssi
    except ImportError:  # pragma: no cover - numpy is a dependency
        pass
    return out


map = stability_map  # noqa: A001 - the command's name, as in `drillsim map`


# ------------------------------------------------------------------------------------------
# covariance, uq, tune


def covariance(
    case: Optional[Case] = None,
    s0: Optional[float] = None,
    windows: Optional[Sequence[Window]] = None,
    stationary: bool = False,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    progress: Progress = None,
    *,
    window: Optional[Window] = None,
) -> McResult:
    """The random response by linearisation (``drillsim covariance``), docs/model.md §19.

    The exact covariance recursion of the paper scheme's tangent map along the deterministic
    run: mean (the deterministic response) and standard deviation of the Monte Carlo's channels
    without sampling.

    Args:
        case: the case (paper integrator); the paper's Monte Carlo case (ω_d = 30 rad/s,
            S₀ = 200, ``Case.builtin("mc-s0-200")``) when None.
        s0: noise intensity S₀ [(N·m)²·s] (≥ 0); the case's ``noise.intensity`` when None.
        windows: windows ``[(t0, t1), ...]`` [s] of the summary figures (or ``window=(t0, t1)``);
            default: the second half of the run after its last set-point change.
        stationary: the periodic steady state at the final operating point (the final
            revolution of the deterministic run taken as periodic: discrete Lyapunov equation)
            instead of the transient.
        duration: simulated time [s]; the case's when None.
        dt: time step [s] or ``"auto"``; the case's when None.
        progress: True for a progress indicator (0 of 1, then 1 of 1), or a callable.

    Returns:
        :class:`McResult` in the Monte Carlo's shape: ``.time`` [s], ``.stats`` (the
        ``stats.csv`` columns: ``<channel>_mean``, ``_std``, standard errors 0), ``.mean``,
        ``.std``, ``.summary`` (``summary.json``: ``windows``, ``method`` =
        ``"linear-covariance"``, ``validity`` — where the linearisation is doubtful —,
        ``states``, timings); bit-identical to ``drillsim covariance``.

    Raises:
        CaseError, ValueError (bad arguments; a case the covariance cannot follow, e.g. a PI
        speed controller or another integrator), KeyboardInterrupt (Ctrl-C stops either
        deterministic pass within a time step; nothing is kept), RuntimeError (the deterministic
        run diverged).
    """
    if case is not None:
        _check_case(case)
    w = _windows(windows, window)
    times, channels, stats, summary = _with_bar(
        progress,
        "covariance",
        "",
        lambda cb: _drillsim.covariance(
            case, s0, w, bool(stationary), duration, dt, cb
        ),
    )
    return McResult(times, channels, stats, [], summary)


class UqResult:
    """The outputs of :func:`uq` (``drillsim uq``'s ``samples.csv`` and ``summary.json``).

    Attributes:
        table: dict column → values in ``samples.csv`` order, one entry per run: ``run``,
            ``row`` (int arrays), ``design`` (list of str: ``sample``, ``A``, ``B``, ``AB<i>``),
            the uncertain inputs by case path (float arrays, in the case's units), ``status``
            (list of str: ``ok`` or ``diverged``), then the window metrics as float arrays
            (NaN where undefined): bit speed min/max/mean [rad/s], ``ssi``, ``stick_slip``
            (0/1), ``period_s`` [s], WOB [N], TOB [N·m], ``bit_bounce_fraction``,
            ``max_lateral_m`` [m], ``steps``, ``diverged_at_s`` [s].
        inputs: dict case path → the drawn values (the same arrays as in ``table``).
        columns: the column names.
        samples_csv: the text of ``samples.csv``.
        summary: ``summary.json`` as a dict: ``p_stick_slip`` and ``p_bit_bounce`` with Wilson
            95 % intervals, ``outputs`` (mean, σ, 5/50/95 % quantiles), ``sobol`` indices.
    """

    _TEXT = ("design", "status")
    _INT = ("run", "row")

    def __init__(self, samples_csv: str, summary_json: str):
        import csv
        import io

        import numpy as np

        self.samples_csv = samples_csv
        self.summary: Dict[str, Any] = json.loads(summary_json)
        rows = list(csv.reader(io.StringIO(samples_csv)))
        self.columns = rows[0]
        body = rows[1:]
        self.table: Dict[str, Any] = {}
        for j, name in enumerate(self.columns):
            cells = [r[j] for r in body]
            if name in self._TEXT:
                self.table[name] = cells
            elif name in self._INT:
                self.table[name] = np.array([int(c) for c in cells], dtype=np.int64)
            else:
                self.table[name] = np.array(
                    [float(c) if c != "" else np.nan for c in cells], dtype=np.float64
                )
        paths = [u["path"] for u in self.summary["context"]["inputs"]]
        self.inputs = {p: self.table[p] for p in paths}

    def to_pandas(self):
        """A pandas DataFrame of ``samples.csv``, one row per run (needs pandas)."""
        try:
            import pandas as pd  # type: ignore
        except ImportError:
            raise ImportError("to_pandas() needs pandas: pip install pandas") from None
        return pd.DataFrame({c: self.table[c] for c in self.columns})

    def __repr__(self) -> str:
        p = self.summary.get("p_stick_slip", {}).get("p")
        return f"UqResult({self.summary.get('runs')} runs, P(stick-slip) = {p})"


def uq(
    case: Optional[Case] = None,
    samples: int = 100,
    seed: Optional[int] = None,
    threads: Optional[int] = None,
    window: Optional[Window] = None,
    sobol: bool = False,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    integrator: Optional[str] = None,
    progress: Progress = None,
) -> UqResult:
    """Uncertain case values (``drillsim uq``), docs/model.md §20.

    One run per draw of the case's ``[[uncertain]]`` entries (each with its own noise stream
    when ``noise.intensity`` > 0); the window metrics of every run, the probabilities of
    stick-slip and bit bounce and the spread of each output, and with ``sobol=True`` the
    Saltelli design and first-order and total Sobol indices.

    Args:
        case: a case with ``[[uncertain]]`` entries; the paper's 15 rad/s case with μ₀ and the
            rock's Young's modulus uncertain (``Case.builtin("uq-stick-slip-15")``) when None.
        samples: N (2 to 10 000 000): samples, or with ``sobol`` the rows of the Saltelli
            design (N (d + 2) runs).
        seed: seed of the draws and the noise streams; the case's ``monte_carlo.seed``, else 0.
        threads: worker threads (1–256); all cores when None. The result does not depend on it.
        window: the metrics window (t0, t1) [s]; the second half of the run after its last
            set-point change when None.
        sobol: the Saltelli design and the Sobol indices.
        duration, dt, integrator: as for :func:`run` (``dopri45`` only without noise).
        progress: True for a progress bar (runs), or a callable(done, total).

    Returns:
        :class:`UqResult`: ``.table`` (``samples.csv`` as arrays), ``.inputs``, ``.summary``
        (``summary.json``), ``.to_pandas()``; bit-identical to ``drillsim uq``.

    Raises:
        CaseError, ValueError, KeyboardInterrupt (Ctrl-C stops the runs within a run's time
        step; nothing is kept), RuntimeError (a drawn case cannot be run).
    """
    if case is not None:
        _check_case(case)
    w = None
    if window is not None:
        w = _windows(None, window)[0]
    csv_text, summary = _with_bar(
        progress,
        "uq",
        "runs",
        lambda cb: _drillsim.uq(
            case, samples, seed, threads, w, bool(sobol), duration, dt, integrator, cb
        ),
    )
    return UqResult(csv_text, summary)


def tune(
    case: Case,
    factor: float = 1.0,
    inertia: Optional[float] = None,
    tuned_case: bool = False,
) -> Union[Dict[str, Any], Tuple[Dict[str, Any], Case]]:
    """Soft-torque tuning of the PI speed controller (``drillsim tune --json``), docs/model.md §18.

    k_p = F ζ with ζ = J_p √(G ρ) the torsional impedance of the top section [N·m·s/rad], and
    k_i = ω_s² J_td [N·m/rad], which cancels the top-drive inertia at the stick-slip frequency
    ω_s (the first torsional natural frequency with the top's twist fixed) [rad/s].

    Args:
        case: the case.
        factor: F (> 0; 1 matches the string's impedance).
        inertia: top-drive inertia J_td [kg·m²]; the case's ``[top_drive] inertia_kg_m2`` when
            None (required when the case has none).
        tuned_case: also return the tuned case (``drillsim tune --out``: the case text with
            ``[top_drive] control = "pi_speed"``, the gains and the inertia set).

    Returns:
        The ``drillsim tune --json`` dict: ``impedance`` [N·m·s/rad], ``omega_s`` [rad/s],
        ``inertia`` [kg·m²], ``factor``, ``kp`` [N·m·s/rad], ``ki`` [N·m/rad],
        ``reflection_tuned`` / ``reflection_stiff`` (|r| at ω_s, tuned and 100× stiffer),
        ``tuned``, ``stiff``, ``as_given`` (the linearised chain: ``growth_rate`` [1/s] > 0
        unstable, ``frequency`` [rad/s], slopes [N·m·s/rad]) and ``as_given_top``; with
        ``tuned_case=True`` the pair (dict, :class:`Case`).

    Raises:
        CaseError, ValueError (factor ≤ 0, inertia ≤ 0 or missing), RuntimeError.
    """
    _check_case(case)
    report, tuned = _drillsim.tune(case, factor, inertia)
    out = json.loads(report)
    return (out, tuned) if tuned_case else out
