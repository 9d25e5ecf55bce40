"""The example in docs/methods.md ("Models and barriers") runs."""

import os
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "methods.md"


def test_methods_md_example_runs(tmp_path):
    text = DOC.read_text()
    section = text[text.index("## Models and barriers") :]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert blocks, "no python example in the Models and barriers section"
    cwd = os.getcwd()
    os.chdir(tmp_path)  # the example writes build/codegen relative to the working directory
    try:
        for code in blocks:
            exec(compile(code, str(DOC), "exec"), {"__name__": "__doc_example__"})
    finally:
        os.chdir(cwd)
    assert (tmp_path / "build" / "codegen" / "robot6.c").exists()
