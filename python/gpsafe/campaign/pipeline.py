"""One group of tasks on a worker: the family's data collection, then every task's episode and row.

The row around a task's metrics (key, spec, label, timings, errors, sampled trajectory) is the
same for every scenario family (:mod:`gpsafe.campaign.families`); what is collected and run is the
family's. This module also holds what families share for C++ episodes: a controller compiled once
per process as a reusable :class:`Policy` (the seed's GPs and fault time are run-time inputs), the
true plant per process, the bias fault as a CasADi Function on the control grid, the ``true.<h>``
monitor columns.
"""

from __future__ import annotations

import math
import os
import re
import socket
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.campaign.families import Family, family_of, nan_metrics
from gpsafe.campaign.spec import canonical_json

__all__ = [
    "Policy",
    "cached_policy",
    "clear_caches",
    "compile_policy",
    "compiled_fault",
    "fault_function",
    "native_plant",
    "run_episode",
    "run_group",
    "with_monitors",
]

_SETUPS: dict[tuple[str, str, str], Any] = {}
_PLANTS: dict[str, Any] = {}
_POLICIES: dict[tuple[Any, ...], Policy] = {}
_FAULTS: dict[tuple[Any, ...], Any] = {}
_CLEARERS: list[Callable[[], None]] = []


def clear_caches() -> None:
    """Forget this process's setups, compiled policies and functions, and plants (tests)."""
    for cache in (_SETUPS, _PLANTS, _POLICIES, _FAULTS):
        cache.clear()
    for clear in _CLEARERS:
        clear()


def on_clear(fn: Callable[[], None]) -> None:
    """Register a family's own cache to forget in :func:`clear_caches`."""
    _CLEARERS.append(fn)


def setup_of(family: Family, plant: str, options: Mapping[str, Any]) -> Any:
    """``family.setup(plant, options)``, once per process and (family, plant, options)."""
    key = (family.name, plant, canonical_json(dict(options)))
    if key not in _SETUPS:
        _SETUPS[key] = family.setup(plant, options)
    return _SETUPS[key]


def native_plant(key: str, true_system: Any) -> Any:
    """The CVODE plant of ``true_system``, one per process and ``key``."""
    if key not in _PLANTS:
        from gpsafe.sim.native import NativePlant

        _PLANTS[key] = NativePlant(true_system)
    return _PLANTS[key]


# ------------------------------------------------------------------------------------ policies
@dataclass
class Policy:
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


def compile_policy(ctrl: Any, gps: Mapping[str, Any]) -> Policy:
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
    return Policy(
        ctrl=ctrl,
        function=compiled(args["policy"]),
        roles=roles,
        s0=np.asarray(args["s0"], dtype=float).copy(),
        fault_index=names.index("setting.fault_time"),
        diagnostic_names=tuple(args["diagnostic_names"]),
        state_names=names,
    )


def cached_policy(key: tuple[Any, ...], build: Callable[[], Policy]) -> Policy:
    """The process's policy under ``key`` (built by ``build()`` the first time)."""
    pol = _POLICIES.get(key)
    if pol is None:
        pol = _POLICIES[key] = build()
    return pol


def fault_function(
    key: str,
    m: int,
    bias: Callable[[Any], Any],
    onset: float,
    dt: float,
    scale: float = 1.0,
    within_step: bool = False,
) -> ca.Function:
    """``(t, u) -> u + scale·bias(t)`` from the first control instant ``≥ onset`` on (``bias`` in
    generic arithmetic, ``m`` inputs), as the Python loop's ``ActuatorFault(onset, bias=...)`` on
    the grid; ``key`` names the plant (the Function's name). ``within_step``: for an episode whose
    fault varies within the step (``fault_substeps > 1``, evaluated at sub-step times): the bias
    acts from ``onset`` itself (up to 1e-9·dt) instead of from the grid instant."""
    k_on = max(0, math.ceil(onset / dt - 1e-9))
    if within_step:
        t_on = float(onset) - 1e-9 * dt
    else:
        t_on = (k_on - 0.5) * dt if k_on > 0 else -1.0
    t, u = ca.MX.sym("t"), ca.MX.sym("u", m)
    with warnings.catch_warnings():  # numpy ufuncs on a CasADi symbol: the symbolic result is wanted
        warnings.simplefilter("ignore", FutureWarning)
        b = bias(t)
    if isinstance(b, np.ndarray):
        b = ca.vertcat(*[ca.MX(v) for v in b.ravel().tolist()])
    b = ca.MX(b)
    if b.numel() == 1 and m > 1:
        b = ca.repmat(b, m, 1)
    plant = re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_")  # a user plant's key is "module:factory"
    tag = (round(dt, 12), float(scale)) + ((round(t_on, 12),) if within_step else ())
    kind = "v" if within_step else ""  # the held fault keeps the name it had before within_step
    name = f"campaign_fault_{plant}_{kind}{k_on}_{abs(hash(tag)) % 10**8}"
    return ca.Function(name, [t, u], [ca.if_else(t >= t_on, u + float(scale) * b, u)], ["t", "u"], ["u_F"])


