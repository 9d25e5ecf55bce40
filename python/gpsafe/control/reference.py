"""Exact references for the filter programs (tests and benchmarks; slow, allocation-heavy).

* :func:`qp_reference` — active-set *enumeration*: every set of at most ``n`` linearly independent
  active constraints is tried, its KKT system solved, and the unique point that is primal feasible
  with non-negative multipliers is returned.  Exact up to rounding for a strictly convex QP.
* :func:`socp_reference` — scipy's SLSQP (independent of CasADi) at tight tolerance, then the KKT
  system of the detected active set is solved by Newton's method ("polished") and verified
  (feasibility, multiplier signs); nearby active sets are enumerated if the first guess fails.

Both raise :class:`ReferenceError` rather than return an unverified point.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import minimize

from gpsafe.control.filter import ProblemData

__all__ = ["ReferenceError", "qp_reference", "socp_reference"]


class ReferenceError(RuntimeError):
    """The reference could not produce a verified optimum."""


def _linear_constraints(P: ProblemData) -> tuple[np.ndarray, np.ndarray]:
    """All linear constraints as ``C w + d ≥ 0`` (rows, then finite lower/upper bounds)."""
    n = P.H.shape[0]
    C, d = [P.A], [P.a]
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        if np.isfinite(P.lbw[j]):
            C.append(e[None])
            d.append(np.array([-P.lbw[j]]))
        if np.isfinite(P.ubw[j]):
            C.append(-e[None])
            d.append(np.array([P.ubw[j]]))
    return np.vstack(C), np.concatenate(d)


def qp_reference(P: ProblemData, tol: float = 1e-10) -> np.ndarray:
    """Exact minimiser of the QP (no cones) by active-set enumeration; returns ``w*``."""
    if P.cones:
        raise ValueError("qp_reference handles QPs only")
    H, F = P.H, P.F
    n = H.shape[0]
    C, d = _linear_constraints(P)
    k = C.shape[0]
    scale = 1.0 + np.abs(d) + np.abs(C).sum(axis=1)
    best = None
    for size in range(0, min(n, k) + 1):
        for S in itertools.combinations(range(k), size):
            Cs = C[list(S)]
            if size and np.linalg.matrix_rank(Cs) < size:
                continue
            K = np.block([[H, -Cs.T], [Cs, np.zeros((size, size))]])
            rhs = np.concatenate([-F, -d[list(S)]])
            try:
                sol = np.linalg.solve(K, rhs)
            except np.linalg.LinAlgError:
                continue
            w, lam = sol[:n], sol[n:]
            wscale = 1.0 + np.abs(w).max()
            if (C @ w + d < -tol * scale * wscale).any():
                continue
            lam_scale = 1.0 + np.abs(H @ w + F).max() + np.abs(lam).max(initial=0.0)
            if (lam < -tol * lam_scale).any():
                continue
            cost = 0.5 * w @ H @ w + F @ w
            if best is None or cost < best[0]:
                best = (cost, w)
    if best is None:
        raise ReferenceError("no active set satisfies the KKT conditions (infeasible QP?)")
    return best[1]


def _cone_parts(cone: tuple, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    M, c, a, b = cone
    z = M @ w + c
    nz = float(np.linalg.norm(z))
    g = a + b @ w - nz
    if nz == 0.0:
        raise ReferenceError("cone apex at the solution: gradient undefined")
    grad = b - M.T @ z / nz
    hess = -(M.T @ M / nz - np.outer(M.T @ z, M.T @ z) / nz**3)
    return g, grad, hess


def _all_g(P: ProblemData, C: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray:
    cones = [a + b @ w - np.linalg.norm(M @ w + c) for (M, c, a, b) in P.cones]
    return np.concatenate([C @ w + d, cones])


def _polish(
    P: ProblemData, C: np.ndarray, d: np.ndarray, w: np.ndarray, S: tuple[int, ...]
) -> np.ndarray | None:
    """Newton on the KKT system of active set ``S`` (indices into linear, then cones)."""
    n, kl = P.H.shape[0], C.shape[0]
    lam = np.zeros(len(S))
    for _ in range(60):
        grads, gvals, hsum = [], [], np.zeros((n, n))
        for j, idx in enumerate(S):
            if idx < kl:
                grads.append(C[idx])
                gvals.append(C[idx] @ w + d[idx])
            else:
                g, gr, he = _cone_parts(P.cones[idx - kl], w)
                grads.append(gr)
                gvals.append(g)
                hsum += lam[j] * he
        G = np.array(grads).reshape(len(S), n)
        r1 = P.H @ w + P.F - G.T @ lam
        r2 = np.array(gvals)
        res = np.concatenate([r1, r2])
        if np.abs(res).max() < 1e-15 * (1.0 + np.abs(P.F).max() + np.abs(w).max()):
            break
        K = np.block([[P.H - hsum, -G.T], [G, np.zeros((len(S), len(S)))]])
        try:
            step = np.linalg.solve(K, -res)
        except np.linalg.LinAlgError:
            return None
        w = w + step[:n]
        lam = lam + step[n:]
    gall = _all_g(P, C, d, w)
    scale = 1.0 + np.abs(w).max()
    if (gall < -1e-11 * scale).any() or (lam < -1e-11 * (1.0 + np.abs(lam).max(initial=0.0))).any():
        return None
    r = P.H @ w + P.F - (G.T @ lam if len(S) else 0.0)
    if np.abs(r).max() > 1e-10 * (1.0 + np.abs(P.F).max() + np.abs(P.H @ w).max()):
        return None
    return w


def socp_reference(P: ProblemData, w0: np.ndarray | None = None) -> np.ndarray:
    """Polished, verified minimiser of the SOCP ``P``; returns ``w*``."""
    n = P.H.shape[0]
    C, d = _linear_constraints(P)
    cons = [{"type": "ineq", "fun": lambda w: C @ w + d, "jac": lambda w: C}]
    for cone in P.cones:
        M, c, a, b = cone

        def fun(w: np.ndarray, M=M, c=c, a=a, b=b) -> float:
            return a + b @ w - np.sqrt((M @ w + c) @ (M @ w + c) + 1e-30)

        cons.append({"type": "ineq", "fun": fun})
    x0 = np.clip(
        np.zeros(n) if w0 is None else w0,
        np.where(np.isfinite(P.lbw), P.lbw, -1e6),
        np.where(np.isfinite(P.ubw), P.ubw, 1e6),
    )
    sol = minimize(
        lambda w: 0.5 * w @ P.H @ w + P.F @ w,
        x0,
        jac=lambda w: P.H @ w + P.F,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 500},
    )
    w = sol.x
    g = _all_g(P, C, d, w)
    scale = 1.0 + np.abs(np.concatenate([d, [cone[2] for cone in P.cones]])).max() + np.abs(w).max()
    order = np.argsort(g)
    near = [int(i) for i in order if g[i] <= 1e-3 * scale][: n + 2]
    first = tuple(sorted(i for i in near if g[i] <= 1e-7 * scale))
    tried = [first] + [
        tuple(sorted(S))
        for size in range(0, min(n, len(near)) + 1)
        for S in itertools.combinations(near, size)
    ]
    for S in dict.fromkeys(tried):
        if len(S) > n:
            continue
        out = _polish(P, C, d, w.copy(), S)
        if out is not None:  # a verified KKT point of a strictly convex program is the optimum
            return out
    raise ReferenceError(f"SOCP reference failed to verify (SLSQP: {sol.message})")
