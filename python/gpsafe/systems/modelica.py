"""Modelica models to :class:`~gpsafe.systems.ControlAffineSystem` (the nominal model a barrier is
derived from, written where the user's models live).

pymoca (``pip install "gpsafe[modelica]"``) parses and flattens the Modelica source and translates
its equations into CasADi MX; they are re-evaluated here on SX symbols (one per state, input and
run-time parameter) and solved for ``der(x)`` and the algebraic variables.  Accepted models are
*linear in the unknowns* ``der(x)`` and the algebraic variables (a mass matrix ``M(x) der(v) = ...``
is fine, ``z = sin(z)`` is not), do not depend on ``time`` (no events, no ``delay``) and are
control-affine in the chosen inputs; otherwise a clear error names the equation and the variable.

What is kept: the names of states, inputs and parameters, their units (``units`` of the result; a
parameter's unit is also written ``[unit]`` into its doc, as :func:`gpsafe.fmu.export_modelica`
reads it back), descriptions, state start values (``x0``), input ``min``/``max`` (as ``u_bounds``)
and the outputs that are functions of the state (``outputs``: SX expressions, usable in barriers).

Shims for pymoca 0.12 under casadi >= 3.7, applied only while pymoca runs: ``MX.__div__`` (which
casadi no longer defines), ``noEvent`` (the value of its argument: events do not exist here) and
``rem`` (C ``fmod``: both truncate); the CasADi Function pymoca makes of a function nested in a model
is named ``Model.f``, which CasADi refuses (the dot is replaced).
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.systems.symbolic import NotControlAffineError, ParameterSet

__all__ = ["ModelicaError", "ModelicaModel", "translate"]

_EXTRA = 'pip install "gpsafe[modelica]"'


class ModelicaError(ValueError):
    """A Modelica model that cannot become a control-affine system (the message says why)."""


@dataclass
class ModelicaModel:
    """A Modelica model translated to SX: ``der(x) = F(x, u, p)`` and what the model said beyond it.

    :meth:`gpsafe.systems.ControlAffineSystem.from_modelica` splits ``F`` into ``f + g u`` (checking
    control-affinity) and keeps this record as the system's ``modelica``.
    """

    #: the state symbols, in the order of ``state_names``
    x: ca.SX
    #: the input symbols, in the order of ``input_names``
    u: ca.SX
    #: ``der(x)`` as SX of ``x``, ``u`` and the run-time parameters
    F: ca.SX
    #: the run-time parameters (``parameters`` of :func:`~gpsafe.systems.modelica.translate`; the
    #: others are fixed at their value)
    params: ParameterSet
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    #: the ``u_bounds`` of the system: as given to :func:`~gpsafe.systems.modelica.translate`, else the
    #: inputs' ``min``/``max`` (None if none is finite)
    u_bounds: Any
    #: the ``x_region`` of the system: as given, else the states' ``min``/``max`` (None if none is
    #: finite)
    x_region: Any
    #: the system's name (the model's name with ``.`` -> ``_`` unless given)
    name: str
    #: output name -> SX of ``x`` and the parameters (the outputs that are functions of the state,
    #: usable in barriers)
    outputs: dict[str, ca.SX]
    #: variable name -> unit (states, inputs, parameters, outputs)
    units: dict[str, str]
    #: variable name -> the model's comment
    descriptions: dict[str, str]
    #: the states' start values
    x0: np.ndarray
    #: ``(path, model)`` the model was translated from
    source: tuple[Path, str]
    residuals: ca.SX = field(repr=False)
    equations: tuple[str, ...] = field(repr=False)

    def output_function(self) -> ca.Function:
        """``y(x, p)``: the :attr:`outputs` in their order, one CasADi Function."""
        ys = list(self.outputs.values())
        return ca.Function(
            f"{self.name}_outputs",
            [self.x, self.params.symbols],
            [ca.vertcat(*ys) if ys else ca.SX(0, 1)],
            ["x", "p"],
            ["y"],
        )

    def not_affine_message(self) -> str:
        """Which ``der(x_i)`` depend non-affinely on which input, and the equations where it enters
        nonlinearly (for :class:`NotControlAffineError`)."""
        J = ca.jacobian(self.F, self.u)
        parts = []
        for j, uj in enumerate(self.input_names):
            states = [f"der({s})" for i, s in enumerate(self.state_names) if ca.depends_on(J[i, j], self.u)]
            if not states:
                continue
            eqs = [
                self.equations[k]
                for k in range(self.residuals.numel())
                if ca.depends_on(ca.jacobian(self.residuals[k], self.u[j]), self.u)
            ]
            where = f"; {uj!r} enters nonlinearly in {', '.join(eqs)}" if eqs else ""
            parts.append(f"{', '.join(states)} not affine in the input {uj!r}{where}")
        return f"model {self.source[1]!r}: " + ("; ".join(parts) or "not control-affine")


# -- pymoca -------------------------------------------------------------------------------------
def _pymoca() -> Any:
    try:
        import pymoca.ast as ast
        import pymoca.backends.casadi.api as api
        import pymoca.backends.casadi.generator as generator
        import pymoca.parser as parser
        import pymoca.tree as tree
    except ImportError as exc:
        raise ImportError(
            f"ControlAffineSystem.from_modelica needs pymoca (the 'modelica' extra): {_EXTRA}"
        ) from exc
    return ast, api, generator, parser, tree


class _CasadiDottedNames:
    """casadi as pymoca's generator sees it, except that Function names may contain dots."""

    def __getattr__(self, name: str) -> Any:
        return getattr(ca, name)

    @staticmethod
    def Function(name: str, *args: Any) -> ca.Function:
        return ca.Function(name.replace(".", "_"), *args)


