"""The registered campaign as one cloud (paper §3.2.1: the merged point cloud the inspection
best-fits), and the collector box it is cropped to.

World frame = the reference scan's frame (``T_world_scan``); metres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validate import finite_rows
from ..collector.model import Collector
from ..errors import InputError
from ..geometry.transforms import apply, in_box
from ..scanner.scan import Scan

#: Height above the floor below which :func:`collector_region` cuts (m).
FLOOR_CLEARANCE = 0.08


def kept_indices(scans: Sequence[Scan], T_world_scan: Sequence[np.ndarray], *, region=None, stride: int = 1) -> list:
    """Which points of each scan :func:`merge_scans` keeps: per scan the indices (into
    ``scan.points[::stride]``, increasing) of its finite points inside ``region`` (all finite points
    without one). Scan by scan: one scan's points in hand at a time (e.g. read back from a ScanStore)."""
    stride = int(stride)
    keep = []
    for s, T in zip(scans, T_world_scan):
        p = s.points[::stride]
        mask = region_mask(region, T, p) if region is not None else finite_rows(p)  # (non-finite points fall out)
        keep.append(np.flatnonzero(mask).astype(np.int32 if p.shape[0] < 2**31 else np.int64))
        del s, p, mask
    return keep


def merge_scans(scans: Sequence[Scan], T_world_scan: Sequence[np.ndarray], *, region=None, stride: int = 1, kept=None):
    """One cloud in the world frame with the scan id of every point.

    Parameters
    ----------
    scans : sequence of Scan
    T_world_scan : sequence of (4, 4)
        Registered poses.
    region : ((3,), (3,)) or CollectorBox, optional
        What to keep: a world-frame box ``(lo, hi)``, or an oriented box with a ``mask(points,
        T_cloud_points)`` method such as :class:`troughscan.alignment.CollectorBox` (a box in the
        collector frame and its pose in the world frame; see :func:`region_mask`).
    stride : int
        Keep every ``stride``-th point of each scan.
    kept : list of (n_k,) int arrays, optional
        :func:`kept_indices` of the same scans, poses, ``region`` and ``stride``, when the caller
        has them already (e.g. to pick the same points' ground truth); else computed here.

    Returns
    -------
    points : (N, 3) float64
        World frame (m). Non-finite points are dropped.
    scan : (N,) uint16
        0-based scan index of each point.
    """
    # Two passes, scan by scan (one scan's points in hand at a time, e.g. read back from a ScanStore):
    # which points are kept, then each scan's kept points mapped straight into the preallocated cloud.
    stride = int(stride)
    if kept is None:
        keep = kept_indices(scans, T_world_scan, region=region, stride=stride)
    else:
        keep = list(kept)
        if len(keep) != len(scans):
            raise InputError("kept", f"{len(keep)} index arrays for {len(scans)} scans")
    n = sum(int(i.size) for i in keep)
    points = np.empty((n, 3), dtype=np.float64)
    scan = np.empty(n, dtype=np.uint16)
    start = 0
    for k, (s, T) in enumerate(zip(scans, T_world_scan)):
        idx, stop = keep[k], start + int(keep[k].size)
        points[start:stop] = apply(T, s.points[::stride][idx])
        scan[start:stop] = k
        keep[k], start = None, stop
        del s
    return points, scan


def region_mask(region, T_world_points: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: which ``points`` (mapped to the world frame by ``T_world_points``) lie in
    ``region`` — a world-frame axis-aligned box ``(lo, hi)`` (m), or an oriented box that answers
    ``region.mask(points, T_world_points)`` itself (:class:`troughscan.alignment.CollectorBox`).
    Non-finite points are outside."""
    if hasattr(region, "mask"):
        return region.mask(points, T_world_points)
    lo, hi = region
    return in_box(T_world_points, points, lo, hi)


def collector_bounds(extent_lo, extent_hi, margin: float = 0.1, floor_y: float | None = None):
    """The collector box ``(lo, hi)`` (collector frame, m) around a structure's extent
    ``extent_lo ≤ p ≤ extent_hi`` grown by ``margin`` on every side, and cut
    :data:`FLOOR_CLEARANCE` above the floor when its height ``floor_y`` is known: the one rule
    behind :func:`collector_region` and :class:`troughscan.alignment.CollectorBox`."""
    lo = np.asarray(extent_lo, dtype=np.float64).reshape(3) - margin
    hi = np.asarray(extent_hi, dtype=np.float64).reshape(3) + margin
    if floor_y is not None:
        lo[1] = max(lo[1], float(floor_y) + FLOOR_CLEARANCE)
    return lo, hi


def collector_region(collector: Collector | dict, margin: float = 0.1):
    """World-frame box ``(lo, hi)`` around the collector structure (m), with ``margin``: the
    paper's overlap statistics and merged cloud are of the trough. (World = collector frame, as in
    a simulated campaign; for any other frame use :class:`troughscan.alignment.CollectorBox`.)

    ``collector`` is a :class:`~troughscan.collector.model.Collector`, or (for one more release)
    its dict form, e.g. a campaign's ``collector`` entry. The floor is cut off (8 cm above it):
    the lowest rib edges come within ~15 cm of the floor, inside the inspection's ±20 cm gate,
    and floor points would pull the best-fit.
    """
    c = collector if isinstance(collector, Collector) else Collector.from_dict(collector)
    (x0, y0), (x1, y1) = c.structure_extent()
    half = 0.5 * c.length
    return collector_bounds([x0, y0, -half], [x1, y1, half], margin, floor_y=-c.vertex_height)
