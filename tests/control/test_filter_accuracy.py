"""Accuracy: 256 random QPs for each m = 1, 2, 3 and 256 random SOCPs against exact references.

Reference (QPs and SOCPs): the independent scale-aware conic reference (:mod:`conic_reference`:
Clarabel on the program scaled per constraint, polished on the KKT system).  The former QP reference
(active-set enumeration with tolerances in one absolute scale) accepted rows violated by a large
fraction of their own scale when their coefficients were small (issue 10).  Every instance is
feasible by construction; the test demands status optimal, max |u − u*| ≤ 1e−6, a scale-relative
violation ≤ 1e−6 in every optimal answer, no instance that is optimal and wrong, and no box
violation at all.  The mix of inactive, row-active
and box-active solutions is counted so that the test cannot pass on trivial instances.
"""

from functools import cache

import numpy as np
import pytest
from conic_reference import conic_reference, relative_violation

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter, Slack

N = 256
U_TOL = 1e-6
VIOL_TOL = 1e-6  # scale-relative (each row/cone over its own scale σ)


@cache
def qp_filters(m: int, solver: str) -> tuple[SafetyFilter, SafetyFilter]:
    tracking = SafetyFilter(
        m, [LinearConstraint("cbf1"), LinearConstraint("cbf2")], (-1.0, 1.0), solver=solver
    )
    quadratic = SafetyFilter(
        m,
        [LinearConstraint("clf", slack="delta"), LinearConstraint("cbf")],
        (-1.0, 1.0),
        slacks=[Slack("delta")],
        cost="quadratic",
        solver=solver,
    )
    return tracking, quadratic


@cache
def socp_filter(m: int, solver: str) -> SafetyFilter:
    return SafetyFilter(
        m, [ConeConstraint("soc", rows=m + 1), LinearConstraint("cbf")], (-1.0, 1.0), solver=solver
    )


def _box(rng, m):
    U = np.exp(rng.uniform(np.log(0.5), np.log(50.0), m))
    shift = rng.uniform(-0.3, 0.3, m) * U
    return shift - U, shift + U


def _feasible_row(rng, m, uf, active_bias):
    """A row a + bᵀu ≥ 0 holding at uf (margin 0 with some probability), randomly scaled."""
    b = rng.normal(size=m)
    margin = 0.0 if rng.random() < 0.3 else rng.exponential(active_bias)
    scale = 10.0 ** rng.uniform(-3, 3)
    return scale * (margin - b @ uf), scale * b


def _uref(rng, lb, ub):
    kind = rng.integers(3)
    mid, half = 0.5 * (lb + ub), 0.5 * (ub - lb)
    if kind == 0:
        return mid + rng.uniform(-0.5, 0.5, lb.size) * half  # inside the box
    if kind == 1:
        return mid + rng.uniform(-3, 3, lb.size) * half  # often outside the box
    return mid + rng.normal(size=lb.size) * half


def qp_instance(rng, m, filters):
    tracking, quadratic = filters
    lb, ub = _box(rng, m)
    uf = lb + (ub - lb) * rng.uniform(0.1, 0.9, m)
    if rng.random() < 0.5:
        f = tracking
        f.update(lb=lb, ub=ub, u_ref=_uref(rng, lb, ub))
        for name in ("cbf1", "cbf2"):
            a, b = _feasible_row(rng, m, uf, 0.3 * np.abs(ub - lb).mean())
            f.update({f"{name}.a": a, f"{name}.b": b})
    else:
        f = quadratic
        n = m + 1
        Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
        H = Q @ np.diag(10.0 ** rng.uniform(-2, 1, n)) @ Q.T
        H = 0.5 * (H + H.T)
        w_unc = np.concatenate([_uref(rng, lb, ub), rng.normal(size=1)])
        a, b = _feasible_row(rng, m, uf, 0.3 * np.abs(ub - lb).mean())
        ca_, cb = rng.normal(), rng.normal(size=m)
        f.update(
            {"lb": lb, "ub": ub, "H": H, "F": -H @ w_unc, "cbf.a": a, "cbf.b": b, "clf.a": ca_, "clf.b": cb}
        )
    return f


