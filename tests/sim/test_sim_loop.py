"""The closed loop: exact against a discrete-time solution, learner timing, monitors, saving, and
clear errors on bad input from the plant, the controller or the caller."""

import math

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from gpsafe.faults import ActuatorFault
from gpsafe.sim import (
    ControlOutput,
    ScipyPlant,
    SimulationError,
    Trajectory,
    run_many,
    safety_monitors,
    simulate,
)
from gpsafe.systems import ControlAffineSystem, acc_ch6


def _double_integrator():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    return ControlAffineSystem(x, u, ca.vertcat(x[1], 0), ca.vertcat(0, 1), name="double_integrator")


def _integrator():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    return ControlAffineSystem(x, u, 0, 1, name="integrator")


class PD:
    K = np.array([2.0, 3.0])

    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.array([-self.K @ x]), {"V": float(x @ x)})


class CBFIntegrator:
    """Closed-form CBF filter for ẋ = u, h = 1 − x: u = min(u_ref, α h)."""

    def __init__(self, alpha=2.0, u_ref=1.0):
        self.alpha, self.u_ref = alpha, u_ref

    def reset(self):
        pass

    def step(self, t, x):
        h = 1.0 - x[0]
        u = min(self.u_ref, self.alpha * h)
        return ControlOutput(
            np.array([u]), {"beta_0": h, "u_ref": np.array([self.u_ref]), "feasible": 1.0, "fallback": 0.0}
        )


def test_pd_loop_equals_the_exact_discrete_time_solution():
    dt = 0.05
    traj = simulate(ScipyPlant(_double_integrator()), PD(), 2.0, dt, x0=[1.0, -0.5])
    M = np.zeros((3, 3))
    M[:2, :2] = [[0, 1], [0, 0]]
    M[:2, 2] = [0, 1]
    E = expm(M * dt)
    Ad, Bd = E[:2, :2], E[:2, 2]
    x = np.array([1.0, -0.5])
    expected = [x]
    for _ in range(40):
        x = Ad @ x + Bd * (-PD.K @ x)
        expected.append(x)
    np.testing.assert_allclose(traj.x, np.array(expected), atol=1e-9)
    assert len(traj) == 41 and traj.t[-1] == 2.0
    np.testing.assert_allclose(traj.diag("V")[:-1], (np.array(expected[:-1]) ** 2).sum(axis=1), atol=1e-9)
    assert np.isnan(traj["u.u1"][-1]) and np.isnan(traj.diag("V")[-1])


def test_last_interval_is_shortened_to_end_at_t_final():
    class One:
        def reset(self):
            pass

        def step(self, t, x):
            return ControlOutput(np.array([1.0]), {})

    traj = simulate(ScipyPlant(_integrator()), One(), 1.05, 0.1, x0=[0.0])
    assert traj.t[-1] == 1.05 and len(traj) == 12
    assert traj["x.x1"][-1] == pytest.approx(1.05, abs=1e-10)


def test_cbf_filter_keeps_the_barrier_positive_and_metrics_read_it():
    traj = simulate(ScipyPlant(_integrator()), CBFIntegrator(), 3.0, 0.01, x0=[0.0])
    mins = traj.min_beta()
    assert set(mins) == {"diag.beta_0"}
    assert 0.0 < mins["diag.beta_0"] < 0.01  # it approaches the boundary, from above
    assert not traj.violation("diag.beta_0").violated
    assert traj.input_deviation() > 0.0 and traj.infeasible_steps() == 0 and traj.fallbacks_used() == {}


