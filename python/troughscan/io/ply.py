"""PLY point clouds and meshes (binary little-endian by default) through the ``plyfile`` library."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from ..errors import FileFormatError
from ._atomic import atomic_path


def write_points_ply(path, points: np.ndarray, properties: dict | None = None, *, binary: bool = True,
                     comments=()) -> None:
    """Write ``(N, 3)`` float64 points and per-point properties (name → (N,) array) atomically."""
    points = np.asarray(points, dtype=np.float64)
    properties = properties or {}
    fields = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    for name, arr in properties.items():
        arr = np.asarray(arr)
        if arr.shape != (points.shape[0],):
            raise ValueError(f"property {name!r}: expected shape ({points.shape[0]},), got {arr.shape}")
        fields.append((name, arr.dtype.str.lstrip("<>|=")))
    data = np.empty(points.shape[0], dtype=fields)
    data["x"], data["y"], data["z"] = points[:, 0], points[:, 1], points[:, 2]
    for name, arr in properties.items():
        data[name] = arr
    el = PlyElement.describe(data, "vertex")
    with atomic_path(path) as tmp:
        PlyData([el], text=not binary, comments=list(comments)).write(str(tmp))


def read_points_ply(path) -> tuple[np.ndarray, dict]:
    """Read the ``vertex`` element of a PLY: ``(N, 3)`` float64 points and the other properties."""
    ply = _read(path)
    if "vertex" not in ply:
        raise FileFormatError(path, "no 'vertex' element")
    v = ply["vertex"].data
    names = v.dtype.names or ()
    for c in "xyz":
        if c not in names:
            raise FileFormatError(path, f"vertex element lacks property {c!r}")
    pts = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in "xyz"])
    props = {n: np.asarray(v[n]) for n in names if n not in ("x", "y", "z")}
    return pts, props


def write_mesh_ply(path, mesh) -> None:
    """Write a :class:`~troughscan.mesh.TriangleMesh` (float64 vertices, face ``part``) atomically."""
    verts = np.empty(mesh.vertices.shape[0], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    verts["x"], verts["y"], verts["z"] = mesh.vertices.T
    faces = np.empty(mesh.triangles.shape[0], dtype=[("vertex_indices", "i4", (3,)), ("part", "u1")])
    faces["vertex_indices"] = mesh.triangles.astype(np.int32)
    faces["part"] = mesh.parts
    with atomic_path(path) as tmp:
        PlyData([PlyElement.describe(verts, "vertex"), PlyElement.describe(faces, "face")]).write(str(tmp))


def read_mesh_ply(path):
    """Read a triangle PLY into a :class:`~troughscan.mesh.TriangleMesh` (polygons fan-triangulated)."""
    from ..mesh import TriangleMesh

    ply = _read(path)
    if "vertex" not in ply or "face" not in ply:
        raise FileFormatError(path, "a mesh PLY needs 'vertex' and 'face' elements")
    v = ply["vertex"].data
    pts = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in "xyz"])
    f = ply["face"].data
    key = "vertex_indices" if "vertex_indices" in f.dtype.names else "vertex_index"
    if key not in f.dtype.names:
        raise FileFormatError(path, "face element lacks 'vertex_indices'")
    tris, parts = [], []
    has_part = "part" in f.dtype.names
    for i, poly in enumerate(f[key]):
        poly = np.asarray(poly, dtype=np.int64)
        if poly.size < 3:
            raise FileFormatError(path, f"face {i} has fewer than 3 vertices")
        for k in range(1, poly.size - 1):
            tris.append((poly[0], poly[k], poly[k + 1]))
            parts.append(f["part"][i] if has_part else 0)
    return TriangleMesh(pts, np.asarray(tris, dtype=np.int64), np.asarray(parts, dtype=np.uint8))


def _read(path) -> PlyData:
    path = Path(path)
    if not path.exists():
        raise FileFormatError(path, "file does not exist")
    try:
        return PlyData.read(str(path))
    except Exception as exc:
        raise FileFormatError(path, f"not a readable PLY file ({type(exc).__name__}: {exc})") from None
