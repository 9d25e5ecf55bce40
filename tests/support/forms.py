"""Test oracle: the thesis constraints as numbers for a hand-built :class:`~gpsafe.control.SafetyFilter`.

Each ``*_row``/``*_cone`` function turns one step's numbers (barrier terms, GP posterior, fault
bounds) into the data of one :class:`~gpsafe.control.program.filter.LinearConstraint` (``a``, ``b``) or
:class:`~gpsafe.control.program.filter.ConeConstraint` (``a``, ``b``, ``M``, ``c``), all in the filter's
convention ``a + bᵀu (+ δ) ≥ 0`` and ``‖M u + c‖ ≤ a + bᵀu``.  Here ``a_x``, ``b_x`` are the HOCBF
terms ``a(x) = L_f β_{r−1} + α_r(β_{r−1})`` and ``b(x) = L_g L_f^{r−1} h`` of
:class:`gpsafe.barriers.HOCBF`.

These are the formulas of the thesis for users who write their own filter step; the composed
controllers (:class:`~gpsafe.control.SafeController`) write the same data once, symbolically,
through their constraint blocks (:mod:`gpsafe.control.composition.blocks`), which also run in the C++ episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "braking_law",
    "clf_row",
    "egp_cone",
    "fault_margin",
    "gain_fault_cone",
    "hocbf_row",
    "joint_cone",
    "set_cone",
    "set_row",
]


def _vec(x: Any) -> np.ndarray:
    return np.atleast_1d(np.asarray(x, dtype=float)).reshape(-1)


def hocbf_row(
    a_x: float, b_x: Any, m_h: float = 0.0, sigma_h: float = 0.0, psi: float = 0.0, du_max: float = 0.0
) -> tuple[float, np.ndarray]:
    """(4.3), (4.14c), (4.19): ``a + m_h − ψσ_h − ‖b‖Δu_F^max + b u ≥ 0``."""
    b = _vec(b_x)
    return float(a_x + m_h - psi * sigma_h - np.linalg.norm(b) * du_max), b


def clf_row(
    LfV: float,
    LgV: Any,
    xi: float,
    m_V: float = 0.0,
    sigma_V: float = 0.0,
    psi: float = 0.0,
    du_max: float = 0.0,
) -> tuple[float, np.ndarray]:
    """(4.14b), (4.17): ``L_fV + L_gV u + m_V + ψσ_V + ξ(V) ≤ δ − ‖L_gV‖Δu_F^max`` as the row
    ``a + bᵀu + δ ≥ 0`` (use it with a :class:`~gpsafe.control.program.filter.Slack`)."""
    g = _vec(LgV)
    return float(-(LfV + m_V + psi * sigma_V + xi + np.linalg.norm(g) * du_max)), -g


def gain_fault_cone(
    a_x: float,
    b_x: Any,
    theta_hat: Any,
    v_max: Any,
    m_h: float = 0.0,
    sigma_h: float = 0.0,
    psi: float = 0.0,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(5.21), (5.24): ``a + m_h − ψσ_h + b Θ̂ u ≥ ‖b‖ ‖v_max‖ ‖u‖``.

    ``v_max`` is the diagonal of ``v_max = diag(v_max^i)``; ``‖v_max‖`` is its spectral norm
    ``max_i |v_max^i|`` (the operator norm the proof of (5.20) uses)."""
    b = _vec(b_x)
    th = np.broadcast_to(_vec(theta_hat), b.shape)
    kappa = float(np.linalg.norm(b) * np.abs(_vec(v_max)).max())
    return float(a_x + m_h - psi * sigma_h), b * th, kappa * np.eye(b.size), np.zeros(b.size)


