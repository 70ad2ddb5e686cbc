"""Finite-element reference meshes: the surface of an FE model as triangles.

:func:`read_fe` reads a model (Abaqus ``.inp`` with :mod:`troughscan.io.abaqus`; VTK/VTU, STL, OBJ,
OFF, Gmsh and the other meshio formats with meshio; PLY with plyfile) and reduces it to triangles:

- **shell/membrane/surface elements** are triangulated: triangles as they are, quads split along
  the shorter diagonal, and quadratic elements through their mid-side nodes (6-node triangles into
  4, 8-node quads into 6, 9-node quads into 8 triangles) so a curved shell stays curved;
- **solid elements** (tetra, hexa, wedge, pyramid, linear or quadratic) are **skinned**: faces that
  belong to one solid only form the outer surface, oriented outward (``solids="ignore"`` drops them);
- **line elements** (beams, trusses, pipes) and point/other elements are **ignored** and counted in
  :attr:`FEModel.ignored`.

Per-triangle :class:`~troughscan.parts.Part` labels come from a cell-data array ``part`` (what
:func:`~troughscan.io.meshes.write_mesh` writes), from Abaqus element sets named like a part
(``REAR``, ``RIB``, …: what :func:`~troughscan.io.abaqus.write_inp` writes) or else from element sets
whose name contains ``RIB`` (→ ``Part.RIB``); all other triangles get the ``part`` argument
(default ``REFLECTIVE``).

Nodal displacements of a model are read and mapped in :mod:`troughscan.io.displacements`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError
from ..geometry.parts import Part
from ._common import check_readable

#: Extensions read by meshio (besides .inp, read by troughscan.io.abaqus, and .ply, by plyfile).
MESHIO_EXTENSIONS = (
    ".vtu",
    ".vtk",
    ".stl",
    ".obj",
    ".off",
    ".msh",
    ".mesh",
    ".xdmf",
    ".med",
    ".bdf",
    ".nas",
    ".dat",
    ".f3grid",
    ".su2",
    ".ugrid",
)
SURFACE_CELLS = ("triangle", "triangle6", "quad", "quad8", "quad9", "polygon")
SOLID_CELLS = ("tetra", "tetra10", "hexahedron", "hexahedron20", "wedge", "wedge15", "pyramid")

# local triangulations of surface cells (VTK node order)
_SPLIT = {
    "triangle": [(0, 1, 2)],
    "triangle6": [(0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)],
    "quad8": [(0, 4, 7), (1, 5, 4), (2, 6, 5), (3, 7, 6), (4, 5, 6), (4, 6, 7)],
    "quad9": [(0, 4, 8), (0, 8, 7), (4, 1, 5), (4, 5, 8), (8, 5, 2), (8, 2, 6), (7, 8, 6), (7, 6, 3)],
}
# corner faces and (for quadratic types) the mid-edge node order of each solid (VTK)
_SOLID_FACES = {
    "tetra": [(0, 1, 2), (0, 1, 3), (1, 2, 3), (0, 2, 3)],
    "hexahedron": [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)],
    "wedge": [(0, 1, 2), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5)],
    "pyramid": [(0, 1, 2, 3), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)],
}
_QUADRATIC = {
    "tetra10": ("tetra", [(0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3)]),
    "hexahedron20": (
        "hexahedron",
        [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)],
    ),
    "wedge15": ("wedge", [(0, 1), (1, 2), (2, 0), (3, 4), (4, 5), (5, 3), (0, 3), (1, 4), (2, 5)]),
}
_NODE_ID_FIELDS = ("node_id", "nodeid", "node_ids", "globalnodeid", "global_node_id", "node_label", "nodelabel")


@dataclass
class FEModel:
    """The surface of a finite-element model, before displacement and unit conversion.

    Attributes
    ----------
    nodes : (N, 3) float64
        Node coordinates in the file's unit (all nodes, also those of ignored elements).
    triangles : (M, 3) int64
        Surface triangles (indices into ``nodes``).
    parts : (M,) uint8
        :class:`~troughscan.parts.Part` label of each triangle.
    node_ids : (N,) int64 or None
        Node labels (Abaqus labels, or a VTU node-id array); None when the format has none.
    node_instance : (N,) object or None
        Abaqus instance name of each node (``""`` for flat models).
    point_data : dict
        Name → ``(N, k)`` nodal fields of the file (VTU/VTK).
    ignored : dict
        Cell type → number of elements ignored (beams, points, unknown types; solids with
        ``solids="ignore"``).
    skinned : dict
        Solid cell type → number of its elements that were skinned.
    path : str
    """

    nodes: np.ndarray
    triangles: np.ndarray
    parts: np.ndarray
    node_ids: np.ndarray | None = None
    node_instance: np.ndarray | None = None
    point_data: dict = field(default_factory=dict)
    ignored: dict = field(default_factory=dict)
    skinned: dict = field(default_factory=dict)
    path: str = ""


def mesh_format(path) -> str:
    """``"inp"``, ``"ply"`` or ``"meshio"`` from the extension, or :class:`FileFormatError`."""
    ext = Path(path).suffix.lower()
    if ext == ".inp":
        return "inp"
    if ext == ".ply":
        return "ply"
    if ext in MESHIO_EXTENSIONS:
        return "meshio"
    raise FileFormatError(
        path, f"unknown mesh extension {ext or '(none)'!r}; known: .inp .ply {' '.join(MESHIO_EXTENSIONS)}"
    )


def read_fe(path, *, part=Part.REFLECTIVE, solids: str = "skin") -> FEModel:
    """Read a mesh file and reduce it to surface triangles (see the module docstring).

    Parameters
    ----------
    path : path-like
        ``.inp``, ``.ply`` or a meshio format (``.vtu``, ``.vtk``, ``.stl``, ``.obj``, …).
    part : Part
        Label of triangles not in a ``RIB`` set and without a ``part`` cell array.
    solids : {"skin", "ignore"}
        What to do with solid elements.

    Raises
    ------
    FileFormatError
        Unknown extension, unreadable file, or no surface left (e.g. a beam-only model).
    """
    if solids not in ("skin", "ignore"):
        raise InputError("solids", f"expected 'skin' or 'ignore', got {solids!r}")
    part = int(Part(part))
    fmt = mesh_format(path)
    path = check_readable(path)
    if fmt == "ply":
        from .ply import read_mesh_ply

        m = read_mesh_ply(path)
        return FEModel(m.vertices, m.triangles, m.parts, path=str(path))
    if fmt == "inp":
        from .abaqus import read_inp

        inp = read_inp(path)
        blocks = [(cell, conn) for _, cell, conn, _, _ in inp.blocks]
        labels = [(inst, int(lab)) for _, _, _, block_labels, inst in inp.blocks for lab in block_labels]
        elem_part = np.full(len(labels), part, dtype=np.uint8)
        for value, members in _part_members(inp.elsets).items():
            elem_part[np.fromiter((key in members for key in labels), bool, count=len(labels))] = value
        model = _surface(path, inp.nodes, blocks, elem_part, solids)
        model.node_ids = inp.node_labels
        model.node_instance = inp.node_instance
        return model
    if path.suffix.lower() in (".obj", ".off"):
        from .obj_off import read_obj, read_off

        points, blocks = (read_obj if path.suffix.lower() == ".obj" else read_off)(path)
        elem_part = np.full(sum(conn.shape[0] for _, conn in blocks), part, dtype=np.uint8)
        return _surface(path, points, blocks, elem_part, solids)
    return _read_meshio(path, part, solids)


def _part_members(elsets) -> dict:
    """Part label → element keys of the element sets that name it: a set named exactly like a
    :class:`~troughscan.geometry.parts.Part` (what :func:`~troughscan.io.abaqus.write_inp` writes)
    gets that part; any other set whose name contains ``RIB`` is a rib."""
    out: dict[int, set] = {}
    names = {p.name: int(p) for p in Part}
    for name, members in elsets.items():
        upper = name.upper()
        value = names.get(upper, int(Part.RIB) if "RIB" in upper else None)
        if value is not None:
            out.setdefault(value, set()).update(members)
    return out


def _read_meshio(path, part: int, solids: str) -> FEModel:
    try:
        import meshio
    except ImportError as exc:  # pragma: no cover - dependency missing
        raise ImportError("FE meshes need the 'meshio' package (pip install meshio)") from exc
    import contextlib
    import io

    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            m = meshio.read(str(path))
    except (Exception, SystemExit) as exc:  # meshio calls sys.exit(1) when no reader succeeds
        detail = " ".join(said.getvalue().split()) or f"{type(exc).__name__}: {exc}"
        raise FileFormatError(path, f"not a readable mesh ({detail})") from None
    pts = np.asarray(m.points, dtype=np.float64)
    if pts.size == 0:
        raise FileFormatError(path, "mesh has no points")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise FileFormatError(path, f"points have shape {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(pts.shape[0])])
    blocks = [(c.type, np.asarray(c.data, dtype=np.int64)) for c in m.cells]
    sizes = [b[1].shape[0] for b in blocks]
    elem_part = np.full(sum(sizes), part, dtype=np.uint8)
    starts = np.cumsum([0] + sizes[:-1]) if sizes else np.zeros(0, int)
    for name, per_block in (m.cell_sets or {}).items():
        if "RIB" in name.upper():
            for b, idx in enumerate(per_block):
                if idx is not None and len(idx):
                    elem_part[starts[b] + np.asarray(idx, dtype=np.int64)] = int(Part.RIB)
    if "part" in (m.cell_data or {}):
        for b, arr in enumerate(m.cell_data["part"]):
            elem_part[starts[b] : starts[b] + sizes[b]] = np.asarray(arr).astype(np.uint8).ravel()
    model = _surface(path, pts, blocks, elem_part, solids)
    model.point_data = {k: np.asarray(v) for k, v in (m.point_data or {}).items()}
    for k, v in model.point_data.items():
        if k.lower() in _NODE_ID_FIELDS and v.ndim == 1 and np.all(np.mod(v, 1) == 0):
            model.node_ids = v.astype(np.int64)
            break
    return model


def _surface(path, nodes, blocks, elem_part, solids) -> FEModel:
    """Triangulate surface cells, skin solids, count the rest."""
    tris, owners, ignored, skinned = [], [], {}, {}
    solid_faces = []  # (corner array, full node array, owner elements, cell centroid)
    start = 0
    for cell, conn in blocks:
        m = conn.shape[0]
        owner = np.arange(start, start + m)
        start += m
        if m == 0:
            continue
        if cell in SURFACE_CELLS:
            t, o = triangulate_cells(nodes, cell, conn)
            tris.append(t)
            owners.append(owner[o])
        elif cell in SOLID_CELLS and solids == "skin":
            solid_faces.extend(_solid_faces(nodes, cell, conn, owner))
            skinned[cell] = skinned.get(cell, 0) + m
        else:
            ignored[cell] = ignored.get(cell, 0) + m
    if solid_faces:
        t, o = _skin(nodes, solid_faces)
        tris.append(t)
        owners.append(o)
    if not tris or sum(t.shape[0] for t in tris) == 0:
        raise FileFormatError(path, f"no surface elements to make a mesh of (ignored: {ignored or 'nothing'})")
    tri = np.concatenate(tris).astype(np.int64)
    own = np.concatenate(owners)
    return FEModel(
        np.asarray(nodes, dtype=np.float64), tri, elem_part[own], ignored=ignored, skinned=skinned, path=str(path)
    )


def triangulate_cells(nodes: np.ndarray, cell: str, conn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of surface cells (VTK node order) and the cell each came from.

    Returns
    -------
    triangles : (K, 3) int64
    owner : (K,) int64
        Row of ``conn`` each triangle belongs to.
    """
    conn = np.asarray(conn, dtype=np.int64)
    m = conn.shape[0]
    if cell == "quad":
        v = nodes
        d02 = np.linalg.norm(v[conn[:, 2]] - v[conn[:, 0]], axis=1)
        d13 = np.linalg.norm(v[conn[:, 3]] - v[conn[:, 1]], axis=1)
        use02 = d02 <= d13
        a = np.where(use02[:, None], conn[:, [0, 1, 2]], conn[:, [0, 1, 3]])
        b = np.where(use02[:, None], conn[:, [0, 2, 3]], conn[:, [1, 2, 3]])
        return np.concatenate([a, b]), np.concatenate([np.arange(m), np.arange(m)])
    if cell == "polygon":
        k = conn.shape[1]
        tri = np.concatenate([conn[:, [0, j, j + 1]] for j in range(1, k - 1)])
        return tri, np.tile(np.arange(m), k - 2)
    split = _SPLIT[cell]
    tri = np.concatenate([conn[:, list(s)] for s in split])
    return tri, np.tile(np.arange(m), len(split))


