"""Run a campaign on Dask: groups submitted as tasks, rows written as they finish.

* **Cluster**: a ``dask.distributed.Client`` given by the caller, or ``scheduler=ADDRESS`` of an
  existing cluster, or a ``LocalCluster`` of one single-threaded worker process per core (the C++
  episode holds its plant for the whole run, and each worker process keeps its compiled policies).
* **Streaming**: at most ``max_in_flight`` groups are submitted at once (default 2 per worker
  thread); each finished group's rows go to the Parquet dataset at once
  (:class:`~gpsafe.campaign.store.ResultStore`), one atomically written file per group.
* **Resume**: keys already in the dataset are not run again; a killed run loses only its in-flight
  groups. A row file that fails its checksums (or cannot be read whole) is moved to
  ``rows/corrupt/`` and its tasks run again (``CampaignRun.corrupt``; the report names the files).
* **Sequential mode**: a certificate cell (scenario × method × options) stops receiving seeds as
  soon as its 95 % Clopper–Pearson interval lies entirely below or above ``rho``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import operator
import os
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpsafe.campaign.certify import cell_target, decided, implied_of
from gpsafe.campaign.spec import Campaign, Group, cell_of
from gpsafe.campaign.store import ResultStore

__all__ = ["CampaignRun", "local_cluster", "run_campaign"]


@dataclass
class CampaignRun:
    """What :func:`run_campaign` did."""

    out: Path
    run_id: str
    total: int  # tasks in the campaign
    skipped: int  # already in the dataset
    ran: int  # rows written by this run
    errors: int  # rows with an error
    stopped_early: int  # tasks not run because their cell was decided (sequential mode)
    seconds: float
    workers: int
    scheduler: str
    files: list[Path] = field(default_factory=list)
    corrupt: list[tuple[str, str]] = field(default_factory=list)  # (row file, reason): moved, re-run


def local_cluster(n_workers: int | None = None) -> Any:
    """A LocalCluster of ``n_workers`` (default: the cores) single-threaded worker processes."""
    from dask.distributed import LocalCluster

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    n = n_workers or cores
    return LocalCluster(
        n_workers=int(n or 1),
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # any free port (several clusters on one machine)
        silence_logs=logging.ERROR,
    )


def positive_int(value: Any, what: str) -> int:
    """``value`` as an int >= 1 (``ValueError`` naming ``what`` for a float, a string, 0 or less)."""
    if isinstance(value, (bool, str, bytes)) or not hasattr(value, "__index__"):
        raise ValueError(f"{what} must be an integer >= 1, got {value!r}")
    n = operator.index(value)
    if n < 1:
        raise ValueError(f"{what} must be an integer >= 1, got {n}")
    return int(n)


def _wait_for_workers(client: Any, timeout: float) -> None:
    """Return once the cluster has a worker; ``RuntimeError`` after ``timeout`` seconds without one."""
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, asyncio.TimeoutError) as exc:
        raise RuntimeError(
            f"no Dask worker joined the scheduler {client.scheduler.address} within {timeout:g} s "
            "(start workers with `dask worker ADDRESS`, or drop --scheduler for a local cluster)"
        ) from exc


def _worker_threads(client: Any) -> int:
    info = client.scheduler_info()
    return max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))


def run_campaign(
    campaign: Campaign,
    out: str | Path,
    *,
    client: Any = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    sequential: bool = False,
    max_in_flight: int | None = None,
    trajectory_fraction: float = 0.0,
    progress: Callable[[str], None] | None = None,
    report: bool = True,
    worker_timeout: float = 60.0,
) -> CampaignRun:
    """Run every unfinished task of ``campaign`` into ``out`` (see the module doc); with ``report``
    write ``report.md`` and the figures from the whole table at the end. ``n_workers`` (an integer
    >= 1) sizes the LocalCluster; a cluster (``client``, ``scheduler``) with no worker after
    ``worker_timeout`` seconds is a ``RuntimeError``, not a wait for ever."""
    from dask.distributed import Client

    if n_workers is not None:
        n_workers = positive_int(n_workers, "n_workers")
    if isinstance(worker_timeout, bool) or not 0 < float(worker_timeout) < math.inf:
        raise ValueError(f"worker_timeout must be a positive number of seconds, got {worker_timeout!r}")
    out = Path(out)
    store = ResultStore(out)
    store.clean_partial()
    _write_manifest(out, campaign)
    run_id = uuid.uuid4().hex
    t0 = time.perf_counter()
    corrupt = store.quarantine_corrupt()
    done = store.finished_keys()
    groups = campaign.groups()
    total = sum(len(g.tasks) for g in groups)
    pending = [g.only(k for k in g.keys if k not in done) for g in groups]
    pending = [g for g in pending if g.tasks]
    skipped = total - sum(len(g.tasks) for g in pending)
    counts: dict[tuple[str, str, str], list[Any]] = {}  # cell -> [runs, violations, implied rhos]

    def count(r: Any) -> None:
        c = counts.setdefault((r["scenario"], r["method"], r["options"]), [0, 0, []])
        c[0] += 1
        c[1] += int(bool(r["violation"]))
        c[2].append(implied_of(r["metrics"]))

    if sequential and done:
        df = store.read()
        for _, r in df[df["error"].isna()].iterrows():
            count(r)
    traj_dir = str(out / "trajectories") if trajectory_fraction > 0 else None

    own_client = client is None
    cluster = None
    if own_client:
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = local_cluster(n_workers)
            client = Client(cluster)
    written: list[Path] = []
    ran = errors = stopped = 0
    try:
        _wait_for_workers(client, float(worker_timeout))
        threads = _worker_threads(client)
        limit = max_in_flight or 2 * threads
        say = progress or (lambda s: None)
        say(
            f"campaign {campaign.name}: {total} tasks, {skipped} already done, {threads} worker threads "
            f"({client.scheduler.address})"
        )
        from dask.distributed import as_completed

        from gpsafe.campaign.pipeline import run_group

        queue = list(pending)
        futures = as_completed()

        def undecided(g: Group) -> Group:
            if not sequential:
                return g
            keep = []
            for t in g.tasks:
                n, k, implied = counts.get(cell_of(t), [0, 0, []])
                if not decided(n, k, cell_target(campaign.rho, implied)[0]):
                    keep.append(t["key"])
            return g.only(keep)

        def submit_next() -> bool:
            nonlocal stopped
            while queue:
                g = queue.pop(0)
                g2 = undecided(g)
                stopped += len(g.tasks) - len(g2.tasks)
                if g2.tasks:
                    key = f"group-{g2.keys[0][:16]}-{run_id[:8]}"
                    fut = client.submit(
                        run_group, g2, run_id, traj_dir, trajectory_fraction, family=campaign.family, key=key
                    )
                    futures.add(fut)
                    return True
            return False

        in_flight = 0
        for _ in range(limit):
            if submit_next():
                in_flight += 1
        while in_flight:
            fut = next(futures)
            in_flight -= 1
            rows = fut.result()
            path = store.write(rows)
            if path is not None:
                written.append(path)
            for r in rows:
                ran += 1
                if r["error"] is not None:
                    errors += 1
                    continue
                count(r)
            say(f"[{skipped + ran}/{total}] seed {rows[0]['seed']} {rows[0]['plant']}: {len(rows)} rows")
            if submit_next():
                in_flight += 1
        scheduler_address = client.scheduler.address
    finally:
        if own_client:
            client.close()
            if cluster is not None:
                cluster.close()
    run = CampaignRun(
        out=out,
        run_id=run_id,
        total=total,
        skipped=skipped,
        ran=ran,
        errors=errors,
        stopped_early=stopped,
        seconds=time.perf_counter() - t0,
        workers=threads,
        scheduler=scheduler_address,
        files=written,
        corrupt=corrupt,
    )
    if report:
        from gpsafe.campaign.report import write_report

        write_report(out, campaign, run)
    return run


def _write_manifest(out: Path, campaign: Campaign) -> None:
    """``campaign.json``: what the folder holds (a different campaign in the same folder is refused)."""
    from gpsafe.files import atomic_write

    path = out / "campaign.json"
    desc = campaign.describe()
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("name") != desc["name"]:
            raise ValueError(
                f"{out} holds campaign {old.get('name')!r}, not {desc['name']!r}: use another folder"
            )
    atomic_write(path, lambda p: p.write_text(json.dumps(desc, indent=2, default=str)))
