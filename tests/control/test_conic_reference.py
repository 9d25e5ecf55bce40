"""Self-test of the scale-aware conic reference against closed forms.

1-D QPs (clip of ``u_ref`` to the feasible interval), projection onto a half-space, projection onto
a second-order cone (including the apex), a soft row with a slack, a pinned input, and ``t*`` of a
single row — each with coefficients from 1e-12 to 1e9, so that the scaling itself is under test.
"""

from __future__ import annotations

import numpy as np
import pytest
from conic_reference import (
    conic_reference,
    feasibility_margin,
    input_scale,
    relative_violation,
)

from gpsafe.control import ProblemData

TOL = 1e-9  # relative to the box scale U; the reference is polished to ~1e-12


def _qp(H, F, A, a, lb, ub, cones=(), n_u=None):
    m = len(lb) if n_u is None else n_u
    nw = len(F)
    lbw = np.concatenate([lb, -np.inf * np.ones(nw - m)])
    ubw = np.concatenate([ub, np.inf * np.ones(nw - m)])
    return ProblemData(
        np.asarray(H, float), np.asarray(F, float), np.asarray(A, float).reshape(-1, nw),
        np.asarray(a, float), tuple(cones), lbw, ubw, m,
    )  # fmt: skip


def _loguniform(rng, lo, hi):
    return 10.0 ** rng.uniform(np.log10(lo), np.log10(hi))


def test_one_dimensional_qp_is_the_clipped_reference():
    rng = np.random.default_rng(1)
    for _ in range(150):
        lb, ub = np.sort(rng.uniform(-3, 3, 2)) * _loguniform(rng, 1e-3, 1e3)
        r = rng.uniform(-2, 2) * max(abs(lb), abs(ub))
        s = _loguniform(rng, 1e-12, 1e9)
        b = s * rng.choice([-1.0, 1.0])
        x0 = rng.uniform(lb, ub)  # the row's root lies in the box: feasible
        a = -b * x0
        P = _qp([[2.0]], [-2.0 * r], [[b]], [a], np.array([lb]), np.array([ub]))
        lo, hi = (x0, ub) if b > 0 else (lb, x0)
        expect = min(max(r, lo), hi)
        ref = conic_reference(P)
        assert ref.status == "optimal" and ref.polished
        assert abs(ref.u[0] - expect) <= TOL * input_scale(P)[0], (a, b, lb, ub, r)
        assert ref.violation <= 1e-12


def test_one_row_infeasible_by_a_fraction_and_its_t_star():
    rng = np.random.default_rng(2)
    for _ in range(100):
        lb, ub = -1.0, 1.0
        s = _loguniform(rng, 1e-12, 1e9)
        frac = _loguniform(rng, 1e-4, 5e-2)
        # a + b u ≥ 0 with b = s: max over box is a + s; σ = |a| + s; t* = (a + s)/(|a| + s)
        a = -s * (1 + frac)
        P = _qp([[2.0]], [0.0], [[s]], [a], np.array([lb]), np.array([ub]))
        t = feasibility_margin(P)
        assert t == pytest.approx((a + s) / (abs(a) + s), rel=1e-7)
        assert conic_reference(P).status == "infeasible"
        a = s * (frac - 1)  # feasible with margin
        P = _qp([[2.0]], [0.0], [[s]], [a], np.array([lb]), np.array([ub]))
        assert feasibility_margin(P) == pytest.approx((a + s) / (abs(a) + s), rel=1e-7)
        ref = conic_reference(P)
        assert ref.status == "optimal" and abs(ref.u[0] - (1 - frac)) <= TOL


@pytest.mark.parametrize("m", [2, 3])
def test_projection_onto_a_half_space(m):
    rng = np.random.default_rng(10 + m)
    for _ in range(120):
        s = _loguniform(rng, 1e-12, 1e9)
        b = s * rng.normal(size=m)
        r = rng.normal(size=m)
        a = -b @ r + s * rng.normal()  # active or not, at random
        big = 10.0 * (1.0 + np.abs(r).max() + abs(a) / np.linalg.norm(b))
        expect = r + max(0.0, -(a + b @ r)) / (b @ b) * b
        P = _qp(2 * np.eye(m), -2 * r, b[None], [a], -big * np.ones(m), big * np.ones(m))
        ref = conic_reference(P)
        assert ref.status == "optimal" and ref.polished
        assert np.abs(ref.u - expect).max() <= TOL * big


