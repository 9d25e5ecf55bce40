"""The GP error bound of Lemma 2.1.1 and what a data set says about it.

Lemma 2.1.1: if the unknown function has RKHS norm at most ``B``, then with probability at least
``1 − ρ`` the bound ``|μ(x) − Δ(x)| ≤ ψ σ(x)`` holds for all ``x`` with
``ψ = sqrt(2B + 300 γ ln³((N + 1)/ρ))``, ``γ`` the maximum information gain of ``N`` points.
:func:`lemma_psi` and :func:`lemma_rho` are the two directions of that formula.

``γ`` is a maximum over every set of ``N`` points; the information gain of the data actually
used (:func:`information_gain`) is a lower bound of it, and ``B = 0`` the most favourable norm.
With both, :func:`lemma_rho` gives a **lower bound** of the ``ρ`` a method's ``ψ`` implies: a
certificate against it claims at least as much as the lemma would. When even that bound is not
below 1, the ``ψ`` implies no ``ρ`` at all.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["implied_rho", "information_gain", "lemma_psi", "lemma_rho"]


def _check(name: str, value: float, low: float, strict: bool) -> float:
    v = float(value)
    if not math.isfinite(v) or v < low or (strict and v == low):
        raise ValueError(f"{name} must be {'>' if strict else '>='} {low:g} and finite, got {value!r}")
    return v


def lemma_psi(rho: float, rkhs_bound: float, info_gain: float, n: int) -> float:
    """``ψ = sqrt(2B + 300 γ ln³((N + 1)/ρ))`` of Lemma 2.1.1 for ``ρ ∈ (0, 1)``."""
    rho = _check("rho", rho, 0.0, True)
    if rho >= 1.0:
        raise ValueError(f"rho must be < 1, got {rho!r}")
    b = _check("rkhs_bound", rkhs_bound, 0.0, False)
    g = _check("info_gain", info_gain, 0.0, False)
    if int(n) != n or n < 0:
        raise ValueError(f"n must be an integer >= 0, got {n!r}")
    return math.sqrt(2.0 * b + 300.0 * g * math.log((n + 1) / rho) ** 3)


def lemma_rho(psi: float, rkhs_bound: float, info_gain: float, n: int) -> float | None:
    """The ``ρ`` for which :func:`lemma_psi` gives ``psi``: ``(N + 1)·exp(−((ψ² − 2B)/(300γ))^{1/3})``;
    ``None`` when no ``ρ < 1`` gives it (``ψ`` too small for the lemma)."""
    psi = _check("psi", psi, 0.0, True)
    b = _check("rkhs_bound", rkhs_bound, 0.0, False)
    g = _check("info_gain", info_gain, 0.0, False)
    if int(n) != n or n < 0:
        raise ValueError(f"n must be an integer >= 0, got {n!r}")
    excess = psi * psi - 2.0 * b
    if excess <= 0.0:
        return None
    if g == 0.0:
        return 0.0  # nothing learned, nothing to bound: the lemma holds with any rho
    rho = (n + 1) * math.exp(-((excess / (300.0 * g)) ** (1.0 / 3.0)))
    return rho if rho < 1.0 else None


def implied_rho(psis: Sequence[float], info_gain: float, n: int, rkhs_bound: float = 0.0) -> float | None:
    """The ``ρ`` several ``ψ`` bounds of one method imply together (union bound: the sum of each
    one's :func:`lemma_rho`); ``None`` when one of them implies none or the sum is not below 1."""
    total = 0.0
    for psi in psis:
        r = lemma_rho(psi, rkhs_bound, info_gain, n)
        if r is None:
            return None
        total += r
    return total if total < 1.0 else None


def information_gain(gp: object) -> float:
    """``½ log det(I + K/σ²)`` over a GP's training points (``K`` its prior covariance, ``σ²`` its
    noise variance with the model's jitter): the information the data carry about the function,
    a lower bound of the maximum gain ``γ`` over as many points."""
    from gpsafe import _core

    core = gp if isinstance(gp, _core.StructuredGP) else gp.native  # type: ignore[attr-defined]
    X = np.asarray(core.X, dtype=float)
    n = X.shape[0]
    if n == 0:
        return 0.0
    W = np.asarray(core.W, dtype=float) if core.weighted else np.ones((n, 1))
    K = np.zeros((n, n))
    for p, part in enumerate(core.parts):
        Z = X / np.asarray(part.length_scales, dtype=float)
        sq = np.sum(Z * Z, axis=1)
        D = np.maximum(sq[:, None] + sq[None, :] - 2.0 * Z @ Z.T, 0.0)
        K += np.outer(W[:, p], W[:, p]) * part.signal_std**2 * np.exp(-0.5 * D)
    noise = core.noise_std**2 + core.jitter
    L = np.linalg.cholesky(np.eye(n) + K / noise)
    return float(np.sum(np.log(np.diag(L))))
