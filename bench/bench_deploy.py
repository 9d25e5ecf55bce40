"""Per-step cost of a deployed controller: the standalone C library (gpsafe.deploy.export_c) beside
the Python call ``u = safe(x, u_ref)`` and the C++ episode's policy, on the README cart.

Filters: ``hocbf`` (README "A first filter") and ``gp-hocbf`` with GPs of N = 50 and N = 400
points (the embedded posterior is O(N²) per step: the triangular solve with the factor).  The C
side is a generated ``main`` that runs the README loop (explicit Euler on the nominal model) and
times every ``gpsafe_<name>_step`` with ``clock_gettime`` (median and p99 over all steps of all
repeats); the Python side times ``safe(state, u_ref)`` in the same loop; the C++ episode's per
step is its wall time over its steps (a CVODE plant step included).  Run
``python bench/bench_deploy.py`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.deploy import deployment, export_c
from gpsafe.learning import GaussianProcess
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant

TIMING_MAIN = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "gpsafe_NAME.h"
#define casadi_real double
#define casadi_int long long int
int gpsafe_NAME_model(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
static int cmp(const void* a, const void* b) { double d = *(const double*)a - *(const double*)b; return (d > 0) - (d < 0); }
int main(void) {
  const int steps = STEPS, repeats = REPEATS;
  double* ns = malloc(sizeof(double) * steps * repeats);
  void* work = malloc(gpsafe_NAME_work_size());
  double u_ref[1] = {2.0}, u[1], xdot[2], mw[64];
  casadi_int miw[64];
  int status, k, r, n = 0;
  for (r = 0; r < repeats; ++r) {
    double x[2] = {0.0, 0.0};
    gpsafe_NAME_init(work);
    for (k = 0; k < steps; ++k) {
      struct timespec a, b;
      const double* arg[2] = {x, u};
      double* res[1] = {xdot};
      clock_gettime(CLOCK_MONOTONIC, &a);
      if (gpsafe_NAME_step(x, u_ref, k * 0.01, u, &status, work)) return 2;
      clock_gettime(CLOCK_MONOTONIC, &b);
      ns[n++] = (b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec);
      gpsafe_NAME_model(arg, res, miw, mw, 0);
      x[0] += 0.01 * xdot[0];
      x[1] += 0.01 * xdot[1];
    }
  }
  qsort(ns, n, sizeof(double), cmp);
  printf("%.1f %.1f\n", ns[n / 2], ns[(int)(0.99 * (n - 1))]);
  return 0;
}
"""


def cart():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2)), x


def filters():
    sysm, x = cart()
    out = {"hocbf": safety_filter(sysm, h=5.0 - x[0], reference=lambda t, x: 2.0)}
    rng = np.random.default_rng(0)
    for n_pts in (50, 400):
        X = rng.uniform([-1.0, -3.0], [6.0, 3.0], size=(n_pts, 2))
        gp = GaussianProcess(length_scale=[2.0, 2.0], signal_std=1.0, noise_std=1e-2).fit(
            X, 0.1 * np.sin(X[:, 0])
        )
        out[f"gp-hocbf N={n_pts}"] = safety_filter(
            sysm, h=5.0 - x[0], method="gp-hocbf", psi=2.0, gp=gp, reference=lambda t, x: 2.0
        )
    return sysm, out


def c_step_ns(safe, name: str, steps: int, repeats: int) -> tuple[float, float]:
    cc = shutil.which("cc") or shutil.which("gcc")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        export_c(
            deployment(safe, name, reference="input"), d, example={"x0": [0, 0], "u_ref": [2.0], "steps": 1}
        )
        src = TIMING_MAIN.replace("NAME", name).replace("STEPS", str(steps)).replace("REPEATS", str(repeats))
        (d / "bench.c").write_text(src)
        files = [str(d / f) for f in ("bench.c", f"gpsafe_{name}.c", f"gpsafe_{name}_casadi.c")]
        subprocess.run(
            [cc, "-O2", "-DCASADI_SYMBOL_EXPORT=", f"-I{d}", *files, "-o", str(d / "b"), "-lm"], check=True
        )
        out = subprocess.run([str(d / "b")], capture_output=True, text=True, check=True).stdout.split()
    return float(out[0]), float(out[1])


def python_step_ns(safe, steps: int, repeats: int) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        safe.reset()
        state = [0.0, 0.0]
        for _ in range(steps):
            t0 = time.perf_counter_ns()
            u_safe = safe(state, u_ref=[2.0])
            times.append(time.perf_counter_ns() - t0)
            state = [state[0] + 0.01 * state[1], state[1] + 0.01 * u_safe[0]]
    a = np.sort(np.array(times, dtype=float))
    return float(np.median(a)), float(a[int(0.99 * (a.size - 1))])


def episode_step_ns(sysm, safe, steps: int) -> float:
    plant = NativePlant(sysm)
    args = safe.native_episode_args()
    run_native_episode(plant, t_final=0.01 * steps, dt=0.01, x0=[0.0, 0.0], **args)  # compile, warm
    res = run_native_episode(plant, t_final=0.01 * steps, dt=0.01, x0=[0.0, 0.0], **args)
    return res.seconds / steps * 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    steps, repeats = (600, 2) if args.quick else (600, 20)
    sysm, fs = filters()
    print(f"per-step cost, README cart, {steps} steps x {repeats} repeats (median / p99, µs)")
    print(f"{'filter':<16} {'C library':>16} {'Python safe()':>16} {'ratio':>7} {'C++ episode':>12}")
    for i, (label, safe) in enumerate(fs.items()):
        c_med, c_p99 = c_step_ns(safe, f"bench{i}", steps, repeats)
        p_med, p_p99 = python_step_ns(safe, steps, max(1, repeats // 4))
        e = episode_step_ns(sysm, safe, steps)
        print(
            f"{label:<16} {c_med / 1e3:7.2f} / {c_p99 / 1e3:6.2f} {p_med / 1e3:7.1f} / {p_p99 / 1e3:6.1f}"
            f" {p_med / c_med:6.0f}x {e / 1e3:11.2f}"
        )


if __name__ == "__main__":
    main()
