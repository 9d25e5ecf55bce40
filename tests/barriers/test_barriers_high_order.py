"""Relative degree 3 and 4: levels checked against finite differences along simulated trajectories.

For i < r: d/dt beta_{i-1}(x(t)) + alpha_i(beta_{i-1}) = beta_i, and for i = r the same with
a(x) + b(x) u(t) on the right (the derivative is taken numerically on a solve_ivp trajectory).
"""

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpsafe.barriers import HOCBF, custom, linear, quadratic, sqrt
from gpsafe.systems import ControlAffineSystem, ParameterSet


def triple_integrator():
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    return ControlAffineSystem(x, u, ca.vertcat(x[1], x[2], 0), ca.vertcat(0, 0, 1), name="triple")


def spring_chain(n_masses: int):
    """Masses in series; force on mass 1; h measured on mass N (relative degree 2N)."""
    P = ParameterSet()
    ks = [P.add(f"k{i}", 1.0 + 0.3 * i) for i in range(n_masses)]
    cs = P.add("c", 0.2)
    k3 = P.add("k_cubic", 0.5)
    ms = [P.add(f"m{i}", 1.0 + 0.5 * i) for i in range(n_masses)]
    x = ca.SX.sym("x", 2 * n_masses)
    q, v = x[:n_masses], x[n_masses:]
    u = ca.SX.sym("u")
    acc = []
    for i in range(n_masses):
        force = -ks[0] * q[0] if i == 0 else 0
        if i > 0:  # spring to the previous mass
            s = q[i - 1] - q[i]
            force = force + ks[i] * s + k3 * s**3
        if i < n_masses - 1:
            s = q[i] - q[i + 1]
            force = force - ks[i + 1] * s - k3 * s**3
        acc.append((force - cs * v[i]) / ms[i])
    f = ca.vertcat(v, *acc)
    g = ca.vertcat(ca.SX.zeros(n_masses + 1, 1), ca.SX.zeros(n_masses - 1, 1))
    g[n_masses] = 1 / ms[0]
    return ControlAffineSystem(x, u, f, g, P, name=f"chain{n_masses}")


def _check_levels(system, bar, x0, u_of_t, t_final=2.0, rel=2e-6):
    r = bar.r
    alphas_f = []
    s = ca.SX.sym("s")
    for a in bar.alphas:
        alphas_f.append(ca.Function("a", [s], [a(s)]))
    lv = ca.Function("lv", [system.x, system.p], [bar.beta, bar.a, bar.b])
    pv = system.param_defaults
    rhs = system.function("rhs")

    sol = solve_ivp(
        lambda t, x: np.asarray(rhs(x, [u_of_t(t)], pv)).ravel(),
        (0.0, t_final),
        x0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )
    assert sol.success
    dt = 1e-4
    for t in np.linspace(0.2, t_final - 0.2, 7):
        beta_m = np.asarray(lv(sol.sol(t - dt), pv)[0]).ravel()
        beta_p = np.asarray(lv(sol.sol(t + dt), pv)[0]).ravel()
        beta, a, b = (np.asarray(v).ravel() for v in lv(sol.sol(t), pv))
        dbeta = (beta_p - beta_m) / (2 * dt)
        for i in range(1, r + 1):
            lhs = dbeta[i - 1] + float(alphas_f[i - 1](beta[i - 1]))
            rhs_val = beta[i] if i < r else float(a[0] + b @ np.atleast_1d(u_of_t(t)))
            scale = 1 + abs(rhs_val) + abs(dbeta[i - 1])
            assert abs(lhs - rhs_val) <= rel * scale, (t, i, lhs, rhs_val)


def test_triple_integrator_r3():
    sysm = triple_integrator()
    x = sysm.x
    h = 2.0 - x[0] - 0.1 * x[0] ** 2  # nonlinear in the state, depends on x1 only
    bar = HOCBF(sysm, h, [linear(2.0), quadratic(0.7), sqrt(1.5)])
    assert bar.r == 3
    _check_levels(sysm, bar, np.array([0.1, 0.3, -0.2]), lambda t: np.sin(3 * t))


@pytest.mark.parametrize("n_masses", [2])
def test_spring_chain_r4(n_masses):
    sysm = spring_chain(n_masses)
    h = 1.5 - sysm.x[n_masses - 1]  # position of the last mass
    cubic = custom(lambda s: s + 0.2 * s**3, name="cubic")
    bar = HOCBF(sysm, h, [linear(1.0), cubic, quadratic(0.5), linear(3.0)])
    assert bar.r == 2 * n_masses == 4
    _check_levels(sysm, bar, np.array([0.3, -0.1, 0.2, 0.4]), lambda t: 0.5 * np.cos(2 * t) + 0.2)


def test_relative_degree_detection_scales_with_chain_length():
    for n_masses, expected in ((1, 2), (3, 6)):
        sysm = spring_chain(n_masses)
        assert sysm.relative_degree(sysm.x[n_masses - 1]) == expected
    chain = spring_chain(3)
    assert chain.relative_degree(chain.x[0]) == 2  # measured at the driven mass
    tri = triple_integrator()
    # L_g L_f h = -0.2 x2 vanishes only on x2 = 0: relative degree 2 (x2 = 0 is singular)
    assert tri.relative_degree(tri.x[0] + 0.1 * tri.x[1] ** 2) == 2
