"""The reproduction report: the thesis's qualitative claims about its figures, with the numbers
measured behind them (R4.1–R4.3 for Figures 4.3–4.5, R6.1–R6.4 for Figures 6.2–6.5; the verdicts
are tabulated in ``docs/chapter4.md`` and ``docs/chapter6.md``).

Each chapter module returns a :class:`ChapterResult`; :func:`write_report` turns the results of one
``gpsafe reproduce`` run into ``report.md``. Every run carries a fresh ``run_id`` that is also
stored in the metadata of each trajectory it saved, so a reader (and a test) can check that the
report was made from those runs and not from stored numbers.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from gpsafe.campaign.certify import clopper_pearson
from gpsafe.files import atomic_write


@dataclass
class RunConfig:
    """Options of one reproduction run (shared by every chapter)."""

    outdir: Path
    quick: bool = True
    plant: str = "fmu"  # "fmu" (the bundled FMU of the true plant) or "native" (CVODE)
    seeds: int = 0  # > 0: repeat each experiment over this many seeds
    progress: bool = True
    sweeps: bool = True  # run the open-choice sweeps of the claims (off: the main settings only)
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex)

    def __post_init__(self) -> None:
        self.outdir = Path(self.outdir)
        if self.plant not in ("fmu", "native"):
            raise ValueError(f"plant must be 'fmu' or 'native', got {self.plant!r}")
        if self.seeds < 0:
            raise ValueError(f"seeds must be >= 0, got {self.seeds}")


#: relative tolerance of level claims ("β stays positive"): a level counts as touching zero, not
#: violating, when ``min β ≥ −LEVEL_RTOL · max |β|`` over the run (scale-aware: a sampled loop that
#: parks on the boundary reads ``h ≈ −1e-6 m`` where ``h`` spans tens of metres)
LEVEL_RTOL = 1e-6

#: outcomes of one level (:func:`level_outcome`) and of a claim
POSITIVE, TOUCHES, NEGATIVE = "positive", "touches", "negative"


def level_outcome(values: Any, rtol: float = LEVEL_RTOL) -> str:
    """``"positive"`` (min > 0), ``"touches"`` (min ≥ −rtol · max|value|) or ``"negative"`` for the
    logged values of one level along a run (NaN entries ignored)."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        raise ValueError("no finite level values")
    lo = float(v.min())
    if lo > 0:
        return POSITIVE
    return TOUCHES if lo >= -rtol * float(np.abs(v).max()) else NEGATIVE


def combine_outcomes(outcomes: Sequence[str]) -> str:
    """The worst of several level outcomes (negative < touches < positive)."""
    order = {NEGATIVE: 0, TOUCHES: 1, POSITIVE: 2}
    return min(outcomes, key=order.__getitem__)


@dataclass
class ChoiceSweep:
    """The verdict of one claim across the values of one open choice (the others at the run's value).

    ``verdicts[i]`` is ``"holds"``, ``"touches"``, ``"does not hold"`` or ``"undecided"`` for
    ``values[i]``; ``used`` is the value of the main run; ``where`` says how the sweep ran."""

    choice: str
    values: list[str]
    verdicts: list[str]
    used: str = ""
    where: str = ""
    note: str = ""
    counts: bool = True  # False: shown for comparison (another method), not an open choice of the claim

    @property
    def depends(self) -> bool:
        return len(set(self.verdicts)) > 1

    def summary(self) -> str:
        """``"bias unit: 0.025 holds, 0.05 does not hold, ..."`` (the main run's value marked)."""
        cells = [
            f"{v}{' (run)' if v == self.used else ''} {d}"
            for v, d in zip(self.values, self.verdicts, strict=True)
        ]
        return f"{self.choice}: " + ", ".join(cells)


def verdict_word(holds: bool | None, touches: bool = False) -> str:
    """The verdict of a claim in words (the values of :attr:`ChoiceSweep.verdicts`)."""
    if holds is None:
        return "undecided"
    if holds and touches:
        return "touches"
    return "holds" if holds else "does not hold"


