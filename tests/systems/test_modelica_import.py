"""ControlAffineSystem.from_modelica (issue 27 §2): Modelica models in, via pymoca.

* Round trip: every bundled plant's own ``gpsafe export-modelica`` output (true and nominal model)
  imports back to the same ``f`` and ``g`` at random states and parameters, with the same names,
  parameter defaults and docs, units, input bounds and start values.
* Hand-written models in tests/systems/modelica/ (not written by gpsafe): a mass-spring-damper with a
  ``parameter`` block and an output, and a pendulum on a cart in mass-matrix form; checked against
  their equations solved by hand (numpy, independent of the importer's elimination), and the first
  gets a working safety filter.
* Clear errors: not control-affine (the input and the equation named), time-dependent, algebraic
  loop, unknown names, missing pymoca (the extra named).
"""

from __future__ import annotations

import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.cli import PLANTS, main, plant_model
from gpsafe.systems import NotControlAffineError
from gpsafe.systems.modelica import ModelicaError, ModelicaModel

pytest.importorskip("pymoca", reason="from_modelica needs pymoca (the modelica extra)")

MODELS = Path(__file__).parent / "modelica"


def _values(system, x, pv):
    return np.r_[system.f_value(x, pv).ravel(), system.g_value(x, pv).ravel()]


@pytest.mark.parametrize("which", ["true", "nominal"])
@pytest.mark.parametrize("name", list(PLANTS))
def test_modelica_round_trip_of_every_bundled_plant(tmp_path, name, which, capsys):
    system, x0, units = plant_model(name, which)
    path = tmp_path / f"{name}.mo"
    assert main(["export-modelica", name, str(path), f"--{which}"]) == 0
    back = ControlAffineSystem.from_modelica(path, system.name)
    assert isinstance(back.modelica, ModelicaModel)
    assert back.state_names == system.state_names and back.input_names == system.input_names
    assert back.param_names == system.param_names
    assert [p.doc for p in back.params] == [p.doc for p in system.params]
    np.testing.assert_array_equal(back.param_defaults, system.param_defaults)
    np.testing.assert_array_equal(back.u_bounds, system.u_bounds)
    np.testing.assert_array_equal(back.modelica.x0, x0)
    for var, unit in units.items():
        assert back.modelica.units[var] == unit.replace(" ", ".")
    rng = np.random.default_rng(0)
    samples = []
    for _ in range(30):
        x = rng.uniform(-3, 3, system.n) * np.maximum(1.0, np.abs(np.asarray(x0, dtype=float)))
        pv = system.param_defaults * rng.uniform(0.5, 1.5, len(system.params))
        samples.append((_values(system, x, pv), _values(back, x, pv)))
    want = np.array([a for a, _ in samples])
    got = np.array([b for _, b in samples])
    scale = np.maximum(np.abs(want).max(axis=0), np.finfo(float).tiny)
    assert np.all(np.abs(got - want) <= 1e-12 * scale), np.max(np.abs(got - want) / scale)


def test_modelica_fault_inputs_held_as_parameters_or_refused(tmp_path):
    """An export with the fault as inputs (applied input theta*u + bias): importing with u alone holds
    theta and bias as run-time parameters (start 1, 0); with every input as u the model is bilinear
    in (theta, u) and the error names the input and the equation."""
    system, _, _ = plant_model("acc_ch6")
    path = tmp_path / "acc.mo"
    assert main(["export-modelica", "acc_ch6", str(path), "--fault", "inputs"]) == 0
    back = ControlAffineSystem.from_modelica(path, system.name, inputs=list(system.input_names))
    (uname,) = system.input_names
    assert back.params.as_dict()[f"theta_{uname}"] == 1.0 and back.params.as_dict()[f"bias_{uname}"] == 0.0
    x = np.array([25.0, 80.0])
    pv = {**system.params.as_dict(), f"theta_{uname}": 0.5, f"bias_{uname}": 100.0}
    np.testing.assert_allclose(
        back.xdot(x, [300.0], pv), system.xdot(x, [0.5 * 300.0 + 100.0]), rtol=1e-13, atol=0
    )
    with pytest.raises(NotControlAffineError, match=rf"theta_{uname}.*equation \d"):
        ControlAffineSystem.from_modelica(path, system.name)


def _msd_by_hand(x, m=1.5, k=2.0, c=0.4):
    """The mass-spring-damper's equations solved by hand: xdot = f + g F."""
    pos, vel = x
    return np.array([vel, (-k * pos - c * vel) / m]), np.array([[0.0], [1.0 / m]])


