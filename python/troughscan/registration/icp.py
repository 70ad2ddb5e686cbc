"""Iterative closest point (paper §3.2.1): rigid registration of one cloud onto another.

Vocabulary follows Open3D (``max_correspondence_distance``, ``fitness``, ``inlier_rmse``,
``transformation``) so that users can switch; frames are named as in small_gicp:
``T_target_source`` maps source coordinates to target coordinates,
``p_target = T_target_source @ p_source``. Metres and radians.

The kernels are in Rust (``rust/troughscan-core/src/registration/icp.rs``): one parallel pass per iteration
computes correspondences, residuals, robust weights (IRLS with a scale re-estimated from the median
absolute residual) and the 6×6 Gauss–Newton system; partial sums are added in a fixed order, so the
result does not depend on the number of threads. Both clouds are shifted to their centroids
internally: site coordinates (1e6 m) give the same answer as local ones.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import _core
from .._validate import finite_rows, points_array, positive, transform_matrix
from ..defaults import ICP_MAX_ITERATIONS
from ..errors import ConvergenceError, InputError
from ..geometry.kdtree import KdTree
from .icp_result import IcpResult
from .point_pairs import align_point_pairs

# IcpResult and align_point_pairs live beside this module; their path here stays.
__all__ = ["DegenerateGeometryWarning", "IcpResult", "IcpTarget", "align_point_pairs", "columns_wrap", "icp"]

METHODS = ("point_to_plane", "point_to_point")
KERNELS = ("tukey", "huber", "cauchy", "l2")

#: λ_min / λ_max of the scaled information matrix below which a registration is reported as
#: weakly constrained (a trough alone nearly slides along its axis).
WEAK_CONSTRAINT_RATIO = 1e-3

#: Coarse-to-fine defaults of :func:`icp`: the coarse stage uses every k-th source point, k ≤
#: ``COARSE_STRIDE_MAX``, keeping at least ``COARSE_MIN_POINTS``.
COARSE_STRIDE_MAX = 16
COARSE_MIN_POINTS = 50_000


class DegenerateGeometryWarning(UserWarning):
    """The overlap constrains some direction of the pose only weakly (see
    :attr:`IcpResult.weakest_direction`)."""


def columns_wrap(col, ncols: int) -> bool:
    """A scan's columns wrap around (a full 360° turn): they run from 0 to ``ncols − 1``, so the
    first and the last column are neighbours."""
    col = np.asarray(col)
    return bool(col.size and int(ncols) > 0 and int(col.min()) == 0 and int(col.max()) == int(ncols) - 1)


def _check_kernel(kernel: str) -> None:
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
        Neighbourhood for estimated normals.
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
        return self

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
        assoc = self._association(association)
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
        _check_kernel(kernel)
        out = self._inner.normal_equations(
            q,
            np.ascontiguousarray(M),
            "point_to_plane",
            positive(max_correspondence_distance, "max_correspondence_distance"),
            kernel,
            None if kernel_scale is None else positive(kernel_scale, "kernel_scale"),
            self._association(association),
        )
        return np.asarray(out["h"]), np.asarray(out["g"]), int(out["count"])

    def _association(self, association: str) -> str:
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


def _resolve_method(method: str) -> str:
    if method not in METHODS:
        raise InputError("method", f"must be one of {METHODS}, got {method!r}")
    return method


def icp(
    source,
    target: np.ndarray | IcpTarget,
    init=None,
    *,
    method: str = "point_to_plane",
    max_correspondence_distance: float = 0.2,
    max_iterations: int = ICP_MAX_ITERATIONS,
    kernel: str = "tukey",
    kernel_scale: float | None = None,
    rotation_eps: float = 1e-6,
    translation_eps: float = 1e-6,
    min_correspondences: int = 30,
    target_normals=None,
    warn_degenerate: bool = True,
    association: str = "auto",
    coarse_stride: int | None = None,
) -> IcpResult:
    """Register ``source`` onto ``target`` by iterative closest point (long: the parameters' documentation).

    Parameters
    ----------
    source : (N, 3) array_like
        Source points (m, source frame). Rows with NaN/inf are dropped and counted in
        :attr:`IcpResult.num_dropped`.
    target : (M, 3) array_like or IcpTarget
        Target points (target frame), or a prepared :class:`IcpTarget` to reuse across calls.
    init : (4, 4) array_like, optional
        Initial ``T_target_source`` (identity when omitted).
    method : "point_to_plane" | "point_to_point"
        Residual: distance to the target's local plane (needs normals: given, or estimated from 16
        neighbours) or to the nearest target point.
    max_correspondence_distance : float
        Pairs farther apart are not correspondences (m).
    max_iterations : int
        Default :data:`troughscan.defaults.ICP_MAX_ITERATIONS`.
    kernel : "tukey" | "huber" | "cauchy" | "l2"
        Robust kernel (IRLS); outliers such as mixed pixels and multipath returns get low weight.
    kernel_scale : float, optional
        Fixed robust scale (m). Default: re-estimated every iteration as the kernel's tuning
        constant × 1.4826 × median |residual|.
    rotation_eps, translation_eps : float
        Converged when one step rotates less than ``rotation_eps`` (rad) and moves the source
        centroid less than ``translation_eps`` (m).
    min_correspondences : int
        Fewer correspondences than this raises :class:`ConvergenceError`.
    target_normals : (M, 3) array_like, optional
        Normals of an array ``target``.
    warn_degenerate : bool
        Emit :class:`DegenerateGeometryWarning` when :attr:`IcpResult.constraint_ratio` is below
        :data:`WEAK_CONSTRAINT_RATIO`.
    association : "auto" | "grid" | "kdtree"
        How correspondences are found: exact nearest neighbour in the KD-tree, or projectively on
        the target's scanner grid (an :class:`IcpTarget` built with ``row``/``col``, e.g.
        :meth:`IcpTarget.from_grid`). ``"auto"``: the grid when the target has one.
    coarse_stride : int, optional
        Coarse-to-fine: iterate first on every ``coarse_stride``-th source point (spread evenly
        along a space-filling curve) until a step is below 10 × the tolerances, then on all
        points to convergence; the result is that of all points. Default: the largest stride up to
        16 that keeps ≥ 50 000 points in the coarse stage (1, i.e. off, for smaller sources).

    Returns
    -------
    IcpResult

    Raises
    ------
    ConvergenceError
        Too few correspondences (no overlap, or ``init`` too far off), singular normal equations
        (the overlap does not constrain all six degrees of freedom), or divergence (the source
        centroid moved more than ``10 × max_correspondence_distance`` or rotated more than 45°
        from ``init``). It carries the iterations, fitness and RMSE reached. Never returns a silent
        identity.
    InputError
        Bad shapes, values or names.
    """
    method = _resolve_method(method)
    _check_kernel(kernel)
    src, n_drop_src = _finite_source(source)
    tgt = _prepared_target(target, target_normals)
    assoc = tgt._association(association)
    coarse_stride = _coarse_stride(coarse_stride, src.shape[0])
    T0 = np.eye(4) if init is None else transform_matrix(init, "init")
    mcd = positive(max_correspondence_distance, "max_correspondence_distance")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise InputError("max_iterations", f"must be an integer >= 1, got {max_iterations!r}")
    if kernel_scale is not None:
        kernel_scale = positive(kernel_scale, "kernel_scale")
    out = tgt._inner.icp(
        src,
        np.ascontiguousarray(T0),
        method,
        mcd,
        int(max_iterations),
        positive(rotation_eps, "rotation_eps", allow_zero=True),
        positive(translation_eps, "translation_eps", allow_zero=True),
        kernel,
        kernel_scale,
        int(min_correspondences),
        10.0 * mcd,
        math.radians(45.0),
        assoc,
        int(coarse_stride),
    )
    res = _result(out, src, method, assoc, (n_drop_src, tgt.num_dropped), mcd, int(min_correspondences))
    if warn_degenerate and res.constraint_ratio < WEAK_CONSTRAINT_RATIO:
        warnings.warn(
            f"ICP: weakly constrained direction {np.round(res.weakest_direction, 3).tolist()} "
            f"([rotation x lever arm, translation], target frame); constraint ratio "
            f"{res.constraint_ratio:.2e}",
            DegenerateGeometryWarning,
            stacklevel=2,
        )
    return res


def _finite_source(source):
    """The source's finite rows as a C-contiguous ``(N, 3)`` float64 array, and how many were dropped."""
    src = points_array(source, "source", finite=False)
    keep = finite_rows(src)
    n_drop_src = int(keep.size - np.count_nonzero(keep))
    if n_drop_src:
        src = np.ascontiguousarray(src[keep])
    if src.shape[0] == 0:
        raise InputError("source", "has no finite points")
    return src, n_drop_src


