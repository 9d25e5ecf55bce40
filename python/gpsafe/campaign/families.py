"""Scenario families: what a campaign needs to know about one chapter's experiments.

A **family** serves a set of scenarios (``scenario -> (plant, faulted)``), the methods it can run
with their labels, and its open choices (options with defaults and checks). The engine is the
same for every family: tasks are grouped by (options, seed, plant), a worker calls the family's
:meth:`Family.setup` (once per process and plant/options), :meth:`Family.collect` (the seed's
data and GP fit, once per group) and then, per task, :meth:`Family.episode` and
:meth:`Family.metrics`; the row around those metrics (key, spec, timings, errors, trajectory
sampling) is written by :func:`gpsafe.campaign.pipeline.run_group`.

Families are **registered** (:func:`register_family`) by the module that defines them, when it is
imported; the engine names none. A scenario ``"<family>-..."`` belongs to the registered family of
that name; a name a family claims (:meth:`Family.serves`, e.g. a factory returning a
:class:`~gpsafe.scenario.Scenario`) to that family; every other name to the *default* family
(registered with ``default=True``), if any.
One campaign runs scenarios of one family. A family travels to a Dask worker as its name and
module (:meth:`Family.__reduce__`): unpickling it imports that module, which registers it there.
"""

from __future__ import annotations

import importlib
import math
import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "COMMON_OPTIONS",
    "Family",
    "GroupData",
    "Option",
    "family_of",
    "register_family",
    "registered_families",
    "row_metrics",
]

_PREFIX = re.compile(r"^([A-Za-z]\w*)-")


@dataclass(frozen=True)
class Option:
    """One open choice: its default, one line of help, and a check returning the normalised value
    (raising ``ValueError`` with a clear message for a bad one)."""

    default: Any
    help: str
    check: Callable[[Any], Any] | None = None

    def normalise(self, name: str, value: Any) -> Any:
        if value is None and self.default is not None:
            raise ValueError(f"option {name} cannot be None")
        return value if self.check is None or value is None else self.check(value)


def positive(name: str) -> Callable[[Any], float]:
    def check(v: Any) -> float:
        x = _number(name, v)
        if x <= 0:
            raise ValueError(f"option {name} = {v!r} out of range (must be > 0)")
        return x

    return check


def nonnegative(name: str) -> Callable[[Any], float]:
    def check(v: Any) -> float:
        x = _number(name, v)
        if x < 0:
            raise ValueError(f"option {name} = {v!r} out of range (must be >= 0)")
        return x

    return check


def one_of(name: str, values: Sequence[Any]) -> Callable[[Any], Any]:
    def check(v: Any) -> Any:
        if v not in values or isinstance(v, bool) != isinstance(values[0], bool):
            raise ValueError(f"option {name} must be one of {list(values)}, got {v!r}")
        return v

    return check


def flag(name: str) -> Callable[[Any], bool]:
    def check(v: Any) -> bool:
        if not isinstance(v, bool):
            raise ValueError(f"option {name} must be true or false, got {v!r}")
        return v

    return check


def gains(name: str, n: int = 2) -> Callable[[Any], list[float]]:
    def check(v: Any) -> list[float]:
        vals = [float(x) for x in (v if isinstance(v, (list, tuple)) else [v] * n)]
        if len(vals) != n or not all(math.isfinite(x) and x > 0 for x in vals):
            raise ValueError(f"option {name} must be {n} positive numbers, got {v!r}")
        return vals

    return check


def count(name: str, low: int = 2) -> Callable[[Any], int]:
    def check(v: Any) -> int:
        if isinstance(v, bool) or int(v) != v or int(v) < low:
            raise ValueError(f"option {name} must be an integer >= {low}, got {v!r}")
        return int(v)

    return check


