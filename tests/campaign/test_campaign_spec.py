"""Task specs, keys, grids and certificates (no episodes)."""

from __future__ import annotations

import hashlib
import json

import pytest

from gpsafe.campaign import Campaign, canonical_json, task_key, verdict
from gpsafe.campaign.certify import decided
from gpsafe.thesis.ch6.family import DEFAULT_OPTIONS
from gpsafe.thesis.report import clopper_pearson


def test_key_is_sha256_of_the_canonical_full_spec():
    c = Campaign("k", ["acc"], ["egpbarrier"], seeds=[3], options={"t_final": 8.0})
    (task,) = c.tasks()
    spec = {k: v for k, v in task.items() if k != "key"}
    assert spec["version"]  # the package version is part of the spec
    assert spec["options"] == {**DEFAULT_OPTIONS, "t_final": 8.0}
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
    assert task["key"] == hashlib.sha256(text.encode()).hexdigest() == task_key(spec)
    # stable: same campaign, same keys; dict order does not matter
    again = Campaign("other name", ["acc"], ["egpbarrier"], seeds=[3], options={"t_final": 8})
    assert again.tasks()[0]["key"] == task["key"]
    assert canonical_json({"b": 1, "a": [1.5]}) == '{"a":[1.5],"b":1}'
    # any change of the spec is a new task
    for other in (
        Campaign("k", ["acc"], ["egpbarrier"], seeds=[4], options={"t_final": 8.0}),
        Campaign("k", ["acc"], ["egpbarrier-joint"], seeds=[3], options={"t_final": 8.0}),
        Campaign("k", ["acc"], ["egpbarrier"], seeds=[3], options={"t_final": 8.0, "alpha_gains": [1, 2]}),
    ):
        assert other.tasks()[0]["key"] != task["key"]


def test_grid_and_groups():
    c = Campaign(
        "g",
        ["acc", "acc-fault", "robot"],
        {"acc": ["ch6-nominal", "egpbarrier"], "acc-fault": ["ft-egpbarrier"], "robot": ["gp-sk"]},
        seeds=3,
        grid={"alpha_gains": [[1, 1], [2, 2]]},
    )
    tasks = c.tasks()
    assert len(tasks) == 2 * 3 * (2 + 1 + 1)
    assert len({t["key"] for t in tasks}) == len(tasks)
    groups = c.groups()
    assert len(groups) == 2 * 3 * 2  # options × seeds × plants
    for g in groups:  # one data collection per (options, seed, plant)
        assert {t["plant"] for t in g.tasks} == {g.plant}
        assert {t["seed"] for t in g.tasks} == {g.seed}
    assert [g.seed for g in groups[:6]] == [0, 0, 1, 1, 2, 2]  # seeds in order
    default = Campaign("d", ["acc", "acc-fault"], seeds=1)
    assert {t["method"] for t in default.tasks() if t["scenario"] == "acc-fault"} == {
        "ch6-nominal",
        "ft-egpbarrier",
        "ft-egpbarrier-joint",
        "ch6-ft-robust",
    }


@pytest.mark.parametrize(
    "kw",
    [
        dict(scenarios=["mars"]),
        dict(methods=["no-such-method"]),
        dict(options={"dt": -1}),
        dict(options={"colour": 1}),
        dict(grid={"alpha_gains": []}),
        dict(seeds=0),
        dict(rho=1.5),
    ],
)
def test_bad_campaigns_are_refused(kw):
    with pytest.raises(ValueError):
        Campaign("bad", **kw)


def test_verdicts_use_clopper_pearson():
    rho = 0.05
    assert clopper_pearson(0, 72)[1] < rho < clopper_pearson(0, 71)[1]  # 1 - 0.025 ** (1 / n)
    assert verdict(0, 72, rho) == "certified" and decided(72, 0, rho)
    assert verdict(0, 71, rho) == "undecided" and not decided(71, 0, rho)
    assert verdict(5, 20, rho) == "refuted"
    assert verdict(0, 0, rho) == "undecided"


