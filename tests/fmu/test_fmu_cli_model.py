"""``gpsafe export-fmu --model package.module:factory`` (and ``export-modelica``): a user's own model,
written in a temporary module, exported, and the FMU loaded and simulated against the exact solution."""

from __future__ import annotations

import math
import sys
import textwrap

import pytest
from fmpy.validation import validate_fmu

from gpsafe.cli import main
from gpsafe.fmu import FMUPlant

MODULE = '''
import casadi as ca
import numpy as np
from gpsafe.systems import ControlAffineSystem, ParameterSet, PlantModels


def tank():
    """A leaky tank: level' = -k level + u, k = 0.5."""
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    p = ParameterSet()
    k = p.add("k", 0.5, "leak rate [1/s]")
    return ControlAffineSystem(x, u, -k * x, 1.0, p, u_bounds=(0, 2), state_names=["level"],
                               input_names=["inflow"], name="tank")


def models():
    nominal, true = tank(), tank()
    return PlantModels(nominal, true, np.array([1.0]))


def broken():
    return 42
'''


@pytest.fixture()
def user_module(tmp_path, monkeypatch):
    name = "my_plants_for_gpsafe_test"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name, tmp_path / f"{name}.py"
    sys.modules.pop(name, None)


def test_export_fmu_of_a_user_factory_simulates_exactly(user_module, tmp_path, capsys):
    name, _ = user_module
    fmu = tmp_path / "tank.fmu"
    assert main(["export-fmu", "--model", f"{name}:models", str(fmu)]) == 0
    assert str(fmu) in capsys.readouterr().out
    assert validate_fmu(str(fmu)) == []
    with FMUPlant(fmu, inputs=["inflow"], states=["level"]) as plant:
        x = plant.reset([1.0])
        for _ in range(10):
            x = plant.advance([1.0], 0.1)
    # level(t) = 2 + (1 - 2) e^{-0.5 t} under a constant inflow of 1, at t = 1
    assert x[0] == pytest.approx(2.0 - math.exp(-0.5), rel=1e-8)
    _fmu_backed_gym_env(fmu)


def _fmu_backed_gym_env(fmu):
    """The same FMU behind a Gymnasium environment (gpsafe.envs.PlantEnv) passes Gymnasium's checker."""
    from gymnasium.utils.env_checker import check_env

    from gpsafe.envs import PlantEnv

    with FMUPlant(fmu, inputs=["inflow"], states=["level"]) as plant:
        env = PlantEnv(plant, (0.0, 1.0), [1.0], 0.1, max_steps=10, obs_bounds=(-10.0, 10.0))
        check_env(env, skip_render_check=True, skip_close_check=True)
        env.reset(seed=0)
        obs, *_ = env.step([1.0])
        assert obs[0] == pytest.approx(2.0 - math.exp(-0.05), rel=1e-8)


def test_export_modelica_and_file_form(user_module, tmp_path):
    name, path = user_module
    mo = tmp_path / "tank.mo"
    assert main(["export-modelica", "--model", f"{path}:tank", str(mo), "--fault", "parameters"]) == 0
    text = mo.read_text()
    assert text.startswith("model tank") and "theta_inflow" in text and "k" in text
    assert main(["export-modelica", "--model", f"{name}:models", str(mo), "--nominal"]) == 0


def test_model_errors_are_clear(user_module, tmp_path):
    name, _ = user_module
    out = str(tmp_path / "x.fmu")
    cases = {
        "needs package.module:factory": ["--model", "no_colon", out],
        "cannot import": ["--model", "no_such_module_xyz:f", out],
        "has no callable 'nope'": ["--model", f"{name}:nope", out],
        "must return a ControlAffineSystem": ["--model", f"{name}:broken", out],
        "drop --nominal": ["--model", f"{name}:tank", out, "--nominal"],
        "only the output file": ["--model", f"{name}:tank", out, out],
        "no file": ["--model", "missing.py:f", out],
    }
    for message, argv in cases.items():
        with pytest.raises(SystemExit, match=message):
            main(["export-fmu", *argv])
    with pytest.raises(SystemExit, match="output file"):
        main(["export-fmu", "pendulum"])


def test_a_factory_that_raises_or_needs_an_argument_is_a_one_line_error(tmp_path, capsys):
    """Not a traceback: the message names the factory (the same lookup as the campaign's)."""
    path = tmp_path / "bad_factories.py"
    path.write_text("def needs(k):\n    return k\n\n\ndef raises():\n    raise KeyError('k')\n")
    out = str(tmp_path / "x.fmu")
    with pytest.raises(
        SystemExit, match=r"--model: .*bad_factories\.py:needs must be callable without arguments"
    ):
        main(["export-fmu", "--model", f"{path}:needs", out])
    with pytest.raises(SystemExit, match=r"--model: .*bad_factories\.py:raises\(\) raised KeyError: 'k'"):
        main(["export-fmu", "--model", f"{path}:raises", out])
