"""One entry point for point clouds in every format: :func:`read_scans` and :func:`write_scans`.

The format comes from the extension:

======================  ========  ==========================================================
extension               format    scans per file; exactness
======================  ========  ==========================================================
``.e57``                E57       any number, each with its pose; float64 bit-exact
``.ply``                PLY       one; float64 bit-exact (float32 files read exactly)
``.las`` ``.laz``       LAS/LAZ   one; quantised to the file's scale (default 0.01 mm)
``.xyz`` ``.txt``       text      one; bit-exact (repr precision)
``.csv`` ``.asc``
``.pts``                PTS       one per block; world frame, no pose; bit-exact coordinates
======================  ========  ==========================================================

Single-cloud formats given several scans write them merged in the world frame with a per-point
``scan_index`` (see :func:`concatenate_scans`); given one scan they write its scanner-frame points and
keep its pose in the header (``frame="world"`` writes world coordinates instead).

Units: files are metres unless ``units=`` says otherwise; with ``units=None`` a cloud whose extent
looks like millimetres raises :class:`~troughscan.io.units.UnitsError` (see
:mod:`troughscan.io.units`). Memory: :func:`estimate_read_bytes` says what a read needs, and
:func:`read_scans` refuses (clear :class:`~troughscan.errors.FileFormatError`) a read above
``max_bytes`` (default 80 % of physical memory) — use ``stride`` to subsample while streaming.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError
from ..scanner.scan import Scan
from ._common import (
    check_memory,
    check_readable,
    check_stride,
    coarsen_grid,
    kept_by_stride,
    point_properties,
    warn_empty,
)
from .units import check_cloud_units, scale_scans

__all__ = [
    "CLOUD_FORMATS",
    "cloud_format",
    "concatenate_scans",
    "estimate_read_bytes",
    "read_cloud",
    "read_points",
    "read_scans",
    "subsample",
    "write_scans",
]

#: Extension → format name of every point-cloud format :func:`read_scans` knows.
CLOUD_FORMATS = {
    ".e57": "e57",
    ".ply": "ply",
    ".las": "las",
    ".laz": "las",
    ".xyz": "xyz",
    ".txt": "xyz",
    ".csv": "xyz",
    ".asc": "xyz",
    ".pts": "pts",
}


def cloud_format(path) -> str:
    """Format name for ``path`` from its extension, or :class:`FileFormatError` if unknown."""
    ext = Path(path).suffix.lower()
    if ext not in CLOUD_FORMATS:
        raise FileFormatError(
            path, f"unknown point-cloud extension {ext or '(none)'!r}; known: {' '.join(sorted(CLOUD_FORMATS))}"
        )
    return CLOUD_FORMATS[ext]


def estimate_read_bytes(path) -> int:
    """Bytes of memory :func:`read_scans` needs to read ``path`` whole (stride 1); header-only for
    E57, PLY and LAS (fast on huge files), from the first lines' length for text."""
    fmt = cloud_format(path)
    check_readable(path)
    if fmt == "e57":
        from .e57 import e57_read_bytes

        return e57_read_bytes(path)
    if fmt == "ply":
        from .ply import ply_read_bytes

        return ply_read_bytes(path)
    if fmt == "las":
        from .las import las_read_bytes

        return las_read_bytes(path)
    from .xyz import xyz_read_bytes

    return xyz_read_bytes(path)


