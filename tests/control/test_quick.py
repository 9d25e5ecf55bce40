"""The short path ``safety_filter``: exact answers on a hand-solvable model, several barriers, the
fault-tolerant margin, and clear errors for bad input (never a silent wrong control)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from gpsafe import Barrier, ControlAffineSystem, safety_filter
from gpsafe.control.methods.short_path import short_path_methods


def _cart(bounds=(-2.0, 2.0)) -> ControlAffineSystem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=bounds)


@pytest.fixture(scope="module")
def walls():
    """A cart between two walls at ±5: two r = 2 barriers in one program, and its FT form."""
    cart = _cart()
    x = cart.x
    h = {"right": 5.0 - x[0], "left": Barrier(x[0] + 5.0, alphas=[1.0, 1.0])}
    return cart, safety_filter(cart, h), safety_filter(cart, h, "ft-hocbf", du_max=0.5, fault_time=1.0)


def _interval(x0: float, x1: float) -> tuple[float, float]:
    # by hand with alpha = identity: u <= 5 - x0 - 2 x1 (right wall), u >= -(5 + x0 + 2 x1) (left)
    return -(5.0 + x0 + 2.0 * x1), 5.0 - x0 - 2.0 * x1


def test_two_barriers_give_the_clipped_reference(walls):
    _, safe, _ = walls
    assert {n: b.r for n, b in safe.barriers.items()} == {"right": 2, "left": 2}
    assert len(safe.controller.filter.rows) == 2  # one program for both
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(60):
        x0, x1 = rng.uniform(-4, 4), rng.uniform(-2, 2)
        lo, hi = _interval(x0, x1)
        lo, hi = max(lo, -2.0), min(hi, 2.0)
        if lo > hi - 1e-3:
            continue
        u_ref = rng.uniform(-4, 4)
        u = safe([x0, x1], [u_ref])
        assert u == pytest.approx([min(max(u_ref, lo), hi)], abs=1e-6)
        info = safe.info()
        assert info["status"] == "optimal"
        if min(abs(u_ref - lo), abs(u_ref - hi)) > 1e-4:
            assert info["intervened"] == (not lo < u_ref < hi)
        checked += 1
    assert checked > 30
    assert safe.h([1.0, 0.0]) == pytest.approx({"right": 4.0, "left": 6.0})


def test_fault_tolerant_margin_from_the_detection_time(walls):
    _, safe, ft = walls
    x, u_ref = [3.0, 0.5], [2.0]  # the right wall binds: u <= 5 - 3 - 1 = 1
    assert safe(x, u_ref) == pytest.approx([1.0], abs=1e-6)
    assert ft(x, u_ref, t=0.5) == pytest.approx([1.0], abs=1e-6)  # before detection: no margin
    assert ft(x, u_ref, t=1.0) == pytest.approx([0.5], abs=1e-6)  # ‖b‖ Δu_max = 0.5 from then on
    ft.reset()
    ft.detect(0.2)
    assert ft(x, u_ref, t=0.5) == pytest.approx([0.5], abs=1e-6)
    ft.reset()


def test_every_way_of_writing_the_state_gives_the_same_step(walls):
    """The front door copies a plain vector (float64 array, list/tuple of floats and ints) straight
    into the step; every other spelling goes through the full check: the same input where numpy
    reads numbers, the named refusal otherwise (bools, strings, complex, NaN/Inf, ints beyond the
    float range), for ``safe(x, u_ref)`` and ``safe.h(x)`` alike."""
    _, safe, _ = walls
    lo, hi = _interval(3.0, 0.5)
    want = [min(max(2.0, lo), hi)]  # by hand: the right wall binds
    same = (
        ([3.0, 0.5], [2.0]),
        ((3, 0.5), (2,)),
        (np.array([3.0, 0.5]), np.array([2.0])),
        (np.array([[3.0], [0.5]]), np.array([[2.0]])),  # a column: its entries, as step reads it
        (np.array([3.0, 0.5], dtype=np.float32), np.array([2], dtype=np.int64)),
        ([np.float64(3.0), np.float32(0.5)], [np.int32(2)]),
    )
    for x, u_ref in same:
        assert safe(x, u_ref) == pytest.approx(want, abs=1e-6), (x, u_ref)
        assert safe.h(x) == pytest.approx({"right": 2.0, "left": 8.0}), x
    bad_states = (
        [True, False],
        ["3", 0.5],
        [3.0 + 0j, 0.5],
        [3.0, math.nan],
        (math.inf, 0.5),
        [10**400, 0.5],
    )
    for bad in bad_states:
        with pytest.raises(ValueError, match="state"):
            safe(bad, [2.0])
        with pytest.raises(ValueError, match="state"):
            safe.h(bad)
    for bad in ([True], ["2"], [math.nan], np.array([math.inf]), [10**400]):
        with pytest.raises(ValueError, match="u_ref"):
            safe([3.0, 0.5], bad)
    assert safe([3.0, 0.5], [2.0]) == pytest.approx(want, abs=1e-6)  # the refusals left nothing behind
    assert safe.status == "optimal" and safe.last.diagnostics["status"] == 0.0


def test_bad_input_is_refused(walls):
    cart, safe, _ = walls
    for bad_x in ([0.0], [math.nan, 0.0], [0.0, math.inf]):
        with pytest.raises(ValueError):
            safe(bad_x, [0.0])
    for bad_u in ([0.0, 1.0], [math.nan], "x"):
        with pytest.raises(ValueError):
            safe([0.0, 0.0], bad_u)
    with pytest.raises(ValueError, match="non-finite"):
        safe([0.0, 0.0], [0.0], t=math.nan)
    with pytest.raises(ValueError, match="entries"):
        safe.h([1.0, 2.0, 3.0])
    x = cart.x
    with pytest.raises(KeyError, match="did you mean gp-hocbf"):
        safety_filter(cart, x[0], "gp-hocbff")
    with pytest.raises(ValueError, match="du_max"):
        safety_filter(cart, x[0], "ft-hocbf")
    with pytest.raises(ValueError, match="du_max"):
        safety_filter(cart, x[0], "ft-hocbf", du_max=math.nan)
    with pytest.raises(ValueError, match="no fault terms"):
        safety_filter(cart, x[0], "hocbf", du_max=1.0)
    with pytest.raises(ValueError, match="no fault terms"):
        safety_filter(cart, x[0], "gp-hocbf", gp=object(), fault_time=1.0)
    with pytest.raises(ValueError, match="fitted GP for barrier 'h'"):
        safety_filter(cart, x[0], "gp-hocbf", psi=1.0)
    with pytest.raises(TypeError, match="requires psi="):
        safety_filter(cart, x[0], "gp-hocbf", gp=object())
    with pytest.raises(KeyError, match="unknown barrier"):
        safety_filter(cart, {"a": x[0]}, "gp-hocbf", gp={"b": object()}, psi=1.0)
    with pytest.raises(ValueError, match="true_system= and intervals"):
        safety_filter(cart, x[0], "robust-hocbf")
    with pytest.raises(ValueError, match="identifiers"):
        safety_filter(cart, {"not a name": x[0]})
    with pytest.raises(ValueError, match="at least one"):
        safety_filter(cart, [])
    free = _cart(bounds=None)
    with pytest.raises(ValueError, match="finite input bounds"):
        safety_filter(free, free.x[0])
    assert set(short_path_methods()) >= {
        "hocbf",
        "gp-hocbf",
        "ft-gp-hocbf",
        "compound-gp-cone",
        "robust-hocbf",
    }


def _pushed_cart() -> ControlAffineSystem:
    """The cart with an uncertain constant push ``d`` on the acceleration (true value 0.5)."""
    from gpsafe.systems import ParameterSet

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    p = ParameterSet()
    d = p.add("d", 0.5)
    return ControlAffineSystem(x, u, f=ca.vertcat(x[1], d), g=ca.vertcat(0, 1), u_bounds=(-2, 2), params=p)


def test_robust_and_compound_gp_cone_by_hand():
    cart = _pushed_cart()
    nominal = _cart()
    nominal_true = ControlAffineSystem(nominal.x, nominal.u, ca.vertcat(nominal.x[1], cart.params["d"]),
                                       nominal.g, cart.params, u_bounds=(-2, 2))  # fmt: skip
    h = 5.0 - nominal.x[0]
    x0, x1, u_ref = 2.0, 0.5, [2.0]
    # robust over d in [-0.5, 0.5]: u <= 5 - x0 - 2 x1 - d for every d, i.e. u <= 5 - 2 - 1 - 0.5
    robust = safety_filter(
        nominal, h, "robust-hocbf", alphas=[1.0, 1.0], true_system=nominal_true, intervals={"d": (-0.5, 0.5)}
    )
    assert len(robust.controller.filter.rows) == 2  # one row per vertex
    assert robust([x0, x1], u_ref) == pytest.approx([1.5], abs=1e-6)
    # a compound GP that learned the residual of the push (-d = -0.5, no gain error) from data:
    from gpsafe.learning import CompoundGP

    rng = np.random.default_rng(1)
    X, U = rng.uniform([-1.0, -1.0], [4.0, 2.0], (80, 2)), rng.uniform(-2, 2, (80, 1))
    gp = CompoundGP(
        1, f_length_scale=3.0, f_signal_std=1.0, g_length_scale=3.0, g_signal_std=0.1, noise_std=1e-3
    )
    gp.fit(X, U, np.full(80, -0.5))
    cone = safety_filter(nominal, h, "compound-gp-cone", gp=gp, alphas=[1.0, 1.0], psi_f=1.0, psi_g=1.0)
    u = cone([x0, x1], u_ref)
    assert cone.info()["status"] == "optimal"
    assert 1.45 < u[0] <= 1.5  # the learned push, minus a small psi·sigma
