"""Reproduction of the thesis experiments: one module per chapter, one report for all.

A chapter module ``gpsafe.experiments.chN`` exposes ``TITLE`` and ``run(config: RunConfig) ->
ChapterResult``; :func:`reproduce` runs the requested chapters and writes ``report.md``.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path

from gpsafe.experiments.report import ChapterResult, Claim, RunConfig, SeedStat, clopper_pearson, write_report

#: chapter name -> module; a chapter is "available" when its module imports
CHAPTERS = {"ch4": "gpsafe.experiments.ch4", "ch6": "gpsafe.experiments.ch6"}

__all__ = [
    "CHAPTERS",
    "ChapterResult",
    "Claim",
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


def reproduce(chapters: Sequence[str] | None, config: RunConfig) -> tuple[Path, list[ChapterResult]]:
    """Run ``chapters`` (default: all available) and write the report; returns its path and results."""
    from gpsafe.sim.simulate import package_versions

    names = list(chapters) if chapters else available_chapters()
    unknown = [c for c in names if c not in CHAPTERS]
    if unknown:
        raise ValueError(f"unknown chapter(s) {unknown}; known: {list(CHAPTERS)}")
    if not names:
        raise RuntimeError("no chapter experiments are available in this installation")
    results = []
    for name in names:
        module = importlib.import_module(CHAPTERS[name])
        results.append(module.run(config))
    return write_report(results, config, package_versions()), results
