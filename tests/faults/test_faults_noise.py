"""Measurement noise: seeded and reproducible, on the measurement only, with the stated statistics."""

import casadi as ca
import numpy as np
import pytest

from gpsafe.faults import MeasurementNoise
from gpsafe.sim import ControlOutput, ScipyPlant, simulate
from gpsafe.systems import ControlAffineSystem


def _plant():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ScipyPlant(
        ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(0, 1), name="double_integrator")
    )


class PD:
    def reset(self):
        self.seen = []

    def step(self, t, x):
        self.seen.append(x.copy())
        return ControlOutput(np.array([-2.0 * x[0] - 3.0 * x[1]]), {})


class OpenLoop:
    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.array([np.sin(t)]), {"seen": x})


def _run(noise, seed, ctrl=None, t_final=1.0):
    return simulate(_plant(), ctrl or PD(), t_final, 0.01, x0=[1.0, 0.0], noise=noise, seed=seed)


def test_same_seed_same_run_other_seed_other_run():
    a = _run(MeasurementNoise(0.1), seed=7)
    b = _run(MeasurementNoise(0.1), seed=7)
    c = _run(MeasurementNoise(0.1), seed=8)
    np.testing.assert_array_equal(a["y.x1"], b["y.x1"])
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.abs(a["y.x1"] - c["y.x1"]).max() > 0.01
    assert a.meta["config"]["seed"] == 7


def test_unseeded_run_records_its_entropy_and_can_be_repeated():
    a = _run(MeasurementNoise(0.1), seed=None)
    seed = a.meta["config"]["seed"]
    assert isinstance(seed, int)
    b = _run(MeasurementNoise(0.1), seed=seed)
    np.testing.assert_array_equal(a["y.x2"], b["y.x2"])


def test_noise_touches_the_measurement_not_the_plant():
    clean = _run(None, seed=1, ctrl=OpenLoop())
    noisy = _run(MeasurementNoise([0.2, 0.0]), seed=1, ctrl=OpenLoop())
    np.testing.assert_allclose(noisy.x, clean.x, atol=1e-14)  # open loop: the true path is unchanged
    np.testing.assert_array_equal(noisy["y.x2"], noisy["x.x2"])  # std 0 leaves x2 exact
    assert np.abs(noisy["y.x1"] - noisy["x.x1"]).max() > 0.1
    # the controller saw exactly the logged measurement
    np.testing.assert_array_equal(noisy.diag("seen")[:-1], noisy.matrix("y")[:-1])


def test_statistics_of_the_noise():
    traj = _run(MeasurementNoise([0.1, 0.3], mean=[0.05, 0.0]), seed=3, ctrl=OpenLoop(), t_final=30.0)
    err = traj.matrix("y") - traj.x
    assert err.mean(axis=0) == pytest.approx([0.05, 0.0], abs=0.015)
    assert err.std(axis=0) == pytest.approx([0.1, 0.3], rel=0.05)


def test_covariance_gives_correlated_noise():
    cov = np.array([[0.04, 0.03], [0.03, 0.09]])
    traj = _run(MeasurementNoise(covariance=cov), seed=5, ctrl=OpenLoop(), t_final=30.0)
    err = traj.matrix("y") - traj.x
    np.testing.assert_allclose(np.cov(err.T), cov, atol=0.006)


def test_own_seed_overrides_the_run_seed():
    a = _run(MeasurementNoise(0.1, seed=11), seed=1)
    b = _run(MeasurementNoise(0.1, seed=11), seed=2)
    np.testing.assert_array_equal(a["y.x1"], b["y.x1"])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"std": -1.0}, ">= 0"),
        ({"std": 0.1, "covariance": np.eye(2)}, "exactly one"),
        ({}, "exactly one"),
        ({"covariance": [[1.0, 2.0], [0.0, 1.0]]}, "symmetric"),
        ({"covariance": [[1.0, 2.0], [2.0, 1.0]]}, "positive semidefinite"),
    ],
)
def test_bad_noise_definitions(kwargs, message):
    with pytest.raises(ValueError, match=message):
        MeasurementNoise(**kwargs)


def test_noise_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="3 state"):
        _run(MeasurementNoise([0.1, 0.1, 0.1]), seed=0)


def test_noise_stream_is_the_documented_one():
    """Row k's noise is the k-th draw of n standard normals from default_rng(seed), times std — the
    contract the native episode (which draws its noise in Python) relies on to match this loop."""
    traj = _run(MeasurementNoise([0.1, 0.2]), seed=5, ctrl=OpenLoop(), t_final=0.5)
    expected = np.random.default_rng(5).normal(size=(len(traj), 2)) * [0.1, 0.2]
    np.testing.assert_allclose(traj.matrix("y") - traj.x, expected, rtol=0, atol=1e-15)
