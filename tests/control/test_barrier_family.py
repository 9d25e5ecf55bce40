"""Barrier families (issue 26): k barriers of one form ``h(x, θ_i)`` compiled once, their data
run-time values — moving obstacles without a rebuild.

References: the same barriers written as k separate expressions (a fresh build), the closed-form
HOCBF rows of a disc for a double integrator solved by Clarabel directly (not through gpsafe's
program), and for k = 200 the independent conic reference of the large-program tests.
"""

from __future__ import annotations

import casadi as ca
import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from conic_reference import conic_reference, input_scale, relative_violation
from filter_families import T_TOL, U_TOL, VIOL_TOL

from gpsafe import BarrierFamily, ControlAffineSystem, safety_filter
from gpsafe.barriers import HOCBF
from gpsafe.control.program import _codegen
from gpsafe.control.program import filter as filter_module
from gpsafe.sim import simulate
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant

ALPHAS = [1.0, 2.0]


def _disc(x, c):
    return (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - c[2] ** 2


def _robot():
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    return ControlAffineSystem(
        x, u, f=ca.vertcat(x[2], x[3], 0, 0), g=ca.vertcat(ca.DM.zeros(2, 2), ca.DM.eye(2)), u_bounds=(-1, 1)
    )


def _discs(rng: np.random.Generator, k: int) -> np.ndarray:
    return np.column_stack([rng.uniform(1.0, 6.0, (k, 2)), rng.uniform(0.2, 0.6, k)])


def _rows(state: np.ndarray, data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed form of the HOCBF rows of discs for ``p̈ = u`` with α₁ = 1, α₂ = 2: β₀ = h,
    β₁ = 2dᵀv + h (d = p − c), a = 2‖v‖² + 2dᵀv + 2β₁, b = 2d."""
    p, v = state[:2], state[2:]
    d = p - data[:, :2]
    h = (d**2).sum(axis=1) - data[:, 2] ** 2
    beta1 = 2 * d @ v + h
    return 2 * v @ v + 2 * d @ v + 2 * beta1, 2 * d


def _clarabel(a: np.ndarray, B: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
    """min ‖u − u_ref‖² s.t. a + B u ≥ 0, −1 ≤ u ≤ 1, by Clarabel on the closed-form rows."""
    m = u_ref.size
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
    A = sp.csc_matrix(np.vstack([-B, np.eye(m), -np.eye(m)]))
    b = np.concatenate([a, np.ones(m), np.ones(m)])
    cones = [clarabel.NonnegativeConeT(a.size + 2 * m)]
    sol = clarabel.DefaultSolver(sp.csc_matrix(2.0 * np.eye(m)), -2.0 * u_ref, A, b, cones, settings).solve()
    assert str(sol.status) == "Solved"
    return np.array(sol.x)


def _states(rng: np.random.Generator, data: np.ndarray, n: int) -> list[np.ndarray]:
    """States outside every disc, moving, so that some rows are active."""
    out = []
    while len(out) < n:
        s = np.concatenate([rng.uniform(0.0, 7.0, 2), rng.uniform(-1.5, 1.5, 2)])
        if (np.linalg.norm(s[:2] - data[:, :2], axis=1) > data[:, 2] + 0.05).all():
            out.append(s)
    return out


def test_family_equals_per_barrier_expressions():
    """The family and the k separate barriers give the same rows: the same h values, margins (to
    rounding, relative to each row's scale), statuses and answers on random instances."""
    rng = np.random.default_rng(26)
    system, k = _robot(), 5
    data = _discs(rng, k)
    fam = safety_filter(system, {"obstacle": BarrierFamily(_disc, data)}, alphas=ALPHAS, name="fam_eq")
    sep = safety_filter(system, {f"o{i}": _disc(system.x, c) for i, c in enumerate(data)}, alphas=ALPHAS)
    assert fam.families["obstacle"].r == 2 and fam.families["obstacle"].k == k
    active = 0
    for s in _states(rng, data, 40):
        u_ref = rng.uniform(-1, 1, 2)
        uf, us = fam(s, u_ref), sep(s, u_ref)
        assert fam.status == sep.status
        np.testing.assert_allclose(uf, us, rtol=0, atol=1e-9)
        hf, hs = fam.h(s), sep.h(s)
        assert list(hf) == [f"obstacle[{i}]" for i in range(k)]
        np.testing.assert_allclose(list(hf.values()), list(hs.values()), rtol=1e-12, atol=1e-12)
        mf = np.array([fam.last.diagnostics[f"margin_obstacle[{i}]"] for i in range(k)])
        ms = np.array([sep.last.diagnostics[f"margin_o{i}"] for i in range(k)])
        a, B = _rows(s, data)
        scale = np.abs(a) + np.abs(B).sum(axis=1)
        np.testing.assert_allclose(mf / scale, ms / scale, rtol=0, atol=1e-12)
        assert (np.abs(mf - (a + B @ uf)) <= 1e-12 * scale).all()  # the closed-form rows at the answer
        active += int((ms / scale < 1e-6).any())
        beta = fam.last.diagnostics["obstacle.beta_1"]
        np.testing.assert_allclose(beta, [sep.last.diagnostics[f"o{i}.beta_1"] for i in range(k)], rtol=1e-12)
    assert active > 0  # some instances had an active row: the comparison had something to compare


def test_moving_obstacles_without_rebuild(monkeypatch):
    """New obstacle data through ``set_run_values``: nothing is built or compiled again (building an
    HOCBF, a program or C now raises), the compiled pieces are the same objects, and each answer
    equals a filter built afresh for the moved obstacles and Clarabel on the closed-form rows."""
    rng = np.random.default_rng(7)
    system, k = _robot(), 5
    data = _discs(rng, k)
    safe = safety_filter(system, {"obstacle": BarrierFamily(_disc, data)}, alphas=ALPHAS, name="moving")
    ctrl = safe.controller
    pieces = (ctrl._pre, ctrl._post, ctrl.filter, ctrl.filter._fast[0].fn, safe._h)
    moves = [data + np.column_stack([rng.normal(0, 0.5, (k, 2)), np.zeros(k)]) for _ in range(3)]
    fresh = [
        safety_filter(system, {f"o{i}": _disc(system.x, c) for i, c in enumerate(d)}, alphas=ALPHAS)
        for d in moves
    ]

    def refuse(*args, **kw):
        raise AssertionError("rebuilt")

    monkeypatch.setattr(HOCBF, "__init__", refuse)
    monkeypatch.setattr(filter_module.SafetyFilter, "_build", refuse)
    monkeypatch.setattr(filter_module, "compile_functions", refuse)
    monkeypatch.setattr(_codegen, "compile_functions", refuse)
    checked = 0
    for d, ref in zip(moves, fresh, strict=True):
        safe.set_run_values(obstacle=d)
        np.testing.assert_array_equal(safe.run_value("obstacle"), d)
        for s in _states(rng, d, 12):
            u_ref = rng.uniform(-1, 1, 2)
            u = safe(s, u_ref)
            np.testing.assert_allclose(u, ref(s, u_ref), rtol=0, atol=1e-9)
            assert safe.status == ref.status
            np.testing.assert_allclose(list(safe.h(s).values()), list(ref.h(s).values()), rtol=1e-12)
            if safe.status == "optimal":  # (a fast state may make the rows infeasible: relaxed)
                a, B = _rows(s, d)
                np.testing.assert_allclose(u, _clarabel(a, B, u_ref), rtol=0, atol=1e-6)  # U = 1
                checked += int(np.abs(u - u_ref).max() > 1e-6)
    assert checked > 0  # the filter intervened on some instances
    assert (ctrl._pre, ctrl._post, ctrl.filter, ctrl.filter._fast[0].fn, safe._h) == pieces


@pytest.mark.parametrize("far", [0, 38])  # 2 discs: an SX program; 40: an MX one (many rows)
def test_moved_obstacles_reach_the_cpp_episode(far):
    """One call moves the obstacles for the Python loop and the C++ episode: after
    ``set_run_values`` both engines give the same closed loop (to 1e-8), and it is the loop among the
    moved discs, not the first ones (the robot passes where a first disc stood)."""
    system = _robot()
    away = np.column_stack([np.linspace(-30, 30, far), np.full(far, -20.0), np.full(far, 0.3)])
    first = np.vstack([[[2.0, 2.1, 0.5], [4.0, 3.5, 0.4]], away])
    moved = np.vstack([[[8.0, 0.5, 0.5], [6.0, 6.0, 0.4]], away])
    ref = lambda t, x: ca.fmin(ca.fmax(ca.vertcat(5.0 - x[0], 5.0 - x[1]) - 1.5 * x[2:], -1), 1)  # noqa: E731
    safe = safety_filter(
        system,
        {"obstacle": BarrierFamily(_disc, first)},
        alphas=ALPHAS,
        reference=ref,
        name=f"moving_cc{far}",
    )
    ctrl = safe.controller
    runs = {}
    for label, d in (("first", first), ("moved", moved)):
        ctrl.set_run_values(obstacle=d)
        ctrl.reset()
        py = simulate(NativePlant(system), ctrl, 6.0, 0.02, x0=np.zeros(4), progress=False)
        cc = run_native_episode(
            NativePlant(system), t_final=6.0, dt=0.02, x0=np.zeros(4), **ctrl.native_episode_args()
        )
        np.testing.assert_allclose(cc.x, py.x, rtol=0, atol=1e-8)
        dist = np.linalg.norm(py.x[:, None, :2] - d[None, :, :2], axis=2) - d[None, :, 2]
        assert dist.min() >= -1e-9
        runs[label] = py.x
    # along the moved-data loop the robot enters where the first disc 0 was
    d0 = np.linalg.norm(runs["moved"][:, :2] - first[0, :2], axis=1) - first[0, 2]
    assert d0.min() < 0


def test_nan_and_wrong_shape_data_are_refused():
    system = _robot()
    data = np.array([[2.0, 2.0, 0.5], [4.0, 3.0, 0.4]])
    bad = data.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"barrier family 'obstacle': data contains NaN.*row 1"):
        safety_filter(system, {"obstacle": BarrierFamily(_disc, bad)}, alphas=ALPHAS)
    safe = safety_filter(system, {"obstacle": BarrierFamily(_disc, data)}, alphas=ALPHAS, name="nan_fam")
    with pytest.raises(ValueError, match=r"run-time value 'obstacle'.*NaN.*row 1"):
        safe.set_run_values(obstacle=bad)
    with pytest.raises(ValueError, match=r"'obstacle'.*shape \(2, 3\)"):
        safe.set_run_values(obstacle=data[:1])
    with pytest.raises(ValueError, match=r"'obstacle'.*real numbers"):
        safe.set_run_values(obstacle="far away")
    with pytest.raises(KeyError, match="known: fault_time, fault_time_tol, obstacle"):
        safe.set_run_values(obstacles=data)
    np.testing.assert_array_equal(safe.run_value("obstacle"), data)  # nothing written on a refusal
    with pytest.raises(ValueError, match="hocbf and ft-hocbf"):
        safety_filter(system, {"obstacle": BarrierFamily(_disc, data)}, method="gp-hocbf", psi=1.0, gp=None)


def test_k200_family_against_the_independent_reference():
    """200 discs as one family: on random states (some rows active) every answer is ``optimal``,
    within the tolerance of the independent conic reference (Clarabel + KKT polish), and the
    program's rows are the closed-form ones."""
    rng = np.random.default_rng(200)
    system, k = _robot(), 200
    data = np.column_stack([rng.uniform(-20.0, 20.0, (k, 2)), rng.uniform(0.2, 0.6, k)])
    data[:6, :2] = [[1.0, 0.0], [-1.0, 0.2], [0.0, 1.1], [0.3, -1.0], [1.2, 1.1], [-0.9, -1.2]]
    safe = safety_filter(system, {"obstacle": BarrierFamily(_disc, data)}, alphas=ALPHAS, name="fam200")
    F = safe.controller.filter
    active = optimal = 0
    for _ in range(8):
        s = np.concatenate([rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)])
        if not (np.linalg.norm(s[:2] - data[:, :2], axis=1) > data[:, 2] + 0.05).all():
            continue
        u_ref = rng.uniform(-1, 1, 2)
        u = safe(s, u_ref)
        a, B = _rows(s, data)
        sc = safe.controller.scale[0]
        np.testing.assert_allclose(F.view("obstacle[3].a"), a[3], rtol=1e-12)
        np.testing.assert_allclose(F.view("obstacle[3].b"), B[3] * sc, rtol=1e-12)
        P = F.problem()
        ref = conic_reference(P)
        if safe.status != "optimal":
            assert ref.t_star < T_TOL, (safe.status, ref.t_star)  # only an infeasible program
            continue
        res = F.solve()
        assert relative_violation(P, np.concatenate([res.u, res.slack])) <= VIOL_TOL
        assert np.abs(res.u - ref.u).max() <= U_TOL * input_scale(P).max()
        np.testing.assert_allclose(u, res.u * sc, rtol=0, atol=1e-12)
        optimal += 1
        active += int(np.abs(u - u_ref).max() > 1e-6)
    assert optimal >= 4 and active > 0


def test_a_cached_program_is_loaded_without_building_or_generating(monkeypatch, tmp_path):
    """The second filter of one structure loads the library recorded under its structural key: no
    program graph is built and no C generated (both now raise); its answers are the first one's,
    and its graph for an embedding policy (``symbolic``) is built on demand.  Another structure
    (a tolerance) is another key."""
    from gpsafe import _cc
    from gpsafe.control import LinearConstraint, SafetyFilter, Tolerances

    monkeypatch.setenv("GPSAFE_CACHE_DIR", str(tmp_path))
    rows = [LinearConstraint(f"r{i}") for i in range(3)]
    first = SafetyFilter(2, rows, (-1.0, 1.0), name="cached_struct")
    solver_fn = filter_module.SafetyFilter._solver_fn

    def refuse(*args, **kw):
        raise AssertionError("generated again")

    monkeypatch.setattr(filter_module.SafetyFilter, "_solver_fn", refuse)
    monkeypatch.setattr(_cc, "casadi_source", refuse)
    again = SafetyFilter(2, rows, (-1.0, 1.0), name="cached_struct")
    assert again.source == first.source
    vals = {"u_ref": [0.9, -0.8], "r0.a": 0.2, "r0.b": [-1.0, 0.0], "r1.a": 0.5, "r1.b": [0.3, 1.0]}
    r1, r2 = first.solve(vals), again.solve(vals)
    assert r2.status == "optimal" and np.array_equal(r1.u, r2.u)
    with pytest.raises(AssertionError, match="generated again"):
        SafetyFilter(2, rows, (-1.0, 1.0), name="cached_struct", tol=Tolerances(max_iter=77))
    monkeypatch.setattr(filter_module.SafetyFilter, "_solver_fn", solver_fn)
    sol = again.symbolic(again.pack_symbolic())
    fn = ca.Function("f", [], [sol["u"]])
    np.testing.assert_allclose(np.asarray(fn()["o0"]).ravel(), r1.u, rtol=0, atol=1e-12)


def test_a_start_inside_a_member_warns_like_a_barrier():
    """The unsafe-start warning of ``check_state`` names the family member the state is inside, at
    the current (moved) data; outside every member there is no warning."""
    import warnings

    system = _robot()
    data = np.array([[2.0, 2.0, 0.5], [4.0, 3.0, 0.4]])
    safe = safety_filter(system, {"obstacle": BarrierFamily(_disc, data)}, alphas=ALPHAS, name="warn_fam")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        safe(np.zeros(4), [0.0, 0.0])
    safe.set_run_values(obstacle=[[0.1, 0.0, 0.5], [4.0, 3.0, 0.4]])
    safe.reset()
    with pytest.warns(RuntimeWarning, match=r"barrier 'obstacle\[0\]'.*already unsafe"):
        safe(np.zeros(4), [0.0, 0.0])
