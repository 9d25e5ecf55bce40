"""The thesis constraints as filter data, and the hybrid braking law of Remark 4.5.1.

Each ``*_row``/``*_cone`` function turns the per-step numbers (barrier terms, GP posterior, fault
bounds) into the data of one :class:`~gpsafe.control.filter.LinearConstraint` (``a``, ``b``) or
:class:`~gpsafe.control.filter.ConeConstraint` (``a``, ``b``, ``M``, ``c``), all in the filter's
convention ``a + bᵀu (+ δ) ≥ 0`` and ``‖M u + c‖ ≤ a + bᵀu``.  Here ``a_x``, ``b_x`` are the HOCBF
terms ``a(x) = L_f β_{r−1} + α_r(β_{r−1})`` and ``b(x) = L_g L_f^{r−1} h`` of
:class:`gpsafe.barriers.HOCBF`.  They allocate; a tight loop can write the views directly.

The block-data functions also take CasADi ``SX``/``MX`` arguments (any one symbolic argument makes
the result symbolic; vectors are then columns) — e.g. to build a policy for the C++ episode with
:meth:`~gpsafe.control.filter.SafetyFilter.pack_symbolic`.  With numbers the results are unchanged.
The symbolic :func:`joint_cone` uses the Cholesky factor ``R`` (``RᵀR = Σ``) instead of the
symmetric root: the cone ``‖R [1; u]‖ = ‖Σ^{1/2} [1; u]‖`` is the same.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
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


def _symbolic(*args: Any) -> bool:
    return any(isinstance(a, (ca.SX, ca.MX)) for a in args)


def _col(x: Any, n: int | None = None) -> Any:
    """A CasADi column (numbers become DM); a scalar broadcasts to ``n`` entries."""
    v = x if isinstance(x, (ca.SX, ca.MX, ca.DM)) else ca.DM(_vec(x))
    v = ca.vec(v)
    if n is not None and v.numel() == 1 and n > 1:
        v = ca.repmat(v, n, 1)
    return v


def _diag(v: Any) -> Any:
    n = v.numel()
    return ca.diag(v) if n > 1 else ca.reshape(v, 1, 1)


def _chol_upper(S: Any) -> Any:
    """Upper Cholesky factor ``R`` (``RᵀR = S``) with generic arithmetic; non-positive pivots are
    clipped at zero (a semidefinite ``S`` gives a zero row instead of NaN)."""
    n = S.shape[0]
    R = [[0.0] * n for _ in range(n)]
    for j in range(n):
        d = S[j, j] - sum(R[k][j] ** 2 for k in range(j))
        r = ca.sqrt(ca.fmax(d, 0.0))
        R[j][j] = r
        inv = ca.if_else(r > 0, 1.0 / ca.fmax(r, 1e-300), 0.0)
        for i in range(j + 1, n):
            R[j][i] = (S[j, i] - sum(R[k][j] * R[k][i] for k in range(j))) * inv
    return ca.vertcat(*[ca.horzcat(*row) for row in R])


def hocbf_row(
    a_x: float, b_x: Any, m_h: float = 0.0, sigma_h: float = 0.0, psi: float = 0.0, du_max: float = 0.0
) -> tuple[float, np.ndarray]:
    """(4.3), (4.14c), (4.19): ``a + m_h − ψσ_h − ‖b‖Δu_F^max + b u ≥ 0``."""
    if _symbolic(a_x, b_x, m_h, sigma_h, psi, du_max):
        b = _col(b_x)
        return a_x + m_h - psi * sigma_h - ca.norm_2(b) * du_max, b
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
    ``a + bᵀu + δ ≥ 0`` (use it with a :class:`~gpsafe.control.filter.Slack`)."""
    if _symbolic(LfV, LgV, xi, m_V, sigma_V, psi, du_max):
        g = _col(LgV)
        return -(LfV + m_V + psi * sigma_V + xi + ca.norm_2(g) * du_max), -g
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
    if _symbolic(a_x, b_x, theta_hat, v_max, m_h, sigma_h, psi):
        b = _col(b_x)
        n = b.numel()
        kappa = ca.norm_2(b) * ca.mmax(ca.fabs(_col(v_max)))
        return a_x + m_h - psi * sigma_h, b * _col(theta_hat, n), kappa * ca.DM.eye(n), ca.DM.zeros(n)
    b = _vec(b_x)
    th = np.broadcast_to(_vec(theta_hat), b.shape)
    kappa = float(np.linalg.norm(b) * np.abs(_vec(v_max)).max())
    return float(a_x + m_h - psi * sigma_h), b * th, kappa * np.eye(b.size), np.zeros(b.size)


