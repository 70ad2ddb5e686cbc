"""Comparing two campaigns: :func:`compare`, the stage's orchestrator (issue 16).

Two clouds in the collector frame (two inspections' aligned clouds: ``ins.aligned(cloud)``,
``inspect``'s ``aligned.ply``) → core points on the design surface (:mod:`.core_points`) →
cylinder statistics of each cloud along the design normals in Rust (:mod:`.m3c2`) → the change
B − A, its LoD95 from both clouds' spread and counts and both campaigns' registration and
alignment uncertainty (:mod:`.uncertainty`), significance → the twist θ(z), its rate and the
torsional stiffness GJ (:mod:`.twist`) → a :class:`~.result.ComparisonResult`.
"""

from __future__ import annotations

import time

import numpy as np

from .._validate import points_array, positive
from ..errors import InputError
from .core_points import DEFAULT_SPACING, CoreGrid
from .m3c2 import (
    DEFAULT_DEPTH,
    DEFAULT_MIN_POINTS,
    DEFAULT_RADIUS,
    STATISTICS,
    cylinder_statistics,
    level_of_detection,
)
from .result import ComparisonResult
from .twist import fit_twist
from .uncertainty import CampaignUncertainty

__all__ = ["compare"]


def compare(
    a,
    b,
    reference=None,
    *,
    uncertainty_a=None,
    uncertainty_b=None,
    spacing: float = DEFAULT_SPACING,
    radius: float = DEFAULT_RADIUS,
    depth: float = DEFAULT_DEPTH,
    margin: float | None = None,
    statistic: str = "mean",
    min_points: int = DEFAULT_MIN_POINTS,
    torque: float | None = None,
    model_gj: float | None = None,
    twist_z=None,
) -> ComparisonResult:
    """What changed from campaign A to campaign B, with its significance, and the twist.

    Parameters
    ----------
    a, b : (N, 3) array_like
        The two clouds in the collector frame (m), e.g. each inspection's ``ins.aligned(cloud)``.
        Rear-face or reflective-face clouds alike (a constant offset cancels in B − A).
    reference : Collector or DeviationGrid, optional
        The design the normals and the core grid come from (default: the paper's prototype).
    uncertainty_a, uncertainty_b : CampaignUncertainty, InspectionResult or BestFitPose, optional
        Each campaign's registration and alignment uncertainty (:mod:`.uncertainty`); None: none
        known (the LoD is then the clouds' spread alone).
    spacing : float
        Core-point spacing (m), default 2.5 cm (~111 k core points on the prototype).
    radius, depth : float
        Cylinder radius and half depth (m), default 5 cm each (see :mod:`.m3c2` for why).
    margin : float, optional
        Distance of the outermost core points inside the design's edges (m); default ``radius``.
    statistic : "mean" or "median"
        Location of each cylinder (median: robust to outliers).
    min_points : int
        Fewest points of each cloud in a cylinder for a change there.
    torque : float, optional
        Torque between the ends (N·m): gives GJ = torque / twist rate.
    model_gj : float, optional
        The FE model's GJ (N·m²/rad), reported beside the measured one.
    twist_z : (z0, z1), optional
        Strips of the twist-rate fit (m); default all.

    Returns
    -------
    ComparisonResult

    Raises
    ------
    InputError
        An empty cloud, NaN/inf, no overlap between the clouds (no core point with enough points
        of both), or a cloud that is not in the design's frame (its median distance from the design
        surface over the core points it covers is more than half the depth). A cloud covering only
        part of the other (a re-scan of one bay) is compared where both are.
    """
    t0 = time.perf_counter()
    a = points_array(a, "a")
    b = points_array(b, "b")
    if statistic not in STATISTICS:
        raise InputError("statistic", f"expected one of {STATISTICS}, got {statistic!r}")
    radius = positive(radius, "radius")
    depth = positive(depth, "depth")
    if isinstance(min_points, bool) or not isinstance(min_points, (int, np.integer)) or min_points < 2:
        raise InputError("min_points", f"expected an integer ≥ 2, got {min_points!r}")
    ua = CampaignUncertainty.of(uncertainty_a)
    ub = CampaignUncertainty.of(uncertainty_b)
    grid = CoreGrid.design(reference, spacing=spacing, margin=radius if margin is None else margin)
    core, normals = grid.points_and_normals()
    seconds = {}
    t = time.perf_counter()
    sa = cylinder_statistics(a, core, normals, radius=radius, depth=depth, name="a")
    sb = cylinder_statistics(b, core, normals, radius=radius, depth=depth, name="b")
    seconds["cylinders"] = time.perf_counter() - t
    ok_a, ok_b = sa.count >= min_points, sb.count >= min_points
    _check_frames(sa, sb, ok_a, ok_b, depth)
    loc_a, se_a = sa.location(statistic)
    loc_b, se_b = sb.location(statistic)
    valid = ok_a & ok_b
    change = np.where(valid, loc_b - loc_a, np.nan)
    se = np.where(valid, np.sqrt(se_a**2 + se_b**2), np.nan)
    reg = np.sqrt(ua.normal_variance(core, normals) + ub.normal_variance(core, normals))
    lod = np.where(valid, level_of_detection(se_a, se_b, reg**2, 0.0), np.nan)
    significant = valid & (np.abs(np.nan_to_num(change)) > np.nan_to_num(lod, nan=np.inf))
    t = time.perf_counter()
    twist = fit_twist(grid, change, se, valid, radius=radius, torque=torque, model_gj=model_gj, z_range=twist_z)
    seconds["twist"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t0
    params = {
        "radius_m": radius,
        "depth_m": depth,
        "spacing_m": float(spacing),
        "margin_m": float(radius if margin is None else margin),
        "statistic": statistic,
        "min_points": int(min_points),
    }
    return ComparisonResult(grid, sa, sb, change, se, reg, lod, significant, twist, params, ua, ub, seconds)


def _check_frames(sa, sb, ok_a, ok_b, depth: float) -> None:
    """Refuse clouds without overlap or not in the design's frame (see :func:`compare`)."""
    na, nb = int(ok_a.sum()), int(ok_b.sum())
    if not (ok_a & ok_b).any():
        raise InputError(
            "b",
            f"no overlap: no core point has enough points of both clouds (A covers {na}, B {nb} of "
            f"{ok_a.size} core points); are both clouds in the collector frame of the same design?",
        )
    for name, s, ok in (("a", sa, ok_a), ("b", sb, ok_b)):
        off = float(np.median(s.median[ok]))
        if abs(off) > 0.5 * depth:
            raise InputError(
                name,
                f"lies {1e3 * off:+.1f} mm off the design surface (median along the normal): not aligned to the "
                "design's frame (the collector frame of the reference)",
            )
