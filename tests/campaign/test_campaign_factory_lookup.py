"""A campaign finds a user plant as ``gpsafe export-fmu --model`` finds a model (one lookup,
gpsafe._factory): ``module:factory`` in the working directory without ``PYTHONPATH=.``,
``path/to/file.py:factory``; a factory that raises or needs an argument is a one-line error naming it."""

from __future__ import annotations

import sys
import textwrap

import pytest

from gpsafe.campaign import Campaign, pipeline
from gpsafe.campaign.spec import scenario_info

OPTIONS = {"t_final": 4.0, "dt": 0.05, "max_points": 100}  # the engine tests' programs (shared compiles)

MODULE = """
from gpsafe.thesis.ch6 import runs as ch6


def my_acc():
    return ch6.acc_setup("gp")


def needs_an_argument(speed):
    return ch6.acc_setup("gp")


def raises():
    raise RuntimeError("the lab's data file is missing")
"""


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A folder holding the user's module, as the working directory, NOT on sys.path."""
    (tmp_path / "lab").mkdir()
    (tmp_path / "lab" / "cwd_lab_plants.py").write_text(textwrap.dedent(MODULE))
    (tmp_path / "cwd_only_plants.py").write_text(textwrap.dedent(MODULE))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    yield tmp_path
    sys.modules.pop("cwd_only_plants", None)
    pipeline.clear_caches()


def test_module_in_the_working_directory_and_a_file_path(workdir):
    by_module = "cwd_only_plants:my_acc"
    by_file = "lab/cwd_lab_plants.py:my_acc"
    for plant in (by_module, by_file):
        assert scenario_info(plant) == (plant, False)
        assert scenario_info(plant + "+fault") == (plant, True)
    c = Campaign("mine", [by_file], ["ch6-nominal"], seeds=[3], options=OPTIONS)
    Campaign("mine2", [by_module, by_module + "+fault"], ["ch6-nominal"], seeds=[3], options=OPTIONS)
    # the file's plant is the Chapter 6 ACC: its row equals the built-in scenario's (independent path)
    (row,) = pipeline.run_group(c.groups()[0])
    (ref,) = pipeline.run_group(
        Campaign("ref", ["acc"], ["ch6-nominal"], seeds=[3], options=OPTIONS).groups()[0]
    )
    assert row["error"] is None and row["plant"] == by_file
    for col in ("min_h_true", "violation", "min_beta", "mean_margin"):
        assert row[col] == ref[col], col


@pytest.mark.parametrize(
    ("plant", "match"),
    [
        (
            "cwd_only_plants:needs_an_argument",
            r"cwd_only_plants:needs_an_argument must be callable without arguments",
        ),
        (
            "lab/cwd_lab_plants.py:raises",
            r"lab/cwd_lab_plants\.py:raises\(\) raised RuntimeError: the lab's data file is missing",
        ),
        ("lab/missing.py:my_acc", r"no file 'lab/missing\.py'"),
        ("lab/cwd_lab_plants.py:nope", r"has no callable 'nope'"),
    ],
)
def test_bad_factories_are_one_line_errors_naming_them(workdir, plant, match):
    with pytest.raises(ValueError, match=match) as exc:
        Campaign("bad", [plant], ["ch6-nominal"], seeds=1)
    assert "\n" not in str(exc.value) and repr(plant) in str(exc.value)


def test_cli_reports_a_bad_factory_in_one_line(workdir, capsys):
    from gpsafe.cli import main

    code = main(
        ["campaign", "out", "--scenarios", "lab/cwd_lab_plants.py:raises", "--methods", "ch6-nominal"]
    )
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1
    assert "raises() raised RuntimeError: the lab's data file is missing" in err


def test_cli_reports_a_factory_of_the_wrong_type_in_one_line(workdir, capsys):
    from gpsafe.cli import main

    (workdir / "wrong.py").write_text("def plant():\n    return 42\n")
    code = main(["campaign", "out", "--scenarios", "wrong.py:plant", "--methods", "ch6-nominal"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1 and "wrong.py:plant" in err and "got int" in err
