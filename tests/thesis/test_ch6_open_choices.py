"""Chapter 6 open choices: the u_ref clipping option and its sweep on the campaign engine, whose
verdicts are recomputed here from the saved trajectories (short horizon: the mechanism, not the
thesis numbers — those are in the quick/full reports)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe.sim import Trajectory
from gpsafe.thesis.ch6 import runs as ch6

pytest.importorskip("dask.distributed")
pytest.importorskip("pyarrow")


def test_clipped_reference_is_the_literal_one_projected_on_the_box():
    lit, clip = ch6.robot_setup(), ch6.robot_setup(clip_reference=True)
    assert not lit.clip_reference and clip.clip_reference
    box = clip.models.nominal.u_bounds
    x0 = clip.models.x0
    u_lit = lit.reference()(0.0, x0)
    u_clip = clip.reference()(0.0, x0)
    assert np.abs(u_lit).max() > box[:, 1].max()  # −K x0 leaves the box: the choice matters at x0
    assert np.array_equal(u_clip, np.clip(u_lit, box[:, 0], box[:, 1]))
    x = ca.SX.sym("x", 4)  # the compiled policy's expression clips the same way
    f = ca.Function("r", [x], [clip.reference()(0.0, x)])
    assert np.allclose(np.asarray(f(x0)).ravel(), u_clip)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    from gpsafe.thesis import choices

    out = tmp_path_factory.mktemp("open_choices")
    plan = [
        choices.OptionSweep("u_ref_clip", (False, True), "u_ref clipped to the input box", False, ("robot",))
    ]
    methods = {"robot": ["egpbarrier"]}  # (the data collection compiles the Nominal filter anyway)
    options = {"dt": 0.05, "max_points": 60, "t_final": 4.0}
    return out, methods, options, choices.sweep_claims(out, plan, methods, options, ch6.claims_of)


def test_sweep_verdicts_come_from_the_saved_runs(sweep):
    from gpsafe.thesis import choices

    out, methods, options, res = sweep
    assert set(res) == {"R6.3"}  # only the clean robot scenario ran
    (sw,) = res["R6.3"]
    assert sw.values == ["no", "yes"] and sw.used == "no" and len(sw.verdicts) == 2
    trajs = {}
    for value, verdict, note in zip((False, True), sw.verdicts, sw.note.split(" | "), strict=True):
        _, df = choices.run_option(
            out, "robot", "u_ref_clip", value, methods, options
        )  # resumed: no new runs
        assert len(df) == 1 and df["error"].isna().all()
        mets = {}
        for _, row in df.iterrows():
            tr = Trajectory.load(row["trajectory"])
            assert tr.meta["task"]["options"].get("u_ref_clip", False) is value
            assert tr.t[-1] == pytest.approx(4.0)
            mets[row["method"]] = ch6.run_metrics(tr, "robot")
            trajs[(value, row["method"])] = tr
        claim = ch6.claim_r63(ch6.ScenarioRun("robot", "6.4", None, {}, {}, mets))
        assert claim.verdict == verdict and note == f"{'yes' if value else 'no'}: {claim.comment}"
    # the option changed the runs (same data seed, same x0)
    a, b = trajs[(False, "egpbarrier")], trajs[(True, "egpbarrier")]
    assert np.array_equal(a.x[0], b.x[0]) and not np.allclose(a.x, b.x)


def test_over_several_data_draws_a_value_says_how_many_agree(sweep):
    """seeds=(0, 1): each value's verdict is recomputed per draw from the saved runs and combined
    (the draws of seed 0 are the single-draw sweep's runs, resumed, not rerun)."""
    from gpsafe.thesis import choices

    out, methods, options, _ = sweep
    plan = [choices.OptionSweep("u_ref_clip", (False, True), "clipped", False, ("robot",))]
    (sw,) = choices.sweep_claims(out, plan, methods, options, ch6.claims_of, seeds=(0, 1))["R6.3"]
    assert "data draws 0/1" in sw.where
    for value, verdict in zip((False, True), sw.verdicts, strict=True):
        _, df = choices.run_option(out, "robot", "u_ref_clip", value, methods, options, seeds=(0, 1))
        assert sorted(df["seed"]) == [0, 1] and df["error"].isna().all()
        per = []
        for seed in (0, 1):
            (row,) = [r for _, r in df[df["seed"] == seed].iterrows()]
            mets = {row["method"]: ch6.run_metrics(Trajectory.load(row["trajectory"]), "robot")}
            per.append(ch6.claim_r63(ch6.ScenarioRun("robot", "6.4", None, {}, {}, mets)).verdict)
        assert verdict == choices.over_draws(per)
    assert choices.over_draws(["holds", "holds"]) == "holds"
    assert choices.over_draws(["holds", "does not hold", "holds"]) == "holds in 2/3 draws"


def test_level_tolerance_in_the_chapter6_claims():
    """'Safe' allows a dip of at most 1e-6 · max|level| (then the holding claim 'touches'); below
    that it is a violation."""

    def metrics(h, b=1.0, scale=30.0):
        levels = {"min_beta0": b, "min_beta1": b, "min_beta": b, "min_h_true": h}
        scales = {"max_abs_beta0": scale, "max_abs_beta1": scale, "max_abs_h_true": scale}
        return {**levels, **scales, "mean_margin": 5.0, "input_deviation": 0.0}

    def verdict(egp_h):
        M = {
            "ft-egpbarrier": metrics(egp_h),
            "ch6-ft-robust": metrics(0.5),
            "ch6-nominal": metrics(-0.5, b=-0.2),
            "ft-egpbarrier-joint": metrics(0.4),
        }
        (c,) = [
            c
            for c in ch6.claims_of({"acc-fault": ch6.ScenarioRun("acc-fault", "6.3", None, {}, {}, M)})
            if c.id == "R6.2"
        ]
        return c.verdict

    assert verdict(0.3) == "holds"
    assert verdict(-1e-5) == "touches"  # -1e-5 m on a level of scale 30 m: within 3e-5
    assert verdict(-1e-4) == "does not hold"


def test_a_sweep_runs_only_the_methods_it_names(sweep):
    from gpsafe.thesis import choices

    out, _, options, _ = sweep
    only = {"robot": ["ch6-nominal"]}
    plan = [choices.OptionSweep("u_ref_clip", (False,), "clipped", False, ("robot",), methods=only)]
    choices.sweep_claims(out / "only", plan, {"robot": ["egpbarrier", "gp-sk"]}, options, ch6.claims_of)
    from gpsafe.campaign import ResultStore

    rows = ResultStore(out / "only" / "u_ref_clip-robot").read()  # every row the sweep wrote
    assert list(rows["method"]) == ["ch6-nominal"]


def _applied_minus_commanded(tr: Trajectory) -> np.ndarray:
    """(steps, m): the input the plant got minus the controller's command, per control step."""
    cols = [c for c in tr.columns if c.startswith("u.")]
    return np.stack([tr[c][:-1] - tr[c.replace("u.", "u_cmd.", 1)][:-1] for c in cols], axis=1)


def test_ft_terms_from_the_onset_or_from_the_start(tmp_path):
    """The FT-from choice (issue 29, R6.4): each verdict is claim_r64 on the saved runs; with
    'start' the FT terms are active (``fault_active``) before the onset, with 'onset' not, and
    the true fault starts at the onset either way (the applied minus the commanded input)."""
    from gpsafe.thesis import choices

    methods = {"robot-fault": ["ch6-nominal", "ft-egpbarrier", "ch6-ft-robust"]}
    options = {"dt": 0.05, "max_points": 60, "t_final": 4.0}
    (sw,) = [s for s in choices.plan(True) if s.option == "ft_from"]
    assert sw.values == ("onset", "start") and sw.used == "onset" and sw.methods == choices.FAULTED_METHODS
    assert any(o.startswith(sw.label) for o in ch6.OPEN_CHOICES["R6.4"])
    plan = [choices.OptionSweep("ft_from", sw.values, sw.label, "onset", ("robot",))]
    res = choices.sweep_claims(tmp_path, plan, methods, options, ch6.claims_of)
    assert set(res) == {"R6.4"}
    (row,) = res["R6.4"]
    onset = ch6.robot_setup().fault_onset
    for value, verdict in zip(sw.values, row.verdicts, strict=True):
        _, df = choices.run_option(tmp_path, "robot", "ft_from", value, methods, options)  # resumed
        assert len(df) == 3 and df["error"].isna().all()
        mets, trajs = {}, {}
        for _, r in df.iterrows():
            tr = Trajectory.load(r["trajectory"])
            assert tr.meta["task"]["options"].get("ft_from", "onset") == value
            mets[r["method"]], trajs[r["method"]] = ch6.run_metrics(tr, "robot"), tr
        assert ch6.claim_r64(ch6.ScenarioRun("robot-fault", "6.5", None, {}, {}, mets)).verdict == verdict
        ft = trajs["ft-egpbarrier"]
        t = ft.t[:-1]
        before = t < onset - 1e-9
        active = ft.diag("fault_active")[:-1]
        after = t > onset + 1e-9  # (the instant of the onset itself is left out: rounding of k·dt)
        assert np.all(active[before] == (1 if value == "start" else 0)) and np.all(active[after] == 1)
        bias = _applied_minus_commanded(ft)
        assert np.all(bias[before] == 0) and np.abs(bias[after]).max() > 0


def test_r61_r62_quick_sweeps_come_from_the_saved_runs(tmp_path):
    """The quick sweeps of R6.1/R6.2's open choices (issue 29: class-K gains, ACC reference, control
    period; ACC, clean and faulted): each verdict is the claim function on the saved runs, each
    option reached the runs, and the main run's value is each sweep's 'used' value."""
    from gpsafe.thesis import choices

    quick = {sw.option: sw for sw in choices.plan(True, 0.05)}
    assert list(quick) == [
        "u_ref_clip",
        "ft_from",
        "fault_in_step",
        "alpha_gains",
        "acc_reference",
        "dt",
        "clf_rate",
    ]
    for name in ("alpha_gains", "acc_reference", "dt"):
        sw = quick[name]
        assert sw.plants == ("acc",) and len(sw.values) == 2
        for cid in ("R6.1", "R6.2"):
            assert any(o.startswith(sw.label) for o in ch6.OPEN_CHOICES[cid]), (name, cid)
    assert quick["dt"].values == (0.05, 0.025) and quick["dt"].used == 0.05
    methods = {
        "acc": ["egpbarrier", "ch6-robust"],
        "acc-fault": ["ch6-nominal", "ft-egpbarrier", "ch6-ft-robust"],
    }
    options = {"dt": 0.05, "max_points": 60, "t_final": 4.0}
    plan = [quick["alpha_gains"], quick["acc_reference"], quick["dt"]]
    res = choices.sweep_claims(tmp_path, plan, methods, options, ch6.claims_of)
    assert {cid: [r.choice for r in rows] for cid, rows in res.items()} == {
        cid: [sw.label for sw in plan] for cid in ("R6.1", "R6.2")
    }
    for sw in plan:
        seen = []
        for i, value in enumerate(sw.values):
            _, df = choices.run_option(tmp_path, "acc", sw.option, value, methods, options)  # resumed
            assert len(df) == 5 and df["error"].isna().all()
            runs = choices.runs_from_table(df, "acc")
            for cid, fn, sc in (("R6.1", ch6.claim_r61, "acc"), ("R6.2", ch6.claim_r62, "acc-fault")):
                (row,) = [r for r in res[cid] if r.choice == sw.label]
                assert row.verdicts[i] == fn(runs[sc]).verdict, (sw.option, value, cid)
            tr = Trajectory.load(df[df["method"] == "egpbarrier"].iloc[0]["trajectory"])
            assert tr.meta["task"]["options"][sw.option] == value
            seen.append((float(np.median(np.diff(tr.t))), tr))
        if sw.option == "dt":
            assert [s[0] for s in seen] == pytest.approx(list(sw.values), rel=1e-9)
        else:  # the option changed the run (same x0; the gains move the logged levels, the reference u)
            a, b = seen[0][1], seen[1][1]
            assert np.array_equal(a.x[0], b.x[0])
            assert any(not np.allclose(a[c], b[c], equal_nan=True) for c in a.columns if c in b.columns)


#: the short robot runs of the fault-in-step tests (the onset at 1 s, the thesis x0)
_ROBOT_FAULT = {"robot-fault": ["ch6-nominal", "ft-egpbarrier", "ch6-ft-robust"]}
_SHORT = {"dt": 0.05, "max_points": 60, "t_final": 4.0}


def test_fault_bias_held_per_step_or_varying_within_it(tmp_path):
    """The fault-in-step choice (issue 29, R6.2/R6.4): each verdict is claim_r64 on the saved runs;
    'held' gives the plant the bias at the control instant for the whole step, 'varying' the mean
    of the bias at the midpoints of ch6.FAULT_SUBSTEPS sub-steps (closed form of the robot's
    0.2 (cos t, sin t)), from the onset on either way; the two runs differ."""
    from gpsafe.thesis import choices

    (sw,) = [s for s in choices.plan(True) if s.option == "fault_in_step"]
    assert sw.values == ("held", "varying") and sw.used == "held" and sw.methods == choices.FAULTED_METHODS
    assert sw.plants == ("acc", "robot")
    for cid in ("R6.2", "R6.4"):
        assert any(o.startswith(sw.label) for o in ch6.OPEN_CHOICES[cid]), cid
    plan = [choices.OptionSweep(sw.option, sw.values, sw.label, sw.used, ("robot",))]
    res = choices.sweep_claims(tmp_path, plan, _ROBOT_FAULT, _SHORT, ch6.claims_of)
    assert set(res) == {"R6.4"}
    (row,) = res["R6.4"]
    assert row.choice == sw.label and row.values == ["held", "varying"]
    onset, dt, n = ch6.robot_setup().fault_onset, _SHORT["dt"], ch6.FAULT_SUBSTEPS
    xs = {}
    for value, verdict in zip(sw.values, row.verdicts, strict=True):
        _, df = choices.run_option(tmp_path, "robot", sw.option, value, _ROBOT_FAULT, _SHORT)  # resumed
        assert len(df) == 3 and df["error"].isna().all()
        runs = choices.runs_from_table(df, "robot")
        assert ch6.claim_r64(runs["robot-fault"]).verdict == verdict
        tr = Trajectory.load(df[df["method"] == "ft-egpbarrier"].iloc[0]["trajectory"])
        assert tr.meta["task"]["options"].get(sw.option, "held") == value
        assert tr.meta["fault_substeps"] == (n if value == "varying" else 1)
        t = tr.t[:-1]
        times = t[:, None] + ((np.arange(n) + 0.5) * dt / n if value == "varying" else np.zeros(1))
        on = times >= onset - 1e-9 * dt
        expect = np.stack([(0.2 * np.cos(times) * on).mean(1), (0.2 * np.sin(times) * on).mean(1)], axis=1)
        got = _applied_minus_commanded(tr)
        assert np.abs(expect).max() > 0.1  # the fault acted
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-12 * 0.2)
        xs[value] = tr.x
    assert np.array_equal(xs["held"][0], xs["varying"][0])
    assert not np.allclose(xs["held"], xs["varying"], rtol=0, atol=1e-6)


