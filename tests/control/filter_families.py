"""Adversarial instance families for the safety filter (issue 10), deterministic by seed.

Each family draws :class:`Instance` s — a filter :class:`Structure` and the parameter values to
``update`` it with.  One filter is compiled per structure (:func:`filter_for`, cached) and reused.

Families: ``coef_range`` (coefficients 1e-12…1e9 per row/cone, log-uniform), ``pinned``
(``lb = ub`` on some inputs), ``apex`` (cone optimum at or next to ``Mu + c = 0``), ``parallel``
(two rows at an angle 1e-10…1e-6, both active), ``infeasible`` (``t*`` in [−5e-2, −1e-4]),
``far_uref`` (``u_ref``/``F`` 1e2…1e6 box sizes outside), ``thesis`` (rows and cones from
:mod:`forms` (tests/support/forms.py, the numeric oracle of the blocks)).  Every family mixes m = 1, 2, 3, tracking/quadratic cost and an
optional CLF row with a slack.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache

import forms
import numpy as np
from conic_reference import cone_sup

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter, Slack

__all__ = [
    "FAMILIES",
    "Instance",
    "Structure",
    "Verdict",
    "apply",
    "filter_for",
    "generate",
    "instance",
    "judge",
]


@dataclass(frozen=True)
class Structure:
    """``kind``: ``"qp"`` (hard rows ``r1``, ``r2``) or ``"socp"`` (cone ``c1`` with ``m + 1`` rows
    and hard row ``r1``); ``clf``: a row ``clf`` with slack ``d``."""

    m: int
    kind: str
    cost: str
    clf: bool


@dataclass
class Instance:
    family: str
    index: int
    structure: Structure
    values: dict[str, np.ndarray]


@cache
def filter_for(st: Structure) -> SafetyFilter:
    """The filter of one structure (compiled once, cached on disk by gpsafe)."""
    blocks: list = [LinearConstraint("r1")]
    if st.kind == "qp":
        blocks.append(LinearConstraint("r2"))
    else:
        blocks.append(ConeConstraint("c1", rows=st.m + 1))
    slacks = []
    if st.clf:
        blocks.append(LinearConstraint("clf", slack="d"))
        slacks.append(Slack("d", 1.0))
    name = f"fam_{st.kind}{st.m}_{st.cost[0]}{int(st.clf)}"
    return SafetyFilter(st.m, blocks, (-1.0, 1.0), slacks=slacks, cost=st.cost, name=name)


# ------------------------------------------------------------------------------------ pieces
def _logu(rng: np.random.Generator, lo: float, hi: float, size=None):
    return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), size)


def _box(rng, m):
    half = _logu(rng, 0.1, 10.0, m)
    shift = rng.uniform(-0.5, 0.5, m) * half * (rng.random() < 0.7)
    return shift - half, shift + half


def _interior(rng, lb, ub):
    return lb + (ub - lb) * rng.uniform(0.05, 0.95, lb.size)


def _uref(rng, lb, ub):
    mid, half = 0.5 * (lb + ub), 0.5 * (ub - lb)
    kind = rng.integers(3)
    if kind == 0:
        return mid + rng.uniform(-0.6, 0.6, lb.size) * half
    if kind == 1:
        return mid + rng.uniform(-3, 3, lb.size) * half
    return mid + rng.normal(size=lb.size) * half


def _row_at(rng, uf, scale, U, active_p=0.3):
    """A row ``a + bᵀu ≥ 0`` holding at ``uf``: active there with probability ``active_p``."""
    b = scale * rng.normal(size=uf.size)
    sigma = np.abs(b) @ U
    margin = 0.0 if rng.random() < active_p else rng.exponential(0.3) * sigma
    return margin - b @ uf, b


def _cone_at(rng, uf, scale, m, U, active_p=0.3):
    """A random cone (three thesis shapes) holding at ``uf``, scaled by ``scale``."""
    k = m + 1
    shape = rng.integers(3)
    if shape == 0:  # gain-fault ‖u‖ form
        M = np.vstack([rng.uniform(0.05, 1.0) * np.eye(m), np.zeros((1, m))])
        c = np.zeros(k)
    elif shape == 1:  # EGP diag(k̂) u form
        M = np.vstack([np.diag(rng.uniform(0.05, 1.5, m)), np.zeros((1, m))])
        c = np.zeros(k)
    else:  # joint ‖Σ^{1/2}[1; u]‖
        R = rng.normal(size=(k, k)) * rng.uniform(0.1, 1.0)
        w, V = np.linalg.eigh(R @ R.T + 1e-3 * np.eye(k))
        root = (V * np.sqrt(w)) @ V.T
        M, c = root[:, 1:], root[:, 0]
    b = rng.normal(size=m)
    sigma = np.abs(b) @ U + np.linalg.norm(M, axis=0) @ U + np.linalg.norm(c)
    margin = 0.0 if rng.random() < active_p else rng.exponential(0.3) * sigma
    a = np.linalg.norm(M @ uf + c) - b @ uf + margin
    return scale * a, scale * b, scale * M, scale * c


def _absent_row(m):
    return 1.0, np.zeros(m)


def _cost(rng, st, lb, ub, far=0.0):
    """Cost parameters; ``far`` > 0 puts the unconstrained optimum ``far`` box sizes away."""
    m = st.m
    uref = _uref(rng, lb, ub)
    if far > 0:
        d = rng.normal(size=m)
        uref = 0.5 * (lb + ub) + far * np.max(ub - lb) * d / np.linalg.norm(d)
    if st.cost == "tracking":
        out = {"u_ref": uref}
        if st.clf:
            out["d.weight"] = _logu(rng, 1.0, 1e3)
        return out
    n = m + int(st.clf)
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    H = Q @ np.diag(_logu(rng, 1e-2, 1e1, n)) @ Q.T
    H = 0.5 * (H + H.T)
    w_unc = np.concatenate([uref, rng.normal(size=n - m)])
    return {"H": H, "F": -H @ w_unc}


def _clf(rng, st, lb, ub, scale=None):
    if not st.clf:
        return {}
    U = np.maximum(np.abs(lb), np.abs(ub))
    s = _logu(rng, 1e-3, 1e3) if scale is None else scale
    b = s * rng.normal(size=st.m)
    a = s * rng.normal() * (np.abs(b) @ U / s + 1.0)
    return {"clf.a": a, "clf.b": b}


def _structure(rng, kind=None, m=None, m_min=1) -> Structure:
    return Structure(
        int(rng.integers(m_min, 4)) if m is None else m,
        str(rng.choice(["qp", "socp"])) if kind is None else kind,
        str(rng.choice(["tracking", "quadratic"])),
        bool(rng.random() < 0.4),
    )


def _assemble(st, lb, ub, rows, cone, cost, clf) -> dict[str, np.ndarray]:
    """Parameter dict from rows [(a, b)], cone (a, b, M, c) or None, cost and CLF dicts."""
    m = st.m
    vals: dict = {"lb": lb, "ub": ub, **cost, **clf}
    names = ["r1", "r2"] if st.kind == "qp" else ["r1"]
    rows = list(rows) + [_absent_row(m)] * (len(names) - len(rows))
    for nm, (a, b) in zip(names, rows[: len(names)], strict=True):
        vals[f"{nm}.a"], vals[f"{nm}.b"] = float(a), np.asarray(b, float)
    if st.kind == "socp":
        if cone is None:
            cone = (1.0, np.zeros(m), np.zeros((m + 1, m)), np.zeros(m + 1))
        a, b, M, c = cone
        M = np.asarray(M, float)
        c = np.asarray(c, float).reshape(-1)
        if M.shape[0] < m + 1:  # pad m-row forms with zero rows
            M = np.vstack([M, np.zeros((m + 1 - M.shape[0], m))])
            c = np.concatenate([c, np.zeros(m + 1 - c.size)])
        vals.update({"c1.a": float(a), "c1.b": np.asarray(b, float), "c1.M": M, "c1.c": c})
    return vals


def _scaleU(lb, ub):
    U = np.maximum(np.abs(lb), np.abs(ub))
    return np.where(U > 0, U, 1.0)


# ---------------------------------------------------------------------------------- families
def fam_coef_range(rng):
    """Every row/cone scaled log-uniformly in 1e-12…1e9 (the issue's tiny-row and huge-row cases)."""
    st = _structure(rng)
    lb, ub = _box(rng, st.m)
    U = _scaleU(lb, ub)
    uf = _interior(rng, lb, ub)
    rows = [_row_at(rng, uf, _logu(rng, 1e-12, 1e9), U)]
    if st.kind == "qp":
        rows.append(_row_at(rng, uf, _logu(rng, 1e-12, 1e9), U))
        cone = None
    else:
        if rng.random() < 0.5:
            rows = [_absent_row(st.m)]
        cone = _cone_at(rng, uf, _logu(rng, 1e-12, 1e9), st.m, U)
    return st, _assemble(
        st, lb, ub, rows, cone, _cost(rng, st, lb, ub), _clf(rng, st, lb, ub, _logu(rng, 1e-12, 1e9))
    )


def fam_pinned(rng):
    """``lb_i = ub_i`` on at least one input (all of them sometimes when m = 1)."""
    st = _structure(rng)
    lb, ub = _box(rng, st.m)
    pin = rng.random(st.m) < 0.5
    pin[rng.integers(st.m)] = True
    val = _interior(rng, lb, ub)
    lb, ub = np.where(pin, val, lb), np.where(pin, val, ub)
    U = _scaleU(lb, ub)
    uf = np.where(pin, val, _interior(rng, lb, ub))
    p_act = 0.0 if pin.all() else 0.5  # all pinned: an active row would make t* = 0 exactly
    rows = [_row_at(rng, uf, _logu(rng, 1e-6, 1e6), U, active_p=p_act)]
    cone = None
    if st.kind == "qp":
        rows.append(_row_at(rng, uf, _logu(rng, 1e-6, 1e6), U, active_p=p_act))
    else:
        cone = _cone_at(rng, uf, _logu(rng, 1e-6, 1e6), st.m, U, active_p=p_act)
    return st, _assemble(st, lb, ub, rows, cone, _cost(rng, st, lb, ub), _clf(rng, st, lb, ub))


def fam_apex(rng):
    """Cone whose optimum is its apex ``u0`` (``Mu0 + c = 0``, ``a + bᵀu0 = 0``), or lies within
    1e-8…1e-2 of it; plus the issue's robot shape (wide ``M``, large ``b``, ``u_ref`` far)."""
    st = _structure(rng, kind="socp")
    m = st.m
    lb, ub = _box(rng, m)
    U = _scaleU(lb, ub)
    u0 = _interior(rng, lb, ub)
    k = m + 1
    scale = _logu(rng, 1e-6, 1e6)
    if rng.random() < 0.3:  # robot shape: a ≈ 0.01, |b| ≈ 10, M = diag(≈5)
        M = np.vstack([np.diag(rng.uniform(3, 6, m)), np.zeros((1, m))]) / U.max()
        b = rng.normal(size=m) * 10 / U.max()
    else:
        M = rng.normal(size=(k, m)) * _logu(rng, 0.1, 1.0)
        b = rng.normal(size=m)
    # b must point into the cone: ‖Md‖ < bᵀd for d = b/‖b‖ needs ‖M b‖ < ‖b‖²
    b = b * (1.5 * np.linalg.norm(M @ b) / (b @ b) + 1.0)
    c = -M @ u0
    a = -b @ u0
    # cost gradient in the interior of the dual cone at u0: ∇f(u0) = b ν_t + Mᵀ ν_z, ‖ν_z‖ < ν_t
    nu_t = _logu(rng, 1e-2, 1e2)
    z = rng.normal(size=k)
    nu_z = nu_t * rng.uniform(0, 0.9) * z / np.linalg.norm(z)
    grad = b * nu_t + M.T @ nu_z
    near = rng.random() < 0.5
    shift = _logu(rng, 1e-8, 1e-2) * np.max(ub - lb) if near else 0.0
    a = a + shift * np.linalg.norm(b)  # lift the apex slightly: optimum next to it
    cost = _cost(rng, st, lb, ub)
    if st.cost == "tracking":
        cost["u_ref"] = u0 - 0.5 * grad
    else:
        H = cost["H"]
        w0 = np.concatenate([u0, np.zeros(H.shape[0] - m)])
        g = np.concatenate([grad, np.zeros(H.shape[0] - m)])
        cost["F"] = g - H @ w0
    rows = [_row_at(rng, u0, _logu(rng, 1e-3, 1e3), U, active_p=0.0)] if rng.random() < 0.5 else []
    clf = _clf(rng, st, lb, ub)
    if clf:  # keep the CLF row slack-free at the apex so the apex stays optimal
        clf["clf.a"] = abs(clf["clf.a"]) + np.abs(clf["clf.b"]) @ U
    return st, _assemble(st, lb, ub, rows, (scale * a, scale * b, scale * M, scale * c), cost, clf)


def _rotate(rng, b, theta):
    """``b`` rotated by ``theta`` in a random plane containing it (same norm)."""
    e = b / np.linalg.norm(b)
    r = rng.normal(size=b.size)
    r -= (r @ e) * e
    r /= np.linalg.norm(r)
    return np.linalg.norm(b) * (np.cos(theta) * e + np.sin(theta) * r)


def fam_parallel(rng):
    """Two hard rows at an angle 1e-10…1e-6, both through a vertex that the cost pushes into."""
    st = _structure(rng, kind="qp", m_min=2)
    m = st.m
    lb, ub = _box(rng, m)
    U = _scaleU(lb, ub)
    u0 = _interior(rng, lb, ub)
    s1, s2 = _logu(rng, 1e-3, 1e3, 2)
    b1 = rng.normal(size=m)
    b2 = _rotate(rng, b1, _logu(rng, 1e-10, 1e-6))
    b1, b2 = s1 * b1 / np.linalg.norm(b1), s2 * b2 / np.linalg.norm(b2)
    rows = [(-b1 @ u0, b1), (-b2 @ u0, b2)]
    lam = _logu(rng, 1e-2, 1e1, 2) * np.abs(U).max()
    grad = lam[0] * b1 / s1 + lam[1] * b2 / s2
    cost = _cost(rng, st, lb, ub)
    if st.cost == "tracking":
        cost["u_ref"] = u0 - 0.5 * grad
    else:
        H = cost["H"]
        g = np.concatenate([grad, np.zeros(H.shape[0] - m)])
        cost["F"] = g - H @ np.concatenate([u0, np.zeros(H.shape[0] - m)])
    clf = _clf(rng, st, lb, ub)
    if clf:
        clf["clf.a"] = abs(clf["clf.a"]) + np.abs(clf["clf.b"]) @ U
    return st, _assemble(st, lb, ub, rows, None, cost, clf)


def _a_for_margin(t, sup, S):
    """``a`` with ``(a + sup)/(|a| + S) = t`` (the best relative margin of one constraint)."""
    for a in ((t * S - sup) / (1 + t), (t * S - sup) / (1 - t)):
        if abs((a + sup) / (abs(a) + S) - t) <= 1e-12 * (1 + abs(t)):
            return a
    raise ArithmeticError("no a for this margin")  # cannot happen for |t| < 1


def fam_infeasible(rng):
    """Infeasible by a fraction of a percent: one hard row or the cone has best relative margin
    ``t ∈ [−5e-2, −1e-4]``; the other constraints hold with margin at its best point, so
    ``t* = t``."""
    st = _structure(rng)
    m = st.m
    lb, ub = _box(rng, m)
    U = _scaleU(lb, ub)
    t = -_logu(rng, 1e-4, 5e-2)
    scale = _logu(rng, 1e-9, 1e9)
    if st.kind == "qp" or rng.random() < 0.5:
        b = rng.normal(size=m) * scale
        vertex = np.where(b > 0, ub, lb)
        a = _a_for_margin(t, b @ vertex, np.abs(b) @ U)
        bad_row, ubest, cone = (a, b), vertex, None
    else:
        k = m + 1
        M = rng.normal(size=(k, m)) * scale * _logu(rng, 0.1, 1.0)
        c = rng.normal(size=k) * scale * 0.1
        b = rng.normal(size=m) * scale
        sup, ubest = cone_sup(b, M, c, lb, ub)
        S = np.abs(b) @ U + np.linalg.norm(M, axis=0) @ U + np.linalg.norm(c)
        cone, bad_row = (_a_for_margin(t, sup, S), b, M, c), None
    good = lambda: _row_at(rng, ubest, _logu(rng, 1e-6, 1e6), U, active_p=0.0)  # noqa: E731
    if st.kind == "qp":
        rows = [bad_row, good()]
    else:
        rows = [bad_row] if bad_row is not None else ([good()] if rng.random() < 0.5 else [])
        if cone is None:
            cone = _cone_at(rng, ubest, _logu(rng, 1e-6, 1e6), m, U, active_p=0.0)
    return st, _assemble(st, lb, ub, rows, cone, _cost(rng, st, lb, ub), _clf(rng, st, lb, ub))


def fam_far_uref(rng):
    """The unconstrained optimum 1e2…1e6 box sizes outside the box."""
    st = _structure(rng)
    lb, ub = _box(rng, st.m)
    U = _scaleU(lb, ub)
    uf = _interior(rng, lb, ub)
    rows = [_row_at(rng, uf, _logu(rng, 1e-6, 1e6), U)]
    cone = None
    if st.kind == "qp":
        rows.append(_row_at(rng, uf, _logu(rng, 1e-6, 1e6), U))
    else:
        cone = _cone_at(rng, uf, _logu(rng, 1e-6, 1e6), st.m, U)
    cost = _cost(rng, st, lb, ub, far=_logu(rng, 1e2, 1e6))
    return st, _assemble(st, lb, ub, rows, cone, cost, _clf(rng, st, lb, ub))


def fam_thesis(rng):
    """Rows and cones from :mod:`forms` (tests/support/forms.py, the numeric oracle of the blocks) with plausible posterior numbers:
    ``hocbf_row``, ``clf_row`` (with slack), ``gain_fault_cone``, ``egp_cone``, ``joint_cone``."""
    st = _structure(rng)
    m = st.m
    lb, ub = -_logu(rng, 0.5, 20.0, m), _logu(rng, 0.5, 20.0, m)
    U = _scaleU(lb, ub)
    uf = _interior(rng, lb, ub)
    sx = _logu(rng, 1e-2, 1e3)  # size of the barrier terms
    b_x = sx * rng.normal(size=m)

    def a_for(extra_at_uf):  # a_x making the constraint hold at uf with a small margin
        return -extra_at_uf + rng.exponential(0.05) * sx * (1 + np.abs(b_x) @ U)

    row = forms.hocbf_row(
        a_for(b_x @ uf), b_x, m_h=0.0, sigma_h=sx * rng.uniform(0, 0.1), psi=0.0, du_max=0.0
    )
    rows = [row]
    cone = None
    if st.kind == "qp":
        b2 = sx * rng.normal(size=m)
        rows.append(forms.hocbf_row(-b2 @ uf + sx * rng.exponential(0.2), b2))
    else:
        shape = rng.integers(3)
        if shape == 0:
            theta = rng.uniform(0.2, 1.0, m)
            vmax = rng.uniform(0.0, 0.5, m)
            kap = np.linalg.norm(b_x) * np.abs(vmax).max()
            a = np.linalg.norm(kap * uf) - (b_x * theta) @ uf + rng.exponential(0.05) * sx
            cone = forms.gain_fault_cone(a, b_x, theta, vmax)
        elif shape == 1:
            k_hat = sx * rng.uniform(0.01, 0.5, m)
            psi_g = rng.uniform(0.5, 3.0)
            b_hat = sx * 0.1 * rng.normal(size=m)
            c_x = forms.fault_margin(b_x, sx * 0.1 * rng.normal(size=m), k_hat, psi_g, rng.uniform(0, 0.1))
            mu_f, sig_f, psi_f = sx * 0.1 * rng.normal(), sx * rng.uniform(0.01, 0.3), rng.uniform(0.5, 3)
            g = np.linalg.norm(psi_g * k_hat * uf) - (b_x + b_hat) @ uf
            a = g - mu_f + psi_f * sig_f + c_x + rng.exponential(0.05) * sx
            cone = forms.egp_cone(a, b_x, mu_f, sig_f, psi_f, b_hat, k_hat, psi_g, c_x)
        else:
            n = m + 1
            R = rng.normal(size=(n, n)) * sx * rng.uniform(0.01, 0.3)
            cov = R @ R.T
            mean = sx * 0.1 * rng.normal(size=n)
            psi = rng.uniform(0.5, 3.0)
            w, V = np.linalg.eigh(cov)
            root = (V * np.sqrt(np.clip(w, 0, None))) @ V.T
            z = psi * (root[:, 0] + root[:, 1:] @ uf)
            a = np.linalg.norm(z) - (b_x + mean[1:]) @ uf - mean[0] + rng.exponential(0.05) * sx
            cone = forms.joint_cone(a, b_x, mean, cov, psi)
        if rng.random() < 0.5:
            rows = []
    clf = {}
    if st.clf:
        LgV = sx * rng.normal(size=m)
        a_c, b_c = forms.clf_row(
            sx * rng.normal(), LgV, xi=sx * rng.uniform(0, 1), sigma_V=sx * rng.uniform(0, 0.1), psi=1.0
        )
        clf = {"clf.a": a_c, "clf.b": b_c}
    cost = _cost(rng, st, lb, ub)
    return st, _assemble(st, lb, ub, rows, cone, cost, clf)


FAMILIES: dict[str, Callable] = {
    "coef_range": fam_coef_range,
    "pinned": fam_pinned,
    "apex": fam_apex,
    "parallel": fam_parallel,
    "infeasible": fam_infeasible,
    "far_uref": fam_far_uref,
    "thesis": fam_thesis,
}


def instance(family: str, index: int, seed: int = 0) -> Instance:
    """Instance ``index`` of ``family`` (its own random stream: reproducible one by one)."""
    fid = list(FAMILIES).index(family)
    rng = np.random.default_rng([seed, fid, index])
    st, values = FAMILIES[family](rng)
    return Instance(family, index, st, values)


def generate(family: str, n: int, seed: int = 0, start: int = 0) -> Iterator[Instance]:
    """``n`` instances of ``family`` from index ``start``."""
    for i in range(start, start + n):
        yield instance(family, i, seed)


def apply(inst: Instance) -> SafetyFilter:
    """The structure's filter with the instance's parameters written (checked ``update``)."""
    f = filter_for(inst.structure)
    f.update(inst.values)
    return f


# ----------------------------------------------------------------------------------- judging
VIOL_TOL = 1e-6  # scale-relative violation allowed in an ``optimal`` answer
U_TOL = 1e-6  # |u − u*|∞ / max(U) allowed in an ``optimal`` answer
OBJ_TOL = 1e-8  # or: objective gap relative to the cost scale (ill-determined u*, e.g. parallel rows)
T_TOL = 1e-6  # t* < −T_TOL: clearly infeasible; t* ≥ T_TOL: feasible with margin


@dataclass
class Verdict:
    """One instance judged against the reference.  Failure kinds: ``optimal_violated``
    (optimal, relative violation > VIOL_TOL), ``optimal_wrong`` (optimal, ``u`` off the reference
    by more than U_TOL·max(U) and the objective by more than OBJ_TOL), ``optimal_infeasible``
    (optimal on ``t* < −T_TOL``), ``not_optimal_feasible`` (not optimal on ``t* ≥ T_TOL``), and the
    yardstick's self-check ``reference_worse`` (a feasible filter answer with a lower objective)."""

    family: str
    index: int
    status: str
    t_star: float
    violation: float
    u_err: float
    obj_gap: float
    recovered: bool
    seconds: float
    failures: tuple[str, ...]
    polished: bool = True


def judge(inst: Instance) -> Verdict:
    """Solve ``inst`` with its filter (timed, recoveries counted) and judge it against
    :func:`conic_reference.conic_reference`."""
    import time

    from conic_reference import conic_reference, input_scale, objective_gap, relative_violation

    f = apply(inst)
    P = f.problem()
    ref = conic_reference(P)
    rec0 = f.recoveries
    t0 = time.perf_counter()
    res = f.solve()
    dt = time.perf_counter() - t0
    w = np.concatenate([res.u, res.slack])
    viol = relative_violation(P, w)
    u_err = obj_gap = float("nan")
    if ref.status == "optimal":
        u_err = float(np.abs(res.u - ref.u).max() / input_scale(P).max())
        obj_gap = objective_gap(P, w, ref.w)
    fails = []
    if res.status == "optimal":
        if viol > VIOL_TOL:
            fails.append("optimal_violated")
        if ref.status == "optimal" and u_err > U_TOL and not (obj_gap <= OBJ_TOL and viol <= VIOL_TOL):
            fails.append("optimal_wrong")
        if ref.t_star < -T_TOL:
            fails.append("optimal_infeasible")
    elif ref.t_star >= T_TOL:
        fails.append("not_optimal_feasible")
    if ref.status == "optimal" and viol <= 1e-9 and obj_gap < -OBJ_TOL:
        fails.append("reference_worse")  # a feasible answer beats the yardstick: the reference is wrong
    return Verdict(
        inst.family,
        inst.index,
        res.status,
        ref.t_star,
        viol,
        u_err,
        obj_gap,
        f.recoveries > rec0,
        dt,
        tuple(fails),
    )
