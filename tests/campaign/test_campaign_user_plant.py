"""A campaign on a user's own plant: scenario ``"package.module:factory"`` (and ``+fault``), where
``factory()`` returns a PlantSetup. The same setup as a built-in scenario gives the built-in's rows;
bad factories are refused when the campaign is defined, not on a worker."""

from __future__ import annotations

import math
import textwrap

import pytest

from gpsafe.campaign import Campaign, pipeline
from gpsafe.campaign.spec import scenario_info

OPTIONS = {"t_final": 4.0, "dt": 0.05, "max_points": 100}  # the engine tests' programs (shared compiles)

MODULE = """
from gpsafe.thesis.ch6 import runs as ch6


def my_acc():
    return ch6.acc_setup("gp")  # the Chapter 6 ACC, as a user would start from it


def not_a_setup():
    return 42
"""


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_lab_plants.py").write_text(textwrap.dedent(MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "my_lab_plants"
    pipeline.clear_caches()


def test_a_user_plant_runs_as_its_built_in_twin(user_module):
    plant = f"{user_module}:my_acc"
    assert scenario_info(plant) == (plant, False) and scenario_info(plant + "+fault") == (plant, True)
    user = Campaign("mine", [plant, plant + "+fault"], ["ch6-nominal"], seeds=[3], options=OPTIONS)
    builtin = Campaign("ref", ["acc"], ["ch6-nominal"], seeds=[3], options=OPTIONS)
    (g,) = user.groups()
    assert [t["scenario"] for t in g.tasks] == [plant, plant + "+fault"] and g.plant == plant
    rows = pipeline.run_group(g)
    (ref,) = pipeline.run_group(builtin.groups()[0])
    assert all(r["error"] is None for r in rows)
    clean, faulted = rows
    assert math.isnan(clean["fault_onset"]) and faulted["fault_onset"] == pytest.approx(
        5.0
    )  # no onset jitter
    # clean: the same setup, seed and options as the built-in scenario -> the same numbers
    for col in ("min_h_true", "violation", "min_beta", "infeasible_steps", "mean_margin", "input_deviation"):
        assert clean[col] == ref[col], col
    assert clean["x0"] == ref["x0"] and clean["key"] != ref["key"]


def test_bad_user_plants_are_refused_up_front(user_module):
    with pytest.raises(TypeError, match=r"must return a gpsafe\.thesis\.ch6\.runs\.PlantSetup"):
        Campaign("bad", [f"{user_module}:not_a_setup"], ["ch6-nominal"], seeds=1)
    with pytest.raises(ValueError, match="has no callable 'missing'"):
        Campaign("bad", [f"{user_module}:missing"], ["ch6-nominal"], seeds=1)
    with pytest.raises(ValueError, match="cannot import"):
        Campaign("bad", ["no_such_module_xyz:f"], ["ch6-nominal"], seeds=1)
    with pytest.raises(ValueError, match="unknown scenario"):
        Campaign("bad", ["not a plant"], ["ch6-nominal"], seeds=1)
