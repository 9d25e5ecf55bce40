"""A campaign whose true plant is MuJoCo (issue 27 §3): a family's Python-loop episode on the engine
(grouping, keys, rows, certificates), the filtered cart safe and the unfiltered one not."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco", reason="the MuJoCo plant needs the mujoco package (the mujoco extra)")

import mujoco_family  # registers the family 'tmj'
from dask.distributed import Client

from gpsafe.campaign import Campaign, run_campaign
from gpsafe.campaign.store import ResultStore


def test_campaign_runs_a_mujoco_plant_in_the_python_loop(tmp_path):
    c = Campaign("mujoco", ["tmj-wall"], ["hocbf", "push"], seeds=2)
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        run = run_campaign(c, tmp_path, client=client, report=False)
    assert run.ran == 4 and run.errors == 0
    rows = ResultStore(tmp_path).read()
    by = {(r.method, r.seed): r for r in rows.itertuples()}
    for seed in (0, 1):
        assert by[("hocbf", seed)].min_h_true >= 0.0 and not by[("hocbf", seed)].violation
        assert by[("push", seed)].min_h_true < -1.0 and by[("push", seed)].violation
    assert mujoco_family.FAMILY.name == "tmj"
