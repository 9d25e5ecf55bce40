"""``report.md`` and the figures of a campaign, from its whole result table."""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.campaign.certify import CONFIDENCE, DEFAULT_RHO, Certificate, certificates
from gpsafe.campaign.spec import Campaign
from gpsafe.campaign.store import ResultStore

__all__ = ["campaign_table", "figures", "write_report"]


def campaign_table(out: str | Path, campaign: Campaign) -> Any:
    """The rows of ``campaign``'s tasks in ``out`` (pandas; rows of other tasks in the folder ignored)."""
    df = ResultStore(out).read()
    keys = {t["key"] for t in campaign.tasks()}
    return df[df["key"].isin(keys)].reset_index(drop=True)


def _fmt(v: float, digits: int = 3) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}g}"


def _opts_label(opts: str, defaults: dict[str, Any]) -> str:
    d = json.loads(opts)
    diff = {k: v for k, v in d.items() if defaults.get(k) != v}
    return ", ".join(f"{k}={v}" for k, v in sorted(diff.items())) or "defaults"


def figures(
    out: Path,
    certs: list[Certificate],
    df: Any,
    rho: float | None,
    defaults: dict[str, Any] | None = None,
    names: Mapping[str, str] | None = None,
    goal: bool = True,
) -> list[Path]:
    """Violation rate with its interval per method, min-h distribution, conservativeness
    (``defaults``: the family's option defaults, to label cells by what differs; ``names``: the
    panel title of each scenario; ``goal``: whether any scenario has a target, else no
    time-to-target panels); units on every value axis (h in the plant's unit: :func:`_h_unit`),
    one legend per figure."""
    from gpsafe.sim import plot

    if not certs:
        return []
    defaults = defaults or {}
    names = names or {}
    scenarios = list(dict.fromkeys(c.scenario for c in certs))
    written: list[Path] = []
    ns = len(scenarios)
    fig, ax = plot.figure_grid(1, ns, title=f"Violation rate, {int(CONFIDENCE * 100)} % Clopper–Pearson")
    for j, sc in enumerate(scenarios):
        a = ax[0, j]
        cs = [c for c in certs if c.scenario == sc]
        labels = [
            c.label
            + (
                ""
                if _opts_label(c.options, defaults) == "defaults"
                else f"\n{_opts_label(c.options, defaults)}"
            )
            for c in cs
        ]
        rate = np.array([c.rate for c in cs])
        lo = np.array([c.interval[0] for c in cs])
        hi = np.array([c.interval[1] for c in cs])
        pos = np.arange(len(cs))
        bars = a.errorbar(
            pos,
            rate,
            yerr=[rate - lo, hi - rate],
            fmt="o",
            capsize=4,
            label=f"violation rate, {int(CONFIDENCE * 100)} % interval",
        )
        for part in bars.get_children():
            part.set_gid("part")  # named by the container's legend entry
        if rho is not None:
            a.axhline(rho, color="r", ls="--", lw=1, label=f"target ρ = {rho:g}")
        else:  # each cell's own target (implied by its ψ, or the default)
            a.scatter(pos, [c.rho for c in cs], marker="_", s=300, color="r", label="target ρ of the cell")
        a.set_xticks(pos, labels, rotation=30, ha="right", fontsize=8)
        a.set_ylim(-0.02, 1.02)
        _categorical(a)
        a.set_ylabel("P(violation) [-]")
        a.set_title(names.get(sc, sc))
    plot.figure_legend(fig, fontsize=8)
    written += plot.save_figure(fig, out / "violation_rate.png", formats=("png",), dpi=110)

    fig, ax = plot.figure_grid(1, ns, title="Distribution of the minimum true h over seeds")
    for j, sc in enumerate(scenarios):
        a = ax[0, j]
        cs = [c for c in certs if c.scenario == sc]
        data = []
        for c in cs:
            sel = df[(df.scenario == sc) & (df.method == c.method) & (df.options == c.options)]
            v = sel["min_h_true"].to_numpy(dtype=float)
            data.append(v[np.isfinite(v)])
        _boxes(a, data, [c.label for c in cs])
        a.axhline(0.0, color="k", lw=0.8, label="h = 0 (safety boundary)")
        a.set_ylabel(f"min true h(x) [{_h_unit(sc)}]")
        a.set_title(names.get(sc, sc))
    plot.figure_legend(fig, fontsize=8)
    written += plot.save_figure(fig, out / "min_h.png", formats=("png",), dpi=110)

    panels = ["mean_margin", "time_to_target"] if goal else ["mean_margin"]
    fig, ax = plot.figure_grid(
        len(panels), ns, title="Conservativeness: mean true h" + (" and time to target" if goal else "")
    )
    for j, sc in enumerate(scenarios):
        cs = [c for c in certs if c.scenario == sc]
        ylabels = {"mean_margin": f"mean true h [{_h_unit(sc)}]", "time_to_target": "time to target [s]"}
        for i, col in enumerate(panels):
            ylabel = ylabels[col]
            a = ax[i, j]
            data = []
            for c in cs:
                sel = df[(df.scenario == sc) & (df.method == c.method) & (df.options == c.options)]
                v = sel[col].to_numpy(dtype=float)
                data.append(v[np.isfinite(v)])
            _boxes(a, data, [c.label for c in cs])
            a.set_ylabel(ylabel)
            a.set_title(names.get(sc, sc))
    plot.figure_legend(fig, fontsize=8)
    written += plot.save_figure(fig, out / "conservativeness.png", formats=("png",), dpi=110)
    return written


