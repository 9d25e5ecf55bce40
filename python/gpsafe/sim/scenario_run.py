"""One run of a :class:`~gpsafe.scenario.Scenario`: its plant for a seed's draw, the closed loop,
and the outcome every runner reports (per safety function and any of them).

``run_scenario(scenario, controller, seed)`` is the unit a campaign repeats and a worst-case
search evaluates; the same seed gives the same trajectory (the plant, the fault and the noise
stream all come from ``scenario.draw(seed)``). It is the scenario entry of
:func:`~gpsafe.sim.simulate`.

Two engines run the same draw and return the same :class:`~gpsafe.sim.Trajectory` (the same
columns, so :func:`outcome_of` and reports do not care which ran; ``meta['engine']`` says):

* ``"python"`` — :func:`~gpsafe.sim.simulate`, any plant (native, FMU, a user object) and any
  controller with ``step(t, x)``;
* ``"native"`` — the C++ episode (:func:`~gpsafe.sim.episode.run_native_episode`) with the
  controller's compiled policy (``native_episode_args()``: a composed controller, a
  ``safety_filter``) on a native plant (a :class:`~gpsafe.systems.ControlAffineSystem`). A fault
  whose gain and bias are constant runs as parameters of the plant (``f + g b``, ``g Θ``), so
  one compiled plant and policy serve every draw; the episode is cut where the fault changes,
  and an interval a fault onset or end falls inside is integrated in its pieces, as the Python
  loop does. A fault varying in time (written in generic arithmetic, as the C++ episode's
  fault function) is compiled for the draw (~0.3 s; cached on disk, so a replay is free): the
  native engine runs it, ``"auto"`` leaves it to the Python loop. Not in the native engine:
  online learning, and the Python step's Ipopt
  retry (reached only when the compiled chain verifies nothing: status ``solver-error``);
  columns the Python step alone writes (``diag.solve_time``) are absent, ``ctrl.wall_time`` is
  NaN, and the policy's state is in ``s.<name>`` columns;
* ``"auto"`` — native when it can run (:func:`native_unavailable` is ``None``), else Python.

The native engine builds a controller's policy once (per controller and thread) and the faulted
plant once per model: rebuild the controller after changing its parameters or GP hyperparameters
(its run-time values, such as the detection time, are read at every run).
"""

from __future__ import annotations

import copy
import itertools
import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpsafe.faults.actuator import FaultModel, as_fault_model
from gpsafe.protocols import SimulationError
from gpsafe.scenario import Scenario, ScenarioDraw
from gpsafe.sim.simulate import _describe, run_meta, simulate
from gpsafe.sim.trajectory import Trajectory
from gpsafe.systems import ControlAffineSystem

__all__ = [
    "ENGINES",
    "Outcome",
    "faulted_model",
    "native_unavailable",
    "outcome_of",
    "run_scenario",
    "scenario_plant",
    "tell_detection",
]

#: the engines :func:`run_scenario` runs (module doc)
ENGINES = ("python", "native", "auto")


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
    values), the FMU, or the factory's object.

    The native plant is this thread's cached one (``gpsafe.sim.native.cached_plant``: built
    once per model, the draw's parameter values set on it), so it serves one run at a time."""
    plant = scenario.plant
    if isinstance(plant, ControlAffineSystem):
        from gpsafe.sim.native import cached_plant

        return cached_plant(plant, draw.params or None)
    if callable(plant):
        obj = plant()
        if not (hasattr(obj, "reset") and hasattr(obj, "advance")):
            raise TypeError(
                f"the plant factory of scenario {scenario.name!r} gave {type(obj).__name__}, not a plant"
            )
        return obj
    from gpsafe.fmu import FMUPlant

    return FMUPlant(plant, inputs=list(scenario.fmu_inputs or ()), states=list(scenario.fmu_states or ()))


