"""A MuJoCo plant, a hand-written nominal model that gets its damping wrong, and a GP that learns the rest.

The true plant is a MuJoCo cart on a rail (written below as MJCF) with a wall at ``p = 1 m``:
joint damping 0.2 N s/m and dry friction 0.1 N.  The nominal model — the one the barrier is
derived from — is written by hand as a :class:`~gpsafe.ControlAffineSystem` and believes a damping
of 2 N s/m: it expects the rail to brake the cart ten times harder than it does.  Pushed at full
throttle towards the wall, the nominal HOCBF filter brakes too late and the MuJoCo cart hits the
wall.  A GP learns the residual of the barrier's last level from that one MuJoCo run (finite
differences of the measured states), and ``gp-hocbf`` keeps the cart off the wall.

    python examples/mujoco_residual.py [--quick]

The MuJoCo plant runs in the Python loop (:func:`gpsafe.sim.simulate`); it does not run in the C++
episode.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import casadi as ca
import numpy as np

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory
from gpsafe.sim import MuJoCoPlant, simulate

WALL = 1.0  # [m]
U_MAX = 2.0  # [N], the actuator's ctrlrange
MASS = 1.0  # [kg], right in the nominal model
TRUE_DAMPING, NOMINAL_DAMPING = 0.2, 2.0  # [N s/m]
FRICTION = 0.1  # [N], dry friction: not in the nominal model

CART_XML = f"""
<mujoco model="cart_and_wall">
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 1 0.1" contype="0" conaffinity="0"/>
    <geom name="wall" type="box" pos="{WALL + 0.1} 0 0.1" size="0.02 0.3 0.2" contype="0" conaffinity="0"/>
    <body name="cart" pos="0 0 0.1">
      <joint name="p" type="slide" axis="1 0 0" damping="{TRUE_DAMPING}" frictionloss="{FRICTION}"/>
      <geom type="box" size="0.1 0.08 0.05" mass="{MASS}" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="p" ctrllimited="true" ctrlrange="{-U_MAX} {U_MAX}"/>
  </actuator>
</mujoco>
"""


def nominal_model() -> tuple[ControlAffineSystem, ca.SX]:
    """The cart as the engineer wrote it: ``p' = v``, ``v' = (F - c v) / m`` with the wrong ``c``;
    and the safety function ``h = WALL - p`` (relative degree 2)."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    cart = ControlAffineSystem(
        x,
        u,
        f=ca.vertcat(x[1], -NOMINAL_DAMPING * x[1] / MASS),
        g=ca.vertcat(0, 1 / MASS),
        u_bounds=(-U_MAX, U_MAX),
        state_names=("p", "p_vel"),  # MuJoCoPlant's names: joint p and its velocity
        input_names=("force",),
        name="cart",
    )
    return cart, WALL - x[0]


def main(quick: bool = False) -> dict[str, Any]:
    """Nominal filter on MuJoCo, the GP of the residual from that run, the GP filter on MuJoCo."""
    t_final, dt = (6.0, 0.02) if quick else (10.0, 0.01)
    start = time.perf_counter()
    cart, h = nominal_model()
    plant = MuJoCoPlant(CART_XML, control_period=dt)
    assert plant.state_names == cart.state_names
    push = lambda t, x: U_MAX  # noqa: E731 - the reference: full throttle towards the wall
    alphas = [1.0, 2.0]
    nominal = safety_filter(cart, h=h, alphas=alphas, reference=push)
    run = simulate(plant, nominal, t_final, dt, x0=[0.0, 0.0], progress=False)
    h_nominal = float(np.min(WALL - run.x[:, 0]))

    data = residuals_from_trajectory(run, ResidualTarget(nominal.barriers["h"]), stop_at_violation=False)
    gp = GaussianProcess(length_scale=[2.0, 2.0], signal_std=0.5, noise_std=1e-3).fit(data.X, data.y)
    learned = safety_filter(cart, h=h, method="gp-hocbf", gp=gp, psi=1.2, alphas=alphas, reference=push)
    again = simulate(plant, learned, t_final, dt, x0=[0.0, 0.0], progress=False)
    h_learned = float(np.min(WALL - again.x[:, 0]))

    # what the GP learned: the residual at the measured points, against the nominal model's error
    mean, std = gp.predict(data.X, return_std=True)
    out = {
        "h_min": {"hocbf": h_nominal, "gp-hocbf": h_learned},
        "final_p": {"hocbf": float(run.x[-1, 0]), "gp-hocbf": float(again.x[-1, 0])},
        "gp_points": int(data.X.shape[0]),
        "residual_rms": float(np.sqrt(np.mean(data.y**2))),
        "gp_fit_rms": float(np.sqrt(np.mean((mean - data.y) ** 2))),
        "gp_std_max": float(np.max(std)),
        "physics_steps": int(plant.n_physics_steps),
        "seconds": time.perf_counter() - start,
    }
    return out


def _print(res: dict[str, Any]) -> None:
    print(
        "MuJoCo cart, wall at p = 1 m (h = 1 - p); nominal damping 2.0 N s/m, MuJoCo 0.2 + 0.1 N dry friction"
    )
    for name in ("hocbf", "gp-hocbf"):
        verdict = "hits the wall" if res["h_min"][name] < 0 else "stays off the wall"
        print(
            f"  {name:9s} min h = {res['h_min'][name]:+.4f} m, final p = {res['final_p'][name]:.4f} m: {verdict}"
        )
    print(
        f"  GP: {res['gp_points']} points from the nominal run; residual rms {res['residual_rms']:.3f}, "
        f"fit rms {res['gp_fit_rms']:.2e}, max std {res['gp_std_max']:.2e}"
    )
    print(f"  {res['physics_steps']} MuJoCo steps, {res['seconds']:.1f} s in all")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter run, coarser control period")
    _print(main(parser.parse_args().quick))
