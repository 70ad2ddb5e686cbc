"""LAS/LAZ point clouds through ``laspy`` (LAZ compression by the ``lazrs`` backend).

LAS stores coordinates **quantised**: ``x = X · scale + offset`` with 32-bit integers ``X``. A
float64 cloud written to LAS therefore comes back within ``scale / 2`` of what was written, not
bit-exact (PLY, E57 and XYZ are the lossless formats). troughscan writes with

- ``scale`` = :data:`DEFAULT_SCALE_M` (0.01 mm) on all axes unless given; raised to the next power
  of ten if the cloud's extent would overflow the 32-bit integers,
- ``offset`` = the cloud's minimum rounded down to a multiple of 1000·scale, so georeferenced
  coordinates (1e6 m) lose nothing beyond the scale,

and a file read by :func:`read_las` remembers its own scale/offset (``extra["source"]``), so
writing it again re-encodes exactly the same integers (read → write → read is bit-exact).

Intensity is LAS's uint16 (0..65535 ↔ 0..1, so quantised to 1/65535); colour is LAS's 16-bit RGB
(uint8 · 257); ``row``/``col`` and every other per-point property go into LAS 1.4 *extra bytes*
with their dtype. Pose, name and grid shape are kept in a troughscan VLR.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError
from ._atomic import atomic_path
from ._common import (
    available_memory_bytes,
    check_readable,
    check_stride,
    checked_scan,
    coarsen_grid,
    format_bytes,
    frame_points,
    kept_by_stride,
    make_scan,
    normalise_color,
    point_properties,
    safe_name,
)

#: Default coordinate resolution written to LAS (m).
DEFAULT_SCALE_M = 1e-5

_VLR_USER = "troughscan"
_VLR_POSE, _VLR_NAME, _VLR_GRID = 1, 2, 3
_INT32_MAX = 2**31 - 1
_STANDARD_EXTRA = (
    "classification",
    "gps_time",
    "user_data",
    "point_source_id",
    "return_number",
    "number_of_returns",
    "scan_angle",
    "scan_angle_rank",
)


def _laspy():
    try:
        import laspy
    except ImportError as exc:  # pragma: no cover - dependency missing
        raise ImportError("LAS/LAZ support needs 'laspy[lazrs]' (pip install 'laspy[lazrs]')") from exc
    return laspy


def _open(path):
    path = check_readable(path)
    with open(path, "rb") as f:
        sig = f.read(4)
    if sig != b"LASF":
        raise FileFormatError(path, f"not a LAS/LAZ file (signature {sig!r}, expected b'LASF')")
    _check_header_counts(path)
    laspy = _laspy()
    try:
        return path, laspy.open(str(path))
    except Exception as exc:
        raise FileFormatError(path, f"not a readable LAS/LAZ file ({type(exc).__name__}: {exc})") from None


def _check_header_counts(path: Path) -> None:
    """Refuse a header whose counts the file cannot hold, before laspy reads them: it loops over the
    announced VLRs and EVLRs (a corrupt count of 1.7e9 VLRs ran for minutes, growing gigabytes)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(375)
    if len(head) < 227:
        raise FileFormatError(path, f"truncated LAS header ({len(head)} bytes, at least 227 needed)")
    header_size, data_offset, n_vlr = struct.unpack_from("<HII", head, 94)
    fmt, record_len, legacy_count = struct.unpack_from("<BHI", head, 104)
    if not 227 <= header_size <= data_offset <= size:
        raise FileFormatError(
            path, f"header size {header_size} and point data offset {data_offset} do not fit the file ({size} bytes)"
        )
    if n_vlr * 54 > data_offset - header_size:  # a VLR header alone is 54 bytes
        raise FileFormatError(path, f"header announces {n_vlr} VLRs, more than fit before the point data")
    count = legacy_count
    if head[25] >= 4 and len(head) >= 255:  # LAS 1.4: extended VLRs and the 64-bit point count
        evlr_start, n_evlr, count = struct.unpack_from("<QIQ", head, 235)
        count = count or legacy_count
        if n_evlr and (evlr_start > size or n_evlr * 60 > size - evlr_start):
            raise FileFormatError(path, f"header announces {n_evlr} extended VLRs that the file cannot hold")
    if fmt & 0x80:
        _check_laz_chunk_table(path, header_size, n_vlr, data_offset, count, size)
    elif count * record_len > size - data_offset:  # uncompressed: records are fixed-size
        raise FileFormatError(
            path, f"header announces {count} points of {record_len} bytes, more than the file's {size} bytes hold"
        )


