"""The Chapter 5 robot (5.26) as a library :class:`~gpsafe.scenario.Scenario`, with its methods.

The plant, the obstacle, the gain fault ``Θ = diag(0.7, 0.6)``, the horizon and what a seed varies
come from :func:`gpsafe.thesis.ch5.runs.robot_setup`; the box is the chapter's seed variation
(:func:`~gpsafe.thesis.ch5.runs.seed_variation`: the start position ± 0.1 m, the onset 2 ± 0.2 s),
so :func:`chapter_point` is the point of a chapter seed and ``draw_at(chapter_point(0, 0.0))`` the
chapter's main run (Figure 5.3). The controller learns of the fault at its onset (the chapter's
detection time: ``detection_delay`` 0). The data recipe (``collect``) is the chapter's: the nominal
HOCBF on the true plant without fault from the thesis start until a level turns negative, the
residuals with noise variance 0.5, the printed GP hyperparameters.

    gpsafe campaign out/robot --scenarios gpsafe.thesis.ch5.scenario:robot_scenario \\
        --methods gpsafe.thesis.ch5.scenario:haft_gp_hocbf gpsafe.thesis.ch5.scenario:gp_hocbf --seeds 100
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from gpsafe.scenario import Scenario

__all__ = [
    "ch5_ft_hocbf",
    "chapter_point",
    "gp_hocbf",
    "haft_gp_hocbf",
    "hocbf",
    "laft_gp_hocbf",
    "method",
    "robot_scenario",
    "robust_gp_hocbf",
]

#: the control period of the chapter's quick mode (its full mode: 0.01 s)
DT = 0.05


def _setup() -> Any:
    from gpsafe.thesis.ch5.runs import robot_setup

    return robot_setup()


def robot_scenario(dt: float = DT) -> Scenario:
    """The robot of Chapter 5 under its gain fault, with the chapter's seed variation as the box."""
    from gpsafe.thesis.ch5.runs import gain_fault

    setup = _setup()
    pm = setup.models
    jx, jy = (float(v) for v in setup.x0_jitter[:2])
    oj = float(setup.onset_jitter)
    space = {
        "dx1": (-jx, jx),
        "dx2": (-jy, jy),
        "onset": (setup.fault_onset - oj, setup.fault_onset + oj),
    }

    def realise(v: dict[str, float]) -> dict[str, Any]:
        x0 = np.asarray(pm.x0, dtype=float) + np.array([v["dx1"], v["dx2"], 0.0, 0.0])
        return {"x0": x0, "fault": gain_fault(setup, v["onset"])}

    op = pm.objective_params
    h = ca.substitute(pm.safety["obstacle"], op.symbols, ca.DM(op.vector()))  # the obstacle's centre, radius

    def reached(traj: Any) -> bool:
        """Within the chapter's 0.1 m of the target (0, 0) at the end and from then on."""
        t = traj.time_to_target([0.0, 0.0], setup.target_tol, states=["x1", "x2"], stay=True)
        return bool(np.isfinite(t))

    return Scenario(
        "ch5-robot",
        pm.nominal,
        pm.true,
        {"obstacle": h},
        setup.t_final,
        dt,
        pm.x0,
        space=space,
        realise=realise,
        goal=reached,
        detection_delay=setup.detection_delay,
        collect=collect,
        description=(
            "ch5-robot: the Chapter 5 robot (5.26) with Θ = diag(0.7, 0.6) from the onset, detected at "
            f"the onset; a seed varies the start position (± {jx:g} m) and the onset ({setup.fault_onset:g} "
            f"± {oj:g} s), as the chapter's seeds"
        ),
    )


def chapter_point(seed: int, jitter: float = 1.0, dt: float | None = None) -> dict[str, float]:
    """The point of :func:`robot_scenario`'s box of the chapter's seed ``seed``
    (:func:`~gpsafe.thesis.ch5.runs.seed_variation` with ``jitter`` and ``dt``; seed 0 with jitter 0:
    the thesis start and onset)."""
    from gpsafe.thesis.ch5.runs import seed_variation

    setup = _setup()
    x0, onset, _ = seed_variation(setup, seed, jitter, dt)
    d = np.asarray(x0, dtype=float) - np.asarray(setup.models.x0, dtype=float)
    return {"dx1": float(d[0]), "dx2": float(d[1]), "onset": float(onset)}


def collect(sc: Scenario, rng: np.random.Generator) -> dict[str, Any]:
    """The chapter's data and GPs (``{"h": residual GP, "drift": {state: GP}}``): the nominal HOCBF
    on the true plant (no fault) from the thesis start, measurement noise seeded from ``rng``."""
    from gpsafe.sim.native import NativePlant
    from gpsafe.thesis.ch5 import runs

    setup = _setup()
    st = runs.Settings(float(sc.dt), 200, (), ())
    seed = int(rng.integers(2**31 - 1))
    ds, drift = runs.collect_data(setup, NativePlant(setup.models.true), st, seed, setup.models.x0, "", None)
    return runs.fit_gps(setup, ds, drift)


def method(name: str, sc: Scenario, data: dict[str, Any] | None = None) -> Any:
    """The chapter's controller ``name`` (a registry name or a chapter variant) on the scenario's
    model, with the GPs ``data`` (:func:`collect`); its detection time is set per run by the scenario."""
    from gpsafe.thesis.ch5 import runs

    return runs.build(name, _setup(), data or {}, None)


def hocbf(sc: Scenario, data: Any = None) -> Any:
    """HOCBF (the nominal filter)."""
    return method("hocbf", sc, data)


def gp_hocbf(sc: Scenario, data: Any) -> Any:
    """GP-HOCBF."""
    return method("gp-hocbf", sc, data)


def ch5_ft_hocbf(sc: Scenario, data: Any = None) -> Any:
    """FT-HOCBF (the gain estimator and cone without the GP)."""
    return method("ch5-ft-hocbf", sc, data)


def robust_gp_hocbf(sc: Scenario, data: Any) -> Any:
    """Robust GP-HOCBF (the GP row at every vertex of the gain box)."""
    return method("robust-gp-hocbf", sc, data)


def haft_gp_hocbf(sc: Scenario, data: Any) -> Any:
    """HAFT-GP-HOCBF (the estimator from the high initial estimate)."""
    return method("haft-gp-hocbf", sc, data)


def laft_gp_hocbf(sc: Scenario, data: Any) -> Any:
    """LAFT-GP-HOCBF (the estimator from the low initial estimate)."""
    return method("laft-gp-hocbf", sc, data)
