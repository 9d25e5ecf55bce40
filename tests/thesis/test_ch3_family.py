"""The Chapter 3 family: campaign rows are the chapter's runs for the same seed (C++ episodes, the
online learners included, vs the Python loop), a failure is a failure to track, bad options are
refused, and ``--seeds`` runs on the engine."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from gpsafe.campaign import pipeline
from gpsafe.campaign.spec import Campaign
from gpsafe.sim.native import NativePlant
from gpsafe.thesis.ch3 import family as fam
from gpsafe.thesis.ch3 import runs as ch3
from gpsafe.thesis.report import RunConfig

OPTS = {"t_final": 12.0, "settle": 8.0}
#: tracking numbers agree to this relative tolerance: the compiled and the interpreted adaptive law
#: differ in floating-point order (1e-12 at first), which the adaptive gains amplify over 12 s
RTOL = 5e-3


def test_rows_are_the_chapter_runs(tmp_path):
    scen = ["ch3-a0.1", "ch3-offline-d3"]
    rows = [
        r
        for g in Campaign("t", scen, None, seeds=[0, 2], options=OPTS).groups()
        for r in pipeline.run_group(g)
    ]
    assert all(r["error"] is None for r in rows) and len(rows) == 2 * 3
    s = ch3.Settings(dt=0.01, **OPTS)
    pm = ch3.pendulum()
    runner = ch3._Runner(
        pm, NativePlant(pm.true), s, RunConfig(tmp_path, plant="native"), pathlib.Path(tmp_path)
    )
    for seed in (0, 2):
        gps = {}
        for k in (2, 3):  # the chapter's datasets of this seed (_experiment's seeds)
            X, y, _ = ch3.collect_data(pm, runner.plant, s, *ch3.DATASETS[k - 1], seed=1000 * seed + k)
            gps[k] = ch3.fit_gp(X, y, s)
        want = {
            ("ch3-a0.1", "gp-aftc"): runner.run("gp-aftc", "a", False, gp=gps[2], alpha=0.1),
            ("ch3-offline-d3", "gp-aftc"): runner.run("gp-aftc", "d", False, gp=gps[3], alpha=0.01),
            ("ch3-a0.1", "et-ddaftc"): runner.run(
                "et-ddaftc",
                "e",
                False,
                L_f=ch3.lipschitz_pendulum(),
                Z_tilde=5.0,
                Zd_tilde=1.0,
                **ch3._online_kw(s, 0.1),
            ),
        }
        for r in (r for r in rows if r["seed"] == seed):
            m = ch3._metrics(want[(r["scenario"], r["method"])], s)
            assert r["n_train"] == 120
            for k in ("e_ult", "e_mean_late", "e_mean", "e_max", "zdot_sup"):
                assert r["metrics"][k] == pytest.approx(m[k], rel=RTOL), (seed, r["scenario"], r["method"], k)
            if "events" in m:  # the online learner added the same points
                assert r["metrics"]["events"] == m["events"] > 5
            assert r["violation"] == (m["e_ult"] > s.tolerance) and np.isnan(r["min_h_true"])
    # the seed changes the offline data (GP-AFTC), not the online method (empty GP, printed z0)
    by = {(r["seed"], r["scenario"], r["method"]): r["metrics"]["e_ult"] for r in rows}
    assert by[(0, "ch3-a0.1", "gp-aftc")] != by[(2, "ch3-a0.1", "gp-aftc")]
    assert by[(0, "ch3-a0.1", "et-ddaftc")] == by[(2, "ch3-a0.1", "et-ddaftc")]


def test_a_failure_is_a_failure_to_track():
    """ET-DDC (no fault compensation) does not track within 0.2; at a tolerance of 2 it does."""
    rows = {}
    for tol in (0.2, 2.0):
        c = Campaign("t", ["ch3-a0.01"], ["et-ddc"], seeds=[0], options={**OPTS, "tolerance": tol})
        (rows[tol],) = pipeline.run_group(c.groups()[0])
    assert rows[0.2]["violation"] and not rows[2.0]["violation"]
    assert rows[0.2]["metrics"]["e_ult"] == rows[2.0]["metrics"]["e_ult"] > 0.2


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"max_points": 1}, "max_points"),
        ({"initial_gains": [1.0, 0.0]}, "initial_gains"),
        ({"Z_tilde": -5}, "Z_tilde"),
        ({"tolerance": "tight"}, "tolerance"),
        ({"alpha_gains": [1, 1]}, "unknown option 'alpha_gains'"),
    ],
)
def test_bad_options_are_refused(options, match):
    with pytest.raises(ValueError, match=match):
        Campaign("t", ["ch3-a0.1"], ["gp-aftc"], seeds=1, options=options)


def test_a_settle_time_beyond_the_horizon_is_refused():
    with pytest.raises(ValueError, match="settle"):
        fam.make_setup("pendulum-a0.1-d2", {**{k: o.default for k, o in fam.OPTIONS.items()}, "t_final": 5.0})


def test_seed_study_on_the_engine(tmp_path):
    pytest.importorskip("dask.distributed")
    from gpsafe.thesis.choices import local_client

    config = RunConfig(tmp_path, quick=True, plant="native", seeds=2, progress=False)  # policies above reused
    methods = {"ch3-a0.1": ["gp-aftc", "et-ddaftc"]}
    with local_client() as client:
        stats = fam.seed_stats(config, OPTS, ["ch3-a0.1"], methods, client)
    assert {s.method for s in stats} == {"GP-AFTC", "ET-DDAFTC"}
    assert all(s.runs == 2 and s.scenario.startswith("ᾱ = 0.1 s (failure") for s in stats)
    from gpsafe.campaign.report import campaign_table
    from gpsafe.campaign.spec import Campaign as C

    c = C("reproduce-ch3", ["ch3-a0.1"], methods, seeds=[1, 2], options=OPTS)
    df = campaign_table(tmp_path / "ch3" / "campaign", c)
    for s in stats:  # the failures are the rows' tracking failures
        cell = df[df["label"] == s.method]
        assert s.violations == int(
            (cell["metrics"].map(lambda m: (json.loads(m) if isinstance(m, str) else m)["e_ult"]) > 0.2).sum()
        )
