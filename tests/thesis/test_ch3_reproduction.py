"""Chapter 3 reproduction in quick mode: the report's numbers come from the runs it just made."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from gpsafe.sim import Trajectory
from gpsafe.thesis import RunConfig, reproduce
from gpsafe.thesis.ch3 import runs as ch3


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch3_quick")
    config = RunConfig(out, quick=True, plant="native", progress=False)
    path, results = reproduce(["ch3"], config)
    return config, path, results[0]


def _ult(tr: Trajectory, s: ch3.Settings) -> float:
    t, e = tr.t[:-1], tr["diag.track.e_norm"][:-1]
    return float(e[t >= s.settle - 1e-9].max())


def test_claims_are_the_numbers_of_the_saved_runs(quick):
    config, path, res = quick
    s = ch3.settings(config)
    assert [c.id for c in res.claims] == ["R3.1", "R3.2", "R3.3", "R3.4"]
    trajs = {name: Trajectory.load(p) for name, p in res.trajectories.items()}
    for name, tr in trajs.items():  # every file was written by this run
        assert tr.meta["run_id"] == config.run_id, name
    r31, r32, r33, r34 = res.claims
    # R3.1: the ultimate error, recomputed from the files; ‖ω‖ recomputed from the states
    ult = []
    for a in s.delays:
        tr = trajs[f"gp_aftc_a{a:g}"]
        zd = np.stack([np.sin(tr.t), np.cos(tr.t)], axis=1)
        np.testing.assert_allclose(
            tr["diag.track.e_norm"][:-1], np.linalg.norm(tr.x - zd, axis=1)[:-1], atol=1e-12
        )
        ult.append(_ult(tr, s))
        assert r31.measured[f"ᾱ={a:g}: max ‖ω‖ on [10, 15] s"] == pytest.approx(ult[-1], rel=1e-12)
        bound = r31.measured[next(k for k in r31.measured if k.startswith(f"ᾱ={a:g}: Theorem"))]
        assert (bound == "vacuous (ᾱ ≥ 1/L_f)") == (a * ch3.lipschitz_pendulum() >= 1)  # 0.5 and 1 s
    e0 = math.hypot(3.0, 1.0)
    grows = all(b >= a * (1 - 1e-3) for a, b in itertools.pairwise(ult))
    assert r31.holds == (ult[0] < 0.1 * e0 and grows)
    # R3.2: the data counts are the events the runs logged
    counts = [int((trajs[f"et_ddaftc_a{a:g}"]["diag.aftc.fired"][:-1] > 0.5).sum()) for a in s.delays]
    for a, c in zip(s.delays, counts, strict=True):
        assert r32.measured[f"ᾱ={a:g}: points collected (printed {ch3.PRINTED_COUNTS[a]})"] == c
        tr = trajs[f"et_ddaftc_a{a:g}"]
        fired = np.flatnonzero(tr["diag.aftc.fired"][:-1] > 0.5) - 1  # decided one step earlier
        assert np.diff(tr.t[fired]).min() >= a - 1e-9  # the minimum inter-event time held
    assert r32.holds == (all(b <= a for a, b in itertools.pairwise(counts)) and max(counts) < 120)
    # R3.3
    late = {
        k: float(trajs[k]["diag.track.e_norm"][:-1][trajs[k].t[:-1] >= s.settle - 1e-9].mean())
        for k in ("gp_aftc_a0.01", "et_ddaftc_a0.01", "nn_ftaftc", "et_ddc")
    }
    assert r33.measured["NN-FTAFTC [65]: mean ‖ω‖ on [10, 15] s"] == pytest.approx(
        late["nn_ftaftc"], rel=1e-12
    )
    assert r33.holds == (
        max(late["gp_aftc_a0.01"], late["et_ddaftc_a0.01"]) < min(late["nn_ftaftc"], late["et_ddc"])
    )
    # R3.4
    means = {k: float(trajs[f"offline_d{k}"]["diag.track.e_norm"][:-1].mean()) for k in range(1, 5)}
    online = float(trajs["et_ddaftc_a0.01"]["diag.track.e_norm"][:-1].mean())
    assert r34.measured["worst offline dataset"] == max(means, key=means.get)
    assert r34.holds == (max(means, key=means.get) == 4 and online < min(means.values()))
    # the report and its json carry these numbers and the run id
    text = path.read_text()
    assert config.run_id in text and "R3.1" in text and "R3.4" in text
    payload = json.loads((path.parent / "report.json").read_text())
    assert payload["run_id"] == config.run_id
    assert {f.name for f in res.figures} >= {
        "fig3_4_gp_aftc.png",
        "fig3_5_et_ddaftc.png",
        "fig3_6_comparison.png",
    }
    assert all(f.is_file() and f.stat().st_size > 10_000 for f in res.figures)


def test_the_fault_was_applied_as_printed(quick):
    _, _, res = quick
    tr = Trajectory.load(res.trajectories["gp_aftc_a0.01"])
    t, bias = tr.t[:-1], tr["fault.bias.torque"][:-1]
    expect = np.where(
        (t >= 1) & (t < 7.5), 0.5 * np.cos(t), np.where((t >= 7.5) & (t < 15), 0.3 * np.cos(t), 0.0)
    )
    np.testing.assert_allclose(bias, expect, atol=1e-12)
    np.testing.assert_allclose(tr.u[:-1, 0], tr.u_cmd[:-1, 0] + bias, atol=1e-12)


def test_offline_datasets_measure_f(quick):
    """120 points per dataset, each y = f(z̄) + noise (σ_n = 0.1) up to the finite-difference error."""
    config, _, _ = quick
    for k in range(1, 5):
        d = np.load(config.outdir / "ch3" / "data" / f"offline_dataset{k}.npz")
        X, y = d["X"], d["y"]
        assert len(y) == 120
        f = -9.8 * np.sin(X[:, 0]) - 1.0 * X[:, 1]
        res = y - f
        assert 0.05 < np.std(res) < 0.2  # the printed noise σ_n = 0.1, not a model error
        assert abs(np.mean(res)) < 0.05


def test_sweep_verdicts_come_from_the_saved_runs(quick):
    """The quick open-choice sweeps (GP data size, control period, online measurement, online data
    buffer; campaign engine): each verdict is the claim functions on the trajectories the engine
    saved (the campaigns resumed: nothing reruns), each option reached the runs, and the run's own
    value gives the main run's verdict."""
    from gpsafe.thesis import choices
    from gpsafe.thesis.ch3 import family as fam

    config, _, res = quick
    s = ch3.settings(config)
    claims = {c.id: c for c in res.claims}
    plan = fam.plan(True, s)
    assert [sw.option for sw in plan] == ["max_points", "dt", "measurement", "capacity"]
    out = config.outdir / "ch3" / "open_choices"
    expected = {
        "max_points": {"R3.1", "R3.3", "R3.4"},  # R3.2: no offline data
        "dt": {"R3.1", "R3.3"},  # quick: the period only where the issue found it unconverged
        "measurement": {"R3.1", "R3.2", "R3.3", "R3.4"},
        "capacity": {"R3.1", "R3.2", "R3.3", "R3.4"},
    }
    for sw in plan:
        swept = {cid: [r for r in c.sweeps if r.choice == sw.label] for cid, c in claims.items()}
        assert {cid for cid, rows in swept.items() if rows} == expected[sw.option], sw.option
        reached = []
        for i, v in enumerate(sw.values):
            _, df = choices.run_option(
                out,
                "pendulum",
                sw.option,
                v,
                sw.methods or fam.QUICK_METHODS,
                fam.options_of(s),
                scenarios_of=fam.scenarios_of,
            )
            assert df["error"].isna().all()
            runs = fam.runs_of(df)
            again = {c.id: c for c in ch3.claims_of(runs)}
            for cid, (row,) in ((k, r) for k, r in swept.items() if r):
                assert row.verdicts[i] == again[cid].verdict, (sw.option, v, cid)
            met = runs["pendulum"].metrics
            if sw.option == "max_points":
                reached.append(sorted(set(df["n_train"])))
            elif sw.option == "dt":
                tr = Trajectory.load(runs["pendulum"].paths["et_ddc"])
                reached.append(round(float(np.median(np.diff(tr.t))), 9))
            elif sw.option == "capacity":  # the law's default 48 binds for ET-DDC; the chapter's does not
                reached.append((met["et_ddc"]["events"], met["et_ddc"]["dropped"] > 0))
            else:
                reached.append(met["et_ddc"]["events"])
        for cid, (row,) in ((k, r) for k, r in swept.items() if r):
            assert row.verdicts[list(sw.values).index(sw.used)] == claims[cid].verdict, (sw.option, cid)
        if sw.option == "max_points":
            assert reached == [[60], [120]]  # the option reached the GPs
        elif sw.option == "dt":
            assert reached == list(sw.values)
        elif sw.option == "capacity":
            assert reached[0] == (48, True) and reached[1][0] < s.capacity and not reached[1][1]
        else:  # the applied input keeps the fault out of ET-DDC's data: other points, another count
            assert reached[0] != reached[1]


def test_buffer_saturation_is_in_the_numbers(quick):
    """R3.2 and R3.3 report each online run's buffer (full at / refused firings), recomputed here
    from the saved trajectories; the chapter's capacity does not bind."""
    config, _, res = quick
    s = ch3.settings(config)
    r32, r33 = res.claims[1], res.claims[2]
    for name, who, claim in (
        ("et_ddc", "ET-DDC [29]", r33),
        (f"et_ddaftc_a{s.delays[0]:g}", "ET-DDAFTC", r33),
    ):
        sat = ch3.buffer_saturation(Trajectory.load(res.trajectories[name]))
        assert sat["dropped"] == 0 and math.isnan(sat["buffer_full_t"])
        assert claim.measured[f"{who}: data buffer ({s.capacity} points) full at [s]"] == "never"
        assert claim.measured[f"{who}: trigger firings refused by the full buffer"] == 0
    for a in s.delays:
        assert r32.measured[f"ᾱ={a:g}: trigger firings refused by the full buffer"] == 0
    assert "no online buffer filled" in r33.comment
