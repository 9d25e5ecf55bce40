"""Safety-filter benchmark: gpsafe.control.SafetyFilter vs cvxpy (DPP; Clarabel, ECOS), raw Clarabel
and CasADi+Ipopt on the same random QPs (one CBF row + box, m = 2) and SOCPs (one cone + box, m = 2).

Per-call wall time from Python (median, p95, p99, max — including any recovery) and the ratio to
this filter; ``max|Δu|`` is the largest difference to this filter's answer over the instances; the
recovery rate is the share of calls whose fast answer did not verify.  A last section replays the
filter programs of a Chapter 6 robot closed loop (``make("ft-egpbarrier-joint", ...)``: EGPBarrier,
joint bound, FT), twice: with the cone feasibility diagnostics in every solve (``cone_diagnostics=True``,
what the Chapter 6 class did by default before the issue-12 rewrite) and without them (the recipe's
default).  Run:
``python bench/bench_filter.py`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np
import scipy.sparse as sp

from gpsafe.control import ConeConstraint, LinearConstraint, SafetyFilter

M_U = 2


def instances(kind: str, n: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        uf = rng.uniform(-0.8, 0.8, M_U)
        d = {"u_ref": rng.uniform(-2.0, 2.0, M_U), "lb": -np.ones(M_U), "ub": np.ones(M_U)}
        b = rng.normal(size=M_U)
        if kind == "qp":
            d["a"] = np.array([rng.exponential(0.3) - b @ uf])
            d["b"] = b
        else:
            M = np.diag(rng.uniform(0.05, 1.0, M_U))
            d["M"], d["b"] = M, b
            d["a"] = np.array([np.linalg.norm(M @ uf) - b @ uf + rng.exponential(0.3)])
        out.append(d)
    return out


def timeit(fn, data, repeat: int) -> tuple[np.ndarray, list[np.ndarray]]:
    times, sols = [], []
    for d in data:
        u = None
        for _ in range(repeat):
            t0 = time.perf_counter()
            u = fn(d)
            times.append(time.perf_counter() - t0)
        sols.append(np.asarray(u, dtype=float).reshape(-1))
    return np.array(times), sols


def gpsafe_solver(kind: str, solver: str):
    blocks = [LinearConstraint("cbf")] if kind == "qp" else [ConeConstraint("soc")]
    f = SafetyFilter(M_U, blocks, (-1.0, 1.0), solver=solver)
    name = "cbf" if kind == "qp" else "soc"
    views = {k: f.view(k) for k in ("u_ref", "lb", "ub", f"{name}.a", f"{name}.b")}
    Mv = f.view("soc.M") if kind == "socp" else None
    stats = {"not_optimal": 0, "filter": f}

    def setup(d):
        views["u_ref"][:] = d["u_ref"]
        views[f"{name}.a"][:] = d["a"]
        views[f"{name}.b"][:] = d["b"]
        if Mv is not None:
            Mv[...] = d["M"]

    def run(d):
        r = f.solve()
        if r.status != "optimal":
            stats["not_optimal"] += 1
        return r.u

    return setup, run, stats


def cvxpy_solver(kind: str, solver: str):
    import cvxpy as cp

    u = cp.Variable(M_U)
    uref, a, b = cp.Parameter(M_U), cp.Parameter(), cp.Parameter(M_U)
    cons = [u >= -1, u <= 1]
    if kind == "qp":
        cons.append(a + b @ u >= 0)
    else:
        k = cp.Parameter(M_U, nonneg=True)
        cons.append(cp.norm(cp.multiply(k, u), 2) <= a + b @ u)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(u - uref)), cons)
    assert prob.is_dpp()

    def setup(d):
        uref.value, a.value, b.value = d["u_ref"], float(d["a"][0]), d["b"]
        if kind == "socp":
            k.value = np.diag(d["M"]).copy()

    def run(d):
        prob.solve(solver=solver)
        return u.value

    return setup, run, {}


def clarabel_solver(kind: str):
    import clarabel

    P = sp.csc_matrix(2.0 * np.eye(M_U))
    settings = clarabel.DefaultSettings()
    settings.verbose = False

    def run(d):
        q = -2.0 * d["u_ref"]
        # box: u <= 1, -u <= 1  (Ax + s = b, s >= 0)
        A = [np.eye(M_U), -np.eye(M_U)]
        bb = [d["ub"], -d["lb"]]
        cones = [clarabel.NonnegativeConeT(2 * M_U)]
        if kind == "qp":
            A.append(-d["b"][None])
            bb.append(d["a"])
            cones.append(clarabel.NonnegativeConeT(1))
        else:  # (a + bᵀu, M u) ∈ SOC  ⇔  s = [a + bᵀu; Mu] = b_s − A_s u
            A.append(np.vstack([-d["b"][None], -d["M"]]))
            bb.append(np.concatenate([d["a"], np.zeros(M_U)]))
            cones.append(clarabel.SecondOrderConeT(M_U + 1))
        solver = clarabel.DefaultSolver(
            P, q, sp.csc_matrix(np.vstack(A)), np.concatenate(bb), cones, settings
        )
        return np.array(solver.solve().x)

    return (lambda d: None), run, {}


def ipopt_solver(kind: str):
    u = ca.SX.sym("u", M_U)
    p = ca.SX.sym("p", 2 * M_U + 1 + (M_U if kind == "socp" else 0))
    uref, a, b = p[:M_U], p[M_U], p[M_U + 1 : 2 * M_U + 1]
    g = a + ca.dot(b, u)
    if kind == "socp":
        g -= ca.sqrt(ca.sumsqr(p[2 * M_U + 1 :] * u) + 1e-24)
    S = ca.nlpsol(
        "S",
        "ipopt",
        {"x": u, "p": p, "f": ca.sumsqr(u - uref), "g": g},
        {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"},
    )

    def run(d):
        pv = np.concatenate([d["u_ref"], d["a"], d["b"], np.diag(d["M"]) if kind == "socp" else []])
        return np.array(
            S(x0=np.clip(d["u_ref"], -1, 1), p=pv, lbx=-1, ubx=1, lbg=0, ubg=np.inf)["x"]
        ).reshape(-1)

    return (lambda d: None), run, {}


def bench(kind: str, n: int, repeat: int, slow_n: int) -> list[tuple]:
    data = instances(kind, n)
    contenders = [
        ("gpsafe SafetyFilter (ipm, compiled)", gpsafe_solver(kind, "ipm"), n),
        ("gpsafe SafetyFilter (ipopt backend)", gpsafe_solver(kind, "ipopt"), slow_n),
        ("cvxpy DPP + Clarabel", cvxpy_solver(kind, "CLARABEL"), slow_n),
        ("cvxpy DPP + ECOS", cvxpy_solver(kind, "ECOS"), slow_n),
        ("Clarabel raw API", clarabel_solver(kind), slow_n),
        ("CasADi nlpsol + Ipopt", ipopt_solver(kind), slow_n),
    ]
    rows, base, ref = [], None, None
    for label, (setup, run, stats), count in contenders:
        times, sols = [], []
        for d in data[:count]:
            setup(d)
            t, s = timeit(run, [d], repeat if count == n else 1)
            times.append(t)
            sols.extend(s)
        t = np.concatenate(times)
        q = np.percentile(t, [50, 95, 99]) * 1e6
        if base is None:
            base, ref = q[0], sols
        err = max(float(np.abs(s - r).max()) for s, r in zip(sols, ref, strict=False))
        note = ""
        if "filter" in stats:
            calls = len(t)
            note = f"not optimal: {stats['not_optimal']}; recovery {stats['filter'].recoveries / calls:.2%}"
        rows.append((label, q[0], q[1], q[2], t.max() * 1e6, q[0] / base, f"{err:.1e}", note))
    return rows


def robot_steps(quick: bool, cone_diagnostics: bool = True) -> tuple[np.ndarray, float, int]:
    """Filter programs of a Chapter 6 robot closed loop (EGPBarrier, joint bound, FT at 1.01 s),
    replayed through the same filter: per-call times and the recovery rate.  ``cone_diagnostics``:
    the filter evaluates Theorem 6.4.1 / Lemmas 6.4.2-6.4.3 in every solve."""
    from gpsafe.control import Goal, linear_feedback, make
    from gpsafe.learning import CompoundGP
    from gpsafe.sim import simulate
    from gpsafe.sim.native import NativePlant
    from gpsafe.systems import plants

    pm = plants.robot_ch6()
    rng = np.random.default_rng(1)
    X = rng.uniform(-3, 3, size=(40, 4))
    U = rng.uniform(-1, 1, size=(40, 2))
    y = 0.1 * X[:, 2] - 0.2 * X[:, 3] + 0.3 * U[:, 0] * X[:, 0] + 0.05 * rng.normal(size=40)
    gp = CompoundGP(n_inputs=2, f_length_scale=1.5, f_signal_std=0.5, g_length_scale=0.7, g_signal_std=1.3)
    gp.fit(X, U, y)
    K = 20.0 * np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    ctrl = make(
        "ft-egpbarrier-joint",
        pm.nominal,
        pm.safety["obstacle"],
        alphas=(1.0, 1.0),
        gp=gp,
        psi_f=1.9,
        psi_g=0.85,
        params=pm.objective_params,
        reference=linear_feedback(K),
        goal=Goal([0.0, 0.0], 0.2, K, states=[0, 1]),
        du_max=0.2,
        fault_time=1.01,
        cone_diagnostics=cone_diagnostics,
    )
    F = ctrl.filter
    F.retry_with_reference = False
    recorded = []
    solve = F.solve

    def record(*a, **k):
        recorded.append(F.p.copy())
        return solve(*a, **k)

    F.solve = record
    simulate(NativePlant(pm.true), ctrl, 2.0 if quick else 6.0, 0.02, x0=pm.x0, progress=False)
    F.solve = solve
    F.retry_with_reference = True
    F.recoveries = 0
    times = []
    for pv in recorded:
        F.p[:] = pv
        for _ in range(5):
            t0 = time.perf_counter()
            F.solve()
            times.append(time.perf_counter() - t0)
    return np.array(times) * 1e6, F.recoveries / len(times), len(recorded)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=300, help="instances for this filter")
    ap.add_argument("--slow-n", type=int, default=100, help="instances for the slower contenders")
    ap.add_argument("--repeat", type=int, default=20, help="timed repeats per instance for this filter")
    ap.add_argument("--quick", action="store_true", help="small counts (smoke run)")
    args = ap.parse_args()
    if args.quick:
        args.n, args.slow_n, args.repeat = 30, 5, 3
    for kind, target in (("qp", 15.0), ("socp", 25.0)):
        rows = bench(kind, args.n, args.repeat, args.slow_n)
        print(f"\n{kind.upper()} (m = {M_U}); target from Python: median <= {target:.0f} us, p99 <= 100 us")
        print(
            f"| {'solver':40s} | median [us] | p95 [us] | p99 [us] | max [us] | × this filter | max abs du | note |"
        )
        print(
            f"|{'-' * 42}|-------------|----------|----------|----------|---------------|------------|------|"
        )
        for label, med, p95, p99, mx, ratio, err, note in rows:
            print(
                f"| {label:40s} | {med:11.1f} | {p95:8.1f} | {p99:8.1f} | {mx:8.1f} | {ratio:13.1f} | {err:>10s} | {note} |"
            )
        cvx = min(r[1] for r in rows if r[0].startswith("cvxpy"))
        print(
            f"speed-up vs fastest cvxpy: {cvx / rows[0][1]:.0f}×; median target met: {rows[0][1] <= target}"
        )
    for diag in (True, False):
        t, rec, steps = robot_steps(args.quick, cone_diagnostics=diag)
        q = np.percentile(t, [50, 95, 99])
        what = "with" if diag else "without"
        print(
            f"\nRobot closed loop (EGPBarrier joint + FT, {steps} steps replayed ×5, {what} cone diagnostics), "
            "target recovery <= 0.5 %"
        )
        print("| median [us] | p95 [us] | p99 [us] | max [us] | recovery |")
        print("|-------------|----------|----------|----------|----------|")
        print(f"| {q[0]:11.1f} | {q[1]:8.1f} | {q[2]:8.1f} | {t.max():8.1f} | {rec:8.2%} |")


if __name__ == "__main__":
    main()
