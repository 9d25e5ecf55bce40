"""One group of tasks on a worker: data collection, GP fit, then every task's C++ episode.

What a **seed** varies (as in :func:`gpsafe.experiments.ch6.seed_study`): with
``rng = numpy.random.default_rng([seed, 6])`` the initial state ``x0 + U(−1, 1)·jitter``
(ACC ±0.5 m/s, ±2 m; robot ±0.1 m on the position) and the fault onset ``t_F + U(−1, 1)·j``
(ACC ±0.5 s, robot ±0.2 s); the data noise seed is ``1000 + seed``. Nothing reads global random
state, so a task's row depends only on its spec.

Every episode runs in the C++ core (CVODE plant, compiled policy, GP posteriors from the GP core),
the data-collection run included (the nominal HOCBF filter with the nominal reference). Per worker
process, each (plant, method, reference, class-K gains) policy is built and compiled **once**:
the policy does not depend on the seed — the GP data are read from the GPs handed to the episode
(the seed's refitted GPs, in the order of ``ctrl.gps``) and the fault detection time is the
``setting.fault_time`` entry of the policy's state (``ctrl.episode_s0``). The fault model
``u + bias(t)`` for ``t ≥ t_F`` is a CasADi Function applied by the episode at the control
instants (zero-order hold), so it starts at the first control instant ``≥ t_F``; it is compiled
once per onset instant on the control grid.
"""

from __future__ import annotations

import math
import os
import re
import socket
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.campaign.spec import canonical_json, is_user_plant, load_user_setup, scenario_info
from gpsafe.experiments import ch6

__all__ = ["METHODS", "build_controller", "run_group", "seed_variation"]

#: methods a campaign can run (the Chapter 6 registry names)
METHODS: tuple[str, ...] = tuple(ch6.LABELS)
#: fault onset jitter per plant (half-width, s), as in ch6.seed_study
ONSET_JITTER = {"acc": 0.5, "robot": 0.2}
#: ACC "time to target": |v − v_d| ≤ this [m/s] (v_d = 24 m/s) from then on
ACC_SPEED_TOL = 0.5
ACC_SPEED = 24.0

_SETUPS: dict[tuple[str, str], ch6.PlantSetup] = {}
_PLANTS: dict[str, Any] = {}
_POLICIES: dict[tuple[Any, ...], _Policy] = {}
_FAULTS: dict[tuple[Any, ...], Any] = {}


def clear_caches() -> None:
    """Forget this process's built controllers, compiled functions and plants (tests)."""
    _SETUPS.clear()
    _PLANTS.clear()
    _POLICIES.clear()
    _FAULTS.clear()


def setup_for(plant: str, options: Mapping[str, Any]) -> ch6.PlantSetup:
    if is_user_plant(plant):
        if plant not in _SETUPS:
            _SETUPS[plant] = load_user_setup(plant)
        return _SETUPS[plant]
    ref = str(options.get("acc_reference", "gp")) if plant == "acc" else "-"
    clip = bool(options.get("u_ref_clip", False)) and plant == "robot"  # the ACC reference is a CLF-QP
    key = (plant, ref, clip)
    if key not in _SETUPS:
        _SETUPS[key] = ch6.acc_setup(ref) if plant == "acc" else ch6.robot_setup(clip_reference=clip)
    return _SETUPS[key]


def _native_plant(setup: ch6.PlantSetup) -> Any:
    if setup.key not in _PLANTS:
        from gpsafe.sim.native import NativePlant

        _PLANTS[setup.key] = NativePlant(setup.models.true)
    return _PLANTS[setup.key]


