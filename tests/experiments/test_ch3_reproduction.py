"""Chapter 3 reproduction in quick mode: the report's numbers come from the runs it just made."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from gpsafe.experiments import Claim, RunConfig, ch3, reproduce
from gpsafe.sim import Trajectory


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


def test_sweep_claim_rechecks_r31(tmp_path):
    """The full mode's R3.1-sweep row (short runs here): one verdict per initial-gain pair, from
    ultimate errors that match a direct run."""
    from gpsafe.sim.native import NativePlant

    s = ch3.Settings(
        dt=0.01, t_final=2.0, settle=1.0, delays=(0.01, 0.5), sweep_initial=((0.5, 0.1), (2.0, 1.0))
    )
    pm = ch3.pendulum()
    config = RunConfig(tmp_path, plant="native", progress=False)
    runner = ch3._Runner(pm, NativePlant(pm.true), s, config, tmp_path)
    X, y, _ = ch3.collect_data(pm, runner.plant, s, 3, 4.0, seed=2)
    gp = ch3.fit_gp(X, y, s)
    claim = ch3._sweep_claim(runner, s, gp)
    assert claim.id == "R3.1-sweep"
    tr = runner.run("gp-aftc", "direct", False, gp=gp, alpha=0.5, k0=2.0, h0=1.0)
    ult = claim.measured["k̂(0)=2, ĥ(0)=1: ultimate error per ᾱ [0.01, 0.5]"]
    assert ult[1] == pytest.approx(_ult(tr, s), abs=5e-5)  # rounded to 4 digits in the report
    verdicts = [claim.measured[f"k̂(0)={k:g}, ĥ(0)={h:g}: R3.1 holds"] for k, h in s.sweep_initial]
    assert claim.holds == all(verdicts)
    # the same verdicts as R3.1's open-choice sweep row, the main run's pair first
    r31 = Claim("R3.1", "3.4", "", {}, True)
    ch3.attach_initial_sweep(r31, claim, s)
    (sw,) = r31.sweeps
    assert sw.values == ["1/0.1", "0.5/0.1", "2/1"] and sw.used == "1/0.1"
    assert sw.verdicts == ["holds"] + ["holds" if v else "does not hold" for v in verdicts]
