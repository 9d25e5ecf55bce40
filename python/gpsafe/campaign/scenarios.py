"""Campaigns on the user's own scenario with the user's own controllers.

A scenario is named by its factory, ``"package.module:make_scenario"`` or
``"path/to/file.py:make_scenario"`` (found as ``gpsafe export-fmu --model`` finds a model),
returning a :class:`~gpsafe.scenario.Scenario`; a method is a controller factory spelled the same
way, ``factory(scenario)`` (or ``factory(scenario, data)`` when the scenario has a ``collect``
recipe: ``data`` is that seed's collection) returning whatever the front doors build
(``safety_filter``, ``make``, a composed ``SafeController``, any object with ``step(t, x)`` and
``reset()``). Every task runs :func:`gpsafe.sim.run_scenario` with ``engine="auto"``: the C++
episode when the controller has a compiled policy and the plant is native (a constant fault
included), else the Python loop (any plant — FMU, MuJoCo, a user object; faults varying in
time); the row's ``metrics`` say which (``native`` 1 or 0). A violation is any safety function
below its scale-aware tolerance, and the row keeps each function's strict minimum and verdict.

This family is part of the library (registered when :mod:`gpsafe.campaign` is imported) and
claims every scenario name whose factory returns a :class:`~gpsafe.scenario.Scenario`.
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Mapping
from typing import Any

from gpsafe._factory import call_factory, find_factory, is_factory_spec
from gpsafe.campaign.families import Family, GroupData, register_family, row_metrics

__all__ = ["SCENARIO_FAMILY", "ScenarioFamily", "load_scenario"]

_SCENARIOS: dict[str, Any] = {}
_CONTROLLERS: dict[tuple[str, str], Any] = {}


def load_scenario(spec: str) -> Any:
    """The :class:`~gpsafe.scenario.Scenario` a factory spec names (loaded once per process)."""
    from gpsafe.scenario import Scenario

    if spec not in _SCENARIOS:
        obj = call_factory(spec, f"scenario {spec!r}")
        if not isinstance(obj, Scenario):
            raise TypeError(
                f"scenario {spec!r}: the factory gave {type(obj).__name__}, not a gpsafe.scenario.Scenario"
            )
        _SCENARIOS[spec] = obj
    return _SCENARIOS[spec]


def _returns_scenario(spec: str) -> bool:
    if not is_factory_spec(spec):
        return False
    try:
        load_scenario(spec)
    except (TypeError, ValueError):
        return False
    return True


def _takes_data(factory: Any) -> bool:
    try:
        inspect.signature(factory).bind(None, None)
    except TypeError:
        return False
    except ValueError:
        return False
    return True


class ScenarioFamily(Family):
    """Any controller factory × any :class:`~gpsafe.scenario.Scenario` (see the module doc)."""

    name = "scenario"
    violation_text = (
        "some safety function below -tolerance x its scale on the true state (strict minimum reported)"
    )

    def serves(self, scenario: str) -> bool:
        return _returns_scenario(scenario)

    # ------------------------------------------------------------------ described by the family
    def scenario_info(self, scenario: str) -> tuple[str, bool]:
        if not is_factory_spec(scenario):
            raise ValueError(
                f"unknown scenario {scenario!r}: a scenario is named by its factory, "
                "'package.module:make_scenario' or 'path/to/file.py:make_scenario'"
            )
        sc = load_scenario(scenario)
        # a fault may come with the scenario or from its space (realise): the first draw says
        return scenario, sc.fault is not None or (bool(sc.space) and sc.draw(0).fault is not None)

    def check_scenario(self, scenario: str) -> None:
        self.scenario_info(scenario)

    def default_methods(self, scenario: str) -> list[str]:
        raise ValueError(
            f"scenario {scenario!r}: name the controllers to certify (methods = controller factories "
            "'module:factory' or 'file.py:factory', each factory(scenario) -> controller)"
        )

    def check_method(self, scenario: str, method: str) -> None:
        find_factory(method, f"controller {method!r}")

    def label(self, method: str) -> str:
        return method.rpartition(":")[2]

    def display_name(self, scenario: str) -> str:
        """The scenario's own ``name`` (its factory spec stays in the rows and the JSON)."""
        return load_scenario(scenario).name

    def has_goal(self, scenario: str) -> bool:
        return load_scenario(scenario).goal is not None

    def describe_seeds(self, scenarios: Any) -> str:
        return " ".join(load_scenario(sc).seed_text() + "." for sc in scenarios) + (
            " Each run is the C++ episode where the controller has a compiled policy, the plant is a "
            "native model and the fault constant in time, else the Python loop (the same trajectory; "
            "a row's `metrics.native` says which)."
        )

    # ------------------------------------------------------------------ run on a worker
    def setup(self, plant: str, options: Mapping[str, Any]) -> Any:
        return load_scenario(plant)

    def collect(self, setup: Any, options: Mapping[str, Any], seed: int) -> GroupData:
        import numpy as np

        draw = setup.draw(seed)
        data = None
        if setup.collect is not None:
            data = setup.collect(setup, np.random.default_rng([int(seed), 1]))
        onset = draw.onset
        return GroupData(
            gps={}, n_train=0, x0=draw.x0, onset=float(onset), extra={"draw": draw, "data": data}
        )

    def controller(self, scenario_spec: str, setup: Any, method: str, data: Any) -> Any:
        """The controller of ``method`` (built once per process and scenario, unless it takes data)."""
        factory = find_factory(method, f"controller {method!r}")
        if _takes_data(factory) and setup.collect is not None:
            return factory(setup, data)
        key = (scenario_spec, method)
        if key not in _CONTROLLERS:
            _CONTROLLERS[key] = factory(setup)
        return _CONTROLLERS[key]

    def episode(
        self, setup: Any, method: str, faulted: bool, data: GroupData, options: Mapping[str, Any]
    ) -> tuple[Any, float]:
        from gpsafe.sim.scenario_run import run_scenario

        spec = next(k for k, v in _SCENARIOS.items() if v is setup)
        ctrl = self.controller(spec, setup, method, data.extra["data"])
        t0 = time.perf_counter()
        traj, out = run_scenario(setup, ctrl, data.extra["draw"].seed, draw=data.extra["draw"], engine="auto")
        traj.meta["outcome"] = out
        return traj, time.perf_counter() - t0

    def metrics(self, traj: Any, setup: Any, options: Mapping[str, Any]) -> dict[str, Any]:
        out = traj.meta["outcome"]
        met: dict[str, float] = {"min_h_true": min(out.min_h.values())}
        met["native"] = float(traj.meta.get("engine") == "native")  # which engine ran (module doc)
        for k in out.min_h:
            met[f"min_h.{k}"] = out.min_h[k]
            met[f"violated.{k}"] = float(out.violated_by[k])
            met[f"tolerance.{k}"] = out.tolerance[k]
        if out.goal is not None:
            met["goal"] = float(out.goal)
        codes = traj["diag.status"] if "diag.status" in traj.columns else None
        met["infeasible_steps"] = float(sum(1 for c in (codes if codes is not None else [])[:-1] if c != 0))
        first = [v for v in out.first_violation.values() if v == v]
        row = row_metrics(traj, None, met, violation=out.violated)
        row["violation_time"] = min(first) if first else math.nan
        return row


SCENARIO_FAMILY = register_family(ScenarioFamily())