@dataclass
class Claim:
    """One row of the reproduction table.

    ``touches``: the claim holds only within the numerical tolerance of level claims
    (:data:`~gpsafe.thesis.report.LEVEL_RTOL`; ``holds`` is then True); ``sweeps``: the verdict across each open choice;
    ``open_choices``: every unprinted quantity the verdict depends on, swept or not."""

    id: str  # e.g. "R4.1"
    figure: str  # thesis figure, e.g. "4.3"
    claim: str  # the thesis's qualitative claim about the figure
    measured: dict[str, Any]  # the numbers behind the verdict
    holds: bool | None  # None: could not be decided (say why in comment)
    comment: str = ""
    touches: bool = False
    sweeps: list[ChoiceSweep] = field(default_factory=list)
    open_choices: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        return verdict_word(self.holds, self.touches)

    @property
    def depends(self) -> bool:
        """Some swept value of an open choice gives another verdict than the main run's."""
        return any(set(s.verdicts) - {self.verdict} for s in self.sweeps if s.counts)


@dataclass
class SeedStat:
    """Empirical violation rate of one method on one scenario over seeds."""

    method: str
    scenario: str
    runs: int
    violations: int
    nominal_safety: float | None = None  # 1 - rho of the method's bound, if it has one

    @property
    def rate(self) -> float:
        return self.violations / self.runs if self.runs else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        return clopper_pearson(self.violations, self.runs)


