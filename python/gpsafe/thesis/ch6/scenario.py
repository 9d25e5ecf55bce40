"""The Chapter 6 ACC (6.32) and robot (6.34) as library scenarios (:class:`~gpsafe.scenario.Scenario`),
with the chapter's methods.

**ACC** (:func:`acc_scenario`). The plant, the safe distance, the uncertainty intervals, the fault's
shape (``A cos t``, ``A`` up to the thesis's ``du_max = 800 N``) and the controller
(``make("ch6-nominal", ...)`` as the chapter builds it: α = (1, 1), the nominal CLF-QP reference)
come from :func:`gpsafe.thesis.ch6.runs.acc_setup`. What varies is a box, for worst-case search and
rare-event estimates (``gpsafe falsify gpsafe.thesis.ch6.scenario:acc_scenario
gpsafe.thesis.ch6.scenario:nominal``):

* ``v`` in 20 ± 0.5 m/s (the chapter's x0 jitter), ``z`` in [25, 45] m: a gap closer than the
  chapter's 100 m, so the encounter with the leader happens within a 15 s horizon (0.05 s period)
  and an episode stays cheap;
* the true mass and drag offsets ``dm, df0, df1, df2`` in the chapter's one-sided intervals;
* the fault onset in [0, 12] s and the bias amplitude ``A`` in [0, 800] N of ``A cos t``.

**Robot** (:func:`robot_scenario`): the chapter's Figure 6.4 run (``fault=False``) or Figure 6.5 run
(``fault=True``: the bias ``(0.2 cos t, 0.2 sin t)`` from the onset, the FT terms switched on at the
onset: ``detection_delay`` 0). Plant, obstacle, reference, hybrid law, horizon and bias come from
:func:`~gpsafe.thesis.ch6.runs.robot_setup`; the box is the chapter's seed variation
(:func:`~gpsafe.thesis.ch6.runs.seed_variation`: the start position ± 0.1 m, the onset 1 ± 0.2 s),
so :func:`chapter_point` is the point of a chapter seed and ``draw_at(chapter_point(0, 0.0))`` the
chapter's main run. The data recipe (``collect``) is the chapter's: the nominal HOCBF on the true
plant without fault from the thesis start until a level turns negative, the measurements with noise
variance 0.25, the three GPs with the printed hyperparameters.

The method factories (:func:`method`, ``egpbarrier``, ``ft_egpbarrier``, …) build
:func:`~gpsafe.thesis.ch6.runs.build`'s controller of the scenario's plant (by the scenario's name):

    gpsafe campaign out/robot6 --scenarios gpsafe.thesis.ch6.scenario:robot_scenario \\
        --methods gpsafe.thesis.ch6.scenario:ft_egpbarrier gpsafe.thesis.ch6.scenario:ch6_ft_robust --seeds 100
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.faults import ActuatorFault
from gpsafe.scenario import Scenario
from gpsafe.thesis.common import method_factory

__all__ = [
    "acc_scenario",
    "ch6_ft_robust",
    "ch6_nominal",
    "ch6_robust",
    "chapter_point",
    "collect",
    "egpbarrier",
    "egpbarrier_joint",
    "ft_egpbarrier",
    "ft_egpbarrier_joint",
    "gp_adp_h",
    "gp_adp_l",
    "gp_sk",
    "method",
    "nominal",
    "robot_scenario",
]

#: the control period of the chapter's quick mode (its full mode: 0.01 s)
DT = 0.02
#: the names of the robot scenarios (without, with the bias fault)
ROBOT, ROBOT_FAULT = "ch6-robot", "ch6-robot-fault"


@functools.cache
def _setup() -> Any:
    from gpsafe.thesis.ch6.runs import acc_setup

    return acc_setup("nominal")


@functools.cache
def _robot_setup() -> Any:
    from gpsafe.thesis.ch6.runs import robot_setup

    return robot_setup()


def _setup_of(sc: Scenario) -> Any:
    """The chapter's setup behind a scenario of this module (by its name)."""
    if sc.name in (ROBOT, ROBOT_FAULT):
        return _robot_setup()
    if sc.name == "ch6-acc":
        return _setup()
    raise ValueError(f"no Chapter 6 setup behind scenario {sc.name!r} (ch6-acc, {ROBOT}, {ROBOT_FAULT})")


