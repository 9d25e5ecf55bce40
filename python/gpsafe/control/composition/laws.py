"""Control laws around the safety program: references, the goal's hybrid law, backup laws, costs.

Every law is written in generic arithmetic (numbers or CasADi symbols alike), so the Python step
and the compiled C++ episode policy use the same expression.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["BrakingLaw", "Goal", "QuadraticCost", "linear_feedback"]

Reference = Callable[[Any, Any], Any]


def linear_feedback(K: Any, x_desired: Any = None, u_bounds: Any = None) -> Reference:
    """``u_ref(t, x) = −K (x − x_d)`` (the robot's reference of (6.34)); with ``u_bounds`` (an
    ``(m, 2)`` box ``[lo, hi]`` per input) clipped to the box first — an open choice of (6.19a):
    the literal reading passes ``−K x`` to ``min ‖u − u_ref‖²`` as is."""
    Km = np.atleast_2d(np.asarray(K, dtype=float))
    xd = np.zeros(Km.shape[1]) if x_desired is None else np.asarray(x_desired, dtype=float).reshape(-1)
    if xd.size != Km.shape[1]:
        raise ValueError(f"x_desired needs {Km.shape[1]} entries, got {xd.size}")
    if not (np.isfinite(Km).all() and np.isfinite(xd).all()):
        raise ValueError("K and x_desired must be finite")
    box = None
    if u_bounds is not None:
        box = np.asarray(u_bounds, dtype=float).reshape(Km.shape[0], 2)
        if np.isnan(box).any() or (box[:, 0] > box[:, 1]).any():
            raise ValueError(f"u_bounds must be rows [lo, hi] with lo <= hi, got {box.tolist()}")

    def reference(t: Any, x: Any) -> Any:
        if isinstance(x, (ca.SX, ca.MX)):
            u = -ca.mtimes(ca.DM(Km), x - ca.DM(xd))
            return u if box is None else ca.fmin(ca.fmax(u, ca.DM(box[:, 0])), ca.DM(box[:, 1]))
        u = -Km @ (np.asarray(x, dtype=float) - xd)
        return u if box is None else np.clip(u, box[:, 0], box[:, 1])

    reference.__name__ = "linear_feedback" if box is None else "linear_feedback_clipped"
    return reference


class Goal:
    """``X_desired`` of the hybrid law (Section 6.5.2): inside ``‖x[states] − target‖ ≤ radius`` the
    input is ``sat(−K (x − x_d))`` instead of the program's."""

    def __init__(self, target: Any, radius: float, K: Any, states: Sequence[int] | None = None) -> None:
        self.target = np.asarray(target, dtype=float).reshape(-1)
        self.K = np.atleast_2d(np.asarray(K, dtype=float))
        self.states = list(range(self.target.size)) if states is None else list(states)
        if len(self.states) != self.target.size:
            raise ValueError("target needs one entry per selected state")
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive and finite, got {radius!r}")
        self.radius = float(radius)
        xd = np.zeros(self.K.shape[1])
        xd[self.states] = self.target
        self.x_desired = xd

    def inside(self, x: Any) -> Any:
        """1 inside the goal set (SX/MX expression or bool)."""
        if isinstance(x, (ca.SX, ca.MX)):
            return ca.norm_2(x[self.states] - ca.DM(self.target)) <= self.radius
        return bool(np.linalg.norm(np.asarray(x)[self.states] - self.target) <= self.radius)

    contains = inside

    def law(self, x: Any) -> Any:
        if isinstance(x, (ca.SX, ca.MX)):
            return -ca.mtimes(ca.DM(self.K), x - ca.DM(self.x_desired))
        return -self.K @ (np.asarray(x, dtype=float) - self.x_desired)


class BrakingLaw:
    """Hybrid braking law of Remark 4.5.1 as a backup: ``u = −u_max v/‖v‖`` (``0`` if ``v = 0``),
    ``v`` the state entries ``velocity`` (one per input); the filter projects it on the box."""

    __name__ = "braking"

    def __init__(self, u_max: Any, velocity: int | Sequence[int] = 0) -> None:
        self.u_max = np.atleast_1d(np.asarray(u_max, dtype=float)).reshape(-1)
        if not (np.isfinite(self.u_max).all() and (self.u_max >= 0).all()):
            raise ValueError("u_max must be finite and non-negative")
        self.velocity = [int(v) for v in np.atleast_1d(velocity)]

    def __call__(self, x: Any) -> Any:
        if isinstance(x, (ca.SX, ca.MX)):
            v = ca.vertcat(*[x[i] for i in self.velocity])
            nv = ca.norm_2(v)
            umax = ca.DM(np.broadcast_to(self.u_max, (v.numel(),)).copy())
            return ca.if_else(nv > 0, -umax * v / ca.fmax(nv, 1e-300), ca.DM.zeros(v.numel()))
        if x is None:
            raise ValueError("the braking law needs the state: call solve(..., state=x)")
        xv = np.asarray(x, dtype=float).reshape(-1)
        v = xv[self.velocity]
        nv = float(np.linalg.norm(v))
        return np.zeros(v.size) if nv == 0.0 else -np.broadcast_to(self.u_max, v.shape) * v / nv


class QuadraticCost:
    """Cost ``½ wᵀ H w + F(x)ᵀ w`` over ``w = [u; δ]`` (plant units): ``H`` constant SPD, ``F`` an SX
    of the system's state and parameters (or a constant).  Its unconstrained minimiser in ``u`` is the
    logged ``u_ref`` (for the ACC of (4.22), the force that holds the speed)."""

    def __init__(self, H: Any, F: Any = None) -> None:
        self.H = np.asarray(H, dtype=float)
        if self.H.ndim != 2 or self.H.shape[0] != self.H.shape[1] or not np.isfinite(self.H).all():
            raise ValueError(f"H must be a finite square matrix, got shape {self.H.shape}")
        self.F = F

    def F_expr(self, n_w: int) -> ca.SX:
        F = ca.DM.zeros(n_w, 1) if self.F is None else self.F
        Fs = ca.densify(ca.SX(F))
        if Fs.numel() != n_w:
            raise ValueError(f"F must have {n_w} entries (w = [u; delta]), got {Fs.numel()}")
        return ca.vec(Fs)
