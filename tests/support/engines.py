"""Both engines of a scenario compared (``run_scenario(..., engine="python" | "native")``): the
check the scenario-engine tests and the thesis scenario tests share."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from gpsafe.sim import run_scenario


def same_run(sc, ctrl, draw, python_only=("diag.solve_time",)):
    """Both engines on ``draw``: the same columns (the policy state ``s.*`` added, the Python
    step's own diagnostics absent), every value to 1e-8 of its column's scale, the same Outcome."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        tp, op = run_scenario(sc, ctrl, draw.seed, draw=draw)
        tn, on = run_scenario(sc, ctrl, draw.seed, draw=draw, engine="native")
    assert (tp.meta["engine"], tn.meta["engine"]) == ("python", "native")
    py, nat = set(tp.columns), set(tn.columns)
    assert py - nat == set(python_only)
    assert all(c.startswith("s.") for c in nat - py)  # the policy's state (if it has one)
    assert np.isnan(tn["ctrl.wall_time"]).all()  # not measured per step in C++
    for c in sorted((py & nat) - {"ctrl.wall_time"}):
        a, b = np.asarray(tp[c], dtype=float), np.asarray(tn[c], dtype=float)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=c)
        scale = max(1.0, float(np.nanmax(np.abs(a)))) if np.isfinite(a).any() else 1.0
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-8 * scale, equal_nan=True, err_msg=c)
    assert on.violated_by == op.violated_by and on.goal == op.goal
    for name in op.min_h:
        assert on.min_h[name] == pytest.approx(op.min_h[name], abs=1e-8 * op.extra["scale"][name])
        f_p, f_n = op.first_violation[name], on.first_violation[name]
        assert (math.isnan(f_p) and math.isnan(f_n)) or f_p == f_n
    return tp, tn
