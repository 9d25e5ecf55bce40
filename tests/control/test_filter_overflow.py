"""Issue 24: data that overflow the float range never verify (by construction, inside the compiled
check), and the input box has a size limit.

A cone with ``M = 1e160·I`` or ``c = 1e300`` was reported ``optimal`` with ``u = u_ref``: its scale
``σ`` was inf, every normalised entry 0, the relative margin NaN — and NaN passed. Now a non-finite
margin, scale or unscaling factor makes the check NaN, which never verifies: ``solver-error`` with
the reason. The property test draws data of magnitude up to 1e308 (most of it overflowing in
``σ`` or in the exact margin) and checks every answer against an independent numpy evaluation."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter


@cache
def socp() -> SafetyFilter:
    # no Ipopt retry (it runs the same verification graph; the compiled path is what every step uses)
    return SafetyFilter(
        2,
        [ConeConstraint("k"), LinearConstraint("r")],
        (-1, 1),
        retry_with_reference=False,
        name="overflow_probe",
    )


def huge(lo: int = 0, hi: int = 307):
    """Finite signed numbers sign · m · 10^e (m < 10, e ≤ 307): ordinary and overflowing magnitudes."""
    return st.builds(
        lambda s, m, e: s * m * 10.0**e,
        st.sampled_from([-1.0, 1.0]),
        st.floats(1.0, 9.99),
        st.one_of(st.integers(lo, 2), st.integers(150, hi)),  # ordinary, or squares overflow
    )


def independent_margins(f: SafetyFilter, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact margins and scales in numpy (np.linalg.norm scales its sum: no spurious overflow)."""
    a, b, M, c = (f.view(f"k.{n}") for n in ("a", "b", "M", "c"))
    ar, br = f.view("r.a"), f.view("r.b")
    U = np.maximum(np.abs(f["lb"]), np.abs(f["ub"]))
    with np.errstate(over="ignore", invalid="ignore"):
        cone = a[0] + b @ u - np.linalg.norm(M @ u + c)
        row = ar[0] + br @ u
        sk = abs(a[0]) + np.abs(b) @ U + np.linalg.norm(M, axis=0) @ U + np.linalg.norm(c)
        sr = abs(ar[0]) + np.abs(br) @ U
    return np.array([row, cone]), np.array([sr, sk])  # the filter's order: rows, then cones


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-2, 2), min_size=2, max_size=2),
    huge(),
    st.lists(huge(), min_size=2, max_size=2),
    st.lists(huge(), min_size=4, max_size=4),
    st.lists(huge(), min_size=2, max_size=2),
    huge(),
    st.lists(huge(), min_size=2, max_size=2),
)
def test_overflowing_data_never_verify(u_ref, a, b, M, c, ar, br):
    f = socp()
    f.update({"u_ref": u_ref, "k.a": a, "k.b": b, "k.M": np.reshape(M, (2, 2)), "k.c": c})
    f.update({"r.a": ar, "r.b": br})
    res = f.solve()
    assert np.all(res.u >= -1) and np.all(res.u <= 1)
    if res.status == "optimal":
        # by construction: every margin and scale of a verified answer is finite ...
        assert np.isfinite(res.margins).all() and np.isfinite(res.scales).all()
        assert np.isfinite(res.violation) and np.isfinite(res.kkt_residual)
        # ... and the answer holds against the independent evaluation, relative to each scale
        margins, scales = independent_margins(f, res.u)
        assert np.isfinite(scales).all()
        assert np.all(margins / scales >= -1e-8)
        np.testing.assert_allclose(res.scales[:2], scales, rtol=1e-12)
    else:
        assert res.status in ("relaxed", "infeasible-fallback", "solver-error")
    if not (np.isfinite(res.scales).all() and np.isfinite(res.margins).all()):
        assert res.status == "solver-error" and "overflow" in res.reason


@pytest.mark.parametrize(
    "data",
    [
        {"k.M": 1e160 * np.eye(2), "k.a": 1.0},
        {"k.M": np.eye(2), "k.c": [1e300, 1e300], "k.a": 1.0},
        {"k.M": np.eye(2), "k.c": [1e300, 1e300], "k.a": 1e300},
    ],
    ids=["M=1e160 I", "c=1e300", "c=a=1e300"],
)
def test_the_reported_cones_are_a_solver_error_with_the_reason(data):
    f = socp()
    f.update({"u_ref": [0.5, 0.5], "k.b": [0.0, 0.0], "k.c": [0.0, 0.0], "r.a": 1.0, "r.b": [0.0, 0.0]})
    f.update(data)
    res = f.solve()  # was: optimal, u = u_ref, cone margin -inf
    assert res.status == "solver-error"
    assert res.reason.startswith("the data overflow: the margin or scale of k is not finite")
    assert not np.isfinite(res.scales[f.margin_names.index("k")])


def test_a_finite_parameter_of_1e308_is_not_called_non_finite():
    """The precheck counted |v| >= 1e308 as non-finite and then raised a bare 'invalid parameters'."""
    f = socp()
    f.update({"u_ref": [0.5, 0.5], "k.M": np.eye(2), "k.c": [0.0, 0.0], "k.b": [0.0, 0.0], "k.a": 1e308})
    f.update({"r.a": 1.0, "r.b": [0.0, 0.0]})
    res = f.solve()
    assert res.status == "optimal" and np.allclose(res.u, [0.5, 0.5], rtol=1e-9)


@pytest.mark.parametrize("bound", [1e150, 1e300])
def test_a_box_of_1e150_or_wider_is_refused_at_build_and_on_update(bound):
    with pytest.raises(ValueError, match=r"input bounds of input\(s\) \[0\] are ±1e\+150 or wider"):
        SafetyFilter(1, [LinearConstraint("r")], (-bound, bound), name="box_probe")
    f = socp()
    with pytest.raises(ValueError, match=r"input bounds of input\(s\) \[1\]"):
        f.update(ub=[1.0, bound])
    assert list(f["ub"]) == [1.0, 1.0]  # restored


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("abc", r"parameter 'r\.b' must be real numbers, got the string 'abc'"),
        (1j, r"parameter 'r\.b' must be real, got complex values"),
        (None, r"parameter 'r\.b' must be real numbers, got None"),
    ],
)
def test_a_parameter_that_is_not_numbers_is_named(value, match):
    with pytest.raises(ValueError, match=match):
        socp().set("r.b", value)