def seed_variation(setup: ch6.PlantSetup, seed: int, jitter: float = 1.0) -> tuple[np.ndarray, float, int]:
    """``(x0, fault onset, data noise seed)`` of ``seed`` (see the module doc); ``jitter`` scales
    the x0 and onset jitter (option ``seed_jitter``; 0: the thesis x0 and onset)."""
    rng = np.random.default_rng([int(seed), 6])
    x0 = setup.models.x0 + jitter * rng.uniform(-1, 1, setup.x0_jitter.size) * setup.x0_jitter
    onset = setup.fault_onset + jitter * rng.uniform(-1, 1) * ONSET_JITTER.get(setup.key, 0.0)
    return np.asarray(x0, dtype=float), float(onset), 1000 + int(seed)


# ------------------------------------------------------------------------------------ controllers
def _barrier(setup: ch6.PlantSetup, alphas: Sequence[float]) -> Any:
    from gpsafe.barriers import HOCBF

    pm = setup.models
    return HOCBF(pm.nominal, setup.h, tuple(alphas), params=pm.objective_params, name="safe")


def _common(setup: ch6.PlantSetup, gps: Mapping[str, Any] | None, alphas: Sequence[float]) -> dict[str, Any]:
    return dict(
        alphas=tuple(alphas),
        params=setup.models.objective_params,
        reference=setup.reference(dict(gps) if gps else None),
        goal=setup.goal,
        cone_diagnostics=True,  # as ch6.build (Python-step diagnostics only; same program name)
    )


def build_controller(
    method: str,
    setup: ch6.PlantSetup,
    gps: Mapping[str, Any] | None,
    fault_time: float | None,
    alphas: Sequence[float] = ch6.ALPHA_GAINS,
) -> Any:
    """:func:`gpsafe.experiments.ch6.build` with the class-K gains as an option (same controller
    for the default gains); ``method="collect"``: the data-collection filter (nominal reference)."""
    from gpsafe.control import make

    pm = setup.models
    if method == "collect":
        return make("ch6-nominal", pm.nominal, setup.h, **_common(setup, None, alphas))
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    gps = dict(gps or {})
    ft = dict(du_max=setup.du_max, fault_time=fault_time)
    egp = dict(gp=gps.get("compound"), psi_f=setup.psi_f, psi_g=setup.psi_g)
    extra: dict[str, dict[str, Any]] = {
        "ch6-nominal": {},
        "egpbarrier": egp,
        "egpbarrier-joint": egp,
        "ft-egpbarrier": {**egp, **ft},
        "ft-egpbarrier-joint": {**egp, **ft},
        "gp-sk": dict(gp=gps.get("sk"), psi=setup.psi_sk),
        "gp-adp-l": dict(gp=gps.get("adp"), psi=setup.psi_l),
        "gp-adp-h": dict(gp=gps.get("adp"), psi=setup.psi_h),
        "ch6-robust": dict(true_system=pm.true, intervals=setup.intervals),
        "ch6-ft-robust": dict(true_system=pm.true, intervals=setup.intervals, **ft),
    }
    return make(method, pm.nominal, setup.h, **_common(setup, gps, alphas), **extra[method])


@dataclass
class _Policy:
    """A built controller compiled for the C++ episode, reusable with other GPs and fault times."""

    ctrl: Any
    function: ca.Function  # the (x, t, g, s) policy; compiled once per process (compile_function)
    roles: tuple[str, ...]  # the gps-dict name of each GP of ctrl.gps, in order
    s0: np.ndarray
    fault_index: int
    diagnostic_names: tuple[str, ...]
    state_names: tuple[str, ...]

    def state0(self, fault_time: float | None) -> np.ndarray:
        s0 = self.s0.copy()
        t = math.inf if fault_time is None else float(fault_time)
        s0[self.fault_index] = float(np.clip(t, -1e300, 1e300))  # as SafeController stores it
        return s0

    def gps_for(self, gps: Mapping[str, Any]) -> list[Any]:
        missing = [r for r in self.roles if r not in gps]
        if missing:
            raise ValueError(f"the policy needs the GPs {missing}")
        return [gps[r] for r in self.roles]


