"""The rules of the reproduction figures (gpsafe.sim.plot): a unit on every axis label, one legend
per figure naming every line, lines lying on top of each other distinguishable (colour, dash and
marker), axes not squashed by a few outlying samples (clipped, with a note), one time range.

Checked on synthetic trajectories, on the chapter figure functions (synthetic and short real
closed-loop runs) — and each rule against a figure that breaks it, so the checks can fail."""

from pathlib import Path

import numpy as np
import pytest

from gpsafe.barriers import linear
from gpsafe.control import make
from gpsafe.sim import Trajectory, plot, simulate
from gpsafe.sim.native import NativePlant
from gpsafe.thesis.common import ScenarioRun

N = 301
T = np.linspace(0.0, 20.0, N)


def _run(k: float, *, spike: float | None = None, t_end: float = 20.0, **extra) -> Trajectory:
    """A smooth synthetic run (``k`` scales it); ``spike``: one sample of ``diag.beta_1`` set to it."""
    t = T[T <= t_end + 1e-12]
    b1 = 2.0 - 0.05 * k * t
    if spike is not None:
        b1 = b1.copy()
        b1[len(t) // 3] = spike
    cols = {
        "t": t,
        "x.v": 20.0 + 0.1 * k * t,
        "x.z": 60.0 - k * t,
        "x.x1": -3.5 + 0.15 * k * t,
        "x.x2": 3.5 - 0.15 * k * t,
        "u.force": 100.0 * np.sin(k * t),
        "diag.beta_0": 1.0 - 0.04 * k * t,
        "diag.beta_1": b1,
        "diag.feasible": np.ones(len(t)),
        **{c: v[: len(t)] for c, v in extra.items()},
    }
    return Trajectory(cols, {"u_bounds": [[-500.0, 500.0]]})


def _good_figure(trajs, *, spike_panel: bool = True):
    """A figure that follows every rule (what the chapter figures do)."""
    fig, ax = plot.figure_grid(2, 2, title="good", figsize=(9, 6))
    plot.draw_series(
        ax[0, 0],
        trajs,
        "x.v",
        ylabel="v [m/s]",
        title="(a)",
        hlines=[plot.HLine(16.0, "leader v0", "k", ":")],
    )
    plot.draw_levels(ax[0, 1], trajs, "diag.beta_0", ylabel="β0 [m]", title="(b)")
    plot.draw_series(ax[1, 0], trajs, "diag.beta_1", ylabel="β1 [m/s]", title="(c)")
    plot.draw_inputs(ax[1, 1], trajs, "force", ylabel="u [N]", title="(d)")
    plot.finish_figure(fig, xlim=plot.horizon(trajs))
    return fig, ax


@pytest.fixture
def trajs():
    return {f"method {i}": _run(1.0 + 0.001 * i) for i in range(7)}  # seven lines on top of each other


# ---------------------------------------------------------------------- the helpers
def test_line_styles_differ_in_colour_dash_and_marker():
    triples = [(s["color"], s["ls"], s["marker"]) for s in (plot.line_style(i) for i in range(36))]
    assert len(set(triples)) == 36
    assert len({t[0] for t in triples[:9]}) == 9 and "C7" not in {t[0] for t in triples}  # grey: references
    assert len({t[1] for t in triples[:4]}) == 4
    starts = {plot.line_style(i, 300)["markevery"][0] for i in range(7)}
    assert len(starts) == 7  # markers of overlapping lines staggered
    assert plot.line_style(0, 300)["markevery"][1] == 300 // plot.MARKS_PER_LINE


def test_a_figure_that_follows_the_rules_has_no_problems(trajs):
    fig, ax = _good_figure(trajs)
    assert plot.figure_problems(fig) == []
    (leg,) = fig.legends
    names = [t.get_text() for t in leg.get_texts()]
    assert names == [*trajs, "leader v0", "zero", "input bound"]  # every label once
    assert all(a.get_legend() is None for a in ax.flat)
    styles = {(ln.get_color(), ln.get_linestyle(), ln.get_marker()) for ln in ax[0, 0].get_lines()}
    assert len(styles) == len(ax[0, 0].get_lines())


def test_one_label_has_one_style_in_every_panel(trajs):
    _fig, ax = _good_figure(trajs)
    for label in trajs:
        styles = {
            (ln.get_color(), ln.get_linestyle(), ln.get_marker())
            for a in ax.flat
            for ln in a.get_lines()
            if ln.get_label() == label
        }
        assert len(styles) == 1, label


def test_an_outlier_sample_does_not_set_the_y_limits():
    trajs = {"A": _run(1.0), "B": _run(2.0, spike=-1.0e4)}
    fig, ax = _good_figure(trajs)
    a = ax[1, 0]
    lo, hi = a.get_ylim()
    assert -3.0 < lo < 0.0 and 2.0 < hi < 3.5  # the bulk of the data (≈ 0 … 2), not the −1e4 sample
    (note,) = [t for t in a.texts if t.get_gid() == "clip-note"]
    assert note.get_text() == "clipped: min -1e+04 (B; 1 sample outside)"
    assert not any(t.get_gid() == "clip-note" for x in ax.flat if x is not a for t in x.texts)
    assert plot.figure_problems(fig) == []


def test_clipping_on_a_symlog_level_axis_and_reference_lines_stay_in_view():
    trajs = {"A": _run(1.0), "B": _run(2.0, spike=-5.0e5)}
    _fig, ax = plot.figure_grid(1, 1)
    a = ax[0, 0]
    plot.draw_levels(a, trajs, "diag.beta_1", ylabel="β1 [m/s]", linthresh=0.1)
    plot.draw_series(a, {}, "x.v", hlines=[plot.HLine(40.0, "far reference", "gray", "--")])
    note = plot.robust_ylim(a)
    assert note is not None and note.startswith("clipped: min -5e+05 (B")
    lo, hi = a.get_ylim()
    assert -1.0 < lo < 0.0 and hi > 40.0  # the bulk (≈ 0 … 2), the reference line kept in view


def test_no_clipping_without_outliers_nor_for_a_whole_diverging_line():
    _, ax = plot.figure_grid(1, 1)
    a = ax[0, 0]
    plot.draw_series(a, {"A": _run(1.0), "B": _run(2.0)}, "diag.beta_1", ylabel="β1 [m/s]")
    before = a.get_ylim()
    assert plot.robust_ylim(a) is None and a.get_ylim() == before
    # a run that leaves the scale for a third of its samples is the data, not an outlier
    away = _run(1.0)
    b1 = away["diag.beta_1"].copy()
    b1[200:] = -1.0e3
    diverging = Trajectory({**{c: away[c] for c in away.columns}, "diag.beta_1": b1})
    _fig, ax = plot.figure_grid(1, 1)
    plot.draw_series(ax[0, 0], {"A": _run(1.0), "B": diverging}, "diag.beta_1", ylabel="β1 [m/s]")
    assert plot.robust_ylim(ax[0, 0]) is None and ax[0, 0].get_ylim()[0] < -1.0e3


def test_panels_share_the_time_range_paths_keep_theirs():
    trajs = {"A": _run(1.0), "short": _run(2.0, t_end=12.0)}
    fig, ax = plot.figure_grid(1, 3)
    plot.draw_paths(ax[0, 0], trajs, xlabel="x1 [m]", ylabel="x2 [m]", obstacles=[((-1.0, 1.0), 1.0)])
    plot.draw_series(ax[0, 1], {"short": trajs["short"]}, "x.v", ylabel="v [m/s]", order=list(trajs))
    plot.draw_levels(ax[0, 2], trajs, "diag.beta_0", ylabel="β0 [m]")
    plot.finish_figure(fig, xlim=plot.horizon(trajs))
    assert plot.horizon(trajs) == (0.0, 20.0)
    assert ax[0, 1].get_xlim() == ax[0, 2].get_xlim() == (0.0, 20.0)
    assert ax[0, 0].get_xlim() != (0.0, 20.0)  # x1 [m] is not a time axis
    # "short" keeps its style although it is alone in (b)
    (line,) = ax[0, 1].get_lines()[:1]
    assert line.get_color() == plot.line_style(1)["color"]
    assert plot.figure_problems(fig) == []


# ---------------------------------------------------------------------- each rule can fail
def _bad(kind: str, trajs):
    fig, ax = _good_figure(trajs)
    a = ax[0, 0]
    if kind == "unit":
        a.set_ylabel("v")
    elif kind == "time unit":
        ax[1, 1].set_xlabel("time")
    elif kind == "axes legend":
        a.legend()
    elif kind == "two legends":
        fig.legend(["extra"])
    elif kind == "no legend":
        for leg in list(fig.legends):
            leg.remove()
    elif kind == "not in legend":
        a.plot(T, T, color="k", marker="*", label="late line")
    elif kind == "unlabelled":
        a.plot(T, T, color="k", marker="*")
    elif kind == "same style":
        (first,) = a.get_lines()[:1]
        a.plot(
            T, T, color=first.get_color(), ls=first.get_linestyle(), marker=first.get_marker(), label="twin"
        )
        plot.figure_legend(fig)
    elif kind == "x range":
        ax[1, 0].set_xlim(0.0, 14.0)
    elif kind == "squashed":  # one sample of a line far away, after the clipping was decided
        line = ax[1, 0].get_lines()[0]
        y = np.array(line.get_ydata(), dtype=float)
        y[100] = -1.0e4
        line.set_ydata(y)
        ax[1, 0].relim()
        ax[1, 0].set_ylim(auto=True)
        ax[1, 0].autoscale_view()
    return fig


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("unit", "y label 'v' has no unit"),
        ("time unit", "x label 'time' has no unit"),
        ("axes legend", "a legend of its own"),
        ("two legends", "2 figure legends"),
        ("no legend", "0 figure legends"),
        ("not in legend", "'late line' is not in the legend"),
        ("unlabelled", "an unlabelled Line2D"),
        ("same style", "share colour, dash and marker"),
        ("x range", "different x ranges"),
        ("squashed", "squashed by a few samples"),
    ],
)
def test_each_rule_fails_on_a_figure_that_breaks_it(trajs, kind, message):
    problems = plot.figure_problems(_bad(kind, trajs))
    assert any(message in p for p in problems), problems


