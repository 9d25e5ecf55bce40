"""GP latency: gpsafe vs scikit-learn vs a numpy/scipy Cholesky implementation, in one run.

For N training points in d = 4 dimensions it measures
  * predict: posterior mean + std at one query point, called from Python;
  * add: absorbing one new training point (gpsafe: O(N^2) Cholesky append; scikit-learn: refit;
    scipy: refactor from scratch, and a row append written with solve_triangular);
and prints median / p95 latencies, the ratios to gpsafe, and whether the targets of the
foundation issue hold at N = 500 (predict >= 8x faster than scikit-learn, add >= 200x faster
than scikit-learn's refit).

    python bench/bench_gp.py [--sizes 100 500 2000] [--budget 1.0]
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import numpy as np
import scipy
import scipy.linalg as sla
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF
from sklearn.gaussian_process.kernels import ConstantKernel as C

import gpsafe
from gpsafe.learning import GaussianProcess

D = 4
ELL = np.array([0.9, 1.1, 1.3, 0.7])
SF, SN = 1.2, 0.1


def timeit(fn: Callable[[], object], budget: float, min_runs: int = 5, max_runs: int = 5000) -> np.ndarray:
    """Latencies in microseconds of repeated calls, within a time budget in seconds."""
    fn()  # warm-up
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max_runs and (len(times) < min_runs or time.perf_counter() - start < budget):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return np.asarray(times) * 1e6


def se(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    diff = (A[:, None, :] - B[None, :, :]) / ELL
    return SF**2 * np.exp(-0.5 * np.sum(diff**2, axis=-1))


class ScipyGP:
    """The textbook GP (Rasmussen & Williams Alg. 2.1) with numpy/scipy, L kept for appends."""

    def __init__(self, X: np.ndarray, y: np.ndarray) -> None:
        self.X, self.y = X, y
        self.L = sla.cholesky(se(X, X) + SN**2 * np.eye(len(X)), lower=True)
        self.alpha = sla.cho_solve((self.L, True), y)

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = se(self.X, x)
        v = sla.solve_triangular(self.L, k, lower=True)
        return k.T @ self.alpha, np.sqrt(np.maximum(SF**2 - np.sum(v * v, axis=0), 0.0))

    def append(self, x: np.ndarray, y: float) -> None:
        k = se(self.X, x[None, :])[:, 0]
        ell = sla.solve_triangular(self.L, k, lower=True)
        n = len(self.X)
        L = np.zeros((n + 1, n + 1))
        L[:n, :n] = self.L
        L[n, :n] = ell
        L[n, n] = np.sqrt(SF**2 + SN**2 - ell @ ell)
        self.L, self.X, self.y = L, np.vstack([self.X, x]), np.append(self.y, y)
        self.alpha = sla.cho_solve((self.L, True), self.y)


def measure(n: int, rng: np.random.Generator, budget: float) -> dict:
    """Every implementation at one training-set size N."""
    X = rng.uniform(-3, 3, size=(n + 1, D))
    y = np.sin(X).sum(axis=1) + SN * rng.normal(size=n + 1)
    Xn, yn, x_new, y_new = X[:n], y[:n], X[n], y[n]
    xq = rng.uniform(-3, 3, size=(1, D))

    ours = GaussianProcess(length_scale=ELL, signal_std=SF, noise_std=SN).fit(Xn, yn)
    kernel = C(SF**2, "fixed") * RBF(ELL, "fixed")
    skl = GaussianProcessRegressor(kernel, alpha=SN**2, optimizer=None).fit(Xn, yn)
    ref = ScipyGP(Xn, yn)
    m0, s0 = ours.predict(xq, return_std=True)
    m1, s1 = skl.predict(xq, return_std=True)
    assert abs(m0[0] - m1[0]) < 1e-8 and abs(s0[0] - s1[0]) < 1e-8, "implementations disagree"

    res: dict = {"N": n}
    res["predict gpsafe"] = timeit(lambda: ours.predict(xq, return_std=True), budget)
    res["predict sklearn"] = timeit(lambda: skl.predict(xq, return_std=True), budget)
    res["predict scipy"] = timeit(lambda: ref.predict(xq), budget)

    add_times = []  # each add is undone (untimed) so N stays fixed
    for _ in range(int(min(2000, max(20, 2e4 / n)))):
        t0 = time.perf_counter()
        ours.add(x_new, y_new)
        add_times.append(time.perf_counter() - t0)
        ours.remove(-1)
    res["add gpsafe"] = np.asarray(add_times) * 1e6
    res["add sklearn (refit)"] = timeit(lambda: skl.fit(X, y), budget, min_runs=3, max_runs=200)
    res["add scipy (refactor)"] = timeit(lambda: ScipyGP(X, y), budget, min_runs=3, max_runs=200)

    def scipy_append() -> None:
        g = ScipyGP.__new__(ScipyGP)
        g.X, g.y, g.L, g.alpha = ref.X, ref.y, ref.L, ref.alpha
        g.append(x_new, y_new)

    res["add scipy (append)"] = timeit(scipy_append, budget, min_runs=3, max_runs=500)
    return res


def run(sizes: list[int], budget: float) -> list[dict]:
    rng = np.random.default_rng(0)
    return [measure(n, rng, budget) for n in sizes]


def report(rows: list[dict]) -> bool:
    print(
        f"gpsafe {gpsafe.__version__}, scikit-learn {sklearn.__version__}, scipy {scipy.__version__}, "
        f"numpy {np.__version__}, Python {platform.python_version()}, {platform.machine()}"
    )
    print("\n| N | operation | implementation | median µs | p95 µs | × slower than gpsafe |")
    print("|---|---|---|---|---|---|")
    ok = True
    for res in rows:
        for op in ("predict", "add"):
            base = np.median(res[f"{op} gpsafe"])
            for key in [k for k in res if isinstance(k, str) and k.startswith(op)]:
                t = res[key]
                impl = key[len(op) + 1 :]
                ratio = np.median(t) / base
                print(
                    f"| {res['N']} | {op} | {impl} | {np.median(t):.1f} | {np.percentile(t, 95):.1f} | "
                    f"{ratio:.1f} |"
                )
        if res["N"] == 500:
            r_pred = np.median(res["predict sklearn"]) / np.median(res["predict gpsafe"])
            r_add = np.median(res["add sklearn (refit)"]) / np.median(res["add gpsafe"])
            ok = r_pred >= 8 and r_add >= 200
            print(
                f"\ntargets at N=500: predict {r_pred:.1f}x faster than scikit-learn (target >= 8x): "
                f"{'met' if r_pred >= 8 else 'MISSED'}; add {r_add:.0f}x faster than its refit (target >= 200x): "
                f"{'met' if r_add >= 200 else 'MISSED'}"
            )
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 500, 2000])
    parser.add_argument("--budget", type=float, default=1.0, help="seconds of repeated calls per measurement")
    args = parser.parse_args()
    report(run(args.sizes, args.budget))


if __name__ == "__main__":
    main()
