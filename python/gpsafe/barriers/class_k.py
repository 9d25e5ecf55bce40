"""Class-K functions for HOCBF levels and CLF rates, as callables on CasADi SX.

The thesis's three forms (4.23)-(4.25) with gain ``k``:

* form 1, ``linear(k)``:    ``alpha(s) = k s``
* form 2, ``quadratic(k)``: ``alpha(s) = (k s)^2``
* form 3, ``sqrt(k)``:      ``alpha(s) = sqrt(k s)``

Forms 2 and 3 are class K only on ``s >= 0``: ``(k s)^2`` is positive for ``s < 0`` (it pushes the
wrong way outside the safe set) and ``sqrt(k s)`` is NaN there.  HOCBF levels are evaluated outside
their sets too (data collection runs until a level goes negative; levels ``beta_i``, ``i >= 1``, can
be negative while ``h > 0``), so **by default** the sign-preserving (extended class-K) variants are
used, which agree with the thesis forms for ``s >= 0``:

* ``quadratic(k)`` -> ``(k s) |k s|``            (``= k' s|s|`` with ``k' = k^2``)
* ``sqrt(k)``      -> ``sign(s) sqrt(k |s|)``

Pass ``sign_preserving=False`` for the literal thesis forms.  Note that the square-root forms have
an infinite slope at 0, so a level built on them (``L_f sqrt(k beta)``) is unbounded near
``beta = 0``; that is inherent to form 3.

Gains may be numbers (must be finite and > 0) or SX symbols (e.g. declared barrier parameters, so
they can be tuned without rebuilding).  Any callable ``SX -> SX`` is accepted via :func:`~gpsafe.barriers.as_class_k`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["ClassK", "as_class_k", "custom", "linear", "quadratic", "sqrt"]


@dataclass(frozen=True)
class ClassK:
    """A named class-K function ``alpha: SX -> SX``."""

    name: str
    fn: Callable[[ca.SX], ca.SX] = field(repr=False)

    def __call__(self, s: Any) -> Any:
        return self.fn(s)


def _gain(k: Any) -> Any:
    if isinstance(k, ca.SX):
        if not k.is_scalar():
            raise ValueError(f"class-K gain must be scalar, got shape {k.shape}")
        return k
    if isinstance(k, ca.MX):
        raise TypeError("class-K gain must be a number or casadi.SX, got casadi.MX")
    try:
        kv = float(k)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"class-K gain must be a number or SX, got {k!r}") from exc
    if not math.isfinite(kv) or kv <= 0:
        raise ValueError(f"class-K gain must be finite and positive, got {kv}")
    return kv


def linear(k: Any = 1.0) -> ClassK:
    """Form 1 (4.23): ``k s``."""
    kk = _gain(k)
    return ClassK(f"linear({k})", lambda s: kk * s)


def quadratic(k: Any = 1.0, sign_preserving: bool = True) -> ClassK:
    """Form 2 (4.24): ``(k s)^2``; sign-preserving ``(k s)|k s|`` by default (see module doc)."""
    kk = _gain(k)
    if sign_preserving:
        return ClassK(f"quadratic({k}, sign_preserving)", lambda s: (kk * s) * ca.fabs(kk * s))
    return ClassK(f"quadratic({k})", lambda s: (kk * s) ** 2)


def sqrt(k: Any = 1.0, sign_preserving: bool = True) -> ClassK:
    """Form 3 (4.25): ``sqrt(k s)``; sign-preserving ``sign(s) sqrt(k|s|)`` by default."""
    kk = _gain(k)
    if sign_preserving:
        return ClassK(f"sqrt({k}, sign_preserving)", lambda s: ca.sign(s) * ca.sqrt(kk * ca.fabs(s)))
    return ClassK(f"sqrt({k})", lambda s: ca.sqrt(kk * s))


def custom(fn: Callable[[ca.SX], Any], name: str | None = None, check: bool = True) -> ClassK:
    """Wrap a user callable on SX.

    With ``check`` the callable is traced once on a scalar SX symbol (must return a scalar) and
    evaluated on ``[0, 10]``: ``alpha(0) != 0`` raises ``ValueError``; a decrease warns.
    """
    if not callable(fn):
        raise TypeError(f"class-K function must be callable, got {type(fn).__name__}")
    label = name or getattr(fn, "__name__", "custom")
    if check:
        s = ca.SX.sym("s")
        try:
            out = fn(s)
        except Exception as exc:
            raise TypeError(f"class-K callable {label!r} failed on a casadi.SX argument: {exc}") from exc
        if not isinstance(out, (ca.SX, int, float)):
            raise TypeError(f"class-K callable {label!r} must return casadi.SX, got {type(out).__name__}")
        out = ca.SX(out)
        if out.numel() != 1:
            raise ValueError(f"class-K callable {label!r} must return a scalar, got shape {out.shape}")
        syms = [v for v in ca.symvar(out) if not ca.is_equal(v, s)]
        if not syms:  # only numeric checks for closed-form functions of s
            f = ca.Function("alpha", [s], [out])
            grid = np.linspace(0.0, 10.0, 101)
            vals = np.asarray(f.map(grid.size)(grid[None, :])).reshape(-1)
            if not abs(vals[0]) <= 1e-12:
                raise ValueError(f"class-K callable {label!r}: alpha(0) = {vals[0]:g}, must be 0")
            if np.any(np.diff(vals) < -1e-12 * (1 + np.abs(vals[1:]))):
                warnings.warn(f"class-K callable {label!r} decreases on [0, 10]", UserWarning, stacklevel=2)
    return ClassK(label, fn)


def as_class_k(obj: Any) -> ClassK:
    """Numbers -> ``linear(k)``; ``ClassK`` as is; other callables via :func:`custom`."""
    if isinstance(obj, ClassK):
        return obj
    if isinstance(obj, (int, float, np.floating, np.integer)) or isinstance(obj, ca.SX):
        return linear(obj)
    if callable(obj):
        return custom(obj)
    raise TypeError(f"cannot use {obj!r} as a class-K function")
