"""Turn the ways a user writes a signal of time (number, vector, callable, CasADi expression) into one
numeric callable ``t -> (k,)`` array, plus a JSON-friendly description of it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["TimeFunction", "as_time_function"]


class TimeFunction:
    """A validated vector-valued signal of time: ``f(t)`` returns a finite float array of size ``k``."""

    def __init__(
        self, fn: Callable[[float], Any], k: int, what: str, description: str, constant: bool
    ) -> None:
        self._fn = fn
        self.k = k
        self.what = what
        self.description = description
        self.constant = constant

    def __call__(self, t: float) -> np.ndarray:
        try:
            raw = self._fn(float(t))
        except Exception as exc:  # re-raised with context: which signal, at which time
            raise ValueError(f"{self.what}: evaluating at t = {t:g} failed: {exc}") from exc
        val = np.asarray(raw, dtype=float).reshape(-1)
        if val.size == 1 and self.k > 1:
            val = np.full(self.k, float(val[0]))
        if val.size != self.k:
            raise ValueError(f"{self.what} returned {val.size} values at t = {t:g}, expected {self.k}")
        if not np.isfinite(val).all():
            raise ValueError(f"{self.what} is not finite at t = {t:g}: {val}")
        return val

    def __repr__(self) -> str:
        return f"TimeFunction({self.what}: {self.description})"


def _casadi_function(expr: ca.SX | ca.MX, what: str) -> ca.Function:
    syms = ca.symvar(expr)
    if len(syms) > 1:
        raise ValueError(f"{what}: a CasADi expression of time must have one free symbol (t), has {syms}")
    t = syms[0] if syms else (ca.SX.sym("t") if isinstance(expr, ca.SX) else ca.MX.sym("t"))
    if t.numel() != 1:
        raise ValueError(f"{what}: the time symbol must be scalar, got shape {t.shape}")
    return ca.Function("signal", [t], [ca.densify(ca.vec(expr))])


def as_time_function(spec: Any, k: int, what: str, default: float) -> TimeFunction:
    """``spec`` is ``None`` (constant ``default``), a number or length-``k`` sequence (constant), a
    callable ``t -> number | array``, a CasADi SX/MX expression with one free scalar symbol (time)
    or a ``casadi.Function`` of one scalar input."""
    if spec is None:
        value = np.full(k, float(default))
        return TimeFunction(lambda _t: value, k, what, repr(float(default)), True)
    if isinstance(spec, (ca.SX, ca.MX)):
        fn = _casadi_function(spec, what)
        return TimeFunction(lambda t: np.asarray(fn(t)), k, what, f"casadi: {spec}", False)
    if isinstance(spec, ca.Function):
        if spec.n_in() != 1 or spec.numel_in(0) != 1:
            raise ValueError(f"{what}: a casadi.Function signal must take one scalar input (t)")
        return TimeFunction(lambda t: np.asarray(spec(t)), k, what, f"casadi.Function {spec.name()}", False)
    if callable(spec):
        name = getattr(spec, "__qualname__", None) or repr(spec)
        mod = getattr(spec, "__module__", "")
        return TimeFunction(spec, k, what, f"callable {mod}.{name}" if mod else f"callable {name}", False)
    try:
        value = np.asarray(spec, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what}: cannot use {type(spec).__name__} as a signal of time") from exc
    if value.size == 1:
        value = np.full(k, float(value[0]))
    if value.size != k:
        raise ValueError(f"{what} has {value.size} entries, expected 1 or {k}")
    if not np.isfinite(value).all():
        raise ValueError(f"{what} must be finite, got {value}")
    return TimeFunction(lambda _t: value, k, what, repr(value.tolist()), True)
