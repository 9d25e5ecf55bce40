"""The example in docs/chapter3.md runs: GP-AFTC tracks the sine under the bias with a delay."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "chapter3.md"


def test_chapter3_doc_example_runs(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert blocks, "no python example in docs/chapter3.md"
    monkeypatch.chdir(tmp_path)
    scope: dict = {"__name__": "__doc_example__"}
    for code in blocks:
        exec(compile(code, str(DOC), "exec"), scope)
    traj = scope["traj"]
    e = traj["diag.track.e_norm"][:-1]
    assert e[-100:].max() < 0.05 * e[0]  # tracks: below 5 % of the initial error in the last second
    age = traj["diag.aftc.delay_age"][:-1]
    assert abs(float(max(a for a in age if a == a)) - (2 * 0.1 - 0.01)) < 1e-9  # held ≤ 2ᾱ − Δt old
