"""Run a whole closed-loop episode inside the C++ core: no Python per step.

The controller is given as ONE CasADi Function ``policy(x, t, g) -> (u, diagnostics)`` (barrier
terms, GP-dependent constraint data and the filter, e.g. ``SafetyFilter.symbolic`` with the
generated conic solver), where ``g`` stacks, for each GP, the joint posterior of its parts at the measured
state: mean (P) then covariance (P×P, column-major). The optional fault model is a CasADi Function
``fault(t, u) -> u_applied``. Both are compiled to C once (cached) and called from C++, with the
plant integrated by CVODE (``NativePlant``) and the GP posteriors from the C++ GP core.

Controller state (integrators, counters, a composed controller's memory): a policy
``policy(x, t, g, s) -> (u, diagnostics, s_next)`` with ``s0=`` gets ``s_k`` at step ``k`` and
returns ``s_{k+1}``; the states are logged (``controller_state``, columns ``s.<name>``).

Online learning: ``learn(x, t, s, u_prev) -> (flags, points)`` is called at the start of every
step k >= 1, before that step's GP posteriors, with the measured state, ``s_k`` and the input
applied over step k − 1. ``flags`` has one entry per GP of ``gps``; for each flag > 0.5 the GP's
segment ``[x (n), w (W), y (1)]`` of ``points`` (segments concatenated in the order of ``gps``;
W = ``n_parts`` for the weighted [1, u] models, 0 for ``GaussianProcess``) is added to it, so it
already shapes the control of step k; ``learned`` counts the points per step and GP. The points
stay in the GPs after the episode (also when it fails later).

Measurement noise is drawn in Python (seeded) and handed over, so the native episode and the
Python loop see the same noise and give the same trajectory. Computation delays are not modelled
here; use the Python loop for them.

Threading: the episode runs without the GIL, so other Python threads go on meanwhile (and
episodes on *different* plants run in parallel). For its whole run it holds the plant
exclusively and reads the GPs: from another thread, any use of that plant (including a second
episode) and ``add``/``remove``/``refactor`` on those GPs raise ``gpsafe._core.ConcurrentUseError``
(a ``RuntimeError``); predictions and further episodes reading the same GPs are allowed. With
``learn`` it holds the GPs exclusively: then predictions, data reads and other episodes on them
raise too. Ctrl-C stops an episode run from the main thread within 64 steps (``KeyboardInterrupt``).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from gpsafe import _cc, _core
from gpsafe._checks import real_array, real_seconds, real_vector
from gpsafe.sim.native import NativePlant
from gpsafe.sim.simulate import package_versions
from gpsafe.sim.trajectory import Trajectory

_MAX_STEPS = 2**31 - 1  # the core counts steps in a C int


@dataclass
class EpisodeResult:
    """Arrays of one native episode (steps = number of control periods)."""

    t: np.ndarray  # (steps + 1,)
    x: np.ndarray  # (steps + 1, n) true state
    x_measured: np.ndarray  # (steps, n)
    u_command: np.ndarray  # (steps, m)
    u_applied: np.ndarray  # (steps, m)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: float = 0.0  # wall time of the C++ loop
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    meta: dict = field(default_factory=dict)
    controller_state: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (steps + 1, S)
    controller_state_names: tuple[str, ...] = ()
    learned: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))  # (steps, n_gps)

    def to_trajectory(self) -> Trajectory:
        """The same run as a :class:`~gpsafe.sim.Trajectory` (columns as ``simulate`` writes them)."""
        steps = len(self.t) - 1

        def padded(a: np.ndarray) -> np.ndarray:  # the final row has no input/diagnostics
            return np.concatenate([a, np.full((1, *a.shape[1:]), np.nan)])

        cols: dict[str, np.ndarray] = {"t": self.t}
        for i, name in enumerate(self.state_names):
            cols[f"x.{name}"] = self.x[:, i]
            if self.meta.get("noise_std") is not None or self.meta.get("noise_samples"):
                cols[f"y.{name}"] = padded(self.x_measured[:, i])
        for i, name in enumerate(self.input_names):
            cols[f"u_cmd.{name}"] = padded(self.u_command[:, i])
            cols[f"u.{name}"] = padded(self.u_applied[:, i])
        for key, v in self.diagnostics.items():
            cols[f"diag.{key}"] = padded(v)
        for i, name in enumerate(self.controller_state_names):  # row k: the state step k starts with
            cols[f"s.{name}"] = self.controller_state[:, i]
        assert all(len(c) == steps + 1 for c in cols.values())
        return Trajectory(cols, {**self.meta, "engine": "native", "wall_time": self.seconds})


#: compiled functions of this process by (identity of their CasADi Function, thread): the entry
#: keeps the Function alive, so an id is never reused while cached; one loaded instance per thread,
#: because a CompiledFunction has one work buffer (episodes of one policy in two threads each need
#: their own); least recently used dropped first
_COMPILED: OrderedDict[tuple[int, int], tuple[ca.Function, _core.CompiledFunction]] = OrderedDict()
_COMPILED_MAX = 64


def compile_function(fn: ca.Function) -> _core.CompiledFunction:
    """Generate C for ``fn`` (with everything it calls), compile it once and load it.

    The library is cached on disk (:mod:`gpsafe._cc`) and the loaded function per process and
    thread, so running the same policy again (seed studies, campaigns) costs neither code
    generation nor a load, and episodes in other threads get their own instance."""
    key = (id(fn), threading.get_ident())
    hit = _COMPILED.get(key)
    if hit is not None and hit[0] is fn:
        _COMPILED.move_to_end(key)
        return hit[1]
    name = "gpsafe_fn"
    args = fn.mx_in()  # one set of symbols (an SX function gives new ones at every call)
    wrapped = ca.Function(name, args, fn.call(args), fn.name_in(), fn.name_out())
    compiled = _core.CompiledFunction(str(_cc.casadi_library([wrapped], stem=fn.name())), name)
    _COMPILED[key] = (fn, compiled)
    while len(_COMPILED) > _COMPILED_MAX:
        _COMPILED.popitem(last=False)
    return compiled


def _native_gp(gp: object) -> _core.StructuredGP:
    """The core of a GP model (``gp.native``), or a ``_core.StructuredGP`` itself."""
    return gp if isinstance(gp, _core.StructuredGP) else gp.native  # type: ignore[attr-defined]


def gp_input_size(gps: Sequence[object]) -> int:
    """Length of the policy's ``g`` input for these GPs."""
    return sum(gp.n_parts + gp.n_parts**2 for gp in gps)  # type: ignore[attr-defined]


