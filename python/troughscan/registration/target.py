"""The target of ICP (paper §3.2.1): the points a source is registered onto, with their normals
and local plane offsets, indexed by a KD-tree or — for a scan with its row/column grid — by the
scanner grid itself (projective association). Frames: the target's own; metres.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core
from .._validate import finite_rows, points_array, positive, transform_matrix
from ..errors import InputError
from ..geometry.kdtree import KdTree

KERNELS = ("tukey", "huber", "cauchy", "l2")


def columns_wrap(col, ncols: int) -> bool:
    """A scan's columns wrap around (a full 360° turn): they run from 0 to ``ncols − 1``, so the
    first and the last column are neighbours."""
    col = np.asarray(col)
    return bool(col.size and int(ncols) > 0 and int(col.min()) == 0 and int(col.max()) == int(ncols) - 1)


def check_kernel(kernel: str) -> None:
    """Raise :class:`InputError` unless ``kernel`` is one of :data:`KERNELS` (IRLS robust weights)."""
    if kernel not in KERNELS:
        raise InputError("kernel", f"must be one of {KERNELS}, got {kernel!r}")


def _check_window(window, name: str = "window") -> None:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or not 0 <= window <= 8:
        raise InputError(name, f"must be an integer in 0..8, got {window!r}")


class IcpTarget:
    """A registration target prepared once and reused: normals, local-plane offsets, a KD-tree
    (built on first use, see :attr:`tree`) and, for a scan, its grid.

    Parameters
    ----------
    points : (M, 3) array_like
        Target points (m, target frame). Rows with NaN/inf are dropped (counted in
        :attr:`num_dropped`).
    normals : (M, 3) array_like, optional
        Unit normals (target frame), row-aligned with ``points``; zero rows mark points without a
        normal. Estimated from ``normal_neighbours`` nearest neighbours when omitted.
    offsets : (M,) array_like, optional
        Signed distance along the normal from each point to its local least-squares plane (m): the
        point-to-plane residual is then measured to the local surface rather than through the noisy
        point. Zero when omitted (Open3D's convention).
    viewpoint : (3,) array_like, optional
        Where the target was seen from (target frame), to orient estimated normals.
    normal_neighbours : int
        Neighbourhood for estimated normals (an integer ≥ 3; at most every target point is used).
    row, col : (M,) array_like of int, optional
        Grid cell of every point when the target is a scan on its scanner's (elevation, azimuth)
        grid, in the scanner frame (beams leave the origin). With them :func:`icp` associates
        projectively (``association="auto"``/``"grid"``): the direction of each source point
        seen from the origin gives its cell in O(1) and the nearest point of a
        ``(2 window + 1)²`` window of cells is its correspondence — cheaper than the
        KD-tree. The grid's angles are fitted to the points (see :attr:`grid_angles`). Use
        :meth:`from_grid` to get grid normals too.
    grid_shape : (rows, cols), optional
        Shape of the grid ``row``/``col`` refer to (needed with them).
    wrap : bool, optional
        The columns wrap around (a full 360° turn). Default: the columns span the whole grid.
    window : int
        Half width of the searched window (cells).

    Attributes
    ----------
    points, normals, offsets : the target's finite points and their normals/offsets (target frame).
    index : (M,) int64
        Indices of :attr:`points` in the ``points`` given.
    num_dropped : int
        Non-finite rows of the ``points`` given.
    """

    def __init__(
        self,
        points,
        normals=None,
        offsets=None,
        *,
        viewpoint=None,
        normal_neighbours: int = 16,
        row=None,
        col=None,
        grid_shape=None,
        wrap: bool | None = None,
        window: int = 1,
    ):
        if normals is None and (
            isinstance(normal_neighbours, bool)
            or not isinstance(normal_neighbours, (int, np.integer))
            or normal_neighbours < 3
        ):
            raise InputError("normal_neighbours", f"must be an integer >= 3, got {normal_neighbours!r}")
        pts = points_array(points, "target", finite=False)
        keep = finite_rows(pts)
        self.num_dropped = int(keep.size - np.count_nonzero(keep))
        if self.num_dropped == keep.size:
            raise InputError("target", "has no finite points")
        # (copies only when there is something to drop)
        take = (lambda a: a[keep]) if self.num_dropped else (lambda a: a)
        self._points = np.ascontiguousarray(take(pts))
        self.index = np.flatnonzero(keep)
        self._tree = None
        if normals is None:
            self._tree = KdTree(self.points)
            normals, _ = self._tree.normals(k=normal_neighbours, viewpoint=viewpoint)
            normals = np.ascontiguousarray(normals)
        else:
            normals = points_array(normals, "target_normals", finite=False)
            if normals.shape[0] != pts.shape[0]:
                raise InputError(
                    "target_normals", f"expected {pts.shape[0]} rows (one per target point), got {normals.shape[0]}"
                )
            normals = np.array(take(normals), dtype=np.float64, order="C")  # (a copy: zeroed below)
            normals[~finite_rows(normals)] = 0.0
        if offsets is not None:
            offsets = np.asarray(offsets, dtype=np.float64).reshape(-1)
            if offsets.shape[0] != pts.shape[0]:
                raise InputError("offsets", f"expected {pts.shape[0]} values, got {offsets.shape[0]}")
            offsets = np.ascontiguousarray(np.nan_to_num(take(offsets), nan=0.0, posinf=0.0, neginf=0.0))
        self._normals = normals
        self._offsets = offsets
        grid = None
        if (row is None) != (col is None) or (row is not None and grid_shape is None):
            raise InputError("row", "give row, col and grid_shape together")
        if row is not None:
            r = np.asarray(row).reshape(-1)
            c = np.asarray(col).reshape(-1)
            if r.shape[0] != pts.shape[0] or c.shape[0] != pts.shape[0]:
                raise InputError(
                    "row", f"expected {pts.shape[0]} row and col values, got {r.shape[0]} and {c.shape[0]}"
                )
            r = np.ascontiguousarray(take(r), dtype=np.int32)
            c = np.ascontiguousarray(take(c), dtype=np.int32)
            shape = tuple(int(v) for v in grid_shape)
            if len(shape) != 2:
                raise InputError("grid_shape", f"expected (rows, cols), got {grid_shape!r}")
            if wrap is None:
                wrap = columns_wrap(c, shape[1])
            _check_window(window)
            grid = (r, c, shape, bool(wrap), int(window))
            self.row, self.col, self.grid_shape, self.wrap = r, c, shape, bool(wrap)
        self._window = int(window)
        tree = None if self._tree is None else self._tree.native
        self._inner = _core.IcpTarget(self.points, normals, offsets, grid, tree)

    @classmethod
    def from_grid(
        cls,
        points,
        row,
        col,
        grid_shape,
        *,
        stride: int = 1,
        wrap: bool | None = None,
        window: int = 1,
        normal_window: int = 1,
        max_range_jump: float = 0.05,
    ) -> IcpTarget:
        """A target scan (scanner frame) with its grid: normals and local-plane offsets from the
        ``(2 normal_window + 1)²`` grid window (neighbours across a range jump above
        ``max_range_jump`` m left out), and projective association in :func:`icp`.

        ``stride`` thins the scan to every ``stride``-th grid row and column first (the target
        then holds those finite points, at :attr:`index` of the given ones, on the thinned grid);
        one pass in Rust. ``wrap``: the columns wrap around (a full turn); default: when the
        finite points' columns span the whole grid."""
        pts = points_array(points, "target", finite=False)
        r = np.asarray(row).reshape(-1)
        c = np.asarray(col).reshape(-1)
        if r.shape[0] != pts.shape[0] or c.shape[0] != pts.shape[0]:
            raise InputError("row", f"expected {pts.shape[0]} row and col values, got {r.shape[0]} and {c.shape[0]}")
        shape = tuple(int(v) for v in grid_shape)
        if len(shape) != 2:
            raise InputError("grid_shape", f"expected (rows, cols), got {grid_shape!r}")
        if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
            raise InputError("stride", f"must be an integer >= 1, got {stride!r}")
        _check_window(window)
        _check_window(normal_window, "normal_window")
        out = _core.IcpTarget.from_scan_grid(
            pts,
            np.ascontiguousarray(r, dtype=np.int32),
            np.ascontiguousarray(c, dtype=np.int32),
            shape,
            None if wrap is None else bool(wrap),
            int(stride),
            int(normal_window),
            float(positive(max_range_jump, "max_range_jump")),
            int(window),
        )
        self = cls.__new__(cls)
        self._inner, self.index, self.row, self.col, self.grid_shape, self.wrap, num_finite = out
        self.num_dropped = int(pts.shape[0] - num_finite)
        # (the points, normals and offsets stay in Rust until asked for)
        self._points = self._normals = self._offsets = None
        self._tree = None
        self._window = int(window)
        return self

    def with_planes(self, normals, offsets) -> IcpTarget:
        """The same target (points, grid, :attr:`index`) with other local planes: unit ``normals``
        ``(M, 3)`` (zero rows: none) and ``offsets`` ``(M,)`` (m along the normals), in the target frame
        (e.g. :func:`~troughscan.registration.quadric.cell_mean_planes`)."""
        normals = np.ascontiguousarray(normals, dtype=np.float64)
        offsets = np.ascontiguousarray(offsets, dtype=np.float64).reshape(-1)
        if normals.shape != (len(self), 3):
            raise InputError("normals", f"expected shape ({len(self)}, 3), got {normals.shape}")
        if offsets.shape[0] != len(self):
            raise InputError("offsets", f"expected {len(self)} values, got {offsets.shape[0]}")
        grid = None
        if self.has_grid:
            grid = (self.row, self.col, self.grid_shape, bool(self.wrap), self._window)
        out = type(self).__new__(type(self))
        # (the points are copied from the native target without being kept here: a grid target's arrays
        # stay in Rust until asked for)
        pts = self._points if self._points is not None else np.asarray(self._inner.points())
        out._inner = _core.IcpTarget(pts, normals, offsets, grid, self._inner_tree())
        out.index, out.num_dropped, out._tree, out._window = self.index, self.num_dropped, self._tree, self._window
        out._points = out._normals = out._offsets = None
        if grid is not None:
            out.row, out.col, out.grid_shape, out.wrap = self.row, self.col, self.grid_shape, self.wrap
        return out

    def _inner_tree(self):
        """The native KD-tree when one is built (to share it), else ``None``."""
        return None if self._tree is None else self._tree.native

    @property
    def points(self) -> np.ndarray:
        """The target's points (m, target frame), ``(M, 3)``."""
        if self._points is None:
            self._points = np.asarray(self._inner.points())
        return self._points

    @property
    def normals(self) -> np.ndarray:
        """Unit normals of :attr:`points` (zero rows: none), ``(M, 3)``."""
        if self._normals is None:
            self._fetch_normals()
        return self._normals

    @property
    def offsets(self) -> np.ndarray | None:
        """Signed distances from each point to its local plane (m), ``(M,)``, or ``None``."""
        if self._normals is None:
            self._fetch_normals()
        return self._offsets

    def _fetch_normals(self) -> None:
        n, o = self._inner.normals()
        self._normals, self._offsets = np.asarray(n), np.asarray(o)

    @property
    def tree(self) -> KdTree:
        """The target's KD-tree (target frame). Built on first use: a gridded target whose ICP
        associates on its grid never needs one."""
        if self._tree is None:
            self._tree = KdTree.from_native(self.points, self._inner.kdtree())
        return self._tree

    @property
    def center(self) -> np.ndarray:
        """The point the target's data are shifted to internally (its centroid; target frame, m);
        the rotation centre of :attr:`IcpResult.information`."""
        return np.asarray(self._inner.center())

    def distances(
        self, points, T_target_source=None, max_distance: float = math.inf, *, association: str = "auto"
    ) -> np.ndarray:
        """Distance (m) from each of ``points`` (source frame, mapped by ``T_target_source``) to
        its nearest target point, ``inf`` where none lies within ``max_distance``. With
        ``association="auto"`` a gridded target answers projectively (the nearest point of the
        grid window the point falls in, see :func:`icp`), otherwise the KD-tree does (exact)."""
        return self._matches(points, T_target_source, max_distance, association, "point_to_point")[1]

    def plane_residuals(
        self, points, T_target_source=None, max_distance: float = math.inf, *, association: str = "auto"
    ) -> tuple:
        """Point-to-plane residuals of ``points`` (source frame, mapped by ``T_target_source``)
        against the target's local planes.

        Returns
        -------
        residuals : (N,) float64
            Signed distance (m) along the matched point's normal to its local plane; NaN where no
            target point lies within ``max_distance``.
        distances : (N,) float64
            Distance (m) to the matched target point, ``inf`` where unmatched.
        """
        return self._matches(points, T_target_source, max_distance, association, "point_to_plane")

    def _matches(self, points, T_target_source, max_distance: float, association: str, method: str) -> tuple:
        """``(residuals, distances)`` of ``points`` mapped by ``T_target_source`` (see :meth:`plane_residuals`)."""
        q = points_array(points, "points", allow_empty=True)
        M = np.eye(4) if T_target_source is None else transform_matrix(T_target_source, "T_target_source")
        assoc = self.resolve_association(association)
        md = math.inf if max_distance == math.inf else positive(max_distance, "max_distance")
        if not q.shape[0]:
            return np.zeros(0), np.zeros(0)
        r, _, d = self._inner.residuals(q, np.ascontiguousarray(M), method, md, assoc)
        return np.asarray(r), np.asarray(d)

    def normal_equations(
        self,
        points,
        T_target_source,
        max_correspondence_distance: float,
        *,
        kernel: str = "tukey",
        kernel_scale: float | None = None,
        association: str = "auto",
    ) -> tuple:
        """One correspondence pass of point-to-plane ICP: the Gauss–Newton system of ``points``
        (source frame) mapped by ``T_target_source``, robustly weighted by ``kernel``.

        Returns
        -------
        H : (6, 6) float64
            Σ w JᵀJ for the increment ``δ = [ω (rad), v (m)]`` of a left perturbation in the target
            frame with rotation about :attr:`center`.
        g : (6,) float64
            Σ w Jᵀ r (m).
        count : int
            Correspondences within ``max_correspondence_distance`` (m).
        """
        q = points_array(points, "points")
        M = transform_matrix(T_target_source, "T_target_source")
        check_kernel(kernel)
        out = self._inner.normal_equations(
            q,
            np.ascontiguousarray(M),
            "point_to_plane",
            positive(max_correspondence_distance, "max_correspondence_distance"),
            kernel,
            None if kernel_scale is None else positive(kernel_scale, "kernel_scale"),
            self.resolve_association(association),
        )
        return np.asarray(out.h), np.asarray(out.g), int(out.count)

    def resolve_association(self, association: str) -> str:
        """The kernel's association (``"grid"``/``"kdtree"``) for the user's ``"auto"``,
        ``"grid"`` or ``"kdtree"`` on this target."""
        if association not in ("auto", "grid", "kdtree"):
            raise InputError("association", f"must be 'auto', 'grid' or 'kdtree', got {association!r}")
        if association == "grid" and not self.has_grid:
            raise InputError(
                "association", "'grid' needs an IcpTarget built with row/col/grid_shape (IcpTarget.from_grid)"
            )
        return "grid" if association != "kdtree" and self.has_grid else "kdtree"

    @property
    def native(self):
        """The native (Rust) target the ICP kernel runs on (``_core.IcpTarget``)."""
        return self._inner

    @property
    def has_grid(self) -> bool:
        """Projective (grid) association is available."""
        return self._inner.grid_angles() is not None

    @property
    def grid_angles(self) -> tuple | None:
        """``(el_top, del, az0, daz)`` (rad) fitted to the grid: row ``i`` at elevation
        ``el_top − i·del``, column ``j`` at azimuth ``az0 + j·daz``; ``None`` without a grid."""
        return self._inner.grid_angles()

    def __len__(self) -> int:
        return int(self.index.shape[0])
