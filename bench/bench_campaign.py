"""Chapter 6 ACC seed study: today's sequential ``seed_study`` path vs the campaign engine on 1 and
2 Dask workers (every method, clean and faulted: 7 + 4 episodes per seed plus the data collection).

* sequential: ``gpsafe.thesis.ch6.runs.seed_study`` with ``--plant native`` (today's path: the
  Python loop over the CVODE plant, a controller built per method and seed, one core);
* campaign: ``gpsafe.campaign.run_campaign`` on a LocalCluster, in steady state: the cluster is
  started and warmed by one seed per worker (policy builds, compiles — printed as "start") before
  the timed seeds, as in a long campaign where those costs are paid once.

Printed per engine: seeds/s, episodes/s, seconds per seed (wall) and core-seconds per seed;
for the campaign also the scheduler overhead per task: wall × workers − the work measured inside
the tasks (data collection + GP fit + episodes + metrics), per task and as % of a task; and, beside
it, the per-step cost of each episode (scenario and method: the C++ episode's wall time over its
control steps, median over the seeds) in the 1- and 2-worker runs.

    python bench/bench_campaign.py [--seeds 40] [--sequential-seeds 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def sequential(n: int) -> tuple[float, int]:
    from gpsafe.thesis.ch6 import runs as ch6
    from gpsafe.thesis.report import RunConfig

    with tempfile.TemporaryDirectory() as tmp:
        config = RunConfig(outdir=Path(tmp), quick=True, plant="native", seeds=n, progress=False)
        st = ch6.settings(config)
        t0 = time.perf_counter()
        stats = ch6.seed_study(config, st, [ch6.acc_setup()])
        wall = time.perf_counter() - t0
    return wall, sum(s.runs for s in stats)


def campaign(n: int, workers: int) -> dict[str, float]:
    """``n`` seeds on a LocalCluster of ``workers``: timed cold (cluster start, each worker's policy
    builds and compiles included, as a user's first run) and in steady state (the same cluster,
    warmed by one seed, then ``n`` other seeds: what a long campaign runs at)."""
    from dask.distributed import Client

    import gpsafe.thesis.families  # noqa: F401  (registers the thesis scenarios)
    from gpsafe.campaign import Campaign, ResultStore, local_cluster, run_campaign

    scen = ["acc", "acc-fault"]
    t0 = time.perf_counter()
    with local_cluster(workers) as cluster, Client(cluster) as client, tempfile.TemporaryDirectory() as tmp:
        client.wait_for_workers(workers)
        env = client.run(lambda: os.environ.get("OPENBLAS_NUM_THREADS"))
        warm = Campaign("bench", scen, seeds=list(range(1000, 1000 + workers)))
        run_campaign(warm, tmp, client=client, report=False, max_in_flight=workers)
        cold = time.perf_counter() - t0
        c = Campaign("bench", scen, seeds=list(range(1, n + 1)))
        run = run_campaign(c, tmp, client=client, report=False)
        df = ResultStore(tmp).read()
    df = df[df["seed"] < 1000]
    steps = df[[c for c in df.columns if c.startswith("status_")]].sum(axis=1)
    df = df.assign(step_us=df["episode_seconds"] / steps * 1e6)
    per_step = df.groupby(["scenario", "method"])["step_us"].median()
    groups = df.groupby("seed")
    work = float(df["task_seconds"].sum() + groups["data_seconds"].first().sum())
    tasks = len(df)
    overhead = run.seconds * workers - work
    return {
        "wall": run.seconds,
        "startup": cold,
        "episodes": tasks,
        "work": work,
        "overhead_per_task": overhead / tasks,
        "task_mean": work / tasks,
        "episode_core": float(df["episode_seconds"].sum()),
        "blas_threads": ",".join(sorted({str(v) for v in env.values()})),
        "per_step": per_step.to_dict(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--sequential-seeds", type=int, default=2)
    args = ap.parse_args()
    print(f"cores: {len(os.sched_getaffinity(0))}")
    rows = []
    wall, eps = sequential(args.sequential_seeds)
    n = args.sequential_seeds
    rows.append(("sequential seed_study (Python loop)", n, wall, eps, wall, None))
    for w in (1, 2):
        r = campaign(args.seeds, w)
        rows.append((f"campaign, {w} worker(s)", args.seeds, r["wall"], r["episodes"], r["work"], r))
    print()
    print(
        "| engine | seeds | wall [s] | seeds/s | episodes/s | s per seed | core-s per seed | overhead per task |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, seeds, wall, eps, work, r in rows:
        oh = (
            "—"
            if r is None
            else f"{r['overhead_per_task'] * 1e3:.0f} ms ({100 * r['overhead_per_task'] / r['task_mean']:.1f} %)"
        )
        print(
            f"| {name} | {seeds} | {wall:.1f} | {seeds / wall:.3f} | {eps / wall:.2f} | {wall / seeds:.2f} | "
            f"{work / seeds:.2f} | {oh} |"
        )
    one, two = rows[1], rows[2]
    print(f"\nspeed-up 1 -> 2 workers: {one[2] / two[2]:.2f}x (seeds/s)")
    for name, _, _, _, _, r in rows[1:]:
        print(
            f"{name}: start (cluster + one warm-up seed per worker) {r['startup']:.1f} s; "
            f"OPENBLAS_NUM_THREADS on the workers: {r['blas_threads']}"
        )
    print("\nper-step cost of each episode (C++ episode wall time / control steps, median over seeds):\n")
    print("| scenario | method | µs per step, 1 worker | µs per step, 2 workers |")
    print("|---|---|---|---|")
    for (scenario, method), us in one[5]["per_step"].items():
        print(
            f"| {scenario} | {method} | {us:.1f} | {two[5]['per_step'].get((scenario, method), float('nan')):.1f} |"
        )
    r = two[5]
    print(
        f"in the 2-worker run: C++ episode core time {r['episode_core'] / r['episodes'] * 1e3:.0f} ms per episode, "
        f"task {r['task_mean'] * 1e3:.0f} ms per episode incl. data share; "
        f"1000 seeds at this rate: {1000 / (args.seeds / two[2]) / 60:.1f} min"
    )


if __name__ == "__main__":
    main()
