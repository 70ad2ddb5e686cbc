"""Bringing a registered cloud into the collector frame: the step between registration and
inspection that the paper did by picking common points by hand (§3.2.2), here automatic.

:func:`align_to_reference` is the orchestrator. From the start pose of one of three methods —

``"auto"`` (default)
    the trough found in the cloud and in the model by the same shape analysis
    (:func:`~troughscan.alignment.trough.find_trough`: axis, vertex line, optical axis, mid-length),
    frame matched to frame; the trough's own symmetry (a half turn about its optical axis swaps the
    ends and mirrors it top to bottom) leaves two candidates, scored against the model by the robust
    σ of the thinned cloud's deviations (after a short best-fit of each when the scores are close) —
    a loaded trough is not symmetric (gravity sags it downward), the wrong candidate fits it worse;
``"pairs"``
    picked point pairs (:mod:`.pairs`, Kabsch), as the paper did;
``"init"``
    a given ``T_reference_cloud``;

— the cloud is cropped to the collector's box at that pose (:class:`~troughscan.alignment.crop.CollectorBox`)
and best-fit to the model by :func:`troughscan.inspection.bestfit.inspect`. A fit that ends poorly
(not converged, too few of the box's points fitted, the model's surface not covered, an RMS far above
the scanner noise, a trough of another focal length) raises :class:`~troughscan.errors.ConvergenceError`
instead of returning numbers from a wrong frame.

A trough is nearly invariant to sliding along its axis: only its ribs and ends pin it. The final
fit's weakest direction (usually "translation along z") and how weak it is are reported
(:attr:`Alignment.weak_direction`, :attr:`Alignment.weak_ratio`), never an error by themselves.

Frames: the cloud in its own frame ("cloud", e.g. a registered world frame), the reference in the
collector frame; ``T_reference_cloud`` maps cloud points into it. Metres; millimetres in summaries.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .._validate import points_array, transform_matrix
from .._validate import positive as positive_number
from ..defaults import INSPECTION_GATE_M
from ..errors import ConvergenceError, InputError
from ..geometry.kdtree import KdTree
from ..geometry.mesh import TriangleMesh
from ..geometry.transforms import apply, invert, make
from ..inspection.bestfit import InspectionResult, inspect
from ..inspection.reference import prepare_reference
from .crop import CROP_MARGIN, CollectorBox, Crop
from .pairs import pairs_transform
from .trough import VOXEL, TroughFrame, find_trough, thin_cloud

METHODS = ("auto", "pairs", "init")

#: The half turn about the trough's optical axis (x): the symmetry its shape alone cannot resolve.
HALF_TURN_X = make(np.diag([1.0, -1.0, -1.0]), np.zeros(3))

#: Model samples per square metre of its scanned surface (spacing ~3 cm), thinned like the cloud.
MODEL_SAMPLE_SPACING = 0.03

#: The short best-fit that refines close candidates before scoring them again (thinned cloud):
#: iterations and tolerance (m).
SHORT_FIT_ITERATIONS = 12
SHORT_FIT_TOLERANCE = 1e-4

#: The better candidate as matched wins outright when the other's score is this many times worse.
QUICK_MARGIN = 1.3

#: A candidate fitting fewer than this share of the best candidate's points is out of the running.
MIN_CANDIDATE_SHARE = 0.8

#: Eigenvalue ratio (weakest / strongest, scaled parameters) below which the weakest direction is weak.
WEAK_RATIO = 1e-3


@dataclass(frozen=True)
class Candidate:
    """One start pose of the automatic alignment after its short best-fit.

    Attributes
    ----------
    T_reference_cloud : (4, 4) float64
        The pose as matched, or after a short best-fit when the quick scores were too close.
    half_turn : bool
        The candidate turned half about the trough's optical axis (ends swapped).
    robust_sigma_mm : float
        1.4826 × median |deviation| of the thinned points within the gate (mm): the score, lower is better.
    points : int
        Thinned points within the gate.
    """

    T_reference_cloud: np.ndarray
    half_turn: bool
    robust_sigma_mm: float
    points: int

    def to_dict(self) -> dict:
        return {
            "T_reference_cloud": self.T_reference_cloud.tolist(),
            "half_turn": self.half_turn,
            "robust_sigma_mm": self.robust_sigma_mm,
            "points": self.points,
        }


@dataclass
class Alignment:
    """A cloud aligned to the reference model.

    Attributes
    ----------
    T_reference_cloud : (4, 4) float64
        Cloud frame → reference (collector) frame, from the final best-fit.
    method : "auto" | "pairs" | "init"
    inspection : InspectionResult
        The final best-fit of the cropped cloud ``cloud[crop.mask]`` (its per-point arrays refer to
        those points).
    crop : Crop
        The collector box at the start pose and what it kept and cut of the cloud.
    fitness : float
        Share of the box's points that the final fit analysed (within the gate, off the boundary).
    coverage : float
        Share of the model's scanned surface (thinned samples) with a cloud point within a voxel.
    converged : bool
    candidates : list of Candidate
        The automatic method's candidates, the chosen one first (empty for "pairs" and "init").
    weak_direction : str
        The final fit's weakest direction in words (:meth:`InspectionResult.describe_weakest_direction`).
    weak_ratio : float
        Its eigenvalue over the strongest one's (scaled parameters); below :data:`WEAK_RATIO` weak.
    trough : TroughFrame or None
        The trough found in the cloud (automatic method).
    model_trough : TroughFrame or None
        The same analysis of the model.
    coarse_seconds : float
        Wall time up to the start of the final best-fit (s).
    """

    T_reference_cloud: np.ndarray
    method: str
    inspection: InspectionResult = field(repr=False)
    crop: Crop = field(repr=False)
    fitness: float
    coverage: float
    converged: bool
    candidates: list
    weak_direction: str
    weak_ratio: float
    trough: TroughFrame | None = None
    model_trough: TroughFrame | None = None
    coarse_seconds: float = 0.0

    @property
    def weak(self) -> bool:
        """The final fit has a weakly determined direction (see :attr:`weak_ratio`)."""
        return self.weak_ratio < WEAK_RATIO

    def summary(self) -> dict:
        """A JSON-ready record of the alignment (mm and degrees where named so)."""
        st = self.inspection.statistics
        return {
            "method": self.method,
            "T_reference_cloud": self.T_reference_cloud.tolist(),
            "converged": self.converged,
            "fitness": self.fitness,
            "coverage": self.coverage,
            "rms_mm": float(st.rms_mm),
            "points_analyzed": int(st.points_analyzed),
            "crop": self.crop.to_dict(),
            "weak_direction": self.weak_direction,
            "weak_ratio": self.weak_ratio,
            "candidates": [c.to_dict() for c in self.candidates],
            "trough_focal_length_m": None if self.trough is None else self.trough.focal_length,
            "model_focal_length_m": None if self.model_trough is None else self.model_trough.focal_length,
            "coarse_seconds": round(self.coarse_seconds, 3),
        }


@dataclass(frozen=True, eq=False)
class AlignmentModel:
    """The reference model as the alignment uses it, prepared once for many clouds.

    Attributes
    ----------
    mesh : TriangleMesh
        The prepared reference (scanned parts, consistent orientation, normals toward the focus;
        :func:`~troughscan.inspection.reference.prepare_reference`), collector frame (m).
    index : MeshIndex
        Its closest-point index.
    samples : (M, 3) float64
        Its surface sampled by area and thinned like a cloud (m).
    box : CollectorBox
        The collector box around the structure (collector frame).
    voxel : float
        The thinning voxel (m).
    """

    mesh: TriangleMesh
    index: object
    samples: np.ndarray
    box: CollectorBox
    voxel: float

    @classmethod
    def of(
        cls,
        reference: TriangleMesh,
        *,
        voxel: float = VOXEL,
        margin: float = CROP_MARGIN,
        floor_y: float | None = None,
        parts="scanned",
        orient: str = "fix",
        positive: str = "focus",
    ) -> AlignmentModel:
        """Prepare ``reference`` (collector frame, m) for :func:`align_to_reference`; ``margin`` and
        ``floor_y`` shape the box (:meth:`CollectorBox.from_mesh`), ``parts``, ``orient`` and
        ``positive`` the preparation."""
        if not isinstance(reference, TriangleMesh):
            raise InputError("reference", f"expected a TriangleMesh, got {type(reference).__name__}")
        voxel = positive_number(voxel, "voxel")
        mesh, index, _ = prepare_reference(reference, parts=parts, orient=orient, positive=positive, warn=False)
        samples = thin_cloud(_surface_samples(mesh, MODEL_SAMPLE_SPACING), voxel)
        return cls(mesh, index, samples, CollectorBox.from_mesh(reference, margin, floor_y=floor_y), voxel)

    @cached_property
    def trough(self) -> TroughFrame:
        """The trough found in the model by the same analysis as in a cloud (:func:`find_trough`)."""
        return find_trough(self.samples, voxel=self.voxel, thinned=True)


def align_to_reference(
    cloud,
    reference: TriangleMesh | AlignmentModel,
    *,
    init=None,
    pairs=None,
    gate: float = INSPECTION_GATE_M,
    voxel: float = VOXEL,
    margin: float = CROP_MARGIN,
    floor_y: float | None = None,
    min_fitness: float = 0.5,
    min_coverage: float = 0.3,
    max_rms_mm: float = 15.0,
    focal_tolerance: float = 0.1,
    **inspect_options,
) -> Alignment:
    """Align a registered cloud to the reference model and best-fit it (long: the options' documentation).

    Parameters
    ----------
    cloud : (N, 3) array_like
        The registered cloud (m), in any frame; the room may be in it.
    reference : TriangleMesh or AlignmentModel
        The reference model (collector frame, m), as :func:`troughscan.inspect` takes it, or prepared
        once for many clouds (:meth:`AlignmentModel.of`; ``voxel``, ``margin``, ``floor_y`` and the
        preparation options are then its own).
    init : (4, 4) array_like, optional
        A start ``T_reference_cloud`` (method "init").
    pairs : (cloud_points, reference_points) or path, optional
        Picked point pairs, ≥ 3 non-collinear (method "pairs"): two (K, 3) arrays (m), or a CSV file of
        rows ``x_cloud,y_cloud,z_cloud,x_ref,y_ref,z_ref`` (:func:`~troughscan.alignment.pairs.read_point_pairs`).
        Without ``init`` and ``pairs`` the method is "auto".
    gate : float
        Best-fit gate (m); default the paper's ±20 cm.
    voxel : float
        Voxel of the thinned cloud the coarse stages run on (m).
    margin : float
        Margin of the collector box around the model (m).
    floor_y : float, optional
        Height of the floor in the collector frame (m), when known: the box is cut 8 cm above it.
    min_fitness : float
        Least share of the box's points the final fit must analyse.
    min_coverage : float
        Least share of the model's scanned surface the aligned cloud must cover.
    max_rms_mm : float
        Largest RMS deviation of the final fit (mm): a trough measured to a few mm reads ~4 mm; a
        wrong frame reads tens.
    focal_tolerance : float
        Automatic method: largest relative difference between the focal lengths of the trough found
        in the cloud and in the model.
    **inspect_options
        Passed to :func:`troughscan.inspect` for the final fit (e.g. ``trim_sigma``, ``tolerance``);
        ``parts``, ``orient`` and ``positive`` prepare the reference
        (:func:`~troughscan.inspection.reference.prepare_reference`).

    Returns
    -------
    Alignment

    Raises
    ------
    InputError
        Bad arguments (both ``init`` and ``pairs``; bad pairs).
    ConvergenceError
        No trough in the cloud, or a fit that ends poorly (see the module notes).
    """
    t0 = time.perf_counter()
    cloud = points_array(cloud, "cloud")
    if init is not None and pairs is not None:
        raise InputError("init", "give either init or pairs, not both")
    gate = positive_number(gate, "gate")
    if not isinstance(reference, AlignmentModel):
        prep = {k: inspect_options.pop(k) for k in ("parts", "orient", "positive") if k in inspect_options}
        reference = AlignmentModel.of(reference, voxel=voxel, margin=margin, floor_y=floor_y, **prep)
    index, box, voxel = reference.index, reference.box, reference.voxel
    thinned = thin_cloud(cloud, voxel)

    trough = model_trough = None
    candidates: list = []
    if pairs is not None:
        method, T_start = "pairs", pairs_transform(pairs)
    elif init is not None:
        method, T_start = "init", transform_matrix(init, "init")
    else:
        method = "auto"
        trough = find_trough(thinned, voxel=voxel, thinned=True)
        model_trough = reference.trough
        _check_shape(trough, model_trough, focal_tolerance)
        candidates = _scored_candidates(thinned, index, box, trough, model_trough, gate)
        T_start = candidates[0].T_reference_cloud

    crop = box.posed(invert(T_start)).crop(cloud)
    coarse_seconds = time.perf_counter() - t0
    if crop.kept == 0:
        raise ConvergenceError(f"alignment ({method}): no cloud point lies in the collector box at the start pose")
    ins = _final_fit(cloud[crop.mask], reference.mesh, gate, T_start, inspect_options, method)
    fitness = float(ins.analyzed.mean())
    coverage = _coverage(reference.samples, apply(ins.T_reference_cloud, thinned), voxel)
    weak_ratio = float(ins.eigenvalues[0] / ins.eigenvalues[-1]) if ins.eigenvalues[-1] > 0 else 0.0
    result = Alignment(
        T_reference_cloud=ins.T_reference_cloud,
        method=method,
        inspection=ins,
        crop=crop,
        fitness=fitness,
        coverage=coverage,
        converged=bool(ins.converged),
        candidates=candidates,
        weak_direction=ins.describe_weakest_direction(),
        weak_ratio=weak_ratio,
        trough=trough,
        model_trough=model_trough,
        coarse_seconds=coarse_seconds,
    )
    _check_fit(result, min_fitness, min_coverage, max_rms_mm)
    return result


def _surface_samples(mesh: TriangleMesh, spacing: float) -> np.ndarray:
    """Points spread over the mesh's surface by area, about one per ``spacing``² (m); fixed seed."""
    rng = np.random.default_rng(0x7A11)
    area = mesh.areas()
    n = max(1000, int(area.sum() / spacing**2))
    tri = mesh.triangles[rng.choice(area.size, n, p=area / area.sum())]
    r1 = np.sqrt(rng.random(n))[:, None]
    r2 = rng.random(n)[:, None]
    v = mesh.vertices
    return v[tri[:, 0]] * (1 - r1) + v[tri[:, 1]] * (r1 * (1 - r2)) + v[tri[:, 2]] * (r1 * r2)


def _check_shape(trough: TroughFrame, model: TroughFrame, focal_tolerance: float) -> None:
    """The trough found in the cloud has the model's focal length (else it is another curved thing)."""
    rel = abs(trough.focal_length - model.focal_length) / model.focal_length
    if rel > focal_tolerance:
        raise ConvergenceError(
            f"alignment (auto): the trough found in the cloud has focal length {trough.focal_length:.3f} m, "
            f"the model's {model.focal_length:.3f} m ({100 * rel:.0f} % apart, "
            f"tolerance {100 * focal_tolerance:.0f} %): "
            "not the modelled collector; pass pairs or init"
        )


def _scored_candidates(thinned, index, box, trough: TroughFrame, model: TroughFrame, gate: float) -> list:
    """The two frame matches (as found; turned half about the optical axis), scored; the best first
    (candidates with too few points dropped from the race).

    Each is scored first as matched (closest points, cheap); when the two scores are closer than
    :data:`QUICK_MARGIN` — the frame match's own error (a few hundredths of a degree, a centimetre
    along the axis) can hide the model's asymmetry — both are refined by a short best-fit and
    scored again."""
    starts = [
        (half, model.T_cloud_trough @ (HALF_TURN_X if half else np.eye(4)) @ invert(trough.T_cloud_trough))
        for half in (False, True)
    ]
    ranked = _ranked([Candidate(T, half, *_score(_deviations(thinned, index, box, T, gate))) for half, T in starts])
    if ranked[1].robust_sigma_mm >= QUICK_MARGIN * ranked[0].robust_sigma_mm:
        return ranked
    refined = []
    for half, T in starts:
        T_fit, dev = _short_fit(thinned, index, box, T, gate)
        refined.append(Candidate(T_fit, half, *_score(dev)))
    return _ranked(refined)


def _score(dev: np.ndarray) -> tuple[float, int]:
    """``(robust σ in mm, points)`` of a candidate's deviations (m): 1.4826 × median |deviation|."""
    return (1.4826e3 * float(np.median(np.abs(dev))) if dev.size else np.inf), int(dev.size)


def _ranked(candidates: list) -> list:
    most = max(c.points for c in candidates)
    if most == 0:
        raise ConvergenceError("alignment (auto): no thinned point lies within the gate of the model at any candidate")
    return sorted(candidates, key=lambda c: (c.points < MIN_CANDIDATE_SHARE * most, c.robust_sigma_mm))


def _deviations(thinned: np.ndarray, index, box: CollectorBox, T: np.ndarray, gate: float) -> np.ndarray:
    """Signed distances (m) to the model of the thinned points in the box at ``T``, within the gate."""
    pts = thinned[box.mask(thinned, T)]
    if pts.shape[0] == 0:
        return np.empty(0)
    d = index.closest_points(apply(T, pts), gate).signed_distance
    return d[np.isfinite(d)]


def _short_fit(thinned: np.ndarray, index, box: CollectorBox, T: np.ndarray, gate: float):
    """A short best-fit of the thinned cloud's points in the box at ``T``: ``(T_reference_cloud, deviations (m)
    of the points it used)``."""
    inside = box.mask(thinned, T)
    pts = np.ascontiguousarray(thinned[inside])
    if pts.shape[0] < 10:
        return T, np.empty(0)
    try:
        out = index.best_fit(pts, T, gate, SHORT_FIT_ITERATIONS, SHORT_FIT_TOLERANCE, True, 1e-9, 3.0)
    except ConvergenceError:
        return T, np.empty(0)
    return np.asarray(out.T_reference_cloud), np.asarray(out.signed_distance)[np.asarray(out.inlier)]


def _final_fit(points, model, gate, T_start, options: dict, method: str) -> InspectionResult:
    """The full best-fit of ``points`` to the prepared ``model`` (kept as prepared: all its parts, its
    normals' sign) from the start pose; a fit that loses every point is this method's failure."""
    try:
        return inspect(points, model, gate, init=T_start, parts="all", positive="normals", **options)
    except ConvergenceError as exc:
        raise ConvergenceError(
            f"alignment ({method}): the best-fit from the start pose failed: {exc}", iterations=exc.iterations
        ) from None
    except InputError as exc:
        if getattr(exc, "argument", None) == "cloud":
            raise ConvergenceError(f"alignment ({method}): no point of the cloud near the model: {exc}") from None
        raise


def _coverage(samples: np.ndarray, aligned: np.ndarray, voxel: float) -> float:
    """Share of the model's thinned samples with an aligned thinned cloud point within ``voxel``."""
    d, _ = KdTree(aligned).query(samples, k=1, max_distance=voxel)
    return float(np.isfinite(d).mean())


def _check_fit(a: Alignment, min_fitness: float, min_coverage: float, max_rms_mm: float) -> None:
    """Raise :class:`ConvergenceError` for a fit that ended poorly (the numbers in the message)."""
    rms = float(a.inspection.statistics.rms_mm)
    problems = []
    if not a.converged:
        problems.append(f"not converged after {a.inspection.iterations} iterations")
    if a.fitness < min_fitness:
        problems.append(f"fitness {a.fitness:.3f} < {min_fitness} (share of the box's points fitted)")
    if a.coverage < min_coverage:
        problems.append(f"coverage {a.coverage:.3f} < {min_coverage} (share of the model's surface with cloud points)")
    if not rms <= max_rms_mm:
        problems.append(f"RMS deviation {rms:.1f} mm > {max_rms_mm} mm")
    if problems:
        raise ConvergenceError(
            f"alignment ({a.method}) ended poorly: " + "; ".join(problems) + ". The cloud is not in the model's frame; "
            "check the reference, or give picked point pairs (pairs=) or a start pose (init=)",
            iterations=int(a.inspection.iterations),
            fitness=a.fitness,
            inlier_rmse=1e-3 * rms,
        )
