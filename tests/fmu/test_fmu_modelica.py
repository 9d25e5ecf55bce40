"""Modelica export: balanced, every parameter/start present, and numerically the CasADi model.

The independent check is pymoca (a Modelica parser/flattener with a CasADi backend, test-only
dependency): the exported ``.mo`` is parsed, flattened and translated by pymoca, and its equations are
evaluated at random points against the CasADi right-hand side.  pymoca 0.12 calls ``MX.__div__``, which
casadi >= 3.7 no longer defines; the test adds that alias (a shim for pymoca, not for our output).
"""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pymoca.backends.casadi.api as pymoca_api  # independent Modelica parser (test dependency)
import pytest
from conftest import PLANT_NAMES

from gpsafe.cli import plant_model
from gpsafe.fmu import export_modelica, modelica_expression
from gpsafe.systems import ControlAffineSystem

if not hasattr(ca.MX, "__div__"):
    ca.MX.__div__ = ca.MX.__truediv__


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
    """Unary minus, powers, abs/sign, min/max, division chains, negative constants."""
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
        + ca.log(a + x[0] ** 2),
    )
    g = ca.vertcat(1.0 - x[0] * -2, ca.sin(x[1]))
    system = ControlAffineSystem(x, u, f, g, [(a, 1.7)], name="ops")
    path = export_modelica(system, tmp_path / "ops.mo")
    text = path.read_text()
    assert " * -" not in text and "^ -" not in text and "- -" not in text and "+ -" not in text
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
    assert modelica_expression(ca.if_else(x < 1, x, 0), names).startswith("(if ")
    assert modelica_expression(-x, names) == "(-'end')"
    assert modelica_expression(ca.SX(-0.5) * x, names) == "(-0.5) * 'end'"
    with pytest.raises(ValueError, match="no Modelica name"):
        modelica_expression(x + ca.SX.sym("y"), names)
    with pytest.raises(ValueError, match="OP_ERF"):
        modelica_expression(ca.erf(x), names)
    with pytest.raises(ValueError, match="non-finite"):
        modelica_expression(x + np.inf, names)
