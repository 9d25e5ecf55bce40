"""Ctrl-C during ``gpsafe reproduce`` (issue 11): exit code 130, a clear message of what was kept,
no truncated file under a final name, never reported as a controller error."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

from gpsafe import cli
from gpsafe.learning.datasets import ResidualDataset
from gpsafe.sim import ControlOutput, ScipyPlant, Trajectory, simulate
from gpsafe.systems import ControlAffineSystem
from gpsafe.thesis import CHAPTERS, ChapterResult, Claim


def _integrator() -> ControlAffineSystem:
    import casadi as ca

    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return ControlAffineSystem(x, u, 0, 1, name="integrator")


class _StopsLikeCasadi:
    """A controller hit by Ctrl-C inside a C extension call: ``SystemError`` caused by the interrupt."""

    def reset(self) -> None:
        pass

    def step(self, t: float, x: np.ndarray) -> ControlOutput:
        if t > 0.25:
            msg = "<built-in function _function_buffer_eval> returned a result with an exception set"
            raise SystemError(msg) from KeyboardInterrupt()
        return ControlOutput(np.array([-x[0]]), {})


def _chapter(name: str, interrupt: bool) -> types.ModuleType:
    mod = types.ModuleType(f"_fake_{name}")

    def run(config):
        out = Path(config.outdir) / name
        t_final = 1.0 if interrupt else 0.2  # the controller is interrupted after t = 0.25
        traj = simulate(
            ScipyPlant(_integrator()), _StopsLikeCasadi(), t_final, 0.1, x0=[1.0], path=out / "run.npz"
        )
        claim = Claim(f"R{name}", "0.0", "the state decays", {"x_end": float(traj.x[-1, 0])}, True)
        return ChapterResult(name, f"fake {name}", [claim], trajectories={"run": out / "run.npz"})

    mod.run = run
    return mod


def test_interrupt_after_a_finished_chapter(tmp_path, monkeypatch, capsys):
    for name, interrupt in (("fine", False), ("stops", True)):
        monkeypatch.setitem(sys.modules, f"_fake_{name}", _chapter(name, interrupt))
        monkeypatch.setitem(CHAPTERS, name, f"_fake_{name}")
    rc = cli.main(["reproduce", "fine", "stops", "--out", str(tmp_path), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 130
    assert "interrupted during stops; finished: fine" in err
    assert "controller.step raised" not in err and "SystemError" not in err
    assert f"rows of the interrupted simulation: {tmp_path / 'stops' / 'run.interrupted.npz'}" in err
    assert str(tmp_path / "fine" / "run.npz") in err  # the finished chapter's file is listed as kept
    assert not (tmp_path / "stops" / "run.npz").exists()
    part = Trajectory.load(tmp_path / "stops" / "run.interrupted.npz")
    assert part.meta["status"] == "interrupted" and len(part) == 3
    assert not (tmp_path / "report.md").exists()  # no complete report from a partial run
    text = (tmp_path / "report.interrupted.md").read_text()
    assert "**Interrupted** during stops" in text and "Rfine" in text and "Rstops" not in text
    assert not list(tmp_path.rglob("*.part*"))


def _files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*") if p.is_file())


def test_sigint_to_a_real_reproduce_run(tmp_path):
    """``gpsafe reproduce ch6`` (quick, CVODE plant) in a child process gets SIGINT once it has
    written its first trajectory, i.e. while it builds the filters of the next controller.

    With a cold compile cache, as a first run has it. That SIGINT was often lost: it landed in a
    Python helper CasADi's SWIG wrappers call while converting arguments, which clear any
    exception (see tests/experiments/test_interrupt_swallowed.py); reproduce re-delivers it."""
    out = tmp_path / "out"
    cache = tmp_path / "cache"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg", "GPSAFE_CACHE_DIR": str(cache)}
    cmd = [sys.executable, "-X", "faulthandler", "-m", "gpsafe.cli", "reproduce", "ch6", "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--plant", "native", "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 240
        trajdir = out / "ch6" / "trajectories"
        while not (trajdir.is_dir() and any(p.suffix == ".npz" for p in trajdir.iterdir())):
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(
                    f"reproduce ended or stalled before writing (rc {proc.poll()}): {proc.stderr.read()}"
                )
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        t_signal = time.monotonic()
        try:
            stdout, stderr = proc.communicate(timeout=60)
            stopped_after = time.monotonic() - t_signal
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)  # faulthandler prints where it hangs
            _, stderr = proc.communicate(timeout=30)
            dump = stderr[: stderr.find("Extension modules")]
            pytest.fail(f"reproduce did not stop after SIGINT:\n{dump[-8000:]}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert stopped_after < 10, stopped_after  # within seconds (about one on an idle machine)
    assert "interrupted during ch6" in stderr and "kept" in stderr, stderr
    assert "Traceback" not in stderr and "controller.step raised" not in stderr, stderr
    assert "claims hold" not in stdout  # it did not pretend to finish
    files = _files(out)
    assert not [p for p in files if ".part" in p.name], files
    assert not (out / "report.md").exists()
    partial = [p for p in files if p.name.endswith(".interrupted.npz")]
    assert f"kept {len(files) - len(partial)} complete file(s)" in stderr, (stderr, files)
    for p in files:  # every file under its final name is complete: its checksum / zip CRC verify
        if p.parent.name == "trajectories":
            status = Trajectory.load(p).meta["status"]
            assert status == ("interrupted" if p in partial else "complete"), p
        elif p.parent.name == "data":
            assert len(ResidualDataset.load(p)) > 0
