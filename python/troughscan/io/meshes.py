"""Reference meshes in and out: :func:`read_mesh` (FE models, deformed by their displacement) and
:func:`write_mesh`.

The deformed reference is ``X + scale · U`` (``X`` node coordinates, ``U`` nodal displacement, both
in the file's unit), then converted to metres: the paper compared the scans with the FE-deformed
shape, and an exaggerated ``scale`` makes a deformation visible.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._validate import finite
from ..errors import FileFormatError, InputError
from ..geometry.parts import Part
from ._atomic import atomic_path
from .displacements import nodal_displacement
from .fe import FEModel, read_fe
from .units import resolve_mesh_units

#: Extensions :func:`write_mesh` writes (PLY through plyfile, Abaqus by troughscan, the others through meshio).
MESH_WRITE_FORMATS = {
    ".ply": "ply",
    ".inp": "inp",
    ".stl": "stl",
    ".obj": "obj",
    ".vtu": "vtu",
    ".vtk": "vtk",
    ".off": "off",
}


def read_mesh(path, displacement=None, scale: float = 1.0, units=None, *, part=Part.REFLECTIVE, solids: str = "skin"):
    """Read a reference mesh, optionally deformed by a nodal displacement field.

    Parameters
    ----------
    path : path-like
        STL, OBJ, OFF, PLY, Abaqus ``.inp``, VTK/VTU or another meshio format. Shells and quads are
        triangulated (quadratic ones through their mid-side nodes), solids skinned, beams ignored
        (see :mod:`troughscan.io.fe` and :mod:`troughscan.io.displacements`).
    displacement : None, str, path-like, Displacement or (N, 3) array
        None: undeformed. A str naming a point-data field of the mesh (VTU, e.g. ``"U"``), or a path
        to a CSV/report of node label + ux uy uz (Abaqus: node labels; other formats: point indices,
        0-based if the smallest is 0, else 1-based), or one row per node. Same unit as the mesh.
    scale : float
        Factor on the displacement (1 = the FE result; 0 = undeformed).
    units : {"m", "mm", "cm", "um", "in", "ft"} or None
        Unit of the file. None: metres, unless the extent exceeds 200 units, in which case the mesh
        is taken to be in millimetres and converted (with a
        :class:`~troughscan.io.units.UnitsWarning`).
    part : Part
        Label of the triangles not otherwise labelled (``part`` cell data, ``RIB`` element sets).
    solids : {"skin", "ignore"}

    Returns
    -------
    TriangleMesh
        Vertices in metres (only the nodes the surface uses), triangles, parts.
    """
    model = read_fe(path, part=part, solids=solids)
    return fe_to_mesh(model, displacement=displacement, scale=scale, units=units)


def fe_to_mesh(model: FEModel, displacement=None, scale: float = 1.0, units=None):
    """Deform an :class:`FEModel` (``X + scale · U``), convert it to metres and keep its used nodes."""
    from ..geometry.mesh import TriangleMesh

    scale = finite(scale, "scale")
    nodes = model.nodes
    if displacement is not None:
        nodes = nodes + scale * nodal_displacement(model, displacement)
    used, inverse = np.unique(model.triangles.ravel(), return_inverse=True)
    verts = nodes[used]
    factor = resolve_mesh_units(model.path, verts, units)
    if not np.isfinite(verts).all():
        raise FileFormatError(model.path, "node coordinates contain NaN or inf")
    return TriangleMesh(verts * factor if factor != 1.0 else verts, inverse.reshape(-1, 3), model.parts)


def write_mesh(path, mesh, *, inputs=()) -> None:
    """Write a :class:`~troughscan.mesh.TriangleMesh` (metres) atomically.

    PLY keeps float64 vertices and the per-face ``part``; VTU/VTK keep float64 and ``part`` as cell
    data; Abaqus ``.inp`` keeps float64 (``repr``) and the parts as element sets; STL is float32 (not
    exact) and OBJ/OFF are text without parts.
    """
    ext = Path(path).suffix.lower()
    if ext not in MESH_WRITE_FORMATS:
        raise FileFormatError(
            path, f"unknown mesh extension {ext or '(none)'!r}; writable: {' '.join(sorted(MESH_WRITE_FORMATS))}"
        )
    if ext == ".ply":
        from .ply import write_mesh_ply

        write_mesh_ply(path, mesh, inputs=inputs)
        return
    if ext == ".inp":
        from .abaqus import write_inp

        write_inp(path, mesh, inputs=inputs)
        return
    import meshio

    cell_data = {"part": [mesh.parts.astype(np.int32)]} if ext in (".vtu", ".vtk") else {}
    m = meshio.Mesh(mesh.vertices, [("triangle", mesh.triangles)], cell_data=cell_data)
    with atomic_path(path, inputs=inputs) as tmp:
        kwargs = {"binary": True} if ext == ".stl" else {}
        try:
            meshio.write(str(tmp), m, file_format=MESH_WRITE_FORMATS[ext], **kwargs)
        except TypeError:
            raise InputError("mesh", f"cannot be written as {ext}") from None