def gp_input(gps: Sequence[object], x: np.ndarray) -> np.ndarray:
    """The ``g`` input as the native episode builds it (for Python controllers that must match)."""
    parts = []
    for gp in gps:
        mean, cov = _native_gp(gp).parts_posterior(np.ascontiguousarray(x, dtype=float))
        parts += [mean, cov.reshape(-1, order="F")]
    return np.concatenate(parts) if parts else np.zeros(0)


def learn_points_size(gps: Sequence[object], n: int) -> int:
    """Length of the learner's ``points`` output: per GP ``n + W + 1`` (W = n_parts if weighted, else 0)."""
    total = 0
    for gp in gps:
        core = _native_gp(gp)
        total += n + (core.n_parts if core.weighted else 0) + 1
    return total


def _controller_state(policy: ca.Function, s0: object, state_names: Sequence[str] | None) -> tuple:
    """(s0 as a float vector, names) checked against the policy's form; ValueError otherwise."""
    if policy.n_in() == 4:
        S = policy.numel_in(3)
        if s0 is None:
            raise ValueError(f"the policy '{policy.name()}' has a controller state s ({S} entries): pass s0=")
        s = np.asarray(s0, dtype=float).reshape(-1)
        if s.size != S:
            raise ValueError(f"s0 has {s.size} entries, the policy's controller state s has {S}")
        if not np.all(np.isfinite(s)):
            raise ValueError(f"s0 must be finite, got {s.tolist()}")
    else:
        if s0 is not None:
            raise ValueError(f"s0 given, but the policy '{policy.name()}' (x, t, g) has no controller state")
        if state_names is not None and len(state_names) > 0:
            raise ValueError("state_names given, but the policy has no controller state")
        s = np.zeros(0)
    names = tuple(state_names) if state_names is not None else tuple(f"s{i}" for i in range(s.size))
    if len(names) != s.size:
        raise ValueError(f"{len(names)} state names for a controller state of {s.size} entries")
    return s, names