def fault_margin(
    b_x: Any, mu_g: Any, sigma_g: Any, psi_g_hat: Any, du_max: float, form: str = "bound"
) -> float:
    """``c(x)`` of (6.30): ``‖b‖Δu + ‖|μ_g| + ψ̂_g σ_g‖Δu`` (``form="bound"``, a true bound — SPEC.md)
    or the printed ``‖μ_g + ψ̂_g σ_g‖Δu`` (``form="thesis"``, kept for comparison)."""
    if form not in ("bound", "thesis"):
        raise ValueError(f"form must be 'bound' or 'thesis', got {form!r}")
    if _symbolic(b_x, mu_g, sigma_g, psi_g_hat, du_max):
        mu = _col(mu_g)
        spread = _col(psi_g_hat, mu.numel()) * _col(sigma_g)
        inner = (ca.fabs(mu) if form == "bound" else mu) + spread
        return (ca.norm_2(_col(b_x)) + ca.norm_2(inner)) * du_max
    mu = _vec(mu_g)
    spread = np.broadcast_to(_vec(psi_g_hat), mu.shape) * _vec(sigma_g)
    if form == "bound":
        inner = np.abs(mu) + spread
    elif form == "thesis":
        inner = mu + spread
    else:
        raise ValueError(f"form must be 'bound' or 'thesis', got {form!r}")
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

    ``k̂_i`` is already a standard deviation (SPEC.md, cone units); ``c_x`` from :func:`fault_margin`."""
    if _symbolic(a_x, b_x, mu_f, sigma_f, psi_f, b_hat, k_hat, psi_g, c_x):
        b = _col(b_x) + _col(b_hat)
        n = b.numel()
        return a_x + mu_f - psi_f * sigma_f - c_x, b, psi_g * _diag(_col(k_hat, n)), ca.DM.zeros(n)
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
    if _symbolic(a_x, b_x, mean, cov, psi, c_x):
        b = _col(b_x)
        mu = _col(mean)
        n = b.numel() + 1
        S = cov if isinstance(cov, (ca.SX, ca.MX, ca.DM)) else ca.DM(np.asarray(cov, dtype=float))
        if mu.numel() != n or S.shape != (n, n):
            raise ValueError(f"mean must have {n} entries and cov shape {(n, n)}")
        R = _chol_upper(0.5 * (S + S.T))
        return a_x + mu[0] - c_x, b + mu[1:], psi * R[:, 1:], psi * R[:, 0]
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


def braking_law(
    u_max: Any, velocity: int | Sequence[int] | Callable[[np.ndarray], Any] = 0
) -> Callable[[Any], np.ndarray]:
    """Hybrid braking law of Remark 4.5.1 as a backup controller ``backup(state) -> u``:
    ``u = −u_max v/‖v‖`` if ``v ≠ 0`` else ``0``, with ``v`` the state entries ``velocity`` (or
    ``velocity(state)``), one per input.  For one input this is ``−u_max sign(v)``; the filter
    then projects it on the box.  The state must be passed to :meth:`SafetyFilter.solve`."""
    umax = _vec(u_max)
    if not (np.isfinite(umax).all() and (umax >= 0).all()):
        raise ValueError("u_max must be finite and non-negative")

    def braking(state: Any) -> np.ndarray:
        if state is None:
            raise ValueError("the braking law needs the state: call solve(..., state=x)")
        x = _vec(state)
        v = _vec(velocity(x)) if callable(velocity) else x[np.atleast_1d(velocity)]
        nv = float(np.linalg.norm(v))
        if nv == 0.0:
            return np.zeros(v.size)
        return -np.broadcast_to(umax, v.shape) * v / nv

    return braking
