"""Argument checks shared by every public function: one place that turns bad input into a clear
:class:`~troughscan.errors.InputError` naming the argument."""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InputError


def finite_rows(points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: every coordinate of the ``(N, 3)`` float64 point is finite (parallel for
    large arrays)."""
    points = np.asarray(points)
    if points.ndim == 2 and points.shape[1] == 3 and points.dtype == np.float64 and points.shape[0] >= 50_000:
        from . import _core

        return _core.finite_rows(np.ascontiguousarray(points))
    return np.isfinite(points).all(axis=1)


def points_array(value: Any, name: str, *, allow_empty: bool = False, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a C-contiguous ``(N, 3)`` float64 array or raise :class:`InputError`."""
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - numpy raises many types
        raise InputError(name, f"cannot be converted to an array ({exc})") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise InputError(name, f"expected a numeric (N, 3) array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(name, f"expected shape (N, 3), got {arr.shape}")
    if not allow_empty and arr.shape[0] == 0:
        raise InputError(name, "is empty (0 points)")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if finite and not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=1).sum())
        raise InputError(name, f"contains {bad} rows with NaN or inf")
    return arr


def index_array(value: Any, name: str, *, columns: int | None = None) -> np.ndarray:
    """Return ``value`` as a C-contiguous int64 array (optionally ``(M, columns)``)."""
    arr = np.asarray(value)
    if not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and arr.size and np.all(np.mod(arr, 1) == 0):
            arr = arr.astype(np.int64)
        elif arr.size:
            raise InputError(name, f"expected an integer array, got dtype {arr.dtype}")
    if columns is not None and (arr.ndim != 2 or arr.shape[1] != columns):
        raise InputError(name, f"expected shape (M, {columns}), got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)


def transform_matrix(value: Any, name: str) -> np.ndarray:
    """Return ``value`` as a 4×4 float64 rigid homogeneous transform or raise."""
    try:
        arr = np.asarray(value, dtype=np.float64) if value is not None else None
    except (TypeError, ValueError):
        raise InputError(name, f"expected a 4x4 matrix of numbers, got {type(value).__name__}") from None
    if arr is None or arr.shape != (4, 4):
        raise InputError(name, f"expected a 4x4 matrix, got {None if arr is None else arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(name, "contains NaN or inf")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0]):
        raise InputError(name, "last row must be [0, 0, 0, 1]")
    R = arr[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise InputError(name, "upper-left 3x3 block is not a rotation")
    return np.ascontiguousarray(arr)


def positive(value: Any, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float > 0 (or ≥ 0) or raise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"expected a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(name, f"must be {'≥' if allow_zero else '>'} 0 and finite, got {value!r}")
    return v


def finite(value: Any, name: str) -> float:
    """Return ``value`` as a finite float or raise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InputError(name, f"must be finite, got {value!r}")
    return v
