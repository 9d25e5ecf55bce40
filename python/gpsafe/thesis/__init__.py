"""Reproduction of the thesis experiments: one module per chapter, one report for all.

A chapter module ``gpsafe.thesis.chN`` exposes ``TITLE`` and ``run(config: RunConfig) ->
ChapterResult``; :func:`reproduce` runs the requested chapters and writes ``report.md``.
"""

from __future__ import annotations

import _thread
import importlib
import signal
import sys
import threading
import time
import types
from collections.abc import Sequence
from pathlib import Path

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
    truncated (see :func:`gpsafe.thesis.report.atomic_write`)."""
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
    with _InterruptGuard() as guard:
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


class _Interrupt(KeyboardInterrupt):
    """The ``KeyboardInterrupt`` a Ctrl-C raises during :func:`reproduce`. If it is destroyed before
    it has reached :func:`reproduce` (swallowed on the way), its guard delivers the Ctrl-C again."""

    def __init__(self, guard: _InterruptGuard | None = None) -> None:
        super().__init__()
        self._guard = guard

    def __del__(self) -> None:
        if self._guard is not None:
            self._guard.dropped()


def _handling_interrupt() -> bool:
    """Whether the running code handles (``except``/``finally``/``__exit__``) an interrupt."""
    exc, seen = sys.exc_info()[1], set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


class _InterruptGuard:
    """Ctrl-C during :func:`reproduce` is never lost.

    Python raises ``KeyboardInterrupt`` in whatever Python code runs when the signal is handled,
    and C extensions drop exceptions raised in the Python code they call: CasADi's SWIG wrappers
    call Python helpers (``casadi.DM_from_array``, ``.shape``, ...) while resolving the
    overloads of ``MX``/``SX`` operations and clear any error they raise as "argument does not
    convert", so a Ctrl-C landing there (likely while the filters' graphs are built) vanished and
    the run went on. The guard's SIGINT handler raises an :class:`_Interrupt` whose destruction
    before :meth:`settle` re-delivers the signal (``_thread.interrupt_main`` from a helper thread);
    the main thread handles it at its next bytecode boundary, almost always in code that propagates
    it (else it is dropped and re-delivered again). A re-delivery is dropped while an interrupt
    is being handled, so cleanup code is not interrupted twice.

    Installed only in the main thread and only over Python's default handler (a caller's own
    SIGINT handler is left alone); the previous handler is restored on exit."""

    def __init__(self) -> None:
        self.installed = False
        self.settled = False
        self.redelivered = 0
        self._previous: object = None

    def __enter__(self) -> _InterruptGuard:
        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
            self.installed = True
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.installed:
            self.installed = False
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]

    def settle(self) -> None:
        """The interrupt has reached the code that handles it: stop re-delivering."""
        self.settled = True

    def dropped(self) -> None:
        """An :class:`_Interrupt` was destroyed: if it was swallowed, deliver the Ctrl-C again.

        From another thread: a signal tripped here would be handled inside ``__del__``, where an
        exception is only printed ("Exception ignored in"); the main thread takes it at its next
        bytecode boundary instead."""
        if self.installed and not self.settled:
            self.redelivered += 1
            _thread.start_new_thread(self._redeliver, ())

    def _redeliver(self) -> None:
        if self.installed and not self.settled:  # never a stray interrupt once reproduce is done
            _thread.interrupt_main(signal.SIGINT)

    def _on_sigint(self, signum: int, frame: types.FrameType | None) -> None:
        redelivery, self.redelivered = self.redelivered, 0
        if redelivery and (self.settled or _handling_interrupt()):
            return  # the interrupt is already on its way up
        if _in_destructor(frame):  # raised here it would be printed and lost
            self.redelivered += 1
            _thread.start_new_thread(self._redeliver, ())
            return
        raise _Interrupt(self)


def _in_destructor(frame: types.FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code is _Interrupt.__del__.__code__:
            return True
        frame = frame.f_back
    return False
