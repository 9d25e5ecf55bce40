"""Hand-derived barrier formulas: ACC h = d - 10 (r = 2), robot obstacle (r = 2), Ch. 5 ACC (r = 1)."""

import numpy as np
import pytest

from gpsafe.barriers import CLF, HOCBF, compile_terms, linear, quadratic
from gpsafe.systems import acc_ch4, acc_ch5, robot_ch5

RNG = np.random.default_rng(42)


def test_acc_ch4_distance_r2_linear():
    pm = acc_ch4()
    k1, k2 = 0.7, 1.3
    bar = HOCBF(
        pm.nominal, pm.safety["distance"], [linear(k1), linear(k2)], params=pm.objective_params, name="d"
    )
    assert bar.r == 2
    clf = CLF(pm.nominal, pm.clf["speed"], 2.0, params=pm.objective_params)
    ct = compile_terms(pm.nominal, [bar], clf)
    m, f0, f1, f2, v0, D, vd = 1650, 2, 5, 3, 13.89, 10, 18
    for _ in range(20):
        v, d = RNG.uniform(0, 40), RNG.uniform(0, 100)
        out = ct.evaluate([v, d])
        fr = f0 + f1 * v + f2 * v**2
        h = d - D
        b1 = (v0 - v) + k1 * h
        np.testing.assert_allclose(out["d.beta"], [h, b1], rtol=1e-13)
        np.testing.assert_allclose(out["d.Lfr_h"], fr / m, rtol=1e-13)
        np.testing.assert_allclose(out["d.S"], k1 * (v0 - v), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(out["d.a"], fr / m + k1 * (v0 - v) + k2 * b1, rtol=1e-12)
        np.testing.assert_allclose(out["d.b"], -1 / m, rtol=1e-14)
        np.testing.assert_allclose(out["V.V"], (v - vd) ** 2, rtol=1e-14)
        np.testing.assert_allclose(out["V.LfV"], -2 * (v - vd) * fr / m, rtol=1e-13)
        np.testing.assert_allclose(out["V.LgV"], 2 * (v - vd) / m, rtol=1e-13)
        np.testing.assert_allclose(out["V.xi"], 2 * (v - vd) ** 2, rtol=1e-14)


def test_acc_ch4_distance_r2_quadratic_sign_preserving():
    pm = acc_ch4()
    k1, k2 = 0.5, 0.8
    bar = HOCBF(pm.nominal, pm.safety["distance"], quadratic(k1), params=pm.objective_params)
    bar2 = HOCBF(
        pm.nominal, pm.safety["distance"], [quadratic(k1), quadratic(k2)], params=pm.objective_params
    )
    ct = compile_terms(pm.nominal, [bar], params=None)
    ct2 = compile_terms(pm.nominal, [bar2])
    m, v0 = 1650, 13.89
    for d in (3.0, 25.0):  # h < 0 and h > 0
        v = 20.0
        fr = 2 + 5 * v + 3 * v**2
        h = d - 10
        out = ct.evaluate([v, d])
        b1 = (v0 - v) + (k1 * h) * abs(k1 * h)
        np.testing.assert_allclose(out["h.beta"], [h, b1], rtol=1e-13)
        np.testing.assert_allclose(out["h.S"], 2 * k1**2 * abs(h) * (v0 - v), rtol=1e-13)
        np.testing.assert_allclose(
            out["h.a"], fr / m + 2 * k1**2 * abs(h) * (v0 - v) + (k1 * b1) * abs(k1 * b1), rtol=1e-12
        )
        out2 = ct2.evaluate([v, d])
        np.testing.assert_allclose(
            out2["h.a"], fr / m + 2 * k1**2 * abs(h) * (v0 - v) + (k2 * b1) * abs(k2 * b1), rtol=1e-12
        )


def test_robot_obstacle_r2():
    pm = robot_ch5(m=1.7)
    k1, k2 = 1.5, 0.6
    bar = HOCBF(pm.nominal, pm.safety["obstacle"], [k1, k2], params=pm.objective_params, name="obs")
    assert bar.r == 2
    ct = compile_terms(pm.nominal, [bar])
    m = 1.7
    for _ in range(20):
        x1, x2, x3, x4 = RNG.uniform(-4, 4, 4)
        out = ct.evaluate([x1, x2, x3, x4])
        h = (x1 + 1) ** 2 + (x2 - 1) ** 2 - 1
        lfh = 2 * (x1 + 1) * x3 + 2 * (x2 - 1) * x4
        lf2h = 2 * x3**2 + 2 * x4**2
        b1 = lfh + k1 * h
        np.testing.assert_allclose(out["obs.beta"], [h, b1], rtol=1e-12)
        np.testing.assert_allclose(out["obs.Lfr_h"], lf2h, rtol=1e-12)
        np.testing.assert_allclose(out["obs.a"], lf2h + k1 * lfh + k2 * b1, rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(out["obs.b"], [2 * (x1 + 1) / m, 2 * (x2 - 1) / m], rtol=1e-13)
    # the obstacle centre and radius are parameters of the packed input
    ct.set_params(cx=0.0, cy=0.0, R=2.0)
    out = ct(np.array([1.0, 1.0, 0.0, 0.0]))
    assert out[ct.layout["obs.beta"]][0] == pytest.approx(1 + 1 - 4)


def test_acc_ch5_headway_r1():
    pm = acc_ch5()
    k = 2.5
    bar = HOCBF(pm.nominal, pm.safety["headway"], linear(k), params=pm.objective_params, name="cbf")
    assert bar.r == 1
    ct = compile_terms(pm.nominal, [bar])
    m, v0, g = 1650, 14, 9.81
    for _ in range(20):
        p, v, z = RNG.uniform(0, 100), RNG.uniform(0, 35), RNG.uniform(0, 150)
        out = ct.evaluate([p, v, z])
        fr = 0.1 + 5 * v + 0.25 * v**2
        h = z - 1.8 * v - 5 * (v - v0) ** 2 / (3 * g)
        dh_dv = -1.8 - 10 * (v - v0) / (3 * g)
        lfh = (v0 - v) + dh_dv * (-fr / m)
        np.testing.assert_allclose(out["cbf.beta"], [h], rtol=1e-13)
        np.testing.assert_allclose(out["cbf.a"], lfh + k * h, rtol=1e-12)
        np.testing.assert_allclose(out["cbf.b"], dh_dv / m, rtol=1e-13)
        np.testing.assert_allclose(out["cbf.S"], 0.0)
