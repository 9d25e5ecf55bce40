"""The gain-fault estimator (5.15)–(5.16) and the Chapter 5 blocks, on plants whose drift is known
exactly (the setting of Lemma 5.4.1) and with the printed drift error.

References independent of the implementation: for one input and no drift error the estimation error
obeys ``θ̃' = −η ω² θ̃``, so ``θ̃(t) = θ̃(t_F) exp(−η Q(t))`` (``Q = ∫ω²``) — a closed form the RK4
discretisation must match; Lemma 5.4.1's ``θ̃² ≤ φ θ̃(t_F)²`` follows from ``e^{−a} ≤ 1/(1+a)``.
Python step only (no compiled policy here: the contract file compares it with the C++ episode).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gpsafe.control import make
from gpsafe.control.methods.gain_fault import GainFaultEstimator, lambda_min_lower, theta_error_bound
from gpsafe.faults import ActuatorFault
from gpsafe.learning import GaussianProcess
from gpsafe.sim import simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import acc_ch5, robot_ch5
from gpsafe.thesis.ch5 import presets
from gpsafe.thesis.ch5 import runs as ch5

T_F, DT = 1.0, 0.02


def _acc_reference(P, amplitude):
    """``F_r(v)`` plus a sinusoid (persistent excitation), in generic arithmetic."""
    m = P["m"]

    def ref(t, x):
        v = x[1]
        sin = ca.sin if isinstance(x, (ca.SX, ca.MX)) else np.sin
        return P["f0"] + P["f1"] * v + P["f2"] * v * v + amplitude * m * 9.81 * sin(2.0 * t)

    return ref


def _acc_run(method, theta, t_final, pm=None, theta0=0.9, bounds=(0.4, 1.0), **kw):
    pm = pm or acc_ch5(df0=0.0, df1=0.0, df2=0.0)  # true drift = nominal drift: Lemma 5.4.1's setting
    P = pm.nominal.params.as_dict()
    opts = dict(params=pm.objective_params, reference=_acc_reference(P, 0.2), alphas=(1.0,), **kw)
    if method != "cbf":
        opts.update(theta0=theta0, theta_bounds=bounds, eta=3.0, kappa=3.0, fault_time=T_F)
    ctrl = make(method, pm.nominal, pm.safety["headway"], **opts)
    fault = ActuatorFault(T_F, gain=theta)
    traj = simulate(NativePlant(pm.true), ctrl, t_final, DT, x0=pm.x0, faults=fault, progress=False)
    return ctrl, traj


@pytest.fixture(scope="module")
def acc_exact():
    return _acc_run("ch5-ft-cbf", 0.7, 16.0)


def test_before_the_fault_nothing_changes(acc_exact):
    _, traj = acc_exact
    _, base = _acc_run("cbf", 0.7, 16.0)
    t = traj.t[:-1]
    before = t < T_F
    th = traj["diag.aft.theta_hat"][:-1]
    assert np.all(th[before] == 0.9) and np.all(traj["diag.aft.active"][:-1][before] == 0)
    assert np.all(traj["diag.aft.cone"][:-1][before] == 0)
    u, u0 = traj.u_cmd[:-1, 0], base.u_cmd[:-1, 0]
    scale = np.abs(u0[before]).max()
    np.testing.assert_allclose(u[before], u0[before], rtol=0, atol=1e-7 * scale)
    # the first interval integrated starts at the detection time: θ̂ is still θ̂(0) there
    k = int(np.argmax(t >= T_F))
    assert th[k] == 0.9 and th[k + 1] != 0.9
    assert np.abs(u[t > T_F + 1] - u0[t > T_F + 1]).max() > 1e-3 * scale  # and then it does change


def test_estimate_converges_under_persistent_excitation(acc_exact):
    _, traj = acc_exact
    th = traj["diag.aft.theta_hat"][:-1]
    t = traj.t[:-1]
    err = np.abs(th - 0.7)
    assert err[t > 15.0].max() < 0.01 * 0.2  # 1 % of the initial error 0.2
    assert np.all(np.diff(err[t >= T_F]) <= 1e-9 * 0.2)  # ‖Θ̃‖ non-increasing (Lemma 5.4.1)


def test_error_follows_the_closed_form_and_the_lemma_bound(acc_exact):
    ctrl, traj = acc_exact
    t = traj.t[:-1]
    after = t >= T_F
    th = traj["diag.aft.theta_hat"][:-1][after]
    phi = traj["diag.aft.phi"][:-1][after]
    Q = (1.0 / phi - 1.0) / 3.0  # φ = 1/(1 + η Q), m = 1
    err0 = 0.9 - 0.7
    closed = err0 * np.exp(-3.0 * Q)
    assert Q[-1] > 1.0  # excitation enough that the comparison means something
    np.testing.assert_allclose(0.7 - th, -closed, rtol=0.02, atol=1e-4 * err0)
    assert np.all((th - 0.7) ** 2 <= phi * err0**2 * (1 + 1e-9))  # Lemma 5.4.1
    # v_max = sqrt(φ) · (largest error the bounds allow at t_F) = sqrt(φ) · max(0.9 − 0.4, 1 − 0.9)
    v = traj["diag.aft.v_max"][:-1][after]
    np.testing.assert_allclose(v, np.sqrt(phi) * 0.5, rtol=1e-12)
    est = ctrl.estimator
    np.testing.assert_allclose(theta_error_bound(est, [[Q[-1]]]), v[-1], rtol=1e-9)
    assert np.all(np.abs(th - 0.7) <= v)  # the cone covers the true gain


def test_projection_keeps_the_estimate_in_bounds():
    """True gain 0.3 below the known bound 0.4: the estimate runs to the bound and stays there."""
    _, traj = _acc_run("ch5-ft-cbf", 0.3, 6.0, theta0=0.6)
    th = traj["diag.aft.theta_hat"][:-1]
    assert th.min() >= 0.4 and th.max() <= 0.6
    assert th[-1] == pytest.approx(0.4, abs=1e-12)


def test_bounds_cone_is_never_looser_than_the_thesis_cone(acc_exact):
    """θ̂ = 0.5 in [0.4, 1]: the thesis cone allows θ ∈ 0.5 ± 0.5 (down to 0); the intersected one
    stops at the bound 0.4 (SPEC note)."""
    _, thesis = _acc_run("ch5-ft-cbf", 0.7, 3.0, theta0=0.5)
    _, inter = _acc_run("ch5-ft-cbf", 0.7, 3.0, theta0=0.5, bound="bounds")
    t = thesis.t[:-1]
    k = int(np.argmax(t >= T_F))
    a, b = thesis["diag.aft.cone"][:-1], inter["diag.aft.cone"][:-1]
    assert b[k] < a[k]
    # at detection: thesis radius v = 0.5, intersected θ̃ ∈ [−0.1, 0.5] → radius 0.3
    assert b[k] == pytest.approx(0.6 * a[k], rel=1e-9)


def test_robot_two_gains_converge_and_respect_the_bound():
    pm = robot_ch5(dx3=0.0, dx4=0.0)
    K = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])

    def ref(t, x):  # −K x plus two sinusoids of different frequencies (persistent excitation)
        if isinstance(x, (ca.SX, ca.MX)):
            return -ca.mtimes(ca.DM(K), x) + 1.5 * ca.vertcat(ca.sin(3.0 * t), ca.sin(1.7 * t))
        return -K @ x + 1.5 * np.array([np.sin(3.0 * t), np.sin(1.7 * t)])

    ctrl = make(
        "ch5-ft-hocbf",
        pm.nominal,
        pm.safety["obstacle"],
        params=pm.objective_params,
        reference=ref,
        alphas=(1.0, 1.0),
        theta_bounds=presets.ROBOT["theta_bounds"],
        eta=presets.ROBOT["eta"],
        kappa=presets.ROBOT["kappa"],
        theta0=(0.9, 0.4),
        fault_time=T_F,
    )
    fault = ActuatorFault(T_F, gain=[0.7, 0.6])
    traj = simulate(NativePlant(pm.true), ctrl, 8.0, DT, x0=pm.x0, faults=fault, progress=False)
    t = traj.t[:-1]
    th = np.column_stack([traj[f"diag.aft.theta_hat[{i}]"][:-1] for i in range(2)])
    err = np.linalg.norm(th - [0.7, 0.6], axis=1)
    err0 = np.linalg.norm([0.2, -0.2])
    assert err[t > 6.0].max() < 0.01 * err0
    after = t >= T_F
    phi = traj["diag.aft.phi"][:-1][after]
    assert np.all(err[after] ** 2 <= phi * err0**2 * (1 + 1e-9))
    assert ((th >= 0.35) & (th <= 1.0)).all()


def test_printed_drift_biases_the_estimate_and_the_learned_drift_removes_it():
    """With the printed drift error (robot Δx4 = 0.8) the estimator on the nominal f is biased
    (SPEC's note); on ``f + μ`` with a GP of the drift it converges."""
    pm = robot_ch5()
    rng = np.random.default_rng(3)
    X = rng.uniform(-4, 4, size=(40, 4))
    gps = {  # the drift of x3 and x4, learned from exact samples (Δx3/m = 0.1, Δx4/m = 0.8)
        i: GaussianProcess(length_scale=3.0, signal_std=1.0, noise_std=1e-3).fit(X, np.full(40, v))
        for i, v in ((2, 0.1), (3, 0.8))
    }
    out = {}
    for key, drift in (("printed", None), ("learned", gps)):
        ctrl = make(
            "ch5-ft-hocbf",
            pm.nominal,
            pm.safety["obstacle"],
            params=pm.objective_params,
            reference=ch5.robot_setup().reference,
            alphas=(1.0, 1.0),
            theta_bounds=presets.ROBOT["theta_bounds"],
            eta=presets.ROBOT["eta"],
            kappa=presets.ROBOT["kappa"],
            theta0=(0.9, 0.8),
            fault_time=T_F,
            drift=drift,
        )
        fault = ActuatorFault(T_F, gain=[0.7, 0.6])
        traj = simulate(NativePlant(pm.true), ctrl, 8.0, DT, x0=pm.x0, faults=fault, progress=False)
        out[key] = np.array([traj[f"diag.aft.theta_hat[{i}]"][-2] for i in range(2)])
    assert np.linalg.norm(out["printed"] - [0.7, 0.6]) > 0.05
    assert np.linalg.norm(out["learned"] - [0.7, 0.6]) < 0.2 * np.linalg.norm(out["printed"] - [0.7, 0.6])


@pytest.mark.parametrize("m", [1, 2, 3, 4])
def test_lambda_min(m):
    rng = np.random.default_rng(m)
    Q = ca.SX.sym("Q", m, m)
    fn = ca.Function("lam", [Q], [lambda_min_lower(Q)])
    for _ in range(20):
        A = rng.normal(size=(m, m + 1))
        S = A @ A.T
        true = np.linalg.eigvalsh(S).min()
        got = float(fn(S))
        if m <= 2:
            assert got == pytest.approx(true, rel=1e-9, abs=1e-12 * np.trace(S))
        else:
            assert 0 <= got <= true * (1 + 1e-12)
    assert float(fn(np.zeros((m, m)))) == 0.0


def test_bad_inputs_are_refused():
    pm, rb = acc_ch5(), robot_ch5()
    h = pm.safety["headway"]
    with pytest.raises(ValueError, match="theta0"):
        GainFaultEstimator(pm.nominal, (0.4, 1.0), 3.0, 3.0, theta0=0.3)
    with pytest.raises(ValueError, match="0 < low"):
        GainFaultEstimator(pm.nominal, (0.0, 1.0), 3.0, 3.0)
    with pytest.raises(ValueError, match="eta"):
        GainFaultEstimator(pm.nominal, (0.4, 1.0), -1.0, 3.0)
    with pytest.raises(ValueError, match="one per input"):
        GainFaultEstimator(rb.nominal, (0.4, 1.0), 3.0, 3.0, theta0=(0.5, 0.5, 0.5))
    acc = presets.preset("ch5-ft-cbf")
    with pytest.raises(ValueError, match="relative degree 2"):
        make("ch5-ft-cbf", rb.nominal, rb.safety["obstacle"], params=rb.objective_params, **acc)
    with pytest.raises(ValueError, match="does not learn"):
        make("ch5-ft-cbf", pm.nominal, h, gp=object(), **acc)
    with pytest.raises(ValueError, match="needs a fitted GP"):
        make("aft-gp-cbf-socp", pm.nominal, h, **presets.preset("aft-gp-cbf-socp"))
    with pytest.raises(ValueError, match="du_max"):
        make("ch5-ft-cbf", pm.nominal, h, du_max=1.0, **acc)
    with pytest.raises(ValueError, match="fault_time must be finite"):
        make("ch5-ft-cbf", pm.nominal, h, params=pm.objective_params, fault_time=float("nan"), **acc)
    # the thesis's values are never applied silently: another plant must give them (issue 23)
    with pytest.raises(TypeError, match="requires theta_bounds=, eta=, kappa=, psi="):
        make("aft-gp-cbf-socp", pm.nominal, h, gp=object())
    with pytest.raises(TypeError, match="requires theta_bounds=, eta=, kappa="):
        make("ch5-ft-hocbf", rb.nominal, rb.safety["obstacle"])
