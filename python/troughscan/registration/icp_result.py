"""The outcome of one ICP run (:func:`troughscan.icp`): the pose, how well it fits, and how well the
overlap constrains it (information matrix, its eigen-analysis, the pose covariance).

Frames as in small_gicp: ``T_target_source`` maps source coordinates to target coordinates;
metres and radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class IcpResult:
    """Outcome of :func:`troughscan.icp`.

    Attributes
    ----------
    T_target_source : (4, 4) float64
        Estimated pose of the source in the target frame (Open3D: ``transformation``).
    fitness : float
        Fraction of (finite) source points with a correspondence within
        ``max_correspondence_distance`` at the last iteration (0..1).
    inlier_rmse : float
        RMS of the residuals of those correspondences (m): point-to-plane distances, or
        point-to-point distances.
    iterations : int
        Iterations run (``num_iterations`` is the old name, kept for one release).
    converged : bool
        The last step moved less than ``rotation_eps`` and ``translation_eps``. ``False`` means
        ``max_iterations`` was reached first; the estimate is returned anyway.
    information : (6, 6) float64
        Σ JᵀJ over the last correspondences with unit weights, for the increment
        ``δ = [ω (rad), v (m)]`` of a left perturbation ``exp(δ)·T_target_source`` with rotation
        about :attr:`rotation_center` (m⁻² · m² = dimensionless for translations per point).
    rotation_center : (3,) float64
        Centre of the rotations of :attr:`information` (target frame, m): the target centroid.
    num_correspondences : int
    num_dropped : tuple of int
        Non-finite rows dropped from (source, target).
    kernel_scale : float
        Robust scale at the last iteration (m); ``inf`` for ``kernel="l2"``.
    lever_arm : float
        RMS distance of the matched source points from :attr:`rotation_center` (m): rotations are
        multiplied by it before the eigen-analysis so that both blocks are in metres.
    method : str
    association : str
        ``"grid"`` (projective, on the target's scanner grid) or ``"kdtree"``.
    """

    T_target_source: np.ndarray
    fitness: float
    inlier_rmse: float
    iterations: int
    converged: bool
    information: np.ndarray
    rotation_center: np.ndarray
    num_correspondences: int
    num_dropped: tuple
    kernel_scale: float
    lever_arm: float
    method: str
    association: str = "kdtree"
    _eig: tuple = field(repr=False, compare=False, default=None)

    @property
    def num_iterations(self) -> int:
        """The old name of :attr:`iterations` (goes in the next release)."""
        return self.iterations

    @property
    def transformation(self) -> np.ndarray:
        """Open3D's name of :attr:`T_target_source`."""
        return self.T_target_source

    def _eigen(self):
        L = max(self.lever_arm, 1e-9)
        S = np.diag([L, L, L, 1.0, 1.0, 1.0])
        Si = np.linalg.inv(S)
        Hs = Si @ self.information @ Si
        w, V = np.linalg.eigh(0.5 * (Hs + Hs.T))
        return w, V

    @property
    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of the information matrix with rotations as arc length at
        :attr:`lever_arm` (ascending; units: correspondences, i.e. m²/m²)."""
        return self._eigen()[0]

    @property
    def weakest_direction(self) -> np.ndarray:
        """Unit 6-vector ``[ω·lever_arm (m), v (m)]`` (target frame) of the smallest eigenvalue:
        the pose change the overlap constrains least (a bare trough: translation along its axis)."""
        v = self._eigen()[1][:, 0]
        k = int(np.argmax(np.abs(v)))
        return v * np.sign(v[k])

    @property
    def constraint_ratio(self) -> float:
        """λ_min / λ_max of the scaled information matrix (1: isotropic, → 0: degenerate)."""
        w = self.eigenvalues
        return float(w[0] / w[-1]) if w[-1] > 0 else 0.0

    @property
    def pose_covariance(self) -> np.ndarray:
        """A-posteriori covariance of ``δ = [ω, v]`` (rad², m²): ``inlier_rmse² · information⁻¹``
        (independent residuals assumed; correlated scan noise makes the true spread larger)."""
        return self.inlier_rmse**2 * np.linalg.inv(self.information)
