"""The new user's friction list of issue 27 §4: each item as a user meets it, with its fix.

References are independent of the code under test: a plain-Python reference against the same law
written in CasADi arithmetic, a filter with a pinned input against the filter of the model without
that input, closed forms of the cart's barrier."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.learning import GaussianProcess
from gpsafe.sim import simulate
from gpsafe.sim.native import NativePlant


def _cart(bounds=(-2.0, 2.0)) -> ControlAffineSystem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=bounds)


# -- reference= as a plain Python callable ---------------------------------------------------------
def _goal_numpy(t, x):
    """A numpy goal law with a branch: not CasADi arithmetic."""
    if x[0] > 10.0:
        return [0.0]
    return [float(np.clip(3.0 * (8.0 - x[0]) - 2.0 * x[1], -2.0, 2.0))]


def _goal_casadi(t, x):
    """The same law in generic arithmetic (the form the C++ episode compiles)."""
    law = ca.fmin(ca.fmax(3.0 * (8.0 - x[0]) - 2.0 * x[1], -2.0), 2.0)
    return ca.if_else(x[0] > 10.0, 0.0, law)


def test_a_plain_python_reference_runs_in_the_python_loop():
    cart = _cart()
    h = 5.0 - cart.x[0]
    py = safety_filter(cart, h, reference=_goal_numpy)
    sym = safety_filter(cart, h, reference=_goal_casadi)
    for state in ([0.0, 0.0], [3.0, 1.0], [4.9, 0.1], [-3.0, -1.0]):
        np.testing.assert_allclose(py(state), sym(state), rtol=0, atol=1e-9)
    a = simulate(NativePlant(cart), py, 3.0, 0.05, x0=[0.0, 0.0], progress=False)
    b = simulate(NativePlant(cart), sym, 3.0, 0.05, x0=[0.0, 0.0], progress=False)
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9 * np.abs(b.x).max())
    assert a.x[:, 0].max() <= 5.0 + 1e-6  # and the wall holds


def test_a_plain_python_reference_is_refused_where_it_would_be_compiled():
    cart = _cart()
    safe = safety_filter(cart, 5.0 - cart.x[0], reference=_goal_numpy)
    with pytest.raises(TypeError, match=r"plain Python callable.*generic arithmetic.*ca.if_else"):
        safe.native_episode_args()


def test_a_reference_of_the_wrong_size_or_non_numbers_is_named():
    cart = _cart()
    with pytest.raises(ValueError, match="gives 2 inputs, expected 1"):  # symbolic: at construction
        safety_filter(cart, 5.0 - cart.x[0], reference=lambda t, x: ca.vertcat(x[0], 1.0))
    numeric = safety_filter(
        cart, 5.0 - cart.x[0], reference=lambda t, x: np.array([x[0], 1.0]) if x[0] > 0 else 0
    )
    with pytest.raises(ValueError, match="gives 2 inputs, expected 1"):  # numbers: at the call
        numeric([1.0, 0.0])
    safe = safety_filter(cart, 5.0 - cart.x[0], reference=lambda t, x: {"u": float(x[0]) if x[0] > 0 else 0})
    with pytest.raises(ValueError, match="must return 1 numbers"):
        safe([0.0, 0.0])


# -- a GP of the wrong input dimension -------------------------------------------------------------
def test_a_gp_fitted_on_the_wrong_inputs_is_refused_at_construction():
    cart = _cart()
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (15, 4))
    gp = GaussianProcess(optimize=False).fit(X, X[:, 0])
    with pytest.raises(ValueError, match=r"fitted on 4 inputs.*n = 2"):
        safety_filter(cart, 5.0 - cart.x[0], method="gp-hocbf", gp=gp, psi=2.0)
    ok = GaussianProcess(optimize=False).fit(X[:, :2], X[:, 0])  # the state's dimension: fine
    safety_filter(cart, 5.0 - cart.x[0], method="gp-hocbf", gp=ok, psi=2.0)([0.0, 0.0], [1.0])


# -- a pinned input ---------------------------------------------------------------------------------
def test_a_pinned_input_is_eliminated_like_an_absent_one():
    """Two actuators on the cart's acceleration, the second dead (box (0, 0)): the filter is the
    one-input cart's, with the second input 0."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    two = ControlAffineSystem(
        x,
        u,
        f=ca.vertcat(x[1], 0),
        g=ca.horzcat(ca.vertcat(0, 1), ca.vertcat(0, 1)),
        u_bounds=([-2, 0], [2, 0]),
    )
    one = _cart()
    safe2 = safety_filter(two, 5.0 - x[0])
    safe1 = safety_filter(one, 5.0 - one.x[0])
    for state, ref in (([0.0, 0.0], 1.5), ([3.0, 1.0], 2.0), ([4.5, 0.8], -0.5), ([4.0, 0.5], 2.0)):
        u2 = safe2(state, u_ref=[ref, 1.0])
        assert safe2.info()["status"] == "optimal"
        assert u2[1] == 0.0
        np.testing.assert_allclose(u2[0], safe1(state, u_ref=[ref])[0], rtol=0, atol=1e-6)


def test_every_input_pinned_is_refused():
    with pytest.raises(ValueError, match="u_bounds: every interval has zero width"):
        _cart(bounds=(1.0, 1.0))


# -- messages ----------------------------------------------------------------------------------------
def test_an_input_in_f_is_named_once():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 2)
    with pytest.raises(ValueError, match=r"^f depends on the input u_1; it must not$"):
        ControlAffineSystem(x, u, f=ca.vertcat(x[1], u[1]), g=ca.SX.eye(2))


def test_a_string_fault_time_names_the_argument():
    cart = _cart()
    with pytest.raises(ValueError, match=r"fault_time must be a number .* got 'now'"):
        safety_filter(cart, 5.0 - cart.x[0], "ft-hocbf", du_max=0.5, fault_time="now")