def compile_policy(ctrl: Any, gps: Mapping[str, Any]) -> _Policy:
    """Compile ``ctrl`` (built on the GPs ``gps``) for reuse with other GPs of the same roles."""

    role_of = {id(gp): name for name, gp in gps.items()}
    try:
        roles = tuple(role_of[id(gp)] for gp in ctrl.gps)
    except KeyError as exc:
        raise ValueError("the controller uses a GP that is not in gps") from exc
    args = ctrl.native_episode_args()
    if "learn" in args:
        raise ValueError("online-learning controllers are not reusable across seeds")
    names = tuple(args["state_names"])
    return _Policy(
        ctrl=ctrl,
        function=_compiled(args["policy"]),
        roles=roles,
        s0=np.asarray(args["s0"], dtype=float).copy(),
        fault_index=names.index("setting.fault_time"),
        diagnostic_names=tuple(args["diagnostic_names"]),
        state_names=names,
    )


def _policy(method: str, setup: ch6.PlantSetup, gps: Mapping[str, Any], alphas: Sequence[float]) -> _Policy:
    key = (setup.key, setup.reference_mode, setup.clip_reference, method, tuple(float(a) for a in alphas))
    pol = _POLICIES.get(key)
    if pol is None:
        ctrl = build_controller(method, setup, gps, None, alphas)
        pol = compile_policy(ctrl, gps)
        _POLICIES[key] = pol
    return pol


def fault_function(setup: ch6.PlantSetup, onset: float, dt: float, scale: float = 1.0) -> ca.Function:
    """``(t, u) -> u + scale·bias(t)`` from the first control instant ``≥ onset`` on (``setup.fault_bias``
    in generic arithmetic), as the Python loop's ``ActuatorFault(onset, bias=...)`` on the grid."""
    m = setup.models.true.m
    k_on = max(0, math.ceil(onset / dt - 1e-9))
    t_on = (k_on - 0.5) * dt if k_on > 0 else -1.0
    t, u = ca.MX.sym("t"), ca.MX.sym("u", m)
    with warnings.catch_warnings():  # numpy ufuncs on a CasADi symbol: the symbolic result is wanted
        warnings.simplefilter("ignore", FutureWarning)
        b = setup.fault_bias(t)
    if isinstance(b, np.ndarray):
        b = ca.vertcat(*[ca.MX(v) for v in b.ravel().tolist()])
    bias = ca.MX(b)
    if bias.numel() == 1 and m > 1:
        bias = ca.repmat(bias, m, 1)
    plant = re.sub(r"[^A-Za-z0-9]+", "_", setup.key).strip("_")  # a user plant's key is "module:factory"
    name = f"campaign_fault_{plant}_{k_on}_{abs(hash((round(dt, 12), float(scale)))) % 10**8}"
    return ca.Function(name, [t, u], [ca.if_else(t >= t_on, u + float(scale) * bias, u)], ["t", "u"], ["u_F"])


def _compiled(fn: ca.Function) -> ca.Function:
    """``fn``, compiled now (the episode then finds it in the process cache of compile_function)."""
    from gpsafe.sim.episode import compile_function

    compile_function(fn)
    return fn


def _compiled_fault(setup: ch6.PlantSetup, onset: float, dt: float, scale: float) -> ca.Function:
    k_on = max(0, math.ceil(onset / dt - 1e-9))
    key = (setup.key, k_on, round(dt, 12), float(scale))
    if key not in _FAULTS:
        _FAULTS[key] = _compiled(fault_function(setup, onset, dt, scale))
    return _FAULTS[key]


def run_episode(
    setup: ch6.PlantSetup,
    pol: _Policy,
    gps: Mapping[str, Any],
    x0: np.ndarray,
    t_final: float,
    dt: float,
    fault_time: float | None,
    fault: ca.Function | None = None,
) -> Any:
    """One C++ episode of a compiled policy (no code generation, no compile: both are cached per
    process): :func:`~gpsafe.sim.episode.run_native_episode` with the seed's GPs and fault time."""
    from gpsafe.sim.episode import run_native_episode

    return run_native_episode(
        _native_plant(setup),
        pol.function,
        t_final,
        dt,
        np.asarray(x0, dtype=float).reshape(-1),
        fault=fault,
        gps=pol.gps_for(gps),
        diagnostic_names=pol.diagnostic_names,
        s0=pol.state0(fault_time),
        state_names=pol.state_names,
    )


