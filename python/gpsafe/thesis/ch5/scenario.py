"""The Chapter 5 robot (5.26) and ACC (5.25) as library scenarios (:class:`~gpsafe.scenario.Scenario`),
with their methods.

The plant, the barrier, the gain fault (robot ``Θ = diag(0.7, 0.6)`` from 2 s, ACC ``θ = 0.7`` from
6 s), the horizon and what a seed varies come from :func:`gpsafe.thesis.ch5.runs.robot_setup` and
:func:`~gpsafe.thesis.ch5.runs.acc_setup`; the box is the chapter's seed variation
(:func:`~gpsafe.thesis.ch5.runs.seed_variation`: the robot's start position ± 0.1 m and onset
± 0.2 s, the ACC's speed ± 1 m/s, gap ± 5 m and onset ± 0.5 s), so :func:`chapter_point` is the
point of a chapter seed and ``draw_at(chapter_point(0, 0.0))`` the chapter's main run (Figures 5.3,
5.2). The controller learns of the fault at its onset (the chapter's detection time:
``detection_delay`` 0). The data recipe (``collect``) is the chapter's: the nominal filter (HOCBF,
CBF) on the true plant without fault from the thesis start until a level turns negative, the
residuals with noise variance 0.5, the printed GP hyperparameters. The method factories take either
scenario (the chapter's setup is the scenario's, by name).

    gpsafe campaign out/robot --scenarios gpsafe.thesis.ch5.scenario:robot_scenario \\
        --methods gpsafe.thesis.ch5.scenario:haft_gp_hocbf gpsafe.thesis.ch5.scenario:gp_hocbf --seeds 100
    gpsafe campaign out/acc --scenarios gpsafe.thesis.ch5.scenario:acc_scenario \\
        --methods gpsafe.thesis.ch5.scenario:haft_gp_cbf gpsafe.thesis.ch5.scenario:gp_cbf --seeds 100
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.scenario import Scenario
from gpsafe.thesis.common import method_factory

__all__ = [
    "acc_scenario",
    "cbf",
    "ch5_ft_cbf",
    "ch5_ft_hocbf",
    "chapter_point",
    "collect",
    "gp_cbf",
    "gp_hocbf",
    "haft_gp_cbf",
    "haft_gp_hocbf",
    "hocbf",
    "laft_gp_cbf",
    "laft_gp_hocbf",
    "method",
    "robot_scenario",
    "robust_gp_cbf",
    "robust_gp_hocbf",
]

#: the control period of the chapter's quick mode (its full mode: 0.01 s)
DT = 0.05
#: the scenario of each chapter setup (``robot_setup()``, ``acc_setup(drift=...)``): its name
ROBOT, ACC = "ch5-robot", "ch5-acc"


def _setup(name: str = ROBOT) -> Any:
    """The chapter's setup behind the scenario ``name`` (``ch5-robot``, ``ch5-acc``,
    ``ch5-acc-<drift>``)."""
    from gpsafe.thesis.ch5.runs import ACC_DRIFTS, acc_setup, robot_setup

    if name == ROBOT:
        return robot_setup()
    drift = "printed" if name == ACC else name.removeprefix(f"{ACC}-")
    if not name.startswith(ACC) or drift not in ACC_DRIFTS:
        raise ValueError(f"no Chapter 5 setup behind scenario {name!r} (ch5-robot, ch5-acc, ch5-acc-push)")
    return acc_setup(drift=drift)


def _jittered(setup: Any) -> list[int]:
    """The states a chapter seed moves (``x0_jitter > 0``)."""
    return [i for i, j in enumerate(setup.x0_jitter) if j > 0]


def _scenario(name: str, dt: float, goal: Any, description: str) -> Scenario:
    """The chapter's plant ``name`` under its gain fault, with the seed variation as the box:
    ``d<state>`` of each jittered state (± its jitter) and the onset ± its jitter."""
    from gpsafe.thesis.ch5.runs import gain_fault

    setup = _setup(name)
    pm = setup.models
    moved = _jittered(setup)
    names = [f"d{pm.nominal.state_names[i]}" for i in moved]
    oj = float(setup.onset_jitter)
    space = {
        k: (-float(setup.x0_jitter[i]), float(setup.x0_jitter[i])) for k, i in zip(names, moved, strict=True)
    }
    space["onset"] = (setup.fault_onset - oj, setup.fault_onset + oj)

    def realise(v: dict[str, float]) -> dict[str, Any]:
        x0 = np.asarray(pm.x0, dtype=float).copy()
        x0[moved] += [v[k] for k in names]
        return {"x0": x0, "fault": gain_fault(setup, v["onset"])}

    op = pm.objective_params
    (hname, h), *_ = pm.safety.items()  # the chapter's one barrier, its objective parameters at their values
    return Scenario(
        name,
        pm.nominal,
        pm.true,
        {hname: ca.substitute(h, op.symbols, ca.DM(op.vector()))},
        setup.t_final,
        dt,
        pm.x0,
        space=space,
        realise=realise,
        goal=goal,
        detection_delay=setup.detection_delay,
        collect=collect,
        description=description,
    )


def robot_scenario(dt: float = DT) -> Scenario:
    """The robot of Chapter 5 under its gain fault, with the chapter's seed variation as the box."""
    setup = _setup(ROBOT)

    def reached(traj: Any) -> bool:
        """Within the chapter's 0.1 m of the target (0, 0) at the end and from then on."""
        t = traj.time_to_target([0.0, 0.0], setup.target_tol, states=["x1", "x2"], stay=True)
        return bool(np.isfinite(t))

    jx = float(setup.x0_jitter[0])
    oj = float(setup.onset_jitter)
    return _scenario(
        ROBOT,
        dt,
        reached,
        "ch5-robot: the Chapter 5 robot (5.26) with Θ = diag(0.7, 0.6) from the onset, detected at "
        f"the onset; a seed varies the start position (± {jx:g} m) and the onset ({setup.fault_onset:g} "
        f"± {oj:g} s), as the chapter's seeds",
    )


