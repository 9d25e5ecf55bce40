"""Every example in ``examples/`` runs in its quick settings, in-process, and shows what it claims."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load(name: str):
    """Import ``examples/<name>.py`` as a module (examples are scripts, not a package; one may
    import another, as when run from ``examples/``)."""
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    spec = importlib.util.spec_from_file_location(f"gpsafe_example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return load("robot_scene").main(quick=True, out=tmp_path_factory.mktemp("scene"))


def test_robot_scene_several_barriers_one_program(scene):
    learned = scene["filters"]["gp-hocbf"]
    assert {n: b.r for n, b in learned.barriers.items()} == {
        "disc0": 2,
        "disc1": 2,
        "wall": 2,
        "ceiling": 2,
        "speed": 1,
    }
    assert len(learned.controller.filter.rows) == 5
    assert len(learned.controller.gps) == 5  # one GP per barrier
    # the nominal model misses the push towards the ceiling: pressed against it the robot crosses it
    assert scene["min_h"]["hocbf"]["ceiling"] < -0.1
    # with the GP of each barrier's residual, every barrier holds
    assert min(scene["min_h"]["gp-hocbf"].values()) >= 0.0
    assert all(p.stat().st_size > 10_000 for p in scene["figures"])


def test_ten_lines():
    res = load("ten_lines").main(quick=True)
    assert res["relative_degree"] == 2
    # 3 s of full throttle from rest would reach x = 9; the filter holds the cart before the wall
    assert 0.0 <= res["h_min"] and res["state"][0] > 3.0


def test_gym_random_agent():
    res = load("gym_random_agent").main(quick=True)
    assert res["unfiltered"]["min_gap"] < 10.0  # the random agent alone breaks h = z - 10 >= 0
    assert res["filtered"]["min_gap"] >= 10.0
    assert res["filtered"]["interventions"] > 0


def test_robot_fault_ft_vs_nominal(tmp_path):
    res = load("robot_fault").main(quick=True, out=tmp_path)
    before, after = res["before"], res["after"]
    # before the fault (and its detection) the two filters are the same program with the same data
    assert before["hocbf"] == before["ft-hocbf"] and min(before["hocbf"].values()) > 0.0
    assert after["hocbf"]["ceiling"] < -0.3  # the bias pushes the nominal filter's robot through
    assert min(after["ft-hocbf"].values()) >= -1e-3  # the FT margin keeps every barrier
    assert all(p.stat().st_size > 10_000 for p in res["figures"])


def test_certificate_on_dask(tmp_path):
    from gpsafe.thesis.report import clopper_pearson

    res = load("certificate").main(quick=True, out=tmp_path)
    assert res["ran"] == 6 and res["errors"] == 0 and res["report"].is_file()
    nominal, egp = res["certificates"]["ch6-nominal"], res["certificates"]["egpbarrier"]
    assert nominal.runs == egp.runs == 3
    # the nominal filter's robot hits the obstacle (its model misses drift and gain); the GP cone's does not
    assert nominal.violations >= 2 and nominal.verdict == "refuted"
    assert egp.violations == 0 and egp.min_h_min > 0.0
    assert egp.verdict == "undecided" and egp.interval == clopper_pearson(
        0, 3, 0.95
    )  # 3 seeds certify nothing


def test_mujoco_residual():
    pytest.importorskip("mujoco", reason="the example's plant needs the mujoco package (the mujoco extra)")
    res = load("mujoco_residual").main(quick=True)
    # the nominal model's damping is 10x MuJoCo's: its filter brakes too late and the cart hits the wall
    assert res["h_min"]["hocbf"] < -0.1
    # the GP of the residual, learned from that MuJoCo run, keeps it off the wall and still near it
    assert 0.0 <= res["h_min"]["gp-hocbf"] and res["final_p"]["gp-hocbf"] > 0.5
    assert res["gp_fit_rms"] < 0.1 * res["residual_rms"]  # the GP explains the residual it was given
    assert res["physics_steps"] == 2 * 300 * 10  # two runs, 300 control periods of 10 MuJoCo steps


def test_certify_my_filter(tmp_path):
    """The user's own filter (three barriers of mixed relative degree) certified on the user's own
    plant by the campaign engine, from the example's quick mode (a real LocalCluster)."""
    import subprocess

    out = tmp_path / "certify"
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / "certify_my_filter.py"), "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    # the scenario column names the scenario by its own name ("robot"), not by its factory path
    certs = [line for line in proc.stdout.splitlines() if line.startswith("| robot |") and "(stated)" in line]
    rows = {line.split("|")[2].strip(): line for line in certs}  # the certificate table's rows
    assert set(rows) == {"nominal", "fault_tolerant"}
    assert "| 20 | 0 | 0 |" in rows["fault_tolerant"] and "**refuted**" in rows["nominal"]
