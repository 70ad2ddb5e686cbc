"""Writing E57 files the way a scanner exports them: one ``data3D`` per scan, pose in its header,
Cartesian float64 coordinates (bit-exact round trip), float32 intensity, RGB, row/column indices
with ``indexBounds``; troughscan's extension namespace adds the exact 4×4 pose, the full grid shape
and the other per-point properties. Simulation truth is not written."""

from __future__ import annotations

import uuid

import numpy as np

from ...errors import InputError
from ...geometry.transforms import matrix_to_quaternion
from ...scanner.scan import Scan
from .._atomic import atomic_path
from .._common import checked_scan, point_properties, pose_to_text, safe_name
from ._nodes import CARTESIAN, COLOR, I64, NAMESPACE_PREFIX, NAMESPACE_URI, cast, libe57


def write_e57(path, scans, *, inputs=(), chunk: int = 1 << 20) -> None:
    """Write scans to an E57 file atomically, one ``data3D`` entry per scan.

    Parameters
    ----------
    path : path-like
        Target ``.e57`` file.
    scans : sequence of Scan
        Points in each scanner frame (m); ``T_world_scan`` is written as the pose.
    inputs : sequence of path-like
        Files the caller read; refusing to write over them.
    """
    lib = libe57()
    scans = [checked_scan(s, f"scans[{k}]") for k, s in enumerate(scans)]
    with atomic_path(path, inputs=inputs) as tmp:
        imf = lib.ImageFile(str(tmp), "w")
        try:
            _write_header(imf)
            data3d = cast(imf.root().get("data3D"))
            for scan in scans:
                _write_scan(imf, data3d, scan, chunk)
            imf.close()
        except BaseException:
            if imf.isOpen():
                imf.cancel()
            raise


def _write_header(imf) -> None:
    lib = libe57()
    imf.extensionsAdd("", lib.E57_V1_0_URI)
    imf.extensionsAdd(NAMESPACE_PREFIX, NAMESPACE_URI)
    root = imf.root()
    root.set("formatName", lib.StringNode(imf, "ASTM E57 3D Imaging Data File"))
    root.set("guid", lib.StringNode(imf, f"{{{uuid.uuid4()}}}"))
    root.set("versionMajor", lib.IntegerNode(imf, lib.E57_FORMAT_MAJOR))
    root.set("versionMinor", lib.IntegerNode(imf, lib.E57_FORMAT_MINOR))
    root.set("e57LibraryVersion", lib.StringNode(imf, lib.E57_LIBRARY_ID))
    root.set("coordinateMetadata", lib.StringNode(imf, ""))
    created = lib.StructureNode(imf)
    created.set("dateTimeValue", lib.FloatNode(imf, 0.0))
    created.set("isAtomicClockReferenced", lib.IntegerNode(imf, 0))
    root.set("creationDateTime", created)
    root.set("data3D", lib.VectorNode(imf, True))
    root.set("images2D", lib.VectorNode(imf, True))


def _write_scan(imf, data3d, scan: Scan, chunk: int) -> None:
    """One ``data3D`` entry: the scan's header, its point prototype field by field, then the points."""
    lib = libe57()
    node = _scan_header(imf, data3d, scan)
    proto = lib.StructureNode(imf)
    columns: dict[str, np.ndarray] = {}
    _cartesian(imf, node, proto, columns, scan.points)
    if scan.intensity is not None:
        _intensity(imf, node, proto, columns, np.asarray(scan.intensity))
    if scan.color is not None:
        _color(imf, node, proto, columns, np.asarray(scan.color, dtype=np.uint8))
    if scan.row is not None and scan.col is not None:
        _grid(imf, node, proto, columns, scan)
    _extension_fields(imf, proto, columns, scan)
    codecs = lib.VectorNode(imf, True)
    cv = lib.CompressedVectorNode(imf, proto, codecs)
    node.set("points", cv)
    data3d.append(node)
    _write_points(imf, cv, columns, len(scan), chunk)