def tell_detection(scenario: Scenario, controller: Any, draw: ScenarioDraw) -> None:
    """Set the controller's detection time for this run (``scenario.detection_delay`` after the
    draw's first onset; never without a fault), by name, for both engines; nothing when the
    scenario leaves detection to the controller or the controller has no detection time."""
    if scenario.detection_delay is None:
        return
    # the composed controller holds the run values (a front-door filter forwards to its .controller)
    target = controller if hasattr(controller, "knob_names") else getattr(controller, "controller", None)
    if "fault_time" not in getattr(target, "knob_names", ()):
        return
    onset = draw.onset
    target.set_run_values(fault_time=None if math.isnan(onset) else onset + scenario.detection_delay)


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
    engine: str = "python",
    progress: bool = False,
) -> tuple[Trajectory, Outcome]:
    """Run ``controller`` on run ``seed`` of ``scenario``: ``(trajectory, outcome)``.

    ``controller``: anything :func:`~gpsafe.sim.simulate` runs (a ``safety_filter``, a composed
    :class:`~gpsafe.control.SafeController`, a user policy with ``step(t, x)``). ``draw``: this run's
    values when already drawn (default ``scenario.draw(seed)``). A controller learning online
    (``online``) observes the run (the loop's learner). ``engine``: ``"python"`` (the
    loop), ``"native"`` (the C++ episode; ``ValueError`` saying why when it cannot run this) or
    ``"auto"`` (native when it can, else Python; see the module doc). ``meta['engine']`` of the
    trajectory says which ran (and ``meta['engine_reason']`` why not native, for ``"auto"``)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    d = scenario.draw(seed) if draw is None else draw
    tell_detection(scenario, controller, d)
    if engine != "python":
        why = native_unavailable(scenario, controller, d, compile_faults=engine == "native")
        if why is None:
            traj = _run_native(scenario, controller, d)
            return traj, outcome_of(scenario, traj)
        if engine == "native":
            raise ValueError(f"scenario {scenario.name!r}: the native engine cannot run this: {why}")
    plant = scenario_plant(scenario, d)
    try:
        traj = simulate(
            plant,
            controller,
            scenario.t_final,
            scenario.dt,
            x0=d.x0,
            faults=d.fault,
            noise=copy.copy(scenario.noise),  # its own stream: runs in other threads share the scenario
            seed=d.noise_seed,
            monitors=scenario.safety_functions(),
            learner=controller if _learns_online(controller) else None,
            progress=progress,
        )
    finally:
        close = getattr(plant, "close", None)
        if callable(close):
            close()
    if engine == "auto":
        traj.meta["engine_reason"] = why
    return traj, outcome_of(scenario, traj)


# ------------------------------------------------------------------------------ the native engine
_FAULT_PARAMS = ("gpsafe_fault_theta", "gpsafe_fault_bias")

#: per process: model -> its faulted model, controller -> its policy arguments (the entries keep
#: their keys alive, so an id is never reused while cached); least recently used dropped first
_FAULTED: OrderedDict[int, tuple[ControlAffineSystem, ControlAffineSystem]] = OrderedDict()
_POLICIES: OrderedDict[tuple[int, int], tuple[Any, dict[str, Any]]] = OrderedDict()
_CACHE_MAX = 32
_LOCK = threading.Lock()


def _lru_put(cache: OrderedDict, key: Any, value: Any) -> None:
    cache[key] = value
    while len(cache) > _CACHE_MAX:
        cache.popitem(last=False)


def faulted_model(system: ControlAffineSystem) -> ControlAffineSystem:
    """``system`` with an actuator fault ``Θ u + b`` as parameters: ``f + g b`` and ``g Θ``
    (``gpsafe_fault_theta<i>`` default 1, ``gpsafe_fault_bias<i>`` default 0, per input), so one
    compiled plant serves every constant fault (built once per model and process)."""
    import casadi as ca

    with _LOCK:
        hit = _FAULTED.get(id(system))
        if hit is not None and hit[0] is system:
            return hit[1]
    m = system.m
    theta = [ca.SX.sym(f"{_FAULT_PARAMS[0]}{i}") for i in range(m)]
    bias = [ca.SX.sym(f"{_FAULT_PARAMS[1]}{i}") for i in range(m)]
    clash = {s.name() for s in theta + bias} & set(system.param_names)
    if clash:
        raise ValueError(
            f"model {system.name!r} has parameters named {sorted(clash)}, reserved for the fault"
        )
    g = system.g
    out = ControlAffineSystem(
        system.x,
        system.u,
        system.f + ca.mtimes(g, ca.vertcat(*bias)),
        ca.mtimes(g, ca.diag(ca.vertcat(*theta))),
        [*system.params, *[(s, 1.0) for s in theta], *[(s, 0.0) for s in bias]],
        u_bounds=system.u_bounds,
        state_names=system.state_names,
        input_names=system.input_names,
        name=f"{system.name}_faulted",
    )
    with _LOCK:
        _lru_put(_FAULTED, id(system), (system, out))
    return out


def _policy_args(controller: Any) -> dict[str, Any]:
    """The controller's ``native_episode_args()``, built once per controller and thread (a new
    policy Function per run would be generated again), with the current initial state ``s0``."""
    owner = controller if hasattr(controller, "episode_s0") else getattr(controller, "controller", None)
    if not hasattr(owner, "episode_s0"):
        return dict(controller.native_episode_args())
    key = (id(controller), threading.get_ident())
    with _LOCK:
        hit = _POLICIES.get(key)
    if hit is None or hit[0] is not controller:
        args = dict(controller.native_episode_args())
        with _LOCK:
            _lru_put(_POLICIES, key, (controller, args))
    else:
        args = hit[1]
    return {**args, "s0": np.asarray(owner.episode_s0, dtype=float).copy()}


def native_unavailable(
    scenario: Scenario, controller: Any, draw: ScenarioDraw | None = None, *, compile_faults: bool = False
) -> str | None:
    """Why the native engine cannot run ``controller`` on ``scenario`` (its draw ``draw``), or
    ``None`` when it can; ``compile_faults``: a fault varying in time is compiled for the draw (as
    ``engine="native"`` does; ``"auto"`` runs it in the Python loop instead)."""
    if not isinstance(scenario.plant, ControlAffineSystem):
        return "the true plant is not a native model (an FMU or a plant factory runs in the Python loop)"
    if not callable(getattr(controller, "native_episode_args", None)):
        return f"the controller ({type(controller).__name__}) has no compiled policy (native_episode_args)"
    if draw is not None and draw.fault is not None:
        fm = as_fault_model(draw.fault, scenario.plant.m, scenario.plant.input_names)
        if fm is not None and fm.time_varying and not compile_faults:
            return (
                "the fault's gain or bias varies in time (its C function would be compiled per draw, "
                "slower than the Python loop; engine='native' compiles it)"
            )
    if _learns_online(controller):
        return "the controller learns online (the native engine of a scenario runs no learner)"
    return None


def _learns_online(controller: Any) -> bool:
    """A composed controller (or a ``safety_filter`` around one) with online learning: the Python
    loop passes it as the learner (``observe``)."""
    inner = getattr(controller, "controller", None)
    return getattr(controller, "online", None) is not None or getattr(inner, "online", None) is not None


def _grid_chunks(
    times: np.ndarray, fm: FaultModel | None, dt: float
) -> tuple[list[tuple[int, int]], set[int]]:
    """The episode pieces ``[s, e)`` (intervals) over which the fault is one constant, and the
    intervals a fault onset or end falls strictly inside (the last of their piece), with the
    Python loop's rule (a change within 1e-9 dt of an instant is at that instant)."""
    N = len(times) - 1
    eps = 1e-9 * dt
    split: set[int] = set()
    starts = {0}
    for p in fm.breakpoints(float(times[0]), float(times[-1])) if fm is not None else []:
        j = min(N - 1, max(0, int(np.searchsorted(times, p, side="right")) - 1))
        if times[j] + eps < p < times[j + 1] - eps:
            split.add(j)
            starts.add(j + 1)
        else:
            starts.add(j if p <= times[j] else j + 1)
    bounds = [*sorted(k for k in starts if k < N), N]
    return list(itertools.pairwise(bounds)), split


