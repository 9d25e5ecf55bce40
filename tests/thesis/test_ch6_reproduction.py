"""Quick-mode Chapter 6 reproduction: the claims come from the runs just made; proposed methods stay safe."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpsafe.learning.datasets import ResidualDataset
from gpsafe.sim import Trajectory, simulate
from gpsafe.sim.native import NativePlant
from gpsafe.thesis import RunConfig, write_report
from gpsafe.thesis.ch6 import runs as ch6

PROPOSED = {
    "acc": ["egpbarrier", "egpbarrier-joint"],
    "robot": ["egpbarrier", "egpbarrier-joint"],
    "acc-fault": ["ft-egpbarrier", "ft-egpbarrier-joint"],
    "robot-fault": ["ft-egpbarrier", "ft-egpbarrier-joint"],
}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    config = RunConfig(
        outdir=tmp_path_factory.mktemp("ch6"), quick=True, plant="native", progress=False, sweeps=False
    )  # the open-choice sweeps: test_ch6_open_choices.py
    return config, ch6.run(config)


def test_report_numbers_come_from_the_saved_runs(quick_run):
    config, res = quick_run
    assert res.chapter == "ch6" and len(res.trajectories) == 2 * 7 + 2 * 4
    metrics = {}
    for key, path in res.trajectories.items():
        traj = Trajectory.load(path)
        user = traj.meta["config"]["user"]
        assert user["run_id"] == config.run_id, key
        scenario, method = key.split("/")
        assert (user["scenario"], user["method"]) == (scenario, method)
        metrics.setdefault(scenario, {})[method] = ch6.run_metrics(traj, scenario.split("-")[0])
    claims = {c.id: c for c in res.claims}
    assert set(claims) == {"R6.1", "R6.1j", "R6.2", "R6.2j", "R6.3", "R6.3j", "R6.4", "R6.4j"}
    label_to_method = {v: k for k, v in ch6.LABELS.items()}
    scen = {"6.2": "acc", "6.3": "acc-fault", "6.4": "robot", "6.5": "robot-fault"}
    checked = 0
    for c in claims.values():
        for key, value in c.measured.items():
            if ": " not in key:
                continue
            label, metric = key.split(": ")
            recomputed = metrics[scen[c.figure]][label_to_method[label]][metric]
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(recomputed), (c.id, key)
            else:
                assert recomputed == pytest.approx(value, rel=1e-12, abs=1e-12), (c.id, key)
            checked += 1
    assert checked > 100
    # the verdicts follow from the recomputed numbers (same claim functions, reloaded data)
    runs = {
        s: ch6.ScenarioRun(s, fig, ch6.acc_setup() if s.startswith("acc") else ch6.robot_setup(), {}, {}, m)
        for fig, s in scen.items()
        for m in [metrics[s]]
    }
    again = [
        ch6.claim_r61(runs["acc"]),
        ch6.claim_r61(runs["acc"], "egpbarrier-joint", "R6.1j"),
        ch6.claim_r62(runs["acc-fault"]),
        ch6.claim_r62(runs["acc-fault"], "ft-egpbarrier-joint", "R6.2j"),
        ch6.claim_r63(runs["robot"]),
        ch6.claim_r63(runs["robot"], "egpbarrier-joint", "R6.3j"),
        ch6.claim_r64(runs["robot-fault"]),
        ch6.claim_r64(runs["robot-fault"], "ft-egpbarrier-joint", "R6.4j"),
    ]
    for c in again:
        assert c.holds == claims[c.id].holds, c.id
        assert isinstance(c.holds, bool)


def test_every_proposed_method_keeps_every_level_nonnegative(quick_run):
    _, res = quick_run
    for scenario, methods in PROPOSED.items():
        for method in methods:
            traj = Trajectory.load(res.trajectories[f"{scenario}/{method}"])
            for col in ("diag.beta_0", "diag.beta_1"):
                assert np.nanmin(traj[col]) >= 0.0, (scenario, method, col)
            assert np.min(traj[traj.group("true")[0]]) >= 0.0, (scenario, method)


def test_datasets_figures_and_report(quick_run):
    config, res = quick_run
    for key in ("acc", "robot"):
        ds = ResidualDataset.load(config.outdir / "ch6" / "data" / f"{key}.npz")
        assert ds.meta["run_id"] == config.run_id and ds.meta["noise_variance"] == pytest.approx(0.25)
        assert 10 <= len(ds) <= 300
    # the GP-CLF reference learned ΔV from the same samples as the ACC barrier data
    acc = ResidualDataset.load(config.outdir / "ch6" / "data" / "acc.npz")
    acc_clf = ResidualDataset.load(config.outdir / "ch6" / "data" / "acc_clf.npz")
    assert acc_clf.meta["run_id"] == config.run_id and acc_clf.meta["target"] == "clf"
    np.testing.assert_array_equal(acc_clf.X, acc.X)
    np.testing.assert_array_equal(acc_clf.U, acc.U)
    assert any(c.startswith("ACC reference: the thesis's GP-CLF") for c in res.choices)
    names = {p.name for p in res.figures}
    assert names == {"fig6_2_acc.png", "fig6_3_acc_fault.png", "fig6_4_robot.png", "fig6_5_robot_fault.png"}
    assert all(p.stat().st_size > 10_000 for p in res.figures)
    assert any("α1(s)" in c for c in res.choices)
    text = write_report([res], config, {"gpsafe": "test"}).read_text()
    assert config.run_id in text and "| [R6.3](#r63) | 6.4 |" in text and "### R6.3" in text


def test_fmu_smoke_matches_native(tmp_path):
    """The default FMU plant runs the Chapter 6 nominal filter like the native plant."""
    from gpsafe.thesis.common import true_plant

    setup = ch6.acc_setup()
    st = ch6.settings(RunConfig(outdir=tmp_path, quick=True))
    trajs = []
    for plant in (true_plant(setup.models.true, RunConfig(outdir=tmp_path)), NativePlant(setup.models.true)):
        ctrl = ch6.build("ch6-nominal", setup, {}, None)
        trajs.append(simulate(plant, ctrl, 2.0, st.dt, x0=setup.models.x0))
    np.testing.assert_allclose(trajs[0].x, trajs[1].x, rtol=1e-5, atol=1e-6)


def test_seed_study_counts_violations_per_method(tmp_path):
    """--seeds N: each method's runs and true-h violations per scenario, with Clopper–Pearson bounds."""
    config = RunConfig(outdir=tmp_path, quick=True, plant="native", seeds=1, progress=False)
    stats = ch6.seed_study(config, ch6.settings(config), [ch6.robot_setup()])
    by_key = {(s.scenario, s.method): s for s in stats}
    assert {sc for sc, _ in by_key} == {"robot", "robot-fault"}
    assert all(s.runs == 1 and s.violations in (0, 1) for s in stats)
    assert by_key[("robot", "Nominal")].violations == 1  # the nominal filter hits the obstacle
    assert by_key[("robot", "EGPBarrier")].violations == 0
    lo, hi = by_key[("robot", "Nominal")].interval
    assert 0 < lo < 1 and hi == 1.0
