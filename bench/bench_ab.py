"""A/B of the conic solver and the front door against a git revision, in one process (issue 26).

Timings on a shared machine move with its load; two runs minutes apart do not compare.  This script
puts both sides in one process and alternates them in chunks, so both see the same load:

* the solver: the C of ``cpp/conic`` at ``--base`` (``git show``) against this tree's, each compiled
  into its own filter libraries (the instance source is chosen while the filter is built);
* the front door: ``BarrierFilter`` of ``python/gpsafe/control/methods/short_path.py`` at
  ``--base`` against this tree's, on the same controller (the base's class must run on this tree's
  controller: compare revisions whose controllers agree).

Programs: the README cart (one barrier, m = 1) along the README loop, the random m = 2 QP and SOCP
instances of ``bench_filter.py`` (``SafetyFilter.solve()``), and the point robot among k discs of
``bench_scale.py``.  Each row: the least chunk median (the closest the machine came to idle) and the
median over all calls, µs; before timing, both sides' answers are compared (max |Δu| printed).

    python bench/bench_ab.py --base main cart qp socp 50 200
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import gpsafe.control.program._codegen as codegen
import gpsafe.control.program.conic as conic
from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.control.methods import short_path as front_here

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


def _show(rev: str, path: str) -> str:
    out = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"git show {rev}:{path} failed: {out.stderr.strip()}")
    return out.stdout


def _sides(base: str) -> tuple[dict[str, str], dict[str, object]]:
    """The two solver sources and the two front-door modules."""
    core = _show(base, "cpp/conic/conic_ipm.c").replace(
        '#include "conic_ipm.h"', _show(base, "cpp/conic/conic_ipm.h"), 1
    )
    tmp = Path(tempfile.mkdtemp()) / "short_path_base.py"
    tmp.write_text(_show(base, "python/gpsafe/control/methods/short_path.py"))
    spec = importlib.util.spec_from_file_location("short_path_base", tmp)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["short_path_base"] = mod
    spec.loader.exec_module(mod)
    return {"base": core, "here": conic.ipm_core_source()}, {"base": mod, "here": front_here}


SOURCES: dict[str, str] = {}
FRONTS: dict[str, object] = {}


def _with_solver(side: str, build):
    """Build with the solver C of ``side``: the instance cache is emptied around it, and the
    programs' structural cache key carries the side's solver C (else the second side would load
    the first side's library)."""
    original, digest = conic.ipm_core_source, codegen._code_digest
    conic._INSTANCES.clear()
    conic.ipm_core_source = lambda: SOURCES[side]
    codegen._code_digest = lambda: digest() + hashlib.sha256(SOURCES[side].encode()).hexdigest()
    try:
        return build()
    finally:
        conic._INSTANCES.clear()
        conic.ipm_core_source, codegen._code_digest = original, digest


def _chunks(fns: dict, reps: int, nchunk: int) -> dict[str, tuple[float, float]]:
    res: dict[str, list] = {k: [] for k in fns}
    for _ in range(nchunk):
        for k, f in fns.items():
            ts = []
            for i in range(reps):
                t0 = time.perf_counter_ns()
                f(i)
                ts.append(time.perf_counter_ns() - t0)
            res[k].append(ts)
    return {
        k: (min(np.median(t) for t in v) / 1e3, float(np.median(np.concatenate(v))) / 1e3)
        for k, v in res.items()
    }


def _front_rows(label: str, safes: dict, calls, h_arg, reps: int, nchunk: int) -> dict:
    fns = {}
    for side, sf in safes.items():
        prog = sf.controller.filter._fast[0]
        fns[f"{label} compiled program, solver={side}"] = lambda i, prog=prog: prog.arm()
    fronts = {}
    for side, sf in safes.items():
        for fd in ("base", "here"):
            fronts[(fd, side)] = FRONTS[fd].BarrierFilter(sf.controller, sf.barriers)
    n = len(calls)
    for (fd, side), bf in fronts.items():
        fns[f"{label} safe(), front={fd} solver={side}"] = lambda i, bf=bf: bf(*calls[i % n])
    for fd in ("base", "here"):
        bf = fronts[(fd, "here")]
        fns[f"{label} safe.h(), front={fd}"] = lambda i, bf=bf: bf.h(h_arg(i % n))
    du = max(
        float(np.abs(fronts[("base", "base")](*c) - fronts[("here", "here")](*c)).max()) for c in calls[::3]
    )
    print(f"{label}: max |u_base - u_here| over {len(calls[::3])} states: {du:.2e}")
    return _chunks(fns, reps, nchunk)


def cart() -> dict:
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    system = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))
    safes = {
        s: _with_solver(s, lambda s=s: safety_filter(system, h=5.0 - x[0], name=f"cart_{s}")) for s in SOURCES
    }
    calls, state = [], [0.0, 0.0]
    for _ in range(600):
        calls.append((list(state), [2.0]))
        us = safes["here"](state, u_ref=[2.0])
        state = [state[0] + 0.01 * state[1], state[1] + 0.01 * us[0]]
    arrays = [np.array(c[0]) for c in calls]
    return _front_rows("cart", safes, calls, lambda i: arrays[i], 400, 12)


