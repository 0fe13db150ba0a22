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
:func:`buckling`, :func:`campbell`. Long calls release the GIL, stop on Ctrl-C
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
    "run",
    "static",
    "modes",
    "mc",
    "stability_map",
    "buckling",
    "campbell",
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
    """The outputs of :func:`mc`.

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
            the mean and standard deviation curves, docs/model.md §14).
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
            geometric_stiffness, cb,
        ),
    )
    return McResult(*out)


def stability_map(
    case: Case,
    speeds: Sequence[float],
    hook_load_ratios: Sequence[float],
    duration: Optional[float] = None,
    window: Optional[Window] = None,
    integrator: Optional[str] = None,
    dt: Optional[float] = None,
    threads: Optional[int] = None,
    geometric_stiffness: Optional[str] = None,
    progress: Progress = None,
) -> Dict[str, Any]:
    """Stick-slip stability map (``drillsim map``) over table speed and hook-load ratio.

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

    Returns the ``summary.json`` dict of ``drillsim map``: ``points`` (speeds outer, ratios
    inner), each with ``desired_speed_rad_s``, ``hook_load_ratio``, ``wob_static_n``, ``status``
    and the window ``metrics`` (``ssi``, ``stick_slip``, …); plus ``ssi`` as a numpy array of
    shape (len(hook_load_ratios), len(speeds)) (NaN where undefined or diverged).
    """
    _check_case(case)
    sp = [float(x) for x in speeds]
    hl = [float(x) for x in hook_load_ratios]
    w = None if window is None else tuple(float(x) for x in window)
    text = _with_bar(
        progress,
        "map",
        "points",
        lambda cb: _drillsim.stability_map(
            case, sp, hl, duration, w, integrator, dt, threads, geometric_stiffness, cb
        ),
    )
    out = json.loads(text)
    try:
        import numpy as np

        ssi = np.full((len(hl), len(sp)), np.nan)
        for k, p in enumerate(out["points"]):
            i, j = divmod(k, len(hl))
            m = p.get("metrics")
            if m and m.get("ssi") is not None:
                ssi[j, i] = m["ssi"]
        out["ssi"] = ssi
    except ImportError:  # pragma: no cover - numpy is a dependency
        pass
    return out


map = stability_map  # noqa: A001 - the command's name, as in `drillsim map`
