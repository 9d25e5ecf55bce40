"""The worked example of docs/extending.md (a new block + a new recipe, run in Python and in C++)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "extending.md"


def test_extending_example_runs_in_a_fresh_interpreter(tmp_path):
    """In a child process: the example registers a method, which must not leak into this one."""
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1
    script = tmp_path / "example.py"
    script.write_text(
        blocks[0] + '\nfrom gpsafe.control import available\nassert "disturbance-hocbf" in available()\n'
    )
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "beta_0" in proc.stdout
    assert "0 10 certified" in proc.stdout  # the new method certified by a campaign, no other edit
