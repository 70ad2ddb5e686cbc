"""M3C2 along the design normals (Lague, Brodu & Leroux 2013): per core point, the points of each
cloud in a cylinder about the design normal, the change between the clouds' locations along it, and
its level of detection at 95 % (LoD95).

**Cylinder** (py4dgeo's and CloudCompare's): a point ``p`` belongs to core point ``c`` with unit
normal ``n`` when ``|(p − c)·n| ≤ depth`` and its distance from the axis is at most ``radius``;
its axial coordinate ``(p − c)·n`` (m, > 0 toward the focus) is what the statistics are of. The
defaults and why:

- ``radius`` = 5 cm (:data:`DEFAULT_RADIUS`): at the paper's density (~1.3e5 points/m²) a
  cylinder holds ~1000 points, so with ~3 mm point noise the location's standard error is
  ~0.1 mm — below the registration and alignment terms, which then set the LoD; and 10 cm across
  resolves the dents the paper reports (radii 0.4–0.45 m) and a twist (linear across the aperture)
  without smoothing them. A larger radius buys nothing in LoD; a smaller one (2 cm: ~160 points)
  doubles the spread term.
- ``depth`` = 5 cm half length (:data:`DEFAULT_DEPTH`): the longest axial distance kept on either
  side of the design surface. It must hold the rear face (film + metal = 1.6 mm behind) plus the
  change and the as-built deviations (mm to ~1 cm; a 3 mrad twist moves the aperture's edge by
  ~9 mm at the torque end) with room to spare, and it cuts the ribs (up to 25 cm behind the shell)
  and everything off the shell. Changes beyond ±5 cm are not measured (set it larger).

**Location and its standard error**: ``statistic="mean"`` (M3C2's default; σ/√n with σ the sample
standard deviation) or ``"median"`` (robust where outliers matter: σ ≈ IQR/1.349, standard error
≈ 1.2533·σ/√n, the median's asymptotic efficiency for Gaussian noise).

**LoD95** = 1.96 · √(se₁² + se₂² + σ_reg,1² + σ_reg,2²), the se's from each cloud's own spread
and count, the σ_reg's each campaign's registration and alignment uncertainty propagated to the
core point's normal (:mod:`.uncertainty`). Lague's formula adds the registration error linearly
(1.96·(√(σ₁²/n₁ + σ₂²/n₂) + reg), py4dgeo's ``registration_error``); in quadrature it is the 95 %
bound of a Gaussian error, so that an unchanged core point reads significant 5 % of the time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import points_array, positive
from ..errors import InputError

__all__ = [
    "DEFAULT_DEPTH",
    "DEFAULT_MIN_POINTS",
    "DEFAULT_RADIUS",
    "STATISTICS",
    "Z95",
    "CylinderStatistics",
    "cylinder_statistics",
    "level_of_detection",
]

DEFAULT_RADIUS = 0.05
DEFAULT_DEPTH = 0.05
#: Fewest points a cylinder needs in each cloud for a change (a spread from fewer is noise itself).
DEFAULT_MIN_POINTS = 10
#: Two-sided 95 % point of the standard normal.
Z95 = 1.959963984540054
STATISTICS = ("mean", "median")
#: IQR of a standard normal (σ = IQR / 1.349) and √(π/2), the median's standard-error factor.
_IQR_SIGMA = 1.3489795003921634
_MEDIAN_SE = 1.2533141373155003


@dataclass(frozen=True, eq=False)
class CylinderStatistics:
    """Per core point (M,) statistics of one cloud's axial coordinates in the cylinders (m; NaN
    where undefined)."""

    count: np.ndarray
    mean: np.ndarray
    median: np.ndarray
    std: np.ndarray
    iqr: np.ndarray

    def location(self, statistic: str = "mean") -> tuple[np.ndarray, np.ndarray]:
        """``(location, standard error)`` (m) of each cylinder by ``statistic`` (module doc)."""
        n = np.maximum(self.count, 1).astype(np.float64)
        if statistic == "mean":
            return self.mean, self.std / np.sqrt(n)
        if statistic == "median":
            return self.median, _MEDIAN_SE * (self.iqr / _IQR_SIGMA) / np.sqrt(n)
        raise InputError("statistic", f"expected one of {STATISTICS}, got {statistic!r}")


def cylinder_statistics(cloud, core_points, normals, *, radius=DEFAULT_RADIUS, depth=DEFAULT_DEPTH, name="cloud"):
    """The :class:`CylinderStatistics` of ``cloud`` (N, 3; m) at ``core_points`` with unit
    ``normals`` ((M, 3) each, the same frame), cylinders of ``radius`` and half ``depth`` (m). The
    Rust kernel bins the cloud once by (y, z) and gathers every cylinder in parallel."""
    from .. import _core

    cloud = points_array(cloud, name)
    core_points = points_array(core_points, "core_points")
    normals = points_array(normals, "normals")
    radius = positive(radius, "radius")
    depth = positive(depth, "depth")
    count, mean, median, std, iqr = _core.compare_cylinders(cloud, core_points, normals, radius, depth)
    return CylinderStatistics(count, mean, median, std, iqr)


def level_of_detection(se_a, se_b, variance_a, variance_b) -> np.ndarray:
    """LoD95 (m): ``1.96·√(se_a² + se_b² + variance_a + variance_b)`` (module doc)."""
    return Z95 * np.sqrt(np.square(se_a) + np.square(se_b) + variance_a + variance_b)