def acc_scenario(drift: str = "printed", dt: float = DT) -> Scenario:
    """The ACC of Chapter 5 (5.25) under its gain fault ``θ = 0.7``, with the chapter's seed
    variation as the box (speed ± 1 m/s, gap ± 5 m, onset 6 ± 0.5 s); ``drift``: the chapter's
    drift case (``"printed"``, or ``"push"``: the printed Δf with its sign flipped). The chapter
    gives the ACC no goal."""
    from gpsafe.thesis.ch5.runs import ACC_DRIFTS

    if drift not in ACC_DRIFTS:
        raise ValueError(f"drift must be one of {sorted(ACC_DRIFTS)}, got {drift!r}")
    name = ACC if drift == "printed" else f"{ACC}-{drift}"
    setup = _setup(name)
    jit = ", ".join(
        f"{setup.models.nominal.state_names[i]} ± {setup.x0_jitter[i]:g}" for i in _jittered(setup)
    )
    return _scenario(
        name,
        dt,
        None,
        f"{name}: the Chapter 5 ACC (5.25), {drift} drift, θ = {float(setup.theta[0]):g} from the onset, "
        f"detected at the onset; a seed varies the start ({jit}) and the onset ({setup.fault_onset:g} "
        f"± {float(setup.onset_jitter):g} s), as the chapter's seeds",
    )


def chapter_point(
    seed: int, jitter: float = 1.0, dt: float | None = None, scenario: str = ROBOT
) -> dict[str, float]:
    """The point of the box of scenario ``scenario`` (default :func:`robot_scenario`'s) of the
    chapter's seed ``seed`` (:func:`~gpsafe.thesis.ch5.runs.seed_variation` with ``jitter`` and
    ``dt``; seed 0 with jitter 0: the thesis start and onset)."""
    from gpsafe.thesis.ch5.runs import seed_variation

    setup = _setup(scenario)
    x0, onset, _ = seed_variation(setup, seed, jitter, dt)
    d = np.asarray(x0, dtype=float) - np.asarray(setup.models.x0, dtype=float)
    names = setup.models.nominal.state_names
    return {**{f"d{names[i]}": float(d[i]) for i in _jittered(setup)}, "onset": float(onset)}


def collect(sc: Scenario, rng: np.random.Generator) -> dict[str, Any]:
    """The chapter's data and GPs (``{"h": residual GP, "drift": {state: GP}}``): the nominal filter
    (HOCBF for the robot, CBF for the ACC) on the true plant (no fault) from the thesis start,
    measurement noise seeded from ``rng``."""
    from gpsafe.sim.native import NativePlant
    from gpsafe.thesis.ch5 import runs

    setup = _setup(sc.name)
    st = runs.Settings(float(sc.dt), 200, (), ())
    seed = int(rng.integers(2**31 - 1))
    ds, drift = runs.collect_data(setup, NativePlant(setup.models.true), st, seed, setup.models.x0, "", None)
    return runs.fit_gps(setup, ds, drift)


def method(name: str, sc: Scenario, data: dict[str, Any] | None = None) -> Any:
    """The chapter's controller ``name`` (a registry name or a chapter variant) on the scenario's
    model, with the GPs ``data`` (:func:`collect`); its detection time is set per run by the scenario."""
    from gpsafe.thesis.ch5 import runs

    return runs.build(name, _setup(sc.name), data or {}, None)


def _factory(name: str, doc: str) -> Callable[..., Any]:
    return method_factory(method, name, doc, __name__)


hocbf = _factory("hocbf", "HOCBF (the nominal filter).")
gp_hocbf = _factory("gp-hocbf", "GP-HOCBF.")
ch5_ft_hocbf = _factory("ch5-ft-hocbf", "FT-HOCBF (the gain estimator and cone without the GP).")
robust_gp_hocbf = _factory("robust-gp-hocbf", "Robust GP-HOCBF (the GP row at every vertex of the gain box).")
haft_gp_hocbf = _factory("haft-gp-hocbf", "HAFT-GP-HOCBF (the estimator from the high initial estimate).")
laft_gp_hocbf = _factory("laft-gp-hocbf", "LAFT-GP-HOCBF (the estimator from the low initial estimate).")
cbf = _factory("cbf", "CBF (the ACC's nominal filter).")
gp_cbf = _factory("gp-cbf", "GP-CBF.")
ch5_ft_cbf = _factory("ch5-ft-cbf", "FT-CBF (the gain estimator and cone without the GP).")
robust_gp_cbf = _factory("robust-gp-cbf", "Robust GP-CBF (the GP row at both ends of the gain interval).")
haft_gp_cbf = _factory("haft-gp-cbf", "HAFT-GP-CBF (the estimator from the high initial estimate).")
laft_gp_cbf = _factory("laft-gp-cbf", "LAFT-GP-CBF (the estimator from the low initial estimate).")
