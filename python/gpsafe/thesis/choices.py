"""Open choices of the reproduction claims, swept on the campaign engine (issue 16).

The machinery (:func:`sweep_claims`, :func:`run_option`) serves every chapter: a chapter gives its
:class:`OptionSweep` plan, the scenarios of a plant, the runs of a table (metrics recomputed from
the saved trajectories) and its claim functions. The plan and runs below are Chapter 6's.

An **open choice** is a quantity the thesis does not print (or prints ambiguously) on which a claim's
verdict may depend: the robot's reference clipping ``u_ref = sat(−K x)`` vs the literal ``−K x``
of (6.19a), the class-K gains, the ACC reference. Each is swept one at a time, the others at the
main run's value: for each value one small campaign (both scenarios of the plant, seed 0 without
jitter — the thesis's ``x0`` and fault onset, data noise seed 1000 — and the mode's ``dt`` and
training-point cap) runs as C++ episodes on the native plant, every trajectory is saved, and the
claim functions of :mod:`gpsafe.thesis.ch6.runs` are applied to the metrics recomputed from those
files. The campaign folder is resumable: rerunning reuses the finished tasks.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gpsafe.campaign.engine import run_campaign
from gpsafe.campaign.report import campaign_table
from gpsafe.campaign.spec import Campaign
from gpsafe.thesis.ch6 import family as _ch6_family  # noqa: F401  (registers the scenarios acc, robot, ...)
from gpsafe.thesis.ch6 import runs as ch6
from gpsafe.thesis.common import ScenarioRun
from gpsafe.thesis.report import ChoiceSweep, Claim

__all__ = ["OptionSweep", "plan", "run_option", "runs_from_table", "sweep_claims"]

RunsOf = Callable[[Any, str], dict[str, ScenarioRun]]
ScenariosOf = Callable[[str], Sequence[str]]


def plant_and_fault(plant: str) -> list[str]:
    """The Chapter 6 scenarios of a plant: clean and faulted."""
    return [plant, f"{plant}-fault"]


#: the methods of the quick sweeps (every method the claims R6.1–R6.4 name, no joint variants)
QUICK_METHODS = {
    "acc": ["ch6-nominal", "egpbarrier", "ch6-robust", "gp-sk", "gp-adp-l", "gp-adp-h"],
    "robot": ["ch6-nominal", "egpbarrier", "gp-sk", "gp-adp-l", "gp-adp-h"],
    "acc-fault": ["ch6-nominal", "ft-egpbarrier", "ch6-ft-robust"],
    "robot-fault": ["ch6-nominal", "ft-egpbarrier", "ch6-ft-robust"],
}


@dataclass(frozen=True)
class OptionSweep:
    """One open choice: a campaign option, its values, its label and the main run's value;
    ``methods``: the methods this choice can move (scenario -> methods; default: the sweep's)."""

    option: str
    values: tuple[Any, ...]
    label: str
    used: Any
    plants: tuple[str, ...]
    methods: Mapping[str, Sequence[str]] | None = None


#: the faulted scenarios' quick methods: a choice that acts only after a fault runs only these
FAULTED_METHODS = {sc: ms for sc, ms in QUICK_METHODS.items() if sc.endswith("-fault")}
FT_FROM_LABEL = "FT terms from (onset / t = 0)"
FAULT_IN_STEP_LABEL = "fault bias held per control step"
CLF_RATE_LABEL = "CLF rate ξ"
#: the CLF rates swept in full mode (the package's ξ = 1, the thesis prints none, and a factor 2
#: either side); quick mode one other value, as its other R6.1/R6.2 sweeps (each rate compiles the
#: nine ACC policies anew: the quick job's time, issue 29)
CLF_RATES = {False: (0.5, 1.0, 2.0), True: (1.0, 2.0)}


def plan(quick: bool, dt: float = 0.02) -> list[OptionSweep]:
    """Quick mode: the reference clipping (robot), when the FT terms act (onset or t = 0) and
    whether the fault bias is held per control step or varies within it (both plants' faulted
    runs), and for R6.1/R6.2 (ACC) the class-K gains, the ACC reference, the control period and
    the CLF rate ξ (one other value each). Full mode: wider gain grids on both plants and
    ξ = 0.5, 1, 2."""
    gains = ([1.0, 1.0], [2.0, 2.0]) if quick else ([0.5, 0.5], [1.0, 1.0], [2.0, 2.0])
    return [
        OptionSweep("u_ref_clip", (False, True), "u_ref clipped to the input box", False, ("robot",)),
        OptionSweep("ft_from", ("onset", "start"), FT_FROM_LABEL, "onset", ("acc", "robot"), FAULTED_METHODS),
        OptionSweep(
            "fault_in_step",
            ("held", "varying"),
            FAULT_IN_STEP_LABEL,
            "held",
            ("acc", "robot"),
            FAULTED_METHODS,
        ),
        OptionSweep(
            "alpha_gains", gains, "class-K gains α1, α2", [1.0, 1.0], ("acc",) if quick else ("acc", "robot")
        ),
        OptionSweep(
            "acc_reference", ("gp", "nominal"), "ACC reference (GP-CLF / nominal CLF)", "gp", ("acc",)
        ),
        OptionSweep("dt", tuple(sorted({dt, dt / 2}, reverse=True)), "control period dt", dt, ("acc",)),
        OptionSweep("clf_rate", CLF_RATES[quick], CLF_RATE_LABEL, ch6.CLF_RATE, ("acc",)),
    ]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, list):
        return "/".join(f"{x:g}" for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def saved_runs(
    df: Any, scenarios: Sequence[str], metrics_of: Callable[[Any, str], dict[str, float]]
) -> dict[str, ScenarioRun]:
    """The :class:`ScenarioRun` of each of ``scenarios`` in a campaign table, with the metrics
    ``metrics_of(trajectory, scenario)`` recomputed from the saved trajectories (a task without a
    trajectory or with an error is left out)."""
    from gpsafe.sim import Trajectory

    runs: dict[str, ScenarioRun] = {}
    for sc in scenarios:
        mets, paths = {}, {}
        for _, row in df[df["scenario"] == sc].iterrows():
            if row["error"] is not None and row["error"] == row["error"]:
                continue
            if not row["trajectory"]:
                continue
            mets[row["method"]] = metrics_of(Trajectory.load(row["trajectory"]), sc)
            paths[row["method"]] = Path(row["trajectory"])
        runs[sc] = ScenarioRun(sc, "", None, {}, paths, mets)
    return runs


def runs_from_table(df: Any, plant: str) -> dict[str, ScenarioRun]:
    """The Chapter 6 runs of ``plant`` (clean and faulted) in a campaign table (:func:`saved_runs`)."""
    return saved_runs(df, plant_and_fault(plant), lambda traj, sc: ch6.run_metrics(traj, plant))


def run_option(
    out: Path,
    plant: str,
    option: str,
    value: Any,
    methods: Mapping[str, Sequence[str]],
    options: Mapping[str, Any],
    client: Any = None,
    scenarios_of: ScenariosOf = plant_and_fault,
    seeds: Sequence[int] = (0,),
) -> tuple[Campaign, Any]:
    """One value of one open choice: the campaign of ``plant``'s scenarios (``scenarios_of``), run
    (or resumed) in ``out`` with every trajectory saved (on ``client``; default
    :func:`local_client`); returns the campaign and its table."""
    scen = [sc for sc in scenarios_of(plant) if methods.get(sc)]
    out = Path(out) / f"{option}-{plant}"  # one campaign folder per choice and plant (the engine's rule)
    c = Campaign(
        f"open-choice-{option}-{plant}",
        scen,
        {sc: list(methods[sc]) for sc in scen},
        seeds=list(seeds),
        options={**options, "seed_jitter": 0.0, option: value},
    )
    if client is None:
        with local_client() as own:
            run_campaign(c, out, client=own, trajectory_fraction=1.0, report=False)
    else:
        run_campaign(c, out, client=client, trajectory_fraction=1.0, report=False)
    return c, campaign_table(out, c)


def local_client() -> Any:
    """One in-process worker thread: a sweep is a few groups; a process cluster costs more to start."""
    from dask.distributed import Client

    return Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None)


