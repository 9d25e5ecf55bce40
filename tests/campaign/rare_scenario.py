"""A scenario whose violation probability is known in closed form (the rare-event tests and
``bench/bench_rare.py``).

A scalar integrator ``x' = u`` under a proportional controller ``u = -k x`` (held over each period
``dt``) with a constant actuator bias ``b`` from ``t = 0``: ``x_{i+1} = a x_i + dt b`` with
``a = 1 - k dt``, so ``x_i = a^i x0 + (1 - a^i) b / k``. With ``x0 <= 0 <= b`` the sequence rises
monotonically, its maximum is the last sample ``x_N = a^N x0 + (1 - a^N) b / k``, and the run
violates ``h = x_max - x`` iff ``x_N > x_max`` (up to the scale-aware tolerance): a half-plane of
the box ``(x0, b) in [-1, 0] x [0, 1]``. The violation probability under the uniform law is the
area of the corner triangle it cuts, ``delta^2 / (2 c_x c_b)`` with ``c_x = a^N``,
``c_b = (1 - a^N) / k`` and ``delta = c_x·0 + c_b·1 - x_max`` (:func:`exact_rate`; bracketed by
the same formula at shifted thresholds for the tolerance and the integrator's error:
:func:`rate_bounds`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from gpsafe import ControlAffineSystem
from gpsafe.faults import ActuatorFault
from gpsafe.protocols import ControlOutput
from gpsafe.scenario import Scenario

K, DT, STEPS = 1.0, 0.1, 10
A = 1.0 - K * DT
CX, CB = A**STEPS, (1.0 - A**STEPS) / K
X_MAX = {"1e-2": CB - float(np.sqrt(2e-2 * CX * CB)), "1e-5": CB - float(np.sqrt(2e-5 * CX * CB))}

x, u = ca.SX.sym("x"), ca.SX.sym("u")
line = ControlAffineSystem(x, u, ca.SX(0), ca.SX(1), u_bounds=[(-10, 10)])


def exact_rate(x_max: float) -> float:
    """The area of ``{c_x x0 + c_b b > x_max}`` in ``[-1, 0] x [0, 1]`` (a corner triangle)."""
    delta = CB - x_max
    if not 0 <= delta <= min(CX, CB):
        raise ValueError("x_max outside the corner-triangle range of this formula")
    return delta**2 / (2 * CX * CB)


def rate_bounds(x_max: float, integration_error: float = 1e-8) -> tuple[float, float]:
    """The true rate of the scenario bracketed: a violation is ``x_N > x_max + tol·scale`` with
    ``tol = 1e-6`` and the run's scale ``max(1, max |h|)`` in ``[1, 1 + x_max]`` (``|h| <= x_max
    + 1`` on the box), and CVODE's ``x_N`` is within ``integration_error`` of the recursion."""
    scale_hi = 1.0 + x_max
    lo = exact_rate(x_max + 1e-6 * scale_hi + integration_error)
    hi = exact_rate(x_max + 1e-6 - integration_error)
    return lo, hi


def make(x_max: float, name: str) -> Scenario:
    def realise(v):
        return {"x0": [v["x0"]], "fault": ActuatorFault(0.0, bias=[v["b"]])}

    return Scenario(name, line, line, {"top": lambda s: x_max - s[0]}, STEPS * DT, DT, [0.0],
                    space={"x0": (-1.0, 0.0), "b": (0.0, 1.0)}, realise=realise)  # fmt: skip


def scenario_1e2() -> Scenario:
    return make(X_MAX["1e-2"], "line-1e-2")


def scenario_1e5() -> Scenario:
    return make(X_MAX["1e-5"], "line-1e-5")


class Proportional:
    """``u = -k x`` (a user policy: ``reset()`` and ``step(t, x)``)."""

    def reset(self) -> None:
        pass

    def step(self, t, x):
        return ControlOutput(np.array([-K * float(x[0])]))


def proportional(sc):
    return Proportional()
