"""Bounded-cost online learning: cost per online step vs N, exact GP vs a budgeted one, and the
safety outcome of a long online run with both — in one run.

* **Cost per step** (one ``add`` + one ``predict`` of mean and std at a new point, from Python, d = 2):
  the exact GP at N points (built by ``fit`` with storage reserved, then 20 steps timed) against a
  GP with ``budget = B`` that has streamed N points (every step drops one and adds one). Also the
  first ``add`` after a ``fit`` against the following ones (the reallocation spike the headroom
  removes). (scikit-learn has no online add: absorbing a point is a refit, see bench_gp.py.)
* **Long online run**: Chapter 4's FT-GP-CLF-HOCBF-QP learning its barrier and CLF residuals
  online at every step of a long ACC run (the C++ episode), with exact GPs and with budgeted ones:
  minimum true barrier level, violations, per-step time, points kept.

    python bench/bench_gp_budget.py [--sizes 500 1000 2000 4000] [--stream 20000] [--budget 500] [--t-final 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gpsafe.learning import GaussianProcess

rng = np.random.default_rng(0)


def f(X: np.ndarray) -> np.ndarray:
    return np.sin(X[:, 0]) * np.cos(0.5 * X[:, 1])


def points(n: int) -> tuple[np.ndarray, np.ndarray]:
    X = rng.uniform(-20, 20, size=(n, 2))
    return X, f(X) + 0.05 * rng.normal(size=n)


def step_cost(gp: GaussianProcess, steps: int = 20) -> float:
    """Median CPU microseconds of one add + one predict (mean and std) at fresh points."""
    X, y = points(steps)
    out = []
    for k in range(steps):
        t = time.process_time()  # CPU time: the machine may be shared
        gp.add(X[k], y[k])
        gp.predict(X[k : k + 1] + 0.1, return_std=True)
        out.append(time.process_time() - t)
    return float(np.median(out) * 1e6)


def cost_table(sizes: list[int], stream: int, budget: int) -> None:
    kw = dict(length_scale=1.5, signal_std=1.0, noise_std=0.05)
    print(f"\n## cost per online step (add + predict), d = 2; budgeted GP: B = {budget}, policy nearest\n")
    print("| N | exact [us] | budgeted [us] | exact / budgeted |")
    print("|---|---|---|---|")
    # budgeted: stream once, time at the checkpoints
    checkpoints = sorted(set([*sizes, stream]))
    Xs, ys = points(stream)
    gb = GaussianProcess(**kw, budget=budget, budget_policy="nearest").fit(Xs[:budget], ys[:budget])
    at: dict[int, float] = {}
    done = budget
    for n in checkpoints:
        while done < n:
            gb.add(Xs[done], ys[done])
            done += 1
        at[n] = step_cost(gb)
    for n in checkpoints:
        exact = float("nan")
        if n in sizes:
            X, y = points(n)
            exact = step_cost(GaussianProcess(**kw).fit(X, y).reserve(n + 64))
        ratio = f"{exact / at[n]:.1f}x" if np.isfinite(exact) else "— (exact not run)"
        print(f"| {n} | {exact:.0f} | {at[n]:.0f} | {ratio} |")
    print(f"\n(budgeted GP after {stream} streamed points: {gb.n_train_} kept, {gb.n_evicted_} dropped)")
    # the first add after a fit: headroom reserved by fit, so no reallocation
    X, y = points(2001)
    g = GaussianProcess(**kw).fit(X[:2000], y[:2000])
    t = time.process_time()
    g.add(X[2000], y[2000])
    first = (time.process_time() - t) * 1e6
    t = time.process_time()
    g.add(X[1999] + 0.05, 0.0)
    second = (time.process_time() - t) * 1e6
    print(
        f"\nfirst add after fit at N = 2000: {first:.0f} us, the second {second:.0f} us (capacity {g.native.capacity})"
    )


def long_run(t_final: float, budget: int) -> None:
    import casadi as ca

    from gpsafe.control import make
    from gpsafe.sim.episode import run_native_episode
    from gpsafe.sim.native import NativePlant
    from gpsafe.systems import acc_ch4

    models = acc_ch4()
    dt = 0.05
    X0 = rng.uniform([10, 0], [30, 150], size=(12, 2))
    y0 = -(12 * X0[:, 0] - 2) / 1650 + 1e-3 * rng.normal(size=12)
    print(
        f"\n## long online run: FT-GP-CLF-HOCBF-QP (Chapter 4 ACC), {t_final:.0f} s at dt = {dt} s, learning every step\n"
    )
    print(
        "| GPs | points at the end (h, V) | dropped | min true h [m] | violation | infeasible steps | us per step |"
    )
    print("|---|---|---|---|---|---|---|")
    for label, b in (("exact", None), (f"budget {budget}", budget)):
        gp_h = GaussianProcess(length_scale=[5.0, 50.0], signal_std=0.02, noise_std=0.005, budget=b).fit(
            X0, y0
        )
        gp_V = GaussianProcess(length_scale=[5.0, 50.0], signal_std=0.5, noise_std=0.05, budget=b).fit(
            X0, 10 * y0
        )
        steps = round(t_final / dt)
        if b is None:
            gp_h.reserve(steps + 64)
            gp_V.reserve(steps + 64)
        ctrl = make(
            "ft-gp-clf-hocbf-qp",
            models,
            gp_h=gp_h,
            gp_V=gp_V,
            du_max=300.0,
            detection_time=1e300,
            online=True,
        )
        res = run_native_episode(
            NativePlant(models.true), t_final=t_final, dt=dt, x0=models.x0, **ctrl.native_episode_args()
        )
        traj = res.to_trajectory()
        pset = models.nominal.params.merged(models.objective_params)
        hfun = ca.Function("h", [models.nominal.x, pset.symbols], [models.safety["distance"]])
        hv = np.asarray(
            hfun.map(traj.x.shape[0])(traj.x.T, ca.repmat(ca.DM(pset.vector(None)), 1, traj.x.shape[0]))
        )
        infeasible = traj.infeasible_steps()
        print(
            f"| {label} | {gp_h.n_train_}, {gp_V.n_train_} | {gp_h.n_evicted_}, {gp_V.n_evicted_} | {hv.min():.3f} | "
            f"{'yes' if hv.min() < 0 else 'no'} | {infeasible} | {res.seconds / steps * 1e6:.0f} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 1000, 2000, 4000])
    ap.add_argument("--stream", type=int, default=20000)
    ap.add_argument("--budget", type=int, default=500)
    ap.add_argument("--t-final", type=float, default=300.0)
    args = ap.parse_args()
    cost_table(args.sizes, args.stream, args.budget)
    long_run(args.t_final, min(args.budget, 300))


if __name__ == "__main__":
    main()
