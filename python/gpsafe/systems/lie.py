"""Lie derivatives and relative-degree detection on CasADi SX.

The relative degree is a property of a model and an output (Definition 2.4.2), so this lives with
the models; :mod:`gpsafe.barriers` builds the HOCBF levels and the CLF terms on it.

``L_F h = (dh/dx) F`` for a scalar ``h`` and a field ``F`` with n rows (``F = f`` gives a scalar,
``F = g`` a 1 x m row).  The relative degree of ``h`` (Definition 2.4.2) is the smallest ``r`` with
``L_g L_f^{r-1} h`` not identically zero.

Detection, and the tolerance it uses
------------------------------------
For ``k = 0, 1, ...`` the row ``c_k = L_g L_f^k h`` is tested in two stages:

1. *Structural*: every stored entry of ``c_k`` is the constant 0 in the SX graph -> zero.
2. *Numeric*: otherwise ``c_k`` is evaluated at ``samples`` states drawn uniformly from the sampling
   box (``region`` argument, else ``system.x_region``, else ``[-1, 1]^n``) with the default parameter
   values.  ``c_k`` counts as zero if, at every sample where it is finite,
   ``max_j |c_k,j(x)| <= atol + rtol * ||d(L_f^k h)/dx|| * ||g(x)||_F`` — i.e. small relative to
   the size of the two factors it is made of (this catches cancellations such as
   ``sin^2 + cos^2 - 1`` that the SX graph keeps).  Defaults: ``rtol = 1e-9``, ``atol = 1e-12``.

The first ``k`` whose ``c_k`` is nonzero at some sample gives ``r = k + 1``.  States where ``c_k``
vanishes (e.g. ``L_g h = 2 x_1`` at ``x_1 = 0``) are singular points of the barrier; they are not an
error, but the constraint loses the input there.  If no ``k < max_order`` (default ``n``) is nonzero,
:class:`RelativeDegreeError` is raised.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from gpsafe.systems.symbolic import ParameterSet, as_box, as_sx, check_finite_expression, check_symbols

if TYPE_CHECKING:  # annotations only: control_affine builds on this module, not the reverse
    from gpsafe.systems.control_affine import ControlAffineSystem

__all__ = [
    "RelativeDegreeError",
    "lie_derivative",
    "lie_f_chain",
    "relative_degree",
    "scalar_function",
]

RTOL = 1e-9
ATOL = 1e-12


class RelativeDegreeError(ValueError):
    """``h`` has no relative degree on the sampled region (or an override is inconsistent)."""


def scalar_function(
    system: ControlAffineSystem, h: Any, what: str = "h", extra: Sequence[ca.SX] = ()
) -> ca.SX:
    """Validate that ``h`` is a scalar SX of the state and declared parameters only (not of ``u``)."""
    if isinstance(h, ca.MX):
        raise TypeError(f"{what} must be a casadi.SX expression, got casadi.MX")
    if callable(h) and not isinstance(h, ca.SX):
        h = h(system.x)
    h = as_sx(h, what)
    if h.numel() != 1:
        raise ValueError(f"{what} must be scalar, got shape {h.shape}")
    check_symbols(h, [system.x, system.p, *extra], what, forbidden={"input": system.u})
    check_finite_expression(h, what)
    return ca.densify(h)


def lie_derivative(h: ca.SX, x: ca.SX, field: ca.SX) -> ca.SX:
    """``(dh/dx) field`` for scalar ``h``; ``field`` must have ``len(x)`` rows."""
    h = as_sx(h, "h")
    field = as_sx(field, "field")
    if h.numel() != 1:
        raise ValueError(f"Lie derivative needs a scalar function, got shape {h.shape}")
    if field.size1() != x.numel():
        raise ValueError(f"vector field has {field.size1()} rows, state has {x.numel()}")
    return ca.mtimes(ca.jacobian(h, x), field)


def lie_f_chain(system: ControlAffineSystem, h: ca.SX, k: int) -> list[ca.SX]:
    """``[h, L_f h, ..., L_f^k h]``."""
    out = [h]
    for _ in range(k):
        out.append(lie_derivative(out[-1], system.x, system.f))
    return out


def _structurally_zero(expr: ca.SX) -> bool:
    return all(expr.nz[i].is_zero() for i in range(expr.nnz()))


def _sample_states(system: ControlAffineSystem, region: Any, samples: int, seed: int) -> np.ndarray:
    if region is not None:
        box = as_box(region, system.n, "region")
    elif system.x_region is not None:
        box = system.x_region
    else:
        box = np.tile([-1.0, 1.0], (system.n, 1))
    if not np.isfinite(box).all():
        raise ValueError("the sampling region for the relative-degree check must be bounded")
    rng = np.random.default_rng(seed)
    return rng.uniform(box[:, 0], box[:, 1], size=(samples, system.n))


def _numerically_zero(
    system: ControlAffineSystem,
    lfk: ca.SX,
    c: ca.SX,
    xs: np.ndarray,
    pv: np.ndarray,
    rtol: float,
    atol: float,
) -> tuple[bool, float]:
    """Numeric stage of the test; returns (is_zero, largest relative magnitude seen)."""
    grad = ca.jacobian(lfk, system.x)
    fn = ca.Function(
        "rd_check",
        [system.x, system.p],
        [ca.norm_inf(ca.densify(c)), ca.norm_2(ca.densify(grad)), ca.norm_fro(ca.densify(system.g))],
    )
    vals = np.asarray(fn.map(xs.shape[0])(xs.T, np.tile(pv[:, None], (1, xs.shape[0])))).reshape(3, -1)
    cmax, gradn, gn = vals
    finite = np.isfinite(cmax) & np.isfinite(gradn) & np.isfinite(gn)
    if not finite.any():
        raise RelativeDegreeError(
            "L_g L_f^k h is not finite at any sampled state; give a `region` where h is defined"
        )
    thresh = atol + rtol * gradn[finite] * gn[finite]
    ratio = cmax[finite] / np.maximum(thresh, np.finfo(float).tiny)
    return bool((cmax[finite] <= thresh).all()), float(ratio.max())


def relative_degree(
    system: ControlAffineSystem,
    h: Any,
    *,
    max_order: int | None = None,
    override: int | None = None,
    region: Any = None,
    samples: int = 64,
    seed: int = 0,
    rtol: float = RTOL,
    atol: float = ATOL,
    extra_params: ParameterSet | None = None,
) -> int:
    """Relative degree of ``h`` for ``system`` (see the module docstring for the test).

    ``extra_params`` declares symbols of ``h`` that are not system parameters (e.g. an obstacle
    centre); their defaults are used in the numeric stage.  ``override`` declares ``r`` and is
    checked, not trusted: :class:`RelativeDegreeError` if ``r > n``, if ``L_g L_f^{r-1} h`` is zero
    (structurally or at every sample), or if a lower-order ``L_g L_f^k h`` is nonzero (the input
    would appear in a level and the HOCBF terms would silently drop it).
    """
    extra = extra_params if extra_params is not None else ParameterSet()
    h = scalar_function(system, h, extra=[extra.symbols])
    if max_order is None:
        max_order = system.n
    if isinstance(max_order, bool) or not isinstance(max_order, (int, np.integer)) or max_order < 1:
        raise ValueError(f"max_order must be a positive integer, got {max_order!r}")
    max_order = int(max_order)
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    for label, tol in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(tol, (int, float, np.floating)) and np.isfinite(tol) and tol >= 0):
            raise ValueError(f"{label} must be a finite number >= 0, got {tol!r}")
    xs = _sample_states(system, region, samples, seed)
    subst = (extra.symbols, ca.SX(ca.DM(extra.defaults))) if len(extra) else None
    return _detect(system, h, max_order, override, xs, system.param_defaults, rtol, atol, subst)


def _detect(
    system: ControlAffineSystem,
    h: ca.SX,
    max_order: int,
    override: int | None,
    xs: np.ndarray,
    pv: np.ndarray,
    rtol: float,
    atol: float,
    subst: tuple[ca.SX, ca.SX] | None = None,
) -> int:
    """Core of the relative-degree test; ``subst`` replaces extra parameter symbols by values."""

    def _c(expr: ca.SX) -> ca.SX:
        return expr if subst is None else ca.substitute(expr, subst[0], subst[1])

    if override is not None:
        if isinstance(override, bool) or not isinstance(override, (int, np.integer)) or override < 1:
            raise ValueError(f"relative degree override must be a positive integer, got {override!r}")
        r = int(override)
        if r > system.n:
            raise RelativeDegreeError(
                f"relative degree override r={r} exceeds the state dimension n={system.n} "
                "(a relative degree is at most n)"
            )
        chain = lie_f_chain(system, h, r - 1)
        top = lie_derivative(chain[-1], system.x, system.g)
        if _structurally_zero(top):
            where = "identically zero"
        elif _numerically_zero(system, _c(chain[-1]), _c(top), xs, pv, rtol, atol)[0]:
            where = "zero at every sampled state"
        else:
            where = ""
        if where:
            raise RelativeDegreeError(
                f"relative degree override r={r}: L_g L_f^{r - 1} h is {where}, so the input does not "
                "reach that level (the relative degree is higher, or pick another `region`)"
            )
        for k in range(r - 1):
            ck = lie_derivative(chain[k], system.x, system.g)
            if not _structurally_zero(ck):
                zero, _ = _numerically_zero(system, _c(chain[k]), _c(ck), xs, pv, rtol, atol)
                if not zero:
                    raise RelativeDegreeError(
                        f"relative degree override r={r} contradicts the detected relative degree "
                        f"{k + 1}: L_g L_f^{k} h is nonzero, so the input already appears in level {k}"
                    )
        return r

    lfk = h
    worst = 0.0
    for k in range(max_order):
        ck = lie_derivative(lfk, system.x, system.g)
        if not _structurally_zero(ck):
            zero, ratio = _numerically_zero(system, _c(lfk), _c(ck), xs, pv, rtol, atol)
            worst = max(worst, ratio)
            if not zero:
                return k + 1
        lfk = lie_derivative(lfk, system.x, system.f)
    raise RelativeDegreeError(
        f"h has no relative degree <= {max_order} on the sampled region: L_g L_f^k h vanishes for all "
        f"k < {max_order} at {xs.shape[0]} sampled states (largest |L_g L_f^k h| / tolerance = {worst:.3g}); "
        "the input never reaches h, or choose another `region`, or set `relative_degree=` explicitly"
    )
