"""Feasibility diagnostics (Theorem 6.4.1, Lemmas 6.4.2/6.4.3): exact where claimed, and not guarantees."""

import numpy as np
import pytest

from gpsafe.control import ConeConstraint, SafetyFilter, cone_diagnostics


def _sup_margin(M, c, a, b, rng):
    """max of the concave a + bᵀu − ‖Mu + c‖ over a huge box, by an independent conic solver
    (cvxpy + Clarabel): > 0 iff feasible away from the boundary case; an unbounded sup shows up as a
    large value at the box edge.  (A multistart L-BFGS-B missed unbounded null-space directions.)"""
    import cvxpy as cp

    u = cp.Variable(b.size)
    prob = cp.Problem(cp.Maximize(a + b @ u - cp.norm(M @ u + c)), [cp.abs(u) <= 1e5])
    prob.solve(solver=cp.CLARABEL)
    return float(prob.value)


def test_theorem_6_4_1_is_exact_on_random_cones():
    rng = np.random.default_rng(4)
    checked = {True: 0, False: 0}
    for _ in range(200):
        m = rng.integers(1, 4)
        k = rng.integers(1, 4)
        M = rng.normal(size=(k, m))
        c = rng.normal(size=k) * rng.uniform(0, 2)
        b = rng.normal(size=m) * rng.uniform(0, 2)
        a = rng.normal() * 2
        sup = _sup_margin(M, c, a, b, rng)
        if abs(sup) < 1e-3:
            continue  # borderline: the numerical sup cannot decide
        d = cone_diagnostics("soc", M, c, a, b)
        assert d.theorem_6_4_1 == (sup > 0), (M, c, a, b, sup)
        checked[sup > 0] += 1
    assert min(checked.values()) >= 20, checked


def _socp(lb, ub):
    return SafetyFilter(2, [ConeConstraint("soc")], (lb, ub), diagnostics=True)


def test_lemma_6_4_3_is_not_sufficient_with_an_input_box():
    f = _socp(-1, 1)
    f.update({"soc.M": 0.1 * np.eye(2), "soc.b": [1.0, 0.0], "soc.a": -5.0})
    res = f.solve()
    (d,) = res.diagnostics
    assert d.lemma_6_4_3 and d.zeta <= 0  # the "sufficient" condition holds ...
    assert d.theorem_6_4_1  # ... and without the box the cone is feasible ...
    assert res.status == "relaxed" and d.solver_feasible is False  # ... but the program is not


def test_lemma_6_4_2_is_not_necessary():
    f = _socp(-1, 1)
    f.update({"soc.M": np.eye(2), "soc.b": [0.01, 0.0], "soc.a": 1.0})
    res = f.solve()
    (d,) = res.diagnostics
    assert d.lemma_6_4_2 is False and d.lemma_6_4_2_value > 0  # the "necessary" condition fails ...
    assert res.status == "optimal" and d.solver_feasible is True  # ... yet u = 0 is feasible


def test_thesis_form_values():
    psi, k = 0.5, np.array([0.2, 0.4])
    M = psi * np.diag(k)
    b = np.array([0.3, -0.1])
    d = cone_diagnostics("egp", M, np.zeros(2), -1.0, b)
    K = np.diag(k**2)  # K̂ of (6.20): k̂ is a standard deviation, so the cone is ψ_g‖diag(k̂) u‖
    assert d.lemma_6_4_2_value == pytest.approx(1 - b @ np.linalg.solve(K, b) / psi**2)
    assert d.zeta == pytest.approx(np.linalg.eigvalsh(psi**2 * K - np.outer(b, b)).min())
    # with c = 0 and a < 0, feasibility without a box is exactly ‖K^{-1/2} b‖ > ψ
    assert d.theorem_6_4_1 == (np.linalg.norm(b / k) > psi)
