"""Exported FMUs of every bundled plant: validator-clean, ME/CS match a tight scipy reference,
parameters and faults are live, sources rebuild (directional derivatives and ModelStructure:
test_fmu_export_derivatives.py)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from conftest import PLANT_NAMES, input_sequence, reference
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Model
from fmpy.validation import validate_fmu

from gpsafe.cli import plant_model
from gpsafe.fmu import FMUPlant, export_fmu, safe_extract

DT, STEPS = 0.05, 20


@pytest.mark.parametrize("which", ["true", "nominal"])
@pytest.mark.parametrize("name", PLANT_NAMES)
def test_fmu_validator_has_no_problems(exported, name, which):
    assert validate_fmu(str(exported(name, which))) == []


@pytest.mark.parametrize("fault", ["parameters", "inputs"])
def test_fmu_validator_with_fault_variables(exported, fault):
    path = exported("robot_ch6", "true", fault)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    v = {x.name: x for x in md.modelVariables}
    assert v["theta_u1"].causality == ("input" if fault == "inputs" else "parameter")
    assert v["theta_u1"].start == "1.0" and v["bias_u2"].start == "0.0"


def test_fmu_description_layout(exported):
    system, x0, _ = plant_model("acc_ch6")
    md = read_model_description(str(exported("acc_ch6")))
    v = {x.name: x for x in md.modelVariables}
    assert md.fmiVersion == "2.0" and md.modelExchange and md.coSimulation
    assert md.modelExchange.providesDirectionalDerivative and not md.modelExchange.canGetAndSetFMUstate
    assert [float(v[s].start) for s in system.state_names] == list(x0)
    assert all(v[s].causality == "output" and v[s].initial == "exact" for s in system.state_names)
    assert v["force"].causality == "input" and v["force"].unit == "N" and float(v["force"].max) > 0
    for p in system.params:
        assert v[p.name].causality == "parameter" and v[p.name].variability == "tunable"
        assert float(v[p.name].start) == p.default
    assert v["m"].unit == "kg" and v["v"].unit == "m/s"
    assert [d.variable.name for d in md.derivatives] == ["der(v)", "der(z)"]
    # der(z) = v0 - v depends on v only; der(v) on v and force
    deps = {d.variable.name: sorted(x.name for x in d.dependencies) for d in md.derivatives}
    assert deps == {"der(v)": ["force", "v"], "der(z)": ["v"]}
    init = {d.variable.name: {x.name for x in d.dependencies} for d in md.initialUnknowns}
    assert init["der(z)"] == {"v", "v0"} and {"m", "dm", "f2", "force", "v"} <= init["der(v)"]
    # the sources to rebuild are in the archive
    names = zipfile.ZipFile(exported("acc_ch6")).namelist()
    for f in (
        "sources/fmi2_wrapper.c",
        "sources/model.c",
        "sources/gpsafe_model.h",
        "sources/fmi2Functions.h",
    ):
        assert f in names


@pytest.mark.parametrize("name", PLANT_NAMES)
def test_fmu_me_matches_reference(exported, name):
    system, x0, _ = plant_model(name)
    us = input_sequence(system, STEPS, seed=1)
    ref = reference(system, x0, us, DT)
    with FMUPlant(exported(name), inputs=system.input_names, states=system.state_names, mode="ME") as plant:
        np.testing.assert_array_equal(plant.reset(x0), x0)
        got = np.array([plant.advance(u, DT) for u in us])
    assert np.max(np.abs(got - ref) / (1.0 + np.abs(ref))) < 1e-8


@pytest.mark.parametrize("name", PLANT_NAMES)
def test_fmu_cs_matches_reference(exported, name):
    """RK4 with h = 1e-3: global error O(h^4); documented bound 1e-8 relative for these plants."""
    system, x0, _ = plant_model(name)
    us = input_sequence(system, STEPS, seed=2)
    ref = reference(system, x0, us, DT)
    with FMUPlant(exported(name), inputs=system.input_names, states=system.state_names, mode="CS") as plant:
        plant.reset(x0)
        got = np.array([plant.advance(u, DT) for u in us])
    assert np.max(np.abs(got - ref) / (1.0 + np.abs(ref))) < 1e-8


def test_fmu_cs_rk4_converges_at_fourth_order(exported):
    """Halving cs_max_step divides the CS error by about 2^4 (nonlinear pendulum, large steps)."""
    system, x0, _ = plant_model("pendulum")
    us = input_sequence(system, 10, seed=3)
    ref = reference(system, x0, us, 0.2)
    errs = []
    for h in (0.04, 0.02):
        with FMUPlant(
            exported("pendulum", cs_max_step=h), inputs=["torque"], states=["angle", "rate"], mode="CS"
        ) as plant:
            plant.reset(x0)
            got = np.array([plant.advance(u, 0.2) for u in us])
        errs.append(np.max(np.abs(got - ref)))
    assert 10.0 < errs[0] / errs[1] < 22.0
    assert errs[1] < 1e-4


def test_fmu_cs_max_step_is_a_parameter(exported):
    system, x0, _ = plant_model("pendulum")
    us = input_sequence(system, 5, seed=4)
    ref = reference(system, x0, us, 0.2)
    errs = []
    for h in (0.1, 1e-3):
        with FMUPlant(
            exported("pendulum"),
            inputs=["torque"],
            states=["angle", "rate"],
            mode="CS",
            parameters={"cs_max_step": h},
        ) as plant:
            plant.reset(x0)
            errs.append(np.max(np.abs(np.array([plant.advance(u, 0.2) for u in us]) - ref)))
    assert errs[0] > 1e-6 > 1e-9 > errs[1]


@pytest.mark.parametrize("mode", ["ME", "CS"])
def test_fmu_parameters_are_tunable_start_values(exported, mode):
    system, x0, _ = plant_model("acc_ch6")
    us = input_sequence(system, 10, seed=5)
    params = {"dm": 100.0, "f1": 7.0}
    ref = reference(system, x0, us, DT, params=params)
    with FMUPlant(
        exported("acc_ch6"), inputs=["force"], states=["v", "z"], parameters=params, mode=mode
    ) as plant:
        plant.reset(x0)
        got = np.array([plant.advance(u, DT) for u in us])
    np.testing.assert_allclose(got, ref, rtol=1e-8)


@pytest.mark.parametrize("fault", ["parameters", "inputs"])
def test_fmu_fault_gain_and_bias(exported, fault):
    system, x0, _ = plant_model("robot_ch6")
    us = input_sequence(system, 10, seed=6)
    theta, bias = np.array([0.7, 0.6]), np.array([0.2, -0.1])
    ref = reference(system, x0, us, DT, theta=theta, bias=bias)
    start = {"theta_u1": 0.7, "theta_u2": 0.6, "bias_u1": 0.2, "bias_u2": -0.1}
    with FMUPlant(
        exported("robot_ch6", fault=fault), inputs=["u1", "u2"], states=system.state_names, parameters=start
    ) as plant:
        plant.reset(x0)
        got = np.array([plant.advance(u, DT) for u in us])
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-10)


def _instantiated(path, tmp_path):
    md = read_model_description(str(path))
    safe_extract(path, tmp_path)
    fmu = FMU2Model(
        guid=md.guid,
        unzipDirectory=str(tmp_path),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="t",
    )
    fmu.instantiate()
    return md, fmu


def test_fmu_rejects_illegal_calls(exported, tmp_path):
    from fmpy.fmi1 import FMICallException

    md, fmu = _instantiated(exported("acc_ch6"), tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with pytest.raises(FMICallException):
        fmu.setReal([vr["der(v)"]], [1.0])  # calculated variable
    fmu.reset()
    with pytest.raises(FMICallException):
        fmu.getReal([10_000])  # unknown value reference
    fmu.reset()
    with pytest.raises(FMICallException):
        fmu.getFMUstate()  # canGetAndSetFMUstate="false"
    fmu.freeInstance()
    wrong = FMU2Model(
        guid="{00000000-0000-0000-0000-000000000000}",
        unzipDirectory=str(tmp_path),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="t",
    )
    with pytest.raises(Exception, match="instantiate"):
        wrong.instantiate()


def test_fmu_rebuilds_from_sources(exported, tmp_path):
    """Remove the binary: FMUPlant compiles sources/ (as on another platform) and gives the same result."""
    src = exported("acc_ch6")
    stripped = tmp_path / "nobinary.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(stripped, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item))
    system, x0, _ = plant_model("acc_ch6")
    us = input_sequence(system, 5, seed=9)
    results = []
    for path in (src, stripped):
        with FMUPlant(path, inputs=["force"], states=["v", "z"]) as plant:
            plant.reset(x0)
            results.append([plant.advance(u, DT) for u in us])
    np.testing.assert_array_equal(results[0], results[1])


def test_fmu_export_is_deterministic_and_checks_arguments(tmp_path):
    system, x0, units = plant_model("pendulum")
    a = export_fmu(system, tmp_path / "a.fmu", x0=x0, units=units)
    b = export_fmu(system, tmp_path / "b.fmu", x0=x0, units=units)
    guid = [ET.fromstring(zipfile.ZipFile(p).read("modelDescription.xml")).get("guid") for p in (a, b)]
    assert guid[0] == guid[1]
    with pytest.raises(ValueError, match="x0"):
        export_fmu(system, tmp_path / "c.fmu", x0=[1.0])
    with pytest.raises(ValueError, match="fault"):
        export_fmu(system, tmp_path / "c.fmu", fault="maybe")
    with pytest.raises(ValueError, match="unknown variable"):
        export_fmu(system, tmp_path / "c.fmu", units={"nope": "m"})
    with pytest.raises(ValueError, match="cs_max_step"):
        export_fmu(system, tmp_path / "c.fmu", cs_max_step=0.0)
    assert not (tmp_path / "c.fmu").exists()
