"""Bad inputs are rejected with a clear ValueError before any solver runs."""

import numpy as np
import pytest

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter, Slack


@pytest.fixture(scope="module")
def filt():
    return SafetyFilter(2, [LinearConstraint("cbf"), ConeConstraint("soc")], (-1, 1))


@pytest.mark.parametrize("name", ["u_ref", "cbf.a", "cbf.b", "soc.M", "soc.c", "lb"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_in_set_is_rejected(filt, name, bad):
    value = np.full(filt[name].shape, bad)
    with pytest.raises(ValueError, match="NaN or Inf"):
        filt.set(name, value)


@pytest.mark.parametrize("name", ["u_ref", "cbf.b", "soc.a", "soc.M"])
def test_non_finite_written_to_a_view_is_caught_at_solve(filt, name):
    view = filt.view(name)
    old = view.copy()
    calls = filt.recoveries
    try:
        view.flat[0] = np.nan
        with pytest.raises(ValueError, match=rf"non-finite.*{name.split('.')[0]}"):
            filt.solve()
    finally:
        view[...] = old
    assert filt.recoveries == calls
    assert filt.solve().status == "optimal"


def test_wrong_sizes(filt):
    with pytest.raises(ValueError, match="needs 2 values"):
        filt.set("u_ref", [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="needs 4 values"):
        filt.set("soc.M", np.eye(3))
    with pytest.raises(KeyError, match="unknown parameter"):
        filt.set("nope", 1.0)


def test_inconsistent_bounds(filt):
    with pytest.raises(ValueError, match="inconsistent input bounds"):
        filt.update(lb=[0.5, 0.0], ub=[0.4, 1.0])
    filt.update(lb=-1, ub=1)
    filt.view("lb")[0] = 2.0  # bypasses the checked setter
    try:
        with pytest.raises(ValueError, match="inconsistent input bounds"):
            filt.solve()
    finally:
        filt.view("lb")[0] = -1.0
    with pytest.raises(ValueError, match="inconsistent"):
        SafetyFilter(1, [LinearConstraint("r")], (1, 0), compile=False)
    with pytest.raises(ValueError, match="finite"):
        SafetyFilter(1, [LinearConstraint("r")], (-np.inf, 0), compile=False)


def test_quadratic_cost_needs_spd_H():
    f = SafetyFilter(
        1, [LinearConstraint("clf", slack="d")], (-1, 1), slacks=[Slack("d")], cost="quadratic", compile=False
    )
    with pytest.raises(ValueError, match="positive definite"):
        f.set("H", [[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(ValueError, match="symmetric"):
        f.set("H", [[1.0, 0.5], [0.0, 1.0]])


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"solver": "superscs"}, "unknown solver"),
        ({"cost": "l1"}, "cost must be"),
        ({"fallback": "backup"}, "needs a backup"),
        ({"fallback": "pray"}, "fallback must be"),
        ({"slacks": [Slack("d", weight=0.0)]}, "positive finite weight"),
    ],
)
def test_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SafetyFilter(1, [LinearConstraint("r")], (-1, 1), compile=False, **kwargs)


def test_bad_blocks():
    with pytest.raises(ValueError, match="unique"):
        SafetyFilter(1, [LinearConstraint("r"), ConeConstraint("r")], (-1, 1), compile=False)
    with pytest.raises(ValueError, match="unknown slack"):
        SafetyFilter(1, [LinearConstraint("r", slack="d")], (-1, 1), compile=False)
    with pytest.raises(ValueError, match="positive integer"):
        SafetyFilter(0, [LinearConstraint("r")], (-1, 1), compile=False)


def test_filter_name_must_be_an_identifier():
    with pytest.raises(ValueError, match="identifier"):
        SafetyFilter(1, [LinearConstraint("cbf")], (-1.0, 1.0), name="ch6-nominal")
