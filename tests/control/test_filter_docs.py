"""The example in docs/filters.md runs as written."""

import pathlib
import re

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "filters.md"


def test_filters_doc_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert blocks, "docs/filters.md has no python example"
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), {})
