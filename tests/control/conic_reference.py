"""Independent, scale-aware, high-accuracy reference for the filter programs (tests and benchmarks).

The program is :class:`gpsafe.control.ProblemData`: ``min ½wᵀHw + Fᵀw`` over ``w = [u; δ]`` s.t.
rows ``a + A w ≥ 0``, cones ``‖M w + c‖ ≤ a + bᵀw`` and the box on ``u`` (slacks free).  Nothing of
gpsafe's solvers or references is used: Clarabel solves the program after *scaling* (inputs by
``U``, every constraint by its own scale ``σ``, pinned inputs eliminated), then the answer is
*polished* by Newton's method on the KKT system of the identified active set, with residuals in
extended precision (``numpy.longdouble``) and mixed-precision refinement of the steps; an active cone
at its apex (``Mu + c = 0``) is polished as the linear equations ``a + bᵀu = 0``, ``Mu + c = 0``.

The scale-relative measure (the project's definition, implemented here independently):

* ``U_i = max(|lb_i|, |ub_i|)`` (1 if both are 0);
* hard row ``σ = |a| + Σ|b_i|U_i``; row with slack ``σ = |a| + Σ|b_i|U_i + |δ|``;
* cone ``σ = |a| + Σ|b_i|U_i + Σ‖M[:, i]‖U_i + ‖c‖``; box side ``σ = U_i``;
* relative margin = margin/σ (0 when σ = 0); relative violation = ``max(0, −min relative margin)``;
* relative feasibility margin ``t* = max_{u ∈ box} min_k margin_k(u)/σ_k`` over hard rows and cones.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from gpsafe.control import ProblemData

__all__ = [
    "Reference",
    "ReferenceFailure",
    "cone_sup",
    "conic_reference",
    "constraint_scales",
    "feasibility_margin",
    "input_scale",
    "objective",
    "objective_gap",
    "relative_margins",
    "relative_violation",
]

LD = np.longdouble
_ACTIVE_TOL = 1e-7  # normalized margin below which a constraint is a candidate for the active set
_PRIMAL_TOL = 1e-12  # polished point: normalized margins ≥ −_PRIMAL_TOL
_DUAL_TOL = 1e-9  # polished multipliers ≥ −_DUAL_TOL·(1 + max|λ|)
_STAT_TOL = 1e-9  # polished stationarity, per component relative to its own terms


class ReferenceFailure(RuntimeError):
    """The reference could not produce a verified answer (never a silent unverified number)."""


@dataclass(frozen=True)
class Reference:
    """Reference answer.  ``status`` is ``"optimal"`` or ``"infeasible"`` (``t* < 0`` beyond
    rounding); ``w``/``u``/``slack`` are ``None`` when infeasible.  ``polished``: the KKT polish
    verified (else the scaled Clarabel answer, accurate to ~1e-8 relative).  ``violation`` is the
    relative violation of ``w`` and ``t_star`` the relative feasibility margin."""

    status: str
    w: np.ndarray | None
    u: np.ndarray | None
    slack: np.ndarray | None
    objective: float
    violation: float
    t_star: float
    polished: bool
    active: tuple[str, ...] = ()


# ---------------------------------------------------------------------------------------- measure
def input_scale(P: ProblemData) -> np.ndarray:
    """``U_i = max(|lb_i|, |ub_i|)`` (1 when both are 0)."""
    m = P.n_u
    U = np.maximum(np.abs(P.lbw[:m]), np.abs(P.ubw[:m]))
    return np.where(U > 0, U, 1.0)


def _soft(P: ProblemData) -> np.ndarray:
    """Which rows carry a slack (any non-zero coefficient on a slack column)."""
    return np.abs(P.A[:, P.n_u :]).sum(axis=1) > 0 if P.A.size else np.zeros(len(P.a), bool)


def constraint_scales(P: ProblemData, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``σ`` of every row and every cone (rows with slack include ``|δ|`` at ``w``)."""
    m, U = P.n_u, input_scale(P)
    srow = np.abs(P.a) + np.abs(P.A[:, :m]) @ U if len(P.a) else np.zeros(0)
    if w is not None and len(P.a):
        srow = srow + np.abs(P.A[:, m:]) @ np.abs(w[m:])
    scone = np.array(
        [
            abs(a) + np.abs(b[:m]) @ U + np.linalg.norm(M[:, :m], axis=0) @ U + np.linalg.norm(c)
            for M, c, a, b in P.cones
        ]
    )
    return srow, scone


