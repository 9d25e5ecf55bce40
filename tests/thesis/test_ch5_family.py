"""The Chapter 5 family: a campaign row is the chapter pipeline's run for the same seed (C++ episode
vs the Python loop, same data and GP), bad options are refused, and ``--seeds`` runs on the engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpsafe.campaign import pipeline
from gpsafe.campaign.spec import Campaign
from gpsafe.sim.native import NativePlant
from gpsafe.thesis.ch5 import family as fam
from gpsafe.thesis.ch5 import runs as ch5
from gpsafe.thesis.report import RunConfig

METHODS = ["cbf", "robust-gp-cbf", "haft-gp-cbf", "laft-gp-cbf-mu"]
T_FINAL = 10.0


def _rows(campaign):
    return [r for g in campaign.groups() for r in pipeline.run_group(g)]


@pytest.mark.parametrize(("seed", "jitter"), [(0, 0.0), (2, 1.0)])
def test_rows_are_the_chapter_pipelines_numbers(tmp_path, seed, jitter):
    """Seed 0 without jitter is the chapter's main run; seed 2 with jitter its seed-study run."""
    opts = {"t_final": T_FINAL, "seed_jitter": jitter}
    rows = _rows(Campaign("t", ["ch5-acc-push"], METHODS, seeds=[seed], options=opts))
    assert all(r["error"] is None for r in rows)
    config = RunConfig(tmp_path, plant="native", progress=False)
    setup = ch5._with_methods(ch5.acc_setup(drift="push"), METHODS)
    setup.t_final = T_FINAL
    x0, onset, data_seed = ch5.seed_variation(setup, seed, jitter, ch5.settings(config).dt)
    assert (data_seed == seed) and ((onset == setup.fault_onset) == (jitter == 0.0))
    run, ds = ch5._pipeline(
        setup, ch5.settings(config), config, NativePlant(setup.models.true), data_seed, x0, onset, None, "5.2"
    )
    for r in rows:
        assert r["n_train"] == len(ds) and r["fault_onset"] == pytest.approx(onset)
        np.testing.assert_allclose(r["x0"], x0)
        want = run.metrics[r["method"]]
        assert set(want) <= set(r["metrics"])
        for k, v in want.items():
            got = r["metrics"][k]
            assert (math.isnan(v) and math.isnan(got)) or got == pytest.approx(v, rel=1e-7, abs=1e-9), (
                r["method"],
                k,
            )
        assert r["violation"] == (want["min_h_true"] < 0)
    # the methods differ (the comparison is not empty): CBF violates, HAFT does not
    by = {r["method"]: r for r in rows}
    assert by["cbf"]["violation"] and not by["haft-gp-cbf"]["violation"]


def test_options_change_the_fault_and_the_detection():
    """The fault size scales Θ's loss; the detection delay moves the estimator's start."""
    base = {k: o.default for k, o in fam.OPTIONS.items()}
    s = fam.make_setup("robot", {**base, "fault_loss_scale": 1.5, "detection_delay": 0.5, "eta_scale": 2.0})
    np.testing.assert_allclose(s.setup.theta, [1 - 1.5 * 0.3, 1 - 1.5 * 0.4])
    assert s.setup.eta == 20.0 and s.setup.detection_time == pytest.approx(2.5)
    assert fam.detection_time(s.setup, "haft-gp-hocbf", 2.0) == pytest.approx(2.5)
    assert fam.detection_time(s.setup, "robust-gp-hocbf", 2.0) is None  # its rows from the start
    d0 = fam.make_setup("acc-push", {**base, "drift_scale": 0.0}).setup
    assert all(v == 0 for k, v in d0.models.true.params.as_dict().items() if k.startswith("df"))


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"fault_loss_scale": 3.0}, "fault_loss_scale"),
        ({"drift_scale": -1}, "drift_scale"),
        ({"alpha_gains": [1.0, -1.0]}, "alpha_gains"),
        ({"detection_delay": "soon"}, "detection_delay"),
        ({"u_ref_clip": True}, "unknown option 'u_ref_clip'"),
    ],
)
def test_bad_options_are_refused(options, match):
    with pytest.raises(ValueError, match=match):
        Campaign("t", ["ch5-robot"], ["hocbf"], seeds=1, options=options)


def test_unknown_scenario_and_method_are_refused():
    with pytest.raises(ValueError, match="unknown scenario"):
        Campaign("t", ["ch5-truck"], ["hocbf"], seeds=1)
    with pytest.raises(ValueError, match="unknown method"):
        Campaign("t", ["ch5-robot"], ["egpbarrier"], seeds=1)
    # a Chapter 5 method of the other plant (relative degree 2 on the r = 1 ACC): refused up front
    with pytest.raises(ValueError, match="method 'hocbf' does not run on ch5-acc"):
        Campaign("t", ["ch5-acc"], ["hocbf"], seeds=1)


def test_seed_study_on_the_engine(tmp_path):
    pytest.importorskip("dask.distributed")
    config = RunConfig(tmp_path, quick=True, plant="native", seeds=2, progress=False)
    methods = {"ch5-acc-push": ["cbf", "haft-gp-cbf"]}
    from gpsafe.thesis.choices import local_client

    with local_client() as client:  # in-process: the policies compiled above are reused
        stats = fam.seed_stats(config, {"t_final": T_FINAL}, ["ch5-acc-push"], methods, client)
    by = {s.method: s for s in stats}
    assert set(by) == {"CBF", "HAFT-GP-CBF"} and all(s.runs == 2 and s.scenario == "acc-push" for s in stats)
    assert by["CBF"].violations == 2 and by["HAFT-GP-CBF"].violations == 0
    out = tmp_path / "ch5" / "campaign"
    assert (out / "report.md").exists() and list((out / "rows").glob("part-*.parquet"))
    # resumable: the same call runs nothing new and gives the same counts
    with local_client() as client:
        again = fam.seed_stats(config, {"t_final": T_FINAL}, ["ch5-acc-push"], methods, client)
    assert [(s.method, s.runs, s.violations) for s in again] == [
        (s.method, s.runs, s.violations) for s in stats
    ]
