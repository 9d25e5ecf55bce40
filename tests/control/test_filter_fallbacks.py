"""Statuses and fallbacks: infeasible programs, the braking law, backups and failed solves."""

import numpy as np
import pytest
from forms import braking_law

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter, Tolerances


def _infeasible(f):
    f.update({"u_ref": [0.3], "r.a": -2.0, "r.b": [1.0]})  # needs u >= 2 with u in [-1, 1]


def test_relaxation_is_least_violation():
    f = SafetyFilter(1, [LinearConstraint("r")], (-1, 1))
    _infeasible(f)
    res = f.solve()
    assert res.status == "relaxed" and res.fallback == "relax"
    assert res.u[0] == pytest.approx(1.0, abs=1e-9)  # the box point closest to u >= 2
    assert res.relaxation[0] == pytest.approx(1.0, abs=1e-9)
    assert res.margins[0] == pytest.approx(-1.0, abs=1e-9)
    f.update({"r.a": 0.5})  # feasible again: back to optimal
    res = f.solve()
    assert res.status == "optimal" and res.u[0] == pytest.approx(0.3)


def test_braking_law_remark_4_5_1():
    law = braking_law(3.0, velocity=0)
    f = SafetyFilter(1, [LinearConstraint("r")], (-4, 4), fallback="backup", backup=law)
    f.update({"u_ref": [0.3], "r.a": -20.0, "r.b": [1.0]})
    for v, expected in [(5.0, -3.0), (-2.0, 3.0), (0.0, 0.0)]:
        res = f.solve(state=np.array([v, 30.0]))
        assert res.status == "infeasible-fallback" and res.fallback == "braking"
        assert res.u[0] == expected
    with pytest.raises(ValueError, match="needs the state"):
        f.solve()


def test_braking_is_projected_on_the_box():
    f = SafetyFilter(1, [LinearConstraint("r")], (-1, 1), fallback="backup", backup=braking_law(3.0))
    f.update({"u_ref": [0.3], "r.a": -20.0, "r.b": [1.0]})
    assert f.solve(state=[5.0]).u[0] == -1.0


def test_user_backup_vector():
    def backup(state):
        return -np.asarray(state)

    f = SafetyFilter(2, [LinearConstraint("r")], (-1, 1), fallback="backup", backup=backup)
    f.update({"r.a": -5.0, "r.b": [1.0, 1.0]})
    res = f.solve(state=[0.5, -3.0])
    assert res.status == "infeasible-fallback" and res.fallback == "backup"
    np.testing.assert_array_equal(res.u, [-0.5, 1.0])
    assert res.margins[0] == pytest.approx(-5.0 + 0.5)


def _hard_socp(**kw):
    """A program whose answers can never verify: the KKT tolerance is below rounding."""
    f = SafetyFilter(2, [ConeConstraint("soc")], (-1, 1), tol=Tolerances(kkt=1e-40), **kw)
    f.update({"u_ref": [2, 2], "soc.a": 0.5, "soc.b": [-1, 0.3], "soc.M": 0.3 * np.eye(2)})
    return f


def test_unverified_answer_is_never_optimal():
    f = _hard_socp(retry_with_reference=False)
    res = f.solve()
    assert res.status == "solver-error"
    assert res.fallback == "zero" and np.all(res.u == 0.0)


def test_unverified_answer_uses_backup_then_reference():
    f = _hard_socp(retry_with_reference=False, backup=lambda s: [0.5, -0.5])
    res = f.solve()
    assert res.status == "solver-error" and res.fallback == "<lambda>"
    np.testing.assert_array_equal(res.u, [0.5, -0.5])
    # a fast path that produces nothing (evaluation failed): the Ipopt retry gives the optimum
    g = SafetyFilter(2, [ConeConstraint("soc")], (-1, 1), retry_with_reference=True)
    g.update({"u_ref": [2, 2], "soc.a": 0.5, "soc.b": [-1, 0.3], "soc.M": 0.3 * np.eye(2)})
    for prog in g._fast:
        prog.trigger = lambda: None
    res = g.solve()
    assert res.status == "optimal" and res.solver == "ipopt"
    np.testing.assert_allclose(res.u, [0.46868463, 1.0], atol=1e-7)


def test_failed_evaluation_leaves_no_stale_verdict():
    """A compiled call that fails writes nothing; the previous 'verified' check must not survive."""
    f = SafetyFilter(1, [LinearConstraint("r")], (-1, 1), retry_with_reference=False)
    f.update({"u_ref": [0.3], "r.a": 0.5, "r.b": [1.0]})
    assert f.solve().status == "optimal"
    for prog in f._fast:
        prog.trigger = lambda: None  # simulate an evaluation that fails before writing outputs
    res = f.solve()
    assert res.status == "solver-error"