def _check_laz_chunk_table(path: Path, header_size: int, n_vlr: int, data_offset: int, count: int, size: int) -> None:
    """Refuse a LAZ chunk table the file cannot hold: the decompressor allocates what the table
    announces (its number of chunks, each chunk's bytes) before reading it, and corrupt counts
    (4e9 chunks: 68 GB; one chunk of 89 GB) aborted the process.

    LAZ: the point data starts with the int64 offset of the chunk table (−1: stored in the file's
    last 8 bytes); the table starts with ``version`` (uint32, 0) and ``number_of_chunks`` (uint32),
    then the compressed (points, bytes) of every chunk, decoded here with the ``laszip`` VLR.
    """
    import lazrs

    with open(path, "rb") as f:
        head = f.read(data_offset + 8)
        (table,) = struct.unpack_from("<q", head, data_offset) if len(head) >= data_offset + 8 else (None,)
        if table == -1 and size >= 8:
            f.seek(size - 8)
            (table,) = struct.unpack("<q", f.read(8))
        if table is None or not data_offset + 8 <= table <= size - 8:
            raise FileFormatError(path, f"LAZ chunk table offset {table} outside the point data (file: {size} bytes)")
        f.seek(table)
        version, chunks = struct.unpack("<II", f.read(8))
        # every chunk holds at least one point and at least one byte of the file
        if version != 0 or chunks > min(max(count, 1), size - data_offset):
            raise FileFormatError(path, f"corrupt LAZ chunk table (version {version}, {chunks} chunks, {count} points)")
        record = _laszip_vlr(head, header_size, n_vlr, data_offset)
        if record is None:
            raise FileFormatError(path, "compressed (LAZ) point data without its 'laszip encoded' VLR")
        f.seek(data_offset)
        try:
            vlr = lazrs.LazVlr(record)
            entries = lazrs.read_chunk_table(f, vlr)
        except Exception as exc:  # lazrs raises its own errors (LazrsError, ValueError, OSError)
            raise FileFormatError(path, f"corrupt LAZ chunk table ({type(exc).__name__}: {exc})") from None
    if entries is None:
        return
    if sum(b for _, b in entries) > size - data_offset:
        raise FileFormatError(path, "corrupt LAZ chunk table (its chunks do not fit the file)")
    # the decompressor allocates a whole chunk (chunk_size points) however few points the file has
    largest = max([p for p, _ in entries] + [0 if vlr.uses_variable_size_chunks() else int(vlr.chunk_size())])
    need, available = largest * int(vlr.item_size()), available_memory_bytes()
    if available is not None and need > 0.5 * available:
        raise FileFormatError(
            path,
            f"LAZ chunks of {largest} points need {format_bytes(need)} each to decompress, "
            f"{format_bytes(available)} available (a corrupt chunk size?)",
        )


def _laszip_vlr(head: bytes, header_size: int, n_vlr: int, data_offset: int) -> bytes | None:
    """The record data of the ``laszip encoded`` VLR (id 22204), or None."""
    p = header_size
    for _ in range(n_vlr):
        if p + 54 > data_offset:
            return None
        user_id = head[p + 2 : p + 18].split(b"\0")[0]
        record_id, length = struct.unpack_from("<HH", head, p + 18)
        if user_id == b"laszip encoded" and record_id == 22204:
            return head[p + 54 : p + 54 + length]
        p += 54 + length
    return None


