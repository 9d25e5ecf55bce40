"""An actuator fault in the middle of a run: the robot with and without the fault-tolerant filter.

The robot drives to a goal beyond a ceiling (``x2 ≤ 3``), past a disc and along a wall.  At
``t = 3 s`` its second actuator develops a bias of ``+1.5`` (``u_F = u + Δu``, pushing up); the fault
is detected at once.  The nominal filter (``hocbf``) does not know the bias and lets the robot cross
the ceiling; ``ft-hocbf`` with the bias bound ``Δu_F^max = 1.5`` subtracts ``‖b‖ Δu_F^max`` from each
barrier row from the detection time on, and keeps every barrier.  The plant is the nominal model
itself, so the fault is the only difference between the robot and its model.

    python examples/robot_fault.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe import safety_filter
from gpsafe.faults import ActuatorFault
from gpsafe.sim import simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import robot_ch5

DISC, CEILING, WALL = ((-1.0, 2.0), 0.5), 3.0, 3.5
START, GOAL = (-3.0, 1.5, 0.0, 0.0), (3.0, 4.0)
ONSET, BIAS = 3.0, 1.5


def main(quick: bool = False, out: str | Path = "out/examples/robot_fault") -> dict[str, Any]:
    """Both filters under the same fault; the smallest h of each barrier before and after the onset."""
    pm = robot_ch5()
    model, x = pm.nominal, pm.nominal.x
    u_max = float(model.u_bounds[0][1])
    (cx, cy), r = DISC
    h = {
        "disc": (x[0] - cx) ** 2 + (x[1] - cy) ** 2 - r**2,
        "ceiling": CEILING - x[1],
        "wall": WALL - x[0],
    }

    def u_ref(t: Any, x: Any) -> Any:  # PD to the goal, clipped to the box
        pd = ca.vertcat(GOAL[0] - x[0] - 2.0 * x[2], GOAL[1] - x[1] - 2.0 * x[3])
        return ca.fmin(ca.fmax(pd, -u_max), u_max)

    common = {"alphas": [1.0, 2.0], "reference": u_ref}
    filters = {
        "hocbf": safety_filter(model, h, "hocbf", **common),
        "ft-hocbf": safety_filter(model, h, "ft-hocbf", du_max=BIAS, fault_time=ONSET, **common),
    }
    fault = ActuatorFault(onset=ONSET, bias=BIAS, inputs=["u2"], name="bias on u2")
    t_final, dt = (6.0, 0.05) if quick else (10.0, 0.01)
    plant = NativePlant(model)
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

    from gpsafe.sim.plot import draw_paths, save_figure

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    draw_paths(ax[0], runs, obstacles=[DISC], targets=[GOAL], title="paths", legend=8)
    ax[0].axhline(CEILING, color="grey", lw=3)
    ax[0].axvline(WALL, color="grey", lw=3)
    for name, tr in runs.items():
        ax[1].plot(tr.t, tr["diag.ceiling.beta_0"], label=name)
    ax[1].axhline(0.0, color="k", lw=0.8)
    ax[1].axvline(ONSET, color="r", ls="--", lw=1, label=f"bias fault ({BIAS:+g} on u2)")
    ax[1].set(xlabel="t [s]", ylabel="ceiling h = 3 − x2", title="the ceiling")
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
