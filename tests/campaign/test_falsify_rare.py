"""Worst-case search and rare-event estimates on the library's scenario type (issue 25): CMA-ES
finds the user example's counterexample and it replays bit-identically; the cross-entropy
importance-sampling estimate agrees with plain Monte Carlo and with the closed-form rate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dask.distributed import Client

from gpsafe.campaign.falsify import falsify, level_ratio, random_search
from gpsafe.campaign.points import PointRunner
from gpsafe.campaign.rare import plain_monte_carlo, rare_event

HERE = Path(__file__).resolve().parent
SC, NOM = f"{HERE / 'user_scenario.py'}:scenario", f"{HERE / 'user_scenario.py'}:nominal"
LINE = f"{HERE / 'rare_scenario.py'}:scenario_1e2"
P_CTRL = f"{HERE / 'rare_scenario.py'}:proportional"


@pytest.fixture(scope="module")
def client():
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as c:
        yield c


@pytest.fixture(scope="module")
def searched(tmp_path_factory, client):
    out = tmp_path_factory.mktemp("falsify")
    return out, falsify(SC, NOM, out, budget=16, popsize=8, seed=3, client=client)


def test_cma_es_finds_a_violation_of_the_nominal_filter(searched):
    _, s = searched
    assert s.episodes == 16 and s.ran == 16 and s.cached == 0
    assert s.violations > 0 and s.best.violated and s.best.worst < 0
    assert s.best.worst == min(e.worst for e in s.evaluations)
    assert np.all(np.diff(s.best_so_far()) <= 0)


def test_the_counterexample_replays_bit_identically(searched, tmp_path):
    from gpsafe._factory import find_factory
    from gpsafe.campaign.scenarios import load_scenario
    from gpsafe.sim import run_scenario

    _, s = searched
    cx = s.best
    t1, o1 = cx.replay()
    sc = load_scenario(SC)
    t2, o2 = run_scenario(sc, find_factory(NOM)(sc), cx.seed, draw=sc.draw_at(cx.values, seed=cx.seed))
    assert np.array_equal(t1.x, t2.x) and np.array_equal(t1.u, t2.u, equal_nan=True)  # u: NaN at the end
    assert o1.min_h == o2.min_h == cx.min_h  # the same numbers the search's worker stored
    assert o1.worst == cx.worst and o1.violated
    fig = cx.figure(tmp_path / "cx.png")
    assert (tmp_path / "cx.png").stat().st_size > 5000 and len(fig.axes) == 2


def test_a_rerun_resumes_from_the_store(searched, client):
    out, s = searched
    again = falsify(SC, NOM, out, budget=16, popsize=8, seed=3, client=client)
    assert again.ran == 0 and again.cached == 16
    assert [e.key for e in again.evaluations] == [e.key for e in s.evaluations]
    assert again.best == s.best


def test_random_search_side_by_side(searched, client):
    out, s = searched
    r = random_search(SC, NOM, out, budget=16, seed=3, client=client)
    assert r.episodes == 16 and r.method == "random"
    cmp = level_ratio(s, r)
    assert cmp["level"] == r.best.worst and cmp["baseline_episodes"] is not None
    # the ratio is what bench/bench_falsify.py reports; here only its definition
    assert cmp["search_episodes"] is None or cmp["ratio"] == cmp["search_episodes"] / 16


def test_rare_event_estimate_agrees_with_plain_monte_carlo_and_the_closed_form(tmp_path, client):
    import rare_scenario as rs

    exact = rs.exact_rate(rs.X_MAX["1e-2"])
    assert exact == pytest.approx(1e-2, rel=1e-9)
    # fixed seeds: deterministic draws; every interval below is a 95 % one (so some seed would miss)
    mc = plain_monte_carlo(LINE, P_CTRL, tmp_path, episodes=400, seed=2, client=client)
    est = rare_event(LINE, P_CTRL, tmp_path, n_level=100, n_final=200, seed=2, client=client)
    assert est.label.startswith("rare-event ESTIMATE") and "not a certificate" in est.label
    assert est.extra["reached_violation_level"] and est.hits >= 30 and est.reliable
    assert est.episodes == 100 * len(est.levels) + 200
    lo, hi = est.interval
    assert lo <= exact <= hi  # the closed form inside the estimate's 95 % interval
    assert mc.interval[0] <= exact <= mc.interval[1]
    assert lo <= mc.interval[1] and mc.interval[0] <= hi  # the two intervals overlap
    assert est.rel_error < mc.std / mc.p  # importance sampling is the tighter one here
    again = rare_event(LINE, P_CTRL, tmp_path, n_level=100, n_final=200, seed=2, client=client)
    assert again.extra["ran"] == 0 and again.p == est.p  # resumed from the store: nothing re-run


def test_bad_arguments_are_named(tmp_path, client):
    with pytest.raises(ValueError, match="budget"):
        falsify(SC, NOM, tmp_path, budget=0, client=client)
    with pytest.raises(ValueError, match="sigma0"):
        falsify(SC, NOM, tmp_path, sigma0=2.0, client=client)
    with pytest.raises(ValueError, match="defensive"):
        rare_event(LINE, P_CTRL, tmp_path, defensive=1.0, client=client)
    with PointRunner(SC, NOM, tmp_path, client=client) as r:
        with pytest.raises(ValueError, match="outside its range"):
            r.evaluate([{"px": 9.0, "py": 0, "c": 0, "onset": 1, "bias": 0}], [0])
        with pytest.raises(ValueError, match="one seed per point"):
            r.evaluate([], [0])


def test_cli_falsify_and_rare(tmp_path, client, capsys):
    import json

    from gpsafe.cli import main

    addr = ["--scheduler", client.scheduler.address, "--seed", "2"]
    assert main(["falsify", LINE, P_CTRL, str(tmp_path / "f"), "--budget", "12", "--random", *addr]) == 0
    res = json.loads((tmp_path / "f" / "falsify.json").read_text())
    assert res["cma-es"]["episodes"] == 12 and res["random"]["episodes"] == 12
    assert (tmp_path / "f" / "counterexample.png").stat().st_size > 5000
    argv = [
        "rare",
        LINE,
        P_CTRL,
        str(tmp_path / "r"),
        "--n-level",
        "60",
        "--n-final",
        "60",
        "--mc",
        "60",
        *addr,
    ]
    assert main(argv) == 0
    res = json.loads((tmp_path / "r" / "rare.json").read_text())
    assert "not a certificate" in res["rare"]["label"] and res["plain_mc"]["episodes"] == 60
    assert "ESTIMATE" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="2"):  # argparse: the argument named on stderr
        main(["falsify", LINE, P_CTRL, str(tmp_path / "g"), "--budget", "0", *addr])
    assert "--budget: needs an integer >= 1" in capsys.readouterr().err


def test_the_line_scenario_follows_its_recursion():
    """The closed form the rare-event test relies on: CVODE's last sample against the recursion
    ``x_N = a^N x0 + (1 - a^N) b / k`` within ``rate_bounds``' integration error (1e-8)."""
    import rare_scenario as rs

    from gpsafe.sim import run_scenario

    sc = rs.scenario_1e2()
    for x0, b in [(0.0, 1.0), (-1.0, 0.0), (-0.3, 0.8), (-0.9, 0.95)]:
        traj, out = run_scenario(sc, rs.Proportional(), 0, draw=sc.draw_at({"x0": x0, "b": b}))
        assert abs(traj.x[-1, 0] - (rs.CX * x0 + rs.CB * b)) < 1e-8
        assert np.all(np.diff(traj.x[:, 0]) >= -1e-12)  # monotone: the maximum is the last sample
        assert out.violated == (rs.CX * x0 + rs.CB * b > rs.X_MAX["1e-2"])


