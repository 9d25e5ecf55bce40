"""run_native_episode's arguments (issue 24): a horizon or period that cannot be counted in steps,
a string or complex where seconds or a state are meant — ValueErrors naming the argument."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants


@pytest.fixture(scope="module")
def setup():
    pm = plants.acc_ch6()
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
    policy = ca.Function("lin", [x, t, g], [-300.0 * (x[0] - 24.0), t])
    return NativePlant(pm.true), policy, pm.x0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(t_final=1e300, dt=1e-300), r"t_final / dt = 1e\+300 / 1e-300 = inf steps; at most 2147483646"),
        (dict(t_final=1e12, dt=1e-3), r"= 1e\+15 steps; at most"),
        (dict(t_final="0"), r"t_final must be a real number of seconds, got '0'"),
        (dict(dt="0.1"), r"dt must be a real number of seconds, got '0.1'"),
        (dict(dt=1j), r"dt must be a real number of seconds"),
        (dict(dt=[0.1, 0.2]), r"dt must be a real number of seconds"),
        (dict(dt=float("nan")), r"need dt > 0 and t_final >= 0, both finite, got dt=nan"),
        (dict(t_final=-1.0), r"need dt > 0 and t_final >= 0"),
        (dict(x0="ab"), r"x0 must be 2 real numbers, got the string 'ab'"),
        (dict(x0=[1 + 1j, 2.0]), r"x0 must be real, got complex values"),
        (dict(x0=[1.0, 2.0, 3.0]), r"x0 must have 2 entries, got 3"),
        (dict(x0=[np.inf, 2.0]), r"x0 must be finite"),
    ],
)
def test_bad_arguments_are_value_errors_naming_them(setup, kw, match):
    plant, policy, x0 = setup
    args = {"t_final": 1.0, "dt": 0.1, "x0": x0, **kw}
    with pytest.raises(ValueError, match=match):
        run_native_episode(plant, policy, args["t_final"], args["dt"], args["x0"])


def test_numpy_scalars_and_integers_are_seconds(setup):
    plant, policy, x0 = setup
    a = run_native_episode(plant, policy, np.float32(1.0), np.float64(0.1), x0)
    b = run_native_episode(plant, policy, 1, 0.1, np.asarray(x0, dtype=np.float32).astype(float))
    assert a.t.size == b.t.size == 11
    np.testing.assert_array_equal(a.x, b.x)


def test_noise_std_of_the_wrong_size_names_it(setup):
    plant, policy, x0 = setup
    with pytest.raises(ValueError, match=r"noise_std must be one number or 2 numbers \(per state\), got 3"):
        run_native_episode(plant, policy, 1.0, 0.1, x0, noise_std=[0.1, 0.2, 0.3], seed=0)
    with pytest.raises(ValueError, match=r"noise_std must be one number or 2 numbers .*got the string"):
        run_native_episode(plant, policy, 1.0, 0.1, x0, noise_std="0.1", seed=0)
    a = run_native_episode(plant, policy, 1.0, 0.1, x0, noise_std=0.1, seed=0)
    b = run_native_episode(plant, policy, 1.0, 0.1, x0, noise_std=[0.1, 0.1], seed=0)
    np.testing.assert_array_equal(a.x_measured, b.x_measured)  # a scalar is every state's std


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda p: p.reset([1j, 2.0]), r"x0 must be real, got complex values"),
        (lambda p: p.reset("ab"), r"x0 must be real numbers, got the string 'ab'"),
        (lambda p: p.reset([20.0, 30.0], t0="0"), r"t0 must be a real number of seconds, got '0'"),
        (lambda p: (p.reset([20.0, 30.0]), p.advance([1j], 0.1)), r"u must be real, got complex values"),
        (lambda p: (p.reset([20.0, 30.0]), p.advance([0.0], "0.1")), r"dt must be a real number of seconds"),
        (lambda p: p.reset([1.0, 2.0, 3.0]), r"reset: x0 has 3 entries, expected 2"),
    ],
)
def test_native_plant_arguments_name_themselves(setup, call, match):
    plant, _, _ = setup
    with pytest.raises(ValueError, match=match):
        call(plant)


def test_t0_and_noise_samples_continue_an_episode(setup):
    """An episode cut in two (the second from the first's end, at ``t0``, with the rows of one noise
    draw) is the whole episode; wrong noise samples are refused naming them."""
    plant, policy, x0 = setup
    noise = np.random.default_rng(4).normal(size=(10, 2)) * [0.01, 0.1]
    whole = run_native_episode(plant, policy, 1.0, 0.1, x0, noise_samples=noise)
    a = run_native_episode(plant, policy, 0.4, 0.1, x0, noise_samples=noise[:4])
    b = run_native_episode(plant, policy, 0.6, 0.1, a.x[-1], t0=0.4, noise_samples=noise[4:])
    np.testing.assert_allclose(np.vstack([a.x, b.x[1:]]), whole.x, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(b.t, 0.4 + 0.1 * np.arange(7), rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.diagnostics["d0"], b.t[:-1], rtol=0, atol=1e-15)  # the policy saw t0 + k dt
    np.testing.assert_allclose(whole.x_measured, whole.x[:-1] + noise, rtol=0, atol=1e-12)
    assert "y.x1" not in run_native_episode(plant, policy, 1.0, 0.1, x0).to_trajectory().columns
    assert "y.v" in whole.to_trajectory().columns
    for bad, match in [
        (noise[:9], r"noise_samples must be 10 x 2 finite numbers \(steps x states\), got shape \(9, 2\)"),
        (noise.T, r"got shape \(2, 10\)"),
        (np.where(noise > 0, np.nan, noise), r"noise_samples must be 10 x 2 finite"),
        ("0.1", r"noise_samples must be"),
    ]:
        with pytest.raises(ValueError, match=match):
            run_native_episode(plant, policy, 1.0, 0.1, x0, noise_samples=bad)
    with pytest.raises(ValueError, match="noise_std or noise_samples, not both"):
        run_native_episode(plant, policy, 1.0, 0.1, x0, noise_samples=noise, noise_std=0.1)
    with pytest.raises(ValueError, match="t0 must be"):
        run_native_episode(plant, policy, 1.0, 0.1, x0, t0=float("inf"))