def test_learner_sees_measured_transitions_before_the_next_step():
    class Learner:
        def __init__(self):
            self.data = []
            self.was_reset = False

        def reset(self):
            self.was_reset = True

        def observe(self, t, x, u, x_next, dt):
            self.data.append((t, x.copy(), u.copy(), x_next.copy(), dt))

    learner = Learner()

    class Watcher(CBFIntegrator):
        def step(self, t, x):
            out = super().step(t, x)
            out.diagnostics["n_data"] = float(len(learner.data))
            return out

    traj = simulate(
        ScipyPlant(_integrator()),
        Watcher(),
        0.5,
        0.1,
        x0=[0.0],
        learner=learner,
        faults=ActuatorFault(0.25, bias=0.5),
    )
    assert learner.was_reset and len(learner.data) == 5
    np.testing.assert_array_equal(traj.diag("n_data")[:-1], np.arange(5))
    for k, (t, x, u, x_next, dt) in enumerate(learner.data):
        assert t == pytest.approx(traj.t[k]) and dt == pytest.approx(0.1)
        assert x[0] == traj["x.x1"][k] and x_next[0] == traj["x.x1"][k + 1]
        # ẋ = u: the finite difference is the interval-average applied input (bias from 0.25 inside [0.2, 0.3])
        assert (x_next[0] - x[0]) / dt == pytest.approx(u[0], abs=1e-9)
    assert learner.data[2][2][0] == pytest.approx(traj["u_cmd.u1"][2] + 0.5 * 0.5)


def test_safety_monitors_on_the_true_state_of_a_thesis_plant():
    pm = acc_ch6()

    class Brake:
        def reset(self):
            pass

        def step(self, t, x):
            return ControlOutput(np.array([-1000.0]), {})

    traj = simulate(
        ScipyPlant(pm.true),
        Brake(),
        0.5,
        0.05,
        x0=pm.x0,
        monitors=safety_monitors(pm),
        faults=ActuatorFault(0.2, bias=lambda t: 800 * math.cos(t)),
    )
    np.testing.assert_allclose(traj["true.distance"], traj["x.z"] - 10.0, atol=1e-12)
    after = traj.t[:-1] >= 0.2
    np.testing.assert_allclose(traj["u.force"][:-1][after], -1000.0 + 800 * np.cos(traj.t[:-1][after]))
    np.testing.assert_allclose(traj["u.force"][:-1][~after], -1000.0)
    assert traj.meta["u_bounds"] == pm.true.u_bounds.tolist()
    assert traj.meta["config"]["faults"][0]["onset"] == 0.2


def test_path_saves_the_run_and_a_failed_run_keeps_its_rows(tmp_path):
    traj = simulate(ScipyPlant(_integrator()), CBFIntegrator(), 0.2, 0.1, x0=[0.0], path=tmp_path / "ok.npz")
    back = Trajectory.load(tmp_path / "ok.npz")
    np.testing.assert_array_equal(back["x.x1"], traj["x.x1"])
    assert back.meta["status"] == "complete"

    class Breaks(CBFIntegrator):
        def step(self, t, x):
            if t > 0.25:
                raise RuntimeError("solver exploded")
            return super().step(t, x)

    with pytest.raises(SimulationError, match="solver exploded") as info:
        simulate(ScipyPlant(_integrator()), Breaks(), 1.0, 0.1, x0=[0.0], path=tmp_path / "bad.csv")
    assert info.value.t == pytest.approx(0.3)
    assert len(info.value.trajectory) == 3
    saved = Trajectory.load(tmp_path / "bad.csv")
    assert saved.meta["status"].startswith("failed") and len(saved) == 3


def test_run_many_writes_each_run_skips_existing_and_records_failures(tmp_path):
    calls = []

    def make(x0):
        def run():
            calls.append(x0)
            if x0 is None:
                raise RuntimeError("no start")
            return simulate(ScipyPlant(_integrator()), CBFIntegrator(), 0.2, 0.1, x0=[x0])

        return run

    runs = {"a": make(0.0), "b": make(0.5), "c": make(None)}
    out = run_many(runs, tmp_path, progress=False)
    assert sorted(out) == ["a", "b"] and (tmp_path / "c.error.txt").read_text().startswith("RuntimeError")
    assert Trajectory.load(out["b"])["x.x1"][0] == 0.5
    assert Trajectory.load(out["a"]).meta["run_name"] == "a"
    calls.clear()
    run_many(runs, tmp_path, progress=False)
    assert calls == [None]  # a and b exist, only the failed one is retried