def test_the_chapter6_acc_is_a_scenario_and_its_worst_case_replays():
    """The ACC of Chapter 6 as a library Scenario; the counterexample bench_falsify found (CMA-ES,
    60 episodes) violates the safe distance with the chapter's nominal filter."""
    from gpsafe.campaign.points import Evaluation
    from gpsafe.campaign.scenarios import load_scenario

    spec, ctrl = "gpsafe.thesis.ch6.scenario:acc_scenario", "gpsafe.thesis.ch6.scenario:nominal"
    sc = load_scenario(spec)
    assert list(sc.space) == ["v", "z", "dm", "df0", "df1", "df2", "onset", "amp"]
    values = {
        "v": 20.41,
        "z": 28.14,
        "dm": 457.2,
        "df0": 2.0,
        "df1": 4.2,
        "df2": 0.1,
        "onset": 2.2,
        "amp": 784.3,
    }
    traj, out = Evaluation(spec, ctrl, values, 0, "", 0.0, True, {}).replay()
    assert out.violated and out.min_h["distance"] < -0.1
    assert traj.t[-1] == pytest.approx(15.0)


def test_an_estimate_without_violations_says_so_in_strict_json():
    import json

    from gpsafe.campaign.rare import RareEstimate

    est = RareEstimate(0.0, (0.0, float("nan")), 0.0, 100, 50, 0, [0.5], 0.0, {}, False)
    assert not est.reliable and est.rel_error == float("inf")
    assert json.loads(json.dumps(est.summary(), allow_nan=False))["interval95"] == [0.0, None]


def test_falsify_can_stop_at_the_first_violation(tmp_path, client):
    s = falsify(LINE, P_CTRL, tmp_path, budget=200, popsize=6, seed=0, stop_on_violation=True, client=client)
    assert s.violations >= 1 and s.episodes < 200 and s.episodes % 6 == 0
    assert s.first_violation > s.episodes - 6  # the generation holding it is the last one


def test_falsify_restarts_a_stalled_run_from_a_new_point(tmp_path, client):
    """``restart_after=1``: a generation without a lower ``worst`` starts a fresh CMA-ES at the next
    uniform start point; until then the search is the one without restarts, point for point."""
    import cma

    plain = falsify(LINE, P_CTRL, tmp_path, budget=48, popsize=4, seed=1, client=client)
    s = falsify(LINE, P_CTRL, tmp_path, budget=48, popsize=4, seed=1, restart_after=1, client=client)
    assert plain.extra["restarts"] == 0 and s.episodes == 48
    assert s.extra["restarts"] >= 1 and len(s.extra["restarted_at"]) == s.extra["restarts"]
    first = s.extra["restarted_at"][0]
    assert first % 4 == 0 and first >= 8  # whole generations, the first run had one to stall in
    assert [e.key for e in s.evaluations[:first]] == [e.key for e in plain.evaluations[:first]]
    # the first generation after the restart: a fresh CMA-ES from the documented start point
    start = np.random.default_rng([1, 3]).uniform(size=2)
    es = cma.CMAEvolutionStrategy(list(start), 0.3, {"bounds": [0.0, 1.0], "seed": 1 + 1 + 1000,
                                                     "verbose": -9, "maxfevals": 48, "popsize": 4})  # fmt: skip
    from gpsafe.campaign.scenarios import load_scenario

    lo, hi = load_scenario(LINE).bounds()
    got = np.array([[e.values[k] for k in ("x0", "b")] for e in s.evaluations[first : first + 4]])
    np.testing.assert_allclose(got, lo + np.clip(es.ask(), 0, 1) * (hi - lo), rtol=1e-12, atol=1e-12)
