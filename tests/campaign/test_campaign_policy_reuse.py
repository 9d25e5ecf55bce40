"""One compiled policy per (plant, method) serves every seed: the seed's GPs and fault time are
run-time inputs. Checked against a controller built from scratch on that seed's GPs."""

from __future__ import annotations

import numpy as np
import pytest

from gpsafe.campaign import pipeline
from gpsafe.sim.episode import run_native_episode
from gpsafe.thesis.ch6 import family as chapter6
from gpsafe.thesis.ch6.family import DEFAULT_OPTIONS

OPTS = {**DEFAULT_OPTIONS, "t_final": 8.0, "dt": 0.05, "max_points": 120}


@pytest.fixture(scope="module")
def acc():
    setup = chapter6.setup_for("acc", OPTS)
    seeds = {s: chapter6.collect(setup, OPTS, s) for s in (0, 1)}
    return setup, seeds


@pytest.mark.parametrize("method", ["egpbarrier", "ft-egpbarrier", "gp-adp-l"])
def test_policy_built_on_seed0_gps_equals_a_fresh_build_on_seed1(acc, method):
    setup, seeds = acc
    gps0, _, _, onset0 = seeds[0]
    gps1, n1, x0, onset1 = seeds[1]
    assert n1 > 10 and onset0 != onset1
    # the seeds' data really differ (else the check would be empty)
    assert not np.allclose(
        gps0["compound"].native.parts_posterior(x0)[0], gps1["compound"].native.parts_posterior(x0)[0]
    )
    ft = method.startswith("ft-")
    fault = chapter6.fault_function(setup, onset1, OPTS["dt"]) if ft else None
    reused = pipeline.compile_policy(
        chapter6.build_controller(method, setup, gps0, onset0 if ft else None), gps0
    )
    fresh = chapter6.build_controller(method, setup, gps1, onset1 if ft else None)
    want = run_native_episode(
        chapter6.native_plant(setup),
        t_final=8.0,
        dt=OPTS["dt"],
        x0=x0,
        fault=fault,
        **fresh.native_episode_args(),
    )
    compiled_fault = chapter6.compiled_fault(setup, onset1, OPTS["dt"], 1.0) if ft else None
    got = chapter6.run_episode(
        setup, reused, gps1, x0, 8.0, OPTS["dt"], onset1 if ft else None, compiled_fault
    )
    np.testing.assert_array_equal(got.x, want.x)
    np.testing.assert_array_equal(got.u_command, want.u_command)
    for k in want.diagnostics:
        np.testing.assert_array_equal(got.diagnostics[k], want.diagnostics[k])
    if ft:  # the FT terms switched on at the seed's onset, not at seed 0's
        active = got.diagnostics["fault_active"]
        t = got.t[:-1]
        assert np.all(active[t >= onset1 + 1e-9] == 1) and np.all(active[t < onset1 - 1e-9] == 0)
        applied = got.u_applied[:, 0] - got.u_command[:, 0]
        on = t >= onset1 - 1e-9
        np.testing.assert_allclose(applied[on], 800 * np.cos(t[on]), rtol=1e-12)
        assert np.all(applied[~on] == 0)


def test_the_reused_policy_matches_ch6_build(acc):
    """The campaign's controller table is ch6.build's (default gains): same program, same run."""
    from gpsafe.thesis.ch6 import runs as ch6

    setup, seeds = acc
    gps, _, x0, _ = seeds[1]
    for method in ("ch6-nominal", "gp-sk"):
        a = chapter6.build_controller(method, setup, gps, None)
        b = ch6.build(method, setup, gps, None)
        assert a.filter.name == b.filter.name
        ra = run_native_episode(
            chapter6.native_plant(setup), t_final=2.0, dt=0.05, x0=x0, **a.native_episode_args()
        )
        rb = run_native_episode(
            chapter6.native_plant(setup), t_final=2.0, dt=0.05, x0=x0, **b.native_episode_args()
        )
        np.testing.assert_array_equal(ra.x, rb.x)
