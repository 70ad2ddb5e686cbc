"""Candidate stations: where a scanner may stand, before the selection picks some.

Either a grid on the floor of the room (spacing, heights above the floor: a tripod's 1.6 m and a
scaffold's 3.6 m, the paper's two) or a user's list of scanner centres. A candidate is dropped when
it lies inside an obstacle or too close to one: the scene mesh (collector, walls, pillars, the
cabinet) is the obstacle map. Inside is told by four horizontal rays: every surface of the scene
is closed and its normals point into the air, so a ray leaving a solid (or the room, from outside)
meets the back of a triangle first (normal along the ray), and a ray that meets nothing has left
the room. Scanner pose: upright and level (:func:`~troughscan.scanner.campaign.level_pose`, heading
0; the scan is 360° so the heading changes nothing the plan sees).

Frame: collector/world (x optical axis, y up, z along; metres). Height: scanner centre above the
floor ``y = −vertex_height``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import points_array, positive
from ..collector.model import Collector
from ..errors import InputError
from ..geometry.mesh import MeshIndex

#: The paper's scanner heights above the floor (m): tripod (lower stations) and scaffold (upper).
PAPER_HEIGHTS = (1.6, 3.6)
#: Default spacing of the floor grid (m).
GRID_SPACING = 1.0
#: Default clearance between a scanner centre and any surface of the scene (m): a tripod's or a
#: scaffold's footprint and a person beside it.
CLEARANCE = 0.5

_HORIZONTAL = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True)
class Candidates:
    """Candidate scanner centres.

    Attributes
    ----------
    origin : (K, 3) float64
        Scanner centres (m, world frame).
    height : (K,) float64
        Above the floor (m).
    """

    origin: np.ndarray
    height: np.ndarray

    def __len__(self) -> int:
        return int(self.origin.shape[0])

    def subset(self, keep) -> Candidates:
        keep = np.asarray(keep)
        return Candidates(self.origin[keep], self.height[keep])


def floor_grid(
    collector: Collector,
    index: MeshIndex,
    *,
    spacing: float = GRID_SPACING,
    heights=PAPER_HEIGHTS,
    clearance: float = CLEARANCE,
) -> Candidates:
    """Candidates on a square floor grid of ``spacing`` (m) over the room, at each of ``heights``
    (m above the floor), clear of the scene ``index`` by ``clearance`` (m)."""
    spacing = positive(spacing, "spacing")
    hs = _heights(heights, collector)
    margin = positive(clearance, "clearance", allow_zero=True)
    xs = _axis(collector.room_x, spacing, margin)
    zs = _axis(collector.room_z, spacing, margin)
    if xs.size * zs.size * len(hs) > 200_000:
        raise InputError("spacing", f"{spacing} m makes {xs.size * zs.size * len(hs)} candidates (limit 200000)")
    X, Z, H = np.meshgrid(xs, zs, hs, indexing="ij")
    origin = np.column_stack([X.ravel(), H.ravel() - collector.vertex_height, Z.ravel()])
    return clear_of_obstacles(Candidates(origin, H.ravel().copy()), index, clearance)


def from_positions(collector: Collector, positions, index: MeshIndex, *, clearance: float = CLEARANCE) -> Candidates:
    """Candidates at the user's scanner centres ``positions`` ((K, 3), m, world frame), those inside
    or within ``clearance`` (m) of an obstacle dropped."""
    P = points_array(positions, "candidates")
    return clear_of_obstacles(Candidates(P, P[:, 1] + collector.vertex_height), index, clearance)


def clear_of_obstacles(candidates: Candidates, index: MeshIndex, clearance: float) -> Candidates:
    """The candidates outside every solid of the scene and at least ``clearance`` (m) from it."""
    clearance = positive(clearance, "clearance", allow_zero=True)
    K = len(candidates)
    if K == 0:
        return candidates
    origins = np.repeat(candidates.origin, len(_HORIZONTAL), axis=0)
    dirs = np.tile(_HORIZONTAL, (K, 1))
    hits = index.cast_rays(origins, dirs)
    facing = np.einsum("ij,ij->i", hits.normal, dirs)
    inside = (~hits.hit | (facing > 0)).reshape(K, -1).any(axis=1)
    keep = ~inside
    if clearance > 0 and keep.any():
        near = index.closest_points(candidates.origin[keep], max_distance=clearance).found
        keep[np.flatnonzero(keep)[near]] = False
    return candidates.subset(keep)


def _heights(heights, collector: Collector) -> np.ndarray:
    try:
        hs = np.asarray([float(h) for h in np.atleast_1d(heights)], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("heights", f"expected heights above the floor in metres, got {heights!r}") from None
    room = collector.ceiling_height
    if hs.size == 0 or not np.isfinite(hs).all() or (hs <= 0).any() or (hs >= room).any():
        raise InputError("heights", f"each must lie between the floor and the ceiling, (0, {room}) m; got {heights!r}")
    return hs


def _axis(span, spacing: float, margin: float) -> np.ndarray:
    lo, hi = float(span[0]) + margin, float(span[1]) - margin
    n = int(np.floor((hi - lo) / spacing + 1e-9))
    centre = 0.5 * (lo + hi)
    return centre + spacing * (np.arange(n + 1) - 0.5 * n)
