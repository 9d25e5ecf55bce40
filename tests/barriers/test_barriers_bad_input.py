"""Barriers and CLFs refuse NaN/Inf expressions and a relative degree that contradicts the model
(issue 11) at construction, not at the first filter step."""

import math

import casadi as ca
import numpy as np
import pytest

from gpsafe.barriers import CLF, HOCBF, RelativeDegreeError, relative_degree
from gpsafe.systems import ControlAffineSystem, ParameterSet, acc_ch6, robot_ch5


@pytest.fixture(scope="module")
def acc():
    return acc_ch6()


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nonfinite_constant_in_h_or_V(acc, bad):
    x = acc.nominal.x  # [v, z]
    with pytest.raises(ValueError, match="h contains the non-finite constant"):
        HOCBF(acc.nominal, x[1] + bad, 1.0)
    with pytest.raises(ValueError, match="V contains the non-finite constant"):
        CLF(acc.nominal, (x[0] - 20.0) ** 2 + bad)
    with pytest.raises(ValueError, match="non-finite constant"):
        relative_degree(acc.nominal, x[1] - bad * x[0])
    HOCBF(acc.nominal, x[1] - 1.8 * x[0], 1.0)  # the finite barrier of the same shape is fine


def test_barrier_parameter_making_h_infinite(acc):
    x = acc.nominal.x
    P = ParameterSet()
    tau = P.add("tau", 0.0)  # time headway 0 -> 1/tau = inf in every level
    with pytest.raises(ValueError, match=r"barrier 'gap': h is not finite at the parameter values"):
        HOCBF(acc.nominal, x[1] / tau - x[0], 1.0, params=P, name="gap")
    Q = ParameterSet()
    w = Q.add("w", -1.0)
    with pytest.raises(ValueError, match=r"CLF 'V': V is not finite at the parameter values"):
        CLF(acc.nominal, ca.sqrt(w) * (x[0] - 20.0) ** 2, params=Q)


def test_relative_degree_override_above_state_dimension(acc):
    x = acc.nominal.x
    with pytest.raises(RelativeDegreeError, match="exceeds the state dimension n=2"):
        HOCBF(acc.nominal, x[1] - 1.8 * x[0], 1.0, relative_degree=5)


def test_relative_degree_override_must_agree_with_the_model(acc):
    x = acc.nominal.x
    h = x[1] - 1.8 * x[0]  # L_g h = -1.8 / m != 0: relative degree 1
    assert HOCBF(acc.nominal, h, 1.0).r == 1
    with pytest.raises(RelativeDegreeError, match="contradicts the detected relative degree 1"):
        HOCBF(acc.nominal, h, 1.0, relative_degree=2)
    # a declared degree equal to the detected one is accepted
    robot = robot_ch5()
    bar = HOCBF(
        robot.nominal, robot.safety["obstacle"], 1.0, params=robot.objective_params, relative_degree=2
    )
    assert bar.r == 2


def test_override_below_the_degree_hidden_by_a_cancellation():
    """``L_g h`` is ``(x1+1)^2 - x1^2 - 2 x1 - 1``: not structurally zero but zero everywhere, so the
    degree is 2 and an override of 1 would divide by zero in the filter."""
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    c = (x[0] + 1) ** 2 - x[0] ** 2 - 2 * x[0] - 1
    sysm = ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(c, 1))
    assert relative_degree(sysm, x[0]) == 2
    with pytest.raises(RelativeDegreeError, match="zero at every sampled state"):
        relative_degree(sysm, x[0], override=1)


def test_relative_degree_options_are_checked(acc):
    h = acc.nominal.x[1] - 1.8 * acc.nominal.x[0]
    assert relative_degree(acc.nominal, h, max_order=np.int64(2), samples=np.int32(8)) == 1
    for kwargs, what in (
        ({"samples": 2.5}, "samples"),
        ({"samples": 0}, "samples"),
        ({"max_order": True}, "max_order"),
        ({"rtol": math.nan}, "rtol"),
        ({"atol": -1.0}, "atol"),
    ):
        with pytest.raises(ValueError, match=what):
            relative_degree(acc.nominal, h, **kwargs)