def test_modelica_hand_written_mass_spring_damper():
    msd = ControlAffineSystem.from_modelica(MODELS / "MassSpringDamper.mo", "MassSpringDamper")
    assert msd.state_names == ("pos", "vel") and msd.input_names == ("F",)
    assert msd.params.as_dict() == {"m": 1.5, "k": 2.0, "c": 0.4, "x_wall": 1.0}
    assert next(iter(msd.params)).doc == "mass of the cart [kg]"
    assert msd.modelica.units == {
        "m": "kg",
        "k": "N/m",
        "c": "N.s/m",
        "x_wall": "m",
        "F": "N",
        "pos": "m",
        "vel": "m/s",
        "gap": "m",
    }
    np.testing.assert_array_equal(msd.u_bounds, [[-3.0, 3.0]])
    assert set(msd.modelica.outputs) == {"gap"}
    y = msd.modelica.output_function()
    rng = np.random.default_rng(1)
    for _ in range(10):
        x = rng.uniform(-2, 2, 2)
        f, g = _msd_by_hand(x)
        np.testing.assert_allclose(msd.f_value(x), f, rtol=1e-14, atol=1e-14 * np.abs(f).max())
        np.testing.assert_allclose(msd.g_value(x), g, rtol=1e-14)
        assert float(y(x, msd.param_defaults)) == pytest.approx(1.0 - x[0], rel=1e-14)
    # only k at run time: m and c are baked in (values= changes a fixed one)
    some = ControlAffineSystem.from_modelica(
        MODELS / "MassSpringDamper.mo", "MassSpringDamper", parameters=["k"], values={"m": 3.0}
    )
    assert some.param_names == ("k",)
    x = np.array([0.3, -0.2])
    f, g = _msd_by_hand(x, m=3.0, k=5.0)
    np.testing.assert_allclose(some.f_value(x, {"k": 5.0}), f, rtol=1e-14)
    np.testing.assert_allclose(some.g_value(x), g, rtol=1e-14)


def test_modelica_hand_written_model_gets_a_working_safety_filter():
    """The force pushes the cart towards the wall at full throttle (its rest point 3/k = 1.5 m is past
    the wall at 1 m); the HOCBF on the model's own output ``gap`` keeps it off the wall."""
    msd = ControlAffineSystem.from_modelica(MODELS / "MassSpringDamper.mo", "MassSpringDamper")
    safe = safety_filter(msd, h=msd.modelica.outputs["gap"])
    dt, steps = 0.01, 1500

    def run(filtered: bool) -> np.ndarray:
        x, gaps = np.zeros(2), []
        for _ in range(steps):
            u = safe(x, u_ref=[3.0]) if filtered else np.array([3.0])

            # RK4 on the hand-derived model (the plant), input held over the step
            def rhs(z, u=u):
                f, g = _msd_by_hand(z)
                return f + g @ u

            k1 = rhs(x)
            k2 = rhs(x + dt / 2 * k1)
            k3 = rhs(x + dt / 2 * k2)
            k4 = rhs(x + dt * k3)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            gaps.append(1.0 - x[0])
        return np.array(gaps)

    free, kept = run(False), run(True)
    assert free.min() < -0.3  # the unfiltered cart hits the wall by 30 cm and more
    assert kept.min() >= -1e-3  # the filtered one stays off it (1 mm: the hold over 10 ms steps)
    assert kept[-1] < 0.05  # and comes close: the filter is not just braking


def _cart_pendulum_by_hand(x, F, M=1.0, mp=0.2, length=0.5, b=0.1, g=9.81):
    """The mass-matrix equations solved numerically (numpy.linalg.solve)."""
    _, v, th, w = x
    ml = mp * length
    A = np.array([[M + mp, ml * np.cos(th)], [ml * np.cos(th), ml * length]])
    rhs = np.array([F - b * v + ml * np.sin(th) * w**2, ml * g * np.sin(th)])
    a, alpha = np.linalg.solve(A, rhs)
    return np.array([v, a, w, alpha])


