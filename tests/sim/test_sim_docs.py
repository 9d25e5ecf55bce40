"""The example in docs/simulation.md runs and produces what it says."""

import os
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "simulation.md"


def test_simulation_md_example_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert blocks, "no python example in docs/simulation.md"
    cwd = os.getcwd()
    os.chdir(tmp_path)
    scope = {"__name__": "__doc_example__"}
    try:
        for code in blocks:
            exec(compile(code, str(DOC), "exec"), scope)
    finally:
        os.chdir(cwd)
    out = tmp_path / "build" / "sim_example"
    assert (out / "acc6.npz").exists() and (out / "acc6_safety.pdf").stat().st_size > 0
    traj = scope["traj"]
    assert traj.meta["status"] == "complete" and len(traj) == 2001
    assert not traj.violation("true.distance").violated  # the CBF keeps the true distance safe
