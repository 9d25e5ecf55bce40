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
4. **Claims** from the metrics of those runs (:func:`run_metrics`), never stored; each claim lists
   its open choices (:data:`OPEN_CHOICES`) and its verdict across a sweep of each (:func:`plan`: the
   fault size and the detection time in quick mode, also the class-K gains, the estimator gain and
   the drift error in full mode), run on the campaign engine (:mod:`gpsafe.thesis.ch5.family`: C++
   episodes, seed 0 without jitter, every trajectory saved, the verdicts recomputed from the files).

``--seeds N`` runs seeds 1..N on the campaign engine with ``--plant native`` (the sequential loop
otherwise); a seed's variation is :func:`seed_variation`.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.barriers import HOCBF
from gpsafe.control import SafeController, make
from gpsafe.control.composition.laws import Goal, linear_feedback
from gpsafe.faults import ActuatorFault
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import (
    ResidualDataset,
    ResidualTarget,
    measure_residuals,
    residuals_from_trajectory,
)
from gpsafe.sim import Trajectory, plot, simulate
from gpsafe.systems import ControlAffineSystem, PlantModels, acc_ch5, robot_ch5
from gpsafe.thesis.ch5 import presets
from gpsafe.thesis.common import (
    ScenarioRun,
    campaign_engine,
    pick,
    reached,
    run_methods,
    thin,
    true_plant,
)
from gpsafe.thesis.report import ChapterResult, Claim, RunConfig, SeedStat, atomic_write

TITLE = "Adaptive fault-tolerant GP-CBF/HOCBF under actuator gain faults (Figures 5.2–5.3)"

NOISE_STD = math.sqrt(0.5)  # noise variance 0.5 (Section 5.5.1; the robot uses "the same")
GP_HYPER = {"length_scale": 1.0, "signal_std": math.sqrt(2.0)}  # l = 1, σ_f² = 2
P_IGNORED = 1e8  # the length scale of a GP input the residual does not depend on (effectively ∞)

LABELS = {
    "cbf": "CBF",
    "gp-cbf": "GP-CBF",
    "ch5-ft-cbf": "FT-CBF",
    "robust-gp-cbf": "Robust GP-CBF",
    "haft-gp-cbf": "HAFT-GP-CBF",
    "laft-gp-cbf": "LAFT-GP-CBF",
    "hocbf": "HOCBF",
    "gp-hocbf": "GP-HOCBF",
    "ch5-ft-hocbf": "FT-HOCBF",
    "robust-gp-hocbf": "Robust GP-HOCBF",
    "haft-gp-hocbf": "HAFT-GP-HOCBF",
    "laft-gp-hocbf": "LAFT-GP-HOCBF",
}
ACC_METHODS = ["cbf", "gp-cbf", "ch5-ft-cbf", "robust-gp-cbf", "haft-gp-cbf", "laft-gp-cbf"]
ROBOT_METHODS = ["hocbf", "gp-hocbf", "ch5-ft-hocbf", "robust-gp-hocbf", "haft-gp-hocbf", "laft-gp-hocbf"]
#: the options SPEC asks for beside the printed methods: the estimator on ``f + μ`` (``-mu``: μ a GP
#: of the drift learned from the collection data) and the cone intersected with the θ bounds (``-bounds``)
VARIANTS = {
    f"{hl}aft-gp-{kind}-{opt}": (f"{hl}aft-gp-{kind}", opt)
    for hl in ("h", "l")
    for kind in ("cbf", "hocbf")
    for opt in ("mu", "bounds")
}
LABELS.update(
    {
        k: LABELS[base] + (" (f+μ)" if opt == "mu" else " (θ-bounds cone)")
        for k, (base, opt) in VARIANTS.items()
    }
)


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
    drift_states: tuple[int, ...] = ()
    gp_length_scale: Any = 1.0
    x0_jitter: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_tol: float = 0.1
    detection_delay: float = 0.0  # s: the estimator starts at onset + this (the thesis: at the onset)
    onset_jitter: float = 0.0  # s: half-width of a seed's fault-onset jitter

    @property
    def detection_time(self) -> float:
        return self.fault_onset + self.detection_delay

    @property
    def h(self) -> Any:
        return next(iter(self.models.safety.values()))

    @property
    def nominal_method(self) -> str:
        return self.methods[0]


#: class-K gains (linear, not printed in the thesis): α(h) = k h for the ACC, α_1 = α_2 = k s for the robot
ACC_GAIN, ROBOT_GAINS = 1.0, (1.0, 1.0)


#: ACC drift scenarios: the printed ``Δf`` (more drag than the nominal model: the true car is safer),
#: and the same magnitudes with the sign flipped (less drag: the uncertainty pushes toward the boundary)
ACC_DRIFTS = {"printed": {}, "push": {"df0": -0.6, "df1": -3.0, "df2": -2.0}}


def _drift_scaled(
    factory: Callable[..., PlantModels], overrides: dict[str, float], scale: float
) -> PlantModels:
    """``factory(**overrides)`` with every uncertain parameter (the drift error Δf) times ``scale``
    (0: the nominal drift is exact, the setting of Lemma 5.4.1)."""
    pm = factory(**overrides)
    if scale == 1.0:
        return pm
    if not (math.isfinite(scale) and scale >= 0):
        raise ValueError(f"drift_scale must be a finite number >= 0, got {scale!r}")
    nominal = set(pm.nominal.params.as_dict())
    unc = {k: scale * v for k, v in pm.true.params.as_dict().items() if k not in nominal}
    return factory(**{**overrides, **unc})


