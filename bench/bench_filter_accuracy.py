"""Safety-filter accuracy benchmark (issue 10): ≥ 100,000 adversarial instances against the
independent scale-aware conic reference (Clarabel on the scaled program + KKT polish).

Families (``tests/control/filter_families.py``): coefficients 1e-12…1e9, pinned inputs, apex
optima, nearly parallel rows, infeasible by a fraction of a percent, ``u_ref`` far outside the box,
thesis-shaped rows and cones; m = 1, 2, 3, tracking/quadratic cost, with/without a CLF slack row.

Per family: count; ``optimal`` with scale-relative violation > 1e-6; ``optimal`` on an infeasible
program (``t* < −1e-6``); ``optimal`` but wrong (``|u − u*|∞ > 1e-6·max U`` and objective gap >
1e-8); not ``optimal`` (relaxed / solver-error / fallback) on a program feasible with margin
``t* ≥ 1e-6``; recovery rate; max ``|u − u*|∞ / max U`` over optimal answers; latency of
``solve()`` (wall time per call from Python, recovery included): median, p99, max.
Targets: 0 in every failure column.  ``ref worse`` is the yardstick's self-check: a feasible filter
answer with a lower objective than the reference (must be 0, else the reference is wrong).

Run: ``python bench/bench_filter_accuracy.py`` (100,000), ``--quick`` (≈ 2,000), ``--n N``.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "control"))

from conic_reference import ReferenceFailure
from filter_families import FAMILIES, Structure, filter_for, instance, judge

FAIL_KINDS = (
    "optimal_violated",
    "optimal_infeasible",
    "optimal_wrong",
    "not_optimal_feasible",
    "reference_worse",
)
HEAD = ("count", "opt viol>1e-6", "opt on infeas", "opt wrong", "not opt feas", "recovery", "max du/U",
        "med [us]", "p99 [us]", "max [us]", "ref worse")  # fmt: skip


class Tally:
    """Per-family counters and samples."""

    def __init__(self) -> None:
        self.n = 0
        self.fails: collections.Counter[str] = collections.Counter()
        self.status: collections.Counter[str] = collections.Counter()
        self.recovered = 0
        self.ref_failures = 0
        self.unpolished = 0
        self.max_err = 0.0
        self.times: list[float] = []
        self.examples: list[str] = []

    def add(self, v) -> None:
        self.n += 1
        self.status[v.status] += 1
        self.recovered += int(v.recovered)
        self.unpolished += int(not v.polished)
        self.times.append(v.seconds)
        if v.status == "optimal" and np.isfinite(v.u_err):
            self.max_err = max(self.max_err, v.u_err)
        for k in v.failures:
            self.fails[k] += 1
        if v.failures and len(self.examples) < 3:
            self.examples.append(
                f"#{v.index} {v.status} t*={v.t_star:.2e} viol={v.violation:.2e} du/U={v.u_err:.2e}"
            )

    def merge(self, other: Tally) -> None:
        self.n += other.n
        self.fails += other.fails
        self.status += other.status
        self.recovered += other.recovered
        self.ref_failures += other.ref_failures
        self.unpolished += other.unpolished
        self.max_err = max(self.max_err, other.max_err)
        self.times += other.times

    def row(self) -> tuple:
        t = np.array(self.times) * 1e6 if self.times else np.array([np.nan])
        return (
            self.n,
            self.fails["optimal_violated"],
            self.fails["optimal_infeasible"],
            self.fails["optimal_wrong"],
            self.fails["not_optimal_feasible"],
            f"{self.recovered / max(self.n, 1):.2%}",
            f"{self.max_err:.1e}",
            f"{np.median(t):.1f}",
            f"{np.percentile(t, 99):.1f}",
            f"{t.max():.1f}",
            self.fails["reference_worse"],
        )


def _table(rows: list[tuple[str, tuple]]) -> str:
    widths = [max(len(h), *(len(str(r[1][i])) for r in rows)) for i, h in enumerate(HEAD)]
    fw = max(6, *(len(r[0]) for r in rows))
    out = [
        f"| {'family':{fw}s} | " + " | ".join(f"{h:>{w}s}" for h, w in zip(HEAD, widths, strict=True)) + " |"
    ]
    out.append(f"|{'-' * (fw + 2)}|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for name, r in rows:
        out.append(
            f"| {name:{fw}s} | " + " | ".join(f"{v!s:>{w}s}" for v, w in zip(r, widths, strict=True)) + " |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--n", type=int, default=100_000, help="instances in total (split evenly over the families)"
    )
    ap.add_argument("--quick", action="store_true", help="about 2,000 instances")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--families", nargs="*", default=list(FAMILIES), choices=list(FAMILIES))
    args = ap.parse_args()
    n_total = 2_000 if args.quick else args.n
    fams = args.families
    per = max(1, -(-n_total // len(fams)))  # ceil: at least n_total instances
    # compile every structure first, so that compilation is not timed as a solve
    for m in (1, 2, 3):
        for kind in ("qp", "socp"):
            for cost in ("tracking", "quadratic"):
                for clf in (False, True):
                    filter_for(Structure(m, kind, cost, clf))
    tallies = {f: Tally() for f in fams}
    order = [(f, i) for i in range(per) for f in fams]  # interleaved: partial runs stay balanced
    t0 = time.perf_counter()
    for fam, i in tqdm(order, desc="instances", unit="inst", smoothing=0.05):
        try:
            v = judge(instance(fam, i, args.seed))
        except ReferenceFailure:
            tallies[fam].ref_failures += 1
            continue
        tallies[fam].add(v)
    wall = time.perf_counter() - t0
    total = Tally()
    for t in tallies.values():
        total.merge(t)
    print(f"\nSafetyFilter accuracy: {total.n} instances, seed {args.seed}, {wall:.0f} s")
    print(_table([(f, t.row()) for f, t in tallies.items()] + [("all", total.row())]))
    print("\nstatuses per family:")
    for f, t in tallies.items():
        ex = f"; e.g. {' | '.join(t.examples)}" if t.examples else ""
        rf = f"; reference failures: {t.ref_failures}" if t.ref_failures else ""
        rf += f"; reference not polished (Clarabel only): {t.unpolished}" if t.unpolished else ""
        print(f"  {f}: {dict(t.status)}{rf}{ex}")
    bad = sum(total.fails[k] for k in FAIL_KINDS)
    print(f"\ntarget (0 failures of any kind): {'met' if bad == 0 else f'not met ({bad} failures)'}")


if __name__ == "__main__":
    main()
