"""Helpers shared by the file-format modules: input checks, per-point properties, pose text,
intensity and colour normalisation, memory limits.

Conventions of a :class:`~troughscan.scan.Scan` read from a file:

- ``scan.extra["source"]`` is a dict describing where the scan came from (``path``, ``format`` and
  format-specific facts such as LAS scale/offset or the E57 GUID); it is never written back.
- ``scan.extra["invalid_count"]`` (E57) is the number of points the file flagged invalid and the
  reader dropped.
- every other ``scan.extra`` entry that is an ``(N,)`` numeric array is a per-point property and is
  written back by every format that can hold it.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from pathlib import Path

import numpy as np

from .._validate import finite_rows, transform_matrix
from ..errors import FileFormatError, InputError

#: ``extra`` keys that are metadata, not per-point properties.
META_KEYS = frozenset({"source", "invalid_count"})


class EmptyCloudWarning(UserWarning):
    """A file was read correctly but holds no points (or no scans)."""


def check_readable(path) -> Path:
    """Return ``path`` as a :class:`Path` if it is an existing, non-empty regular file."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(path, "file does not exist")
    if not path.is_file():
        raise FileFormatError(path, "is not a regular file")
    if path.stat().st_size == 0:
        raise FileFormatError(path, "file is empty (0 bytes)")
    return path


def open_npz(path, what: str):
    """Open a troughscan ``.npz`` file (``np.load`` without pickles) for reading, or raise
    :class:`FileFormatError` saying it is not one: numpy would otherwise guess a non-zip file to be
    a pickle and suggest loading it unsafely."""
    import zipfile

    path = check_readable(path)
    if not zipfile.is_zipfile(path):
        raise FileFormatError(path, f"not a {what} (.npz, a zip archive of arrays); this file is not a zip archive")
    return np.load(path, allow_pickle=False)


def point_properties(scan) -> dict:
    """The per-point properties of ``scan.extra``: name → ``(N,)`` numeric or bool array."""
    n = len(scan)
    out = {}
    for name, value in scan.extra.items():
        if name in META_KEYS or not isinstance(value, np.ndarray):
            continue
        if value.shape == (n,) and (value.dtype.kind in "biuf"):
            out[name] = value
    return out


def frame_points(scan, frame: str):
    """``(points, T_world_scan)`` to write for ``frame``: ``"scan"`` the scanner-frame points and
    the pose, ``"world"`` the world-frame points and an identity pose (m)."""
    if frame == "scan":
        return scan.points, scan.T_world_scan
    if frame == "world":
        return scan.points_world(), np.eye(4)
    raise InputError("frame", f"expected 'scan' or 'world', got {frame!r}")


def standard_columns(scan, index_dtype=None) -> dict:
    """The scan's standard per-point columns, whichever it has: ``intensity``, ``red green blue``
    (uint8), ``row col`` (as ``index_dtype``, or as they are)."""
    cols = {}
    if scan.intensity is not None:
        cols["intensity"] = np.asarray(scan.intensity)
    if scan.color is not None:
        c = np.asarray(scan.color, dtype=np.uint8)
        cols["red"], cols["green"], cols["blue"] = c[:, 0], c[:, 1], c[:, 2]
    if scan.row is not None and scan.col is not None:
        cols["row"] = np.asarray(scan.row, dtype=index_dtype)
        cols["col"] = np.asarray(scan.col, dtype=index_dtype)
    return cols


def checked_scan(scan, name: str = "scan"):
    """``scan`` validated for writing (:meth:`~troughscan.scanner.scan.Scan.validate`: its fields
    may have been reassigned since it was built), or :class:`InputError` naming ``name``."""
    from ..scanner.scan import Scan

    if not isinstance(scan, Scan):
        raise InputError(name, f"expected a Scan, got {type(scan).__name__}")
    return scan.validate()


def is_number(tok: str) -> bool:
    """Whether a text token parses as a float."""
    try:
        float(tok)
        return True
    except ValueError:
        return False


def pose_to_text(T: np.ndarray) -> str:
    """16 numbers, row-major, each written with ``repr`` so that reading them back is bit-exact."""
    return " ".join(repr(float(v)) for v in np.asarray(T, dtype=np.float64).ravel())


