"""gpsafe.sim.plot: every figure is written as PNG and PDF; the building blocks draw the data they are
given; the Chapter 4 and Chapter 6 figures have their panels (synthetic trajectories)."""

from pathlib import Path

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


# ---------------------------------------------------------------------- building blocks (several runs)
T = np.linspace(0.0, 2.0, 5)


def _run(k: float, feasible=(1, 1, 1, 1, np.nan), lemma: bool = True, **extra) -> Trajectory:
    cols = {
        "t": T,
        "x.v": 20.0 + k * T,
        "x.d": 50.0 - 5.0 * k * T,
        "x.x1": -3.5 + k * T,
        "x.x2": 3.5 - k * T,
        "u.u1": np.array([1.0, -2.0, 0.5, 2.0, np.nan]) * k,
        "diag.beta_0": 1.0 - k * T,
        "diag.beta_1": 2.0 - k * T,
        "diag.feasible": np.asarray(feasible, dtype=float),
        **extra,
    }
    if lemma:
        cols["diag.lemma642"] = -0.5 + k * T
    return Trajectory(cols, {"u_bounds": [[-2.0, np.inf]]})


@pytest.fixture
def runs():
    return {"A": _run(1.0), "B": _run(2.0, feasible=(1, 0, 0, 1, np.nan), lemma=False)}


def _data(line):
    return np.asarray(line.get_xdata(), dtype=float), np.asarray(line.get_ydata(), dtype=float)


def _legend(ax):
    leg = ax.get_legend()
    return None if leg is None else [t.get_text() for t in leg.get_texts()]


def _fig_legend(fig):
    (leg,) = fig.legends
    return [t.get_text() for t in leg.get_texts()]


def test_figure_grid_shape_title_and_size():
    fig, ax = simplot.figure_grid(2, 3, title="grid", figsize=(9, 4), sharex=True)
    assert ax.shape == (2, 3) and len(fig.axes) == 6
    assert fig.get_suptitle() == "grid" and tuple(fig.get_size_inches()) == (9, 4)
    assert ax[0, 0].get_shared_x_axes().joined(ax[0, 0], ax[1, 0])
    assert simplot.figure_grid(1, 1)[1].shape == (1, 1)  # always 2-D
    with pytest.raises(ValueError, match="at least one"):
        simplot.figure_grid(0, 2)


def test_draw_series_draws_each_run_and_the_reference_lines(runs):
    _, ax = simplot.figure_grid(1, 1)
    a = ax[0, 0]
    ref = simplot.HLine(13.89, "leader", "k", ":", 1)
    lines = simplot.draw_series(a, runs, "x.v", ylabel="v [m/s]", title="(a)", hlines=[ref], legend=7)
    assert [ln.get_label() for ln in lines] == ["A", "B"]
    assert [ln.get_color() for ln in lines] == ["C0", "C1"]
    for ln, tr in zip(lines, runs.values(), strict=True):
        x, y = _data(ln)
        np.testing.assert_array_equal(x, tr.t)
        np.testing.assert_array_equal(y, tr["x.v"])
    leader = [ln for ln in a.get_lines() if ln.get_label() == "leader"]
    assert len(leader) == 1 and np.all(_data(leader[0])[1] == 13.89) and leader[0].get_linestyle() == ":"
    assert (a.get_xlabel(), a.get_ylabel(), a.get_title()) == ("t [s]", "v [m/s]", "(a)")
    assert _legend(a) == ["A", "B", "leader"] and a.get_legend().get_texts()[0].get_fontsize() == 7
    # no legend unless asked; no x label when None
    _, ax = simplot.figure_grid(1, 1)
    simplot.draw_series(ax[0, 0], runs, "x.d", xlabel=None)
    assert ax[0, 0].get_legend() is None and ax[0, 0].get_xlabel() == ""


def test_draw_series_missing_column(runs):
    _, ax = simplot.figure_grid(1, 1)
    with pytest.raises(KeyError, match=r"diag.lemma642.*\['B'\]"):
        simplot.draw_series(ax[0, 0], runs, "diag.lemma642")
    lines = simplot.draw_series(ax[0, 0], {"B": runs["B"], "A": runs["A"]}, "diag.lemma642", required=False)
    assert [(ln.get_label(), ln.get_color()) for ln in lines] == [("A", "C1")]  # B keeps C0 reserved


