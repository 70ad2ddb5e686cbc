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
from .icp_result import IcpResult
from .point_pairs import align_point_pairs
from .target import IcpTarget, check_kernel, columns_wrap

# IcpResult and align_point_pairs live beside this module; their path here stays.
__all__ = ["DegenerateGeometryWarning", "IcpResult", "IcpTarget", "align_point_pairs", "columns_wrap", "icp"]

METHODS = ("point_to_plane", "point_to_point")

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
    check_kernel(kernel)
    src, n_drop_src = _finite_source(source)
    tgt = _prepared_target(target, target_normals)
    assoc = tgt.resolve_association(association)
    coarse_stride = _coarse_stride(coarse_stride, src.shape[0])
    T0 = np.eye(4) if init is None else transform_matrix(init, "init")
    mcd = positive(max_correspondence_distance, "max_correspondence_distance")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise InputError("max_iterations", f"must be an integer >= 1, got {max_iterations!r}")
    if kernel_scale is not None:
        kernel_scale = positive(kernel_scale, "kernel_scale")
    out = tgt.native.icp(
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
    out: _core.IcpOutcome,
    src: np.ndarray,
    method: str,
    association: str,
    num_dropped: tuple,
    mcd: float,
    min_correspondences: int,
) -> IcpResult:
    """The :class:`IcpResult` of the kernel's outcome ``out``, or the :class:`ConvergenceError` of a
    failed run (with the iterations, fitness and RMSE reached)."""
    system = out.system
    count = int(system.count)
    fitness = count / src.shape[0]
    rmse = math.sqrt(system.sum_r2 / count) if count else float("nan")
    status = out.status
    iters = int(out.iterations)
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
    T = np.asarray(out.T_target_source)
    center = np.asarray(out.rotation_center)
    # Lever arm: RMS distance of the transformed source from the rotation centre.
    moved = src @ T[:3, :3].T + (T[:3, 3] - center)
    lever = float(np.sqrt(np.mean(np.einsum("ij,ij->i", moved, moved))))
    return IcpResult(
        T_target_source=T,
        fitness=fitness,
        inlier_rmse=rmse,
        iterations=iters,
        converged=status == "converged",
        information=np.asarray(system.information),
        rotation_center=center,
        num_correspondences=count,
        num_dropped=num_dropped,
        kernel_scale=float(system.scale),
        lever_arm=lever,
        method=method,
        association=association,
    )
