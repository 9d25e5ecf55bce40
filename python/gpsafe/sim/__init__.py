"""Closed-loop simulation: plants, the simulator, trajectories, metrics and figures.

* :class:`Plant`, :class:`Controller`, :class:`Learner`, :class:`ControlOutput` — the protocols;
* :class:`ScipyPlant` — ``solve_ivp`` plant, the independent check of ``NativePlant`` (CVODE in the
  C++ core);
* :class:`MuJoCoPlant` — a MuJoCo model (``mujoco``, the ``mujoco`` extra; Python loop only);
* :func:`simulate` — the loop with faults, noise, computation delay and learning;
* :class:`Trajectory` — named columns, CSV/NPZ with metadata, metrics;
* :mod:`gpsafe.sim.plot` — the one plotting module: figures of a trajectory and the building blocks of
  the experiment figures (imported on demand: ``from gpsafe.sim import plot``).
"""

from typing import Any

from gpsafe.protocols import Controller, ControlOutput, Learner, Plant, PlantError, SimulationError
from gpsafe.sim.mujoco_plant import MuJoCoPlant
from gpsafe.sim.scenario_run import Outcome, run_scenario, scenario_plant
from gpsafe.sim.scipy_plant import ScipyPlant
from gpsafe.sim.simulate import package_versions, run_many, safety_monitors, simulate
from gpsafe.sim.trajectory import Trajectory, Violation

__all__ = [
    "ControlOutput",
    "Controller",
    "Learner",
    "MuJoCoPlant",
    "Outcome",
    "Plant",
    "PlantError",
    "ScipyPlant",
    "SimulationError",
    "Trajectory",
    "Violation",
    "package_versions",
    "run_many",
    "run_scenario",
    "safety_monitors",
    "scenario_plant",
    "simulate",
]


def __getattr__(name: str) -> Any:
    # NativePlant needs the compiled core; import it only when asked for (so it is not in __all__).
    if name == "NativePlant":
        from gpsafe.sim.native import NativePlant

        return NativePlant
    if name == "plot":
        import importlib

        return importlib.import_module("gpsafe.sim.plot")
    raise AttributeError(f"module 'gpsafe.sim' has no attribute {name!r}")
