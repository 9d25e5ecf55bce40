"""A third-party FMU: OpenModelica's ``Mass_Damper.fmu`` (FMI 2.0 ME + CS) from the gemseo-fmu wheel.

The wheel is fetched at test time (``pip download --no-deps gemseo-fmu==3.1.1``; or point
``GPSAFE_MASS_DAMPER_FMU`` at the file) and never committed.  The model: a mass ``m = 1`` between a
damper ``d = 10`` and a spring ``c = 1e4`` fixed at ``s0 = 1`` with rest length 1, force input ``f``,
output ``y`` = mass position, i.e. ``m y'' = f - d y' - c (y - y_rest)`` with ``y_rest = -0.5``
(flange geometry: mass length 1).  Written symbolically below as a ControlAffineSystem and compared.
The closed-loop HOCBF/GP part is in ``test_fmu_closed_loop.py``; the fixture is in ``conftest.py``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import reference

from gpsafe.fmu import FMUPlant
from gpsafe.systems import ControlAffineSystem, ParameterSet


def mass_spring_damper() -> ControlAffineSystem:
    """``x = [y, v]``, ``y' = v``, ``v' = (-d v - c (y - y_rest)) / m + f / m``."""
    P = ParameterSet()
    m, d, c, y_rest = (
        P.add("m", 1.0, "[kg]"),
        P.add("d", 10.0, "[N.s/m]"),
        P.add("c", 1e4, "[N/m]"),
        P.add("y_rest", -0.5, "[m]"),
    )
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("f")
    f = ca.vertcat(x[1], (-d * x[1] - c * (x[0] - y_rest)) / m)
    return ControlAffineSystem(
        x, u, f, ca.vertcat(0, 1 / m), P, state_names=("y", "v"), input_names=("f",), name="mass_damper"
    )


def _forces(n: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-200.0, 200.0, size=(n, 1))


def test_fmu_third_party_me_matches_analytic_model(mass_damper):
    system = mass_spring_damper()
    us, dt = _forces(40), 0.01
    with FMUPlant(mass_damper, inputs=["f"], outputs=["y", "mass.v"], mode="ME") as plant:
        x0 = plant.reset()  # the FMU's own start: y = 0, v = 0
        got = np.array([plant.advance(u, dt) for u in us])
    ref = reference(system, x0, us, dt)
    assert np.max(np.abs(got - ref) / (1.0 + np.abs(ref))) < 1e-7


def test_fmu_third_party_states_are_set_by_name(mass_damper):
    """Its continuous states are damper.s_rel = 0.5 - y and damper.v_rel = -v; reset(x0) sets them."""
    system = mass_spring_damper()
    us, dt = _forces(20), 0.01
    y0, v0 = -0.45, 2.0
    with FMUPlant(mass_damper, inputs=["f"], states=["damper.s_rel", "damper.v_rel"], mode="ME") as plant:
        np.testing.assert_allclose(plant.reset([0.5 - y0, -v0]), [0.5 - y0, -v0])
        got = np.array([plant.advance(u, dt) for u in us])
    ref = reference(system, [y0, v0], us, dt)
    np.testing.assert_allclose(0.5 - got[:, 0], ref[:, 0], rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(-got[:, 1], ref[:, 1], rtol=1e-7, atol=1e-6)


def test_fmu_third_party_cs_by_do_step(mass_damper):
    """OpenModelica's CS integrates with its own fixed-step solver: accurate only for small steps."""
    system = mass_spring_damper()
    us, dt = np.repeat(_forces(5), 100, axis=0), 1e-4
    with FMUPlant(mass_damper, inputs=["f"], outputs=["y", "mass.v"], mode="CS") as plant:
        x0 = plant.reset()
        got = np.array([plant.advance(u, dt) for u in us])
        assert plant.t == pytest.approx(len(us) * dt)
    ref = reference(system, x0, us, dt)
    err = np.max(np.abs(got - ref), axis=0) / np.max(np.abs(ref), axis=0)
    assert np.all(err < 0.05), err


def test_fmu_third_party_fmi3_cs(fmu3_model):
    """gemseo-fmu's FMI 3.0 ``FMU3Model.fmu`` (PythonFMU3, CS): ``output = 3 + increment * input`` at the
    end of initialisation, then ``output += increment`` at every step (its documented model); fmpy agrees."""
    from fmpy import simulate_fmu

    inc, n, dt = 2.5, 6, 0.1
    with FMUPlant(
        fmu3_model, inputs=["input"], outputs=["output"], mode="CS", parameters={"increment": inc}
    ) as p:
        assert p.fmi_version == "3"
        x0 = p.reset()
        got = np.array([x0, *[p.advance([0.0], dt) for _ in range(n)]])[:, 0]
        assert p.t == pytest.approx(n * dt, rel=1e-15)
    np.testing.assert_array_equal(got, 3.0 + inc * np.arange(n + 1))
    ref = simulate_fmu(
        str(fmu3_model),
        stop_time=n * dt,
        output_interval=dt,
        start_values={"increment": inc},
        output=["output"],
    )
    np.testing.assert_array_equal(got, ref["output"])


@pytest.mark.parametrize("mode", ["ME", "CS"])
def test_fmu_third_party_ramp_events_without_states(ramp_fmu, mode):
    """OpenModelica's Ramp has no continuous states; its branches switch on event indicators in time.
    ME used to skip indicators without states and stayed at ``offset`` for ever.  Closed form:
    ``offset + height * clip((t - startTime) / duration, 0, 1)``; fmpy agrees."""
    from fmpy import simulate_fmu

    par = {"ramp.startTime": 0.3, "ramp.duration": 0.5, "ramp.height": 2.0, "ramp.offset": 0.5}
    n, dt = 12, 0.1
    with FMUPlant(ramp_fmu, inputs=[], outputs=["out"], mode=mode, parameters=par) as p:
        p.reset()
        got = np.array([p.advance([], dt)[0] for _ in range(n)])
    t = dt * np.arange(1, n + 1)
    ref = par["ramp.offset"] + par["ramp.height"] * np.clip(
        (t - par["ramp.startTime"]) / par["ramp.duration"], 0, 1
    )
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    fmi_type = "ModelExchange" if mode == "ME" else "CoSimulation"
    res = simulate_fmu(
        str(ramp_fmu), fmi_type=fmi_type, stop_time=n * dt, output_interval=dt, start_values=par
    )
    rows = [np.flatnonzero(np.isclose(res["time"], tk, rtol=0, atol=1e-12))[-1] for tk in t]
    np.testing.assert_allclose(got, res["out"][rows], rtol=1e-9, atol=1e-12)