def pose_from_text(text: str, path) -> np.ndarray:
    """Parse :func:`pose_to_text` output back into a 4×4 float64 matrix."""
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        raise FileFormatError(path, f"unreadable T_world_scan {text!r}") from None
    if len(vals) != 16 or not np.isfinite(vals).all():
        raise FileFormatError(path, f"T_world_scan needs 16 finite numbers, got {text!r}")
    try:
        return transform_matrix(np.array(vals, dtype=np.float64).reshape(4, 4), "T_world_scan")
    except InputError:
        raise FileFormatError(path, "T_world_scan is not a rigid transform") from None


def normalise_intensity(values: np.ndarray, limits=None) -> tuple[np.ndarray, tuple[float, float] | None]:
    """Map raw intensities to 0..1 float32.

    Values already in [0, 1] (troughscan's own files, Faro E57 exports) are kept unchanged, so
    round trips are exact. Otherwise they are mapped linearly from ``limits`` (the file's declared
    range, e.g. E57 ``intensityLimits``) or, without limits, from the data's own min..max.

    Returns
    -------
    intensity : (N,) float32
    used_limits : (min, max) or None
        The raw range mapped to 0..1, None if the values were kept as they were.
    """
    v = np.asarray(values)
    if v.size == 0:
        return v.astype(np.float32), None
    lo, hi = (float(v.min()), float(v.max()))
    if limits is None and lo >= 0.0 and hi <= 1.0:
        return v.astype(np.float32, copy=False), None
    if limits is not None:
        lo_l, hi_l = float(limits[0]), float(limits[1])
        if lo_l == 0.0 and hi_l == 1.0 and lo >= 0.0 and hi <= 1.0:
            return v.astype(np.float32, copy=False), None
        if np.isfinite(lo_l) and np.isfinite(hi_l) and hi_l > lo_l and lo >= lo_l and hi <= hi_l:
            lo, hi = lo_l, hi_l
    if hi <= lo:
        return np.zeros(v.shape, np.float32), (lo, hi)
    return ((v.astype(np.float64) - lo) / (hi - lo)).astype(np.float32), (lo, hi)


def normalise_color(rgb: np.ndarray, max_value=None) -> np.ndarray:
    """Map ``(N, 3)`` colour channels to uint8: 8-bit data kept, 16-bit (or ``max_value``) scaled."""
    c = np.asarray(rgb)
    if c.dtype == np.uint8:
        return c
    if c.dtype.kind == "f":
        if c.size and c.max() <= 1.0:
            return np.clip(np.rint(c * 255.0), 0, 255).astype(np.uint8)
        return np.clip(np.rint(c), 0, 255).astype(np.uint8)
    top = int(c.max()) if c.size else 0
    if max_value is None:
        max_value = 255 if top <= 255 else 65535
    if max_value <= 255:
        return np.clip(c, 0, 255).astype(np.uint8)
    return np.clip(np.rint(c.astype(np.float64) * (255.0 / max_value)), 0, 255).astype(np.uint8)


def physical_memory_bytes() -> int:
    """Physical memory of this machine (bytes); 16 GiB if it cannot be determined."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 16 * 2**30


def available_memory_bytes() -> int | None:
    """Bytes this process can still use: the smaller of the system's ``MemAvailable`` and what the
    cgroup's ``memory.max`` leaves (the rule of the core's allocation checks); None off Linux."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as f_max, open("/sys/fs/cgroup/memory.current") as f_cur:
            found.append(max(0, int(f_max.read().strip()) - int(f_cur.read().strip())))
    except (OSError, ValueError):  # no cgroup v2 limit ("max" is not a number)
        pass
    return min(found) if found else None


def default_max_bytes() -> int:
    """Default limit on the memory one read may need: 80 % of physical memory."""
    return int(0.8 * physical_memory_bytes())


def check_memory(path, need: int, max_bytes) -> None:
    """Raise :class:`FileFormatError` if a read needing ``need`` bytes exceeds ``max_bytes``."""
    limit = default_max_bytes() if max_bytes is None else int(max_bytes)
    if need > limit:
        raise FileFormatError(
            path,
            f"reading it needs about {format_bytes(need)} of memory, more than the limit "
            f"{format_bytes(limit)} (max_bytes); pass a larger max_bytes, or stride=k to keep every "
            f"k-th point",
        )