@dataclass
class ChapterResult:
    """What a chapter's ``run(config)`` returns."""

    chapter: str
    title: str
    claims: list[Claim]
    figures: list[Path] = field(default_factory=list)
    trajectories: dict[str, Path] = field(default_factory=dict)
    choices: list[str] = field(default_factory=list)  # choices the thesis left open, recorded
    seed_stats: list[SeedStat] = field(default_factory=list)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def cell(text: Any) -> str:
    """Text safe inside one Markdown table cell: ``|`` escaped (a claim's ``|sin t|`` split its row
    into extra cells) and line breaks as ``<br>``."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\r\n", "<br>").replace("\n", "<br>")


def _row(*cells: Any) -> str:
    """One Markdown table row of escaped cells."""
    return "| " + " | ".join(cell(c) for c in cells) + " |"


def _verdict(c: Claim) -> str:
    word = {"touches": "touches within tolerance", "undecided": "undecided"}.get(c.verdict, c.verdict)
    text = word if c.verdict == "undecided" else f"**{word}**"
    if c.depends:
        text = f"**depends** (this run: {word})"
    return text


def _mode(config: RunConfig) -> str:
    return "quick" if config.quick else "full"


def _verdict_files(out: Path, mode: str) -> list[Path]:
    """Where the last verdicts of ``mode`` may be: next to this report, in ``<out>/<mode>/`` (the
    quick pass of ``--full``) or one folder up (a report written in ``<out>/quick/``)."""
    name = f"verdicts.{mode}.json"
    return [out / name, out / mode / name, out.parent / name]


def other_mode_verdicts(config: RunConfig) -> tuple[str, dict[str, Any]] | None:
    """``(mode, {"run_id", "when", "verdicts": {claim id: verdict}})`` of the other mode's last
    report found from ``config.outdir`` (None if none)."""
    other = "full" if config.quick else "quick"
    for path in _verdict_files(Path(config.outdir), other):
        if path.is_file():
            try:
                return other, json.loads(path.read_text())
            except (OSError, ValueError):
                continue
    return None


def _claim_verdict_word(c: Claim) -> str:
    return f"depends (run: {c.verdict})" if c.depends else c.verdict


def write_report(
    results: Sequence[ChapterResult],
    config: RunConfig,
    versions: Mapping[str, str],
    interrupted: str | None = None,
) -> Path:
    """Write ``report.md`` (and ``report.json``) into ``config.outdir``.

    ``interrupted`` (a description of where the run was stopped) writes ``report.interrupted.md``
    / ``.json`` instead, for the chapters that finished, so a complete report of an earlier run is
    never replaced by a partial one."""
    from gpsafe.provenance import provenance

    out = config.outdir
    out.mkdir(parents=True, exist_ok=True)
    when = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    stem = "report" if interrupted is None else "report.interrupted"
    banner = (
        []
        if interrupted is None
        else [
            f"**Interrupted** {interrupted}. Only the chapters below finished; this is not a "
            "complete reproduction.",
            "",
        ]
    )
    from gpsafe.provenance import describe

    other = other_mode_verdicts(config)
    lines = [
        "# gpsafe reproduction report" + ("" if interrupted is None else " (interrupted)"),
        "",
        *banner,
        f"run id `{config.run_id}` · {when} · mode {_mode(config)} · plant {config.plant}"
        + (f" · {config.seeds} seeds" if config.seeds else ""),
        "",
        "Provenance: " + describe(),
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())),
        "",
        "Every number below was measured by this run; the trajectories it saved carry the same run id.",
        f'Level claims ("β stays positive") use a scale-aware tolerance: a level whose minimum is in '
        f"[−{LEVEL_RTOL:g}·max|β|, 0] over the run **touches within tolerance** (the sampled loop parks on "
        "the boundary); below that it is negative. The strict minima are in the measured numbers. A verdict "
        "that changes with an open choice reads **depends**; the sweep column gives the verdict per value.",
        "",
        "## Claims",
        "",
    ]
    other_head = f" | {other[0]} mode (last run `{str(other[1].get('run_id', '?'))[:8]}`)" if other else ""
    lines += [
        "| id | figure | claim | verdict | open choices: verdict across each sweep" + other_head + " |",
        "|---|---|---|---|---" + ("|---" if other else "") + "|",
    ]
    for res in results:
        for c in res.claims:
            verdict = _verdict(c) + (f" — {c.comment}" if c.comment else "")
            sweeps = "\n".join(s.summary() for s in c.sweeps) or "—"
            unswept = [o for o in c.open_choices if not any(o.startswith(s.choice) for s in c.sweeps)]
            if unswept:
                sweeps += "\nnot swept: " + "; ".join(unswept)
            cells = [f"[{c.id}](#{c.id.lower().replace('.', '')})", c.figure, c.claim, verdict, sweeps]
            if other:
                cells.append(other[1].get("verdicts", {}).get(c.id, "—"))
            lines.append(_row(*cells))
    lines += ["", "## Measured numbers behind each verdict"]
    for res in results:
        for c in res.claims:
            lines += ["", f"### {c.id}", "", "| quantity | value |", "|---|---|"]
            lines += [_row(k, _fmt(v)) for k, v in c.measured.items()]
            for sw in c.sweeps:
                lines += [
                    "",
                    f"Sweep of {sw.choice} ({sw.where}; this run: {sw.used})"
                    + (f": {sw.note}" if sw.note else ""),
                ]
                lines += ["", "| value | verdict |", "|---|---|"]
                lines += [_row(v, d) for v, d in zip(sw.values, sw.verdicts, strict=True)]
    for res in results:
        lines += ["", f"## {res.chapter}: {res.title}", ""]
        if res.choices:
            lines += ["Choices the thesis leaves open (recorded with the runs):", ""]
            lines += [f"* {c}" for c in res.choices]
            lines.append("")
        if res.figures:
            lines += ["Figures: " + ", ".join(f"[{p.name}]({p.relative_to(out)})" for p in res.figures), ""]
        if res.seed_stats:
            lines += [
                "| method | scenario | runs | violations | rate | 95% Clopper–Pearson | nominal 1 − ρ |",
                "|---|---|---|---|---|---|---|",
            ]
            for s in res.seed_stats:
                lo, hi = s.interval
                nom = "—" if s.nominal_safety is None else f"{s.nominal_safety:.3g}"
                lines.append(
                    _row(
                        s.method,
                        s.scenario,
                        s.runs,
                        s.violations,
                        f"{s.rate:.3g}",
                        f"[{lo:.3g}, {hi:.3g}]",
                        nom,
                    )
                )
            lines.append("")
    path = atomic_write(out / f"{stem}.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    payload = {
        "run_id": config.run_id,
        "status": "complete" if interrupted is None else f"interrupted {interrupted}",
        "config": {**asdict(config), "outdir": str(config.outdir)},
        "versions": dict(versions),
        "provenance": provenance(),
        "chapters": [
            {
                "chapter": r.chapter,
                "claims": [{**asdict(c), "verdict": c.verdict, "depends": c.depends} for c in r.claims],
                "trajectories": {k: str(v) for k, v in r.trajectories.items()},
                "seed_stats": [{**asdict(s), "rate": s.rate, "interval": s.interval} for s in r.seed_stats],
            }
            for r in results
        ],
    }
    text = json.dumps(payload, indent=2, default=str)
    atomic_write(out / f"{stem}.json", lambda p: p.write_text(text))
    if interrupted is None:  # the verdicts the other mode's report shows next to its own (merged by claim)
        vpath = out / f"verdicts.{_mode(config)}.json"
        try:
            record = json.loads(vpath.read_text()) if vpath.is_file() else {}
        except (OSError, ValueError):
            record = {}
        verdicts = dict(record.get("verdicts", {}))
        verdicts.update({c.id: _claim_verdict_word(c) for r in results for c in r.claims})
        record = {"run_id": config.run_id, "when": when, "verdicts": verdicts}
        body = json.dumps(record, indent=2)
        atomic_write(vpath, lambda p: p.write_text(body))
    return path