def _drift_name(drift: str, scale: float) -> str:
    """The suffix of the true model's name (the exported FMU is cached by name)."""
    parts = [] if drift == "printed" else [drift]
    if scale != 1.0:
        parts.append(f"d{scale:g}".replace(".", "p"))
    return "_".join(parts)


def acc_setup(gain: float = ACC_GAIN, drift: str = "printed", drift_scale: float = 1.0) -> PlantSetup:
    """ACC (5.25): ``u_ref = F_r(v)`` (the force that holds the speed), ``θ = 0.7`` from 6 s;
    ``drift`` one of :data:`ACC_DRIFTS`, ``drift_scale`` a factor on its Δf."""
    if drift not in ACC_DRIFTS:
        raise ValueError(f"drift must be one of {sorted(ACC_DRIFTS)}, got {drift!r}")
    pm = _drift_scaled(acc_ch5, ACC_DRIFTS[drift], float(drift_scale))
    suffix = _drift_name(drift, float(drift_scale))
    if suffix:  # its own name: the exported FMU of the true plant is cached by name
        pm = replace(pm, true=_renamed(pm.true, f"{pm.true.name}_{suffix}"))
    P = pm.nominal.params.as_dict()

    def drag(t: Any, x: Any) -> Any:  # generic arithmetic: also the compiled policy's reference
        v = x[1]
        return P["f0"] + P["f1"] * v + P["f2"] * v * v

    return PlantSetup(
        key="acc" if drift == "printed" else f"acc-{drift}",
        models=pm,
        t_final=20.0,
        gains=(float(gain),),
        psi=0.5,
        theta=np.array([0.7]),
        fault_onset=6.0,
        theta_bounds=(0.4, 1.0),
        eta=3.0,
        kappa=3.0,
        methods=[*ACC_METHODS, "haft-gp-cbf-mu", "laft-gp-cbf-mu", "laft-gp-cbf-bounds"],
        reference=drag,
        drift_states=(1,),
        # the GP ignores the position p (it enters neither f, h nor Δf; a GP on p would forget what
        # it learned as soon as the car drives past the collected positions): l = (∞, 1, 1)
        gp_length_scale=[P_IGNORED, 1.0, 1.0],
        x0_jitter=np.array([0.0, 1.0, 5.0]),
        onset_jitter=0.5,
    )


def _renamed(system: ControlAffineSystem, name: str) -> ControlAffineSystem:
    return ControlAffineSystem(
        system.x,
        system.u,
        system.f,
        system.g,
        system.params,
        u_bounds=system.u_bounds,
        state_names=system.state_names,
        input_names=system.input_names,
        name=name,
        x_region=system.x_region,
    )


def robot_setup(gains: tuple[float, float] = ROBOT_GAINS, drift_scale: float = 1.0) -> PlantSetup:
    """Mobile robot (5.26): ``u_ref = −K x`` with ``K = [[1,0,1,0],[0,1,0,1]]`` (printed transposed),
    the hybrid law ``sat(−K x)`` within 0.2 m of the target (``−K x`` alone cannot reach it under a
    constant drift), ``Θ = diag(0.7, 0.6)`` from 2 s; ``drift_scale`` a factor on the drift error."""
    pm = _drift_scaled(robot_ch5, {}, float(drift_scale))
    suffix = _drift_name("printed", float(drift_scale))
    if suffix:
        pm = replace(pm, true=_renamed(pm.true, f"{pm.true.name}_{suffix}"))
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
        methods=[*ROBOT_METHODS, "haft-gp-hocbf-mu", "laft-gp-hocbf-mu", "laft-gp-hocbf-bounds"],
        reference=linear_feedback(K),
        goal=Goal([0.0, 0.0], 0.2, K, states=[0, 1]),
        drift_states=(2, 3),
        x0_jitter=np.array([0.1, 0.1, 0.0, 0.0]),
        onset_jitter=0.2,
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
    """The method-specific options (GP, ψ, gain bounds, estimator gains, detection time) of a
    registered method."""
    kw: dict[str, Any] = {}
    if method not in ("cbf", "hocbf"):
        kw.update(gp=gp, psi=setup.psi)
    if method.startswith("robust-"):  # the worst case from the start: a robust filter needs no detection
        kw.update(theta_bounds=setup.theta_bounds, fault_time=None)
    if method.startswith(("ch5-ft-", "haft-", "laft-", "aft-")):
        kw.update(theta_bounds=setup.theta_bounds, eta=setup.eta, kappa=setup.kappa, fault_time=fault_time)
        kw["theta0"] = presets.theta0(method)
    if method.startswith("ch5-ft-"):
        kw.pop("gp"), kw.pop("psi")
    return kw


def build(key: str, setup: PlantSetup, gps: dict[str, Any], fault_time: float | None) -> SafeController:
    """One controller by registry name (or a :data:`VARIANTS` key) with this plant's settings;
    ``gps``: ``{"h": residual GP, "drift": {state index: GP}}``."""
    pm = setup.models
    method, opt = VARIANTS.get(key, (key, None))
    kw = {**common_options(setup), **method_options(method, setup, gps.get("h"), fault_time)}
    if opt == "mu":
        kw["drift"] = gps["drift"]
    elif opt == "bounds":
        kw["bound"] = "bounds"
    return make(method, pm.nominal, setup.h, **kw)


