"""E57 (ASTM E2807) scans through libE57Format, as bound by the maintained ``pye57`` package.

Reading (:func:`read_e57`) gives one :class:`~troughscan.scan.Scan` per ``data3D`` entry:

- ``points`` are the scan's *local* coordinates (the scanner frame), float64 exactly as decoded
  (FloatNode double/single or ScaledInteger with its scale and offset); spherical coordinates are
  converted with the E57 convention ``x = r cos(el) cos(az)``, ``y = r cos(el) sin(az)``,
  ``z = r sin(el)`` (radians).
- ``T_world_scan`` is the scan's ``pose`` (unit quaternion w, x, y, z and translation, m) mapping
  local to file coordinates; identity without a pose. Georeferenced translations (1e6 m) are kept
  in float64 and never added to the points.
- points flagged ``cartesianInvalidState``/``sphericalInvalidState`` ≠ 0 (1 = direction only,
  2 = no return) are dropped; ``extra["invalid_count"]`` says how many.
- ``intensity`` is mapped to 0..1 with ``intensityLimits`` (kept as is when already 0..1),
  ``color`` to uint8 with ``colorLimits``, ``row``/``col`` from ``rowIndex``/``columnIndex``;
  ``grid_shape`` from ``indexBounds`` (or troughscan's own grid extension).
- other point fields (``timeStamp``, ``returnIndex``, extension fields, …) go to ``extra`` under
  their E57 names (troughscan's own ``troughscan:`` prefix stripped).

Reading is chunked (``chunk`` points at a time) so a ``stride`` > 1 subsamples a huge scan without
holding it whole. Writing (:func:`write_e57`) is what a scanner export looks like: one ``data3D``
per scan, pose in its header, Cartesian float64 coordinates (bit-exact round trip), float32
intensity, RGB, row/column indices with ``indexBounds``; troughscan's extension namespace adds the
exact 4×4 pose, the full grid shape and the other per-point properties. Simulation truth is not
written.
"""

from __future__ import annotations

import uuid
import numpy as np

from ..errors import FileFormatError, InputError
from ..geometry.transforms import matrix_to_quaternion, quaternion_to_matrix
from ..scanner.scan import Scan
from ._atomic import atomic_path
from ._common import (check_readable, check_stride, make_scan, normalise_color, normalise_intensity, point_properties,
                      safe_name)

#: Namespace of troughscan's E57 extension elements (declared in every file troughscan writes).
NAMESPACE_PREFIX = "troughscan"
NAMESPACE_URI = "urn:troughscan:e57:1"

_SIGNATURE = b"ASTM-E57"
_CART = ("cartesianX", "cartesianY", "cartesianZ")
_SPH = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
_COLOR = ("colorRed", "colorGreen", "colorBlue")
_INVALID = ("cartesianInvalidState", "sphericalInvalidState")
_MAPPED = set(_CART) | set(_SPH) | set(_COLOR) | set(_INVALID) | {"intensity", "rowIndex", "columnIndex"}


def _lib():
    try:
        from pye57 import libe57
    except ImportError as exc:  # pragma: no cover - dependency missing
        raise ImportError("E57 support needs the 'pye57' package (pip install pye57)") from exc
    return libe57


def _first_line(exc) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _cast(node):
    """Downcast a generic libE57 node to its concrete type."""
    lib = _lib()
    cast = {
        lib.NodeType.E57_BLOB: lib.BlobNode,
        lib.NodeType.E57_COMPRESSED_VECTOR: lib.CompressedVectorNode,
        lib.NodeType.E57_FLOAT: lib.FloatNode,
        lib.NodeType.E57_INTEGER: lib.IntegerNode,
        lib.NodeType.E57_SCALED_INTEGER: lib.ScaledIntegerNode,
        lib.NodeType.E57_STRING: lib.StringNode,
        lib.NodeType.E57_STRUCTURE: lib.StructureNode,
        lib.NodeType.E57_VECTOR: lib.VectorNode,
    }
    return cast[node.type()](node)


