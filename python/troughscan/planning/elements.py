"""The surface elements a plan reasons about: the triangles of the scene meshed coarsely.

The planner's scene is :meth:`Collector.mesh` at the element size (default 10 cm): the same
collector and room the simulator casts against, tessellated more coarsely (the chordal error of a
10 cm chord on the rear face is below 1 mm, far below anything visibility depends on). Each
triangle that can return the beam (a material of non-zero reflectance: rear face, ribs, floor,
walls; not the mirror) is one element: its centre (the centroid), unit normal (pointing into the
air: the structure's outward, the room's inward), area and part. The rear face's elements carry the
coverage goal; ribs and room count for the registration constraint and the merged noise.

Frame: collector/world (x optical axis, y up, z along; metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.mesh import TriangleMesh
from ..geometry.parts import Part
from ..scanner.instrument import Scanner


@dataclass(frozen=True)
class SurfaceElements:
    """Elements of the scene (one per returning triangle).

    Attributes
    ----------
    triangle : (E,) int64
        The scene triangle of each element.
    centre : (E, 3) float64
        Centroid (m, world frame).
    normal : (E, 3) float64
        Unit normal, into the air.
    area : (E,) float64
        m².
    part : (E,) uint8
        :class:`~troughscan.geometry.parts.Part` label.
    corners : (E, 3, 3) float64
        The triangle's vertices (m, world frame), for maps.
    """

    triangle: np.ndarray
    centre: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    part: np.ndarray
    corners: np.ndarray

    @classmethod
    def from_scene(cls, scene: TriangleMesh, scanner: Scanner) -> SurfaceElements:
        """The elements of ``scene``: every triangle whose material in ``scanner`` returns the beam
        (non-degenerate)."""
        returning = np.array([scanner.materials[Part(int(p))].reflectance > 0 for p in range(len(Part))])
        area = scene.areas()
        keep = np.flatnonzero(returning[scene.parts] & (area > 0))
        tri = scene.triangles[keep]
        centre = scene.vertices[tri].mean(axis=1)
        normal = scene.face_normals()[keep]
        return cls(keep.astype(np.int64), centre, normal, area[keep], scene.parts[keep].copy(), scene.vertices[tri])

    def __len__(self) -> int:
        return int(self.triangle.shape[0])

    @property
    def rear(self) -> np.ndarray:
        """``(E,)`` bool: the element lies on the rear face (the coverage goal's surface)."""
        return self.part == int(Part.REAR)

    @property
    def rear_area(self) -> float:
        """Area of the rear face (m²)."""
        return float(self.area[self.rear].sum())
