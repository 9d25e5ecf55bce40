"""Ctrl-C is never lost (issue 11): a ``KeyboardInterrupt`` that some code swallows on its way up is
delivered again, and a Ctrl-C during a compile is an interrupt that leaves nothing in the cache.

The defect: ``gpsafe reproduce`` sometimes ignored a SIGINT and went on building and compiling
filters. Python raises the ``KeyboardInterrupt`` in whatever Python code runs when the signal is
handled; while the filters' CasADi graphs are built that is often a helper CasADi's SWIG wrappers
call to convert an argument (``casadi.DM_from_array``, ``.shape``), and SWIG clears any error the
helper raises ("this overload does not match") and goes on: the interrupt vanished."""

from __future__ import annotations

import gc
import os
import signal
import stat
import sys
import time
import types
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from ctrl_c import needs_default_sigint

from gpsafe import _cc, cli
from gpsafe.thesis import CHAPTERS, ChapterResult, Claim, ReproductionInterrupted, RunConfig, reproduce

pytestmark = needs_default_sigint  # pytest-xdist workers get it back in tests/conftest.py


def _ctrl_c() -> None:
    """What the terminal does on Ctrl-C (for this process): a real SIGINT."""
    os.kill(os.getpid(), signal.SIGINT)


@pytest.fixture
def casadi_ctrl_c(monkeypatch):
    """SIGINT arrives while CasADi's SWIG wrapper runs its Python argument-conversion helper."""
    original = ca.DM_from_array
    calls = {"n": 0, "arm": False, "signalled": False}

    def helper(m, check_only=True):
        calls["n"] += 1
        if calls["arm"] and not calls["signalled"]:
            calls["signalled"] = True
            _ctrl_c()
        return original(m, check_only)

    monkeypatch.setattr(ca, "DM_from_array", helper)
    return calls


def _build_graphs(n: int = 2000) -> ca.MX:
    """MX arithmetic with numpy operands, as a filter's graph is built."""
    x = ca.MX.sym("x", 3)
    expr = x
    for k in range(n):
        expr = expr + np.full(3, 1e-3 * k)
    return expr


def test_casadi_drops_an_interrupt_raised_in_its_argument_conversion(casadi_ctrl_c):
    """The upstream behaviour the guard exists for (without it the Ctrl-C is simply gone)."""
    casadi_ctrl_c["arm"] = True
    try:
        _build_graphs(10)
    except KeyboardInterrupt:
        pytest.skip("this CasADi propagates an interrupt raised in its conversion helpers")
    assert casadi_ctrl_c["signalled"]


def _chapter(monkeypatch, name: str, run) -> None:
    mod = types.ModuleType(f"_fake_{name}")
    mod.run = run
    monkeypatch.setitem(sys.modules, f"_fake_{name}", mod)
    monkeypatch.setitem(CHAPTERS, name, f"_fake_{name}")


def _result(name: str) -> ChapterResult:
    return ChapterResult(name, f"fake {name}", [Claim(f"R{name}", "0.0", "ran to the end", {}, True)])


def test_ctrl_c_swallowed_by_casadi_still_stops_reproduce(tmp_path, monkeypatch, capsys, casadi_ctrl_c):
    calls = casadi_ctrl_c

    def run(config):
        calls["arm"] = True
        _build_graphs()
        return _result("casadi")

    _chapter(monkeypatch, "casadi", run)
    t0 = time.monotonic()
    rc = cli.main(["reproduce", "casadi", "--out", str(tmp_path), "--no-progress"])
    err = capsys.readouterr().err
    assert calls["signalled"]
    assert rc == 130, err  # before the fix: 0, the chapter ran to the end and wrote report.md
    assert "interrupted during casadi; finished: none" in err
    assert time.monotonic() - t0 < 5
    assert not (tmp_path / "report.md").exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_ctrl_c_swallowed_by_python_code_still_stops_reproduce(tmp_path, monkeypatch):
    """Any swallower, e.g. a bare ``except:`` around a conversion (as in CasADi's own helpers)."""
    reached = []

    def run(config):
        try:
            _ctrl_c()
            time.sleep(0)  # the handler runs by here
        except:  # noqa: E722  the library code under test swallows everything
            pass
        for _ in range(10_000):  # goes on working: the re-delivered interrupt stops it here
            time.sleep(0)
        reached.append("end")
        return _result("bare")

    _chapter(monkeypatch, "bare", run)
    with pytest.raises(ReproductionInterrupted, match="interrupted during bare"):
        reproduce(["bare"], RunConfig(outdir=tmp_path, progress=False))
    assert not reached


def test_after_reproduce_no_interrupt_is_delivered_again(tmp_path, monkeypatch):
    """The guard is gone once reproduce returns: a caller that drops the interrupt is not hit later."""

    def run(config):
        _ctrl_c()
        time.sleep(0)
        return _result("stop")

    _chapter(monkeypatch, "stop", run)
    try:
        reproduce(["stop"], RunConfig(outdir=tmp_path, progress=False))
    except ReproductionInterrupted as exc:
        assert exc.chapter == "stop"
    gc.collect()
    for _ in range(1000):  # a stray re-delivery would raise KeyboardInterrupt here
        time.sleep(0)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    _chapter(monkeypatch, "fine", lambda config: _result("fine"))
    path, results = reproduce(["fine"], RunConfig(outdir=tmp_path, progress=False))
    assert path.name == "report.md" and [r.chapter for r in results] == ["fine"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def _fake_compiler(tmp_path: Path, body: str) -> str:
    cc = tmp_path / "fake-cc"
    cc.write_text(f"#!/bin/sh\n{body}\n")
    cc.chmod(cc.stat().st_mode | stat.S_IEXEC)
    return str(cc)


@pytest.mark.parametrize(
    "body",
    [
        "kill -INT $PPID\nsleep 30",  # Ctrl-C reaches this process while it waits for the compiler
        "kill -INT $$\nsleep 30",  # only the compiler gets it (it dies by SIGINT)
    ],
    ids=["python", "compiler"],
)
def test_ctrl_c_during_a_compile_is_an_interrupt_and_leaves_no_file(tmp_path, monkeypatch, body):
    cache = tmp_path / "cache"
    monkeypatch.setenv("GPSAFE_CACHE_DIR", str(cache))
    monkeypatch.setenv("CC", _fake_compiler(tmp_path, body))
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        _cc.shared_library("int f(void) { return 1; }\n", stem="probe")
    assert time.monotonic() - t0 < 10
    assert [p.name for p in (cache / "native").iterdir()] == []  # no .c/.so under a final name, no temp dir


def test_a_compiled_library_keeps_its_complete_source(tmp_path, monkeypatch):
    monkeypatch.setenv("GPSAFE_CACHE_DIR", str(tmp_path))
    src = "int f(void) { return 1; }\n"
    lib = _cc.shared_library(src, stem="probe")
    assert lib.with_suffix(".c").read_text() == src
    lib.with_suffix(".c").write_text(src[:5])  # truncated by an older version: repaired on reuse
    assert _cc.shared_library(src, stem="probe") == lib
    assert lib.with_suffix(".c").read_text() == src
    assert sorted(p.name for p in lib.parent.iterdir()) == sorted([lib.name, lib.with_suffix(".c").name])
