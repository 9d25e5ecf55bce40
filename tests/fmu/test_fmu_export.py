"""Exported FMUs of every bundled plant: validator-clean, ME/CS match a tight scipy reference,
parameters and faults are live, sources rebuild (directional derivatives and ModelStructure:
test_fmu_export_derivatives.py)."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import casadi as ca
import numpy as np
import pytest
from conftest import PLANT_NAMES, input_sequence, reference
from fmpy import calloc, free, read_model_description
from fmpy.fmi2 import (
    FMU2Model,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu

from gpsafe.cli import plant_model
from gpsafe.fmu import FMUPlant, export_fmu, export_modelica, safe_extract
from gpsafe.fmu.export import CS_MIN_STEP
from gpsafe.systems import ControlAffineSystem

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


def own_callbacks(messages: list[str]) -> fmi2CallbackFunctions:
    """FMI 2.0 callbacks with a plain ctypes logger that appends to ``messages``.

    Not fmpy's default callbacks: their logger goes through fmpy's native proxy, which keeps ONE
    process-wide Python logger, left dangling once any other fmpy user that installed its own logger
    is freed (then the next message crashes the process).  Without the proxy the message is not
    formatted by the importer, so this also checks that the wrapper logs plain, %-escaped text.
    """
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append(msg.decode()))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb


def _instantiated(path, tmp_path, guid=None, messages=None):
    md = read_model_description(str(path))
    safe_extract(path, tmp_path)
    fmu = FMU2Model(
        guid=guid or md.guid,
        unzipDirectory=str(tmp_path),
        modelIdentifier=md.modelExchange.modelIdentifier,
        instanceName="t",
    )
    fmu.instantiate(callbacks=own_callbacks([] if messages is None else messages))
    return md, fmu


def test_fmu_rejects_illegal_calls(exported, tmp_path):
    from fmpy.fmi1 import FMICallException

    log: list[str] = []
    md, fmu = _instantiated(exported("acc_ch6"), tmp_path, messages=log)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with pytest.raises(FMICallException):
        fmu.setReal([vr["der(v)"]], [1.0])  # calculated variable
    assert log[-1] == f"fmi2SetReal: value reference {vr['der(v)']} cannot be set in the current state"
    fmu.reset()
    with pytest.raises(FMICallException):
        fmu.getReal([10_000])  # unknown value reference
    assert log[-1] == "fmi2GetReal: unknown value reference 10000"
    fmu.reset()
    with pytest.raises(FMICallException):
        fmu.getFMUstate()  # canGetAndSetFMUstate="false"
    fmu.freeInstance()
    with pytest.raises(Exception, match="instantiate"):
        _instantiated(exported("acc_ch6"), tmp_path, guid="{0%s}", messages=log)
    assert log[-1] == f"fmi2Instantiate: GUID '{{0%%s}}' does not match the FMU's GUID '{md.guid}'"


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


def test_fmu_export_is_deterministic_and_accepts_numpy_arguments(tmp_path):
    system, x0, units = plant_model("pendulum")
    a = export_fmu(system, tmp_path / "a.fmu", x0=x0, units=units)
    b = export_fmu(system, tmp_path / "b.fmu", x0=list(x0), units=units, cs_max_step=np.float64(1e-3))
    guid = [ET.fromstring(zipfile.ZipFile(p).read("modelDescription.xml")).get("guid") for p in (a, b)]
    assert guid[0] == guid[1]


BAD_ARGUMENTS = [
    ({"cs_max_step": 1e-300}, ValueError, "cs_max_step must be at least 1e-08"),
    ({"cs_max_step": 1e-9}, ValueError, "cs_max_step must be at least"),
    ({"cs_max_step": 0.0}, ValueError, "cs_max_step must be at least"),
    ({"cs_max_step": -1e-3}, ValueError, "cs_max_step must be at least"),
    ({"cs_max_step": float("nan")}, ValueError, "cs_max_step must be finite"),
    ({"cs_max_step": float("inf")}, ValueError, "cs_max_step must be finite"),
    ({"cs_max_step": "1e-3"}, TypeError, "cs_max_step must be a real number"),
    ({"cs_max_step": True}, TypeError, "cs_max_step must be a real number"),
    ({"cs_max_step": None}, TypeError, "cs_max_step must be a real number"),
    ({"x0": [1.0]}, ValueError, "x0 must be 2 finite"),
    ({"x0": [np.nan, 0.0]}, ValueError, "x0 must be 2 finite"),
    ({"x0": [0.0, np.inf]}, ValueError, "x0 must be 2 finite"),
    ({"x0": "00"}, TypeError, "x0 must be 2 real numbers"),
    ({"x0": ["1", "2"]}, TypeError, "x0 must be 2 real numbers"),
    ({"x0": [True, False]}, TypeError, "x0 must be 2 real numbers"),
    ({"x0": [1 + 2j, 0.0]}, TypeError, "x0 must be 2 real numbers"),
    ({"fault": "maybe"}, ValueError, "fault must be one of"),
    ({"fault": None}, TypeError, "fault must be a str"),
    ({"units": {"nope": "m"}}, ValueError, "unknown variable"),
    ({"units": {"angle": 3}}, TypeError, "units must map str to str"),
    ({"units": ["angle"]}, TypeError, "units must be a mapping"),
    ({"units": {"angle": "not a unit!"}}, ValueError, "unit"),
    ({"model_identifier": "../evil"}, ValueError, "model_identifier"),
    ({"model_identifier": "int"}, ValueError, "model_identifier"),
    ({"model_identifier": "p\u00e9ndulum"}, ValueError, "model_identifier"),
    ({"model_identifier": ""}, ValueError, "model_identifier"),
    ({"model_identifier": 5}, ValueError, "model_identifier"),
    ({"description": 5}, TypeError, "description must be a str"),
    ({"description": "a\x00b"}, ValueError, "XML cannot carry"),
]


@pytest.mark.parametrize(("kwargs", "error", "match"), BAD_ARGUMENTS)
def test_fmu_export_refuses_bad_arguments(tmp_path, kwargs, error, match):
    """Every nonsensical argument is refused before anything is built or written."""
    system, _, _ = plant_model("pendulum")
    with pytest.raises(error, match=match):
        export_fmu(system, tmp_path / "c.fmu", **kwargs)
    assert list(tmp_path.iterdir()) == []


def test_fmu_export_refuses_a_model_that_cannot_start(tmp_path):
    """log(x) at x0 = 0: the FMU could not initialise; refused at export (FMU and Modelica), not later.
    sqrt(x) at 0 (finite right-hand side, infinite Jacobian) is a valid model and exports."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    system = ControlAffineSystem(x, u, ca.log(x), ca.SX(1.0), name="logx")
    for export, name in ((export_fmu, "l.fmu"), (export_modelica, "l.mo")):
        with pytest.raises(ValueError, match="not finite at the start"):
            export(system, tmp_path / name, x0=[0.0])
    assert list(tmp_path.iterdir()) == []
    tank = ControlAffineSystem(x, u, -ca.sqrt(x), ca.SX(1.0), name="tank")
    assert export_modelica(tank, tmp_path / "tank.mo", x0=[0.0]).is_file()


