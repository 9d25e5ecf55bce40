"""The Chapter 6 robot as a library Scenario (issue 23): the chapter's main runs (Figure 6.4 without
fault, Figure 6.5 with the bias (0.2 cos t, 0.2 sin t) from 1 s; the chapter's data, GPs and
controllers, the horizon cut to ``T_FINAL``) through ``run_scenario`` are the chapter's own runs;
a jittered chapter seed (onset inside a control interval, the bias varying in time) runs alike in
the Python loop and the C++ episode, with the detection time the scenario tells the policy; the
scenario's box is the chapter's seed variation."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from engines import same_run

from gpsafe.sim import run_scenario
from gpsafe.sim.native import NativePlant
from gpsafe.thesis.ch6 import runs
from gpsafe.thesis.ch6.scenario import chapter_point, method, robot_scenario
from gpsafe.thesis.report import RunConfig

T_FINAL = 4.0  # past the onset (1 s) and the obstacle's closest approach; the chapter: 20 s
CLEAN, FAULT = ["egpbarrier", "gp-adp-h"], ["ft-egpbarrier", "ch6-ft-robust"]
#: the cone diagnostics (Theorem 6.4.1, Lemmas 6.4.2/6.4.3) only the Python step writes
CONE = ("diag.lemma642", "diag.lemma643_zeta", "diag.thm641")


@pytest.fixture(scope="module")
def chapter(tmp_path_factory):
    """The chapter's own main runs (clean and faulted) on the native plant (quick mode) and its GPs."""
    setup = runs.robot_setup()
    config = RunConfig(tmp_path_factory.mktemp("ch6"), quick=True, plant="native", progress=False)
    st = runs.settings(config)
    x0, onset, _ = runs.seed_variation(setup, 0, 0.0)
    plant = NativePlant(setup.models.true)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ds, _ = runs.collect_data(setup, plant, st, 0, x0, config.run_id, None)  # the main run's seed 0
        gps = runs.fit_gps(setup, ds)
        short = dataclasses.replace(setup, t_final=T_FINAL)
        clean = runs.run_scenario("robot", "6.4", short, CLEAN, gps, plant, st, config, x0, None, None)
        fault = runs.run_scenario("robot-fault", "6.5", short, FAULT, gps, plant, st, config, x0, onset, None)
    return st, gps, {False: clean, True: fault}


def _compare(traj, out, ref, metrics):
    assert set(traj.columns) == set(ref.columns)
    for c in ("x", "u"):
        a, b = getattr(traj, c), getattr(ref, c)
        scale = max(1.0, float(np.nanmax(np.abs(b))))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, equal_nan=True, err_msg=c)
    h = ref["true.obstacle"]
    h_scale = max(1.0, float(np.nanmax(np.abs(h))))
    np.testing.assert_allclose(traj["true.obstacle"], h, rtol=0, atol=1e-12 * h_scale)
    np.testing.assert_array_equal(traj["diag.status"], ref["diag.status"])
    assert out.min_h["obstacle"] == pytest.approx(metrics["min_h_true"], abs=1e-12 * h_scale)
    assert out.goal == np.isfinite(metrics["time_to_target"])


@pytest.mark.parametrize("fault", [False, True], ids=["fig6.4", "fig6.5"])
def test_the_scenario_run_is_the_chapters_run(chapter, fault):
    st, gps, runs_ = chapter
    sc = dataclasses.replace(robot_scenario(fault, st.dt), t_final=T_FINAL)
    d = sc.draw_at(chapter_point(0, 0.0, fault=fault))
    assert np.array_equal(d.x0, runs.robot_setup().models.x0)
    assert (d.fault is None) if not fault else (d.fault.onset == 1.0)
    run = runs_[fault]
    for m in run.trajectories:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            traj, out = run_scenario(sc, method(m, sc, gps), 0, draw=d)
        _compare(traj, out, run.trajectories[m], run.metrics[m])
    if fault:  # the bias reaches the inputs from the onset: the logged fault is the chapter's bias
        t, b = traj.t[:-1], np.column_stack([traj["fault.bias.u1"], traj["fault.bias.u2"]])[:-1]
        on = t >= 1.0 - 1e-9
        np.testing.assert_allclose(b[on], 0.2 * np.column_stack([np.cos(t[on]), np.sin(t[on])]), atol=1e-15)
        assert not b[~on].any()


def test_a_chapter_seed_runs_alike_in_both_engines(chapter):
    """Seed 3 with the chapter's jitter (onset off the grid): the time-varying bias compiled for
    the draw, the fault cut inside an interval, the FT terms from the detection time the scenario
    tells the policy (its state ``s.setting.fault_time``), in both engines."""
    st, gps, _ = chapter
    sc = dataclasses.replace(robot_scenario(True, st.dt), t_final=T_FINAL)
    point = chapter_point(3)
    assert abs(point["onset"] / st.dt - round(point["onset"] / st.dt)) > 1e-3  # inside an interval
    _, tn = same_run(
        sc,
        method("ft-egpbarrier", sc, gps),
        sc.draw_at(point, seed=3),
        python_only=("diag.solve_time", *CONE),
    )
    assert tn.meta["episodes"] == 2 and tn["s.setting.fault_time"][0] == pytest.approx(
        point["onset"], abs=1e-12
    )


def test_the_box_is_the_chapters_seed_variation():
    setup = runs.robot_setup()
    for fault in (False, True):
        sc = robot_scenario(fault)
        assert sc.name == ("ch6-robot-fault" if fault else "ch6-robot")
        for seed in (1, 2, 5):
            x0, onset, _ = runs.seed_variation(setup, seed)
            d = sc.draw_at(chapter_point(seed, fault=fault))
            np.testing.assert_allclose(d.x0, x0, rtol=0, atol=1e-15 * np.abs(x0).max())
            if fault:
                assert d.fault.onset == pytest.approx(onset, abs=1e-12)
                np.testing.assert_allclose(d.fault.bias(0.3), setup.fault_bias(0.3), rtol=0, atol=0)
            else:
                assert d.fault is None
        lo, hi = sc.bounds()
        np.testing.assert_allclose(hi, [0.1, 0.1, 1.2][: len(hi)])
        np.testing.assert_allclose(lo, [-0.1, -0.1, 0.8][: len(lo)])
        assert len(lo) == (3 if fault else 2)
