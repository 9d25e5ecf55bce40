"""Closed-loop episode cost: gpsafe's Python loop, gpsafe's C++ episode, and scipy + cvxpy.

The Chapter 6 ACC (true plant: mass 2200 kg, extra drag) under the nominal HOCBF-QP filter
``min (u - u_ref)^2  s.t.  a(x) + b(x) u >= 0,  |u| <= 0.4 m g`` with ``h = z - 10`` (r = 2,
linear class-K gains 1 and 2), ``u_ref = 0.5 m (v_d - v)``, for 20 s at 100 Hz and 1 kHz:

* gpsafe C++ episode: CVODE plant + compiled policy (terms + qrqp QP as generated C), no Python;
* gpsafe Python loop: ``gpsafe.sim.simulate`` with a controller calling the same policy and the
  CVODE ``NativePlant``;
* scipy + cvxpy: ``solve_ivp`` (RK45, rtol 1e-10) per period and a DPP-parametrised cvxpy QP
  (Clarabel), the loop a user would otherwise write.

All three are checked to produce the same trajectory (to integration tolerance) before their
per-step cost is printed, with ratios. The scipy + cvxpy loop runs a shorter horizon at 1 kHz to
keep the benchmark short (its per-step cost does not depend on the horizon).

A second table compares EGPBarrier-SOCP (6.19) (``make("egpbarrier", ...)``) with a fitted CompoundGP
(GP posterior from the C++ GP core, SafetyFilter.symbolic inside the compiled policy) in the C++ episode
and the Python loop, the latter with and without the cone feasibility diagnostics (Theorem 6.4.1 /
Lemmas 6.4.2-6.4.3 evaluated in every Python step; the Chapter 6 class did this by default before
the issue-12 rewrite, the recipe does not).

    python bench/bench_episode.py [--t-final 20]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import cvxpy as cp
import numpy as np
from scipy.integrate import solve_ivp

from gpsafe.barriers import HOCBF, linear
from gpsafe.sim import ControlOutput, simulate
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants

V_D = 24.0


def build_policy(pm) -> tuple[ca.Function, ca.Function]:
    """(policy(x, t, g) -> (u, [h, constraint]), terms(x) -> (a, b, h, u_ref)) for the nominal model."""
    nominal = pm.nominal
    barrier = HOCBF(nominal, pm.safety["distance"], [linear(1.0), linear(2.0)], params=pm.objective_params)
    p_val = np.concatenate([nominal.param_defaults, barrier.params.defaults])
    p = ca.vertcat(nominal.p, barrier.params.symbols)
    x = ca.SX.sym("x", 2)
    m = nominal.param_defaults[0]
    sx_terms = ca.Function("t", [nominal.x, p], [barrier.a, barrier.b, barrier.levels[0]])
    a, b, h = sx_terms(x, p_val)
    terms = ca.Function("terms", [x], [a, b, h, 0.5 * m * (V_D - x[0])])
    xm, tm, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
    a, b, h, u_ref = terms(xm)
    uu, pp = ca.MX.sym("u"), ca.MX.sym("pp", 3)
    qp = {"x": uu, "p": pp, "f": (uu - pp[2]) ** 2, "g": pp[0] + pp[1] * uu}
    solver = ca.qpsol("qp", "qrqp", qp, {"print_iter": False, "print_header": False, "error_on_fail": False})
    lo, hi = nominal.u_bounds[0]
    sol = solver(x0=u_ref, lbx=lo, ubx=hi, lbg=0.0, ubg=ca.inf, p=ca.vertcat(a, b, u_ref))
    policy = ca.Function("acc_hocbf_qp", [xm, tm, g], [sol["x"], ca.vertcat(h, a + b * sol["x"])])
    return policy, terms


class PolicyController:
    """The same policy evaluated by CasADi from Python, as a ``simulate`` controller."""

    def __init__(self, policy: ca.Function) -> None:
        self.policy = policy
        self.g = np.zeros(0)

    def reset(self) -> None:
        pass

    def step(self, t: float, x: np.ndarray) -> ControlOutput:
        u, d = self.policy(x, t, self.g)
        d = np.asarray(d).ravel()
        return ControlOutput(np.asarray(u).ravel(), {"beta_0": d[0], "constraint": d[1]})


def scipy_cvxpy_loop(pm, terms: ca.Function, t_final: float, dt: float) -> tuple[np.ndarray, float]:
    """solve_ivp + cvxpy, the loop a user would otherwise write; returns (states, seconds)."""
    true = pm.true
    rhs = true.function("rhs")
    p_true = true.param_defaults
    lo, hi = pm.nominal.u_bounds[0]
    u = cp.Variable()
    a, b, u_ref = cp.Parameter(), cp.Parameter(), cp.Parameter()
    prob = cp.Problem(cp.Minimize(cp.square(u - u_ref)), [a + b * u >= 0, u >= lo, u <= hi])
    x = np.array(pm.x0, float)
    xs = [x]
    steps = round(t_final / dt)
    start = time.perf_counter()
    for _ in range(steps):
        av, bv, _h, ur = (float(v) for v in terms(x))
        a.value, b.value, u_ref.value = av, bv, ur
        prob.solve(solver=cp.CLARABEL)
        uv = float(np.clip(u.value, lo, hi))
        sol = solve_ivp(
            lambda _t, s, uv=uv: np.asarray(rhs(s, uv, p_true)).ravel(), (0.0, dt), x, rtol=1e-10, atol=1e-10
        )
        x = sol.y[:, -1]
        xs.append(x)
    return np.array(xs), time.perf_counter() - start


def run(t_final: float, rates: list[float]) -> None:
    pm = plants.acc_ch6()
    policy, terms = build_policy(pm)
    print("| rate | implementation | horizon s | µs per step | × slower than C++ episode |")
    print("|---|---|---|---|---|")
    for rate in rates:
        dt = 1.0 / rate
        steps = round(t_final / dt)
        native_plant = NativePlant(pm.true)
        run_native_episode(native_plant, policy, 1.0, dt, pm.x0)  # compile + warm caches
        best = min(run_native_episode(native_plant, policy, t_final, dt, pm.x0).seconds for _ in range(3))
        native = run_native_episode(native_plant, policy, t_final, dt, pm.x0)
        t0 = time.perf_counter()
        traj = simulate(NativePlant(pm.true), PolicyController(policy), t_final, dt, x0=pm.x0, progress=False)
        py_seconds = time.perf_counter() - t0
        assert np.max(np.abs(traj.x - native.x)) < 1e-8, "Python loop and C++ episode disagree"
        horizon = t_final if rate <= 100 else min(t_final, 2.0)
        xs, sc_seconds = scipy_cvxpy_loop(pm, terms, horizon, dt)
        k = len(xs) - 1
        err = np.max(np.abs(xs - native.x[: k + 1]) / np.maximum(1.0, np.abs(native.x[: k + 1])))
        assert err < 1e-4, f"scipy+cvxpy loop disagrees with the episode by {err:.1e}"
        per = {
            "gpsafe C++ episode": best / steps * 1e6,
            "gpsafe Python loop (simulate)": py_seconds / steps * 1e6,
            "scipy solve_ivp + cvxpy (Clarabel)": sc_seconds / k * 1e6,
        }
        for name, us in per.items():
            hz = horizon if name.startswith("scipy") else t_final
            print(f"| {rate:g} Hz | {name} | {hz:g} | {us:.1f} | {us / per['gpsafe C++ episode']:.1f} |")
        ratio = per["scipy solve_ivp + cvxpy (Clarabel)"] / per["gpsafe C++ episode"]
        ok = per["gpsafe C++ episode"] <= 10 and ratio >= 50
        print(
            f"\n{rate:g} Hz: C++ episode {per['gpsafe C++ episode']:.1f} µs/step (target <= 10), "
            f"{ratio:.0f}x faster than scipy + cvxpy (target >= 50x): {'met' if ok else 'MISSED'}\n"
        )


def run_egpbarrier(t_final: float, dt: float = 0.01) -> None:
    """EGPBarrier-SOCP (6.19) on the ACC, thesis bound, fitted CompoundGP: the C++ episode with the
    controller's ``policy()`` vs ``simulate`` with the same controller (with and without the cone
    diagnostics in the Python step; the compiled policy never has them)."""
    from gpsafe.control import make
    from gpsafe.learning import CompoundGP

    pm = plants.acc_ch6()
    rng = np.random.default_rng(0)
    X = rng.uniform([15, 20], [30, 120], size=(30, 2))
    U = rng.uniform(-3000, 3000, size=(30, 1))
    y = -0.05 * X[:, 0] + 1e-4 * U[:, 0] + 0.01 * rng.normal(size=30)
    gp = CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(X, U, y)
    mass = pm.nominal.param_defaults[0]
    ctrls = {
        diag: make(
            "egpbarrier",
            pm.nominal,
            pm.safety["distance"],
            alphas=(1.0, 2.0),
            gp=gp,
            params=pm.objective_params,
            reference=lambda t, x: 0.5 * mass * (30.0 - x[0]),
            cone_diagnostics=diag,
        )
        for diag in (True, False)
    }
    for c in ctrls.values():
        c.filter.retry_with_reference = False  # no Ipopt in the episode either
    episode = ctrls[False].native_episode_args()  # policy, gps, diagnostic names, s0 (settings)
    steps = round(t_final / dt)
    plant = NativePlant(pm.true)
    run_native_episode(plant, t_final=1.0, dt=dt, x0=pm.x0, **episode)  # compile + warm caches
    native = min(
        (run_native_episode(plant, t_final=t_final, dt=dt, x0=pm.x0, **episode) for _ in range(3)),
        key=lambda r: r.seconds,
    )
    c_us = native.seconds / steps * 1e6
    print("| rate | implementation | horizon s | µs per step | × slower than C++ episode |")
    print("|---|---|---|---|---|")
    print(f"| {1 / dt:g} Hz | EGPBarrier-SOCP (C++ episode) | {t_final:g} | {c_us:.1f} | 1.0 |")
    for diag, ctrl in ctrls.items():
        t0 = time.perf_counter()
        traj = simulate(NativePlant(pm.true), ctrl, t_final, dt, x0=pm.x0, progress=False)
        py_us = (time.perf_counter() - t0) / steps * 1e6
        assert np.max(np.abs(traj.x - native.x)) < 1e-8, "Python loop and C++ episode disagree"
        label = "Python loop" + (", cone diagnostics" if diag else "")
        print(
            f"| {1 / dt:g} Hz | EGPBarrier-SOCP ({label}) | {t_final:g} | {py_us:.1f} | {py_us / c_us:.1f} |"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--t-final", type=float, default=20.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0])
    args = parser.parse_args()
    run(args.t_final, args.rates)
    run_egpbarrier(args.t_final)


if __name__ == "__main__":
    main()
