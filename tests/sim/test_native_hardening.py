"""Issue 11: the native episode and plant must not crash, race or accept bad settings.

Crash cases (a fault model of two outputs read past its result array; another thread's
``gp.add()`` during an episode freed what the episode read; two episodes on one plant) run in a
child process with a timeout, so a regression fails the test instead of killing pytest.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import casadi as ca
import numpy as np
import pytest

from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants

# Shared by the children: the ACC plant, a linear policy of (x, t, g) with the GP mean in it,
# and a GP fitted on fixed data.
_SETUP = """
import threading, time
import casadi as ca
import numpy as np
from gpsafe import _core
from gpsafe.learning import CompoundGP
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants

pm = plants.acc_ch6()
rng = np.random.default_rng(0)
X = rng.uniform([15, 20], [30, 120], size=(30, 2))
U = rng.uniform(-3000, 3000, size=(30, 1))
gp = CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(
    X, U, -0.05 * X[:, 0] + 1e-4 * U[:, 0])
x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 6)
policy = ca.Function("lin", [x, t, g], [-300.0 * (x[0] - 24.0) + 10.0 * g[0], ca.vertcat(t, g[2])])

def episode(plant, t_final):
    return run_native_episode(plant, policy, t_final, 0.01, pm.x0, gps=[gp])

def wait_until_held(probe, worker):
    # poll until the episode in `worker` holds its objects (probe raises ConcurrentUseError)
    while worker.is_alive():
        try:
            probe()
        except _core.ConcurrentUseError:
            return
        time.sleep(0.0005)
    raise AssertionError("the episode ended before it was seen holding its objects")
"""


def run_child(code: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _SETUP + code], capture_output=True, text=True, timeout=timeout
    )


def check(r: subprocess.CompletedProcess, *expected: str) -> None:
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])
    for text in expected:
        assert text in r.stdout, (text, r.stdout, r.stderr[-2000:])


def test_fault_or_policy_of_the_wrong_shape_is_refused_before_the_first_step():
    code = """
tt, u = ca.MX.sym("t"), ca.MX.sym("u")
bad = {
    "fault with two outputs": dict(fault=ca.Function("f2", [tt, u], [u, u])),
    "fault with a wide output": dict(fault=ca.Function("fw", [tt, u], [ca.vertcat(u, u)])),
    "fault with three inputs": dict(fault=ca.Function("f3", [tt, u, ca.MX.sym("z")], [u])),
}
for name, kw in bad.items():
    try:
        run_native_episode(NativePlant(pm.true), policy, 0.5, 0.01, pm.x0, gps=[gp], **kw)
    except ValueError as e:
        print(name, "RAISED", e)
x3 = ca.MX.sym("x", 3)
policies = {
    "policy with three outputs": ca.Function("p3", [x, t, g], [0.0, t, t]),
    "policy with a wide u": ca.Function("pw", [x, t, g], [ca.vertcat(x[0], x[1]), t]),
    "policy of a 3-state x": ca.Function("px", [x3, t, g], [x3[0], t]),
}
for name, p in policies.items():
    try:
        run_native_episode(NativePlant(pm.true), p, 0.5, 0.01, pm.x0, gps=[gp])
    except ValueError as e:
        print(name, "RAISED", e)
print("EXIT OK")
"""
    r = run_child(code)
    check(r, "EXIT OK")
    for name in (
        "fault with two outputs",
        "fault with a wide output",
        "fault with three inputs",
        "policy with three outputs",
        "policy with a wide u",
        "policy of a 3-state x",
    ):
        line = next((ln for ln in r.stdout.splitlines() if ln.startswith(name)), "")
        assert "RAISED" in line and "must" in line, (name, r.stdout)


def test_gp_changes_from_another_thread_are_refused_while_an_episode_reads_it():
    code = """
reference = episode(NativePlant(pm.true), 300.0)
out = {}
def run():
    try:
        out["result"] = episode(NativePlant(pm.true), 300.0)
    except Exception as e:
        out["error"] = e
worker = threading.Thread(target=run)
worker.start()
wait_until_held(gp.refactor, worker)  # refactor leaves the model as it was
for name, call in [("add", lambda: gp.add([20.0, 50.0], [1.0], 0.0)), ("remove", lambda: gp.remove(0)),
                   ("refactor", gp.refactor)]:
    try:
        call()
        print(name, "ACCEPTED", worker.is_alive())
    except _core.ConcurrentUseError as e:
        print(name, "REFUSED", isinstance(e, RuntimeError), e)
