"""The README's examples run as written; the first is the short path in at most eleven lines and
prints what its comment claims."""

import contextlib
import io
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
    assert len(code) <= 11, code
    scope: dict = {"__name__": "__readme__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(first, str(README), "exec"), scope)
    state, safe = scope["state"], scope["safe"]
    # "h >= 0 all along": what it prints is the lowest h of the run, recomputed here (h = 5 - p)
    printed = float(re.search(r"lowest h along the run: (-?[0-9.]+)", out.getvalue()).group(1))
    safe.reset()
    p, v, lowest = 0.0, 0.0, 5.0
    for _ in range(600):
        a = safe([p, v], u_ref=[2.0])[0]
        p, v = p + 0.01 * v, v + 0.01 * a
        lowest = min(lowest, 5.0 - p)
    assert printed == round(lowest, 4) and lowest >= 0.0
    # the reference (2 m/s² for 6 s) alone would cross the wall by ~30 m; the filter stopped the
    # cart close to it, not far away
    assert 0.0 <= safe.h(state)["h"] < 1.0
    assert scope["safe"].info()["status"] == "optimal"


def test_readme_examples_run():
    scope: dict = {"__name__": "__readme__"}
    for code in _blocks():
        exec(compile(code, str(README), "exec"), scope)
    assert scope["traj"].min_beta()["diag.beta_0"] >= -1e-9
