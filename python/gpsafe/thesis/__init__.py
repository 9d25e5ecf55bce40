"""Reproduction of the thesis experiments: one module per chapter, one report for all.

A chapter module ``gpsafe.thesis.chN`` exposes ``TITLE`` and ``run(config: RunConfig) ->
ChapterResult``; :func:`reproduce` runs the requested chapters and writes ``report.md``.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from pathlib import Path

from gpsafe._interrupt import InterruptGuard
from gpsafe.thesis.report import ChapterResult, Claim, RunConfig, SeedStat, clopper_pearson, write_report

#: chapter name -> module; a chapter is "available" when its module imports
CHAPTERS = {
    "ch3": "gpsafe.thesis.ch3.runs",
    "ch4": "gpsafe.thesis.ch4.runs",
    "ch5": "gpsafe.thesis.ch5.runs",
    "ch6": "gpsafe.thesis.ch6.runs",
}

__all__ = [
    "CHAPTERS",
    "ChapterResult",
    "Claim",
    "ReproductionInterrupted",
    "RunConfig",
    "SeedStat",
    "available_chapters",
    "clopper_pearson",
    "reproduce",
    "write_report",
]


def available_chapters() -> list[str]:
    """Chapters whose experiment module exists in this installation."""
    found = []
    for name, module in CHAPTERS.items():
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            continue
        found.append(name)
    return found


class ReproductionInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`reproduce`, with what the run kept.

    ``chapter`` was running; ``finished`` lists the chapters that completed; ``kept`` the complete
    files this run wrote under ``outdir`` (every file is written under a temporary name and renamed,
    so none is truncated); ``partial`` the rows of an interrupted simulation (or ``None``);
    ``report`` the ``report.interrupted.md`` of the finished chapters (or ``None``)."""

    def __init__(
        self,
        chapter: str,
        finished: list[str],
        kept: list[Path],
        partial: Path | None,
        report: Path | None,
    ) -> None:
        super().__init__(f"interrupted during {chapter}")
        self.chapter, self.finished, self.kept, self.partial, self.report = (
            chapter,
            finished,
            kept,
            partial,
            report,
        )

    def summary(self, limit: int = 8) -> str:
        """A few lines for the terminal: where it stopped and what is on disk."""
        lines = [f"interrupted during {self.chapter}; finished: {', '.join(self.finished) or 'none'}"]
        if self.kept:
            shown = ", ".join(str(p) for p in self.kept[:limit])
            more = f" and {len(self.kept) - limit} more" if len(self.kept) > limit else ""
            lines.append(f"kept {len(self.kept)} complete file(s) written by this run: {shown}{more}")
        else:
            lines.append("no file was completed by this run")
        if self.partial is not None:
            lines.append(f"rows of the interrupted simulation: {self.partial}")
        lines.append(
            f"report of the finished chapters: {self.report}" if self.report else "no report was written"
        )
        return "\n".join(lines)


def _written_since(outdir: Path, start: float) -> list[Path]:
    if not outdir.is_dir():
        return []
    files = [p for p in outdir.rglob("*") if p.is_file() and p.stat().st_mtime >= start]
    return sorted(p for p in files if ".part" not in p.suffixes and not p.name.endswith(".part"))


def reproduce(chapters: Sequence[str] | None, config: RunConfig) -> tuple[Path, list[ChapterResult]]:
    """Run ``chapters`` (default: all available) and write the report; returns its path and results.

    Ctrl-C raises :class:`ReproductionInterrupted` (a ``KeyboardInterrupt``) after writing
    ``report.interrupted.md`` for the chapters that finished; nothing under a final name is
    truncated (see :func:`gpsafe.files.atomic_write`)."""
    from gpsafe.sim.simulate import interrupt_cause, package_versions

    names = list(chapters) if chapters else available_chapters()
    unknown = [c for c in names if c not in CHAPTERS]
    if unknown:
        raise ValueError(f"unknown chapter(s) {unknown}; known: {list(CHAPTERS)}")
    if not names:
        raise RuntimeError("no chapter experiments are available in this installation")
    start = time.time() - 1.0  # mtime granularity
    results: list[ChapterResult] = []
    name = names[0]
    with InterruptGuard("reproduce") as guard:  # a Ctrl-C swallowed on the way up is delivered again
        try:
            for name in names:
                module = importlib.import_module(CHAPTERS[name])
                results.append(module.run(config))
        except BaseException as exc:
            ki = exc if isinstance(exc, KeyboardInterrupt) else interrupt_cause(exc)
            if ki is None:
                raise
            guard.settle()  # the interrupt has arrived: no re-delivery while the partial state is written
            partial = getattr(ki, "partial_path", None) or getattr(exc, "partial_path", None)
            report = None
            if results:
                report = write_report(results, config, package_versions(), interrupted=f"during {name}")
            kept = _written_since(Path(config.outdir), start)
            raise ReproductionInterrupted(
                name, [r.chapter for r in results], [p for p in kept if p != partial], partial, report
            ) from exc
        return write_report(results, config, package_versions()), results
