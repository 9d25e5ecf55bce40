"""Modelica export: a self-contained model (no Modelica Standard Library) printed from the CasADi SX.

:func:`~gpsafe.fmu.modelica_expression` walks an SX expression tree (``op``/``dep``) and prints it with Modelica
syntax: unary minus only in parentheses (``a * (-b)``), ``^`` on primaries only, ``fabs`` -> ``abs``,
``fmod`` -> ``rem`` (both truncate), comparisons as ``if ... then 1.0 else 0.0`` in real context.
The tree shape is kept (no re-association), so the printed model rounds like the CasADi one.

CasADi has no events, so neither may the Modelica model: every ``if`` expression and every function
that a Modelica tool may turn into a state event (relations, ``min``/``max``, ``abs``/``sign``,
``floor``/``ceil``/``rem``) is printed inside ``noEvent(...)``.  ``erf`` (no Modelica built-in) is
printed as a call of :data:`ERF_FUNCTION`, a function the exported model carries (:func:`erf_function`).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from fractions import Fraction
from pathlib import Path

import casadi as ca
import numpy as np

from gpsafe._interrupt import interrupt_safe
from gpsafe.fmu._common import (
    check_finite_start,
    check_names,
    check_text,
    check_x0,
    fault_vars,
    units_of,
)
from gpsafe.systems import ControlAffineSystem

__all__ = ["ERF_FUNCTION", "erf_function", "export_modelica", "modelica_expression", "modelica_identifier"]

_MODELICA_KEYWORDS = frozenset(
    "algorithm and annotation block break class connect connector constant constrainedby der discrete each "
    "else elseif elsewhen encapsulated end enumeration equation expandable extends external false final flow "
    "for function if import impure in initial inner input loop model not operator or outer output package "
    "parameter partial protected public pure record redeclare replaceable return stream then true type when "
    "while within time".split()
)
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

ATOM, POW, MUL, ADD = 4, 3, 2, 1

#: the Modelica function that computes ``erf`` (defined inside every exported model that uses it)
ERF_FUNCTION = "gpsafe_erf"
_ERF_SPLIT = 2.5  # |x| below: power series; above: continued fraction of erfc
_ERF_SERIES_TERMS = 40  # enough for 2 ulp at |x| = 2.5 (30 give 6e-13)
_ERF_CF_TERMS = 40  # enough for 1 ulp at |x| = 2.5 (25 give 2e-16)
# functions a Modelica tool may turn into events: printed as noEvent(f(...)) (abs/sign for old tools)
_EVENT_FUNCS = frozenset(
    {ca.OP_FABS, ca.OP_SIGN, ca.OP_FLOOR, ca.OP_CEIL, ca.OP_FMIN, ca.OP_FMAX, ca.OP_FMOD}
)

_FUNCS: dict[int, str] = {
    ca.OP_SQRT: "sqrt",
    ca.OP_SIN: "sin",
    ca.OP_COS: "cos",
    ca.OP_TAN: "tan",
    ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos",
    ca.OP_ATAN: "atan",
    ca.OP_SINH: "sinh",
    ca.OP_COSH: "cosh",
    ca.OP_TANH: "tanh",
    ca.OP_EXP: "exp",
    ca.OP_LOG: "log",
    ca.OP_FABS: "abs",
    ca.OP_SIGN: "sign",
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
}
_FUNCS2: dict[int, str] = {ca.OP_ATAN2: "atan2", ca.OP_FMIN: "min", ca.OP_FMAX: "max", ca.OP_FMOD: "rem"}
_RELATIONS: dict[int, str] = {ca.OP_LT: "<", ca.OP_LE: "<=", ca.OP_EQ: "==", ca.OP_NE: "<>"}
_BINARY: dict[int, tuple[str, int, int, int]] = {  # op: (symbol, own precedence, min left, min right)
    ca.OP_ADD: ("+", ADD, ADD, MUL),
    ca.OP_SUB: ("-", ADD, ADD, MUL),
    ca.OP_MUL: ("*", MUL, MUL, POW),
    ca.OP_DIV: ("/", MUL, MUL, POW),
    ca.OP_POW: ("^", POW, ATOM, ATOM),
    ca.OP_CONSTPOW: ("^", POW, ATOM, ATOM),
}


def modelica_identifier(name: str) -> str:
    """``name`` if it is a plain Modelica identifier (not a keyword), else the quoted form ``'name'``."""
    if _IDENT.match(name) and name not in _MODELICA_KEYWORDS:
        return name
    if "'" in name or "\\" in name or not name.isprintable():
        raise ValueError(f"name {name!r} cannot be written as a Modelica identifier")
    return f"'{name}'"


def _number(v: float) -> tuple[str, int]:
    if not math.isfinite(v):
        raise ValueError(f"cannot print the non-finite constant {v} in Modelica")
    text = repr(abs(float(v)))
    return (f"(-{text})", ATOM) if v < 0 or (v == 0 and math.copysign(1.0, v) < 0) else (text, ATOM)


def erf_function(indent: str = "  ") -> str:
    """Modelica text of the function :data:`ERF_FUNCTION` (``erf``, relative error below 1e-15).

    ``|x| < 2.5``: ``erf(x) = 2/sqrt(pi) exp(-x^2) sum_n 2^n x^(2n+1) / (2n+1)!!`` (positive terms, no
    cancellation, Horner in ``x^2``); above: ``1 - erfc(|x|)`` with the continued fraction
    ``erfc(a) = exp(-a^2)/sqrt(pi) / (a + (1/2)/(a + 1/(a + (3/2)/(a + ...))))``, both with a fixed number
    of terms (no loop) and the branch under ``noEvent``.
    """
    coeffs, den = [], Fraction(1)
    for n in range(_ERF_SERIES_TERMS + 1):
        den *= 2 * n + 1 if n else 1
        coeffs.append(float(Fraction(2**n) / den))
    series = repr(coeffs[-1])
    for c in reversed(coeffs[:-1]):
        series = f"{c!r} + z * ({series})"
    frac = "a"
    for k in range(_ERF_CF_TERMS, 0, -1):
        frac = f"a + {k / 2!r} / ({frac})"
    two_sqrt_pi = repr(2.0 / math.sqrt(math.pi))
    inv_sqrt_pi = repr(1.0 / math.sqrt(math.pi))
    lines = [
        f'function {ERF_FUNCTION} "error function erf(x) (series below |x| = {_ERF_SPLIT!r}, continued '
        'fraction of erfc above; relative error < 1e-15)"',
        "  input Real x;",
        "  output Real y;",
        "protected",
        "  Real a;",
        "  Real z;",
        "algorithm",
        "  a := noEvent(abs(x));",
        "  z := x * x;",
        f"  y := noEvent(if a < {_ERF_SPLIT!r} then {two_sqrt_pi} * exp(-z) * x * ({series}) "
        f"else sign(x) * (1.0 - {inv_sqrt_pi} * exp(-z) / ({frac})));",
        f"end {ERF_FUNCTION};",
    ]
    return "\n".join(indent + line for line in lines)


def modelica_expression(expr: ca.SX, names: Mapping[int, str], used: set[str] | None = None) -> str:
    """Print the scalar SX ``expr``; ``names`` maps ``element_hash()`` of each symbol to its Modelica name.

    The names of helper functions the text calls (:data:`~gpsafe.fmu.modelica.ERF_FUNCTION`) are added to ``used``; without
    ``used`` an expression that needs one is refused.
    """
    if not isinstance(expr, ca.SX) or not expr.is_scalar():
        raise TypeError("modelica_expression expects a scalar casadi.SX")
    memo: dict[int, tuple[str, int]] = {}

    def par(e: ca.SX, need: int) -> str:
        text, prec = real(e)
        return text if prec >= need else f"({text})"

    def boolean(e: ca.SX) -> str:
        op = e.op()
        if op in _RELATIONS:
            return f"{par(e.dep(0), ADD)} {_RELATIONS[op]} {par(e.dep(1), ADD)}"
        if op == ca.OP_NOT:
            return f"not ({boolean(e.dep(0))})"
        if op in (ca.OP_AND, ca.OP_OR):
            word = "and" if op == ca.OP_AND else "or"
            return f"({boolean(e.dep(0))}) {word} ({boolean(e.dep(1))})"
        return f"abs({real(e)[0]}) > 0.0"

    def cond(e: ca.SX, then: str, otherwise: str) -> tuple[str, int]:
        return f"noEvent(if {boolean(e)} then {then} else {otherwise})", ATOM

    def real(e: ca.SX) -> tuple[str, int]:
        key = e.element_hash()
        if key in memo:
            return memo[key]
        out = build(e)
        memo[key] = out
        return out

    def build(e: ca.SX) -> tuple[str, int]:
        if e.is_symbolic():
            key = e.element_hash()
            if key not in names:
                raise ValueError(f"expression uses the symbol {e.name()!r} that has no Modelica name")
            return names[key], ATOM
        if e.is_constant():
            return _number(float(e))
        op = e.op()
        if op in _BINARY:
            sym, prec, lmin, rmin = _BINARY[op]
            return f"{par(e.dep(0), lmin)} {sym} {par(e.dep(1), rmin)}", prec
        if op == ca.OP_NEG:
            return f"(-{par(e.dep(0), MUL)})", ATOM
        if op == ca.OP_SQ:
            return f"{par(e.dep(0), ATOM)} ^ 2", POW
        if op == ca.OP_TWICE:
            return f"2.0 * {par(e.dep(0), POW)}", MUL
        if op == ca.OP_INV:
            return f"1.0 / {par(e.dep(0), POW)}", MUL
        if op in _FUNCS or op in _FUNCS2:
            args = ", ".join(real(e.dep(i))[0] for i in range(e.n_dep()))
            call = f"{_FUNCS.get(op) or _FUNCS2[op]}({args})"
            return (f"noEvent({call})" if op in _EVENT_FUNCS else call), ATOM
        if op == ca.OP_ERF:
            if used is None:
                raise ValueError(
                    f"OP_ERF: erf has no Modelica built-in; pass used=set() and define {ERF_FUNCTION} "
                    "(erf_function()) in the model, as export_modelica does"
                )
            used.add(ERF_FUNCTION)
            return f"{ERF_FUNCTION}({real(e.dep(0))[0]})", ATOM
        if op == ca.OP_HYPOT:
            return f"sqrt({par(e.dep(0), ATOM)} ^ 2 + {par(e.dep(1), ATOM)} ^ 2)", ATOM
        if op == ca.OP_LOG1P:
            return f"log(1.0 + {par(e.dep(0), MUL)})", ATOM
        if op == ca.OP_EXPM1:
            return f"(exp({real(e.dep(0))[0]}) - 1.0)", ATOM
        if op == ca.OP_ASINH:
            a = par(e.dep(0), ATOM)
            return f"log({a} + sqrt({a} ^ 2 + 1.0))", ATOM
        if op == ca.OP_ACOSH:
            a = par(e.dep(0), ATOM)
            return f"log({a} + sqrt({a} ^ 2 - 1.0))", ATOM
        if op == ca.OP_ATANH:
            a = par(e.dep(0), MUL)
            return f"(0.5 * log((1.0 + {a}) / (1.0 - {a})))", ATOM
        if op == ca.OP_IF_ELSE_ZERO:
            return cond(e.dep(0), real(e.dep(1))[0], "0.0")
        if op in _RELATIONS or op in (ca.OP_NOT, ca.OP_AND, ca.OP_OR):
            return cond(e, "1.0", "0.0")
        opname = next((n for n in dir(ca) if n.startswith("OP_") and getattr(ca, n) == op), str(op))
        raise ValueError(f"the CasADi operation {opname} has no Modelica translation")

    return real(expr)[0]


def _string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", " ") + '"'


def _modifiers(items: Sequence[tuple[str, str]]) -> str:
    return "(" + ", ".join(f"{k} = {v}" for k, v in items) + ")" if items else ""


def _num(v: float) -> str:
    return _number(v)[0].replace("(", "").replace(")", "")


@interrupt_safe  # CasADi code generation: a Ctrl-C there is never lost
def export_modelica(
    system: ControlAffineSystem,
    path: str | os.PathLike[str],
    *,
    x0: Sequence[float] | np.ndarray | None = None,
    fault: str = "none",
    units: Mapping[str, str] | None = None,
    model_name: str | None = None,
    description: str | None = None,
) -> Path:
    """Write ``system`` as a self-contained Modelica model ``model_name`` (default ``system.name``).

    Parameters with their defaults (and units), the fault gain/bias (``fault`` as for
    :func:`~gpsafe.fmu.export_fmu`: the applied input is ``theta_u * u + bias_u``), the inputs
    (``input Real``), the states (``output Real`` with ``start = x0``, ``fixed = true``) and one
    equation ``der(x_i) = f_i + sum_j g_ij u_j`` per state, printed from the SX.  Balanced: n equations
    for n unknowns.  Returns the path written.
    """
    if not isinstance(system, ControlAffineSystem):
        raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
    name = system.name if model_name is None else model_name
    if not isinstance(name, str) or not _IDENT.match(name) or name in _MODELICA_KEYWORDS:
        raise ValueError(
            f"model_name (default: the system's name) must be a plain Modelica identifier, got {name!r}"
        )
    x0v = check_x0(system, x0)
    check_finite_start(system, x0v)
    if not isinstance(fault, str):
        raise TypeError(f"fault must be a str, got {type(fault).__name__}")
    if description is not None:
        check_text(description, "description")
    for prm in system.params:
        check_text(prm.doc or "", f"the doc of parameter {prm.name!r}")
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    if Path(path).is_dir():
        raise ValueError(f"path {str(path)!r} is a directory; give the .mo file to write")
    fv = fault_vars(system, fault)
    check_names(system, fv)
    unit_map = units_of(system, units)
    ids: dict[str, str] = {}
    for n in (*system.state_names, *system.input_names, *fv.theta, *fv.bias, *system.param_names):
        ids[n] = modelica_identifier(n)
    if len(set(ids.values())) != len(ids):
        raise ValueError("two variable names map to the same Modelica identifier")

    names: dict[int, str] = {}
    for i, s in enumerate(system.state_names):
        names[system.x[i].element_hash()] = ids[s]
    for j, s in enumerate(system.input_names):
        names[system.u[j].element_hash()] = ids[s]
    for prm in system.params:
        names[prm.symbol.element_hash()] = ids[prm.name]
    u_applied = system.u
    if fv.theta:
        th = ca.SX.sym("theta", system.m)
        bi = ca.SX.sym("bias", system.m)
        for j in range(system.m):
            names[th[j].element_hash()] = ids[fv.theta[j]]
            names[bi[j].element_hash()] = ids[fv.bias[j]]
        u_applied = th * system.u + bi
    rhs = system.rhs(u_applied)

    def unit(n: str) -> list[tuple[str, str]]:
        return [("unit", _string(unit_map[n]))] if n in unit_map else []

    used: set[str] = set()
    equations = []
    for i, s in enumerate(system.state_names):
        try:
            equations.append(f"  der({ids[s]}) = {modelica_expression(rhs[i], names, used)};")
        except ValueError as exc:
            raise ValueError(f"cannot export {system.name!r} to Modelica: der({s}): {exc}") from exc
    clash = used & (set(ids.values()) | {name})
    if clash:
        raise ValueError(f"the name(s) {sorted(clash)} are needed for the model's helper functions")

    lines: list[str] = []
    desc = description if description is not None else f"gpsafe control-affine model {system.name}"
    lines.append(f"model {name} {_string(desc)}")
    if ERF_FUNCTION in used:
        lines.append(erf_function())
    for prm in system.params:
        lines.append(
            f"  parameter Real {ids[prm.name]}{_modifiers(unit(prm.name))} = {_num(prm.default)}"
            + (f" {_string(prm.doc)}" if prm.doc else "")
            + ";"
        )
    prefix = "input Real" if fault == "inputs" else "parameter Real"
    for group, start, what in ((fv.theta, 1.0, "actuator gain of"), (fv.bias, 0.0, "actuator bias of")):
        for j, n in enumerate(group):
            mods = [("start", _num(start))] if fault == "inputs" else []
            value = "" if fault == "inputs" else f" = {_num(start)}"
            lines.append(
                f"  {prefix} {ids[n]}{_modifiers(mods)}{value} {_string(f'fault: {what} {system.input_names[j]}')};"
            )
    for j, n in enumerate(system.input_names):
        mods = [("start", "0.0"), *unit(n)]
        lo, hi = system.u_bounds[j]
        if math.isfinite(lo):
            mods.append(("min", _num(lo)))
        if math.isfinite(hi):
            mods.append(("max", _num(hi)))
        lines.append(f"  input Real {ids[n]}{_modifiers(mods)} {_string('input')};")
    for i, s in enumerate(system.state_names):
        mods = [("start", _num(x0v[i])), ("fixed", "true"), *unit(s)]
        lines.append(f"  output Real {ids[s]}{_modifiers(mods)} {_string(f'state {i + 1}')};")
    lines.append("equation")
    lines += equations
    lines.append(f"end {name};")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out