def acc_scenario() -> Scenario:
    """The ACC of Chapter 6 with the box of what varies (module doc)."""
    setup = _setup()
    pm = setup.models
    dist = float(pm.objective_params.as_dict()["D"])
    space: dict[str, tuple[float, float]] = {
        "v": (19.5, 20.5),
        "z": (25.0, 45.0),
        **{k: (float(a), float(b)) for k, (a, b) in setup.intervals.items()},
        "onset": (0.0, 12.0),
        "amp": (0.0, float(setup.du_max)),
    }

    def realise(v: dict[str, float]) -> dict[str, Any]:
        amp = v["amp"]
        return {
            "x0": [v["v"], v["z"]],
            "params": {k: v[k] for k in setup.intervals},
            "fault": ActuatorFault(v["onset"], bias=lambda t: np.array([amp * np.cos(t)])),
        }

    def distance(x: np.ndarray) -> float:
        return float(x[1]) - dist

    return Scenario(
        "ch6-acc",
        pm.nominal,
        pm.true,
        {"distance": distance},
        15.0,
        0.05,
        [20.0, 35.0],
        space=space,
        realise=realise,
        description=(
            "ch6-acc: the Chapter 6 ACC; a point varies the speed (20 ± 0.5 m/s) and gap ([25, 45] m), "
            "the true mass and drag offsets in the chapter's intervals, the onset ([0, 12] s) and "
            "amplitude ([0, 800] N) of the bias A cos t"
        ),
    )


def nominal(sc: Scenario) -> Any:
    """``make("ch6-nominal", ...)`` as Chapter 6 builds it (α = (1, 1), nominal CLF-QP reference)."""
    from gpsafe.control import make
    from gpsafe.thesis.ch6.runs import _common

    setup = _setup()
    return make(
        "ch6-nominal", setup.models.nominal, setup.h, **{**_common(setup, None), "cone_diagnostics": False}
    )


def robot_scenario(fault: bool = True, dt: float = DT) -> Scenario:
    """The robot of Chapter 6, with (``fault``: Figure 6.5) or without (Figure 6.4) the bias fault,
    the chapter's seed variation as the box (module doc); ``dt`` the control period."""
    from gpsafe.thesis.ch6.runs import ONSET_JITTER, bias_fault

    setup = _robot_setup()
    pm = setup.models
    jx, jy = (float(v) for v in setup.x0_jitter[:2])
    oj = ONSET_JITTER[setup.key]
    space = {"dx1": (-jx, jx), "dx2": (-jy, jy)}
    if fault:
        space["onset"] = (setup.fault_onset - oj, setup.fault_onset + oj)

    def realise(v: dict[str, float]) -> dict[str, Any]:
        x0 = np.asarray(pm.x0, dtype=float) + np.array([v["dx1"], v["dx2"], 0.0, 0.0])
        return {"x0": x0, "fault": bias_fault(setup, v["onset"]) if fault else None}

    op = pm.objective_params
    h = ca.substitute(pm.safety["obstacle"], op.symbols, ca.DM(op.vector()))  # the obstacle's centre, radius

    def reached(traj: Any) -> bool:
        """Within the chapter's 0.1 m of the target (0, 0) at the end and from then on."""
        t = traj.time_to_target([0.0, 0.0], setup.target_tol, states=["x1", "x2"], stay=True)
        return bool(np.isfinite(t))

    what = (
        f"the bias (0.2 cos t, 0.2 sin t) from the onset ({setup.fault_onset:g} ± {oj:g} s), the FT terms "
        "from the onset"
        if fault
        else "no fault"
    )
    return Scenario(
        ROBOT_FAULT if fault else ROBOT,
        pm.nominal,
        pm.true,
        {"obstacle": h},
        setup.t_final,
        dt,
        pm.x0,
        space=space,
        realise=realise,
        goal=reached,
        detection_delay=0.0 if fault else None,
        collect=collect,
        description=(
            f"{ROBOT_FAULT if fault else ROBOT}: the Chapter 6 robot (6.34), {what}; a seed varies the "
            f"start position (± {jx:g} m){' and the onset' if fault else ''}, as the chapter's seeds"
        ),
    )