@contextlib.contextmanager
def _shims(generator: Any) -> Iterator[None]:
    added = []
    for attr, fn in (("__div__", ca.MX.__truediv__), ("noEvent", lambda self: self), ("rem", ca.MX.fmod)):
        if not hasattr(ca.MX, attr):
            setattr(ca.MX, attr, fn)
            added.append(attr)
    saved = generator.ca
    if not isinstance(saved, _CasadiDottedNames):
        generator.ca = _CasadiDottedNames()
    try:
        yield
    finally:
        generator.ca = saved
        for attr in added:
            delattr(ca.MX, attr)


def _sources(path: str | os.PathLike[str]) -> list[Path]:
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"path must be a .mo file or a folder of them, got {type(path).__name__}")
    p = Path(path)
    if p.is_dir():
        files = sorted(p.rglob("*.mo"))
        if not files:
            raise FileNotFoundError(f"path {str(p)!r}: no .mo file in this folder")
        return files
    if not p.is_file():
        raise FileNotFoundError(f"path {str(p)!r}: no such Modelica file or folder")
    return [p]


def _parse(files: list[Path], parser: Any) -> Any:
    tree = None
    for f in files:
        try:
            parsed = parser.parse(f.read_text(encoding="utf-8"))
        except Exception as exc:  # antlr/pymoca raise many kinds
            raise ModelicaError(f"{f}: pymoca cannot parse it: {exc}") from exc
        if parsed is None:
            raise ModelicaError(f"{f}: pymoca cannot parse it (syntax error; see the messages above)")
        if tree is None:
            tree = parsed
        else:
            tree.extend(parsed)
    return tree


def _metadata(tree: Any, model: str, ast: Any, ptree: Any) -> dict[str, dict[str, Any]]:
    """Per variable of the flattened model: ``unit``, ``comment`` (strings, maybe empty)."""
    flat = ptree.flatten(tree, ast.ComponentRef.from_string(model))
    cls = next(iter(flat.classes.values()))
    out: dict[str, dict[str, Any]] = {}
    for name, sym in cls.symbols.items():
        unit = getattr(sym.unit, "value", sym.unit)  # a Primary
        out[name] = {
            "unit": unit if isinstance(unit, str) else "",
            "comment": sym.comment if isinstance(sym.comment, str) else "",
        }
    return out


# -- numbers and expressions ----------------------------------------------------------------------
def _float(value: Any, what: str, env: tuple[list[ca.MX], list[float]] | None = None) -> float:
    """A pymoca attribute (a number, or MX of parameters) as a float; ``env`` gives the parameter values."""
    if isinstance(value, ca.MX):
        try:
            value = ca.Function("value", env[0] if env else [], [value])(*(env[1] if env else []))
        except RuntimeError as exc:
            raise ModelicaError(
                f"{what} is the expression {value} of values not known before simulation"
            ) from exc
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ModelicaError(f"{what} is not a number: {value!r}") from exc


