"""Non-finite or absurd fault, delay and noise parameters are refused when built (issue 11)."""

import math

import numpy as np
import pytest

from gpsafe.faults import ActuatorFault, ComputationDelay, FaultModel, MeasurementNoise
from gpsafe.faults.noise import MAX_NOISE_STD


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, np.float32("nan"), "1.0", None, True])
def test_fault_onset_must_be_finite(bad):
    with pytest.raises(ValueError, match="fault onset must be a finite number"):
        ActuatorFault(bad, bias=0.5)


@pytest.mark.parametrize("bad", [math.nan, math.inf, "2", True])
def test_fault_end_must_be_finite(bad):
    with pytest.raises(ValueError, match="fault end must be"):
        ActuatorFault(1.0, bias=0.5, end=bad)


def test_numpy_fault_times_are_accepted_and_stored_as_float():
    f = ActuatorFault(np.int64(2), bias=0.5, end=np.float32(3.5))
    assert type(f.onset) is float and type(f.end) is float
    fm = FaultModel(f, 1)
    assert (
        fm.apply(1.9, [1.0])[0] == 1.0 and fm.apply(2.0, [1.0])[0] == 1.5 and fm.apply(3.5, [1.0])[0] == 1.0
    )


@pytest.mark.parametrize("bad", [math.nan, math.inf, [0.1, math.nan], lambda t: math.nan])
def test_fault_gain_and_bias_must_be_finite(bad):
    with pytest.raises(ValueError, match="finite"):
        FaultModel(ActuatorFault(1.0, gain=bad), 2)
    with pytest.raises(ValueError, match="finite"):
        FaultModel(ActuatorFault(1.0, bias=bad), 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -0.1, True, "x"])
def test_delay_alpha_must_be_finite_nonnegative(bad):
    with pytest.raises(ValueError, match="delay alpha"):
        ComputationDelay(bad)


@pytest.mark.parametrize("std", [1e300, [0.1, 1e200], math.inf, math.nan])
def test_absurd_or_nonfinite_noise_std(std):
    with pytest.raises(ValueError, match="noise std"):
        MeasurementNoise(std)


def test_absurd_noise_covariance_mean_and_seed():
    with pytest.raises(ValueError, match="covariance"):
        MeasurementNoise(covariance=np.diag([1.0, 1e250]))
    with pytest.raises(ValueError, match="mean"):
        MeasurementNoise(0.1, mean=1e300)
    for seed in (-1, 1.5, "7", True):
        with pytest.raises(ValueError, match="seed"):
            MeasurementNoise(0.1, seed=seed)
    # the largest accepted noise is still finite through squares (what barriers and kernels compute)
    n = MeasurementNoise(MAX_NOISE_STD, seed=np.int64(3))
    n.start(2, np.random.default_rng(0))
    y = n.measure(np.zeros(2))
    assert np.isfinite(y).all() and np.isfinite(y**2).all()


def test_fault_model_input_count():
    assert FaultModel(ActuatorFault(0.0, bias=1.0), np.int64(2)).n_inputs == 2
    for bad in (0, True, 2.0):
        with pytest.raises(ValueError, match="n_inputs must be a positive integer"):
            FaultModel(ActuatorFault(0.0, bias=1.0), bad)
