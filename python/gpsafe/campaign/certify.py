"""Certificates: per cell (scenario × method × options), the empirical violation rate with its
exact 95 % Clopper–Pearson interval, compared with the target violation probability ``rho``.

Verdicts: **certified** (upper bound < ρ: the violation probability is below ρ at 95 %
confidence), **refuted** (lower bound > ρ), **undecided** (the interval contains ρ: more seeds),
**error** (a task of the cell failed: the runs that did not fail are no certificate — a failure
may hide exactly the unsafe case — so the cell has none until its errors are fixed).

The target of a cell (:func:`cell_target`) is the ``ρ`` the user states; if none is stated, the
``ρ`` the method's ``ψ`` implies (Lemma 2.1.1 as a lower bound: ``B = 0`` and the information gain
of each seed's data, :mod:`gpsafe.learning.bounds`; the largest over the cell's seeds), where it
is defined, else :data:`DEFAULT_RHO`.

The sequential mode of the engine stops a cell once it is decided (:func:`decided`). Looking at
the interval after every seed is a form of optional stopping: the stopped cells' 95 % intervals
are then not exact 95 % intervals any more (their coverage is lower); a certificate meant to be
quoted should come from a fixed number of seeds, or use a smaller per-look level.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from scipy.stats import beta as _beta

__all__ = [
    "DEFAULT_RHO",
    "Certificate",
    "cell_target",
    "certificates",
    "clopper_pearson",
    "decided",
    "implied_of",
    "verdict",
]

CONFIDENCE = 0.95
#: the target of a cell when no rho is stated and the method's psi implies none
DEFAULT_RHO = 0.05
STATED, IMPLIED, FALLBACK = "stated", "implied by ψ (Lemma 2.1.1)", "default: ψ implies no ρ"


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper–Pearson) confidence interval of a binomial proportion k/n."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(_beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(_beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def _metric(metrics: Any, name: str) -> float:
    """The ``name`` entry of a row's metrics (a dict, or its JSON in a stored table); NaN when
    absent."""
    if isinstance(metrics, str):
        metrics = json.loads(metrics) if metrics else {}
    v = (metrics or {}).get(name, math.nan)
    return float(v) if v is not None else math.nan


def implied_of(metrics: Any) -> float:
    """The ``rho_implied`` entry of a row's metrics; NaN when the method's ψ implies none (or it
    has no GP bound)."""
    return _metric(metrics, "rho_implied")


def cell_target(rho: float | None, implied: Iterable[float]) -> tuple[float, str]:
    """``(target ρ, where it comes from)`` of a cell: the stated ``rho``; else the largest implied
    ``ρ`` of its runs if every run has one; else :data:`~gpsafe.campaign.certify.DEFAULT_RHO`."""
    if rho is not None:
        return float(rho), STATED
    vals = [float(v) for v in implied]
    if vals and all(math.isfinite(v) for v in vals):
        return max(vals), IMPLIED
    return DEFAULT_RHO, FALLBACK


def verdict(k: int, n: int, rho: float, confidence: float = CONFIDENCE) -> str:
    """``"certified"``, ``"refuted"`` or ``"undecided"``: ``k`` violations in ``n`` runs against the
    allowed rate ``rho``, from the Clopper–Pearson interval at ``confidence``."""
    if n <= 0:
        return "undecided"
    lo, hi = clopper_pearson(k, n, confidence)
    if hi < rho:
        return "certified"
    if lo > rho:
        return "refuted"
    return "undecided"


def decided(n: int, k: int, rho: float, confidence: float = CONFIDENCE) -> bool:
    """Whether ``k`` violations in ``n`` runs already decide the comparison with ``rho``."""
    return verdict(k, n, rho, confidence) != "undecided"


@dataclass
class Certificate:
    scenario: str
    method: str
    label: str
    options: str
    runs: int
    violations: int
    errors: int
    rho: float
    min_h_mean: float
    min_h_min: float
    time_to_target_median: float
    reached: float  # fraction of runs that reached the target (NaN: no runs)
    mean_margin: float
    rho_source: str = STATED  # where the target rho comes from (cell_target)

    @property
    def rate(self) -> float:
        return self.violations / self.runs if self.runs else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        return clopper_pearson(self.violations, self.runs, CONFIDENCE)

    @property
    def verdict(self) -> str:
        if self.errors:
            return "error"
        return verdict(self.violations, self.runs, self.rho)


def certificates(df: Any, rho: float | None) -> list[Certificate]:
    """One :class:`Certificate` per (scenario, method, options) of a result table (pandas);
    ``rho=None``: each cell's target from :func:`~gpsafe.campaign.certify.cell_target`."""
    import numpy as np

    out = []
    if len(df) == 0:
        return out
    for (sc, method, opts), cell in df.groupby(["scenario", "method", "options"], sort=False):
        ok = cell[cell["error"].isna()]
        target, source = cell_target(rho, (implied_of(m) for m in ok["metrics"]))
        ttt = ok["time_to_target"].to_numpy(dtype=float)
        reached = np.isfinite(ttt)
        # a scenario's goal is a predicate without a time: its rows carry metrics["goal"] (0 or 1)
        goal = np.array([_metric(m, "goal") for m in ok["metrics"]], dtype=float)
        if not reached.any() and np.isfinite(goal).any():
            reached = goal == 1.0
        out.append(
            Certificate(
                scenario=sc,
                method=method,
                label=str(cell["label"].iloc[0]),
                options=opts,
                runs=len(ok),
                violations=int(ok["violation"].astype(bool).sum()),
                errors=len(cell) - len(ok),
                rho=target,
                min_h_mean=float(ok["min_h_true"].mean()) if len(ok) else math.nan,
                min_h_min=float(ok["min_h_true"].min()) if len(ok) else math.nan,
                time_to_target_median=float(np.median(ttt[reached])) if reached.any() else math.nan,
                reached=float(reached.mean()) if len(ok) else math.nan,
                mean_margin=float(ok["mean_margin"].mean()) if len(ok) else math.nan,
                rho_source=source,
            )
        )
    return out
