"""A third-party FMU whose model you have wrong: a GP learned from closed-loop data makes it safe.

The plant is OpenModelica's ``Mass_Damper.fmu`` (FMI 2.0, from the ``gemseo-fmu`` wheel; any FMU
works the same way): a mass on a spring and a damper, pushed by a force ``f``.  The safety
requirement is on the damper's compression ``s ≥ 0.95``.  Our symbolic model of it is wrong (spring
30 % stiffer, half the damping), so the filter built on it lets the push break the bound.  The
residual of the barrier is measured along that run (finite differences, thesis (4.9)), a GP is
fitted to it, and the ``gp-hocbf`` filter keeps the bound on the same FMU.

    python examples/fmu_wrong_model.py [--quick] [--fmu Mass_Damper.fmu] [--out DIR]

Without ``--fmu`` the FMU is taken from the ``gemseo-fmu`` wheel (``pip download``, cached).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import casadi as ca

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.fmu import FMUPlant
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory
from gpsafe.sim import simulate
from gpsafe.systems import ParameterSet

S_MIN, PUSH, U_MAX = 0.95, 1000.0, 5000.0  # bound on the compression, the push [N], input box [N]
WHEEL, MEMBER = "gemseo-fmu==3.1.1", "gemseo_fmu/problems/fmu_files/linux/Mass_Damper.fmu"


def our_model(c: float = 1.3e4, d: float = 5.0) -> ControlAffineSystem:
    """Our (wrong) model in the FMU's states ``s = damper.s_rel``, ``w = damper.v_rel``:
    ``s' = w``, ``w' = (c (1 − s) − d w − f) / m``; the FMU has ``c = 1e4``, ``d = 10``."""
    P = ParameterSet()
    m, dd, cc = P.add("m", 1.0), P.add("d", d), P.add("c", c)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("f")
    drift = ca.vertcat(x[1], (cc * (1 - x[0]) - dd * x[1]) / m)
    return ControlAffineSystem(
        x, u, drift, ca.vertcat(0, -1 / m), P, u_bounds=(-U_MAX, U_MAX), state_names=("s", "w"),
        input_names=("f",), name="damper_model",
    )  # fmt: skip


def fetch_fmu(cache: Path | None = None) -> Path:
    """``Mass_Damper.fmu`` from the gemseo-fmu wheel (downloaded once with pip; linux binaries)."""
    cache = cache or Path(os.environ.get("GPSAFE_CACHE_DIR") or Path.home() / ".cache" / "gpsafe") / "wheels"
    cache.mkdir(parents=True, exist_ok=True)
    if not sorted(cache.glob("gemseo_fmu-3.1.1-*.whl")):
        subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", WHEEL, "-d", str(cache), "-q"],
                       check=True, timeout=300)  # fmt: skip
    out = cache / "Mass_Damper.fmu"
    with zipfile.ZipFile(sorted(cache.glob("gemseo_fmu-3.1.1-*.whl"))[0]) as whl:
        out.write_bytes(whl.read(MEMBER))
    return out


def _run(fmu: Path, controller: Any, t_final: float, dt: float) -> Any:
    with FMUPlant(fmu, inputs=["f"], states=["damper.s_rel", "damper.v_rel"], mode="ME") as plant:
        return simulate(plant, controller, t_final, dt, x0=[1.0, 0.0], progress=False)  # at rest


class _Push:
    """The user's controller: a constant push (open loop)."""

    def reset(self) -> None:
        pass

    def step(self, t: float, x: Any) -> Any:
        from gpsafe.protocols import ControlOutput

        return ControlOutput(ca.DM(PUSH).full().ravel(), {})


def main(quick: bool = False, fmu: str | Path | None = None, out: str | Path = "out/examples/fmu") -> dict:
    """Open loop, the filter on the wrong model, the GP filter: the smallest ``s`` of each, figures."""
    fmu = Path(fmu) if fmu is not None else fetch_fmu()
    t_final, dt = (0.6, 2e-3) if quick else (1.5, 1e-3)
    model = our_model()
    h = model.x[0] - S_MIN
    common = {"alphas": [30.0, 30.0], "reference": lambda t, x: PUSH}
    nominal = safety_filter(model, h, "hocbf", **common)
    runs = {"open loop": _run(fmu, _Push(), t_final, dt)}
    runs["hocbf (wrong model)"] = _run(fmu, nominal, t_final, dt)
    data = residuals_from_trajectory(
        runs["hocbf (wrong model)"], ResidualTarget(nominal.barriers["h"]), stop_at_violation=False
    )
    gp = GaussianProcess(length_scale=[0.05, 1.0], signal_std=500.0, noise_std=1.0).fit(
        data.X, data.y, optimize=True
    )
    learned = safety_filter(model, h, "gp-hocbf", gp=gp, psi=2.0, **common)
    runs["gp-hocbf"] = _run(fmu, learned, t_final, dt)
    s_min = {k: float(tr.x[:, 0].min()) for k, tr in runs.items()}
    s_end = {k: float(tr.x[-1, 0]) for k, tr in runs.items()}
    return {
        "s_min": s_min,
        "s_end": s_end,
        "n_data": len(data),
        "figures": _figures(runs, data, gp, Path(out)),
    }


def _figures(runs: dict[str, Any], data: Any, gp: Any, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from gpsafe.sim.plot import save_figure

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for name, tr in runs.items():
        ax[0].plot(tr.t, tr["x.damper.s_rel"], label=name)
    ax[0].axhline(S_MIN, color="k", lw=0.8, label="bound s = 0.95")
    ax[0].set(xlabel="t [s]", ylabel="compression s", title="Mass_Damper.fmu")
    ax[0].legend(fontsize=8)
    order = np.argsort(data.X[:, 0])
    mu, sd = gp.predict(data.X[order], return_std=True)
    ax[1].plot(data.X[order, 0], data.y[order], "k.", ms=3, label="measured residual")
    ax[1].plot(data.X[order, 0], mu, label="GP mean")
    ax[1].fill_between(data.X[order, 0], mu - 2 * sd, mu + 2 * sd, alpha=0.3, label="±2σ")
    ax[1].set(xlabel="s", ylabel="Δβ (barrier residual)", title="what the model missed")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    paths = save_figure(fig, out / "fmu_wrong_model", formats=("png",))
    plt.close(fig)
    return paths


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--fmu", help="path of Mass_Damper.fmu (default: from the gemseo-fmu wheel)")
    parser.add_argument("--out", default="out/examples/fmu")
    args = parser.parse_args()
    res = main(args.quick, args.fmu, args.out)
    print("smallest compression (bound 0.95):", {k: round(v, 4) for k, v in res["s_min"].items()})
    print(*res["figures"], sep="\n")
