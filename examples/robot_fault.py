"""An actuator fault in the middle of a run: the robot with and without the fault-tolerant filter.

The scene of ``robot_scene.py`` (two discs, a wall, a ceiling, a speed limit; the goal beyond the
wall and the ceiling), on a robot whose model is right — the true robot with its drift
uncertainty set to zero — so that the fault is the only difference.  At ``t = 3 s`` the second
actuator develops a bias of ``+1.5`` (``u_F = u + Δu``, pushing up), detected at once.  The
nominal filter (``hocbf``) does not know the bias and lets the robot through the ceiling;
``ft-hocbf`` with the bias bound ``Δu_F^max = 1.5`` subtracts ``‖b‖ Δu_F^max`` from each barrier row
from the detection time on and keeps every barrier — at a price the path shows: the margins of
every barrier (large where ``‖b‖`` is, near the discs) hold the robot back from the goal.

    python examples/robot_fault.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from robot_scene import ALPHAS, CEILING, START, draw_scene, reference, scene

from gpsafe import safety_filter
from gpsafe.faults import ActuatorFault
from gpsafe.sim import simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import robot_ch5

ONSET, BIAS = 3.0, 1.5


def main(quick: bool = False, out: str | Path = "out/examples/robot_fault") -> dict[str, Any]:
    """Both filters under the same fault; the smallest h of each barrier before and after the onset."""
    pm = robot_ch5()
    model = pm.nominal
    h = scene(model)
    common = {"alphas": ALPHAS, "reference": reference(float(model.u_bounds[0][1]))}
    filters = {
        "hocbf": safety_filter(model, h, "hocbf", **common),
        "ft-hocbf": safety_filter(model, h, "ft-hocbf", du_max=BIAS, fault_time=ONSET, **common),
    }
    fault = ActuatorFault(onset=ONSET, bias=BIAS, inputs=["u2"], name="bias on u2")
    t_final, dt = (6.0, 0.05) if quick else (12.0, 0.01)
    plant = NativePlant(pm.true, params={"dx3": 0.0, "dx4": 0.0})  # the model is right
    runs = {
        name: simulate(plant, flt, t_final, dt, x0=START, faults=fault, progress=False)
        for name, flt in filters.items()
    }
    before, after = {}, {}
    for name, tr in runs.items():
        pre = tr.t < ONSET
        before[name] = {b: float(np.nanmin(tr[f"diag.{b}.beta_0"][pre])) for b in h}
        after[name] = {b: float(np.nanmin(tr[f"diag.{b}.beta_0"][~pre])) for b in h}  # last row: NaN
    return {"before": before, "after": after, "runs": runs, "figures": _figures(runs, Path(out))}


def _figures(runs: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gpsafe.sim.plot import save_figure

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    draw_scene(ax[0], runs, "paths")
    for name, tr in runs.items():
        ax[1].plot(tr.t, tr["diag.ceiling.beta_0"], label=name)
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].axvline(ONSET, color="r", ls="--", lw=1, label=f"bias fault ({BIAS:+g} on u2)")
    ax[1].set(
        xlabel="t [s]", ylabel=f"ceiling h = {CEILING:g} − x2", title=f"the ceiling (fault at {ONSET:g} s)"
    )
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    paths = save_figure(fig, out / "robot_fault", formats=("png",))
    plt.close(fig)
    return paths


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="out/examples/robot_fault")
    args = parser.parse_args()
    res = main(args.quick, args.out)
    for name in res["after"]:
        print(name, "min h before the fault", res["before"][name], "after", res["after"][name])
    print(*res["figures"], sep="\n")
