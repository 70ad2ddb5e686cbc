"""Inspection: best-fit of a measured cloud to the reference mesh and the signed deviation of every
point (Guidi et al. 2020, §4.1.1 and §4.2; Tables 5 and 7).

This is the step PolyWorks IMInspect did in the paper: the merged cloud is roto-translated onto the
finite-element model of the same load case by minimising the RMS point-to-surface distance of the
points within ±20 cm, with all points and no iteration limit, and the distance of each point from
the model, along the surface normal, is its *deviation*.

Frames and units: the cloud is in its own frame ("cloud", e.g. the registered world frame), the
reference mesh in the collector frame ("reference": x optical axis toward the focus, y up, z along
the length; metres). The result's ``T_reference_cloud`` maps cloud points into the reference frame,
``p_reference = T_reference_cloud @ p_cloud``. Deviations are in metres in arrays and files and in
millimetres in the statistics (``mean_mm`` …).

Sign: positive on the side the reference's triangle normals point to, and by default those are
made to face the focus (+x; see :func:`prepare_reference`, ``positive="focus"``) after the
orientation has been made consistent. So on the trough's scanned rear face a positive deviation
means the measured surface lies on the focus side of the model (into the shell as seen by the
scanners), and a dent pushed away from the focus — the paper's −5…−10 mm areas — reads negative.
On a rib side the consistent orientation makes + point into the rib, again away from the scanners.
"""

from __future__ import annotations

import argparse
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .._validate import points_array, transform_matrix
from .._validate import positive as positive_number
from ..errors import ConvergenceError, FileFormatError, InputError, MeshError
from ..geometry.mesh import MeshIndex, TriangleMesh
from ..geometry.parts import Part

__all__ = [
    "InspectionResult", "ReferenceReport", "ReferenceWarning", "DeviationStatistics", "SCANNED_PARTS",
    "inspect", "prepare_reference", "read_reference_mesh", "write_inspection_json",
    "add_inspect_subcommand",
]

#: The faces a scanner behind the collector sees: the rear face of the shell and the ribs. The
#: reflective face lies only film + metal (1.6 mm) in front of the rear face: left in, it would
#: capture every rear point whose noise reaches past the metal's mid-plane.
SCANNED_PARTS = (Part.REAR, Part.RIB)

#: Degenerate: smallest altitude below this fraction of the longest edge (the core's criterion).
_DEGENERATE = 1e-12

#: Names of the six best-fit parameters (rotation about the rotation centre, then translation).
PARAMETERS = ("rotation about x", "rotation about y", "rotation about z",
              "translation along x", "translation along y", "translation along z")


class ReferenceWarning(UserWarning):
    """The reference mesh was changed before use (triangles removed or re-oriented)."""


@dataclass(frozen=True)
class ReferenceReport:
    """What :func:`prepare_reference` found and did.

    Attributes
    ----------
    parts : tuple of Part or None
        Part labels kept (None: the whole mesh).
    triangles : int
        Triangles of the prepared reference.
    welded_vertices : int
        Vertices merged because they had bit-identical coordinates (STL stores no shared vertices).
    degenerate_triangles, duplicate_triangles : int
        Removed triangles: degenerate (smallest altitude < 1e-12 of the longest edge) and repeated
        (same three vertices as an earlier triangle, whatever their order).
    inconsistent_edges : int
        Edges shared by two triangles that traverse them in the same direction (their normals on
        opposite sides of the surface) before re-orientation.
    flipped_triangles : int
        Triangles whose vertex order was reversed to make the orientation consistent.
    turned_to_focus : int
        Triangles reversed (whole connected parts) so that the normals face the focus side, +x
        (``positive="focus"``).
    boundary_edges, non_manifold_edges : int
        Edges used by one triangle (the open rim) and by three or more.
    """

    parts: tuple | None
    triangles: int
    welded_vertices: int
    degenerate_triangles: int
    duplicate_triangles: int
    inconsistent_edges: int
    flipped_triangles: int
    turned_to_focus: int
    boundary_edges: int
    non_manifold_edges: int

    def messages(self) -> list[str]:
        """One sentence per change made to the mesh."""
        out = []
        if self.degenerate_triangles:
            out.append(f"removed {self.degenerate_triangles} degenerate (zero-area) triangles")
        if self.duplicate_triangles:
            out.append(f"removed {self.duplicate_triangles} duplicate triangles")
        if self.flipped_triangles:
            out.append(f"{self.inconsistent_edges} edges had inconsistent orientation: flipped "
                       f"{self.flipped_triangles} triangles so that every connected part keeps the "
                       "normals of its larger area")
        if self.turned_to_focus:
            out.append(f"reversed {self.turned_to_focus} triangles so that the normals face the focus "
                       "side (+x): positive deviations lie toward the focus")
        return out