def with_monitors(traj: Any, setup: ch6.PlantSetup) -> Any:
    """The trajectory with the ``true.<h>`` columns ``simulate(monitors=safety_monitors(...))`` logs."""
    from gpsafe.sim import Trajectory

    cols = dict(traj.columns)
    x = traj.x
    pm = setup.models
    pset = pm.nominal.params.merged(pm.objective_params)
    pvec = pset.vector(None)
    for name, h in pm.safety.items():  # the definition of safety_monitors, evaluated on all rows at once
        fn = ca.Function(f"h_{name}", [pm.nominal.x, pset.symbols], [h]).map(x.shape[0])
        cols[f"true.{name}"] = np.asarray(fn(x.T, ca.repmat(ca.DM(pvec), 1, x.shape[0]))).ravel()
    return Trajectory(cols, traj.meta)


# ------------------------------------------------------------------------------------ data
def collect(
    setup: ch6.PlantSetup, options: Mapping[str, Any], seed: int
) -> tuple[dict[str, Any], int, np.ndarray, float]:
    """The seed's data collection (C++ episode of the nominal filter, no fault) and GP fit:
    ``(gps, n_train, x0, onset)``."""
    from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory

    alphas = options["alpha_gains"]
    dt = float(options["dt"])
    t_final = float(options["t_final"] or setup.t_final)
    x0, onset, data_seed = seed_variation(setup, seed, float(options.get("seed_jitter", 1.0)))
    pol = _policy("collect", setup, {}, alphas)
    traj = run_episode(setup, pol, {}, x0, t_final, dt, None).to_trajectory()
    ds = residuals_from_trajectory(
        traj, ResidualTarget(_barrier(setup, alphas)), ch6.NOISE_STD, data_seed, stop_at_violation=True
    )
    max_points = int(options["max_points"])
    ds = ch6._thin(ds, max_points)
    clf_ds = None
    if setup.clf is not None and setup.reference_mode == "gp":
        st = ch6.Settings(dt, max_points, [], [])
        clf_ds = ch6.collect_clf_data(setup, traj, ds, st, data_seed)
    return ch6.fit_gps(setup, ds, clf_ds), len(ds), x0, onset


# ------------------------------------------------------------------------------------ rows
STATUS_NAMES = ("optimal", "relaxed", "infeasible-fallback", "solver-error", "hybrid")


def _metrics_row(traj: Any, setup: ch6.PlantSetup) -> dict[str, Any]:
    from gpsafe.status import Status

    met = ch6.run_metrics(traj, setup.key)
    hcol = traj.group("true")[0]
    vio = traj.violation(hcol)
    if setup.key == "acc":
        ttt = traj.time_to_target([ACC_SPEED], ACC_SPEED_TOL, states=["v"], stay=True)
    else:  # the robot's distance to its target; a user plant has none
        ttt = met.get("time_to_target", math.nan)
    codes = traj["diag.status"][:-1]
    counts = {s.value: int(np.sum(codes == s.code)) for s in Status}
    row = {
        "min_h_true": met["min_h_true"],
        "violation": bool(met["min_h_true"] < 0),
        "violation_time": vio.first_time,
        "violation_depth": vio.depth,
        "violation_duration": vio.duration,
        "min_beta": met["min_beta"],
        "infeasible_steps": int(met["infeasible_steps"]),
        "time_to_target": float(ttt),
        "mean_margin": met["mean_margin"],
        "input_deviation": met["input_deviation"],
    }
    for name in STATUS_NAMES:
        row[f"status_{name}"] = counts.get(name, 0)
    row["metrics"] = {k: float(v) for k, v in met.items()}
    return row


