"""Cost of one evaluation of all barrier/CLF terms for the mobile robot (2 barriers + 1 CLF).

Terms: obstacle HOCBF (r = 2; beta_0, beta_1, a, b[2], S, L_f^2 h, L_f beta_1), speed-limit CBF
(r = 1; same set) and a CLF (V, L_f V, L_g V[2], xi) — 20 numbers.  Compared side by side:

* gpsafe ``CompiledTerms`` fast path (CasADi ``FunctionBuffer`` on preallocated numpy arrays);
* the same compiled Function called the ordinary ways (``F(z)``, ``F(z).full()``, 2-input ``F(x, p)``);
* sympy: the same terms derived in sympy and ``lambdify``-ed to numpy (``cse=True``);
* hand-written numpy/float code.

All variants are checked to agree before timing.  Each call is timed individually with
``perf_counter_ns`` (timer overhead subtracted); median and p95 are printed with ratios to the
gpsafe fast path.  Target: <= 10 us median for the gpsafe call.

Run: ``PYTHONPATH=python python bench/bench_terms.py [--calls N]``.
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np
import sympy as sp

from gpsafe.barriers import CLF, HOCBF, compile_terms, linear
from gpsafe.systems import robot_ch6

TARGET_US = 10.0
K1, K2, KS, KV, VMAX2 = 1.0, 2.0, 1.0, 1.0, 4.0


def build_gpsafe():
    pm = robot_ch6()
    x = pm.nominal.x
    obs = HOCBF(
        pm.nominal, pm.safety["obstacle"], [linear(K1), linear(K2)], params=pm.objective_params, name="obs"
    )
    spd = HOCBF(pm.nominal, VMAX2 - x[2] ** 2 - x[3] ** 2, linear(KS), name="speed")
    V = CLF(pm.nominal, x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2 + x[0] * x[2] + x[1] * x[3], KV)
    return pm, compile_terms(pm.nominal, [obs, spd], V)


def build_sympy(order: list[str]):
    """The same terms derived independently in sympy; returns f(z) -> list of 20 floats."""
    x1, x2, x3, x4, m, cx, cy, R = sp.symbols("x1 x2 x3 x4 m cx cy R")
    X = sp.Matrix([x1, x2, x3, x4])
    f = sp.Matrix([x3, x4, 0, 0])
    g = sp.Matrix([[0, 0], [0, 0], [1 / m, 0], [0, 1 / m]])

    def lf(h):
        return (sp.Matrix([h]).jacobian(X) * f)[0]

    def lg(h):
        return list(sp.Matrix([h]).jacobian(X) * g)

    terms: dict[str, list] = {}
    h = (x1 - cx) ** 2 + (x2 - cy) ** 2 - R**2
    b1 = lf(h) + K1 * h
    terms["obs.beta"] = [h, b1]
    terms["obs.a"] = [lf(b1) + K2 * b1]
    terms["obs.b"] = lg(lf(h))
    terms["obs.S"] = [lf(K1 * h)]
    terms["obs.Lfr_h"] = [lf(lf(h))]
    terms["obs.Lf_beta"] = [lf(b1)]
    hs = VMAX2 - x3**2 - x4**2
    terms["speed.beta"] = [hs]
    terms["speed.a"] = [lf(hs) + KS * hs]
    terms["speed.b"] = lg(hs)
    terms["speed.S"] = [sp.Integer(0)]
    terms["speed.Lfr_h"] = [lf(hs)]
    terms["speed.Lf_beta"] = [lf(hs)]
    V = x1**2 + x2**2 + x3**2 + x4**2 + x1 * x3 + x2 * x4
    terms["V.V"] = [V]
    terms["V.LfV"] = [lf(V)]
    terms["V.LgV"] = lg(V)
    terms["V.xi"] = [KV * V]
    flat = [e for k in order for e in terms[k]]
    return sp.lambdify([[x1, x2, x3, x4, m, cx, cy, R]], flat, modules="numpy", cse=True)


def hand_numpy(z: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Hand-derived terms in plain float arithmetic, written into ``out``."""
    x1, x2, x3, x4, m, cx, cy, R = z.tolist()
    dx, dy = x1 - cx, x2 - cy
    h = dx * dx + dy * dy - R * R
    lfh = 2 * dx * x3 + 2 * dy * x4
    lf2h = 2 * x3 * x3 + 2 * x4 * x4
    b1 = lfh + K1 * h
    lfb1 = lf2h + K1 * lfh
    hs = VMAX2 - x3 * x3 - x4 * x4
    V = x1 * x1 + x2 * x2 + x3 * x3 + x4 * x4 + x1 * x3 + x2 * x4
    out[:] = (
        h, b1, lfb1 + K2 * b1, 2 * dx / m, 2 * dy / m, K1 * lfh, lf2h, lfb1,
        hs, KS * hs, -2 * x3 / m, -2 * x4 / m, 0.0, 0.0, 0.0,
        V, (2 * x1 + x3) * x3 + (2 * x2 + x4) * x4, (2 * x3 + x1) / m, (2 * x4 + x2) / m, KV * V,
    )  # fmt: skip
    return out


