"""One scan: what a terrestrial laser scanner exports, plus (when simulated) the ground truth.

Frames: ``points`` are in the scanner's own frame (origin at the scanner centre, z up along the
scanner's vertical axis, x toward azimuth 0); ``T_world_scan`` maps them to the world (collector)
frame: ``p_world = T_world_scan @ p_scan``. Metres, radians.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .._validate import points_array, transform_matrix
from ..errors import InputError
from ..geometry.transforms import apply

#: Largest row/column index a scan can hold: every format stores them as signed 32-bit integers.
MAX_GRID_INDEX = 2**31 - 1


class ArtifactFlag:
    """Bits of :attr:`ScanTruth.flags`: which error mechanism altered a simulated point."""

    MIXED_PIXEL = 1  #: beam footprint straddled a depth edge; range is a blend of surfaces
    SPECULAR = 2  #: near-normal incidence on a partially specular surface (paper Fig. 3)
    MULTIPATH = 4  #: multiple reflection at a rib/shell corner: range too long (Figs. 10–12)


@dataclass
class ScanTruth:
    """Ground truth the simulator knows about every point of a scan (row-aligned with the points).

    The per-point fields (``point_world`` … ``flags``) are None for a scan simulated without them
    (``truth=False``: a campaign written without its ground truth); the pose and range offset are
    always there.

    Attributes
    ----------
    point_world : (N, 3) float64
        The true hit point on the scene (world/collector frame, m), before any error.
    part : (N,) uint8
        :class:`~troughscan.parts.Part` of the surface hit.
    triangle : (N,) int64
        Index of the triangle hit in the scene mesh.
    incidence : (N,) float64
        Angle between the beam and the surface normal (rad).
    range : (N,) float64
        True range from the scanner centre to the hit (m).
    flags : (N,) uint8
        :class:`ArtifactFlag` bits.
    T_world_scan : (4, 4) float64
        The true pose of the scanner.
    range_offset : float
        The scan's systematic range offset (m), constant over the scan.
    """

    point_world: np.ndarray | None
    part: np.ndarray | None
    triangle: np.ndarray | None
    incidence: np.ndarray | None
    range: np.ndarray | None
    flags: np.ndarray | None
    T_world_scan: np.ndarray
    range_offset: float = 0.0

    @property
    def has_points(self) -> bool:
        """Whether the truth of every point is here (not a scan simulated with ``truth=False``)."""
        return self.point_world is not None

    def require_points(self, scan_name: str) -> ScanTruth:
        """``self`` when the truth of every point is here; else :class:`InputError` naming the scan (a
        writer or store asked for the truth of a scan simulated with ``truth=False``)."""
        if not self.has_points:
            raise InputError("truth", f"scan {scan_name!r} was simulated without its per-point truth (truth=False)")
        return self


@dataclass
class Scan:
    """A single scanner station's point cloud.

    Attributes
    ----------
    points : (N, 3) float64
        Measured points in the scanner frame (m).
    T_world_scan : (4, 4) float64
        Pose of the scanner in the world frame as known (approximate for field data; registration
        refines it). Identity if unknown.
    row, col : (N,) int32 or None
        Grid indices of each point in the scanner's row/column grid, when the source has them.
    intensity : (N,) float32 or None
        Return intensity, 0..1.
    color : (N, 3) uint8 or None
        RGB, when the source has it.
    name : str
        Station or file name.
    grid_shape : (rows, cols) or None
        Shape of the full scanner grid the row/column indices refer to.
    truth : ScanTruth or None
        Ground truth when the scan is simulated.
    extra : dict
        Other per-point properties read from a file (name → (N,) array) and source information.
    """

    points: np.ndarray
    T_world_scan: np.ndarray = field(default_factory=lambda: np.eye(4))
    row: np.ndarray | None = None
    col: np.ndarray | None = None
    intensity: np.ndarray | None = None
    color: np.ndarray | None = None
    name: str = ""
    grid_shape: tuple[int, int] | None = None
    truth: ScanTruth | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    @classmethod
    def validated(cls, **fields) -> Scan:
        """A Scan of fields that are already those of a validated Scan (e.g. read back from the files a
        :class:`~troughscan.scanner.store.ScanStore` wrote of one): no checks, no copies, no page of a
        memory-mapped array touched. Fields not given take their defaults."""
        obj = cls.__new__(cls)
        for f in dataclasses.fields(cls):
            if f.name in fields:
                value = fields[f.name]
            elif f.default_factory is not dataclasses.MISSING:
                value = f.default_factory()
            else:
                value = f.default
            setattr(obj, f.name, value)
        return obj

    def validate(self) -> Scan:
        """Check (and normalise the dtypes of) every field; returns ``self``.

        Run on construction and by every writer (fields may have been reassigned since): points
        finite ``(N, 3)``; ``row``/``col`` both or neither, integers in ``[0, 2**31)`` (within
        ``grid_shape`` when it is given) stored as int32; ``intensity`` finite in [0, 1];
        ``color`` ``(N, 3)`` integers 0..255 stored as uint8; ``T_world_scan`` a finite 4×4 rigid
        transform (orthonormal rotation, det +1, last row 0 0 0 1); ``grid_shape`` two positive
        integers; ``name`` one line of text.

        Raises
        ------
        InputError
            Naming the offending field.
        """
        self.points = points_array(self.points, "points", allow_empty=True)
        n = self.points.shape[0]
        self.T_world_scan = transform_matrix(self.T_world_scan, "T_world_scan")
        if not isinstance(self.name, str):
            raise InputError("name", f"expected a str, got {type(self.name).__name__}")
        if any(not ch.isprintable() for ch in self.name):
            raise InputError("name", f"must be one line of printable text, got {self.name!r}")
        self.grid_shape = _grid_shape(self.grid_shape)
        if (self.row is None) != (self.col is None):
            raise InputError("row" if self.row is None else "col", "row and col go together: give both or neither")
        if self.row is not None:
            rows, cols = self.grid_shape or (MAX_GRID_INDEX + 1, MAX_GRID_INDEX + 1)
            self.row = _grid_index(self.row, "row", n, rows)
            self.col = _grid_index(self.col, "col", n, cols)
        if self.intensity is not None:
            self.intensity = _intensity(self.intensity, n)
        if self.color is not None:
            self.color = _color(self.color, n)
        if not isinstance(self.extra, dict):
            raise InputError("extra", f"expected a dict, got {type(self.extra).__name__}")
        return self

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def origin_world(self) -> np.ndarray:
        """Scanner centre in the world frame (m)."""
        return self.T_world_scan[:3, 3].copy()

    def points_world(self, T_world_scan: np.ndarray | None = None) -> np.ndarray:
        """Points mapped to the world frame with ``T_world_scan`` (default: the scan's own pose)."""
        return apply(self.T_world_scan if T_world_scan is None else T_world_scan, self.points)


def _per_point(value, name: str, n: int, tail=()) -> np.ndarray:
    """``value`` as a numeric array of shape ``(n, *tail)`` or :class:`InputError` naming ``name``."""
    arr = np.asarray(value)
    if arr.shape != (n, *tail):
        raise InputError(name, f"expected shape {(n, *tail)} (one per point), got {arr.shape}")
    if arr.dtype.kind not in "biuf":
        raise InputError(name, f"expected numbers, got dtype {arr.dtype}")
    return arr


def _grid_index(value, name: str, n: int, size: int) -> np.ndarray:
    """Grid indices as int32, each in ``[0, size)``."""
    arr = _per_point(value, name, n)
    if arr.dtype.kind == "f" and not (np.isfinite(arr).all() and np.all(np.mod(arr, 1) == 0)):
        raise InputError(name, "grid indices must be whole numbers")
    if arr.size and (arr.min() < 0 or arr.max() >= size):
        raise InputError(name, f"grid indices must lie in [0, {size - 1}], got {arr.min()}..{arr.max()}")
    return arr if arr.dtype == np.int32 else arr.astype(np.int32)


def _intensity(value, n: int) -> np.ndarray:
    """Return intensities 0..1 (float dtype kept; integers become float32)."""
    arr = _per_point(value, "intensity", n)
    if arr.dtype.kind != "f":
        arr = arr.astype(np.float32)
    if arr.size and not (np.isfinite(arr).all() and arr.min() >= 0.0 and arr.max() <= 1.0):
        raise InputError("intensity", "must be finite and within [0, 1] (readers normalise raw intensities)")
    return arr


def _color(value, n: int) -> np.ndarray:
    """RGB as ``(n, 3)`` uint8 from any integer (or whole-number) array with values 0..255."""
    arr = _per_point(value, "color", n, (3,))
    if arr.dtype == np.uint8:
        return arr
    if arr.dtype.kind == "f" and not (np.isfinite(arr).all() and np.all(np.mod(arr, 1) == 0)):
        raise InputError("color", "RGB channels must be whole numbers 0..255")
    if arr.size and (arr.min() < 0 or arr.max() > 255):
        raise InputError("color", f"RGB channels must lie in 0..255, got {arr.min()}..{arr.max()}")
    return arr.astype(np.uint8)


def _grid_shape(value) -> tuple[int, int] | None:
    """``(rows, cols)`` as two positive ints, or None."""
    if value is None:
        return None
    try:
        rows, cols = (int(v) for v in value)
        ok = all(float(v) == int(v) for v in value)
    except (TypeError, ValueError, OverflowError):
        raise InputError("grid_shape", f"expected (rows, cols), got {value!r}") from None
    if not ok or rows < 1 or cols < 1 or rows > MAX_GRID_INDEX + 1 or cols > MAX_GRID_INDEX + 1:
        raise InputError("grid_shape", f"expected two positive integers (rows, cols), got {value!r}")
    return rows, cols
