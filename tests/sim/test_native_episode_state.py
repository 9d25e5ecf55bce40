"""Controller state and online GP learning inside the C++ episode, against a plain Python loop.

The reference loop below does by hand what the core does: the NativePlant stepped from Python,
the CasADi policy and learner evaluated numerically, the GP input from ``gp_input`` and new
points through the models' public ``add``. Bad shapes and values must be clear errors; the
cases that could crash the interpreter run in a child process with a timeout.
"""

from __future__ import annotations

import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from gpsafe.learning import CompoundGP, GaussianProcess
from gpsafe.sim.episode import gp_input, gp_input_size, learn_points_size, run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants

DT = 0.05
MASS = 1650.0


def _gps() -> list:
    """A plain GP and a compound [1, u] GP of the ACC, fitted on fixed data (fresh objects)."""
    rng = np.random.default_rng(0)
    X = rng.uniform([15, 20], [30, 120], size=(20, 2))
    U = rng.uniform(-3000, 3000, size=(20, 1))
    plain = GaussianProcess(length_scale=[5.0, 50.0], noise_std=0.1).fit(X, 0.01 * (X[:, 0] - 22.0))
    compound = CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(
        X, U, -0.05 * (X[:, 0] - 22.0) + 1e-4 * U[:, 0]
    )
    return [plain, compound]


def _pi_policy(G: int) -> ca.Function:
    """PI speed law with the GP means in it; s = [integral of the speed error, step counter]."""
    x, t, g, s = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", G), ca.MX.sym("s", 2)
    e = 24.0 - x[0]
    u = 0.5 * MASS * e + 200.0 * s[0]
    diag = [e, s[0]]
    if G:  # GP 0 (1 part: mean, var), GP 1 (2 parts: means, 2x2 cov)
        u = u + 500.0 * g[0] - 1e3 * g[2]
        diag += [g[1], g[4], g[7]]
    s_next = ca.vertcat(s[0] + DT * e, s[1] + 1.0)
    return ca.Function(
        "pi_policy", [x, t, g, s], [u, ca.vertcat(*diag), s_next], ["x", "t", "g", "s"], ["u", "d", "s_next"]
    )


def _learner() -> ca.Function:
    """GP 0 learns at steps 3, 6, ..., GP 1 at 1, 4, 7, ... (the counter s[1] is the step)."""
    x, t, s, u = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("s", 2), ca.MX.sym("u_prev")
    phase = ca.fmod(s[1], 3.0)
    flags = ca.vertcat(ca.if_else(phase == 0, 1.0, 0.0), ca.if_else(phase == 1, 1.0, 0.0))
    y_plain = 0.01 * (x[0] - 22.0) + 0.001 * ca.sin(t)
    y_compound = -0.05 * (x[0] - 22.0) + 1e-4 * u
    points = ca.vertcat(x, y_plain, x, 1.0, u, y_compound)  # [x, y] then [x, (1, u), y]
    return ca.Function(
        "learner", [x, t, s, u], [flags, points], ["x", "t", "s", "u_prev"], ["flags", "points"]
    )


def _fault() -> ca.Function:
    t, u = ca.MX.sym("t"), ca.MX.sym("u")
    return ca.Function("fault", [t, u], [ca.if_else(t >= 1.0, 0.8 * u + 100.0, u)])


def _num(v) -> np.ndarray:
    return np.asarray(v, dtype=float).reshape(-1)


def _add(gp, seg: np.ndarray, n: int) -> None:
    """One learner segment into a model, through its public Python API."""
    if isinstance(gp, CompoundGP):
        assert seg[n] == 1.0  # the weights are [1, u]; CompoundGP.add builds them from u
        gp.add(seg[:n], seg[n + 1 : n + gp.n_parts], seg[-1])
    else:
        gp.add(seg[:n], seg[n])


def _python_loop(plant, policy, gps, x0, s0, steps, noise, learn=None, fault=None):
    """The reference: what run_native_episode does, step by step in Python."""
    n = plant.n_states
    plant.reset(x0)
    s = np.asarray(s0, dtype=float)
    xs, us, uas, ds, ss = [plant.x.copy()], [], [], [], [s.copy()]
    learned = np.zeros((steps, len(gps)), dtype=int)
    ua = None
    for k in range(steps):
        t = k * DT
        xm = plant.x + noise[k]
        if learn is not None and k >= 1:
            flags, pts = (_num(v) for v in learn(xm, t, s, ua))
            o = 0
            for j, gp in enumerate(gps):
                size = n + (gp.n_parts if gp.native.weighted else 0) + 1
                if flags[j] > 0.5:
                    _add(gp, pts[o : o + size], n)
                    learned[k, j] = 1
                o += size
        u, d, s_next = (_num(v) for v in policy(xm, t, gp_input(gps, xm), s))
        ua = _num(fault(t, u)) if fault is not None else u
        plant.advance(ua, DT)
        s = s_next
        xs.append(plant.x.copy())
        us.append(u)
        uas.append(ua)
        ds.append(d)
        ss.append(s.copy())
    return {
        "x": np.array(xs),
        "u": np.array(us),
        "ua": np.array(uas),
        "d": np.array(ds),
        "s": np.array(ss),
        "learned": learned,
    }