def sweep_claims(
    out: Path,
    sweeps: Sequence[OptionSweep],
    methods: Mapping[str, Sequence[str]],
    options: Mapping[str, Any],
    claims_of: Callable[[dict[str, ScenarioRun]], list[Claim]],
    progress: Callable[[str], None] | None = None,
    *,
    runs_of: RunsOf = runs_from_table,
    scenarios_of: ScenariosOf = plant_and_fault,
    seeds: Sequence[int] = (0,),
) -> dict[str, list[ChoiceSweep]]:
    """claim id -> one :class:`ChoiceSweep` per open choice that touches its plant: for each value
    the campaign of the plant's scenarios (``scenarios_of(plant)``), its runs (``runs_of(table,
    plant)``) and the claims on them (``claims_of(runs)``). ``seeds``: the data draws (seed s:
    data noise seed 1000 + s; with ``seed_jitter`` 0 the thesis ``x0`` and onset) — a value whose
    draws disagree gets the verdict ``"<verdict> in k/N draws"`` (:func:`over_draws`)."""
    result: dict[str, list[ChoiceSweep]] = {}
    with local_client() as client:
        for sw in sweeps:
            _sweep(
                out, sw, methods, options, claims_of, progress, client, result, runs_of, scenarios_of, seeds
            )
    return result