mean, cov = gp.posterior([20.0, 50.0])  # reading is fine
worker.join()
assert "error" not in out, out
np.testing.assert_array_equal(out["result"].x, reference.x)
gp.add([20.0, 50.0], [1.0], 0.0)  # free again afterwards
print("EXIT OK", gp.n_train_)
"""
    r = run_child(code)
    check(r, "add REFUSED True", "remove REFUSED True", "refactor REFUSED True", "EXIT OK 31")


def test_one_plant_in_two_threads_refuses_the_second_and_keeps_the_first_right():
    code = """
reference = episode(NativePlant(pm.true), 300.0)
shared = NativePlant(pm.true)
out = {}
def run(key):
    try:
        out[key] = episode(shared, 300.0)
    except Exception as e:
        out[key] = e
first = threading.Thread(target=run, args=("first",))
first.start()
wait_until_held(lambda: shared.x, first)
try:  # at once: the first episode is seen holding the plant (a later try races with its end)
    shared.advance([0.0], 0.01)
except _core.ConcurrentUseError as e:
    print("advance REFUSED", e)
run("second")  # same plant, from the main thread
first.join()
print("second", type(out["second"]).__name__, out["second"])
np.testing.assert_array_equal(out["first"].x, reference.x)
# another plant in parallel, reading the same GP: both right
other = {}
def run_other(key):
    other[key] = episode(NativePlant(pm.true), 10.0)
threads = [threading.Thread(target=run_other, args=(k,)) for k in "ab"]
for th in threads: th.start()
for th in threads: th.join()
short = episode(NativePlant(pm.true), 10.0)
for k in "ab":
    np.testing.assert_array_equal(other[k].x, short.x)
print("EXIT OK")
"""
    r = run_child(code)
    check(r, "advance REFUSED", "second ConcurrentUseError", "EXIT OK")


def test_ctrl_c_stops_a_native_episode():
    """The loop held no GIL-aware check: a long episode in the main thread ignored Ctrl-C."""
    code = """
import sys
episode(NativePlant(pm.true), 0.05)  # compile first
print("START", flush=True)
t0 = time.perf_counter()
try:
    episode(NativePlant(pm.true), 20000.0)  # 2e6 steps: many seconds
    print("FINISHED", flush=True)
except KeyboardInterrupt:
    print("INTERRUPTED", time.perf_counter() - t0, flush=True)
"""
    child = subprocess.Popen(
        [sys.executable, "-c", _SETUP + code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert child.stdout.readline().strip() == "START"
        time.sleep(1.0)
        sent = time.perf_counter()
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=60)
        latency = time.perf_counter() - sent
    finally:
        child.kill()
    assert "INTERRUPTED" in out, (out, err[-2000:])
    assert child.returncode == 0
    assert latency < 10.0


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"rtol": float("inf")}, ValueError),
        ({"rtol": float("nan")}, ValueError),
        ({"rtol": 0.0}, ValueError),
        ({"atol": -1e-9}, ValueError),
        ({"atol": float("inf")}, ValueError),
        ({"rtol": "1e-6"}, TypeError),
        ({"max_steps": 0}, ValueError),
        ({"max_steps": 1.5}, TypeError),
        ({"max_steps": True}, TypeError),
    ],
)
def test_native_plant_refuses_bad_tolerances(kwargs, error):
    with pytest.raises(error):
        NativePlant(plants.acc_ch6().true, **kwargs)


def test_native_plant_accepts_numpy_settings_and_refuses_invisible_steps():
    plant = NativePlant(plants.acc_ch6().true, rtol=np.float64(1e-10), max_steps=np.int64(5000))
    plant.reset([20.0, 100.0], t0=1e6)
    with pytest.raises(ValueError, match="resolution"):
        plant.advance([0.0], 1e-12)  # t + dt == t
    assert plant.t == 1e6
    with pytest.raises(ValueError):
        plant.advance([0.0], float("inf"))


def test_episode_horizon_beyond_the_core_counter_is_refused():
    pm = plants.acc_ch6()
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
    policy = ca.Function("p", [x, t, g], [0.0, t])
    with pytest.raises(ValueError, match="steps"):
        run_native_episode(NativePlant(pm.true), policy, 1e15, 0.01, pm.x0)