def _fault_values(fm: FaultModel | None, t: float, m: int) -> dict[str, float]:
    theta, bias = fm.gain_bias(t) if fm is not None else (np.ones(m), np.zeros(m))
    out = {f"{_FAULT_PARAMS[0]}{i}": float(v) for i, v in enumerate(theta)}
    out.update({f"{_FAULT_PARAMS[1]}{i}": float(v) for i, v in enumerate(bias)})
    return out


def _signal(spec: Any, T: Any, k: int, default: float, what: str) -> Any:
    """A fault's gain or bias (any form :class:`~gpsafe.faults.ActuatorFault` takes) as ``k`` MX
    entries of the time symbol ``T``; ``ValueError`` when a callable is not generic arithmetic."""
    import warnings

    import casadi as ca

    if spec is None:
        return ca.MX(ca.DM.ones(k) * default)
    if isinstance(spec, (ca.SX, ca.MX)):
        syms = ca.symvar(spec)
        fn = ca.Function("signal", syms[:1] or [ca.SX.sym("t")], [ca.densify(ca.vec(spec))])
        out = fn(T)
    elif isinstance(spec, ca.Function):
        out = spec(T)
    elif callable(spec):
        try:
            with warnings.catch_warnings():  # numpy ufuncs on a CasADi symbol: the symbol is wanted
                warnings.simplefilter("ignore", FutureWarning)
                raw = spec(T)
            if isinstance(raw, np.ndarray):
                raw = ca.vertcat(*[ca.MX(v) for v in raw.ravel().tolist()])
            out = ca.MX(raw)
        except Exception as exc:
            raise ValueError(
                f"the fault's {what} {spec!r} is not generic arithmetic on a CasADi symbol ({exc}): "
                "it runs in the Python loop (engine='python' or 'auto')"
            ) from exc
    else:
        out = ca.MX(ca.DM(np.asarray(spec, dtype=float).reshape(-1)))
    if out.numel() == 1 and k > 1:
        out = ca.repmat(out, k, 1)
    return out


