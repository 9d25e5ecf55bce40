"""One scenario, two engines, one result (issue 23): ``run_scenario(..., engine="native")`` runs the
C++ episode on the same draw (x0, parameters, fault, noise) as the Python loop and returns the same
Trajectory (columns, values to 1e-8 of each column's scale) and the same Outcome; ``"auto"``
chooses and says why; the native plant is built once per process and takes each draw's parameters.

The reference is the Python loop (:func:`gpsafe.sim.simulate`), which splits a control interval
where a fault starts or ends; the native engine cuts the episode there and integrates that
interval's pieces itself, written apart from the loop."""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np
import pytest
from engines import same_run

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.faults import ActuatorFault, MeasurementNoise
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory
from gpsafe.protocols import ControlOutput
from gpsafe.scenario import Scenario
from gpsafe.sim import run_scenario, scenario_plant, simulate
from gpsafe.sim.native import NativePlant, cached_plant
from gpsafe.sim.scenario_run import native_unavailable

DT, T_FINAL = 0.05, 4.0

x, u, k = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("k")
CART = ControlAffineSystem(
    x, u, ca.vertcat(x[1], 0), ca.vertcat(0, 1), u_bounds=(-2, 2), state_names=("p", "v"), name="h6_cart"
)
TRUE = ControlAffineSystem(
    x,
    u,
    ca.vertcat(x[1], 0.4 - k * x[1]),
    ca.vertcat(0, 1),
    params=[(k, 0.0)],
    u_bounds=(-2, 2),
    state_names=("p", "v"),
    name="h6_true_cart",
)
WALL = {"wall": 3.0 - x[0]}


def push(t, xs):  # generic arithmetic: compiles into the C++ policy
    return 1.5 - 0.3 * xs[1]


def _realise(v):
    fault = ActuatorFault(v["onset"], gain=v["gain"], bias=v["bias"], end=v["onset"] + v["length"])
    return {"x0": [v["start"], 0.0], "params": {"k": v["k"]}, "fault": fault}


SPACE = {
    "start": (-0.5, 0.5),
    "k": (0.0, 0.5),
    "onset": (0.3, 2.5),
    "length": (0.5, 1.5),
    "gain": (0.5, 1.0),
    "bias": (0.0, 0.8),
}
SC = Scenario(
    "h6-cart",
    CART,
    TRUE,
    WALL,
    T_FINAL,
    DT,
    [0.0, 0.0],
    noise=MeasurementNoise(std=[1e-3, 2e-3], mean=[1e-4, 0.0]),
    space=SPACE,
    realise=_realise,
)
#: a fault starting and ending inside control intervals, and one on the grid (2.3 = 46 dt to 1 ulp)
OFF_GRID = {"start": 0.1, "k": 0.3, "onset": 1.013, "length": 0.7371, "gain": 0.7, "bias": 0.5}
ON_GRID = {"start": -0.2, "k": 0.1, "onset": 1.0, "length": 1.3, "gain": 0.6, "bias": 0.7}


