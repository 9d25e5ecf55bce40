"""The example in docs/methods.md ("Gaussian processes") runs."""

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "methods.md"


def test_gaussian_process_section_example_runs():
    text = DOC.read_text()
    start = text.index("## Gaussian processes")
    end = text.find("\n## ", start + 1)
    blocks = re.findall(r"```python\n(.*?)```", text[start : end if end > 0 else None], flags=re.S)
    assert blocks, "no python example in the Gaussian processes section"
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), {"__name__": "__doc_example__"})
