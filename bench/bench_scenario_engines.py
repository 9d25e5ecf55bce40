"""One scenario run in each engine, and the native plant built per run against the cached one.

The scenario of ``examples/certify_my_filter.py`` (a point robot, two discs and a speed limit, a
damping and a bias drawn per seed, 8 s at 20 Hz) with its nominal and fault-tolerant filters:

* ``run_scenario(..., engine="python")`` — the Python loop (``simulate``) on the CVODE plant;
* ``run_scenario(..., engine="native")`` — the C++ episode with the filter's compiled policy (the
  fault as plant parameters, the episode cut where the fault starts inside an interval);

both checked to give the same states (to 1e-8 of their scale) before the per-run cost and the
ratio are printed (after one warm-up run each: policy and plant compiled and cached). A second
table is what ``scenario_plant`` saves per run: ``NativePlant(model, params)`` built anew (code
generation, the compile-cache lookup and the load) against ``cached_plant(model, params)``.

    python bench/bench_scenario_engines.py [--seeds 10]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

import certify_my_filter as ex

from gpsafe.sim import run_scenario
from gpsafe.sim.native import NativePlant, cached_plant


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    warnings.simplefilter("ignore", RuntimeWarning)  # the speed barrier is singular at rest
    sc = ex.scenario()
    seeds = range(args.seeds)
    print(f"scenario {sc.name}: {round(sc.t_final / sc.dt)} steps per run, {args.seeds} seeds")
    print(f"{'filter':<16}{'python [ms/run]':>17}{'native [ms/run]':>17}{'ratio':>8}{'max |dx|/scale':>16}")
    for make in (ex.nominal, ex.fault_tolerant):
        ctrl = make(sc)
        cost, worst = {}, 0.0
        for engine in ("python", "native"):
            run_scenario(sc, ctrl, 0, engine=engine)  # warm-up: compile and cache
        trajs = {}
        for engine in ("python", "native"):
            t0 = time.perf_counter()
            trajs[engine] = [run_scenario(sc, ctrl, s, engine=engine)[0] for s in seeds]
            cost[engine] = (time.perf_counter() - t0) / len(seeds) * 1e3
        for a, b in zip(trajs["python"], trajs["native"], strict=True):
            worst = max(worst, float(np.max(np.abs(a.x - b.x)) / max(1.0, np.max(np.abs(a.x)))))
        assert worst < 1e-8, worst
        ratio = cost["python"] / cost["native"]
        print(
            f"{make.__name__:<16}{cost['python']:>17.1f}{cost['native']:>17.1f}{ratio:>7.1f}x{worst:>16.1e}"
        )

    draws = [sc.draw(s) for s in seeds]
    t0 = time.perf_counter()
    for d in draws:
        NativePlant(sc.plant, params=d.params)
    fresh = (time.perf_counter() - t0) / len(draws) * 1e3
    cached_plant(sc.plant)
    t0 = time.perf_counter()
    for d in draws:
        cached_plant(sc.plant, d.params)
    cached = (time.perf_counter() - t0) / len(draws) * 1e3
    print(f"\n{'native plant per run':<24}{'[ms]':>8}")
    print(f"{'NativePlant(...)':<24}{fresh:>8.2f}")
    print(f"{'cached_plant(...)':<24}{cached:>8.3f}   ratio {fresh / cached:.0f}x")


if __name__ == "__main__":
    main()
