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
