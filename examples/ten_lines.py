"""Your own plant and barrier in ten lines: a cart that must not pass a wall, driven by a reference
that pushes at full throttle; ``u = safe(x, u_ref)`` keeps ``h(x) = 5 − position ≥ 0``.

    python examples/ten_lines.py
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from gpsafe import ControlAffineSystem, safety_filter


def main(quick: bool = False) -> dict[str, Any]:
    """Run the cart for 6 s (quick: 3 s) at 10 ms; the smallest h along the way and the final state."""
    # ---- the ten lines --------------------------------------------------------------------------
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")  # x = [position, velocity], u = acceleration
    cart = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))
    safe = safety_filter(cart, h=5.0 - x[0])  # relative degree 2, detected
    state, dt = np.array([0.0, 0.0]), 0.01
    h_min = np.inf
    for _ in range(300 if quick else 600):
        u_safe = safe(state, u_ref=[2.0])  # the input closest to the reference that keeps h >= 0
        state = state + dt * np.array([state[1], u_safe[0]])  # your simulator / your plant
        h_min = min(h_min, safe.h(state)["h"])
    # ---------------------------------------------------------------------------------------------
    return {"h_min": h_min, "state": state, "relative_degree": safe.barriers["h"].r, "filter": safe}


if __name__ == "__main__":
    res = main()
    print(f"relative degree {res['relative_degree']}, min h = {res['h_min']:.4f}, final state {res['state']}")
