"""EGPBarrier (its SafeController.policy) inside the C++ episode equals the same controller in Python."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe.control import Goal, linear_feedback, make
from gpsafe.learning import CompoundGP
from gpsafe.sim import simulate
from gpsafe.sim.episode import gp_input, run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants


class _Noisy:
    """The controller under test, fed the same measurement noise the native episode draws."""

    def __init__(self, ctrl, noise):
        self.ctrl, self.noise, self.k = ctrl, noise, 0

    def reset(self):
        self.ctrl.reset()
        self.k = 0

    def step(self, t, x):
        out = self.ctrl.step(t, x + self.noise[self.k])
        self.k += 1
        return out


def _acc(bound, v_d):
    pm = plants.acc_ch6()
    rng = np.random.default_rng(0)
    X = rng.uniform([15, 20], [30, 120], size=(30, 2))
    U = rng.uniform(-3000, 3000, size=(30, 1))
    y = -0.05 * X[:, 0] + 1e-4 * U[:, 0] + 0.01 * rng.normal(size=30)
    gp = CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(X, U, y)
    mass = pm.nominal.param_defaults[0]
    ctrl = make(
        "ft-egpbarrier",
        pm.nominal,
        pm.safety["distance"],
        alphas=(1.0, 2.0),
        gp=gp,
        bound=bound,
        params=pm.objective_params,
        reference=lambda t, x: 0.5 * mass * (v_d - x[0]),  # generic: numbers and CasADi symbols
        du_max=800.0,
        fault_time=2.525,
    )
    ctrl.filter.retry_with_reference = False  # the episode has no Ipopt retry: compare like with like
    return pm, gp, ctrl


@pytest.mark.parametrize(("bound", "v_d"), [("thesis", 40.0), ("joint", 30.0)])
def test_acc_egpbarrier_episode_equals_python_loop(bound, v_d):
    pm, gp, ctrl = _acc(bound, v_d)
    dt, t_final = 0.05, 20.0
    steps = round(t_final / dt)
    names = ctrl.diagnostic_names
    native = run_native_episode(
        NativePlant(pm.true),
        ctrl.policy(),
        t_final,
        dt,
        pm.x0,
        s0=ctrl.episode_s0,
        gps=[gp],
        noise_std=0.01,
        seed=3,
        diagnostic_names=names,
    )
    noise = np.random.default_rng(3).normal(size=(steps, 2)) * 0.01
    traj = simulate(NativePlant(pm.true), _Noisy(ctrl, noise), t_final, dt, x0=pm.x0, progress=False)
    np.testing.assert_allclose(native.x, traj.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(native.u_command, traj.u_cmd[:-1], rtol=0, atol=1e-8)
    d = native.diagnostics
    np.testing.assert_array_equal(d["status"], traj["diag.status"][:-1])
    np.testing.assert_array_equal(d["fault_active"], traj["diag.fault_active"][:-1])
    for key in ("beta_0", "beta_1", "egp.fault_margin"):
        np.testing.assert_allclose(d[key], traj[f"diag.{key}"][:-1], rtol=1e-12, atol=1e-9)
    # the run is informative: the cone is active on many steps, the FT margin switches on at
    # t_F, and the filter both verifies (0) and relaxes infeasible steps (1)
    assert np.sum(np.abs(d["margin"]) < 1e-6) > 10
    assert (
        d["egp.fault_margin"][native.t[:-1] < 2.525].max() == 0.0
        and d["egp.fault_margin"][native.t[:-1] > 2.525].min() > 0.0
    )
    assert {0.0, 1.0} <= set(np.unique(d["status"]))
    assert np.ptp(native.u_command) > 1000


def _robot(bound, ft=True):
    pm = plants.robot_ch6()
    rng = np.random.default_rng(1)
    X = rng.uniform(-3, 3, size=(40, 4))
    U = rng.uniform(-1, 1, size=(40, 2))
    y = 0.1 * X[:, 2] - 0.2 * X[:, 3] + 0.3 * U[:, 0] * X[:, 0] + 0.05 * rng.normal(size=40)
    gp = CompoundGP(n_inputs=2, f_length_scale=1.5, f_signal_std=0.5, g_length_scale=0.7, g_signal_std=1.3)
    gp.fit(X, U, y)
    K = 20.0 * np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    ctrl = make(
        "ft-egpbarrier" if ft else "egpbarrier",
        pm.nominal,
        pm.safety["obstacle"],
        alphas=(1.0, 1.0),
        gp=gp,
        bound=bound,
        psi_f=1.9,
        psi_g=0.85,
        params=pm.objective_params,
        reference=linear_feedback(K),
        goal=Goal([0.0, 0.0], 0.2, K, states=[0, 1]),
        **({"du_max": 0.2, "fault_time": 1.01} if ft else {}),
    )
    ctrl.filter.retry_with_reference = False
    return pm, gp, ctrl


@pytest.mark.parametrize(
    ("bound", "ft"), [("thesis", True), ("thesis", False), ("joint", True), ("joint", False)]
)
def test_robot_egpbarrier_closed_loop_in_the_episode(bound, ft):
    """Issue 10: every robot EGPBarrier variant runs in the C++ episode in closed loop on the fast
    path alone (no Ipopt exists there): no step ends in solver-error, the Python loop with the same
    noise gives the same trajectory, and the fast answer verifies on ≥ 99.5 % of the steps."""
    pm, gp, ctrl = _robot(bound, ft)
    dt, t_final = 0.02, 6.0
    steps = round(t_final / dt)
    names = ctrl.diagnostic_names
    native = run_native_episode(
        NativePlant(pm.true),
        ctrl.policy(),
        t_final,
        dt,
        pm.x0,
        s0=ctrl.episode_s0,
        gps=[gp],
        noise_std=0.001,
        seed=4,
        diagnostic_names=names,
    )
    d = native.diagnostics
    assert not np.isin(d["status"], [2.0, 3.0]).any(), np.unique(d["status"], return_counts=True)
    noise = np.random.default_rng(4).normal(size=(steps, 4)) * 0.001
    ctrl.filter.recoveries = 0
    traj = simulate(NativePlant(pm.true), _Noisy(ctrl, noise), t_final, dt, x0=pm.x0, progress=False)
    np.testing.assert_allclose(native.x, traj.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(native.u_command, traj.u_cmd[:-1], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(d["status"], traj["diag.status"][:-1])
    assert ctrl.filter.recoveries <= 0.005 * steps, ctrl.filter.recoveries
    assert np.sum(np.abs(d["margin"]) < 1e-6) > 50  # the cone is active
    assert d["beta_0"].min() > 0.0
    if ft:
        assert d["egp.fault_margin"][native.t[:-1] > 1.01].min() > 0.0


def test_episode_policy_bad_inputs():
    pm, gp, ctrl = _acc("thesis", 30.0)
    # a reference that turns NaN: Python rejects the step, the episode stops on a non-finite input
    ctrl_nan = make(
        "egpbarrier",
        pm.nominal,
        pm.safety["distance"],
        alphas=(1.0, 2.0),
        gp=gp,
        params=pm.objective_params,
        reference=lambda t, x: (0.5 * 1650.0 * (30.0 - x[0])) * ca.log(1.0 - t),  # -inf at t = 1
    )
    with pytest.raises(ValueError, match="finite"):
        ctrl_nan.step(1.0, pm.x0)
    with pytest.raises(RuntimeError, match="non-finite input at step 20"):
        run_native_episode(
            NativePlant(pm.true), ctrl_nan.policy(), 2.0, 0.05, pm.x0, gps=[gp], s0=ctrl_nan.episode_s0
        )
    with pytest.raises(ValueError, match="GP input"):  # the policy needs the GP posterior in g
        run_native_episode(NativePlant(pm.true), ctrl.policy(), 1.0, 0.05, pm.x0, s0=ctrl.episode_s0)
    numeric = make(  # a numeric-only reference: fine in the Python loop, not compiled into the episode
        "egpbarrier",
        pm.nominal,
        pm.safety["distance"],
        gp=gp,
        params=pm.objective_params,
        reference=lambda t, x: np.asarray(x, dtype=float)[:1],
    )
    assert np.isfinite(numeric.step(0.0, pm.x0).u).all()
    with pytest.raises(TypeError, match=r"plain Python callable.*generic arithmetic"):
        numeric.policy()
    u = ctrl.policy()(pm.x0, 0.0, gp_input([gp], pm.x0), ctrl.episode_s0)[0]
    assert np.isfinite(float(u))