def test_draw_levels_zero_line_symlog_and_infeasible_marks(runs):
    _, ax = simplot.figure_grid(1, 1)
    a = ax[0, 0]
    zero = simplot.HLine(0.0, color="r", ls="--", lw=1)
    lines = simplot.draw_levels(
        a, runs, "diag.beta_0", ylabel="β0", zero=zero, linthresh=0.1, mark_infeasible=True
    )
    assert [ln.get_label() for ln in lines] == ["A", "B"]
    np.testing.assert_array_equal(_data(lines[1])[1], runs["B"]["diag.beta_0"])
    assert a.get_yscale() == "symlog" and a.yaxis.get_transform().linthresh == 0.1
    zeros = [ln for ln in a.get_lines() if ln.get_gid() == "reference"]
    assert (
        len(zeros) == 1
        and zeros[0].get_linestyle() == "--"
        and np.all(_data(zeros[0])[1] == 0.0)
        and zeros[0].get_color() == "r"
    )
    marks = [ln for ln in a.get_lines() if ln.get_marker() == "x"]
    assert [ln.get_label() for ln in marks] == ["B infeasible"]  # A is feasible throughout
    x, y = _data(marks[0])
    np.testing.assert_array_equal(x, T[1:3])
    np.testing.assert_array_equal(y, [0.0, 0.0])
    assert marks[0].get_color() == "C1" and a.get_ylabel() == "β0"
    _, ax = simplot.figure_grid(1, 1)
    simplot.draw_levels(ax[0, 0], runs, "diag.beta_1")
    assert ax[0, 0].get_yscale() == "symlog" and not [
        ln for ln in ax[0, 0].get_lines() if ln.get_marker() == "x"
    ]


def test_draw_inputs_held_with_the_box(runs):
    _, ax = simplot.figure_grid(1, 1)
    a = ax[0, 0]
    lines = simplot.draw_inputs(a, runs, "u1", legend=7)
    assert [ln.get_label() for ln in lines] == ["A", "B"]
    assert all(ln.get_drawstyle() == "steps-post" for ln in lines)
    np.testing.assert_array_equal(_data(lines[1])[1], runs["B"]["u.u1"])
    box = [ln for ln in a.get_lines() if ln.get_linestyle() == "-."]
    assert [_data(ln)[1][0] for ln in box] == [-2.0]  # the infinite upper bound is not drawn
    assert a.get_ylabel() == "u1"
    _, ax = simplot.figure_grid(1, 1)
    simplot.draw_inputs(ax[0, 0], runs, "u1", box=(-1.0, 1.0))
    assert sorted(_data(ln)[1][0] for ln in ax[0, 0].get_lines() if ln.get_linestyle() == "-.") == [-1.0, 1.0]


def test_draw_paths_with_obstacles_and_targets(runs):
    _, ax = simplot.figure_grid(1, 1)
    a = ax[0, 0]
    lines = simplot.draw_paths(a, runs, obstacles=[((-1.0, 1.0), 1.0)], targets=[(0.0, 0.0)], title="(a)")
    for ln, tr in zip(lines, runs.values(), strict=True):
        x, y = _data(ln)
        np.testing.assert_array_equal(x, tr["x.x1"])
        np.testing.assert_array_equal(y, tr["x.x2"])
    (disc,) = a.patches
    assert tuple(disc.center) == (-1.0, 1.0) and disc.radius == 1.0
    (star,) = [ln for ln in a.get_lines() if ln.get_marker() == "*"]
    assert list(_data(star)[0]) == [0.0] and list(_data(star)[1]) == [0.0]
    assert (a.get_xlabel(), a.get_ylabel(), a.get_title()) == ("x1", "x2", "(a)")
    assert a.get_aspect() == 1.0


