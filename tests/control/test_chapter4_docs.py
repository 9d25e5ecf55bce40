"""The example in docs/chapter4.md runs and its FT filter keeps the levels positive."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "chapter4.md"


def test_chapter4_doc_example_runs(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert blocks, "no python example in docs/chapter4.md"
    monkeypatch.chdir(tmp_path)
    scope: dict = {"__name__": "__doc_example__"}
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), scope)
    assert min(scope["traj"].min_beta().values()) >= 0