def small(kind: str, n: int = 200) -> dict:
    import bench_filter

    data = bench_filter.instances(kind, n)
    runs = {s: _with_solver(s, lambda: bench_filter.gpsafe_solver(kind, "ipm")) for s in SOURCES}
    du = 0.0
    for d in data:
        us = []
        for setup, run, _ in runs.values():
            setup(d)
            us.append(np.asarray(run(d)))
        du = max(du, float(np.abs(us[0] - us[1]).max()))
    bad = {s: r[2]["not_optimal"] for s, r in runs.items()}
    print(f"{kind}: max |u_base - u_here| over {n} instances: {du:.2e}; not optimal {bad}")
    fns = {}
    for side, (setup, run, _) in runs.items():

        def f(i, setup=setup, run=run):
            d = data[i % n]
            setup(d)
            return run(d)

        fns[f"{kind} SafetyFilter.solve(), solver={side}"] = f
    return _chunks(fns, n, 12)


def robot(k: int, steps: int = 300) -> dict:
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    system = ControlAffineSystem(
        x, u, f=ca.vertcat(x[2], x[3], 0, 0), g=ca.vertcat(ca.DM.zeros(2, 2), ca.DM.eye(2)), u_bounds=(-1, 1)
    )
    rng = np.random.default_rng(k)
    hs = {
        f"o{i}": (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - 0.09
        for i, c in enumerate(rng.uniform(1.5, 8.5, (k, 2)))
    }
    safes = {
        s: _with_solver(s, lambda s=s: safety_filter(system, h=hs, alphas=[1.0, 2.0], name=f"robot{k}_{s}"))
        for s in SOURCES
    }
    goal, state, calls = np.array([10.0, 10.0]), np.zeros(4), []
    for _ in range(steps):
        uref = np.clip(goal - state[:2] - 1.5 * state[2:], -1, 1)
        calls.append((state.copy(), uref))
        state = state + 0.02 * np.concatenate([state[2:], safes["here"](state, uref)])
    return _front_rows(f"{k} discs", safes, calls, lambda i: calls[i][0], 100, 8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="main", help="the git revision to compare against")
    ap.add_argument(
        "what", nargs="*", default=["cart", "qp", "socp", "200"], help="cart, qp, socp or a disc count"
    )
    args = ap.parse_args()
    src, fronts = _sides(args.base)
    SOURCES.update(src)
    FRONTS.update(fronts)
    for w in args.what:
        rows = cart() if w == "cart" else small(w) if w in ("qp", "socp") else robot(int(w))
        print(
            f"load {[round(v, 1) for v in os.getloadavg()]}: least chunk median / median over all calls, us"
        )
        for name, (lo, med) in rows.items():
            print(f"  {name:<52} {lo:9.2f} {med:9.2f}", flush=True)


if __name__ == "__main__":
    main()
