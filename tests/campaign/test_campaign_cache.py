"""Two worker processes compiling the same controller at once on a cold cache: both succeed, both
load a whole library, and the cache holds each artefact once under its final name."""

from __future__ import annotations

import os
import subprocess
import sys
import time

SCRIPT = r"""
import sys, time
import numpy as np
start = float(sys.argv[1])
from gpsafe.thesis.ch6 import family as chapter6
from gpsafe.campaign import pipeline
from gpsafe.thesis.ch6.family import DEFAULT_OPTIONS
opts = {**DEFAULT_OPTIONS, "dt": 0.05, "t_final": 1.0}
setup = chapter6.setup_for("robot", opts)
ctrl = chapter6.build_controller("collect", setup, {}, None)
while time.time() < start:  # both processes reach the compile at the same instant
    time.sleep(0.001)
pol = pipeline.compile_policy(ctrl, {})
res = chapter6.run_episode(setup, pol, {}, setup.models.x0, 1.0, 0.05, None)
print(repr(res.x[-1].tolist()))
"""


def test_two_processes_build_the_same_controller_on_a_cold_cache(tmp_path):
    env = {**os.environ, "GPSAFE_CACHE_DIR": str(tmp_path / "cache")}
    start = time.time() + 5.0  # after both interpreters imported gpsafe and built the controller
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", SCRIPT, repr(start)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    assert outs[0][0] == outs[1][0] and outs[0][0].startswith("[")
    native = tmp_path / "cache" / "native"
    names = sorted(p.name for p in native.iterdir())
    libs = [n for n in names if n.endswith(".so")]
    assert libs and all(n[:-3] + ".c" in names for n in libs)  # each library with its source
    # no temporary file or folder left: libraries, their sources, and the structural keys naming them
    assert all(n.endswith((".so", ".c", ".key")) for n in names), names