# ------------------------------------------------------------------------------------ pieces
@dataclass
class Settings:
    """Mode-dependent settings (quick vs full), recorded in ``choices``."""

    dt: float
    max_points: int
    sweep: tuple[float, ...]  # class-K gains k of the open-choice sweep (empty: not swept)
    sweep_scenarios: tuple[str, ...]  # the plants the open-choice sweeps run on


def settings(config: RunConfig) -> Settings:
    if config.quick:  # the printed-drift ACC never activates a barrier: swept in full mode only
        return Settings(0.05, 200, (), ("acc-push", "robot"))
    return Settings(0.01, 800, (0.25, 0.5, 1.0, 2.0, 4.0), ("acc", "acc-push", "robot"))


def seed_variation(
    setup: PlantSetup, seed: int, jitter: float = 1.0, dt: float | None = None
) -> tuple[np.ndarray, float, int]:
    """``(x0, fault onset, data noise seed)`` of ``seed``: with ``rng = default_rng([seed, 5])`` the
    initial state ``x0 + jitter·U(−1, 1)·x0_jitter`` and the onset ``t_F + jitter·U(−1, 1)·onset_jitter``,
    moved to the first control instant at or after it when ``dt`` is given (where the C++ episode's
    fault starts, so the Python loop and the campaign see the same fault); the data noise seed is
    ``seed`` (seed 0 without jitter is the main run)."""
    rng = np.random.default_rng([int(seed), 5])
    x0 = setup.models.x0 + jitter * rng.uniform(-1, 1, setup.x0_jitter.size) * setup.x0_jitter
    onset = setup.fault_onset + jitter * rng.uniform(-1, 1) * setup.onset_jitter
    if dt is not None:
        onset = max(0, math.ceil(onset / dt - 1e-9)) * dt
    return np.asarray(x0, dtype=float), float(onset), int(seed)


def _barrier(setup: PlantSetup) -> HOCBF:
    pm = setup.models
    return HOCBF(pm.nominal, setup.h, setup.gains, params=pm.objective_params, name="safe")


def collect_data(
    setup: PlantSetup, plant: Any, st: Settings, seed: int, x0: np.ndarray, run_id: str, path: Path | None
) -> tuple[ResidualDataset, dict[int, ResidualDataset]]:
    """The nominal filter on the true plant (no fault) until a level turns negative (or the horizon);
    the residual measurements (5.5)/(5.8) at the interval midpoints, noise variance 0.5; and, on
    the same samples, the drift residual of each state the uncertainty enters (for the ``f + μ``
    estimator, independent noise of the same variance)."""
    method = setup.nominal_method
    traj = simulate(
        plant,
        build(method, setup, {}, None),
        setup.t_final,
        st.dt,
        x0=x0,
        progress=False,
        config={"run_id": run_id, "scenario": f"{setup.key}-data", "method": method},
    )
    ds, drift = datasets_of(setup, traj, st, seed)
    ds.meta.update(run_id=run_id)
    if path is not None:
        atomic_write(path, ds.save)
        for i, d in drift.items():
            atomic_write(path.with_name(f"{path.stem}_drift_x{i}.npz"), d.save)
    return ds, drift


def datasets_of(
    setup: PlantSetup, traj: Trajectory, st: Settings, seed: int
) -> tuple[ResidualDataset, dict[int, ResidualDataset]]:
    """The measurements of a data-collection run (the Python loop's or the C++ episode's): the
    barrier residual with noise seed ``seed`` up to the first negative level, and the drift residual
    of each uncertain state on the same samples (``default_rng([seed, 5])``), each thinned to
    ``st.max_points``."""
    ds = residuals_from_trajectory(
        traj, ResidualTarget(_barrier(setup)), NOISE_STD, seed, stop_at_violation=True
    )
    n = int(ds.meta["n_samples"])  # intervals before thinning
    rng = np.random.default_rng([seed, 5])
    drift = {}
    for i in setup.drift_states:
        target = StateTarget(setup.models.nominal, i)
        d = measure_residuals(traj.x[: n + 1], traj.u[:n], np.diff(traj.t[: n + 1]), target, NOISE_STD, rng)
        drift[i] = thin(d, st.max_points)
    ds = thin(ds, st.max_points)
    ds.meta.update(plant=setup.key, seed=seed, noise_variance=NOISE_STD**2)
    return ds, drift


