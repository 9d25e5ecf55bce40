"""Symbolic control-affine models ``xdot = f(x, p) + g(x, p) u`` on CasADi SX.

A :class:`ControlAffineSystem` owns the state symbol ``x`` (n), the input symbol ``u`` (m), the drift
``f`` (n x 1), the gain ``g`` (n x m) and a :class:`ParameterSet` of named scalar parameters with
defaults.  Parameters are symbols (not numbers baked into the expressions) so that one compiled
function serves every parameter value, and so that the same model can be exported (C code, later
FMU/Modelica) with its parameters intact.

The nominal model and the true plant are two instances; the uncertainty is their difference
(:meth:`ControlAffineSystem.uncertainty`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "CodegenResult",
    "ControlAffineSystem",
    "NotControlAffineError",
    "Parameter",
    "ParameterSet",
    "as_sx",
    "check_finite_expression",
    "check_symbols",
    "nonfinite_constants",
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


def _symbol_ids(*groups: ca.SX) -> set[int]:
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
            raise ValueError(f"{what} depends on the {label} {sym}; it must not")
    ok = _symbol_ids(*allowed)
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


@dataclass(frozen=True)
class CodegenResult:
    """Files written by :meth:`ControlAffineSystem.codegen` and the C function names inside."""

    c_file: Path
    h_file: Path | None
    functions: tuple[str, ...]


class ControlAffineSystem:
    """``xdot = f(x, p) + g(x, p) u`` with named parameters, input bounds and names.

    Parameters
    ----------
    x, u:
        Purely symbolic SX column vectors (n x 1, m x 1).
    f, g:
        Drift (n x 1) and gain (n x m) SX expressions of ``x`` and the parameters only.
    params:
        A :class:`ParameterSet` (or ``(symbol, default)`` pairs) declaring every non-state symbol.
    u_bounds:
        ``(lower, upper)`` per input (scalars broadcast); ``None`` means unbounded.
    x_region:
        Optional ``(lower, upper)`` box of the operating region; used to sample states for the
        numeric relative-degree check (default ``[-1, 1]^n`` when not given).
    """

    def __init__(
        self,
        x: ca.SX,
        u: ca.SX,
        f: Any,
        g: Any,
        params: ParameterSet | Iterable[Any] | None = None,
        u_bounds: tuple[Any, Any] | np.ndarray | None = None,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        name: str = "system",
        x_region: tuple[Any, Any] | np.ndarray | None = None,
    ) -> None:
        for sym, label in ((x, "x"), (u, "u")):
            if not isinstance(sym, ca.SX):
                raise TypeError(f"{label} must be a casadi.SX symbol, got {type(sym).__name__}")
            if (
                not sym.is_column()
                or not sym.is_valid_input()
                or sym.numel() == 0
                or sym.nnz() != sym.numel()
            ):
                raise ValueError(
                    f"{label} must be a dense purely symbolic SX column vector, got shape {sym.shape}"
                )
        if ca.depends_on(x, u) or _symbol_ids(x) & _symbol_ids(u):
            raise ValueError("x and u share symbols")
        if not name.isidentifier():
            raise ValueError(f"name must be a C identifier, got {name!r}")
        self.name = name
        self.x = x
        self.u = u
        self.params = ParameterSet.coerce(params)
        n, m = x.numel(), u.numel()
        f = as_sx(f, "f")
        g = as_sx(g, "g")
        if f.shape == (1, n) and n > 1:
            f = f.T
        if f.shape != (n, 1):
            raise ValueError(f"f must have shape ({n}, 1), got {f.shape}")
        if m == 1 and g.shape == (1, n) and n > 1:
            g = g.T
        if g.shape != (n, m):
            raise ValueError(f"g must have shape ({n}, {m}), got {g.shape}")
        p = self.params.symbols
        for expr, what in ((f, "f"), (g, "g")):
            check_symbols(expr, [x, p], what, forbidden={"input u": u})
        if _symbol_ids(p) & _symbol_ids(x, u):
            raise ValueError("a parameter symbol is also a state or input symbol")
        for expr, what in ((f, "f"), (g, "g")):
            check_finite_expression(expr, f"model {name!r}: {what}", self.params)
        self.f = f
        self.g = g
        self.state_names = self._names(state_names, n, "x", "state_names")
        self.input_names = self._names(input_names, m, "u", "input_names")
        self.u_bounds = self._box(u_bounds, m, "u_bounds", strict=True)
        self.x_region = None if x_region is None else self._box(x_region, n, "x_region")
        self._fns: dict[str, ca.Function] = {}

    # -- validation helpers ---------------------------------------------------------------------
    @staticmethod
    def _names(names: Sequence[str] | None, k: int, prefix: str, what: str) -> tuple[str, ...]:
        if names is None:
            return tuple(f"{prefix}{i + 1}" for i in range(k))
        names = tuple(names)
        if len(names) != k:
            raise ValueError(f"{what} has {len(names)} entries, expected {k}")
        if len(set(names)) != k or not all(isinstance(s, str) and s for s in names):
            raise ValueError(f"{what} must be distinct non-empty strings, got {names}")
        return names

    @staticmethod
    def _box(bounds: Any, k: int, what: str, strict: bool = False) -> np.ndarray:
        """Return a (k, 2) array [lower, upper]; accepts (lo, hi) scalars/vectors or a (k, 2) array.

        ``strict``: every interval must have positive width (an input box ``lo == hi`` leaves the
        controller nothing to choose)."""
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
        if strict and (box[:, 0] >= box[:, 1]).any():
            raise ValueError(f"{what}: an interval has zero width (lower == upper): {box.tolist()}")
        return box

    # -- alternative constructors ---------------------------------------------------------------
    @classmethod
    def from_functions(
        cls,
        f: Callable[[ca.SX, Mapping[str, ca.SX]], Any],
        g: Callable[[ca.SX, Mapping[str, ca.SX]], Any],
        n: int,
        m: int,
        params: Mapping[str, float] | ParameterSet | None = None,
        **kwargs: Any,
    ) -> ControlAffineSystem:
        """Trace plain Python functions ``f(x, p)``, ``g(x, p)`` with SX symbols.

        ``p`` is a mapping from parameter name to its SX symbol; the functions must use operations
        CasADi understands (arithmetic, ``casadi.sin`` ...).  ``params`` maps names to defaults.
        """

        def _count(v: Any) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0

        if not (_count(n) and _count(m)):
            raise ValueError(f"n and m must be positive integers, got n={n!r}, m={m!r}")
        n, m = int(n), int(m)
        pset = params if isinstance(params, ParameterSet) else ParameterSet()
        if not isinstance(params, ParameterSet):
            for k, v in (params or {}).items():
                pset.add(k, v)
        x = ca.SX.sym("x", n)
        u = ca.SX.sym("u", m)
        psyms = {p.name: p.symbol for p in pset}
        return cls(x, u, as_sx(f(x, psyms), "f(x, p)"), as_sx(g(x, psyms), "g(x, p)"), pset, **kwargs)

    @classmethod
    def from_dynamics(
        cls,
        x: ca.SX,
        u: ca.SX,
        F: Any,
        params: ParameterSet | Iterable[Any] | None = None,
        *,
        samples: int = 16,
        seed: int = 0,
        tol: float = 1e-9,
        **kwargs: Any,
    ) -> ControlAffineSystem:
        """Split ``xdot = F(x, u)`` into ``f = F(x, 0)`` and ``g = dF/du``.

        Control-affinity means ``dF/du`` does not depend on ``u``.  The test is symbolic first
        (``casadi.depends_on`` on the Jacobian, then on its ``casadi.simplify``-ed form); if the
        Jacobian still depends on ``u`` it is evaluated at ``samples`` random ``(x, u)`` pairs and
        compared with its value at ``u = 0`` (relative tolerance ``tol``), so expressions that merely
        *look* non-affine are accepted.  The states are drawn from ``x_region`` (when given in
        ``kwargs``, else ``[-1, 1]^n``) and the inputs from the finite ``u_bounds`` (else
        ``[-10, 10]^m``), i.e. where the model is meant to be used.  Otherwise
        :class:`NotControlAffineError` names the offending entries.
        """
        F = as_sx(F, "F(x, u)")
        n = x.numel()
        if F.shape == (1, n) and n > 1:
            F = F.T
        if F.shape != (n, 1):
            raise ValueError(f"F must have shape ({n}, 1), got {F.shape}")
        pset = ParameterSet.coerce(params)
        check_symbols(F, [x, u, pset.symbols], "F(x, u)")
        J = ca.jacobian(F, u)
        zero_u = ca.SX.zeros(u.shape)
        if ca.depends_on(J, u) and ca.depends_on(ca.simplify(J), u):
            m = u.numel()
            xbox = cls._box(kwargs.get("x_region"), n, "x_region")
            xbox = np.where(np.isfinite(xbox), xbox, np.tile([-1.0, 1.0], (n, 1)))
            ubox = cls._box(kwargs.get("u_bounds"), m, "u_bounds")
            ubox = np.where(np.isfinite(ubox), ubox, np.tile([-10.0, 10.0], (m, 1)))
            p = pset.symbols
            jf = ca.Function("J", [x, u, p], [ca.densify(J)])
            rng = np.random.default_rng(seed)
            pv = pset.defaults
            bad: set[tuple[int, int]] = set()
            for _ in range(samples):
                xs = rng.uniform(xbox[:, 0], xbox[:, 1])
                us = rng.uniform(ubox[:, 0], ubox[:, 1])
                j1 = np.asarray(jf(xs, us, pv))
                j0 = np.asarray(jf(xs, np.zeros(m), pv))
                diff = (np.abs(j1 - j0) > tol * (1.0 + np.abs(j0))) | (np.isfinite(j1) != np.isfinite(j0))
                bad.update(zip(*np.nonzero(diff), strict=True))
            if bad:
                entries = ", ".join(f"dF{i + 1}/du{j + 1}" for i, j in sorted(bad))
                raise NotControlAffineError(f"F(x, u) is not affine in u: {entries} depend(s) on u")
        g = ca.substitute(J, u, zero_u)
        f = ca.substitute(F, u, zero_u)
        return cls(x, u, f, g, pset, **kwargs)

    # -- basic properties -----------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.x.numel()

    @property
    def m(self) -> int:
        return self.u.numel()

    @property
    def p(self) -> ca.SX:
        """Column of parameter symbols (0 x 1 if none)."""
        return self.params.symbols

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.params.names

    @property
    def param_defaults(self) -> np.ndarray:
        return self.params.defaults

    def rhs(self, u: ca.SX | None = None) -> ca.SX:
        """``f + g u`` as SX (with the system's own ``u`` unless another is given)."""
        return self.f + ca.mtimes(self.g, self.u if u is None else u)

    def with_params(self, **overrides: float) -> ControlAffineSystem:
        """Same symbols and expressions, different parameter defaults."""
        return ControlAffineSystem(
            self.x,
            self.u,
            self.f,
            self.g,
            self.params.with_defaults(**overrides),
            u_bounds=self.u_bounds,
            state_names=self.state_names,
            input_names=self.input_names,
            name=self.name,
            x_region=self.x_region,
        )

    # -- Lie derivatives (thin wrappers over gpsafe.barriers.lie) --------------------------------
    def lie(self, h: Any, field: str | ca.SX = "f") -> ca.SX:
        """``L_field h``: ``field`` is ``"f"``, ``"g"`` or any SX with n rows."""
        from gpsafe.barriers.lie import lie_derivative

        vf = {"f": self.f, "g": self.g}.get(field, field) if isinstance(field, str) else field
        if isinstance(vf, str):
            raise ValueError(f"field must be 'f', 'g' or an SX, got {field!r}")
        return lie_derivative(h, self.x, vf)

    def relative_degree(self, h: Any, **kwargs: Any) -> int:
        """Relative degree of ``h``; see :func:`gpsafe.barriers.lie.relative_degree`."""
        from gpsafe.barriers.lie import relative_degree

        return relative_degree(self, h, **kwargs)

    # -- numeric evaluation ---------------------------------------------------------------------
    def function(self, which: str = "rhs") -> ca.Function:
        """Cached CasADi Functions: ``rhs(x, u, p)``, ``f(x, p)``, ``g(x, p)``, ``rhs_jac_x(x, u, p)``."""
        if which not in self._fns:
            x, u, p = self.x, self.u, self.p
            if which == "rhs":
                fn = ca.Function(f"{self.name}_rhs", [x, u, p], [self.rhs()], ["x", "u", "p"], ["xdot"])
            elif which == "f":
                fn = ca.Function(f"{self.name}_f", [x, p], [self.f], ["x", "p"], ["f"])
            elif which == "g":
                fn = ca.Function(f"{self.name}_g", [x, p], [ca.densify(self.g)], ["x", "p"], ["g"])
            elif which == "rhs_jac_x":
                jac = ca.densify(ca.jacobian(self.rhs(), x))
                fn = ca.Function(f"{self.name}_rhs_jac_x", [x, u, p], [jac], ["x", "u", "p"], ["jac"])
            else:
                raise ValueError(f"unknown function {which!r}")
            self._fns[which] = fn
        return self._fns[which]

    def param_vector(self, params: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """Parameter values in :attr:`param_names` order: defaults overridden by name, or a full
        vector (checked for size and finiteness)."""
        if params is None or isinstance(params, Mapping):
            return self.params.vector(params)
        vec = np.asarray(params, dtype=float).reshape(-1)
        if vec.size != len(self.params):
            raise ValueError(f"expected {len(self.params)} parameter values, got {vec.size}")
        if not np.isfinite(vec).all():
            raise ValueError(f"parameter values must be finite, got {vec}")
        return vec

    def _xvec(self, x: Any) -> np.ndarray:
        xv = np.asarray(x, dtype=float).reshape(-1)
        if xv.size != self.n:
            raise ValueError(f"state must have {self.n} entries, got {xv.size}")
        return xv

    def xdot(self, x: Any, u: Any, params: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """Numeric right-hand side at ``(x, u)``."""
        uv = np.asarray(u, dtype=float).reshape(-1)
        if uv.size != self.m:
            raise ValueError(f"input must have {self.m} entries, got {uv.size}")
        return np.asarray(self.function("rhs")(self._xvec(x), uv, self.param_vector(params))).reshape(-1)

    def f_value(self, x: Any, params: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        return np.asarray(self.function("f")(self._xvec(x), self.param_vector(params))).reshape(-1)

    def g_value(self, x: Any, params: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        return np.asarray(self.function("g")(self._xvec(x), self.param_vector(params))).reshape(
            self.n, self.m
        )

    # -- nominal vs true ------------------------------------------------------------------------
    def aligned(self, other: ControlAffineSystem) -> tuple[ca.SX, ca.SX, ParameterSet]:
        """``other``'s ``f, g`` rewritten in this system's ``x`` and parameter symbols.

        States are matched by position, parameters by name; parameters only ``other`` has are
        kept (appended).  Returns ``(f_other, g_other, merged_params)``.
        """
        if (other.n, other.m) != (self.n, self.m):
            raise ValueError(f"systems differ in size: (n, m) = {(self.n, self.m)} vs {(other.n, other.m)}")
        old, new = [other.x], [self.x]
        merged = ParameterSet(self.params)
        for prm in other.params:
            if prm.name in self.params:
                mine = next(q for q in self.params if q.name == prm.name)
                if mine.default != prm.default:
                    raise ValueError(
                        f"parameter {prm.name!r} has default {mine.default:g} here and {prm.default:g} in "
                        f"{other.name!r}; shared names must mean the same value (name the other one differently)"
                    )
                old.append(prm.symbol)
                new.append(self.params[prm.name])
            else:
                merged._insert(prm)
        fo, go = ca.substitute([other.f, other.g], old, new)
        return fo, go, merged

    def uncertainty(self, true: ControlAffineSystem) -> tuple[ca.SX, ca.SX, ParameterSet]:
        """``(Δf, Δg) = (f_true − f, g_true − g)`` in this system's symbols, plus the merged parameters."""
        fo, go, merged = self.aligned(true)
        return ca.simplify(fo - self.f), ca.simplify(go - self.g), merged

    # -- code generation ------------------------------------------------------------------------
    def codegen(
        self,
        directory: str | os.PathLike[str] = ".",
        prefix: str | None = None,
        with_header: bool = True,
        jacobian: bool = True,
    ) -> CodegenResult:
        """Write the right-hand side as self-contained C via ``casadi.CodeGenerator``.

        Emits ``<prefix>_rhs(x, u, p)``, ``<prefix>_f(x, p)``, ``<prefix>_g(x, p)`` and (if
        ``jacobian``) ``<prefix>_rhs_jac_x(x, u, p)`` using CasADi's standard C calling convention
        (``int fn(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``).
        The parameter order is :attr:`param_names`.
        """
        prefix = prefix or self.name
        if not prefix.isidentifier():
            raise ValueError(f"prefix must be a C identifier, got {prefix!r}")
        out_dir = Path(directory)
        out_dir.mkdir(parents=True, exist_ok=True)
        gen = ca.CodeGenerator(f"{prefix}.c", {"with_header": bool(with_header)})
        names = []
        for which in ("rhs", "f", "g") + (("rhs_jac_x",) if jacobian else ()):
            fn = self.function(which)
            if prefix != self.name:
                fn = ca.Function(
                    f"{prefix}_{which}", fn.sx_in(), fn.call(fn.sx_in()), fn.name_in(), fn.name_out()
                )
            gen.add(fn)
            names.append(fn.name())
        gen.generate(str(out_dir) + os.sep)
        h_file = out_dir / f"{prefix}.h" if with_header else None
        return CodegenResult(out_dir / f"{prefix}.c", h_file, tuple(names))

    def __repr__(self) -> str:
        return (
            f"ControlAffineSystem(name={self.name!r}, n={self.n}, m={self.m}, "
            f"states={self.state_names}, inputs={self.input_names}, params={self.params!r})"
        )
