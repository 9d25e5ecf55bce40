"""ScipyPlant: exact against the analytic ZOH solution of a linear system; clear errors on bad input."""

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from gpsafe.sim import Plant, ScipyPlant
from gpsafe.systems import ControlAffineSystem, pendulum

A = np.array([[0.0, 1.0], [-4.0, -0.4]])
B = np.array([[0.0], [1.0]])


def _linear():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, ca.mtimes(ca.DM(A), x), ca.DM(B), name="oscillator")


def _zoh_exact(x, u, dt):
    """x(t + dt) for ẋ = A x + B u with u constant: the block-matrix exponential."""
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = A, B
    E = expm(M * dt)
    return E[:2, :2] @ x + E[:2, 2:] @ np.atleast_1d(u)


@pytest.mark.parametrize("method", ["DOP853", "Radau"])
def test_matches_the_analytic_solution(method):
    plant = ScipyPlant(_linear(), method=method, rtol=1e-11, atol=1e-13)
    assert isinstance(plant, Plant)
    x = plant.reset([1.0, -0.5], t0=2.0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        u = rng.uniform(-3, 3)
        x = _zoh_exact(x, u, 0.1)
        got = plant.advance([u], 0.1)
        np.testing.assert_allclose(got, x, atol=1e-9)
    assert plant.t == pytest.approx(4.0)
    np.testing.assert_array_equal(plant.x, got)


def test_parameters_by_name_change_the_dynamics():
    pm = pendulum()
    slow = ScipyPlant(pm.true)
    fast = ScipyPlant(pm.true, params={"grav": 20.0})
    assert fast.describe()["params"]["grav"] == 20.0
    slow.reset([0.5, 0.0])
    fast.reset([0.5, 0.0])
    a, b = slow.advance([0.0], 0.2), fast.advance([0.0], 0.2)
    # small-angle check: angle drops faster under stronger gravity
    assert b[0] < a[0] < 0.5


def test_advance_returns_a_copy():
    plant = ScipyPlant(_linear())
    plant.reset([1.0, 0.0])
    out = plant.advance([0.0], 0.1)
    out[:] = 99.0
    assert plant.x[0] != 99.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda p: p.reset([1.0]), "2 entries"),
        (lambda p: p.reset([np.nan, 0.0]), "finite"),
        (lambda p: p.advance([1.0, 2.0], 0.1), "1 entries"),
        (lambda p: p.advance([np.inf], 0.1), "finite"),
        (lambda p: p.advance([0.0], 0.0), "positive"),
        (lambda p: p.advance([0.0], -0.1), "positive"),
    ],
)
def test_bad_input_raises(call, message):
    plant = ScipyPlant(_linear())
    plant.reset([0.0, 0.0])
    with pytest.raises(ValueError, match=message):
        call(plant)


def test_bad_tolerance_raises():
    with pytest.raises(ValueError, match="rtol"):
        ScipyPlant(_linear(), rtol=0.0)
