"""Episodes at chosen points of a scenario's ``space``: keyed Dask tasks, rows in the campaign store.

A worst-case search and a rare-event estimate choose *where* to run (a point ``values`` of the
box ``scenario.space`` and a seed for the rest: noise, samplers outside the box), not a seed of a
uniform draw. :class:`PointRunner` runs those episodes on the campaign engine's machinery: each
evaluation is a task whose **key** is the sha256 of its spec (``kind``, scenario and controller
factory specs, the point, the seed, the package version — :func:`point_spec`), batches of tasks
are submitted to a ``dask.distributed`` client (the caller's, ``scheduler=``, or a LocalCluster),
and every finished batch is written atomically to a :class:`~gpsafe.campaign.store.ResultStore`
(one Parquet file per batch, page checksums). A rerun of the same search in the same folder finds
its keys there and runs nothing again (an interrupted search resumes where it stopped: the
optimisers are seeded, so they ask for the same points). Rows have the campaign's schema: the
point is the ``options`` column, ``metrics`` holds ``worst`` (the lowest ``h`` in units of its
scale, :attr:`gpsafe.sim.Outcome.worst`) and each safety function's strict minimum.

On a worker an evaluation is :func:`gpsafe.sim.run_scenario` on ``scenario.draw_at(values,
seed=seed)`` with the controller the scenario family builds (once per process), so a point
replays bit-identically in-process (:meth:`Evaluation.replay`).
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gpsafe.campaign.spec import canonical_json, task_key
from gpsafe.campaign.store import ResultStore

__all__ = ["Evaluation", "PointRunner", "count_arg", "evaluate_points", "point_spec"]


def count_arg(n: Any, what: str, low: int = 1) -> int:
    """``n`` as an int >= ``low`` (``ValueError`` naming ``what`` for a float, a bool, or less)."""
    import numpy as np

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < low:
        raise ValueError(f"{what} must be an integer >= {low}, got {n!r}")
    return int(n)


def _version() -> str:
    from gpsafe import __version__

    return __version__


def point_spec(scenario: str, controller: str, values: Mapping[str, float], seed: int) -> dict[str, Any]:
    """The spec of one evaluation (its key is ``task_key`` of this)."""
    return {
        "kind": "point",
        "scenario": scenario,
        "method": controller,
        "values": {k: float(v) for k, v in values.items()},
        "seed": int(seed),
        "version": _version(),
    }


@dataclass(frozen=True)
class Evaluation:
    """One episode at a point: the outcome's ``worst`` (min h / scale over every safety function),
    whether it violated, each function's strict minimum; ``error`` when the episode failed."""

    scenario: str
    controller: str
    values: dict[str, float]
    seed: int
    key: str
    worst: float
    violated: bool
    min_h: dict[str, float]
    error: str | None = None

    def draw(self) -> Any:
        """The scenario draw of this evaluation (``draw_at(values, seed=seed)``)."""
        from gpsafe.campaign.scenarios import load_scenario

        return load_scenario(self.scenario).draw_at(self.values, seed=self.seed)

    def replay(self) -> tuple[Any, Any]:
        """Run this evaluation again here: ``(trajectory, outcome)`` of the same episode."""
        from gpsafe.campaign.scenarios import SCENARIO_FAMILY, load_scenario
        from gpsafe.sim.scenario_run import run_scenario

        sc = load_scenario(self.scenario)
        d = sc.draw_at(self.values, seed=self.seed)
        ctrl = SCENARIO_FAMILY.controller(self.scenario, sc, self.controller, _data(sc, self.seed))
        return run_scenario(sc, ctrl, self.seed, draw=d)


def _data(sc: Any, seed: int) -> Any:
    import numpy as np

    return None if sc.collect is None else sc.collect(sc, np.random.default_rng([int(seed), 1]))


