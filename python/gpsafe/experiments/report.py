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
import subprocess
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from scipy.stats import beta as _beta


def atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on ``<stem>.part<suffix>`` next to ``path`` and rename it to ``path``: an
    interrupted write (Ctrl-C) never leaves a truncated file under the final name, and the partial
    file is removed. The temporary name keeps the suffix, so writers that infer the format from it
    (``savefig``, ``numpy.savez``) still work."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.part{path.suffix}")
    try:
        write(tmp)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@dataclass
class RunConfig:
    """Options of one reproduction run (shared by every chapter)."""

    outdir: Path
    quick: bool = True
    plant: str = "fmu"  # "fmu" (the bundled FMU of the true plant) or "native" (CVODE)
    seeds: int = 0  # > 0: repeat each experiment over this many seeds
    progress: bool = True
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex)

    def __post_init__(self) -> None:
        self.outdir = Path(self.outdir)
        if self.plant not in ("fmu", "native"):
            raise ValueError(f"plant must be 'fmu' or 'native', got {self.plant!r}")
        if self.seeds < 0:
            raise ValueError(f"seeds must be >= 0, got {self.seeds}")


@dataclass
class Claim:
    """One row of the reproduction table."""

    id: str  # e.g. "R4.1"
    figure: str  # thesis figure, e.g. "4.3"
    claim: str  # the thesis's qualitative claim about the figure
    measured: dict[str, Any]  # the numbers behind the verdict
    holds: bool | None  # None: could not be decided (say why in comment)
    comment: str = ""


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


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper–Pearson) confidence interval of a binomial proportion k/n."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(_beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(_beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _verdict(h: bool | None) -> str:
    return {True: "**holds**", False: "**does not hold**", None: "undecided"}[h]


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
    lines = [
        "# gpsafe reproduction report" + ("" if interrupted is None else " (interrupted)"),
        "",
        *banner,
        f"run id `{config.run_id}` · {when} · commit `{_git_commit()}` · mode "
        f"{'quick' if config.quick else 'full'} · plant {config.plant}"
        + (f" · {config.seeds} seeds" if config.seeds else ""),
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())),
        "",
        "Every number below was measured by this run; the trajectories it saved carry the same run id.",
        "",
        "## Claims",
        "",
        "| id | figure | claim | verdict |",
        "|---|---|---|---|",
    ]
    for res in results:
        for c in res.claims:
            verdict = _verdict(c.holds) + (f" — {c.comment}" if c.comment else "")
            lines.append(
                f"| [{c.id}](#{c.id.lower().replace('.', '')}) | {c.figure} | {c.claim} | {verdict} |"
            )
    lines += ["", "## Measured numbers behind each verdict"]
    for res in results:
        for c in res.claims:
            lines += ["", f"### {c.id}", "", "| quantity | value |", "|---|---|"]
            lines += [f"| {k} | {_fmt(v)} |" for k, v in c.measured.items()]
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
                    f"| {s.method} | {s.scenario} | {s.runs} | {s.violations} | {s.rate:.3g} | "
                    f"[{lo:.3g}, {hi:.3g}] | {nom} |"
                )
            lines.append("")
    path = atomic_write(out / f"{stem}.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    payload = {
        "run_id": config.run_id,
        "status": "complete" if interrupted is None else f"interrupted {interrupted}",
        "config": {**asdict(config), "outdir": str(config.outdir)},
        "versions": dict(versions),
        "chapters": [
            {
                "chapter": r.chapter,
                "claims": [asdict(c) for c in r.claims],
                "trajectories": {k: str(v) for k, v in r.trajectories.items()},
                "seed_stats": [{**asdict(s), "rate": s.rate, "interval": s.interval} for s in r.seed_stats],
            }
            for r in results
        ],
    }
    text = json.dumps(payload, indent=2, default=str)
    atomic_write(out / f"{stem}.json", lambda p: p.write_text(text))
    return path
