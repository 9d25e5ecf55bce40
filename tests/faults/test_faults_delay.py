"""Computation delay (Fig. 3.2) on ẋ = u, where the held input and x(T) are computed by hand."""

import casadi as ca
import numpy as np
import pytest

from gpsafe.faults import ComputationDelay
from gpsafe.sim import ControlOutput, ScipyPlant, simulate
from gpsafe.systems import ControlAffineSystem


def _integrator():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return ControlAffineSystem(x, u, 0, 1, name="integrator")


def _double_integrator():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(0, 1), name="double_integrator")


class Counter:
    """Returns u = (number of calls so far) + 1: the value tells which computation is held."""

    def reset(self):
        self.calls = []

    def step(self, t, x):
        self.calls.append(t)
        return ControlOutput(np.array([float(len(self.calls))]), {})


class PD:
    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.array([-2.0 * x[0] - 3.0 * x[1]]), {})


def _run(delay, t_final=1.0, dt=0.1):
    ctrl = Counter()
    traj = simulate(ScipyPlant(_integrator()), ctrl, t_final, dt, x0=[0.0], delay=delay)
    return traj, ctrl


def test_pipelined_delay_is_a_pure_input_delay():
    # u_k = k + 1 issued at 0.1 k, held on [0.1 k + 0.25, 0.1 (k + 1) + 0.25); zero before 0.25.
    traj, ctrl = _run(ComputationDelay(0.25, policy="pipelined"))
    assert len(ctrl.calls) == 10
    assert traj["x.x1"][-1] == pytest.approx(0.1 * (1 + 2 + 3 + 4 + 5 + 6 + 7) + 0.05 * 8, abs=1e-10)
    # x(0.3) = 0.05 (u = 1 from 0.25), x(0.4) = 0.05 + 0.05 * 1 + 0.05 * 2
    assert traj["x.x1"][3] == pytest.approx(0.05, abs=1e-12)
    assert traj["x.x1"][4] == pytest.approx(0.2, abs=1e-12)
    np.testing.assert_allclose(traj["ctrl.age"][3:10], 0.3, atol=1e-12)  # held input issued 0.3 s before


def test_sampled_delay_issues_only_when_idle():
    # issues at 0, 0.3, 0.6, 0.9 (u = 1, 2, 3, 4), available at 0.25, 0.55, 0.85, 1.15.
    traj, ctrl = _run(ComputationDelay(0.25))
    np.testing.assert_allclose(ctrl.calls, [0.0, 0.3, 0.6, 0.9], atol=1e-12)
    np.testing.assert_array_equal(traj["ctrl.issued"][:-1], [1, 0, 0, 1, 0, 0, 1, 0, 0, 1])
    assert traj["x.x1"][-1] == pytest.approx(0.3 * 1 + 0.3 * 2 + 0.15 * 3, abs=1e-10)
    issued = traj["u_issued.u1"][:-1]
    assert np.isnan(issued[1]) and issued[3] == 2.0


def test_sampled_delay_multiple_of_dt_reproduces_the_thesis_sequence():
    # α = 0.2 = 2 dt: t_{k+1} = t_k + α exactly, every result applied the moment the next starts.
    traj, ctrl = _run(ComputationDelay(0.2))
    np.testing.assert_allclose(ctrl.calls, [0.0, 0.2, 0.4, 0.6, 0.8], atol=1e-12)
    assert traj["x.x1"][-1] == pytest.approx(0.2 * (0 + 1 + 2 + 3 + 4), abs=1e-10)
    np.testing.assert_allclose(traj["u_cmd.u1"][:-1], [0, 0, 1, 1, 2, 2, 3, 3, 4, 4])


def test_initial_input_is_held_before_the_first_result():
    traj, _ = _run(ComputationDelay(0.25, u_initial=2.0))
    assert traj["x.x1"][-1] == pytest.approx(2.0 * 0.25 + 0.3 * 1 + 0.3 * 2 + 0.15 * 3, abs=1e-10)


def test_an_older_result_arriving_late_is_discarded():
    # α(0) = 0.35, later 0.05: the result issued at 0 arrives at 0.35, after fresher ones → ignored.
    alpha = lambda t: 0.35 if t < 0.05 else 0.05  # noqa: E731
    traj, _ = _run(ComputationDelay(alpha, policy="pipelined"), t_final=0.5)
    # held: 0 on [0, .15), 2 on [.15, .25), 3 on [.25, .35), 4 on [.35, .45), 5 on [.45, .5)
    assert traj["x.x1"][-1] == pytest.approx(0.1 * 2 + 0.1 * 3 + 0.1 * 4 + 0.05 * 5, abs=1e-10)
    np.testing.assert_allclose(traj["u_cmd.u1"][:-1], [0, 0, 2, 3, 4])


def test_zero_delay_equals_no_delay():
    ref = simulate(ScipyPlant(_double_integrator()), PD(), 2.0, 0.05, x0=[1.0, 0.0])
    for policy in ("sampled", "pipelined"):
        d = simulate(
            ScipyPlant(_double_integrator()),
            PD(),
            2.0,
            0.05,
            x0=[1.0, 0.0],
            delay=ComputationDelay(0.0, policy),
        )
        np.testing.assert_allclose(d.x, ref.x, atol=1e-13)


def test_delay_degrades_a_feedback_loop():
    ref = simulate(ScipyPlant(_double_integrator()), PD(), 3.0, 0.01, x0=[1.0, 0.0])
    late = simulate(ScipyPlant(_double_integrator()), PD(), 3.0, 0.01, x0=[1.0, 0.0], delay=0.3)
    assert late.meta["config"]["delay"]["alpha"] == 0.3
    assert np.abs(late.x - ref.x).max() > 0.05


def test_bad_delays_raise_clear_errors():
    with pytest.raises(ValueError, match=">= 0"):
        ComputationDelay(-0.1)
    with pytest.raises(ValueError, match="policy"):
        ComputationDelay(0.1, policy="magic")
    with pytest.raises(ValueError, match="finite"):
        _run(ComputationDelay(lambda t: float("nan")))
    with pytest.raises(ValueError, match="u_initial has 3"):
        _run(ComputationDelay(0.1, u_initial=[1.0, 2.0, 3.0]))