def _h_unit(scenario: str) -> str:
    """The unit of the safety function h of a built-in scenario's plant: the ACC's distances are in
    m (h = z − D, or the headway of Chapter 5), the robot's h = ‖p − c‖² − R² is in m²; a user
    plant's unit is not known here."""
    if ":" in scenario:
        return "unit of h"
    if "robot" in scenario:
        return "m²"
    if "acc" in scenario:
        return "m"
    return "unit of h"


def _categorical(ax: Any) -> None:
    """A method axis: labelled "method", no unit (gid ``categorical`` for plot.figure_problems)."""
    ax.set_xlabel("method")
    ax.set_gid("categorical")


def _boxes(ax: Any, data: list[Any], labels: list[str]) -> None:
    """Box plots of ``data`` over the method axis, one legend entry for the first median."""
    parts = ax.boxplot(data, tick_labels=labels)
    for artists in parts.values():
        for artist in artists:
            artist.set_gid("part")
    if parts["medians"]:
        first = parts["medians"][0]
        first.set_gid(None)
        first.set_label("median (box: quartiles, whiskers: 1.5 IQR, ○: beyond)")
    ax.tick_params(axis="x", rotation=30, labelsize=8)
    _categorical(ax)


def write_report(out: str | Path, campaign: Campaign, run: Any = None) -> Path:
    """``report.md`` (and ``certificates.json``) in ``out`` from every row of the campaign there."""
    from gpsafe.files import atomic_write

    out = Path(out)
    df = campaign_table(out, campaign)
    order = {
        (sc, m): i
        for i, (sc, m) in enumerate((sc, m) for sc in campaign.scenarios for m in campaign.methods_for(sc))
    }
    certs = sorted(
        certificates(df, campaign.rho), key=lambda c: (order.get((c.scenario, c.method), 1e9), c.options)
    )
    defaults = campaign.defaults()
    names = scenario_names(campaign)
    goals = {sc: campaign.family.has_goal(sc) for sc in campaign.scenarios}
    any_goal = any(goals.values())
    figs = figures(out, certs, df, campaign.rho, defaults, names, any_goal)
    total = len(campaign.tasks())
    when = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"# Campaign `{campaign.name}`: Monte-Carlo safety certificates",
        "",
        f"{when} · {len(df)}/{total} tasks in the table · "
        + (
            f"target ρ = {campaign.rho:g}"
            if campaign.rho is not None
            else f"target ρ: the one each method's ψ implies where defined, else {DEFAULT_RHO:g}"
        )
        + f" · {int(CONFIDENCE * 100)} % Clopper–Pearson intervals",
        "",
    ]
    if run is not None:
        lines += [
            f"Last run `{run.run_id}`: {run.ran} tasks run, {run.skipped} already done, {run.errors} errors"
            + (f", {run.stopped_early} not run (cell decided)" if run.stopped_early else "")
            + f", {run.seconds:.1f} s on {run.workers} worker thread(s) ({run.scheduler}).",
            "",
        ]
        for name, reason in getattr(run, "corrupt", []):
            lines += [
                f"**Re-run**: row file `{name}` failed its checks ({reason}); it was moved to "
                "`rows/corrupt/` and its tasks were run again.",
                "",
            ]
    if len(df) < total:
        lines += [f"**Incomplete**: {total - len(df)} tasks have no row yet (rerun to resume).", ""]
    lines += [
        f"A violation is {campaign.family.violation_text}. "
        "**certified**: the upper bound is below ρ; **refuted**: the lower bound is above ρ; "
        "**undecided**: the interval contains ρ; **error**: a task of the cell failed (no certificate).",
        "",
        "| scenario | method | options | runs | violations | rate | 95 % interval | target ρ | verdict vs ρ | "
        "mean min h | worst min h | "
        + ("reached target | median time to target [s] | " if any_goal else "")
        + "mean h | errors |",
        "|---|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if any_goal else "") + "---|---|",
    ]
    for c in certs:
        lo, hi = c.interval
        if not any_goal:
            target = ""
        elif goals.get(c.scenario, True):
            target = f"{_fmt(c.reached)} | {_fmt(c.time_to_target_median)} | "
        else:
            target = "no goal | — | "
        lines.append(
            f"| {names.get(c.scenario, c.scenario)} | {c.label} | {_opts_label(c.options, defaults)} | "
            f"{c.runs} | {c.violations} | "
            f"{_fmt(c.rate)} | [{_fmt(lo)}, {_fmt(hi)}] | {c.rho:.3g} ({c.rho_source}) | **{c.verdict}** | "
            f"{_fmt(c.min_h_mean)} | {_fmt(c.min_h_min)} | {target}{_fmt(c.mean_margin)} | {c.errors} |"
        )
    lines += [
        "",
        "Target ρ: "
        + (
            "stated for the campaign."
            if campaign.rho is not None
            else "the ρ a method's ψ implies by Lemma 2.1.1, ψ² = 2B + 300 γ ln³((N+1)/ρ), taken as "
            "a lower bound (B = 0, γ = the information gain of each seed's data, a lower bound of the "
            "maximum gain; the largest over the cell's seeds), where every seed has one; otherwise "
            f"{DEFAULT_RHO:g}. A ψ of a few units implies none on data of hundreds of points: the ψ "
            "the lemma needs for ρ = 0.05 is each row's `psi_for_default` (metrics column)."
        ),
        "",
        "Figures: " + ", ".join(f"[{p.name}]({p.name})" for p in figs),
        "",
    ]
    lines += per_function_lines(df, defaults, names)
    lines += error_lines(df)
    lines += ["## Options", ""]
    lines += [f"* `{k}` (default `{o.default}`): {o.help}" for k, o in campaign.family.all_options().items()]
    lines += [
        "",
        "## What a seed varies",
        "",
        campaign.family.describe_seeds(campaign.scenarios),
        "",
        'Table: `rows/*.parquet` (one file per finished group; `pyarrow.parquet.read_table("rows")`).',
    ]
    path = atomic_write(out / "report.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    payload = [
        {**c.__dict__, "rate": c.rate, "interval": list(c.interval), "verdict": c.verdict} for c in certs
    ]
    text = json.dumps(strict_json(payload), indent=2, allow_nan=False)  # null, never a bare NaN
    atomic_write(out / "certificates.json", lambda p: p.write_text(text))
    return path


