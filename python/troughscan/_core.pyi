"""Type stubs of the Rust extension (``rust/troughscan-py``). Private: use the Python API."""

from collections.abc import Sequence
from typing import Literal, NoReturn, final

import numpy as np
import numpy.typing as npt

__version__: str

# Result dicts of the registration kernels: stub-only types, not attributes of the module.

# Result classes of the kernels: built by the extension only (no constructor from Python).

@final
class NormalEquations:
    """The Gauss–Newton system of one correspondence pass, for ``δ = [ω (rad), v (m)]``."""

    def __init__(self) -> NoReturn: ...
    h: npt.NDArray[np.float64]
    """(6, 6) Σ w JᵀJ (robust weights)."""
    g: npt.NDArray[np.float64]
    """(6,) Σ w Jᵀ r."""
    information: npt.NDArray[np.float64]
    """(6, 6) Σ JᵀJ with unit weights."""
    count: int
    sum_r2: float
    sum_r: float
    scale: float

@final
class IcpOutcome:
    """The end of an ICP run: the pose, how the run ended, the system of its last pass."""

    def __init__(self) -> NoReturn: ...
    T_target_source: npt.NDArray[np.float64]
    status: Literal["converged", "max_iterations", "too_few_correspondences", "degenerate", "diverged"]
    iterations: int
    num_source: int
    rotation_center: list[float]
    system: NormalEquations

@final
class SimulatedScan:
    """One simulated scan: the measured points on their grid cells and the truth behind each."""

    def __init__(self) -> NoReturn: ...
    points: npt.NDArray[np.float64]
    """(N, 3) measured points, scanner frame (m)."""
    row: npt.NDArray[np.int32]
    col: npt.NDArray[np.int32]
    intensity: npt.NDArray[np.float32]
    true_point: npt.NDArray[np.float64] | None
    """(N, 3) true hit points, world frame (m); the truth fields are None when simulated without truth."""
    triangle: npt.NDArray[np.int64] | None
    incidence: npt.NDArray[np.float64] | None
    true_range: npt.NDArray[np.float64] | None
    flags: npt.NDArray[np.uint8] | None

@final
class TopologyReport:
    """Counts of a surface's topology."""

    def __init__(self) -> NoReturn: ...
    triangles: int
    degenerate_triangles: int
    edges: int
    boundary_edges: int
    non_manifold_edges: int
    inconsistent_edges: int

@final
class BestFit:
    """The outcome of ``SurfaceIndex.best_fit``."""

    def __init__(self) -> NoReturn: ...
    T_reference_cloud: npt.NDArray[np.float64]
    converged: bool
    iterations: int
    coarse_iterations: int
    history_inliers: npt.NDArray[np.float64]
    history_in_gate: npt.NDArray[np.float64]
    history_threshold: npt.NDArray[np.float64]
    history_rms: npt.NDArray[np.float64]
    history_mean: npt.NDArray[np.float64]
    history_step: npt.NDArray[np.float64]
    history_exact: npt.NDArray[np.float64]
    history_fixed: npt.NDArray[np.float64]
    signed_distance: npt.NDArray[np.float64]
    triangle: npt.NDArray[np.int64]
    feature: npt.NDArray[np.int8]
    """0 face, 1 edge, 2 vertex, -1 none."""
    boundary: npt.NDArray[np.bool_]
    inlier: npt.NDArray[np.bool_]
    centre: npt.NDArray[np.float64]
    radius: float
    normal_matrix: npt.NDArray[np.float64]
    """(6, 6), in the scaled parameters."""
    fixed_directions: npt.NDArray[np.float64]
    """(k, 6)."""