def test_plot_comparison_grid(runs):
    groups = {"(a) full": runs, "(b) half": {"A": _run(0.5)}}
    fig = simplot.plot_comparison(
        groups, {"diag.beta_0": "β0(x)", "diag.beta_1": "β1(x)"}, title="cmp", linthresh=0.1
    )
    ax = np.array(fig.axes).reshape(2, 2)
    assert fig.get_suptitle() == "cmp"
    assert [a.get_title() for a in ax[0]] == ["(a) full", "(b) half"] and [a.get_title() for a in ax[1]] == [
        "",
        "",
    ]
    assert [a.get_ylabel() for a in ax[:, 0]] == ["β0(x)", "β1(x)"]
    assert [a.get_xlabel() for a in ax.flat] == ["t [s]"] * 4  # a time label on every panel
    assert all(a.get_legend() is None for a in ax.flat)  # one figure legend, every label once
    assert _fig_legend(fig) == ["A", "B", "zero"]
    assert all(a.get_xlim() == (0.0, 2.0) for a in ax.flat)
    np.testing.assert_array_equal(_data(ax[1, 1].get_lines()[0])[1], groups["(b) half"]["A"]["diag.beta_1"])
    assert all(a.get_yscale() == "symlog" for a in ax.flat)
    with pytest.raises(ValueError, match="at least one"):
        simplot.plot_comparison({}, {"diag.beta_0": "β0"})