def evaluate_points(tasks: Sequence[Mapping[str, Any]], run_id: str = "") -> list[dict[str, Any]]:
    """Run point tasks (specs with their ``key``) here, on a worker: one campaign row per task.
    A failing episode gives a row with ``error`` set (the others still run)."""
    from gpsafe.campaign.families import nan_metrics
    from gpsafe.campaign.scenarios import SCENARIO_FAMILY, load_scenario
    from gpsafe.sim.scenario_run import run_scenario

    worker = f"{socket.gethostname()}:{os.getpid()}"
    rows = []
    for task in tasks:
        t1 = time.perf_counter()
        spec = {k: v for k, v in task.items() if k != "key"}
        row: dict[str, Any] = {
            "key": task["key"],
            "scenario": task["scenario"],
            "plant": task["scenario"],
            "method": task["method"],
            "label": task["method"].rpartition(":")[2],
            "seed": int(task["seed"]),
            "options": canonical_json(task["values"]),
            "spec": canonical_json(spec),
            "version": task["version"],
            "n_train": 0,
        }
        error, metrics, episode_seconds = None, None, math.nan
        try:
            sc = load_scenario(task["scenario"])
            d = sc.draw_at(task["values"], seed=int(task["seed"]))
            row["x0"] = [float(v) for v in d.x0]
            row["fault_onset"] = d.onset  # the first onset (NaN without a fault; several faults allowed)
            ctrl = SCENARIO_FAMILY.controller(task["scenario"], sc, task["method"], _data(sc, task["seed"]))
            t0 = time.perf_counter()
            traj, out = run_scenario(sc, ctrl, int(task["seed"]), draw=d)
            episode_seconds = time.perf_counter() - t0
            traj.meta["outcome"] = out
            metrics = SCENARIO_FAMILY.metrics(traj, sc, {})
            metrics["metrics"] = {**metrics["metrics"], "worst": out.worst}
        except (RuntimeError, ValueError, ArithmeticError, TypeError) as exc:
            error = f"{type(exc).__name__}: {exc}"
        row.update(metrics or nan_metrics())
        row.setdefault("x0", [])
        row.setdefault("fault_onset", math.nan)
        row.update(
            error=error,
            episode_seconds=episode_seconds,
            task_seconds=time.perf_counter() - t1,
            data_seconds=0.0,
            run_id=run_id,
            worker=worker,
            trajectory=None,
        )
        rows.append(row)
    return rows


def _evaluation(task: Mapping[str, Any], row: Mapping[str, Any]) -> Evaluation:
    met = row["metrics"]
    met = json.loads(met) if isinstance(met, str) else dict(met or {})
    min_h = {k[len("min_h.") :]: float(v) for k, v in met.items() if k.startswith("min_h.")}
    err = row.get("error")
    err = None if err is None or (isinstance(err, float) and math.isnan(err)) else str(err)
    return Evaluation(
        scenario=task["scenario"],
        controller=task["method"],
        values=dict(task["values"]),
        seed=int(task["seed"]),
        key=task["key"],
        worst=float(met.get("worst", math.nan)),
        violated=bool(row["violation"]) if err is None else False,
        min_h=min_h,
        error=err,
    )


