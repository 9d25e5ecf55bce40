"""Rare events: small violation probabilities under a scenario's uniform law on ``space``.

:func:`rare_event` estimates ``p = P(violation)`` when every point of the box ``scenario.space``
is equally likely (the law of ``scenario.draw(seed)``), by **importance sampling whose sampler is
fitted by the multilevel cross-entropy method** (Rubinstein & Kroese, *The Cross-Entropy Method*,
2004, ch. 3; Botev & Kroese's notation):

1. On the unit cube (the box mapped affinely, so likelihood ratios are unchanged) the sampler is
   a *defensive mixture* ``q = λ·U + (1 − λ)·∏_j TN(μ_j, σ_j; [0, 1])``: uniform with weight
   ``λ`` (default 0.1) and a product of truncated normals, starting at the centre with ``σ = 1``.
2. Each level draws ``n_level`` points from ``q``, runs them (Dask, keyed, resumable), and takes
   the level ``γ = max(quantile of Outcome.worst, −tolerance)``; the points at or below ``γ`` refit
   ``μ, σ`` by likelihood-ratio-weighted moments (the CE update of this family, ``σ ≥ min_sigma``).
   It stops when ``γ`` reaches the violation threshold (``worst < −tolerance`` *is* a violation),
   or when the levels stall (a level not below the lowest one before its predecessor, as when ``σ``
   sits at its floor) while the
   level holds at least 10 violations: the sampler is then fitted to those.
3. The final sampler, fixed before it is used, draws ``n_final`` fresh points:
   ``p̂ = mean(1{violated}·w)``, ``w = 1/q(u)`` (the uniform density is 1), standard error
   ``sd(1{violated}·w)/√n_final`` and a 95 % normal interval.

**Assumptions** (also in :attr:`RareEstimate.assumptions`): the law is uniform on the box (and
whatever the seed draws outside it, independently per episode); the final points are independent
draws from a sampler chosen before them; the weights are bounded by ``1/λ`` (the defensive
component), so ``p̂`` is unbiased with finite variance and the interval is the central-limit
approximation — asymptotic, trustworthy when the final sample holds enough violations (``hits``;
below about 30 the interval is flagged as unreliable). A region of violations the fitted sampler
never visits is seen only through the defensive component: the estimate can then be low with an
interval that does not show it — the reason this result is an **estimate**, and the plain-MC
Clopper–Pearson bound of a campaign remains the certificate. :func:`plain_monte_carlo` gives that
bound on the same evaluations (and validates the estimate where plain MC is affordable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.campaign.points import Evaluation, PointRunner, count_arg

__all__ = ["MonteCarlo", "RareEstimate", "plain_monte_carlo", "rare_event"]

ASSUMPTIONS = (
    "uniform law on the box (what the seed draws outside it independent per episode); final points "
    "drawn independently from a sampler fixed before them; weights bounded by 1/lambda (defensive "
    "uniform component), so the estimate is unbiased with finite variance; the 95 % interval is the "
    "normal (central-limit) approximation, reliable with enough violations in the final sample; a "
    "violation region the fitted sampler misses is seen only through the defensive component"
)
LABEL = "rare-event ESTIMATE (cross-entropy importance sampling), not a certificate"
_Z95 = 1.959963984540054
#: violations a stalled level needs before the sampler is fitted to them (and the levels stop)
_MIN_ELITE = 10


@dataclass
class RareEstimate:
    """A violation probability estimated by importance sampling (see the module doc)."""

    p: float
    interval: tuple[float, float]
    std: float  # standard error of p
    episodes: int  # all episodes: the levels and the final sample
    n_final: int
    hits: int  # violations in the final sample
    levels: list[float]
    ess: float  # effective sample size of the violating final points (Kish)
    sampler: dict[str, Any]
    reliable: bool
    assumptions: str = ASSUMPTIONS
    label: str = LABEL
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def rel_error(self) -> float:
        """Standard error over the estimate (the coefficient of variation of ``p``)."""
        return self.std / self.p if self.p > 0 else math.inf

    def summary(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "p": self.p,
            "interval95": [v if math.isfinite(v) else None for v in self.interval],  # strict JSON
            "std": self.std,
            "rel_error": self.rel_error if math.isfinite(self.rel_error) else None,
            "episodes": self.episodes,
            "n_final": self.n_final,
            "hits": self.hits,
            "levels": self.levels,
            "ess": self.ess,
            "reliable": self.reliable,
            "sampler": self.sampler,
            "assumptions": self.assumptions,
            **self.extra,
        }


@dataclass
class MonteCarlo:
    """Plain Monte Carlo on the uniform law: the certificate's Clopper–Pearson interval."""

    violations: int
    episodes: int
    interval: tuple[float, float]

    @property
    def p(self) -> float:
        return self.violations / self.episodes

    @property
    def std(self) -> float:
        return math.sqrt(self.p * (1 - self.p) / self.episodes)

    def summary(self) -> dict[str, Any]:
        return {
            "label": "plain Monte Carlo (Clopper-Pearson 95 %)",
            "p": self.p,
            "interval95": list(self.interval),
            "violations": self.violations,
            "episodes": self.episodes,
        }


