"""Every docs page runs as written: one runner for every page with Python blocks (its blocks in
order, in one namespace, in a scratch folder), and what each page's text claims checked after.

A page that needs a fresh interpreter (it registers a method) runs in a child process; a page
run by another test is named in :data:`ELSEWHERE`. A new page with a Python block is picked up by
itself."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: pages whose blocks another test runs, or that are sketches of long runs (and what runs instead)
ELSEWHERE = {
    "deploy.md": "tests/deploy/test_deploy_c.py (builds and runs the generated C)",
    "campaigns.md": "sketches of campaigns of hundreds of runs: examples/certify_my_filter.py and "
    "examples/certificate.py run in tests/examples, the engine in tests/campaign",
}
#: blocks (page, index) that need what the machine does not have
NOT_HERE = {
    ("fmu.md", 2): "a third-party FMU (gemseo-fmu's Mass_Damper.fmu): tests/fmu/test_fmu_third_party.py"
}
#: pages run in a child interpreter (they register a method: it must not leak into this process)
FRESH = {"extending.md"}


def _blocks(page: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)


def _pages() -> list[str]:
    return sorted(p.name for p in DOCS.glob("*.md") if _blocks(p.name) and p.name not in ELSEWHERE)


def _quickstart(scope: dict[str, Any], out: Path, stdout: str) -> None:
    assert scope["again"].min_beta()["diag.beta_0"] >= 0.0
    # "Your Modelica model" and "Your MuJoCo model" ran (issue 27)
    assert (
        scope["rail_model"].modelica.source[1] == "Rail"
        and scope["rail_run"].min_beta()["diag.beta_0"] >= 0.0
    )
    assert scope["on_mujoco"].meta["config"]["plant"]["class"] == "MuJoCoPlant"
    assert scope["violations"]["ft-hocbf"] == 0 < scope["violations"]["hocbf"]  # your scenario


def _chapter3(scope: dict[str, Any], out: Path, stdout: str) -> None:
    traj = scope["traj"]
    e = traj["diag.track.e_norm"][:-1]
    assert e[-100:].max() < 0.05 * e[0]  # tracks: below 5 % of the initial error in the last second
    age = traj["diag.aftc.delay_age"][:-1]
    assert abs(float(max(a for a in age if a == a)) - (2 * 0.1 - 0.01)) < 1e-9  # held ≤ 2ᾱ − Δt old


def _chapter4(scope: dict[str, Any], out: Path, stdout: str) -> None:
    assert min(scope["traj"].min_beta().values()) >= 0  # the FT filter keeps the levels positive


def _methods(scope: dict[str, Any], out: Path, stdout: str) -> None:
    assert (out / "build" / "codegen" / "robot6.c").exists()


def _simulation(scope: dict[str, Any], out: Path, stdout: str) -> None:
    sim = out / "build" / "sim_example"
    assert (sim / "acc6.npz").exists() and (sim / "acc6_safety.pdf").stat().st_size > 0
    traj = scope["traj"]
    assert traj.meta["status"] == "complete" and len(traj) == 2001
    assert not traj.violation("true.distance").violated  # the CBF keeps the true distance safe


def _extending(scope: dict[str, Any], out: Path, stdout: str) -> None:
    assert "beta_0" in stdout
    assert "0 10 certified" in stdout  # the new method certified by a campaign, no other edit


#: what each page claims, checked on its namespace after its blocks ran (a page without one
#: only has to run)
CHECKS: dict[str, Callable[[dict[str, Any], Path, str], None]] = {
    "quickstart.md": _quickstart,
    "chapter3.md": _chapter3,
    "chapter4.md": _chapter4,
    "methods.md": _methods,
    "simulation.md": _simulation,
    "extending.md": _extending,
}


def test_every_page_is_run_somewhere():
    assert {"quickstart.md", "filters.md", "methods.md", "extending.md", "simulation.md"} <= set(_pages())
    assert set(CHECKS) <= set(_pages()), "a check for a page without Python blocks"
    for page in ELSEWHERE:
        assert _blocks(page), f"{page} has no Python block any more: drop it from ELSEWHERE"
    for page, i in NOT_HERE:
        assert "FMUPlant" in _blocks(page)[i], f"block {i} of {page} is no longer the one NOT_HERE names"


@pytest.mark.parametrize("page", _pages())
def test_page_runs_as_written(page, tmp_path, monkeypatch, capsys):
    blocks = [b for i, b in enumerate(_blocks(page)) if (page, i) not in NOT_HERE]
    if page in FRESH:
        script = tmp_path / "example.py"
        script.write_text("\n".join(blocks))
        proc = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, timeout=900, cwd=tmp_path
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        scope: dict[str, Any] = {}
        stdout = proc.stdout
    else:
        monkeypatch.chdir(tmp_path)  # examples write build/... relative to the working directory
        scope = {"__name__": "__doc_example__"}
        for code in blocks:
            exec(compile(code, str(DOCS / page), "exec"), scope)
        stdout = capsys.readouterr().out
    check = CHECKS.get(page)
    if check is not None:
        check(scope, tmp_path, stdout)
