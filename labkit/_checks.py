"""Argument checks shared by the public API (internal).

Each helper converts its input to a float64 (or int) ndarray and raises
:class:`labkit.errors.InputError` naming the argument when the shape or the
values are wrong.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from labkit.errors import InputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def as_float_array(x: Any, name: str, *, finite: bool = True) -> FloatArray:
    """Return ``x`` as a float64 array, refusing non-numeric or non-finite input."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{name} must be numeric, got {type(x).__name__}"
        raise InputError(msg) from err
    if finite and not np.all(np.isfinite(arr)):
        msg = f"{name} must be finite, got {int(np.sum(~np.isfinite(arr)))} non-finite value(s)"
        raise InputError(msg)
    return arr


def as_last_dim(x: Any, name: str, size: int, *, finite: bool = True) -> FloatArray:
    """Return ``x`` as a float64 array of shape ``(..., size)``."""
    arr = as_float_array(x, name, finite=finite)
    if arr.ndim == 0 or arr.shape[-1] != size:
        msg = f"{name} must have shape (..., {size}), got {arr.shape}"
        raise InputError(msg)
    return arr


def as_poses(x: Any, name: str = "poses") -> FloatArray:
    """Return ``x`` as poses of shape ``(..., 3)`` ``[x, y, theta]``."""
    return as_last_dim(x, name, 3)


def as_batch(x: Any, name: str, size: int) -> FloatArray:
    """Return ``x`` as a float64 array of shape ``(N, size)``."""
    arr = as_float_array(x, name)
    if arr.ndim != 2 or arr.shape[1] != size:
        msg = f"{name} must have shape (N, {size}), got {arr.shape}"
        raise InputError(msg)
    return arr


def as_vector(x: Any, name: str, *, finite: bool = True) -> FloatArray:
    """Return ``x`` as a 1-D float64 array of shape ``(K,)``."""
    arr = as_float_array(x, name, finite=finite)
    if arr.ndim != 1:
        msg = f"{name} must have shape (K,), got {arr.shape}"
        raise InputError(msg)
    return arr


def positive(value: float, name: str) -> float:
    """Return ``value`` as float after checking it is finite and > 0."""
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        msg = f"{name} must be a positive number, got {value!r}"
        raise InputError(msg)
    return v


def non_negative(value: float, name: str) -> float:
    """Return ``value`` as float after checking it is finite and >= 0."""
    v = float(value)
    if not np.isfinite(v) or v < 0:
        msg = f"{name} must be a non-negative number, got {value!r}"
        raise InputError(msg)
    return v
