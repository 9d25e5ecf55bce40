"""Modelica export: balanced, every parameter/start present, and numerically the CasADi model.

The independent check is pymoca (a Modelica parser/flattener with a CasADi backend, test-only
dependency): the exported ``.mo`` is parsed, flattened and translated by pymoca, and its equations are
evaluated at random points against the CasADi right-hand side.  Shims for pymoca 0.12 (not for our
output): it calls ``MX.__div__``, which casadi >= 3.7 no longer defines (alias added); it has no
``noEvent`` and no ``rem`` (added with their Modelica meaning: the value of the argument, and
``x - div(x, y) * y`` = C ``fmod``); it names the CasADi Function of a function nested in the model
``Model.f``, which CasADi refuses (the dot is replaced).  That the model has no events is checked on
pymoca's parse tree: every relation, ``if`` and event-capable function sits inside ``noEvent``.
"""

from __future__ import annotations

import math
import re

import casadi as ca
import numpy as np
import pymoca.ast as pymoca_ast
import pymoca.backends.casadi.api as pymoca_api  # independent Modelica parser (test dependency)
import pymoca.backends.casadi.generator as pymoca_generator
import pymoca.parser as pymoca_parser
import pytest
from conftest import PLANT_NAMES

from gpsafe.cli import plant_model
from gpsafe.fmu import export_modelica, modelica_expression
from gpsafe.systems import ControlAffineSystem

if not hasattr(ca.MX, "__div__"):
    ca.MX.__div__ = ca.MX.__truediv__
if not hasattr(ca.MX, "noEvent"):
    ca.MX.noEvent = lambda self: self
if not hasattr(ca.MX, "rem"):
    ca.MX.rem = ca.MX.fmod


class _CasadiForPymoca:
    """casadi as pymoca's generator sees it, except that Function names may contain dots."""

    def __getattr__(self, name):
        return getattr(ca, name)

    @staticmethod
    def Function(name, *args):
        return ca.Function(name.replace(".", "_"), *args)


pymoca_generator.ca = _CasadiForPymoca()

_RELATIONS = {"<", "<=", ">", ">=", "==", "<>"}
_EVENT_FUNCTIONS = {"min", "max", "abs", "sign", "floor", "ceil", "rem", "mod", "div", "integer"}


def _events_outside_noevent(text):
    """Relations, ``if`` expressions and event-capable calls of the parsed ``text`` not under ``noEvent``."""
    found, seen = [], set()

    def walk(node, inside):
        if isinstance(node, list | dict):
            for item in node.values() if isinstance(node, dict) else node:
                walk(item, inside)
            return
        if not isinstance(node, pymoca_ast.Node) or id(node) in seen:  # back references: parent, ...
            return
        seen.add(id(node))
        if isinstance(node, pymoca_ast.Expression):
            op = node.operator.name if isinstance(node.operator, pymoca_ast.ComponentRef) else node.operator
            if op == "noEvent":
                inside = True
            elif not inside and (op in _RELATIONS or op in _EVENT_FUNCTIONS):
                found.append(op)
        elif isinstance(node, pymoca_ast.IfExpression) and not inside:
            found.append("if")
        for key, value in vars(node).items():
            if key != "parent":
                walk(value, inside)

    walk(pymoca_parser.parse(text), False)
    return found


def _transfer(path, name):
    return pymoca_api.transfer_model(str(path.parent), name, {"replace_constants": False, "cache": False})


def _pymoca_rhs(model):
    """xdot(x, u, p) from pymoca's residual equations (linear in der(x))."""
    x = ca.vertcat(*[s.symbol for s in model.states])
    dx = ca.vertcat(*[s.symbol for s in model.der_states])
    u = ca.vertcat(*[s.symbol for s in model.inputs])
    p = ca.vertcat(*[s.symbol for s in model.parameters])
    res = ca.vertcat(*model.equations)
    J = ca.jacobian(res, dx)
    r0 = ca.substitute(res, dx, ca.MX.zeros(dx.shape))
    return ca.Function("rhs", [x, u, p], [-ca.solve(J, r0)])


def _structure(text):
    decl = re.findall(r"^\s*(parameter Real|input Real|output Real|Real) (\w+)", text, flags=re.M)
    eqs = re.findall(r"^\s*der\((\w+)\) = ", text, flags=re.M)
    unknowns = [n for kind, n in decl if kind in ("output Real", "Real")]
    return dict(decl), eqs, unknowns


