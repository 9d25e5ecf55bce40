"""Chapter 5 reproduction: Figures 5.2–5.3 and claims R5.1–R5.2 (safety under actuator gain faults).

Pipeline per plant (ACC (5.25), robot (5.26)):

1. **Data** — the nominal filter (CBF for the ACC, HOCBF for the robot) runs on the *true* plant
   (no fault) until a barrier level turns negative (or the horizon ends); the residual measurements
   (5.5)/(5.8) are taken at the interval midpoints with noise variance 0.5, saved with the run
   (``ch5/data/<plant>.npz``).
2. **GP** of the barrier residual with the printed hyperparameters (SE, ``l = 1``, ``σ_f² = 2``).
3. **Runs** of every method on the true plant (bundled FMU by default, ``config.plant="native"`` for
   CVODE) with the gain fault ``Θ`` from ``t_F`` (ACC ``θ = 0.7`` at 6 s, robot ``(0.7, 0.6)`` at 2 s),
   the detection time = the onset.
4. **Claims** from the metrics of those runs (:func:`run_metrics`), never stored; the class-K gain
   sweep repeats the runs for a few gains and reports each verdict.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpsafe.control import SafeController, make
from gpsafe.control.laws import Goal, linear_feedback
from gpsafe.systems import PlantModels, acc_ch5, robot_ch5

TITLE = "Adaptive fault-tolerant GP-CBF/HOCBF under actuator gain faults (Figures 5.2–5.3)"

NOISE_STD = math.sqrt(0.5)  # noise variance 0.5 (Section 5.5.1; the robot uses "the same")
GP_HYPER = {"length_scale": 1.0, "signal_std": math.sqrt(2.0)}  # l = 1, σ_f² = 2

LABELS = {
    "cbf": "CBF",
    "gp-cbf": "GP-CBF",
    "ft-cbf": "FT-CBF",
    "robust-gp-cbf": "Robust GP-CBF",
    "haft-gp-cbf": "HAFT-GP-CBF",
    "laft-gp-cbf": "LAFT-GP-CBF",
    "hocbf": "HOCBF",
    "gp-hocbf": "GP-HOCBF",
    "ft-hocbf": "FT-HOCBF",
    "robust-gp-hocbf": "Robust GP-HOCBF",
    "haft-gp-hocbf": "HAFT-GP-HOCBF",
    "laft-gp-hocbf": "LAFT-GP-HOCBF",
}
ACC_METHODS = ["cbf", "gp-cbf", "ft-cbf", "robust-gp-cbf", "haft-gp-cbf", "laft-gp-cbf"]
ROBOT_METHODS = ["hocbf", "gp-hocbf", "ft-hocbf", "robust-gp-hocbf", "haft-gp-hocbf", "laft-gp-hocbf"]


@dataclass
class PlantSetup:
    """Everything the thesis fixes (or we chose) for one plant of Section 5.5."""

    key: str
    models: PlantModels
    t_final: float
    gains: tuple[float, ...]
    psi: float
    theta: np.ndarray
    fault_onset: float
    theta_bounds: tuple[float, float]
    eta: float
    kappa: float
    methods: list[str]
    reference: Callable[[Any, Any], Any]
    goal: Goal | None = None
    x0_jitter: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_tol: float = 0.1

    @property
    def h(self) -> Any:
        return next(iter(self.models.safety.values()))

    @property
    def nominal_method(self) -> str:
        return self.methods[0]


#: class-K gains (linear, not printed in the thesis): α(h) = k h for the ACC, α_1 = α_2 = k s for the robot
ACC_GAIN, ROBOT_GAINS = 1.0, (1.0, 1.0)


def acc_setup(gain: float = ACC_GAIN) -> PlantSetup:
    """ACC (5.25): ``u_ref = F_r(v)`` (the force that holds the speed), ``θ = 0.7`` from 6 s."""
    pm = acc_ch5()
    P = pm.nominal.params.as_dict()

    def drag(t: Any, x: Any) -> Any:  # generic arithmetic: also the compiled policy's reference
        v = x[1]
        return P["f0"] + P["f1"] * v + P["f2"] * v * v

    return PlantSetup(
        key="acc",
        models=pm,
        t_final=20.0,
        gains=(float(gain),),
        psi=0.5,
        theta=np.array([0.7]),
        fault_onset=6.0,
        theta_bounds=(0.4, 1.0),
        eta=3.0,
        kappa=3.0,
        methods=list(ACC_METHODS),
        reference=drag,
        x0_jitter=np.array([0.0, 1.0, 5.0]),
    )


def robot_setup(gains: tuple[float, float] = ROBOT_GAINS) -> PlantSetup:
    """Mobile robot (5.26): ``u_ref = −K x`` with ``K = [[1,0,1,0],[0,1,0,1]]`` (printed transposed),
    the hybrid law ``sat(−K x)`` within 0.2 m of the target (``−K x`` alone cannot reach it under a
    constant drift), ``Θ = diag(0.7, 0.6)`` from 2 s."""
    pm = robot_ch5()
    K = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    return PlantSetup(
        key="robot",
        models=pm,
        t_final=20.0,
        gains=tuple(float(g) for g in gains),
        psi=0.1,
        theta=np.array([0.7, 0.6]),
        fault_onset=2.0,
        theta_bounds=(0.35, 1.0),
        eta=10.0,
        kappa=1.0,
        methods=list(ROBOT_METHODS),
        reference=linear_feedback(K),
        goal=Goal([0.0, 0.0], 0.2, K, states=[0, 1]),
        x0_jitter=np.array([0.1, 0.1, 0.0, 0.0]),
    )


def common_options(setup: PlantSetup) -> dict[str, Any]:
    """Options every method of this plant shares (class-K gains, parameters, reference, goal)."""
    return dict(
        alphas=setup.gains,
        params=setup.models.objective_params,
        reference=setup.reference,
        goal=setup.goal,
    )


def method_options(method: str, setup: PlantSetup, gp: Any, fault_time: float | None) -> dict[str, Any]:
    """The method-specific options (GP, ψ, gain bounds, estimator gains, detection time)."""
    kw: dict[str, Any] = {}
    if method not in ("cbf", "hocbf"):
        kw.update(gp=gp, psi=setup.psi)
    if method.startswith("robust-"):  # the worst case from the start: a robust filter needs no detection
        kw.update(theta_bounds=setup.theta_bounds, fault_time=None)
    if method.startswith(("ft-", "haft-", "laft-", "aft-")):
        kw.update(theta_bounds=setup.theta_bounds, eta=setup.eta, kappa=setup.kappa, fault_time=fault_time)
    if method.startswith("ft-"):
        kw.pop("gp"), kw.pop("psi")
    return kw


def build(method: str, setup: PlantSetup, gp: Any, fault_time: float | None, **extra: Any) -> SafeController:
    """One controller by registry name with this plant's settings."""
    pm = setup.models
    kw = {**common_options(setup), **method_options(method, setup, gp, fault_time), **extra}
    return make(method, pm.nominal, setup.h, **kw)
