"""Compile a CasADi Function to a shared library once and load it back (cached on disk).

CasADi generates self-contained C for a Function (with the conic solver's C appended); compiled with
``-O2`` the whole filter program runs several times faster than CasADi's interpreted evaluation,
and the same C file is what a C++ episode loop can link (issue 5).  The library is cached under
``$GPSAFE_CACHE_DIR`` (default ``~/.cache/gpsafe``, see :mod:`gpsafe._cc`) keyed by the hash of the C source, so
a filter is compiled once per machine, not once per process.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

from gpsafe import _cc

__all__ = ["LARGE_SOURCE", "CompileError", "compile_functions", "load_cached", "structural_key"]

#: generated C larger than this (characters, constant tables aside) is compiled at -O0: gcc's time
#: on long straight-line functions grows faster than linearly with -O1 (an SX program of k = 100
#: rows: 12 s at -O0, 38 s at -O1), while the conic solver inside keeps -O2 through its own pragma.
#: Programs of many rows are MX (loops) since issue 26 and stay far below it
LARGE_SOURCE = 400_000


class CompileError(RuntimeError):
    """The generated C could not be compiled (no compiler, or the compiler failed)."""


@functools.lru_cache(maxsize=1)
def _code_digest() -> str:
    """Digest of everything that writes a program's C besides its structure: the program package's
    Python sources, the compiler driver, the conic solver's C, CasADi's version."""
    from gpsafe.control.program.conic import _core_file

    here = Path(__file__).resolve().parent
    h = hashlib.sha256(ca.__version__.encode())
    for path in [*sorted(here.glob("*.py")), Path(_cc.__file__).resolve()]:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    for name in ("conic_ipm.h", "conic_ipm.c"):
        h.update(_core_file(name).encode())
    return h.hexdigest()


def structural_key(*structure: object) -> str:
    """Key of a generated program by what determines its C (``structure``: sizes, kinds, options
    and names, as ``repr``), the code that writes it (:func:`_code_digest`) and the compiler: on a
    hit the library is loaded without building the graph or generating the C again."""
    try:
        cc = _cc.compiler()
    except _cc.CompilerNotFoundError:
        cc = ""
    text = "\0".join([repr(structure), _code_digest(), cc, *_cc.GENERATED_FLAGS])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _index(key: str, tag: str) -> Path:
    return _cc.cache_dir() / f"{tag}_{key}.key"


def load_cached(key: str, tag: str, names: Sequence[str]) -> tuple[list[ca.Function], Path] | None:
    """The Functions ``names`` from the library recorded under ``key`` (:func:`compile_functions`
    with ``key=``), or ``None`` when there is none (or it was removed, or cannot be loaded)."""
    idx = _index(key, tag)
    if not idx.is_file():
        return None
    so_path = Path(idx.read_text(encoding="utf-8").strip())
    if not so_path.is_file():
        return None
    try:
        return [ca.external(n, str(so_path)) for n in names], so_path.with_suffix(".c")
    except RuntimeError:  # a truncated or foreign library: build again
        return None


def compile_functions(
    fns: Sequence[ca.Function], tag: str = "filter", key: str | None = None
) -> tuple[list[ca.Function], Path]:
    """Generate one C file for ``fns``, compile it (or reuse the cached library) and return them as
    external CasADi Functions with the same signatures, plus the path of the C source.  With
    ``key`` (:func:`structural_key`) the library is also recorded under it for :func:`load_cached`."""
    try:
        source = _cc.casadi_source(fns)
        flags = _cc.GENERATED_FLAGS
        # constant tables (sparsity patterns, index arrays: one line each) cost the compiler little
        code = sum(len(line) for line in source.splitlines() if not line.startswith("static const "))
        if code > LARGE_SOURCE:  # hundreds of straight-line rows: -O0 (the solver keeps -O2, its pragma)
            flags = tuple("-O0" if f.startswith("-O") else f for f in flags)
        so_path = _cc.shared_library(source, stem=tag, flags=flags)
    except (_cc.CompilerNotFoundError, RuntimeError) as exc:
        if "interrupt" in str(exc).lower():  # Ctrl-C inside CasADi's code generator: not a compile failure
            raise KeyboardInterrupt(str(exc)) from exc
        raise CompileError(str(exc)) from exc
    if key is not None:
        _cc._write_atomic(_index(key, tag), str(so_path))
    return [ca.external(fn.name(), str(so_path)) for fn in fns], so_path.with_suffix(".c")