@dataclass(frozen=True)
class DeviationStatistics:
    """The paper's Tables 5 and 7: statistics of the signed deviations of the analysed points.

    Points analysed are those within the gate (|deviation| ≤ gate) whose closest point is not on
    the open boundary of the reference (unless boundary points were included). ``max_mm`` and
    ``min_mm`` are the extreme deviations of those points, not clipped to any display range
    (the colour maps clip; these do not). σ is the population standard deviation, so
    ``rms² = mean² + σ²``.
    """

    points_analyzed: int
    mean_mm: float
    sigma_mm: float
    rms_mm: float
    max_mm: float
    min_mm: float

    @classmethod
    def of(cls, deviation_m: np.ndarray) -> "DeviationStatistics":
        d = np.asarray(deviation_m, dtype=np.float64) * 1e3
        if d.size == 0:
            raise InputError("deviation", "no analysed point")
        mean = float(d.mean())
        return cls(int(d.size), mean, float(d.std()), float(np.sqrt(np.mean(d * d))), float(d.max()), float(d.min()))

    def to_dict(self) -> dict:
        return {"points_analyzed": self.points_analyzed, "mean_mm": self.mean_mm, "sigma_mm": self.sigma_mm,
                "rms_mm": self.rms_mm, "max_mm": self.max_mm, "min_mm": self.min_mm}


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
        :class:`~troughscan.mesh.Feature` of each point's closest point (−1 beyond the gate).
    boundary : (N,) bool
        The closest point lies on the reference's open boundary.
    triangle : (N,) int64
        Closest triangle of the prepared reference (−1 beyond the gate).
    statistics : DeviationStatistics
    information : (6, 6) float64
        Normal (information) matrix ``Σ JᵀJ`` of the last exact step in the parameters
        (ω rad about :attr:`rotation_centre`, t m): the inverse covariance of the fit up to σ².
    rotation_centre : (3,) float64
        Centre of the rotation parameters: centroid of the initially placed cloud, reference frame (m).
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
    history : dict of (iterations,) arrays
        Per iteration: ``inliers`` (points the fit used), ``in_gate`` (points within the gate),
        ``threshold_m`` (trimming threshold used), ``rms_m`` and ``mean_m`` (of the fitted points),
        ``step_m``, ``exact`` (exact search rather than surface walk).
    reference : ReferenceReport
    gate : float
        The gate (m).
    """

    T_reference_cloud: np.ndarray
    iterations: int
    converged: bool
    deviation: np.ndarray
    analyzed: np.ndarray
    feature: np.ndarray
    boundary: np.ndarray
    triangle: np.ndarray
    statistics: DeviationStatistics
    information: np.ndarray
    rotation_centre: np.ndarray
    eigenvalues: np.ndarray
    weakest_direction: np.ndarray
    fixed_directions: np.ndarray
    parameter_sigma: np.ndarray
    history: dict
    reference: ReferenceReport
    gate: float
    _radius: float = field(default=1.0, repr=False)
    coarse_iterations: int = 0
    #: The prepared reference's index the fit measured against (same sign convention).
    reference_index: Optional[MeshIndex] = field(default=None, repr=False, compare=False)

    def describe_weakest_direction(self) -> str:
        """The weakest direction in words, e.g. ``"translation along z (1.00)"``."""
        return _describe(self.weakest_direction)

    def aligned(self, cloud) -> np.ndarray:
        """``cloud`` (N, 3, cloud frame) mapped into the reference frame by ``T_reference_cloud``."""
        from ..geometry.transforms import apply

        return apply(self.T_reference_cloud, points_array(cloud, "cloud"))

    def summary(self) -> dict:
        """The dictionary written to ``inspection.json`` (keys of the paper's Tables 5/7 plus the
        iterations, convergence and transform)."""
        d = self.statistics.to_dict()
        d.update({"iterations": int(self.iterations), "converged": bool(self.converged),
                  "T_reference_cloud": self.T_reference_cloud.tolist()})
        return d


def _describe(v: np.ndarray) -> str:
    order = np.argsort(-np.abs(v))
    parts = [f"{PARAMETERS[i]} ({v[i]:+.2f})" for i in order if abs(v[i]) >= 0.2]
    return " + ".join(parts)


# ---------------------------------------------------------------------- reference preparation
def prepare_reference(mesh: TriangleMesh, *, parts="scanned", orient: str = "fix", positive: str = "focus",
                      warn: bool = True) -> tuple[TriangleMesh, MeshIndex, ReferenceReport]:
    """Make a reference mesh fit for signed closest-point queries.

    Steps, each reported in the returned :class:`ReferenceReport` (and as a
    :class:`ReferenceWarning` when ``warn`` and something was changed):

    1. keep the scanned parts (``parts="scanned"``: :data:`SCANNED_PARTS` when any triangle carries
       the :attr:`~Part.REAR` label, else the whole mesh; ``"all"``; or a sequence of
       :class:`~troughscan.parts.Part`);
    2. weld vertices with bit-identical coordinates;
    3. remove degenerate and duplicate triangles;
    4. check that every edge shared by two triangles is traversed in opposite directions; if not,
       ``orient="fix"`` flips triangles so that it is, keeping in every connected part the normals
       of its larger area (the rear face of a trough outweighs its ribs), and ``orient="raise"``
       raises :class:`~troughscan.errors.MeshError`;
    5. ``positive="focus"`` (default): reverse every connected part whose area-weighted mean normal
       points to −x (the reference is in the collector frame, x from the vertex toward the focus), so
       that a positive deviation always lies on the focus side whatever orientation the mesh file
       used — the paper's sign, in which dents pushed toward the scanners read −5…−10 mm. Parts whose
       mean normal is nearly perpendicular to x (|mean nₓ| ≤ 0.1) are left alone.
       ``positive="normals"``: keep the normals as they are (after step 4).

    Returns
    -------
    (TriangleMesh, MeshIndex, ReferenceReport)
        The prepared mesh (collector frame, m), its index and the report.
    """
    if not isinstance(mesh, TriangleMesh):
        raise InputError("reference_mesh", f"expected a TriangleMesh, got {type(mesh).__name__}")
    if orient not in ("fix", "raise"):
        raise InputError("orient", f"must be 'fix' or 'raise', got {orient!r}")
    if positive not in ("focus", "normals"):
        raise InputError("positive", f"must be 'focus' or 'normals', got {positive!r}")
    kept = None
    if isinstance(parts, str):
        if parts == "scanned":
            if np.any(mesh.parts == int(Part.REAR)):
                kept = SCANNED_PARTS
        elif parts != "all":
            raise InputError("parts", f"must be 'scanned', 'all' or a sequence of Part, got {parts!r}")
    else:
        kept = tuple(Part(int(p)) for p in parts)
    if kept is not None:
        mesh = mesh.select(kept)
    # Weld bit-identical vertices (unused ones drop out).
    verts, inverse = np.unique(mesh.vertices, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    tri = inverse[mesh.triangles]
    welded = mesh.vertices.shape[0] - verts.shape[0]
    # Degenerate triangles, by the core's criterion.
    a, b, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest2 = np.max([np.einsum("ij,ij->i", e, e) for e in (b - a, c - a, c - b)], axis=0)
    degenerate = ~(twice_area > _DEGENERATE * longest2)
    # Duplicates: the same vertex set, in any order; the first occurrence stays.
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    unique = np.zeros(tri.shape[0], dtype=bool)
    unique[first] = True
    duplicate = ~unique & ~degenerate
    keep = ~degenerate & unique
    if not keep.any():
        raise MeshError("reference_mesh", "every triangle is degenerate")
    tri = tri[keep]
    part_labels = mesh.parts[keep]
    used, inv2 = np.unique(tri.ravel(), return_inverse=True)
    clean = TriangleMesh(verts[used], inv2.reshape(-1, 3), part_labels)
    index = clean.index()
    topo = index._surface().topology()
    flipped = 0
    if topo["inconsistent_edges"]:
        if orient == "raise":
            raise MeshError("reference_mesh", f"{topo['inconsistent_edges']} edges are shared by two "
                            "triangles with opposite normals (inconsistent orientation); pass "
                            "orient='fix' to re-orient")
        flips = index._surface().orientation_flips()
        flipped = int(flips.sum())
        t2 = clean.triangles.copy()
        t2[flips] = t2[flips][:, [0, 2, 1]]
        clean = TriangleMesh(clean.vertices, t2, clean.parts)
        index = clean.index()
    turned = 0
    if positive == "focus":
        turn = _components_facing_away_from_focus(clean)
        turned = int(turn.sum())
        if turned:
            t2 = clean.triangles.copy()
            t2[turn] = t2[turn][:, [0, 2, 1]]
            clean = TriangleMesh(clean.vertices, t2, clean.parts)
            index = clean.index()
    report = ReferenceReport(kept, clean.num_triangles, int(welded), int(degenerate.sum()), int(duplicate.sum()),
                             int(topo["inconsistent_edges"]), flipped, turned, int(topo["boundary_edges"]),
                             int(topo["non_manifold_edges"]))
    if warn:
        for msg in report.messages():
            warnings.warn(ReferenceWarning(f"reference mesh: {msg}"), stacklevel=3)
    return clean, index, report


def _components_facing_away_from_focus(mesh: TriangleMesh) -> np.ndarray:
    """Per triangle: belongs to an edge-connected part whose area-weighted mean unit normal has
    x component < −0.1."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    T = mesh.triangles
    m = T.shape[0]
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, edge_id = np.unique(edges, axis=0, return_inverse=True)
    edge_id = edge_id.reshape(-1)
    tri_id = np.tile(np.arange(m), 3)
    # Triangles and edges as one bipartite graph: its components are the edge-connected parts.
    ne = int(edge_id.max()) + 1
    g = coo_matrix((np.ones(3 * m), (tri_id, m + edge_id)), shape=(m + ne, m + ne))
    _, label = connected_components(g, directed=False)
    label = label[:m]
    area_normal = mesh.face_normals() * mesh.areas()[:, None]
    sums = np.zeros((label.max() + 1, 3))
    np.add.at(sums, label, area_normal)
    area = np.bincount(label, weights=mesh.areas())
    away = sums[:, 0] < -0.1 * area
    return away[label]


