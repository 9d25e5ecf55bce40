"""Several barriers in one scene: the robot past two obstacles, along a wall, under a speed limit.

Five safety functions in one filter, each with its own relative degree (the discs and the
walls are position constraints, r = 2; the speed limit is r = 1) and, in the learned filter, its
own GP of the residual the unmodelled drift causes.  The nominal filter drives the *true* robot,
whose model misses a constant push ``dx4`` towards the ceiling: pressed against it, the robot
crosses it.  The closed-loop data of that run train one GP per barrier; the GP filter
(``gp-hocbf``) then drives the robot again.

    python examples/robot_scene.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe import safety_filter
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory
from gpsafe.sim import simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import robot_ch5

#: the scene: discs (centre, radius) on the way, the walls x1 <= WALL and x2 <= CEILING, the speed
#: limit; the goal lies in the corner beyond both walls, so the robot ends pressed against them
OBSTACLES = (((-1.0, 1.0), 1.0), ((1.5, 1.8), 0.6))
WALL, CEILING, SPEED = 3.0, 3.0, 1.5
START, GOAL = (-3.5, -1.0, 0.0, 0.0), (3.5, 3.5)


#: class-K gains per barrier: a faster rate for the r = 1 speed limit
ALPHAS = {"disc0": [1.0, 2.0], "disc1": [1.0, 2.0], "wall": [1.0, 2.0], "ceiling": [1.0, 2.0], "speed": 2.0}


def scene(system: Any) -> dict[str, Any]:
    """The four safety functions of the scene on ``system``'s state ``[x1, x2, x3, x4]``."""
    x = system.x
    h = {f"disc{i}": (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - r**2 for i, (c, r) in enumerate(OBSTACLES)}
    h["wall"] = WALL - x[0]
    h["ceiling"] = CEILING - x[1]
    h["speed"] = SPEED**2 - x[2] ** 2 - x[3] ** 2
    return h


def reference(u_max: float) -> Any:
    """PD feedback to the goal, clipped to the input box (generic arithmetic: compiled once)."""

    def u_ref(t: Any, x: Any) -> Any:
        pd = ca.vertcat(GOAL[0] - x[0] - 2.0 * x[2], GOAL[1] - x[1] - 2.0 * x[3])
        return ca.fmin(ca.fmax(pd, -u_max), u_max)

    return u_ref


def main(quick: bool = False, out: str | Path = "out/examples/robot_scene") -> dict[str, Any]:
    """Run the nominal and the learned filter; figures and a summary (min h per barrier)."""
    pm = robot_ch5()
    u_max = float(pm.nominal.u_bounds[0][1])
    h = scene(pm.nominal)
    t_final, dt = (8.0, 0.05) if quick else (15.0, 0.02)
    common = {"alphas": ALPHAS, "reference": reference(u_max)}
    plant = NativePlant(pm.true)

    nominal = safety_filter(pm.nominal, h, "hocbf", **common)
    runs = {"hocbf": simulate(plant, nominal, t_final, dt, x0=START, progress=False)}

    # one GP per barrier, from the nominal run's data (the residual of each barrier's last level)
    gps = {}
    for name, bar in nominal.barriers.items():
        data = residuals_from_trajectory(runs["hocbf"], ResidualTarget(bar), stop_at_violation=False)
        gp = GaussianProcess(length_scale=[2.0] * 4, signal_std=2.0, noise_std=1e-2)
        gps[name] = gp.fit(data.X, data.y, optimize=not quick)  # quick: the hyperparameters as set
    learned = safety_filter(pm.nominal, h, "gp-hocbf", gp=gps, psi=1.0, **common)
    runs["gp-hocbf"] = simulate(plant, learned, t_final, dt, x0=START, progress=False)

    summary = {m: {n: tr.min_beta()[f"diag.{n}.beta_0"] for n in h} for m, tr in runs.items()}
    final = {m: float(np.hypot(*(tr.x[-1, :2] - GOAL))) for m, tr in runs.items()}
    out = Path(out)
    figures = _figures(runs, out)
    filters = {"hocbf": nominal, "gp-hocbf": learned}
    return {"min_h": summary, "goal_distance": final, "figures": figures, "runs": runs, "filters": filters}


def draw_scene(ax: Any, runs: dict[str, Any], title: str) -> None:
    """The robots' paths with the discs, the walls and the goal."""
    from gpsafe.sim.plot import draw_paths

    draw_paths(ax, runs, obstacles=OBSTACLES, targets=[GOAL], title=title, legend=8)
    ax.axvline(WALL, color="grey", lw=3)
    ax.axhline(CEILING, color="grey", lw=3)


def _figures(runs: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gpsafe.sim.plot import draw_levels, save_figure

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    draw_scene(ax[0], runs, "paths (true robot)")
    draw_levels(ax[1], runs, "diag.ceiling.beta_0", ylabel="ceiling h", xlabel="t [s]", title="the ceiling")
    fig.tight_layout()
    paths = save_figure(fig, out / "robot_scene", formats=("png",))
    plt.close(fig)
    return paths


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="out/examples/robot_scene")
    args = parser.parse_args()
    res = main(args.quick, args.out)
    for method, mins in res["min_h"].items():
        print(
            method,
            {k: round(v, 4) for k, v in mins.items()},
            "goal distance",
            round(res["goal_distance"][method], 3),
        )
    print(*res["figures"], sep="\n")
