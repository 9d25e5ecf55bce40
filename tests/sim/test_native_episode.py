"""The C++ episode (compiled policy + GP core + fault + CVODE) equals the Python loop."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest

from gpsafe.barriers import HOCBF, linear
from gpsafe.learning import CompoundGP
from gpsafe.sim.episode import gp_input, gp_input_size, run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants


def _acc_policy(pm, n_gp: int) -> ca.Function:
    """GP-corrected HOCBF-QP for the Chapter 6 ACC: min (u - u_ref)^2, a + b u >= 0, box."""
    nominal = pm.nominal
    barrier = HOCBF(nominal, pm.safety["distance"], [linear(1.0), linear(2.0)], params=pm.objective_params)
    p = ca.vertcat(nominal.p, barrier.params.symbols)
    p_val = np.concatenate([nominal.param_defaults, barrier.params.defaults])
    terms = ca.Function("terms", [nominal.x, p], [barrier.a, barrier.b, barrier.levels[0]])
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", n_gp)
    a, b, h = terms(x, p_val)
    if n_gp:  # Δβ_f and Δβ_g means correct the nominal terms
        a, b = a + g[0], b + g[1]
    m = nominal.param_defaults[0]
    u_ref = 0.5 * m * (24.0 - x[0])
    uu, pp = ca.MX.sym("u"), ca.MX.sym("pp", 3)
    qp = {"x": uu, "p": pp, "f": (uu - pp[2]) ** 2, "g": pp[0] + pp[1] * uu}
    solver = ca.qpsol("qp", "qrqp", qp, {"print_iter": False, "print_header": False, "error_on_fail": False})
    lo, hi = nominal.u_bounds[0]
    sol = solver(x0=u_ref, lbx=lo, ubx=hi, lbg=0.0, ubg=ca.inf, p=ca.vertcat(a, b, u_ref))
    return ca.Function(
        "acc_policy", [x, t, g], [sol["x"], ca.vertcat(h, a + b * sol["x"])], ["x", "t", "g"], ["u", "d"]
    )


def _fault() -> ca.Function:
    t, u = ca.MX.sym("t"), ca.MX.sym("u")
    return ca.Function("fault", [t, u], [ca.if_else(t >= 5.0, 0.7 * u + 800 * ca.cos(t), u)])


def _python_loop(plant, policy, fault, gps, x0, dt, steps, noise):
    plant.reset(x0)
    xs, us = [plant.x.copy()], []
    for k in range(steps):
        t = k * dt
        xm = plant.x + noise[k]
        u, _ = policy(xm, t, gp_input(gps, xm))
        ua = float(fault(t, u))
        plant.advance([ua], dt)
        xs.append(plant.x.copy())
        us.append(float(u))
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("with_gp", [False, True])
def test_native_episode_equals_python_loop(with_gp):
    pm = plants.acc_ch6()
    gps = []
    if with_gp:
        rng = np.random.default_rng(0)
        X = rng.uniform([15, 20], [30, 120], size=(30, 2))
        U = rng.uniform(-3000, 3000, size=(30, 1))
        y = -0.05 * X[:, 0] + 1e-4 * U[:, 0] + 0.01 * rng.normal(size=30)
        gps = [CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(X, U, y)]
    policy = _acc_policy(pm, gp_input_size(gps))
    dt, t_final = 0.05, 8.0
    steps = round(t_final / dt)
    noise = np.random.default_rng(3).normal(size=(steps, 2)) * 0.01
    native = run_native_episode(
        NativePlant(pm.true),
        policy,
        t_final,
        dt,
        pm.x0,
        fault=_fault(),
        gps=gps,
        noise_std=0.01,
        seed=3,
        diagnostic_names=["beta_0", "constraint"],
    )
    xs, us = _python_loop(NativePlant(pm.true), policy, _fault(), gps, pm.x0, dt, steps, noise)
    np.testing.assert_allclose(native.x, xs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(native.u_command[:, 0], us, rtol=1e-9, atol=1e-9)
    assert native.t[-1] == pytest.approx(t_final)
    # the fault really acted after 5 s, and the filter really constrained the input somewhere
    after = native.t[:-1] >= 5.0
    np.testing.assert_allclose(
        native.u_applied[after, 0], 0.7 * native.u_command[after, 0] + 800 * np.cos(native.t[:-1][after])
    )
    np.testing.assert_array_equal(native.u_applied[~after], native.u_command[~after])
    assert np.min(native.diagnostics["constraint"]) > -1e-6
    assert np.ptp(native.u_command) > 100
    traj = native.to_trajectory()
    np.testing.assert_array_equal(traj.x, native.x)
    assert traj.min_beta()["diag.beta_0"] == pytest.approx(native.diagnostics["beta_0"].min())
    assert traj.meta["seed"] == 3 and traj.meta["engine"] == "native"


def test_native_episode_reports_a_bad_policy_step():
    pm = plants.acc_ch6()
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
    bad = ca.Function("bad", [x, t, g], [ca.if_else(t > 0.32, ca.log(-1.0 - x[0] ** 2), 0.0), t])
    with pytest.raises(RuntimeError, match="non-finite input at step 7"):
        run_native_episode(NativePlant(pm.true), bad, 1.0, 0.05, pm.x0)
    with pytest.raises(ValueError, match="GP input"):
        run_native_episode(NativePlant(pm.true), _acc_policy(pm, 6), 1.0, 0.05, pm.x0)
    with pytest.raises(ValueError, match="dt"):
        run_native_episode(NativePlant(pm.true), bad, 1.0, 0.0, pm.x0)


def test_a_policy_is_compiled_once_per_process_and_versions_are_looked_up_once():
    """Seed studies and campaigns run one policy many times: the second compile_function of the same
    CasADi Function is the loaded library itself; another Function (same graph) is compiled on its
    own (its library comes from the disk cache); the metadata versions are a fresh copy each time."""
    from gpsafe.sim import episode
    from gpsafe.sim.simulate import package_versions

    x = ca.SX.sym("x", 2)
    fn = ca.Function("memo_probe", [x], [2 * x])
    first = episode.compile_function(fn)
    assert episode.compile_function(fn) is first
    other = episode.compile_function(ca.Function("memo_probe", [x], [2 * x]))
    assert other is not first and other.n_in == first.n_in == 1
    v = package_versions()
    v["gpsafe"] = "changed"
    assert package_versions()["gpsafe"] != "changed"


def test_the_same_policy_in_two_threads_gets_two_instances():
    """compile_function's process cache is per thread: a CompiledFunction has one work buffer, and
    episodes of one policy in two threads at once must not share it."""
    import threading

    from gpsafe.sim import episode

    x = ca.SX.sym("x", 2)
    fn = ca.Function("memo_probe_threads", [x], [3 * x])
    got = {}
    both_alive = threading.Barrier(2)  # neither thread ends (freeing its id) before the other loaded

    def load(key):
        got[key] = episode.compile_function(fn)
        if key != "main":
            both_alive.wait(timeout=30)

    threads = [threading.Thread(target=load, args=(k,)) for k in "ab"]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert got["a"] is not got["b"]
    load("main")
    assert episode.compile_function(fn) is got["main"]


def test_twin_gps_share_the_covariance_and_keep_their_means():
    """GPs of one data set with other targets (twins) get the covariance of the first one's solve;
    every GP's mean and covariance still equal its own posterior at every step, to the bit — also
    for near-twins the episode must not share with (another length scale, one point moved)."""
    pm = plants.acc_ch6()
    rng = np.random.default_rng(5)
    X = rng.uniform([15, 20], [30, 120], size=(40, 2))
    U = rng.uniform(-3000, 3000, size=(40, 1))
    y1 = -0.05 * X[:, 0] + 1e-4 * U[:, 0] + 0.01 * rng.normal(size=40)
    y2 = 0.02 * X[:, 1] + 0.01 * rng.normal(size=40)
    kw = dict(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3, optimize=False)
    a = CompoundGP(**kw).fit(X, U, y1)
    twin = CompoundGP(**kw).fit(X, U, y2)
    other_scale = CompoundGP(**{**kw, "f_length_scale": 5.000001}).fit(X, U, y2)
    X2 = X.copy()
    X2[7, 0] += 1e-9
    moved = CompoundGP(**kw).fit(X2, U, y2)
    gps = [a, twin, other_scale, moved]
    assert a.native.same_posterior_covariance(twin.native)
    assert not a.native.same_posterior_covariance(other_scale.native)
    assert not a.native.same_posterior_covariance(moved.native)
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", gp_input_size(gps))
    probe = ca.Function("gp_probe", [x, t, g], [ca.DM([[0.0]]), g])  # u = 0, diagnostics = g
    res = run_native_episode(
        NativePlant(pm.true),
        probe,
        1.0,
        0.05,
        pm.x0,
        gps=gps,
        diagnostic_names=[f"g{i}" for i in range(g.numel())],
    )
    G = np.column_stack([res.diagnostics[f"g{i}"] for i in range(g.numel())])
    for k in range(G.shape[0]):
        np.testing.assert_array_equal(G[k], gp_input(gps, res.x_measured[k]))
    assert np.ptp(G[:, 0]) > 0 and not np.array_equal(G[:, 0], G[:, 6])  # moving x, own means
    np.testing.assert_array_equal(G[:, 2:6], G[:, 8:12])  # the twins' covariances agree


def _acc_true_rhs(t, s, u, bias):
    """The Chapter 6 ACC's true plant in closed form (mass 1650 + 550 kg, drag (0.1 + 0.2)
    + (5 + 2.5) v + (0.25 + 7) v², leader 16 m/s) with the bias inside the ODE."""
    v = s[0]
    return [(u + bias(t) - (0.3 + 7.5 * v + 7.25 * v * v)) / 2200.0, 16.0 - v]


def test_a_fault_varying_within_the_step_matches_the_bias_inside_the_ode():
    """``fault_substeps=N``: the command held over the step, the plant sees the bias at the
    midpoint of each of N sub-steps. Against scipy (DOP853) on the closed-form true ACC with the
    bias continuous inside the ODE, started at each logged state with the logged command: the per
    step error falls like N^-2 (midpoint rule) and at N = 64 is below 1 % of the zero-order
    hold's (N = 1, the bias at the control instant); u_applied logs the sub-steps' mean."""
    from scipy.integrate import solve_ivp

    pm = plants.acc_ch6()
    onset, dt, t_final = 1.025, 0.1, 4.0  # the onset off the control grid, on every sub-step grid below
    t, u = ca.MX.sym("t"), ca.MX.sym("u")
    fault = ca.Function("fault_3t", [t, u], [ca.if_else(t >= onset, u + 800 * ca.cos(3 * t), u)])

    def bias(s):
        return 800 * np.cos(3 * s) if s >= onset else 0.0

    policy = _acc_policy(pm, 0)
    runs = {
        n: run_native_episode(NativePlant(pm.true), policy, t_final, dt, pm.x0, fault=fault, fault_substeps=n)
        for n in (1, 4, 16, 64)
    }
    errors = {}
    for n, r in runs.items():
        ref = []
        for k in range(len(r.t) - 1):
            tk, x = r.t[k], r.x[k]
            cuts = [tk, *([onset] if tk < onset < tk + dt else []), tk + dt]  # the onset splits its step
            for a, b in itertools.pairwise(cuts):
                sol = solve_ivp(
                    _acc_true_rhs, (a, b), x, "DOP853", args=(r.u_command[k, 0], bias), rtol=1e-12, atol=1e-12
                )
                x = sol.y[:, -1]
            ref.append(x)
        step = np.abs(np.diff(r.x, axis=0)).max(axis=0)  # each state's largest change over one step
        errors[n] = float(np.max(np.abs(r.x[1:] - np.array(ref)) / step))
        h = dt / n
        mids = r.t[:-1, None] + (np.arange(n) + 0.5) * h if n > 1 else r.t[:-1, None]
        applied = r.u_command[:, :1] + np.vectorize(bias)(mids)
        np.testing.assert_allclose(r.u_applied[:, 0], applied.mean(axis=1), rtol=1e-12, atol=1e-9)
        assert r.meta["fault_substeps"] == n
    assert errors[1] > 1e-3  # the zero-order hold differs measurably from the bias inside the ODE
    assert errors[64] < 0.01 * errors[1]
    assert errors[4] / errors[16] > 8 and errors[16] / errors[64] > 8  # second order (16 in theory)


def test_fault_substeps_is_checked():
    pm = plants.acc_ch6()
    plant, policy = NativePlant(pm.true), _acc_policy(pm, 0)
    with pytest.raises(ValueError, match="fault_substeps=4 needs a fault model"):
        run_native_episode(plant, policy, 1.0, 0.1, pm.x0, fault_substeps=4)
    with pytest.raises(ValueError, match="fault_substeps must be in"):
        run_native_episode(plant, policy, 1.0, 0.1, pm.x0, fault=_fault(), fault_substeps=0)
    with pytest.raises(TypeError, match="fault_substeps must be an int"):
        run_native_episode(plant, policy, 1.0, 0.1, pm.x0, fault=_fault(), fault_substeps=2.0)
