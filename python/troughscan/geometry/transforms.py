"""Homogeneous 4×4 transforms named ``T_<to>_<from>``: ``p_to = T_to_from @ p_from``."""

from __future__ import annotations

import numpy as np


#: From this many points on, :func:`apply` runs the parallel Rust kernel (numpy below it).
PARALLEL_APPLY_POINTS = 50_000


def apply(T_to_from: np.ndarray, points_from: np.ndarray) -> np.ndarray:
    """Map ``(N, 3)`` points with a 4×4 transform (float64): ``R p + t``."""
    points_from = np.asarray(points_from, dtype=np.float64)
    T_to_from = np.asarray(T_to_from, dtype=np.float64)
    if points_from.ndim == 2 and points_from.shape[1] == 3 and points_from.shape[0] >= PARALLEL_APPLY_POINTS \
            and T_to_from.shape == (4, 4) and np.isfinite(T_to_from).all():
        from .. import _core

        return _core.apply_transform(T_to_from, np.ascontiguousarray(points_from))
    return points_from @ T_to_from[:3, :3].T + T_to_from[:3, 3]


def in_box(T_to_from: np.ndarray, points_from: np.ndarray, lo, hi) -> np.ndarray:
    """Whether each point, mapped by ``T_to_from``, lies in the axis-aligned box ``lo ≤ p ≤ hi``
    (``(N,)`` bool, False for non-finite points), without materialising the mapped points."""
    points_from = np.asarray(points_from, dtype=np.float64)
    T_to_from = np.asarray(T_to_from, dtype=np.float64)
    lo = np.asarray(lo, dtype=np.float64).reshape(3)
    hi = np.asarray(hi, dtype=np.float64).reshape(3)
    if points_from.ndim == 2 and points_from.shape[1] == 3 and np.isfinite(T_to_from).all() and T_to_from.shape == (4, 4):
        from .. import _core

        return _core.transformed_in_box(T_to_from, np.ascontiguousarray(points_from), lo.tolist(), hi.tolist())
    p = apply(T_to_from, points_from)
    return np.all((p >= lo) & (p <= hi), axis=1)


def invert(T_to_from: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: returns ``T_from_to``."""
    R = T_to_from[:3, :3]
    t = T_to_from[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def rotation_about_axis(axis, angle_rad: float) -> np.ndarray:
    """3×3 rotation matrix about a unit ``axis`` by ``angle_rad`` (right-handed, Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def make(R: np.ndarray, t) -> np.ndarray:
    """Build a 4×4 transform from a 3×3 rotation and a translation (m)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a 3×3 rotation matrix (degrees)."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
