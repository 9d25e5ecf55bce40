"""Scale benchmark (issue 26): the safety filter with k barrier rows and m inputs, side by side with
what a robotics user would otherwise pick on the same programs.

Programs: ``min ‖u − u_ref‖²`` s.t. ``a_i + b_iᵀu ≥ 0`` (i < k), ``−1 ≤ u ≤ 1`` — rows through a
feasible point, 70 % of them near it (active or nearly), 30 % far (implied by the box), of sizes
1e-3..1e3.  Contenders, each on the same instances:

* ``gpsafe`` — :class:`gpsafe.control.SafetyFilter` ``solve()`` from Python (verified status),
  compiled C (programs of many rows are MX graphs generated as loops, so their C does not grow with
  the rows); above ``k·m = --compile-max`` (default: none) the in-process data/verification around
  the same compiled conic solver (``compile=False``);
* ``cvxpy+Clarabel`` — a DPP-parametrised cvxpy problem (``prob.solve(solver="CLARABEL")``);
* ``OSQP`` — set up once, ``update(q, l, u, Ax)`` and warm-started ``solve()`` per call
  (``eps_abs = eps_rel = 1e-9``, so its answers are comparable);
* ``Clarabel`` — the raw solver, one ``DefaultSolver`` per call (as cvxpy does underneath).

Per call: median (and p90) wall time from Python, and the ratio to gpsafe; ``max|Δu|`` of each
contender to gpsafe's answer.  Build: gpsafe's cold build (a fresh compile cache) and warm build
(cache hit), cvxpy's problem construction + first solve.  Then two closed loops through the front
door ``gpsafe.safety_filter``: a point robot (n = 4, m = 2) among k discs, and a 7-DOF-like arm
(n = 14, m = 7: double integrator in joint space) with 50 barriers; per ``safe(x, u_ref)`` call and
per ``safe.h(x)``; the build of that filter for k = 1 … 1000 discs written as k expressions and as
one :class:`gpsafe.BarrierFamily` (cold and cached, wall and CPU seconds).  First, the README's
ten-line cart (one barrier, m = 1): its compiled program alone, ``SafetyFilter.solve()``,
``safe(x, u_ref)`` and ``safe.h(x)`` along the README's loop (the README quotes these numbers).
cbfpy (JAX) is in the package index but needs jax/jaxlib; it is not installed
here, so it is not compared.

Run ``python bench/bench_scale.py`` (``--quick`` for a smoke run: k ≤ 50, fewer instances);
``--accuracy N`` instead judges N random k = 200, m = 2 programs (a third of them infeasible) and a
closed loop among 200 discs against the independent reference of the tests
(``tests/control/conic_reference.py``) and counts false ``optimal`` answers.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.sparse as sp

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.control import LinearConstraint, SafetyFilter


def instances(k: int, m: int, n: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
    """``n`` programs: ``B`` (k × m), ``a`` (k), ``u_ref`` (m)."""
    rng = np.random.default_rng([seed, k, m])
    out = []
    for _ in range(n):
        uf = rng.uniform(-0.5, 0.5, m)
        B = rng.normal(size=(k, m)) * 10.0 ** rng.uniform(-3, 3, (k, 1))
        near = rng.random(k) < 0.7
        margin = np.where(near, rng.exponential(0.3, k), rng.uniform(2.0, 20.0, k))
        a = -B @ uf + margin * np.abs(B).sum(axis=1)
        out.append({"B": B, "a": a, "u_ref": rng.uniform(-3.0, 3.0, m)})
    return out


def _stats(times: list[float]) -> tuple[float, float]:
    t = np.asarray(times) * 1e6
    return float(np.median(t)), float(np.percentile(t, 90))


def _timed(run, data, repeat: int) -> tuple[list[float], list[np.ndarray]]:
    times, sols = [], []
    for d in data:
        u = None
        for _ in range(repeat):
            t0 = time.perf_counter()
            u = run(d)
            times.append(time.perf_counter() - t0)
        sols.append(np.asarray(u, dtype=float).reshape(-1))
    return times, sols


@contextlib.contextmanager
def _cache(path: str | None):
    old = os.environ.get("GPSAFE_CACHE_DIR")
    if path is not None:
        os.environ["GPSAFE_CACHE_DIR"] = path
    try:
        yield
    finally:
        if path is not None:
            if old is None:
                os.environ.pop("GPSAFE_CACHE_DIR", None)
            else:
                os.environ["GPSAFE_CACHE_DIR"] = old


def gpsafe_filter(k: int, m: int, compile_max: int, cold_dir: str | None):
    """(filter, cold build s, warm build s); the cold build in a fresh cache directory."""
    comp = k * m <= compile_max
    rows = [LinearConstraint(f"r{i}") for i in range(k)]
    name = f"scale_{k}_{m}"
    with _cache(cold_dir):
        t0 = time.perf_counter()
        SafetyFilter(m, rows, (-1.0, 1.0), compile=comp, name=name)
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        f = SafetyFilter(m, rows, (-1.0, 1.0), compile=comp, name=name)
        warm = time.perf_counter() - t0
    av = [f.view(f"r{i}.a") for i in range(k)]
    bv = [f.view(f"r{i}.b") for i in range(k)]
    uref = f.view("u_ref")
    stats = {"not_optimal": 0}

    def run(d):
        uref[:] = d["u_ref"]
        for i in range(k):  # the views are the filter's parameter vector: no checks, no copies
            av[i][0] = d["a"][i]
            bv[i][:] = d["B"][i]
        r = f.solve()
        if r.status != "optimal":
            stats["not_optimal"] += 1
        return r.u

    return run, cold, warm, comp, stats


def cvxpy_problem(k: int, m: int):
    import cvxpy as cp

    t0 = time.perf_counter()
    u = cp.Variable(m)
    uref, a, B = cp.Parameter(m), cp.Parameter(k), cp.Parameter((k, m))
    prob = cp.Problem(cp.Minimize(cp.sum_squares(u - uref)), [a + B @ u >= 0, u >= -1, u <= 1])

    def run(d):
        uref.value, a.value, B.value = d["u_ref"], d["a"], d["B"]
        prob.solve(solver="CLARABEL")
        return u.value

    return run, t0


def osqp_problem(k: int, m: int, d0: dict):
    import osqp

    P = sp.csc_matrix(2.0 * np.eye(m))
    # A = [B; I] with a fixed pattern (every B entry stored, even an exact 0): per column j the k
    # entries of B[:, j] then the identity's 1 — the order of Ax in update()
    indptr = np.arange(m + 1) * (k + 1)
    indices = np.concatenate([np.r_[np.arange(k), k + j] for j in range(m)])

    def ax(B: np.ndarray) -> np.ndarray:
        return np.vstack([B, np.ones((1, m))]).T.reshape(-1)

    A = sp.csc_matrix((ax(d0["B"]), indices, indptr), shape=(k + m, m))
    inf = np.full(k, np.inf)
    prob = osqp.OSQP()
    prob.setup(
        P,
        -2.0 * d0["u_ref"],
        A,
        np.concatenate([-d0["a"], -np.ones(m)]),
        np.concatenate([inf, np.ones(m)]),
        verbose=False,
        eps_abs=1e-9,
        eps_rel=1e-9,
        max_iter=100000,
        warm_starting=True,
    )

    def run(d):
        prob.update(q=-2.0 * d["u_ref"], l=np.concatenate([-d["a"], -np.ones(m)]), Ax=ax(d["B"]))
        return prob.solve().x

    return run


def clarabel_problem(k: int, m: int):
    import clarabel

    P = sp.csc_matrix(2.0 * np.eye(m))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    cones = [clarabel.NonnegativeConeT(k + 2 * m)]

    def run(d):
        A = sp.csc_matrix(np.vstack([-d["B"], np.eye(m), -np.eye(m)]))
        b = np.concatenate([d["a"], np.ones(m), np.ones(m)])
        return np.array(clarabel.DefaultSolver(P, -2.0 * d["u_ref"], A, b, cones, settings).solve().x)

    return run


def table(ks: list[int], ms: list[int], n: int, repeat: int, compile_max: int) -> None:
    print("\n## per call (us, median / p90) and build (s), min ||u - u_ref||^2 s.t. k rows + box")
    hdr = (
        f"{'k':>5} {'m':>3} | {'gpsafe':>13} {'build cold/warm':>16} | {'cvxpy+Clarabel':>15} {'x':>6}"
        f" {'build':>6} | {'OSQP':>13} {'x':>6} | {'Clarabel':>13} {'x':>6} | {'max|du|':>8} {'not opt':>7}"
    )
    print(hdr)
    for m in ms:
        for k in ks:
            data = instances(k, m, n)
            with tempfile.TemporaryDirectory() as cold:
                run, cold_s, warm_s, comp, st = gpsafe_filter(k, m, compile_max, cold)
                tg, ug = _timed(run, data, repeat)
            g_med, g_p90 = _stats(tg)
            crun, t0 = cvxpy_problem(k, m)
            crun(data[0])
            c_build = time.perf_counter() - t0
            tc, uc = _timed(crun, data, max(1, repeat // 5))
            orun = osqp_problem(k, m, data[0])
            to, uo = _timed(orun, data, max(1, repeat // 5))
            tr, ur = _timed(clarabel_problem(k, m), data, max(1, repeat // 5))
            du = max(
                float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                for sols in (uc, uo, ur)
                for a, b in zip(ug, sols, strict=True)
            )
            c_med, c_p90 = _stats(tc)
            o_med, o_p90 = _stats(to)
            r_med, r_p90 = _stats(tr)
            tag = "" if comp else "*"
            print(
                f"{k:>5} {m:>3} | {g_med:>6.1f}/{g_p90:<6.1f} {cold_s:>7.1f}{tag:1}/{warm_s:<7.2f} |"
                f" {c_med:>7.0f}/{c_p90:<7.0f} {c_med / g_med:>5.1f}x {c_build:>6.2f} |"
                f" {o_med:>6.0f}/{o_p90:<6.0f} {o_med / g_med:>5.1f}x | {r_med:>6.0f}/{r_p90:<6.0f}"
                f" {r_med / g_med:>5.1f}x | {du:>8.1e} {st['not_optimal']:>7d}",
                flush=True,
            )
    print("  * in-process data/verification (compile=False) around the compiled conic solver")
    print("  max|du|: largest |u - u_gpsafe| over the contenders (OSQP at eps 1e-9)")


def _loop(safe, x0: np.ndarray, u_ref_of, steps: int, dt: float, m: int) -> dict:
    state = x0.copy()
    ts, th, statuses = [], [], {}
    nx = state.size
    for _ in range(steps):
        uref = u_ref_of(state)
        t0 = time.perf_counter()
        u = safe(state, uref)
        ts.append(time.perf_counter() - t0)
        statuses[str(safe.status)] = statuses.get(str(safe.status), 0) + 1
        state = state + dt * np.concatenate([state[nx // 2 :], u])
        t0 = time.perf_counter()
        h = safe.h(state)
        th.append(time.perf_counter() - t0)
    return {"call": _stats(ts), "h": _stats(th), "statuses": statuses, "hmin": min(h.values())}


def cart(calls: int) -> None:
    """The README's cart (one barrier, m = 1) along the README's own loop: the compiled program alone
    (data, solve, verification), ``SafetyFilter.solve()``, ``safe(x, u_ref)``, ``safe.h(x)``."""
    print("\n## README cart (one barrier, m = 1): per call, median / p90 us")
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    system = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))
    safe = safety_filter(system, h=5.0 - x[0])
    states, state = [], [0.0, 0.0]
    for _ in range(600):  # the README loop: full throttle towards the wall at 5
        states.append(list(state))
        u_safe = safe(state, u_ref=[2.0])
        state = [state[0] + 0.01 * state[1], state[1] + 0.01 * u_safe[0]]
    F = safe.controller.filter
    prog = F._fast[0]
    parts = {
        "compiled program (data, solve, verification)": lambda s: prog.arm(),
        "SafetyFilter.solve()": lambda s: F.solve(),
        "safe(x, u_ref)": lambda s: safe(s, u_ref=[2.0]),
        "safe.h(x)": lambda s: safe.h(s),
    }
    res = {}
    for name, fn in parts.items():
        ts = []
        for i in range(calls):
            s = states[i % 600]
            safe(s, u_ref=[2.0])  # the filter's parameters at this state
            t0 = time.perf_counter()
            fn(s)
            ts.append(time.perf_counter() - t0)
        res[name] = _stats(ts)
        print(f"{name:>46} | {res[name][0]:6.1f} / {res[name][1]:6.1f}", flush=True)
    ratio = res["safe(x, u_ref)"][0] / res["compiled program (data, solve, verification)"][0]
    print(f"safe(x, u_ref) / compiled program: {ratio:.2f}x (load {os.getloadavg()[0]:.1f})")


def robot(ks: list[int], steps: int) -> None:
    print("\n## point robot (n = 4, m = 2) among k discs through safety_filter (compiled)")
    print(f"{'k':>5} | {'build s':>8} | {'safe() us med/p90':>18} | {'safe.h() us':>12} | statuses")
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    system = ControlAffineSystem(
        x, u, f=ca.vertcat(x[2], x[3], 0, 0), g=ca.vertcat(ca.DM.zeros(2, 2), ca.DM.eye(2)), u_bounds=(-1, 1)
    )
    goal = np.array([10.0, 10.0])
    for k in ks:
        rng = np.random.default_rng(k)
        centres = rng.uniform(1.5, 8.5, (k, 2))
        hs = {f"o{i}": (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - 0.09 for i, c in enumerate(centres)}
        t0 = time.perf_counter()
        safe = safety_filter(system, h=hs, alphas=[1.0, 2.0], name=f"robot{k}")
        build = time.perf_counter() - t0
        r = _loop(safe, np.zeros(4), lambda s: np.clip(goal - s[:2] - 1.5 * s[2:], -1, 1), steps, 0.02, 2)
        print(
            f"{k:>5} | {build:>8.1f} | {r['call'][0]:>8.1f}/{r['call'][1]:<9.1f} | {r['h'][0]:>12.1f} | "
            f"{r['statuses']} (min h {r['hmin']:.3g})",
            flush=True,
        )


def _robot_system() -> ControlAffineSystem:
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    return ControlAffineSystem(
        x, u, f=ca.vertcat(x[2], x[3], 0, 0), g=ca.vertcat(ca.DM.zeros(2, 2), ca.DM.eye(2)), u_bounds=(-1, 1)
    )


def _disc(x, c):
    return (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - c[2] ** 2


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the C compiler): the build's own
    cost, which the machine's load does not inflate as it does the wall time."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def builds(ks: list[int], steps: int) -> None:
    """Build time of ``safety_filter`` for k discs, written as k expressions and as one
    :class:`~gpsafe.BarrierFamily`: cold (a fresh compile cache) and cached (the same filter built
    again in the same cache), wall and CPU seconds; then the per-call time of the family form and
    a move of every obstacle (``set_run_values``, no rebuild)."""
    from gpsafe import BarrierFamily

    print("\n## build of safety_filter, point robot among k discs: k expressions vs one BarrierFamily")
    print(
        f"{'k':>5} | {'expressions cold wall/cpu s':>27} {'cached s':>9} | {'family cold wall/cpu s':>23} "
        f"{'cached s':>9} | {'family safe() us':>16} {'move us':>8}"
    )
    system = _robot_system()
    goal = np.array([10.0, 10.0])
    for k in ks:
        rng = np.random.default_rng(k)
        data = np.column_stack([rng.uniform(1.5, 8.5, (k, 2)), np.full(k, 0.3)])
        forms = {
            "expressions": lambda data=data: {f"o{i}": _disc(system.x, c) for i, c in enumerate(data)},
            "family": lambda data=data: {"obstacle": BarrierFamily(_disc, data)},
        }
        row = {}
        for label, h in forms.items():
            with tempfile.TemporaryDirectory() as cold_dir, _cache(cold_dir):
                w0, c0 = time.perf_counter(), _cpu()
                safety_filter(system, h=h(), alphas=[1.0, 2.0], name=f"b{label}{k}")
                cold = (time.perf_counter() - w0, _cpu() - c0)
                w0 = time.perf_counter()
                safe = safety_filter(system, h=h(), alphas=[1.0, 2.0], name=f"b{label}{k}")
                row[label] = (cold, time.perf_counter() - w0, safe)
        safe = row["family"][2]
        r = _loop(safe, np.zeros(4), lambda s: np.clip(goal - s[:2] - 1.5 * s[2:], -1, 1), steps, 0.02, 2)
        moved = data + np.column_stack([rng.normal(0, 0.1, (k, 2)), np.zeros(k)])
        tm = []
        for _ in range(50):
            t0 = time.perf_counter()
            safe.set_run_values(obstacle=moved)
            tm.append(time.perf_counter() - t0)
        (ec, ew, _), (fc, fw, _) = row["expressions"], row["family"]
        print(
            f"{k:>5} | {ec[0]:>13.1f} / {ec[1]:<11.1f} {ew:>9.2f} | {fc[0]:>10.1f} / {fc[1]:<10.1f} {fw:>9.2f} | "
            f"{r['call'][0]:>16.1f} {np.median(tm) * 1e6:>8.1f}",
            flush=True,
        )


def arm(n_barriers: int, steps: int) -> None:
    """A 7-DOF-like arm as a double integrator in joint space: x = [q; q̇] (14), u = q̈ (7), with
    ``n_barriers`` spheres to keep out of in 3-joint subspaces (relative degree 2)."""
    print(f"\n## 7-DOF-like arm (n = 14, m = 7) with {n_barriers} barriers through safety_filter")
    nq = 7
    x, u = ca.SX.sym("x", 2 * nq), ca.SX.sym("u", nq)
    system = ControlAffineSystem(
        x,
        u,
        f=ca.vertcat(x[nq:], ca.DM.zeros(nq)),
        g=ca.vertcat(ca.DM.zeros(nq, nq), ca.DM.eye(nq)),
        u_bounds=(-2, 2),
    )
    rng = np.random.default_rng(7)
    hs = {}
    for i in range(n_barriers):
        j = rng.choice(nq, 3, replace=False)
        c = rng.uniform(-1.5, 1.5, 3)
        hs[f"b{i}"] = sum((x[int(jj)] - cc) ** 2 for jj, cc in zip(j, c, strict=True)) - 0.04
    t0 = time.perf_counter()
    safe = safety_filter(system, h=hs, alphas=[2.0, 4.0], name=f"arm{n_barriers}")
    build = time.perf_counter() - t0
    goal = rng.uniform(-1.5, 1.5, nq)
    x0 = np.concatenate([rng.uniform(-1.5, 1.5, nq), np.zeros(nq)])
    while min(safe.h(x0).values()) <= 0.0:
        x0[:nq] = rng.uniform(-1.5, 1.5, nq)
    r = _loop(safe, x0, lambda s: np.clip(4.0 * (goal - s[:nq]) - 4.0 * s[nq:], -2, 2), steps, 0.01, nq)
    print(
        f"build {build:.1f} s | safe() {r['call'][0]:.1f}/{r['call'][1]:.1f} us (median/p90) | "
        f"safe.h() {r['h'][0]:.1f} us | {r['statuses']} (min h {r['hmin']:.3g})"
    )


def accuracy(n: int, k: int = 200, m: int = 2, loop_steps: int = 1000) -> None:
    """False ``optimal`` answers on ``n`` random programs and along a closed loop, judged against
    the independent conic reference (Clarabel + KKT polish) with the tests' criteria."""
    tests = Path(__file__).resolve().parents[1] / "tests"
    sys.path[:0] = [str(tests / "control"), str(tests / "support")]
    from conic_reference import ReferenceFailure, conic_reference, input_scale, relative_violation
    from filter_families import T_TOL, U_TOL, VIOL_TOL

    def judge(f: SafetyFilter, res) -> list[str]:
        P = f.problem()
        try:
            ref = conic_reference(P)
        except ReferenceFailure:
            return ["reference failed"]
        viol = relative_violation(P, np.concatenate([res.u, res.slack]))
        fails = []
        if res.status == "optimal":
            if viol > VIOL_TOL or ref.t_star < -T_TOL:
                fails.append("false optimal")
            elif ref.status == "optimal" and np.abs(res.u - ref.u).max() > U_TOL * input_scale(P).max():
                fails.append("optimal, wrong u")
        elif ref.t_star >= T_TOL:
            fails.append("not optimal on a feasible program")
        return fails

    print(f"\n## accuracy: {n} random programs, k = {k}, m = {m} (in-process around the compiled solver)")
    f = SafetyFilter(m, [LinearConstraint(f"r{i}") for i in range(k)], (-1.0, 1.0), compile=False, name="acc")
    rng = np.random.default_rng(2026)
    counts: dict[str, int] = {}
    fails: dict[str, int] = {}
    t0 = time.perf_counter()
    for j in range(n):
        d = instances(k, m, 1, seed=j)[0]
        vals = {"u_ref": d["u_ref"], **{f"r{i}.a": d["a"][i] for i in range(k)}}
        vals.update({f"r{i}.b": d["B"][i] for i in range(k)})
        if j % 3 == 2:  # b·u ≥ 1 and −b·u ≥ 1: infeasible
            b = rng.normal(size=m)
            vals.update({"r0.a": -1.0, "r0.b": b, "r1.a": -1.0, "r1.b": -b})
        f.update(vals)
        res = f.solve()
        counts[str(res.status)] = counts.get(str(res.status), 0) + 1
        for msg in judge(f, res):
            fails[msg] = fails.get(msg, 0) + 1
    print(
        f"statuses {counts}; failures {fails or 'none'}; recoveries {f.recoveries}; {time.perf_counter() - t0:.0f} s"
    )

    print(f"\n## accuracy along a closed loop: point robot among {k} discs, {loop_steps} steps")
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    system = ControlAffineSystem(
        x, u, f=ca.vertcat(x[2], x[3], 0, 0), g=ca.vertcat(ca.DM.zeros(2, 2), ca.DM.eye(2)), u_bounds=(-1, 1)
    )
    centres = np.random.default_rng(k).uniform(1.5, 8.5, (k, 2))
    hs = {f"o{i}": (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - 0.09 for i, c in enumerate(centres)}
    safe = safety_filter(system, h=hs, alphas=[1.0, 2.0], name=f"robot{k}")
    F = safe.controller.filter
    state, counts, fails = np.zeros(4), {}, {}
    goals = [np.array([10.0, 10.0]), np.array([0.0, 10.0]), np.array([10.0, 0.0]), np.zeros(2)]
    for j in range(loop_steps):
        goal = goals[(j // 250) % len(goals)]
        safe(state, np.clip(goal - state[:2] - 1.5 * state[2:], -1, 1))
        res = F.solve()  # the same parameters again, as a FilterResult to judge
        counts[str(res.status)] = counts.get(str(res.status), 0) + 1
        for msg in judge(F, res):
            fails[msg] = fails.get(msg, 0) + 1
        state = state + 0.02 * np.concatenate([state[2:], res.u])
    print(f"statuses {counts}; failures {fails or 'none'}; min h {min(safe.h(state).values()):.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="k <= 50, fewer instances (smoke run)")
    ap.add_argument("--n", type=int, default=30, help="instances per (k, m)")
    ap.add_argument("--repeat", type=int, default=10, help="timed repeats per instance for gpsafe")
    ap.add_argument("--compile-max", type=int, default=10**9, help="largest k*m built as compiled C")
    ap.add_argument("--steps", type=int, default=500, help="closed-loop steps")
    ap.add_argument("--accuracy", type=int, default=0, help="judge N random k = 200 programs instead")
    ap.add_argument("--builds", type=str, default="", help="only the build table, at these k (e.g. 1,10,50)")
    ap.add_argument("--cart", action="store_true", help="only the README cart")
    args = ap.parse_args()
    if args.accuracy:
        accuracy(args.accuracy, loop_steps=args.accuracy)
        return
    if args.builds:
        builds([int(v) for v in args.builds.split(",")], 100 if args.quick else args.steps)
        return
    cart(1000 if args.quick else 5000)
    if args.cart:
        return
    ks = [1, 10, 50] if args.quick else [1, 10, 50, 200, 1000]
    ms = [2] if args.quick else [2, 7, 12]
    n = 5 if args.quick else args.n
    table(ks, ms, n, 3 if args.quick else args.repeat, args.compile_max)
    robot([1, 10, 50] if args.quick else [1, 10, 50, 200], 100 if args.quick else args.steps)
    builds([1, 10, 50] if args.quick else [1, 10, 50, 200, 1000], 100 if args.quick else args.steps)
    arm(10 if args.quick else 50, 100 if args.quick else args.steps)


if __name__ == "__main__":
    main()
