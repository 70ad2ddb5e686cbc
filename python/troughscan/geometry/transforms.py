"""Rigid transforms, the one SE(3) home of the Python side: homogeneous 4×4 float64 matrices named
``T_<to>_<from>`` (``p_to = T_to_from @ p_from``), their composition and inverse, the exponential
of a twist, rotations about an axis, and unit quaternions ``(w, x, y, z)``.

Metres and radians.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

#: From this many points on, :func:`apply` runs the parallel Rust kernel (numpy below it).
PARALLEL_APPLY_POINTS = 50_000


def apply(T_to_from: np.ndarray, points_from: np.ndarray) -> np.ndarray:
    """Map ``(N, 3)`` points with a 4×4 transform (float64): ``R p + t``."""
    points_from = np.asarray(points_from, dtype=np.float64)
    T_to_from = np.asarray(T_to_from, dtype=np.float64)
    if (
        points_from.ndim == 2
        and points_from.shape[1] == 3
        and points_from.shape[0] >= PARALLEL_APPLY_POINTS
        and T_to_from.shape == (4, 4)
        and np.isfinite(T_to_from).all()
    ):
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
    if (
        points_from.ndim == 2
        and points_from.shape[1] == 3
        and np.isfinite(T_to_from).all()
        and T_to_from.shape == (4, 4)
    ):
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
    K = skew(a)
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


def skew(v) -> np.ndarray:
    """3×3 cross-product matrix ``[v]×`` of a 3-vector: ``skew(v) @ u == np.cross(v, u)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_twist(delta: np.ndarray) -> np.ndarray:
    """4×4 transform of a twist ``(ωx, ωy, ωz, tx, ty, tz)`` (rad, m): the rotation is the
    exponential of ``[ω]×`` (Rodrigues; second order below 1e-8 rad), the translation is ``t`` as given
    (the first-order SE(3) update that Gauss–Newton steps use)."""
    w = delta[:3]
    th = float(np.linalg.norm(w))
    K = skew(w)
    if th < 1e-8:
        R = np.eye(3) + K + 0.5 * K @ K
    else:
        R = np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th**2 * (K @ K)
    return make(R, delta[3:])


def quaternion_to_matrix(q) -> np.ndarray:
    """3×3 rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first; Hamilton convention).

    Raises
    ------
    InputError
        ``q`` has zero or non-finite norm.
    """
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise InputError("q", f"quaternion {q.tolist()} is not a rotation")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)``, ``w ≥ 0``, of a 3×3 rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q
