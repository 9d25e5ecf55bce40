"""Compiled terms: one Function, one packed input; identities; ground truth on the true model."""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpsafe.barriers import (
    CLF,
    HOCBF,
    compile_terms,
    compile_true_terms,
    lie_derivative,
    linear,
    quadratic,
    sqrt,
)
from gpsafe.systems import ControlAffineSystem, acc_ch4, acc_ch6, robot_ch6


def _robot_setup():
    pm = robot_ch6()
    x = pm.nominal.x
    obs = HOCBF(
        pm.nominal,
        pm.safety["obstacle"],
        [linear(1.0), quadratic(2.0)],
        params=pm.objective_params,
        name="obs",
    )
    spd = HOCBF(pm.nominal, 4.0 - x[2] ** 2 - x[3] ** 2, sqrt(3.0), name="speed")
    V = CLF(pm.nominal, x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2 + x[0] * x[2] + x[1] * x[3], 0.5)
    return pm, obs, spd, V


def test_single_function_single_input_matches_individual_expressions():
    pm, obs, spd, V = _robot_setup()
    ct = compile_terms(pm.nominal, [obs, spd], V)
    assert ct.function.n_in() == 1 and ct.packed.n_in() == 1 and ct.packed.n_out() == 1
    assert ct.param_names == ("m", "cx", "cy", "R")
    rng = np.random.default_rng(0)
    direct = ca.Function(
        "d",
        [pm.nominal.x, ca.vertcat(pm.nominal.p, pm.objective_params.symbols)],
        [obs.a, obs.b, spd.a, V.LgV],
    )
    for _ in range(10):
        xs = rng.uniform(-3, 3, 4)
        out = ct(xs)
        ref = [np.asarray(v).ravel() for v in direct(xs, ct.z[4:])]
        np.testing.assert_allclose(out[ct.layout["obs.a"]], ref[0], rtol=1e-14)
        np.testing.assert_allclose(ct["obs.b"], ref[1], rtol=1e-14)
        np.testing.assert_allclose(ct["speed.a"], ref[2], rtol=1e-14)
        np.testing.assert_allclose(ct["V.LgV"], ref[3], rtol=1e-14)
        ev = ct.evaluate(xs)
        for k, s in ct.layout.items():
            np.testing.assert_allclose(ev[k].ravel(), out[s])
    assert ct.view("obs.beta").shape == (2,) and ct.view("obs.a").shape == ()
    # h may also be given as a callable of the state
    spd2 = HOCBF(pm.nominal, lambda x: 4.0 - x[2] ** 2 - x[3] ** 2, sqrt(3.0), name="speed")
    ct2 = compile_terms(pm.nominal, [spd2])
    np.testing.assert_allclose(ct2(xs)[ct2.layout["speed.a"]], ct["speed.a"], rtol=1e-14)