def test_fault_substeps_are_converged():
    """ch6.FAULT_SUBSTEPS is converged (the 'varying' reading at the quick period 0.02 s, robot
    with the fault from 1 s, FT-EGPBarrier): against 4x as many sub-steps the states agree to
    1e-5 of each state's range, a hundredth of what holding the bias per step changes."""
    from gpsafe.thesis.ch6 import family

    opts = {**family.ALL_DEFAULTS, "dt": 0.02, "max_points": 60, "seed_jitter": 0.0}
    setup = family.setup_for("robot", opts)
    data = family.FAMILY.collect(setup, opts, 0)
    pol = family._policy("ft-egpbarrier", setup, data.gps, opts["alpha_gains"])

    def run(n: int) -> np.ndarray:
        fault = family.compiled_fault(setup, data.onset, opts["dt"], 1.0, within_step=n > 1)
        return family.run_episode(setup, pol, data.gps, data.x0, 4.0, opts["dt"], data.onset, fault, n).x

    held, chosen, finer = run(1), run(ch6.FAULT_SUBSTEPS), run(4 * ch6.FAULT_SUBSTEPS)
    scale = np.ptp(finer, axis=0)
    assert np.all(scale > 0)
    err = np.max(np.abs(chosen - finer) / scale)
    assert err < 1e-5
    assert np.max(np.abs(held - finer) / scale) > 100 * err


