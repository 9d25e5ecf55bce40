"""Shared fixtures of the FMU tests: exported bundled plants and a tight scipy reference."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpsafe.cli import PLANTS, plant_model
from gpsafe.fmu import export_fmu

PLANT_NAMES = tuple(PLANTS)


@pytest.fixture(scope="session")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``exported(name, which="true", fault="none", cs_max_step=1e-3)`` -> path of the FMU (built once)."""
    root = tmp_path_factory.mktemp("fmus")
    cache: dict[tuple, Path] = {}

    def build(name: str, which: str = "true", fault: str = "none", cs_max_step: float = 1e-3) -> Path:
        key = (name, which, fault, cs_max_step)
        if key not in cache:
            system, x0, units = plant_model(name, which)
            out = root / f"{name}_{which}_{fault}_{cs_max_step:g}.fmu"
            cache[key] = export_fmu(system, out, x0=x0, fault=fault, units=units, cs_max_step=cs_max_step)
        return cache[key]

    return build


def input_sequence(system, steps: int, seed: int = 0) -> np.ndarray:
    """Piecewise-constant inputs inside the input bounds (±1 where unbounded)."""
    rng = np.random.default_rng(seed)
    lo, hi = system.u_bounds[:, 0].copy(), system.u_bounds[:, 1].copy()
    lo[~np.isfinite(lo)], hi[~np.isfinite(hi)] = -1.0, 1.0
    return rng.uniform(0.3 * lo, 0.3 * hi, size=(steps, system.m))


def reference(system, x0, us, dt, params=None, theta=None, bias=None) -> np.ndarray:
    """x at every step end of ``xdot = f + g (theta u + bias)`` with ZOH inputs (DOP853, tol 1e-12)."""
    theta = np.ones(system.m) if theta is None else np.asarray(theta, dtype=float)
    bias = np.zeros(system.m) if bias is None else np.asarray(bias, dtype=float)
    x = np.asarray(x0, dtype=float)
    out = []
    for u in us:
        ua = theta * u + bias
        sol = solve_ivp(
            lambda t, x, ua=ua: system.xdot(x, ua, params),
            (0.0, dt),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
        )
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)