def time_calls(fn, calls: int, overhead_ns: float) -> np.ndarray:
    for _ in range(min(1000, calls)):
        fn()
    t = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn()
        t[i] = clock() - t0
    return np.maximum(t - overhead_ns, 0.0) / 1e3  # microseconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()

    pm, ct = build_gpsafe()
    order = list(ct.layout)
    lam = build_sympy(order)
    z = ct.pack(pm.x0 + np.array([0.2, -0.1, 0.3, -0.4]))
    x = z[: ct.n_x].copy()
    ct.z[:] = z
    hand_out = np.empty(ct.n_out)

    # 1) agreement
    ref = ct(x).copy()
    np.testing.assert_allclose(np.asarray(lam(z), dtype=float), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(hand_numpy(z, hand_out), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(ct.packed(z)).ravel(), ref, rtol=1e-14)

    xpart, ppart = ca.SX.sym("x", ct.n_x), ca.SX.sym("p", z.size - ct.n_x)
    two_in = ca.Function("two_in", [xpart, ppart], [ct.packed(ca.vertcat(xpart, ppart))])
    p = z[ct.n_x :].copy()
    np.testing.assert_allclose(np.asarray(two_in(x, p)).ravel(), ref, rtol=1e-14)

    clock = time.perf_counter_ns
    oh = np.median([-(clock() - clock()) for _ in range(20000)])

    variants = [
        ("gpsafe ct(x)  [FunctionBuffer, x copied in]", lambda: ct(x)),
        ("gpsafe ct.trigger()  [z filled by caller]", ct.trigger),
        ("casadi F(z) -> DM", lambda: ct.packed(z)),
        ("casadi F(z).full() -> ndarray", lambda: ct.packed(z).full()),
        ("casadi F.call([z])", lambda: ct.packed.call([z])),
        ("casadi F(x, p)  [2 numpy inputs]", lambda: two_in(x, p)),
        ("casadi function(z)  [20 named outputs]", lambda: ct.function(z)),
        ("sympy lambdify(cse) -> list", lambda: lam(z)),
        ("hand-written float/numpy", lambda: hand_numpy(z, hand_out)),
    ]
    results = []
    for name, fn in variants:
        t = time_calls(fn, args.calls, oh)
        results.append((name, float(np.median(t)), float(np.percentile(t, 95))))
    base = results[0][1]
    print(f"robot (2 barriers + CLF, {ct.n_out} outputs, packed input of {z.size}), {args.calls} calls each")
    print(f"{'variant':48s} {'median us':>10s} {'p95 us':>9s} {'x gpsafe':>9s}")
    for name, med, p95 in results:
        print(f"{name:48s} {med:10.2f} {p95:9.2f} {med / base:9.2f}")
    fastest = min(results, key=lambda r: r[1])
    print(f"fastest: {fastest[0]} ({fastest[1]:.2f} us)")
    if base <= TARGET_US:
        print(f"target <= {TARGET_US:.0f} us median: MET ({base:.2f} us)")
    else:
        print(
            f"target <= {TARGET_US:.0f} us median: MISSED by {base - TARGET_US:.2f} us ({base / TARGET_US:.2f}x)"
        )


if __name__ == "__main__":
    main()
