"""Campaigns certify the user's own controllers on the user's own scenario (issues 23, 25): the
library's scenario family (no thesis), three barriers of mixed relative degree, native and FMU
plants, errors as errors, report text from the scenario, bit-identical replay of a seed."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from dask.distributed import Client

from gpsafe.campaign import Campaign, ResultStore, certificates, run_campaign
from gpsafe.campaign.families import family_name
from gpsafe.campaign.scenarios import load_scenario
from gpsafe.cli import main
from gpsafe.sim import run_scenario

HERE = Path(__file__).resolve().parent
SC = f"{HERE / 'user_scenario.py'}:scenario"
FMU_SC = f"{HERE / 'user_scenario.py'}:fmu_scenario"
GOAL_SC, SC_AGAIN = (
    f"{HERE / 'user_scenario.py'}:goal_scenario",
    f"{HERE / 'user_scenario.py'}:scenario_again",
)
NOM, FT, BROKEN = (f"{HERE / 'user_scenario.py'}:{n}" for n in ("nominal", "fault_tolerant", "broken"))


@pytest.fixture(scope="module")
def client():
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as c:
        yield c


@pytest.fixture(scope="module")
def certified(tmp_path_factory, client):
    out = tmp_path_factory.mktemp("user-campaign")
    c = Campaign("mine", [SC], [NOM, FT], seeds=12, rho=0.3)
    with warnings.catch_warnings(record=True) as caught:  # the in-process workers' warnings too
        warnings.simplefilter("always")
        run = run_campaign(c, out, client=client, progress=False)
    CAUGHT[:] = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    return out, c, run


CAUGHT: list[warnings.WarningMessage] = []  # the RuntimeWarnings of the certified campaign


def test_the_scenario_family_serves_a_user_scenario():
    assert family_name(SC) == "scenario"
    sc = load_scenario(SC)
    assert {k: sc.nominal.relative_degree(h) for k, h in sc.safety.items()} == {
        "disc1": 2,
        "disc2": 2,
        "speed": 1,
    }


def test_user_filters_are_certified_and_refuted(certified):
    out, c, run = certified
    assert run.errors == 0 and run.ran == 24
    cert = {x.label: x for x in certificates(ResultStore(out).read(), c.rho)}
    # 0 violations in 12 runs: the 95 % Clopper-Pearson upper bound 1 - 0.025^(1/12) = 0.265 < 0.3
    assert cert["fault_tolerant"].violations == 0 and cert["fault_tolerant"].verdict == "certified"
    assert cert["fault_tolerant"].interval[1] == pytest.approx(1 - 0.025 ** (1 / 12), rel=1e-9)
    assert cert["nominal"].violations >= 8 and cert["nominal"].verdict == "refuted"


def test_a_campaign_from_rest_prints_no_singular_step_warning(certified):
    """Every run starts at rest, where the speed limit 1.5² − v² is singular (b = −2v = 0) but at its
    maximum: the constraint holds whatever the input, so no run warns of it (each one did)."""
    assert [str(w.message) for w in CAUGHT if "singular" in str(w.message)] == []


def test_rows_hold_every_barrier_and_the_report_speaks_of_the_scenario(certified):
    out, _, _ = certified
    import pyarrow.parquet as pq

    df = pq.read_table(out / "rows").to_pandas()
    met = [json.loads(m) if isinstance(m, str) else m for m in df["metrics"]]
    # native plant, compiled filters, a constant bias: every task ran the C++ episode (engine="auto")
    assert all(m["native"] == 1.0 for m in met)
    for m, vio, mh in zip(met, df["violation"], df["min_h_true"], strict=True):
        per = {k: m[f"min_h.{k}"] for k in ("disc1", "disc2", "speed")}
        assert mh == pytest.approx(min(per.values()))
        assert bool(vio) == any(m[f"violated.{k}"] for k in per)
    text = (out / "report.md").read_text()
    assert load_scenario(SC).seed_text() in text
    assert "a row's `metrics.native` says which" in text  # the engine rule of the runs
    # per-function rates beside the any-function certificate, recomputed from the rows
    section = text[text.index("## Per safety function") :]
    for (label, name), n in _per_function_counts(df, met).items():
        assert f"| {label} | defaults | {name} | 12 | {n} |" in section
    for thesis_word in ("ACC", "robot position", "acc_reference", "u_ref_clip"):
        assert thesis_word not in text
    json.loads((out / "certificates.json").read_text(), parse_constant=lambda s: pytest.fail(f"bare {s}"))


def _per_function_counts(df, met):
    out = {}
    for label, m in zip(df["label"], met, strict=True):
        for k in ("disc1", "disc2", "speed"):
            out[(label, k)] = out.get((label, k), 0) + int(m[f"violated.{k}"])
    return out


def test_a_seed_replays_bit_identically():
    sc = load_scenario(SC)
    from gpsafe.campaign.scenarios import SCENARIO_FAMILY

    ctrl = SCENARIO_FAMILY.controller(SC, sc, FT, None)
    a, oa = run_scenario(sc, ctrl, 5)
    b, ob = run_scenario(sc, ctrl, 5)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u_cmd, b.u_cmd, equal_nan=True)
    assert oa.min_h == ob.min_h
    at = run_scenario(
        sc, ctrl, 5, draw=sc.draw_at(sc.draw(5).values, seed=5, noise_seed=sc.draw(5).noise_seed)
    )[0]
    assert np.array_equal(a.x, at.x)  # the point of the space is the run


def test_the_fmu_plant_gives_the_native_outcome_where_they_agree():
    """The FMU of the true plant (damping fixed at 0) against the native plant at c = 0."""
    native, fmu = load_scenario(SC), load_scenario(FMU_SC)
    from gpsafe.campaign.scenarios import SCENARIO_FAMILY

    ctrl = SCENARIO_FAMILY.controller(SC, native, FT, None)
    for seed in (0, 1):
        v = {**native.draw(seed).values, "c": 0.0}
        _, oa = run_scenario(native, ctrl, seed, draw=native.draw_at(v, seed=seed))
        _, ob = run_scenario(fmu, ctrl, seed, draw=fmu.draw_at(v, seed=seed))
        assert oa.violated == ob.violated
        for k in oa.min_h:
            assert ob.min_h[k] == pytest.approx(oa.min_h[k], abs=1e-6 * oa.extra["scale"][k])


def test_the_filter_is_certified_on_the_fmu_plant(tmp_path, client):
    """The same three barriers certified on the FMU of the true plant (the campaign path, not only
    one run): 0 violations in 4 runs, upper bound 1 - 0.025^(1/4) = 0.60 < 0.7."""
    c = Campaign("mine-fmu", [FMU_SC], [FT], seeds=4, rho=0.7)
    run = run_campaign(c, tmp_path, client=client, progress=False)
    assert run.errors == 0 and run.ran == 4
    (cert,) = certificates(ResultStore(tmp_path).read(), c.rho)
    assert cert.violations == 0 and cert.verdict == "certified"
    assert cert.interval[1] == pytest.approx(1 - 0.025 ** (1 / 4), rel=1e-9)
    section = (tmp_path / "report.md").read_text().split("## Per safety function")[1]
    for name in ("disc1", "disc2", "speed"):
        assert f"| robot-fmu | fault_tolerant | defaults | {name} | 4 | 0 |" in section


def _certificate_rows(text):
    table = text.split("| scenario | method |")[1].split("\n\n")[0]
    return [ln for ln in table.splitlines()[2:] if ln.startswith("|")]


def test_the_report_names_the_scenario_and_says_it_has_no_goal(certified):
    out, _, _ = certified
    text = (out / "report.md").read_text()
    header = text[text.index("| scenario | method |") :].splitlines()[0]
    assert "reached target" not in header and "time to target" not in header  # no goal: no columns
    rows = _certificate_rows(text)
    assert len(rows) == 2 and all(r.startswith("| robot | ") for r in rows)  # the name, not the path
    assert all(len(r.split("|")) == len(header.split("|")) for r in rows)
    assert "user_scenario.py:scenario" not in text.split("## Options")[0].split("## Errors")[0]
    certs = json.loads((out / "certificates.json").read_text())
    assert {x["scenario"] for x in certs} == {SC}  # the JSON keeps the factory spec


def test_a_goal_is_reported_where_the_scenario_has_one(tmp_path, client):
    import user_scenario as us

    c = Campaign("goals", [SC, GOAL_SC], [FT], seeds=3, rho=0.9)
    run_campaign(c, tmp_path, client=client, progress=False)
    rows = _certificate_rows((tmp_path / "report.md").read_text())
    by_name = {r.split("|")[1].strip(): [x.strip() for x in r.split("|")[1:-1]] for r in rows}
    assert set(by_name) == {"robot", "robot-goal"}
    header = [x.strip() for x in (tmp_path / "report.md").read_text().split("| scenario | method |")[1]
              .splitlines()[0].split("|")[:-1]]  # fmt: skip
    col = ["scenario", "method", *header].index("reached target")
    assert by_name["robot"][col] == "no goal" and by_name["robot"][col + 1] == "—"
    # the fraction reached, against the goal predicate on runs replayed here
    sc = load_scenario(GOAL_SC)
    from gpsafe.campaign.scenarios import SCENARIO_FAMILY

    ctrl = SCENARIO_FAMILY.controller(GOAL_SC, sc, FT, None)
    hits = [us.reached_goal(run_scenario(sc, ctrl, s)[0]) for s in range(3)]
    cert = {x.scenario: x for x in certificates(ResultStore(tmp_path).read(), c.rho)}
    assert 0 < sum(hits) < 3  # the goal tells runs apart
    assert cert[GOAL_SC].reached == pytest.approx(sum(hits) / 3)
    assert by_name["robot-goal"][col] == f"{sum(hits) / 3:.3g}"


def test_two_scenarios_of_one_name_keep_their_specs_apart():
    from gpsafe.campaign.report import scenario_names

    assert scenario_names(Campaign("x", [SC, FMU_SC], [FT], seeds=1)) == {SC: "robot", FMU_SC: "robot-fmu"}
    assert scenario_names(Campaign("x", [SC, SC_AGAIN], [FT], seeds=1)) == {SC: SC, SC_AGAIN: SC_AGAIN}


def test_failing_tasks_are_errors_not_results(tmp_path, client):
    c = Campaign("broken", [SC], [BROKEN, FT], seeds=2, rho=0.5)
    run = run_campaign(c, tmp_path, client=client, progress=False)
    assert run.errors == 2
    cert = {x.label: x for x in certificates(ResultStore(tmp_path).read(), c.rho)}
    assert cert["broken"].verdict == "error" and cert["fault_tolerant"].verdict != "error"
    assert "fails on purpose" in (tmp_path / "report.md").read_text()
    argv = ["campaign", str(tmp_path), "--name", "broken", "--scenarios", SC, "--methods", BROKEN, FT]
    assert main([*argv, "--seeds", "2", "--rho", "0.5", "--report-only"]) != 0


def test_the_cli_run_of_failing_tasks_exits_non_zero(tmp_path, client, capsys):
    """Not only the report of an earlier run: ``gpsafe campaign`` running the failing tasks
    itself (on the test's in-process scheduler) exits 1, the cell's verdict is ``error``."""
    argv = ["campaign", str(tmp_path), "--name", "broken-cli", "--scenarios", SC, "--methods", BROKEN]
    argv += ["--seeds", "2", "--rho", "0.5", "--scheduler", client.scheduler.address, "--no-progress"]
    assert main(argv) == 1
    assert (
        "2 task(s) failed with ValueError; first: ValueError: this controller factory fails on purpose"
        in (capsys.readouterr().err)
    )
    (cert,) = json.loads((tmp_path / "certificates.json").read_text())
    assert cert["verdict"] == "error" and cert["errors"] == 2 and cert["runs"] == 0


def test_bad_scenarios_and_controllers_are_refused_at_definition():
    with pytest.raises(ValueError, match="name the controllers"):
        Campaign("x", [SC], None, seeds=1)
    with pytest.raises(ValueError, match="no callable 'nope'"):
        Campaign("x", [SC], [f"{HERE / 'user_scenario.py'}:nope"], seeds=1)
    sc = load_scenario(SC)
    with pytest.raises(ValueError, match="outside its range"):
        sc.draw_at({**sc.draw(0).values, "bias": 1.0})
    assert math.isfinite(sc.draw(0).fault.onset)


def test_a_fault_drawn_from_the_space_marks_the_scenario_faulted():
    """The Chapter 6 ACC's fault comes from its space (realise), not from ``fault=``: its rows are a
    faulted scenario's, as one with ``fault=`` given."""
    from gpsafe.campaign.scenarios import SCENARIO_FAMILY as fam

    spec = "gpsafe.thesis.ch6.scenario:acc_scenario"
    assert fam.scenario_info(spec) == (spec, True)