def compiled(fn: ca.Function) -> ca.Function:
    """``fn``, compiled now (the episode then finds it in the process cache of compile_function)."""
    from gpsafe.sim.episode import compile_function

    compile_function(fn)
    return fn


def compiled_fault(
    key: str,
    m: int,
    bias: Callable[[Any], Any],
    onset: float,
    dt: float,
    scale: float,
    within_step: bool = False,
) -> ca.Function:
    """:func:`fault_function`, compiled once per process and onset instant on the grid (per onset
    with ``within_step``)."""
    k_on = max(0, math.ceil(onset / dt - 1e-9))
    ck = (key, k_on, round(dt, 12), float(scale), round(float(onset), 12) if within_step else None)
    if ck not in _FAULTS:
        _FAULTS[ck] = compiled(fault_function(key, m, bias, onset, dt, scale, within_step))
    return _FAULTS[ck]


def run_episode(
    plant: Any,
    pol: Policy,
    gps: Mapping[str, Any],
    x0: np.ndarray,
    t_final: float,
    dt: float,
    fault_time: float | None,
    fault: ca.Function | None = None,
    fault_substeps: int = 1,
) -> Any:
    """One C++ episode of a compiled policy (no code generation, no compile: both are cached per
    process): :func:`~gpsafe.sim.episode.run_native_episode` with the seed's GPs and fault time
    (``fault_substeps``: see there)."""
    from gpsafe.sim.episode import run_native_episode

    return run_native_episode(
        plant,
        pol.function,
        t_final,
        dt,
        np.asarray(x0, dtype=float).reshape(-1),
        fault=fault,
        gps=pol.gps_for(gps),
        diagnostic_names=pol.diagnostic_names,
        s0=pol.state0(fault_time),
        state_names=pol.state_names,
        fault_substeps=fault_substeps,
    )


def with_monitors(traj: Any, models: Any) -> Any:
    """The trajectory with the ``true.<h>`` columns ``simulate(monitors=safety_monitors(models))``
    logs (``models``: a PlantModels)."""
    from gpsafe.sim import Trajectory

    cols = dict(traj.columns)
    x = traj.x
    pset = models.nominal.params.merged(models.objective_params)
    pvec = pset.vector(None)
    for name, h in models.safety.items():  # the definition of safety_monitors, on all rows at once
        fn = ca.Function(f"h_{name}", [models.nominal.x, pset.symbols], [h]).map(x.shape[0])
        cols[f"true.{name}"] = np.asarray(fn(x.T, ca.repmat(ca.DM(pvec), 1, x.shape[0]))).ravel()
    return Trajectory(cols, traj.meta)


# ------------------------------------------------------------------------------------ rows
def _save_trajectory(traj: Any, directory: Path, key: str, spec: Mapping[str, Any]) -> str:
    from gpsafe.files import atomic_write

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
    family: Family | None = None,
) -> list[dict[str, Any]]:
    """Run one :class:`~gpsafe.campaign.spec.Group` (on a Dask worker or here): one row per task.
    ``family``: the campaign's (sent to a worker by reference, which registers it there); default:
    the registered family of the group's scenario.

    A task that fails (a non-finite input, an episode error) gives a row with ``error`` set and
    NaN metrics; the other tasks of the group still run."""
    t0 = time.perf_counter()
    opts = group.options
    family = family if family is not None else family_of(group.tasks[0]["scenario"])
    worker = f"{socket.gethostname()}:{os.getpid()}"
    base_error = None
    setup = data = None
    try:
        setup = setup_of(family, group.plant, opts)
        data = family.collect(setup, opts, group.seed)
    except (RuntimeError, ValueError, ArithmeticError) as exc:
        base_error = f"data: {type(exc).__name__}: {exc}"
    data_time = time.perf_counter() - t0
    x0 = [float(v) for v in data.x0] if data is not None else []
    rows = []
    for task in group.tasks:
        spec = {k: v for k, v in task.items() if k != "key"}
        faulted = family.scenario_info(task["scenario"])[1]
        row: dict[str, Any] = {
            "key": task["key"],
            "scenario": task["scenario"],
            "plant": task["plant"],
            "method": task["method"],
            "label": family.label(task["method"]),
            "seed": int(task["seed"]),
            "options": canonical_json(task["options"]),
            "spec": canonical_json(spec),
            "version": task["version"],
            "n_train": int(data.n_train) if data is not None else 0,
            "fault_onset": float(data.onset) if faulted and data is not None else math.nan,
            "x0": x0,
        }
        t1 = time.perf_counter()
        error = base_error
        episode_seconds = math.nan
        metrics: dict[str, Any] = {}
        if error is None:
            try:
                traj, episode_seconds = family.episode(setup, task["method"], faulted, data, opts)
                metrics = family.metrics(traj, setup, opts)
                if trajectory_dir and sampled(task["key"], trajectory_fraction):
                    row["trajectory"] = _save_trajectory(traj, Path(trajectory_dir), task["key"], spec)
            except (RuntimeError, ValueError, ArithmeticError) as exc:
                error = f"{type(exc).__name__}: {exc}"
        row.update(metrics or nan_metrics())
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
