"""The Chapter 4 family on the campaign engine: its rows are the chapter's own pipeline's numbers
(same seed and options; C++ episodes vs the Python loop), its seed study equals the sequential
one, its open-choice sweep verdicts follow from the saved runs, and bad options are refused.
Short horizon (10 s at 20 Hz): the mechanism, not the thesis numbers."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gpsafe.sim import Trajectory
from gpsafe.thesis import RunConfig
from gpsafe.thesis.ch4 import runs as ch4

pytest.importorskip("dask.distributed")
pytest.importorskip("pyarrow")

from gpsafe.campaign import Campaign, run_campaign
from gpsafe.campaign.report import campaign_table
from gpsafe.thesis.ch4 import family as fam
from gpsafe.thesis.choices import OptionSweep, local_client, run_option

SHORT = {"t_final": 10.0, "dt": 0.05, "max_points": 60}
U_MAX = 0.3 * 1650 * 9.81  # acc_ch4: u in ±0.3 m g [N] (checked below)
TOL = 1e-6  # the level tolerance of the claims (report.LEVEL_RTOL), by hand below


def _outcome(b: np.ndarray) -> str:
    b = b[np.isfinite(b)]
    if b.min() < -TOL * np.abs(b).max():
        return "negative"
    return "touches" if b.min() <= 0 else "positive"


def _levels(tr: Trajectory) -> str:
    outs = {_outcome(tr.diag(f"beta_{i}")[:-1]) for i in (0, 1)}
    return "negative" if "negative" in outs else "touches" if "touches" in outs else "positive"


def _word(holds: bool, touches: bool) -> str:
    return "touches" if holds and touches else ("holds" if holds else "does not hold")


def test_defaults_are_the_quick_run_and_bad_options_are_refused():
    defaults = {k: o.default for k, o in fam.FAMILY.options.items()}
    quick = ch4.settings(RunConfig("unused", quick=True))
    assert fam.settings_of(defaults) == quick  # a seed-0 task without jitter is the main quick run
    assert fam.options_of(quick) == {k: v for k, v in defaults.items() if k in fam.options_of(quick)}
    assert set(fam.FAMILY.default_methods("ch4-acc-fault")) <= set(fam.METHODS)
    bad = [
        ({"bias_unit": -0.1}, "bias_unit"),
        ({"gains": [1.0, 0.5]}, "gains"),
        ({"xi": "fast"}, "xi"),
        ({"detection_delay": -1.0}, "detection_delay"),
        ({"hyperparameters": {"linear_h": {}}}, "hyperparameters"),
        ({"alpha_gains": [1, 1]}, "alpha_gains"),  # a Chapter 6 option
    ]
    for opts, word in bad:
        with pytest.raises(ValueError, match=word):
            Campaign("bad", ["ch4-acc"], seeds=1, options=opts)
    with pytest.raises(ValueError, match="cubic"):
        Campaign("bad", ["ch4-acc"], ["gp-clf-hocbf-qp-cubic"], seeds=1)
    with pytest.raises(ValueError, match="ch4-robot"):
        Campaign("bad", ["ch4-robot"], seeds=1)
    with pytest.raises(ValueError, match="one family"):
        Campaign("bad", ["ch4-acc", "acc"], seeds=1)


@pytest.fixture(scope="module")
def client():
    with local_client() as c:
        yield c


@pytest.fixture(scope="module")
def pair(tmp_path_factory, client):
    """Seed 0 without jitter: ch4's own pass (Python loop, native plant) and the campaign's rows."""
    from gpsafe.sim.native import NativePlant
    from gpsafe.systems.plants import acc_ch4

    out = tmp_path_factory.mktemp("ch4_family")
    opts = {**SHORT, "seed_jitter": 0.0}
    methods = {sc: fam.FAMILY.default_methods(sc) for sc in fam.SCENARIOS}
    c = Campaign("ch4-pair", list(fam.SCENARIOS), methods, seeds=[0], options=opts)
    run_campaign(c, out / "campaign", client=client, trajectory_fraction=1.0, report=False)
    df = campaign_table(out / "campaign", c)
    models = acc_ch4()
    s = fam.settings_of({**{k: o.default for k, o in fam.FAMILY.options.items()}, **SHORT})
    config = RunConfig(out, quick=True, plant="native", progress=False)
    runner = ch4._Runner(models, NativePlant(models.true), s, config, out)
    trajs, info = ch4._experiment(models, runner, s, seed=0, x0=models.x0, onset=s.t_F, save=False)
    for kind, method in ch4.BASELINES.items():  # the no-fault baseline runs of ch4.run
        trajs[f"{kind}_x0"] = runner.sim(ch4.build(method, "linear", models, info["gps"], s), models.x0)
    return s, df, trajs, info


def test_rows_are_the_chapter_pipeline_numbers(pair):
    from gpsafe.systems.plants import acc_ch4

    """Every row (min β0, β1, min true h, mean margin, level outcome) equals ch4's run of the same
    seed: to 1e-4 of the level's scale (the C++ episode holds the bias from the first control
    instant ≥ t_F, the Python loop from t_F itself)."""
    s, df, trajs, _ = pair
    assert len(df) == sum(len(fam.FAMILY.default_methods(sc)) for sc in fam.SCENARIOS)
    assert df["error"].isna().all()
    for _, row in df.iterrows():
        name = fam.run_name(row["scenario"], row["method"])
        py = ch4.summarize(trajs[name])
        got = row["metrics"] if isinstance(row["metrics"], dict) else json.loads(row["metrics"])
        for i in (0, 1):
            scale = py[f"max_abs_beta_{i}"]
            assert got[f"min_beta_{i}"] == pytest.approx(py[f"min_beta_{i}"], abs=1e-4 * scale), name
        assert row["min_h_true"] == pytest.approx(py["min_h_true"], abs=1e-4 * py["max_abs_beta_0"]), name
        assert row["mean_margin"] == pytest.approx(py["mean_margin"], rel=1e-4), name
        assert row["min_beta"] == min(got["min_beta_0"], got["min_beta_1"])
        assert bool(row["violation"]) == (row["min_beta"] < 0)
        tr = Trajectory.load(row["trajectory"])
        assert _levels(tr) == py["levels"], name
        mult = fam.SCENARIOS[row["scenario"]][1]
        applied = tr["u.force"][:-1] - tr["u_cmd.force"][:-1]
        t = tr.t[:-1]
        on = t >= s.t_F
        S = 0.1 * U_MAX  # bias unit 0.1 u_max
        assert S == pytest.approx(ch4.bias_unit(acc_ch4(), s), rel=1e-12)
        assert np.allclose(applied[on], mult * S * np.abs(np.sin(t[on])), rtol=1e-9, atol=1e-6 * S), name
        assert np.all(applied[~on] == 0.0), name
    # the data and fits are the chapter's: same training-set size
    assert set(df["n_train"]) == {pair[3]["linear"]["n_data"]}


def test_seed_study_on_the_engine_equals_the_sequential_one(pair, tmp_path, client, monkeypatch):
    """``--seeds 2``: the engine's counts per method and scenario are the sequential loop's."""
    from gpsafe.campaign import report
    from gpsafe.sim.native import NativePlant
    from gpsafe.systems.plants import acc_ch4

    monkeypatch.setattr(report, "figures", lambda *a, **k: [])  # the campaign's own figures: CI time

    _, _, _, info = pair
    # 24 s at 5 Hz: long enough for the nominal filters to reach the boundary (violations to count)
    s = fam.settings_of({**{k: o.default for k, o in fam.FAMILY.options.items()}, "t_final": 24.0, "dt": 0.2})
    config = RunConfig(tmp_path, quick=True, plant="native", seeds=2, progress=False)
    hyper = ch4.main_hyper(info)
    got = fam.seed_stats(config, s, hyper, client=client)
    models = acc_ch4()
    runner = ch4._Runner(models, NativePlant(models.true), s, config, tmp_path)
    want = ch4._seeds(models, runner, s, info, config)
    assert [(x.method, x.scenario, x.runs) for x in got] == [(x.method, x.scenario, 2) for x in want]
    assert [x.violations for x in got] == [x.violations for x in want]
    assert sum(x.violations for x in got) > 0  # some run has a negative level: the count is not empty
    from gpsafe.campaign import ResultStore

    df = ResultStore(tmp_path / "ch4" / "campaign").read()
    assert sorted(set(df["seed"])) == [1, 2] and df["error"].isna().all()
    for seed in (1, 2):
        x0, onset = ch4.seed_variation(models, s, seed)
        rows = df[df["seed"] == seed]
        assert np.allclose(np.stack(rows["x0"].to_list()), x0)
        faulted = rows[rows["scenario"] != "ch4-acc"]
        assert np.allclose(faulted["fault_onset"], onset)
        assert json_hyper(rows.iloc[0]["options"]) == fam._hyperparameters(hyper)


def json_hyper(options: str) -> dict:
    return json.loads(options)["hyperparameters"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch4_open_choices")
    L = ch4.CHOICE_LABELS
    plan = [
        OptionSweep("bias_unit", (0.1, 0.2), L["bias_unit"], 0.1, ("acc",)),
        OptionSweep("detection_delay", (0.0, 2.0), L["detection_delay"], 0.0, ("acc",)),
    ]
    s = fam.settings_of({**{k: o.default for k, o in fam.FAMILY.options.items()}, **SHORT})
    mp = pytest.MonkeyPatch()
    mp.setattr(fam, "plan", lambda quick: plan)
    res = fam.open_choice_sweeps(out, True, s)
    mp.undo()
    return out, plan, s, res


def test_sweep_verdicts_come_from_the_saved_runs(sweep):
    out, plan, s, res = sweep
    assert set(res) == {"R4.2", "R4.3"}  # R4.1 reads neither choice: its runs were not made
    (d42_bias, d42_delay) = res["R4.2"]
    (d43, d43_noft) = res["R4.3"]
    assert d42_bias.choice == d43.choice == plan[0].label and d43.counts and not d43_noft.counts
    assert d42_delay.choice == plan[1].label and d42_bias.values == ["0.1", "0.2"] and d42_bias.used == "0.1"
    options = {**fam.options_of(s)}
    for sw, rows in ((plan[0], (d42_bias, d43, d43_noft)), (plan[1], (d42_delay,))):
        methods = {}
        for cid in fam.SWEPT_FOR[sw.option]:
            for sc, ms in fam._claim_methods()[cid].items():
                methods.setdefault(sc, []).extend(ms)
        for i, value in enumerate(sw.values):
            _, df = run_option(out, "acc", sw.option, value, methods, options, scenarios_of=fam.scenarios_of)
            assert df["error"].isna().all() and len(df) == sum(len(m) for m in methods.values())  # resumed
            tr = {
                fam.run_name(r["scenario"], r["method"]): Trajectory.load(r["trajectory"])
                for _, r in df.iterrows()
            }
            for t in tr.values():
                assert t.meta["task"]["options"][sw.option] == value and t.t[-1] == pytest.approx(10.0)
            S = (value if sw.option == "bias_unit" else 0.1) * U_MAX
            ft = tr["ft_linear"]
            k = ft.t[:-1] >= s.t_F
            applied = ft["u.force"][:-1] - ft["u_cmd.force"][:-1]
            assert np.allclose(applied[k], S * np.abs(np.sin(ft.t[:-1][k])), atol=1e-6 * S)
            detect = s.t_F + (value if sw.option == "detection_delay" else 0.0)
            active = ft.diag("fault_active")[:-1]
            assert np.all(active[ft.t[:-1] >= detect + 1e-9] == 1) and np.all(
                active[ft.t[:-1] < detect - 1e-9] == 0
            )
            outs = {_levels(tr[f"ft_{f}"]) for f in ch4.FORMS}
            assert rows[0].verdicts[i] == _word("negative" not in outs, "touches" in outs)
            for kind, row in zip(("base", "noft"), rows[1:], strict=False):
                full, half = _levels(tr[f"{kind}_full"]), _levels(tr[f"{kind}_half"])
                holds = full == "negative" and half != "negative"
                assert row.verdicts[i] == _word(holds, holds and half == "touches")
                h = tr[f"{kind}_half"]
                ah = h["u.force"][:-1] - h["u_cmd.force"][:-1]
                assert np.allclose(ah[k], 0.5 * S * np.abs(np.sin(h.t[:-1][k])), atol=1e-6 * S)
    # the option reached the runs (same data seed, same x0; the fault margin starts 2 s later)
    ft = {"ch4-acc-fault": ["ft-gp-clf-hocbf-qp-linear"]}
    a, b = (
        run_option(out, "acc", "detection_delay", v, ft, options, scenarios_of=fam.scenarios_of)
        for v in (0.0, 2.0)
    )
    ta, tb = (Trajectory.load(x[1].iloc[0]["trajectory"]) for x in (a, b))
    assert np.array_equal(ta.x[0], tb.x[0])  # (far from the boundary the late detection moves no input)
    assert not np.array_equal(ta.diag("h.fault_margin")[:-1], tb.diag("h.fault_margin")[:-1])


def test_policy_compiled_on_one_seed_serves_another():
    """The compiled policy reads the seed's GPs (hyperparameters included) at run time: a policy
    built on seed 0's fits, run with seed 1's (own likelihood fit), equals a fresh build on them."""
    from gpsafe.campaign import pipeline
    from gpsafe.sim.episode import run_native_episode

    opts = {**{k: o.default for k, o in fam.FAMILY.options.items()}, **SHORT}
    setup = fam.FAMILY.setup("acc", opts)
    d0, d1 = fam.FAMILY.collect(setup, opts, 0), fam.FAMILY.collect(setup, opts, 1)
    assert ch4._hyper(d0.gps["sqrt_h"]) != ch4._hyper(d1.gps["sqrt_h"])
    for method in ("ft-gp-clf-hocbf-qp-sqrt", "gp-adp-ref38"):
        reg, form = fam.METHODS[method]
        reused = pipeline.compile_policy(ch4.build(reg, form, setup.models, d0.gps, setup.s, 0.3), d0.gps)
        fresh = ch4.build(reg, form, setup.models, d1.gps, setup.s, d1.onset)
        plant = pipeline.native_plant("ch4-acc", setup.models.true)
        fault = pipeline.fault_function("ch4_acc", 1, fam._unit_bias, d1.onset, SHORT["dt"], setup.S)
        want = run_native_episode(
            plant, t_final=10.0, dt=SHORT["dt"], x0=d1.x0, fault=fault, **fresh.native_episode_args()
        )
        got = pipeline.run_episode(plant, reused, d1.gps, d1.x0, 10.0, SHORT["dt"], d1.onset, fault)
        np.testing.assert_array_equal(got.x, want.x)
        np.testing.assert_array_equal(got.u_command, want.u_command)
    assert dataclasses.asdict(setup.s)["t_final"] == 10.0  # the options reached the settings
