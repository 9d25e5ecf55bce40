"""FMUPlant: reset/advance semantics (zero-order hold) and safe loading of bad FMUs."""

from __future__ import annotations

import os

import numpy as np
import pytest
from conftest import input_sequence
from conftest import rewrite_fmu as _rewrite

from gpsafe.cli import plant_model
from gpsafe.fmu import FMUError, FMUPlant


@pytest.mark.parametrize("mode", ["ME", "CS"])
def test_fmu_plant_protocol_and_zero_order_hold(exported, mode):
    system, x0, _ = plant_model("pendulum")
    path = exported("pendulum")
    with FMUPlant(path, inputs=["torque"], states=["angle", "rate"], mode=mode) as plant:
        assert (plant.n_states, plant.n_inputs) == (2, 1)
        assert plant.state_names == ("angle", "rate") and plant.input_names == ("torque",)
        with pytest.raises(FMUError, match="reset"):
            plant.advance([0.0], 0.1)
        x = plant.reset(x0, t0=2.0)
        np.testing.assert_array_equal(x, x0)
        assert plant.t == 2.0
        # holding u over [t, t + 2 dt] in two advances equals one advance of 2 dt
        a1 = plant.advance([0.3], 0.05)
        a2 = plant.advance([0.3], 0.05)
        assert plant.t == pytest.approx(2.1)
        np.testing.assert_array_equal(plant.x, a2)
        plant.reset(x0, t0=2.0)
        b = plant.advance([0.3], 0.1)
        np.testing.assert_allclose(a2, b, rtol=1e-8)
        assert not np.allclose(a1, a2)
        # reset reproduces the trajectory exactly; a different input changes it
        us = input_sequence(system, 5, seed=1)
        runs = []
        for _ in range(2):
            plant.reset(x0)
            runs.append([plant.advance(u, 0.05) for u in us])
        np.testing.assert_array_equal(runs[0], runs[1])
        plant.reset([0.1, -0.2])
        np.testing.assert_array_equal(plant.x, [0.1, -0.2])
        with pytest.raises(ValueError, match="u must be"):
            plant.advance([0.0, 1.0], 0.1)
        with pytest.raises(ValueError, match="dt must be positive"):
            plant.advance([0.0], 0.0)
        with pytest.raises(ValueError, match="x0"):
            plant.reset([1.0])


def test_fmu_plant_outputs_only(exported):
    _, x0, _ = plant_model("acc_ch6")
    with FMUPlant(exported("acc_ch6"), inputs=["force"], outputs=["z"]) as plant:
        np.testing.assert_array_equal(plant.reset(), [x0[1]])
        assert plant.advance([0.0], 0.1).shape == (1,)


def _listing(folder):
    return sorted(os.path.relpath(os.path.join(r, f), folder) for r, _, fs in os.walk(folder) for f in fs)


@pytest.mark.parametrize(
    "member",
    [
        "../evil.txt",
        "/tmp/gpsafe_evil_abs.txt",
        "sources/../../evil2.txt",
        "C:/evil.txt",
        "a\\..\\..\\evil3.txt",
    ],
)
def test_fmu_zip_slip_is_refused(exported, tmp_path, member):
    work = tmp_path / "work"
    work.mkdir()
    bad = _rewrite(exported("pendulum"), work / "slip.fmu", add=[(member, b"pwned")])
    before = _listing(tmp_path)
    with pytest.raises(FMUError, match="zip slip") as err:
        FMUPlant(bad, inputs=["torque"], states=["angle", "rate"], extract_dir=work / "x")
    assert repr(member)[1:-1].split("/")[-1].split("\\")[-1] in str(err.value)
    assert _listing(tmp_path) == before  # nothing extracted anywhere
    assert not os.path.exists("/tmp/gpsafe_evil_abs.txt")


def test_fmu_missing_binary(exported, tmp_path):
    bad = _rewrite(exported("pendulum"), tmp_path / "nobin.fmu", drop=("binaries/", "sources/"))
    with pytest.raises(FMUError, match=r"no binary for this platform .*binaries/linux64/pendulum_true\.so"):
        FMUPlant(bad, inputs=["torque"], states=["angle", "rate"], extract_dir=tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_fmu_wrong_fmi_version(exported, tmp_path):
    bad = _rewrite(
        exported("pendulum"),
        tmp_path / "v1.fmu",
        edit=lambda d: d.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"'),
    )
    with pytest.raises(FMUError, match=r"unsupported FMI version '1.0'.*needs 2.0 or 3.0"):
        FMUPlant(bad, inputs=["torque"], states=["angle", "rate"])


def test_fmu_corrupt_xml(exported, tmp_path):
    bad = _rewrite(exported("pendulum"), tmp_path / "corrupt.fmu", edit=lambda d: d[: len(d) // 2])
    with pytest.raises(FMUError, match=r"corrupt modelDescription\.xml"):
        FMUPlant(bad, inputs=["torque"], states=["angle", "rate"])
    invalid = _rewrite(
        exported("pendulum"),
        tmp_path / "invalid.fmu",
        edit=lambda d: d.replace(b'causality="input"', b'causality="sideways"'),
    )
    with pytest.raises(FMUError, match=r"invalid modelDescription\.xml"):
        FMUPlant(invalid, inputs=["torque"], states=["angle", "rate"])


def test_fmu_not_a_zip_and_missing_description(exported, tmp_path):
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip")
    with pytest.raises(FMUError, match="not a zip"):
        FMUPlant(junk, inputs=["torque"], states=["angle"])
    nodesc = _rewrite(exported("pendulum"), tmp_path / "nodesc.fmu", drop=("modelDescription.xml",))
    with pytest.raises(FMUError, match=r"modelDescription\.xml is missing"):
        FMUPlant(nodesc, inputs=["torque"], states=["angle"])
    with pytest.raises(FMUError, match="not found"):
        FMUPlant(tmp_path / "absent.fmu", inputs=["torque"], states=["angle"])


def test_fmu_unknown_variable_names_list_close_matches(exported):
    path = exported("acc_ch6")
    with pytest.raises(FMUError, match=r"unknown input variable 'forse'; close matches: force"):
        FMUPlant(path, inputs=["forse"], states=["v", "z"])
    with pytest.raises(FMUError, match=r"unknown state variable 'zz'.*close matches: z"):
        FMUPlant(path, inputs=["force"], states=["v", "zz"])
    with pytest.raises(FMUError, match=r"unknown parameter variable 'f11'.*close matches: f1"):
        FMUPlant(path, inputs=["force"], states=["v", "z"], parameters={"f11": 1.0})
    with pytest.raises(FMUError, match="causality='output'"):
        FMUPlant(path, inputs=["v"], states=["z"])
    with pytest.raises(FMUError, match="not continuous states"):
        FMUPlant(path, inputs=["force"], states=["der(v)"])
    with pytest.raises(ValueError, match="exactly one"):
        FMUPlant(path, inputs=["force"])