def read_scans(path, units=None, *, stride: int = 1, max_bytes=None) -> list[Scan]:
    """Read every scan of a point-cloud file.

    Parameters
    ----------
    path : path-like
        ``.e57``, ``.ply``, ``.las``, ``.laz``, ``.xyz``, ``.txt``, ``.csv``, ``.asc`` or ``.pts``.
    units : {"m", "mm", "cm", "um", "in", "ft"} or None
        Unit of the file's coordinates; the scans are returned in metres. ``None``: metres, and a
        millimetre-looking extent raises :class:`~troughscan.io.units.UnitsError`.
    stride : int
        Keep about one point in ``stride`` (streamed for E57 and LAS; applied after reading
        otherwise). A scan with row/column indices keeps every ``r``-th row and ``c``-th column of its
        grid (``r · c = stride``, 4 → 2×2) with the indices and ``grid_shape`` renumbered to that
        coarser grid, so strided scans can still be registered; otherwise every ``stride``-th point.
    max_bytes : int, optional
        Refuse reads needing more memory than this (default 80 % of physical memory).

    Returns
    -------
    list of Scan
        Points in each scanner frame (m), ``T_world_scan`` the file's pose (identity if none),
        ``extra["source"]`` describing the file. A file that validly holds no points gives scans
        with zero points (or, for an E57 without scans, an empty list), with an
        :class:`~troughscan.io._common.EmptyCloudWarning`.

    Raises
    ------
    FileFormatError
        Unknown extension; missing, empty, truncated, corrupt or wrong-format file; missing
        fields; memory above ``max_bytes``.
    """
    stride = check_stride(stride)
    fmt = cloud_format(path)
    path = check_readable(path)
    check_memory(path, estimate_read_bytes(path) // stride, max_bytes)
    if fmt == "e57":
        from .e57 import read_e57

        scans = read_e57(path, stride=stride)
    elif fmt == "las":
        from .las import read_las

        scans = [read_las(path, stride=stride)]
    else:
        if fmt == "ply":
            from .ply import read_scan_ply

            scans = [read_scan_ply(path)]
        elif fmt == "pts":
            from .xyz import read_pts

            scans = read_pts(path)
        else:
            from .xyz import read_xyz

            scans = [read_xyz(path)]
        if stride > 1:
            scans = [subsample(s, stride) for s in scans]
    if not scans:
        warn_empty(path, "the file holds no scans")
    for s in scans:
        if len(s) == 0:
            warn_empty(path, f"scan {s.name!r} has no points")
    factor = check_cloud_units(path, [s.points for s in scans], units)
    scale_scans(scans, factor, units)
    return scans


def read_cloud(path, units=None, *, stride: int = 1, max_bytes=None) -> Scan:
    """Read a file as one cloud: its only scan, or all its scans merged in the world frame."""
    scans = read_scans(path, units, stride=stride, max_bytes=max_bytes)
    if not scans:
        raise FileFormatError(path, "the file holds no scans")
    return scans[0] if len(scans) == 1 else concatenate_scans(scans)


def read_points(path, units=None, *, stride: int = 1, max_bytes=None) -> tuple[np.ndarray, dict]:
    """Read any cloud file as world-frame points and per-point properties.

    Returns ``(points, properties)``: ``(N, 3)`` float64 in the world frame (each scan mapped by its
    pose; m) and a dict name → ``(N,)`` array of the per-point properties the file carries
    (``intensity``, ``row``, ``col``, ``part``, …). What every CLI command that takes a cloud uses.
    """
    scan = read_cloud(path, units, stride=stride, max_bytes=max_bytes)
    n = len(scan)
    props = {k: v for k, v in scan.extra.items() if isinstance(v, np.ndarray) and v.shape == (n,)}
    for name in ("intensity", "row", "col"):
        v = getattr(scan, name)
        if v is not None:
            props[name] = np.asarray(v)
    return scan.points_world(), props


def subsample(scan: Scan, stride: int) -> Scan:
    """About one point in ``stride`` of ``scan`` with all its per-point data (a new Scan).

    A scan with row/column indices keeps every ``r``-th row and ``c``-th column of its grid
    (``r · c = stride``, :func:`~troughscan.io._common.grid_steps`) renumbered to the coarser grid,
    as a coarser scanner resolution would have recorded it, so it can still be registered; a scan
    without keeps every ``stride``-th point.
    """
    stride = check_stride(stride)
    n = len(scan)
    keep = kept_by_stride(0, n, stride, scan.row, scan.col)
    extra = {k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == (n,) else v) for k, v in scan.extra.items()}
    if isinstance(extra.get("source"), dict):
        extra["source"] = dict(extra["source"])
    out = Scan(
        points=scan.points[keep],
        T_world_scan=scan.T_world_scan,
        row=None if scan.row is None else scan.row[keep],
        col=None if scan.col is None else scan.col[keep],
        intensity=None if scan.intensity is None else scan.intensity[keep],
        color=None if scan.color is None else scan.color[keep],
        name=scan.name,
        grid_shape=scan.grid_shape,
        extra=extra,
    )
    return coarsen_grid(out, stride)