def _scan_header(imf, data3d, scan: Scan):
    """The scan's structure node: guid, name, description, sensor, pose (standard and exact)."""
    from ... import __version__

    lib = libe57()
    node = lib.StructureNode(imf)
    node.set("guid", lib.StringNode(imf, f"{{{uuid.uuid4()}}}"))
    node.set("name", lib.StringNode(imf, scan.name or f"scan{data3d.childCount()}"))
    node.set("description", lib.StringNode(imf, f"written by troughscan {__version__}"))
    src = scan.extra.get("source", {}) if isinstance(scan.extra.get("source"), dict) else {}
    for key in ("sensorVendor", "sensorModel", "sensorSerialNumber"):
        if src.get(key):
            node.set(key, lib.StringNode(imf, str(src[key])))

    T = np.asarray(scan.T_world_scan, dtype=np.float64)
    q = matrix_to_quaternion(T[:3, :3])
    pose = lib.StructureNode(imf)
    rot = lib.StructureNode(imf)
    for k, v in zip("wxyz", q):
        rot.set(k, lib.FloatNode(imf, float(v)))
    tr = lib.StructureNode(imf)
    for k, v in zip("xyz", T[:3, 3]):
        tr.set(k, lib.FloatNode(imf, float(v)))
    pose.set("rotation", rot)
    pose.set("translation", tr)
    node.set("pose", pose)
    node.set(f"{NAMESPACE_PREFIX}:poseMatrix", lib.StringNode(imf, pose_to_text(T)))
    return node


def _cartesian(imf, node, proto, columns: dict, pts: np.ndarray) -> None:
    """``cartesianBounds`` and the float64 ``cartesianX/Y/Z`` fields (m, scanner frame)."""
    lib = libe57()
    n = pts.shape[0]
    if n:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        bounds = lib.StructureNode(imf)
        for i, axis in enumerate("xyz"):
            bounds.set(f"{axis}Minimum", lib.FloatNode(imf, float(lo[i])))
            bounds.set(f"{axis}Maximum", lib.FloatNode(imf, float(hi[i])))
        node.set("cartesianBounds", bounds)
    for i, k in enumerate(CARTESIAN):
        lo_i = float(pts[:, i].min()) if n else lib.E57_DOUBLE_MIN
        hi_i = float(pts[:, i].max()) if n else lib.E57_DOUBLE_MAX
        proto.set(k, lib.FloatNode(imf, 0.0 if n == 0 else lo_i, lib.E57_DOUBLE, lo_i, hi_i))
        columns[k] = pts[:, i]


def _intensity(imf, node, proto, columns: dict, inten: np.ndarray) -> None:
    """``intensityLimits`` (at least 0..1) and the intensity field, float32 if the scan's is."""
    lib = libe57()
    n = inten.shape[0]
    single = inten.dtype == np.float32
    ilo = min(0.0, float(inten.min())) if n else 0.0
    ihi = max(1.0, float(inten.max())) if n else 1.0
    limits = lib.StructureNode(imf)
    limits.set("intensityMinimum", lib.FloatNode(imf, ilo))
    limits.set("intensityMaximum", lib.FloatNode(imf, ihi))
    node.set("intensityLimits", limits)
    prec = lib.E57_SINGLE if single else lib.E57_DOUBLE
    proto.set("intensity", lib.FloatNode(imf, ilo, prec, ilo, ihi))
    columns["intensity"] = inten.astype(np.float32 if single else np.float64)


def _color(imf, node, proto, columns: dict, rgb: np.ndarray) -> None:
    """``colorLimits`` 0..255 and the ``colorRed/Green/Blue`` integer fields."""
    lib = libe57()
    limits = lib.StructureNode(imf)
    for k in ("Red", "Green", "Blue"):
        limits.set(f"color{k}Minimum", lib.IntegerNode(imf, 0))
        limits.set(f"color{k}Maximum", lib.IntegerNode(imf, 255))
    node.set("colorLimits", limits)
    for i, k in enumerate(COLOR):
        proto.set(k, lib.IntegerNode(imf, 0, 0, 255))
        columns[k] = rgb[:, i]


