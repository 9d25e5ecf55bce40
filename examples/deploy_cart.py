"""Deploy the README cart's filter: a controller FMU and a standalone C library, each checked
against the Python loop it came from.

1. The filter (``safety_filter``, h = 5 - position, full throttle towards the wall) is exported as
   an FMI 2.0 Co-Simulation FMU, the cart as a plant FMU; fmpy co-simulates the two
   (``gpsafe.deploy.cosimulate``) and the trajectory is compared with ``simulate`` on the plant FMU.
2. The same filter is exported as C (``gpsafe_cart_step``), built with the generated Makefile and
   the example ``main.c`` run: its inputs are compared with the README loop in Python.

Run ``python examples/deploy_cart.py`` (writes to ``out/deploy_cart/``); docs/deploy.md.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.deploy import cosimulate, export_c, export_controller_fmu
from gpsafe.fmu import FMUPlant, export_fmu
from gpsafe.sim import simulate


def main(out: str | Path = "out/deploy_cart", t_final: float = 6.0, dt: float = 0.01) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    cart = ControlAffineSystem(
        x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2), state_names=("p", "v"), name="cart"
    )
    safe = safety_filter(cart, h=5.0 - x[0], reference=lambda t, x: 2.0)  # full throttle

    # 1. FMUs: plant + controller, co-simulated by fmpy, against gpsafe's own loop
    plant_fmu = export_fmu(cart, out / "cart.fmu")
    ctrl_fmu = export_controller_fmu(safe, out / "cart_filter.fmu", name="cart")
    co = cosimulate(plant_fmu, ctrl_fmu, t_final, dt, x0=[0.0, 0.0])
    plant = FMUPlant(plant_fmu, inputs=["u1"], states=["p", "v"], mode="CS")
    try:
        traj = simulate(plant, safe, t_final, dt, x0=[0.0, 0.0], progress=False)
    finally:
        plant.close()
    X = np.column_stack([traj["x.p"], traj["x.v"]])
    fmu_gap = float(np.abs(co["x"] - X).max())

    # 2. standalone C: the README loop (explicit Euler, u_ref = 2) in C and in Python
    steps = round(t_final / dt)
    lib = export_c(
        safe,
        out / "c",
        name="cart",
        reference="input",
        example={"x0": [0, 0], "u_ref": [2.0], "dt": dt, "steps": steps},
    )
    subprocess.run(["make", "-s", "-C", str(lib), "example"], check=True)
    lines = subprocess.run(
        [str(lib / "example")], capture_output=True, text=True, check=True
    ).stdout.splitlines()
    c_u = np.array([float(ln.split()[3]) for ln in lines[:-1]])
    state, py_u = [0.0, 0.0], []
    for _ in range(steps):
        u_safe = safe(state, u_ref=[2.0])
        py_u.append(float(u_safe[0]))
        state = [state[0] + dt * state[1], state[1] + dt * u_safe[0]]
    c_gap = float(np.abs(c_u - np.array(py_u)).max())

    print(f"controller FMU + plant FMU (fmpy) vs simulate(): max |dx| = {fmu_gap:.2e}")
    print(f"C library (make example) vs Python loop:         max |du| = {c_gap:.2e}")
    print(
        f"closest to the wall: {5.0 - co['x'][:, 0].max():.4f} m (FMU loop), {5.0 - state[0]:.4f} m (C/Python)"
    )
    return {
        "fmu_gap": fmu_gap,
        "c_gap": c_gap,
        "cosim": co,
        "trajectory": traj,
        "c_u": c_u,
        "py_u": np.array(py_u),
    }


if __name__ == "__main__":
    main(*(sys.argv[1:2]))