def test_progress_bar_with_and_without_tqdm(monkeypatch, capsys):
    simulate(ScipyPlant(_integrator()), CBFIntegrator(), 0.2, 0.01, x0=[0.0], progress=True)
    import sys

    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # import fails → the plain fallback
    simulate(ScipyPlant(_integrator()), CBFIntegrator(), 0.2, 0.01, x0=[0.0], progress=True)
    assert "20/20 steps" in capsys.readouterr().err


# -- bad input ------------------------------------------------------------------------------------


class NaNPlant:
    n_states, n_inputs = 1, 1
    state_names, input_names = ("x",), ("u",)

    def reset(self, x0, t0=0.0):
        self.t, self.x = t0, np.asarray(x0, dtype=float)
        return self.x

    def advance(self, u, dt):
        self.t += dt
        self.x = self.x + dt if self.t < 0.25 else np.array([np.nan])
        return self.x


class Returns:
    def __init__(self, value, diagnostics=None):
        self.value, self.diagnostics = value, diagnostics or {}

    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(self.value, self.diagnostics) if self.diagnostics is not None else self.value


def test_nan_state_from_the_plant():
    with pytest.raises(SimulationError, match=r"not finite at t = 0.3") as info:
        simulate(NaNPlant(), Returns(np.array([0.0])), 1.0, 0.1, x0=[0.0])
    assert len(info.value.trajectory) == 3


@pytest.mark.parametrize(
    ("ctrl", "message"),
    [
        (Returns(np.array([1.0, 2.0])), "returned 2 input"),
        (Returns(np.array([np.nan])), "non-finite input"),
        (Returns(np.array(["a"])), "not numeric"),
        (Returns(np.array([1.0]), {"beta": "high"}), "not numeric"),
        (Returns(np.array([1.0]), {"a,b": 1.0}), "without commas"),
    ],
)
def test_bad_controller_output(ctrl, message):
    with pytest.raises(SimulationError, match=message):
        simulate(ScipyPlant(_integrator()), ctrl, 0.3, 0.1, x0=[0.0])


def test_controller_returning_a_bare_array_is_refused():
    class Bare:
        def reset(self):
            pass

        def step(self, t, x):
            return np.array([1.0])

    with pytest.raises(SimulationError, match="must return a ControlOutput"):
        simulate(ScipyPlant(_integrator()), Bare(), 0.3, 0.1, x0=[0.0])


def test_diagnostics_that_change_size_are_refused():
    class Grows:
        def reset(self):
            self.k = 0

        def step(self, t, x):
            self.k += 1
            return ControlOutput(np.array([0.0]), {"est": np.zeros(self.k)})

    with pytest.raises(SimulationError, match="changed size"):
        simulate(ScipyPlant(_integrator()), Grows(), 0.3, 0.1, x0=[0.0])


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"dt": 0.0}, ValueError, "dt must be positive"),
        ({"dt": -0.1}, ValueError, "dt must be positive"),
        ({"dt": math.nan}, ValueError, "finite"),
        ({"t_final": 0.0}, ValueError, "after the start"),
        ({"x0": [0.0, 1.0]}, ValueError, "1 entries"),
        ({"substeps": 0}, ValueError, "substeps"),
        ({"delay": "soon"}, TypeError, "delay"),
        ({"noise": 0.1}, TypeError, "noise"),
        ({"learner": object()}, TypeError, "observe"),
        ({"monitors": {"h": 3.0}}, TypeError, "not callable"),
    ],
)
def test_bad_arguments(kwargs, error, message):
    args = {"t_final": 1.0, "dt": 0.1, "x0": [0.0], **kwargs}
    with pytest.raises(error, match=message):
        simulate(ScipyPlant(_integrator()), CBFIntegrator(), **args)


def test_objects_that_are_not_plants_or_controllers():
    with pytest.raises(TypeError, match="lacks"):
        simulate(object(), CBFIntegrator(), 1.0, 0.1)
    with pytest.raises(TypeError, match="reset"):
        simulate(ScipyPlant(_integrator()), object(), 1.0, 0.1, x0=[0.0])


