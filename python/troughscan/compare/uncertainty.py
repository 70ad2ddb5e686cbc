"""A campaign's registration and alignment uncertainty, propagated to the normal displacement of a
core point: the "registration error" of M3C2's level of detection, per core point instead of a
constant.

Two parts, both in the collector frame (m):

- **alignment**: the best-fit's pose covariance ``Σ`` (6 × 6: a small rotation ω about
  ``rotation_center``, then a translation t; :attr:`InspectionResult.covariance
  <troughscan.inspection.InspectionResult.covariance>`, ``inspection.json``'s ``pose``). A pose
  error ``ξ = (ω, t)`` moves the point ``c`` by ``ω × (c − r) + t``, along its normal ``n`` by
  ``J ξ`` with ``J = [(c − r) × n, n]`` (the best-fit's own Jacobian), so its variance is
  ``J Σ Jᵀ`` — larger at the ends of the trough and the aperture's edges than at its centre.
- **registration**: the systematic misfit left between the campaign's registered scans, taken as
  the RMS of the per-scan mean residuals in their overlaps (Table 3's "mean" column, not its σ: the
  σ is the point noise, which each cylinder's own spread already measures).

What a rigid best-fit absorbs of a non-rigid shape is in neither part (it is a systematic
difference between the frames of two campaigns, see :mod:`troughscan.focus.budget`); the twist
rate is immune to it (a rigid motion has no twist).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import positive
from ..errors import InputError

__all__ = ["CampaignUncertainty", "registration_sigma_m"]


def registration_sigma_m(registration) -> float:
    """RMS (m) of the per-scan mean overlap residuals of ``registration`` (a
    :class:`~troughscan.registration.Registration` or the dict of ``registration.json``); 0 when
    none is known."""
    if registration is None:
        return 0.0
    if isinstance(registration, dict):
        try:
            means = [float(s["residual_mean_mm"]) for s in registration["scans"] if int(s.get("overlap_points", 0)) > 0]
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError("registration", f"not a registration.json document ({exc!r})") from None
    else:
        means = [float(r.mean_mm) for r in registration.residuals if r.count > 0]
    means = [m for m in means if np.isfinite(m)]
    return 1e-3 * float(np.sqrt(np.mean(np.square(means)))) if means else 0.0


@dataclass(frozen=True, eq=False)
class CampaignUncertainty:
    """One campaign's registration and alignment uncertainty (see the module doc).

    Attributes
    ----------
    pose_covariance : (6, 6) float64
        Covariance of the best-fit's (ω rad about ``rotation_center``, t m), collector frame.
    rotation_center : (3,) float64
        Centre of the rotation parameters (m).
    registration_sigma : float
        Systematic registration error along the normal, 1σ (m).
    source : str
        Where the numbers came from (for the record).
    """

    pose_covariance: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    rotation_center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    registration_sigma: float = 0.0
    source: str = ""

    def __post_init__(self):
        cov = np.asarray(self.pose_covariance, dtype=np.float64)
        if cov.shape != (6, 6) or not np.isfinite(cov).all():
            raise InputError("pose_covariance", f"expected a finite (6, 6) array, got shape {cov.shape}")
        cov = 0.5 * (cov + cov.T)
        if np.linalg.eigvalsh(cov).min() < -1e-12 * max(1.0, float(np.abs(cov).max())):
            raise InputError("pose_covariance", "is not positive semi-definite")
        rc = np.asarray(self.rotation_center, dtype=np.float64)
        if rc.shape != (3,) or not np.isfinite(rc).all():
            raise InputError("rotation_center", f"expected a finite (3,) array, got shape {rc.shape}")
        object.__setattr__(self, "pose_covariance", cov)
        object.__setattr__(self, "rotation_center", rc)
        object.__setattr__(
            self, "registration_sigma", positive(self.registration_sigma, "registration_sigma", allow_zero=True)
        )
        object.__setattr__(self, "source", str(self.source))

    @classmethod
    def of(cls, value) -> CampaignUncertainty:
        """``value`` as a campaign uncertainty: itself, an
        :class:`~troughscan.inspection.InspectionResult` or a
        :class:`~troughscan.inspection.bestfit.BestFitPose` (alignment only), or None (none known)."""
        from ..inspection.bestfit import BestFitPose, InspectionResult

        if value is None:
            return cls(source="none given")
        if isinstance(value, CampaignUncertainty):
            return value
        if isinstance(value, InspectionResult):
            value = value.pose
        if isinstance(value, BestFitPose):
            return cls(value.covariance, value.rotation_center, 0.0, "best-fit pose")
        raise InputError(
            "uncertainty",
            f"expected a CampaignUncertainty, InspectionResult or BestFitPose, got {type(value).__name__}",
        )

    @classmethod
    def from_inspection(cls, inspection, registration=None, source: str = "") -> CampaignUncertainty:
        """From a best-fit (:class:`~troughscan.inspection.InspectionResult` or
        :class:`~troughscan.inspection.bestfit.BestFitPose`) and optionally its registration
        (:class:`~troughscan.registration.Registration` or the ``registration.json`` dict)."""
        pose = cls.of(inspection)
        return cls(
            pose.pose_covariance,
            pose.rotation_center,
            registration_sigma_m(registration),
            source or ("best-fit pose" + (" and registration residual means" if registration is not None else "")),
        )

    def alignment_variance(self, points, normals) -> np.ndarray:
        """``J Σ Jᵀ`` (m²) at each of ``points`` with unit ``normals`` ((M, 3) each, collector frame)."""
        J = np.concatenate([np.cross(points - self.rotation_center, normals), normals], axis=1)
        return np.einsum("mi,ij,mj->m", J, self.pose_covariance, J)

    def normal_variance(self, points, normals) -> np.ndarray:
        """Alignment plus registration variance (m²) along each normal."""
        return self.alignment_variance(points, normals) + self.registration_sigma**2

    def to_dict(self) -> dict:
        sigma = np.sqrt(np.clip(np.diag(self.pose_covariance), 0.0, None))
        return {
            "source": self.source,
            "registration_sigma_mm": 1e3 * self.registration_sigma,
            "pose_parameter_sigma": sigma.tolist(),
            "pose_parameters": "rx, ry, rz (rad about rotation_center_m), tx, ty, tz (m)",
            "rotation_center_m": self.rotation_center.tolist(),
        }