@pytest.mark.parametrize("fault", ["none", "parameters", "inputs"])
@pytest.mark.parametrize("name", PLANT_NAMES)
def test_fmu_modelica_is_the_casadi_model(tmp_path, name, fault):
    system, x0, units = plant_model(name)
    path = export_modelica(system, tmp_path / f"{system.name}.mo", x0=x0, fault=fault, units=units)
    text = path.read_text()
    assert "Modelica." not in text and "import" not in text  # self-contained, no MSL
    _, eqs, unknowns = _structure(text)
    assert eqs == list(system.state_names) and unknowns == list(system.state_names)  # balanced: n = n
    for p in system.params:
        assert re.search(rf"parameter Real {p.name}\b.* = {re.escape(repr(p.default))} ", text)
    for s, v in zip(system.state_names, x0, strict=True):
        assert re.search(rf"output Real {s}\(start = {re.escape(repr(float(v)))}, fixed = true", text)

    assert _events_outside_noevent(text) == []
    model = _transfer(path, system.name)
    assert [s.symbol.name() for s in model.states] == list(system.state_names)
    assert [float(s.start) for s in model.states] == list(x0)
    theta = [f"theta_{n}" for n in system.input_names] if fault != "none" else []
    bias = [f"bias_{n}" for n in system.input_names] if fault != "none" else []
    ins = [s.symbol.name() for s in model.inputs]
    assert set(ins) == set(system.input_names) | (set(theta + bias) if fault == "inputs" else set())
    pars = {s.symbol.name(): float(s.value) for s in model.parameters}
    expected = dict(system.params.as_dict())
    if fault == "parameters":
        expected.update({t: 1.0 for t in theta} | {b: 0.0 for b in bias})
    assert pars == expected

    fn = _pymoca_rhs(model)
    rng = np.random.default_rng(0)
    pnames = [s.symbol.name() for s in model.parameters]
    for _ in range(20):
        x = rng.uniform(-3, 3, system.n)
        u = rng.uniform(-2, 2, system.m)
        th, b = rng.uniform(0.3, 1.0, system.m), rng.normal(size=system.m)
        pv = dict(
            zip(
                system.param_names,
                system.param_defaults * rng.uniform(0.5, 1.5, len(system.params)),
                strict=True,
            )
        )
        fault_vals = dict(zip(theta + bias, [*th, *b], strict=True)) if theta else {}
        uin = [dict(zip(system.input_names, u, strict=True)).get(n, fault_vals.get(n)) for n in ins]
        pin = [pv.get(n, fault_vals.get(n)) for n in pnames]
        got = np.asarray(fn(x, uin, pin)).ravel()
        ua = th * u + b if fault != "none" else u
        want = system.xdot(x, ua, pv)
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_fmu_modelica_printer_operators(tmp_path):
    """Unary minus, powers, abs/sign, min/max, division chains, negative constants, relations, if, floor,
    ceil, fmod, erf: the values of CasADi, and no event anywhere (all under noEvent)."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    a = ca.SX.sym("a")
    f = ca.vertcat(
        -(x[0] ** 3) + ca.fabs(x[1]) * ca.sign(x[0]) - x[0] / (-x[1] + 4) - (x[0] - (x[1] - 2.5)),
        ca.sin(x[0] * x[1])
        + ca.fmin(x[0], a) * ca.fmax(x[1], -0.5)
        + ca.exp(-(x[0] ** 2)) / a / (a * 2)
        + ca.sqrt(x[1] ** 2 + 1) ** a
        - ca.cos(x[0]) ** -2
        + ca.tanh(x[1])
        + ca.log(a + x[0] ** 2)
        + ca.if_else(x[0] < x[1], x[0] * a, -x[1])
        + (x[0] >= 0.3) * a
        + ca.logic_and(x[0] > -1, ca.logic_not(x[1] == 0.25))
        + ca.floor(2 * x[0]) * ca.ceil(x[1])
        + ca.fmod(3 * x[0], 0.7)
        + ca.erf(a * x[0] - x[1]),
    )
    g = ca.vertcat(1.0 - x[0] * -2, ca.sin(x[1]) + ca.erf(x[1]))
    system = ControlAffineSystem(x, u, f, g, [(a, 1.7)], name="ops")
    path = export_modelica(system, tmp_path / "ops.mo")
    text = path.read_text()
    assert " * -" not in text and "^ -" not in text and "- -" not in text and "+ -" not in text
    assert _events_outside_noevent(text) == []
    model = _transfer(path, "ops")
    fn = _pymoca_rhs(model)
    rng = np.random.default_rng(1)
    for _ in range(50):
        xv = rng.uniform(-2, 2, 2)
        uv = rng.uniform(-1, 1, 1)
        np.testing.assert_allclose(np.asarray(fn(xv, uv, [1.7])).ravel(), system.xdot(xv, uv), rtol=1e-12)


def test_fmu_modelica_printer_names_and_errors():
    x = ca.SX.sym("x")
    names = {x.element_hash(): "'end'"}
    assert modelica_expression(ca.if_else(x < 1, x, 0), names).startswith("noEvent(if ")
    assert modelica_expression(ca.fmax(x, 2), names) == "noEvent(max('end', 2.0))"
    assert modelica_expression(-x, names) == "(-'end')"
    assert modelica_expression(ca.SX(-0.5) * x, names) == "(-0.5) * 'end'"
    with pytest.raises(ValueError, match="no Modelica name"):
        modelica_expression(x + ca.SX.sym("y"), names)
    with pytest.raises(ValueError, match="OP_ERF"):
        modelica_expression(ca.erf(x), names)  # needs the helper function: only with used=
    used = set()
    assert modelica_expression(ca.erf(x), names, used) == "gpsafe_erf('end')" and used == {"gpsafe_erf"}
    with pytest.raises(ValueError, match="non-finite"):
        modelica_expression(x + np.inf, names)


def test_fmu_modelica_erf_matches_math_erf(tmp_path):
    """The exported erf function, run through pymoca, against math.erf over its whole range."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    system = ControlAffineSystem(x, u, ca.erf(x), ca.SX(1.0), name="erf_probe")
    path = export_modelica(system, tmp_path / "erf_probe.mo")
    assert _events_outside_noevent(path.read_text()) == []
    fn = _pymoca_rhs(_transfer(path, "erf_probe"))
    grid = np.concatenate(
        [np.linspace(-7, 7, 1401), np.logspace(-300, 0, 61), [2.5, -2.5, np.nextafter(2.5, 0), 30.0, 1e150]]
    )
    for v in grid:
        got = float(fn(v, 0.0, ca.DM.zeros(0, 1)))
        assert abs(got - math.erf(v)) <= 2e-15 * abs(math.erf(v)) + 1e-300, (v, got, math.erf(v))
    assert float(fn(0.0, 0.0, ca.DM.zeros(0, 1))) == 0.0


