"""NativePlant (CVODE on the compiled model) against a tight scipy reference on every thesis plant."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gpsafe import _cc
from gpsafe.sim.native import NativePlant, compile_model
from gpsafe.systems import plants

PLANTS = ["pendulum", "acc_ch4", "acc_ch5", "acc_ch6", "robot_ch5", "robot_ch6"]


def _inputs(system, steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = system.u_bounds[:, 0], system.u_bounds[:, 1]
    lo = np.where(np.isfinite(lo), lo, -1.0)
    hi = np.where(np.isfinite(hi), hi, 1.0)
    return rng.uniform(lo, hi, size=(steps, system.m)) * 0.5


def _reference(system, x0, U, dt):
    x, out = np.array(x0, float), []
    for u in U:
        sol = solve_ivp(
            lambda _t, s, u=u: system.xdot(s, u), (0.0, dt), x, method="DOP853", rtol=1e-13, atol=1e-13
        )
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


@pytest.mark.parametrize("name", PLANTS)
@pytest.mark.parametrize("which", ["nominal", "true"])
def test_cvode_matches_tight_reference(name, which):
    pm = getattr(plants, name)()
    system = getattr(pm, which)
    dt, steps = (0.1, 40) if name.startswith("acc") else (0.05, 40)
    U = _inputs(system, steps, seed=len(name))
    plant = NativePlant(system)
    plant.reset(pm.x0)
    got = np.array([plant.advance(u, dt) for u in U])
    ref = _reference(system, pm.x0, U, dt)
    scale = np.maximum(1.0, np.abs(ref))
    assert np.max(np.abs(got - ref) / scale) < 1e-8
    assert plant.t == pytest.approx(steps * dt)
    np.testing.assert_allclose(plant.xdot(pm.x0, U[0]), system.xdot(pm.x0, U[0]), rtol=1e-13, atol=1e-13)


def test_acc_over_20_seconds_within_1e_8():
    pm = plants.acc_ch6()
    U = _inputs(pm.true, 200, seed=7)
    plant = NativePlant(pm.true)
    plant.reset(pm.x0)
    got = np.array([plant.advance(u, 0.1) for u in U])
    ref = _reference(pm.true, pm.x0, U, 0.1)
    assert np.max(np.abs(got - ref) / np.maximum(1.0, np.abs(ref))) < 1e-8


def test_bdf_and_parameter_changes():
    pm = plants.acc_ch6()
    plant = NativePlant(pm.true, method="bdf")
    plant.reset(pm.x0)
    x1 = plant.advance([100.0], 0.5)
    assert np.all(np.isfinite(x1))
    heavy = NativePlant(pm.true, params={"m": 3000.0})
    heavy.reset(pm.x0)
    x2 = heavy.advance([100.0], 0.5)
    assert not np.allclose(x1, x2)  # the mass matters
    heavy.set_params(m=plant.params["m"])
    heavy.reset(pm.x0)
    np.testing.assert_allclose(heavy.advance([100.0], 0.5), x1, rtol=1e-8)


def test_library_is_cached_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("GPSAFE_CACHE_DIR", str(tmp_path))
    pm = plants.robot_ch6()
    first = compile_model(pm.true)
    mtime = first.stat().st_mtime_ns
    assert compile_model(pm.true) == first and first.stat().st_mtime_ns == mtime
    assert compile_model(pm.nominal) != first


def test_missing_compiler_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("GPSAFE_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    with pytest.raises(_cc.CompilerNotFoundError, match="no C compiler"):
        NativePlant(plants.acc_ch6().true)


def test_bad_input_is_rejected_and_state_kept():
    pm = plants.robot_ch6()
    plant = NativePlant(pm.true)
    with pytest.raises(RuntimeError, match="reset"):
        plant.advance([0.0, 0.0], 0.1)
    plant.reset(pm.x0)
    with pytest.raises(ValueError, match="entries"):
        plant.advance([0.0], 0.1)
    with pytest.raises(ValueError, match="NaN"):
        plant.advance([np.nan, 0.0], 0.1)
    with pytest.raises(ValueError, match="dt"):
        plant.advance([0.0, 0.0], -0.1)
    with pytest.raises(ValueError, match="finite"):
        plant.reset([np.inf, 0, 0, 0])
    with pytest.raises(KeyError, match="unknown parameter"):
        NativePlant(pm.true, params={"no_such": 1.0})
    with pytest.raises(ValueError, match="method"):
        NativePlant(pm.true, method="rk4")
    np.testing.assert_array_equal(plant.x, pm.x0)
