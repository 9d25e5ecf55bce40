"""Residual measurements (4.9)/(6.11): they measure the true residual, and the bookkeeping is right."""

from __future__ import annotations

import numpy as np
import pytest

from gpsafe.barriers import CLF, HOCBF, compile_true_terms, linear
from gpsafe.learning.datasets import (
    ResidualDataset,
    ResidualTarget,
    measure_residuals,
    residuals_from_trajectory,
)
from gpsafe.sim import ControlOutput, simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants


def _robot():
    pm = plants.robot_ch6()
    barrier = HOCBF(
        pm.nominal, pm.safety["obstacle"], [linear(1.0), linear(1.0)], params=pm.objective_params, name="obs"
    )
    return pm, barrier


def _sampled(pm, dt: float, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    plant = NativePlant(pm.true)
    plant.reset(pm.x0)
    xs, us = [plant.x.copy()], []
    for _ in range(steps):
        u = rng.uniform(-2, 2, size=pm.true.m)
        xs.append(plant.advance(u, dt).copy())
        us.append(u)
    return np.array(xs), np.array(us)


def test_measurements_equal_true_residual_as_dt_shrinks():
    pm, barrier = _robot()
    truth = compile_true_terms(pm.true, [barrier])
    target = ResidualTarget(barrier)
    errors = []
    for dt in (1e-2, 1e-3):
        xs, us = _sampled(pm, dt, 30)
        data = measure_residuals(xs, us, dt, target)
        exact = np.array(
            [
                truth.evaluate(x)["obs.delta_f"] + truth.evaluate(x)["obs.delta_g"] @ u
                for x, u in zip(data.X, data.U, strict=True)
            ]
        ).ravel()
        errors.append(np.max(np.abs(data.y - exact)))
        assert np.max(np.abs(exact)) > 0.1  # the residual is not trivially zero
    # the midpoint rule is exact for this plant's quadratic level up to integration error; a
    # measurement that also subtracted alpha_r(beta_{r-1}) would be off by O(1)
    assert max(errors) < 1e-6


def test_clf_target_and_noise_statistics():
    pm = plants.acc_ch6()
    clf = CLF(pm.nominal, pm.clf["speed"], 1.0, params=pm.objective_params)
    target = ResidualTarget(clf)
    xs, us = _sampled(pm, 0.01, 400)
    clean = measure_residuals(xs, us * 1000, 0.01, target)
    noisy = measure_residuals(xs, us * 1000, 0.01, target, noise_std=0.5, seed=1)
    again = measure_residuals(xs, us * 1000, 0.01, target, noise_std=0.5, seed=1)
    np.testing.assert_array_equal(noisy.y, again.y)
    assert np.std(noisy.y - clean.y) == pytest.approx(0.5, rel=0.1)
    assert noisy.meta["noise_std"] == 0.5 and noisy.meta["target"] == "V"


class _Push:
    """Drive the robot straight at the obstacle so the barrier goes negative."""

    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.array([1.5, -1.5]), {})


def test_collection_stops_at_first_violation_and_round_trips(tmp_path):
    pm, barrier = _robot()
    traj = simulate(NativePlant(pm.true), _Push(), 6.0, 0.05, x0=pm.x0, progress=False)
    target = ResidualTarget(barrier)
    data = residuals_from_trajectory(traj, target)
    levels = target.levels(traj.x)
    first_bad = np.flatnonzero(np.any(levels < 0, axis=1))[0]
    assert len(data) == first_bad
    assert data.meta["stopped_at_violation"]
    full = residuals_from_trajectory(traj, target, stop_at_violation=False)
    assert len(full) == len(traj.x) - 1
    back = ResidualDataset.load(data.save(tmp_path / "d"))
    np.testing.assert_array_equal(back.X, data.X)
    np.testing.assert_array_equal(back.y, data.y)
    assert back.meta == data.meta


def test_bad_input():
    _, barrier = _robot()
    target = ResidualTarget(barrier)
    with pytest.raises(ValueError, match="two sampled"):
        measure_residuals(np.zeros((1, 4)), np.zeros((0, 2)), 0.1, target)
    with pytest.raises(ValueError, match="intervals"):
        measure_residuals(np.zeros((3, 4)), np.zeros((2, 2)), 0.0, target)
    with pytest.raises(ValueError, match="NaN"):
        ResidualDataset(np.full((2, 4), np.nan), np.zeros((2, 2)), np.zeros(2))