def _close(a, b) -> None:
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def test_stateful_policy_equals_the_python_loop():
    pm = plants.acc_ch6()
    gps = _gps()
    policy = _pi_policy(gp_input_size(gps))
    steps, s0 = 60, [0.5, 0.0]
    noise = np.random.default_rng(4).normal(size=(steps, 2)) * 0.01
    native = run_native_episode(
        NativePlant(pm.true),
        policy,
        steps * DT,
        DT,
        pm.x0,
        gps=gps,
        noise_std=0.01,
        seed=4,
        s0=s0,
        state_names=["integral", "count"],
    )
    ref = _python_loop(NativePlant(pm.true), policy, gps, pm.x0, s0, steps, noise)
    _close(native.x, ref["x"])
    _close(native.u_command, ref["u"])
    _close(np.column_stack(list(native.diagnostics.values())), ref["d"])
    _close(native.controller_state, ref["s"])
    assert native.controller_state.shape == (steps + 1, 2)
    np.testing.assert_array_equal(native.controller_state[0], s0)
    np.testing.assert_array_equal(native.controller_state[:, 1], np.arange(steps + 1))
    assert native.learned.shape == (steps, 2) and not native.learned.any()
    assert gps[0].n_train_ == 20 and gps[1].n_train_ == 20  # nothing learned without a learner
    assert abs(native.controller_state[-1, 0] - s0[0]) > 0.1  # the integrator really integrated
    traj = native.to_trajectory()
    np.testing.assert_array_equal(traj["s.integral"], native.controller_state[:, 0])
    np.testing.assert_array_equal(traj["s.count"], native.controller_state[:, 1])
    assert traj.meta["s0"] == s0
    # default names
    short = run_native_episode(NativePlant(pm.true), policy, 0.2, DT, pm.x0, gps=gps, s0=s0)
    assert short.controller_state_names == ("s0", "s1")
    assert "s.s1" in short.to_trajectory().columns


def test_online_learning_equals_the_python_loop():
    pm = plants.acc_ch6()
    gps_native, gps_ref = _gps(), _gps()
    policy, learn = _pi_policy(gp_input_size(gps_native)), _learner()
    assert learn_points_size(gps_native, 2) == learn.numel_out(1) == 8
    steps, s0 = 60, [0.0, 0.0]
    noise = np.random.default_rng(5).normal(size=(steps, 2)) * 0.01
    native = run_native_episode(
        NativePlant(pm.true),
        policy,
        steps * DT,
        DT,
        pm.x0,
        fault=_fault(),
        gps=gps_native,
        noise_std=0.01,
        seed=5,
        s0=s0,
        learn=learn,
    )
    ref = _python_loop(
        NativePlant(pm.true), policy, gps_ref, pm.x0, s0, steps, noise, learn=learn, fault=_fault()
    )
    _close(native.x, ref["x"])
    _close(native.u_command, ref["u"])
    _close(native.u_applied, ref["ua"])
    _close(np.column_stack(list(native.diagnostics.values())), ref["d"])
    _close(native.controller_state, ref["s"])
    np.testing.assert_array_equal(native.learned, ref["learned"])
    k = np.arange(steps)
    np.testing.assert_array_equal(native.learned[:, 0], (k >= 1) & (k % 3 == 0))
    np.testing.assert_array_equal(native.learned[:, 1], (k >= 1) & (k % 3 == 1))
    for a, b, added in zip(gps_native, gps_ref, native.learned.sum(axis=0), strict=True):
        assert a.native.size == b.native.size == a.n_train_ == 20 + added
        _close(a.native.X, b.native.X)
        _close(a.native.W, b.native.W)
        _close(a.native.y, b.native.y)
    # the learnt points are the measured states (so the GP changed what the controller did)
    rows = np.flatnonzero(native.learned[:, 0])
    _close(gps_native[0].X_train_[20:], native.x_measured[rows])
    # the compound GP's weights are [1, u applied over the step before]
    rows = np.flatnonzero(native.learned[:, 1])
    _close(gps_native[1].native.W[20:, 1], native.u_applied[rows - 1, 0])
    assert np.any(native.u_applied != native.u_command)  # the fault acted