@pytest.fixture(scope="module")
def controllers():
    """A GP-HOCBF and its fault-tolerant form (detection time 1.2 s: the policy's run-time state)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the wall barrier is singular at v = 0
        nominal = safety_filter(CART, WALL, alphas=[1.0, 2.0], reference=push)
        run = simulate(NativePlant(TRUE, params={"k": 0.2}), nominal, 3.0, DT, x0=[0.0, 0.0], progress=False)
    data = residuals_from_trajectory(run, ResidualTarget(nominal.barriers["wall"]), stop_at_violation=False)
    gp = GaussianProcess(length_scale=[2.0, 2.0], signal_std=1.0, noise_std=1e-3).fit(data.X, data.y)
    common = dict(gp=gp, psi=1.2, alphas=[1.0, 2.0], reference=push)
    return {
        "gp-hocbf": safety_filter(CART, WALL, "gp-hocbf", **common),
        "ft-gp-hocbf": safety_filter(CART, WALL, "ft-gp-hocbf", du_max=0.8, fault_time=1.2, **common),
    }


@pytest.mark.parametrize("method", ["gp-hocbf", "ft-gp-hocbf"])
def test_native_engine_equals_the_python_loop(controllers, method):
    ctrl = controllers[method]
    tp, tn = same_run(SC, ctrl, SC.draw_at(OFF_GRID, seed=1))
    # the fault changed the input inside intervals: the episode was cut at its start and its end
    assert tn.meta["episodes"] == 3
    applied = ~np.isclose(tp["u.u1"][:-1], tp["u_cmd.u1"][:-1], rtol=0, atol=1e-12)
    assert applied.any() and not applied.all()
    if method == "ft-gp-hocbf":  # the detection time is run-time state of the compiled policy
        assert np.all(tn["s.setting.fault_time"] == 1.2)
        active = tp["diag.fault_active"][:-1]
        assert active.min() == 0.0 and active.max() == 1.0
    _, tn = same_run(SC, ctrl, SC.draw_at(ON_GRID, seed=2))
    assert tn.meta["episodes"] == 3  # on the grid: cut at the instants, no piece integrated
    same_run(SC, ctrl, SC.draw(7))


def test_native_engine_without_fault_or_noise(controllers):
    import dataclasses

    sc = dataclasses.replace(SC, noise=None, space={}, realise=None, fault=None, x0=[0.2, 0.0])
    _, tn = same_run(sc, controllers["gp-hocbf"], sc.draw(0))
    assert tn.meta["episodes"] == 1 and not any(c.startswith(("y.", "fault.")) for c in tn.columns)


class _Proportional:
    """A user's controller in Python (no compiled policy)."""

    def reset(self):
        pass

    def step(self, t, xs):
        return ControlOutput(np.array([-xs[1]]), {})


def test_auto_says_which_engine_ran_and_why(controllers):
    import dataclasses

    ctrl = controllers["gp-hocbf"]
    d = SC.draw_at(OFF_GRID, seed=1)
    traj, _ = run_scenario(SC, ctrl, 1, draw=d, engine="auto")
    assert traj.meta["engine"] == "native"
    factory = dataclasses.replace(SC, plant=lambda: NativePlant(TRUE), params={})
    waving = ActuatorFault(1.0, bias=lambda t: 0.3 * np.cos(t))
    cases = [
        (factory, ctrl, factory.draw_at(OFF_GRID), "plant factory"),
        (SC, _Proportional(), d, "no compiled policy"),
    ]
    for sc, c, draw, why in cases:
        assert why in native_unavailable(sc, c, draw)
        traj, _ = run_scenario(sc, c, 0, draw=draw, engine="auto")
        assert traj.meta["engine"] == "python" and why in traj.meta["engine_reason"]
        with pytest.raises(ValueError, match=why):
            run_scenario(sc, c, 0, draw=draw, engine="native")
    # a fault varying in time: "auto" leaves it to the Python loop, "native" compiles it
    traj, _ = run_scenario(SC, ctrl, 0, draw=dataclasses.replace(d, fault=waving), engine="auto")
    assert traj.meta["engine"] == "python" and "varies in time" in traj.meta["engine_reason"]
    with pytest.raises(ValueError, match="engine must be one of"):
        run_scenario(SC, ctrl, 0, engine="C++")
    with pytest.raises(TypeError, match="run_scenario"):
        simulate(SC, ctrl, 1.0, DT)


