"""Bad models and arguments are refused where the model is built (issue 11), not at the first step."""

import math

import casadi as ca
import numpy as np
import pytest

from gpsafe.systems import ControlAffineSystem, NotControlAffineError, ParameterSet, acc_ch6, robot_ch5


def _xu(n: int = 2, m: int = 1) -> tuple[ca.SX, ca.SX]:
    return ca.SX.sym("x", n), ca.SX.sym("u", m)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_constant_in_f_or_g_is_refused(bad):
    x, u = _xu()
    with pytest.raises(ValueError, match=r"f contains the non-finite constant"):
        ControlAffineSystem(x, u, ca.vertcat(x[1], x[0] + bad), ca.vertcat(0, 1))
    with pytest.raises(ValueError, match=r"g contains the non-finite constant"):
        ControlAffineSystem(x, u, ca.vertcat(x[1], -x[0]), ca.vertcat(0, bad * x[0]))
    # a finite model with the same structure is fine (the check is not over-eager)
    ControlAffineSystem(x, u, ca.vertcat(x[1], x[0] + 1.0), ca.vertcat(0, 2.0 * x[0]))


def test_with_params_making_the_model_infinite_is_refused():
    x, u = _xu()
    P = ParameterSet()
    mass = P.add("m", 2.0)
    s = ControlAffineSystem(x, u, ca.vertcat(x[1], -x[0] / mass), ca.vertcat(0, 1 / mass), P)
    np.testing.assert_allclose(s.g_value([0.0, 0.0]), [[0.0], [0.5]])
    with pytest.raises(ValueError, match=r"not finite at the parameter values \{'m': 0"):
        s.with_params(m=0.0)
    # the thesis plants divide by their mass as well
    with pytest.raises(ValueError, match="not finite at the parameter values"):
        acc_ch6().nominal.with_params(m=0)
    with pytest.raises(ValueError, match="not finite at the parameter values"):
        robot_ch5().true.with_params(m=0)
    # log of a negative parameter is NaN everywhere: refused the same way
    Q = ParameterSet()
    k = Q.add("k", 1.0)
    s2 = ControlAffineSystem(x, u, ca.vertcat(x[1], ca.log(k) * x[0]), ca.vertcat(0, 1), Q)
    with pytest.raises(ValueError, match="not finite"):
        s2.with_params(k=-1.0)
    # a singularity at one state is not a model error (only parameter-only terms are folded)
    ControlAffineSystem(x, u, ca.vertcat(x[1], 1 / x[0]), ca.vertcat(0, 1))


def test_every_constructor_path_checks_finiteness():
    """from_functions, from_dynamics and with_params all go through the constructor's check, so a
    NaN model never exists (and so can never be exported to an FMU or Modelica)."""
    with pytest.raises(ValueError, match="non-finite constant"):
        ControlAffineSystem.from_functions(
            lambda x, p: [x[1], x[0] * math.nan], lambda x, p: [[0.0], [1.0]], n=2, m=1
        )
    x, u = _xu()
    with pytest.raises(ValueError, match="non-finite constant"):
        ControlAffineSystem.from_dynamics(x, u, ca.vertcat(x[1], u[0] + math.inf))
    with pytest.raises(ValueError, match="not finite"):
        acc_ch6().true.with_params(m=550.0, dm=-550.0)  # true mass m + dm = 0


@pytest.mark.parametrize(
    ("bounds", "msg"),
    [
        ((1.0, 1.0), "every interval has zero width"),
        ((2.0, -2.0), "lower bound above"),
        (5, "scalar"),
        (np.float64(5.0), "scalar"),
        ("ab", "numbers"),
        ((0.0, [1.0, 2.0, 3.0]), r"\(lower, upper\) numbers"),
        (([0.0, 0.0], [1.0, 1.0]), "scalars or have 1 entries"),
    ],
)
def test_bad_input_boxes(bounds, msg):
    x, u = _xu()
    with pytest.raises(ValueError, match=msg):
        ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(0, 1), u_bounds=bounds)


def test_input_box_forms_that_are_fine():
    x, u = _xu(2, 2)
    g = ca.SX.eye(2)
    s = ControlAffineSystem(x, u, x, g, u_bounds=(np.int64(-2), 3))
    np.testing.assert_array_equal(s.u_bounds, [[-2, 3], [-2, 3]])
    s = ControlAffineSystem(x, u, x, g, u_bounds=np.array([[-1, 1], [0, 4]]))
    np.testing.assert_array_equal(s.u_bounds, [[-1, 1], [0, 4]])
    s = ControlAffineSystem(x, u, x, g, u_bounds=(-np.inf, np.inf))  # unbounded is not zero width
    assert np.isinf(s.u_bounds).all()
    s = ControlAffineSystem(x, u, x, g, u_bounds=([-1, 2], [1, 2]))  # one pinned input: eliminated
    np.testing.assert_array_equal(s.u_bounds, [[-1, 1], [2, 2]])
    with pytest.raises(ValueError, match="every interval has zero width"):
        ControlAffineSystem(x, u, x, g, u_bounds=([1, 2], [1, 2]))


def test_numpy_integers_are_positive_integers():
    s = ControlAffineSystem.from_functions(
        lambda x, p: [x[1], -x[0]], lambda x, p: [[0.0], [1.0]], n=np.int64(2), m=np.int32(1)
    )
    assert (s.n, s.m) == (2, 1)
    for n, m in ((0, 1), (2, True), (2.0, 1), (np.int64(-1), 1)):
        with pytest.raises(ValueError, match="positive integers"):
            ControlAffineSystem.from_functions(lambda x, p: x, lambda x, p: [[0.0], [1.0]], n=n, m=m)


def test_from_dynamics_checks_affinity_in_the_operating_region():
    x, u = _xu()
    # affine on [-1, 1]^2 (the kink is at x1 = 2), quadratic in u where the model is used
    F = ca.vertcat(x[1], u[0] + u[0] ** 2 * ca.fmax(x[0] - 2.0, 0.0))
    with pytest.raises(NotControlAffineError, match=r"dF2/du1"):
        ControlAffineSystem.from_dynamics(x, u, F, x_region=((0.0, -1.0), (5.0, 1.0)))
    # inputs are drawn from u_bounds: a non-affinity beyond |u| = 10 is found when u reaches there
    F2 = ca.vertcat(x[1], x[0] * u[0] + ca.fmax(u[0] - 15.0, 0.0) ** 2)
    with pytest.raises(NotControlAffineError, match=r"dF2/du1"):
        ControlAffineSystem.from_dynamics(x, u, F2, u_bounds=(-30.0, 30.0))
    # an expression that only looks non-affine is simplified away or sampled, and accepted
    F3 = ca.vertcat(x[1], u[0] * (x[0] + 1) ** 2 - u[0] * x[0] ** 2)
    s = ControlAffineSystem.from_dynamics(x, u, F3, x_region=((-5.0, -5.0), (5.0, 5.0)))
    np.testing.assert_allclose(s.g_value([3.0, 0.0]), [[0.0], [7.0]], rtol=1e-12)