def test_the_old_way_of_drawing_breaks_the_rules(trajs):
    """Plain matplotlib lines in default colours, an axes legend, no units: what the rules replace."""
    fig, ax = plot.figure_grid(1, 2)
    for k, tr in enumerate(trajs.values()):
        ax[0, 0].plot(tr.t, tr["x.v"], label=f"m{k}")
        ax[0, 1].plot(tr.t[:100], tr["diag.beta_0"][:100], label=f"m{k}")
    ax[0, 0].set_ylabel("v")
    ax[0, 1].set_ylabel("β0")
    for a in ax.flat:
        a.set_xlabel("t [s]")
        a.legend()
    problems = plot.figure_problems(fig)
    assert any("no unit" in p for p in problems)
    assert any("a legend of its own" in p for p in problems)
    assert any("0 figure legends" in p for p in problems)
    assert any("different x ranges" in p for p in problems)


# ---------------------------------------------------------------------- the chapter figures
@pytest.fixture
def captured(monkeypatch):
    """The figures the chapters hand to save_figure (not written)."""
    calls = []

    def keep(fig, path, formats=("png", "pdf"), dpi=150):
        calls.append(fig)
        return [Path(path).with_suffix(f".{f}") for f in formats]

    monkeypatch.setattr(plot, "save_figure", keep)
    return calls