def scenario_names(campaign: Campaign) -> dict[str, str]:
    """How the report names each scenario of ``campaign``: the family's display name (a user
    scenario's own ``name``, not its factory path), the campaign's name for it where two would
    read the same."""
    shown = {sc: campaign.family.display_name(sc) for sc in campaign.scenarios}
    counts = Counter(shown.values())
    return {sc: (n if counts[n] == 1 else sc) for sc, n in shown.items()}


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, ±inf) as ``None``: strict JSON parsers reject
    the bare ``NaN``/``Infinity`` Python's ``json`` writes by default."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.generic):
        return strict_json(obj.item())
    return obj


def error_kinds(df: Any) -> list[tuple[str, int, str, list[str]]]:
    """``[(kind, tasks, first message, cells)]`` of the failed rows, in task-key order: the kind is
    the exception's name (with its stage, e.g. ``data: ValueError``); the first message is the
    first row's of that kind."""
    if len(df) == 0:
        return []
    bad = df[df["error"].notna()].sort_values("key", kind="stable")
    out: dict[str, list[Any]] = {}
    for _, r in bad.iterrows():
        msg = str(r["error"])
        m = re.match(r"^((?:\w+: )?[A-Za-z_][\w.]*)(?::|$)", msg)
        kind = m.group(1) if m else msg.split(":", 1)[0]
        entry = out.setdefault(kind, [kind, 0, msg, []])
        entry[1] += 1
        cell = f"{r['scenario']} / {r['method']}"
        if cell not in entry[3]:
            entry[3].append(cell)
    return [tuple(e) for e in out.values()]  # type: ignore[misc]


