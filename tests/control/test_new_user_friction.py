"""The new user's friction list of issue 27 §4: each item as a user meets it, with its fix.

References are independent of the code under test: a plain-Python reference against the same law
written in CasADi arithmetic, a filter with a pinned input against the filter of the model without
that input, closed forms of the cart's barrier."""

from __future__ import annotations

import warnings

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


# -- warnings: an unsafe start, a singular step -----------------------------------------------------
def test_an_unsafe_start_warns_once_per_episode():
    cart = _cart()
    safe = safety_filter(cart, {"wall": 5.0 - cart.x[0]}, reference=lambda t, x: [2.0])
    with pytest.warns(
        RuntimeWarning, match=r"barrier 'wall'.*already unsafe at the first step \(h = -1 < 0\)"
    ):
        simulate(NativePlant(cart), safe, 0.5, 0.05, x0=[6.0, 0.0], progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a safe start: no warning
        simulate(NativePlant(cart), safe, 0.5, 0.05, x0=[0.0, 0.0], progress=False)


def _singular_wall(scale: float = 1.0):
    """g = [0, x0 - 1]: at x0 = 1 the input has no effect on the wall's constraint
    ``a + b u ≥ 0``, where ``a = 4 − 2 x1`` (linear class-K, gain 1; times ``scale``)."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    sys_ = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, x[0] - 1), u_bounds=(-2, 2))
    return safety_filter(sys_, {"wall": scale * (5.0 - x[0])})


def test_a_singular_step_warns_where_the_filter_cannot_act():
    """At x = [1, 2.5] the cart heads for the wall too fast (a = −1: the constraint needs a
    braking input) and no input changes the constraint: u_ref comes back, intervened: False."""
    ctrl = _singular_wall().controller
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl.step(0.0, [0.0, 2.5], u_ref=[2.0])  # b = -(x0 - 1) = 1: regular
    with pytest.warns(
        RuntimeWarning,
        match=r"barrier 'wall' is singular at x = \[1.0, 2.5\] where its constraint needs the input"
        r".*b = L_g L_f\^1 h.*a = -1: the constraint is violated",
    ):
        out = ctrl.step(0.1, [1.0, 2.5], u_ref=[2.0])
    assert out.u == pytest.approx([2.0], abs=1e-6)  # what the warning is about
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per episode
        ctrl.step(0.2, [1.0, 2.5], u_ref=[2.0])
    ctrl.reset()
    with pytest.warns(RuntimeWarning, match="singular"):
        ctrl.step(0.0, [1.0 + 1e-15, 2.5], u_ref=[2.0])  # rounding-level b is singular too
    ctrl.reset()
    with pytest.warns(RuntimeWarning, match=r"a = 0: the constraint is violated or active"):
        ctrl.step(0.0, [1.0, 2.0], u_ref=[2.0])  # active: a = 4 - 2*2 = 0


@pytest.mark.parametrize("scale", [1.0, 1e-6, 1e6])
def test_a_singular_step_where_the_constraint_holds_does_not_warn(scale):
    """Singular but not needed: at x = [1, 0.5] a = 3 > 0 holds for every input, so returning u_ref
    is the right answer (at any scale of h: the test is relative to the row's own terms)."""
    ctrl = _singular_wall(scale).controller
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = ctrl.step(0.0, [1.0, 0.5], u_ref=[2.0])
        assert ctrl.last.status == "optimal" and out.u == pytest.approx([2.0], abs=1e-6)
    ctrl.reset()
    with pytest.warns(RuntimeWarning, match="singular"):  # the same scale where it is needed
        ctrl.step(0.0, [1.0, 2.5], u_ref=[2.0])


@pytest.mark.parametrize("v_max", [1.5, 1e-3, 1e3])
def test_a_speed_limit_at_rest_does_not_warn(v_max):
    """``h = v_max² − v²`` at ``v = 0``: ``b = −2v = 0`` while ``h`` is at its maximum, far from
    active (the noise every run of a campaign started at rest used to print)."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    sys_ = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))
    safe = safety_filter(sys_, {"speed": v_max**2 - x[1] ** 2}, reference=lambda t, x: [0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        safe([0.0, 0.0], u_ref=[1.0])
        simulate(NativePlant(sys_), safe, 0.5, 0.05, x0=[0.0, 0.0], progress=False)
    assert safe.controller._pre_check_out[2] == 0.0  # singular, but not flagged (the check in the pre call)


def test_the_certify_example_runs_without_a_warning():
    """A campaign-like run of examples/certify_my_filter.py's scenario (runs from rest: the speed
    limit is singular at every start), both filters, in the Python loop: no warning at all."""
    import importlib.util
    from pathlib import Path

    from gpsafe.sim import run_scenario

    path = Path(__file__).resolve().parents[2] / "examples" / "certify_my_filter.py"
    spec = importlib.util.spec_from_file_location("certify_my_filter_h1", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    sc = ex.scenario()
    for factory in (ex.nominal, ex.fault_tolerant):
        ctrl = factory(sc)
        for seed in range(3):
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                tr = run_scenario(sc, ctrl, seed)[0]
            assert np.all(tr.x[0, 2:] == 0.0)  # from rest: b = -2v of the speed limit is 0 at the start
            assert ctrl.controller._pre_check_out[0] > 0.0  # and the check ran (min h, in the pre call)


# -- statuses by name in trajectories ---------------------------------------------------------------
def test_trajectory_statuses_are_status_names():
    from gpsafe.status import Status

    cart = _cart()
    safe = safety_filter(cart, 5.0 - cart.x[0], reference=lambda t, x: [2.0])
    with pytest.warns(RuntimeWarning, match="already unsafe"):
        tr = simulate(NativePlant(cart), safe, 1.0, 0.05, x0=[7.0, 3.0], progress=False)
    codes = tr.diag("status")
    names = tr.statuses()
    assert len(names) == len(codes) and names[-1] is None and np.isnan(codes[-1])  # no step at the end
    expected = {0.0: "optimal", 1.0: "relaxed"}  # the logged codes, by hand
    assert [None if n is None else n.value for n in names][:-1] == [expected[c] for c in codes[:-1]]
    assert names[0] == Status.RELAXED and names[0] == "relaxed"
    counts = tr.status_counts()
    assert sum(counts.values()) == len(codes) - 1 and counts["relaxed"] >= 1


# -- a state given as a mapping; PlantEnv.from_system's options --------------------------------------
def test_a_state_given_as_a_mapping_says_how_to_give_it():
    cart = _cart()
    safe = safety_filter(cart, 5.0 - cart.x[0])
    with pytest.raises(
        ValueError, match=r"state must be 2 real numbers, got a mapping .*in the model's order"
    ):
        safe({"x1": 0.0, "x2": 0.0}, u_ref=[1.0])
    with pytest.raises(ValueError, match=r"state must be 2 real numbers, got a mapping"):
        safe.h({"x1": 0.0, "x2": 0.0})  # was float()'s bare TypeError
    assert safe.h([1.0, 0.0]) == {"h": 4.0} and safe.h(np.array([1.0, 0.0])) == {"h": 4.0}
    pytest.importorskip("gymnasium")
    from gpsafe.envs import PlantEnv

    with pytest.raises(ValueError, match=r"x0 must be 2 real numbers, got a mapping"):
        PlantEnv.from_system(cart, {"x1": 0.0, "x2": 0.0}, 0.1)


def test_plant_env_from_system_names_its_options():
    import inspect

    pytest.importorskip("gymnasium")
    from gpsafe.envs import PlantEnv

    sig = inspect.signature(PlantEnv.from_system)
    assert not any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
    own = [n for n, p in inspect.signature(PlantEnv).parameters.items() if p.kind is p.KEYWORD_ONLY]
    assert [n for n, p in sig.parameters.items() if p.kind is p.KEYWORD_ONLY] == own
    env = PlantEnv.from_system(_cart(), [0.0, 0.0], 0.1, max_steps=3, reward=lambda x, u, xn: -abs(xn[0]))
    env.reset(seed=0)
    results = [env.step([1.0]) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]  # truncated after max_steps
    assert results[0][1] == pytest.approx(-0.5 * 0.1**2)  # x = a t^2 / 2 at t = dt, a = 1
    with pytest.raises(TypeError, match="max_step"):
        PlantEnv.from_system(_cart(), [0.0, 0.0], 0.1, max_step=3)


# -- a GP hyperparameter fitted onto its bound ------------------------------------------------------
def _bound_data():
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (20, 1))
    return X, 0.5 * X[:, 0] + 0.01 * rng.standard_normal(20)  # smooth: wants a long length scale


def _sklearn_warnings(X, y, ls_bounds):
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    kernel = ConstantKernel(1.0, (1e-6, 1e6)) * RBF(1.0, ls_bounds) + WhiteKernel(1e-2, (1e-12, 1e2))
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        GaussianProcessRegressor(kernel).fit(X, y)
    return [str(w.message) for w in rec if issubclass(w.category, ConvergenceWarning)]


def test_a_length_scale_on_its_bound_warns_as_scikit_learn_does():
    from sklearn.exceptions import ConvergenceWarning

    X, y = _bound_data()
    assert any(
        "length_scale is close to the specified upper bound 0.5" in m
        for m in _sklearn_warnings(X, y, (1e-2, 0.5))
    )
    with pytest.warns(
        ConvergenceWarning,
        match=r"GaussianProcess: the fitted length_scale = 0.5 is at its upper bound 0.5.*length_scale_bounds",
    ):
        gp = GaussianProcess(optimize=True, length_scale_bounds=(1e-2, 0.5)).fit(X, y)
    assert gp.length_scale_[0] == pytest.approx(0.5)
    assert not _sklearn_warnings(X, y, (1e-2, 10.0))  # an interior optimum: neither warns
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        GaussianProcess(optimize=True, length_scale_bounds=(1e-2, 10.0)).fit(X, y)


def test_a_compound_gp_names_the_parameter_on_its_bound():
    from sklearn.exceptions import ConvergenceWarning

    from gpsafe.learning import CompoundGP

    rng = np.random.default_rng(1)
    X, U = rng.uniform(-1, 1, (30, 1)), rng.uniform(-1, 1, (30, 1))
    y = 0.3 * X[:, 0] + (1.0 + 0.2 * X[:, 0]) * U[:, 0] + 0.01 * rng.standard_normal(30)
    with pytest.warns(
        ConvergenceWarning, match=r"CompoundGP: the fitted f_length_scale = 0.3 is at its upper bound 0.3"
    ):
        CompoundGP(n_inputs=1, length_scale_bounds=(1e-2, 0.3)).fit(X, U, y, optimize=True)


def test_the_front_door_warns_too():
    """``safe(x, u_ref)`` (the lean call of a user's own loop) warns as ``step`` does."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    sys_ = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, x[0] - 1), u_bounds=(-2, 2))
    safe = safety_filter(sys_, {"wall": 5.0 - x[0]})
    with pytest.warns(RuntimeWarning, match="already unsafe"):
        safe([6.0, 0.0], u_ref=[0.0])
    safe.reset()
    with pytest.warns(RuntimeWarning, match="singular") as rec:
        u_out = safe([1.0, 2.5], u_ref=[2.0])
    assert rec[0].filename == __file__  # points at the user's line
    assert safe.info()["intervened"] is False and u_out == pytest.approx([2.0], abs=1e-6)