# ------------------------------------------------------------------------------ the sampler family
class _Mixture:
    """``λ·U[0,1]^d + (1-λ)·∏ TN(μ_j, σ_j; [0, 1])``: draws and the exact density."""

    def __init__(self, mu: np.ndarray, sigma: np.ndarray, lam: float) -> None:
        self.mu, self.sigma, self.lam = np.asarray(mu, float), np.asarray(sigma, float), float(lam)

    def _tn(self) -> Any:
        from scipy.stats import truncnorm

        a, b = (0.0 - self.mu) / self.sigma, (1.0 - self.mu) / self.sigma
        return truncnorm(a, b, loc=self.mu, scale=self.sigma)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        d = self.mu.size
        u = self._tn().rvs(size=(n, d), random_state=rng)
        uni = rng.uniform(size=n) < self.lam
        u[uni] = rng.uniform(size=(int(uni.sum()), d))
        return np.clip(u, 0.0, 1.0)

    def density(self, u: np.ndarray) -> np.ndarray:
        return self.lam + (1.0 - self.lam) * np.prod(self._tn().pdf(u), axis=1)

    def describe(self) -> dict[str, Any]:
        return {"mu": self.mu.tolist(), "sigma": self.sigma.tolist(), "defensive": self.lam}


def _run(runner: PointRunner, units: np.ndarray, rng: np.random.Generator) -> list[Evaluation]:
    """Episodes at ``units`` (unit cube), each with its own seed from ``rng``."""
    return runner.evaluate_unit(units, rng.integers(0, 2**31 - 1, size=len(units)).tolist())


def rare_event(
    scenario: str,
    controller: str,
    out: str | Path,
    *,
    n_level: int = 500,
    n_final: int = 2000,
    quantile: float = 0.1,
    max_levels: int = 12,
    defensive: float = 0.1,
    min_sigma: float = 0.01,
    seed: int = 0,
    **cluster: Any,
) -> RareEstimate:
    """Estimate the violation probability of ``controller`` on ``scenario`` (module doc).

    ``n_level``: episodes per cross-entropy level; ``n_final``: episodes of the final estimate;
    ``quantile``: the elite fraction of a level; ``defensive``: the uniform weight ``λ`` of the
    sampler (in (0, 1)); ``min_sigma``: the floor of each ``σ_j`` (unit-cube units). ``cluster``:
    ``client=``, ``scheduler=``, ``n_workers=``, ``batch=`` of :class:`PointRunner`."""
    n_level, n_final = count_arg(n_level, "n_level", 10), count_arg(n_final, "n_final", 10)
    max_levels = count_arg(max_levels, "max_levels")
    for what, v, lo, hi in (("quantile", quantile, 0, 0.5), ("defensive", defensive, 0, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo < v < hi:
            raise ValueError(f"{what} must be in ({lo}, {hi}), got {v!r}")
    if isinstance(min_sigma, bool) or not isinstance(min_sigma, (int, float)) or not 0 < min_sigma <= 1:
        raise ValueError(f"min_sigma must be in (0, 1], got {min_sigma!r}")
    rng = np.random.default_rng([int(seed), 3])
    with PointRunner(scenario, controller, out, **cluster) as runner:
        tol = float(runner.scenario.tolerance)
        d = len(runner.names)
        q = _Mixture(np.full(d, 0.5), np.ones(d), defensive)
        levels: list[float] = []
        episodes = 0
        for _ in range(max_levels):
            u = q.sample(n_level, rng)
            evals = _run(runner, u, rng)
            episodes += len(evals)
            s = np.array([e.worst for e in evals])
            fail = np.array([e.violated for e in evals])
            gamma = max(float(np.quantile(s, quantile)), -tol)
            # stalled (the sampler's spread floor): no new low for two levels, but violations seen
            stalled = len(levels) >= 2 and gamma >= min(levels[:-1]) and int(fail.sum()) >= _MIN_ELITE
            if stalled:
                gamma = -tol
            elite = fail if gamma <= -tol else s <= gamma
            levels.append(gamma)
            w = 1.0 / q.density(u[elite])
            w = w / w.sum()
            mu = w @ u[elite]
            sigma = np.sqrt(np.maximum(w @ (u[elite] - mu) ** 2, 0.0))
            q = _Mixture(mu, np.maximum(sigma, float(min_sigma)), defensive)
            if gamma <= -tol:
                break
        u = q.sample(n_final, rng)
        evals = _run(runner, u, rng)
        episodes += len(evals)
        fail = np.array([e.violated for e in evals], dtype=float)
        y = fail / q.density(u)
        p = float(y.mean())
        std = float(y.std(ddof=1) / math.sqrt(n_final))
        hits = int(fail.sum())
        wf = y[fail > 0]
        ess = float(wf.sum() ** 2 / (wf**2).sum()) if hits else 0.0
        reached = levels[-1] <= -tol
        extra = {"reached_violation_level": reached, "ran": runner.ran, "cached": runner.cached}
    return RareEstimate(
        p=p,
        interval=(max(0.0, p - _Z95 * std), p + _Z95 * std) if hits else (0.0, math.nan),
        std=std,
        episodes=episodes,
        n_final=n_final,
        hits=hits,
        levels=levels,
        ess=ess,
        sampler=q.describe(),
        reliable=bool(hits >= 30 and reached),
        extra=extra,
    )


def plain_monte_carlo(
    scenario: str,
    controller: str,
    out: str | Path,
    *,
    episodes: int = 1000,
    seed: int = 0,
    batch_size: int = 512,
    **cluster: Any,
) -> MonteCarlo:
    """``episodes`` points uniform in the box (the same evaluations as :func:`rare_event`'s, keyed
    and resumable): violations and the exact 95 % Clopper–Pearson interval."""
    from gpsafe.campaign.certify import clopper_pearson

    episodes = count_arg(episodes, "episodes")
    rng = np.random.default_rng([int(seed), 4])
    k = 0
    with PointRunner(scenario, controller, out, **cluster) as runner:
        d = len(runner.names)
        for i in range(0, episodes, batch_size):
            n = min(batch_size, episodes - i)
            k += sum(e.violated for e in _run(runner, rng.uniform(size=(n, d)), rng))
    return MonteCarlo(k, episodes, clopper_pearson(k, episodes))