# ---------------------------------------------------------------------- the best-fit
#: Coarse-to-fine defaults of :func:`inspect`: the coarse stage fits every k-th point, k ≤
#: ``COARSE_STRIDE_MAX``, keeping at least ``COARSE_MIN_POINTS``, to ``COARSE_TOLERANCE_FACTOR`` ×
#: the tolerance.
COARSE_STRIDE_MAX = 8
COARSE_MIN_POINTS = 250_000
COARSE_TOLERANCE_FACTOR = 100.0


def inspect(cloud, reference_mesh, gate: float = 0.20, init=None, *, max_iterations: int = 500,
            tolerance: float = 1e-6, exclude_boundary: bool = True, parts="scanned",
            orient: str = "fix", positive: str = "focus", trim_sigma: float = 3.0,
            min_eigenvalue_ratio: float = 1e-9, coarse_stride: Optional[int] = None) -> InspectionResult:
    """Best-fit ``cloud`` to ``reference_mesh`` and measure the signed deviation of every point.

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
        Only points with |deviation| ≤ gate take part in the fit and the statistics (m). The
        paper: 0.20 (±20 cm).
    init : (4, 4) array_like, optional
        Initial ``T_reference_cloud`` (the paper's manual pre-alignment). Default identity.
    max_iterations : int
        Safety limit; reaching it gives ``converged=False`` and a :class:`RuntimeWarning`.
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
        Coarse-to-fine: first fit every ``coarse_stride``-th point until a step moves the cloud by
        less than 100 × ``tolerance``, then all points from there to convergence. The result —
        transform, deviations, statistics, convergence — is that of the fit over all points; the
        coarse stage only saves the early iterations, when the cloud still moves by millimetres.
        Default: the largest stride up to 8 that keeps ≥ 250 000 points (1, i.e. off, below
        500 000 points).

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
    tolerance = positive_number(tolerance, "tolerance")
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
    T0 = np.eye(4) if init is None else transform_matrix(init, "init")
    _, index, report = prepare_reference(reference_mesh, parts=parts, orient=orient, positive=positive)
    surface = index._surface()

    def best_fit(points, T, tol):
        try:
            return surface.best_fit(points, np.ascontiguousarray(T), gate, int(max_iterations), tol, bool(exclude_boundary),
                                    ratio, trim_sigma)
        except ValueError as exc:
            msg = str(exc)
            arg, _, text = msg.partition(": ")
            if arg == "cloud" and "no point any more" in text:
                raise ConvergenceError(f"best-fit diverged: {text}") from None
            raise InputError(arg if text else "cloud", text or msg) from None

    coarse_iterations = 0
    if coarse_stride > 1:
        pre = best_fit(np.ascontiguousarray(cloud[::coarse_stride]), T0, COARSE_TOLERANCE_FACTOR * tolerance)
        T0, coarse_iterations = pre["T_reference_cloud"], int(pre["iterations"])
    out = best_fit(cloud, T0, tolerance)
    analyzed = out["inlier"]
    deviation = out["signed_distance"]
    stats = DeviationStatistics.of(deviation[analyzed])
    T = out["T_reference_cloud"]
    if not out["converged"]:
        warnings.warn(RuntimeWarning(f"best-fit stopped after {out['iterations']} iterations without "
                                     f"converging (last step {out['history_step'][-1]:.3g} m)"), stacklevel=2)
    # Information matrix in physical parameters: x_scaled = S x with S = diag(L, L, L, 1, 1, 1).
    L = float(out["radius"])
    S = np.array([L, L, L, 1.0, 1.0, 1.0])
    H_scaled = out["normal_matrix"]
    info = H_scaled * np.outer(S, S)
    evals, evecs = np.linalg.eigh(H_scaled)
    weakest = evecs[:, 0] * np.sign(evecs[np.argmax(np.abs(evecs[:, 0])), 0])
    fixed = out["fixed_directions"]
    # Covariance σ² H⁺ in the determined directions; a parameter touched by a fixed direction is NaN.
    keep = evals > ratio * evals.max() if evals.max() > 0 else np.zeros(6, bool)
    sigma2 = stats.rms_mm ** 2 * 1e-6
    cov_scaled = (evecs[:, keep] / evals[keep]) @ evecs[:, keep].T * sigma2
    psig = np.sqrt(np.diag(cov_scaled)) / S
    if (~keep).any():
        touched = np.any(np.abs(evecs[:, ~keep]) > 1e-3, axis=1)
        psig[touched] = np.nan
    hist = {"inliers": out["history_inliers"].astype(np.int64), "in_gate": out["history_in_gate"].astype(np.int64),
            "threshold_m": out["history_threshold"], "rms_m": out["history_rms"],
            "mean_m": out["history_mean"], "step_m": out["history_step"], "exact": out["history_exact"] > 0}
    return InspectionResult(
        T_reference_cloud=T, iterations=int(out["iterations"]), converged=bool(out["converged"]),
        deviation=deviation, analyzed=analyzed, feature=out["feature"], boundary=out["boundary"],
        triangle=out["triangle"], statistics=stats, information=info, rotation_centre=out["centre"],
        eigenvalues=evals, weakest_direction=weakest, fixed_directions=fixed, parameter_sigma=psig,
        history=hist, reference=report, gate=gate, _radius=L, coarse_iterations=coarse_iterations,
        reference_index=index)


# ---------------------------------------------------------------------- files
def read_reference_mesh(path, displacement=None, scale: float = 1.0, units=None) -> TriangleMesh:
    """Read a reference mesh with :func:`troughscan.io.read_mesh`: PLY (keeps ``part`` labels),
    STL, OBJ, OFF, Abaqus ``.inp``, VTK/VTU, optionally deformed by a nodal displacement field
    (``X + scale·U``). Errors name the file."""
    from ..io.meshes import read_mesh

    return read_mesh(path, displacement=displacement, scale=scale, units=units)


def write_inspection_json(path, result: InspectionResult) -> Path:
    """Write :meth:`InspectionResult.summary` as JSON, atomically."""
    from ..io._atomic import write_text_atomic

    path = Path(path)
    write_text_atomic(path, json.dumps(result.summary(), indent=1) + "\n")
    return path


def read_transform_json(path) -> np.ndarray:
    """A 4×4 ``T_reference_cloud`` from JSON: a bare 4×4 list, or an object with a
    ``T_reference_cloud`` (e.g. a previous ``inspection.json``) or ``T`` entry."""
    from ..io._common import check_readable

    path = check_readable(path)
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"not readable JSON ({exc})") from None
    if isinstance(doc, dict):
        doc = doc.get("T_reference_cloud", doc.get("T"))
    try:
        return transform_matrix(doc, "init")
    except InputError as exc:
        raise FileFormatError(path, str(exc)) from None


# ---------------------------------------------------------------------- CLI
def add_inspect_subcommand(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan inspect CLOUD.ply --reference MESH --out DIR …`` to argparse ``subparsers``."""
    p = subparsers.add_parser(
        "inspect", help="best-fit a cloud to the reference mesh and map its deviations (Tables 5/7)",
        description="Best-fit a merged cloud to the reference mesh of its load case (RMS point-to-"
                    "surface distance, points within the gate), then write DIR/inspection.json, "
                    "DIR/aligned.ply (the cloud in the reference frame with a float64 'deviation' "
                    "property in m, NaN beyond the gate) and PNG deviation maps.")
    p.add_argument("cloud", metavar="CLOUD", help="merged point cloud: PLY, E57, LAS/LAZ, XYZ/PTS/TXT")
    p.add_argument("--reference", required=True, metavar="MESH",
                   help="reference mesh: PLY, STL, OBJ, OFF, Abaqus .inp, VTK/VTU")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--gate", type=float, default=0.20, metavar="M", help="gate (m), default 0.20")
    p.add_argument("--init", metavar="T.json", help="initial T_reference_cloud (4x4 JSON)")
    p.add_argument("--max-iterations", type=int, default=500, metavar="N")
    p.add_argument("--trim-sigma", type=float, default=3.0, metavar="K",
                   help="fit only points within K robust σ (default 3; 0: all points within the gate, "
                        "the paper's plain least squares)")
    p.add_argument("--parts", choices=("scanned", "all"), default="scanned",
                   help="scanned: rear face and ribs when the mesh carries part labels (default)")
    p.add_argument("--uncertainty-mm", type=float, default=3.2, metavar="MM",
                   help="1σ measurement uncertainty for the 3σ map (default 3.2, §3.2.1)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG maps")
    p.add_argument("--displacement", metavar="FILE|FIELD",
                   help="nodal displacement of an FE reference: CSV of node id, ux, uy, uz, or a VTU point-data field")
    p.add_argument("--scale", type=float, default=1.0, help="scale factor of the displacement (default 1)")
    p.add_argument("--units", choices=("m", "mm"), default=None, help="units of the cloud file (default metres)")
    p.add_argument("--mesh-units", choices=("m", "mm"), default=None,
                   help="units of the mesh file (default: detected; an extent > 200 is taken as mm)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run_inspect_cli)
    return p


def run_inspect_cli(args: argparse.Namespace) -> int:
    """Run ``troughscan inspect``; returns 0 (converged) or 1 (stopped unconverged; files written)."""
    from ..io.ply import write_points_ply
    from ..io.scans import read_points

    cloud, props = read_points(args.cloud, units=args.units)
    if cloud.shape[0] == 0:
        raise FileFormatError(args.cloud, "the cloud holds no points")
    mesh = read_reference_mesh(args.reference, displacement=args.displacement, scale=args.scale,
                               units=args.mesh_units)
    init = read_transform_json(args.init) if args.init else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = inspect(cloud, mesh, gate=args.gate, init=init, max_iterations=args.max_iterations,
                         parts=args.parts, trim_sigma=args.trim_sigma)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_inspection_json(out / "inspection.json", result)
    aligned = result.aligned(cloud)
    extra = {k: v for k, v in props.items() if k not in ("deviation", "analyzed")}
    extra.update({"deviation": result.deviation.astype(np.float64), "analyzed": result.analyzed.astype(np.uint8)})
    write_points_ply(out / "aligned.ply", aligned, extra, inputs=(args.cloud, args.reference),
                     comments=["troughscan inspect: reference frame, metres; deviation in m (NaN beyond the gate)"])
    figures = []
    if not args.no_figures:
        from .maps import save_deviation_maps

        figures = save_deviation_maps(out, aligned, result, uncertainty_mm=args.uncertainty_mm)
    if not args.quiet:
        for w in caught:
            print(f"warning: {w.message}")
        s = result.statistics
        print(f"{s.points_analyzed:,} points analysed, mean {s.mean_mm:.3f} mm, σ {s.sigma_mm:.3f} mm, "
              f"RMS {s.rms_mm:.3f} mm, max {s.max_mm:.2f} mm, min {s.min_mm:.2f} mm; "
              f"{result.iterations} iterations, {'converged' if result.converged else 'NOT converged'}")
        print(f"weakest direction: {result.describe_weakest_direction()}"
              + (f"; {len(result.fixed_directions)} direction(s) held fixed" if len(result.fixed_directions) else ""))
        print(f"→ {out / 'inspection.json'}, {out / 'aligned.ply'}" + "".join(f", {f.name}" for f in figures))
    return 0 if result.converged else 1
