"""``gpsafe reproduce chN --seeds N`` on the campaign engine.

A chapter's seed study as a campaign (its scenarios and methods, the mode's options, seeds
1..N), run on a LocalCluster into ``<out>/<chapter>/campaign``: streamed, resumable (rerun the same
command after an interruption, or with a larger N to add seeds), with its own ``report.md``.
:func:`seed_stats_from_table` turns the table into the reproduction report's ``SeedStat`` rows.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import dask.distributed  # noqa: F401  (fail here, not on a worker, when dask is missing)

from gpsafe.campaign.engine import run_campaign
from gpsafe.campaign.report import campaign_table
from gpsafe.campaign.spec import Campaign
from gpsafe.thesis.ch6 import family as _ch6_family  # noqa: F401  (registers the scenarios acc, robot, ...)
from gpsafe.thesis.report import SeedStat

__all__ = ["run_seed_campaign", "seed_campaign", "seed_stats", "seed_stats_from_table"]


def run_seed_campaign(
    config: Any,
    chapter: str,
    scenarios: Sequence[str],
    methods: Mapping[str, Sequence[str]] | None,
    options: Mapping[str, Any],
    client: Any = None,
) -> tuple[Campaign, Any]:
    """Seeds 1..``config.seeds`` of ``scenarios`` × ``methods`` (a scenario not in ``methods``: its
    family's default methods) with ``options``, run (or resumed) into
    ``<config.outdir>/<chapter>/campaign``; returns the campaign and its table."""
    from gpsafe.campaign.families import family_of

    chosen = methods or {}
    c = Campaign(
        f"reproduce-{chapter}",
        list(scenarios),
        {sc: list(chosen.get(sc) or family_of(sc).default_methods(sc)) for sc in scenarios},
        seeds=list(range(1, int(config.seeds) + 1)),
        options=dict(options),
    )
    out = config.outdir / chapter / "campaign"
    run_campaign(c, out, client=client, progress=print if config.progress else None)
    return c, campaign_table(out, c)


def seed_stats_from_table(
    campaign: Campaign, df: Any, failed: Callable[[Any], bool] | None = None, scenario_label: Any = None
) -> list[SeedStat]:
    """One :class:`SeedStat` per scenario × method of ``campaign``: runs without error and how many
    of them ``failed(row)`` (default: the ``violation`` column); ``scenario_label(sc)`` names the row."""
    ok = df[df["error"].isna()]
    stats = []
    for sc in campaign.scenarios:
        for m in campaign.methods_for(sc):
            cell = ok[(ok.scenario == sc) & (ok.method == m)]
            bad = (
                int(cell["violation"].astype(bool).sum())
                if failed is None
                else sum(bool(failed(r)) for _, r in cell.iterrows())
            )
            label = scenario_label(sc) if scenario_label else sc
            stats.append(SeedStat(campaign.family.label(m), label, len(cell), bad, None))
    return stats


def seed_campaign(config: Any, st: Any, setups: Any) -> Campaign:
    """The Chapter 6 seed study (scenarios acc, acc-fault, robot, robot-fault; the mode's methods,
    ``dt`` and training-point cap)."""
    scenarios, methods = _ch6_grid(st, setups)
    return Campaign(
        "reproduce-ch6",
        scenarios,
        methods,
        seeds=list(range(1, config.seeds + 1)),
        options=_ch6_options(st, setups),
    )


def _ch6_grid(st: Any, setups: Any) -> tuple[list[str], dict[str, list[str]]]:
    scenarios, methods = [], {}
    for s in setups:
        scenarios += [s.key, f"{s.key}-fault"]
        methods[s.key], methods[f"{s.key}-fault"] = list(st.methods), list(st.ft_methods)
    return scenarios, methods


def _ch6_options(st: Any, setups: Any) -> dict[str, Any]:
    acc_ref = next((s.reference_mode for s in setups if s.key == "acc"), "gp")
    return {"dt": st.dt, "max_points": st.max_points, "acc_reference": acc_ref}


def seed_stats(config: Any, st: Any, setups: Any, client: Any = None) -> list[SeedStat]:
    """``gpsafe reproduce ch6 --seeds N``: the Chapter 6 seed study on the engine."""
    scenarios, methods = _ch6_grid(st, setups)
    c, df = run_seed_campaign(config, "ch6", scenarios, methods, _ch6_options(st, setups), client)
    return seed_stats_from_table(c, df)
