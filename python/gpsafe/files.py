"""Files written whole or not at all: an interrupted write never leaves a truncated result."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write"]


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
