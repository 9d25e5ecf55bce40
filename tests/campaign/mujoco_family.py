"""A scenario family whose true plant is a MuJoCo model: its episode is the Python loop
(``simulate``), as a MuJoCo plant cannot run in the C++ episode. For tests/campaign/test_campaign_mujoco.py."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.campaign.families import Family, GroupData, register_family, row_metrics
from gpsafe.sim import MuJoCoPlant, simulate

WALL = 1.0
XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body><joint name="p" type="slide" axis="1 0 0" damping="0.2"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1" contype="0" conaffinity="0"/></body>
  </worldbody>
  <actuator><motor name="force" joint="p" ctrllimited="true" ctrlrange="-2 2"/></actuator>
</mujoco>
"""


class MuJoCoWallFamily(Family):
    """``tmj-wall``: a MuJoCo cart pushed towards a wall at 1 m; method ``hocbf`` filters the push
    with a (right-enough) nominal model, ``push`` does not. A seed draws the start position."""

    name = "tmj"
    scenarios: ClassVar = {"tmj-wall": ("cart", False)}
    labels: ClassVar = {"hocbf": "HOCBF", "push": "no filter"}
    seed_text = "the start position, uniform in [-0.5, 0] m"

    def setup(self, plant: str, options: Any) -> Any:
        x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
        model = ControlAffineSystem(
            x, u, f=ca.vertcat(x[1], -0.2 * x[1]), g=ca.vertcat(0, 1), u_bounds=(-2, 2), name="cart"
        )
        return {"model": model, "h": WALL - x[0]}

    def collect(self, setup: Any, options: Any, seed: int) -> GroupData:
        rng = np.random.default_rng([seed, 27])
        return GroupData(gps={}, n_train=0, x0=np.array([rng.uniform(-0.5, 0.0), 0.0]), onset=math.nan)

    def episode(
        self, setup: Any, method: str, faulted: bool, data: GroupData, options: Any
    ) -> tuple[Any, float]:
        push = lambda t, x: 2.0  # noqa: E731
        if method == "hocbf":
            ctrl = safety_filter(setup["model"], h=setup["h"], alphas=[1.0, 2.0], reference=push)
        else:
            ctrl = safety_filter(setup["model"], h=setup["h"] + 100.0, reference=push)  # never active
        t0 = time.perf_counter()
        traj = simulate(
            MuJoCoPlant(XML, control_period=0.02),
            ctrl,
            3.0,
            0.02,
            x0=data.x0,
            monitors={"h": lambda x: WALL - x[0]},
            progress=False,
        )
        return traj, time.perf_counter() - t0

    def metrics(self, traj: Any, setup: Any, options: Any) -> dict[str, Any]:
        return row_metrics(traj, "true.h", {"min_h_true": float(np.nanmin(traj["true.h"]))})


FAMILY = register_family(MuJoCoWallFamily())
