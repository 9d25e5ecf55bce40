"""A block with controller state (an input-rate limit that remembers the last input): the state
update is written once and carried by the Python step and by the C++ episode alike."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe.barriers import HOCBF, linear
from gpsafe.control import Block, HOCBFRow, LinearConstraint, SafeController
from gpsafe.sim import simulate
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants


class RateLimit(Block):
    """``|u_i − u_i⁻| ≤ du`` with the previous input ``u⁻`` in the controller state."""

    def __init__(self, m: int, du: float, name: str = "rate") -> None:
        self.m, self.du, self.name = m, float(du), name

    def constraints(self):
        return [LinearConstraint(f"{self.name}{i}{s}") for i in range(self.m) for s in ("up", "down")]

    def state_vars(self):
        return {f"{self.name}.u_prev[{i}]": 0.0 for i in range(self.m)}

    def next_state(self, ctx, u):
        return {f"{self.name}.u_prev[{i}]": u[i] for i in range(self.m)}

    def write(self, ctx):
        out = {}
        for i in range(self.m):
            up = ctx.state(f"{self.name}.u_prev[{i}]")
            e = ca.DM.zeros(self.m)
            e[i] = 1.0
            out[f"{self.name}{i}up"] = {"a": self.du + up, "b": -e}
            out[f"{self.name}{i}down"] = {"a": self.du - up, "b": e}
        return out


@pytest.fixture(scope="module")
def robot():
    pm = plants.robot_ch6()
    barrier = HOCBF(pm.nominal, pm.safety["obstacle"], [linear(1.0), linear(1.0)], params=pm.objective_params)
    K = 20.0 * np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])

    def make_ctrl():
        return SafeController(
            pm.nominal,
            [HOCBFRow(barrier), RateLimit(2, 0.3)],
            reference=lambda t, x: -ca.mtimes(ca.DM(K), x) if isinstance(x, ca.SX) else -K @ x,
            params=pm.objective_params,
            name="rate_limited",
        )

    return pm, make_ctrl


def test_the_state_is_carried_alike_in_python_and_in_the_episode(robot):
    pm, make_ctrl = robot
    ctrl = make_ctrl()
    ctrl.filter.retry_with_reference = False
    assert ctrl.state_names == ("rate.u_prev[0]", "rate.u_prev[1]")
    traj = simulate(NativePlant(pm.true), ctrl, 2.0, 0.02, x0=pm.x0, progress=False)
    u = traj.u_cmd[:-1]
    assert np.abs(np.diff(u, axis=0)).max() <= 0.3 + 1e-9  # the limit holds step to step
    assert np.abs(u[0]).max() <= 0.3 + 1e-9  # from the initial state u⁻ = 0
    assert np.abs(np.diff(u, axis=0)).max() > 0.29  # and binds
    native = run_native_episode(
        NativePlant(pm.true), t_final=2.0, dt=0.02, x0=pm.x0, **ctrl.native_episode_args()
    )
    np.testing.assert_allclose(native.u_command, u, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(native.x, traj.x, rtol=1e-10, atol=1e-9)
    # the logged episode state is the previous input, then the settings
    np.testing.assert_allclose(native.controller_state[1:, :2], native.u_command, atol=1e-12)
    assert ctrl.episode_state_names[2:] == ("setting.fault_time", "setting.fault_time_tol")


def test_reset_restarts_the_state(robot):
    pm, make_ctrl = robot
    ctrl = make_ctrl()
    first = ctrl.step(0.0, pm.x0).u
    ctrl.step(0.02, pm.x0)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.s, ctrl.s0)
    np.testing.assert_allclose(ctrl.step(0.0, pm.x0).u, first, atol=1e-12)
