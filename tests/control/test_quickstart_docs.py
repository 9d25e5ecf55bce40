"""docs/quickstart.md runs as written: its Python blocks in order, in one namespace (each block
asserts what the text says)."""

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "quickstart.md"


def test_quickstart_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 5
    scope: dict = {"__name__": "__quickstart__"}
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), scope)
    assert scope["again"].min_beta()["diag.beta_0"] >= 0.0
    # "Your Modelica model" and "Your MuJoCo model" ran (issue 27): a filter on the imported model, a MuJoCo plant
    assert (
        scope["rail_model"].modelica.source[1] == "Rail"
        and scope["rail_run"].min_beta()["diag.beta_0"] >= 0.0
    )
    assert scope["on_mujoco"].meta["config"]["plant"]["class"] == "MuJoCoPlant"