def test_fmu_modelica_refuses_what_it_cannot_print(tmp_path):
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    system = ControlAffineSystem(x, u, ca.erfinv(x / 2), ca.SX(1.0), name="bad")
    with pytest.raises(ValueError, match=r"der\(x1\).*OP_ERFINV"):
        export_modelica(system, tmp_path / "bad.mo")
    assert not (tmp_path / "bad.mo").exists()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"x0": [1.0]}, ValueError, "x0 must be 2 finite"),
        ({"x0": [np.nan, 0.0]}, ValueError, "x0 must be 2 finite"),
        ({"x0": ["1", "2"]}, TypeError, "x0 must be 2 real numbers"),
        ({"fault": None}, TypeError, "fault must be a str"),
        ({"fault": "maybe"}, ValueError, "fault must be one of"),
        ({"units": {"angle": 3}}, TypeError, "units must map str to str"),
        ({"model_name": ""}, ValueError, "model_name"),
        ({"model_name": "end"}, ValueError, "model_name"),
        ({"model_name": 3}, ValueError, "model_name"),
        ({"description": b"bytes"}, TypeError, "description must be a str"),
        ({"description": "a\x07b"}, ValueError, "cannot carry"),
    ],
)
def test_fmu_modelica_refuses_bad_arguments(tmp_path, kwargs, error, match):
    system, _, _ = plant_model("pendulum")
    with pytest.raises(error, match=match):
        export_modelica(system, tmp_path / "p.mo", **kwargs)
    with pytest.raises(ValueError, match="is a directory"):
        export_modelica(system, tmp_path)
    assert list(tmp_path.iterdir()) == []
