"""The README's examples run as written; the first is the short path in at most ten lines."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks() -> list[str]:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    return blocks


def test_readme_first_example_is_ten_lines_and_safe():
    first = _blocks()[0]
    code = [ln for ln in first.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert len(code) <= 10, code
    scope: dict = {"__name__": "__readme__"}
    exec(compile(first, str(README), "exec"), scope)
    state, safe = scope["state"], scope["safe"]
    # the reference (2 m/s² for 6 s) alone would cross the wall by ~30 m; the filter stopped the
    # cart close to it, not far away
    assert 0.0 <= safe.h(state)["h"] < 1.0
    assert scope["safe"].info()["status"] == "optimal"


def test_readme_examples_run():
    scope: dict = {"__name__": "__readme__"}
    for code in _blocks():
        exec(compile(code, str(README), "exec"), scope)
    assert scope["traj"].min_beta()["diag.beta_0"] >= -1e-9
