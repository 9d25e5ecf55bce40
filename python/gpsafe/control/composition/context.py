"""The symbols of one control step, and what constraint blocks read from them.

A :class:`StepContext` is built once by :class:`~gpsafe.control.composition.controller.SafeController` and
handed to every block, which writes its data as CasADi ``SX`` expressions of it.  The same
expressions are evaluated numerically by the Python step and compiled into the C++ episode policy:

* ``x`` (n), ``t`` — the measured state and the time;
* ``g`` — the posteriors of every learner the blocks use, stacked as the native episode builds them
  (per GP: mean (P) then covariance (P×P, column-major)); :meth:`StepContext.posterior` slices it;
* ``s`` — the controller state (dynamic controllers; empty otherwise);
* ``k`` — run-time settings that are not state (e.g. the fault detection time), numbers in the
  Python step and constants in a compiled policy;
* :meth:`StepContext.terms` — the barrier and CLF terms (:func:`gpsafe.barriers.compile_terms`) at
  ``x`` with the current parameter values;
* :meth:`StepContext.family_terms` — a barrier family's terms at ``x`` for its data, which are
  run-time values in ``k`` (entries ``"<family>[i,j]"``), so new data need no rebuild.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["Learner", "StepContext", "learner_of", "nonneg_sqrt"]


def nonneg_sqrt(v: Any) -> Any:
    """``sqrt(max(v, 0))``: a variance that rounding made slightly negative is 0 (a NaN stays NaN)."""
    return ca.sqrt(ca.if_else(v > 0, v, ca.if_else(v == v, 0.0, v)))


@dataclass(frozen=True)
class Learner:
    """One GP slot of the context: its posterior of ``parts`` (P) at the measured state.

    ``native`` learners (backed by the C++ GP core) give the joint posterior of their parts, also
    inside the C++ episode; any other regressor with ``predict(X, return_std=True)`` (e.g. a fitted
    scikit-learn GP) is one part with variance ``std²`` and runs in the Python loop only."""

    gp: Any
    parts: int
    native: bool

    def posterior(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (P) and covariance (P×P) at ``x`` (numbers)."""
        if self.native:
            mean, cov = _core_of(self.gp).parts_posterior(np.ascontiguousarray(x, dtype=float))
            return np.asarray(mean, dtype=float), np.asarray(cov, dtype=float)
        mean, std = self.gp.predict(np.asarray(x, dtype=float).reshape(1, -1), return_std=True)
        m, s = float(np.ravel(mean)[0]), float(np.ravel(std)[0])
        return np.array([m]), np.array([[s * s]])


def _core_of(gp: Any) -> Any:
    core = getattr(type(gp), "native", None)
    return gp.native if core is not None else gp.__dict__["_core"]


def learner_of(gp: Any) -> Learner:
    """The :class:`Learner` slot of a fitted regressor (clear errors for anything else)."""
    if gp is None:
        raise TypeError("this block needs a fitted GP (got None)")
    if getattr(type(gp), "native", None) is not None or "_core" in getattr(gp, "__dict__", {}):
        try:
            core = _core_of(gp)
        except Exception as exc:
            raise ValueError(f"the GP is not fitted: call fit(...) first ({exc})") from exc
        return Learner(gp, int(core.n_parts), True)
    if hasattr(gp, "_core") or hasattr(gp, "native"):
        raise ValueError("the GP is not fitted: call fit(...) first")
    if not callable(getattr(gp, "predict", None)):
        raise TypeError(f"a learner needs predict(X, return_std=True), got {type(gp).__name__}")
    return Learner(gp, 1, False)