class StateTarget:
    """State ``x_i`` as the "level" of :func:`~gpsafe.learning.datasets.measure_residuals`: its
    measurement is the drift residual ``Δf_i`` = finite difference − nominal ``(f + g u)_i``."""

    def __init__(self, system: Any, index: int) -> None:
        self.name, self.index = f"drift_x{index}", index
        self._rhs = system.function("rhs")
        self._p = system.params.vector()

    def level(self, X: np.ndarray) -> np.ndarray:
        return np.atleast_2d(X)[:, self.index]

    def rate(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(X)
        U = np.asarray(U, dtype=float).reshape(len(X), -1)
        return np.asarray(self._rhs.map(len(X))(X.T, U.T, self._p))[self.index]


def fit_gps(setup: PlantSetup, ds: ResidualDataset, drift: dict[int, ResidualDataset]) -> dict[str, Any]:
    """The barrier-residual GP and the drift GPs, all with the printed hyperparameters (not optimised)."""
    ls = setup.gp_length_scale
    return {"h": fit_gp(ds, ls), "drift": {i: fit_gp(d, ls) for i, d in drift.items()}}


def fit_gp(ds: ResidualDataset, length_scale: Any = 1.0) -> GaussianProcess:
    """A residual GP with the printed hyperparameters (not optimised)."""
    hyper = {**GP_HYPER, "length_scale": length_scale}
    return GaussianProcess(**hyper, noise_std=NOISE_STD).fit(ds.X, ds.y)


def run_metrics(traj: Trajectory, setup: PlantSetup) -> dict[str, float]:
    """The numbers behind the claims, from one trajectory (also used by the tests on reloaded files)."""
    t = traj.t
    r = len(setup.gains)
    levels = np.column_stack([traj[f"diag.beta_{i}"] for i in range(r)])
    hcol = traj.group("true")[0]
    out: dict[str, float] = {
        "min_beta0": float(np.nanmin(levels[:, 0])),
        "min_beta": float(np.nanmin(levels)),
        "min_h_true": float(np.nanmin(traj[hcol])),
        "violation_time": traj.violation(hcol).first_time,
        "infeasible_steps": float(np.sum(traj["diag.feasible"] == 0.0)),
        "mean_margin": traj.mean_margin(hcol),
        "input_deviation": traj.input_deviation(),
    }
    if r > 1:
        out["min_beta1"] = float(np.nanmin(levels[:, 1]))
    m = setup.theta.size
    cols = ["diag.aft.theta_hat"] if m == 1 else [f"diag.aft.theta_hat[{i}]" for i in range(m)]
    if cols[0] in traj.columns:
        final = np.array([traj[c][-2] for c in cols])
        out["theta_error_final"] = float(np.linalg.norm(final - setup.theta))
        for i, v in enumerate(final):
            out[f"theta_hat_final{'' if m == 1 else i + 1}"] = float(v)
    if setup.key.startswith("acc"):
        out["mean_speed"] = float(np.trapezoid(traj["x.v"], t) / (t[-1] - t[0]))
        out["max_speed_after_fault"] = float(np.max(traj["x.v"][t >= setup.fault_onset]))
    else:
        dist = np.hypot(traj["x.x1"], traj["x.x2"])
        out["final_distance"] = float(dist[-1])
        out["time_to_target"] = traj.time_to_target(
            [0.0, 0.0], setup.target_tol, states=["x1", "x2"], stay=True
        )
        out["stalled"] = float(
            dist[-1] > setup.target_tol and np.hypot(traj["x.x3"][-1], traj["x.x4"][-1]) < 0.05
        )
    return out


def gain_fault(setup: PlantSetup, onset: float) -> ActuatorFault:
    """The plant's gain fault ``Θ`` from ``onset`` (the Python loop's; the scenario's too)."""
    return ActuatorFault(onset, gain=setup.theta, name=f"gain@{onset:g}")


def run_scenario(
    scenario: str,
    figure: str,
    setup: PlantSetup,
    gps: dict[str, Any],
    plant: Any,
    st: Settings,
    config: RunConfig,
    x0: np.ndarray,
    onset: float,
    outdir: Path | None,
    extra_meta: dict[str, Any] | None = None,
) -> ScenarioRun:
    """Every method of the plant under the gain fault ``Θ`` from ``onset`` (detection at the onset
    plus ``setup.detection_delay``)."""
    fault = gain_fault(setup, onset)
    t_fault = onset + setup.detection_delay
    return run_methods(
        scenario,
        figure,
        setup,
        {m: functools.partial(build, m, setup, gps, t_fault) for m in setup.methods},
        plant,
        setup.t_final,
        st.dt,
        config,
        x0,
        fault,
        outdir,
        lambda traj: run_metrics(traj, setup),
        {"alpha_gains": list(setup.gains), **(extra_meta or {})},
    )


# ------------------------------------------------------------------------------------ claims
def _h0(setup: PlantSetup) -> float:
    """``|h(x0)|``, the scale of the safety tolerance ("touches within tolerance" = within 1e-6 of it)."""
    import casadi as ca

    pm = setup.models
    p = ca.vertcat(pm.nominal.p, pm.objective_params.symbols)
    fn = ca.Function("h", [pm.nominal.x, p], [setup.h])
    return abs(float(fn(pm.x0, np.concatenate([pm.nominal.params.vector(), pm.objective_params.vector()]))))


def _safe(m: dict[str, float], tol: float) -> bool:
    return m["min_beta"] >= -tol and m["min_h_true"] >= -tol


def _pick(mets: dict[str, dict[str, float]], keys: list[str], methods: list[str]) -> dict[str, float]:
    return pick(mets, keys, methods, LABELS)


def _converged(m: dict[str, float], setup: PlantSetup, theta0: Any) -> bool:
    """The final estimate within 10 % of the initial error of the true gain."""
    e0 = float(np.linalg.norm(np.asarray(theta0, dtype=float) - setup.theta))
    return m["theta_error_final"] <= 0.1 * e0


def _theta0(method: str) -> Any:
    return presets.theta0(VARIANTS.get(method, (method, None))[0])


def claim_r51(run: ScenarioRun, cid: str = "R5.1", note: str = "") -> Claim:
    """Fig. 5.2: CBF, GP-CBF, FT-CBF violate; H/L-AFT-GP-CBF safe; H less conservative than
    Robust; ``θ̂ → 0.7``."""
    M, setup = run.metrics, run.setup
    tol = _h0(setup) * 1e-6
    why = []
    unsafe_ok = [m for m in ("cbf", "gp-cbf", "ch5-ft-cbf") if _safe(M[m], tol)]
    if unsafe_ok:
        why.append("did not violate: " + ", ".join(LABELS[m] for m in unsafe_ok))
    unsafe_aft = [m for m in ("haft-gp-cbf", "laft-gp-cbf") if not _safe(M[m], tol)]
    if unsafe_aft:
        why.append("violated: " + ", ".join(LABELS[m] for m in unsafe_aft))
    less = M["haft-gp-cbf"]["mean_margin"] < M["robust-gp-cbf"]["mean_margin"]
    if not less:
        why.append("HAFT-GP-CBF not less conservative than Robust GP-CBF (mean h)")
    conv = {m: _converged(M[m], setup, _theta0(m)) for m in ("haft-gp-cbf", "laft-gp-cbf")}
    if not all(conv.values()):
        why.append(
            "θ̂ did not converge to 0.7: "
            + ", ".join(
                f"{LABELS[m]} ends at {M[m]['theta_hat_final']:.3g}" for m, ok in conv.items() if not ok
            )
        )
    keys = [
        "min_h_true",
        "violation_time",
        "mean_margin",
        "input_deviation",
        "infeasible_steps",
        "theta_hat_final",
    ]
    measured = {
        **_pick(M, keys, list(M)),
        "HAFT less conservative than Robust (mean h)": less,
        "safety tolerance": tol,
    }
    ok = not unsafe_ok and not unsafe_aft and less and all(conv.values())
    claim = "CBF, GP-CBF, FT-CBF violate; H/L-AFT-GP-CBF safe; H less conservative than Robust; θ̂ → 0.7"
    return Claim(cid, "5.2", claim + note, measured, bool(ok), "; ".join(why) or "reproduced")


def claim_r52(run: ScenarioRun, cid: str = "R5.2", note: str = "") -> Claim:
    """Fig. 5.3: only H/L-AFT-GP-HOCBF reach the target safely; ``Θ̂ → (0.7, 0.6)`` from both starts."""
    M, setup = run.metrics, run.setup
    tol = _h0(setup) * 1e-6
    good = {m: _safe(M[m], tol) and reached(M[m]) for m in ROBOT_METHODS}
    why = []
    aft = ("haft-gp-hocbf", "laft-gp-hocbf")
    for m in aft:
        if not good[m]:
            state = "unsafe" if not _safe(M[m], tol) else ("stalled" if M[m]["stalled"] else "did not reach")
            why.append(f"{LABELS[m]} {state} (final distance {M[m]['final_distance']:.3g} m)")
    others = [m for m in ROBOT_METHODS if m not in aft and good[m]]
    if others:
        why.append("also reached safely: " + ", ".join(LABELS[m] for m in others))
    conv = {m: _converged(M[m], setup, _theta0(m)) for m in aft}
    if not all(conv.values()):
        why.append(
            "Θ̂ did not converge to (0.7, 0.6): "
            + ", ".join(
                f"{LABELS[m]} ends at ({M[m]['theta_hat_final1']:.3g}, {M[m]['theta_hat_final2']:.3g})"
                for m, ok in conv.items()
                if not ok
            )
        )
    keys = [
        "min_h_true",
        "min_beta1",
        "time_to_target",
        "final_distance",
        "stalled",
        "mean_margin",
        "infeasible_steps",
        "theta_hat_final1",
        "theta_hat_final2",
    ]
    ok = all(good[m] for m in aft) and not others and all(conv.values())
    claim = "only H/L-AFT-GP-HOCBF reach the target safely; Θ̂ → (0.7, 0.6) from both starts"
    return Claim(
        cid,
        "5.3",
        claim + note,
        {**_pick(M, keys, list(M)), "safety tolerance": tol},
        bool(ok),
        "; ".join(why) or "reproduced",
    )


# ------------------------------------------------------------------------------------ figures
def figure(run: ScenarioRun, path: Path) -> Path:
    """Panels like the thesis figure: ACC (a) speed with the leader speed v0, (b) h [m], (c) input
    [N] (with its box when the run records ``u_bounds``), (d) θ̂ [-] with the true θ; robot (a) path [m] with the obstacle, the target
    and the start, (b) β0 [m²], (c) β1 [m²/s], (d) u1, (e) u2 [N], (f) θ̂1, (g) θ̂2 [-] with the true
    values. One legend, one time range, axes squashed by a few samples clipped with a note."""
    trajs = {LABELS[m]: tr for m, tr in run.trajectories.items()}
    title = f"Figure {run.figure} ({run.scenario}) — gpsafe reproduction"
    onset = f"from t_F = {run.setup.fault_onset:g} s"
    if run.setup.key.startswith("acc"):
        fig, ax = plot.figure_grid(2, 2, title=title, figsize=(11, 8.2))
        v0 = run.setup.models.nominal.params.as_dict()["v0"]
        plot.draw_series(
            ax[0, 0],
            trajs,
            "x.v",
            ylabel="v [m/s]",
            title="(a) speed",
            hlines=[plot.HLine(v0, "leader speed v0", "k", ":", 1.2)],
        )
        plot.draw_levels(ax[0, 1], trajs, "diag.beta_0", ylabel="h [m]", title="(b) h(x)")
        plot.draw_inputs(ax[1, 0], trajs, "force", ylabel="u [N]", title="(c) input")
        plot.draw_series(
            ax[1, 1],
            trajs,
            "diag.aft.theta_hat",
            ylabel="θ̂ [-]",
            title="(d) gain estimate",
            hlines=[plot.HLine(float(run.setup.theta[0]), f"true θ {onset}", "k", "--", 1.2)],
            required=False,  # the methods without an estimator keep their styles
        )
    else:
        fig, ax = plot.figure_grid(4, 2, title=title, figsize=(11, 13))
        p = run.setup.models.objective_params.as_dict()
        plot.draw_paths(
            ax[0, 0],
            trajs,
            obstacles=[((p["cx"], p["cy"]), p["R"])],
            targets=[(0.0, 0.0)],
            start=True,
            xlabel="x1 [m]",
            ylabel="x2 [m]",
            title="(a) path",
        )
        plot.draw_levels(ax[0, 1], trajs, "diag.beta_0", ylabel="β0 [m²]", title="(b) β0 = h")
        plot.draw_levels(ax[1, 0], trajs, "diag.beta_1", ylabel="β1 [m²/s]", title="(c) β1")
        plot.draw_inputs(ax[1, 1], trajs, "u1", ylabel="u1 [N]", title="(d) u1")
        plot.draw_inputs(ax[2, 0], trajs, "u2", ylabel="u2 [N]", title="(e) u2")
        truth = (("k", "--"), ("gray", "--"))
        for i, (th, a) in enumerate(zip(run.setup.theta, (ax[2, 1], ax[3, 0]), strict=True)):
            color, ls = truth[i % 2]
            plot.draw_series(
                a,
                trajs,
                f"diag.aft.theta_hat[{i}]",
                ylabel=f"θ̂{i + 1} [-]",
                title=f"({'fg'[i]}) gain estimate θ̂{i + 1}",
                hlines=[plot.HLine(float(th), f"true θ{i + 1} {onset}", color, ls, 1.2)],
                required=False,
            )
        ax[3, 1].remove()
    plot.finish_figure(fig, xlim=plot.horizon(trajs))
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


# ------------------------------------------------------------------------------------ run
def _choices(st: Settings, config: RunConfig) -> list[str]:
    mode = "quick" if config.quick else "full"
    return [
        f"mode {mode}: control period dt = {st.dt} s (data sampled at the same dt), at most {st.max_points} "
        "training points (uniform thinning); thesis horizons not printed: 20 s for both plants",
        f"class-K functions (not printed): α(h) = {ACC_GAIN} h (ACC, r = 1), α1 = α2 = {ROBOT_GAINS[0]} s (robot), "
        "identical for every method"
        + (
            "; swept over k ∈ "
            + ", ".join(f"{g:g}" for g in st.sweep)
            + " (open-choice sweep rows of each claim)"
            if st.sweep
            else ""
        ),
        "open-choice sweeps (campaign engine, C++ episodes on the native plant, seed 0 without jitter, the "
        "printed methods, one choice at a time, plants "
        + ", ".join(st.sweep_scenarios)
        + "): "
        + "; ".join(f"{sw.label} ∈ {{{', '.join(map(str, sw.values))}}}" for sw in _plan(config, st)),
        "estimator (5.15)-(5.16): update on Θ̂ (the thesis writes Θ̃'), Θ̂ projected on the known bounds, Q = ∫ωᵀω "
        "(m × m), started at the detection time (= the fault onset) with x̂ = x, ω = 0, ϑ = e = 0, Q = 0; integrated "
        "over each control interval by 4 RK4 substeps with the previous command held and x interpolated linearly",
        "v_max = sqrt(φ) · ‖max(Θ̂(0) − θ_min, θ_max − Θ̂(0))‖ (Lemma 5.4.1 from the detection time); before the "
        "detection time every method uses the nominal gain (Θ = I, no cone)",
        "FT-CBF / FT-HOCBF (ref. [134], laws not printed): the same estimator and cone without the GP, from the high "
        "initial estimate; Robust GP-CBF/HOCBF: the GP row at every vertex of the gain box, from the start",
        "ACC: u_ref = F_r(v) (nominal drag), min ‖u − u_ref‖² (no clipping needed: F_r is inside the box); the GP "
        "of the barrier residual on (v, z) — an infinite length scale on p, which enters neither f, h nor Δf; "
        "robot: u_ref = −K x, K = [[1,0,1,0],[0,1,0,1]] (printed transposed), hybrid law sat(−K x) within 0.2 m",
        "ACC drift: the printed Δf = (0.6, 3, 2) adds drag, so the true car is safer than the nominal one (the "
        "claim 'CBF violates' cannot hold); R5.1p repeats the experiment with the sign flipped (Δf = −(0.6, 3, 2): "
        "the uncertainty pushes toward the boundary)",
        "variants beside the printed methods: '(f+μ)' = the estimator on f + μ(x) with a GP of the drift of each "
        "uncertain state (same data and hyperparameters), '(θ-bounds cone)' = the cone intersected with the θ bounds",
        "data: nominal filter on the true plant (no fault) until a level < 0 (or the horizon), measurements "
        "(5.5)/(5.8) at the interval midpoints (α_r cancels), noise variance 0.5 (both plants: 'the same "
        "measurement parameters'); SE kernel l = 1, σ_f² = 2, not optimised",
        "'safe' = every logged level and the true h ≥ −1e-6·|h(x0)|; 'conservative' = mean true h (time average); "
        "'θ̂ → θ' = final ‖Θ̂ − Θ‖ within 10 % of the initial error; 'reaches' = within 0.1 m of the target and "
        "stays; a stall = final distance > 0.1 m with speed < 0.05 m/s",
        "seeds (--seeds N, seeds 1..N): data noise seed s, with rng = default_rng([s, 5]) x0 jitter U(±1 m/s, ±5 m) "
        "on (v, z) (ACC) / U(±0.1 m) on the position (robot), fault onset jitter U(±0.5 s) (ACC) / U(±0.2 s) "
        "(robot); a violation = true h < 0 at some step; with --plant native on the campaign engine (C++ "
        "episodes, <out>/ch5/campaign), else the Python loop",
    ]


def _pipeline(
    setup: PlantSetup,
    st: Settings,
    config: RunConfig,
    plant: Any,
    seed: int,
    x0: np.ndarray,
    onset: float,
    outdir: Path | None,
    figure_id: str,
    methods: list[str] | None = None,
) -> tuple[ScenarioRun, ResidualDataset]:
    data_path = None if outdir is None else outdir.parent / "data" / f"{setup.key}.npz"
    ds, drift = collect_data(setup, plant, st, seed, x0, config.run_id, data_path)
    gps = fit_gps(setup, ds, drift)
    if methods is not None:
        setup = _with_methods(setup, methods)
    meta = {"seed": seed, "n_train": len(ds), "data_t_end": ds.meta.get("t_end")}
    run = run_scenario(setup.key, figure_id, setup, gps, plant, st, config, x0, onset, outdir, meta)
    return run, ds


def _with_methods(setup: PlantSetup, methods: list[str]) -> PlantSetup:
    return replace(setup, methods=list(methods))


def _setups(gain: float | None = None) -> list[tuple[PlantSetup, str]]:
    acc_gain = ACC_GAIN if gain is None else gain
    robot_gains = ROBOT_GAINS if gain is None else (gain, gain)
    return [
        (acc_setup(acc_gain), "5.2"),
        (acc_setup(acc_gain, "push"), "5.2"),
        (robot_setup(robot_gains), "5.3"),
    ]


#: every unprinted quantity each claim's verdict may depend on (an entry starting with a sweep's label
#: is that sweep's choice: the report lists the others as not swept)
OPEN_CHOICES = {
    "R5.1": [
        "class-K gain k (α1 = α2 = k)",
        "fault size (factor on the gain loss 1 − θ)",
        "detection delay after the onset [s] (thesis: detection at the onset)",
        "estimator and cone from (detection / t = 0): the chapter starts them at the detection; from t = 0 "
        "they act before the fault",
        "estimator gain (factor on η)",
        "drift error (factor on Δf), printed: more drag",
        "horizon 20 s",
        "control period dt",
    ],
    "R5.1p": [
        "class-K gain k (α1 = α2 = k)",
        "fault size (factor on the gain loss 1 − θ)",
        "detection delay after the onset [s] (thesis: detection at the onset)",
        "estimator and cone from (detection / t = 0): the chapter starts them at the detection; from t = 0 "
        "they act before the fault",
        "estimator gain (factor on η)",
        "drift error (factor on Δf), sign flipped",
        "horizon 20 s",
        "control period dt",
    ],
    "R5.2": [
        "class-K gain k (α1 = α2 = k)",
        "fault size (factor on the gain loss 1 − θ)",
        "detection delay after the onset [s] (thesis: detection at the onset)",
        "estimator and cone from (detection / t = 0): the chapter starts them at the detection; from t = 0 "
        "they act before the fault",
        "estimator gain (factor on η)",
        "drift error (factor on Δf), printed Δx",
        "hybrid-law radius 0.2 m",
        "horizon 20 s",
        "control period dt",
    ],
}

#: (claim id, claim function, scenario) of each claim row
CLAIMS = (("R5.1", claim_r51, "acc"), ("R5.1p", claim_r51, "acc-push"), ("R5.2", claim_r52, "robot"))
#: the methods each claim function reads
CLAIM_METHODS = {claim_r51: ACC_METHODS, claim_r52: ROBOT_METHODS}


def _claims(runs: dict[str, ScenarioRun]) -> list[Claim]:
    """The claim rows of the scenarios in ``runs`` (R5.1 printed ACC, R5.1p pushing drift, R5.2
    robot; a scenario whose run lacks a method the claim reads is left out), with their open choices."""
    push = " [drift sign flipped: pushes toward the boundary]"
    out = []
    for cid, fn, key in CLAIMS:
        run = runs.get(key)
        if run is None or any(m not in run.metrics for m in CLAIM_METHODS[fn]):
            continue
        claim = fn(run, cid, push if key == "acc-push" else "")
        claim.open_choices = list(OPEN_CHOICES[cid])
        out.append(claim)
    return out


claims_of = _claims


def run(config: RunConfig, sweep: Sequence[float] | None = None) -> ChapterResult:
    """Run the Chapter 5 experiments (see module doc) and return the claims, figures and files;
    ``sweep``: the class-K gains of the open-choice sweep (default: the mode's, :func:`settings`;
    ``()``: no class-K sweep). ``config.sweeps = False`` skips every open-choice sweep."""
    st = settings(config)
    if sweep is not None:
        st.sweep = tuple(float(g) for g in sweep)
    out = Path(config.outdir) / "ch5"
    traj_dir = out / "trajectories"
    t0 = time.perf_counter()
    result = ChapterResult("ch5", TITLE, [], choices=_choices(st, config))
    runs: dict[str, ScenarioRun] = {}
    for setup, fig in _setups():
        plant = true_plant(setup.models.true, config)
        x0, onset, data_seed = seed_variation(setup, 0, 0.0)  # the thesis x0 and onset
        r, ds = _pipeline(setup, st, config, plant, data_seed, x0, onset, traj_dir, fig)
        runs[setup.key] = r
        result.choices.append(
            f"{setup.key} data: {len(ds)} points, collection ended at t = {ds.meta.get('t_end'):.3g} s "
            f"({'a level turned negative' if ds.meta.get('stopped_at_violation') else 'horizon reached, no level negative'})"
        )
        if config.progress:
            print(f"[ch5] {setup.key}: {len(ds)} data points, {time.perf_counter() - t0:.0f} s")
    result.claims = _claims(runs)
    names = {"acc": "fig5_2_acc", "acc-push": "fig5_2_acc_push", "robot": "fig5_3_robot"}
    for key, r in runs.items():
        result.figures.append(figure(r, out / f"{names[key]}.png"))
        for method, p in r.paths.items():
            result.trajectories[f"{key}/{method}"] = p
    if config.sweeps:
        _open_choice_sweeps(config, st, result)
        if config.progress:
            print(f"[ch5] open-choice sweeps done, {time.perf_counter() - t0:.0f} s")
    if config.seeds > 0:
        result.seed_stats = _seed_stats(config, st)
    if config.progress:
        print(f"[ch5] done in {time.perf_counter() - t0:.0f} s")
    return result


#: the campaign family of this chapter (the layer above the experiments, loaded by name when the
#: open-choice sweeps or ``--seeds`` ask for it: experiments do not import the campaign package)
ENGINE = "gpsafe.thesis.ch5.family"


def _engine() -> Any:
    """:mod:`gpsafe.thesis.ch5.family`, or ``None`` without the campaign extra (dask, pyarrow)."""
    return campaign_engine(ENGINE)


def _plan(config: RunConfig, st: Settings) -> list[Any]:
    """The open-choice sweeps of this mode (:func:`gpsafe.thesis.ch5.family.plan`; empty without the engine)."""
    engine = _engine()
    return [] if engine is None else engine.plan(config.quick, st.sweep, st.sweep_scenarios)


def _open_choice_sweeps(config: RunConfig, st: Settings, result: ChapterResult) -> None:
    """Each claim's verdict across the open choices of :func:`_plan`, on the campaign engine (seed 0
    without jitter, every trajectory saved into ``<out>/ch5/open_choices``, the claims recomputed
    from the files); recorded as not run without the campaign extra."""
    engine = _engine()
    if engine is None:
        result.choices.append(
            "open-choice sweeps not run: the campaign engine is unavailable (dask, pyarrow)"
        )
        return
    sweeps = engine.sweep(
        Path(config.outdir) / "ch5" / "open_choices",
        engine.plan(config.quick, st.sweep, st.sweep_scenarios),
        {"dt": st.dt, "max_points": st.max_points},
        progress=print if config.progress else None,
    )
    for c in result.claims:
        c.sweeps += sweeps.get(c.id, [])


def _seed_stats(config: RunConfig, st: Settings) -> list[SeedStat]:
    """``--seeds N``: with ``--plant native`` on the campaign engine (C++ episodes on a Dask
    LocalCluster, rows streamed to ``<out>/ch5/campaign``, resumable) when dask and pyarrow are
    installed; otherwise (FMU plant, or no campaign extra) the sequential :func:`seed_study`."""
    engine = _engine() if config.plant == "native" else None
    if engine is not None:
        return engine.seed_stats(config, {"dt": st.dt, "max_points": st.max_points})
    return seed_study(config, st)


def seed_study(config: RunConfig, st: Settings) -> list[SeedStat]:
    """Repeat the pipeline over ``config.seeds`` seeds (:func:`seed_variation`: fresh data noise,
    jittered x0 and fault onset); count true-h violations per method (the Python loop on the
    chosen plant)."""
    counts: dict[tuple[str, str], list[int]] = {}
    for setup, fig in _setups():
        plant = true_plant(setup.models.true, config)
        for s in range(1, config.seeds + 1):
            x0, onset, data_seed = seed_variation(setup, s, dt=st.dt)
            r, _ = _pipeline(setup, st, config, plant, data_seed, x0, onset, None, fig)
            for method, m in r.metrics.items():
                c = counts.setdefault((r.scenario, method), [0, 0])
                c[0] += 1
                c[1] += int(m["min_h_true"] < 0)
    return [SeedStat(LABELS[m], sc, n, v, None) for (sc, m), (n, v) in counts.items()]
