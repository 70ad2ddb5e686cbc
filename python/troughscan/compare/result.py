"""The outcome of :func:`troughscan.compare`: the change at every core point with its LoD95 and
significance, both clouds' cylinder statistics, the twist and the stiffness."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .core_points import CoreGrid
from .m3c2 import CylinderStatistics
from .twist import TwistResult
from .uncertainty import CampaignUncertainty

__all__ = ["ComparisonResult"]


def _mm(v) -> float | None:
    v = float(v)
    return round(1e3 * v, 4) if math.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class ComparisonResult:
    """Change from campaign A to campaign B along the design normals.

    Attributes
    ----------
    grid : CoreGrid
        The core points (collector frame).
    a, b : CylinderStatistics
        Each cloud's statistics of the axial coordinate in every cylinder (m).
    change : (M,) float64
        Location of B minus location of A along the design normal (m, > 0 toward the focus); NaN
        where either cylinder has fewer than ``min_points`` points.
    standard_error : (M,) float64
        √(se_A² + se_B²) from the clouds' spread and counts (m).
    registration_sigma : (M,) float64
        √(σ_reg,A² + σ_reg,B²): both campaigns' registration and alignment propagated (m).
    lod95 : (M,) float64
        Level of detection at 95 % (m).
    significant : (M,) bool
        ``|change| > lod95`` (False where there is no change).
    twist : TwistResult
    parameters : dict
        radius, depth (m), statistic, min_points, spacing.
    uncertainty_a, uncertainty_b : CampaignUncertainty
    seconds : dict
        Wall time of the stages (s).
    """

    grid: CoreGrid
    a: CylinderStatistics
    b: CylinderStatistics
    change: np.ndarray
    standard_error: np.ndarray
    registration_sigma: np.ndarray
    lod95: np.ndarray
    significant: np.ndarray
    twist: TwistResult
    parameters: dict
    uncertainty_a: CampaignUncertainty
    uncertainty_b: CampaignUncertainty
    seconds: dict = field(default_factory=dict)

    @property
    def valid(self) -> np.ndarray:
        """(M,) bool: core points with a change."""
        return np.isfinite(self.change)

    def as_map(self, values) -> np.ndarray:
        """A flat (M,) array as the (ny, nz) map of the core grid."""
        return np.asarray(values).reshape(self.grid.shape)

    def to_dict(self) -> dict:
        """``compare.json``: parameters, counts, the change's statistics and the significant fraction
        (mm), the LoD95's, the twist and GJ, both campaigns' uncertainty."""
        v = self.valid
        c = self.change[v]
        sig = self.significant[v]
        lod = self.lod95[v]

        def stats(x):
            if x.size == 0:
                return {"median_mm": None, "iqr_mm": None, "min_mm": None, "max_mm": None, "rms_mm": None}
            q1, med, q3 = np.percentile(x, [25, 50, 75])
            return {
                "median_mm": _mm(med),
                "iqr_mm": _mm(q3 - q1),
                "min_mm": _mm(x.min()),
                "max_mm": _mm(x.max()),
                "rms_mm": _mm(np.sqrt(np.mean(x * x))),
            }

        return {
            "frame": "collector (x toward the focus, y across the aperture, z along the axis); change = B − A "
            "along the design normal, > 0 toward the focus",
            "parameters": {
                **{k: (v_ if not isinstance(v_, float) else float(v_)) for k, v_ in self.parameters.items()},
                "lod": "LoD95 = 1.96·sqrt(se_A² + se_B² + σ_reg,A² + σ_reg,B²) (registration and alignment "
                "in quadrature)",
            },
            "core_grid": self.grid.to_dict(),
            "core_points": int(self.grid.size),
            "core_points_with_change": int(v.sum()),
            "points_per_cylinder_median": {
                "a": float(np.median(self.a.count)) if self.a.count.size else None,
                "b": float(np.median(self.b.count)) if self.b.count.size else None,
            },
            "change": stats(c),
            "lod95": stats(lod),
            "lod95_parts_median_mm": {
                "spread": _mm(np.median(self.standard_error[v])) if v.any() else None,
                "registration_alignment": _mm(np.median(self.registration_sigma[v])) if v.any() else None,
            },
            "significant_fraction": float(sig.mean()) if sig.size else None,
            "significant_core_points": int(sig.sum()),
            "significant_change": stats(c[sig]),
            "twist": self.twist.to_dict(),
            "uncertainty": {"a": self.uncertainty_a.to_dict(), "b": self.uncertainty_b.to_dict()},
            "seconds": {k: round(float(s), 3) for k, s in self.seconds.items()},
        }

    def save(self, folder, *, figures: bool = True, name: str = "") -> dict:
        """Write ``compare.json``, ``changes.ply`` and the figures into ``folder``
        (:func:`troughscan.compare.outputs.write_outputs`); returns their paths by key."""
        from .outputs import write_outputs

        return write_outputs(folder, self, figures=figures, name=name)
