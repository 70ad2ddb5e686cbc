"""Core points of a comparison: a regular (y, z) grid on the design reflective surface with its
known normals (no normal estimation from noisy points).

Frame: the collector frame (DOMAIN.md). The design surface is ``P(y, z) = (y²/(4f), y, z)`` with
unit normal ``n(y) = (1, −y/(2f), 0)/√(1 + (y/2f)²)`` toward the focus (as
:class:`~troughscan.surface.grid.DeviationGrid` and :meth:`Collector.surface_normal
<troughscan.collector.Collector.surface_normal>` define them). The core point at grid node
``(y_i, z_j)`` is ``P(y_i, z_j)``; it has flat index ``i·nz + j``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import positive
from ..errors import InputError

__all__ = ["DEFAULT_SPACING", "CoreGrid", "design_extent"]

#: Core-point spacing (m): 2.5 cm gives 231 × 481 ≈ 111 k core points on the prototype (5.77 × 12 m²),
#: the issue's ~100 k; neighbouring cylinders of the default 5 cm radius overlap (as in M3C2), which
#: smooths the change map but leaves each core point's statistics and LoD its own.
DEFAULT_SPACING = 0.025


def design_extent(reference) -> tuple[float, float, float]:
    """``(focal_length, aperture, length)`` (m) of the design a comparison measures along:
    ``reference`` a :class:`~troughscan.collector.Collector` (its design), a
    :class:`~troughscan.surface.grid.DeviationGrid` (its focal length and the grid's extent,
    centred), or None (the paper's prototype)."""
    from ..collector import Collector
    from ..surface.grid import DeviationGrid

    if reference is None:
        reference = Collector.paper_prototype()
    if isinstance(reference, Collector):
        return float(reference.focal_length), float(reference.aperture), float(reference.length)
    if isinstance(reference, DeviationGrid):
        y, z = reference.y, reference.z
        if abs(y[0] + y[-1]) > 1e-6 or abs(z[0] + z[-1]) > 1e-6:
            raise InputError("reference", "a deviation grid used as the design must be centred on y = 0, z = 0")
        return float(reference.focal_length), float(y[-1] - y[0]), float(z[-1] - z[0])
    raise InputError("reference", f"expected a Collector or a DeviationGrid, got {type(reference).__name__}")


@dataclass(frozen=True, eq=False)
class CoreGrid:
    """Core points on the design surface at the nodes of a regular ``(y, z)`` grid.

    Attributes
    ----------
    y, z : (ny,), (nz,) float64
        Node coordinates (m): aperture (design foot point) and axial.
    focal_length : float
        Design focal length f (m).
    """

    y: np.ndarray
    z: np.ndarray
    focal_length: float

    def __post_init__(self):
        for name in ("y", "z"):
            a = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 1 or a.size < 1 or not np.isfinite(a).all() or (a.size > 1 and not (np.diff(a) > 0).all()):
                raise InputError(name, "expected a non-empty, finite, increasing 1-D array")
            object.__setattr__(self, name, a)
        f = positive(self.focal_length, "focal_length")
        object.__setattr__(self, "focal_length", f)
        if np.abs(self.y).max() >= 2.0 * f:
            raise InputError("y", f"core points reach |y| ≥ 2f = {2 * f} m")

    @classmethod
    def design(cls, reference=None, *, spacing: float = DEFAULT_SPACING, margin: float = 0.0) -> CoreGrid:
        """The grid over the design's aperture and length (:func:`design_extent`), ``margin`` (m)
        inside its edges, nodes ``spacing`` (m) apart and centred."""
        f, aperture, length = design_extent(reference)
        spacing = positive(spacing, "spacing")
        margin = positive(margin, "margin", allow_zero=True)

        def axis(extent, name):
            half = extent / 2 - margin
            if half <= 0:
                raise InputError("margin", f"{margin} m leaves nothing of the {name} ({extent} m)")
            k = int(np.floor(2 * half / spacing + 1e-9))
            return (np.arange(k + 1) - k / 2) * spacing

        return cls(axis(aperture, "aperture"), axis(length, "length"), f)

    @property
    def shape(self) -> tuple[int, int]:
        return self.y.size, self.z.size

    @property
    def size(self) -> int:
        return self.y.size * self.z.size

    @property
    def spacing(self) -> tuple[float, float]:
        """Node spacing (dy, dz) (m); NaN along an axis of one node."""
        dy = float(self.y[1] - self.y[0]) if self.y.size > 1 else float("nan")
        dz = float(self.z[1] - self.z[0]) if self.z.size > 1 else float("nan")
        return dy, dz

    def foot(self) -> tuple[np.ndarray, np.ndarray]:
        """``(y, z)`` of every core point, flat (M,) each (m)."""
        Y, Z = np.meshgrid(self.y, self.z, indexing="ij")
        return Y.ravel(), Z.ravel()

    def points_and_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """The core points ``P(y, z)`` and unit design normals toward the focus, (M, 3) each,
        collector frame (m)."""
        y, z = self.foot()
        f = self.focal_length
        w = -y / (2 * f)
        inv = 1.0 / np.sqrt(1.0 + w * w)
        points = np.column_stack([y * y / (4 * f), y, z])
        normals = np.column_stack([inv, w * inv, np.zeros_like(y)])
        return points, normals

    def to_dict(self) -> dict:
        dy, dz = self.spacing
        return {
            "focal_length_m": self.focal_length,
            "ny": int(self.y.size),
            "nz": int(self.z.size),
            "y_range_m": [float(self.y[0]), float(self.y[-1])],
            "z_range_m": [float(self.z[0]), float(self.z[-1])],
            "spacing_m": [dy, dz],
        }
