"""``gpsafe reproduce ch6 --plant native --seeds N`` on the campaign engine.

The seed study of Chapter 6 as a campaign (scenarios acc, acc-fault, robot, robot-fault; the
methods and the mode's ``dt`` / training-point cap; seeds 1..N, the seed variation of
:func:`gpsafe.experiments.ch6.seed_study`), run on a LocalCluster into ``<out>/ch6/campaign``:
streamed, resumable (rerun the same command after an interruption, or with a larger N to add
seeds), with its own ``report.md``. Returns the reproduction report's ``SeedStat`` rows.
"""

from __future__ import annotations

from typing import Any

import dask.distributed  # noqa: F401  (fail here, not on a worker, when dask is missing)

from gpsafe.campaign.engine import run_campaign
from gpsafe.campaign.report import campaign_table
from gpsafe.campaign.spec import Campaign
from gpsafe.experiments.ch6 import LABELS
from gpsafe.experiments.report import SeedStat

__all__ = ["seed_campaign", "seed_stats"]


def seed_campaign(config: Any, st: Any, setups: Any) -> Campaign:
    scenarios, methods = [], {}
    for s in setups:
        scenarios += [s.key, f"{s.key}-fault"]
        methods[s.key], methods[f"{s.key}-fault"] = list(st.methods), list(st.ft_methods)
    acc_ref = next((s.reference_mode for s in setups if s.key == "acc"), "gp")
    return Campaign(
        "reproduce-ch6",
        scenarios,
        methods,
        seeds=list(range(1, config.seeds + 1)),
        options={"dt": st.dt, "max_points": st.max_points, "acc_reference": acc_ref},
    )


def seed_stats(config: Any, st: Any, setups: Any, client: Any = None) -> list[SeedStat]:
    c = seed_campaign(config, st, setups)
    out = config.outdir / "ch6" / "campaign"
    run_campaign(c, out, client=client, progress=print if config.progress else None)
    df = campaign_table(out, c)
    df = df[df["error"].isna()]
    stats = []
    for sc in c.scenarios:
        for m in c.methods_for(sc):
            cell = df[(df.scenario == sc) & (df.method == m)]
            stats.append(SeedStat(LABELS[m], sc, len(cell), int(cell["violation"].astype(bool).sum()), None))
    return stats