def test_the_native_plant_is_built_once_and_takes_each_draws_parameters(controllers):
    """Runs on one cached plant equal runs on a fresh plant with the draw's parameters (and two
    draws differ): the cache keeps no parameter value of an earlier run."""
    ctrl = controllers["gp-hocbf"]
    lo, hi = SC.draw_at({**OFF_GRID, "k": 0.0}, seed=3), SC.draw_at({**OFF_GRID, "k": 0.5}, seed=3)
    p_lo = scenario_plant(SC, lo)
    assert p_lo.params["k"] == 0.0
    p_hi = scenario_plant(SC, hi)
    assert p_hi is p_lo and p_hi.params["k"] == 0.5
    assert cached_plant(TRUE) is p_lo and p_lo.params["k"] == 0.0  # defaults, then the given values
    runs = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for name, d in (("lo", lo), ("hi", hi), ("lo again", lo)):
            traj, _ = run_scenario(SC, ctrl, 3, draw=d)
            fresh = simulate(
                NativePlant(TRUE, params=d.params),
                ctrl,
                T_FINAL,
                DT,
                x0=d.x0,
                faults=d.fault,
                noise=SC.noise,
                seed=d.noise_seed,
                progress=False,
            )
            np.testing.assert_array_equal(traj.x, fresh.x, err_msg=name)
            runs[name] = traj.x
    assert np.array_equal(runs["lo"], runs["lo again"])
    assert np.max(np.abs(runs["lo"] - runs["hi"])) > 0.05  # the damping changes the run


def test_detection_delay_tells_each_run_its_detection_time(controllers):
    """``detection_delay``: the controller's detection time is the draw's onset plus the delay, set
    by name before each run (both engines), never without a fault; a filter without one is left be."""
    import dataclasses

    ft = controllers["ft-gp-hocbf"]
    sc = dataclasses.replace(SC, detection_delay=0.25)
    d = sc.draw_at(OFF_GRID, seed=1)
    try:
        tp, tn = same_run(sc, ft, d)
        assert ft.controller.fault_time == OFF_GRID["onset"] + 0.25
        active = tp["t"][:-1][tp["diag.fault_active"][:-1] > 0.5]
        assert active[0] == pytest.approx(1.3, abs=1e-12)  # the first instant >= 1.263
        assert np.all(tn["s.setting.fault_time"] == OFF_GRID["onset"] + 0.25)
        healthy, _ = run_scenario(sc, ft, 1, draw=dataclasses.replace(d, fault=None))
        assert not healthy["diag.fault_active"][:-1].any() and ft.controller.fault_time == math.inf
        run_scenario(sc, controllers["gp-hocbf"], 1, draw=d)  # no detection time: nothing to tell
    finally:
        ft.controller.set_run_values(fault_time=1.2)
    for bad in (-0.1, math.nan, "0.2", True):
        with pytest.raises(ValueError, match="detection_delay must be a finite number >= 0"):
            dataclasses.replace(SC, detection_delay=bad)


def test_several_faults_in_sequence(controllers):
    """A draw's fault may be a sequence (a later onset replaces an earlier fault on its inputs): a
    temporary bias, then a gain loss from inside an interval, in both engines."""
    import dataclasses

    faults = (ActuatorFault(0.5, bias=0.6, end=1.0), ActuatorFault(1.52, gain=0.7))
    sc = dataclasses.replace(SC, space={}, realise=None, fault=faults, params={"k": 0.2})
    d = sc.draw(0)
    assert d.fault == faults and d.onset == 0.5 and math.isnan(dataclasses.replace(d, fault=None).onset)
    tp, tn = same_run(sc, controllers["gp-hocbf"], d)
    assert tn.meta["episodes"] == 4  # from 0.5, from 1.0, the interval holding 1.52, after it
    theta = tp["fault.theta.u1"][:-1]
    assert theta[0] == 1.0 and theta[-1] == 0.7
    # a blip starting and ending inside one interval, a gain loss inside the last interval
    blips = (ActuatorFault(1.01, bias=0.8, end=1.03), ActuatorFault(3.97, gain=0.5))
    sc2 = dataclasses.replace(sc, fault=blips)
    tp, tn = same_run(sc2, controllers["gp-hocbf"], sc2.draw(0))
    assert tn.meta["episodes"] == 2  # cut after the blip; the last interval integrated in pieces
    assert np.all(tp["fault.bias.u1"][:-1] == 0.0)  # the blip holds at no control instant
    with pytest.raises(TypeError, match="fault must be an ActuatorFault, a sequence of them"):
        dataclasses.replace(SC, fault=[1.0, 2.0])
    bad = dataclasses.replace(SC, space={}, realise=None, fault=lambda rng: "bias")
    with pytest.raises(TypeError, match="not an ActuatorFault, a sequence of them or None"):
        bad.draw(0)


