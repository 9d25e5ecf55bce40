"""Symbolic control-affine models ``xdot = f(x, p) + g(x, p) u`` on CasADi SX.

A :class:`ControlAffineSystem` owns the state symbol ``x`` (n), the input symbol ``u`` (m), the drift
``f`` (n x 1), the gain ``g`` (n x m) and a :class:`~gpsafe.systems.ParameterSet` of named scalar parameters with
defaults.  Parameters are symbols (not numbers baked into the expressions) so that one compiled
function serves every parameter value, and so that the same model can be exported (C code, later
FMU/Modelica) with its parameters intact.

The nominal model and the true plant are two instances; the uncertainty is their difference
(:meth:`~gpsafe.systems.ControlAffineSystem.uncertainty`).

:class:`~gpsafe.systems.Parameter`, :class:`~gpsafe.systems.ParameterSet` and the SX checks live in :mod:`gpsafe.systems.symbolic`
and the Lie derivatives in :mod:`gpsafe.systems.lie` (both below this module); they are
re-exported here.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe._checks import real_vector
from gpsafe._interrupt import interrupt_safe
from gpsafe.systems.lie import lie_derivative
from gpsafe.systems.lie import relative_degree as _relative_degree
from gpsafe.systems.modelica import ModelicaModel, translate
from gpsafe.systems.symbolic import (
    NotControlAffineError,
    Parameter,
    ParameterSet,
    as_box,
    as_sx,
    check_finite_expression,
    check_symbols,
    nonfinite_constants,
    symbol_ids,
)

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
        ``(lower, upper)`` per input (scalars broadcast); ``None`` means unbounded.  An input
        pinned to one value (``lower == upper``, e.g. a dead actuator) is eliminated by the filter
        program; pinning every input is refused (nothing would be left to choose).
    x_region:
        Optional ``(lower, upper)`` box of the operating region; used to sample states for the
        numeric relative-degree check (default ``[-1, 1]^n`` when not given).
    """

    #: the Modelica import record (units, outputs, start values) of a system made by
    #: :meth:`from_modelica`; ``None`` otherwise
    modelica: ModelicaModel | None = None

    @interrupt_safe  # Lie derivatives and compiled functions: a Ctrl-C there is never lost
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
        if ca.depends_on(x, u) or symbol_ids(x) & symbol_ids(u):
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
            check_symbols(expr, [x, p], what, forbidden={"input": u})
        if symbol_ids(p) & symbol_ids(x, u):
            raise ValueError("a parameter symbol is also a state or input symbol")
        for expr, what in ((f, "f"), (g, "g")):
            check_finite_expression(expr, f"model {name!r}: {what}", self.params)
        self.f = f
        self.g = g
        self.state_names = self._names(state_names, n, "x", "state_names")
        self.input_names = self._names(input_names, m, "u", "input_names")
        self.u_bounds = as_box(u_bounds, m, "u_bounds", strict=True)
        self.x_region = None if x_region is None else as_box(x_region, n, "x_region")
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
            xbox = as_box(kwargs.get("x_region"), n, "x_region")
            xbox = np.where(np.isfinite(xbox), xbox, np.tile([-1.0, 1.0], (n, 1)))
            ubox = as_box(kwargs.get("u_bounds"), m, "u_bounds")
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

    @classmethod
    def from_modelica(cls, path: str | os.PathLike[str], model: str, **kwargs: Any) -> ControlAffineSystem:
        """Import the Modelica ``model`` of ``path`` (a ``.mo`` file or a folder of them) through
        pymoca (the ``modelica`` extra): ``der(x) = F(x, u)`` split into ``f = F(x, 0)`` and
        ``g = dF/du`` as :meth:`from_dynamics` does (a :class:`NotControlAffineError` names the
        input and the equations).  ``inputs``, ``states``, ``outputs``, ``parameters`` (which
        become run-time parameters), ``values``, ``u_bounds``, ``x_region``, ``name``: see
        :func:`gpsafe.systems.modelica.translate`.  The result's :attr:`modelica` keeps the
        units, descriptions, start values and outputs (SX of ``x``, for barriers)."""
        mo = translate(path, model, **kwargs)
        try:
            system = cls.from_dynamics(
                mo.x,
                mo.u,
                mo.F,
                mo.params,
                u_bounds=mo.u_bounds,
                x_region=mo.x_region,
                name=mo.name,
                state_names=mo.state_names,
                input_names=mo.input_names,
            )
        except NotControlAffineError as exc:
            raise NotControlAffineError(mo.not_affine_message()) from exc
        system.modelica = mo
        return system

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
        out = ControlAffineSystem(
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
        out.modelica = self.modelica
        return out

    # -- Lie derivatives (thin wrappers over gpsafe.systems.lie) --------------------------------
    def lie(self, h: Any, field: str | ca.SX = "f") -> ca.SX:
        """``L_field h``: ``field`` is ``"f"``, ``"g"`` or any SX with n rows."""
        vf = {"f": self.f, "g": self.g}.get(field, field) if isinstance(field, str) else field
        if isinstance(vf, str):
            raise ValueError(f"field must be 'f', 'g' or an SX, got {field!r}")
        return lie_derivative(h, self.x, vf)

    def relative_degree(self, h: Any, **kwargs: Any) -> int:
        """Relative degree of ``h``; see :func:`gpsafe.systems.lie.relative_degree`."""
        return _relative_degree(self, h, **kwargs)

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
        """Parameter values in ``param_names`` order: defaults overridden by name, or a full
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
        return real_vector(x, self.n, "state")

    def xdot(self, x: Any, u: Any, params: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """Numeric right-hand side at ``(x, u)``."""
        uv = real_vector(u, self.m, "input")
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
                merged = merged.merged(ParameterSet([prm]))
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
        The parameter order is ``param_names``.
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
