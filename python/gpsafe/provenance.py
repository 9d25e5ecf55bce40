"""Where the running package came from: the source commit captured when it was built.

The build (CMake, run by scikit-build-core) writes ``gpsafe/_build_info.py`` with the commit and
dirty flag of the source tree it built. A package built before that step existed (or from a tree
without git) has no build record: the report then says ``unknown`` and, labelled as such, the
commit of the git checkout holding the imported Python sources (an editable install runs those
sources, so that commit is the Python code's; the compiled core may be older). The current working
directory is never consulted.
"""

from __future__ import annotations

import importlib
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["describe", "provenance"]


def _git(directory: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(directory), *args], capture_output=True, text=True, timeout=5, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def provenance() -> dict[str, Any]:
    """``build_commit``/``build_dirty``/``built`` from the build record (``"unknown"``/``None``
    without one) and ``source_commit``/``source_dirty``/``source_dir`` of the git checkout holding
    the imported sources at run time (``None`` outside a checkout)."""
    try:
        _build_info = importlib.import_module("gpsafe._build_info")
        build = {
            "build_commit": str(_build_info.COMMIT),
            "build_dirty": _build_info.DIRTY,
            "built": str(getattr(_build_info, "BUILT", "")),
        }
    except ImportError:
        build = {"build_commit": "unknown", "build_dirty": None, "built": ""}
    src = Path(__file__).resolve().parent
    commit = _git(src, "rev-parse", "HEAD")
    status = _git(src, "status", "--porcelain", "--untracked-files=no", "--", ".") if commit else None
    return {
        **build,
        "source_dir": str(src),
        "source_commit": commit,
        "source_dirty": None if status is None else bool(status),
    }


def _dirty(flag: bool | None) -> str:
    return {True: "dirty", False: "clean", None: "dirty flag unknown"}[flag]


def describe(p: dict[str, Any] | None = None) -> str:
    """One line for a report: the build commit, and the run-time source commit when it differs."""
    p = provenance() if p is None else p
    if p["build_commit"] != "unknown":
        text = (
            f"commit `{p['build_commit'][:12]}` ({_dirty(p['build_dirty'])}, recorded at build {p['built']})"
        )
    else:
        text = "build commit unknown (package built without a build record)"
    if p["source_commit"] and p["source_commit"] != p["build_commit"]:
        text += (
            f"; Python sources at run time: `{p['source_commit'][:12]}` ({_dirty(p['source_dirty'])}, "
            f"git of {p['source_dir']}, not necessarily the compiled core's)"
        )
    elif p["source_dirty"]:
        text += f"; Python sources modified since (git of {p['source_dir']})"
    elif p["source_commit"] is None and p["build_commit"] == "unknown":
        text += "; the imported sources are not in a git checkout"
    return text