def _solid_faces(nodes, cell, conn, owner):
    base, edges = _QUADRATIC.get(cell, (cell, None))
    mid = {tuple(sorted(e)): i + len(_corner_count(base)) for i, e in enumerate(edges)} if edges else None
    centroid = nodes[conn[:, : len(_corner_count(base))]].mean(axis=1)
    out = []
    for face in _SOLID_FACES[base]:
        corners = conn[:, list(face)]
        if mid is not None:
            ring = [mid[tuple(sorted((face[i], face[(i + 1) % len(face)])))] for i in range(len(face))]
            full = np.concatenate([corners, conn[:, ring]], axis=1)
        else:
            full = corners
        out.append((corners, full, owner, centroid))
    return out


def _corner_count(base):
    return range({"tetra": 4, "hexahedron": 8, "wedge": 6, "pyramid": 5}[base])


def _skin(nodes, faces):
    """Boundary faces (used by one solid only), oriented away from their solid, triangulated."""
    tris, owners = [], []
    for k in (3, 4):
        group = [f for f in faces if f[0].shape[1] == k]
        if not group:
            continue
        corners = np.concatenate([g[0] for g in group])
        owner = np.concatenate([g[2] for g in group])
        centroid = np.concatenate([g[3] for g in group])
        # faces of quadratic and linear solids can meet; compare on corners, keep each face's own nodes
        fulls = [g[1] for g in group]
        width = max(f.shape[1] for f in fulls)
        full = np.concatenate([np.pad(f, ((0, 0), (0, width - f.shape[1])), constant_values=-1) for f in fulls])
        key = np.sort(corners, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        boundary = counts[inverse.ravel()] == 1
        corners, full, owner, centroid = corners[boundary], full[boundary], owner[boundary], centroid[boundary]
        v = nodes
        if k == 3:
            n = np.cross(v[corners[:, 1]] - v[corners[:, 0]], v[corners[:, 2]] - v[corners[:, 0]])
        else:
            n = np.cross(v[corners[:, 2]] - v[corners[:, 0]], v[corners[:, 3]] - v[corners[:, 1]])
        outward = np.einsum("ij,ij->i", n, v[corners].mean(axis=1) - centroid) >= 0
        quadratic = full[:, -1] >= 0 if width > k else np.zeros(full.shape[0], bool)
        for is_quad in (False, True):
            sel = quadratic == is_quad
            if not sel.any():
                continue
            f = full[sel][:, : (2 * k if is_quad else k)].copy()
            flip = ~outward[sel]
            if k == 3:
                rev = [0, 2, 1, 5, 4, 3] if is_quad else [0, 2, 1]
                cell = "triangle6" if is_quad else "triangle"
            else:
                rev = [0, 3, 2, 1, 7, 6, 5, 4] if is_quad else [0, 3, 2, 1]
                cell = "quad8" if is_quad else "quad"
            f[flip] = f[flip][:, rev]
            t, o = triangulate_cells(nodes, cell, f)
            tris.append(t)
            owners.append(owner[sel][o])
    if not tris:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return np.concatenate(tris), np.concatenate(owners)
