"""Compile a CasADi Function to a shared library once and load it back (cached on disk).

CasADi generates self-contained C for its own solvers (``qrqp``, ``sqpmethod``); compiled with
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

__all__ = ["CompileError", "compile_functions"]


class CompileError(RuntimeError):
    """The generated C could not be compiled (no compiler, or the compiler failed)."""


def compile_functions(fns: Sequence[ca.Function], tag: str = "filter") -> tuple[list[ca.Function], Path]:
    """Generate one C file for ``fns``, compile it (or reuse the cached library) and return them as
    external CasADi Functions with the same signatures, plus the path of the C source."""
    try:
        so_path = _cc.casadi_library(fns, stem=tag)
    except (_cc.CompilerNotFoundError, RuntimeError) as exc:
        if "interrupt" in str(exc).lower():  # Ctrl-C inside CasADi's code generator: not a compile failure
            raise KeyboardInterrupt(str(exc)) from exc
        raise CompileError(str(exc)) from exc
    return [ca.external(fn.name(), str(so_path)) for fn in fns], so_path.with_suffix(".c")