def _equation_text(eq: ca.MX) -> str:
    return f"{eq} == 0"


def _solve_unknowns(
    res: ca.SX, w: list[ca.SX], labels: list[str], eq_text: list[str], model: str
) -> list[ca.SX]:
    """Solve ``res(w) = 0`` (linear in ``w``) for ``w``: one unknown at a time while an equation has
    one left (exact for explicit models), the remaining coupled block by ``casadi.solve``."""
    k = res.numel()
    eqs = [res[i] for i in range(k)]
    W = ca.vertcat(*w)
    J = ca.jacobian(res, W)
    for i in range(k):
        for j in range(len(w)):
            if ca.depends_on(J[i, j], W) and ca.depends_on(ca.simplify(J[i, j]), W):
                raise ModelicaError(
                    f"model {model!r}: {eq_text[i]} is nonlinear in {labels[j]}; only models linear in "
                    "der(x) and the algebraic variables import (no algebraic loops)"
                )
    solved: dict[int, ca.SX] = {}
    open_eqs = list(range(k))
    while open_eqs:
        progress = False
        for i in list(open_eqs):
            left = [j for j in range(len(w)) if j not in solved and ca.depends_on(eqs[i], w[j])]
            if len(left) > 1:
                continue
            open_eqs.remove(i)
            if not left:
                continue  # redundant after substitution (pymoca's check_balanced refuses the rest)
            (j,) = left
            a = ca.jacobian(eqs[i], w[j])
            r0 = ca.substitute(eqs[i], w[j], ca.SX(0))
            sol = -r0 if a.is_one() else (r0 if a.is_minus_one() else -r0 / a)
            solved[j] = sol
            eqs = [ca.substitute(e, w[j], sol) for e in eqs]
            progress = True
        if not progress:
            rest = [j for j in range(len(w)) if j not in solved]
            block = ca.vertcat(*[eqs[i] for i in open_eqs])
            Wr = ca.vertcat(*[w[j] for j in rest])
            if block.numel() != Wr.numel():
                raise ModelicaError(
                    f"model {model!r}: {block.numel()} equations left for {Wr.numel()} unknowns "
                    f"({', '.join(labels[j] for j in rest)}): the model is structurally singular"
                )
            A = ca.jacobian(block, Wr)
            b = -ca.substitute(block, Wr, ca.SX.zeros(Wr.shape))
            sol = ca.solve(A, b)
            for idx, j in enumerate(rest):
                solved[j] = sol[idx]
            open_eqs = []
    missing = [labels[j] for j in range(len(w)) if j not in solved]
    if missing:
        raise ModelicaError(f"model {model!r}: no equation determines {', '.join(missing)}")
    return [solved[j] for j in range(len(w))]


def _names_list(value: Sequence[str] | None, what: str, known: Sequence[str], kind: str) -> list[str] | None:
    if value is None:
        return None
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise TypeError(f"{what} must be a list of variable names, got {value!r}")
    names = list(value)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ModelicaError(f"{what}: {unknown} are not {kind} of the model; its {kind}: {list(known)}")
    if len(set(names)) != len(names):
        raise ValueError(f"{what} names a variable twice: {names}")
    return names


def _with_unit(comment: str, unit: str) -> str:
    """The doc of a parameter: its comment, with ``[unit]`` appended unless it already names one."""
    if not unit or re.search(r"\[[^\]]+\]", comment):
        return comment
    return f"{comment} [{unit}]".strip()