def concatenate_scans(scans, name: str = "merged") -> Scan:
    """Concatenate scans in the world frame (identity pose) with a per-point ``scan_index``, each
    mapped by its own ``T_world_scan``; every point is kept, finite or not.

    Intensity, colour, row/col and per-point properties are kept when every scan has them; row/col
    then refer to each point's own scan (``extra["scan_index"]``). ``extra["scan_names"]`` lists
    the names in index order.
    """
    scans = list(scans)
    if not scans:
        raise InputError("scans", "nothing to merge")
    idx_dtype = np.uint16 if len(scans) < 2**16 else np.uint32

    def common(get):
        vals = [get(s) for s in scans]
        return None if any(v is None for v in vals) else np.concatenate(vals)

    props = [point_properties(s) for s in scans]
    shared = set(props[0]).intersection(*props[1:]) if props else set()
    extra = {k: np.concatenate([p[k] for p in props]) for k in sorted(shared)}
    extra["scan_index"] = np.concatenate([np.full(len(s), i, idx_dtype) for i, s in enumerate(scans)])
    extra["scan_names"] = [s.name for s in scans]
    return Scan(
        points=np.concatenate([s.points_world() for s in scans]) if scans else np.zeros((0, 3)),
        row=common(lambda s: s.row),
        col=common(lambda s: s.col),
        intensity=common(lambda s: s.intensity),
        color=common(lambda s: s.color),
        name=name,
        extra=extra,
    )


def write_scans(path, scans, *, frame=None, binary: bool = True, las_scale=None, inputs=()) -> None:
    """Write scans in the format given by the extension, atomically (never over an input).

    Parameters
    ----------
    path : path-like
        Target file; see :data:`CLOUD_FORMATS`.
    scans : Scan or sequence of Scan
        Points in each scanner frame (m) with their poses.
    frame : {"scan", "world"} or None
        ``"scan"``: scanner-frame points plus the pose (E57 always; single-cloud formats with one
        scan by default). ``"world"``: world-frame points, identity pose (single-cloud formats with
        several scans, which are merged; PTS always).
    binary : bool
        PLY encoding (binary little-endian, or ASCII).
    las_scale : float, optional
        LAS coordinate resolution (m); see :func:`troughscan.io.las.choose_quantisation`.
    inputs : sequence of path-like
        Files that were read to produce ``scans``; writing over one of them is refused.
    """
    if isinstance(scans, Scan):
        scans = [scans]
    scans = list(scans)
    for i, s in enumerate(scans):
        if not isinstance(s, Scan):
            raise InputError("scans", f"item {i} is a {type(s).__name__}, not a Scan")
    if frame not in (None, "scan", "world"):
        raise InputError("frame", f"expected 'scan', 'world' or None, got {frame!r}")
    fmt = cloud_format(path)
    if not scans:
        raise InputError("scans", f"nothing to write to {path}")
    if fmt == "e57":
        from .e57 import write_e57

        if frame == "world":
            scans = [_to_world(s) for s in scans]
        write_e57(path, scans, inputs=inputs)
        return
    if fmt == "pts":
        from .xyz import write_pts

        if frame == "scan" and any(not np.array_equal(s.T_world_scan, np.eye(4)) for s in scans):
            raise InputError("frame", "PTS has no pose: it is written in the world frame")
        write_pts(path, scans, inputs=inputs)
        return
    if len(scans) > 1:
        if frame == "scan":
            raise InputError(
                "frame",
                f"{fmt.upper()} holds one cloud: several scans are written merged in "
                "the world frame (frame='world'); use E57 to keep each scan and pose",
            )
        scan, frame = concatenate_scans(scans), "scan"
    else:
        scan, frame = scans[0], frame or "scan"
    if fmt == "ply":
        from .ply import write_scan_ply

        write_scan_ply(path, scan, binary=binary, frame=frame, inputs=inputs)
    elif fmt == "las":
        from .las import write_las

        write_las(path, scan, frame=frame, scale=las_scale, inputs=inputs)
    else:
        from .xyz import write_xyz

        write_xyz(path, scan, frame=frame, delimiter="," if Path(path).suffix.lower() == ".csv" else " ", inputs=inputs)


def _to_world(scan: Scan) -> Scan:
    return Scan(
        points=scan.points_world(),
        row=scan.row,
        col=scan.col,
        intensity=scan.intensity,
        color=scan.color,
        name=scan.name,
        grid_shape=scan.grid_shape,
        extra=dict(scan.extra),
    )