class PointRunner:
    """Evaluate points of one scenario × controller as keyed, resumable Dask tasks (module doc).

    ``scenario``, ``controller``: factory specs (``module:factory`` or ``file.py:factory``) as in a
    campaign — a spec travels to a worker and names the task in its key. ``out``: the folder of
    the row store (shared by every search on it; a point already there is not run again).
    ``client`` / ``scheduler`` / ``n_workers``: the cluster as for :func:`run_campaign`; without
    a client one LocalCluster is started and closed by :meth:`close` (or ``with``).
    ``batch``: points per Dask task (default: spread a call's points over twice the worker threads).
    """

    def __init__(
        self,
        scenario: str,
        controller: str,
        out: str | Path,
        *,
        client: Any = None,
        scheduler: str | None = None,
        n_workers: int | None = None,
        batch: int | None = None,
    ) -> None:
        import uuid

        from gpsafe._factory import find_factory
        from gpsafe.campaign.scenarios import load_scenario

        self.scenario_spec, self.controller_spec = scenario, controller
        self.scenario = load_scenario(scenario)
        if not self.scenario.space:
            raise ValueError(
                f"scenario {scenario!r} has no space= (the box of what varies): nothing to search"
            )
        find_factory(controller, f"controller {controller!r}")
        if batch is not None and (isinstance(batch, bool) or int(batch) != batch or batch < 1):
            raise ValueError(f"batch must be an integer >= 1, got {batch!r}")
        self.batch = batch
        self.store = ResultStore(out)
        self.store.clean_partial()
        self.store.quarantine_corrupt()
        self._rows: dict[str, dict[str, Any]] = {}
        df = self.store.read()
        for rec in df.to_dict("records"):
            self._rows[rec["key"]] = rec
        self.run_id = uuid.uuid4().hex
        self.ran = self.cached = 0
        self._own, self._cluster = client is None, None
        if client is None:
            from dask.distributed import Client

            from gpsafe.campaign.engine import local_cluster, positive_int

            if scheduler:
                client = Client(scheduler)
            else:
                self._cluster = local_cluster(
                    None if n_workers is None else positive_int(n_workers, "n_workers")
                )
                client = Client(self._cluster)
        self.client = client

    # ------------------------------------------------------------------ the cluster
    def close(self) -> None:
        """Close the cluster this runner started (not a client given to it)."""
        if self._own:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()
            self._own = False

    def __enter__(self) -> PointRunner:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def names(self) -> list[str]:
        return list(self.scenario.space)

    # ------------------------------------------------------------------ evaluations
    def evaluate(self, points: Sequence[Mapping[str, float]], seeds: Sequence[int]) -> list[Evaluation]:
        """The evaluations of ``points`` (each a ``{variable: value}`` in ``space``) with ``seeds``
        (one per point), in order; points already in the store are read, the others run as Dask
        tasks and written to the store as each batch finishes."""
        from dask.distributed import as_completed

        if len(points) != len(seeds):
            raise ValueError(f"{len(points)} points but {len(seeds)} seeds (one seed per point)")
        tasks = []
        for p, s in zip(points, seeds, strict=True):
            self.scenario.draw_at(p, seed=int(s))  # a point outside the box: ValueError here, not on a worker
            spec = point_spec(self.scenario_spec, self.controller_spec, p, int(s))
            tasks.append({**spec, "key": task_key(spec)})
        todo = list({t["key"]: t for t in tasks if t["key"] not in self._rows}.values())
        self.cached += len(tasks) - len(todo)
        if todo:
            threads = max(
                1, sum(int(w.get("nthreads", 1)) for w in self.client.scheduler_info()["workers"].values())
            )
            size = self.batch or max(1, math.ceil(len(todo) / (2 * threads)))
            futures = [
                self.client.submit(
                    evaluate_points,
                    todo[i : i + size],
                    self.run_id,
                    key=f"points-{todo[i]['key'][:16]}-{self.run_id[:8]}",
                )
                for i in range(0, len(todo), size)
            ]
            for fut in as_completed(futures):
                rows = fut.result()
                self.store.write(rows)
                for r in rows:
                    self._rows[r["key"]] = r
                self.ran += len(rows)
        return [_evaluation(t, self._rows[t["key"]]) for t in tasks]

    def evaluate_unit(self, units: Any, seeds: Sequence[int]) -> list[Evaluation]:
        """:meth:`evaluate` at points of the unit cube mapped affinely onto ``space`` (the
        optimisers' and samplers' coordinates); a failed episode is a ``RuntimeError`` naming it."""
        import numpy as np

        lo, hi = self.scenario.bounds()
        pts = [
            {
                k: float(min(max(x, a), b))
                for k, x, a, b in zip(self.names, lo + u * (hi - lo), lo, hi, strict=True)
            }
            for u in np.asarray(units, dtype=float).reshape(-1, lo.size)
        ]
        evals = self.evaluate(pts, seeds)
        bad = [e for e in evals if e.error is not None]
        if bad:
            raise RuntimeError(f"the episode at {bad[0].values} (seed {bad[0].seed}) failed: {bad[0].error}")
        return evals