def translate(
    path: str | os.PathLike[str],
    model: str,
    *,
    inputs: Sequence[str] | None = None,
    states: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    parameters: Sequence[str] | Mapping[str, float] | None = None,
    values: Mapping[str, float] | None = None,
    u_bounds: tuple[Any, Any] | np.ndarray | None = None,
    x_region: tuple[Any, Any] | np.ndarray | None = None,
    name: str | None = None,
) -> ModelicaModel:
    """Translate the Modelica ``model`` of ``path`` (a ``.mo`` file or a folder of them) as a control-affine
    system ``der(x) = f(x, p) + g(x, p) u`` (the split and its check: ``ControlAffineSystem.from_modelica``).

    Parameters
    ----------
    inputs:
        The model's ``input`` variables that form ``u`` (in order; default: all).  The model's other
        inputs become run-time parameters with their ``start`` as default.
    states:
        The order of the state vector (the model's continuous states, each once; default: as declared).
    outputs:
        Variables (outputs or any algebraic variable) to keep as SX expressions of ``x`` and the
        parameters in ``outputs`` of the result; default: every ``output`` that does not depend on
        ``u``.  One asked for by name that depends on ``u`` is an error.
    parameters:
        Which Modelica parameters become run-time parameters (symbols, set by name when the model is
        used; a mapping also overrides their defaults); the others are fixed at their value, baked into
        ``f`` and ``g``.  Default: every parameter bound to a number; one bound to an expression of
        others (``parameter Real ml = m * l``) stays that expression unless named here.
    values:
        New values of fixed parameters (by name).
    u_bounds, x_region, name:
        As for :class:`~gpsafe.systems.ControlAffineSystem`; default ``u_bounds`` from the inputs' ``min``/``max``,
        ``x_region`` from the states' ``min``/``max``, ``name`` the model's name with ``.`` -> ``_``.

    Raises
    ------
    ImportError
        pymoca is not installed (the ``modelica`` extra).
    ModelicaError
        The model cannot be parsed, depends on ``time``, has an algebraic loop, names are unknown ...
    NotControlAffineError
        ``der(x)`` is not affine in an input (the input and the equation are named).
    """
    ast, api, generator, parser, ptree = _pymoca()
    if not isinstance(model, str) or not model:
        raise TypeError(f"model must be the name of a Modelica class, got {model!r}")
    files = _sources(path)
    with _shims(generator):
        tree = _parse(files, parser)
        if model.split(".")[0] not in tree.classes:
            known = [
                c
                for c in tree.classes
                if c not in ("Real", "Integer", "Boolean", "String", "StateSelect", "Clock")
            ]
            raise ModelicaError(f"model {model!r} is not in {path}; classes there: {known}")
        try:
            meta = _metadata(tree, model, ast, ptree)
            mo = api.generate_model(tree, model, {"check_balanced": True, "expand_vectors": True})
        except ModelicaError:
            raise
        except Exception as exc:
            raise ModelicaError(f"model {model!r} of {path}: pymoca cannot translate it: {exc}") from exc
        return _build(
            mo,
            meta,
            model,
            files[0] if len(files) == 1 else Path(path),
            inputs,
            states,
            outputs,
            parameters,
            values,
            u_bounds,
            x_region,
            name,
        )


