"""Geometry shared by every stage: rigid transforms (the one SE(3) home), triangle meshes and
their index (ray casting, closest points), the KD-tree, and the part labels of a scene.

Frames and units: 4×4 float64 homogeneous matrices ``T_<to>_<from>``, metres and radians.
"""

from .kdtree import KdTree
from .mesh import ClosestPoints, Feature, MeshIndex, RayHits, TriangleMesh
from .parts import Part

__all__ = ["ClosestPoints", "Feature", "KdTree", "MeshIndex", "Part", "RayHits", "TriangleMesh"]