def per_function_lines(
    df: Any, defaults: dict[str, Any], names: Mapping[str, str] | None = None
) -> list[str]:
    """``## Per safety function``: for campaigns whose rows keep each safety function's verdict
    (``metrics["violated.<name>"]``, the scenario family), the violation count and rate of each
    function per cell, beside the any-function count the certificate uses (``names``: how each
    scenario is named)."""
    names = names or {}
    ok = df[df["error"].isna()] if "error" in df.columns else df
    cells: dict[tuple[str, str, str], dict[str, list[int]]] = {}
    for _, row in ok.iterrows():
        met = row["metrics"]
        met = json.loads(met) if isinstance(met, str) else (met or {})
        per = {k.split(".", 1)[1]: int(v) for k, v in met.items() if k.startswith("violated.")}
        if not per:
            continue
        cell = cells.setdefault((row["scenario"], row["label"], row["options"]), {})
        for name, v in per.items():
            cell.setdefault(name, []).append(v)
    if not cells:
        return []
    out = [
        "## Per safety function",
        "",
        "| scenario | method | options | safety function | runs | violations | rate |",
        "|---|---|---|---|---|---|---|",
    ]
    for (sc, label, opts), per in cells.items():
        for name, vs in per.items():
            cell = f"| {names.get(sc, sc)} | {label} | {_opts_label(opts, defaults)} | {name} |"
            out.append(f"{cell} {len(vs)} | {sum(vs)} | {_fmt(sum(vs) / len(vs))} |")
    return [*out, ""]


def error_lines(df: Any) -> list[str]:
    """The report's ``## Errors`` section: each kind of failure once, with its first message."""
    kinds = error_kinds(df)
    if not kinds:
        return []
    n = sum(k[1] for k in kinds)
    lines = [
        "## Errors",
        "",
        f"**{n} task(s) failed** (their cells have verdict **error**); the first message of each kind:",
        "",
    ]
    for kind, count, first, cells in kinds:
        shown = ", ".join(cells[:5]) + (f", … ({len(cells)} cells)" if len(cells) > 5 else "")
        one_line = " ".join(first.split())
        lines.append(f"* `{kind}` — {count} task(s), in {shown}: {one_line[:500]}")
    return [*lines, ""]