def _real_acc6(gains=(0.5, 1.0), t_final=4.0):
    from gpsafe.systems import plants

    pm = plants.acc_ch6()
    safe = make(
        "hocbf",
        pm.nominal,
        pm.safety["distance"],
        alphas=[linear(gains[0]), linear(gains[1])],
        params=pm.objective_params,
        reference=lambda t, x: 0.8 * 1650 * (30.0 - x[0]),
    )
    return simulate(NativePlant(pm.true), safe, t_final, 0.05, x0=[20.0, 40.0], progress=False)


def _real_robot6(gain=1.0, t_final=3.0):
    from gpsafe.thesis.ch6 import runs as ch6

    setup = ch6.robot_setup()
    pm = setup.models
    safe = make(
        "hocbf",
        pm.nominal,
        pm.safety["obstacle"],
        alphas=[linear(gain), linear(gain)],
        params=pm.objective_params,
        reference=setup.reference(),
    )
    return simulate(NativePlant(pm.true), safe, t_final, 0.05, x0=pm.x0, progress=False)


@pytest.fixture(scope="module")
def real():
    """Short real closed-loop runs (nominal HOCBF on the true plants, two class-K gains each)."""
    return {
        "acc": {"ch6-nominal": _real_acc6((0.5, 1.0)), "egpbarrier": _real_acc6((1.0, 2.0))},
        "robot": {"ch6-nominal": _real_robot6(1.0), "egpbarrier": _real_robot6(2.0)},
    }


@pytest.mark.parametrize("key", ["acc", "robot"])
def test_ch6_figures_follow_the_rules_on_real_runs(captured, real, key, tmp_path):
    from gpsafe.thesis.ch6 import runs as ch6

    setup = ch6.acc_setup() if key == "acc" else ch6.robot_setup()
    ch6.figure(ch6.ScenarioRun(key, "6.2", setup, real[key], {}, {}), tmp_path / "f.png")
    (fig,) = captured
    assert plot.figure_problems(fig) == []
    units = [a.get_ylabel() for a in fig.axes]
    assert units[1:3] == (["β0 [m]", "β1 [m/s]"] if key == "acc" else ["β0 [m²]", "β1 [m²/s]"])
    names = {t.get_text() for t in fig.legends[0].get_texts()}
    drawn = {"leader speed v0", "target speed v_d"} if key == "acc" else {"obstacle", "target", "start"}
    assert drawn <= names and {"Nominal", "EGPBarrier"} <= names


