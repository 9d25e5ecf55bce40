"""Falsification (CMA-ES) against random sampling, side by side (issue 25 target).

On two nominal filters — the user example's (``examples/certify_my_filter.py``: point robot, two
discs, speed limit; 5 variables) and the Chapter 6 ACC with ``make("ch6-nominal", ...)``
(``gpsafe.thesis.ch6.scenario``; 8 variables) — CMA-ES gets ``B`` episodes and random sampling
(uniform in the box, the scenario's own law) ``10 B``. Printed per problem:

* at the same budget ``B``: violations found, the first violation's episode, the lowest
  ``Outcome.worst`` (min h in units of its scale) of each;
* the target "a lower min h with ≤ 1/10 of the episodes random sampling needs": met when CMA-ES's
  best after ``B`` is at or below random's best after ``10 B`` (random did not get there with ten
  times the episodes);
* random's best level after ``10 B`` and the episodes each needed to reach it: CMA-ES's count, and
  random's — the episode it first got there (one draw of a geometric variable) and the expected
  count ``10 B / k`` (``k`` of its runs at or below the level), with the ratios.

Every episode is a keyed Dask task in a row store (``--out``; a rerun reads them back instead).

    python bench/bench_falsify.py [--budget 60] [--workers 2] [--out DIR] [--only robot|acc]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = {
    "robot": (
        f"{ROOT / 'examples' / 'certify_my_filter.py'}:scenario",
        f"{ROOT / 'examples' / 'certify_my_filter.py'}:nominal",
    ),
    "acc": ("gpsafe.thesis.ch6.scenario:acc_scenario", "gpsafe.thesis.ch6.scenario:nominal"),
}


def one(name: str, budget: int, out: Path, client: object, seed: int) -> dict[str, object]:
    from gpsafe.campaign.falsify import falsify, random_search

    sc, ctrl = PROBLEMS[name]
    t0 = time.perf_counter()
    cma = falsify(sc, ctrl, out / name, budget=budget, seed=seed, client=client)
    t1 = time.perf_counter()
    rnd = random_search(sc, ctrl, out / name, budget=10 * budget, seed=seed, client=client)
    t2 = time.perf_counter()
    same = rnd.evaluations[:budget]
    level = rnd.best.worst
    n_cma, n_rnd = cma.episodes_to(level), rnd.episodes_to(level)
    return {
        "name": name,
        "cma": cma,
        "rnd": rnd,
        "same_best": min(e.worst for e in same),
        "same_violations": sum(e.violated for e in same),
        "same_first": next((i + 1 for i, e in enumerate(same) if e.violated), None),
        "level": level,
        "n_cma": n_cma,
        "n_rnd": n_rnd,
        "seconds": (t1 - t0, t2 - t1),
    }


def show(r: dict[str, object], budget: int) -> None:
    cma, rnd = r["cma"], r["rnd"]
    print(f"\n== {r['name']}: CMA-ES {cma.episodes} episodes ({r['seconds'][0]:.0f} s), "
          f"random {rnd.episodes} ({r['seconds'][1]:.0f} s) ==")  # fmt: skip
    print(f"  same budget B = {budget}:      {'CMA-ES':>12} {'random':>12}")
    print(f"    violations found        {cma.violations:>12} {r['same_violations']:>12}")
    print(f"    first violation at      {cma.first_violation!s:>12} {r['same_first']!s:>12}")
    print(f"    lowest worst (min h)    {cma.best.worst:>12.4g} {r['same_best']:>12.4g}")
    print(f"  random with 10 B = {rnd.episodes}: lowest worst {r['level']:.4g} (first reached at episode "
          f"{r['n_rnd']}), violations {rnd.violations}, first at {rnd.first_violation}")  # fmt: skip
    k = sum(e.worst <= r["level"] for e in rnd.evaluations)
    expected = rnd.episodes / k
    print(f"  episodes to reach random's 10 B level: CMA-ES {r['n_cma']}; random first at {r['n_rnd']} "
          f"(one draw), expected {expected:.0f} (= {rnd.episodes} / {k} runs at or below it)")  # fmt: skip
    if r["n_cma"] is not None:
        print(f"    ratios CMA-ES / random: {r['n_cma'] / r['n_rnd']:.3f} (first hit), "
              f"{r['n_cma'] / expected:.3f} (expected)")  # fmt: skip
    deeper = cma.best.worst <= r["level"]
    print(f"  target (a lower min h with <= 1/10 of random's episodes): CMA-ES's best after B = {budget} "
          f"is {cma.best.worst:.4g}, random's after 10 B is {r['level']:.4g} -> "
          f"{'met' if deeper else 'NOT met'} (random did {'not ' if deeper else ''}reach CMA-ES's level "
          f"in 10 B episodes)")  # fmt: skip
    print(f"  counterexample: {cma.best.to_json()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--only", choices=sorted(PROBLEMS), default=None)
    a = ap.parse_args()
    from dask.distributed import Client

    from gpsafe.campaign import local_cluster

    out = a.out or Path(tempfile.mkdtemp(prefix="bench-falsify-"))
    with local_cluster(a.workers) as cluster, Client(cluster) as client:
        for name in [a.only] if a.only else list(PROBLEMS):
            show(one(name, a.budget, out, client, a.seed), a.budget)
    print(f"\nrows: {out}")


if __name__ == "__main__":
    main()
