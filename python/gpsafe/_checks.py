"""Argument checks shared by the public entry points: one message per kind of bad input, naming
the argument (a string, a complex number, a wrong size, seconds that are not a real number)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["real_array", "real_seconds", "real_vector"]


def real_array(value: Any, name: str, what: str = "real numbers") -> np.ndarray:
    """``value`` as a fresh 1-D float array, or ``ValueError`` naming ``name``: a string, complex
    numbers (numpy would drop the imaginary part with only a warning), anything that is not numbers.
    Size and finiteness are the caller's checks."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {what}, got the string {value!r}")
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