def _child(node, name):
    """Child ``name`` of a structure node (concrete type), or None if undefined."""
    if not node.isDefined(name):
        return None
    return _cast(node.get(name))


def _children(node) -> dict:
    return {c.elementName(): c for c in (_cast(node.get(i)) for i in range(node.childCount()))}


def _number(node, name, default=None):
    c = _child(node, name)
    if c is None or not hasattr(c, "value"):
        return default
    v = c.value()
    return float(v) if not isinstance(v, str) else default


def _string(node, name, default=""):
    c = _child(node, name)
    lib = _lib()
    return c.value() if isinstance(c, lib.StringNode) else default


def _open(path):
    path = check_readable(path)
    with open(path, "rb") as f:
        head = f.read(8)
    if head != _SIGNATURE:
        raise FileFormatError(path, f"not an E57 file (signature {head!r}, expected {_SIGNATURE!r})")
    lib = _lib()
    try:
        return path, lib.ImageFile(str(path), "r")
    except lib.E57Exception as exc:
        raise FileFormatError(path, f"not a readable E57 file: {_first_line(exc)}") from None


def _our_prefix(imf):
    """The prefix this file declares for troughscan's namespace, or None."""
    for i in range(imf.extensionsCount()):
        if imf.extensionsUri(i) == NAMESPACE_URI:
            return imf.extensionsPrefix(i)
    return None


def _data3d(path, imf):
    root = imf.root()
    if not root.isDefined("data3D"):
        raise FileFormatError(path, "E57 file has no data3D section")
    return _cast(root.get("data3D"))


# --------------------------------------------------------------------------------------------------
# reading


def e57_read_bytes(path) -> int:
    """Bytes of memory :func:`read_e57` needs for the file (outputs plus temporary copies)."""
    path, imf = _open(path)
    lib = _lib()
    try:
        total = 0
        data3d = _data3d(path, imf)
        for i in range(data3d.childCount()):
            scan = _cast(data3d.get(i))
            points = _child(scan, "points")
            n = points.childCount()
            fields = _children(lib.StructureNode(points.prototype()))
            per_point = 3 * 24  # decoded coordinates, the (N, 3) points, the copy when invalid points drop
            for name in fields:
                if name in _CART or name in _SPH:
                    continue
                per_point += 8  # every other field is held as 8-byte values while read
            total += n * per_point
        return int(total)
    except lib.E57Exception as exc:
        raise FileFormatError(path, f"not a readable E57 file: {_first_line(exc)}") from None
    finally:
        imf.close()


