"""PLY point clouds and meshes through the ``plyfile`` library (binary little-endian by default).

Point clouds: ``x, y, z`` may be float32 or float64 (read as float64 exactly; written as float64, so
a write → read round trip is bit-exact). Per-point properties are kept with their dtype. When a
:class:`~troughscan.scan.Scan` is written, its pose, name and grid shape go into header comments
(``comment troughscan T_world_scan …``) that :func:`read_scan_ply` restores; standard properties
use the names other tools read: ``intensity`` (float32 0..1), ``red/green/blue`` (uint8), ``row``/
``col`` (int32). Foreign names are recognised on reading: ``scalar_intensity``/``scalar_Intensity``
(CloudCompare), ``diffuse_red``…, ``r/g/b``, ``column``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from plyfile import PlyData, PlyElement

from ..errors import FileFormatError, InputError
from ._atomic import atomic_path
from ._common import (
    check_readable,
    checked_scan,
    frame_points,
    make_scan,
    normalise_color,
    normalise_intensity,
    point_properties,
    pose_from_text,
    pose_to_text,
    safe_name,
    standard_columns,
)

_COMMENT = "troughscan"
_INTENSITY_NAMES = ("intensity", "scalar_intensity", "scalar_intensities", "reflectance")
_COLOR_NAMES = (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"), ("r", "g", "b"))
_ROW_NAMES = ("row", "row_index", "rowindex")
_COL_NAMES = ("col", "column", "col_index", "column_index", "columnindex")


def write_points_ply(
    path, points: np.ndarray, properties: dict | None = None, *, binary: bool = True, comments=(), inputs=()
) -> None:
    """Write ``(N, 3)`` float64 points and per-point properties (name → (N,) array) atomically.

    Parameters
    ----------
    path : path-like
        Target ``.ply`` file.
    points : (N, 3) float64
        Coordinates (m), written as float64.
    properties : dict, optional
        Name → ``(N,)`` array; dtypes kept (bool written as uint8).
    binary : bool
        Binary little-endian (default) or ASCII. ASCII writes floats with enough digits to round
        trip exactly.
    comments : iterable of str
        Header comment lines.
    inputs : sequence of path-like
        Files the caller read; refusing to write over them.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError("points", f"expected shape (N, 3), got {points.shape}")
    properties = properties or {}
    fields = [("x", "f8"), ("y", "f8"), ("z", "f8")]
    arrays = {}
    for name, arr in properties.items():
        arr = np.asarray(arr)
        if arr.shape != (points.shape[0],):
            raise InputError("properties", f"property {name!r}: expected shape ({points.shape[0]},), got {arr.shape}")
        if arr.dtype == bool:
            arr = arr.astype(np.uint8)
        if arr.dtype.kind in "iu" and arr.dtype.itemsize == 8:  # PLY has no 64-bit integers
            i32 = np.iinfo(np.int32)
            fits = arr.size == 0 or (arr.min() >= i32.min and arr.max() <= i32.max)
            arr = arr.astype(np.int32 if fits else np.float64)
        elif arr.dtype.kind not in "iuf" or arr.dtype == np.float16 or arr.dtype.itemsize > 8:
            raise InputError("properties", f"property {name!r}: dtype {arr.dtype} cannot be written to PLY")
        arrays[name] = arr
        fields.append((name, arr.dtype.str.lstrip("<>|=")))
    columns = {"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], **arrays}
    if not binary:
        data = np.empty(points.shape[0], dtype=fields)
        for name, arr in columns.items():
            data[name] = arr
        with atomic_path(path, inputs=inputs) as tmp:
            PlyData([PlyElement.describe(data, "vertex")], text=True, comments=list(comments)).write(str(tmp))
        return
    _write_binary_vertices(path, columns, np.dtype(fields), comments, inputs)


#: Vertices packed and written at a time by :func:`_write_binary_vertices` (a few MB: the block stays
#: in cache and is reused, instead of a fresh table of the whole cloud).
_BLOCK_ROWS = 1 << 16


def _write_binary_vertices(path, columns: dict, dtype: np.dtype, comments, inputs) -> None:
    """Write a binary little-endian PLY of one ``vertex`` element whose properties are ``columns``
    (name → ``(N,)`` array, in ``dtype``'s order and types), atomically: plyfile's header, then the
    records packed block by block into one reused structured array — the bytes plyfile writes from
    the whole table at once."""
    n = len(columns["x"])
    le = dtype.newbyteorder("<")
    # plyfile's header for an element of n records of this layout (describe reads only the length
    # and the dtype of the array: a zero-stride view stands for the table)
    shape_only = np.broadcast_to(np.zeros(1, dtype=le), (n,))
    ply = PlyData([PlyElement.describe(shape_only, "vertex")], text=False, byte_order="<", comments=list(comments))
    block = np.empty(min(n, _BLOCK_ROWS), dtype=le)
    with atomic_path(path, inputs=inputs) as tmp, open(tmp, "wb") as f:
        f.write(ply.header.encode("ascii") + b"\n")
        for start in range(0, n, _BLOCK_ROWS):
            rows = block[: min(n - start, _BLOCK_ROWS)]
            for name, arr in columns.items():
                rows[name] = arr[start : start + len(rows)]
            f.write(rows.data)


def read_points_ply(path) -> tuple[np.ndarray, dict]:
    """Read the ``vertex`` element of a PLY: ``(N, 3)`` float64 points and the other properties."""
    ply = _read(path)
    pts, props = _vertex_arrays(path, ply)
    return pts, props


def _vertex_arrays(path, ply) -> tuple[np.ndarray, dict]:
    if "vertex" not in ply:
        raise FileFormatError(path, "no 'vertex' element")
    v = ply["vertex"].data
    names = v.dtype.names or ()
    for c in "xyz":
        if c not in names:
            raise FileFormatError(path, f"vertex element lacks property {c!r} (has {list(names)})")
    pts = np.column_stack([np.asarray(v[c], dtype=np.float64) for c in "xyz"]) if len(v) else np.zeros((0, 3))
    props = {n: np.ascontiguousarray(v[n]) for n in names if n not in ("x", "y", "z")}
    for n, a in props.items():
        if a.dtype == object:
            raise FileFormatError(path, f"vertex property {n!r} is a list property; point clouds need scalars")
    return pts, props


def ply_read_bytes(path) -> int:
    """Bytes of memory :func:`read_scan_ply` needs (the vertex table plus float64 coordinates)."""
    path = check_readable(path)
    ply = _read(path, header_only=True)
    total = 0
    for el in ply.elements:
        # list properties (mesh faces) are counted as 3 indices plus their count
        rec = sum(
            np.dtype(p.val_dtype).itemsize * (3 if hasattr(p, "len_dtype") else 1) + 8 * hasattr(p, "len_dtype")
            for p in el.properties
        )
        total += el.count * rec
        if el.name == "vertex":
            total += el.count * 24 * 2
    return int(total)


def write_scan_ply(path, scan, *, binary: bool = True, frame: str = "scan", inputs=()) -> None:
    """Write one :class:`~troughscan.scan.Scan` to PLY (pose, name, grid shape in header comments).

    ``frame="scan"`` writes the scanner-frame points and the pose (exact round trip);
    ``frame="world"`` writes ``scan.points_world()`` and an identity pose (what viewers show
    registered).
    """
    pts, T = frame_points(checked_scan(scan), frame)
    props = standard_columns(scan, np.int32)
    for name, arr in point_properties(scan).items():
        key = safe_name(name)
        if key not in props and key not in ("x", "y", "z"):
            props[key] = arr
    comments = [f"{_COMMENT} T_world_scan {pose_to_text(T)}"]
    if scan.name:
        comments.append(f"{_COMMENT} name {_name_to_comment(scan.name)}")
    if scan.grid_shape is not None:
        comments.append(f"{_COMMENT} grid_shape {int(scan.grid_shape[0])} {int(scan.grid_shape[1])}")
    write_points_ply(path, pts, props, binary=binary, comments=comments, inputs=inputs)


def _name_to_comment(name: str) -> str:
    """The scan name as PLY header text: as it is when plain ASCII, else JSON-quoted (``"st\\u00e4tion"``),
    since PLY headers are ASCII and a comment is one line."""
    plain = name.isascii() and name.isprintable() and not name.startswith('"') and name == name.strip()
    return name if plain else json.dumps(name)


def _name_from_comment(text: str) -> str:
    if text.startswith('"'):
        try:
            name = json.loads(text)
        except ValueError:
            return text
        if isinstance(name, str):
            return name
    return text


def read_scan_ply(path):
    """Read a PLY point cloud as a :class:`~troughscan.scan.Scan` (points as in the file, float64)."""
    path = Path(path)
    ply = _read(path)
    pts, props = _vertex_arrays(path, ply)
    lower = {k.lower(): k for k in props}
    T = np.eye(4)
    name = path.stem
    grid_shape = None
    for line in ply.comments:
        parts = line.split(None, 2)
        if len(parts) == 3 and parts[0] == _COMMENT:
            if parts[1] == "T_world_scan":
                T = pose_from_text(parts[2], path)
            elif parts[1] == "name":
                name = _name_from_comment(parts[2])
            elif parts[1] == "grid_shape":
                try:
                    r, c = (int(v) for v in parts[2].split())
                    grid_shape = (r, c)
                except ValueError:
                    raise FileFormatError(path, f"bad grid_shape comment {parts[2]!r}") from None
    source = {
        "path": str(path),
        "format": "ply",
        "encoding": ply.text and "ascii" or ("binary_big_endian" if ply.byte_order == ">" else "binary_little_endian"),
        "coordinate_dtype": str(ply["vertex"].data.dtype["x"]),
    }

    intensity = None
    for key in _INTENSITY_NAMES:
        if key in lower:
            raw = props.pop(lower[key])
            intensity, used = normalise_intensity(raw)
            if used is not None:
                source["intensity_limits"] = used
            break
    color = None
    for trio in _COLOR_NAMES:
        if all(k in lower for k in trio):
            rgb = np.column_stack([props.pop(lower[k]) for k in trio]) if len(pts) else np.zeros((0, 3), np.uint8)
            color = normalise_color(rgb)
            break
    row = col = None
    rk = next((lower[k] for k in _ROW_NAMES if k in lower), None)
    ck = next((lower[k] for k in _COL_NAMES if k in lower), None)
    if rk and ck:
        row = props.pop(rk).astype(np.int32)
        col = props.pop(ck).astype(np.int32)
    extra = {"source": source}
    extra.update(props)
    return make_scan(
        path,
        pts,
        T_world_scan=T,
        row=row,
        col=col,
        intensity=intensity,
        color=color,
        name=name,
        grid_shape=grid_shape,
        extra=extra,
    )


def write_mesh_ply(path, mesh, *, inputs=()) -> None:
    """Write a :class:`~troughscan.mesh.TriangleMesh` (float64 vertices, face ``part``) atomically."""
    verts = np.empty(mesh.vertices.shape[0], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    verts["x"], verts["y"], verts["z"] = mesh.vertices.T
    faces = np.empty(mesh.triangles.shape[0], dtype=[("vertex_indices", "i4", (3,)), ("part", "u1")])
    faces["vertex_indices"] = mesh.triangles.astype(np.int32)
    faces["part"] = mesh.parts
    ply = PlyData([PlyElement.describe(verts, "vertex"), PlyElement.describe(faces, "face")])
    # plyfile writes list properties row by row (seconds for a 330k-triangle scene); every face has
    # three corners, so its records are written here at once, laid out as the header plyfile made
    # declares them: the list's length (uchar), three int32 corners, the part (uchar).
    packed = np.empty(faces.shape[0], dtype=[("n", "u1"), ("vertex_indices", "i4", (3,)), ("part", "u1")])
    packed["n"] = 3
    packed["vertex_indices"] = faces["vertex_indices"]
    packed["part"] = faces["part"]
    if "property list uchar int vertex_indices" not in ply.header:  # a plyfile whose header differs
        raise RuntimeError("plyfile declared the faces otherwise than troughscan writes them")
    with atomic_path(path, inputs=inputs) as tmp, open(tmp, "wb") as f:
        f.write(ply.header.encode("ascii") + b"\n")
        f.write(verts.data)
        f.write(packed.data)


def read_mesh_ply(path):
    """Read a triangle PLY into a :class:`~troughscan.mesh.TriangleMesh` (polygons fan-triangulated).

    The face property ``part`` (uint8, :class:`~troughscan.parts.Part`) is kept when present.
    """
    from ..geometry.mesh import TriangleMesh

    ply = _read(path)
    if "vertex" not in ply or "face" not in ply:
        raise FileFormatError(path, "a mesh PLY needs 'vertex' and 'face' elements")
    pts, _ = _vertex_arrays(path, ply)
    f = ply["face"].data
    names = f.dtype.names or ()
    key = next((k for k in ("vertex_indices", "vertex_index") if k in names), None)
    if key is None:
        raise FileFormatError(path, f"face element lacks 'vertex_indices' (has {list(names)})")
    if len(f) == 0:
        raise FileFormatError(path, "mesh has no faces")
    face_parts = np.asarray(f["part"], dtype=np.uint8) if "part" in names else np.zeros(len(f), np.uint8)
    col = f[key]
    if col.dtype != object and col.ndim == 2 and col.shape[1] == 3:
        tris = np.asarray(col, dtype=np.int64)  # fixed-size list property: already triangles
        parts = face_parts
    else:
        polys = [np.asarray(p, dtype=np.int64) for p in col]
        sizes = np.array([p.size for p in polys])
        if (sizes < 3).any():
            raise FileFormatError(path, f"face {int(np.argmax(sizes < 3))} has fewer than 3 vertices")
        if (sizes == 3).all():
            tris = np.stack(polys)
            parts = face_parts
        else:
            tris_l, parts_l = [], []
            for i, poly in enumerate(polys):
                for k in range(1, poly.size - 1):
                    tris_l.append((poly[0], poly[k], poly[k + 1]))
                    parts_l.append(face_parts[i])
            tris = np.asarray(tris_l, dtype=np.int64)
            parts = np.asarray(parts_l, dtype=np.uint8)
    if tris.min() < 0 or tris.max() >= pts.shape[0]:
        raise FileFormatError(path, f"face indices outside [0, {pts.shape[0] - 1}]")
    return TriangleMesh(pts, tris, parts)


def _read(path, header_only: bool = False) -> PlyData:
    path = check_readable(path)
    with open(path, "rb") as f:
        magic = f.read(3)
    if magic != b"ply":
        raise FileFormatError(path, f"not a PLY file (starts with {magic!r}, expected b'ply')")
    try:
        if header_only:
            with open(path, "rb") as f:
                return PlyData._parse_header(f)  # plyfile's header parser (no public header-only API)
        return PlyData.read(str(path))  # binary data memory-mapped: only the converted arrays are copied
    except Exception as exc:
        raise FileFormatError(path, f"not a readable PLY file ({type(exc).__name__}: {exc})") from None
