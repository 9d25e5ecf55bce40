"""Plot smoke tests: every figure is written as a non-empty PNG and PDF with the right magic bytes."""

import casadi as ca
import numpy as np
import pytest

from gpsafe.faults import ActuatorFault, MeasurementNoise
from gpsafe.sim import ControlOutput, ScipyPlant, Trajectory, simulate
from gpsafe.sim import plot as simplot
from gpsafe.systems import ControlAffineSystem


class Filter:
    def reset(self):
        self.theta_hat = 1.0

    def step(self, t, x):
        h = 1.0 - x[0]
        self.theta_hat += 0.05 * (0.6 - self.theta_hat)
        u = min(1.0, 2.0 * h)
        return ControlOutput(
            np.array([u]),
            {
                "beta_0": h,
                "u_ref": np.array([1.0]),
                "x_ref": np.array([1.0]),
                "feasible": float(t < 0.5),
                "fallback": float(t >= 0.5),
                "slack": 0.0,
                "theta_hat": np.array([self.theta_hat]),
            },
        )


@pytest.fixture(scope="module")
def traj():
    x, u = ca.SX.sym("x"), ca.SX.sym("u")
    sys_ = ControlAffineSystem(x, u, 0, 1, u_bounds=(-2, 2), name="integrator")
    return simulate(
        ScipyPlant(sys_),
        Filter(),
        1.0,
        0.02,
        x0=[0.0],
        faults=ActuatorFault(0.3, gain=0.6),
        noise=MeasurementNoise(0.01),
        seed=0,
        monitors={"h": lambda s: 1.0 - s[0]},
    )


MAGIC = {"png": b"\x89PNG", "pdf": b"%PDF"}


def _check(paths):
    assert paths
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000 and data.startswith(MAGIC[p.suffix[1:]])


@pytest.mark.parametrize(
    "make",
    [
        simplot.plot_states,
        simplot.plot_barriers,
        simplot.plot_inputs,
        simplot.plot_estimates,
        simplot.plot_feasibility,
    ],
)
def test_each_figure_is_written(traj, tmp_path, make):
    fig = make(traj)
    assert fig.axes
    paths = simplot.save_figure(fig, tmp_path / make.__name__)
    assert sorted(p.suffix for p in paths) == [".pdf", ".png"]
    _check(paths)


def test_figure_contents(traj):
    fig = simplot.plot_inputs(traj)
    labels = [line.get_label() for line in fig.axes[0].get_lines()]
    assert {"commanded", "applied", "u_ref"} <= set(labels)
    bounds = sorted(line.get_ydata()[0] for line in fig.axes[0].get_lines() if line.get_linestyle() == "-.")
    assert bounds == [-2.0, 2.0]
    fig = simplot.plot_barriers(traj)
    assert len(fig.axes) == 2  # diag.beta_0 and true.h
    est = simplot.plot_estimates(traj)
    assert any("fault.theta.u1" in line.get_label() for line in est.axes[0].get_lines())


def test_save_all(traj, tmp_path):
    paths = simplot.save_all(traj, tmp_path / "figs", prefix="run_")
    names = {p.name for p in paths}
    assert {
        f"run_{n}.{s}"
        for n in ("states", "inputs", "safety", "estimates", "feasibility")
        for s in ("png", "pdf")
    } == names
    _check(paths)


def test_missing_data_is_a_clear_error(tmp_path):
    bare = Trajectory({"t": [0.0, 1.0], "x.a": [0.0, 1.0], "u.f": [0.0, np.nan]})
    for make in (simplot.plot_barriers, simplot.plot_estimates, simplot.plot_feasibility):
        with pytest.raises(ValueError, match="no "):
            make(bare)
    assert len(simplot.save_all(bare, tmp_path)) == 4  # states and inputs only
    with pytest.raises(ValueError, match="format"):
        simplot.save_figure(simplot.plot_states(bare), tmp_path / "s", formats=("bmp",))
