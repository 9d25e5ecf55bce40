"""ControlAffineSystem: construction, validation, tracing, from_dynamics, codegen."""

import subprocess

import casadi as ca
import numpy as np
import pytest

from gpsafe.systems import ControlAffineSystem, NotControlAffineError, ParameterSet


def _pendulum_like():
    P = ParameterSet()
    k = P.add("k", 2.0, "stiffness")
    c = P.add("c", 0.5)
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    return ControlAffineSystem(
        x, u, ca.vertcat(x[1], -k * ca.sin(x[0]) - c * x[1]), ca.vertcat(0, 1 + x[0] ** 2), P
    )


def test_numeric_rhs_matches_formula():
    s = _pendulum_like()
    x, u = np.array([0.3, -1.2]), np.array([0.7])
    expected = [-1.2, -2.0 * np.sin(0.3) - 0.5 * -1.2 + (1 + 0.09) * 0.7]
    np.testing.assert_allclose(s.xdot(x, u), expected, rtol=1e-14)
    np.testing.assert_allclose(
        s.xdot(x, u, {"k": 3.0}), [-1.2, -3 * np.sin(0.3) + 0.6 + 1.09 * 0.7], rtol=1e-14
    )
    assert s.param_names == ("k", "c")
    np.testing.assert_array_equal(s.param_defaults, [2.0, 0.5])
    s2 = s.with_params(c=0.0)
    np.testing.assert_allclose(s2.f_value(x), [-1.2, -2 * np.sin(0.3)], rtol=1e-14)
    assert s.u_bounds.shape == (1, 2) and np.isinf(s.u_bounds).all()


def test_from_functions_traces_python_code():
    def f(x, p):
        return [x[1], -p["a"] * x[0] ** 3]

    def g(x, p):
        return [[0.0], [p["b"]]]

    s = ControlAffineSystem.from_functions(f, g, n=2, m=1, params={"a": 1.5, "b": 2.0}, u_bounds=(-1, 1))
    np.testing.assert_allclose(s.xdot([2.0, 1.0], [0.5]), [1.0, -1.5 * 8 + 1.0])
    np.testing.assert_array_equal(s.u_bounds, [[-1, 1]])


def test_from_dynamics_splits_affine_and_rejects_nonaffine():
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 2)
    F = ca.vertcat(x[1] + x[0] * u[0], ca.cos(x[0]) * u[1] - x[1] ** 3 + u[0])
    s = ControlAffineSystem.from_dynamics(x, u, F)
    xs = np.array([0.4, -0.3])
    np.testing.assert_allclose(s.f_value(xs), [-0.3, 0.027], rtol=1e-14)
    np.testing.assert_allclose(s.g_value(xs), [[0.4, 0.0], [1.0, np.cos(0.4)]], rtol=1e-14)
    # structurally u-dependent Jacobian that is numerically constant is accepted
    F2 = ca.vertcat(x[1], u[0] + (ca.sin(u[1]) ** 2 + ca.cos(u[1]) ** 2) * x[0])
    s2 = ControlAffineSystem.from_dynamics(x, u, F2)
    np.testing.assert_allclose(s2.f_value(xs), [-0.3, 0.4], rtol=1e-12)
    with pytest.raises(NotControlAffineError, match=r"dF2/du1"):
        ControlAffineSystem.from_dynamics(x, u, ca.vertcat(x[1], u[0] ** 2))
    with pytest.raises(NotControlAffineError, match=r"dF1/du2"):
        ControlAffineSystem.from_dynamics(x, u, ca.vertcat(ca.sin(u[1]), u[0]))


