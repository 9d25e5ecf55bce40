"""Named parameters and checks on CasADi SX expressions, shared by the models and the barriers.

* :class:`Parameter`, :class:`ParameterSet` — named scalar SX parameters with finite defaults;
* :func:`as_sx` — numbers, nested lists and arrays to SX (MX refused);
* :func:`check_symbols`, :func:`check_finite_expression`, :func:`nonfinite_constants` — an
  expression depends on declared symbols only and holds no NaN/Inf;
* :func:`as_box` — ``(lower, upper)`` bounds to a checked ``(k, 2)`` array.

This module knows nothing of systems; :mod:`gpsafe.systems.lie` and
:mod:`gpsafe.systems.control_affine` build on it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "NotControlAffineError",
    "Parameter",
    "ParameterSet",
    "as_box",
    "as_sx",
    "check_finite_expression",
    "check_symbols",
    "nonfinite_constants",
    "symbol_ids",
]


class NotControlAffineError(ValueError):
    """Raised when ``F(x, u)`` is not affine in ``u`` (its Jacobian in ``u`` depends on ``u``)."""


@dataclass(frozen=True)
class Parameter:
    """One named scalar parameter: its SX symbol, default value and a short description."""

    name: str
    symbol: ca.SX
    default: float
    doc: str = ""


def _finite_float(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} must be a real number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, got {v}")
    return v


class ParameterSet:
    """An ordered set of named scalar SX parameters with defaults.

    ``add`` returns the symbol to use in expressions.  The order of addition is the order in the
    packed parameter vector ``symbols``.  Defaults must be finite (NaN/inf raise ``ValueError``).
    """

    def __init__(self, params: Iterable[Parameter] = ()) -> None:
        self._params: dict[str, Parameter] = {}
        for p in params:
            self._insert(p)

    # -- construction ---------------------------------------------------------------------------
    def _insert(self, p: Parameter) -> None:
        if not isinstance(p.name, str) or not p.name.isidentifier():
            raise ValueError(f"parameter name must be an identifier, got {p.name!r}")
        if p.name in self._params:
            raise ValueError(f"duplicate parameter name {p.name!r}")
        if not isinstance(p.symbol, ca.SX) or not p.symbol.is_scalar() or not p.symbol.is_symbolic():
            raise TypeError(f"parameter {p.name!r}: symbol must be a scalar symbolic casadi.SX")
        self._params[p.name] = Parameter(
            p.name, p.symbol, _finite_float(p.default, f"default of {p.name!r}"), p.doc
        )

    def add(self, name: str, default: float, doc: str = "") -> ca.SX:
        """Declare a parameter and return its SX symbol."""
        sym = ca.SX.sym(name)
        self._insert(Parameter(name, sym, default, doc))
        return sym

    def add_symbol(self, symbol: ca.SX, default: float, doc: str = "") -> ca.SX:
        """Declare an existing scalar SX symbol (named after the symbol) as a parameter."""
        if not isinstance(symbol, ca.SX) or not symbol.is_scalar() or not symbol.is_symbolic():
            raise TypeError("add_symbol expects a scalar symbolic casadi.SX")
        self._insert(Parameter(symbol.name(), symbol, default, doc))
        return symbol

    @classmethod
    def coerce(cls, params: ParameterSet | Iterable[Any] | Mapping[str, float] | None) -> ParameterSet:
        """Accept a ParameterSet, an iterable of ``Parameter`` / ``(symbol, default[, doc])`` or None."""
        if params is None:
            return cls()
        if isinstance(params, ParameterSet):
            return params
        if isinstance(params, Mapping):
            raise TypeError(
                "params given as a mapping of names has no symbols; use ParameterSet.add or "
                "(symbol, default) pairs, or ControlAffineSystem.from_functions"
            )
        out = cls()
        for item in params:
            if isinstance(item, Parameter):
                out._insert(item)
            elif isinstance(item, tuple) and len(item) in (2, 3):
                out.add_symbol(*item)
            else:
                raise TypeError(f"cannot interpret {item!r} as a parameter (want (symbol, default[, doc]))")
        return out

    def merged(self, other: ParameterSet) -> ParameterSet:
        """Union by name; the same name must be the same symbol (else ``ValueError``)."""
        out = ParameterSet(self)
        for p in other:
            if p.name in out._params:
                if not ca.is_equal(out._params[p.name].symbol, p.symbol):
                    raise ValueError(f"parameter {p.name!r} is declared twice with different symbols")
                continue
            out._insert(p)
        return out

    def with_defaults(self, **overrides: float) -> ParameterSet:
        """Copy with some defaults replaced (same symbols).  Unknown names raise ``KeyError``."""
        unknown = set(overrides) - set(self._params)
        if unknown:
            raise KeyError(f"unknown parameter(s) {sorted(unknown)}; known: {self.names}")
        return ParameterSet(
            Parameter(p.name, p.symbol, overrides.get(p.name, p.default), p.doc) for p in self
        )

    # -- access ---------------------------------------------------------------------------------
    def __iter__(self) -> Iterator[Parameter]:
        return iter(self._params.values())

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: object) -> bool:
        return name in self._params

    def __getitem__(self, name: str) -> ca.SX:
        if name not in self._params:  # a bare KeyError 'kk' named neither the set nor the known names
            raise KeyError(f"unknown parameter {name!r}; known: {self.names}")
        return self._params[name].symbol

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._params)

    @property
    def symbols(self) -> ca.SX:
        """Column of the parameter symbols in declaration order (0 x 1 when empty)."""
        return ca.vertcat(*[p.symbol for p in self]) if self._params else ca.SX(0, 1)

    @property
    def defaults(self) -> np.ndarray:
        return np.array([p.default for p in self], dtype=float)

    def as_dict(self) -> dict[str, float]:
        return {p.name: p.default for p in self}

    def vector(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """Defaults with ``values`` substituted by name; validates names and finiteness."""
        vec = self.defaults
        if values:
            index = {n: i for i, n in enumerate(self._params)}
            for k, v in values.items():
                if k not in index:
                    raise KeyError(f"unknown parameter {k!r}; known: {self.names}")
                vec[index[k]] = _finite_float(v, f"parameter {k!r}")
        return vec

    def __repr__(self) -> str:
        return "ParameterSet(" + ", ".join(f"{p.name}={p.default:g}" for p in self) + ")"


def as_sx(expr: Any, what: str = "expression") -> ca.SX:
    """Convert numbers, lists of SX/numbers and numpy arrays to a dense-or-sparse SX; MX is refused."""
    if isinstance(expr, ca.SX):
        return expr
    if isinstance(expr, ca.MX):
        raise TypeError(f"{what}: casadi.MX is not supported, build the model with casadi.SX")
    if isinstance(expr, (int, float, np.floating, np.integer, ca.DM)):
        return ca.SX(expr)
    if isinstance(expr, np.ndarray) and expr.dtype != object:
        return ca.SX(ca.DM(expr.astype(float)))
    if isinstance(expr, (list, tuple, np.ndarray)):
        rows = list(expr)
        if rows and all(isinstance(r, (list, tuple, np.ndarray)) for r in rows):
            return ca.vertcat(*[ca.horzcat(*[as_sx(e, what) for e in r]) for r in rows])
        return ca.vertcat(*[as_sx(e, what) for e in rows])
    raise TypeError(f"{what}: cannot convert {type(expr).__name__} to casadi.SX")


def symbol_ids(*groups: ca.SX) -> set[int]:
    ids: set[int] = set()
    for grp in groups:
        for i in range(grp.numel()):
            ids.add(grp[i].element_hash())
    return ids


def check_symbols(
    expr: ca.SX, allowed: Sequence[ca.SX], what: str, forbidden: Mapping[str, ca.SX] | None = None
) -> None:
    """Raise ``ValueError`` if ``expr`` depends on a forbidden symbol group or any undeclared symbol."""
    for label, sym in (forbidden or {}).items():
        if sym.numel() and ca.depends_on(expr, sym):
            used = [sym[i].name() for i in range(sym.numel()) if ca.depends_on(expr, sym[i])]
            raise ValueError(f"{what} depends on the {label} {', '.join(used)}; it must not")
    ok = symbol_ids(*allowed)
    stray = [s.name() for s in ca.symvar(expr) if s.element_hash() not in ok]
    if stray:
        raise ValueError(f"{what} depends on undeclared symbol(s) {stray}; declare them as parameters")


def nonfinite_constants(expr: ca.SX) -> list[float]:
    """The NaN/Inf numeric constants stored in the SX graph of ``expr`` (empty if there are none)."""
    if expr.nnz() == 0:
        return []
    fn = ca.Function("consts", ca.symvar(expr), [expr])
    bad = []
    for k in range(fn.n_instructions()):
        if fn.instruction_id(k) == ca.OP_CONST:
            c = fn.instruction_constant(k)
            if not math.isfinite(c):
                bad.append(c)
    return bad


def check_finite_expression(expr: ca.SX, what: str, params: ParameterSet | None = None) -> None:
    """Raise ``ValueError`` if ``expr`` holds a NaN/Inf constant, or becomes one once the parameters
    are replaced by their defaults (``1/m`` with ``m = 0``, ``log(p)`` with ``p < 0``).

    CasADi folds operations on constants, so substituting the defaults turns every parameter-only
    subexpression into a number; a non-finite number there would make the model NaN/Inf at every
    state.  State-dependent singularities (``1/x`` at ``x = 0``) are not reported.
    """
    bad = nonfinite_constants(expr)
    if bad:
        raise ValueError(f"{what} contains the non-finite constant(s) {sorted(set(map(str, bad)))}")
    if params is not None and len(params):
        sub = ca.substitute(expr, params.symbols, ca.SX(ca.DM(params.defaults)))
        bad = nonfinite_constants(sub)
        if bad:
            raise ValueError(
                f"{what} is not finite at the parameter values {params.as_dict()} (a parameter-only "
                f"subexpression evaluates to {sorted(set(map(str, bad)))}, e.g. a division by a zero "
                "parameter)"
            )


def as_box(bounds: Any, k: int, what: str, strict: bool = False) -> np.ndarray:
    """Return a (k, 2) array [lower, upper]; accepts (lo, hi) scalars/vectors or a (k, 2) array.

    ``strict``: at least one interval must have positive width (an input box whose every
    interval is ``lo == hi`` leaves the controller nothing to choose; a single pinned input, e.g.
    a dead actuator, is fine: the filter program eliminates it)."""
    if bounds is None:
        return np.tile([-np.inf, np.inf], (k, 1))
    try:
        arr = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"{what} must be (lower, upper) numbers or a ({k}, 2) array, got {bounds!r}"
        ) from exc
    if arr.ndim == 0:
        raise ValueError(
            f"{what} must be a (lower, upper) pair or a ({k}, 2) array, got the scalar {bounds!r}; "
            f"for a symmetric box write (-b, b)"
        )
    if arr.shape == (k, 2) and not (k == 2 and isinstance(bounds, tuple)):
        box = arr.copy()
    elif len(arr) == 2:
        try:
            lo = np.broadcast_to(np.asarray(bounds[0], dtype=float), (k,))
            hi = np.broadcast_to(np.asarray(bounds[1], dtype=float), (k,))
        except ValueError as exc:
            raise ValueError(
                f"{what}: lower and upper must be scalars or have {k} entries, got {bounds!r}"
            ) from exc
        box = np.column_stack([lo, hi])
    else:
        raise ValueError(f"{what} must be (lower, upper) or a ({k}, 2) array, got shape {arr.shape}")
    if np.isnan(box).any():
        raise ValueError(f"{what} contains NaN")
    if (box[:, 0] > box[:, 1]).any():
        raise ValueError(f"{what}: lower bound above upper bound: {box.tolist()}")
    if strict and (box[:, 0] >= box[:, 1]).all():
        raise ValueError(
            f"{what}: every interval has zero width (lower == upper): {box.tolist()}; the controller "
            "would have nothing to choose (one pinned input among others is fine)"
        )
    return box
