"""A small Monte-Carlo safety certificate on Dask: the robot of Chapter 6 (its model misses a drift
and a gain error), the nominal filter against the compound-GP filter EGPBarrier, over seeds (the
initial state and the data noise vary).

Each seed is one pipeline — data collection on the true plant, the GP fit, the closed loop in the
C++ episode — run as a task on Dask by the campaign engine (a ``LocalCluster`` of worker processes; the quick
mode uses one in-process worker, which starts in a second); rows stream to
Parquet (a rerun resumes).  Per method the report gives the violation count, the exact 95 %
Clopper–Pearson interval and the verdict against ``rho``: *certified* needs the upper bound below
``rho`` (with no violation, 72 seeds for ``rho = 0.05``), so the quick mode's few seeds can only
be *undecided* or *refuted* — it is a smoke run of the same code.

    python examples/certificate.py [--quick] [--seeds N] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import gpsafe.thesis.families  # noqa: F401  (registers the thesis scenarios: robot, acc, ...)
from gpsafe.campaign import Campaign, ResultStore, certificates, run_campaign

METHODS = ["ch6-nominal", "egpbarrier"]
QUICK = {"dt": 0.05, "max_points": 100}  # the plant's horizon (robot: 20 s), a coarser period


def main(
    quick: bool = False,
    seeds: int | None = None,
    out: str | Path = "out/examples/certificate",
    rho: float = 0.05,
) -> dict[str, Any]:
    """Run (or resume) the campaign; the certificate of each method and the report's path."""
    n = seeds or (3 if quick else 100)
    campaign = Campaign("example", ["robot"], METHODS, seeds=n, options=QUICK if quick else {}, rho=rho)
    if quick:
        from dask.distributed import Client

        with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
            run = run_campaign(campaign, out, client=client)
    else:
        run = run_campaign(campaign, out)
    certs = certificates(ResultStore(out).read(), rho)
    return {
        "certificates": {c.method: c for c in certs},
        "report": Path(out) / "report.md",
        "ran": run.ran,
        "skipped": run.skipped,
        "errors": run.errors,
    }


if __name__ == "__main__":  # the guard a LocalCluster (multiprocessing) needs
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seeds", type=int)
    parser.add_argument("--out", default="out/examples/certificate")
    args = parser.parse_args()
    res = main(args.quick, args.seeds, args.out)
    for method, c in res["certificates"].items():
        lo, hi = c.interval
        print(f"{method}: {c.violations}/{c.runs} violations, 95 % CI [{lo:.3f}, {hi:.3f}] -> {c.verdict}")
    print(res["report"])
