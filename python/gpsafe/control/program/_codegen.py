"""Compile a CasADi Function to a shared library once and load it back (cached on disk).

CasADi generates self-contained C for a Function (with the conic solver's C appended); compiled with
``-O2`` the whole filter program runs several times faster than CasADi's interpreted evaluation,
and the same C file is what a C++ episode loop can link (issue 5).  The library is cached under
``$GPSAFE_CACHE_DIR`` (default ``~/.cache/gpsafe``, see :mod:`gpsafe._cc`) keyed by the hash of the C source, so
a filter is compiled once per machine, not once per process.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import casadi as ca

from gpsafe import _cc

__all__ = ["LARGE_SOURCE", "CompileError", "compile_functions"]

#: generated C larger than this (characters) is compiled at -O0: gcc's time on the long straight-line
#: functions of a program with hundreds of rows grows faster than linearly with -O1 (k = 100 rows:
#: 12 s at -O0, 38 s at -O1), while the conic solver inside keeps -O2 through its own pragma
LARGE_SOURCE = 400_000


class CompileError(RuntimeError):
    """The generated C could not be compiled (no compiler, or the compiler failed)."""


def compile_functions(fns: Sequence[ca.Function], tag: str = "filter") -> tuple[list[ca.Function], Path]:
    """Generate one C file for ``fns``, compile it (or reuse the cached library) and return them as
    external CasADi Functions with the same signatures, plus the path of the C source."""
    try:
        source = _cc.casadi_source(fns)
        flags = _cc.GENERATED_FLAGS
        if len(source) > LARGE_SOURCE:  # hundreds of barrier rows: -O0 (the solver keeps -O2, its pragma)
            flags = tuple("-O0" if f.startswith("-O") else f for f in flags)
        so_path = _cc.shared_library(source, stem=tag, flags=flags)
    except (_cc.CompilerNotFoundError, RuntimeError) as exc:
        if "interrupt" in str(exc).lower():  # Ctrl-C inside CasADi's code generator: not a compile failure
            raise KeyboardInterrupt(str(exc)) from exc
        raise CompileError(str(exc)) from exc
    return [ca.external(fn.name(), str(so_path)) for fn in fns], so_path.with_suffix(".c")