def _prepared_target(target, target_normals) -> IcpTarget:
    """``target`` as an :class:`IcpTarget` (built from an array and its optional normals)."""
    if isinstance(target, IcpTarget):
        if target_normals is not None:
            raise InputError("target_normals", "give normals to the IcpTarget, not here")
        return target
    return IcpTarget(target, target_normals)


def _coarse_stride(coarse_stride, num_source: int) -> int:
    """The coarse stage's source stride: the largest up to ``COARSE_STRIDE_MAX`` keeping
    ``COARSE_MIN_POINTS`` when not given."""
    if coarse_stride is None:
        return max(1, min(COARSE_STRIDE_MAX, num_source // COARSE_MIN_POINTS))
    if isinstance(coarse_stride, bool) or not isinstance(coarse_stride, (int, np.integer)) or coarse_stride < 1:
        raise InputError("coarse_stride", f"must be an integer >= 1, got {coarse_stride!r}")
    return coarse_stride


def _result(
    out: dict, src: np.ndarray, method: str, association: str, num_dropped: tuple, mcd: float, min_correspondences: int
) -> IcpResult:
    """The :class:`IcpResult` of the kernel's outcome ``out``, or the :class:`ConvergenceError` of a
    failed run (with the iterations, fitness and RMSE reached)."""
    count = int(out["count"])
    fitness = count / src.shape[0]
    rmse = math.sqrt(out["sum_r2"] / count) if count else float("nan")
    status = out["status"]
    iters = int(out["iterations"])
    if status == "too_few_correspondences":
        raise ConvergenceError(
            f"too few correspondences: {count} source points within max_correspondence_distance="
            f"{mcd:g} m of the target (need {max(min_correspondences, 6)}); no overlap, "
            f"or init too far off",
            iterations=iters,
            fitness=fitness,
            inlier_rmse=rmse,
        )
    if status == "degenerate":
        raise ConvergenceError(
            "singular normal equations: the overlap does not constrain all six degrees of freedom",
            iterations=iters,
            fitness=fitness,
            inlier_rmse=rmse,
        )
    if status == "diverged":
        raise ConvergenceError(
            "diverged: the pose moved beyond 10 x max_correspondence_distance or 45 degrees from init",
            iterations=iters,
            fitness=fitness,
            inlier_rmse=rmse,
        )
    T = np.asarray(out["T_target_source"])
    center = np.asarray(out["rotation_center"])
    # Lever arm: RMS distance of the transformed source from the rotation centre.
    moved = src @ T[:3, :3].T + (T[:3, 3] - center)
    lever = float(np.sqrt(np.mean(np.einsum("ij,ij->i", moved, moved))))
    return IcpResult(
        T_target_source=T,
        fitness=fitness,
        inlier_rmse=rmse,
        iterations=iters,
        converged=status == "converged",
        information=np.asarray(out["information"]),
        rotation_center=center,
        num_correspondences=count,
        num_dropped=num_dropped,
        kernel_scale=float(out["scale"]),
        lever_arm=lever,
        method=method,
        association=association,
    )