def test_ch4_figures_follow_the_rules(captured, tmp_path):
    from gpsafe.systems.plants import acc_ch4
    from gpsafe.thesis.ch4 import runs as ch4

    runs = {}
    for k, f in ((1.0, "linear"), (1.5, "quadratic"), (2.0, "sqrt")):
        tr = _run(k, spike=-1.0e4 if f == "sqrt" else None)
        runs[f] = Trajectory({**{c: tr[c] for c in tr.columns}, "x.d": tr["x.z"]})
    ch4._plot_states(runs, acc_ch4(), "Fig. 4.3", tmp_path / "a.png")
    ch4._plot_comparison({"(a)": runs, "(b)": {"linear": runs["linear"]}}, "Fig. 4.5", tmp_path / "b.png")
    for fig in captured:
        assert plot.figure_problems(fig) == []
    assert any(t.get_gid() == "clip-note" for a in captured[0].axes for t in a.texts)


@pytest.mark.parametrize("key", ["acc", "robot"])
def test_ch5_figures_follow_the_rules(captured, key, tmp_path):
    from gpsafe.thesis.ch5 import runs as ch5

    setup = ch5.acc_setup() if key == "acc" else ch5.robot_setup()
    trajs = {}
    for i, m in enumerate(setup.methods[:4]):
        tr = _run(1.0 + i)
        cols = {c: tr[c] for c in tr.columns}
        if key == "robot":
            cols.update({"u.u1": tr["u.force"], "u.u2": -tr["u.force"]})
            if i >= 2:
                cols.update(
                    {"diag.aft.theta_hat[0]": 0.9 - 0.01 * tr.t, "diag.aft.theta_hat[1]": 0.8 - 0.01 * tr.t}
                )
        elif i >= 2:
            cols["diag.aft.theta_hat"] = 0.9 - 0.01 * tr.t
        trajs[m] = Trajectory(cols)
    ch5.figure(ScenarioRun(key, "5.2", setup, trajs, {}, {}), tmp_path / "f.png")
    (fig,) = captured
    assert plot.figure_problems(fig) == []
    names = {t.get_text() for t in fig.legends[0].get_texts()}
    assert ("leader speed v0" in names) if key == "acc" else ({"obstacle", "target"} <= names)


def test_ch3_figures_follow_the_rules(captured, tmp_path):
    from gpsafe.thesis.ch3 import runs as ch3

    s = ch3.settings(ch3.RunConfig(outdir=str(tmp_path)))
    names = [f"{m}_a{a:g}" for m in ("gp_aftc", "et_ddaftc") for a in s.delays]
    names += ["nn_ftaftc", "et_ddc", *(f"offline_d{k}" for k in range(1, 5))]
    trajs = {}
    for i, name in enumerate(names):
        t = np.linspace(0.0, 15.0, 301)
        trajs[name] = Trajectory(
            {
                "t": t,
                "x.angle": np.sin(t) + np.exp(-t) * (1 + 0.1 * i),
                "x.rate": np.cos(t) - np.exp(-t),
                "diag.track.e_norm": np.exp(-t) * (1 + 0.1 * i) + 1e-3,
                "diag.aftc.k_hat": 10 * (1 - np.exp(-t)) + i,
                "diag.aftc.h_hat": 1 + 0.1 * t * (i + 1),
                "diag.aftc.fired": (np.arange(t.size) % (20 + i) == 0).astype(float),
            }
        )
    data = {k: (np.random.default_rng(k).uniform(-5, 5, (30, 2)), None) for k in range(1, 5)}
    ch3._figures(trajs, s, tmp_path)
    ch3._data_figure({"data": data}, tmp_path)
    assert len(captured) == 4
    for fig in captured:
        assert plot.figure_problems(fig) == [], fig.get_suptitle()


def test_campaign_report_figures_follow_the_rules(captured, tmp_path):
    import pandas as pd

    from gpsafe.campaign import report
    from gpsafe.campaign.certify import Certificate

    rng = np.random.default_rng(0)
    rows, certs = [], []
    for sc in ("acc", "robot"):
        for m in ("ch6-nominal", "egpbarrier"):
            h = rng.normal(0.5, 0.3, 20)
            rows += [
                {
                    "scenario": sc,
                    "method": m,
                    "options": "{}",
                    "min_h_true": v,
                    "mean_margin": v + 1.0,
                    "time_to_target": 5.0 + v,
                }
                for v in h
            ]
            certs.append(
                Certificate(sc, m, m, "{}", 20, int((h < 0).sum()), 0, 0.05, h.mean(), h.min(), 5.0, 1.0, 1.5)
            )
    report.figures(tmp_path, certs, pd.DataFrame(rows), 0.05)
    assert len(captured) == 3
    for fig in captured:
        assert plot.figure_problems(fig) == [], fig.get_suptitle()
    ylabels = [a.get_ylabel() for fig in captured for a in fig.axes]
    assert "min true h(x) [m]" in ylabels and "min true h(x) [m²]" in ylabels
    assert "P(violation) [-]" in ylabels and "time to target [s]" in ylabels
