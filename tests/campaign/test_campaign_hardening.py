"""Bad campaign definitions refused when the campaign is defined, with a message naming the
argument (issue 24): seeds, repeated scenarios/methods, a scenario without a method, workers."""

from __future__ import annotations

import numpy as np
import pytest

from gpsafe.campaign import Campaign

M = ["ch6-nominal"]


@pytest.mark.parametrize(
    ("seeds", "match"),
    [
        ([0, 1.5], r"seeds\[1\] must be an integer, got 1\.5"),
        ("12", r"seeds must be a count or a list of integers, got the string '12'"),
        (2.5, r"seeds \(a count\) must be an integer, got 2\.5"),
        (float("nan"), r"seeds \(a count\) must be an integer, got nan"),
        ([0, float("nan")], r"seeds\[1\] must be an integer"),
        ([0, 2**63], r"seeds\[1\] must be in \[0, 2147483647\], got 9223372036854775808"),
        ([-1], r"seeds\[0\] must be in \[0, "),
        ([True], r"seeds\[0\] must be an integer, got True"),
        ([], r"seeds must not be empty"),
        (0, r"seeds must be >= 1, got 0"),
        ([3, 1, 3], r"seeds: 3 given more than once"),
    ],
)
def test_seeds_are_validated_once_at_definition(seeds, match):
    with pytest.raises(ValueError, match=match):
        Campaign("bad", ["acc"], M, seeds=seeds)


def test_numpy_integer_seeds_are_integers():
    c = Campaign("ok", ["acc"], M, seeds=np.int64(3))
    assert c.seeds == [0, 1, 2] and all(type(s) is int for s in c.seeds)
    c = Campaign("ok", ["acc"], M, seeds=np.arange(2, 5))
    assert c.seeds == [2, 3, 4] and all(type(s) is int for s in c.seeds)
    assert len(c.tasks()) == 3


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(scenarios=["acc", "acc-fault", "acc"]), r"scenarios: 'acc' given more than once"),
        (dict(scenarios="acc"), r"scenarios must be a list of scenario names, got the string 'acc'"),
        (
            dict(methods=["ch6-nominal", "ch6-nominal"]),
            r"methods of scenario 'acc': 'ch6-nominal' given more",
        ),
        (dict(methods="ch6-nominal"), r"methods must be a list of method names, got the string"),
        (dict(methods={"acc": M}), r"scenario 'acc-fault' has no method"),
        (dict(methods={"acc": M, "acc-fault": []}), r"scenario 'acc-fault' has no method"),
        (
            dict(methods={"acc": M, "acc-fault": M, "robot": M}),
            r"methods names scenario\(s\) not in the campaign: 'robot'",
        ),
    ],
)
def test_repeats_and_missing_methods_are_refused(kw, match):
    kw = {"scenarios": ["acc", "acc-fault"], "methods": M, **kw}
    with pytest.raises(ValueError, match=match):
        Campaign("bad", seeds=2, **kw)


def test_every_task_once():
    """The independent count: scenarios x methods x seeds distinct keys (the duplicate run was 4x)."""
    c = Campaign("ok", ["acc", "acc-fault"], ["ch6-nominal", "ft-egpbarrier"], seeds=3)
    keys = [t["key"] for t in c.tasks()]
    assert len(keys) == len(set(keys)) == 2 * 2 * 3


@pytest.mark.parametrize("n", [-1, 0, 1.5, "2", True])
def test_workers_must_be_a_positive_integer(n, tmp_path):
    from gpsafe.campaign import run_campaign

    with pytest.raises(ValueError, match=r"n_workers must be an integer >= 1"):
        run_campaign(Campaign("w", ["acc"], M, seeds=1), tmp_path, n_workers=n)


@pytest.mark.parametrize("n", ["-1", "0", "two"])
def test_cli_workers_must_be_a_positive_integer(n, tmp_path, capsys):
    from gpsafe.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["campaign", str(tmp_path), "--workers", n])
    assert exc.value.code == 2
    assert "--workers: needs an integer >= 1" in capsys.readouterr().err


def test_a_scheduler_without_workers_times_out_with_a_clear_message(tmp_path):
    """A scheduler no worker joins (by address or a client): a RuntimeError after the timeout."""
    import time

    from dask.distributed import Client, LocalCluster

    from gpsafe.campaign import run_campaign

    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        t0 = time.perf_counter()
        with pytest.raises(RuntimeError, match=r"no Dask worker joined the scheduler .* within 1 s"):
            run_campaign(
                Campaign("w", ["acc"], M, seeds=1),
                tmp_path / "a",
                scheduler=cluster.scheduler_address,
                worker_timeout=1,
            )
        assert time.perf_counter() - t0 < 30
        with Client(cluster) as client, pytest.raises(RuntimeError, match=r"no Dask worker joined"):
            run_campaign(
                Campaign("w", ["acc"], M, seeds=1), tmp_path / "b", client=client, worker_timeout=0.5
            )
    with pytest.raises(ValueError, match=r"worker_timeout must be a positive number"):
        run_campaign(Campaign("w", ["acc"], M, seeds=1), tmp_path / "c", worker_timeout=float("inf"))