class StepContext:
    """Symbols of one step (see the module doc).  Built by the controller; blocks only read it."""

    def __init__(
        self,
        system: Any,
        learners: Sequence[Learner],
        terms: Any,
        state_names: Sequence[str],
        knob_names: Sequence[str],
        u_bounds: tuple[np.ndarray, np.ndarray],
    ) -> None:
        self.system = system
        self.n, self.m = system.n, system.m
        self.learners = tuple(learners)
        self.G = sum(lr.parts + lr.parts**2 for lr in self.learners)
        self.state_names = tuple(state_names)
        self.knob_names = tuple(knob_names)
        self.x = ca.SX.sym("x", self.n)
        self.t = ca.SX.sym("t")
        self.g = ca.SX.sym("g", self.G)
        self.s = ca.SX.sym("s", len(self.state_names))
        self.k = ca.SX.sym("k", len(self.knob_names))
        self.lb, self.ub = (np.asarray(v, dtype=float) for v in u_bounds)
        self._terms_fn = terms
        self._terms: dict[str, ca.SX] | None = None
        self._family_terms: dict[int, tuple[ca.SX, ...]] = {}
        self.u_ref: ca.SX = ca.SX.zeros(self.m)
        #: data written so far by the constraint blocks, by constraint name (modifiers read it)
        self.rows: dict[str, dict[str, Any]] = {}

    # -- inputs ---------------------------------------------------------------------------------
    @property
    def inputs(self) -> list[ca.SX]:
        return [self.x, self.t, self.g, self.s, self.k]

    def terms(self) -> dict[str, ca.SX]:
        """Every barrier/CLF term by name (``"<barrier>.a"`` …) at ``x``, current parameters."""
        if self._terms is None:
            T = self._terms_fn
            if T is None:
                self._terms = {}
            else:
                z = ca.vertcat(self.x, ca.DM(T.z[T.n_x :]))
                self._terms = {k: ca.vec(v) for k, v in T.function.call({"z": z}).items()}
        return self._terms

    def term(self, name: str) -> ca.SX:
        terms = self.terms()
        if name not in terms:
            raise KeyError(f"no term {name!r}; known: {sorted(terms)}")
        return terms[name]

    def family_data(self, family: Any) -> ca.SX:
        """The data of ``family`` (an :class:`~gpsafe.barriers.HOCBFFamily`) as a d×k SX of the
        run-time values ``k``: column ``i`` is member ``i``'s ``θ``."""
        first = f"{family.name}[0,0]"
        if first not in self.knob_names:
            raise KeyError(f"barrier family {family.name!r} has no run-time data in this controller")
        o = self.knob_names.index(first)
        return ca.reshape(self.k[o : o + family.k * family.d], family.d, family.k)

    def family_terms(self, family: Any) -> tuple[ca.SX, ...]:
        """``(h, beta, a, b, Lf_beta)`` (1×k, r×k, 1×k, m×k, 1×k) of every member of ``family`` at ``x``
        (one mapped call, built once per context)."""
        key = id(family)
        if key not in self._family_terms:
            self._family_terms[key] = family.terms(self.x, self.family_data(family))
        return self._family_terms[key]

    def posterior(self, gp: Any) -> tuple[ca.SX, ca.SX]:
        """Mean (P column) and covariance (P×P) of learner ``gp`` at the measured state."""
        o = 0
        for lr in self.learners:
            P = lr.parts
            if lr.gp is gp:
                return self.g[o : o + P], ca.reshape(self.g[o + P : o + P + P * P], P, P)
            o += P + P * P
        raise KeyError(f"{type(gp).__name__} is not a learner of this controller")

    def state(self, name: str) -> ca.SX:
        return self.s[self.state_names.index(name)]

    def knob(self, name: str) -> ca.SX:
        return self.k[self.knob_names.index(name)]

    @property
    def fault_active(self) -> ca.SX:
        """1 from the fault detection time on (the knob ``fault_time``; never when it is +inf)."""
        if "fault_time" not in self.knob_names:
            return ca.SX(0.0)
        return ca.if_else(self.t >= self.knob("fault_time"), 1.0, 0.0)


def finite_or_raise(value: float | None, name: str, *, allow_none: bool = True) -> float:
    """``value`` as a float; ``None`` → +inf if allowed; NaN/Inf and non-numbers are refused."""
    if value is None and allow_none:
        return math.inf
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number{' or None' if allow_none else ''}, got {value!r}")
    if not math.isfinite(float(value)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(value)
