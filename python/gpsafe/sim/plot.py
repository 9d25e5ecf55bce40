"""Figures of a :class:`~gpsafe.sim.Trajectory`: the ones a control engineer looks at first.

Every function returns a ``matplotlib.figure.Figure`` built without ``pyplot`` (so no GUI backend
and no global state is touched; rendering is Agg); :func:`save_figure` writes PNG and PDF.

* :func:`plot_states` — states, with the reference (``x_ref`` diagnostics or a callable);
* :func:`plot_barriers` — each ``β_i`` and each ``true.*`` monitor with the zero line, violations shaded;
* :func:`plot_inputs` — commanded vs applied input (held, drawn as steps), ``u_ref``, bounds;
* :func:`plot_estimates` — estimates vs truth (by default ``theta_hat`` vs the true ``θ``);
* :func:`plot_feasibility` — solver verdict, fallback, slack, solve time;
* :func:`save_all` — all of the above that have data, to files.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from gpsafe.sim.trajectory import Trajectory

__all__ = [
    "plot_barriers",
    "plot_estimates",
    "plot_feasibility",
    "plot_inputs",
    "plot_states",
    "save_all",
    "save_figure",
]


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
    """Write ``fig`` as ``path`` with each suffix in ``formats`` (the suffix of ``path`` is replaced)."""
    base = Path(path)
    base.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        if fmt not in ("png", "pdf", "svg"):
            raise ValueError(f"unsupported figure format {fmt!r}")
        target = base.with_suffix(f".{fmt}")
        fig.savefig(target, dpi=dpi)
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
