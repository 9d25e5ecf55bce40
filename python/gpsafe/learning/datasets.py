"""Residual measurements for learning a barrier's (or CLF's) model error from trajectories.

For a barrier of relative degree r the controller needs ``Δ = β̂_r − β_r``: the difference between
the true and the nominal time derivative of the last level ``β_{r−1}``. From samples of the true
plant it is measured by finite differences at the interval midpoint (thesis (4.9), (6.11)):

    y_j = [β_{r−1}(x(t+Δt)) − β_{r−1}(x(t))] / Δt − (L_f β_{r−1} + L_g β_{r−1} u)(x_j, u_j) + d_j,
    x_j = (x(t) + x(t+Δt)) / 2,

with the nominal Lie derivatives. The thesis subtracts ``β_r`` / ``h^r``, which also contain
``α_r(β_{r−1})``; the finite difference does not, so ``α_r`` cancels and is left out here (the
choice is recorded in ``docs/methods.md``, "Residual measurements for learning"). With exact
derivatives instead of differences, ``y`` equals the true residual ``Δβ_f(x) + Δβ_g(x) u``
(tested). For a CLF the level is ``V`` itself.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np


@dataclass
class ResidualDataset:
    """Training data ``{(x_j, u_j, y_j)}`` for a residual GP, with how it was made in ``meta``."""

    X: np.ndarray  # (N, n) midpoint states
    U: np.ndarray  # (N, m) inputs held over each interval
    y: np.ndarray  # (N,) measured residuals
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.X = np.atleast_2d(np.asarray(self.X, dtype=float))
        self.U = np.asarray(self.U, dtype=float).reshape(len(self.X), -1)
        self.y = np.asarray(self.y, dtype=float).reshape(-1)
        if not (len(self.X) == len(self.U) == len(self.y)):
            raise ValueError(f"X, U, y lengths differ: {len(self.X)}, {len(self.U)}, {len(self.y)}")
        if not (np.all(np.isfinite(self.X)) and np.all(np.isfinite(self.U)) and np.all(np.isfinite(self.y))):
            raise ValueError("a residual dataset must not contain NaN or Inf")

    def __len__(self) -> int:
        return len(self.y)

    def save(self, path: str | Path) -> Path:
        """Write as ``.npz`` with ``meta`` as JSON."""
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, X=self.X, U=self.U, y=self.y, meta=json.dumps(self.meta, default=str))
        return path

    @classmethod
    def load(cls, path: str | Path) -> ResidualDataset:
        with np.load(Path(path), allow_pickle=False) as data:
            return cls(data["X"], data["U"], data["y"], json.loads(str(data["meta"])))


class ResidualTarget:
    """The level and its nominal rate for one barrier (``HOCBF``) or CLF, as numeric functions.

    ``level(x)`` is ``β_{r−1}(x)`` (``V(x)`` for a CLF) and ``rate(x, u)`` is
    ``L_f β_{r−1}(x) + L_g β_{r−1}(x) u`` on the nominal model; ``levels(x)`` gives every
    ``β_i`` (to stop collecting when one turns negative). ``params`` overrides defaults by name.
    """

    def __init__(self, barrier_or_clf: Any, params: Mapping[str, float] | None = None) -> None:
        obj = barrier_or_clf
        system = obj.system
        self.name = obj.name
        if hasattr(obj, "levels"):  # HOCBF
            level, lf, lg, levels = obj.levels[-1], obj.Lf_beta, obj.b, obj.beta
        else:  # CLF
            level, lf, lg, levels = obj.V, obj.LfV, obj.LgV, obj.V
        pset = system.params.merged(obj.params)
        p = pset.symbols
        self._p = pset.vector(params)
        u = system.u
        self._level = ca.Function("level", [system.x, p], [level])
        self._rate = ca.Function("rate", [system.x, u, p], [lf + ca.mtimes(lg, u)])
        self._levels = ca.Function("levels", [system.x, p], [levels])
        self.n, self.m = system.n, system.m

    def level(self, X: np.ndarray) -> np.ndarray:
        """Level at each row of X."""
        return np.asarray(self._level.map(len(X))(np.atleast_2d(X).T, self._p)).ravel()

    def levels(self, X: np.ndarray) -> np.ndarray:
        """All levels (rows of X → (N, r))."""
        return np.asarray(self._levels.map(len(X))(np.atleast_2d(X).T, self._p)).T

    def rate(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Nominal rate of the level at each (x, u) row pair."""
        X, U = np.atleast_2d(X), np.asarray(U, dtype=float).reshape(len(X), self.m)
        return np.asarray(self._rate.map(len(X))(X.T, U.T, self._p)).ravel()


def measure_residuals(
    states: np.ndarray,
    inputs: np.ndarray,
    dt: float | np.ndarray,
    target: ResidualTarget,
    noise_std: float = 0.0,
    seed: int | np.random.Generator | None = None,
    meta: Mapping[str, Any] | None = None,
) -> ResidualDataset:
    """Residual measurements (module doc) from K+1 sampled states and the K inputs between them."""
    x = np.atleast_2d(np.asarray(states, dtype=float))
    if len(x) < 2:
        raise ValueError("need at least two sampled states")
    u = np.asarray(inputs, dtype=float).reshape(len(x) - 1, -1)
    steps = np.broadcast_to(np.asarray(dt, dtype=float), (len(u),))
    if np.any(steps <= 0) or not np.all(np.isfinite(steps)):
        raise ValueError("sampling intervals must be finite and > 0")
    if not noise_std >= 0:
        raise ValueError(f"noise_std must be >= 0, got {noise_std}")
    level = target.level(x)
    mid = 0.5 * (x[:-1] + x[1:])
    y = (level[1:] - level[:-1]) / steps - target.rate(mid, u)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    y = y + noise_std * rng.standard_normal(len(y))
    info = {"target": target.name, "noise_std": noise_std, "dt": float(np.mean(steps)), "n_samples": len(y)}
    return ResidualDataset(mid, u, y, {**info, **(meta or {})})


def residuals_from_trajectory(
    traj: Any,
    target: ResidualTarget,
    noise_std: float = 0.0,
    seed: int | np.random.Generator | None = None,
    stop_at_violation: bool = True,
) -> ResidualDataset:
    """Measurements along a simulated ``Trajectory`` (true state ``x``, applied input ``u``).

    With ``stop_at_violation`` the data end at the first sample where a level of ``target`` is
    negative (the thesis collects "until a barrier level goes negative").
    """
    x, u, t = traj.x, traj.u[:-1], traj.t
    end = len(x)
    if stop_at_violation:
        bad = np.flatnonzero(np.any(target.levels(x) < 0, axis=1))
        if bad.size:
            end = int(bad[0]) + 1  # keep the interval that ends in the violation
    if end < 2:
        raise ValueError("the trajectory starts unsafe: no data before the first violation")
    return measure_residuals(
        x[:end],
        u[: end - 1],
        np.diff(t[:end]),
        target,
        noise_std,
        seed,
        meta={"stopped_at_violation": bool(end < len(x)), "t_end": float(t[end - 1])},
    )