def las_read_bytes(path) -> int:
    """Bytes of memory :func:`read_las` needs (raw records plus float64 coordinates and copies)."""
    path, reader = _open(path)
    with reader:
        h = reader.header
        return int(h.point_count * (h.point_format.size + 24 + 24))


def read_las(path, *, stride: int = 1, chunk: int = 1 << 21):
    """Read a LAS or LAZ file as one :class:`~troughscan.scan.Scan`.

    Parameters
    ----------
    path : path-like
        ``.las`` or ``.laz``.
    stride : int
        Keep about one point in ``stride``, applied while streaming chunks: every ``r``-th row and
        ``c``-th column when the file has troughscan's ``row``/``col`` dimensions (renumbered to that
        coarser grid; see :func:`troughscan.io.read_scans`), else every ``stride``-th point.
    chunk : int
        Points decoded per block.

    Returns
    -------
    Scan
        Points as stored (``X · scale + offset``, float64, m), pose from troughscan's VLR
        (identity otherwise).
    """
    stride = check_stride(stride)
    path, reader = _open(path)
    try:
        with reader:
            h = reader.header
            n = int(h.point_count)
            dims = list(h.point_format.dimension_names)
            extra_dims = list(h.point_format.extra_dimension_names)
            has_rgb = all(d in dims for d in ("red", "green", "blue"))
            keep_std = [d for d in _STANDARD_EXTRA if d in dims]
            pieces = _stream_points(path, reader, n, has_rgb, keep_std + extra_dims, stride, chunk)
            vlrs = list(h.vlrs)
        with open(path, "rb") as f:  # LAZ sets bit 7 of the point-format byte (offset 104)
            f.seek(104)
            compressed = bool(f.read(1)[0] & 0x80)
    except FileFormatError:
        raise
    except Exception as exc:
        raise FileFormatError(path, f"corrupt or truncated LAS/LAZ data ({type(exc).__name__}: {exc})") from None

    def cat(key, shape_tail=()):
        parts = pieces[key]
        return np.concatenate(parts) if parts else np.zeros((0, *shape_tail))

    points = cat("xyz", (3,)).reshape(-1, 3)
    T, name, grid_shape = _troughscan_vlrs(vlrs, Path(path).stem)
    source = {
        "path": str(path),
        "format": "laz" if compressed else "las",
        "version": str(h.version),
        "point_format": int(h.point_format.id),
        "scale": np.asarray(h.scales, dtype=np.float64).copy(),
        "offset": np.asarray(h.offsets, dtype=np.float64).copy(),
    }
    if stride > 1:
        source["stride"] = stride
    inten = cat("intensity")
    intensity = (inten.astype(np.float64) / 65535.0).astype(np.float32) if inten.size or n == 0 else None
    color = normalise_color(cat("rgb", (3,)).astype(np.uint16)) if has_rgb else None
    row, col, extra = _grid_and_extra(cat, extra_dims, keep_std, source)
    scan = make_scan(
        path,
        points,
        T_world_scan=T,
        row=row,
        col=col,
        intensity=intensity,
        color=color,
        name=name,
        grid_shape=grid_shape,
        extra=extra,
    )
    return coarsen_grid(scan, stride)