def test_absurd_horizons_are_refused_before_anything_is_allocated():
    plant = ScipyPlant(_integrator())
    with pytest.raises(ValueError, match="exceeds MAX_STEPS"):
        simulate(plant, CBFIntegrator(), 1e14, 0.1, x0=[0.0])
    with pytest.raises(ValueError, match="exceeds MAX_STEPS"):
        simulate(plant, CBFIntegrator(), 1.0, 1e-300, x0=[0.0])
    # a step below the resolution of the clock: t0 + dt == t0 for every row
    with pytest.raises(ValueError, match="floating-point resolution"):
        simulate(plant, CBFIntegrator(), 1e10 + 1e-4, 1e-7, x0=[0.0], t0=1e10)


class Counts(CBFIntegrator):
    calls = 0

    def step(self, t, x):
        Counts.calls += 1
        return super().step(t, x)


@pytest.mark.parametrize(
    ("name", "error", "message"),
    [
        ("a_file/traj.npz", OSError, "cannot write the trajectory file"),
        ("adir.npz", IsADirectoryError, "is a directory"),
        ("traj.txt", ValueError, "unknown trajectory format"),
    ],
)
def test_unwritable_path_fails_before_the_run(tmp_path, name, error, message):
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "adir.npz").mkdir()
    Counts.calls = 0
    with pytest.raises(error, match=message):
        simulate(ScipyPlant(_integrator()), Counts(), 1.0, 0.1, x0=[0.0], path=tmp_path / name)
    assert Counts.calls == 0  # refused before the controller ran once
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "adir.npz"]  # no probe left behind


def _interrupt_wrapped_by_c_extension():
    """What Ctrl-C inside a CasADi call looks like: a SystemError whose cause is the interrupt."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as ki:
        raise SystemError(
            "<built-in function _function_buffer_eval> returned a result with an exception set"
        ) from ki


class InterruptedAt(CBFIntegrator):
    def __init__(self, t_stop, wrapped):
        super().__init__()
        self.t_stop, self.wrapped = t_stop, wrapped

    def step(self, t, x):
        if t > self.t_stop:
            if self.wrapped:
                _interrupt_wrapped_by_c_extension()
            raise KeyboardInterrupt
        return super().step(t, x)


@pytest.mark.parametrize("wrapped", [True, False])
def test_ctrl_c_is_an_interrupt_not_a_controller_error(tmp_path, wrapped):
    final = tmp_path / "run.npz"
    with pytest.raises(KeyboardInterrupt) as info:
        simulate(ScipyPlant(_integrator()), InterruptedAt(0.25, wrapped), 1.0, 0.1, x0=[0.0], path=final)
    assert not isinstance(info.value, SimulationError)
    assert not final.exists()  # no truncated run under the final name
    kept = tmp_path / "run.interrupted.npz"
    assert info.value.partial_path == kept
    assert any(str(kept) in note for note in getattr(info.value, "__notes__", [str(kept)]))
    part = Trajectory.load(kept)
    assert part.meta["status"] == "interrupted" and len(part) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.interrupted.npz"]


def test_ctrl_c_in_the_plant_or_the_learner_is_an_interrupt_too():
    class StopPlant(NaNPlant):
        def advance(self, u, dt):
            _interrupt_wrapped_by_c_extension()

    with pytest.raises(KeyboardInterrupt):
        simulate(StopPlant(), Returns(np.array([0.0])), 1.0, 0.1, x0=[0.0])

    class StopLearner:
        def observe(self, *args):
            raise RuntimeError("casadi wrapped it") from KeyboardInterrupt()

    with pytest.raises(KeyboardInterrupt):
        simulate(ScipyPlant(_integrator()), CBFIntegrator(), 1.0, 0.1, x0=[0.0], learner=StopLearner())

    # an ordinary error with an unrelated cause is still a SimulationError
    class Fails:
        def observe(self, *args):
            raise RuntimeError("bad") from ValueError("cause")

    with pytest.raises(SimulationError, match=r"learner\.observe raised"):
        simulate(ScipyPlant(_integrator()), CBFIntegrator(), 1.0, 0.1, x0=[0.0], learner=Fails())
