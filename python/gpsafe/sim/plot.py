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
``draw_*`` function fills one axes; trajectory ``i`` of the mapping is drawn in colour ``C<i>`` in
every panel, so the panels of one figure share their colours and one legend explains them all:

* :func:`figure_grid` — an Agg figure with a grid of axes;
* :func:`draw_series` — one column against time (states, diagnostics), reference lines;
* :func:`draw_levels` — barrier levels with the zero line (symlog axis), infeasible steps marked;
* :func:`draw_inputs` — applied inputs (held) with the input box;
* :func:`draw_paths` — XY paths with obstacle discs and targets;
* :func:`plot_comparison` — a grid of levels, one column of panels per group of trajectories.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from gpsafe.sim.trajectory import Trajectory

__all__ = [
    "ZERO",
    "HLine",
    "draw_inputs",
    "draw_levels",
    "draw_paths",
    "draw_series",
    "figure_grid",
    "plot_barriers",
    "plot_comparison",
    "plot_estimates",
    "plot_feasibility",
    "plot_inputs",
    "plot_states",
    "save_all",
    "save_figure",
]

#: several trajectories by legend label (drawn in this order, trajectory i in colour ``C<i>``)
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
    label: str | None = None  # legend entry (None: not in the legend)
    color: str = "k"
    ls: str = "-"
    lw: float = 0.8


#: the zero line of :func:`draw_levels` (thin, black)
ZERO = HLine(0.0)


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


def _color(i: int) -> str:
    return f"C{i % 10}"


def _hlines(ax: Axes, lines: Iterable[HLine]) -> None:
    for h in lines:
        kw: dict[str, Any] = {"color": h.color, "ls": h.ls, "lw": h.lw}
        if h.label is not None:
            kw["label"] = h.label
        ax.axhline(h.value, **kw)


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
) -> list[Line2D]:
    """Column ``column`` against time, one line per trajectory (label = its key), then the reference
    lines ``hlines``. ``legend``: font size of the axes' legend (None: no legend). With
    ``required=False`` trajectories without the column are skipped (their colour stays reserved).
    Returns the trajectories' lines."""
    _check_column(trajs, column, required)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        if column in tr:
            lines += ax.plot(tr.t, tr[column], label=label, color=_color(i))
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
) -> list[Line2D]:
    """Barrier levels (or any signal whose sign is the point): :func:`draw_series` of ``column``, the
    zero line ``zero`` and a symlog y axis (linear within ``±linthresh``; matplotlib's default when
    None). ``mark_infeasible``: an × on the zero line at each step of a trajectory whose
    ``diag.feasible`` is 0 (label ``"<label> infeasible"``). Returns the trajectories' lines."""
    _check_column(trajs, column, required)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        if column in tr:
            lines += ax.plot(tr.t, tr[column], label=label, color=_color(i))
        if mark_infeasible and "diag.feasible" in tr:
            bad = tr["diag.feasible"] == 0.0
            if bad.any():
                ax.plot(
                    tr.t[bad], np.zeros(int(bad.sum())), "x", color=_color(i), label=f"{label} infeasible"
                )
    if linthresh is None:
        ax.set_yscale("symlog")
    else:
        ax.set_yscale("symlog", linthresh=linthresh)
    _hlines(ax, [zero])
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
) -> list[Line2D]:
    """Applied input ``u.<name>`` of every trajectory, held over each interval (steps), with the
    input box as grey dash-dot lines: ``box = (lo, hi)``, default the ``u_bounds`` row of ``name`` in
    the first trajectory's metadata (infinite bounds are not drawn). Returns the trajectories' lines."""
    column = f"u.{name}"
    _check_column(trajs, column, True)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        lines += ax.step(tr.t, tr[column], where="post", label=label, color=_color(i))
    if box is None and trajs:
        first = next(iter(trajs.values()))
        bounds = first.meta.get("u_bounds")
        if bounds is not None:
            rows = np.asarray(bounds, dtype=float).reshape(-1, 2)
            box = rows[first.input_names.index(name)]
    if box is not None:
        _hlines(ax, [HLine(float(b), color="gray", ls="-.") for b in box if np.isfinite(b)])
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
    xlabel: str | None = None,
    ylabel: str | None = None,
    title: str | None = None,
    legend: float | None = None,
) -> list[Line2D]:
    """Paths in the plane: column ``y`` against column ``x`` for every trajectory, each obstacle
    ``(centre, radius)`` as a grey disc, each target as a black star; equal axis scales. Axis labels
    default to the state names. Returns the trajectories' lines."""
    _check_column(trajs, x, True)
    _check_column(trajs, y, True)
    lines: list[Line2D] = []
    for i, (label, tr) in enumerate(trajs.items()):
        lines += ax.plot(tr[x], tr[y], label=label, color=_color(i))
    for centre, radius in obstacles:
        ax.add_patch(Circle(tuple(centre), radius, color="grey", alpha=0.4))
    for tx, ty in targets:
        ax.plot([tx], [ty], "k*", ms=12)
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
    trajectories; time axes shared, the legend in the top row."""
    if not groups or not rows:
        raise ValueError("a comparison needs at least one group and one row")
    fig, ax = figure_grid(
        len(rows),
        len(groups),
        title=title,
        figsize=figsize or (5.5 * len(groups), 3.25 * len(rows)),
        sharex=True,
    )
    last = len(rows) - 1
    for j, (gname, trajs) in enumerate(groups.items()):
        for i, (column, ylabel) in enumerate(rows.items()):
            draw_levels(
                ax[i, j],
                trajs,
                column,
                ylabel=ylabel,
                xlabel="t [s]" if i == last else None,
                title=gname if i == 0 else None,
                zero=zero,
                linthresh=linthresh,
                legend=legend if i == 0 else None,
            )
    return fig
