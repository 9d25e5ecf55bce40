"""Rare-event estimate of a violation probability of about 1e-5 (issue 25 target).

The scenario (``tests/campaign/rare_scenario.py``) has a closed-form rate: a scalar integrator
under ``u = -k x`` with a constant actuator bias ``b``; it violates ``h = x_max - x`` iff
``a^N x0 + (1 - a^N) b / k > x_max`` (+ the scale-aware tolerance), a corner triangle of the box
``(x0, b) in [-1, 0] x [0, 1]``: the true rate is that triangle's area, bracketed for the tolerance
and the integrator's error (``rate_bounds``), independently of any sampling.

Printed: the cross-entropy importance-sampling estimate (``gpsafe.campaign.rare.rare_event``), its
95 % interval, its relative standard error and its actual error against the closed form, the
episodes it used, and the episodes plain Monte Carlo needs for the same relative standard error
(``(1 - p) / (p · r²)``, about 1.1e6 at 30 %); the target is a relative error ≤ 30 % in ≤ 1/10 of
those. Beside it, plain Monte Carlo at the same number of episodes (``--mc``, default on): its
violations and its Clopper–Pearson interval.

    python bench/bench_rare.py [--n-level 1000] [--n-final 4000] [--workers 2] [--no-mc] [--out DIR]
"""

from __future__ import annotations

import argparse
import importlib.util
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "tests" / "campaign" / "rare_scenario.py"
SC, CTRL = f"{FILE}:scenario_1e5", f"{FILE}:proportional"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-level", type=int, default=1000)
    ap.add_argument("--n-final", type=int, default=4000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mc", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    from dask.distributed import Client

    from gpsafe.campaign import local_cluster
    from gpsafe.campaign.rare import plain_monte_carlo, rare_event

    spec = importlib.util.spec_from_file_location("rare_scenario", FILE)
    rs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rs)
    lo_true, hi_true = rs.rate_bounds(rs.X_MAX["1e-5"])
    out = a.out or Path(tempfile.mkdtemp(prefix="bench-rare-"))
    with local_cluster(a.workers) as cluster, Client(cluster) as client:
        t0 = time.perf_counter()
        est = rare_event(SC, CTRL, out, n_level=a.n_level, n_final=a.n_final, seed=a.seed, client=client)
        t1 = time.perf_counter()
        mc = (
            plain_monte_carlo(SC, CTRL, out, episodes=est.episodes, seed=a.seed, client=client)
            if a.mc
            else None
        )
        t2 = time.perf_counter()
    p = est.p
    mid = 0.5 * (lo_true + hi_true)
    need = (1 - mid) / (mid * 0.3**2)
    print(f"true rate (closed form, bracketed): [{lo_true:.5g}, {hi_true:.5g}]")
    print(f"{est.label}: p = {p:.4g}, 95 % interval [{est.interval[0]:.4g}, {est.interval[1]:.4g}]")
    print(f"  relative standard error {est.rel_error:.3f}; actual error vs the closed form "
          f"{abs(p - mid) / mid:.3f}; violations in the final sample {est.hits} (ESS {est.ess:.0f}, "
          f"reliable: {est.reliable}); "
          f"levels {[round(g, 5) for g in est.levels]}")  # fmt: skip
    print(f"  episodes {est.episodes} ({a.n_level} per level, {a.n_final} final; {t1 - t0:.0f} s); "
          f"plain MC needs {need:.3g} for a 30 % relative standard error -> ratio {est.episodes / need:.4f}")  # fmt: skip
    ok = est.rel_error <= 0.3 and abs(p - mid) / mid <= 0.3 and est.episodes <= need / 10
    inside = est.interval[0] <= hi_true and lo_true <= est.interval[1]
    print(f"  target (rel. error <= 30 % in <= 1/10 of plain MC's episodes): {'met' if ok else 'NOT met'}; "
          f"true rate inside the 95 % interval: {inside}")  # fmt: skip
    if mc is not None:
        print(f"plain Monte Carlo, same {mc.episodes} episodes ({t2 - t1:.0f} s): {mc.violations} violations, "
              f"Clopper-Pearson 95 % [{mc.interval[0]:.3g}, {mc.interval[1]:.3g}]")  # fmt: skip
    print(f"assumptions: {est.assumptions}")
    print(f"rows: {out}")


if __name__ == "__main__":
    main()