@pytest.mark.parametrize(
    ("build", "exc", "msg"),
    [
        (lambda x, u, P: ControlAffineSystem(np.zeros(2), u, x, ca.vertcat(0, 1)), TypeError, "casadi.SX"),
        (lambda x, u, P: ControlAffineSystem(2 * x, u, x, ca.vertcat(0, 1)), ValueError, "purely symbolic"),
        (
            lambda x, u, P: ControlAffineSystem(x, u, ca.vertcat(x, 1), ca.vertcat(0, 1)),
            ValueError,
            "f must have shape",
        ),
        (lambda x, u, P: ControlAffineSystem(x, u, x, ca.SX.ones(3, 1)), ValueError, "g must have shape"),
        (lambda x, u, P: ControlAffineSystem(x, u, x * u, ca.vertcat(0, 1)), ValueError, "input u"),
        (
            lambda x, u, P: ControlAffineSystem(x, u, x * ca.SX.sym("q"), ca.vertcat(0, 1)),
            ValueError,
            "undeclared",
        ),
        (
            lambda x, u, P: ControlAffineSystem(x, u, x, ca.vertcat(0, 1), u_bounds=(1, -1)),
            ValueError,
            "lower bound",
        ),
        (
            lambda x, u, P: ControlAffineSystem(x, u, x, ca.vertcat(0, 1), u_bounds=(np.nan, 1)),
            ValueError,
            "NaN",
        ),
        (
            lambda x, u, P: ControlAffineSystem(x, u, x, ca.vertcat(0, 1), state_names=["a"]),
            ValueError,
            "state_names",
        ),
        (
            lambda x, u, P: ControlAffineSystem(x, x[0], x, ca.vertcat(0, 1)),
            ValueError,
            "purely symbolic|share",
        ),
        (lambda x, u, P: ControlAffineSystem(ca.MX.sym("x", 2), u, x, ca.vertcat(0, 1)), TypeError, "SX"),
        (lambda x, u, P: P.add("bad", float("nan")), ValueError, "finite"),
        (lambda x, u, P: P.add("k", 1.0), ValueError, "duplicate"),
    ],
)
def test_bad_input_raises_clear_errors(build, exc, msg):
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    P = ParameterSet()
    P.add("k", 1.0)
    with pytest.raises(exc, match=msg):
        build(x, u, P)


def test_nan_parameter_values_rejected():
    s = _pendulum_like()
    with pytest.raises(ValueError, match="finite"):
        s.xdot([0, 0], [0], {"k": np.nan})
    with pytest.raises(ValueError, match="finite"):
        s.with_params(c=float("inf"))
    with pytest.raises(KeyError, match="unknown"):
        s.with_params(zzz=1.0)
    with pytest.raises(ValueError, match="state must have 2"):
        s.xdot([0, 0, 0], [0])


def test_uncertainty_is_difference_in_nominal_symbols():
    nom = _pendulum_like()
    # a true model built from *different* symbols, parameters matched by name
    x = ca.SX.sym("y", 2)
    u = ca.SX.sym("v")
    P = ParameterSet()
    k = P.add("k", 2.0)
    c = P.add("c", 0.5)
    e = P.add("extra", 0.25)
    true = ControlAffineSystem(
        x, u, ca.vertcat(x[1], -k * ca.sin(x[0]) - c * x[1] + e * x[0]), ca.vertcat(0, 2), P
    )
    df, dg, merged = nom.uncertainty(true)
    assert merged.names == ("k", "c", "extra")
    fn = ca.Function("d", [nom.x, merged.symbols], [df, dg])
    xs = np.array([0.7, 0.1])
    dfv, dgv = (np.asarray(v).ravel() for v in fn(xs, merged.defaults))
    np.testing.assert_allclose(dfv, [0.0, 0.25 * 0.7], atol=1e-15)
    np.testing.assert_allclose(dgv, [0.0, 2 - (1 + 0.49)], atol=1e-15)
    P2 = ParameterSet()
    P2.add("k", 3.0)  # same name, other value: refused
    bad = ControlAffineSystem(x, u, x * 0, ca.vertcat(0, P2["k"]), P2)
    with pytest.raises(ValueError, match="shared names"):
        nom.uncertainty(bad)


def test_codegen_c_compiles_and_matches(tmp_path):
    s = _pendulum_like()
    res = s.codegen(tmp_path, prefix="pend")
    assert res.c_file.exists() and res.h_file is not None and res.h_file.exists()
    assert res.functions == ("pend_rhs", "pend_f", "pend_g", "pend_rhs_jac_x")
    so = tmp_path / "pend.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O1", "-o", str(so), str(res.c_file)], check=True)
    rng = np.random.default_rng(3)
    for which in ("rhs", "rhs_jac_x"):
        ext = ca.external(f"pend_{which}", str(so))
        ref = s.function(which)
        for _ in range(5):
            xs, us, ps = rng.normal(size=2), rng.normal(size=1), rng.uniform(0.1, 3, 2)
            np.testing.assert_allclose(np.asarray(ext(xs, us, ps)), np.asarray(ref(xs, us, ps)), rtol=1e-14)
