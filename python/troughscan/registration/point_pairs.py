"""The paper's manual pre-alignment: a rigid (or similarity) transform from a few picked point
pairs (Kabsch; Umeyama with scale). Metres; ``T_target_source``."""

from __future__ import annotations

import numpy as np

from .. import _core
from .._validate import points_array
from ..errors import InputError

#: Points whose second singular value (about their centroid) is below this fraction of the first
#: lie on a line (within ~1e-6 rad): the rotation about it is undetermined.
COLLINEAR_RATIO = 1e-6


def align_point_pairs(source_points, target_points, with_scale: bool = False) -> np.ndarray:
    """Least-squares transform from ≥ 3 picked point pairs (Kabsch; Umeyama with scale).

    The paper's manual pre-alignment: pick the same features in two scans, get
    ``T_target_source``. Computed about the pairs' centroids (site coordinates are fine).

    Parameters
    ----------
    source_points, target_points : (K, 3) array_like
        Corresponding points (m), K ≥ 3, not collinear. NaN/inf raise :class:`InputError`.
    with_scale : bool
        Also fit a uniform scale (the 3×3 block is then ``s·R``).

    Returns
    -------
    (4, 4) float64
        ``T_target_source`` minimising Σ |T·source_i − target_i|².
    """
    s = points_array(source_points, "source_points")
    t = points_array(target_points, "target_points")
    if s.shape != t.shape:
        raise InputError("target_points", f"shape {t.shape} differs from source_points {s.shape}")
    if s.shape[0] < 3:
        raise InputError("source_points", f"need at least 3 pairs, got {s.shape[0]}")
    for name, pts in (("source_points", s), ("target_points", t)):
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if sv[1] <= COLLINEAR_RATIO * max(sv[0], 1e-300):
            raise InputError(
                name, f"the {s.shape[0]} points are collinear (or coincide): they fix no rotation about their line"
            )
    T, _ = _core.align_point_pairs(s, t, bool(with_scale))
    return np.asarray(T)
