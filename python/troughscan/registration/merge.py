"""The registered campaign as one cloud (paper §3.2.1: the merged point cloud the inspection
best-fits), and the collector box it is cropped to.

World frame = the reference scan's frame (``T_world_scan``); metres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._validate import finite_rows
from ..collector.model import Collector
from ..geometry.transforms import apply, in_box
from ..scanner.scan import Scan

#: Height above the floor below which :func:`collector_region` cuts (m).
FLOOR_CLEARANCE = 0.08


def merge_scans(scans: Sequence[Scan], T_world_scan: Sequence[np.ndarray], *, region=None, stride: int = 1):
    """One cloud in the world frame with the scan id of every point.

    Parameters
    ----------
    scans : sequence of Scan
    T_world_scan : sequence of (4, 4)
        Registered poses.
    region : ((3,), (3,)), optional
        World-frame box to keep.
    stride : int
        Keep every ``stride``-th point of each scan.

    Returns
    -------
    points : (N, 3) float64
        World frame (m). Non-finite points are dropped.
    scan : (N,) uint16
        0-based scan index of each point.
    """
    pts, ids = [], []
    for k, (s, T) in enumerate(zip(scans, T_world_scan)):
        p = s.points[:: int(stride)]
        if region is not None:
            p = apply(T, p[in_box(T, p, region[0], region[1])])  # (non-finite points fall out)
        else:
            p = apply(T, p[finite_rows(p)])
        pts.append(p)
        ids.append(np.full(p.shape[0], k, dtype=np.uint16))
    return np.concatenate(pts), np.concatenate(ids)


def collector_region(collector: Collector | dict, margin: float = 0.1):
    """World-frame box ``(lo, hi)`` around the collector structure (m), with ``margin``: the
    paper's overlap statistics and merged cloud are of the trough.

    ``collector`` is a :class:`~troughscan.collector.model.Collector`, or (for one more release)
    its dict form, e.g. a campaign's ``collector`` entry. The floor is cut off (8 cm above it):
    the lowest rib edges come within ~15 cm of the floor, inside the inspection's ±20 cm gate,
    and floor points would pull the best-fit.
    """
    c = collector if isinstance(collector, Collector) else Collector.from_dict(collector)
    (x0, y0), (x1, y1) = c.structure_extent()
    half = 0.5 * c.length
    y_lo = max(y0 - margin, -c.vertex_height + FLOOR_CLEARANCE)
    return (np.array([x0 - margin, y_lo, -half - margin]), np.array([x1 + margin, y1 + margin, half + margin]))
