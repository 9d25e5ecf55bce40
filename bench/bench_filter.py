"""Safety-filter benchmark: gpsafe.control.SafetyFilter vs cvxpy (DPP; Clarabel, ECOS), raw Clarabel
and CasADi+Ipopt on the same random QPs (one CBF row + box, m = 2) and SOCPs (one cone + box, m = 2).

Per-call wall time from Python (median, p95) and the ratio to this filter; ``max|Δu|`` is the
largest difference to this filter's answer over the instances.  Run: ``python bench/bench_filter.py``.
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
    stats = {"not_optimal": 0}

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


def bench(kind: str, n: int, repeat: int, slow_n: int) -> list[tuple[str, float, float, float, str]]:
    data = instances(kind, n)
    contenders = [
        ("gpsafe SafetyFilter (qrqp, compiled)", gpsafe_solver(kind, "qrqp"), n),
        ("gpsafe SafetyFilter (ipopt backend)", gpsafe_solver(kind, "ipopt"), slow_n),
        ("cvxpy DPP + Clarabel", cvxpy_solver(kind, "CLARABEL"), slow_n),
        ("cvxpy DPP + ECOS", cvxpy_solver(kind, "ECOS"), slow_n),
        ("Clarabel raw API", clarabel_solver(kind), slow_n),
        ("CasADi nlpsol + Ipopt", ipopt_solver(kind), slow_n),
    ]
    rows, base, ref = [], None, None
    for label, (setup, run, stats), count in contenders:

        def call(d, setup=setup, run=run):
            return run(d)

        times, sols = [], []
        for d in data[:count]:
            setup(d)
            t, s = timeit(call, [d], repeat if count == n else 1)
            times.append(t)
            sols.extend(s)
        t = np.concatenate(times)
        med, p95 = np.median(t) * 1e6, np.percentile(t, 95) * 1e6
        if base is None:
            base, ref = med, sols
        err = max(float(np.abs(s - r).max()) for s, r in zip(sols, ref, strict=False))
        note = f"not optimal: {stats['not_optimal']}" if "not_optimal" in stats else ""
        rows.append((label, med, p95, med / base, f"{err:.1e}", note))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=300, help="instances for this filter")
    ap.add_argument("--slow-n", type=int, default=100, help="instances for the slower contenders")
    ap.add_argument("--repeat", type=int, default=20, help="timed repeats per instance for this filter")
    args = ap.parse_args()
    for kind, target in (("qp", 15.0), ("socp", 25.0)):
        rows = bench(kind, args.n, args.repeat, args.slow_n)
        print(f"\n{kind.upper()} (m = {M_U}); target from Python: median <= {target:.0f} us")
        print(f"| {'solver':40s} | median [us] | p95 [us] | × this filter | max abs du | note |")
        print(f"|{'-' * 42}|-------------|----------|---------------|------------|------|")
        for label, med, p95, ratio, err, note in rows:
            print(f"| {label:40s} | {med:11.1f} | {p95:8.1f} | {ratio:13.1f} | {err:>10s} | {note} |")
        cvx = min(r[1] for r in rows if r[0].startswith("cvxpy"))
        print(f"speed-up vs fastest cvxpy: {cvx / rows[0][1]:.0f}×; target met: {rows[0][1] <= target}")


if __name__ == "__main__":
    main()
