"""Quick-mode Chapter 5 reproduction: the claims come from the runs just made (recomputed from the saved
trajectories), and what the runs show about the methods holds (the estimator starts at the detection
time, ``v_max`` starts at the largest error the bounds allow and does not grow), and the verdicts of
the open-choice sweeps (campaign engine) follow from their saved runs.  The class-K gain sweep
(``run(config, sweep=...)``, full mode) is left out here to keep the test short."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpsafe.sim import Trajectory
from gpsafe.thesis import RunConfig, write_report
from gpsafe.thesis.ch5 import runs as ch5

SWEEP = ()  # no class-K sweep here (CI time); the quick sweeps (fault size, detection delay) run


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    config = RunConfig(outdir=tmp_path_factory.mktemp("ch5"), quick=True, plant="native", progress=False)
    return config, ch5.run(config, sweep=SWEEP)


def _setup(scenario):
    return {"acc": ch5.acc_setup(), "acc-push": ch5.acc_setup(drift="push"), "robot": ch5.robot_setup()}[
        scenario
    ]


def test_report_numbers_come_from_the_saved_runs(quick_run):
    config, res = quick_run
    assert res.chapter == "ch5" and len(res.trajectories) == 3 * 9
    metrics: dict[str, dict[str, dict[str, float]]] = {}
    for key, path in res.trajectories.items():
        traj = Trajectory.load(path)
        user = traj.meta["config"]["user"]
        assert user["run_id"] == config.run_id, key
        scenario, method = key.split("/")
        assert (user["scenario"], user["method"]) == (scenario, method)
        metrics.setdefault(scenario, {})[method] = ch5.run_metrics(traj, _setup(scenario))
    claims = {c.id: c for c in res.claims}
    assert set(claims) == {"R5.1", "R5.1p", "R5.2"}
    label_to_method = {v: k for k, v in ch5.LABELS.items()}
    scen = {"R5.1": "acc", "R5.1p": "acc-push", "R5.2": "robot"}
    checked = 0
    for cid in scen:
        c = claims[cid]
        for key, value in c.measured.items():
            if ": " not in key:
                continue
            label, metric = key.split(": ")
            recomputed = metrics[scen[cid]][label_to_method[label]][metric]
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(recomputed), (cid, key)
            else:
                assert recomputed == pytest.approx(value, rel=1e-12, abs=1e-12), (cid, key)
            checked += 1
    assert checked > 100
    # the verdicts follow from the recomputed numbers (same claim functions, reloaded data)
    for cid, fn in (("R5.1", ch5.claim_r51), ("R5.1p", ch5.claim_r51), ("R5.2", ch5.claim_r52)):
        s = scen[cid]
        again = fn(ch5.ScenarioRun(s, claims[cid].figure, _setup(s), {}, {}, metrics[s]), cid)
        assert (again.holds, again.comment) == (claims[cid].holds, claims[cid].comment)
    report = write_report([res], config, {})
    text = report.read_text()
    assert all(f"| {cid} |" in text or f"[{cid}]" in text for cid in claims)
    assert "class-K functions" in text and "α(h) = 1.0 h" in text


def test_the_estimator_starts_at_the_detection_time_and_its_bound_covers_the_estimate(quick_run):
    _, res = quick_run
    for scenario in ("acc", "robot"):
        setup = _setup(scenario)
        for method in (
            ("haft-gp-cbf", "laft-gp-cbf") if scenario == "acc" else ("haft-gp-hocbf", "laft-gp-hocbf")
        ):
            traj = Trajectory.load(res.trajectories[f"{scenario}/{method}"])
            t = traj.t[:-1]
            m = setup.theta.size
            cols = ["diag.aft.theta_hat"] if m == 1 else [f"diag.aft.theta_hat[{i}]" for i in range(m)]
            th = np.column_stack([traj[c][:-1] for c in cols])
            before = t < setup.fault_onset
            assert np.all(th[before] == th[0]) and np.all(traj["diag.aft.active"][:-1][before] == 0)
            assert np.all(traj["diag.aft.active"][:-1][~before] == 1)
            lo, hi = setup.theta_bounds
            assert ((th >= lo) & (th <= hi)).all()
            # v_max is non-increasing from detection (Q grows) and starts at the largest error the bounds allow
            v = traj["diag.aft.v_max"][:-1][~before]
            assert np.all(np.diff(v) <= 1e-12 * v[0])
            e0 = np.linalg.norm(np.maximum(th[0] - lo, hi - th[0]))
            assert v[0] == pytest.approx(e0, rel=1e-12)


def test_figures_and_data_are_written(quick_run):
    config, res = quick_run
    names = sorted(p.name for p in res.figures)
    assert names == ["fig5_2_acc.png", "fig5_2_acc_push.png", "fig5_3_robot.png"]
    assert all(p.stat().st_size > 10_000 for p in res.figures)
    data = sorted(p.name for p in (config.outdir / "ch5" / "data").glob("*.npz"))
    assert "acc.npz" in data and "robot.npz" in data and "robot_drift_x3.npz" in data
    assert any("data:" in c and "points" in c for c in res.choices)


def test_the_printed_acc_drift_makes_the_car_safer(quick_run):
    """SPEC's note: with the printed Δf no level of the nominal CBF turns negative (the claim "CBF
    violates" needs the pushing drift), and with the sign flipped it does."""
    _, res = quick_run
    claims = {c.id: c for c in res.claims}
    assert claims["R5.1"].measured["CBF: min_h_true"] > 0
    assert claims["R5.1p"].measured["CBF: min_h_true"] < 0


