"""A user's scenario for the campaign tests: the example's robot, its two filters, an FMU variant of
the same true plant, and controller factories that fail (for the error path)."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))

import certify_my_filter as ex

from gpsafe.scenario import Scenario


def scenario() -> Scenario:
    return ex.scenario()


@functools.cache
def _fmu() -> str:
    import tempfile

    from gpsafe.fmu import export_fmu

    out = Path(tempfile.mkdtemp(prefix="gpsafe-user-fmu-")) / "robot.fmu"
    return str(export_fmu(ex.robot, out))


def fmu_scenario() -> Scenario:
    """The same problem with the true plant as an FMU (the damping then fixed at its default 0, the
    rest of the space as in the native scenario)."""
    import dataclasses

    sc = ex.scenario()

    def realise(v):
        out = dict(sc.realise(v))  # type: ignore[misc]
        out.pop("params")
        return out

    return dataclasses.replace(
        sc,
        name="robot-fmu",
        plant=_fmu(),
        fmu_inputs=list(ex.robot.input_names),
        fmu_states=list(ex.robot.state_names),
        realise=realise,
    )


def nominal(sc):
    return ex.nominal(sc)


def fault_tolerant(sc):
    return ex.fault_tolerant(sc)


def broken(sc):
    raise ValueError("this controller factory fails on purpose")


def scenario_again() -> Scenario:
    """The same scenario under a second factory (two specs that a report would name alike)."""
    return ex.scenario()


def goal_scenario() -> Scenario:
    """The example with a goal: the run ends within 0.8 m of the target (9, 0) (seed 0 of the
    fault-tolerant filter does, seeds 1 and 2 do not)."""
    import dataclasses

    return dataclasses.replace(ex.scenario(), name="robot-goal", goal=reached_goal)


def reached_goal(traj) -> bool:
    x = traj.x[-1]
    return bool((x[0] - 9.0) ** 2 + x[1] ** 2 < 0.64)
