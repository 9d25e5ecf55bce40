"""Monte-Carlo safety certificates: campaigns of C++ episodes on Dask, streamed to Parquet.

A :class:`Campaign` is a grid of tasks (scenario × method × seed × open-choice values), each
one episode pipeline — the seed's data collection, the GP fit, the closed loop in the C++ episode,
the metrics — with a stable key (sha256 of its full spec). :func:`run_campaign` runs the tasks on
a ``dask.distributed`` cluster (a LocalCluster sized to the machine by default, or ``client=`` /
``scheduler=``), writes one row per task to a Parquet dataset as groups finish, resumes where a
previous run stopped, and writes ``report.md`` with the per-cell certificates (empirical violation
rate, 95 % Clopper–Pearson interval, verdict against ``rho``) and the figures.

    from gpsafe.campaign import Campaign, run_campaign
    import gpsafe.thesis.families  # registers the thesis's scenario families (acc, robot, chN-...)
    run = run_campaign(Campaign("acc", ["acc", "acc-fault"], seeds=1000, rho=0.05), "out/acc")

The engine knows no scenario itself: a :class:`Family` serves scenarios and registers itself
(:func:`register_family`) when the module defining it is imported.

Worst-case search (:func:`falsify`, CMA-ES) and rare-event estimates (:func:`rare_event`,
cross-entropy importance sampling) run their episodes at chosen points of a scenario's ``space`` on
the same Dask client and keyed, resumable row store (:class:`PointRunner`).

See ``docs/campaigns.md``.
"""

from gpsafe.campaign.certify import Certificate, certificates, verdict
from gpsafe.campaign.engine import CampaignRun, local_cluster, run_campaign
from gpsafe.campaign.falsify import Counterexample, Search, falsify, random_search
from gpsafe.campaign.families import Family, register_family, registered_families
from gpsafe.campaign.points import PointRunner
from gpsafe.campaign.rare import MonteCarlo, RareEstimate, plain_monte_carlo, rare_event
from gpsafe.campaign.report import campaign_table, write_report
from gpsafe.campaign.scenarios import ScenarioFamily
from gpsafe.campaign.spec import Campaign, Group, canonical_json, task_key
from gpsafe.campaign.store import ResultStore

__all__ = [
    "Campaign",
    "CampaignRun",
    "Certificate",
    "Counterexample",
    "Family",
    "Group",
    "MonteCarlo",
    "PointRunner",
    "RareEstimate",
    "ResultStore",
    "ScenarioFamily",
    "Search",
    "campaign_table",
    "canonical_json",
    "certificates",
    "falsify",
    "local_cluster",
    "plain_monte_carlo",
    "random_search",
    "rare_event",
    "register_family",
    "registered_families",
    "run_campaign",
    "task_key",
    "verdict",
    "write_report",
]
