"""Falsification (CMA-ES) against random sampling, over several optimiser seeds (issue 25 target).

On two nominal filters — the user example's (``examples/certify_my_filter.py``: point robot, two
discs, speed limit; 5 variables) and the Chapter 6 ACC with ``make("ch6-nominal", ...)``
(``gpsafe.thesis.ch6.scenario``; 8 variables) — CMA-ES runs ``--seeds`` times (optimiser seeds
0, 1, ...) with ``B`` episodes each, and random sampling (uniform in the box: the scenario's own
law) draws one pool of ``--pool`` episodes. The question is how many episodes each needs to reach
a level ``L`` of ``Outcome.worst`` (the lowest safety value of a run in units of its scale):

* for CMA-ES, counted per seed (``Search.episodes_to``; a seed that does not get there within
  ``B`` counts as ``> B``): the median and the range over seeds;
* for random sampling, the *expected* count ``1/p_L`` with ``p_L = k/M`` the pool's fraction at or
  below ``L`` (``k`` of ``M``; the first hit of one random run is one draw of a geometric
  variable, too noisy to compare), with the interval from the Clopper–Pearson 95 % interval of
  ``p_L``; with ``k = 0`` only a lower bound (``> 1/p_hi``).

Three levels per problem:

* ``violation``: any violation (``worst < -tolerance``, the scenario's own criterion);
* ``random 10 B``: random sampling's best after ``10 B`` episodes — the median over the pool's
  disjoint blocks of ``10 B`` (the pool must hold at least one);
* ``depth d``: a violation at least ``d`` deep (``worst <= -d``; ``--depth``), a level random
  sampling reaches rarely — the meaningful "first violation" when plain violations are common
  (on the robot 87 % of uniform runs violate, on the ACC about 4 %: random sampling finds *a*
  violation within a few dozen episodes, and no population method can win by 10x on that).

The target "≤ 1/10 of the episodes random sampling needs" holds at a level when the ratio
(CMA-ES's median over random's expected count) is ≤ 0.1. Also printed: the lowest ``worst`` after
``B`` episodes, CMA-ES per seed against random's blocks of ``B``.

``--rare`` also estimates random sampling's rate at the ACC's depth level by cross-entropy
importance sampling (``rare_event`` on :func:`acc_deep`, the ACC with ``tolerance=d``): ``1/p`` is
random's expected episodes there, sharper than the pool's few hits.

Every episode is a keyed Dask task in a row store (``--out``; a rerun reads them back instead, so
the levels can be changed and the table reprinted without running anything).

    python bench/bench_falsify.py [--budget 50] [--seeds 5] [--pool 1500] [--workers 2]
        [--out DIR] [--only robot|acc] [--depth robot=0.36 acc=0.01] [--sigma0 0.3] [--popsize N]
        [--rare [--n-level 300] [--n-final 600]]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = {
    "robot": (
        f"{ROOT / 'examples' / 'certify_my_filter.py'}:scenario",
        f"{ROOT / 'examples' / 'certify_my_filter.py'}:nominal",
    ),
    "acc": ("gpsafe.thesis.ch6.scenario:acc_scenario", "gpsafe.thesis.ch6.scenario:nominal"),
}
DEPTH = {"robot": 0.36, "acc": 0.01}


def acc_deep() -> object:
    """The ACC whose violations are those of depth ``DEPTH["acc"]``: the same scenario with
    ``tolerance=d`` (a violation is ``worst < -tolerance``, both in units of the run's scale)."""
    import dataclasses

    from gpsafe.thesis.ch6.scenario import acc_scenario

    return dataclasses.replace(acc_scenario(), name="ch6-acc-deep", tolerance=DEPTH["acc"])


def deep_rate(a: argparse.Namespace, out: Path, client: object) -> None:
    """``--rare``: random sampling's rate at the ACC's depth level estimated by cross-entropy
    importance sampling (``rare_event`` on :func:`acc_deep`): its ``1/p`` is random's expected
    episodes to that level, sharper than the pool's few hits."""
    from gpsafe.campaign.rare import rare_event

    t0 = time.perf_counter()
    est = rare_event(f"{__file__}:acc_deep", PROBLEMS["acc"][1], out / "acc-deep", n_level=a.n_level,
                     n_final=a.n_final, client=client)  # fmt: skip
    lo, hi = est.interval
    print(f"\n== acc, depth {DEPTH['acc']:g}: {est.label} ({time.perf_counter() - t0:.0f} s) ==\n"
          f"  p = {est.p:.3g} [{lo:.3g}, {hi:.3g}] (95 %), {est.episodes} episodes, {est.hits} violations in "
          f"the final {est.n_final}, levels {[round(x, 4) for x in est.levels]}, reliable: {est.reliable}\n"
          f"  random's expected episodes 1/p = {1 / est.p:.3g} [{1 / hi:.3g}, "
          f"{(1 / lo) if lo > 0 else math.inf:.3g}]")  # fmt: skip


def expected_episodes(k: int, m: int) -> tuple[float, float, float]:
    """Random sampling's expected episodes to a level ``k`` of ``m`` pool runs reached: ``m/k`` and
    the interval ``1/p`` over the Clopper–Pearson 95 % interval of ``p = k/m`` (``inf``: unbounded)."""
    from gpsafe.campaign.certify import clopper_pearson

    lo, hi = clopper_pearson(k, m)
    return (m / k if k else math.inf), 1.0 / hi, (1.0 / lo if lo > 0 else math.inf)


def spread(counts: list[int | None], budget: int) -> tuple[float, str]:
    """Median (censored counts as ``inf``) and ``min–max`` text of CMA-ES's per-seed counts."""
    x = np.array([math.inf if c is None else c for c in counts], dtype=float)
    med = float(np.median(x))
    hi = f">{budget}" if np.isinf(x.max()) else f"{x.max():.0f}"
    lo = f">{budget}" if np.isinf(x.min()) else f"{x.min():.0f}"
    return med, f"{lo}–{hi}"


def one(name: str, a: argparse.Namespace, out: Path, client: object) -> dict[str, object]:
    from gpsafe.campaign.falsify import falsify, random_search

    sc, ctrl = PROBLEMS[name]
    t0 = time.perf_counter()
    kw = {"sigma0": a.sigma0, "popsize": a.popsize}
    cmas = [
        falsify(sc, ctrl, out / name, budget=a.budget, seed=s, client=client, **kw) for s in range(a.seeds)
    ]
    t1 = time.perf_counter()
    pool = random_search(sc, ctrl, out / name, budget=a.pool, seed=0, batch_size=256, client=client)
    t2 = time.perf_counter()
    return {"name": name, "cmas": cmas, "pool": pool, "seconds": (t1 - t0, t2 - t1)}


def _n(x: float) -> str:
    return "∞" if math.isinf(x) else f"{x:.3g}"


def show(r: dict[str, object], a: argparse.Namespace, depth: float) -> list[str]:
    """Print one problem's table; return its markdown rows (for docs)."""
    cmas, pool, b = r["cmas"], r["pool"], a.budget
    w = np.array([e.worst for e in pool.evaluations])
    blocks = [w[i : i + 10 * b].min() for i in range(0, len(w) - 10 * b + 1, 10 * b)]
    if not blocks:
        raise SystemExit(f"--pool {a.pool} holds no block of 10 B = {10 * b} episodes")
    level_10b = float(np.median(blocks))
    print(f"\n== {r['name']}: CMA-ES {len(cmas)} seeds x {b} episodes ({r['seconds'][0]:.0f} s), "
          f"random pool {len(w)} ({r['seconds'][1]:.0f} s) ==")  # fmt: skip
    levels = [
        ("any violation", None),
        (f"random's best after 10 B = {10 * b} (median of {len(blocks)} blocks): {level_10b:.4g}", level_10b),
        (f"violation of depth d = {depth:g} (worst <= {-depth:g})", -depth),
    ]
    md = []
    for text, level in levels:
        if level is None:
            counts, k = [c.first_violation for c in cmas], pool.violations
        else:
            counts, k = [c.episodes_to(level) for c in cmas], int(np.sum(w <= level))
        exp, elo, ehi = expected_episodes(k, len(w))
        med, rng = spread(counts, b)
        reached = sum(c is not None for c in counts)
        if math.isinf(exp):
            rnd = f">{elo:.3g} (0 of {len(w)})"
            ratio = f"< {med / elo:.3g}" if not math.isinf(med) else "—"
        else:
            rnd = f"{exp:.3g} [{elo:.3g}, {_n(ehi)}] ({k} of {len(w)})"
            ratio = f"{med / exp:.3g}" if not math.isinf(med) else f"> {b / exp:.3g}"
        cma = f"{'>' + str(b) if math.isinf(med) else f'{med:g}'} [{rng}], {reached}/{len(cmas)} reached"
        print(
            f"  {text}\n    CMA-ES episodes: {cma}\n    random expected: {rnd}\n    ratio CMA-ES/random: {ratio}"
        )
        md.append(f"| {r['name']} | {text} | {cma} | {rnd} | {ratio} |")
    best_c = [c.best.worst for c in cmas]
    best_r = [w[i : i + b].min() for i in range(0, len(w) - b + 1, b)]
    print(f"  lowest worst after B = {b}: CMA-ES median {np.median(best_c):.4g} [{min(best_c):.4g}, "
          f"{max(best_c):.4g}]; random median {np.median(best_r):.4g} [{min(best_r):.4g}, {max(best_r):.4g}] "
          f"over {len(best_r)} blocks; random's best of all {len(w)}: {w.min():.4g}")  # fmt: skip
    md.append(
        f"| {r['name']} | lowest worst after B = {b} | {np.median(best_c):.4g} [{min(best_c):.4g}, "
        f"{max(best_c):.4g}] | {np.median(best_r):.4g} [{min(best_r):.4g}, {max(best_r):.4g}] "
        f"({len(best_r)} blocks; best of {len(w)}: {w.min():.4g}) | |"
    )
    worst = min(cmas, key=lambda c: c.best.worst).best
    print(f"  deepest counterexample: {worst.to_json()}")
    return md


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=50, help="CMA-ES episodes per seed (B)")
    ap.add_argument("--seeds", type=int, default=5, help="CMA-ES runs (optimiser seeds 0, 1, ...)")
    ap.add_argument("--pool", type=int, default=1500, help="random episodes (at least 10 B)")
    ap.add_argument("--sigma0", type=float, default=0.3)
    ap.add_argument("--popsize", type=int, default=None)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--only", choices=sorted(PROBLEMS), default=None)
    ap.add_argument("--depth", nargs="*", default=[], help="NAME=d: the deep level per problem")
    ap.add_argument("--rare", action="store_true", help="also the ACC's depth rate by importance sampling")
    ap.add_argument("--n-level", type=int, default=300, help="--rare: episodes per cross-entropy level")
    ap.add_argument("--n-final", type=int, default=600, help="--rare: episodes of the final estimate")
    a = ap.parse_args()
    depth = {**DEPTH, **{k: float(v) for k, v in (s.split("=") for s in a.depth)}}
    if a.rare and depth["acc"] != DEPTH["acc"]:
        raise SystemExit(f"--rare estimates the rate at the module's depth {DEPTH['acc']:g} (acc_deep)")
    from dask.distributed import Client

    from gpsafe.campaign import local_cluster

    out = a.out or Path(tempfile.mkdtemp(prefix="bench-falsify-"))
    md = ["| problem | level | CMA-ES: episodes, median [range] | random: expected [95 %] | ratio |",
          "|---|---|---|---|---|"]  # fmt: skip
    with local_cluster(a.workers) as cluster, Client(cluster) as client:
        for name in [a.only] if a.only else list(PROBLEMS):
            md += show(one(name, a, out, client), a, depth[name])
        if a.rare:
            deep_rate(a, out, client)
    print("\n" + "\n".join(md))
    print(f"\nrows: {out}")


if __name__ == "__main__":
    main()
