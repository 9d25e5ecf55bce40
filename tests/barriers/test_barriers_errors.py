"""Bad input to barriers, CLFs, class-K functions and the compiler gives clear errors."""

import casadi as ca
import numpy as np
import pytest

from gpsafe.barriers import (
    CLF,
    HOCBF,
    RelativeDegreeError,
    compile_terms,
    custom,
    linear,
    quadratic,
    relative_degree,
)
from gpsafe.systems import ControlAffineSystem, robot_ch5


@pytest.fixture
def robot():
    return robot_ch5()


def test_non_scalar_h(robot):
    with pytest.raises(ValueError, match="scalar"):
        HOCBF(robot.nominal, robot.nominal.x[:2], 1.0)


def test_h_depending_on_u(robot):
    with pytest.raises(ValueError, match="input u"):
        HOCBF(robot.nominal, robot.nominal.x[0] + robot.nominal.u[0], 1.0)
    with pytest.raises(ValueError, match="input u"):
        CLF(robot.nominal, robot.nominal.u[1] ** 2)


def test_undeclared_symbol_in_h(robot):
    with pytest.raises(ValueError, match=r"undeclared symbol\(s\) \['cx', 'cy', 'R'\]"):
        HOCBF(robot.nominal, robot.safety["obstacle"], 1.0)  # obstacle params not passed


def test_wrong_alpha_count(robot):
    with pytest.raises(ValueError, match="3 entries but h has relative degree 2"):
        HOCBF(robot.nominal, robot.safety["obstacle"], [1, 1, 1], params=robot.objective_params)


def test_mx_and_bad_types(robot):
    with pytest.raises(TypeError, match="MX"):
        HOCBF(robot.nominal, ca.MX.sym("h"), 1.0)
    with pytest.raises(TypeError, match="ControlAffineSystem"):
        HOCBF("robot", robot.nominal.x[0], 1.0)
    with pytest.raises(TypeError, match="class-K"):
        HOCBF(robot.nominal, robot.safety["obstacle"], ["fast", 1], params=robot.objective_params)


def test_no_relative_degree():
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    sysm = ControlAffineSystem(x, u, ca.vertcat(0, x[0]), ca.vertcat(0, 1))  # u never reaches x1
    with pytest.raises(RelativeDegreeError, match="no relative degree"):
        relative_degree(sysm, x[0])
    # a coefficient that is identically zero but not structurally so: the numeric stage decides
    c = (x[0] + 1) ** 2 - x[0] ** 2 - 2 * x[0] - 1
    assert not c.is_zero()
    sys2 = ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(c, 1))
    assert relative_degree(sys2, x[0]) == 2
    sys3 = ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(c + 1e-6, 1))
    assert relative_degree(sys3, x[0]) == 1  # a small but real coefficient is not rounded away


def test_relative_degree_override(robot):
    obs = robot.safety["obstacle"]
    with pytest.raises(RelativeDegreeError, match="identically zero"):
        HOCBF(robot.nominal, obs, 1.0, relative_degree=1, params=robot.objective_params)
    x = robot.nominal.x
    with pytest.raises(RelativeDegreeError, match="contradicts the detected relative degree 1"):
        HOCBF(robot.nominal, x[0] + 0.01 * x[2], 1.0, relative_degree=2)
    with pytest.raises(ValueError, match="positive integer"):
        HOCBF(robot.nominal, obs, 1.0, relative_degree=0, params=robot.objective_params)


def test_class_k_errors():
    with pytest.raises(ValueError, match="positive"):
        linear(-1.0)
    with pytest.raises(ValueError, match="finite"):
        quadratic(float("nan"))
    with pytest.raises(ValueError, match="alpha\\(0\\)"):
        custom(lambda s: s + 1.0)
    with pytest.raises(ValueError, match="scalar"):
        custom(lambda s: ca.vertcat(s, s))
    with pytest.warns(UserWarning, match="decreases"):
        custom(lambda s: ca.sin(s))


def test_compile_errors(robot):
    bar = HOCBF(robot.nominal, robot.safety["obstacle"], 1.0, params=robot.objective_params, name="o")
    other = robot_ch5()
    with pytest.raises(ValueError, match="different system"):
        compile_terms(other.nominal, [bar])
    with pytest.raises(ValueError, match="share the name"):
        compile_terms(robot.nominal, [bar, bar])
    with pytest.raises(TypeError, match="HOCBF"):
        compile_terms(robot.nominal, ["o"])
    ct = compile_terms(robot.nominal, [bar])
    with pytest.raises(ValueError, match="finite"):
        ct.set_params(cx=np.nan)
    with pytest.raises(KeyError, match="unknown parameter"):
        ct.set_params(nope=1.0)
    with pytest.raises(ValueError, match="4 entries"):
        ct.evaluate([0.0, 1.0])
    with pytest.raises(ValueError, match="non-finite"):
        ct.evaluate([0.0, np.nan, 0.0, 0.0])
