"""The Chapter 5 robot and ACC as library Scenarios (issue 23): the chapter's main run (Figure 5.3's,
5.2's start, onset and gain fault; for the ACC the ``push`` drift, where the barrier acts; the
chapter's GPs and controllers) through ``run_scenario`` is the chapter's own run; a jittered
chapter seed (onset inside a control interval) runs alike in the Python loop and the C++ episode
with the gain estimator's state; the scenario's box is the chapter's seed variation."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from engines import same_run

from gpsafe.sim import run_scenario
from gpsafe.sim.native import NativePlant
from gpsafe.thesis.ch5 import runs
from gpsafe.thesis.ch5.scenario import acc_scenario, chapter_point, method, robot_scenario
from gpsafe.thesis.common import reached
from gpsafe.thesis.report import RunConfig

METHODS = ["gp-hocbf", "haft-gp-hocbf"]


def _chapter(setup, key, figure, methods, tmp):
    """The chapter's own main run of ``methods`` on the native plant (quick mode) and its GPs."""
    config = RunConfig(tmp, quick=True, plant="native", progress=False)
    st = runs.settings(config)
    x0, onset, seed = runs.seed_variation(setup, 0, 0.0)
    plant = NativePlant(setup.models.true)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ds, drift = runs.collect_data(setup, plant, st, seed, x0, config.run_id, None)
        gps = runs.fit_gps(setup, ds, drift)
        run = runs.run_scenario(
            key, figure, replace(setup, methods=methods), gps, plant, st, config, x0, onset, None
        )
    return st, gps, run


@pytest.fixture(scope="module")
def chapter(tmp_path_factory):
    """The robot's main run of two methods and its GPs."""
    return _chapter(runs.robot_setup(), "robot", "5.3", METHODS, tmp_path_factory.mktemp("ch5"))


def test_the_scenario_run_is_the_chapters_run(chapter):
    st, gps, run = chapter
    sc = robot_scenario(st.dt)
    d = sc.draw_at(chapter_point(0, 0.0))
    assert d.fault.onset == 2.0 and np.array_equal(d.x0, runs.robot_setup().models.x0)
    for m in METHODS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            traj, out = run_scenario(sc, method(m, sc, gps), 0, draw=d)
        ref = run.trajectories[m]
        scale = max(1.0, float(np.max(np.abs(ref.x))))
        np.testing.assert_allclose(traj.x, ref.x, rtol=0, atol=1e-12 * scale, err_msg=m)
        np.testing.assert_allclose(traj.u, ref.u, rtol=0, atol=1e-12 * 2.5, equal_nan=True, err_msg=m)
        np.testing.assert_allclose(traj["true.obstacle"], ref["true.obstacle"], rtol=1e-12, atol=1e-12)
        assert out.min_h["obstacle"] == pytest.approx(run.metrics[m]["min_h_true"], rel=1e-12, abs=1e-12)
        assert out.goal == reached(run.metrics[m])
        if m.startswith("haft"):  # the detection time the scenario told the controller: the onset
            assert traj["diag.aft.active"][0] == 0.0 and traj["diag.aft.active"][-2] == 1.0


def test_a_chapter_seed_runs_alike_in_both_engines(chapter):
    """Seed 3 with the sequential loop's jitter (onset off the grid): the estimator's state, the
    cone and the gain fault cut inside an interval, in both engines."""
    st, gps, _ = chapter
    sc = robot_scenario(st.dt)
    point = chapter_point(3)
    assert abs(point["onset"] / st.dt - round(point["onset"] / st.dt)) > 1e-3  # inside an interval
    _, tn = same_run(sc, method("haft-gp-hocbf", sc, gps), sc.draw_at(point, seed=3))
    assert tn.meta["episodes"] == 2 and np.ptp(tn["s.est.theta[0]"]) > 0.0


def test_the_box_is_the_chapters_seed_variation():
    sc = robot_scenario()
    setup = runs.robot_setup()
    for seed in (1, 2, 5):
        x0, onset, _ = runs.seed_variation(setup, seed, dt=sc.dt)
        d = sc.draw_at(chapter_point(seed, dt=sc.dt))
        np.testing.assert_allclose(d.x0, x0, rtol=0, atol=1e-15)
        assert d.fault.onset == pytest.approx(onset, abs=1e-12)
        assert np.array_equal(d.fault.gain, setup.theta)
    lo, hi = sc.bounds()
    np.testing.assert_allclose(hi, [0.1, 0.1, 2.2]) and np.testing.assert_allclose(lo, [-0.1, -0.1, 1.8])