def test_learning_without_controller_state():
    """A (x, t, g) policy with a learner whose s input has 0 entries; the flag comes from t."""
    pm = plants.acc_ch6()
    gps_native, gps_ref = [_gps()[0]], [_gps()[0]]
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 2)
    policy = ca.Function("p", [x, t, g], [0.5 * MASS * (24.0 - x[0]) + 500.0 * g[0], g[1]])
    s, u = ca.MX.sym("s", 0), ca.MX.sym("u")
    step = ca.floor(t / DT + 0.5)
    learn = ca.Function(
        "l",
        [x, t, s, u],
        [ca.if_else(ca.fmod(step, 3.0) == 0, 1.0, 0.0), ca.vertcat(x, 0.01 * (x[0] - 22.0))],
    )
    steps = 30
    native = run_native_episode(
        NativePlant(pm.true), policy, steps * DT, DT, pm.x0, gps=gps_native, learn=learn
    )
    assert native.controller_state.shape == (steps + 1, 0)

    def with_state(xx, tt, gg, ss):  # the reference loop's form
        return (*policy(xx, tt, gg), ss)

    ref = _python_loop(
        NativePlant(pm.true), with_state, gps_ref, pm.x0, [], steps, np.zeros((steps, 2)), learn
    )
    _close(native.x, ref["x"])
    np.testing.assert_array_equal(native.learned, ref["learned"])
    assert native.learned.sum() == 9
    _close(gps_native[0].native.X, gps_ref[0].native.X)
    _close(gps_native[0].native.y, gps_ref[0].native.y)


def test_stateless_policy_keeps_its_form():
    pm = plants.acc_ch6()
    x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
    policy = ca.Function("p", [x, t, g], [0.5 * MASS * (24.0 - x[0]), t])
    r = run_native_episode(NativePlant(pm.true), policy, 0.5, DT, pm.x0, gps=())
    assert r.controller_state.shape == (11, 0) and r.learned.shape == (10, 0)
    assert not any(c.startswith("s.") for c in r.to_trajectory().columns)
    with pytest.raises(ValueError, match="no controller state"):
        run_native_episode(NativePlant(pm.true), policy, 0.5, DT, pm.x0, s0=[0.0])


def test_public_accessors():
    plain, compound = _gps()
    assert plain.n_parts == 1 and compound.n_parts == 2
    assert CompoundGP(n_inputs=3).n_parts == 4 and GaussianProcess().n_parts == 1  # known before fit
    assert plain.native.size == 20 and compound.native.weighted and not plain.native.weighted
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        GaussianProcess().native  # noqa: B018
    plant = NativePlant(plants.acc_ch6().true)
    assert plant.native.n_states == 2
    # the episode helpers accept the models or their cores
    x = np.array([20.0, 50.0])
    np.testing.assert_array_equal(
        gp_input([plain, compound], x), gp_input([plain.native, compound.native], x)
    )
    assert gp_input_size([plain, compound]) == gp_input_size([plain.native, compound.native]) == 1 + 1 + 2 + 4


# ----------------------------------------------------------------- child processes

_SETUP = """
import threading, time
import casadi as ca
import numpy as np
from gpsafe import _core
from gpsafe.learning import CompoundGP, GaussianProcess
from gpsafe.sim.episode import compile_function, run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import plants

pm = plants.acc_ch6()
rng = np.random.default_rng(0)
X = rng.uniform([15, 20], [30, 120], size=(20, 2))
U = rng.uniform(-3000, 3000, size=(20, 1))
plain = GaussianProcess(length_scale=[5.0, 50.0], noise_std=0.1).fit(X, 0.01 * (X[:, 0] - 22.0))
compound = CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(
    X, U, -0.05 * X[:, 0] + 1e-4 * U[:, 0])
x, t, u = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("u")
s2 = ca.MX.sym("s", 2)

def policy_for(G, s_next=None):
    g = ca.MX.sym("g", G)
    nxt = ca.vertcat(s2[0] + 0.01 * (24 - x[0]), s2[1] + 1) if s_next is None else s_next
    return ca.Function("p", [x, t, g, s2], [-300.0 * (x[0] - 24.0) + 10.0 * s2[0], t, nxt])

def learner(flags, points):
    return ca.Function("l", [x, t, s2, u], [flags, points])

def report(name, call):
    try:
        call()
        print(name, "ACCEPTED")
    except Exception as e:
        print(name, "RAISED", type(e).__name__, str(e).replace(chr(10), " "))
"""