def _stream_points(path, reader, n: int, has_rgb: bool, other_dims: list, stride: int, chunk: int) -> dict:
    """Every ``stride``-th point's coordinates (m), intensity, RGB and ``other_dims``, as lists of
    chunk arrays by key (``"xyz"``, ``"intensity"``, ``"rgb"``, dimension names)."""
    pieces: dict[str, list] = {k: [] for k in ["xyz", "intensity", "rgb", *other_dims]}
    seen = 0
    gridded = "row" in other_dims and "col" in other_dims
    for pts in reader.chunk_iterator(chunk):
        m = len(pts)
        grid = (np.asarray(pts["row"]), np.asarray(pts["col"])) if gridded else (None, None)
        sel = kept_by_stride(seen, m, stride, *grid)
        seen += m
        xyz = np.column_stack([np.asarray(getattr(pts, c), dtype=np.float64)[sel] for c in "xyz"])
        pieces["xyz"].append(xyz)
        pieces["intensity"].append(np.asarray(pts.intensity)[sel])
        if has_rgb:
            pieces["rgb"].append(np.column_stack([np.asarray(pts[c])[sel] for c in ("red", "green", "blue")]))
        for d in other_dims:
            pieces[d].append(np.asarray(pts[d])[sel].copy())
    if seen != n:
        raise FileFormatError(path, f"read {seen} of the {n} points the header announces (truncated?)")
    return pieces


def _troughscan_vlrs(vlrs, default_name: str):
    """``(T_world_scan, name, grid_shape)`` from troughscan's VLRs (identity, ``default_name``, None
    where absent)."""
    T, name, grid_shape = np.eye(4), default_name, None
    for v in vlrs:
        if getattr(v, "user_id", "") != _VLR_USER:
            continue
        data = bytes(v.record_data)
        if v.record_id == _VLR_POSE and len(data) == 128:
            T = np.array(struct.unpack("<16d", data)).reshape(4, 4)
        elif v.record_id == _VLR_NAME:
            name = data.decode("utf-8", "replace")
        elif v.record_id == _VLR_GRID and len(data) == 16:
            grid_shape = tuple(int(x) for x in struct.unpack("<2q", data))
    return T, name, grid_shape


def _grid_and_extra(cat, extra_dims: list, keep_std: list, source: dict):
    """``(row, col, extra)``: grid indices from the ``row``/``col`` extra dimensions (both or
    neither), every other extra dimension and the non-zero standard fields in ``extra``."""
    extra = {"source": source}
    row = col = None
    for d in extra_dims:
        arr = cat(d)
        if d == "row":
            row = arr.astype(np.int32)
        elif d == "col":
            col = arr.astype(np.int32)
        else:
            extra[d] = arr
    for d in keep_std:
        arr = cat(d)
        if arr.size and np.any(arr != 0):  # all-zero standard fields carry nothing
            extra[d] = np.asarray(arr)
    if row is None or col is None:
        if row is not None:
            extra["row"] = row
        if col is not None:
            extra["col"] = col
        row = col = None
    return row, col, extra


def choose_quantisation(points: np.ndarray, scale=None) -> tuple[np.ndarray, np.ndarray]:
    """LAS ``scale`` and ``offset`` (per axis, m) for ``points``.

    ``scale`` defaults to :data:`DEFAULT_SCALE_M`, raised by powers of ten until the cloud's extent
    fits the signed 32-bit integers; ``offset`` is the minimum rounded down to a multiple of
    ``1000 · scale`` (so it is exactly representable and the integers stay non-negative).
    """
    s = DEFAULT_SCALE_M if scale is None else float(scale)
    if not np.isfinite(s) or s <= 0:
        raise InputError("scale", f"must be a positive number, got {scale!r}")
    pts = np.asarray(points, dtype=np.float64)
    lo = pts.min(axis=0) if pts.shape[0] else np.zeros(3)
    hi = pts.max(axis=0) if pts.shape[0] else np.zeros(3)
    while True:
        step = 1000.0 * s
        offset = np.floor(lo / step) * step
        if np.all((hi - offset) / s < _INT32_MAX - 1):
            break
        if scale is not None:
            raise InputError(
                "scale",
                f"{s} m is too fine for a cloud spanning {float((hi - lo).max()):.6g} m in LAS's 32-bit integers",
            )
        s *= 10.0
    return np.full(3, s), offset