def _number(name: str, v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError(f"option {name} must be a number, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"option {name} must be a number, got {v!r}") from exc
    if not math.isfinite(x):
        raise ValueError(f"option {name} = {v!r} out of range (not finite)")
    return x


#: the options every family understands (a family lists the ones it uses, with its own defaults)
COMMON_OPTIONS: dict[str, Option] = {
    "dt": Option(0.02, "control period [s] (data sampled at the same period)", positive("dt")),
    "t_final": Option(None, "horizon [s] (default: the plant's)", positive("t_final")),
    "max_points": Option(300, "at most this many GP training points (uniform thinning)", count("max_points")),
    "alpha_gains": Option(
        [1.0, 1.0],
        "linear class-K gains of alpha_1, alpha_2 (every method, and the residual target)",
        gains("alpha_gains"),
    ),
    "bias_scale": Option(
        1.0, "factor on the true fault bias (the controllers' bound is unchanged)", nonnegative("bias_scale")
    ),
    "seed_jitter": Option(
        1.0,
        "factor on a seed's x0 and fault-onset jitter (0: the thesis x0 and onset, data noise only)",
        nonnegative("seed_jitter"),
    ),
}


@dataclass
class GroupData:
    """What one group's data collection gives its episodes."""

    gps: dict[str, Any]  # role -> fitted GP
    n_train: int
    x0: np.ndarray  # the seed's initial state
    onset: float  # the seed's fault onset [s] (NaN: no fault in this family)
    extra: dict[str, Any] = field(default_factory=dict)  # family-specific (hyperparameters, ...)


class Family(ABC):
    """One chapter's scenarios for the campaign engine (subclass; see the module doc).

    ``options``: the family's options and their defaults, all part of every task's key;
    ``added_options``: options added later, part of a key only when not at their default (so
    earlier tasks keep their keys)."""

    name: str = ""
    scenarios: Mapping[str, tuple[str, bool]] = {}
    labels: Mapping[str, str] = {}
    options: Mapping[str, Option] = {}
    added_options: Mapping[str, Option] = {}
    #: one paragraph for report.md: what a seed varies in this family
    seed_text: str = ""
    #: what the ``violation`` column means (report.md)
    violation_text: str = "true h < 0 at some control instant of the run"

    # ------------------------------------------------------------------ described by the family
    def scenario_info(self, scenario: str) -> tuple[str, bool]:
        """``(plant, faulted)``; ``ValueError`` for a scenario the family does not serve."""
        if scenario in self.scenarios:
            return self.scenarios[scenario]
        raise ValueError(f"unknown scenario {scenario!r}; known: {', '.join(self.scenarios)}")

    def check_scenario(self, scenario: str) -> None:
        """Anything to check when a campaign is defined (not on a worker)."""
        self.scenario_info(scenario)

    def default_methods(self, scenario: str) -> list[str]:
        return list(self.labels)

    def serves(self, scenario: str) -> bool:
        """Whether this family claims ``scenario`` beyond its name prefix (default: no)."""
        return False

    def describe_seeds(self, scenarios: Sequence[str]) -> str:
        """What a seed varies in these scenarios, for the report (default :attr:`seed_text`)."""
        return self.seed_text

    def check_method(self, scenario: str, method: str) -> None:
        """``ValueError`` unless ``method`` can run on ``scenario`` (checked when a campaign is
        defined, not on a worker)."""
        if method not in self.labels:
            raise ValueError(f"unknown method {method!r}; known: {', '.join(self.labels)}")

    def label(self, method: str) -> str:
        return self.labels.get(method, method)

    def display_name(self, scenario: str) -> str:
        """How the report names ``scenario`` (default: as the campaign names it)."""
        return scenario

    def has_goal(self, scenario: str) -> bool:
        """Whether runs of ``scenario`` have a target to reach (the report's "reached target"
        columns; default: yes, as every thesis scenario has)."""
        return True

    def all_options(self) -> dict[str, Option]:
        return {**self.options, **self.added_options}

    def normalise(self, name: str, value: Any) -> Any:
        opts = self.all_options()
        if name not in opts:
            raise ValueError(f"unknown option {name!r} for {self.name}; known: {', '.join(opts)}")
        return opts[name].normalise(name, value)

    # ------------------------------------------------------------------ run on a worker
    @abstractmethod
    def setup(self, plant: str, options: Mapping[str, Any]) -> Any:
        """The plant's models and settings for these options (cached per process by the caller)."""

    @abstractmethod
    def collect(self, setup: Any, options: Mapping[str, Any], seed: int) -> GroupData:
        """The seed's data collection and GP fit."""

    @abstractmethod
    def episode(
        self, setup: Any, method: str, faulted: bool, data: GroupData, options: Mapping[str, Any]
    ) -> tuple[Any, float]:
        """One closed-loop run: ``(trajectory with the true.<h> columns, episode seconds)``."""

    @abstractmethod
    def metrics(self, traj: Any, setup: Any, options: Mapping[str, Any]) -> dict[str, Any]:
        """The row's metrics: :func:`~gpsafe.campaign.families.row_metrics` of the trajectory (plus family columns)."""

    def __reduce__(self) -> tuple[Any, ...]:
        # by reference: the worker imports the defining module (which registers the family)
        return (_registered, (self.name, type(self).__module__))


_FAMILIES: dict[str, Family] = {}
_DEFAULT: list[str] = []


def register_family(family: Family, *, default: bool = False) -> Family:
    """Make ``family`` known to campaigns under ``family.name`` (``default``: it also serves the
    scenario names no other family claims by prefix). Called by the module defining it."""
    if not isinstance(family, Family) or not family.name or not _PREFIX.match(family.name + "-"):
        raise ValueError(
            f"a family needs a name of letters, digits and _, got {getattr(family, 'name', family)!r}"
        )
    known = _FAMILIES.get(family.name)
    if known is not None and type(known) is not type(family):
        raise ValueError(f"scenario family {family.name!r} is already registered ({type(known).__module__})")
    _FAMILIES[family.name] = family
    if default and family.name not in _DEFAULT:
        _DEFAULT.append(family.name)
    return family


def registered_families() -> dict[str, Family]:
    """Every registered family, by name."""
    return dict(_FAMILIES)


def _registered(name: str, module: str) -> Family:
    if name not in _FAMILIES:
        importlib.import_module(module)
    return get_family(name)


def family_name(scenario: str) -> str:
    """The family a scenario name belongs to: its registered prefix, else the default family."""
    m = _PREFIX.match(scenario)
    if m and m.group(1) in _FAMILIES:
        return m.group(1)
    for name, fam in _FAMILIES.items():
        if fam.serves(scenario):
            return name
    if _DEFAULT:
        return _DEFAULT[0]
    raise ValueError(
        f"no scenario family serves {scenario!r}; registered: {', '.join(_FAMILIES) or 'none'} "
        "(a family registers when the module defining it is imported)"
    )


def get_family(name: str) -> Family:
    """The registered family ``name`` (``ValueError`` naming the registered ones otherwise)."""
    if name not in _FAMILIES:
        raise ValueError(
            f"unknown scenario family {name!r}; registered: {', '.join(_FAMILIES) or 'none'} "
            "(a family registers when the module defining it is imported)"
        )
    return _FAMILIES[name]


def family_of(scenario: str) -> Family:
    """The family serving ``scenario`` (``ValueError`` for an unknown scenario)."""
    fam = get_family(family_name(scenario))
    fam.scenario_info(scenario)
    return fam


# ---------------------------------------------------------------------------------------- rows
#: the solver statuses counted per row (columns status_<name>)
STATUS_NAMES = ("optimal", "relaxed", "infeasible-fallback", "solver-error", "hybrid")
#: the metric columns every row has (NaN/None when a task failed)
ROW_COLUMNS = (
    "min_h_true",
    "violation",
    "violation_time",
    "violation_depth",
    "violation_duration",
    "min_beta",
    "infeasible_steps",
    "time_to_target",
    "mean_margin",
    "input_deviation",
)


def row_metrics(
    traj: Any,
    h_column: str | None,
    metrics: Mapping[str, float],
    *,
    time_to_target: float = math.nan,
    violation: bool | None = None,
) -> dict[str, Any]:
    """The row columns of one run: the violation of the true ``h_column`` (first time, depth,
    duration), the solver status counts, and the family's ``metrics`` (keys ``min_h_true``,
    ``min_beta``, ``infeasible_steps``, ``mean_margin``, ``input_deviation`` when it has them; all
    of them also kept in the ``metrics`` column). ``violation``: the family's own failure flag
    (default: ``min_h_true < 0``)."""
    from gpsafe.status import Status

    def get(k: str) -> float:
        return float(metrics.get(k, math.nan))

    nan = math.nan
    vio = traj.violation(h_column) if h_column else None
    min_h = get("min_h_true")
    if violation is None:
        violation = bool(min_h < 0) if math.isfinite(min_h) else None
    codes = traj["diag.status"][:-1] if "diag.status" in traj.columns else np.array([])
    counts = {s.value: int(np.sum(codes == s.code)) for s in Status}
    inf = metrics.get("infeasible_steps")
    row: dict[str, Any] = {
        "min_h_true": min_h,
        "violation": violation,
        "violation_time": vio.first_time if vio else nan,
        "violation_depth": vio.depth if vio else nan,
        "violation_duration": vio.duration if vio else nan,
        "min_beta": get("min_beta"),
        "infeasible_steps": int(inf) if inf is not None and inf == inf else None,
        "time_to_target": float(time_to_target),
        "mean_margin": get("mean_margin"),
        "input_deviation": get("input_deviation"),
    }
    for name in STATUS_NAMES:
        row[f"status_{name}"] = counts.get(name, 0)
    row["metrics"] = {k: float(v) for k, v in metrics.items()}
    return row


def nan_metrics() -> dict[str, Any]:
    """The row columns of a failed task."""
    row: dict[str, Any] = {k: math.nan for k in ROW_COLUMNS}
    row.update(violation=None, infeasible_steps=None, metrics={})
    for name in STATUS_NAMES:
        row[f"status_{name}"] = None
    return row