def run_native_episode(
    plant: NativePlant,
    policy: ca.Function,
    t_final: float,
    dt: float,
    x0: object,
    *,
    fault: ca.Function | None = None,
    gps: Sequence[object] = (),
    noise_std: float | Sequence[float] | None = None,
    seed: int | None = None,
    diagnostic_names: Sequence[str] | None = None,
    s0: object | None = None,
    state_names: Sequence[str] | None = None,
    learn: ca.Function | None = None,
    t0: float = 0.0,
    noise_samples: object | None = None,
    fault_substeps: int = 1,
) -> EpisodeResult:
    """Simulate ``t_final`` seconds at period ``dt`` entirely in C++.

    ``policy`` is ``(x, t, g) -> (u, diagnostics)`` or, with controller state,
    ``(x, t, g, s) -> (u, diagnostics, s_next)``; ``s0`` (required then) is the initial state and
    ``state_names`` names its entries (default ``s0..s{S-1}``). ``learn`` (optional) is
    ``(x, t, s, u_prev) -> (flags[len(gps)], points[learn_points_size(gps, n)])`` (see the module
    docstring); without controller state its ``s`` has 0 entries.

    ``t0`` is the start time (steps at ``t0 + k dt``, ``t_final`` is the duration).
    ``noise_samples`` (``(steps, n)``, instead of ``noise_std``) is the measurement noise added
    to the state at each step, as drawn by the caller (a run continued from another episode, a
    :class:`~gpsafe.faults.MeasurementNoise` with a mean or a covariance).

    ``fault_substeps``: 1 (default) evaluates ``fault`` at the control instant and holds its output
    over the step (zero-order hold); ``N > 1`` lets the fault vary within the step: the plant
    advances ``N`` sub-steps of ``dt / N``, each with ``fault(t_k + (j + ½)·dt/N, u_k)`` (the command
    held), and ``u_applied`` logs the mean of the ``N`` inputs.

    The policy, learner, fault model, GPs and ``s0`` are checked against the plant's sizes before
    the first step (``ValueError`` naming the function and the sizes it should have). A
    non-finite input or state from the policy, a non-finite flag or a point that cannot be added
    is a ``RuntimeError`` naming the step. See the module docstring for the threading contract.
    """
    dt, t_final = real_seconds(dt, "dt"), real_seconds(t_final, "t_final")
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(t_final) and t_final >= 0):
        raise ValueError(f"need dt > 0 and t_final >= 0, both finite, got dt={dt!r}, t_final={t_final!r}")
    ratio = t_final / dt  # inf for t_final = 1e300, dt = 1e-300: a count of steps, never int(inf)
    if not ratio < _MAX_STEPS - 0.5:
        raise ValueError(
            f"t_final / dt = {t_final!r} / {dt!r} = {ratio:.3g} steps; at most {_MAX_STEPS - 1} in one episode"
        )
    steps = round(ratio)
    n = plant.n_states
    x0 = real_vector(x0, n, "x0")
    if not np.isfinite(x0).all():
        raise ValueError(f"x0 must be finite, got {x0.tolist()}")
    s_init, s_names = _controller_state(policy, s0, state_names)
    t0 = real_seconds(t0, "t0")
    if not math.isfinite(t0):
        raise ValueError(f"t0 must be finite, got {t0!r}")
    if isinstance(fault_substeps, bool) or not isinstance(fault_substeps, (int, np.integer)):
        raise TypeError(f"fault_substeps must be an int, got {type(fault_substeps).__name__}")
    fault_substeps = int(fault_substeps)
    if not 1 <= fault_substeps <= 2**20:
        raise ValueError(f"fault_substeps must be in [1, 2**20], got {fault_substeps}")
    if fault_substeps > 1 and fault is None:
        raise ValueError(f"fault_substeps={fault_substeps} needs a fault model (fault=None)")
    noise = np.zeros((0, 0))
    if noise_samples is not None:
        if noise_std is not None:
            raise ValueError("give noise_std or noise_samples, not both")
        flat = real_array(noise_samples, "noise_samples", f"({steps}, {n}) numbers")
        shape = np.shape(noise_samples)
        if shape != (steps, n) or not np.all(np.isfinite(flat)):
            raise ValueError(
                f"noise_samples must be {steps} x {n} finite numbers (steps x states), got shape {shape}"
            )
        noise = np.ascontiguousarray(flat.reshape(steps, n))
    elif noise_std is not None:
        std = real_array(noise_std, "noise_std", f"one number or {n} numbers (per state)")
        if std.size not in (1, n):
            raise ValueError(f"noise_std must be one number or {n} numbers (per state), got {std.size}")
        std = np.broadcast_to(std, (n,))
        if np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ValueError(f"noise_std must be finite and >= 0, got {noise_std!r}")
        noise = np.ascontiguousarray(np.random.default_rng(seed).normal(size=(steps, n)) * std)
    D = policy.numel_out(1) if policy.n_out() > 1 else 0  # the core refuses other forms
    names = list(diagnostic_names) if diagnostic_names is not None else [f"d{i}" for i in range(D)]
    if len(names) != D:  # before the run: a learning episode changes its GPs
        raise ValueError(f"{len(names)} diagnostic names for {D} diagnostics")
    cores = [_native_gp(gp) for gp in gps]
    compiled = compile_function(policy)
    fault_c = compile_function(fault) if fault is not None else None
    learn_c = compile_function(learn) if learn is not None else None
    log = _core.run_episode(
        plant.native,
        compiled,
        fault_c,
        cores,
        np.asarray(x0, dtype=float).reshape(-1),
        float(t0),
        float(dt),
        steps,
        noise,
        s_init,
        learn_c,
        fault_substeps,
    )
    return EpisodeResult(
        t=log.t,
        x=log.x,
        x_measured=log.x_measured,
        u_command=log.u_command,
        u_applied=log.u_applied,
        diagnostics={k: log.diagnostics[:, i] for i, k in enumerate(names)},
        seconds=log.seconds,
        state_names=plant.state_names,
        input_names=plant.input_names,
        controller_state=log.controller_state,
        controller_state_names=s_names,
        learned=log.learned,
        meta={
            "t0": t0,
            "t_final": t_final,
            "dt": dt,
            "x0": np.asarray(x0, dtype=float).tolist(),
            "noise_std": None if noise_std is None else np.asarray(noise_std, dtype=float).tolist(),
            "noise_samples": noise_samples is not None,
            "seed": seed,
            "plant": plant.system.name,
            "integrator": plant.options,
            "policy": policy.name(),
            "fault": None if fault is None else fault.name(),
            "fault_substeps": fault_substeps,
            "s0": s_init.tolist() if s_init.size else None,
            "learn": None if learn is None else learn.name(),
            "versions": package_versions(),
        },
    )