def test_added_options_keep_the_keys_of_earlier_tasks():
    """u_ref_clip / seed_jitter (issue 16) at their defaults are not in the spec, so a task of an
    earlier campaign keeps its key; another value is a new task; bad values are refused."""
    from gpsafe.thesis.ch6.family import ADDED_OPTIONS

    base = Campaign("k", ["robot"], ["egpbarrier"], seeds=[0])
    (task,) = base.tasks()
    assert not set(ADDED_OPTIONS) & set(task["options"])
    same = Campaign(
        "k", ["robot"], ["egpbarrier"], seeds=[0], options={"u_ref_clip": False, "seed_jitter": 1}
    )
    assert same.tasks()[0]["key"] == task["key"]
    defaults = {"ft_from": "onset", "fault_in_step": "held", "clf_rate": 1}  # (issue 29)
    assert (
        Campaign("k", ["robot"], ["egpbarrier"], seeds=[0], options=defaults).tasks()[0]["key"] == task["key"]
    )
    other = Campaign("k", ["acc"], ["egpbarrier"], seeds=[0], grid={"clf_rate": [1, 2]}).tasks()
    assert "clf_rate" not in other[0]["options"] and other[1]["options"]["clf_rate"] == 2.0
    grid = Campaign("k", ["robot"], ["egpbarrier"], seeds=[0], grid={"u_ref_clip": [False, True]})
    keys = [t["key"] for t in grid.tasks()]
    assert keys[0] == task["key"] and keys[1] != task["key"]
    assert grid.tasks()[1]["options"]["u_ref_clip"] is True
    with pytest.raises(ValueError, match="u_ref_clip"):
        Campaign("k", ["robot"], ["egpbarrier"], seeds=[0], options={"u_ref_clip": 1})
    with pytest.raises(ValueError, match="seed_jitter"):
        Campaign("k", ["robot"], ["egpbarrier"], seeds=[0], options={"seed_jitter": -1.0})
    with pytest.raises(ValueError, match="fault_in_step"):
        Campaign("k", ["robot"], ["egpbarrier"], seeds=[0], options={"fault_in_step": "continuous"})
    with pytest.raises(ValueError, match="clf_rate"):
        Campaign("k", ["acc"], ["egpbarrier"], seeds=[0], options={"clf_rate": 0.0})


def test_scenarios_say_their_family():
    from gpsafe.campaign.families import family_name, family_of, get_family

    assert family_name("acc") == family_name("robot-fault") == family_name("pkg.mod:f+fault") == "ch6"
    assert family_name("ch4-acc") == "ch4" and family_name("ch12-x") == "ch6"  # ch12: not registered
    assert family_of("acc").name == "ch6"
    with pytest.raises(ValueError, match="unknown scenario family 'ch99'"):
        get_family("ch99")
    with pytest.raises(ValueError, match="unknown scenario 'acc-typo'"):
        family_of("acc-typo")
    with pytest.raises(ValueError, match="one campaign runs scenarios of one family, got ch4, ch6"):
        Campaign("k", ["acc", "ch4-acc"], seeds=1)
    c = Campaign("k", ["acc"], ["egpbarrier"], seeds=1)
    assert c.family.name == "ch6" and c.describe()["family"] == "ch6"
    from gpsafe.thesis.ch6.family import ADDED_OPTIONS

    assert set(c.defaults()) == set(DEFAULT_OPTIONS) | set(ADDED_OPTIONS) >= {"u_ref_clip", "seed_jitter"}


@pytest.mark.parametrize(
    "options, match",
    [
        ({"dt": 0}, "dt = 0 out of range"),
        ({"dt": "fast"}, "dt must be a number"),
        ({"dt": float("nan")}, "not finite"),
        ({"max_points": 2.5}, "max_points must be an integer"),
        ({"alpha_gains": [1, -1]}, "alpha_gains must be 2 positive numbers"),
        ({"acc_reference": "mpc"}, "acc_reference must be one of"),
        ({"u_ref_clip": 1}, "u_ref_clip must be true or false"),
        ({"bias_scale": -1}, "bias_scale = -1 out of range"),
        ({"horizon": 3}, "unknown option 'horizon'"),
    ],
)
def test_option_values_are_checked_when_the_campaign_is_defined(options, match):
    with pytest.raises(ValueError, match=match):
        Campaign("k", ["acc"], ["egpbarrier"], seeds=1, options=options)
