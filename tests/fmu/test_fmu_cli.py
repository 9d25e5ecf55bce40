"""``gpsafe export-fmu`` / ``gpsafe export-modelica`` for the bundled plants."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from gpsafe.cli import PLANTS, build_parser, main


@pytest.mark.parametrize("name", list(PLANTS))
def test_fmu_cli_exports_every_plant(tmp_path, name, capsys):
    fmu, mo = tmp_path / f"{name}.fmu", tmp_path / f"{name}.mo"
    assert main(["export-fmu", name, str(fmu), "--nominal"]) == 0
    assert main(["export-modelica", name, str(mo), "--true", "--fault", "parameters"]) == 0
    assert validate_fmu(str(fmu)) == []
    assert read_model_description(str(fmu)).modelName.endswith("_nominal")
    assert mo.read_text().startswith("model ") and "theta_" in mo.read_text()
    assert str(fmu) in capsys.readouterr().out


def test_fmu_cli_defaults_errors_and_script(tmp_path):
    out = tmp_path / "p.fmu"
    assert main(["export-fmu", "pendulum", str(out), "--cs-max-step", "0.01"]) == 0
    md = read_model_description(str(out))
    assert md.modelName == "pendulum_true"  # --true is the default
    assert {v.name: v.start for v in md.modelVariables}["cs_max_step"] == "0.01"
    with pytest.raises(SystemExit, match=r"unknown plant .acc_ch7.*acc_ch6"):
        main(["export-fmu", "acc_ch7", str(out)])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["export-fmu", "pendulum", str(out), "--true", "--nominal"])
    assert main(["export-fmu", "pendulum", str(out), "--cs-max-step", "-1"]) == 1
    proc = subprocess.run(
        [sys.executable, "-m", "gpsafe.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "export-fmu" in proc.stdout and "export-modelica" in proc.stdout