def test_clf_rate_sweep_comes_from_the_saved_runs(tmp_path):
    """The CLF rate ξ of R6.1/R6.2 (issue 29): full mode sweeps 0.5, 1, 2 on the ACC, quick mode
    1, 2 (run here); each verdict is the claim function on the saved runs, the rate reached
    the setup (the reference's CLF constraint) and changed the runs."""
    from gpsafe.thesis import choices
    from gpsafe.thesis.ch6 import family

    (quick,) = [s for s in choices.plan(True) if s.option == "clf_rate"]
    (sw,) = [s for s in choices.plan(False) if s.option == "clf_rate"]
    assert quick.values == (1.0, 2.0) and quick.label == sw.label and quick.used == sw.used
    assert sw.values == (0.5, 1.0, 2.0) and sw.used == ch6.CLF_RATE == 1.0 and sw.plants == ("acc",)
    for cid in ("R6.1", "R6.2"):
        assert any(o.startswith(sw.label) for o in ch6.OPEN_CHOICES[cid]), cid
    methods = {"acc": ["egpbarrier"], "acc-fault": ["ch6-nominal", "ft-egpbarrier", "ch6-ft-robust"]}
    sw = quick
    res = choices.sweep_claims(tmp_path, [sw], methods, _SHORT, ch6.claims_of)
    assert {cid: [r.values for r in rows] for cid, rows in res.items()} == {
        "R6.1": [["1", "2"]],
        "R6.2": [["1", "2"]],
    }
    us = []
    for i, value in enumerate(sw.values):
        _, df = choices.run_option(tmp_path, "acc", sw.option, value, methods, _SHORT)  # resumed
        assert len(df) == 4 and df["error"].isna().all()
        runs = choices.runs_from_table(df, "acc")
        assert res["R6.1"][0].verdicts[i] == ch6.claim_r61(runs["acc"]).verdict
        assert res["R6.2"][0].verdicts[i] == ch6.claim_r62(runs["acc-fault"]).verdict
        tr = Trajectory.load(df[df["method"] == "egpbarrier"].iloc[0]["trajectory"])
        assert tr.meta["task"]["options"].get(sw.option, ch6.CLF_RATE) == value
        assert family.setup_for("acc", {"clf_rate": value}).clf_rate == value
        us.append(tr["diag.u_ref"])  # the reference (GP-CLF program) the barrier filters
    assert not np.allclose(us[0], us[1])