# ------------------------------------------------------------------------------------ the ACC
ACC_METHODS = ["gp-cbf", "haft-gp-cbf"]


@pytest.fixture(scope="module")
def acc_chapter(tmp_path_factory):
    """The ACC's main run of two methods (the ``push`` drift, where the barrier acts) and its GPs."""
    setup = runs.acc_setup(drift="push")
    return _chapter(setup, "acc-push", "5.2", ACC_METHODS, tmp_path_factory.mktemp("ch5acc"))


def test_the_acc_scenario_run_is_the_chapters_run(acc_chapter):
    st, gps, run = acc_chapter
    sc = acc_scenario("push", st.dt)
    assert sc.name == "ch5-acc-push" and sc.goal is None
    d = sc.draw_at(chapter_point(0, 0.0, scenario=sc.name))
    assert d.fault.onset == 6.0 and np.array_equal(d.fault.gain, [0.7])
    assert np.array_equal(d.x0, runs.acc_setup().models.x0)
    for m in ACC_METHODS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            traj, out = run_scenario(sc, method(m, sc, gps), 0, draw=d)
        ref = run.trajectories[m]
        assert set(traj.columns) == set(ref.columns)
        scale = max(1.0, float(np.max(np.abs(ref.x))))
        np.testing.assert_allclose(traj.x, ref.x, rtol=0, atol=1e-12 * scale, err_msg=m)
        u_scale = max(1.0, float(np.nanmax(np.abs(ref.u))))
        np.testing.assert_allclose(traj.u, ref.u, rtol=0, atol=1e-12 * u_scale, equal_nan=True, err_msg=m)
        h_scale = max(1.0, float(np.nanmax(np.abs(ref["true.headway"]))))
        np.testing.assert_allclose(traj["true.headway"], ref["true.headway"], rtol=0, atol=1e-12 * h_scale)
        assert out.min_h["headway"] == pytest.approx(run.metrics[m]["min_h_true"], abs=1e-12 * h_scale)
        assert out.violated_by["headway"] == (run.metrics[m]["min_h_true"] < -1e-6 * h_scale)
    # the push drift: the GP-CBF without the estimator crosses the headway bound, HAFT does not
    assert run.metrics["gp-cbf"]["min_h_true"] < 0 < run.metrics["haft-gp-cbf"]["min_h_true"]


def test_an_acc_chapter_seed_runs_alike_in_both_engines(acc_chapter):
    """Seed 3 with the sequential loop's jitter (onset off the grid): the gain estimator's state
    and the gain fault cut inside an interval, in both engines."""
    st, gps, _ = acc_chapter
    sc = acc_scenario("push", st.dt)
    point = chapter_point(3, scenario=sc.name)
    assert abs(point["onset"] / st.dt - round(point["onset"] / st.dt)) > 1e-3  # inside an interval
    _, tn = same_run(sc, method("haft-gp-cbf", sc, gps), sc.draw_at(point, seed=3))
    assert tn.meta["episodes"] == 2 and np.ptp(tn["s.est.theta[0]"]) > 0.0
    assert tn["s.setting.fault_time"][0] == pytest.approx(point["onset"], abs=1e-12)  # told by the scenario


def test_the_acc_box_is_the_chapters_seed_variation():
    for drift in ("printed", "push"):
        sc = acc_scenario(drift)
        setup = runs.acc_setup(drift=drift)
        for seed in (1, 2, 5):
            x0, onset, _ = runs.seed_variation(setup, seed, dt=sc.dt)
            d = sc.draw_at(chapter_point(seed, dt=sc.dt, scenario=sc.name))
            np.testing.assert_allclose(d.x0, x0, rtol=0, atol=1e-15 * np.abs(x0).max())
            assert d.fault.onset == pytest.approx(onset, abs=1e-12)
            assert np.array_equal(d.fault.gain, setup.theta)
        lo, hi = sc.bounds()
        assert list(sc.space) == ["dv", "dz", "onset"]  # the position p is not jittered
        np.testing.assert_allclose(lo, [-1.0, -5.0, 5.5]) and np.testing.assert_allclose(hi, [1.0, 5.0, 6.5])
    with pytest.raises(ValueError, match="drift"):
        acc_scenario("sideways")