@final
class MeshIndex:
    """A triangle mesh with its BVH (float64). See ``troughscan.MeshIndex``."""

    def __init__(self, vertices: npt.NDArray[np.float64], triangles: npt.NDArray[np.int64]) -> None: ...
    def nbytes(self) -> int: ...
    def cast_rays(
        self, origins: npt.NDArray[np.float64], directions: npt.NDArray[np.float64], t_max: float
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """(t, triangle, normal (N, 3)) of the nearest hit of each ray; inf / -1 / 0 on a miss.
        ``t_max`` > 0 (inf: unbounded); NaN raises InputError."""
    # The runtime parameter is named ``del`` (a Python keyword): positional-only here.
    def cast_grid(
        self,
        origin: Sequence[float],
        r_world_scan: npt.NDArray[np.float64],
        el_top: float,
        del_: float,
        /,
        nrows: int,
        az0: float,
        daz: float,
        ncols: int,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Cast a scanner grid: (t, triangle) as (nrows, ncols) arrays; inf / -1 on a miss."""

# Scanner parameters: typed values built with keyword arguments (``troughscan.scanner`` builds them).

@final
class ScanSpecular:
    """Near-normal specular artifacts of a material (``half_angle`` rad, ``bias`` and ``sigma`` m)."""

    def __init__(self, *, half_angle: float, bias: float, sigma: float) -> None: ...

@final
class ScanMaterial:
    """How one part of the scene returns the beam."""

    def __init__(self, *, reflectance: float, noise_factor: float, specular: ScanSpecular | None = None) -> None: ...

@final
class ScanBeam:
    """The beam footprint and its mixed pixels at depth edges (m, rad)."""

    def __init__(
        self,
        *,
        exit_diameter: float,
        divergence: float,
        samples: int,
        edge_threshold: float,
        modulation_wavelength: float,
    ) -> None: ...

@final
class ScanMultipath:
    """Multipath at rib/shell corners: corner planes ``(unit normal, offset)`` in the world frame."""

    def __init__(
        self,
        *,
        planes: Sequence[tuple[Sequence[float], float]],
        width: float,
        probability: float,
        max_excess: float,
        part_mask: int,
    ) -> None: ...

@final
class ScannerErrorModel:
    """The error model of one scan (angles in radians, lengths in metres)."""

    def __init__(
        self,
        *,
        range_noise: bool,
        noise_a: float,
        noise_beta: float,
        quality: int,
        range_offset: float,
        angular_sigma: float,
        beam: ScanBeam | None = None,
        specular: bool,
        multipath: ScanMultipath | None = None,
        min_range: float,
        max_range: float,
        max_incidence: float,
    ) -> None: ...

@final
class ScanGrid:
    """A scanner grid: row ``i`` at elevation ``el_top − i·el_step``, column ``j`` at azimuth
    ``az0 + j·az_step`` (rad)."""

    def __init__(
        self, *, el_top: float, el_step: float, nrows: int, az0: float, az_step: float, ncols: int
    ) -> None: ...

@final
class ScanScene:
    """The scene of a campaign's scans: a MeshIndex, the part label of each triangle (indexing
    ``materials``) and the ray index of the mixed pixels' sub-beams, made once for every scan."""

    def __init__(
        self, mesh_index: MeshIndex, parts: npt.NDArray[np.uint8], materials: Sequence[ScanMaterial]
    ) -> None: ...

def simulate_scan(
    scene: ScanScene,
    origin: Sequence[float],
    R_world_scan: npt.NDArray[np.float64],
    grid: ScanGrid,
    model: ScannerErrorModel,
    seed: int,
    scan_id: int,
    truth: bool = True,
) -> SimulatedScan:
    """Simulate one scan: cast ``grid`` against ``scene`` and apply the scanner physics (and keep the truth
    of each point when ``truth``)."""

@final
class KdTree:
    """A static KD-tree over (N, 3) float64 points. See ``troughscan.KdTree``."""

    def __init__(self, points: npt.NDArray[np.float64]) -> None: ...
    def __len__(self) -> int: ...
    def nbytes(self) -> int: ...
    def center(self) -> list[float]: ...
    def query(
        self, points: npt.NDArray[np.float64], k: int, max_distance: float
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """(distances (N, k), indices (N, k)); inf / -1 beyond max_distance; equal distances lower
        index first. 1 <= k <= len(self) (InputError), the result within memory (ResourceError)."""
    def knn_normals(
        self, points: npt.NDArray[np.float64], k: int, max_radius: float, viewpoint: Sequence[float] | None = None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(normals (N, 3), variation, offset) of the tree's own points (given again, same order);
        k >= 1, taken as at least 3 and at most len(self)."""

@final
class IcpTarget:
    """A registration target: points with optional normals and local-plane offsets, a KD-tree
    (built when first needed unless given) and an optional scanner grid."""

    def __init__(
        self,
        points: npt.NDArray[np.float64],
        normals: npt.NDArray[np.float64] | None = None,
        offsets: npt.NDArray[np.float64] | None = None,
        grid: tuple[npt.NDArray[np.int32], npt.NDArray[np.int32], tuple[int, int], bool, int] | None = None,
        tree: KdTree | None = None,
    ) -> None: ...
    @staticmethod
    def from_scan_grid(
        points: npt.NDArray[np.float64],
        row: npt.NDArray[np.int32],
        col: npt.NDArray[np.int32],
        grid_shape: tuple[int, int],
        wrap: bool | None,
        stride: int,
        normal_half: int,
        max_range_jump: float,
        window: int,
    ) -> tuple[
        IcpTarget, npt.NDArray[np.int64], npt.NDArray[np.int32], npt.NDArray[np.int32], tuple[int, int], bool, int
    ]:
        """A target scan thinned to every ``stride``-th grid row and column, with grid normals and
        projective association: (target, index, row, col, grid_shape, wrap, num_finite) of the
        thinned scan."""
    def points(self) -> npt.NDArray[np.float64]:
        """The target's points (target frame), in their original order (a copy)."""
    def normals(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None:
        """The normals (zero rows: none) and the local-plane offsets, in the points' order, or None."""
    def center(self) -> list[float]: ...
    def kdtree(self) -> KdTree:
        """The target's KD-tree (built now when it was not yet)."""
    def grid_angles(self) -> tuple[float, float, float, float] | None:
        """(el_top, del, az0, daz) fitted to the target grid (rad), or None."""
    def icp(
        self,
        source: npt.NDArray[np.float64],
        init: npt.NDArray[np.float64],
        method: str,
        max_correspondence_distance: float,
        max_iterations: int,
        rotation_eps: float,
        translation_eps: float,
        kernel: str,
        kernel_scale: float | None,
        min_correspondences: int,
        max_translation: float,
        max_rotation: float,
        association: str = "kdtree",
        coarse_stride: int = 1,
    ) -> IcpOutcome:
        """Run ICP. method: 'point_to_plane' | 'point_to_point'; kernel: 'tukey' | 'huber' | 'cauchy' | 'l2'."""
    def normal_equations(
        self,
        source: npt.NDArray[np.float64],
        T_target_source: npt.NDArray[np.float64],
        method: str,
        max_correspondence_distance: float,
        kernel: str,
        kernel_scale: float | None = None,
        association: str = "kdtree",
    ) -> NormalEquations:
        """The Gauss–Newton system of ``source`` mapped by ``T_target_source`` (one correspondence pass)."""
    def residuals(
        self,
        source: npt.NDArray[np.float64],
        T_target_source: npt.NDArray[np.float64],
        method: str,
        max_distance: float,
        association: str = "kdtree",
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Signed residuals (NaN where unmatched), target indices (-1) and distances to them (inf) of
        ``source`` under the transform."""

def grid_plane_residuals(
    points: npt.NDArray[np.float64],
    row: npt.NDArray[np.int32],
    col: npt.NDArray[np.int32],
    grid_shape: tuple[int, int],
    wrap: bool,
    sources: list[npt.NDArray[np.float64]],
    transforms: list[npt.NDArray[np.float64]],
    max_distance: float,
    search_half: int = 1,
    normal_half: int = 1,
    max_range_jump: float = 0.05,
) -> list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    """Residuals of several point sets against one scan's surface on its own grid (scanner frame):
    each ``sources[k]`` mapped by ``transforms[k]`` (``T_scan_source``), matched projectively on the
    grid and measured to the 3×3 local plane there. One ``(residuals (NaN where unmatched),
    distances to the matched point (inf))`` per source."""

def grid_normals(
    points: npt.NDArray[np.float64],
    row: npt.NDArray[np.int32],
    col: npt.NDArray[np.int32],
    grid_shape: tuple[int, int],
    half_window: int,
    max_range_jump: float,
    wrap: bool,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Normals from the scan's row/column grid window, facing the scanner: (normals, variation, offset)."""

def grid_lowpass(
    points: npt.NDArray[np.float64],
    row: npt.NDArray[np.int32],
    col: npt.NDArray[np.int32],
    grid_shape: tuple[int, int],
    half_window: int,
    max_range_jump: float,
    wrap: bool,
) -> npt.NDArray[np.float64]:
    """The mild low-pass filter on the scan grid (points moved along their beams), (N, 3)."""

def absorbed_motion_rhs(
    cloud: npt.NDArray[np.float64],
    nominal_focal_length: float,
    rear_offset: float,
    band: float,
    z_knots: npt.NDArray[np.float64],
    f_knots: npt.NDArray[np.float64],
    rotation_center: list[float],
) -> tuple[int, npt.NDArray[np.float64]]:
    """``(shell points, Σ Jᵢ dᵢ (6,))`` of the focus budget's absorption model over the cloud's points
    within ``band`` of the design's rear surface (collector frame, m); ``f(z)`` from the knots."""

def parabola_foot(
    y: npt.NDArray[np.float64], x: npt.NDArray[np.float64], theta: list[float], start: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(s, n_x)``: each point's foot on the parabola ``x = a·s² + b·s + c`` (Newton from ``start``) and
    the x component of the unit normal there."""

def grid_quadric_planes(
    points: npt.NDArray[np.float64],
    row: npt.NDArray[np.int32],
    col: npt.NDArray[np.int32],
    grid_shape: tuple[int, int],
    wrap: bool,
    normals: npt.NDArray[np.float64],
    offsets: npt.NDArray[np.float64],
    operators: npt.NDArray[np.float64],
    fits: npt.NDArray[np.bool_],
    max_range_jump: float,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The quadric-patch planes of a grid target's points, (normals (N, 3), offsets (N,)); the given ones
    where no patch is fixed. ``operators`` (512, 3, 9) and ``fits`` (512,) by window pattern."""

def align_point_pairs(
    source_points: npt.NDArray[np.float64], target_points: npt.NDArray[np.float64], with_scale: bool
) -> tuple[npt.NDArray[np.float64], float]:
    """Kabsch / Umeyama: (T_target_source 4x4, scale)."""

@final
class MeshTopology:
    """The edge adjacency of a triangle mesh alone (no hierarchy)."""

    def __init__(self, vertices: npt.NDArray[np.float64], triangles: npt.NDArray[np.int64]) -> None: ...
    def report(self) -> TopologyReport:
        """Counts of the surface topology."""
    def orientation_flips(self) -> npt.NDArray[np.bool_]:
        """Which triangles to flip for a consistent orientation (one bool per triangle)."""

@final
class SurfaceIndex:
    """A mesh prepared for closest-point queries (its BVH, pseudo-normals and topology)."""

    def __init__(self, mesh_index: MeshIndex) -> None: ...
    def nbytes(self) -> int: ...
    def topology(self) -> TopologyReport:
        """Counts of the surface topology."""
    def orientation_flips(self) -> npt.NDArray[np.bool_]:
        """Which triangles to flip for a consistent orientation (one bool per triangle)."""
    def closest_points(
        self, points: npt.NDArray[np.float64], max_distance: float
    ) -> tuple[
        npt.NDArray[np.float64],
        npt.NDArray[np.int64],
        npt.NDArray[np.float64],
        npt.NDArray[np.int8],
        npt.NDArray[np.bool_],
    ]:
        """(closest points (N, 3), triangle, signed distance, feature, boundary);
        NaN / -1 / NaN / -1 / False if none."""
    def best_fit(
        self,
        cloud: npt.NDArray[np.float64],
        init: npt.NDArray[np.float64],
        gate: float,
        max_iterations: int,
        tolerance: float,
        exclude_boundary: bool,
        min_eigenvalue_ratio: float,
        trim_sigma: float,
        coarse_stride: int = 1,
        coarse_tolerance: float = 1e-4,
    ) -> BestFit:
        """Rigid best-fit of ``cloud`` (cloud frame) starting from ``init`` = T_reference_cloud; with
        ``coarse_stride`` > 1 first every ``coarse_stride``-th point (Morton order) to
        ``coarse_tolerance`` (m)."""

def apply_transform(T_to_from: npt.NDArray[np.float64], points: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``T_to_from`` (4×4, finite) applied to (N, 3) points: ``R p + t``."""

def transformed_in_box(
    T_to_from: npt.NDArray[np.float64], points: npt.NDArray[np.float64], lo: list[float], hi: list[float]
) -> npt.NDArray[np.bool_]:
    """Whether each point mapped by ``T_to_from`` lies in the box ``lo ≤ p ≤ hi`` (false for NaN)."""

def finite_rows(points: npt.NDArray[np.float64]) -> npt.NDArray[np.bool_]:
    """Whether every coordinate of each (N, 3) point is finite."""

def _panic_check(message: str, in_worker: bool) -> None:
    """Panic on purpose (on this thread or a worker): the test that a Rust panic reaches Python as
    ``troughscan.errors.InternalError``. Private."""

# ---------------------------------------------------------------- optics (the intercept-factor ray tracer)

@final
class TraceSurface:
    """A DeviationGrid prepared for the ray tracer: node axes (m), fields (ny, nz) and the grid's
    cross derivative; the same bicubic Hermite interpolant."""

    def __init__(
        self,
        y: npt.NDArray[np.float64],
        z: npt.NDArray[np.float64],
        focal_length: float,
        deviation: npt.NDArray[np.float64],
        slope_y: npt.NDArray[np.float64],
        slope_z: npt.NDArray[np.float64],
        cross: npt.NDArray[np.float64],
    ) -> None: ...
    def evaluate(
        self, y: npt.NDArray[np.float64], z: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(d, ∂d/∂y, ∂d/∂z) of the tracer's interpolant at the points (m)."""
    def intersect(self, origins: npt.NDArray[np.float64], directions: npt.NDArray[np.float64]) -> dict[str, object]:
        """Rays o + t·u (u toward the sun) met with the surface: points, normals (N, 3), foot (N, 2),
        status (0 hit, 1 off the mirror, 2 unconverged)."""

def trace_intercept(
    surface: TraceSurface,
    *,
    sun_vector: list[float],
    sunshape_name: str,
    sunshape_parameter: float,
    sunshape_table: tuple[list[float], list[float]] | None,
    slope_error: float,
    specularity_error: float,
    receiver_point: list[float],
    receiver_axis: list[float],
    receiver_radius: float,
    receiver_range: tuple[float, float],
    shading_radius: float | None,
    rays: int,
    seed: int,
    strips: int,
    bands: int,
    flux_angle_bins: int,
    flux_axial_bins: int,
) -> dict[str, object]:
    """Trace sun rays over the surface to the receiver tube: counts (drawn, on_mirror, blocked, hits,
    misses, end_losses, unconverged) and tallies (strip_rays, strip_hits, band_rays, band_hits, flux)."""

# ---------------------------------------------------------------------- surface model (troughscan.surface)
def surface_bin(
    points: npt.NDArray[np.float64],
    focal_length: float,
    rear_offset: float,
    y0: float,
    dy: float,
    ny: int,
    z0: float,
    dz: float,
    nz: int,
    gate: float,
    clip: float,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Per-cell (received, kept, mean d, sum of squares), each (ny, nz), of the reflective deviation
    d = h + rear_offset of (N, 3) points (collector frame, m) with median/MAD rejection at ``clip``."""

def surface_gram(
    phi_y: npt.NDArray[np.float64],
    phi_z: npt.NDArray[np.float64],
    weight: npt.NDArray[np.float64],
    value: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], float]:
    """(G₀, r₀, q₀) = (Σ w φφᵀ, Σ w v φ, Σ w v²) of the separable basis φ = phi_y ⊗ phi_z over (ny, nz) cells."""

def surface_evidence(
    gram: npt.NDArray[np.float64],
    r: npt.NDArray[np.float64],
    q: float,
    n_cells: int,
    sum_log_n: float,
    prior: npt.NDArray[np.float64],
    noise_var: float,
    jacobian: npt.NDArray[np.float64] | None = None,
    posterior: bool = False,
) -> tuple[
    float,
    npt.NDArray[np.float64],
    float,
    npt.NDArray[np.float64] | None,
    npt.NDArray[np.float64] | None,
    npt.NDArray[np.float64] | None,
]:
    """(log marginal likelihood of the cell means, ∂/∂prior, ∂/∂noise_var, Fisher information, posterior
    mean of the weights, inverse Cholesky factor L⁻¹ of its precision): the Fisher information ((p+1, p+1),
    in θ and log noise_var) given ``jacobian`` = ∂prior/∂θ (p, M), the posterior with ``posterior`` (not
    both), else None."""

def surface_posterior_samples(
    mean: npt.NDArray[np.float64], factor: npt.NDArray[np.float64], eps: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """(n, M) posterior samples ``mean + factorᵀ ε_k`` of the weights, one per row of ``eps`` (n, M); each
    independent of the others drawn with it and of the number of threads."""

def surface_grid_variance(
    factor: npt.NDArray[np.float64], phi_y: npt.NDArray[np.float64], phi_z: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """(ny, nz) Σ_k (phi_y R_k phi_zᵀ)² with R_k row k of ``factor`` as an (a, b) matrix."""

# ---------------------------------------------------------------------------- compare (issue 16)
def compare_cylinders(
    points: npt.NDArray[np.float64],
    core_points: npt.NDArray[np.float64],
    normals: npt.NDArray[np.float64],
    radius: float,
    depth: float,
) -> tuple[
    npt.NDArray[np.int64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
    npt.NDArray[np.float64],
]:
    """Per core point (count, mean, median, std, iqr) of the axial coordinates (p − c)·n (m) of the
    points in the cylinder of ``radius`` and half ``depth`` (m) about each core point along its unit
    normal; NaN where undefined."""
