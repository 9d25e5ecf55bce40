"""Input checks shared by the GP models: one place for shapes, NaN/Inf and empty data."""

from __future__ import annotations

import math
import operator

import numpy as np


def as_point(x: object, dim: int, name: str = "x") -> np.ndarray:
    """A single finite input of ``dim`` entries, as a float64 vector."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (dim,):  # hot path of online loops
        if not np.isfinite(x).all():
            raise ValueError(f"{name} contains NaN or Inf: {x}")
        return x
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 2 and arr.shape[0] == 1:
        arr = arr[0]
    if arr.ndim != 1 or arr.shape[0] != dim:
        raise ValueError(f"{name} must have shape ({dim},), got {np.shape(x)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or Inf: {arr}")
    return np.ascontiguousarray(arr)


def as_scalar(y: object, name: str = "y") -> float:
    """A single finite target value."""
    if isinstance(y, float | int | np.floating | np.integer) and not isinstance(y, bool):
        value = float(y)
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
        return value
    arr = np.asarray(y, dtype=float)
    if arr.size != 1:
        raise ValueError(f"{name} must be a single number, got shape {arr.shape}")
    value = float(arr.reshape(()))
    if not np.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def as_matrix(a: object, rows: int, cols: int, name: str) -> np.ndarray:
    """A finite float64 (rows, cols) matrix; a vector is accepted when cols == 1."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and cols == 1:
        arr = arr[:, None]
    if arr.shape != (rows, cols):
        raise ValueError(f"{name} must have shape ({rows}, {cols}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or Inf")
    return np.ascontiguousarray(arr)


def positive_array(value: object, size: int, name: str) -> np.ndarray:
    """Broadcast a positive scalar or check a positive array of ``size`` entries."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        arr = np.full(size, float(arr[0]))
    if arr.shape != (size,):
        raise ValueError(f"{name} must be a scalar or have {size} entries, got shape {np.shape(value)}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return arr


def positive_scalar(value: object, name: str) -> float:
    """A finite number > 0."""
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def as_integer(value: object, name: str) -> int:
    """An integer (Python or numpy; not bool): no truncation of 1.7, no parsing of '1'."""
    if isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}") from None
