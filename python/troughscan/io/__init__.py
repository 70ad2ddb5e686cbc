"""Reading and writing the files people have: PLY (and later E57, LAS/LAZ, XYZ, FE meshes)."""

from .ply import read_mesh_ply, read_points_ply, write_mesh_ply, write_points_ply

__all__ = ["read_mesh_ply", "read_points_ply", "write_mesh_ply", "write_points_ply"]
