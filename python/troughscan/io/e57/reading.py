"""Reading E57 files: one :class:`~troughscan.scan.Scan` per ``data3D`` entry, points in the
scanner (local) frame, the pose as ``T_world_scan`` (see :mod:`troughscan.io.e57` for the mapping
of every field)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import FileFormatError, InputError
from ...geometry.transforms import make, quaternion_to_matrix
from ...scanner.scan import Scan
from .._common import (
    check_stride,
    coarsen_grid,
    kept_by_stride,
    make_scan,
    normalise_color,
    normalise_intensity,
    pose_from_text,
)
from ._nodes import (
    CARTESIAN,
    COLOR,
    INVALID_STATE,
    MAPPED,
    SPHERICAL,
    cast,
    child,
    children,
    data3d_node,
    field_dtype,
    first_line,
    libe57,
    number,
    open_e57,
    our_prefix,
    string,
)


def e57_read_bytes(path) -> int:
    """Bytes of memory :func:`read_e57` needs for the file (outputs plus temporary copies)."""
    path, imf = open_e57(path)
    lib = libe57()
    try:
        total = 0
        data3d = data3d_node(path, imf)
        for i in range(data3d.childCount()):
            scan = cast(data3d.get(i))
            points = child(scan, "points")
            n = points.childCount()
            fields = children(lib.StructureNode(points.prototype()))
            per_point = 3 * 24  # decoded coordinates, the (N, 3) points, the copy when invalid points drop
            for name in fields:
                if name in CARTESIAN or name in SPHERICAL:
                    continue
                per_point += 8  # every other field is held as 8-byte values while read
            total += n * per_point
        return int(total)
    except lib.E57Exception as exc:
        raise FileFormatError(path, f"not a readable E57 file: {first_line(exc)}") from None
    finally:
        imf.close()


def read_e57(path, *, stride: int = 1, chunk: int = 1 << 20) -> list[Scan]:
    """Read every scan of an E57 file.

    Parameters
    ----------
    path : path-like
        The ``.e57`` file.
    stride : int
        Keep about one point in ``stride`` (1 = all), applied while streaming: every ``r``-th row
        and ``c``-th column of a scan with grid indices (renumbered to that coarser grid; see
        :func:`troughscan.io.read_scans`), else every ``stride``-th point.
    chunk : int
        Points decoded per block (bounds temporary memory).

    Returns
    -------
    list of Scan
        One per ``data3D`` entry, points in the scanner (local) frame (m), ``T_world_scan`` from the
        pose. An E57 with no scans gives an empty list (with an :class:`EmptyCloudWarning` from the
        caller :func:`~troughscan.io.read_scans`).

    Raises
    ------
    FileFormatError
        Missing, empty, truncated or corrupt file (checksum), not E57, a scan with neither
        Cartesian nor spherical coordinates.
    """
    stride = check_stride(stride)
    path, imf = open_e57(path)
    lib = libe57()
    try:
        data3d = data3d_node(path, imf)
        prefix = our_prefix(imf)
        return [
            _read_scan(path, imf, cast(data3d.get(i)), i, stride, max(1, int(chunk)), prefix)
            for i in range(data3d.childCount())
        ]
    except lib.E57Exception as exc:
        raise FileFormatError(path, f"corrupt or truncated E57 data: {first_line(exc)}") from None
    finally:
        imf.close()


def e57_scan_names(path) -> list[str]:
    """Names of the scans in an E57 file, without reading their points."""
    path, imf = open_e57(path)
    try:
        data3d = data3d_node(path, imf)
        return [string(cast(data3d.get(i)), "name", "") or f"scan{i}" for i in range(data3d.childCount())]
    finally:
        imf.close()


def _pose(path, scan, prefix) -> np.ndarray:
    """``T_world_scan`` of a scan: its standard pose, or troughscan's exact matrix while it agrees."""
    R, t = np.eye(3), np.zeros(3)
    pose = child(scan, "pose")
    if pose is not None:
        rot = child(pose, "rotation")
        if rot is not None:
            q = [number(rot, k, d) for k, d in (("w", 1.0), ("x", 0.0), ("y", 0.0), ("z", 0.0))]
            try:
                R = quaternion_to_matrix(q)
            except InputError:
                raise FileFormatError(path, f"pose rotation quaternion {q} is not a rotation") from None
        tr = child(pose, "translation")
        if tr is not None:
            t = [number(tr, k, 0.0) for k in "xyz"]
    T = make(R, t)
    exact = string(scan, f"{prefix}:poseMatrix", "") if prefix else ""
    if exact:
        M = pose_from_text(exact, path)
        # Use the exact matrix only while it agrees with the standard pose (another tool may
        # have edited the pose and left our extension stale).
        if np.allclose(M[:3, :3], T[:3, :3], atol=1e-9) and np.array_equal(M[:3, 3], T[:3, 3]):
            T = M
    return T


