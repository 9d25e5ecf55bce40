"""One run of a :class:`~gpsafe.scenario.Scenario`: its plant for a seed's draw, the closed loop,
and the outcome every runner reports (per safety function and any of them).

``run_scenario(scenario, controller, seed)`` is the unit a campaign repeats and a worst-case
search evaluates; the same seed gives the same trajectory (the plant, the fault and the noise
stream all come from ``scenario.draw(seed)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpsafe.scenario import Scenario, ScenarioDraw
from gpsafe.sim.simulate import simulate
from gpsafe.sim.trajectory import Trajectory

__all__ = ["Outcome", "outcome_of", "run_scenario", "scenario_plant"]


@dataclass(frozen=True)
class Outcome:
    """What one run says about safety: per safety function its strict minimum on the true state,
    whether it went below ``-tolerance · scale`` (scale: the largest ``|h|`` of the run, at least 1)
    and when first; ``violated`` is any of them."""

    min_h: dict[str, float]
    violated_by: dict[str, bool]
    first_violation: dict[str, float]
    tolerance: dict[str, float]  # the absolute tolerance used per function
    goal: bool | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def violated(self) -> bool:
        return any(self.violated_by.values())

    @property
    def worst(self) -> float:
        """The lowest ``h`` over every safety function (the quantity a worst-case search minimises),
        each in units of its own scale."""
        return float(
            min(self.min_h[k] / max(1.0, self.extra.get("scale", {}).get(k, 1.0)) for k in self.min_h)
        )


def scenario_plant(scenario: Scenario, draw: ScenarioDraw) -> Any:
    """The true plant of one run: a CVODE plant of the native model (with the draw's parameter
    values), the FMU, or the factory's object."""
    from gpsafe.systems import ControlAffineSystem

    plant = scenario.plant
    if isinstance(plant, ControlAffineSystem):
        from gpsafe.sim.native import NativePlant

        return NativePlant(plant, params=draw.params or None)
    if callable(plant):
        obj = plant()
        if not (hasattr(obj, "reset") and hasattr(obj, "advance")):
            raise TypeError(
                f"the plant factory of scenario {scenario.name!r} gave {type(obj).__name__}, not a plant"
            )
        return obj
    from gpsafe.fmu import FMUPlant

    return FMUPlant(plant, inputs=list(scenario.fmu_inputs or ()), states=list(scenario.fmu_states or ()))


def outcome_of(scenario: Scenario, traj: Trajectory) -> Outcome:
    """The safety outcome of a run (its ``true.<name>`` columns)."""
    min_h, vio, first, tol, scale = {}, {}, {}, {}, {}
    for name in scenario.safety:
        v = np.asarray(traj[f"true.{name}"], dtype=float)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"safety function {name!r} is not finite along the run (a diverged plant?)")
        s = max(1.0, float(np.max(np.abs(v))))
        tol[name] = scenario.tolerance * s
        scale[name] = s
        min_h[name] = float(v.min())
        below = v < -tol[name]
        vio[name] = bool(below.any())
        first[name] = float(traj.t[np.argmax(below)]) if below.any() else math.nan
    goal = None if scenario.goal is None else bool(scenario.goal(traj))
    return Outcome(min_h, vio, first, tol, goal, {"scale": scale})


def run_scenario(
    scenario: Scenario,
    controller: Any,
    seed: int,
    *,
    draw: ScenarioDraw | None = None,
    progress: bool = False,
) -> tuple[Trajectory, Outcome]:
    """Run ``controller`` on run ``seed`` of ``scenario`` (Python loop): ``(trajectory, outcome)``.

    ``controller``: anything :func:`~gpsafe.sim.simulate` runs (a ``safety_filter``, a composed
    :class:`~gpsafe.control.SafeController`, a user policy with ``step(t, x)``). ``draw``: this run's
    values when already drawn (default ``scenario.draw(seed)``)."""
    d = scenario.draw(seed) if draw is None else draw
    plant = scenario_plant(scenario, d)
    try:
        traj = simulate(
            plant,
            controller,
            scenario.t_final,
            scenario.dt,
            x0=d.x0,
            faults=d.fault,
            noise=scenario.noise,
            seed=d.noise_seed,
            monitors=scenario.safety_functions(),
            progress=progress,
        )
    finally:
        close = getattr(plant, "close", None)
        if callable(close):
            close()
    return traj, outcome_of(scenario, traj)