def test_sweep_verdicts_come_from_the_saved_runs(quick_run):
    """Each sweep row's verdicts are the claim functions on the trajectories the engine saved (the
    campaigns resumed: nothing reruns), the run's own value gives the main run's verdict, and the
    option reached the runs."""
    from gpsafe.thesis import choices
    from gpsafe.thesis.ch5 import family as fam

    config, res = quick_run
    claims = {c.id: c for c in res.claims}
    st = ch5.settings(config)
    out = config.outdir / "ch5" / "open_choices"
    plan = fam.plan(True, st.sweep, st.sweep_scenarios)
    assert [sw.option for sw in plan] == ["fault_loss_scale", "detection_delay", "cone_from"]
    for sw in plan:
        for plant in sw.plants:
            cid, fn = {"acc-push": ("R5.1p", ch5.claim_r51), "robot": ("R5.2", ch5.claim_r52)}[plant]
            (row,) = [r for r in claims[cid].sweeps if r.choice == sw.label]
            assert row.values == [choices._fmt(v) for v in sw.values] and len(row.verdicts) == len(sw.values)
            thetas, early = [], []
            for v, verdict in zip(sw.values, row.verdicts, strict=True):
                opts = {"dt": st.dt, "max_points": st.max_points}
                _, df = choices.run_option(
                    out, plant, sw.option, v, fam.SWEEP_METHODS, opts, scenarios_of=fam.scenarios_of
                )
                assert df["error"].isna().all() and len(df) == 6
                setup = fam.make_setup(plant, fam.task_options(df.iloc[0])).setup
                mets = {}
                for _, r in df.iterrows():
                    tr = Trajectory.load(r["trajectory"])
                    assert tr.meta["task"]["options"][sw.option] == v
                    mets[r["method"]] = ch5.run_metrics(tr, setup)
                thetas.append(tuple(setup.theta))
                early.append(_before_onset(df, setup.fault_onset))
                again = fn(ch5.ScenarioRun(plant, "", setup, {}, {}, mets), cid)
                assert again.verdict == verdict
            assert row.verdicts[list(sw.values).index(sw.used)] == claims[cid].verdict
            if sw.option == "fault_loss_scale":
                assert len(set(thetas)) == len(sw.values)  # the option changed the true fault
            if (
                sw.option == "cone_from"
            ):  # from t = 0 the estimator methods act before the fault; the others not
                det, start = early
                for m in det:
                    if m.startswith(("ch5-ft-", "haft-", "laft-")):
                        assert np.all(det[m] == 0) and np.all(start[m] == 1), m
                    else:
                        assert np.array_equal(det[m], start[m]), m


def _before_onset(df, onset):
    """method -> its logged ``fault_active`` before the fault onset (a campaign table's saved runs)."""
    out = {}
    for _, r in df.iterrows():
        tr = Trajectory.load(r["trajectory"])
        out[r["method"]] = tr.diag("fault_active")[:-1][tr.t[:-1] < onset - 1e-9]
    return out