def line_of(stdout: str, name: str) -> str:
    return next((ln for ln in stdout.splitlines() if ln.startswith(name + " ")), "")


_BAD_INPUTS = """
P = policy_for(8)  # gps [plain, compound]: G = (1 + 1) + (2 + 4)
gps = [plain, compound]
good_points = ca.vertcat(x, 0.0, x, 1.0, u, 0.0)
run = lambda **kw: run_native_episode(NativePlant(pm.true), kw.pop("policy", P), 0.5, 0.05, pm.x0, **kw)
report("missing s0", lambda: run(gps=gps))
report("wrong s0 size", lambda: run(gps=gps, s0=[0.0]))
report("nan s0", lambda: run(gps=gps, s0=[np.nan, 0.0]))
report("wrong state names", lambda: run(gps=gps, s0=[0.0, 0.0], state_names=["a"]))
cp = compile_function(P)
core = lambda s0, learn=None: _core.run_episode(
    NativePlant(pm.true).native, cp, None, [plain.native, compound.native], pm.x0, 0.0, 0.05, 10,
    np.zeros((0, 0)), s0, learn)
report("core wrong s0", lambda: core(np.zeros(3)))
report("core empty s0", lambda: core(np.zeros(0)))
report("core nan s0", lambda: core(np.array([0.0, np.inf])))
report("core wide learner", lambda: core(np.zeros(2), compile_function(learner(ca.DM.ones(2), ca.DM.zeros(9)))))
report("learn wrong K", lambda: run(gps=gps, s0=[0.0, 0.0], learn=learner(ca.DM.ones(1), good_points)))
report("learn wrong points", lambda: run(gps=gps, s0=[0.0, 0.0], learn=learner(ca.DM.ones(2), ca.DM.zeros(7))))
report("learn three inputs", lambda: run(gps=gps, s0=[0.0, 0.0],
       learn=ca.Function("l3", [x, t, s2], [ca.DM.ones(2), ca.vertcat(x, 0.0, x, 1.0, 0.0, 0.0)])))
report("learn wrong s", lambda: run(gps=gps, s0=[0.0, 0.0],
       learn=ca.Function("ls", [x, t, ca.MX.sym("s", 3), u], [ca.DM.ones(2), good_points])))
report("learn without gps", lambda: run(policy=policy_for(0), s0=[0.0, 0.0],
       learn=ca.Function("l0", [x, t, s2, u], [ca.DM.ones(0), ca.DM.zeros(0)])))
report("policy wide s_next", lambda: run(gps=gps, s0=[0.0, 0.0], policy=policy_for(8, ca.vertcat(s2, 0))))
report("policy 4 in 2 out", lambda: run(gps=gps, s0=[0.0, 0.0],
       policy=ca.Function("p42", [x, t, ca.MX.sym("g", 8), s2], [0.0, t])))
report("nan s_next", lambda: run(gps=gps, s0=[0.0, 0.0],
       policy=policy_for(8, ca.vertcat(ca.if_else(t > 0.32, ca.log(-1.0 - x[0] ** 2), 0.0), s2[1]))))
n0 = (plain.n_train_, compound.n_train_)
at_two = ca.if_else(s2[1] == 2, 1.0, 0.0)
report("nan point", lambda: run(gps=gps, s0=[0.0, 0.0], learn=learner(ca.vertcat(0.0, at_two),
       ca.vertcat(x, 0.0, x, 1.0, u, ca.if_else(s2[1] == 2, np.nan, 0.0)))))
report("nan weight", lambda: run(gps=gps, s0=[0.0, 0.0], learn=learner(ca.vertcat(0.0, at_two),
       ca.vertcat(x, 0.0, x, ca.inf, u, 0.0))))
report("nan flag", lambda: run(gps=gps, s0=[0.0, 0.0], learn=learner(ca.vertcat(0.0, ca.if_else(s2[1] == 4, np.nan, 0.0)),
       good_points)))
print("SIZES", n0 == (plain.n_train_, compound.n_train_))
# unflagged segments may be anything, and the GPs are usable afterwards
r = run(gps=gps, s0=[0.0, 0.0], learn=learner(ca.vertcat(at_two, 0.0), ca.vertcat(x, 0.0, x, np.nan, u, np.nan)))
print("UNFLAGGED", r.learned.sum(), plain.n_train_ - n0[0], compound.n_train_ - n0[1], plain.predict([[20.0, 50.0]]))
"""

