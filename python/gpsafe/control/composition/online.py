"""Online learning of barrier/CLF residuals during a run (Section 4.4.2), written once symbolically.

Each control interval ``[t⁻, t]`` gives the measurement (4.9) of the residual of a level ``ℓ``
(``β_{r−1}`` of an HOCBF, ``V`` of a CLF) at the midpoint ``x̄`` of the measured states::

    y = (ℓ(x) − ℓ(x⁻)) / (t − t⁻) − (L_f ℓ(x̄) + L_g ℓ(x̄) u⁻)

with ``u⁻`` the input applied over the interval; the point ``(x̄, y)`` is added to that level's GP
unless the interval starts at or after the fault detection time (data of a faulty actuator would
teach the GP the fault).  The controller keeps ``x⁻``, ``t⁻`` in its state; the same ``learn``
Function runs in the Python loop (through the Learner hook ``observe``) and in the C++ episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.barriers import CLF, HOCBF

__all__ = ["OnlineResiduals"]


class OnlineResiduals:
    """Learn ``targets`` — pairs ``(gp, barrier or CLF)`` — online (see the module doc).

    The GPs must be learners of the controller (the GPs of its :class:`~gpsafe.control.GPResidual` blocks) with
    ``add(x, y)`` (one unweighted part)."""

    def __init__(self, targets: Sequence[tuple[Any, HOCBF | CLF]]) -> None:
        if not targets:
            raise ValueError("online learning needs at least one (gp, barrier) pair")
        for gp, obj in targets:
            if not isinstance(obj, (HOCBF, CLF)):
                raise TypeError(f"online targets are HOCBFs or CLFs, got {type(obj).__name__}")
            if not callable(getattr(gp, "add", None)):
                raise ValueError(f"online learning needs GPs with add(x, y); {type(gp).__name__} has none")
        self.targets = list(targets)
        self.added = 0
        self.refused = 0

    def reset(self) -> None:
        self.added = 0
        self.refused = 0

    def state_vars(self, n: int) -> dict[str, float]:
        return {**{f"learn.x_prev[{i}]": 0.0 for i in range(n)}, "learn.t_prev": 0.0, "learn.has_prev": 0.0}

    def next_state(self, ctx: Any) -> dict[str, Any]:
        out = {f"learn.x_prev[{i}]": ctx.x[i] for i in range(ctx.n)}
        out.update({"learn.t_prev": ctx.t, "learn.has_prev": ca.SX(1.0)})
        return out

    def learn(self, ctx: Any, terms: Any, u_prev: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``(flags, points)`` over the controller's learners, as the native episode expects."""
        n = ctx.n
        x_prev = ca.vertcat(*[ctx.state(f"learn.x_prev[{i}]") for i in range(n)])
        t_prev, has_prev = ctx.state("learn.t_prev"), ctx.state("learn.has_prev")
        started_before = t_prev < ctx.knob("fault_time") - ctx.knob("fault_time_tol")
        on = ca.if_else(ca.logic_and(has_prev > 0, started_before), 1.0, 0.0)
        dt = ctx.t - t_prev
        mid = 0.5 * (ctx.x + x_prev)
        system = ctx.system
        pset = terms.params
        pvals = ca.DM(terms.z[terms.n_x :])
        flags, points = [], []
        for lr in ctx.learners:
            match = [obj for gp, obj in self.targets if gp is lr.gp]
            W = lr.parts if lr.native and _weighted(lr.gp) else 0
            if not match:
                flags.append(ca.SX(0.0))
                points.append(ca.SX.zeros(n + W + 1))
                continue
            obj = match[0]
            if W:
                raise ValueError("online learning of a weighted (compound) GP is not supported yet")
            if isinstance(obj, HOCBF):
                level, lf, lg = obj.levels[-1], obj.Lf_beta, obj.b
            else:
                level, lf, lg = obj.V, obj.LfV, obj.LgV
            f = ca.Function("level", [system.x, pset.symbols], [level, lf, ca.vec(lg)])
            l1 = f(ctx.x, pvals)[0]
            l0 = f(x_prev, pvals)[0]
            _, lf_m, lg_m = f(mid, pvals)
            y = (l1 - l0) / ca.if_else(dt > 0, dt, 1.0) - (lf_m + ca.dot(lg_m, u_prev))
            flags.append(on)
            points.append(ca.vertcat(mid, y))
        return ca.vertcat(*flags), ca.vertcat(*points)

    def add(self, ctrl: Any, flags: np.ndarray, points: np.ndarray) -> None:
        """Add the flagged points to their GPs (the Python loop's half of ``learn``)."""
        o = 0
        n = ctrl.n
        any_target = False
        took = False
        for k, lr in enumerate(ctrl.learners):
            W = lr.parts if lr.native and _weighted(lr.gp) else 0
            size = n + W + 1
            pt = points[o : o + size]
            o += size
            if not any(gp is lr.gp for gp, _ in self.targets):
                continue
            any_target = True
            if flags[k] > 0.5:
                lr.gp.add(pt[:n], float(pt[-1]))
                took = True
        if any_target:
            if took:
                self.added += 1
            else:
                self.refused += 1


def _weighted(gp: Any) -> bool:
    native = getattr(gp, "native", None)
    return bool(getattr(native, "weighted", False))
