"""One registry behind both front doors: one name is one method, several barriers take the same
rules through ``make`` and ``safety_filter``, and no method guesses a value only a plant defines
(issue 23)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.control import BiasMargin, available, make
from gpsafe.learning import GaussianProcess


def _cart() -> ControlAffineSystem:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))


def _walls(cart):
    x = cart.x
    return {"right": 5.0 - x[0], "left": x[0] + 5.0}


def _states(n=40, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([-4.5, -2.0], [4.5, 2.0], size=(n, 2)), rng.uniform(-2.0, 2.0, size=(n, 1))


def test_ft_hocbf_is_one_method_through_both_doors():
    cart = _cart()
    a = safety_filter(cart, _walls(cart), "ft-hocbf", du_max=0.5, fault_time=0.0).controller
    b = make("ft-hocbf", cart, _walls(cart), du_max=0.5, fault_time=0.0)
    for ctrl in (a, b):
        assert ctrl.method == "ft-hocbf"
        assert sum(isinstance(blk, BiasMargin) for blk in ctrl.blocks) == 2  # one per barrier
    X, U = _states()
    for x, u in zip(X, U, strict=True):
        ua = a.step(1.0, x, u_ref=u).u
        ub = b.step(1.0, x, u_ref=u).u
        assert np.allclose(ua, ub, rtol=0, atol=1e-12)
    # a single barrier through make: the same margin as the short path's per-barrier block
    one = make("ft-hocbf", cart, 5.0 - cart.x[0], du_max=0.5, fault_time=0.0)
    short = safety_filter(cart, 5.0 - cart.x[0], "ft-hocbf", du_max=0.5, fault_time=0.0)
    for x, u in zip(X, U, strict=True):
        assert np.allclose(one.step(1.0, x, u_ref=u).u, short(x, u, t=1.0), rtol=0, atol=1e-9)


def test_the_bias_margin_is_what_ft_adds():
    """Independent check by hand: one wall, α = identity on both levels, ft margin ‖b‖ Δu = 0.5:
    the filter gives u = min(u_ref, 5 − x0 − 2 x1 − 0.5) inside the box."""
    cart = _cart()
    safe = make("ft-hocbf", cart, 5.0 - cart.x[0], du_max=0.5, fault_time=0.0)
    X, U = _states(seed=1)
    for x, u in zip(X, U, strict=True):
        want = np.clip(min(u[0], 5.0 - x[0] - 2.0 * x[1] - 0.5), -2.0, 2.0)
        got = safe.step(0.0, x, u_ref=u).u[0]
        assert got == pytest.approx(want, abs=1e-7 * (1 + abs(want)))


def test_relative_degree_one_needs_no_alphas():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    integ = ControlAffineSystem(x, u, f=ca.SX(0), g=ca.SX(1), u_bounds=(-1, 1))
    ctrl = make("hocbf", integ, 1.0 - x[0])  # no alphas given: linear gain 1 on each level
    assert ctrl.r == 1
    assert ctrl.step(0.0, [0.5], u_ref=[1.0]).u[0] == pytest.approx(0.5, abs=1e-7)


def test_required_values_are_never_guessed():
    cart = _cart()
    h = 5.0 - cart.x[0]
    gp = GaussianProcess(length_scale=1.0, signal_std=1.0, noise_std=0.1).fit(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(TypeError, match="requires psi="):
        make("gp-hocbf", cart, h, gp=gp)
    with pytest.raises(TypeError, match="requires psi=, du_max="):
        make("ft-gp-hocbf", cart, h, gp=gp)
    with pytest.raises(TypeError, match="requires du_max="):
        make("ft-hocbf", cart, h)
    with pytest.raises(TypeError, match="requires psi_f=, psi_g="):
        make("compound-gp-cone", cart, h, gp=gp)
    with pytest.raises(TypeError, match="requires theta_bounds=, eta=, kappa=, psi="):
        make("aft-gp-hocbf-socp", cart, h, gp=gp)  # the Chapter 5 robot's values are a preset, not a default
    with pytest.raises(TypeError, match="requires psi_f= and psi_g="):
        safety_filter(cart, h, "compound-gp-cone", gp=gp)


def test_names_and_several_barriers_are_checked():
    cart = _cart()
    with pytest.raises(TypeError, match="the method is its name"):
        make("hocbf", cart, 5.0 - cart.x[0], method="ft-hocbf")
    with pytest.raises(ValueError, match="takes one safety function"):
        make("clf-hocbf-qp", cart, _walls(cart))
    with pytest.raises(KeyError, match="did you mean"):
        make("ft-hocbff", cart, 5.0 - cart.x[0])
    with pytest.raises(ValueError, match="no fault terms"):
        make("hocbf", cart, 5.0 - cart.x[0], du_max=1.0)
    with pytest.raises(TypeError, match=r"make\('hocbf'\): 'kk' is not an option of hocbf"):
        make("hocbf", cart, 5.0 - cart.x[0], kk=1)


def test_the_table_says_what_each_name_is():
    table = available()
    text = str(table)
    assert text.splitlines()[0].split()[:3] == ["method", "concept", "faults"]
    for name in table:
        assert any(line.split()[0] == name for line in text.splitlines()[2:]), name
    rows = {r["name"]: r for r in table.rows()}
    assert rows["ft-hocbf"]["faults"] == ["bias"] and rows["ft-hocbf"]["required"] == ["du_max"]
    assert rows["egpbarrier"]["alias_of"] == "compound-gp-cone"
    assert rows["aft-gp-hocbf-socp"]["faults"] == ["gain"]
    for r in rows.values():  # every alias names a registered method, every entry has a concept
        assert r["alias_of"] is None or r["alias_of"] in table, r["name"]
        assert r["concept"], r["name"]
    several = {n for n, i in table.items() if i.short_path is not None}
    assert several == {
        f"{ft}{c}" for ft in ("", "ft-") for c in ("hocbf", "gp-hocbf", "compound-gp-cone", "robust-hocbf")
    }


def test_fault_time_reads_the_same_through_both_doors():
    """Unset: the FT terms act from the start; None: only after detect() — for every concept."""
    cart = _cart()
    h = 5.0 - cart.x[0]
    x, u = np.array([3.0, 0.5]), np.array([2.0])
    for kw in ({}, {"fault_time": None}):
        a = make("ft-hocbf", cart, h, du_max=0.5, **kw)
        b = safety_filter(cart, h, "ft-hocbf", du_max=0.5, **kw).controller
        assert a.diagnostic_names == b.diagnostic_names
        for ctrl in (a, b):
            ctrl.reset()
            margin = ctrl.step(0.0, x, u_ref=u).diagnostics["h.fault_margin"]  # one name, both doors
            assert (margin > 0) == ("fault_time" not in kw), (kw, ctrl is b)