def over_draws(verdicts: Sequence[str]) -> str:
    """One verdict for several data draws: the common one, or ``"holds in 2/3 draws"`` (the most
    frequent verdict with its count) when they disagree."""
    if len(set(verdicts)) == 1:
        return verdicts[0]
    best = max(dict.fromkeys(verdicts), key=verdicts.count)
    return f"{best} in {verdicts.count(best)}/{len(verdicts)} draws"


def _sweep(
    out: Path,
    sw: OptionSweep,
    methods: Mapping[str, Sequence[str]],
    options: Mapping[str, Any],
    claims_of: Callable[[dict[str, ScenarioRun]], list[Claim]],
    progress: Callable[[str], None] | None,
    client: Any,
    result: dict[str, list[ChoiceSweep]],
    runs_of: RunsOf = runs_from_table,
    scenarios_of: ScenariosOf = plant_and_fault,
    seeds: Sequence[int] = (0,),
) -> None:
    """The sweep of one open choice over its plants: a ChoiceSweep per claim into ``result``."""
    seeds = list(seeds)
    draws = "seed 0" if seeds == [0] else f"data draws {'/'.join(map(str, seeds))}"
    methods = sw.methods if sw.methods is not None else methods
    for plant in sw.plants:
        verdicts: dict[str, list[str]] = {}
        notes: dict[str, list[str]] = {}
        for v in sw.values:
            _, df = run_option(out, plant, sw.option, v, methods, options, client, scenarios_of, seeds)
            if progress:
                progress(f"open choice {sw.option} = {json.dumps(v)} ({plant}): {len(df)} runs")
            per_draw: dict[str, list[Claim]] = {}
            for seed in seeds:
                for claim in claims_of(runs_of(df[df["seed"] == seed], plant)):
                    per_draw.setdefault(claim.id, []).append(claim)
            for cid, claims in per_draw.items():
                if len(claims) != len(seeds):
                    continue  # not evaluable on some draw (failed task): the value is left out below
                verdicts.setdefault(cid, []).append(over_draws([c.verdict for c in claims]))
                extra = "" if len(claims) == 1 else f" (draws: {', '.join(c.verdict for c in claims)})"
                notes.setdefault(cid, []).append(f"{_fmt(v)}: {claims[0].comment}{extra}")
        for cid, vs in verdicts.items():
            if len(vs) != len(sw.values):
                continue  # the claim could not be evaluated for some value (failed task)
            result.setdefault(cid, []).append(
                ChoiceSweep(
                    sw.label,
                    [_fmt(v) for v in sw.values],
                    vs,
                    used=_fmt(sw.used),
                    where=f"campaign engine, C++ episodes, {draws} without jitter, {out}",
                    note=" | ".join(notes[cid]),
                )
            )