def _build(
    mo: Any,
    meta: dict[str, dict[str, Any]],
    model: str,
    source: Path,
    inputs: Sequence[str] | None,
    states: Sequence[str] | None,
    outputs: Sequence[str] | None,
    parameters: Sequence[str] | Mapping[str, float] | None,
    values: Mapping[str, float] | None,
    u_bounds: Any,
    x_region: Any,
    name: str | None,
) -> ModelicaModel:
    def label(v: Any) -> str:
        return v.symbol.name()

    if mo.delay_states:
        raise ModelicaError(
            f"model {model!r} uses delay(); gpsafe models are ordinary differential equations"
        )
    for grp in (mo.states, mo.alg_states, mo.inputs, mo.parameters, mo.constants):
        for v in grp:
            if v.symbol.numel() != 1:
                raise ModelicaError(f"model {model!r}: variable {label(v)!r} is not scalar")
    state_vars = {label(v): v for v in mo.states}
    input_vars = {label(v): v for v in mo.inputs}
    param_vars = {label(v): v for v in mo.parameters}
    alg_vars = {label(v): v for v in mo.alg_states}
    if not state_vars:
        raise ModelicaError(f"model {model!r} has no state (no der(...) in its equations)")

    order = _names_list(states, "states", list(state_vars), "states") or list(state_vars)
    if len(order) != len(state_vars):
        raise ModelicaError(
            f"states must list every state of {model!r} once: {list(state_vars)}, got {order}"
        )
    u_names = _names_list(inputs, "inputs", list(input_vars), "inputs")
    u_names = list(input_vars) if u_names is None else u_names
    if not u_names:
        raise ModelicaError(f"model {model!r} has no input to control (declare one 'input Real ...')")
    held_inputs = [n for n in input_vars if n not in u_names]

    def bound_to_expression(v: Any) -> bool:
        return isinstance(v.value, ca.MX) and not v.value.is_constant()

    if parameters is None:  # every parameter with a number; `parameter Real a = 2 * b` stays 2 * b
        runtime = {n: None for n, v in param_vars.items() if not bound_to_expression(v)}
    elif isinstance(parameters, Mapping):
        _names_list(list(parameters), "parameters", list(param_vars), "parameters")
        runtime = {n: parameters[n] for n in parameters}
    else:
        runtime = {
            n: None for n in _names_list(parameters, "parameters", list(param_vars), "parameters") or []
        }
    fixed_values = dict(values or {})
    _names_list(list(fixed_values), "values", list(param_vars), "parameters")
    both = sorted(set(fixed_values) & set(runtime))
    if both:
        raise ValueError(f"values sets run-time parameters {both}: give their defaults in parameters={{...}}")

    # parameter values: numbers, or MX of other parameters (resolved in declaration order, repeatedly)
    p_mx = [v.symbol for v in mo.parameters]
    c_mx = [v.symbol for v in mo.constants]
    c_val = [_float(v.value, f"constant {label(v)!r}") for v in mo.constants]
    c_names = {label(v) for v in mo.constants}
    numeric: dict[str, float] = {}
    pending = list(param_vars)
    for _ in range(len(pending) + 1):
        for n in list(pending):
            v = param_vars[n]
            if n in fixed_values:
                numeric[n] = float(fixed_values[n])
            elif runtime.get(n) is not None:
                numeric[n] = float(runtime[n])  # type: ignore[arg-type]
            elif bound_to_expression(v):
                if not all(s.name() in numeric or s.name() in c_names for s in ca.symvar(v.value)):
                    continue
                env = ([*p_mx, *c_mx], [numeric.get(label(q), 0.0) for q in mo.parameters] + c_val)
                numeric[n] = _float(v.value, f"the value of parameter {n!r}", env)
            else:
                numeric[n] = _float(v.value, f"the value of parameter {n!r}")
            pending.remove(n)
    if pending:
        raise ModelicaError(
            f"model {model!r}: the values of parameters {pending} depend on each other in a cycle"
        )
    for n in param_vars:
        if not np.isfinite(numeric[n]):
            raise ModelicaError(
                f"parameter {n!r} of {model!r} has no value (no binding in the model); give it in "
                f"{'parameters={...}' if n in runtime else 'values={...}'}"
            )

    pset = ParameterSet()
    units: dict[str, str] = {}
    descriptions: dict[str, str] = {}
    for n, info in meta.items():
        if info["unit"]:
            units[n] = info["unit"]
        if info["comment"]:
            descriptions[n] = info["comment"]
    p_sx: dict[str, ca.SX] = {}
    for n in param_vars:
        if n in runtime:
            if not n.isidentifier():
                raise ModelicaError(
                    f"parameter {n!r} cannot be a run-time parameter (not an identifier); fix it"
                )
            p_sx[n] = pset.add(n, numeric[n], _with_unit(descriptions.get(n, ""), units.get(n, "")))
    for n in held_inputs:
        if not n.isidentifier():
            raise ModelicaError(
                f"input {n!r} is not in inputs= and cannot be a run-time parameter (not an identifier)"
            )
        start = _float(
            input_vars[n].start,
            f"the start of input {n!r}",
            (p_mx, [numeric[label(q)] for q in mo.parameters]),
        )
        p_sx[n] = pset.add(n, start, _with_unit(descriptions.get(n, "input held constant"), units.get(n, "")))
    # a fixed parameter is its value, or its expression of the run-time ones
    p_env = [p_sx[n] if n in p_sx else None for n in param_vars]
    for _ in range(len(param_vars) + 1):
        for idx, n in enumerate(param_vars):
            if p_env[idx] is not None:
                continue
            v = param_vars[n]
            if n in fixed_values or not bound_to_expression(v):
                p_env[idx] = ca.SX(numeric[n])
            elif all(
                p_env[i] is not None
                for i, q in enumerate(param_vars)
                if ca.depends_on(v.value, param_vars[q].symbol)
            ):
                fn = ca.Function("v", [*p_mx, *c_mx], [v.value])
                args = [p_env[i] if p_env[i] is not None else ca.SX(0) for i in range(len(p_env))]
                p_env[idx] = fn(*args, *c_val)

    x = ca.vertcat(*[ca.SX.sym(n) for n in order])
    u = ca.vertcat(*[ca.SX.sym(n) for n in u_names])
    dx = [ca.SX.sym(f"der({n})") for n in state_vars]
    z = [ca.SX.sym(n) for n in alg_vars]
    x_by_name = {n: x[i] for i, n in enumerate(order)}
    u_by_name = {n: u[j] for j, n in enumerate(u_names)}
    args_mx = [
        mo.time,
        *[v.symbol for v in mo.states],
        *[v.symbol for v in mo.der_states],
        *[v.symbol for v in mo.alg_states],
        *[v.symbol for v in mo.inputs],
        *p_mx,
        *c_mx,
    ]
    t_sx = ca.SX.sym("time")
    args_sx = [
        t_sx,
        *[x_by_name[n] for n in state_vars],
        *dx,
        *z,
        *[u_by_name.get(n, p_sx.get(n)) for n in input_vars],
        *p_env,
        *[ca.SX(c) for c in c_val],
    ]
    eq_mx = list(mo.equations)
    if not eq_mx:
        raise ModelicaError(f"model {model!r} has no equation")
    res_fn = ca.Function("res", args_mx, [ca.vertcat(*eq_mx)])
    res = res_fn(*args_sx)
    eq_text = [f"equation {i + 1} ({_equation_text(e)})" for i, e in enumerate(eq_mx)]
    for i in range(res.numel()):
        if ca.depends_on(res[i], t_sx):
            raise ModelicaError(
                f"model {model!r}: {eq_text[i]} depends on time; gpsafe models are autonomous"
            )
    labels = [f"der({n})" for n in state_vars] + [f"{n!r}" for n in alg_vars]
    unknowns = [*dx, *z]
    J = ca.jacobian(res, ca.vertcat(*unknowns))
    for i in range(res.numel()):
        for j, uj in enumerate(u_names):
            if ca.depends_on(J[i, :], u[j]) and ca.depends_on(ca.simplify(J[i, :]), u[j]):
                raise NotControlAffineError(
                    f"model {model!r} is not control-affine in the input {uj!r}: it multiplies an unknown "
                    f"({', '.join(labels)}) in {eq_text[i]}"
                )
    sol = _solve_unknowns(res, unknowns, labels, eq_text, model)
    F_by_state = dict(zip(state_vars, sol[: len(state_vars)], strict=True))
    F = ca.vertcat(*[F_by_state[n] for n in order])
    z_by_name = dict(zip(alg_vars, sol[len(state_vars) :], strict=True))

    # outputs: functions of x and p
    known_out = [*mo.outputs, *[n for n in alg_vars if n not in mo.outputs]]
    asked = _names_list(outputs, "outputs", [*known_out, *state_vars], "outputs or algebraic variables")
    out_exprs: dict[str, ca.SX] = {}
    for n in asked if asked is not None else [n for n in mo.outputs if n not in state_vars]:
        expr = x_by_name[n] if n in x_by_name else z_by_name.get(n)
        if expr is None:
            continue
        if ca.depends_on(expr, u):
            if asked is not None:
                raise ModelicaError(
                    f"output {n!r} of {model!r} depends on the input u (direct feedthrough); it cannot be a function of the state"
                )
            continue
        out_exprs[n] = expr

    env = (p_mx, [numeric[label(q)] for q in mo.parameters])

    def box(variables: dict[str, Any], names: list[str]) -> np.ndarray:
        """The ``min``/``max`` attributes of ``names`` (numbers, or expressions of the parameters)."""
        return np.array(
            [
                [
                    _float(variables[n].min, f"min of {n!r}", env),
                    _float(variables[n].max, f"max of {n!r}", env),
                ]
                for n in names
            ]
        )

    if u_bounds is None:
        u_bounds = box(input_vars, u_names)
        if np.all(~np.isfinite(u_bounds)):
            u_bounds = None
    if x_region is None:
        region = box(state_vars, order)
        x_region = region if np.isfinite(region).any() else None
    x0 = np.array([_float(state_vars[n].start, f"the start of state {n!r}", env) for n in order])
    return ModelicaModel(
        x=x,
        u=u,
        F=F,
        params=pset,
        state_names=tuple(order),
        input_names=tuple(u_names),
        u_bounds=u_bounds,
        x_region=x_region,
        name=name if name is not None else model.replace(".", "_"),
        outputs=out_exprs,
        units=units,
        descriptions=descriptions,
        x0=x0,
        source=(source, model),
        residuals=res,
        equations=tuple(eq_text),
    )
