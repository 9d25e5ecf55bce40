"""Safe handling of an FMU archive: zip-slip checks, decompression-bomb limits, path confinement.

Every path that comes from the archive (member names, ``modelIdentifier``, ``SourceFiles`` entries) is
checked here before anything is written, compiled or loaded.
"""

from __future__ import annotations

import operator
import os
import re
import stat
import zipfile
from pathlib import Path, PurePosixPath

from gpsafe.fmu._common import FMUError

__all__ = [
    "MAX_MEMBERS",
    "MAX_UNPACKED_BYTES",
    "check_identifier",
    "check_limits",
    "confined_source",
    "open_zip",
    "safe_extract",
]

MAX_UNPACKED_BYTES = 1 << 30
"""Default cap on the total uncompressed size of an FMU archive (1 GiB)."""
MAX_MEMBERS = 10_000
"""Default cap on the number of members of an FMU archive."""

_DRIVE = re.compile(r"^[A-Za-z]:")
_C_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_member(fmu: str, name: str, info: zipfile.ZipInfo) -> None:
    """Refuse absolute paths, drive letters, ``..`` components (``/`` or ``\\``), NUL bytes, symlinks."""
    where = f"{fmu}: refusing archive member {name!r}"
    if not name or "\0" in name:
        raise FMUError(f"{where}: empty name or NUL byte")
    if name.startswith(("/", "\\")) or _DRIVE.match(name):
        raise FMUError(f"{where}: absolute path (zip slip)")
    parts = re.split(r"[\\/]+", name)
    if ".." in parts:
        raise FMUError(f"{where}: '..' path component (zip slip)")
    if stat.S_ISLNK(info.external_attr >> 16):
        raise FMUError(f"{where}: symbolic link")


def _positive_int(name: str, value: int) -> int:
    try:
        n = operator.index(value)  # int and numpy integers; not bool-like floats
    except TypeError:
        n = 0
    if isinstance(value, bool) or n < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return n


def check_limits(
    fmu: str,
    infos: list[zipfile.ZipInfo],
    max_bytes: int = MAX_UNPACKED_BYTES,
    max_members: int = MAX_MEMBERS,
) -> None:
    """Refuse an archive with more than ``max_members`` members or ``max_bytes`` declared uncompressed."""
    max_bytes = _positive_int("max_unpacked_bytes", max_bytes)
    max_members = _positive_int("max_members", max_members)
    if len(infos) > max_members:
        raise FMUError(
            f"{fmu}: the archive has {len(infos)} members, more than the limit of {max_members} "
            "(decompression bomb?); raise max_members if it is genuine"
        )
    total = sum(i.file_size for i in infos)
    if total > max_bytes:
        raise FMUError(
            f"{fmu}: the archive unpacks to {total} bytes, more than the limit of {max_bytes} "
            "(decompression bomb?); raise max_unpacked_bytes if it is genuine"
        )


def open_zip(path: Path) -> zipfile.ZipFile:
    """Open the archive; :class:`FMUError` if it is missing or not a zip file."""
    if not path.is_file():
        raise FMUError(f"FMU file not found: {path}")
    try:
        return zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise FMUError(f"{path} is not an FMU (not a zip archive): {exc}") from exc


def safe_extract(
    path: str | os.PathLike[str],
    target: str | os.PathLike[str],
    *,
    max_unpacked_bytes: int = MAX_UNPACKED_BYTES,
    max_members: int = MAX_MEMBERS,
) -> Path:
    """Extract the FMU ``path`` into ``target`` after the zip-slip and size checks; returns ``target``.

    The declared sizes are checked before anything is written, and the bytes actually written are
    counted again while copying (a member that inflates past its declared size is refused too).
    """
    fmu = Path(path)
    root = Path(target).resolve()
    with open_zip(fmu) as zf:
        infos = zf.infolist()
        for info in infos:
            check_member(str(fmu), info.orig_filename, info)
        check_limits(str(fmu), infos, max_unpacked_bytes, max_members)
        root.mkdir(parents=True, exist_ok=True)
        written = 0
        for info in infos:
            dest = (root / PurePosixPath(info.filename)).resolve()
            if dest != root and root not in dest.parents:
                raise FMUError(f"{fmu}: archive member {info.filename!r} would be written outside {root}")
            if info.is_dir():
                dest.mkdir(parents=True, exist_ok=True)
                continue
            dest.parent.mkdir(parents=True, exist_ok=True)
            try:
                with zf.open(info) as src, open(dest, "wb") as out:
                    while chunk := src.read(1 << 20):
                        written += len(chunk)
                        if written > max_unpacked_bytes:
                            raise FMUError(
                                f"{fmu}: extraction exceeded the limit of {max_unpacked_bytes} bytes "
                                f"at member {info.filename!r} (decompression bomb?)"
                            )
                        out.write(chunk)
            except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError) as exc:
                raise FMUError(f"{fmu}: cannot extract member {info.filename!r}: {exc}") from exc
    return root


def check_identifier(fmu: str, identifier: object) -> str:
    """``modelIdentifier`` must be a plain C identifier: it names the binary and its symbols."""
    if not isinstance(identifier, str) or not _C_IDENT.fullmatch(identifier):
        raise FMUError(
            f"{fmu}: modelIdentifier {identifier!r} is not a plain C identifier "
            "([A-Za-z_][A-Za-z0-9_]*); refusing it (it names the binary that would be loaded)"
        )
    return identifier


def confined_source(fmu: str, sources: Path, entry: str) -> Path:
    """The ``SourceFiles`` entry ``entry`` as a path inside ``sources`` (resolved, symlinks followed).

    Absolute paths, drive letters, ``..`` components, backslashes and anything that resolves outside
    ``sources`` are refused: only the FMU's own sources may be compiled.
    """
    where = f"{fmu}: SourceFiles entry {entry!r}"
    if not entry or "\0" in entry or "\\" in entry:
        raise FMUError(f"{where} is empty or has a NUL byte or backslash")
    if entry.startswith("/") or _DRIVE.match(entry) or ".." in PurePosixPath(entry).parts:
        raise FMUError(f"{where} is not a plain path below sources/ (absolute or '..'); refusing it")
    root = sources.resolve()
    path = (root / PurePosixPath(entry)).resolve()
    if root not in path.parents:
        raise FMUError(f"{where} resolves to {path}, outside {root}; refusing it")
    if not path.is_file():
        raise FMUError(f"{where}: the file is missing from sources/")
    return path
