"""Type stubs of drillsim's compiled module (pyo3). Use the `drillsim` package's functions; these
are the layer under them. Units are SI: m, s, N, N·m, rad/s, Pa, kg."""

import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]
ProgressCallback = Optional[Callable[[float, float], Any]]

class CaseError(ValueError):
    """A case that breaks a rule of the case format (the command line's rules and messages)."""

    field: Optional[str]
    """Dotted key path of the first problem, e.g. ``sections[1].inner_diameter_m``."""
    value: Optional[str]
    """The offending value as written, or None (a missing key)."""
    rule: str
    """The broken rule, e.g. ``must be less than outer_diameter_m = 0.2286``."""
    line: Optional[int]
    """1-based line of the value in the case text."""
    column: Optional[int]
    """1-based column of the value."""
    problems: List[Dict[str, Any]]
    """Every problem found: dicts with field, value, rule, line, column."""

class Case:
    """A validated case (its TOML text is the source of truth; `with_` edits it)."""

    @staticmethod
    def from_toml(path_or_text: Union[str, os.PathLike], name: Optional[str] = None) -> "Case":
        """Reads a case file (a path) or TOML text; raises CaseError on a broken rule."""
    @staticmethod
    def builtin(name: Optional[str] = None) -> "Case":
        """A shipped case; default the paper's stick-slip case (Fig. 3, ω_d = 15 rad/s)."""
    @staticmethod
    def builtin_names() -> List[str]:
        """Names of the shipped cases."""
    def to_toml(self) -> str:
        """The case's TOML text."""
    @property
    def name(self) -> str:
        """The name messages use (file path or built-in name)."""
    @property
    def title(self) -> str:
        """The case's title."""
    def with_(self, **edits: Any) -> "Case":
        """A new case with values at dotted key paths replaced (None removes a key), validated
        by the case rules: ``case.with_(**{"operation.desired_speed_rad_s": 30.0})``."""
    def __eq__(self, other: object) -> bool: ...

def run(
    case: Case,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    integrator: Optional[str] = None,
    windows: Optional[Sequence[Tuple[float, float]]] = None,
    rtol: Optional[float] = None,
    atol: Optional[float] = None,
    geometric_stiffness: Optional[str] = None,
    progress: ProgressCallback = None,
) -> Tuple[List[str], List[F64Array], str]:
    """(columns, arrays, summary.json text) of a deterministic run."""

def static_state(case: Case, geometric_stiffness: Optional[str] = None) -> str:
    """`drillsim static --json`."""

def modes(
    case: Case,
    count: int = 10,
    top: Optional[str] = None,
    bit: str = "on-bottom",
    geometric_stiffness: Optional[str] = None,
) -> str:
    """`drillsim modes --json`."""

def buckling(case: Case, count: int = 3) -> str:
    """`drillsim buckling --json`."""

def campbell(
    case: Case,
    speeds: Tuple[float, float, int],
    orders: Optional[Sequence[float]] = None,
    count: Optional[int] = None,
    geometric_stiffness: Optional[str] = None,
    time: float = 0.0,
    bit: str = "on-bottom",
) -> str:
    """`drillsim campbell --json`."""

def mc(
    case: Optional[Case] = None,
    samples: Optional[int] = None,
    s0: Optional[float] = None,
    seed: Optional[int] = None,
    threads: Optional[int] = None,
    windows: Optional[Sequence[Tuple[float, float]]] = None,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    integrator: Optional[str] = None,
    keep_paths: int = 0,
    geometric_stiffness: Optional[str] = None,
    progress: ProgressCallback = None,
    control_variate: bool = False,
) -> Tuple[F64Array, List[str], List[F64Array], List[F64Array], str]:
    """(times, channels, stats columns, kept paths, summary.json text) of a Monte Carlo run;
    with `control_variate` the summary holds the control-variate estimators (docs/model.md §19)."""

def stability_map(
    case: Case,
    speeds: Optional[Sequence[float]] = None,
    hook_load_ratios: Optional[Sequence[float]] = None,
    duration: Optional[float] = None,
    window: Optional[Tuple[float, float]] = None,
    integrator: Optional[str] = None,
    dt: Optional[float] = None,
    threads: Optional[int] = None,
    geometric_stiffness: Optional[str] = None,
    progress: ProgressCallback = None,
    kp: Optional[Sequence[float]] = None,
    ki: Optional[Sequence[float]] = None,
    factor: Optional[Sequence[float]] = None,
    inertia: Optional[float] = None,
) -> str:
    """`drillsim map`'s summary.json text: over ω_d [rad/s] × r_h, or over the PI gains
    k_p [N·m·s/rad] × k_i [N·m/rad] (or soft-torque factors F) with J_td `inertia` [kg·m²]."""

def tune(case: Case, factor: float = 1.0, inertia: Optional[float] = None) -> Tuple[str, Case]:
    """(`drillsim tune --json` text, the tuned case `drillsim tune --out` writes); `inertia`
    J_td [kg·m²]."""

def covariance(
    case: Optional[Case] = None,
    s0: Optional[float] = None,
    windows: Optional[Sequence[Tuple[float, float]]] = None,
    stationary: bool = False,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    progress: ProgressCallback = None,
) -> Tuple[F64Array, List[str], List[F64Array], str]:
    """(times [s], channels, stats columns, summary.json text) of `drillsim covariance`; `s0`
    in (N·m)²·s."""

def uq(
    case: Optional[Case] = None,
    samples: int = 100,
    seed: Optional[int] = None,
    threads: Optional[int] = None,
    window: Optional[Tuple[float, float]] = None,
    sobol: bool = False,
    duration: Optional[float] = None,
    dt: Union[None, float, str] = None,
    integrator: Optional[str] = None,
    progress: ProgressCallback = None,
) -> Tuple[str, str]:
    """(samples.csv text, summary.json text) of `drillsim uq`."""

def version() -> str:
    """The drillsim crate's version."""
