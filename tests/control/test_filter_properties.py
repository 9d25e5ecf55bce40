"""Property tests: whenever the status is optimal every constraint holds to 1e-8; u is always in the box."""

from functools import cache

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter, Slack

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@cache
def qp() -> SafetyFilter:
    return SafetyFilter(
        2,
        [LinearConstraint("clf", slack="d"), LinearConstraint("cbf1"), LinearConstraint("cbf2")],
        (-1, 1),
        slacks=[Slack("d")],
    )


@cache
def socp() -> SafetyFilter:
    return SafetyFilter(2, [ConeConstraint("soc", rows=3), LinearConstraint("cbf")], (-1, 1))


def _check(f, res):
    lb, ub = f["lb"], f["ub"]
    assert np.all(res.u >= lb) and np.all(res.u <= ub)  # never a box violation, whatever the status
    if res.status == "optimal":
        P = f.problem()
        w = np.concatenate([res.u, res.slack])
        assert np.all(P.a + P.A @ w >= -1e-8)
        for M, c, a, b in P.cones:
            assert a + b @ w - np.linalg.norm(M @ w + c) >= -1e-8
        assert np.all(res.margins >= -1e-8)
    else:
        assert res.status in ("relaxed", "infeasible-fallback", "solver-error")


@settings(max_examples=150, deadline=None)
@given(
    st.lists(finite, min_size=2, max_size=2),
    st.lists(finite, min_size=3, max_size=3),
    st.lists(finite, min_size=6, max_size=6),
    st.floats(0.01, 100),
)
def test_qp_optimal_means_feasible(u_ref, a, b, box):
    f = qp()
    f.update(lb=[-box, -box / 2], ub=[box, box], u_ref=u_ref)
    for i, name in enumerate(("clf", "cbf1", "cbf2")):
        f.update({f"{name}.a": a[i], f"{name}.b": b[2 * i : 2 * i + 2]})
    _check(f, f.solve())


@settings(max_examples=150, deadline=None)
@given(
    st.lists(finite, min_size=2, max_size=2),
    finite,
    st.lists(finite, min_size=2, max_size=2),
    st.lists(st.floats(-5, 5), min_size=6, max_size=6),
    st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    st.floats(0.01, 100),
)
def test_socp_optimal_means_feasible(u_ref, a, b, M, c, box):
    f = socp()
    f.update(
        {
            "lb": -box,
            "ub": box,
            "u_ref": u_ref,
            "soc.a": a,
            "soc.b": b,
            "soc.M": np.reshape(M, (3, 2)),
            "soc.c": c,
        }
    )
    _check(f, f.solve())
