"""Run-time values are set by name through one call, the same for the Python step and the C++
episode, without a rebuild (issue 23: description, executor and run data apart)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe import ControlAffineSystem
from gpsafe.control import make
from gpsafe.sim import simulate
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant


def _cart():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))


def test_one_call_sets_the_detection_time_for_both_engines():
    cart = _cart()
    ctrl = make(
        "ft-hocbf", cart, 5.0 - cart.x[0], du_max=0.5, fault_time=None, reference=lambda t, x: 2.0 + 0 * x[0]
    )
    ctrl.set_run_values(fault_time=1.0)
    py = simulate(NativePlant(cart), ctrl, 3.0, 0.02, x0=[0.0, 0.0], progress=False)
    cc = run_native_episode(
        NativePlant(cart), t_final=3.0, dt=0.02, x0=[0.0, 0.0], **ctrl.native_episode_args()
    )
    assert np.allclose(py.x, cc.x, rtol=0, atol=1e-8)
    margin = py["diag.h.fault_margin"][:-1]
    t = py.t[:-1]
    assert np.all(margin[t < 1.0 - 1e-9] == 0.0) and np.all(margin[t >= 1.0] == pytest.approx(0.5))
    ctrl.set_run_values(fault_time=None)  # back to "only after detect()": no rebuild, no margin
    again = simulate(NativePlant(cart), ctrl, 3.0, 0.02, x0=[0.0, 0.0], progress=False)
    assert np.all(again["diag.h.fault_margin"][:-1] == 0.0)


def test_unknown_or_bad_run_values_are_refused():
    cart = _cart()
    ctrl = make("ft-hocbf", cart, 5.0 - cart.x[0], du_max=0.5)
    with pytest.raises(KeyError, match="known: fault_time, fault_time_tol"):
        ctrl.set_run_values(onset=1.0)
    with pytest.raises(ValueError, match="fault_time"):
        ctrl.set_run_values(fault_time="now")
    with pytest.raises(ValueError, match="fault_time_tol"):
        ctrl.set_run_values(fault_time_tol=-1.0)
