"""One scan: what a terrestrial laser scanner exports, plus (when simulated) the ground truth.

Frames: ``points`` are in the scanner's own frame (origin at the scanner centre, z up along the
scanner's vertical axis, x toward azimuth 0); ``T_world_scan`` maps them to the world (collector)
frame: ``p_world = T_world_scan @ p_scan``. Metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import points_array
from ..errors import InputError
from ..geometry.transforms import apply


class ArtifactFlag:
    """Bits of :attr:`ScanTruth.flags`: which error mechanism altered a simulated point."""

    MIXED_PIXEL = 1  #: beam footprint straddled a depth edge; range is a blend of surfaces
    SPECULAR = 2  #: near-normal incidence on a partially specular surface (paper Fig. 3)
    MULTIPATH = 4  #: multiple reflection at a rib/shell corner: range too long (Figs. 10–12)


@dataclass
class ScanTruth:
    """Ground truth the simulator knows about every point of a scan (row-aligned with the points).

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

    point_world: np.ndarray
    part: np.ndarray
    triangle: np.ndarray
    incidence: np.ndarray
    range: np.ndarray
    flags: np.ndarray
    T_world_scan: np.ndarray
    range_offset: float = 0.0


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
        self.points = points_array(self.points, "points", allow_empty=True)
        n = self.points.shape[0]
        for name in ("row", "col", "intensity"):
            v = getattr(self, name)
            if v is not None and np.asarray(v).shape != (n,):
                raise InputError(name, f"expected shape ({n},), got {np.asarray(v).shape}")
        self.T_world_scan = np.asarray(self.T_world_scan, dtype=np.float64)
        if self.T_world_scan.shape != (4, 4):
            raise InputError("T_world_scan", f"expected a 4x4 matrix, got {self.T_world_scan.shape}")

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def origin_world(self) -> np.ndarray:
        """Scanner centre in the world frame (m)."""
        return self.T_world_scan[:3, 3].copy()

    def points_world(self, T_world_scan: np.ndarray | None = None) -> np.ndarray:
        """Points mapped to the world frame with ``T_world_scan`` (default: the scan's own pose)."""
        return apply(self.T_world_scan if T_world_scan is None else T_world_scan, self.points)