def test_fast_path_reuses_buffers_and_follows_params():
    pm, obs, _spd, V = _robot_setup()
    ct = compile_terms(pm.nominal, [obs], V)
    out1 = ct(np.array([0.0, 0.0, 0.0, 0.0]))
    view = ct["obs.beta"]
    first = view.copy()
    out2 = ct(np.array([2.0, 0.0, 0.0, 0.0]))
    assert out1 is out2  # the same buffer, overwritten
    assert not np.allclose(first, view)  # the view is live
    np.testing.assert_allclose(view[0], 9 + 1 - 1)
    ct.set_params(R=2.0)
    ct(np.array([2.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(view[0], 9 + 1 - 4)
    np.testing.assert_allclose(ct.evaluate([2.0, 0, 0, 0], {"R": 3.0})["obs.beta"][0], 9 + 1 - 9)


@pytest.mark.parametrize(
    "r_alphas", [[linear(0.8)], [linear(1.0), quadratic(0.4)], [sqrt(2.0), linear(1.0), quadratic(1.0)]]
)
def test_S_identity_and_b_equals_Lg_beta(r_alphas):
    """L_f beta_{r-1} = L_f^r h + S(h) with S from its sum (4.6), and L_g beta_{r-1} = L_g L_f^{r-1} h."""
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    r = len(r_alphas)
    f = ca.vertcat(x[1], x[2], -x[0] - 0.3 * x[2] + ca.sin(x[1]))
    g = ca.vertcat(0, 0, 1 + x[0] ** 2)
    sysm = ControlAffineSystem(x, u, f, g)
    k = 3 - r  # h of x1 has r = 3, of x2 r = 2, of x3 r = 1
    h = 3.0 - x[k] ** 2 - 0.5 * x[k] + 0.1 * x[0] * x[k]
    bar = HOCBF(sysm, h, r_alphas)
    assert bar.r == r
    lg_beta = lie_derivative(bar.levels[-1], x, g)
    fn = ca.Function("t", [x], [bar.Lf_beta, bar.Lfr_h + bar.S, ca.densify(lg_beta), bar.b])
    rng = np.random.default_rng(1)
    for _ in range(10):
        xs = rng.uniform(0.05, 0.5, 3)  # keeps sqrt levels positive
        lfb, lfrs, lgb, b = (float(v) for v in fn(xs))
        np.testing.assert_allclose(lfb, lfrs, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lgb, b, rtol=1e-12, atol=1e-12)


def test_true_terms_acc_ch4_delta_hr():
    """Delta h^r of (4.6) = L_{Δf} L_f h for the matched ACC uncertainty."""
    pm = acc_ch4()
    bar = HOCBF(pm.nominal, pm.safety["distance"], [1.0, 2.0], params=pm.objective_params, name="d")
    V = CLF(pm.nominal, pm.clf["speed"], 1.0, params=pm.objective_params)
    tt = compile_true_terms(pm.true, [bar], V)
    assert tt.param_names == ("m", "f0", "f1", "f2", "v0", "D", "v_d", "v_shift")
    fr = lambda s: 2 + 5 * s + 3 * s**2  # noqa: E731
    for v in (0.0, 12.0, 25.0):
        out = tt.evaluate([v, 30.0])
        dfv = (fr(v) - fr(v - 2)) / 1650  # Δf in the v row
        np.testing.assert_allclose(out["d.delta_f"], -dfv, rtol=1e-12)  # L_Δf (v0 - v) = -Δf_v
        np.testing.assert_allclose(out["d.delta_g"], 0.0, atol=1e-18)
        np.testing.assert_allclose(out["V.delta_f"], 2 * (v - 18) * dfv, rtol=1e-12, atol=1e-15)


def test_true_terms_acc_ch6_delta_beta_g():
    pm = acc_ch6()
    bar = HOCBF(pm.nominal, pm.safety["distance"], [1.0, 1.0], params=pm.objective_params, name="d")
    tt = compile_true_terms(pm.true, [bar])
    out = tt.evaluate([20.0, 50.0])
    # b = L_g L_f h = -1/m, true: -1/(m + dm)  ->  Δβ_g = 1/1650 - 1/2200   (6.7)
    np.testing.assert_allclose(out["d.delta_g"], 1 / 1650 - 1 / 2200, rtol=1e-13)
    v = 20.0
    fr, dfr = 0.1 + 5 * v + 0.25 * v**2, 0.2 + 2.5 * v + 7 * v**2
    # β1 = v0 - v + (z - D); L_f β1 = Fr/m - (v0 - v); true: (Fr + ΔFr)/2200 - (v0 - v)   (6.6)
    np.testing.assert_allclose(out["d.delta_f"], (fr + dfr) / 2200 - fr / 1650, rtol=1e-12)


def test_true_residual_equals_derivative_along_true_trajectory():
    """y = d/dt beta_{r-1}(x(t)) on the true plant minus the nominal prediction = delta_f + delta_g u."""
    pm, obs, _spd, _V = _robot_setup()
    tt = compile_true_terms(pm.true, [obs])
    nom = compile_terms(pm.nominal, [obs])
    rhs = pm.true.function("rhs")
    pv = pm.true.param_defaults

    def u_of_t(t):
        return np.array([np.cos(t), 0.5 * np.sin(2 * t)])

    sol = solve_ivp(
        lambda t, x: np.asarray(rhs(x, u_of_t(t), pv)).ravel(),
        (0, 2),
        np.array([-3.5, 3.5, 0.4, -0.3]),
        rtol=1e-12,
        atol=1e-12,
        method="DOP853",
        dense_output=True,
    )
    dt = 1e-4
    for t in (0.3, 1.1, 1.7):
        b_m = nom.evaluate(sol.sol(t - dt))["obs.beta"][1]
        b_p = nom.evaluate(sol.sol(t + dt))["obs.beta"][1]
        xs = sol.sol(t)
        n_out = nom.evaluate(xs)
        t_out = tt.evaluate(xs)
        u = u_of_t(t)
        y = (b_p - b_m) / (2 * dt) - (n_out["obs.Lf_beta"] + n_out["obs.b"] @ u)
        np.testing.assert_allclose(y, t_out["obs.delta_f"] + t_out["obs.delta_g"] @ u, rtol=1e-6, atol=1e-6)
        assert abs(y) > 1e-2  # the uncertainty matters here
