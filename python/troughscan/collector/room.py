"""The room the collector stands in: a box (floor, four walls, ceiling) and a few box features
(pillars, a cabinet) that give registration something to lock onto along z.

Collector frame (x optical axis, y up, z along the collector), metres. The floor is the plane
``y = −vertex_height``; a feature is ``(x_min, x_max, z_min, z_max, height above the floor)``,
clipped to the ceiling (a box that reaches it is a pillar). Room normals point into the room (into
the air): the box is meshed inward, the features outward. Parts: FLOOR for the floor, WALL for
walls, ceiling and features.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError
from ..geometry.parts import Part
from .meshing import tiled_box

if TYPE_CHECKING:
    from .model import Collector

#: Default edge length of the room's tiles (m).
DEFAULT_ROOM_TILE = 1.0

# (x_min, x_max, z_min, z_max, height above the floor), metres. Two floor-to-ceiling pillars and a
# cabinet behind the scanner stations, placed asymmetrically in z so that the room fixes z.
DEFAULT_FEATURES = (
    (-8.4, -8.0, -7.2, -6.8, 100.0),
    (-8.4, -8.0, 2.8, 3.2, 100.0),
    (-8.0, -7.2, 5.0, 6.2, 1.2),
)


def room_mesh(collector: Collector, tile: float):
    """Vertices, triangles and labels of the room box (inward) and its features (outward)."""
    y_floor = -collector.vertex_height
    y_ceil = collector.ceiling_height - collector.vertex_height
    lo = np.array([collector.room_x[0], y_floor, collector.room_z[0]])
    hi = np.array([collector.room_x[1], y_ceil, collector.room_z[1]])
    V, T, is_floor = tiled_box(lo, hi, tile, inward=True, skip=())
    parts = [np.where(is_floor, int(Part.FLOOR), int(Part.WALL)).astype(np.uint8)]
    verts, tris, n = [V], [T], V.shape[0]
    for x0, x1, z0, z1, height in collector.room_features:
        top = min(y_floor + height, y_ceil)
        skip = ("y-",) if top < y_ceil else ("y-", "y+")
        FV, FT, _ = tiled_box(np.array([x0, y_floor, z0]), np.array([x1, top, z1]), tile, inward=False, skip=skip)
        verts.append(FV)
        tris.append(FT + n)
        parts.append(np.full(FT.shape[0], int(Part.WALL), dtype=np.uint8))
        n += FV.shape[0]
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(parts)


def check_room(collector: Collector) -> None:
    """Raise :class:`InputError` unless the room holds the structure and its features clear it."""
    (x_min, y_min), (x_max, y_max) = collector.structure_extent()
    half_l = 0.5 * collector.length
    if y_min <= -collector.vertex_height:
        raise InputError(
            "vertex_height",
            f"the structure reaches y = {y_min:.4f} m, below the floor at y = {-collector.vertex_height} m",
        )
    if y_max >= collector.ceiling_height - collector.vertex_height:
        raise InputError(
            "ceiling_height",
            f"the structure reaches {y_max + collector.vertex_height:.4f} m above the floor, above the ceiling",
        )
    if not (collector.room_x[0] < x_min and x_max < collector.room_x[1]):
        raise InputError(
            "room_x", f"the room {collector.room_x} must contain the structure, x from {x_min:.4f} to {x_max:.4f} m"
        )
    if not (collector.room_z[0] < -half_l and half_l < collector.room_z[1]):
        raise InputError(
            "room_z", f"the room {collector.room_z} must contain the shell, z from {-half_l} to {half_l} m"
        )
    for i, (x0, x1, z0, z1, _) in enumerate(collector.room_features):
        if not (
            collector.room_x[0] <= x0
            and x1 <= collector.room_x[1]
            and collector.room_z[0] <= z0
            and z1 <= collector.room_z[1]
        ):
            raise InputError("room_features", f"feature {i} lies outside the room")
        if x0 < x_max and x1 > x_min and z0 < half_l and z1 > -half_l:
            raise InputError("room_features", f"feature {i} intersects the collector")


def feature_boxes(values: Any) -> tuple:
    """``values`` as a tuple of ``(x_min, x_max, z_min, z_max, height)`` float boxes (m), checked."""
    out = []
    try:
        items = list(values)
    except TypeError:
        raise InputError("room_features", f"expected a sequence of boxes, got {values!r}") from None
    for i, item in enumerate(items):
        try:
            x0, x1, z0, z1, height = (float(v) for v in item)
        except (TypeError, ValueError):
            raise InputError(
                "room_features", f"feature {i}: expected (x_min, x_max, z_min, z_max, height), got {item!r}"
            ) from None
        if not all(map(math.isfinite, (x0, x1, z0, z1, height))) or not (x0 < x1 and z0 < z1 and height > 0):
            raise InputError(
                "room_features", f"feature {i}: need finite x_min < x_max, z_min < z_max, height > 0, got {item!r}"
            )
        out.append((x0, x1, z0, z1, height))
    return tuple(out)
