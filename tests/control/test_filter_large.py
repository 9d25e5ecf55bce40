"""Programs with hundreds to a thousand barrier rows and up to 12 inputs (issue 26), against the
independent conic reference (:mod:`conic_reference`: Clarabel + KKT polish in extended precision).

The old dense solver refused more than 24 variables (one relaxation amount per barrier row); the
structured one takes any number of rows.  Each family is judged like :mod:`test_filter_scale`:
``optimal`` ⇒ relative violation ≤ VIOL_TOL and ``u`` within U_TOL·max(U) of ``u*`` (or the
objective within OBJ_TOL); ``t* < −T_TOL`` ⇒ not ``optimal``; ``t* ≥ T_TOL`` ⇒ ``optimal``.
The data preparation and verification run in-process (``compile=False``: building C for a thousand
rows takes minutes); the conic solver is the compiled C in both cases.  The closed-loop instance is
a point robot among discs through :func:`gpsafe.safety_filter` (compiled, as a user gets it).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conic_reference import conic_reference, input_scale, objective_gap, relative_violation
from filter_families import OBJ_TOL, T_TOL, U_TOL, VIOL_TOL

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter
from gpsafe.status import Status


def _large_filter(k: int, m: int, n_cones: int) -> SafetyFilter:
    rows = [LinearConstraint(f"r{i}") for i in range(k)]
    cones = [ConeConstraint(f"c{i}", rows=m) for i in range(n_cones)]
    return SafetyFilter(m, rows + cones, (-1.0, 1.0), compile=False, name=f"large_{k}_{m}_{n_cones}")


def _instance(rng: np.random.Generator, k: int, m: int, n_cones: int, kind: str) -> dict:
    """Rows through a feasible point ``u_f`` with margins of random sizes (some active at the
    optimum, some far: screened by the box), a few cones around ``u_f``; ``kind="infeasible"``
    adds a pair of contradicting rows."""
    uf = rng.uniform(-0.5, 0.5, m)
    vals: dict = {"u_ref": rng.uniform(-3.0, 3.0, m)}
    scale = 10.0 ** rng.uniform(-3, 3, k)  # rows of very different sizes
    for i in range(k):
        b = rng.normal(size=m) * scale[i]
        margin = rng.exponential(0.3) if rng.random() < 0.7 else rng.uniform(2.0, 20.0)  # near / far
        vals[f"r{i}.a"] = -b @ uf + margin * np.abs(b).sum()
        vals[f"r{i}.b"] = b
    if kind == "infeasible":  # b·u ≥ 1 and −b·u ≥ 1 cannot both hold
        b = rng.normal(size=m)
        vals["r0.a"], vals["r0.b"] = -1.0, b
        vals["r1.a"], vals["r1.b"] = -1.0, -b
    for i in range(n_cones):
        M = rng.normal(size=(m, m)) * 0.3
        c = rng.normal(size=m) * 0.1
        b = rng.normal(size=m)
        vals.update({f"c{i}.a": np.linalg.norm(M @ uf + c) - b @ uf + rng.exponential(0.3), f"c{i}.b": b})
        vals.update({f"c{i}.M": M, f"c{i}.c": c})
    return vals


def _judge(f: SafetyFilter) -> tuple[str, list[str]]:
    P = f.problem()
    ref = conic_reference(P)
    res = f.solve()
    w = np.concatenate([res.u, res.slack])
    viol = relative_violation(P, w)
    fails = []
    if res.status == "optimal":
        if viol > VIOL_TOL:
            fails.append(f"optimal but violated by {viol:.3g}")
        if ref.status == "optimal":
            u_err = float(np.abs(res.u - ref.u).max() / input_scale(P).max())
            if u_err > U_TOL and not (objective_gap(P, w, ref.w) <= OBJ_TOL and viol <= VIOL_TOL):
                fails.append(f"optimal but u off the reference by {u_err:.3g}")
        if ref.t_star < -T_TOL:
            fails.append(f"optimal on an infeasible program (t* = {ref.t_star:.3g})")
    elif ref.t_star >= T_TOL:
        fails.append(f"{res.status} on a feasible program (t* = {ref.t_star:.3g})")
    return str(res.status), fails


@pytest.mark.parametrize(
    ("k", "m", "n_cones", "n"),
    [(50, 2, 0, 12), (200, 2, 0, 6), (200, 7, 3, 4), (1000, 2, 0, 3), (1000, 12, 2, 2)],
)
def test_large_families_against_reference(k, m, n_cones, n):
    f = _large_filter(k, m, n_cones)
    rng = np.random.default_rng([26, k, m, n_cones])
    statuses, failures = [], []
    for i in range(n):
        kind = "infeasible" if i % 3 == 2 else "feasible"
        f.update(_instance(rng, k, m, n_cones, kind))
        status, fails = _judge(f)
        statuses.append(status)
        failures += [f"instance {i} ({kind}): {msg}" for msg in fails]
    assert not failures, failures
    assert "optimal" in statuses  # the family is not all infeasible: the check had something to check


def test_one_slack_per_barrier_row_no_ceiling():
    """k = 60 hard rows give the relaxation 62 variables: the old dense solver refused more than 24
    (``ValueError: the conic solver takes 1..24 variables``); the relaxation of an infeasible
    instance is now solved and verified (status ``relaxed``, the violated rows named by amount)."""
    f = _large_filter(60, 2, 0)
    f.update(_instance(np.random.default_rng(3), 60, 2, 0, "infeasible"))
    res = f.solve()
    assert res.status == "relaxed"
    assert res.relaxation.shape == (60,) and res.relaxation.max() > 0.1


def _robot(k: int, seed: int = 0):
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    system = ControlAffineSystem(
        x, u, f=ca.vertcat(x[2], x[3], 0, 0), g=ca.vertcat(ca.DM.zeros(2, 2), ca.DM.eye(2)), u_bounds=(-1, 1)
    )
    rng = np.random.default_rng(seed)
    centres = rng.uniform(1.5, 8.5, (k, 2))
    radius = 0.3
    hs = {f"o{i}": (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - radius**2 for i, c in enumerate(centres)}
    return system, hs, centres, radius


def test_point_robot_among_30_discs_closed_loop():
    """A point robot (n = 4, m = 2) driven to (10, 10) through 30 discs with ``safety_filter``: every
    step verified ``optimal``, every disc's true distance stays ≥ 0 along the closed loop, and the
    filter actually intervened (the reference alone would hit a disc).  k = 30 > 22, where the old
    solver ran out of variables."""
    system, hs, centres, radius = _robot(30)
    safe = safety_filter(system, h=hs, alphas=[1.0, 2.0])
    state = np.zeros(4)
    goal = np.array([10.0, 10.0])
    dmin, intervened = np.inf, 0
    for _ in range(500):
        u_ref = np.clip(1.0 * (goal - state[:2]) - 1.5 * state[2:], -1, 1)
        us = safe(state, u_ref)
        assert safe.status == "optimal"
        intervened += safe.info()["intervened"]
        state = state + 0.02 * np.concatenate([state[2:], us])
        dmin = min(dmin, float(np.min(np.linalg.norm(centres - state[:2], axis=1)) - radius))
    assert dmin >= 0.0
    assert intervened > 0
    h = safe.h(state)
    assert len(h) == 30 and min(h.values()) >= 0.0


def test_h_refuses_nan():
    """``safe.h`` refuses a non-finite state like ``safe()`` does (naming the state), never returns NaN."""
    system, hs, _, _ = _robot(2)
    safe = safety_filter(system, h=hs)
    x = np.array([0.0, 0.0, 0.0, 0.0])
    assert set(safe.h(x)) == {"o0", "o1"}
    for bad in (np.nan, np.inf):
        xb = x.copy()
        xb[1] = bad
        with pytest.raises(ValueError, match="state"):
            safe(xb, [0.0, 0.0])
        with pytest.raises(ValueError, match="state"):
            safe.h(xb)
    with pytest.raises(ValueError, match="4 entries"):
        safe.h([0.0, 1.0])


def test_front_door_equals_the_controller_step():
    """``safe(x, u_ref)`` (the lean call on the controller's compiled pieces) returns exactly what
    ``SafeController.step`` returns — the input bit for bit, the same diagnostics — on every step of a
    closed loop, including the steps it hands to ``step`` (an infeasible program: two discs that
    cannot both be avoided at full speed)."""
    system, hs, _, _ = _robot(2, seed=5)
    safe = safety_filter(system, h=hs, alphas=[1.0, 2.0])
    twin = safety_filter(system, h=hs, alphas=[1.0, 2.0])
    rng = np.random.default_rng(0)
    statuses = set()
    for i in range(60):
        x = np.concatenate([rng.uniform(0, 10, 2), rng.uniform(-3, 3, 2) * (i % 2)])
        u_ref = rng.uniform(-1, 1, 2)
        u = safe(x, u_ref, t=0.1 * i)
        out = twin.controller.step(0.1 * i, x, u_ref=u_ref)
        assert np.array_equal(u, out.u)
        statuses.add(str(safe.status))
        assert safe.status == Status.from_code(float(out.diagnostics["status"]))
        d = safe.last.diagnostics
        assert set(d) == set(out.diagnostics)
        for key, val in out.diagnostics.items():
            if key != "solve_time":
                np.testing.assert_array_equal(d[key], val)
    assert "optimal" in statuses and len(statuses) > 1, statuses  # both paths were taken


def test_the_mx_program_equals_the_sx_program(monkeypatch):
    """Many rows are written in MX (whole-matrix operations: generated C that does not grow with the
    rows), few in SX (straight-line C).  The same program both ways gives the same statuses, answers,
    margins and checks on random feasible and infeasible instances with rows, a slack row and cones."""
    from gpsafe.control import Slack
    from gpsafe.control.program import filter as filter_module

    k, m, n_cones = 12, 3, 2
    rows = [LinearConstraint(f"r{i}") for i in range(k)] + [LinearConstraint("soft", slack="d")]
    cones = [ConeConstraint(f"c{i}", rows=m) for i in range(n_cones)]

    def build(limit: int) -> SafetyFilter:
        monkeypatch.setattr(filter_module, "MX_ROWS", limit)
        return SafetyFilter(
            m, rows + cones, (-1.0, 1.0), slacks=[Slack("d", 3.0)], compile=False, name="mx_sx"
        )

    fx, fs = build(1), build(10**9)
    assert fx._sym is ca.MX and fs._sym is ca.SX
    rng = np.random.default_rng(32)
    statuses = set()
    for i in range(12):
        vals = _instance(rng, k, m, n_cones, "infeasible" if i % 3 == 2 else "feasible")
        vals.update({"soft.a": rng.normal(), "soft.b": rng.normal(size=m)})
        fx.update(vals)
        fs.update(vals)
        rx, rs = fx.solve(), fs.solve()
        assert rx.status == rs.status
        statuses.add(str(rx.status))
        np.testing.assert_allclose(rx.u, rs.u, rtol=0, atol=1e-12)
        assert (np.abs(rx.margins - rs.margins) <= 1e-12 * rs.scales).all()  # each to its own scale
        np.testing.assert_allclose(rx.scales, rs.scales, rtol=1e-13)
    assert {"optimal", "relaxed"} <= statuses