def test_save_figure_is_atomic(tmp_path, monkeypatch):
    fig, _ = simplot.figure_grid(1, 1)
    (path,) = simplot.save_figure(fig, tmp_path / "f.png", formats=("png",), dpi=50)
    assert path == tmp_path / "f.png" and path.read_bytes().startswith(MAGIC["png"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]

    def broken(target, **kw):
        open(target, "wb").write(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(KeyboardInterrupt):
        simplot.save_figure(fig, tmp_path / "g.png", formats=("png",))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]  # no partial file, nothing under g.png


# ---------------------------------------------------------------------- the experiment figures
@pytest.fixture
def captured(monkeypatch):
    """The figures the experiments hand to save_figure, with the call's arguments (not rendered:
    the artists are checked; rendering and writing are tested above and by the reproductions)."""
    calls = []

    def keep(fig, path, formats=("png", "pdf"), dpi=150):
        calls.append((fig, Path(path), tuple(formats), dpi))
        return [Path(path).with_suffix(f".{f}") for f in formats]

    monkeypatch.setattr(simplot, "save_figure", keep)
    return calls


def _lines(ax, label=None):
    return [ln for ln in ax.get_lines() if label is None or ln.get_label() == label]


def test_ch4_state_figure(tmp_path, captured):
    from gpsafe.systems.plants import acc_ch4
    from gpsafe.thesis.ch4 import runs as ch4

    runs = {"linear": _run(1.0), "sqrt": _run(2.0)}
    path = ch4._plot_states(runs, acc_ch4(), "Fig. 4.3", tmp_path / "fig4_3_gp_clf_hocbf.png")
    assert path == tmp_path / "fig4_3_gp_clf_hocbf.png"
    ((fig, where, formats, dpi),) = captured
    assert (where, formats, dpi) == (path, ("png",), 110)
    ax = np.array(fig.axes).reshape(2, 2)
    assert fig.get_suptitle() == "Fig. 4.3"
    assert [a.get_ylabel() for a in ax.flat] == ["v [m/s]", "β0(x) [m]", "d [m]", "β1(x) [m/s]"]
    for a, col in zip(ax.flat, ["x.v", "diag.beta_0", "x.d", "diag.beta_1"], strict=True):
        np.testing.assert_array_equal(_data(_lines(a, "sqrt")[0])[1], runs["sqrt"][col])
    assert (
        _data(_lines(ax[0, 0], "leader speed v0")[0])[1][0] == 13.89
        and _data(_lines(ax[0, 0], "desired speed v_d")[0])[1][0] == 18.0
    )
    boundary = "safety boundary (d = D, βi = 0)"  # d = D and β = 0: one boundary, one legend entry
    assert _data(_lines(ax[1, 0], boundary)[0])[1][0] == 10.0
    assert ax[0, 1].get_yscale() == ax[1, 1].get_yscale() == "symlog"
    assert _fig_legend(fig) == ["linear", "sqrt", "leader speed v0", "desired speed v_d", boundary]
    assert simplot.figure_problems(fig) == []


def test_ch4_comparison_figure(tmp_path, captured):
    from gpsafe.thesis.ch4 import runs as ch4

    groups = {
        "(a) bias": {"FT": _run(1.0), "[38]": _run(3.0)},
        "(b) half": {"FT": _run(0.5), "[38]": _run(1.5)},
    }
    path = ch4._plot_comparison(groups, "Fig. 4.5", tmp_path / "fig4_5_comparison.png")
    ((fig, where, formats, dpi),) = captured
    assert (path, where, formats, dpi) == (tmp_path / "fig4_5_comparison.png", path, ("png",), 110)
    ax = np.array(fig.axes).reshape(2, 2)
    assert [a.get_title() for a in ax[0]] == ["(a) bias", "(b) half"]
    assert [a.get_ylabel() for a in ax[:, 1]] == ["β0(x) [m]", "β1(x) [m/s]"]
    assert simplot.figure_problems(fig) == []
    np.testing.assert_array_equal(
        _data(_lines(ax[1, 1], "[38]")[0])[1], groups["(b) half"]["[38]"]["diag.beta_1"]
    )


@pytest.mark.parametrize("key", ["acc", "robot"])
def test_ch6_figure(tmp_path, captured, key):
    from gpsafe.thesis.ch6 import runs as ch6

    setup = ch6.acc_setup() if key == "acc" else ch6.robot_setup()
    trajs = {"ch6-nominal": _run(1.0), "egpbarrier": _run(2.0, feasible=(1, 0, 1, 1, np.nan), lemma=False)}
    run = ch6.ScenarioRun(key, "6.2", setup, trajs, {}, {})
    path = ch6.figure(run, tmp_path / "fig6_2_acc.png")
    ((fig, where, formats, dpi),) = captured
    assert (path, where, formats, dpi) == (tmp_path / "fig6_2_acc.png", path, ("png",), 110)
    ax = np.array(fig.axes).reshape(2, 2)
    assert fig.get_suptitle() == f"Figure 6.2 ({key}) — gpsafe reproduction"
    a = ax[0, 0]
    if key == "acc":
        assert (a.get_title(), a.get_ylabel()) == ("(a) speed", "v [m/s]")
        np.testing.assert_array_equal(_data(_lines(a, "EGPBarrier")[0])[1], trajs["egpbarrier"]["x.v"])
        assert _data(_lines(a, "leader speed v0")[0])[1][0] == 16.0
        assert _data(_lines(a, "target speed v_d")[0])[1][0] == 24.0
        refs = ["leader speed v0", "target speed v_d"]
    else:
        assert (a.get_title(), a.get_xlabel(), a.get_ylabel()) == ("(a) position", "x1 [m]", "x2 [m]")
        refs = ["obstacle", "target", "start"]
        x, y = _data(_lines(a, "Nominal")[0])
        np.testing.assert_array_equal(x, trajs["ch6-nominal"]["x.x1"])
        np.testing.assert_array_equal(y, trajs["ch6-nominal"]["x.x2"])
        (disc,) = a.patches
        assert tuple(disc.center) == (-1.0, 1.0) and disc.radius == 1.0
    assert [x.get_legend() for x in ax.flat] == [None] * 4
    assert _fig_legend(fig) == ["Nominal", "EGPBarrier", *refs, "zero", "EGPBarrier infeasible"]
    assert simplot.figure_problems(fig) == []
    assert [x.get_title() for x in ax.flat[1:]] == [
        "(b) β0 = h",
        "(c) β1",
        "(d) Lemma 6.4.2 value (≤ 0: condition), infeasible ×",
    ]
    np.testing.assert_array_equal(
        _data(_lines(ax[0, 1], "Nominal")[0])[1], trajs["ch6-nominal"]["diag.beta_0"]
    )
    np.testing.assert_array_equal(
        _data(_lines(ax[1, 0], "EGPBarrier")[0])[1], trajs["egpbarrier"]["diag.beta_1"]
    )
    # (d): the Lemma 6.4.2 value where logged, an × at each infeasible step
    assert [ln.get_label() for ln in ax[1, 1].get_lines()] == ["Nominal", "EGPBarrier infeasible", "zero"]
    np.testing.assert_array_equal(_data(_lines(ax[1, 1], "EGPBarrier infeasible")[0])[0], [T[1]])
    assert all(x.get_yscale() == "symlog" for x in ax.flat[1:])
