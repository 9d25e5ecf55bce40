"""The Chapter 3 pendulum as a library Scenario (issue 23): GP-AFTC on the chapter's main offline GP
and ET-DDAFTC learning online, through ``run_scenario``, are the chapter's own runs (its start, its
two-piece bias schedule, its laws); the bias varies in time, so ``engine="auto"`` runs the Python
loop and says why, ``engine="native"`` compiles it and gives the same run; the goal is the
chapter's tracking criterion."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from gpsafe.control.methods.adaptive_tracking import lipschitz_pendulum
from gpsafe.sim import run_scenario
from gpsafe.sim.native import NativePlant
from gpsafe.systems.plants import pendulum
from gpsafe.thesis.ch3 import runs
from gpsafe.thesis.ch3.scenario import et_ddaftc, gp_aftc, pendulum_scenario, tracks
from gpsafe.thesis.report import RunConfig

T_FINAL, SETTLE = 8.0, 5.0  # both pieces of the bias (from 1 s, from 7.5 s); the chapter: 15 s, 10 s


@pytest.fixture(scope="module")
def chapter(tmp_path_factory):
    """The chapter's runner on the native plant (quick mode, the horizon cut to T_FINAL) and its
    main offline GP of seed 0."""
    s = dataclasses.replace(
        runs.settings(RunConfig(tmp_path_factory.mktemp("ch3"))), t_final=T_FINAL, settle=SETTLE
    )
    pm = pendulum()
    config = RunConfig(tmp_path_factory.mktemp("ch3"), plant="native", progress=False)
    runner = runs._Runner(pm, NativePlant(pm.true), s, config, None)
    X, y, _ = runs.collect_data(pm, NativePlant(pm.true), s, 3, 4.0, seed=2)  # dataset 2 of seed 0
    return s, runner, runs.fit_gp(X, y, s)


def _compare(traj, ref):
    np.testing.assert_allclose(traj.x, ref.x, rtol=0, atol=1e-12 * max(1.0, np.abs(ref.x).max()))
    np.testing.assert_allclose(traj.u, ref.u, rtol=1e-12, atol=1e-12, equal_nan=True)


def test_gp_aftc_through_the_scenario_is_the_chapters_run(chapter):
    s, runner, gp = chapter
    sc = dataclasses.replace(
        pendulum_scenario(s.dt), t_final=T_FINAL, goal=lambda tr: tracks(tr, settle=SETTLE)
    )
    d = sc.draw(0)
    assert [f.onset for f in d.fault] == [1.0, 7.5] and d.onset == 1.0 and np.array_equal(d.x0, [3.0, 2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = runner.run("gp-aftc", "gp_aftc", save=False, gp=gp, alpha=0.01)
        traj, out = run_scenario(sc, gp_aftc(sc, gp), 0, engine="auto")
    _compare(traj, ref)
    assert traj.meta["engine"] == "python" and "varies in time" in traj.meta["engine_reason"]
    m = runs._metrics(ref, s)
    assert out.goal == (m["e_ult"] <= s.tolerance) and not out.violated
    from engines import same_run

    _, tn = same_run(sc, gp_aftc(sc, gp), d)  # engine="native": the bias schedule compiled for the draw
    assert tn.meta["episodes"] == 3  # healthy, 0.5 cos t from 1 s, 0.3 cos t from 7.5 s (on the grid)


def test_et_ddaftc_learns_online_through_the_scenario_as_in_the_chapter(chapter):
    s, runner, _ = chapter
    s = dataclasses.replace(s, t_final=3.0, settle=2.0)  # the first piece of the bias: events fire
    runner = runs._Runner(runner.models, runner.plant, s, runner.config, None)
    sc = dataclasses.replace(pendulum_scenario(s.dt), t_final=s.t_final, goal=None)
    kw = dict(L_f=lipschitz_pendulum(), Z_tilde=s.Z_tilde, Zd_tilde=s.Zd_tilde, **runs._online_kw(s, 0.01))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = runner.run("et-ddaftc", "et_ddaftc", save=False, **kw)
        ctrl = et_ddaftc(sc)
        traj, _ = run_scenario(sc, ctrl, 0)
    _compare(traj, ref)
    assert ctrl.gps[0].n_train_ == runs._metrics(ref, s)["events"] > 0  # the points it learned in the run


def test_gp_aftc_under_a_constant_bias_runs_alike_in_both_engines(chapter):
    """The adaptive law's gains and delayed prediction are controller state: with a constant bias
    (from inside an interval, ending on the grid) the C++ episode gives the Python loop's run."""
    from engines import same_run

    from gpsafe.faults import ActuatorFault

    s, _, gp = chapter
    sc = dataclasses.replace(
        pendulum_scenario(s.dt), t_final=4.0, goal=None, fault=(ActuatorFault(1.003, bias=0.5, end=2.5),)
    )
    _, tn = same_run(sc, gp_aftc(sc, gp), sc.draw(0))
    assert tn.meta["episodes"] == 3 and tn["s.aftc.k_hat"][-1] != tn["s.aftc.k_hat"][0]
