"""Falsification: search a scenario's ``space`` for the worst case of a controller.

:func:`falsify` minimises :attr:`gpsafe.sim.Outcome.worst` (the lowest safety value of a run, in
units of each function's scale; below ``-tolerance`` is a violation) over the box
``scenario.space`` with **CMA-ES** (the ``cma`` package): the box is mapped to the unit cube, the
search starts at its centre with step ``sigma0`` (a fraction of each side) and ``cma``'s bound
handling keeps every candidate inside. Why CMA-ES rather than the cross-entropy method: the
objective is a black box of a few to a few tens of continuous variables, often ill-conditioned
and with correlated directions (a fault's size against its onset); CMA-ES adapts a full
covariance and a step size with the established default settings (population ``4 + 3 ln d``), so
it needs no tuning per scenario, and it is invariant to the box's units. The cross-entropy method
is used where it is built for: fitting the importance sampler of a rare-event estimate
(:mod:`gpsafe.campaign.rare`).

Every generation is one batch of episodes on Dask (:class:`~gpsafe.campaign.points.PointRunner`:
keyed by scenario, controller, point, seed and version; resumable). All candidates share one seed
(the noise stream and anything drawn outside the box), so the objective is deterministic and a
rerun asks for the same points. The result's :class:`Counterexample` is the scenario and
controller specs + the point + the seed: it replays bit-identically (:meth:`Counterexample.replay`,
:meth:`Counterexample.figure`). :func:`random_search` is the baseline at the same budget.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.campaign.points import Evaluation, PointRunner, count_arg

__all__ = ["Counterexample", "Search", "falsify", "level_ratio", "random_search"]


@dataclass(frozen=True)
class Counterexample:
    """The worst point found: replays as ``scenario.draw_at(values, seed=seed)`` with the controller."""

    scenario: str
    controller: str
    values: dict[str, float]
    seed: int
    worst: float
    violated: bool
    min_h: dict[str, float]

    @classmethod
    def of(cls, e: Evaluation) -> Counterexample:
        return cls(e.scenario, e.controller, dict(e.values), e.seed, e.worst, e.violated, dict(e.min_h))

    def _evaluation(self) -> Evaluation:
        return Evaluation(
            self.scenario, self.controller, self.values, self.seed, "", self.worst, self.violated, self.min_h
        )

    def replay(self) -> tuple[Any, Any]:
        """``(trajectory, outcome)`` of this episode, run here (the same as the search's)."""
        return self._evaluation().replay()

    def figure(self, path: str | Path | None = None) -> Any:
        """A figure of the replayed run: each safety function on the true state over time (and
        the inputs); saved to ``path`` when given."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        traj, out = self.replay()
        fig, (ax, bx) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for k in out.min_h:
            ax.plot(traj.t, traj[f"true.{k}"], label=f"{k} (min {out.min_h[k]:.3g})")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel("h on the true state")
        ax.legend(fontsize=8)
        ax.set_title(
            f"counterexample: {'violated' if out.violated else 'not violated'}, worst {out.worst:.3g}",
            fontsize=9,
        )
        bx.plot(traj.t, traj.u)
        bx.set_xlabel("t [s]")
        bx.set_ylabel("u")
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
        return fig

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "values": self.values,
            "seed": self.seed,
            "worst": self.worst,
            "violated": self.violated,
            "min_h": self.min_h,
        }


@dataclass
class Search:
    """What a search did: every evaluation in order, the best one, when the first violation came."""

    method: str
    evaluations: list[Evaluation]
    ran: int  # episodes run by this call (the rest were in the store)
    cached: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return len(self.evaluations)

    @property
    def best(self) -> Counterexample:
        return Counterexample.of(min(self.evaluations, key=lambda e: e.worst))

    @property
    def violations(self) -> int:
        return sum(e.violated for e in self.evaluations)

    @property
    def first_violation(self) -> int | None:
        """Episodes until the first violation (1-based), ``None`` if none."""
        return next((i + 1 for i, e in enumerate(self.evaluations) if e.violated), None)

    def best_so_far(self) -> np.ndarray:
        """The lowest ``worst`` after each episode."""
        return np.minimum.accumulate(np.array([e.worst for e in self.evaluations]))

    def episodes_to(self, level: float) -> int | None:
        """Episodes until ``worst <= level`` first (1-based), ``None`` if never."""
        hit = np.nonzero(self.best_so_far() <= level)[0]
        return int(hit[0]) + 1 if hit.size else None

    def summary(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "episodes": self.episodes,
            "violations": self.violations,
            "first_violation": self.first_violation,
            "best": self.best.to_json(),
            "ran": self.ran,
            "cached": self.cached,
            **self.extra,
        }


def _runner(scenario: str, controller: str, out: str | Path, kw: Mapping[str, Any]) -> PointRunner:
    return PointRunner(scenario, controller, out, **kw)


def falsify(
    scenario: str,
    controller: str,
    out: str | Path,
    *,
    budget: int = 200,
    sigma0: float = 0.3,
    popsize: int | None = None,
    seed: int = 0,
    stop_on_violation: bool = False,
    restart_after: int | None = None,
    **cluster: Any,
) -> Search:
    """CMA-ES on ``scenario.space`` for the lowest ``Outcome.worst`` of ``controller`` (module doc).

    ``budget``: episodes at most (whole generations; the last one is cut to fit). ``sigma0``: the
    initial step as a fraction of each side of the box. ``popsize``: candidates per generation
    (default CMA-ES's ``4 + 3 ln d``). ``seed``: of the optimiser and of every episode.
    ``stop_on_violation``: stop after the generation holding the first violation.
    ``restart_after``: restart CMA-ES from a uniform random point of the box (same ``sigma0`` and
    population, seeded from ``seed``) after that many generations without a lower ``worst`` in
    the current run, or when CMA-ES stops by itself (default ``None``: no restarts; a run that
    stops ends the search). ``cluster``: ``client=``, ``scheduler=``, ``n_workers=``, ``batch=``
    of :class:`PointRunner`."""
    import cma

    budget = count_arg(budget, "budget (episodes)")
    if not (isinstance(sigma0, (int, float)) and 0 < sigma0 <= 1):
        raise ValueError(f"sigma0 is a fraction of the box: in (0, 1], got {sigma0!r}")
    if restart_after is not None:
        restart_after = count_arg(restart_after, "restart_after (generations)")
    runner = _runner(scenario, controller, out, cluster)
    try:
        names = runner.names
        d = len(names)
        if d < 2:
            raise ValueError(
                f"CMA-ES needs a space of at least 2 variables, scenario has {names}: use random_search"
            )
        opts: dict[str, Any] = {
            "bounds": [0.0, 1.0],
            "seed": int(seed) + 1,  # cma: seed 0 means "from the clock"
            "verbose": -9,
            "maxfevals": budget,
        }
        if popsize is not None:
            opts["popsize"] = int(popsize)
        es = cma.CMAEvolutionStrategy([0.5] * d, float(sigma0), opts)
        starts = np.random.default_rng([int(seed), 3])
        evals: list[Evaluation] = []
        c0, r0 = runner.cached, runner.ran
        restarts, stale, run_best, starts_at = 0, 0, math.inf, []
        while len(evals) < budget:
            if es.stop() or (restart_after is not None and stale >= restart_after):
                if restart_after is None:
                    break
                restarts += 1
                starts_at.append(len(evals))
                opts["seed"] = int(seed) + 1 + 1000 * restarts
                es = cma.CMAEvolutionStrategy(list(starts.uniform(size=d)), float(sigma0), opts)
                stale, run_best = 0, math.inf
            cand = es.ask()
            cand = cand[: budget - len(evals)]
            got = runner.evaluate_unit(np.clip(cand, 0.0, 1.0), [int(seed)] * len(cand))
            evals.extend(got)
            if len(cand) == es.popsize:
                es.tell(cand, [e.worst for e in got])
            low = min(e.worst for e in got)
            stale, run_best = (0, low) if low < run_best else (stale + 1, run_best)
            if stop_on_violation and any(e.violated for e in got):
                break
        extra = {"seed": int(seed), "restarts": restarts, "restarted_at": starts_at}
        return Search("cma-es", evals, runner.ran - r0, runner.cached - c0, extra)
    finally:
        runner.close()


def random_search(
    scenario: str,
    controller: str,
    out: str | Path,
    *,
    budget: int = 200,
    seed: int = 0,
    batch_size: int = 64,
    **cluster: Any,
) -> Search:
    """The baseline: ``budget`` points uniform in the box (the scenario's own law), same seed for
    every episode as :func:`falsify`; evaluated in batches of ``batch_size`` on Dask."""
    budget = count_arg(budget, "budget (episodes)")
    batch_size = count_arg(batch_size, "batch_size")
    runner = _runner(scenario, controller, out, cluster)
    try:
        rng = np.random.default_rng([int(seed), 2])
        units = rng.uniform(size=(budget, len(runner.names)))
        evals: list[Evaluation] = []
        c0, r0 = runner.cached, runner.ran
        for i in range(0, budget, batch_size):
            chunk = units[i : i + batch_size]
            evals.extend(runner.evaluate_unit(chunk, [int(seed)] * len(chunk)))
        return Search("random", evals, runner.ran - r0, runner.cached - c0, {"seed": int(seed)})
    finally:
        runner.close()


def level_ratio(search: Search, baseline: Search) -> dict[str, Any]:
    """Side by side: the baseline's best level and the episodes each needed to reach it."""
    level = float(baseline.best.worst)
    n_s, n_b = search.episodes_to(level), baseline.episodes_to(level)
    return {
        "level": level,
        "search_episodes": n_s,
        "baseline_episodes": n_b,
        "ratio": (n_s / baseline.episodes) if n_s is not None else math.nan,
    }
