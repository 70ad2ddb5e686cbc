"""The rigid best-fit of a measured cloud to the reference mesh and the signed deviation of every
point (Guidi et al. 2020, §4.1.1 and §4.2; Tables 5 and 7): the inspection's orchestrator,
:func:`inspect`.

This is the step PolyWorks IMInspect did in the paper: the merged cloud is roto-translated onto the
finite-element model of the same load case by minimising the RMS point-to-surface distance of the
points within ±20 cm, with all points and no iteration limit, and the distance of each point from
the model, along the surface normal, is its *deviation*.

Frames and units: the cloud is in its own frame ("cloud", e.g. the registered world frame), the
reference mesh in the collector frame ("reference": x optical axis toward the focus, y up, z along
the length; metres). The result's ``T_reference_cloud`` maps cloud points into the reference frame,
``p_reference = T_reference_cloud @ p_cloud``. Deviations are in metres in arrays and files and in
millimetres in the statistics (``mean_mm`` …). Their sign — positive toward the focus by default —
is set by the reference's preparation (:mod:`troughscan.inspection.reference`).
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .._validate import points_array, transform_matrix
from .._validate import positive as positive_number
from ..defaults import BESTFIT_MAX_ITERATIONS, INSPECTION_GATE_M, INSPECTION_REPORTING_RANGE_M
from ..errors import InputError
from ..geometry.mesh import MeshIndex
from ..geometry.transforms import apply
from .reference import SCANNED_PARTS, ReferenceReport, ReferenceWarning, prepare_reference

if TYPE_CHECKING:
    from .._core import BestFit

__all__ = [
    "BestFitPose",
    "InspectionResult",
    "ReferenceReport",
    "ReferenceWarning",
    "DeviationStatistics",
    "InspectionStatistics",
    "SCANNED_PARTS",
    "inspect",
    "prepare_reference",
]

#: Names of the six best-fit parameters (rotation about the rotation center, then translation).
PARAMETERS = (
    "rotation about x",
    "rotation about y",
    "rotation about z",
    "translation along x",
    "translation along y",
    "translation along z",
)


@dataclass(frozen=True)
class DeviationStatistics:
    """Statistics of a set of signed deviations: one row of the paper's Tables 5 and 7 (mm).

    ``max_mm`` and ``min_mm`` are the extreme deviations of the points counted, not clipped to any
    display range (the colour maps clip; these do not). σ is the population standard deviation, so
    ``rms² = mean² + σ²``.
    """

    points_analyzed: int
    mean_mm: float
    sigma_mm: float
    rms_mm: float
    max_mm: float
    min_mm: float

    @classmethod
    def of(cls, deviation_m: np.ndarray) -> DeviationStatistics:
        """The statistics of ``deviation_m`` (m), reported in mm; :class:`InputError` when empty."""
        d = np.asarray(deviation_m, dtype=np.float64) * 1e3
        if d.size == 0:
            raise InputError("deviation", "no analysed point")
        mean = float(d.mean())
        return cls(int(d.size), mean, float(d.std()), float(np.sqrt(np.mean(d * d))), float(d.max()), float(d.min()))

    def to_dict(self) -> dict:
        return {
            "points_analyzed": self.points_analyzed,
            "mean_mm": self.mean_mm,
            "sigma_mm": self.sigma_mm,
            "rms_mm": self.rms_mm,
            "max_mm": self.max_mm,
            "min_mm": self.min_mm,
        }


@dataclass(frozen=True)
class InspectionStatistics:
    """Tables 5 and 7 two ways: over the best-fit gate and over the reporting range.

    The paper's inspection software fitted every point within the ±20 cm gate but reported its
    statistics within ±20 mm: its Max/Min Error read ±20.00 mm (Tables 5, 7). Both are kept here,
    each with its count:

    ``within_gate``
        Every analysed point: within the gate (|deviation| ≤ ``gate_mm``) and not projecting onto
        the reference's open boundary. These are the points the fit saw (``trim_sigma`` aside) and
        the figures troughscan reported before the reporting range was added.
    ``within_reporting_range``
        The analysed points with |deviation| ≤ ``reporting_range_mm``: the paper's way of reading
        Tables 5/7 (its max/min can be at most ± the range).

    The flat attributes ``points_analyzed``, ``mean_mm``, ``sigma_mm``, ``rms_mm``, ``max_mm``,
    ``min_mm`` are those of ``within_gate`` (the keys ``inspection.json`` has always had).
    """

    within_gate: DeviationStatistics
    within_reporting_range: DeviationStatistics
    gate_mm: float
    reporting_range_mm: float

    @classmethod
    def of(cls, deviation_m: np.ndarray, gate: float, reporting_range: float) -> InspectionStatistics:
        """From the deviations of the analysed points (m), the gate and the reporting range (m)."""
        d = np.asarray(deviation_m, dtype=np.float64)
        inside = d[np.abs(d) <= reporting_range]
        if inside.size == 0:
            raise InputError(
                "reporting_range", f"no analysed point lies within ±{reporting_range * 1e3:g} mm of the reference"
            )
        return cls(DeviationStatistics.of(d), DeviationStatistics.of(inside), 1e3 * gate, 1e3 * reporting_range)

    # The gate's figures under the flat names (the fit's statistics; inspection.json's top-level keys).
    @property
    def points_analyzed(self) -> int:
        return self.within_gate.points_analyzed

    @property
    def mean_mm(self) -> float:
        return self.within_gate.mean_mm

    @property
    def sigma_mm(self) -> float:
        return self.within_gate.sigma_mm

    @property
    def rms_mm(self) -> float:
        return self.within_gate.rms_mm

    @property
    def max_mm(self) -> float:
        return self.within_gate.max_mm

    @property
    def min_mm(self) -> float:
        return self.within_gate.min_mm

    @property
    def beyond_reporting_range(self) -> int:
        """Analysed points (within the gate) with |deviation| > the reporting range."""
        return self.within_gate.points_analyzed - self.within_reporting_range.points_analyzed

    def to_dict(self) -> dict:
        """The gate's figures under the flat keys (as always) and both sets, named, with their ranges."""
        return {
            **self.within_gate.to_dict(),
            "statistics": {
                "gate_mm": self.gate_mm,
                "reporting_range_mm": self.reporting_range_mm,
                "within_gate": self.within_gate.to_dict(),
                "within_reporting_range": self.within_reporting_range.to_dict(),
                "beyond_reporting_range": self.beyond_reporting_range,
                "note": (
                    "within_gate: every analysed point (|deviation| <= gate, off the open boundary), the "
                    "top-level keys; within_reporting_range: those with |deviation| <= the reporting range, "
                    "the paper's way of reading Tables 5/7 (its Max/Min Error read ±20.00 mm)"
                ),
            },
        }