def _grid(imf, node, proto, columns: dict, scan: Scan) -> None:
    """``indexBounds``, troughscan's full grid shape and the ``rowIndex``/``columnIndex`` fields."""
    lib = libe57()
    n = len(scan)
    row = np.asarray(scan.row, dtype=np.int64)
    col = np.asarray(scan.col, dtype=np.int64)
    if n and (row.min() < 0 or col.min() < 0):
        raise InputError("scans", f"scan {scan.name!r} has negative row/column indices")
    if scan.grid_shape is not None:
        rows, cols = int(scan.grid_shape[0]), int(scan.grid_shape[1])
    else:
        rows = int(row.max()) + 1 if n else 1
        cols = int(col.max()) + 1 if n else 1
    rows = max(rows, int(row.max()) + 1 if n else 1)
    cols = max(cols, int(col.max()) + 1 if n else 1)
    ib = lib.StructureNode(imf)
    ib.set("rowMinimum", lib.IntegerNode(imf, 0))
    ib.set("rowMaximum", lib.IntegerNode(imf, rows - 1))
    ib.set("columnMinimum", lib.IntegerNode(imf, 0))
    ib.set("columnMaximum", lib.IntegerNode(imf, cols - 1))
    ib.set("returnMinimum", lib.IntegerNode(imf, 0))
    ib.set("returnMaximum", lib.IntegerNode(imf, 0))
    node.set("indexBounds", ib)
    node.set(f"{NAMESPACE_PREFIX}:gridRows", lib.IntegerNode(imf, rows))
    node.set(f"{NAMESPACE_PREFIX}:gridColumns", lib.IntegerNode(imf, cols))
    proto.set("rowIndex", lib.IntegerNode(imf, 0, 0, rows - 1))
    proto.set("columnIndex", lib.IntegerNode(imf, 0, 0, cols - 1))
    columns["rowIndex"], columns["columnIndex"] = row, col


def _extension_fields(imf, proto, columns: dict, scan: Scan) -> None:
    """The scan's other per-point properties as ``troughscan:`` fields (bool, integer or float)."""
    lib = libe57()
    n = len(scan)
    for name, arr in point_properties(scan).items():
        key = f"{NAMESPACE_PREFIX}:{safe_name(name)}"
        if key in columns:
            continue
        if arr.dtype == bool:
            proto.set(key, lib.IntegerNode(imf, 0, 0, 1))
            columns[key] = arr.astype(np.uint8)
        elif arr.dtype.kind in "iu":
            if arr.dtype.itemsize >= 8:
                lo_v, hi_v = (int(arr.min()), int(arr.max())) if n else (0, 0)
                if hi_v > np.iinfo(np.int64).max:
                    raise InputError("scans", f"property {name!r} does not fit E57's 64-bit integers")
            else:
                info = np.iinfo(arr.dtype)
                lo_v, hi_v = int(info.min), int(info.max)
            proto.set(key, lib.IntegerNode(imf, lo_v, lo_v, hi_v))
            columns[key] = arr.astype(np.int64)
        else:
            single = arr.dtype == np.float32
            prec = lib.E57_SINGLE if single else lib.E57_DOUBLE
            lo_f = lib.E57_FLOAT_MIN if single else lib.E57_DOUBLE_MIN
            hi_f = lib.E57_FLOAT_MAX if single else lib.E57_DOUBLE_MAX
            proto.set(key, lib.FloatNode(imf, 0.0, prec, lo_f, hi_f))
            columns[key] = arr.astype(np.float32 if single else np.float64)


def _write_points(imf, cv, columns: dict, n: int, chunk: int) -> None:
    """Stream the ``n`` points' columns into the compressed vector ``cv``, ``chunk`` at a time."""
    lib = libe57()
    cap = max(1, min(chunk, n))
    bufs = {
        k: np.empty(cap, dtype=I64 if v.dtype.kind in "iu" and v.dtype.itemsize == 8 else v.dtype)
        for k, v in columns.items()
    }
    vec = lib.VectorSourceDestBuffer()
    for k in columns:
        vec.append(lib.SourceDestBuffer(imf, k, bufs[k], cap, True, True))
    writer = cv.writer(vec)
    try:
        for start in range(0, n, cap):
            m = min(cap, n - start)
            for k, v in columns.items():
                bufs[k][:m] = v[start : start + m]
            writer.write(m)
    finally:
        writer.close()