def format_bytes(n: float) -> str:
    """``1536`` → ``'1.5 KiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024.0
    return f"{n:.1f} TiB"  # pragma: no cover


def check_stride(stride) -> int:
    """Validate the ``stride`` (keep every k-th point) argument."""
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise InputError("stride", f"must be an integer ≥ 1, got {stride!r}")
    return int(stride)


def grid_steps(stride: int) -> tuple[int, int]:
    """``(r, c)``: a strided read of a gridded scan keeps every ``r``-th row and ``c``-th column,
    ``r · c = stride`` with ``r ≤ c`` the divisor nearest √stride (4 → 2×2, 8 → 2×4, 3 → 1×3)."""
    r = max(d for d in range(1, int(math.isqrt(stride)) + 1) if stride % d == 0)
    return r, stride // r


def kept_by_stride(start: int, count: int, stride: int, row=None, col=None) -> np.ndarray:
    """Indices (within a block of ``count`` points starting at point ``start`` of the file) that a
    strided read keeps: with grid indices, the points on every ``r``-th row and ``c``-th column
    (:func:`grid_steps`), so the kept points still form a scanner grid; without, every
    ``stride``-th point."""
    if stride == 1:
        return np.arange(count)
    if row is not None and col is not None:
        r, c = grid_steps(stride)
        return np.flatnonzero((np.asarray(row) % r == 0) & (np.asarray(col) % c == 0))
    return np.arange((-start) % stride, count, stride)


def coarsen_grid(scan, stride: int):
    """Renumber the grid of a scan whose points :func:`kept_by_stride` chose: rows ``row // r``,
    columns ``col // c``, ``grid_shape`` ``(⌈rows/r⌉, ⌈cols/c⌉)`` — the scan as a coarser
    resolution would have recorded it (neighbours on the grid stay neighbours). Returns ``scan``."""
    if stride == 1 or scan.row is None or scan.col is None:
        return scan
    r, c = grid_steps(stride)
    scan.row = (scan.row // r).astype(np.int32)
    scan.col = (scan.col // c).astype(np.int32)
    if scan.grid_shape is not None:
        scan.grid_shape = (-(-int(scan.grid_shape[0]) // r), -(-int(scan.grid_shape[1]) // c))
    if isinstance(scan.extra.get("source"), dict):
        scan.extra["source"]["grid_stride"] = (r, c)
    return scan.validate()


def warn_empty(path, what: str) -> None:
    warnings.warn(f"{path}: {what}", EmptyCloudWarning, stacklevel=3)


_NAME_RE = re.compile(r"[^A-Za-z0-9_]")


def safe_name(name: str) -> str:
    """A property name usable in every format (letters, digits, underscore; not starting with a digit)."""
    s = _NAME_RE.sub("_", str(name))
    if not s or s[0].isdigit():
        s = "p_" + s
    return s


def make_scan(path, points, **fields):
    """Build a :class:`~troughscan.scan.Scan` from reader output, dropping non-finite points.

    Points with NaN/inf coordinates (some exporters write them for "no return") are removed with
    every per-point array, counted in ``extra["invalid_count"]`` and reported by a warning, instead
    of failing the whole file.
    """
    from ..scanner.scan import Scan

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise FileFormatError(path, f"points have shape {pts.shape}, expected (N, 3)")
    ok = finite_rows(pts)
    if not ok.all():
        n = pts.shape[0]
        bad = int(n - ok.sum())
        warnings.warn(f"{path}: dropped {bad} points with NaN/inf coordinates", UserWarning, stacklevel=3)
        pts = pts[ok]
        for key in ("row", "col", "intensity", "color"):
            if fields.get(key) is not None:
                fields[key] = np.asarray(fields[key])[ok]
        extra = dict(fields.get("extra") or {})
        for k, v in list(extra.items()):
            if isinstance(v, np.ndarray) and v.shape[:1] == (n,):
                extra[k] = v[ok]
        extra["invalid_count"] = int(extra.get("invalid_count") or 0) + bad
        fields["extra"] = extra
    try:
        return Scan(points=pts, **fields)
    except InputError as exc:  # what the file holds is not a valid scan: the file's fault, not the caller's
        raise FileFormatError(path, f"invalid scan data: {exc}") from None