@dataclass(frozen=True)
class BestFitPose:
    """The best-fit's pose and how well the data determine it: what the focus stage's uncertainty
    budget (:mod:`troughscan.focus.budget`) needs from the inspection, and what ``inspection.json``
    keeps of it (under ``"pose"``).

    Parameters are the six of :data:`PARAMETERS`: a small rotation ω (rad) about
    ``rotation_center`` followed by a translation t (m), both in the reference (collector) frame.

    Attributes
    ----------
    T_reference_cloud : (4, 4) float64
        The fitted transform, cloud frame → reference frame.
    rotation_center : (3,) float64
        Center of the rotation parameters, reference frame (m).
    information : (6, 6) float64
        Normal matrix ``Σ JᵀJ`` of the point-to-surface residuals over the points the fit used
        (``J = [(p − c) × n, n]``; m²·points, m·points, points).
    covariance : (6, 6) float64
        ``s²·H⁺`` (rad², rad·m, m²): the statistical part of the pose's uncertainty.
    residual_sigma_mm : float
        ``s``: the RMS deviation of the analysed points (mm).
    """

    T_reference_cloud: np.ndarray
    rotation_center: np.ndarray
    information: np.ndarray
    covariance: np.ndarray
    residual_sigma_mm: float

    def __post_init__(self):
        for name, shape in (("rotation_center", (3,)), ("information", (6, 6)), ("covariance", (6, 6))):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != shape or not np.isfinite(v).all():
                raise InputError(name, f"expected a finite {shape} array, got shape {v.shape}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "T_reference_cloud", transform_matrix(self.T_reference_cloud, "T_reference_cloud"))

    @property
    def points(self) -> float:
        """Points the fit used: the trace of the translation block of :attr:`information` (Σ|n|²)."""
        return float(np.trace(self.information[3:, 3:]))

    def to_dict(self) -> dict:
        """The ``"pose"`` entry of ``inspection.json`` (plain lists; units in the names)."""
        sigma = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return {
            "parameters": list(PARAMETERS),
            "units": "rad about rotation_center_m (reference frame), then m",
            "rotation_center_m": self.rotation_center.tolist(),
            "information": self.information.tolist(),
            "covariance": self.covariance.tolist(),
            "parameter_sigma": sigma.tolist(),
            "residual_sigma_mm": float(self.residual_sigma_mm),
        }

    @classmethod
    def from_dict(cls, d: dict, T_reference_cloud) -> BestFitPose:
        """The inverse of :meth:`to_dict` (with the transform kept beside it in ``inspection.json``)."""
        try:
            return cls(
                T_reference_cloud,
                d["rotation_center_m"],
                d["information"],
                d["covariance"],
                float(d["residual_sigma_mm"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError("pose", f"not a best-fit pose ({exc!r})") from None


@dataclass
class InspectionResult:
    """The outcome of :func:`inspect`.

    Attributes
    ----------
    T_reference_cloud : (4, 4) float64
        Best-fit rigid transform, cloud frame → reference frame.
    iterations : int
        Best-fit iterations run on all points (each pairs every point with the surface and takes
        one step); the coarse stage's are in :attr:`coarse_iterations`.
    converged : bool
        A step computed from exact closest points moved the cloud by less than ``tolerance``.
    deviation : (N,) float64
        Signed deviation of every cloud point from the reference at ``T_reference_cloud`` (m),
        positive on the side of the reference normals; NaN for points beyond the gate.
    analyzed : (N,) bool
        Points counted in :attr:`statistics` (within the gate, not projecting onto the open boundary
        unless ``exclude_boundary=False``).
    feature : (N,) int8
        :class:`~troughscan.geometry.mesh.Feature` of each point's closest point (−1 beyond the gate).
    boundary : (N,) bool
        The closest point lies on the reference's open boundary.
    triangle : (N,) int64
        Closest triangle of the prepared reference (−1 beyond the gate).
    statistics : InspectionStatistics
        Tables 5/7 over the gate (``within_gate``, also under the flat names) and over the
        reporting range (``within_reporting_range``, the paper's way), each with its count.
    within_reporting_range : (N,) bool
        Analysed points with |deviation| ≤ :attr:`reporting_range`.
    information : (6, 6) float64
        Normal (information) matrix ``Σ JᵀJ`` of the last exact step in the parameters
        (ω rad about :attr:`rotation_center`, t m): the inverse covariance of the fit up to σ².
    rotation_center : (3,) float64
        Center of the rotation parameters: centroid of the initially placed cloud, reference frame (m).
        (``rotation_centre``: the former spelling, a read-only alias for one release.)
    eigenvalues : (6,) float64
        Eigenvalues of the information matrix in scaled parameters (L ω, t), L the cloud's RMS radius
        (m²·points), ascending.
    weakest_direction : (6,) float64
        Unit eigenvector of the smallest eigenvalue in the scaled parameters (L ω, t): the combination
        of motions the data constrain least. On a trough without ribs or end walls this is sliding
        along z; a small rotation about a z-parallel axis trading off with a vertical shift shows
        up as a mix of "rotation about z" and "translation along y".
    fixed_directions : (K, 6) float64
        Directions (scaled parameters) not moved because the data do not constrain them
        (eigenvalue ≤ ``min_eigenvalue_ratio`` × the largest); empty when all six are determined.
    parameter_sigma : (6,) float64
        1σ uncertainty of each parameter from the residual scatter (rad, rad, rad, m, m, m); NaN
        for a parameter in a fixed direction.
    covariance : (6, 6) float64
        Covariance of the six parameters (rad, m; rotation about :attr:`rotation_center`):
        ``s²·H⁺`` with H the information matrix and s the RMS deviation of the analysed points, in
        the determined directions (a fixed direction contributes nothing: its σ is NaN in
        :attr:`parameter_sigma`). It assumes independent point errors, so it is the statistical
        part of the pose's uncertainty only: what a rigid fit absorbs of a non-rigid shape is not
        in it (see :mod:`troughscan.focus.budget`).
    history : dict of (iterations,) arrays
        Per iteration: ``inliers`` (points the fit used), ``in_gate`` (points within the gate),
        ``threshold_m`` (trimming threshold used), ``rms_m`` and ``mean_m`` (of the fitted points),
        ``step_m``, ``exact`` (exact search rather than surface walk).
    reference : ReferenceReport
    gate : float
        The gate (m).
    reporting_range : float
        The reporting range of :attr:`statistics` ``.within_reporting_range`` (m).
    """

    T_reference_cloud: np.ndarray
    iterations: int
    converged: bool
    deviation: np.ndarray
    analyzed: np.ndarray
    feature: np.ndarray
    boundary: np.ndarray
    triangle: np.ndarray
    statistics: InspectionStatistics
    information: np.ndarray
    rotation_center: np.ndarray
    eigenvalues: np.ndarray
    weakest_direction: np.ndarray
    fixed_directions: np.ndarray
    parameter_sigma: np.ndarray
    history: dict
    reference: ReferenceReport
    gate: float
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    reporting_range: float = INSPECTION_REPORTING_RANGE_M
    within_reporting_range: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), repr=False)
    _radius: float = field(default=1.0, repr=False)
    coarse_iterations: int = 0
    #: The prepared reference's index the fit measured against (same sign convention).
    reference_index: MeshIndex | None = field(default=None, repr=False, compare=False)

    @property
    def rotation_centre(self) -> np.ndarray:
        """The former spelling of :attr:`rotation_center`; goes with the next release."""
        warnings.warn("InspectionResult.rotation_centre is now rotation_center", DeprecationWarning, stacklevel=2)
        return self.rotation_center

    @property
    def pose(self) -> BestFitPose:
        """The fitted pose with its information matrix and covariance (for the focus budget)."""
        return BestFitPose(
            self.T_reference_cloud, self.rotation_center, self.information, self.covariance, self.statistics.rms_mm
        )

    def describe_weakest_direction(self) -> str:
        """The weakest direction in words, e.g. ``"translation along z (1.00)"``."""
        return _describe(self.weakest_direction)

    def aligned(self, cloud) -> np.ndarray:
        """``cloud`` (N, 3, cloud frame) mapped into the reference frame by ``T_reference_cloud``."""
        return apply(self.T_reference_cloud, points_array(cloud, "cloud"))

    def summary(self) -> dict:
        """The dictionary written to ``inspection.json``: the paper's Tables 5/7 (the gate's figures
        under the flat keys, both sets under ``statistics``), the iterations, convergence, the
        transform and the pose's statistical uncertainty (``pose``: what the focus budget needs)."""
        d = self.statistics.to_dict()
        d.update(
            {
                "iterations": int(self.iterations),
                "converged": bool(self.converged),
                "T_reference_cloud": self.T_reference_cloud.tolist(),
                "pose": self.pose.to_dict(),
            }
        )
        return d


def _describe(v: np.ndarray) -> str:
    order = np.argsort(-np.abs(v))
    parts = [f"{PARAMETERS[i]} ({v[i]:+.2f})" for i in order if abs(v[i]) >= 0.2]
    return " + ".join(parts)


#: Coarse-to-fine defaults of :func:`inspect`: the coarse stage fits every k-th point, k ≤
#: ``COARSE_STRIDE_MAX``, keeping at least ``COARSE_MIN_POINTS``, to ``COARSE_TOLERANCE_FACTOR`` ×
#: the tolerance.
COARSE_STRIDE_MAX = 8
COARSE_MIN_POINTS = 250_000
COARSE_TOLERANCE_FACTOR = 100.0


def inspect(
    cloud,
    reference_mesh,
    gate: float = INSPECTION_GATE_M,
    init=None,
    *,
    max_iterations: int = BESTFIT_MAX_ITERATIONS,
    tolerance: float = 1e-6,
    exclude_boundary: bool = True,
    parts="scanned",
    orient: str = "fix",
    positive: str = "focus",
    trim_sigma: float = 3.0,
    min_eigenvalue_ratio: float = 1e-9,
    coarse_stride: int | None = None,
    reporting_range: float = INSPECTION_REPORTING_RANGE_M,
    progress: Callable[[int, int], None] | None = None,
) -> InspectionResult:
    """Best-fit ``cloud`` to ``reference_mesh`` and measure the signed deviation of every point.

    (Long because this docstring documents every option; the body is the paper's steps, each named.)

    The rigid transform minimises the RMS point-to-surface distance of the points within the gate
    (Gauss–Newton on the point-to-plane linearisation of the exact closest points; all points, no
    subsampling), iterated until a step computed from exact closest points moves the cloud by less
    than ``tolerance``. The paper's PolyWorks run needed 59 (gravity) and 26 (torsion) iterations
    with its own stopping rule; the iteration counts here are not comparable one to one.

    Parameters
    ----------
    cloud : (N, 3) array_like
        Measured points in the cloud frame (m), e.g. the merged registered scans.
    reference_mesh : TriangleMesh
        The reference model of the load case (collector frame, m); prepared by
        :func:`prepare_reference` with ``parts`` and ``orient``.
    gate : float
        Only points with |deviation| ≤ gate take part in the fit and the statistics (m). Default
        :data:`troughscan.defaults.INSPECTION_GATE_M`, the paper's ±20 cm.
    init : (4, 4) array_like, optional
        Initial ``T_reference_cloud`` (the paper's manual pre-alignment). Default identity.
    max_iterations : int
        Safety limit; reaching it gives ``converged=False`` and a :class:`RuntimeWarning`. Default
        :data:`troughscan.defaults.BESTFIT_MAX_ITERATIONS`.
    tolerance : float
        Convergence: largest motion of a step over the cloud's RMS sphere (m). Default 1 µm.
    exclude_boundary : bool
        Leave out of the fit and the statistics the points whose closest point lies on the open
        boundary of the reference (beyond its rim, in the gaps around ribs). Default True.
    parts, orient, positive
        See :func:`prepare_reference`. By default positive deviations lie on the focus side.
    trim_sigma : float
        The fit (not the statistics) uses, from the first pass on, only the points within
        ``trim_sigma`` robust σ (1.4826 × median |deviation| of the points within the gate, at
        least 1 mm). Default 3: room points (floor, walls) and multipath outliers that fall within
        the gate cannot pull the alignment, and a cloud of Gaussian noise loses only its 0.3 %
        tails, symmetrically. ``0`` is the paper's plain least squares over every point within
        the gate — right when the cloud holds the collector alone, as the paper's did.
    min_eigenvalue_ratio : float
        Directions of the 6×6 normal matrix with eigenvalue ≤ this × the largest are held fixed
        (reported in :attr:`InspectionResult.fixed_directions`) instead of solved for.
    coarse_stride : int, optional
        Coarse-to-fine: first fit every ``coarse_stride``-th point along the cloud's Morton curve
        (an even subsample) until a step moves the cloud by less than 100 × ``tolerance``, then all
        points from there to convergence, each starting from the closest triangle of its
        subsample neighbour. The result — transform, deviations, statistics, convergence — is
        that of the fit over all points; the coarse stage only saves the early iterations, when
        the cloud still moves by millimetres. Default: the largest stride up to 8 that keeps
        ≥ 250 000 points (1, i.e. off, below 500 000 points).
    reporting_range : float
        Half-width (m) of the range whose points the paper's Tables 5/7 report: the statistics are
        given over it (``statistics.within_reporting_range``) beside those over the gate. Default
        :data:`troughscan.defaults.INSPECTION_REPORTING_RANGE_M` (±20 mm); it must not exceed
        ``gate``.
    progress : callable(done, total), optional
        Called after each step (the reference prepared, the fit (coarse, then over all points), the
        statistics), as :func:`troughscan.register_scans` takes it (e.g. a
        :func:`troughscan.progress.progress_bar` callback). Quiet by default.

    Returns
    -------
    InspectionResult
        Statistics count the analysed points (within the gate, off the boundary); their max/min
        are not clipped. Colour maps (:mod:`troughscan.inspection.maps`) clip to their range.

    Raises
    ------
    InputError
        Bad arguments, or no point of the cloud within the gate of the reference.
    MeshError
        Unusable reference mesh (see :func:`prepare_reference`).
    ConvergenceError
        The fit lost every point (it diverged out of the gate).
    """
    cloud = points_array(cloud, "cloud")
    gate = positive_number(gate, "gate")
    reporting_range = positive_number(reporting_range, "reporting_range")
    if reporting_range > gate:
        raise InputError("reporting_range", f"{reporting_range:g} m exceeds the gate {gate:g} m")
    tolerance = positive_number(tolerance, "tolerance")
    tick = _steps(progress, 3)
    trim_sigma, ratio, coarse_stride = _checked_options(
        cloud, max_iterations, trim_sigma, min_eigenvalue_ratio, coarse_stride
    )
    T0 = np.eye(4) if init is None else transform_matrix(init, "init")  # the manual pre-alignment
    _, index, report = prepare_reference(reference_mesh, parts=parts, orient=orient, positive=positive)
    tick()
    # The native fit (it raises InputError for bad input, ConvergenceError for a fit that lost every
    # point); the coarse stage runs to COARSE_TOLERANCE_FACTOR × the tolerance.
    out = index.best_fit(
        cloud,
        T0,
        gate=gate,
        max_iterations=max_iterations,
        tolerance=tolerance,
        exclude_boundary=exclude_boundary,
        min_eigenvalue_ratio=ratio,
        trim_sigma=trim_sigma,
        coarse_stride=coarse_stride,
        coarse_tolerance=COARSE_TOLERANCE_FACTOR * tolerance,
    )
    tick()
    analyzed = out.inlier
    deviation = out.signed_distance
    stats = InspectionStatistics.of(deviation[analyzed], gate, reporting_range)
    within_reporting_range = analyzed & (np.abs(np.where(analyzed, deviation, np.inf)) <= reporting_range)
    if not out.converged:
        warnings.warn(
            RuntimeWarning(
                f"best-fit stopped after {out.iterations} iterations without "
                f"converging (last step {out.history_step[-1]:.3g} m)"
            ),
            stacklevel=2,
        )
    precision = _precision(out, stats, ratio)
    tick()
    return InspectionResult(
        T_reference_cloud=out.T_reference_cloud,
        iterations=int(out.iterations),
        converged=bool(out.converged),
        deviation=deviation,
        analyzed=analyzed,
        feature=out.feature,
        boundary=out.boundary,
        triangle=out.triangle,
        statistics=stats,
        rotation_center=out.centre,
        fixed_directions=out.fixed_directions,
        history=_history(out),
        reference=report,
        gate=gate,
        reporting_range=reporting_range,
        within_reporting_range=within_reporting_range,
        coarse_iterations=int(out.coarse_iterations),
        reference_index=index,
        **precision,
    )


def _checked_options(cloud, max_iterations, trim_sigma, min_eigenvalue_ratio, coarse_stride):
    """The best-fit options of :func:`inspect`, checked: ``(trim_sigma, min_eigenvalue_ratio, coarse_stride)``
    as floats and an int, the default stride chosen for the cloud's size."""
    if not (isinstance(max_iterations, (int, np.integer)) and max_iterations >= 1):
        raise InputError("max_iterations", f"must be an integer ≥ 1, got {max_iterations!r}")
    trim_sigma = float(trim_sigma)
    if not (np.isfinite(trim_sigma) and trim_sigma >= 0):
        raise InputError("trim_sigma", f"must be ≥ 0, got {trim_sigma!r}")
    ratio = float(min_eigenvalue_ratio)
    if not 0.0 <= ratio < 1.0:
        raise InputError("min_eigenvalue_ratio", f"must be in [0, 1), got {min_eigenvalue_ratio!r}")
    if coarse_stride is None:
        coarse_stride = max(1, min(COARSE_STRIDE_MAX, cloud.shape[0] // COARSE_MIN_POINTS))
    elif isinstance(coarse_stride, bool) or not isinstance(coarse_stride, (int, np.integer)) or coarse_stride < 1:
        raise InputError("coarse_stride", f"must be an integer ≥ 1, got {coarse_stride!r}")
    return trim_sigma, ratio, coarse_stride


def _steps(progress: Callable[[int, int], None] | None, total: int) -> Callable[[], None]:
    """A ``tick()`` that reports ``progress(done, total)`` after each of ``total`` steps (no-op without
    ``progress``)."""
    done = [0]

    def tick() -> None:
        done[0] += 1
        if progress is not None:
            progress(done[0], total)

    return tick


def _precision(out: BestFit, stats: InspectionStatistics, min_eigenvalue_ratio: float) -> dict:
    """How well the fit is determined, from the normal matrix of its last exact step: the information
    matrix in physical parameters, its eigen-decomposition in scaled ones, the weakest direction and
    the 1σ parameter uncertainties (NaN where a fixed direction touches the parameter)."""
    # Information matrix in physical parameters: x_scaled = S x with S = diag(L, L, L, 1, 1, 1).
    L = float(out.radius)
    S = np.array([L, L, L, 1.0, 1.0, 1.0])
    H_scaled = out.normal_matrix
    info = H_scaled * np.outer(S, S)
    evals, evecs = np.linalg.eigh(H_scaled)
    weakest = evecs[:, 0] * np.sign(evecs[np.argmax(np.abs(evecs[:, 0])), 0])
    # Covariance σ² H⁺ in the determined directions; a parameter touched by a fixed direction is NaN.
    keep = evals > min_eigenvalue_ratio * evals.max() if evals.max() > 0 else np.zeros(6, bool)
    sigma2 = stats.rms_mm**2 * 1e-6
    cov_scaled = (evecs[:, keep] / evals[keep]) @ evecs[:, keep].T * sigma2
    psig = np.sqrt(np.diag(cov_scaled)) / S
    if (~keep).any():
        touched = np.any(np.abs(evecs[:, ~keep]) > 1e-3, axis=1)
        psig[touched] = np.nan
    return {
        "information": info,
        "eigenvalues": evals,
        "weakest_direction": weakest,
        "parameter_sigma": psig,
        "covariance": cov_scaled / np.outer(S, S),
        "_radius": L,
    }


def _history(out: BestFit) -> dict:
    """The per-iteration history of the native fit under :attr:`InspectionResult.history`'s names."""
    return {
        "inliers": out.history_inliers.astype(np.int64),
        "in_gate": out.history_in_gate.astype(np.int64),
        "threshold_m": out.history_threshold,
        "rms_m": out.history_rms,
        "mean_m": out.history_mean,
        "step_m": out.history_step,
        "exact": out.history_exact > 0,
    }


#: Names that lived here before the stage's files and command line moved out; importable from here
#: for one release (module, name).
_MOVED = {
    "read_reference_mesh": ("troughscan.io.inspection_files", "read_reference_mesh"),
    "read_transform_json": ("troughscan.io.inspection_files", "read_transform_json"),
    "write_inspection_json": ("troughscan.io.inspection_files", "write_inspection_json"),
    "add_inspect_subcommand": ("troughscan.cli.inspect", "add_parser"),
    "run_inspect_cli": ("troughscan.cli.inspect", "run"),
}


def __getattr__(name):
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    module, new = _MOVED[name]
    warnings.warn(
        f"troughscan.inspection.bestfit.{name} moved to {module}.{new}; the old path goes in the next release",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(importlib.import_module(module), new)
