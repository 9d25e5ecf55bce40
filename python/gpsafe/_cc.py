"""Compile generated C into a shared library once, cached by content hash.

The native plant (and later the whole-episode core) runs CasADi-generated C without Python
callbacks; compiling it takes a second, so the library is cached under
``$GPSAFE_CACHE_DIR`` (default ``~/.cache/gpsafe``) keyed by the source, the compiler and flags.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

# Hidden visibility + -Bsymbolic: every library resolves CasADi's (identically named) helper
# functions to its own copy; without them two generated libraries loaded in one process can call
# each other's code. CASADI_SYMBOL_EXPORT keeps the entry points visible.
DEFAULT_FLAGS = (
    "-O2",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-DGCC_HASCLASSVISIBILITY",
    "-Wl,-Bsymbolic",
)

#: CasADi-generated code (filter programs, episode policies): long straight-line functions that
#: compile twice as fast at -O1 and run about as fast; the loops that need -O2 (the conic
#: interior-point solver) ask for it with ``#pragma GCC optimize`` in their own source.
GENERATED_FLAGS = tuple("-O1" if f == "-O2" else f for f in DEFAULT_FLAGS)


class CompilerNotFoundError(RuntimeError):
    """No C compiler on PATH (install gcc, e.g. ``apt-get install gcc``, or set ``CC``)."""


def cache_dir() -> Path:
    """Where compiled libraries are kept."""
    root = os.environ.get("GPSAFE_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "gpsafe")
    path = Path(root) / "native"
    path.mkdir(parents=True, exist_ok=True)
    return path


def compiler() -> str:
    """The C compiler: ``$CC`` if set, else ``cc`` or ``gcc``; raises CompilerNotFoundError when absent."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc"]
    for cand in candidates:
        found = shutil.which(cand)
        if found:
            return found
    raise CompilerNotFoundError(
        f"no C compiler found (looked for {', '.join(candidates)}); install one (apt-get install gcc) or set CC"
    )


def shared_library(source: str, stem: str = "model", flags: tuple[str, ...] = DEFAULT_FLAGS) -> Path:
    """Compile C ``source`` (text) into a cached shared library and return its path.

    The source is kept next to the library (same name, ``.c``) so it can be inspected or linked.
    Both are written under a temporary name and renamed, so an interrupted or concurrent build
    never leaves a truncated file under the final name; Ctrl-C (or a compiler killed by SIGINT)
    raises ``KeyboardInterrupt``, never a compile error."""
    cc = compiler()
    key = hashlib.sha256("\0".join([source, cc, *flags]).encode()).hexdigest()[:24]
    target = cache_dir() / f"{stem}_{key}.so"
    c_file = target.with_suffix(".c")
    if not target.exists():
        with tempfile.TemporaryDirectory(dir=cache_dir()) as tmp:
            src = Path(tmp) / f"{stem}.c"
            src.write_text(source, encoding="utf-8")
            out = Path(tmp) / "lib.so"
            cmd = [cc, *flags, "-o", str(out), str(src), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            # the compiler got the terminal's Ctrl-C (it is in our process group): not a compile error
            if proc.returncode == -signal.SIGINT:
                raise KeyboardInterrupt(f"compiling {stem} interrupted")
            if proc.returncode != 0:
                raise RuntimeError(f"compiling {stem} failed ({cc}):\n{proc.stderr[-4000:]}")
            os.replace(out, target)  # atomic: concurrent builders never see a half-written library
            os.replace(src, c_file)
    if not c_file.exists() or c_file.stat().st_size != len(source.encode("utf-8")):
        _write_atomic(c_file, source)  # the library came from another builder (or an older version)
    return target


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_EXTERNAL_SOURCES: dict[str, str] = {}


def register_external_source(symbol: str, source: str) -> None:
    """C that defines the external CasADi function ``symbol``: appended to any generated code that
    calls it, so a graph embedding it (e.g. the filter's conic solver) compiles without a library."""
    _EXTERNAL_SOURCES[symbol] = source


def casadi_source(functions: Sequence[ca.Function], stem: str = "gen") -> str:
    """C for CasADi ``functions``: one file with everything they call, including the registered
    sources of the external functions they call (compilable on its own, no CasADi needed).
    ``stem`` (a C identifier) prefixes CasADi's file-level helpers (``<stem>_casadi_version``, ...)."""
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
        for fn in functions:
            gen.add(fn)
        gen.generate(tmp + os.sep)
        source = (Path(tmp) / f"{stem}.c").read_text()
    extra = [src for sym, src in _EXTERNAL_SOURCES.items() if f"{sym}(" in source]
    return source + "".join(extra)


def casadi_library(functions: Sequence[ca.Function], stem: str) -> Path:
    """Generate C for CasADi ``functions`` (:func:`casadi_source`) and compile it."""
    return shared_library(casadi_source(functions), stem=stem, flags=GENERATED_FLAGS)