def write_las(path, scan, *, frame: str = "scan", scale=None, compress=None, inputs=()) -> None:
    """Write one scan as LAS 1.4 (point format 6, or 7 with colour), atomically.

    Parameters
    ----------
    path : path-like
        ``.las`` or ``.laz`` (LAZ compression by lazrs).
    scan : Scan
        The cloud. If it was read from LAS and ``scale`` is None, its own scale and offset are
        reused so the stored integers are unchanged.
    frame : {"scan", "world"}
        Write the scanner-frame points and the pose (VLR), or the world-frame points.
    scale : float, optional
        Coordinate resolution (m); see :func:`choose_quantisation`.
    compress : bool, optional
        Force LAZ on/off; default from the extension.
    """
    laspy = _laspy()
    pts, T = frame_points(checked_scan(scan), frame)
    src = scan.extra.get("source") if isinstance(scan.extra.get("source"), dict) else {}
    if scale is None and src.get("format") in ("las", "laz") and "scale" in src and frame == "scan":
        scales = np.asarray(src["scale"], dtype=np.float64)
        offsets = np.asarray(src["offset"], dtype=np.float64)
    else:
        scales, offsets = choose_quantisation(pts, scale)
    ints = np.rint((pts - offsets) / scales) if pts.shape[0] else np.zeros((0, 3))
    if ints.size and (np.abs(ints).max() > _INT32_MAX):
        raise InputError("scan", "coordinates do not fit LAS's 32-bit integers with this scale/offset")

    has_rgb = scan.color is not None
    header = laspy.LasHeader(point_format=7 if has_rgb else 6, version="1.4")
    header.scales = scales
    header.offsets = offsets
    extras = {}
    if scan.row is not None and scan.col is not None:
        extras["row"] = np.asarray(scan.row, dtype=np.int32)
        extras["col"] = np.asarray(scan.col, dtype=np.int32)
    std_dims = set(header.point_format.dimension_names)
    std = {}
    for name, arr in point_properties(scan).items():
        if name in std_dims and name in _STANDARD_EXTRA:
            std[name] = arr
            continue
        key = safe_name(name)[:32]
        if key in extras or key in std_dims:
            continue
        extras[key] = arr.astype(np.uint8) if arr.dtype == bool else arr
    header.add_extra_dims([laspy.ExtraBytesParams(name=k, type=v.dtype) for k, v in extras.items()])
    header.vlrs.append(laspy.VLR(_VLR_USER, _VLR_POSE, "T_world_scan", struct.pack("<16d", *np.asarray(T).ravel())))
    if scan.name:
        header.vlrs.append(laspy.VLR(_VLR_USER, _VLR_NAME, "name", scan.name.encode("utf-8")))
    if scan.grid_shape is not None:
        grid = struct.pack("<2q", *map(int, scan.grid_shape))
        header.vlrs.append(laspy.VLR(_VLR_USER, _VLR_GRID, "grid_shape", grid))

    las = laspy.LasData(header)
    n = pts.shape[0]
    las.points = laspy.ScaleAwarePointRecord.zeros(n, header=header)
    las.X, las.Y, las.Z = (ints[:, i].astype(np.int32) for i in range(3))
    if scan.intensity is not None:
        inten = np.rint(np.asarray(scan.intensity, dtype=np.float64) * 65535.0)
        las.intensity = np.clip(inten, 0, 65535).astype(np.uint16)
    if has_rgb:
        c = np.asarray(scan.color, dtype=np.uint16) * 257
        las.red, las.green, las.blue = c[:, 0], c[:, 1], c[:, 2]
    for k, v in extras.items():
        las[k] = v
    for k, v in std.items():
        las[k] = v
    if compress is None:
        compress = str(path).lower().endswith(".laz")
    with atomic_path(path, inputs=inputs) as tmp, open(tmp, "wb+") as out:
        # a stream, not a path: laspy picks compression from a path's extension, and tmp has none
        las.write(out, do_compress=bool(compress), laz_backend=laspy.LazBackend.Lazrs if compress else None)
