"""Issue 24 for barriers: a Ctrl-C while a user script builds HOCBFs/CLFs (CasADi graph work, where
CasADi's SWIG wrappers swallow a KeyboardInterrupt) is never lost; ``alphas`` that are not
class-K functions are refused naming the argument (TypeError)."""

from __future__ import annotations

import os
import signal
import time

import casadi as ca
import pytest
from ctrl_c import arm_ctrl_c_in_casadi, needs_default_sigint

from gpsafe.barriers import CLF, HOCBF
from gpsafe.systems import acc_ch6


@pytest.fixture(scope="module")
def acc():
    return acc_ch6()


@pytest.fixture
def ctrl_c_in_casadi(monkeypatch):
    return arm_ctrl_c_in_casadi(monkeypatch)


def _casadi_work(x):
    """MX arithmetic with numpy operands (what the filter builders do), inside a barrier's build."""
    import numpy as np

    e = ca.MX.sym("e", 2)
    for k in range(50):
        e = e + np.full(2, 1e-3 * k)
    return x[1] - 1.8 * x[0]


@needs_default_sigint
@pytest.mark.parametrize("kind", ["hocbf", "clf"])
def test_ctrl_c_swallowed_by_casadi_during_a_build_still_interrupts(acc, ctrl_c_in_casadi, kind):
    x = acc.nominal.x
    ctrl_c_in_casadi["arm"] = True
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):  # before: swallowed, the build returned and the script went on
        if kind == "hocbf":
            HOCBF(acc.nominal, lambda x: _casadi_work(x), 1.0)
        else:
            CLF(acc.nominal, lambda x: (_casadi_work(x) - x[1]) ** 2 + (x[0] - 20.0) ** 2)
    assert ctrl_c_in_casadi["signalled"] and time.monotonic() - t0 < 10
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    for _ in range(2000):  # nothing is re-delivered afterwards
        time.sleep(0)
    HOCBF(acc.nominal, x[1] - 1.8 * x[0], 1.0)  # and the next build is not interrupted


@needs_default_sigint
def test_the_casadi_helper_really_swallows_the_interrupt(ctrl_c_in_casadi):
    """The upstream behaviour the guard exists for (without a guard the Ctrl-C is gone)."""
    import numpy as np

    ctrl_c_in_casadi["arm"] = True
    try:
        e = ca.MX.sym("e", 2)
        for k in range(20):
            e = e + np.full(2, 1e-3 * k)
    except KeyboardInterrupt:
        pytest.skip("this CasADi propagates an interrupt raised in its conversion helpers")
    assert ctrl_c_in_casadi["signalled"]


@needs_default_sigint
def test_a_callers_own_handler_and_a_caught_interrupt_are_left_alone(acc):
    """The guard does not replace a caller's SIGINT handler, and a Ctrl-C the caller catches is
    not delivered again after the call."""
    x = acc.nominal.x
    seen = []
    previous = signal.signal(signal.SIGINT, lambda s, f: seen.append(s))
    try:
        HOCBF(acc.nominal, x[1] - 1.8 * x[0], 1.0)
        assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    try:
        HOCBF(acc.nominal, lambda x: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0))[1] or x[1], 1.0)
    except KeyboardInterrupt:
        pass
    for _ in range(2000):
        time.sleep(0)


@pytest.mark.parametrize(
    ("alphas", "match"),
    [
        (
            "linear",
            r"alphas must be a number \(the gain of a linear class-K function\), a ClassK .*got 'linear'",
        ),
        (True, r"alphas must be a number .*got True"),
        ([1.0, "linear"], r"alphas\[1\] must be a number .*got 'linear'"),
        ([1.0, None], r"alphas\[1\]: cannot use None as a class-K function"),
        (object(), r"alphas must be a number .*got <object object"),
    ],
)
def test_alphas_that_are_not_class_k_are_refused_naming_the_argument(acc, alphas, match):
    x = acc.nominal.x  # h = z - 10: relative degree 2
    with pytest.raises(TypeError, match=match):
        HOCBF(acc.nominal, x[1] - 10.0, alphas)


_LOOP = """
import time
from gpsafe.barriers import HOCBF
from gpsafe.systems import acc_ch6
pm = acc_ch6()
h = pm.nominal.x[1] - 10.0  # CasADi arithmetic in the script itself is outside gpsafe's guard
print("ready", flush=True)
t0, n = time.monotonic(), 0
while time.monotonic() - t0 < 20.0:
    HOCBF(pm.nominal, h, [0.5 + 1e-3 * n, 1.0])
    n += 1
print("finished", n, flush=True)
"""


@needs_default_sigint
def test_ctrl_c_stops_a_script_that_builds_hocbfs_in_a_loop():
    """The reported case: a user script building HOCBFs in a loop, Ctrl-C at some instant. Before
    the guard it finished its loop and exited 0 in 2 of 8 runs of this script (5 of 8 when the
    script also builds its expression in the loop); now never. (The
    script's own CasADi arithmetic is outside the guard — CasADi may swallow a Ctrl-C there — so
    the barrier expression is built once, before the loop.)"""
    import subprocess
    import sys

    for k in range(5):
        p = subprocess.Popen(
            [sys.executable, "-c", _LOOP], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        assert p.stdout.readline().strip() == "ready"
        time.sleep(0.2 + 0.29 * k)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        assert p.returncode != 0 and "finished" not in out, (k, p.returncode, out, err[-500:])
        assert "KeyboardInterrupt" in err or "Interrupt" in err