def _soc_projection(t, z):
    nz = np.linalg.norm(z)
    if nz <= t:
        return t, z
    if nz <= -t:
        return 0.0, 0.0 * z
    al = 0.5 * (t + nz)
    return al, al * z / nz


@pytest.mark.parametrize("m", [2, 3])
def test_projection_onto_a_second_order_cone(m):
    """``min ‖u − r‖²`` s.t. ``‖u_{1:}‖ ≤ u_0`` (``M = [0 I]``, ``b = e_0``), scaled by ``s``:
    inside, on the boundary, and at the apex (``‖r_{1:}‖ ≤ −r_0``)."""
    rng = np.random.default_rng(20 + m)
    kinds = {"inside": 0, "boundary": 0, "apex": 0}
    for i in range(150):
        s = _loguniform(rng, 1e-12, 1e9)
        r = rng.normal(size=m)
        kind = ("inside", "boundary", "apex")[i % 3]
        nz = np.linalg.norm(r[1:])
        r[0] = {"inside": 1.5, "boundary": 0.3, "apex": -1.5}[kind] * nz
        kinds[kind] += 1
        M = s * np.hstack([np.zeros((m - 1, 1)), np.eye(m - 1)])
        b = s * np.eye(m)[0]
        t, z = _soc_projection(r[0], r[1:])
        expect = np.concatenate([[t], z])
        big = 10.0 * (1.0 + np.abs(r).max())
        P = _qp(2 * np.eye(m), -2 * r, np.zeros((0, m)), [], -big * np.ones(m), big * np.ones(m),
                cones=[(M, np.zeros(m - 1), 0.0, b)])  # fmt: skip
        ref = conic_reference(P)
        assert ref.status == "optimal" and ref.polished, (kind, s)
        assert np.abs(ref.u - expect).max() <= TOL * big, (kind, s, ref.u, expect)
        if kind == "apex":
            assert any(n.startswith("apex") for n in ref.active)
    assert min(kinds.values()) >= 50


def test_soft_row_with_slack_closed_form():
    rng = np.random.default_rng(4)
    for _ in range(120):
        s = _loguniform(rng, 1e-12, 1e9)
        b, wgt = s * rng.normal(), _loguniform(rng, 1e-2, 1e4)
        r = rng.normal()
        a = s * rng.normal()
        g = a + b * r
        lam = max(0.0, -g / (b * b / 2 + 1 / (2 * wgt)))
        u, d = r + lam * b / 2, lam / (2 * wgt)
        big = 10.0 * (1 + abs(r) + abs(u))
        P = _qp(np.diag([2.0, 2 * wgt]), [-2 * r, 0.0], [[b, 1.0]], [a], np.array([-big]), np.array([big]))
        ref = conic_reference(P)
        assert ref.status == "optimal" and ref.polished
        assert abs(ref.u[0] - u) <= TOL * big
        assert abs(ref.slack[0] - d) <= TOL * (abs(d) + abs(a) + abs(b) * big)
        assert feasibility_margin(P) == np.inf  # soft rows do not count


