"""A/B check of the Chapter 6 ACC campaign episodes between two builds of gpsafe (old vs new C++ core).

``dump`` runs the campaign's groups of the given seeds in this process (the seed's data collection
and GP fit, then every method, clean and faulted: 7 + 4 C++ episodes per seed), and writes every
logged column of every episode (states, inputs, diagnostics, controller state, the ``true.<h>``
monitors) and each episode's wall time to one ``.npz``. ``compare`` reads two such files and
prints, per episode, the largest difference of any column relative to that column's scale
(``max |a - b| / max(max |a|, tiny)``), and the per-step cost of each method in both runs::

    GPSAFE_TREE=/path/old/python python bench/bench_episode_ab.py dump old.npz --seeds 0 1 2
    GPSAFE_TREE=/path/new/python python bench/bench_episode_ab.py dump new.npz --seeds 0 1 2
    python bench/bench_episode_ab.py compare old.npz new.npz [--tol 1e-9]

``--repeat R`` runs each episode R times and keeps the fastest wall time (the columns of every
repetition must be identical, which this checks). Two builds of the extension cannot live in
one process, so run the two dumps back to back on the same machine state (timings on a shared
machine are noisy: compare the two columns of one such pair, not against an older number).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict

import numpy as np


def dump(path: str, seeds: list[int], repeat: int) -> None:
    import gpsafe
    import gpsafe.thesis.families  # registers the thesis scenarios
    from gpsafe.campaign import Campaign
    from gpsafe.campaign.families import family_of
    from gpsafe.campaign.pipeline import setup_of

    out: dict[str, np.ndarray] = {}
    camp = Campaign("ab", ["acc", "acc-fault"], seeds=seeds)
    t0 = time.perf_counter()
    for group in camp.groups():
        family = family_of(group.tasks[0]["scenario"])
        setup = setup_of(family, group.plant, group.options)
        data = family.collect(setup, group.options, group.seed)
        for task in group.tasks:
            faulted = family.scenario_info(task["scenario"])[1]
            best, best_cpu, first = np.inf, np.inf, None
            for _ in range(repeat):
                c0 = time.thread_time()
                traj, seconds = family.episode(setup, task["method"], faulted, data, group.options)
                best_cpu = min(best_cpu, time.thread_time() - c0)
                cols = {k: np.asarray(v, dtype=float) for k, v in traj.columns.items()}
                if first is None:
                    first = cols
                elif any(not np.array_equal(first[k], cols[k], equal_nan=True) for k in cols):
                    raise RuntimeError(f"{task['method']}: a repetition gave a different trajectory")
                best = min(best, seconds)
            name = f"{group.seed}|{task['scenario']}|{task['method']}"
            for k, v in first.items():
                out[f"{name}|{k}"] = v
            out[f"{name}|#seconds"] = np.array([best, len(first["t"]) - 1, best_cpu])
    np.savez(path, **out)
    print(f"{gpsafe.__file__}: {len(seeds)} seeds in {time.perf_counter() - t0:.1f} s -> {path}")


def _episodes(z: np.lib.npyio.NpzFile) -> dict[str, dict[str, np.ndarray]]:
    eps: dict[str, dict[str, np.ndarray]] = defaultdict(dict)
    for key in z.files:
        name, col = key.rsplit("|", 1)
        eps[name][col] = z[key]
    return eps


def relative_difference(a: np.ndarray, b: np.ndarray) -> float:
    """``max |a - b|`` over the finite entries relative to the column's scale ``max |a|`` (NaN where
    exactly one side is NaN counts as an infinite difference)."""
    if a.shape != b.shape:
        return np.inf
    na, nb = np.isnan(a), np.isnan(b)
    if np.any(na != nb):
        return np.inf
    ok = ~na
    if not ok.any():
        return 0.0
    scale = max(float(np.max(np.abs(a[ok]))), np.finfo(float).tiny)
    return float(np.max(np.abs(a[ok] - b[ok]))) / scale


def compare(path_a: str, path_b: str, tol: float) -> int:
    ea, eb = _episodes(np.load(path_a)), _episodes(np.load(path_b))
    if set(ea) != set(eb):
        print("the two files hold different episodes")
        return 1
    worst, bad = 0.0, 0
    cost: dict[str, list[list[float]]] = defaultdict(lambda: [[], []])
    identical = 0
    for name in sorted(ea):
        a, b = ea[name], eb[name]
        cols = sorted(set(a) - {"#seconds"})
        if set(a) != set(b):
            print(f"{name}: different columns")
            bad += 1
            continue
        diffs = {c: relative_difference(a[c], b[c]) for c in cols}
        same = all(np.array_equal(a[c], b[c], equal_nan=True) for c in cols)
        identical += same
        col, d = max(diffs.items(), key=lambda kv: kv[1])
        worst = max(worst, d)
        if d > tol:
            bad += 1
            print(f"{name}: {col} differs by {d:.3g} of its scale")
        method = name.split("|", 1)[1]
        for side, e in enumerate((a, b)):
            sec, steps, cpu = e["#seconds"]
            cost[method][side].append((sec / steps * 1e6, cpu / steps * 1e6))
    print(
        f"{len(ea)} episodes, {identical} bit-identical in every column; largest relative difference "
        f"{worst:.3g} (tolerance {tol:g}); {bad} over it"
    )
    print()
    print(
        "µs per control step, median over the seeds: the C++ loop's wall time, and the CPU time of the whole "
        "episode call (the loop plus the trajectory's Python post-processing)\n"
    )
    print("| scenario / method | A wall | B wall | A / B | A CPU | B CPU | A / B |")
    print("|---|---|---|---|---|---|---|")
    tot = np.zeros(4)
    for method, (sa, sb) in sorted(cost.items()):
        med = np.array([*np.median(sa, axis=0), *np.median(sb, axis=0)])  # A wall, A cpu, B wall, B cpu
        tot += med
        aw, ac, bw, bc = med
        print(
            f"| {method.replace('|', ' / ')} | {aw:.1f} | {bw:.1f} | {aw / bw:.2f} | {ac:.1f} | {bc:.1f} | {ac / bc:.2f} |"
        )
    aw, ac, bw, bc = tot
    print(
        f"| all episodes (sum of medians) | {aw:.1f} | {bw:.1f} | {aw / bw:.2f} | {ac:.1f} | {bc:.1f} | {ac / bc:.2f} |"
    )
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("path")
    d.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    d.add_argument("--repeat", type=int, default=1)
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--tol", type=float, default=1e-9)
    args = ap.parse_args()
    if args.cmd == "dump":
        dump(args.path, args.seeds, args.repeat)
    else:
        sys.exit(compare(args.a, args.b, args.tol))


if __name__ == "__main__":
    main()
