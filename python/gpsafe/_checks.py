"""Argument checks shared by the public entry points: one message per kind of bad input, naming
the argument (a string, a complex number, a wrong size, seconds that are not a real number)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["real_array", "real_seconds", "real_vector", "user_stacklevel"]


def real_array(value: Any, name: str, what: str = "real numbers") -> np.ndarray:
    """``value`` as a fresh 1-D float array, or ``ValueError`` naming ``name``: a string, complex
    numbers (numpy would drop the imaginary part with only a warning), anything that is not numbers.
    Size and finiteness are the caller's checks."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {what}, got the string {value!r}")
    if isinstance(value, Mapping):
        raise ValueError(
            f"{name} must be {what}, got a mapping {value!r}: give the values as a sequence, in the "
            "model's order (its state_names / input_names)"
        )
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise ValueError(f"{name} must be {what}, got {value!r}") from exc
    if a.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got complex values {value!r}")
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return a.astype(float).reshape(-1)


def real_vector(value: Any, n: int, name: str) -> np.ndarray:
    """``value`` as ``n`` floats (a fresh 1-D array), or ``ValueError`` naming ``name`` (see
    :func:`real_array`; also the wrong number of entries). Finiteness is the caller's check."""
    a = real_array(value, name, f"{n} real numbers")
    if a.size != n:
        raise ValueError(f"{name} must have {n} entries, got {a.size}")
    return a


def real_seconds(value: Any, name: str) -> float:
    """``value`` as a float, or ``ValueError`` naming ``name`` (a string, a bool, a complex, an
    array). Finiteness and sign are the caller's check."""
    if isinstance(value, (str, bytes, bool, complex)) or np.ndim(value) != 0:
        raise ValueError(f"{name} must be a real number of seconds, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number of seconds, got {value!r}") from exc


def user_stacklevel() -> int:
    """The ``stacklevel`` for a ``warnings.warn`` in the caller of this function that points at the
    first frame outside the gpsafe package (the user's line: ``gp.fit``, ``simulate(...)`` ...)."""
    import os
    import sys

    root = os.path.dirname(os.path.abspath(__file__)) + os.sep
    frame, level = sys._getframe(2), 2  # level 1 is the caller of user_stacklevel itself
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(root):
        frame, level = frame.f_back, level + 1
    return level