def test_pinned_input_is_eliminated():
    """``lb_1 = ub_1``: the answer is the 1-D projection in the free input, whatever the row."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        s = _loguniform(rng, 1e-12, 1e9)
        fixed = rng.uniform(-1, 1)
        b = s * rng.normal(size=2)
        x0 = rng.uniform(-1, 1)
        a = -b[0] * x0 - b[1] * fixed  # the row vanishes at u_0 = x0 when u_1 = fixed
        r = rng.normal(size=2) * 2
        P = _qp(2 * np.eye(2), -2 * r, b[None], [a], np.array([-1.0, fixed]), np.array([1.0, fixed]))
        lo, hi = (x0, 1.0) if b[0] > 0 else (-1.0, x0)
        ref = conic_reference(P)
        assert ref.status == "optimal"
        assert ref.u[1] == fixed
        assert abs(ref.u[0] - min(max(r[0], lo), hi)) <= TOL


def test_scale_invariance_of_the_measure():
    """Multiplying one row by any positive factor changes neither ``u*``, the violation nor ``t*``."""
    rng = np.random.default_rng(6)
    b = rng.normal(size=2)
    a = 0.1
    base = _qp(2 * np.eye(2), [-4.0, 3.0], b[None], [a], -np.ones(2), np.ones(2))
    ref0 = conic_reference(base)
    w = np.array([0.3, -2.0])
    for k in (1e-12, 1e-6, 1.0, 1e5, 1e9):
        P = _qp(2 * np.eye(2), [-4.0, 3.0], k * b[None], [k * a], -np.ones(2), np.ones(2))
        ref = conic_reference(P)
        assert np.abs(ref.u - ref0.u).max() <= TOL
        assert ref.t_star == pytest.approx(ref0.t_star, rel=1e-8)
        assert relative_violation(P, w) == pytest.approx(relative_violation(base, w), rel=1e-12)


def test_nonfinite_point_is_an_error():
    P = _qp([[2.0]], [0.0], [[1.0]], [0.0], np.array([-1.0]), np.array([1.0]))
    with pytest.raises(ValueError):
        relative_violation(P, np.array([np.nan]))


def test_agrees_with_ecos_on_random_socps():
    """Cross-check with a different interior-point solver (ECOS through cvxpy, unscaled) on
    moderately scaled random SOCPs with rows, a cone, a soft row and a box: the reference is
    feasible, never worse in objective, and agrees to ECOS's own accuracy (an IPM's primal
    error along an active cone is ~1e-5; the polished reference is exact to rounding)."""
    cp = pytest.importorskip("cvxpy")
    rng = np.random.default_rng(8)
    for _ in range(30):
        m = int(rng.integers(1, 4))
        lb, ub = -rng.uniform(0.5, 3, m), rng.uniform(0.5, 3, m)
        uf = rng.uniform(0.5 * lb, 0.5 * ub)
        b1 = rng.normal(size=m)
        a1 = -b1 @ uf + rng.exponential(0.3)
        M = rng.normal(size=(m + 1, m))
        c = rng.normal(size=m + 1) * 0.3
        b = rng.normal(size=m)
        a = np.linalg.norm(M @ uf + c) - b @ uf + rng.exponential(0.3)
        bs, as_ = rng.normal(size=m), rng.normal()
        r = rng.normal(size=m) * 3
        wd = rng.uniform(1, 10)
        nw = m + 1
        A = np.zeros((2, nw))
        A[0, :m], A[1, :m], A[1, m] = b1, bs, 1.0
        Mw = np.hstack([M, np.zeros((m + 1, 1))])
        bw = np.concatenate([b, [0.0]])
        H = np.diag([2.0] * m + [2 * wd])
        F = np.concatenate([-2 * r, [0.0]])
        P = _qp(H, F, A, [a1, as_], lb, ub, cones=[(Mw, c, a, bw)], n_u=m)
        ref = conic_reference(P)
        w = cp.Variable(nw)
        cons = [a1 + b1 @ w[:m] >= 0, as_ + bs @ w[:m] + w[m] >= 0, w[:m] >= lb, w[:m] <= ub]
        cons.append(cp.norm(M @ w[:m] + c, 2) <= a + b @ w[:m])
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(w, H) + F @ w), cons)
        prob.solve(solver="ECOS", abstol=1e-10, reltol=1e-10, feastol=1e-10)
        assert ref.status == "optimal" and ref.polished
        assert ref.violation <= 1e-12
        assert np.abs(ref.w - w.value).max() <= 1e-4 * (1 + np.abs(w.value).max())
        assert ref.objective <= prob.value + 1e-9 * (1 + abs(prob.value))  # ECOS: feastol 1e-10