def socp_instance(rng, m, f):
    lb, ub = _box(rng, m)
    uf = lb + (ub - lb) * rng.uniform(0.1, 0.9, m)
    k = m + 1
    kind = rng.integers(3)
    if kind == 0:  # (5.21)/(5.24): ‖b‖‖v_max‖ ‖u‖
        M = np.vstack([rng.uniform(0.05, 1.0) * np.eye(m), np.zeros((1, m))])
        c = np.zeros(k)
    elif kind == 1:  # (6.19)/(6.30): ψ_g ‖diag(k̂) u‖
        M = np.vstack([np.diag(rng.uniform(0.05, 1.5, m)), np.zeros((1, m))])
        c = np.zeros(k)
    else:  # joint ψ ‖Σ^{1/2}[1; u]‖
        R = rng.normal(size=(k, k)) * rng.uniform(0.1, 1.0)
        S = R @ R.T + 1e-3 * np.eye(k)
        w, V = np.linalg.eigh(S)
        root = (V * np.sqrt(w)) @ V.T
        M, c = root[:, 1:], root[:, 0]
    b = rng.normal(size=m)
    margin = 0.0 if rng.random() < 0.3 else rng.exponential(0.5 * np.abs(ub - lb).mean())
    scale = 10.0 ** rng.uniform(-2, 2)
    a = np.linalg.norm(M @ uf + c) - b @ uf + margin
    if rng.random() < 0.5:
        ra, rb = _feasible_row(rng, m, uf, 0.3 * np.abs(ub - lb).mean())
    else:
        ra, rb = 1.0, np.zeros(m)  # the row is absent (0·u + 1 ≥ 0)
    f.update(
        {
            "lb": lb,
            "ub": ub,
            "u_ref": _uref(rng, lb, ub),
            "soc.M": scale * M,
            "soc.c": scale * c,
            "soc.a": scale * a,
            "soc.b": scale * b,
            "cbf.a": ra,
            "cbf.b": rb,
        }
    )
    return f


def _classify(f, w, counts):
    P = f.problem()
    m = P.n_u
    u = w[:m]
    scale = 1.0 + np.abs(u).max()
    if np.any(
        np.isclose(u, P.lbw[:m], rtol=0, atol=1e-9 * scale)
        | np.isclose(u, P.ubw[:m], rtol=0, atol=1e-9 * scale)
    ):
        counts["box"] += 1
    g = [P.a[i] + P.A[i] @ w for i in range(len(P.a))] + [
        a + b @ w - np.linalg.norm(M @ w + c) for M, c, a, b in P.cones
    ]
    rows = np.array(g)
    rs = 1.0 + np.abs(P.a).max(initial=0) + max([abs(cn[2]) for cn in P.cones], default=0)
    if (np.abs(rows) <= 1e-9 * rs * scale).any():
        counts["active"] += 1
    else:
        counts["inactive_rows"] += 1


def _run(kind: str, m: int, solver: str, n: int):
    rng = np.random.default_rng(1000 * m + (0 if kind == "qp" else 7) + (0 if solver == "ipm" else 3))
    counts = {"box": 0, "active": 0, "inactive_rows": 0}
    worst, wrong_optimal, box_violations, not_optimal = 0.0, 0, 0, []
    for i in range(n):
        if kind == "qp":
            f = qp_instance(rng, m, qp_filters(m, solver))
        else:
            f = socp_instance(rng, m, socp_filter(m, solver))
        P = f.problem()
        r = conic_reference(P)
        assert r.status == "optimal", f"instance {i} is feasible by construction, reference says {r.status}"
        ref = r.w
        res = f.solve()
        err = float(np.abs(res.u - ref[:m]).max())
        box_violations += int((res.u < f["lb"]).any() or (res.u > f["ub"]).any())
        if res.status == "optimal":
            worst = max(worst, err)
            viol = relative_violation(P, np.concatenate([res.u, res.slack]))
            wrong_optimal += int(err > U_TOL or viol > VIOL_TOL)
        else:
            not_optimal.append((i, res.status))
        _classify(f, ref, counts)
    return worst, wrong_optimal, box_violations, not_optimal, counts


@pytest.mark.parametrize("m", [1, 2, 3])
def test_qp_matches_active_set_enumeration(m):
    worst, wrong, box, not_opt, counts = _run("qp", m, "ipm", N)
    assert box == 0
    assert wrong == 0
    assert not not_opt, f"feasible instances not solved: {not_opt[:5]}"
    assert worst <= U_TOL
    assert min(counts.values()) >= 20, counts  # a real mix of inactive, active and box-active


def test_socp_matches_polished_reference():
    totals = {"box": 0, "active": 0, "inactive_rows": 0}
    for m, n in ((1, 64), (2, 128), (3, 64)):
        worst, wrong, box, not_opt, counts = _run("socp", m, "ipm", n)
        assert box == 0
        assert wrong == 0
        assert not not_opt, f"m={m}: feasible instances not solved: {not_opt[:5]}"
        assert worst <= U_TOL
        for k in totals:
            totals[k] += counts[k]
    assert min(totals.values()) >= 20, totals


@pytest.mark.parametrize("kind,m", [("qp", 2), ("socp", 2)])
def test_reference_backend_ipopt_is_verified_too(kind, m):
    worst, wrong, box, not_opt, _ = _run(kind, m, "ipopt", 64)
    assert box == 0
    assert wrong == 0
    assert not not_opt
    assert worst <= U_TOL
