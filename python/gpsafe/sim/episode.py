"""Run a whole closed-loop episode inside the C++ core: no Python per step.

The controller is given as ONE CasADi Function ``policy(x, t, g) -> (u, diagnostics)`` (barrier
terms, GP-dependent constraint data and the filter, e.g. a ``qpsol`` with the code-generating
``qrqp`` plugin), where ``g`` stacks, for each GP, the joint posterior of its parts at the measured
state: mean (P) then covariance (P×P, column-major). The optional fault model is a CasADi Function
``fault(t, u) -> u_applied``. Both are compiled to C once (cached) and called from C++, with the
plant integrated by CVODE (``NativePlant``) and the GP posteriors from the C++ GP core.

Measurement noise is drawn in Python (seeded) and handed over, so the native episode and the
Python loop see the same noise and give the same trajectory. Computation delays are not modelled
here; use the Python loop for them.

Threading: the episode runs without the GIL, so other Python threads go on meanwhile (and
episodes on *different* plants run in parallel). For its whole run it holds the plant
exclusively and reads the GPs: from another thread, any use of that plant (including a second
episode) and ``add``/``remove``/``refactor`` on those GPs raise ``gpsafe._core.ConcurrentUseError``
(a ``RuntimeError``); predictions and further episodes reading the same GPs are allowed. Ctrl-C
stops an episode run from the main thread within 64 steps (``KeyboardInterrupt``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from gpsafe import _cc, _core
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

    def to_trajectory(self) -> Trajectory:
        """The same run as a :class:`Trajectory` (columns as ``simulate`` writes them)."""
        steps = len(self.t) - 1

        def padded(a: np.ndarray) -> np.ndarray:  # the final row has no input/diagnostics
            return np.concatenate([a, np.full((1, *a.shape[1:]), np.nan)])

        cols: dict[str, np.ndarray] = {"t": self.t}
        for i, name in enumerate(self.state_names):
            cols[f"x.{name}"] = self.x[:, i]
            if self.meta.get("noise_std") is not None:
                cols[f"y.{name}"] = padded(self.x_measured[:, i])
        for i, name in enumerate(self.input_names):
            cols[f"u_cmd.{name}"] = padded(self.u_command[:, i])
            cols[f"u.{name}"] = padded(self.u_applied[:, i])
        for key, v in self.diagnostics.items():
            cols[f"diag.{key}"] = padded(v)
        assert all(len(c) == steps + 1 for c in cols.values())
        return Trajectory(cols, {**self.meta, "engine": "native", "wall_time": self.seconds})


def compile_function(fn: ca.Function) -> _core.CompiledFunction:
    """Generate C for ``fn`` (with everything it calls), compile it once and load it."""
    name = "gpsafe_fn"
    wrapped = ca.Function(name, fn.mx_in(), fn.call(fn.mx_in()), fn.name_in(), fn.name_out())
    return _core.CompiledFunction(str(_cc.casadi_library([wrapped], stem=fn.name())), name)


def gp_input_size(gps: Sequence[object]) -> int:
    """Length of the policy's ``g`` input for these GPs."""
    return sum(gp._core.n_parts + gp._core.n_parts**2 for gp in gps)


def gp_input(gps: Sequence[object], x: np.ndarray) -> np.ndarray:
    """The ``g`` input as the native episode builds it (for Python controllers that must match)."""
    parts = []
    for gp in gps:
        mean, cov = gp._core.parts_posterior(np.ascontiguousarray(x, dtype=float))
        parts += [mean, cov.reshape(-1, order="F")]
    return np.concatenate(parts) if parts else np.zeros(0)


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
) -> EpisodeResult:
    """Simulate ``t_final`` seconds at period ``dt`` entirely in C++.

    The policy, fault model and GPs are checked against the plant's sizes before the first step
    (``ValueError`` naming the function and the sizes it should have). See the module docstring
    for the threading contract.
    """
    if not (np.isfinite(dt) and dt > 0 and np.isfinite(t_final) and t_final >= 0):
        raise ValueError(f"need dt > 0 and t_final >= 0, got dt={dt}, t_final={t_final}")
    steps = round(t_final / dt)
    if steps >= _MAX_STEPS:
        raise ValueError(f"t_final / dt = {t_final / dt:.3g} steps; at most {_MAX_STEPS - 1} in one episode")
    n = plant.n_states
    noise = np.zeros((0, 0))
    if noise_std is not None:
        std = np.broadcast_to(np.asarray(noise_std, dtype=float), (n,))
        if np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ValueError(f"noise_std must be finite and >= 0, got {noise_std!r}")
        noise = np.ascontiguousarray(np.random.default_rng(seed).normal(size=(steps, n)) * std)
    compiled = compile_function(policy)
    fault_c = compile_function(fault) if fault is not None else None
    log = _core.run_episode(
        plant._plant,
        compiled,
        fault_c,
        [gp._core for gp in gps],
        np.asarray(x0, dtype=float).reshape(-1),
        0.0,
        float(dt),
        steps,
        noise,
    )
    D = log.diagnostics.shape[1]
    names = list(diagnostic_names) if diagnostic_names is not None else [f"d{i}" for i in range(D)]
    if len(names) != D:
        raise ValueError(f"{len(names)} diagnostic names for {D} diagnostics")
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
        meta={
            "t_final": t_final,
            "dt": dt,
            "x0": np.asarray(x0, dtype=float).tolist(),
            "noise_std": None if noise_std is None else np.asarray(noise_std, dtype=float).tolist(),
            "seed": seed,
            "plant": plant.system.name,
            "integrator": plant.options,
            "policy": policy.name(),
            "fault": None if fault is None else fault.name(),
            "versions": package_versions(),
        },
    )