def read_e57(path, *, stride: int = 1, chunk: int = 1 << 20) -> list[Scan]:
    """Read every scan of an E57 file.

    Parameters
    ----------
    path : path-like
        The ``.e57`` file.
    stride : int
        Keep every ``stride``-th point (1 = all), applied while streaming.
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
    path, imf = _open(path)
    lib = _lib()
    try:
        data3d = _data3d(path, imf)
        prefix = _our_prefix(imf)
        return [_read_scan(path, imf, _cast(data3d.get(i)), i, stride, max(1, int(chunk)), prefix)
                for i in range(data3d.childCount())]
    except lib.E57Exception as exc:
        raise FileFormatError(path, f"corrupt or truncated E57 data: {_first_line(exc)}") from None
    finally:
        imf.close()


def _pose(path, scan, prefix) -> np.ndarray:
    T = np.eye(4)
    pose = _child(scan, "pose")
    if pose is not None:
        rot = _child(pose, "rotation")
        if rot is not None:
            q = [_number(rot, k, d) for k, d in (("w", 1.0), ("x", 0.0), ("y", 0.0), ("z", 0.0))]
            try:
                T[:3, :3] = quaternion_to_matrix(q)
            except InputError as exc:
                raise FileFormatError(path, f"pose rotation quaternion {q} is not a rotation") from None
        tr = _child(pose, "translation")
        if tr is not None:
            T[:3, 3] = [_number(tr, k, 0.0) for k in "xyz"]
    exact = _string(scan, f"{prefix}:poseMatrix", "") if prefix else ""
    if exact:
        from ._common import pose_from_text

        M = pose_from_text(exact, path)
        # Use the exact matrix only while it agrees with the standard pose (another tool may
        # have edited the pose and left our extension stale).
        if np.allclose(M[:3, :3], T[:3, :3], atol=1e-9) and np.array_equal(M[:3, 3], T[:3, 3]):
            T = M
    return T


# pye57 0.4 hands numpy's int64 (type char 'l') to libE57 as a 32-bit C long and decodes garbage;
# 'q' (long long) is the same 64-bit integer and is handled correctly.
_I64 = np.dtype("q")


def _field_dtype(node):
    lib = _lib()
    if isinstance(node, lib.IntegerNode):
        return _I64
    return np.float64


def _read_scan(path, imf, scan, index: int, stride: int, chunk: int, prefix) -> Scan:
    lib = _lib()
    name = _string(scan, "name", "") or f"scan{index}"
    points_node = _child(scan, "points")
    if not isinstance(points_node, lib.CompressedVectorNode):
        raise FileFormatError(path, f"scan {index} ({name!r}) has no 'points' compressed vector")
    n = int(points_node.childCount())
    proto = _children(lib.StructureNode(points_node.prototype()))
    if all(k in proto for k in _CART):
        coords, invalid_field = _CART, "cartesianInvalidState"
    elif all(k in proto for k in _SPH):
        coords, invalid_field = _SPH, "sphericalInvalidState"
    else:
        raise FileFormatError(path, f"scan {index} ({name!r}) has neither cartesianX/Y/Z nor "
                                    f"sphericalRange/Azimuth/Elevation fields (has {sorted(proto)})")

    def wanted(k):
        if k in _CART or k in _SPH:
            return k in coords
        if k in _INVALID:
            return k == invalid_field
        return True

    fields = [k for k, v in proto.items()
              if isinstance(v, (lib.FloatNode, lib.IntegerNode, lib.ScaledIntegerNode)) and wanted(k)]
    skipped = sorted(set(proto) - set(fields))

    n_out = (n + stride - 1) // stride
    out = {k: np.empty(n_out, dtype=_field_dtype(proto[k])) for k in fields}
    bufs = {k: np.empty(min(chunk, max(n, 1)), dtype=_field_dtype(proto[k])) for k in fields}
    vec = lib.VectorSourceDestBuffer()
    for k in fields:
        vec.append(lib.SourceDestBuffer(imf, k, bufs[k], bufs[k].shape[0], True, True))
    got_total, filled = 0, 0
    if n:
        reader = points_node.reader(vec)
        try:
            while True:
                got = int(reader.read())
                if got == 0:
                    break
                first = (-got_total) % stride  # first index in this block that is a multiple of stride
                sel = slice(first, got, stride)
                m = len(range(first, got, stride))
                for k in fields:
                    out[k][filled:filled + m] = bufs[k][sel]
                filled += m
                got_total += got
        finally:
            reader.close()
    if got_total != n:
        raise FileFormatError(path, f"scan {index} ({name!r}): read {got_total} of {n} points (truncated?)")

    a, b, c = (out[k] for k in coords)
    if coords is _SPH:
        rc = a * np.cos(c)
        xyz = np.column_stack([rc * np.cos(b), rc * np.sin(b), a * np.sin(c)])
    else:
        xyz = np.column_stack([a, b, c])
    valid = None
    invalid_count = 0
    if invalid_field in out:
        valid = out[invalid_field] == 0
        invalid_count = int(valid.size - np.count_nonzero(valid))  # among the points kept by stride
    if valid is not None and not valid.all():
        xyz = xyz[valid]
    else:
        valid = None

    def take(arr):
        return arr if valid is None else arr[valid]

    source = {"path": str(path), "format": "e57", "index": index, "guid": _string(scan, "guid", ""),
              "point_count_in_file": n, "coordinates": "cartesian" if coords is _CART else "spherical"}
    for key in ("sensorVendor", "sensorModel", "sensorSerialNumber", "description"):
        if _string(scan, key, ""):
            source[key] = _string(scan, key, "")
    if skipped:
        source["skipped_fields"] = skipped
    if stride > 1:
        source["stride"] = stride

    intensity = None
    if "intensity" in out:
        limits = None
        il = _child(scan, "intensityLimits")
        if il is not None:
            limits = (_number(il, "intensityMinimum"), _number(il, "intensityMaximum"))
            if None in limits:
                limits = None
        if limits is None and isinstance(proto["intensity"], (lib.IntegerNode, lib.ScaledIntegerNode)):
            node = proto["intensity"]
            limits = ((node.scaledMinimum(), node.scaledMaximum()) if isinstance(node, lib.ScaledIntegerNode)
                      else (node.minimum(), node.maximum()))
        intensity, used = normalise_intensity(take(out["intensity"]), limits)
        if used is not None:
            source["intensity_limits"] = used

    color = None
    if all(k in out for k in _COLOR):
        cl = _child(scan, "colorLimits")
        top = None
        if cl is not None:
            top = _number(cl, "colorRedMaximum")
        elif isinstance(proto["colorRed"], lib.IntegerNode):
            top = proto["colorRed"].maximum()
        rgb = np.column_stack([take(out[k]) for k in _COLOR])
        if rgb.dtype.kind == "f" and np.all(np.mod(rgb, 1) == 0):
            rgb = rgb.astype(np.int64)
        color = normalise_color(rgb, None if top is None else max(int(top), 1))

    row = col = None
    grid_shape = None
    if "rowIndex" in out and "columnIndex" in out:
        row = take(out["rowIndex"]).astype(np.int32)
        col = take(out["columnIndex"]).astype(np.int32)
        rows = _number(scan, f"{prefix}:gridRows") if prefix else None
        cols = _number(scan, f"{prefix}:gridColumns") if prefix else None
        if rows is None or cols is None:
            ib = _child(scan, "indexBounds")
            rmax = _number(ib, "rowMaximum") if ib is not None else None
            cmax = _number(ib, "columnMaximum") if ib is not None else None
            rmax = rmax if rmax is not None else (float(row.max()) if row.size else -1.0)
            cmax = cmax if cmax is not None else (float(col.max()) if col.size else -1.0)
            rows, cols = rmax + 1, cmax + 1
        if rows > 0 and cols > 0:
            grid_shape = (int(rows), int(cols))

    extra = {"source": source, "invalid_count": invalid_count}
    for k in fields:
        if k in _MAPPED:
            continue
        node = proto[k]
        key = k.split(":", 1)[1] if prefix and k.startswith(prefix + ":") else k
        extra[key] = _narrow(take(out[k]), node)

    return make_scan(path, xyz, T_world_scan=_pose(path, scan, prefix), row=row, col=col, intensity=intensity,
                color=color, name=name, grid_shape=grid_shape, extra=extra)


def _narrow(values: np.ndarray, node) -> np.ndarray:
    """Store an extra field in the dtype its declared bounds imply (bool, uintN, intN, float32/64)."""
    lib = _lib()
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


# --------------------------------------------------------------------------------------------------
# pose helpers


# --------------------------------------------------------------------------------------------------
# writing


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
    lib = _lib()
    scans = list(scans)
    with atomic_path(path, inputs=inputs) as tmp:
        imf = lib.ImageFile(str(tmp), "w")
        try:
            _write_header(imf)
            data3d = _cast(imf.root().get("data3D"))
            for scan in scans:
                _write_scan(imf, data3d, scan, chunk)
            imf.close()
        except BaseException:
            if imf.isOpen():
                imf.cancel()
            raise


def _write_header(imf) -> None:
    lib = _lib()
    imf.extensionsAdd("", lib.E57_V1_0_URI)
    imf.extensionsAdd(NAMESPACE_PREFIX, NAMESPACE_URI)
    root = imf.root()
    root.set("formatName", lib.StringNode(imf, "ASTM E57 3D Imaging Data File"))
    root.set("guid", lib.StringNode(imf, "{%s}" % uuid.uuid4()))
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
    from .. import __version__

    lib = _lib()
    n = len(scan)
    node = lib.StructureNode(imf)
    node.set("guid", lib.StringNode(imf, "{%s}" % uuid.uuid4()))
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
    from ._common import pose_to_text

    node.set(f"{NAMESPACE_PREFIX}:poseMatrix", lib.StringNode(imf, pose_to_text(T)))

    pts = scan.points
    if n:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        bounds = lib.StructureNode(imf)
        for i, axis in enumerate("xyz"):
            bounds.set(f"{axis}Minimum", lib.FloatNode(imf, float(lo[i])))
            bounds.set(f"{axis}Maximum", lib.FloatNode(imf, float(hi[i])))
        node.set("cartesianBounds", bounds)

    proto = lib.StructureNode(imf)
    columns: dict[str, np.ndarray] = {}
    for i, k in enumerate(_CART):
        lo_i = float(pts[:, i].min()) if n else lib.E57_DOUBLE_MIN
        hi_i = float(pts[:, i].max()) if n else lib.E57_DOUBLE_MAX
        proto.set(k, lib.FloatNode(imf, 0.0 if n == 0 else lo_i, lib.E57_DOUBLE, lo_i, hi_i))
        columns[k] = pts[:, i]

    if scan.intensity is not None:
        inten = np.asarray(scan.intensity)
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

    if scan.color is not None:
        limits = lib.StructureNode(imf)
        for k in ("Red", "Green", "Blue"):
            limits.set(f"color{k}Minimum", lib.IntegerNode(imf, 0))
            limits.set(f"color{k}Maximum", lib.IntegerNode(imf, 255))
        node.set("colorLimits", limits)
        rgb = np.asarray(scan.color, dtype=np.uint8)
        for i, k in enumerate(_COLOR):
            proto.set(k, lib.IntegerNode(imf, 0, 0, 255))
            columns[k] = rgb[:, i]

    if scan.row is not None and scan.col is not None:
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

    codecs = lib.VectorNode(imf, True)
    cv = lib.CompressedVectorNode(imf, proto, codecs)
    node.set("points", cv)
    data3d.append(node)

    cap = max(1, min(chunk, n))
    bufs = {k: np.empty(cap, dtype=_I64 if v.dtype.kind in "iu" and v.dtype.itemsize == 8 else v.dtype)
            for k, v in columns.items()}
    vec = lib.VectorSourceDestBuffer()
    for k in columns:
        vec.append(lib.SourceDestBuffer(imf, k, bufs[k], cap, True, True))
    writer = cv.writer(vec)
    try:
        for start in range(0, n, cap):
            m = min(cap, n - start)
            for k, v in columns.items():
                bufs[k][:m] = v[start:start + m]
            writer.write(m)
    finally:
        writer.close()


def e57_scan_names(path) -> list[str]:
    """Names of the scans in an E57 file, without reading their points."""
    path, imf = _open(path)
    try:
        data3d = _data3d(path, imf)
        return [_string(_cast(data3d.get(i)), "name", "") or f"scan{i}" for i in range(data3d.childCount())]
    finally:
        imf.close()


__all__ = ["read_e57", "write_e57", "e57_read_bytes", "e57_scan_names", "NAMESPACE_URI"]