def test_a_run_that_fails_is_a_simulation_error_in_both_engines(controllers):
    """A true plant with a finite escape time: the integrator fails in both engines, as the
    Python loop's error type."""
    import dataclasses

    from gpsafe.protocols import SimulationError

    blow = ControlAffineSystem(
        x, u, ca.vertcat(x[1], 50.0 * x[1] ** 3), ca.vertcat(0, 1), u_bounds=(-2, 2), name="h6_escape"
    )
    sc = dataclasses.replace(SC, plant=blow, params={}, space={}, realise=None, x0=[0.0, 1.0], noise=None)
    for engine in ("python", "native"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            with pytest.raises(SimulationError, match="native engine" if engine == "native" else "plant"):
                run_scenario(sc, controllers["gp-hocbf"], 0, engine=engine)


class _CompiledProportional(_Proportional):
    """A user's controller with its own compiled policy ``(x, t, g) -> (u, diagnostics)`` and no
    controller state (no ``episode_s0``): the native engine runs it too."""

    def native_episode_args(self):
        X, T, G = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
        pol = ca.Function("h6_prop", [X, T, G], [ca.vertcat(1.0 - 2.0 * X[1]), X[0] + T])
        return {"policy": pol, "diagnostic_names": ["p_plus_t"]}

    def step(self, t, xs):
        return ControlOutput(np.array([1.0 - 2.0 * xs[1]]), {"p_plus_t": xs[0] + t})


def test_a_stateless_user_policy_runs_in_both_engines():
    d = SC.draw_at(OFF_GRID, seed=4)
    _, tn = same_run(SC, _CompiledProportional(), d, python_only=())
    assert tn.meta["episodes"] == 3 and not any(c.startswith("s.") for c in tn.columns)


def test_faults_varying_in_time_are_compiled_for_the_native_engine(controllers):
    """A bias ``A cos 3t`` (a numpy callable on the symbol) from inside an interval until an end,
    then a gain ``0.8 + 0.1 sin t`` (a CasADi expression) on the grid: the C++ episode applies them
    at each instant as the Python loop does."""
    import dataclasses

    ts = ca.SX.sym("t")
    amp = 0.6
    faults = (
        ActuatorFault(0.512, bias=lambda t: np.array([amp * np.cos(3 * t)]), end=1.8),
        ActuatorFault(2.5, gain=0.8 + 0.1 * ca.sin(ts)),
    )
    sc = dataclasses.replace(SC, space={}, realise=None, fault=faults, params={"k": 0.1})
    tp, tn = same_run(sc, controllers["ft-gp-hocbf"], sc.draw(0))
    assert tn.meta["episodes"] == 4
    bias, theta = tp["fault.bias.u1"][:-1], tp["fault.theta.u1"][:-1]
    assert (
        np.ptp(bias[(tp.t[:-1] > 0.6) & (tp.t[:-1] < 1.8)]) > 0.5 and np.ptp(theta[tp.t[:-1] >= 2.5]) > 0.05
    )
    nosym = ActuatorFault(1.0, bias=lambda t: 0.3 if float(t) > 2 else 0.1)
    with pytest.raises(ValueError, match="not generic arithmetic"):
        run_scenario(
            sc, controllers["gp-hocbf"], 0, draw=dataclasses.replace(sc.draw(0), fault=nosym), engine="native"
        )