@dataclass
class _Layout:
    """Which point fields of a scan are read, and how its coordinates are stored."""

    name: str
    points_node: object
    n: int
    proto: dict
    coords: tuple
    invalid_field: str
    fields: list
    skipped: list


def _read_scan(path, imf, scan, index: int, stride: int, chunk: int, prefix) -> Scan:
    """One ``data3D`` entry as a Scan: its point fields streamed, then mapped step by step."""
    layout = _layout(path, scan, index)
    out = _stream_fields(path, imf, layout, index, stride, chunk)
    xyz, valid, invalid_count = _local_points(out, layout)

    def take(arr):
        return arr if valid is None else arr[valid]

    source = _source(path, scan, index, layout, stride)
    intensity = _intensity(scan, layout, take, out, source)
    color = _color(scan, layout, take, out)
    row, col, grid_shape = _grid(scan, prefix, take, out)
    extra = {"source": source, "invalid_count": invalid_count}
    for k in layout.fields:
        if k in MAPPED:
            continue
        key = k.split(":", 1)[1] if prefix and k.startswith(prefix + ":") else k
        extra[key] = _narrow(take(out[k]), layout.proto[k])
    return coarsen_grid(
        make_scan(
            path,
            xyz,
            T_world_scan=_pose(path, scan, prefix),
            row=row,
            col=col,
            intensity=intensity,
            color=color,
            name=layout.name,
            grid_shape=grid_shape,
            extra=extra,
        ),
        stride,
    )


def _layout(path, scan, index: int) -> _Layout:
    """The scan's point prototype: Cartesian or spherical coordinates, and the fields to read."""
    lib = libe57()
    name = string(scan, "name", "") or f"scan{index}"
    points_node = child(scan, "points")
    if not isinstance(points_node, lib.CompressedVectorNode):
        raise FileFormatError(path, f"scan {index} ({name!r}) has no 'points' compressed vector")
    n = int(points_node.childCount())
    proto = children(lib.StructureNode(points_node.prototype()))
    if all(k in proto for k in CARTESIAN):
        coords, invalid_field = CARTESIAN, "cartesianInvalidState"
    elif all(k in proto for k in SPHERICAL):
        coords, invalid_field = SPHERICAL, "sphericalInvalidState"
    else:
        raise FileFormatError(
            path,
            f"scan {index} ({name!r}) has neither cartesianX/Y/Z nor "
            f"sphericalRange/Azimuth/Elevation fields (has {sorted(proto)})",
        )

    def wanted(k):
        if k in CARTESIAN or k in SPHERICAL:
            return k in coords
        if k in INVALID_STATE:
            return k == invalid_field
        return True

    fields = [
        k
        for k, v in proto.items()
        if isinstance(v, (lib.FloatNode, lib.IntegerNode, lib.ScaledIntegerNode)) and wanted(k)
    ]
    skipped = sorted(set(proto) - set(fields))
    return _Layout(name, points_node, n, proto, coords, invalid_field, fields, skipped)


def _stream_fields(path, imf, layout: _Layout, index: int, stride: int, chunk: int) -> dict:
    """Every ``stride``-th value of each read field (name → array), decoded ``chunk`` points at a time."""
    lib = libe57()
    n, proto, fields = layout.n, layout.proto, layout.fields
    gridded = "rowIndex" in fields and "columnIndex" in fields
    pieces: dict[str, list] = {k: [] for k in fields}
    bufs = {k: np.empty(min(chunk, max(n, 1)), dtype=field_dtype(proto[k])) for k in fields}
    vec = lib.VectorSourceDestBuffer()
    for k in fields:
        vec.append(lib.SourceDestBuffer(imf, k, bufs[k], bufs[k].shape[0], True, True))
    got_total = 0
    if n:
        reader = layout.points_node.reader(vec)
        try:
            while True:
                got = int(reader.read())
                if got == 0:
                    break
                grid = (bufs["rowIndex"][:got], bufs["columnIndex"][:got]) if gridded else (None, None)
                keep = kept_by_stride(got_total, got, stride, *grid)
                for k in fields:
                    pieces[k].append(bufs[k][:got][keep])
                got_total += got
        finally:
            reader.close()
    if got_total != n:
        raise FileFormatError(path, f"scan {index} ({layout.name!r}): read {got_total} of {n} points (truncated?)")
    return {k: np.concatenate(v) if v else np.empty(0, dtype=field_dtype(proto[k])) for k, v in pieces.items()}


