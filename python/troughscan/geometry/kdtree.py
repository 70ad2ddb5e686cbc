"""The KD-tree: exact nearest neighbours of 3-D points, built in parallel in Rust.

Used by registration (ICP correspondences), normals and every "closest point in another cloud"
question. Coordinates are float64 in any frame and are compared as given: the answers are exactly
the brute-force ones in float64 (squared distance ``Σ (q − p)²``, ties to the lowest index) for
site coordinates (1e6 m), far outliers (1e15 m) and exact ties on a grid alike.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core
from .._validate import points_array
from ..errors import InputError


class KdTree:
    """A static KD-tree over ``(N, 3)`` float64 points.

    Parameters
    ----------
    points : (N, 3) array_like
        The points (m, any frame). Must be finite; NaN/inf rows raise :class:`InputError`
        (drop them first: ``points[np.isfinite(points).all(axis=1)]``), and so do coordinates
        beyond ±1e150 m (their squared distances would overflow).

    Notes
    -----
    Splits are at the median by count, so the tree stays balanced when many points share a
    coordinate (scan lines, a level floor). **Ties**: points at equal (float64) distance are
    returned in increasing index order, and the nearest is the one with the lowest index, so
    answers do not depend on the tree's shape or the number of threads.
    """

    def __init__(self, points):
        self._points = points_array(points, "points")
        self._inner = _core.KdTree(self._points)

    @classmethod
    def from_native(cls, points: np.ndarray, native) -> KdTree:
        """A tree the native layer already built (``native``, a ``_core.KdTree``) on ``points``,
        e.g. an ICP target's."""
        tree = cls.__new__(cls)
        tree._points, tree._inner = points, native
        return tree

    @property
    def native(self):
        """The compiled tree (``_core.KdTree``), for native kernels that take one (an ICP target)."""
        return self._inner

    def __len__(self) -> int:
        return len(self._inner)

    @property
    def points(self) -> np.ndarray:
        """The ``(N, 3)`` points the tree was built on (read-only view)."""
        v = self._points.view()
        v.flags.writeable = False
        return v

    @property
    def nbytes(self) -> int:
        """Memory held by the tree (bytes)."""
        return int(self._inner.nbytes())

    def query(self, points, k: int = 1, max_distance: float = math.inf):
        """The ``k`` nearest tree points of each query point.

        Parameters
        ----------
        points : (M, 3) array_like
            Query points, same frame as the tree (m). A row with NaN has no neighbours.
        k : int
            Number of neighbours, 1 ≤ k ≤ ``len(self)`` (more cannot exist; refused before any
            memory is allocated).
        max_distance : float
            Only neighbours at most this far count (m, inclusive); default unbounded.

        Returns
        -------
        distances : (M,) or (M, k) float64
            Euclidean distances (m), nearest first; ``inf`` where fewer than ``k`` tree points lie
            within ``max_distance``. Shape ``(M,)`` when ``k == 1``.
        indices : (M,) or (M, k) int64
            Indices into the tree's points; ``-1`` where ``distances`` is ``inf``. Equal distances:
            lower index first.

        Raises
        ------
        InputError
            ``k`` outside ``1..len(self)``, ``max_distance`` negative or NaN, a query coordinate
            beyond ±1e150 m.
        ResourceError
            The ``(M, k)`` result would not fit in the memory available.
        """
        q = points_array(points, "points", allow_empty=True, finite=False)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InputError("k", f"must be an integer >= 1, got {k!r}")
        if k > len(self):
            raise InputError("k", f"must be <= the number of points in the tree ({len(self)}), got {k!r}")
        try:
            max_distance = float(max_distance)
        except (TypeError, ValueError):
            raise InputError("max_distance", f"expected a number, got {max_distance!r}") from None
        if math.isnan(max_distance) or max_distance < 0:
            raise InputError("max_distance", f"must be >= 0, got {max_distance!r}")
        d, i = self._inner.query(q, int(k), max_distance)
        if k == 1:
            return d[:, 0], i[:, 0]
        return d, i

    def normals(self, k: int = 16, max_radius: float = math.inf, viewpoint: np.ndarray | None = None):
        """PCA normals of the tree's own points from their ``k`` nearest neighbours.

        Parameters
        ----------
        k : int
            Neighbourhood size (≥ 3; at most every point of the tree is used, so a larger ``k``
            means all of them).
        max_radius : float
            Neighbours farther than this are left out (m).
        viewpoint : (3,) array_like, optional
            Normals are flipped to face it (for a scan: the scanner centre, in the points' frame).

        Returns
        -------
        normals : (N, 3) float64
            Unit normals; ``[0, 0, 0]`` where fewer than 3 neighbours were found.
        variation : (N,) float64
            Surface variation λ_min / Σλ (0 on a plane; NaN where no normal).
        """
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 3:
            raise InputError("k", f"must be an integer >= 3, got {k!r}")
        k = min(int(k), len(self))
        vp = None
        if viewpoint is not None:
            vp = np.asarray(viewpoint, dtype=np.float64).reshape(-1)
            if vp.shape != (3,) or not np.isfinite(vp).all():
                raise InputError("viewpoint", "expected 3 finite numbers")
            vp = [float(v) for v in vp]
        try:
            max_radius = float(max_radius)
        except (TypeError, ValueError):
            raise InputError("max_radius", f"expected a number, got {max_radius!r}") from None
        if not (max_radius > 0):
            raise InputError("max_radius", f"must be > 0, got {max_radius!r}")
        n, var, _ = self._inner.knn_normals(self._points, int(k), float(max_radius), vp)
        return n, var