def test_modelica_hand_written_cart_pendulum_mass_matrix():
    cp = ControlAffineSystem.from_modelica(MODELS / "CartPendulum.mo", "CartPendulum")
    # ml = mp * l is a parameter bound to an expression: it stays that expression, not a parameter
    assert cp.param_names == ("M", "mp", "l", "b")
    np.testing.assert_array_equal(cp.modelica.x0, [0.0, 0.0, 0.1, 0.0])
    rng = np.random.default_rng(2)
    for _ in range(20):
        x = rng.uniform([-1, -2, -1.2, -3], [1, 2, 1.2, 3])
        F = rng.uniform(-5, 5)
        want = _cart_pendulum_by_hand(x, F)
        np.testing.assert_allclose(cp.xdot(x, [F]), want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    # mp at run time changes ml = mp * l with it
    x = np.array([0.0, 0.5, 0.3, -1.0])
    want = _cart_pendulum_by_hand(x, 2.0, mp=0.4)
    np.testing.assert_allclose(cp.xdot(x, [2.0], {"mp": 0.4}), want, rtol=1e-12)
    states = ControlAffineSystem.from_modelica(
        MODELS / "CartPendulum.mo", "CartPendulum", states=["th", "w", "p", "v"]
    )
    np.testing.assert_allclose(
        states.xdot(x[[2, 3, 0, 1]], [2.0]), cp.xdot(x, [2.0])[[2, 3, 0, 1]], rtol=1e-14
    )


def _write(tmp_path, body: str, name: str = "M") -> Path:
    path = tmp_path / f"{name}.mo"
    path.write_text(f"model {name}\n{body}\nend {name};\n")
    return path


@pytest.mark.parametrize(
    ("body", "error", "match"),
    [
        (
            "input Real F; Real x; Real v;\nequation\n der(x) = v;\n der(v) = sin(F);",
            NotControlAffineError,
            r"der\(v\) not affine in the input 'F'; 'F' enters nonlinearly in equation 2",
        ),
        (
            "input Real F; Real x;\nequation\n F * der(x) = 1;",
            NotControlAffineError,
            r"input 'F': it multiplies an unknown .* equation 1",
        ),
        (
            "input Real F; Real x;\nequation\n der(x) = F + time;",
            ModelicaError,
            r"equation 1 .* depends on time",
        ),
        (
            "input Real F; Real x; Real z;\nequation\n der(x) = z;\n z = sin(z) + F;",
            ModelicaError,
            r"nonlinear in 'z'.*algebraic loops",
        ),
        (
            "parameter Real k; input Real F; Real x;\nequation\n der(x) = -k * x + F;",
            ModelicaError,
            r"parameter 'k' .* has no value",
        ),
    ],
)
def test_modelica_refuses_with_a_clear_message(tmp_path, body, error, match):
    with pytest.raises(error, match=match):
        ControlAffineSystem.from_modelica(_write(tmp_path, body), "M")


def test_modelica_names_are_checked(tmp_path):
    path = MODELS / "MassSpringDamper.mo"
    with pytest.raises(ModelicaError, match=r"model 'Nope' is not in .*MassSpringDamper"):
        ControlAffineSystem.from_modelica(path, "Nope")
    with pytest.raises(ModelicaError, match=r"parameters: \['mass'\] are not parameters .*'m', 'k'"):
        ControlAffineSystem.from_modelica(path, "MassSpringDamper", parameters=["mass"])
    with pytest.raises(ModelicaError, match=r"inputs: \['u'\] are not inputs"):
        ControlAffineSystem.from_modelica(path, "MassSpringDamper", inputs=["u"])
    with pytest.raises(FileNotFoundError, match="no such Modelica file"):
        ControlAffineSystem.from_modelica(tmp_path / "missing.mo", "M")
    p = _write(tmp_path, "input Real F; Real x; output Real y;\nequation\n der(x) = F;\n y = x + F;")
    assert ControlAffineSystem.from_modelica(p, "M").modelica.outputs == {}  # feedthrough output left out
    with pytest.raises(ModelicaError, match=r"output 'y' .* depends on the input"):
        ControlAffineSystem.from_modelica(p, "M", outputs=["y"])


def test_modelica_without_pymoca_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pymoca", None)
    for mod in [m for m in sys.modules if m.startswith("pymoca.")]:
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(ImportError, match=r"gpsafe\[modelica\]"):
        ControlAffineSystem.from_modelica(MODELS / "MassSpringDamper.mo", "MassSpringDamper")


def test_modelica_system_keeps_its_metadata_through_with_params():
    msd = ControlAffineSystem.from_modelica(MODELS / "MassSpringDamper.mo", "MassSpringDamper")
    heavier = msd.with_params(m=3.0)
    assert heavier.modelica is msd.modelica
    assert heavier.params.as_dict()["m"] == 3.0
    assert ca.depends_on(heavier.modelica.outputs["gap"], heavier.x)


def test_modelica_model_in_a_package_folder(tmp_path):
    """``Pkg.Model`` in a folder of .mo files; state min/max become the operating region."""
    (tmp_path / "Lib.mo").write_text(
        'package Lib\n  model Tank\n    parameter Real A(unit = "m2") = 2.0;\n    parameter Real k = 0.5;\n'
        '    input Real q(min = 0, max = 1);\n    Real level(start = 1.0, min = 0, max = 3, unit = "m");\n'
        "  equation\n    A * der(level) = q - k * sqrt(level);\n  end Tank;\nend Lib;\n"
    )
    tank = ControlAffineSystem.from_modelica(tmp_path, "Lib.Tank")
    assert tank.name == "Lib_Tank" and tank.modelica.units == {"A": "m2", "level": "m"}
    np.testing.assert_array_equal(tank.u_bounds, [[0.0, 1.0]])
    np.testing.assert_array_equal(tank.x_region, [[0.0, 3.0]])
    for level in (0.3, 1.0, 2.5):
        assert tank.xdot([level], [0.4])[0] == pytest.approx((0.4 - 0.5 * np.sqrt(level)) / 2.0, rel=1e-15)
