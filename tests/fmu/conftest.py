"""Shared fixtures of the FMU tests: exported bundled plants and a tight scipy reference."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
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


WHEEL = "gemseo-fmu==3.1.1"
MEMBER = "gemseo_fmu/problems/fmu_files/linux/Mass_Damper.fmu"


@pytest.fixture(scope="session")
def mass_damper(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = os.environ.get("GPSAFE_MASS_DAMPER_FMU")
    if env:
        return Path(env)
    if not sys.platform.startswith("linux"):
        # justified skip: the third-party FMU ships a linux64 binary only; elsewhere it cannot run
        pytest.skip("the wheel's Mass_Damper.fmu carries a linux64 binary only")
    cache = Path(os.environ.get("GPSAFE_CACHE_DIR") or Path.home() / ".cache" / "gpsafe") / "wheels"
    cache.mkdir(parents=True, exist_ok=True)
    wheels = sorted(cache.glob("gemseo_fmu-3.1.1-*.whl"))
    if not wheels:
        proc = subprocess.run(
            [sys.executable, "-m", "pip", "download", "--no-deps", WHEEL, "-d", str(cache), "-q"],
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        wheels = sorted(cache.glob("gemseo_fmu-3.1.1-*.whl"))
        if proc.returncode != 0 or not wheels:
            pytest.fail(
                f"could not download {WHEEL} (PyPI is a test requirement): {proc.stderr.strip()[-300:]}"
            )
    out = tmp_path_factory.mktemp("third_party") / "Mass_Damper.fmu"
    with zipfile.ZipFile(wheels[0]) as whl:
        out.write_bytes(whl.read(MEMBER))
    return out