def chapter_point(seed: int, jitter: float = 1.0, fault: bool = True) -> dict[str, float]:
    """The point of :func:`robot_scenario`'s box of the chapter's seed ``seed``
    (:func:`~gpsafe.thesis.ch6.runs.seed_variation` with ``jitter``; seed 0 with jitter 0: the
    thesis start and onset)."""
    from gpsafe.thesis.ch6.runs import seed_variation

    setup = _robot_setup()
    x0, onset, _ = seed_variation(setup, seed, jitter)
    d = np.asarray(x0, dtype=float) - np.asarray(setup.models.x0, dtype=float)
    return {"dx1": float(d[0]), "dx2": float(d[1]), **({"onset": float(onset)} if fault else {})}


def collect(sc: Scenario, rng: np.random.Generator) -> dict[str, Any]:
    """The chapter's data and GPs (``{"compound", "sk", "adp"}``: :func:`~gpsafe.thesis.ch6.runs.fit_gps`):
    the nominal HOCBF on the true plant (no fault) from the thesis start, measurement noise seeded
    from ``rng``, at most the quick mode's 300 points."""
    from gpsafe.sim.native import NativePlant
    from gpsafe.thesis.ch6 import runs

    setup = _setup_of(sc)
    st = runs.Settings(float(sc.dt), 300, [], [])
    seed = int(rng.integers(2**31 - 1))
    ds, _ = runs.collect_data(setup, NativePlant(setup.models.true), st, seed, setup.models.x0, "", None)
    return runs.fit_gps(setup, ds)


def method(name: str, sc: Scenario, data: dict[str, Any] | None = None) -> Any:
    """The chapter's controller ``name`` (a Chapter 6 registry name) on the scenario's plant, with
    the GPs ``data`` (:func:`collect`); its detection time is set per run by the scenario."""
    from gpsafe.thesis.ch6 import runs

    return runs.build(name, _setup_of(sc), data or {}, None)


def _factory(name: str, doc: str) -> Callable[..., Any]:
    return method_factory(method, name, doc, __name__)


ch6_nominal = _factory("ch6-nominal", "Nominal HOCBF (the chapter's build, with its cone diagnostics).")
egpbarrier = _factory("egpbarrier", "EGPBarrier (the compound GP, the thesis bound ψ_f σ_f + ψ_g |σ_g u|).")
egpbarrier_joint = _factory("egpbarrier-joint", "EGPBarrier with the joint bound ψ ‖Σ^{1/2} [1; u]‖.")
ch6_robust = _factory("ch6-robust", "Robust (one row per vertex of the uncertainty box).")
gp_sk = _factory("gp-sk", "GP-SK (one SE GP on the state).")
gp_adp_l = _factory("gp-adp-l", "GP-ADP(L) (the affine-dot-product GP, the low ψ).")
gp_adp_h = _factory("gp-adp-h", "GP-ADP(H) (the affine-dot-product GP, the high ψ).")
ft_egpbarrier = _factory(
    "ft-egpbarrier", "FT-EGPBarrier (EGPBarrier with the fault terms from the detection time)."
)
ft_egpbarrier_joint = _factory("ft-egpbarrier-joint", "FT-EGPBarrier with the joint bound.")
ch6_ft_robust = _factory("ch6-ft-robust", "FT-Robust (Robust with the fault terms from the detection time).")
