"""Figures of :class:`~gpsafe.sim.Trajectory` objects: the one plotting module of gpsafe.

Every function builds on a ``matplotlib.figure.Figure`` made without ``pyplot`` (so no GUI backend
and no global state is touched; rendering is Agg); :func:`save_figure` writes PNG, PDF or SVG.

One trajectory, one figure (what a control engineer looks at first):

* :func:`plot_states` — states, with the reference (``x_ref`` diagnostics or a callable);
* :func:`plot_barriers` — each ``β_i`` and each ``true.*`` monitor with the zero line, violations shaded;
* :func:`plot_inputs` — commanded vs applied input (held, drawn as steps), ``u_ref``, bounds;
* :func:`plot_estimates` — estimates vs truth (by default ``theta_hat`` vs the true ``θ``);
* :func:`plot_feasibility` — solver verdict, fallback, slack, solve time;
* :func:`save_all` — all of the above that have data, to files.

Several trajectories (``{label: Trajectory}``), the building blocks of the experiment figures. Each
``draw_*`` function fills one axes; trajectory ``i`` of the mapping (or of ``order``) is drawn in
:func:`line_style` ``(i)`` in every panel, so the panels of one figure share their styles and one
legend explains them all:

* :func:`figure_grid` — an Agg figure with a grid of axes;
* :func:`draw_series` — one column against time (states, diagnostics), reference lines;
* :func:`draw_levels` — barrier levels with the zero line (symlog axis), infeasible steps marked;
* :func:`draw_inputs` — applied inputs (held) with the input box;
* :func:`draw_paths` — XY paths with obstacle discs, targets and the start;
* :func:`draw_line` — one data line in a trajectory style (for figures drawn by hand);
* :func:`plot_comparison` — a grid of levels, one column of panels per group of trajectories.

The rules every multi-trajectory figure follows (the thesis's figures read that way):

* :func:`line_style` — trajectory ``i`` gets a colour, a dash pattern and a marker (markers every
  ~1/12 of the samples, staggered per line), so lines lying on top of each other stay distinguishable;
* :func:`figure_legend` — one legend per figure, below the panels, naming every labelled line of
  every panel once (reference lines, obstacles and targets included);
* :func:`robust_ylim` — when a few samples (≤ 1 % of a line's samples) would squash the rest, the
  y limits follow the bulk of the data and a note on the panel says what was clipped;
* :func:`share_time_range` — every time axis of a figure shows the same range (:func:`horizon`);
* :func:`finish_figure` — all three at once; :func:`figure_problems` checks a figure against the
  rules (a unit in ``[..]`` on every axis label, one legend naming every line, distinct styles,
  consistent time ranges, no squashed axis).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from gpsafe.sim.trajectory import Trajectory

__all__ = [
    "MARKS_PER_LINE",
    "ZERO",
    "HLine",
    "draw_inputs",
    "draw_levels",
    "draw_line",
    "draw_paths",
    "draw_series",
    "figure_grid",
    "figure_legend",
    "figure_problems",
    "finish_figure",
    "horizon",
    "line_style",
    "plot_barriers",
    "plot_comparison",
    "plot_estimates",
    "plot_feasibility",
    "plot_inputs",
    "plot_states",
    "robust_ylim",
    "save_all",
    "save_figure",
    "share_time_range",
]

#: several trajectories by legend label (drawn in this order, trajectory i in ``line_style(i)``)
Trajectories = Mapping[str, Trajectory]


def _figure(
    rows: int, title: str | None, width: float = 7.0, row_height: float = 2.0
) -> tuple[Figure, list[Any]]:
    rows = max(rows, 1)
    fig = Figure(figsize=(width, 0.8 + row_height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0].tolist()
    if title:
        fig.suptitle(title)
    axes[-1].set_xlabel("t [s]")
    return fig, axes


def _held(ax: Any, t: np.ndarray, v: np.ndarray, **kw: Any) -> None:
    """Draw a zero-order-held signal (value at row k holds until row k+1)."""
    ax.step(t, v, where="post", **kw)


def plot_states(
    traj: Trajectory,
    states: Sequence[str] | None = None,
    reference: Callable[[float], Any] | None = None,
    measured: bool = True,
    title: str | None = "States",
) -> Figure:
    """One panel per state: true (line), measured (dots, if noise was on), reference (dashed)."""
    names = list(states) if states is not None else traj.state_names
    fig, axes = _figure(len(names), title)
    ref = None
    if reference is not None:
        ref = np.array([np.asarray(reference(t), dtype=float).reshape(-1) for t in traj.t])
    elif traj.has_diag("x_ref"):
        ref = np.asarray(traj.diag("x_ref"), dtype=float).reshape(len(traj), -1)
    all_names = traj.state_names
    for ax, s in zip(axes, names, strict=True):
        ax.plot(traj.t, traj[f"x.{s}"], label=f"{s} (true)")
        if measured and f"y.{s}" in traj:
            ax.plot(traj.t, traj[f"y.{s}"], ".", ms=2, alpha=0.5, label=f"{s} (measured)")
        if ref is not None and ref.shape[1] == len(all_names):
            ax.plot(traj.t, ref[:, all_names.index(s)], "--", label=f"{s} reference")
        ax.set_ylabel(s)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return fig


def plot_barriers(
    traj: Trajectory, columns: Sequence[str] | None = None, title: str | None = "Safety"
) -> Figure:
    """One panel per β column and ``true.*`` monitor, with the zero line; below-zero stretches shaded."""
    cols = list(columns) if columns is not None else traj.safety_columns()
    if not cols:
        raise ValueError("no β diagnostics or true.* monitors to plot")
    fig, axes = _figure(len(cols), title)
    for ax, c in zip(axes, cols, strict=True):
        v = traj[c]
        ax.plot(traj.t, v, label=c)
        ax.axhline(0.0, color="k", lw=0.8)
        below = np.nan_to_num(v, nan=0.0) < 0
        if below.any():
            ax.fill_between(
                traj.t,
                0,
                1,
                where=below,
                transform=ax.get_xaxis_transform(),
                color="red",
                alpha=0.15,
                label="violation",
            )
        ax.set_ylabel(c.split(".", 1)[1] if "." in c else c)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return fig


def plot_inputs(traj: Trajectory, u_bounds: Any = None, title: str | None = "Inputs") -> Figure:
    """One panel per input: commanded and applied (held over each interval), ``u_ref`` if logged, bounds
    (from ``u_bounds`` or the trajectory's metadata)."""
    names = traj.input_names
    fig, axes = _figure(len(names), title)
    bounds = u_bounds if u_bounds is not None else traj.meta.get("u_bounds")
    box = None if bounds is None else np.asarray(bounds, dtype=float).reshape(len(names), 2)
    uref = (
        np.asarray(traj.diag("u_ref"), dtype=float).reshape(len(traj), -1) if traj.has_diag("u_ref") else None
    )
    for i, (ax, s) in enumerate(zip(axes, names, strict=True)):
        if f"u_cmd.{s}" in traj:
            _held(ax, traj.t, traj[f"u_cmd.{s}"], label="commanded")
        _held(ax, traj.t, traj[f"u.{s}"], ls="--", label="applied")
        if uref is not None and uref.shape[1] == len(names):
            _held(ax, traj.t, uref[:, i], ls=":", label="u_ref")
        if box is not None:
            for b in box[i]:
                if np.isfinite(b):
                    ax.axhline(b, color="gray", ls="-.", lw=0.8)
        ax.set_ylabel(s)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return fig


def _default_estimate_pairs(traj: Trajectory) -> dict[str, str]:
    pairs: dict[str, str] = {}
    inputs = traj.input_names
    if traj.has_diag("theta_hat"):
        est = [c for c in traj.group("diag") if c == "diag.theta_hat" or c.startswith("diag.theta_hat[")]
        for i, c in enumerate(est):
            if i < len(inputs) and f"fault.theta.{inputs[i]}" in traj:
                pairs[c] = f"fault.theta.{inputs[i]}"
            else:
                pairs[c] = ""
    return pairs


def plot_estimates(
    traj: Trajectory, pairs: Mapping[str, str] | None = None, title: str | None = "Estimates"
) -> Figure:
    """Estimate columns vs truth columns (``{estimate: truth}``; truth ``""`` draws the estimate alone).
    Default: ``diag.theta_hat[i]`` against ``fault.theta.<input i>``."""
    pairs = dict(pairs) if pairs is not None else _default_estimate_pairs(traj)
    if not pairs:
        raise ValueError("no estimates to plot: pass pairs={estimate column: truth column}")
    fig, axes = _figure(len(pairs), title)
    for ax, (est, truth) in zip(axes, pairs.items(), strict=True):
        ax.plot(traj.t, traj[est], label=est)
        if truth:
            _held(ax, traj.t, traj[truth], ls="--", label=f"{truth} (truth)")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return fig


_FEAS_KEYS = ("feasible", "fallback", "slack", "status", "solve_time", "gp_size")


def plot_feasibility(
    traj: Trajectory, keys: Iterable[str] = _FEAS_KEYS, title: str | None = "Feasibility"
) -> Figure:
    """The filter's verdict over time: every present key of ``feasible``, ``fallback``, ``slack``,
    ``status``, ``solve_time``, ``gp_size`` (and the controller's wall time), infeasible rows marked."""
    present = [k for k in keys if traj.has_diag(k)]
    panels = [*present, "ctrl.wall_time"] if "ctrl.wall_time" in traj else present
    if not panels:
        raise ValueError("no feasibility diagnostics to plot")
    fig, axes = _figure(len(panels), title)
    bad = traj["diag.feasible"] == 0.0 if "diag.feasible" in traj else None
    for ax, k in zip(axes, panels, strict=True):
        v = traj[k] if k == "ctrl.wall_time" else traj.diag(k)
        _held(ax, traj.t, v, label=k)
        if bad is not None and bad.any():
            ax.fill_between(
                traj.t,
                0,
                1,
                where=bad,
                transform=ax.get_xaxis_transform(),
                color="red",
                alpha=0.15,
                label="infeasible",
            )
        ax.set_ylabel(k)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    return fig


def save_figure(
    fig: Figure, path: str | Path, formats: Sequence[str] = ("png", "pdf"), dpi: int = 150
) -> list[Path]:
    """Write ``fig`` as ``path`` with each suffix in ``formats`` (the suffix of ``path`` is replaced).

    Each file is written under ``<stem>.part.<fmt>`` and renamed, so an interrupted save never
    leaves a truncated figure under the final name. Returns the paths written."""
    base = Path(path)
    for fmt in formats:
        if fmt not in ("png", "pdf", "svg"):
            raise ValueError(f"unsupported figure format {fmt!r}")
    base.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        target = base.with_suffix(f".{fmt}")
        tmp = target.with_name(f"{target.stem}.part.{fmt}")
        try:
            fig.savefig(tmp, dpi=dpi, format=fmt)
            tmp.replace(target)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        out.append(target)
    return out


def save_all(
    traj: Trajectory, directory: str | Path, prefix: str = "", formats: Sequence[str] = ("png", "pdf")
) -> list[Path]:
    """Every figure that has data (states and inputs always), as ``directory/<prefix><name>.<fmt>``."""
    directory = Path(directory)
    makers: list[tuple[str, Callable[[Trajectory], Figure]]] = [
        ("states", plot_states),
        ("inputs", plot_inputs),
    ]
    if traj.safety_columns():
        makers.append(("safety", plot_barriers))
    if _default_estimate_pairs(traj):
        makers.append(("estimates", plot_estimates))
    if any(traj.has_diag(k) for k in _FEAS_KEYS):
        makers.append(("feasibility", plot_feasibility))
    written: list[Path] = []
    for name, make in makers:
        written += save_figure(make(traj), directory / f"{prefix}{name}", formats)
    return written


# ---------------------------------------------------------------------- several trajectories
@dataclass(frozen=True)
class HLine:
    """A horizontal reference line: a leader speed, a safe distance, the zero level."""

    value: float
    label: str | None = None  # legend entry (None: "zero" for the zero line of draw_levels, else none)
    color: str = "k"
    ls: str = "-"
    lw: float = 0.8


#: the zero line of :func:`draw_levels` (thin, black)
ZERO = HLine(0.0)

#: trajectory colours: matplotlib's default cycle without its grey C7 (grey is for reference lines)
PALETTE = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9")
#: trajectory dash patterns (cycled with period 4, colours and markers with period 9)
DASHES = ("-", "--", "-.", ":")
#: trajectory markers (hollow); "x" and "*" stay free for infeasible steps and targets
MARKERS = ("o", "s", "^", "v", "D", "P", "<", ">", "h")
#: markers drawn per trajectory line (every ``n // MARKS_PER_LINE`` samples, staggered per line)
MARKS_PER_LINE = 12

_UNIT = re.compile(r"\[[^\]]+\]")
_TIME_LABEL = re.compile(r"^t \[")


def line_style(index: int, samples: int | None = None) -> dict[str, Any]:
    """Matplotlib keywords of trajectory ``index``: its colour, dash pattern and hollow marker (the
    triple is unique for indices below 36), and with the number of ``samples`` of the line a
    ``markevery`` of about :data:`MARKS_PER_LINE` markers, offset per index so that the markers of
    lines lying on top of each other do not coincide."""
    kw: dict[str, Any] = {
        "color": PALETTE[index % len(PALETTE)],
        "ls": DASHES[index % len(DASHES)],
        "marker": MARKERS[index % len(MARKERS)],
        "ms": 4.0,
        "mfc": "none",
        "mew": 0.9,
        "lw": 1.2,
    }
    if samples is not None:
        step = max(1, samples // MARKS_PER_LINE)
        kw["markevery"] = (int((index * 0.618034) % 1.0 * step), step)
    return kw


def _color(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def _style_index(i: int, label: str, order: Sequence[str] | None) -> int:
    """The style index of trajectory ``label`` (position ``i`` in its mapping, or in ``order``)."""
    if order is not None and label in order:
        return list(order).index(label)
    return i


def draw_line(
    ax: Axes, x: Any, y: Any, index: int, label: str, *, step: bool = False, **kw: Any
) -> list[Line2D]:
    """One data line ``y(x)`` in the :func:`line_style` of ``index`` (``kw`` overrides it), held
    over each interval with ``step``. Returns the line."""
    style = line_style(index, len(np.asarray(x)))
    style.update(kw)
    if step:
        return ax.step(x, y, where="post", label=label, **style)
    return ax.plot(x, y, label=label, **style)


def figure_grid(
    rows: int,
    cols: int,
    *,
    title: str | None = None,
    figsize: tuple[float, float] | None = None,
    sharex: bool = False,
) -> tuple[Figure, np.ndarray]:
    """An Agg figure with a ``rows × cols`` grid of axes (always a 2-D array), constrained layout;
    default size 5.5 × 3.25 in per panel."""
    if rows < 1 or cols < 1:
        raise ValueError(f"a grid needs at least one row and one column, got {rows} × {cols}")
    fig = Figure(figsize=figsize or (5.5 * cols, 3.25 * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    if title:
        fig.suptitle(title)
    return fig, axes


def _hlines(ax: Axes, lines: Iterable[HLine]) -> None:
    for h in lines:
        kw: dict[str, Any] = {"color": h.color, "ls": h.ls, "lw": h.lw}
        if h.label is not None:
            kw["label"] = h.label
        ax.axhline(h.value, gid="reference", **kw)


def _finish(
    ax: Axes, xlabel: str | None, ylabel: str | None, title: str | None, legend: float | None
) -> None:
    if xlabel is not None:
        ax.set_xlabel(xlabel)
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    if title is not None:
        ax.set_title(title)
    if legend is not None:
        ax.legend(fontsize=legend)


def _check_column(trajs: Trajectories, column: str, required: bool) -> None:
    if required:
        missing = [label for label, tr in trajs.items() if column not in tr]
        if missing:
            raise KeyError(f"no column {column!r} in the trajectories {missing}")


def draw_series(
    ax: Axes,
    trajs: Trajectories,
    column: str,
    *,
    ylabel: str | None = None,
    xlabel: str | None = "t [s]",
    title: str | None = None,
    hlines: Sequence[HLine] = (),
    legend: float | None = None,
    required: bool = True,
    order: Sequence[str] | None = None,
) -> list[Line2D]:
    """Column ``column`` against time, one line per trajectory (label = its key, style
    :func:`line_style` of its position — or of its position in ``order``, the labels of the whole
    figure), then the reference lines ``hlines``. ``legend``: font size of an axes legend (None: no
    legend; figures use one :func:`figure_legend`). With ``required=False`` trajectories without the
    column are skipped (their style stays reserved). Returns the trajectories' lines."""
    _check_column(trajs, column, required)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        if column in tr:
            lines += draw_line(ax, tr.t, tr[column], _style_index(i, label, order), label)
    _hlines(ax, hlines)
    _finish(ax, xlabel, ylabel, title, legend)
    return lines


def draw_levels(
    ax: Axes,
    trajs: Trajectories,
    column: str,
    *,
    ylabel: str | None = None,
    xlabel: str | None = "t [s]",
    title: str | None = None,
    zero: HLine = ZERO,
    linthresh: float | None = None,
    mark_infeasible: bool = False,
    legend: float | None = None,
    required: bool = True,
    order: Sequence[str] | None = None,
) -> list[Line2D]:
    """Barrier levels (or any signal whose sign is the point): :func:`draw_series` of ``column``, the
    zero line ``zero`` (legend entry "zero" unless it has a label) and a symlog y axis (linear
    within ``±linthresh``; matplotlib's default when None). ``mark_infeasible``: an × on the zero
    line at each step of a trajectory whose ``diag.feasible`` is 0 (label ``"<label> infeasible"``,
    in the trajectory's colour). Returns the trajectories' lines."""
    _check_column(trajs, column, required)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        k = _style_index(i, label, order)
        if column in tr:
            lines += draw_line(ax, tr.t, tr[column], k, label)
        if mark_infeasible and "diag.feasible" in tr:
            bad = tr["diag.feasible"] == 0.0
            if bad.any():
                ax.plot(
                    tr.t[bad],
                    np.zeros(int(bad.sum())),
                    "x",
                    color=_color(k),
                    ms=6,
                    label=f"{label} infeasible",
                )
    if linthresh is None:
        ax.set_yscale("symlog")
    else:
        ax.set_yscale("symlog", linthresh=linthresh)
    _hlines(ax, [zero if zero.label is not None else HLine(zero.value, "zero", zero.color, zero.ls, zero.lw)])
    _finish(ax, xlabel, ylabel, title, legend)
    return lines


def draw_inputs(
    ax: Axes,
    trajs: Trajectories,
    name: str,
    *,
    box: Any = None,
    ylabel: str | None = None,
    xlabel: str | None = "t [s]",
    title: str | None = None,
    legend: float | None = None,
    order: Sequence[str] | None = None,
) -> list[Line2D]:
    """Applied input ``u.<name>`` of every trajectory, held over each interval (steps), with the
    input box as grey dash-dot lines labelled "input bound": ``box = (lo, hi)``, default the
    ``u_bounds`` row of ``name`` in the first trajectory's metadata (infinite bounds are not drawn).
    Returns the trajectories' lines."""
    column = f"u.{name}"
    _check_column(trajs, column, True)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        lines += draw_line(ax, tr.t, tr[column], _style_index(i, label, order), label, step=True)
    if box is None and trajs:
        first = next(iter(trajs.values()))
        bounds = first.meta.get("u_bounds")
        if bounds is not None:
            rows = np.asarray(bounds, dtype=float).reshape(-1, 2)
            box = rows[first.input_names.index(name)]
    if box is not None:
        _hlines(ax, [HLine(float(b), "input bound", "gray", "-.") for b in box if np.isfinite(b)])
    _finish(ax, xlabel, ylabel if ylabel is not None else name, title, legend)
    return lines


def draw_paths(
    ax: Axes,
    trajs: Trajectories,
    x: str = "x.x1",
    y: str = "x.x2",
    *,
    obstacles: Sequence[tuple[tuple[float, float], float]] = (),
    targets: Sequence[tuple[float, float]] = (),
    start: bool = False,
    xlabel: str | None = None,
    ylabel: str | None = None,
    title: str | None = None,
    legend: float | None = None,
    order: Sequence[str] | None = None,
) -> list[Line2D]:
    """Paths in the plane: column ``y`` against column ``x`` for every trajectory, each obstacle
    ``(centre, radius)`` as a grey disc (legend "obstacle"), each target as a black star ("target"),
    with ``start`` the first trajectory's first point as a black circle ("start"); equal axis
    scales. Axis labels default to the state names. Returns the trajectories' lines."""
    _check_column(trajs, x, True)
    _check_column(trajs, y, True)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        lines += draw_line(ax, tr[x], tr[y], _style_index(i, label, order), label)
    for centre, radius in obstacles:
        ax.add_patch(Circle(tuple(centre), radius, color="grey", alpha=0.4, label="obstacle"))
    for tx, ty in targets:
        ax.plot([tx], [ty], "k*", ms=12, ls="none", label="target")
    if start and trajs:
        first = next(iter(trajs.values()))
        ax.plot([first[x][0]], [first[y][0]], "ko", ms=6, mfc="white", ls="none", label="start")
    ax.set_aspect("equal")
    _finish(
        ax,
        xlabel if xlabel is not None else x.split(".", 1)[-1],
        ylabel if ylabel is not None else y.split(".", 1)[-1],
        title,
        legend,
    )
    return lines


def plot_comparison(
    groups: Mapping[str, Trajectories],
    rows: Mapping[str, str],
    *,
    title: str | None = None,
    figsize: tuple[float, float] | None = None,
    zero: HLine = ZERO,
    linthresh: float | None = None,
    legend: float | None = 7,
) -> Figure:
    """A comparison grid of levels: one column of panels per group (titled by its key), one row per
    column of ``rows`` (``{column: y label}``), each panel a :func:`draw_levels` of the group's
    trajectories (one label, one style in every panel); time axes shared (the longest horizon),
    one figure legend of font size ``legend`` (None: none), axes squashed by an outlier clipped
    (:func:`finish_figure`)."""
    if not groups or not rows:
        raise ValueError("a comparison needs at least one group and one row")
    fig, ax = figure_grid(
        len(rows),
        len(groups),
        title=title,
        figsize=figsize or (5.5 * len(groups), 3.25 * len(rows)),
        sharex=True,
    )
    order = list(dict.fromkeys(label for trajs in groups.values() for label in trajs))
    for j, (gname, trajs) in enumerate(groups.items()):
        for i, (column, ylabel) in enumerate(rows.items()):
            draw_levels(
                ax[i, j],
                trajs,
                column,
                ylabel=ylabel,
                xlabel="t [s]",
                title=gname if i == 0 else None,
                zero=zero,
                linthresh=linthresh,
                order=order,
            )
    finish_figure(fig, xlim=horizon(*groups.values()), legend=legend is not None, fontsize=legend or 7)
    return fig


# ---------------------------------------------------------------------- the rules of a figure
def horizon(*groups: Trajectories) -> tuple[float, float]:
    """``(first t, last t)`` over every trajectory of the mappings ``groups``: the common time range."""
    ts = [tr.t for trajs in groups for tr in trajs.values() if len(tr.t)]
    if not ts:
        raise ValueError("no trajectory to take a horizon from")
    return float(min(t[0] for t in ts)), float(max(t[-1] for t in ts))


def share_time_range(axes: Iterable[Axes], xlim: tuple[float, float]) -> None:
    """The same x range ``xlim`` (e.g. :func:`horizon`) on every axes of ``axes``."""
    for ax in axes:
        ax.set_xlim(*xlim)


def _is_time_axis(ax: Axes) -> bool:
    return bool(_TIME_LABEL.match(ax.get_xlabel()))


def _samples(ax: Axes) -> tuple[list[tuple[np.ndarray, str]], np.ndarray]:
    """Finite y data of the data lines of ``ax`` (with their labels) and the reference values."""
    data: list[tuple[np.ndarray, str]] = []
    refs: list[float] = []
    for ln in ax.get_lines():
        y = np.asarray(ln.get_ydata(), dtype=float).reshape(-1)
        y = y[np.isfinite(y)]
        if not y.size:
            continue
        if ln.get_gid() == "reference":
            refs.append(float(y[0]))
        else:
            data.append((y, str(ln.get_label())))
    return data, np.asarray(refs, dtype=float)


def _robust_range(
    ax: Axes, fraction: float, margin: float
) -> tuple[tuple[float, float], tuple[float, float], Any] | None:
    """In the y scale's coordinates: ``(robust lo, hi)`` — the range of every line without its own
    ``fraction`` most extreme samples on each side (a line too short to drop one sample counts in
    full), widened to the reference lines and by ``margin`` of the span —, the ``(lo, hi)`` of all
    data and the scale transform; None when no line is long enough to tell an outlier."""
    data, refs = _samples(ax)
    tr = ax.yaxis.get_transform()

    def scaled(v: np.ndarray) -> np.ndarray:
        out = np.asarray(tr.transform(np.asarray(v, dtype=float).reshape(-1, 1))).reshape(-1)
        return np.sort(out[np.isfinite(out)])  # (a log axis maps 0 to -inf)

    los, his, full_los, full_his, long_enough = [], [], [], [], False
    for y, _ in data:
        s = scaled(y)
        if not s.size:
            continue
        k = int(fraction * s.size)
        long_enough |= k >= 1
        los.append(float(s[k]))
        his.append(float(s[-1 - k]))
        full_los.append(float(s[0]))
        full_his.append(float(s[-1]))
    if not long_enough:
        return None
    r = scaled(refs)
    lo, hi = min([*los, *r]), max([*his, *r])
    full_lo, full_hi = min([*full_los, *r]), max([*full_his, *r])
    span = hi - lo
    if span <= 0.0:
        span = max(abs(hi), 1.0) * 0.1
    return (lo - margin * span, hi + margin * span), (full_lo, full_hi), tr


def robust_ylim(
    ax: Axes, *, fraction: float = 0.01, factor: float = 3.0, margin: float = 0.08, note: bool = True
) -> str | None:
    """Clip the y range of ``ax`` when a few samples squash the rest: if the data's full range is
    more than ``factor`` times the range without each line's ``fraction`` most extreme samples on
    each side (in the axis's scale: linear, log or symlog; reference lines always kept in view; a
    transient lasting longer than ``fraction`` of a line is data, not an outlier), the limits
    follow the bulk (``margin`` of its span around it) and — with ``note`` — a note on the panel
    names each clipped extreme, its line and how many samples lie outside. Returns the note (None:
    nothing clipped)."""
    got = _robust_range(ax, fraction, margin)
    if got is None:
        return None
    (lo, hi), (full_lo, full_hi), tr = got
    if full_hi - full_lo <= factor * (hi - lo) / (1.0 + 2.0 * margin):
        return None
    back = tr.inverted()
    ylo, yhi = (float(v) for v in np.asarray(back.transform(np.array([[lo], [hi]]))).reshape(-1))
    data, _ = _samples(ax)
    parts = []
    for side, outside, pick in (
        ("min", lambda y: y < ylo, np.argmin),
        ("max", lambda y: y > yhi, np.argmax),
    ):
        n = sum(int(outside(y).sum()) for y, _ in data)
        if n:
            values = [(float(y[pick(y)]), label) for y, label in data]
            value, label = (min if side == "min" else max)(values)
            parts.append(f"{side} {value:.3g} ({label}; {n} sample{'s' if n > 1 else ''} outside)")
    if not parts:
        return None
    ax.set_ylim(ylo, yhi)
    text = "clipped: " + ", ".join(parts)
    if note:
        ax.text(
            0.01,
            0.02,
            text,
            transform=ax.transAxes,
            fontsize=6,
            ha="left",
            va="bottom",
            color="0.25",
            gid="clip-note",
            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.7", "alpha": 0.85},
        )
    return text


def figure_legend(
    fig: Figure, *, fontsize: float = 7, ncols: int | None = None, loc: str = "outside lower center"
) -> Any:
    """One legend for the whole figure, below the panels: every labelled artist of every axes,
    each label once (the first artist drawn with it), in drawing order; axes legends are removed."""
    handles: list[Artist] = []
    labels: list[str] = []
    for ax in fig.axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(h)
                labels.append(label)
        if ax.get_legend() is not None:
            ax.get_legend().remove()
    for leg in list(fig.legends):
        leg.remove()
    if not labels:
        return None
    n = ncols or min(len(labels), 5)
    return fig.legend(handles, labels, loc=loc, ncols=n, fontsize=fontsize, frameon=False)


def finish_figure(
    fig: Figure,
    *,
    xlim: tuple[float, float] | None = None,
    clip: bool = True,
    legend: bool = True,
    fontsize: float = 7,
) -> Figure:
    """Apply the figure rules: every time axis (x label ``t [..]``) to ``xlim`` (:func:`horizon`),
    :func:`robust_ylim` on each time axis (``clip``), one :func:`figure_legend` (``legend``)."""
    time_axes = [ax for ax in fig.axes if _is_time_axis(ax)]
    for ax in time_axes:  # tick labels on every time axis (sharex hides the inner ones)
        ax.xaxis.set_tick_params(labelbottom=True)
    if xlim is not None:
        share_time_range(time_axes, xlim)
    if clip:
        for ax in time_axes:
            robust_ylim(ax)
    if legend:
        figure_legend(fig, fontsize=fontsize)
    return fig


def _style(ln: Line2D) -> tuple[Any, ...]:
    return (to_rgba(ln.get_color()), ln.get_linestyle(), ln.get_marker())


def figure_problems(fig: Figure, *, factor: float = 4.0, fraction: float = 0.01) -> list[str]:
    """What breaks the figure rules (empty: none): an axis label without a unit in ``[..]`` (the x
    axis of an axes whose gid is ``"categorical"`` excepted), a legend per axes or not exactly one
    figure legend, a labelled artist missing from it or an unlabelled one (gid ``"part"``: a piece
    of a labelled artist, e.g. a box plot's whiskers), two labels drawn in the same (colour, dash,
    marker), time axes with different x ranges, a time axis whose y range is more than ``factor``
    times the range of its data without each line's ``fraction`` most extreme samples and has no
    clip note."""
    problems: list[str] = []
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
    if len(fig.legends) != 1:
        problems.append(f"{len(fig.legends)} figure legends (want exactly one)")
    named = {t.get_text() for leg in fig.legends for t in leg.get_texts()}
    styles: dict[tuple[Any, ...], set[str]] = {}
    for k, ax in enumerate(axes):
        name = ax.get_title() or f"axes {k}"
        if ax.get_gid() != "categorical" and not _UNIT.search(ax.get_xlabel()):
            problems.append(f"{name}: x label {ax.get_xlabel()!r} has no unit [..]")
        if not _UNIT.search(ax.get_ylabel()):
            problems.append(f"{name}: y label {ax.get_ylabel()!r} has no unit [..]")
        if ax.get_legend() is not None:
            problems.append(f"{name}: a legend of its own")
        for artist in [*ax.get_lines(), *ax.patches, *ax.collections]:
            if artist.get_gid() == "part":
                continue
            label = str(artist.get_label())
            if label.startswith("_"):
                problems.append(f"{name}: an unlabelled {type(artist).__name__}")
            elif label not in named:
                problems.append(f"{name}: {label!r} is not in the legend")
        for ln in ax.get_lines():
            label = str(ln.get_label())
            if ln.get_gid() != "part" and not label.startswith("_"):
                styles.setdefault(_style(ln), set()).add(label)
        if _is_time_axis(ax):
            got = _robust_range(ax, fraction, 0.0)
            noted = any(t.get_gid() == "clip-note" for t in ax.texts)
            if got is not None and not noted:
                (lo, hi), _, tr = got
                ylim = np.asarray(tr.transform(np.array([[v] for v in ax.get_ylim()]))).reshape(-1)
                if abs(ylim[1] - ylim[0]) > factor * max(hi - lo, 1e-300):
                    problems.append(f"{name}: y range squashed by a few samples (no clip note)")
    for labels in styles.values():
        if len(labels) > 1:
            problems.append(f"lines {sorted(labels)} share colour, dash and marker")
    xlims = {tuple(np.round(ax.get_xlim(), 9)) for ax in axes if _is_time_axis(ax)}
    if len(xlims) > 1:
        problems.append(f"time axes with different x ranges {sorted(xlims)}")
    return problems