def fault_margin(
    b_x: Any, mu_g: Any, sigma_g: Any, psi_g_hat: Any, du_max: float, form: str = "bound"
) -> float:
    """``c(x)`` of (6.30): ``‖b‖Δu + ‖|μ_g| + ψ̂_g σ_g‖Δu`` (``form="bound"``, a true bound since ``|Δβ_g^i| ≤ |μ_g^i| + ψ̂ σ_g^i``)
    or the printed ``‖μ_g + ψ̂_g σ_g‖Δu`` (``form="thesis"``, kept for comparison)."""
    if form not in ("bound", "thesis"):
        raise ValueError(f"form must be 'bound' or 'thesis', got {form!r}")
    mu = _vec(mu_g)
    spread = np.broadcast_to(_vec(psi_g_hat), mu.shape) * _vec(sigma_g)
    inner = (np.abs(mu) if form == "bound" else mu) + spread
    return float((np.linalg.norm(_vec(b_x)) + np.linalg.norm(inner)) * du_max)


def egp_cone(
    a_x: float,
    b_x: Any,
    mu_f: float,
    sigma_f: float,
    psi_f: float,
    b_hat: Any,
    k_hat: Any,
    psi_g: float,
    c_x: float = 0.0,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(6.19), (6.30): ``ψ_g ‖diag(k̂) u‖ ≤ a + μ_f − ψ_fσ_f − c(x) + (b + b̂) u``.

    ``k̂_i`` is already a standard deviation (the cone uses ``‖diag(σ_g) u‖``, see docs/chapter6.md);
    ``c_x`` from :func:`fault_margin`."""
    b = _vec(b_x) + _vec(b_hat)
    k = np.broadcast_to(_vec(k_hat), b.shape)
    return float(a_x + mu_f - psi_f * sigma_f - c_x), b, psi_g * np.diag(k), np.zeros(b.size)


def joint_cone(
    a_x: float, b_x: Any, mean: Any, cov: Any, psi: float, c_x: float = 0.0
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Joint form ``a + b u + μᵀ[1; u] − c(x) ≥ ψ ‖Σ^{1/2} [1; u]‖`` for the posterior of
    ``(Δβ_f, Δβ_g^1..m)`` with mean ``μ`` (m+1) and covariance ``Σ`` ((m+1)²).

    Symbolic arguments: ``Σ`` is used through its upper Cholesky factor ``R`` (same cone; the
    semidefiniteness check cannot run on symbols)."""
    b = _vec(b_x)
    mu = _vec(mean)
    S = np.asarray(cov, dtype=float)
    n = b.size + 1
    if mu.size != n or S.shape != (n, n):
        raise ValueError(f"mean must have {n} entries and cov shape {(n, n)}")
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    if w.min() < -1e-12 * max(1.0, w.max()):
        raise ValueError("cov must be positive semidefinite")
    root = (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T  # symmetric square root Σ^{1/2}
    return float(a_x + mu[0] - c_x), b + mu[1:], psi * root[:, 1:], psi * root[:, 0]


def set_row(filt: Any, name: str, row: tuple[float, np.ndarray]) -> None:
    """Write ``(a, b)`` into the filter's row ``name`` (checked)."""
    filt.set(f"{name}.a", row[0])
    filt.set(f"{name}.b", row[1])


def set_cone(filt: Any, name: str, cone: tuple[float, np.ndarray, np.ndarray, np.ndarray]) -> None:
    """Write ``(a, b, M, c)`` into the filter's cone ``name`` (checked)."""
    a, b, M, c = cone
    filt.set(f"{name}.a", a)
    filt.set(f"{name}.b", b)
    filt.set(f"{name}.M", M)
    filt.set(f"{name}.c", c)


def braking_law(u_max: Any, velocity: int | Sequence[int] = 0) -> Callable[[Any], Any]:
    """Hybrid braking law of Remark 4.5.1 as a backup controller ``backup(state) -> u``:
    ``u = −u_max v/‖v‖`` if ``v ≠ 0`` else ``0``, with ``v`` the state entries ``velocity``, one per
    input (:class:`gpsafe.control.composition.laws.BrakingLaw`, also usable on CasADi symbols).  The state must
    be passed to :meth:`SafetyFilter.solve`."""
    from gpsafe.control.composition.laws import BrakingLaw

    return BrakingLaw(u_max, velocity)