_EXCLUSIVE = """
compound = CompoundGP(n_inputs=1, f_length_scale=5.0, g_length_scale=5.0, g_signal_std=1e-3).fit(
    X, U, -0.05 * X[:, 0] + 1e-4 * U[:, 0])  # fresh: 20 points
gps = [compound]
P = policy_for(6)
learn = learner(ca.vertcat(ca.if_else(s2[1] == 1, 1.0, 0.0)), ca.vertcat(x, 1.0, u, 0.0))
def episode(t_final, **kw):
    return run_native_episode(NativePlant(pm.true), P, t_final, 0.01, pm.x0, gps=gps, s0=[0.0, 0.0], **kw)
episode(0.05, learn=learn)  # compile first (and one point learnt)
out = {}
def run():
    try:
        out["result"] = episode(200.0, learn=learn)
    except Exception as e:
        out["error"] = e
worker = threading.Thread(target=run)
worker.start()
probe = lambda: compound.predict([[20.0, 50.0]], [[0.0]])
while worker.is_alive():
    try:
        probe()
    except _core.ConcurrentUseError as e:
        print("predict REFUSED", isinstance(e, RuntimeError), e)
        break
    time.sleep(0.0005)
held = worker.is_alive()
for name, call in [("posterior", lambda: compound.posterior([20.0, 50.0])), ("X", lambda: compound.native.X),
                   ("add", lambda: compound.add([20.0, 50.0], [1.0], 0.0)), ("refactor", compound.refactor),
                   ("reader episode", lambda: episode(0.05))]:
    try:
        call()
        print(name, "ACCEPTED", worker.is_alive())
    except _core.ConcurrentUseError as e:
        print(name, "REFUSED")
worker.join()
assert "error" not in out, out
print("HELD", held, "SIZE", compound.n_train_, out["result"].learned.sum())
print("AFTER", np.isfinite(probe()).all())
print("EXIT OK")
"""


@pytest.fixture(scope="module")
def child() -> subprocess.CompletedProcess:
    """Both child scripts in one interpreter (its imports cost seconds); exit code 0 means no crash."""
    r = subprocess.run(
        [sys.executable, "-c", _SETUP + _BAD_INPUTS + _EXCLUSIVE], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, (r.returncode, r.stdout[-2000:], r.stderr[-3000:])
    assert "EXIT OK" in r.stdout, r.stdout
    return r


def test_bad_state_and_learner_are_clear_errors(child):
    r = child
    expected = {
        "missing s0": ("ValueError", "pass s0="),
        "wrong s0 size": ("ValueError", "s0 has 1 entries"),
        "nan s0": ("ValueError", "finite"),
        "wrong state names": ("ValueError", "state names"),
        "core wrong s0": ("ValueError", "s0 has 3 entries"),
        "core empty s0": ("ValueError", "s0 has 0 entries"),
        "core nan s0": ("ValueError", "s0 must be finite"),
        "core wide learner": ("ValueError", "the GPs need 8"),
        "learn wrong K": ("ValueError", "one per GP (2)"),
        "learn wrong points": ("ValueError", "the GPs need 8"),
        "learn three inputs": ("ValueError", "(x, t, s, u_prev)"),
        "learn wrong s": ("ValueError", "must take inputs of sizes (2, 1, 2, 1)"),
        "learn without gps": ("ValueError", "at least one GP"),
        "policy wide s_next": ("ValueError", "must take inputs"),
        "policy 4 in 2 out": ("ValueError", "(x, t, g, s) to (u, diagnostics, s_next)"),
        "nan s_next": ("RuntimeError", "non-finite controller state at step 7"),
        "nan point": ("RuntimeError", "for GP 1 could not be added at step 2"),
        "nan weight": ("RuntimeError", "for GP 1 could not be added at step 2"),
        "nan flag": ("RuntimeError", "non-finite flag for GP 1 at step 4"),
    }
    for name, (kind, text) in expected.items():
        line = line_of(r.stdout, name)
        assert f"RAISED {kind}" in line and text in line, (name, line, r.stdout)
    assert "SIZES True" in r.stdout
    assert "UNFLAGGED 1 1 0" in r.stdout, r.stdout


def test_a_learning_episode_holds_its_gps_exclusively(child):
    r = child
    assert "predict REFUSED True" in r.stdout, r.stdout
    assert "HELD True" in r.stdout, r.stdout  # the later probes ran while the episode still held the GP
    for name in ("posterior", "X", "add", "refactor", "reader episode"):
        assert f"{name} REFUSED" in r.stdout, (name, r.stdout)
    assert "SIZE 22 1" in r.stdout and "AFTER True" in r.stdout and "EXIT OK" in r.stdout, r.stdout
