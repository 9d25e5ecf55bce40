"""Chapter 3: the online methods' data buffer saturation is reported (issue 29).

The reference is a second run with a larger buffer: both runs are identical until the small
buffer fills, so the small run's first refused firing must fall on the step at which the large
run decides its (capacity + 1)-th point, and its fill time on the step its capacity-th point is
added. C++ episodes on the native plant (compiled laws cached on disk)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("dask")

from gpsafe.thesis.ch3 import family as F
from gpsafe.thesis.ch3 import runs as ch3


def _run(method: str, capacity: int):
    opts = {k: o.default for k, o in F.OPTIONS.items()} | {"capacity": capacity}
    setup = F.make_setup("pendulum-a0.01-d2", opts)
    traj, _ = F.FAMILY.episode(setup, method, True, F.FAMILY.collect(setup, opts, 0), opts)
    return traj, ch3._metrics(traj, setup.s)


def test_et_ddc_buffer_saturation_is_reported_and_matches_a_larger_buffer():
    _, ms = _run("et-ddc", 48)
    large, ml = _run("et-ddc", 400)
    assert ms["events"] == 48 and ms["dropped"] > 0
    fired = np.flatnonzero(large["diag.aftc.fired"][:-1] > 0.5)  # steps at which a point is added
    assert ml["events"] > 48 + 1 and ml["events"] < 400
    t = large.t[:-1]
    assert ms["buffer_full_t"] == pytest.approx(t[fired[47]], abs=1e-9)
    assert ms["first_dropped_t"] == pytest.approx(t[fired[48] - 1], abs=1e-9)  # decided one step before
    assert math.isnan(ml["buffer_full_t"]) and ml["dropped"] == 0
    # a full buffer cut the learning off: the late error is the capacity's, not the method's
    assert ms["e_mean_late"] > 1.5 * ml["e_mean_late"]


def test_chosen_capacity_does_not_bind_and_the_claims_say_so():
    """The chapter's capacity leaves both online methods' buffers unfilled at the smallest delay;
    R3.3's measured numbers and comment report it (and a filled buffer when it is one)."""
    s = ch3.Settings(dt=0.01)
    assert s.capacity == F.OPTIONS["capacity"].default
    for m in ("et-ddc", "et-ddaftc"):
        _, met = _run(m, s.capacity)
        assert math.isnan(met["buffer_full_t"]) and met["dropped"] == 0 and met["events"] < s.capacity
    fake = {"e_mean_late": 0.1, "e_max": 1.0}
    sm = {
        "gp_aftc_a0.01": fake,
        "nn_ftaftc": fake | {"e_mean_late": 0.5},
        "et_ddaftc_a0.01": fake | {"buffer_full_t": math.nan, "dropped": 0},
        "et_ddc": fake | {"e_mean_late": 0.7, "buffer_full_t": 2.01, "dropped": 1045},
    }
    claim = ch3._claim_r33(sm, s)
    assert claim.measured[f"ET-DDC [29]: data buffer ({s.capacity} points) full at [s]"] == 2.01
    assert claim.measured["ET-DDC [29]: trigger firings refused by the full buffer"] == 1045
    assert claim.measured[f"ET-DDAFTC: data buffer ({s.capacity} points) full at [s]"] == "never"
    assert "ET-DDC [29] filled" in claim.comment


@pytest.mark.parametrize("measurement", ["commanded", "applied"])
def test_online_points_with_the_commanded_or_the_applied_input(tmp_path, measurement):
    """Against the true drift f(z) = −(g/l) sin z1 − b/(m l²) z2 of the pendulum (3.30): with the
    applied input an online point is f at its midpoint up to the finite-difference error; with the
    commanded one it also carries the fault g·Δh(t) (the bias 0.5 cos t on [1, 7.5) s, g = 10)."""
    from pathlib import Path

    from gpsafe.sim.native import NativePlant
    from gpsafe.systems.plants import pendulum
    from gpsafe.thesis.report import RunConfig

    s = ch3.Settings(dt=0.01, measurement=measurement)
    models = pendulum()
    runner = ch3._Runner(
        models, NativePlant(models.true), s, RunConfig(tmp_path, plant="native"), Path(tmp_path)
    )
    kw = ch3._online_kw(s, 0.01)
    runner.run("et-ddc", "x", False, **kw)
    gp = kw["gp"]
    X, y = np.asarray(gp.X_train_).reshape(-1, 2), np.asarray(gp.y_train_).ravel()
    assert len(y) > 10
    resid = y - (-9.8 * np.sin(X[:, 0]) - 1.0 * X[:, 1])
    scale = np.abs(y).max()
    if measurement == "applied":
        assert np.abs(resid).max() < 1e-3 * scale  # finite-difference error only
    else:
        # the fault is in the data: g·Δh with g = 1/(m l²) = 10 and |Δh| ≤ 0.5, so up to 5
        assert 0.8 * 5.0 < np.abs(resid).max() < 5.0 * (1 + 1e-3)
