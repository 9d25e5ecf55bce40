"""Feasibility diagnostics of one cone ``‖M u + c‖ ≤ a + bᵀu`` (Theorem 6.4.1, Lemmas 6.4.2/6.4.3).

The thesis states the conditions for the EGPBarrier cone ``ψ_g ‖diag(k̂) u‖ ≤ a + b u``, i.e.
``c = 0`` and ``MᵀM = ψ_g² K̂`` with ``K̂ = diag(k̂²)``: the ``k̂_i`` of (6.20), (6.28) are already
standard deviations, so the cone is ``ψ_g ‖diag(k̂) u‖``, not ``sqrt(uᵀ diag(k̂) u)`` (as
``docs/chapter6.md`` records).  Here they are evaluated for a general ``M`` with ``MᵀM`` in the
place of ``ψ_g² K̂`` and ``c`` ignored by the lemmas (they are printed for ``c = 0``):

* ``theorem_6_4_1`` — whether *some* ``u ∈ R^m`` (no input box, no other constraint) satisfies the
  cone.  Computed exactly from the dual ``min_u ‖Mu + c‖ − bᵀu = max{wᵀc : Mᵀw = b, ‖w‖ ≤ 1}``.
* ``lemma_6_4_2`` — ``1 − b (MᵀM)⁻¹ bᵀ ≤ 0`` ("necessary" in the thesis; it is not: ``u = 0`` is
  feasible whenever ``a ≥ ‖c‖``).
* ``lemma_6_4_3`` — ``ζ = λ_min(MᵀM − bᵀb) ≤ 0`` ("sufficient" in the thesis; with an input box it
  is not).

They are *diagnostics*: the verdict on feasibility is the solver's, with its verified certificate
(:attr:`ConeDiagnostics.solver_feasible`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ConeDiagnostics", "cone_diagnostics"]


@dataclass(frozen=True)
class ConeDiagnostics:
    """Thesis feasibility conditions of one cone at one step, next to the solver's verdict."""

    name: str
    theorem_6_4_1: bool
    lemma_6_4_2_value: float
    lemma_6_4_2: bool | None
    zeta: float
    lemma_6_4_3: bool
    solver_feasible: bool | None


def _unconstrained_cone_feasible(M: np.ndarray, c: np.ndarray, a: float, b: np.ndarray) -> bool:
    """Exact test of ``∃u: ‖Mu + c‖ ≤ a + bᵀu`` (Theorem 6.4.1's condition, no box)."""
    scale = 1.0 + np.abs(M).max(initial=0.0) + np.abs(b).max(initial=0.0) + np.abs(c).max(initial=0.0)
    w0, *_ = np.linalg.lstsq(M.T, b, rcond=None)
    if np.linalg.norm(M.T @ w0 - b) > 1e-10 * scale:
        return True  # b has a component outside range(Mᵀ): a + bᵀu − ‖Mu + c‖ is unbounded above
    n0 = float(w0 @ w0)
    if n0 > 1.0 + 1e-12:
        return True  # dual infeasible: the primal minimum is −∞
    # w = w0 + n, n ∈ null(Mᵀ) ⟂ w0: max wᵀc = w0ᵀc + sqrt(1 − ‖w0‖²) ‖P_null c‖
    proj = c - M @ np.linalg.lstsq(M, c, rcond=None)[0]
    best = float(w0 @ c) + np.sqrt(max(0.0, 1.0 - n0)) * float(np.linalg.norm(proj))
    return best <= a + 1e-12 * scale


def cone_diagnostics(
    name: str, M: np.ndarray, c: np.ndarray, a: float, b: np.ndarray, solver_feasible: bool | None = None
) -> ConeDiagnostics:
    """Evaluate Theorem 6.4.1 and Lemmas 6.4.2/6.4.3 for ``‖M u + c‖ ≤ a + bᵀu``."""
    M = np.atleast_2d(np.asarray(M, dtype=float))
    c = np.asarray(c, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    a = float(a)
    G = M.T @ M
    try:
        value = 1.0 - float(b @ np.linalg.solve(G, b))
        holds: bool | None = value <= 0.0
        if not np.isfinite(value) or np.linalg.cond(G) > 1e14:
            value, holds = float("nan"), None
    except np.linalg.LinAlgError:
        value, holds = float("nan"), None
    zeta = float(np.linalg.eigvalsh(G - np.outer(b, b)).min())
    return ConeDiagnostics(
        name=name,
        theorem_6_4_1=_unconstrained_cone_feasible(M, c, a, b),
        lemma_6_4_2_value=value,
        lemma_6_4_2=holds,
        zeta=zeta,
        lemma_6_4_3=zeta <= 0.0,
        solver_feasible=solver_feasible,
    )