def _local_points(out: dict, layout: _Layout):
    """``(xyz, valid, invalid_count)``: the valid points in the scanner frame (m), the mask of valid
    points among those read (None when all are), and how many were flagged invalid."""
    a, b, c = (out[k] for k in layout.coords)
    if layout.coords is SPHERICAL:
        rc = a * np.cos(c)
        xyz = np.column_stack([rc * np.cos(b), rc * np.sin(b), a * np.sin(c)])
    else:
        xyz = np.column_stack([a, b, c])
    valid = None
    invalid_count = 0
    if layout.invalid_field in out:
        valid = out[layout.invalid_field] == 0
        invalid_count = int(valid.size - np.count_nonzero(valid))  # among the points kept by stride
    if valid is not None and not valid.all():
        xyz = xyz[valid]
    else:
        valid = None
    return xyz, valid, invalid_count


def _source(path, scan, index: int, layout: _Layout, stride: int) -> dict:
    """Where the scan came from (``extra["source"]``)."""
    source = {
        "path": str(path),
        "format": "e57",
        "index": index,
        "guid": string(scan, "guid", ""),
        "point_count_in_file": layout.n,
        "coordinates": "cartesian" if layout.coords is CARTESIAN else "spherical",
    }
    for key in ("sensorVendor", "sensorModel", "sensorSerialNumber", "description"):
        if string(scan, key, ""):
            source[key] = string(scan, key, "")
    if layout.skipped:
        source["skipped_fields"] = layout.skipped
    if stride > 1:
        source["stride"] = stride
    return source


def _intensity(scan, layout: _Layout, take, out: dict, source: dict):
    """Intensity mapped to 0..1 with ``intensityLimits`` (or the field's bounds); None without one."""
    if "intensity" not in out:
        return None
    lib = libe57()
    limits = None
    il = child(scan, "intensityLimits")
    if il is not None:
        limits = (number(il, "intensityMinimum"), number(il, "intensityMaximum"))
        if None in limits:
            limits = None
    node = layout.proto["intensity"]
    if limits is None and isinstance(node, (lib.IntegerNode, lib.ScaledIntegerNode)):
        limits = (
            (node.scaledMinimum(), node.scaledMaximum())
            if isinstance(node, lib.ScaledIntegerNode)
            else (node.minimum(), node.maximum())
        )
    intensity, used = normalise_intensity(take(out["intensity"]), limits)
    if used is not None:
        source["intensity_limits"] = used
    return intensity


def _color(scan, layout: _Layout, take, out: dict):
    """RGB as uint8, scaled by ``colorLimits`` (or the field's bounds); None without colour."""
    if not all(k in out for k in COLOR):
        return None
    lib = libe57()
    cl = child(scan, "colorLimits")
    top = None
    if cl is not None:
        top = number(cl, "colorRedMaximum")
    elif isinstance(layout.proto["colorRed"], lib.IntegerNode):
        top = layout.proto["colorRed"].maximum()
    rgb = np.column_stack([take(out[k]) for k in COLOR])
    if rgb.dtype.kind == "f" and np.all(np.mod(rgb, 1) == 0):
        rgb = rgb.astype(np.int64)
    return normalise_color(rgb, None if top is None else max(int(top), 1))


def _grid(scan, prefix, take, out: dict):
    """``(row, col, grid_shape)`` from ``rowIndex``/``columnIndex`` and troughscan's grid extension
    or ``indexBounds``; Nones without grid indices."""
    if not ("rowIndex" in out and "columnIndex" in out):
        return None, None, None
    row = take(out["rowIndex"]).astype(np.int32)
    col = take(out["columnIndex"]).astype(np.int32)
    rows = number(scan, f"{prefix}:gridRows") if prefix else None
    cols = number(scan, f"{prefix}:gridColumns") if prefix else None
    if rows is None or cols is None:
        ib = child(scan, "indexBounds")
        rmax = number(ib, "rowMaximum") if ib is not None else None
        cmax = number(ib, "columnMaximum") if ib is not None else None
        rmax = rmax if rmax is not None else (float(row.max()) if row.size else -1.0)
        cmax = cmax if cmax is not None else (float(col.max()) if col.size else -1.0)
        rows, cols = rmax + 1, cmax + 1
    grid_shape = (int(rows), int(cols)) if rows > 0 and cols > 0 else None
    return row, col, grid_shape


def _narrow(values: np.ndarray, node) -> np.ndarray:
    """Store an extra field in the dtype its declared bounds imply (bool, uintN, intN, float32/64)."""
    lib = libe57()
    if isinstance(node, lib.IntegerNode):
        lo, hi = node.minimum(), node.maximum()
        if lo == 0 and hi == 1:
            return values.astype(bool)
        for dt in (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32):
            info = np.iinfo(dt)
            if info.min <= lo and hi <= info.max:
                return values.astype(dt)
        return values.astype(np.int64)
    if isinstance(node, lib.FloatNode) and node.precision() == lib.FloatPrecision.E57_SINGLE:
        return values.astype(np.float32)
    return values