def _fault_function(fm: FaultModel, t: float, m: int) -> Any:
    """``(t, u) -> Θ(t) u + Δu(t)`` of the faults active at ``t`` (the episode piece's, in which
    the active set does not change), for the C++ episode."""
    import casadi as ca

    T, Uin = ca.MX.sym("t"), ca.MX.sym("u", m)
    out = [Uin[i] for i in range(m)]
    which = fm.active(t)
    for f_i in sorted(set(which[which >= 0].tolist())):
        fault = fm.faults[f_i]
        idx = fm.inputs_of(f_i).tolist()
        gain = _signal(fault.gain, T, len(idx), 1.0, "gain")
        bias = _signal(fault.bias, T, len(idx), 0.0, "bias")
        for j, i in enumerate(idx):
            if which[i] == f_i:
                out[i] = gain[j] * Uin[i] + bias[j]
    return ca.Function("scenario_fault", [T, Uin], [ca.vertcat(*out)], ["t", "u"], ["u_F"])


def _run_native(scenario: Scenario, controller: Any, d: ScenarioDraw) -> Trajectory:
    """One run in the C++ episode (module doc), as the Trajectory the Python loop writes."""
    from gpsafe.sim.episode import run_native_episode
    from gpsafe.sim.native import cached_plant

    wall0 = time.perf_counter()
    system: ControlAffineSystem = scenario.plant
    n, m = system.n, system.m
    dt, t_final = float(scenario.dt), float(scenario.t_final)
    N = max(1, math.ceil(t_final / dt - 1e-9))  # the grid of simulate
    times = dt * np.arange(N + 1)
    times[-1] = t_final
    fm = as_fault_model(d.fault, m, system.input_names)
    plant = cached_plant(faulted_model(system) if fm is not None else system, d.params or None)
    noise = copy.copy(scenario.noise)  # its own stream: runs in other threads share the scenario
    rows = np.zeros((N + 1, n))
    if noise is not None:  # the Python loop's stream: one draw per row, the first at t0
        noise.start(n, np.random.default_rng(np.random.SeedSequence(d.noise_seed)))
        zero = np.zeros(n)
        for k in range(N + 1):
            rows[k] = noise.measure(zero)
    controller.reset()
    args = _policy_args(controller)
    s = args.pop("s0", None)
    if "learn" in args:
        raise ValueError("a controller learning online runs in the Python loop")
    chunks, split = _grid_chunks(times, fm, dt)
    varying = fm is not None and fm.time_varying
    X = np.full((N + 1, n), math.nan)
    X[0] = d.x0
    U = np.full((N, m), math.nan)
    UA = np.full((N, m), math.nan)
    theta = np.full((N, m), math.nan)
    bias = np.full((N, m), math.nan)
    diag = S = None
    seconds = 0.0
    try:  # the Python loop's error type (no partial rows: the episode keeps none)
        for a, b in chunks:
            fv = _fault_values(fm, float(times[a]), m)
            fault_fn = None
            if varying:  # the episode applies it at every instant; the plant stays healthy
                plant.use_params(d.params or None)
                fault_fn = _fault_function(fm, float(times[a]), m)
            elif fm is not None:
                plant.use_params({**d.params, **fv})
            res = run_native_episode(
                plant,
                t_final=(b - a) * dt,
                dt=dt,
                x0=X[a],
                t0=float(times[a]),
                noise_samples=rows[a:b] if noise is not None else None,
                s0=s,
                fault=fault_fn,
                **args,
            )
            seconds += res.seconds
            diag_names, state_names = list(res.diagnostics), res.controller_state_names
            if diag is None:
                diag = np.full((N, len(res.diagnostics)), math.nan)
                S = np.full((N + 1, res.controller_state.shape[1]), math.nan)
                S[0] = s if s is not None else S[0]
            X[a + 1 : b + 1] = res.x[1:]
            U[a:b] = res.u_command
            diag[a:b] = np.column_stack(list(res.diagnostics.values())) if res.diagnostics else diag[a:b]
            S[a + 1 : b + 1] = res.controller_state[1:]
            s = res.controller_state[-1] if s is not None else None  # a policy without state: none
            if varying:  # what simulate logs: the fault at each instant
                for k in range(a, b):
                    theta[k], bias[k] = fm.gain_bias(float(times[k]))  # type: ignore[union-attr]
            else:
                theta[a:b] = [fv[f"{_FAULT_PARAMS[0]}{i}"] for i in range(m)]
                bias[a:b] = [fv[f"{_FAULT_PARAMS[1]}{i}"] for i in range(m)]
            UA[a:b] = theta[a:b] * U[a:b] + bias[a:b]
            if b - 1 in split:  # a fault starts or ends inside the last interval: its pieces, as simulate
                k, t_a, t_b = b - 1, float(times[b - 1]), float(times[b])
                eps = 1e-9 * dt
                cuts = [c for c in fm.breakpoints(t_a, t_b) if t_a + eps < c < t_b - eps]  # type: ignore[union-attr]
                plant.reset(X[k], t_a)
                x, lo = X[k], t_a
                for hi in [*cuts, t_b]:
                    plant.use_params({**d.params, **_fault_values(fm, lo, m)})
                    x = plant.advance(U[k], hi - lo)
                    lo = hi
                X[b] = x
    except SimulationError:
        raise
    except RuntimeError as exc:
        raise SimulationError(f"scenario {scenario.name!r}, native engine: {exc}") from exc
    cols: dict[str, np.ndarray] = {"t": times}
    pad = np.full((1, m), math.nan)
    names = [("x", X, system.state_names)]
    if noise is not None:
        names.append(("y", X + rows, system.state_names))
    names += [
        ("u_cmd", np.vstack([U, pad]), system.input_names),
        ("u", np.vstack([UA, pad]), system.input_names),
    ]
    if fm is not None:
        names += [
            ("fault.theta", np.vstack([theta, pad]), system.input_names),
            ("fault.bias", np.vstack([bias, pad]), system.input_names),
        ]
    for prefix, mat, labels in names:
        for i, nm in enumerate(labels):
            cols[f"{prefix}.{nm}"] = mat[:, i]
    cols["ctrl.wall_time"] = np.full(N + 1, math.nan)  # not measured per step in C++
    assert diag is not None and S is not None
    for i, key in enumerate(diag_names):
        cols[f"diag.{key}"] = np.append(diag[:, i], math.nan)
    for name, v in scenario.safety_values(X).items():
        cols[f"true.{name}"] = v
    for i, key in enumerate(state_names):
        cols[f"s.{key}"] = S[:, i]
    meta = run_meta(
        "native",
        system.state_names,
        system.input_names,
        t0=0.0,
        t_final=t_final,
        dt=dt,
        x0=X[0].tolist(),
        seed=d.noise_seed,
        substeps=1,
        plant={"native": system.name, "params": dict(d.params), "integrator": plant.options},
        controller=_describe(controller),
        learner=None,
        faults=None if fm is None else fm.describe(),
        noise=None if noise is None else noise.describe(),
        delay=None,
        monitors=list(scenario.safety),
        user={},
    )
    meta.update(
        status="complete",
        episodes=len(chunks),
        episode_seconds=seconds,
        wall_time=time.perf_counter() - wall0,
    )
    return Trajectory(cols, meta)
