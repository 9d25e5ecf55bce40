"""Thesis plants: numbers of the experiments (3.30), (4.22), (5.25), (5.26), (6.32), (6.34); nominal
vs true differ exactly by the stated uncertainty."""

import casadi as ca
import numpy as np
import pytest

from gpsafe.systems import acc_ch4, acc_ch5, acc_ch6, pendulum, robot_ch5, robot_ch6

G = 9.81


def _delta(pm, xs):
    df, dg, merged = pm.nominal.uncertainty(pm.true)
    fn = ca.Function("d", [pm.nominal.x, merged.symbols], [df, ca.densify(dg)])
    a, b = fn(xs, merged.defaults)
    return np.asarray(a).ravel(), np.asarray(b)


def _h(pm, key, xs):
    h = pm.safety[key]
    fn = ca.Function("h", [pm.nominal.x, pm.objective_params.symbols, pm.nominal.p], [h])
    return float(fn(xs, pm.objective_params.defaults, pm.nominal.param_defaults))


def test_pendulum_numbers_and_uncertainty():
    pm = pendulum()
    np.testing.assert_array_equal(pm.x0, [3, 2])
    assert pm.true.params.as_dict() == {"m": 0.1, "l": 1.0, "b": 0.1, "grav": 9.8}
    z = np.array([0.4, -1.1])
    df, dg = _delta(pm, z)
    np.testing.assert_allclose(df, [0, -9.8 * np.sin(0.4) - 0.1 / 0.1 * -1.1], rtol=1e-14)
    assert not dg.any()
    np.testing.assert_allclose(pm.nominal.g_value(z).ravel(), [0, 1 / 0.1])


def test_acc_ch4():
    pm = acc_ch4()
    p = pm.nominal.params.as_dict()
    assert (p["m"], p["f0"], p["f1"], p["f2"]) == (1650, 2, 5, 3)
    assert pm.objective_params.as_dict() == {"D": 10.0, "v_d": 18.0}
    np.testing.assert_array_equal(pm.x0, [0, 31.14])
    np.testing.assert_allclose(pm.nominal.u_bounds, [[-0.3 * 1650 * G, 0.3 * 1650 * G]])
    v = 17.0
    fr = lambda s: 2 + 5 * s + 3 * s**2  # noqa: E731
    df, dg = _delta(pm, [v, 40.0])
    np.testing.assert_allclose(df, [(fr(v) - fr(v - 2)) / 1650, 0], rtol=1e-13)
    assert not dg.any()
    assert _h(pm, "distance", pm.x0) == pytest.approx(21.14)
    # bounds follow an overridden mass
    np.testing.assert_allclose(acc_ch4(m=1000.0).nominal.u_bounds[0, 1], 0.3 * 1000 * G)


def test_acc_ch5():
    pm = acc_ch5()
    assert pm.true.params.as_dict() == {
        "m": 1650, "f0": 0.1, "f1": 5, "f2": 0.25, "v0": 14, "df0": 0.6, "df1": 3, "df2": 2,
    }  # fmt: skip
    np.testing.assert_array_equal(pm.x0, [0, 20, 100])
    np.testing.assert_allclose(pm.nominal.u_bounds, [[-0.3 * 1650 * G, 0.3 * 1650 * G]])
    df, dg = _delta(pm, [5.0, 22.0, 80.0])
    np.testing.assert_allclose(df, [0, -(0.6 + 3 * 22 + 2 * 22**2) / 1650, 0], rtol=1e-13)
    assert not dg.any()
    x0 = pm.x0
    assert _h(pm, "headway", x0) == pytest.approx(100 - 1.8 * 20 - 5 * 36 / (3 * G), rel=1e-14)


def test_acc_ch6_mass_uncertainty():
    pm = acc_ch6()
    pt = pm.true.params.as_dict()
    assert pt["m"] + pt["dm"] == 2200
    assert (pt["df0"], pt["df1"], pt["df2"], pt["v0"]) == (0.2, 2.5, 7, 16)
    np.testing.assert_allclose(pm.nominal.u_bounds, [[-0.4 * 1650 * G, 0.4 * 1650 * G]])
    assert pm.objective_params.as_dict() == {"D": 10.0, "v_d": 24.0}
    v = 21.0
    fr, dfr = 0.1 + 5 * v + 0.25 * v**2, 0.2 + 2.5 * v + 7 * v**2
    df, dg = _delta(pm, [v, 50.0])
    np.testing.assert_allclose(df, [fr / 1650 - (fr + dfr) / 2200, 0], rtol=1e-13)
    np.testing.assert_allclose(dg.ravel(), [1 / 2200 - 1 / 1650, 0], rtol=1e-13)
    np.testing.assert_array_equal(pm.x0, [20, 100])


@pytest.mark.parametrize(("factory", "umax"), [(robot_ch5, 2.5), (robot_ch6, 4.5)])
def test_robot_obstacle_typo_and_bounds(factory, umax):
    pm = factory()
    np.testing.assert_array_equal(pm.x0, [-3.5, 3.5, 0, 0])
    np.testing.assert_array_equal(pm.nominal.u_bounds, [[-umax, umax]] * 2)
    h0 = _h(pm, "obstacle", pm.x0)
    assert h0 == pytest.approx(11.5) and h0 > 0
    x1, x2 = pm.x0[:2]
    assert (x1 + 1) ** 2 - (x2 - 1) ** 2 - 1 < 0  # the printed (typo) form is negative at x0
    assert _h(pm, "obstacle", [-1.0, 1.0, 0, 0]) == pytest.approx(-1.0)  # centre inside
    assert _h(pm, "obstacle", [0.0, 1.0, 0, 0]) == pytest.approx(0.0, abs=1e-15)  # on the boundary


def test_robot_uncertainties():
    xs = np.array([0.3, -0.2, 1.0, -0.5])
    df5, dg5 = _delta(robot_ch5(), xs)
    np.testing.assert_allclose(df5, [0, 0, 0.1, 0.8])
    assert not dg5.any()
    df6, dg6 = _delta(robot_ch6(m=2.0), xs)
    np.testing.assert_allclose(df6, [0, 0, 0.1, 0.8])
    np.testing.assert_allclose(dg6, [[0, 0], [0, 0], [1.5, 0], [0, 1.3]], atol=1e-15)
    df5m, _ = _delta(robot_ch5(m=2.0), xs)
    np.testing.assert_allclose(df5m, [0, 0, 0.05, 0.4])


def test_overrides_are_checked():
    with pytest.raises(KeyError, match="unknown plant parameter"):
        acc_ch6(mass=3.0)
    with pytest.raises(ValueError, match="finite"):
        robot_ch5(dx3=float("nan"))


@pytest.mark.parametrize("factory", [pendulum, acc_ch4, acc_ch5, acc_ch6, robot_ch5, robot_ch6])
def test_true_params_extend_nominal_with_same_symbols(factory):
    pm = factory()
    n = len(pm.nominal.params)
    assert pm.true.params.names[:n] == pm.nominal.params.names
    for name in pm.nominal.params.names:
        assert ca.is_equal(pm.true.params[name], pm.nominal.params[name])
    assert ca.is_equal(pm.true.x, pm.nominal.x)
    assert np.isfinite(pm.true.xdot(pm.x0, np.zeros(pm.true.m))).all()