def _save_trajectory(traj: Any, directory: Path, key: str, spec: Mapping[str, Any]) -> str:
    from gpsafe.experiments.report import atomic_write

    traj.meta.update(task=dict(spec))
    path = directory / f"{key}.npz"
    atomic_write(path, traj.save)
    return str(path)


def sampled(key: str, fraction: float) -> bool:
    """Deterministic sampling of trajectories by key (``fraction`` of the tasks)."""
    return fraction > 0 and int(key[:8], 16) / 16**8 < fraction


def run_group(
    group: Any,
    run_id: str = "",
    trajectory_dir: str | None = None,
    trajectory_fraction: float = 0.0,
) -> list[dict[str, Any]]:
    """Run one :class:`~gpsafe.campaign.spec.Group` (on a Dask worker or here): one row per task.

    A task that fails (a non-finite input, an episode error) gives a row with ``error`` set and
    NaN metrics; the other tasks of the group still run."""
    t0 = time.perf_counter()
    opts = group.options
    setup = setup_for(group.plant, opts)
    dt = float(opts["dt"])
    t_final = float(opts["t_final"] or setup.t_final)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    base_error = None
    try:
        gps, n_train, x0, onset = collect(setup, opts, group.seed)
    except (RuntimeError, ValueError) as exc:
        base_error = f"data: {type(exc).__name__}: {exc}"
        gps, n_train, x0, onset = {}, 0, setup.models.x0, math.nan
    data_time = time.perf_counter() - t0
    rows = []
    for task in group.tasks:
        spec = {k: v for k, v in task.items() if k != "key"}
        row: dict[str, Any] = {
            "key": task["key"],
            "scenario": task["scenario"],
            "plant": task["plant"],
            "method": task["method"],
            "label": ch6.LABELS.get(task["method"], task["method"]),
            "seed": int(task["seed"]),
            "options": canonical_json(task["options"]),
            "spec": canonical_json(spec),
            "version": task["version"],
            "n_train": int(n_train),
            "fault_onset": onset if scenario_info(task["scenario"])[1] else math.nan,
            "x0": [float(v) for v in x0],
        }
        t1 = time.perf_counter()
        error = base_error
        episode_seconds = math.nan
        metrics: dict[str, Any] = {}
        if error is None:
            try:
                faulted = scenario_info(task["scenario"])[1]
                pol = _policy(task["method"], setup, gps, opts["alpha_gains"])
                fault = _compiled_fault(setup, onset, dt, float(opts["bias_scale"])) if faulted else None
                res = run_episode(setup, pol, gps, x0, t_final, dt, onset if faulted else None, fault)
                episode_seconds = float(res.seconds)
                traj = with_monitors(res.to_trajectory(), setup)
                metrics = _metrics_row(traj, setup)
                if trajectory_dir and sampled(task["key"], trajectory_fraction):
                    row["trajectory"] = _save_trajectory(traj, Path(trajectory_dir), task["key"], spec)
            except (RuntimeError, ValueError, ArithmeticError) as exc:
                error = f"{type(exc).__name__}: {exc}"
        row.update(metrics or _nan_metrics())
        row.update(
            error=error,
            episode_seconds=episode_seconds,
            task_seconds=time.perf_counter() - t1,
            data_seconds=data_time,
            run_id=run_id,
            worker=worker,
        )
        row.setdefault("trajectory", None)
        rows.append(row)
    return rows


def _nan_metrics() -> dict[str, Any]:
    nan = math.nan
    row: dict[str, Any] = {
        "min_h_true": nan,
        "violation": None,
        "violation_time": nan,
        "violation_depth": nan,
        "violation_duration": nan,
        "min_beta": nan,
        "infeasible_steps": None,
        "time_to_target": nan,
        "mean_margin": nan,
        "input_deviation": nan,
        "metrics": {},
    }
    for name in STATUS_NAMES:
        row[f"status_{name}"] = None
    return row