def _ratio(margin: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    out = np.zeros_like(margin, dtype=float)
    nz = sigma > 0
    out[nz] = margin[nz] / sigma[nz]
    return out


def relative_margins(P: ProblemData, w: np.ndarray) -> np.ndarray:
    """Relative margins at ``w``: rows, cones, ``u − lb``, ``ub − u`` (each over its own ``σ``)."""
    w = np.asarray(w, float)
    m, U = P.n_u, input_scale(P)
    srow, scone = constraint_scales(P, w)
    rows = P.a + P.A @ w if len(P.a) else np.zeros(0)
    cones = np.array([a + b @ w - np.linalg.norm(M @ w + c) for M, c, a, b in P.cones])
    u = w[:m]
    return np.concatenate(
        [_ratio(rows, srow), _ratio(cones, scone), (u - P.lbw[:m]) / U, (P.ubw[:m] - u) / U]
    )


def relative_violation(P: ProblemData, w: np.ndarray) -> float:
    """``max(0, −min relative margin)`` at ``w`` (NaN in ``w`` is an error, not a number)."""
    w = np.asarray(w, float)
    if not np.isfinite(w).all():
        raise ValueError(f"non-finite point {w}")
    return float(max(0.0, -relative_margins(P, w).min(initial=0.0)))


def objective(P: ProblemData, w: np.ndarray) -> float:
    """``½wᵀHw + Fᵀw``."""
    w = np.asarray(w, float)
    return float(0.5 * w @ P.H @ w + P.F @ w)


def _row_slack_scale(P: ProblemData) -> np.ndarray:
    """The largest row scale (without δ) of the rows each slack relaxes (1 if none)."""
    m, ns = P.n_u, P.H.shape[0] - P.n_u
    srow, _ = constraint_scales(P)
    out = np.ones(ns)
    for j in range(ns):
        uses = np.abs(P.A[:, m + j]) > 0 if len(P.a) else np.zeros(0, bool)
        if uses.any() and srow[uses].max() > 0:
            out[j] = srow[uses].max()
    return out


def _slack_scale(P: ProblemData) -> np.ndarray:
    """A scale for each slack: the smaller of the largest row scale (without δ) of the rows it
    relaxes and the size that balances its cost curvature with the inputs'
    (``D² H_δδ = mean_i H_ii U_i²``); the smaller keeps every scaled coefficient ≤ 1.  Any positive
    scaling is valid for the interior-point solve; :func:`conic_reference` retries others."""
    m = P.n_u
    U = input_scale(P)
    hd = np.abs(np.diag(P.H))
    ref = float(np.mean(hd[:m] * U**2)) if m else 1.0
    S = _row_slack_scale(P)
    bal = np.sqrt(ref / np.where(hd[m:] > 0, hd[m:], np.inf))
    return np.where((bal > 0) & (bal < S), bal, S)


def objective_gap(P: ProblemData, w: np.ndarray, w_star: np.ndarray) -> float:
    """``(f(w) − f(w*))`` relative to the offset-invariant cost scale at the reference
    ``½ D|H|D + |∇f(w*)|·D`` (``D``: input scale ``U``; slack scale, at least ``|δ*|``)."""
    # slacks: at least their own size at w* (a δ of 1e9 carries rounding of its own size)
    D = np.concatenate([input_scale(P), np.maximum(_slack_scale(P), np.abs(w_star[P.n_u :]))])
    g = P.H @ w_star + P.F
    scale = 0.5 * D @ np.abs(P.H) @ D + np.abs(g) @ D
    d = np.asarray(w, float) - w_star
    gap = g @ d + 0.5 * d @ P.H @ d  # exact for a quadratic; no cancellation of large f values
    return float(gap / scale) if scale > 0 else float(gap)


# ---------------------------------------------------------------------------------- scaled model
@dataclass
class _Scaled:
    """The program in scaled variables ``x`` (free inputs over ``U``, slacks over their scale):
    ``min ½xᵀPx + qᵀx`` s.t. ``C x + d ≥ 0`` (rows over σ, then box sides) and cones
    ``‖Mk x + ck‖ ≤ ak + bkᵀx`` (over σ)."""

    P: np.ndarray
    q: np.ndarray
    C: np.ndarray
    d: np.ndarray
    lin_names: list[str]
    cones: list[tuple[np.ndarray, np.ndarray, float, np.ndarray]]
    D: np.ndarray
    free: np.ndarray
    w_fixed: np.ndarray
    cost_scale: float

    def w_of(self, x: np.ndarray) -> np.ndarray:
        w = self.w_fixed.copy()
        w[self.free] = self.D * x
        return w


def _scaled(
    P: ProblemData, with_rows: bool = True, hard_only: bool = False, slack_scale: np.ndarray | None = None
) -> _Scaled:
    m, nw = P.n_u, P.H.shape[0]
    U = input_scale(P)
    pinned = np.zeros(nw, bool)
    pinned[:m] = P.lbw[:m] == P.ubw[:m]
    free = ~pinned
    w_fixed = np.zeros(nw)
    w_fixed[:m][pinned[:m]] = P.lbw[:m][pinned[:m]]
    D = np.concatenate([U, _slack_scale(P) if slack_scale is None else slack_scale])[free]
    Hf = P.H[np.ix_(free, free)] * np.outer(D, D)
    qf = (P.F + P.H @ w_fixed)[free] * D
    cost_scale = max(float(np.abs(Hf).max(initial=0.0)), float(np.abs(qf).max(initial=0.0)), 1e-300)
    srow, scone = constraint_scales(P)
    srow = np.where(srow > 0, srow, 1.0)
    scone = np.where(scone > 0, scone, 1.0)
    C, d, names = [], [], []
    soft = _soft(P)
    if with_rows:
        for i in range(len(P.a)):
            if hard_only and soft[i]:
                continue
            C.append(P.A[i, free] * D / srow[i])
            d.append((P.a[i] + P.A[i] @ w_fixed) / srow[i])
            names.append(f"row{i}")
    nf = int(free.sum())
    fidx = np.flatnonzero(free)
    for j in range(nf):
        i = fidx[j]
        if i >= m:
            continue
        e = np.zeros(nf)
        e[j] = 1.0
        C.append(e)
        d.append(-P.lbw[i] / U[i])
        names.append(f"lb{i}")
        C.append(-e)
        d.append(P.ubw[i] / U[i])
        names.append(f"ub{i}")
    cones = []
    for k, (M, c, a, b) in enumerate(P.cones):
        s = scone[k]
        cones.append(
            (M[:, free] * D / s, (M @ w_fixed + c) / s, float((a + b @ w_fixed) / s), b[free] * D / s)
        )
    return _Scaled(
        Hf / cost_scale,
        qf / cost_scale,
        np.array(C).reshape(len(C), nf),
        np.array(d, float),
        names,
        cones,
        D,
        free,
        w_fixed,
        cost_scale,
    )


def _settings(max_iter: int = 400) -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.max_iter = max_iter
    s.tol_gap_abs = 1e-12
    s.tol_gap_rel = 1e-12
    s.tol_feas = 1e-12
    s.tol_infeas_abs = 1e-12
    s.tol_infeas_rel = 1e-12
    s.tol_ktratio = 1e-9
    return s


_SETTINGS = _settings()


def _csc(M: np.ndarray) -> sp.csc_matrix:
    """Dense to CSC without scipy's generic (slow) conversion path."""
    cols, rows = np.nonzero(M.T)  # column-major order
    indptr = np.searchsorted(cols, np.arange(M.shape[1] + 1)).astype(np.int64)
    return sp.csc_matrix((M[rows, cols].astype(float), rows.astype(np.int64), indptr), shape=M.shape)


def _clarabel(
    Pm: np.ndarray, q: np.ndarray, C: np.ndarray, d: np.ndarray, cones: list, extra: list | None = None
):
    """Clarabel on ``min ½xᵀPx + qᵀx`` s.t. ``Cx + d ≥ 0``, cones; ``extra`` = [(A, b, cone)]."""
    n = q.size
    A_blocks, b_blocks, K = [], [], []
    if C.shape[0]:
        A_blocks.append(-C)
        b_blocks.append(d)
        K.append(clarabel.NonnegativeConeT(C.shape[0]))
    for Mk, ck, ak, bk in cones:
        A_blocks.append(-np.vstack([bk[None], Mk]))
        b_blocks.append(np.concatenate([[ak], ck]))
        K.append(clarabel.SecondOrderConeT(Mk.shape[0] + 1))
    for A, b, cone in extra or []:
        A_blocks.append(A)
        b_blocks.append(b)
        K.append(cone)
    A = np.vstack(A_blocks) if A_blocks else np.zeros((0, n))
    b = np.concatenate(b_blocks) if b_blocks else np.zeros(0)
    solver = clarabel.DefaultSolver(_csc(np.triu(Pm)), q, _csc(A), b, K, _SETTINGS)
    return solver.solve()


# --------------------------------------------------------------------------------- feasibility
def feasibility_margin(P: ProblemData) -> float:
    """``t* = max_{u ∈ box} min_k margin_k(u)/σ_k`` over hard rows and cones (``+inf`` if none;
    a constraint with ``σ = 0`` has relative margin 0).  Solved as a small SOCP by Clarabel."""
    srow, scone = constraint_scales(P)
    soft = _soft(P)
    hard_sigma = np.concatenate([srow[~soft], scone])
    if hard_sigma.size == 0:
        return math.inf
    cap = 0.0 if (hard_sigma == 0).any() else math.inf
    S = _scaled(P, hard_only=True)
    # only the inputs matter: slacks appear in soft rows only (dropped) — remove their columns
    m_free = int(S.free[: P.n_u].sum())
    rows = [i for i, nm in enumerate(S.lin_names) if nm.startswith("row")]
    box = [i for i, nm in enumerate(S.lin_names) if not nm.startswith("row")]
    if m_free == 0:
        w = S.w_fixed
        t = float(
            np.min(
                np.concatenate(
                    [
                        _ratio((P.a + P.A @ w)[~soft], srow[~soft]),
                        _ratio(
                            np.array([a + b @ w - np.linalg.norm(M @ w + c) for M, c, a, b in P.cones]), scone
                        ),
                    ]
                )
            )
        )
        return min(t, cap)
    n = m_free + 1  # [x; t]
    Cr = S.C[rows][:, :m_free]
    Cb = S.C[box][:, :m_free]
    C = np.vstack(
        [
            np.hstack([Cr, -np.ones((len(rows), 1))]),
            np.hstack([Cb, np.zeros((len(box), 1))]),
            np.concatenate([np.zeros(m_free), [-1.0]])[None],  # t ≤ 2 keeps the program bounded
        ]
    )
    d = np.concatenate([S.d[rows], S.d[box], [2.0]])
    cones = [
        (
            np.hstack([Mk[:, :m_free], np.zeros((Mk.shape[0], 1))]),
            ck,
            ak,
            np.concatenate([bk[:m_free], [-1.0]]),
        )
        for Mk, ck, ak, bk in S.cones
    ]
    q = np.zeros(n)
    q[-1] = -1.0
    sol = _clarabel(np.zeros((n, n)), q, C, d, cones)
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise ReferenceFailure(f"t* program: Clarabel status {sol.status}")
    x = np.array(sol.x)
    # evaluate the exact min relative margin at Clarabel's point (a lower bound on t*, tight ~1e-10)
    w = S.w_of(np.concatenate([x[:m_free], np.zeros(int(S.free.sum()) - m_free)]))
    w[: P.n_u] = np.clip(w[: P.n_u], P.lbw[: P.n_u], P.ubw[: P.n_u])  # a point of the box: a certificate
    rel = relative_margins(P, w)
    nrow = len(P.a)
    hard = np.concatenate([rel[:nrow][~soft], rel[nrow : nrow + len(P.cones)]])
    return min(float(hard.min()), cap)


def cone_sup(
    b: np.ndarray, M: np.ndarray, c: np.ndarray, lb: np.ndarray, ub: np.ndarray
) -> tuple[float, np.ndarray]:
    """``max_{lb ≤ u ≤ ub} bᵀu − ‖M u + c‖`` and a maximiser (Clarabel, inputs scaled by ``U``);
    used to place a cone a chosen distance from feasibility."""
    m = b.size
    U = np.maximum(np.abs(lb), np.abs(ub))
    U = np.where(U > 0, U, 1.0)
    s = max(float(np.abs(b * U).sum() + np.abs(M * U).sum() + np.abs(c).sum()), 1e-300)
    C = np.vstack([np.eye(m), -np.eye(m)])
    d = np.concatenate([-lb / U, ub / U])
    # epigraph: max bᵀu − τ  s.t. ‖Mu + c‖ ≤ τ  (variables [x; τ])
    n = m + 1
    Cx = np.hstack([C, np.zeros((2 * m, 1))])
    cone = (
        np.hstack([M * U / s, np.zeros((M.shape[0], 1))]),
        c / s,
        0.0,
        np.concatenate([np.zeros(m), [1.0]]),
    )
    q = np.concatenate([-(b * U) / s, [1.0]])
    sol = _clarabel(np.zeros((n, n)), q, Cx, d, [cone])
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        raise ReferenceFailure(f"cone_sup: Clarabel status {sol.status}")
    u = np.clip(np.array(sol.x)[:m] * U, lb, ub)
    return float(b @ u - np.linalg.norm(M @ u + c)), u


# --------------------------------------------------------------------------------------- polish
def _cone_eval(cone, x):
    """Value ``t − ‖z‖``, gradient and Hessian of a smooth (non-apex) cone, in long double."""
    Mk, ck, ak, bk = cone
    xl = x.astype(LD)
    z = Mk.astype(LD) @ xl + ck.astype(LD)
    nz = np.sqrt(z @ z)
    t = LD(ak) + bk.astype(LD) @ xl
    Mz = Mk.astype(LD).T @ z
    grad = bk.astype(LD) - Mz / nz
    hess = -(Mk.astype(LD).T @ Mk.astype(LD) / nz - np.outer(Mz, Mz) / nz**3)
    return t - nz, grad, hess


def _kkt_solve(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``K s = rhs`` after Ruiz equilibration (symmetric scaling of rows and columns):
    LU when regular, least squares when rank-deficient (redundant apex equations)."""
    d = np.ones(K.shape[0])
    Ks = K.copy()
    for _ in range(4):
        nrm = np.sqrt(np.abs(Ks).max(axis=1))
        nrm = np.where(nrm > 0, nrm, 1.0)
        Ks = Ks / nrm[:, None] / nrm[None, :]
        d = d / nrm
    r = d * rhs
    try:
        with np.errstate(all="raise"):
            y = np.linalg.solve(Ks, r)
        if np.isfinite(y).all() and np.abs(Ks @ y - r).max(initial=0.0) <= 1e-8 * (1 + np.abs(r).max()):
            return d * y
    except (np.linalg.LinAlgError, FloatingPointError):
        pass
    return d * np.linalg.lstsq(Ks, r, rcond=1e-13)[0]


def _prior(S: _Scaled, z: np.ndarray, lin, smooth, apex) -> np.ndarray:
    """Clarabel's duals in the polish's multiplier order (``λ``; ``μ = z_t``; apex ``ν = z``)."""
    nlin = S.C.shape[0]
    offs = np.cumsum([nlin] + [c[0].shape[0] + 1 for c in S.cones])
    out = [z[i] for i in lin] + [z[offs[k]] for k in smooth]
    for k in apex:
        out.extend(z[offs[k] : offs[k] + S.cones[k][0].shape[0] + 1])
    return np.array(out, float)


def _kkt_residual(S: _Scaled, x, mult, lin, smooth, apex):
    """KKT residual (stationarity; active constraints) in long double, Jacobian rows ``G`` and
    the multiplier-weighted cone Hessian; None when a smooth cone is evaluated at its apex."""
    n = x.size
    nl = len(lin)
    G_rows, g_vals, hsum = [], [], np.zeros((n, n), dtype=LD)
    for i in lin:
        G_rows.append(S.C[i].astype(LD))
        g_vals.append(S.C[i].astype(LD) @ x + LD(S.d[i]))
    for j, k in enumerate(smooth):
        with np.errstate(all="ignore"):
            g, gr, he = _cone_eval(S.cones[k], x)
        if not (np.isfinite(float(g)) and np.isfinite(np.asarray(he, float)).all()):
            return None
        G_rows.append(gr)
        g_vals.append(g)
        hsum += mult[nl + j] * he
    for k in apex:
        Mk, ck, ak, bk = (np.asarray(v, dtype=LD) for v in S.cones[k])
        G_rows.append(bk)
        g_vals.append(ak + bk @ x)
        for r in range(Mk.shape[0]):
            G_rows.append(Mk[r])
            g_vals.append(Mk[r] @ x + ck[r])
    G = np.array(G_rows, dtype=LD).reshape(len(G_rows), n)
    r1 = S.P.astype(LD) @ x + S.q.astype(LD) - G.T @ mult
    res = np.concatenate([r1, np.array(g_vals, dtype=LD)])
    return res, G, hsum


def _polish(S: _Scaled, x0: np.ndarray, lin, smooth, apex, prior: np.ndarray):
    """Damped Newton on the KKT equations of the active set, from Clarabel's primal-dual point;
    returns ``(x, λ, μ, ν, apex block sizes, residual)`` or None.

    Unknowns ``x``, ``λ`` (active linear), ``μ`` (active smooth cones), ``ν = (ν_t, ν_z)`` per apex
    cone.  Residuals are formed in long double; steps solve the equilibrated float64 KKT matrix
    with one mixed-precision refinement (least squares when apex blocks make it rank-deficient).
    With an apex the multipliers are not unique: the ones nearest to Clarabel's are returned."""
    n = x0.size
    n_apex = [S.cones[k][0].shape[0] + 1 for k in apex]
    nl, ns = len(lin), len(smooth)
    x = x0.astype(LD)
    mult = prior.astype(LD)
    cur = _kkt_residual(S, x, mult, lin, smooth, apex)
    if cur is None:
        return None
    for _ in range(40):
        res, G, hsum = cur
        rnorm = float(np.abs(res).max(initial=0.0))
        if not math.isfinite(rnorm):
            return None
        if rnorm < 1e-18:
            break
        nm = G.shape[0]
        K = np.block(
            [
                [np.asarray(S.P.astype(LD) - hsum, float), -np.asarray(G.T, float)],
                [np.asarray(G, float), np.zeros((nm, nm))],
            ]
        )
        rhs = -np.asarray(res, float)
        step = _kkt_solve(K, rhs)
        corr = np.asarray(np.asarray(rhs, LD) - K.astype(LD) @ step.astype(LD), float)
        step = (step + _kkt_solve(K, corr)).astype(LD)
        alpha = LD(1.0)
        for _ in range(12):  # backtracking on the residual's max-norm
            xt, mt = x + alpha * step[:n], mult + alpha * step[n:]
            new = _kkt_residual(S, xt, mt, lin, smooth, apex)
            if new is not None and float(np.abs(new[0]).max(initial=0.0)) < rnorm:
                break
            alpha /= 2
        else:
            break
        x, mult, cur = xt, mt, new
    res, G, _ = cur
    rnorm = float(np.abs(res[n:]).max(initial=0.0))  # the active constraints' equations
    if apex:  # nearest multipliers to Clarabel's that satisfy stationarity exactly
        J = np.asarray(G.T, float)
        g = np.asarray(S.P.astype(LD) @ x + S.q.astype(LD), float)
        mult = prior + np.linalg.lstsq(J, g - J @ prior, rcond=None)[0]
    mult = np.asarray(mult, float)
    return (np.asarray(x, float), mult[:nl], mult[nl : nl + ns], mult[nl + ns :], n_apex, rnorm)


def _scaled_margins(S: _Scaled, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lin = S.C @ x + S.d
    cone = np.array([ak + bk @ x - np.linalg.norm(Mk @ x + ck) for Mk, ck, ak, bk in S.cones])
    return lin, cone


def _verify(S: _Scaled, out) -> bool:
    """Active constraints hold as equations (complementarity: an apex is really an apex), every
    constraint holds, multipliers have the right signs (apex: in the dual cone)."""
    x, lam, mu, nu, n_apex, eq_res = out
    if not eq_res <= _PRIMAL_TOL:
        return False
    lin, cone = _scaled_margins(S, x)
    if (lin < -_PRIMAL_TOL).any() or (cone < -_PRIMAL_TOL).any():
        return False
    mscale = 1.0 + float(np.abs(np.concatenate([lam, mu, nu])).max(initial=0.0))
    if (lam < -_DUAL_TOL * mscale).any() or (mu < -_DUAL_TOL * mscale).any():
        return False
    off = 0
    for k in n_apex:
        v = nu[off : off + k]
        off += k
        if v[0] < np.linalg.norm(v[1:]) - _DUAL_TOL * mscale:
            return False
    return True


def _stationarity(S: _Scaled, x, lin, smooth, apex, lam, mu, nu) -> float:
    """Largest stationarity residual, each component relative to the sizes of its own terms
    (one global scale would hide a component whose terms are all small); ``|x_j|`` counts as at
    least 1, the natural size of a scaled variable."""
    g = S.P @ x + S.q
    terms = [S.P * np.maximum(np.abs(x), 1.0)[None, :], S.q[:, None]]  # x is O(1) when scaled
    r = g.copy()
    if lin:
        Gl = S.C[list(lin)]
        r -= Gl.T @ lam
        terms.append((Gl * lam[:, None]).T)
    for j, k in enumerate(smooth):
        gr = np.asarray(_cone_eval(S.cones[k], x)[1], float)
        r -= mu[j] * gr
        terms.append((mu[j] * gr)[:, None])
    off = 0
    for k in apex:
        Mk, _, _, bk = S.cones[k]
        v = nu[off : off + Mk.shape[0] + 1]
        off += Mk.shape[0] + 1
        r -= bk * v[0] + Mk.T @ v[1:]
        terms.append((bk * v[0])[:, None])
        terms.append((Mk * v[1:, None]).T)
    scale = sum(np.abs(t).sum(axis=1) for t in terms)
    scale = np.where(scale > 0, scale, 1e-300)
    return float(np.max(np.abs(r) / scale, initial=0.0))


def _project_dual(nu: np.ndarray, S: _Scaled, apex) -> np.ndarray:
    """Each apex block of ``ν`` projected on the second-order cone."""
    out, off = nu.copy(), 0
    for k in apex:
        n = S.cones[k][0].shape[0] + 1
        t, z = nu[off], nu[off + 1 : off + n]
        nz = np.linalg.norm(z)
        if nz > t:
            if nz <= -t:
                out[off : off + n] = 0.0
            else:
                al = 0.5 * (t + nz)
                out[off] = al
                out[off + 1 : off + n] = al * z / nz
        off += n
    return out


def _candidates(S: _Scaled, x: np.ndarray, z: np.ndarray, s: np.ndarray):
    """Active-set guesses from Clarabel's primal/dual pair, most likely first."""
    nlin = S.C.shape[0]
    lin_m, cone_m = _scaled_margins(S, x)
    z_lin, s_lin = z[:nlin], s[:nlin]
    first_lin = tuple(i for i in range(nlin) if z_lin[i] > s_lin[i] and lin_m[i] < _ACTIVE_TOL)
    maybe_lin = [i for i in range(nlin) if lin_m[i] < 1e-5 and i not in first_lin]
    first_smooth, first_apex, maybe_cone = [], [], []
    off = nlin
    for k, (Mk, ck, _ak, _bk) in enumerate(S.cones):
        n = Mk.shape[0] + 1
        zk, sk = z[off : off + n], s[off : off + n]
        off += n
        dual_in = zk[0] - np.linalg.norm(zk[1:])
        prim_in = sk[0] - np.linalg.norm(sk[1:])
        znorm = np.linalg.norm(Mk @ x + ck)
        if cone_m[k] < _ACTIVE_TOL and zk[0] > prim_in:
            if dual_in > sk[0] + np.linalg.norm(sk[1:]) or znorm < _ACTIVE_TOL:
                first_apex.append(k)
            else:
                first_smooth.append(k)
        elif cone_m[k] < 1e-5:
            maybe_cone.append(k)
    yield first_lin, tuple(first_smooth), tuple(first_apex)
    # nearby alternatives: toggle doubtful linear constraints, switch cones between smooth/apex/off
    cone_ids = sorted(set(first_smooth) | set(first_apex) | set(maybe_cone))
    lin_pool = sorted(set(first_lin) | set(maybe_lin))
    if len(lin_pool) > 8:
        lin_pool = sorted(lin_pool, key=lambda i: lin_m[i])[:8]
    for r in range(len(lin_pool) + 1):
        for L in itertools.combinations(lin_pool, r):
            for states in itertools.product((0, 1, 2), repeat=len(cone_ids)):
                sm = tuple(k for k, st in zip(cone_ids, states, strict=True) if st == 1)
                ap = tuple(k for k, st in zip(cone_ids, states, strict=True) if st == 2)
                yield L, sm, ap


def _neighbours(S: _Scaled, cand, out, x0: np.ndarray) -> list[tuple]:
    """Active-set moves from a polished but rejected point (a primal-dual active-set step): add
    the most violated constraint, drop the most negative multiplier, switch a cone between its
    smooth boundary and its apex."""
    lin, smooth, apex = cand
    moves = []
    if out is None:  # no polish at all (a smooth cone evaluated at its apex): try the apex
        return [(lin, smooth[:j] + smooth[j + 1 :], tuple(sorted((*apex, k)))) for j, k in enumerate(smooth)]
    x, lam, mu, nu, n_apex, _ = out
    lin_m, cone_m = _scaled_margins(S, x)
    viol_lin = [i for i in np.argsort(lin_m) if lin_m[i] < -_PRIMAL_TOL and i not in lin]
    viol_cone = [k for k in np.argsort(cone_m) if cone_m[k] < -_PRIMAL_TOL and k not in smooth + apex]
    worst_l = lin_m[viol_lin[0]] if viol_lin else 0.0
    worst_c = cone_m[viol_cone[0]] if viol_cone else 0.0
    if viol_cone and worst_c <= worst_l:
        k = int(viol_cone[0])
        moves += [(lin, tuple(sorted((*smooth, k))), apex), (lin, smooth, tuple(sorted((*apex, k))))]
    if viol_lin:
        moves.append((tuple(sorted((*lin, int(viol_lin[0])))), smooth, apex))
    if viol_cone and worst_c > worst_l:
        k = int(viol_cone[0])
        moves += [(lin, tuple(sorted((*smooth, k))), apex), (lin, smooth, tuple(sorted((*apex, k))))]
    mults = [(v, "l", j) for j, v in enumerate(lam)] + [(v, "s", j) for j, v in enumerate(mu)]
    off = 0
    for j, k in enumerate(n_apex):
        v = nu[off : off + k]
        off += k
        mults.append((v[0] - np.linalg.norm(v[1:]), "a", j))
    neg = sorted(t for t in mults if t[0] < 0)
    for _, kind, j in neg[:2]:
        if kind == "l":
            moves.append((lin[:j] + lin[j + 1 :], smooth, apex))
        elif kind == "s":
            moves.append((lin, smooth[:j] + smooth[j + 1 :], apex))
        else:
            moves.append((lin, tuple(sorted((*smooth, apex[j]))), apex[:j] + apex[j + 1 :]))
            moves.append((lin, smooth, apex[:j] + apex[j + 1 :]))
    for j, k in enumerate(smooth):
        Mk, ck, _, _ = S.cones[k]
        if min(np.linalg.norm(Mk @ x + ck), np.linalg.norm(Mk @ x0 + ck)) < 1e-5:
            moves.append((lin, smooth[:j] + smooth[j + 1 :], tuple(sorted((*apex, k)))))
    return moves


def _attempt(P: ProblemData, S: _Scaled, t_star: float):
    """One scaled Clarabel solve and its polish: a :class:`Reference`, or Clarabel's point."""
    sol = _clarabel(S.P, S.q, S.C, S.d, S.cones)
    status = str(sol.status)
    if status not in ("Solved", "AlmostSolved", "MaxIterations", "InsufficientProgress"):
        return None, status
    x0, z, s = np.array(sol.x), np.array(sol.z), np.array(sol.s)
    f0 = 0.5 * x0 @ S.P @ x0 + S.q @ x0
    enum = _candidates(S, x0, z, s)
    stack = [next(enum)]
    seen: set = set()
    while len(seen) < 400:
        if stack:
            cand = stack.pop()
        else:
            cand = next(enum, None)
            if cand is None:
                break
        if cand in seen:
            continue
        seen.add(cand)
        lin, smooth, apex = cand
        out = _polish(S, x0, lin, smooth, apex, _prior(S, z, lin, smooth, apex))
        if out is not None and _verify(S, out):
            x, lam, mu, nu, _, _ = out
            fx = 0.5 * x @ S.P @ x + S.q @ x
            # a KKT point of a convex program cannot be worse than Clarabel's (near-)feasible point
            # stationarity with the multipliers projected on their cones: a negative multiplier
            # counts as a residual in every component it contributes to (not in one global scale)
            lam_p, mu_p, nu_p = np.maximum(lam, 0.0), np.maximum(mu, 0.0), _project_dual(nu, S, apex)
            stat = _stationarity(S, x, lin, smooth, apex, lam_p, mu_p, nu_p)
            if stat <= _STAT_TOL and fx <= f0 + 1e-7 * (1 + abs(f0)):
                w = S.w_of(x)
                names = (
                    tuple(S.lin_names[i] for i in lin)
                    + tuple(f"cone{k}" for k in smooth)
                    + tuple(f"apex{k}" for k in apex)
                )
                ref = Reference(
                    "optimal",
                    w,
                    w[: P.n_u],
                    w[P.n_u :],
                    objective(P, w),
                    relative_violation(P, w),
                    t_star,
                    True,
                    names,
                )
                return ref, status
        if len(seen) < 60:
            stack.extend(reversed([c for c in _neighbours(S, cand, out, x0) if c not in seen]))
    return S.w_of(x0), status


def conic_reference(P: ProblemData) -> Reference:
    """Scaled Clarabel + KKT polish; see the module docstring.  Raises :class:`ReferenceFailure`
    if neither the polish nor Clarabel give a verified answer.

    The active set is guessed from Clarabel's primal-dual pair, then corrected by primal-dual
    active-set moves from each rejected polish, then (rarely) by enumeration near the guess.
    Slacks have no box to scale them: if the first slack scaling fails, the rows' scale and then
    the size of Clarabel's own ``δ`` are tried."""
    t_star = feasibility_margin(P)
    if t_star < -1e-9:
        return Reference("infeasible", None, None, None, math.nan, math.nan, t_star, True)
    S = _scaled(P)
    if S.q.size == 0:
        w = S.w_of(np.zeros(0))
        return Reference(
            "optimal", w, w[: P.n_u], w[P.n_u :], objective(P, w), relative_violation(P, w), t_star, True
        )
    scalings = [None]
    if P.H.shape[0] > P.n_u:
        scalings.append(_row_slack_scale(P))
        hd = np.abs(np.diag(P.H))
        bal = float(np.mean(hd[: P.n_u] * input_scale(P) ** 2))
        if bal > 0 and (hd[P.n_u :] > 0).all():
            scalings.append(np.sqrt(bal / hd[P.n_u :]))  # the cost-balanced size
    best, last = None, "?"
    tried = 0
    while tried < len(scalings):
        sc = scalings[tried]
        tried += 1
        S = _scaled(P, slack_scale=sc)
        out, last = _attempt(P, S, t_star)
        if isinstance(out, Reference):
            return out
        if out is None:
            continue
        viol = relative_violation(P, out)
        if last in ("Solved", "AlmostSolved") and (best is None or viol < best[1]):
            best = (out, viol)
        if P.H.shape[0] > P.n_u and tried == len(scalings) and len(scalings) < 5:
            d = np.abs(out[P.n_u :])
            base = _row_slack_scale(P)
            scalings.append(np.where(d > 1e-12 * base, d, base))  # Clarabel's own δ size
    if best is not None and best[1] <= 1e-8:
        w = best[0]
        return Reference("optimal", w, w[: P.n_u], w[P.n_u :], objective(P, w), best[1], t_star, False)
    raise ReferenceFailure(
        f"no verified answer (Clarabel {last}, violation {best[1] if best else math.nan:.2e}, t* {t_star:.2e})"
    )
