"""The engine on real (small) LocalClusters: same table on 1 and 2 workers; a run killed with
SIGKILL and resumed gives the uninterrupted run's table, with no duplicate; report and figures."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gpsafe.campaign import Campaign, ResultStore, run_campaign
from gpsafe.campaign.store import deterministic_columns

SEEDS = 3
METHODS = ["ch6-nominal", "ft-egpbarrier"]  # in both scenarios (FT terms never on without a fault)
OPTIONS = {"t_final": 4.0, "dt": 0.05, "max_points": 100}
CLI_ARGS = [
    "--name",
    "small",
    "--scenarios",
    "acc",
    "acc-fault",
    "--methods",
    "ch6-nominal",
    "ft-egpbarrier",
    "--seeds",
    str(SEEDS),
    "--set",
    "t_final=4.0",
    "--set",
    "dt=0.05",
    "--set",
    "max_points=100",
    "--no-progress",
]


def small() -> Campaign:
    return Campaign("small", ["acc", "acc-fault"], METHODS, seeds=SEEDS, options=OPTIONS)


def table(out):
    df = ResultStore(out).read()
    return df[deterministic_columns(df.columns)].sort_values("key").reset_index(drop=True)


def _plain(v):
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, float) and np.isnan(v):
        return "nan"
    return v


def assert_same_tables(a, b):
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b)
    for col in a.columns:
        assert [_plain(v) for v in a[col]] == [_plain(v) for v in b[col]], col


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory):
    out = tmp_path_factory.mktemp("two")
    run = run_campaign(small(), out, n_workers=2)
    return out, run


def test_one_worker_and_two_workers_give_the_same_table(two_workers, tmp_path):
    out2, run2 = two_workers
    assert run2.workers == 2 and run2.ran == len(small().tasks()) and run2.errors == 0
    run1 = run_campaign(small(), tmp_path, n_workers=1, report=False)
    assert run1.workers == 1
    a, b = table(tmp_path), table(out2)
    assert len(a) == len(small().tasks())
    assert_same_tables(a, b)
    # the rows are real: every seed its own run (in 4 s the ACC's fault, onset 5 ± 0.5 s, has not
    # acted and no barrier is active, so the methods agree within a seed), the two workers shared the work
    df = ResultStore(out2).read()
    per_seed = df.groupby("seed")["min_h_true"]
    assert df["seed"].nunique() == SEEDS and per_seed.first().nunique() == SEEDS
    assert (per_seed.max() - per_seed.min()).max() <= 1e-9 * df["min_h_true"].abs().max()
    assert ResultStore(out2).read()["worker"].nunique() == 2
    # a rerun has nothing to do
    again = run_campaign(small(), out2, n_workers=1, report=False)
    assert again.ran == 0 and again.skipped == len(small().tasks())


def test_report_and_certificates(two_workers):
    out, _ = two_workers
    text = (out / "report.md").read_text()
    assert "| acc-fault | FT-EGPBarrier |" in text and "95 % interval" in text
    certs = json.loads((out / "certificates.json").read_text())
    assert {(c["scenario"], c["method"]) for c in certs} == {
        (sc, m) for sc in ("acc", "acc-fault") for m in METHODS
    }
    for c in certs:
        assert c["runs"] == SEEDS and c["interval"][0] <= c["rate"] <= c["interval"][1]
        assert c["verdict"] in ("certified", "refuted", "undecided")
    for name in ("violation_rate.png", "min_h.png", "conservativeness.png"):
        assert (out / name).stat().st_size > 1000


def _cli(out, **kw):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "gpsafe.cli", "campaign", str(out), *CLI_ARGS, "--workers", "1"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_sigkill_and_resume_equals_an_uninterrupted_run(two_workers, tmp_path):
    ref, _ = two_workers  # uninterrupted, 2 workers, through the API
    killed = tmp_path / "killed"
    proc = _cli(killed, start_new_session=True)  # its own process group: the cluster dies with it
    rows = killed / "rows"
    deadline = time.time() + 240
    try:
        while time.time() < deadline and proc.poll() is None:
            if rows.is_dir() and any(rows.glob("part-*.parquet")):
                break
            time.sleep(0.01)
        assert proc.poll() is None, "the campaign finished before it could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    n_groups = len(small().groups())
    at_kill = ResultStore(killed).files()
    assert 1 <= len(at_kill) < n_groups
    kept = {p.name: p.read_bytes() for p in at_kill}
    done_before = len(ResultStore(killed).finished_keys())
    # resume
    p = _cli(killed)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err[-3000:]
    assert f"{done_before} already done" in out
    for name, data in kept.items():  # rows written before the kill are untouched
        assert (killed / "rows" / name).read_bytes() == data
    assert ResultStore(killed).duplicates() == 0
    a, b = table(killed), table(ref)
    assert len(a) == len(small().tasks()) == len(b)
    assert_same_tables(a, b)
    assert not list((killed / "rows").glob(".part-*"))


def test_sequential_mode_stops_a_decided_cell_and_sampled_trajectories_are_the_rows(tmp_path):
    """--sequential: a cell stops being submitted once its 95 % interval lies wholly on one side of
    rho (here rho = 0.9: three safe runs decide it), the seeds left are counted as stopped early;
    trajectories sampled at fraction 1 are saved per task and give the row's own min h."""
    from gpsafe.campaign.certify import verdict
    from gpsafe.sim import Trajectory

    seeds = 8
    c = Campaign("seq", ["acc"], ["ft-egpbarrier"], seeds=seeds, options=OPTIONS, rho=0.9)
    run = run_campaign(c, tmp_path, n_workers=1, sequential=True, trajectory_fraction=1.0, report=False)
    df = ResultStore(tmp_path).read()
    n, k = len(df), int(df["violation"].sum())
    assert run.ran == n and run.stopped_early == seeds - n > 0
    assert verdict(k, n, 0.9) != "undecided"
    # the seeds that ran are the first ones in submission order (never a later seed instead)
    assert sorted(df["seed"]) == list(range(n))
    for _, row in df.iterrows():
        traj = Trajectory.load(row["trajectory"])
        assert float(np.min(traj[traj.group("true")[0]])) == pytest.approx(row["min_h_true"], rel=1e-12)


def test_resume_reruns_a_row_file_whose_bytes_changed(two_workers, tmp_path):
    """8 bytes flipped inside a row file's ``min_h_true`` values: the rerun does not read them as
    data — it moves the file to rows/corrupt/, runs its tasks again, says so, and the table equals
    the uninterrupted run's."""
    import shutil

    from row_damage import flip_column_bytes

    ref, _ = two_workers
    out = tmp_path / "corrupted"
    shutil.copytree(ref / "rows", out / "rows")
    shutil.copy(ref / "campaign.json", out / "campaign.json")
    victim = ResultStore(out).files()[0]
    n_rows = len(pq_keys(victim))
    flip_column_bytes(victim, "min_h_true")
    run = run_campaign(small(), out, n_workers=1)
    assert [name for name, _ in run.corrupt] == [victim.name]
    assert run.ran == n_rows and run.skipped == len(small().tasks()) - n_rows and run.errors == 0
    assert (out / "rows" / "corrupt" / victim.name).exists()
    assert f"row file `{victim.name}` failed its checks" in (out / "report.md").read_text()
    assert_same_tables(table(out), table(ref))


def pq_keys(path):
    import pyarrow.parquet as pq

    return pq.read_table(path, columns=["key"]).column("key").to_pylist()