def test_fmu_export_refuses_bad_paths(tmp_path):
    system, _, _ = plant_model("pendulum")
    with pytest.raises(ValueError, match="is a directory"):
        export_fmu(system, tmp_path)
    with pytest.raises(TypeError, match="path must be"):
        export_fmu(system, 5)
    with pytest.raises(TypeError, match="ControlAffineSystem"):
        export_fmu("pendulum", tmp_path / "c.fmu")
    assert list(tmp_path.iterdir()) == []


_CS_STEP_SCRIPT = """
import sys, time
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from gpsafe.fmu import safe_extract

path, folder = sys.argv[1], sys.argv[2]
md = read_model_description(path)
safe_extract(path, folder)
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="t")
fmu.instantiate()
for bad in (1e-300, 0.0, -1.0):
    try:
        fmu.setReal([vr["cs_max_step"]], [bad])
        print("accepted", bad)
    except FMICallException:
        print("refused", bad)
    fmu.reset()
fmu.setReal([vr["cs_max_step"]], [float(md.modelVariables[vr["cs_max_step"]].min)])
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
t = time.perf_counter()
try:
    fmu.doStep(0.0, 1e3)  # 1e11 sub-steps of the smallest cs_max_step
    print("stepped")
except FMICallException:
    print("refused step", time.perf_counter() - t)
"""


def test_fmu_cs_step_limits_hold_at_run_time(exported, tmp_path):
    """cs_max_step below its min is refused by fmi2SetReal; a step needing more than MAX_SUBSTEPS
    sub-steps is refused at once (it ran for hours before). In a child process: the failure is a hang."""
    proc = subprocess.run(
        [sys.executable, "-c", _CS_STEP_SCRIPT, str(exported("pendulum")), str(tmp_path / "x")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = [line for line in proc.stdout.splitlines() if not line.startswith("[")]  # fmpy logs "[ERROR] ..."
    assert "needs more than 1e+09 RK4 sub-steps" in proc.stdout, proc.stdout
    assert lines[:3] == ["refused 1e-300", "refused 0.0", "refused -1.0"], proc.stdout
    assert lines[3].startswith("refused step") and float(lines[3].split()[-1]) < 1.0, proc.stdout
    md = read_model_description(str(exported("pendulum")))
    h = next(v for v in md.modelVariables if v.name == "cs_max_step")
    assert float(h.min) == CS_MIN_STEP
