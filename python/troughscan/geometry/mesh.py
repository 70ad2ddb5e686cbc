"""Triangle meshes and their acceleration structure (:class:`MeshIndex`, the Rust BVH).

Frames: a mesh's vertices are in whatever frame the caller keeps them in; the collector scene is in
the collector frame (x optical axis toward the focus, y up, z along the length, origin at the
reflective vertex; metres).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from .._validate import index_array, points_array
from ..errors import InputError, MeshError


@dataclass
class TriangleMesh:
    """An indexed triangle mesh with a part label per triangle.

    Attributes
    ----------
    vertices : (N, 3) float64
        Vertex positions (m).
    triangles : (M, 3) int64
        Vertex indices of each triangle, counter-clockwise seen from the side the normal points to.
    parts : (M,) uint8
        :class:`~troughscan.geometry.parts.Part` label of each triangle.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    parts: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self):
        self.vertices = points_array(self.vertices, "vertices")
        self.triangles = index_array(self.triangles, "triangles", columns=3)
        if self.triangles.shape[0] == 0:
            raise MeshError("triangles", "mesh has no triangles")
        if self.triangles.min() < 0 or self.triangles.max() >= self.vertices.shape[0]:
            raise MeshError("triangles", f"indices must lie in [0, {self.vertices.shape[0] - 1}]")
        if self.parts is None:
            self.parts = np.zeros(self.triangles.shape[0], dtype=np.uint8)
        self.parts = np.ascontiguousarray(self.parts, dtype=np.uint8)
        if self.parts.shape != (self.triangles.shape[0],):
            raise InputError("parts", f"expected shape ({self.triangles.shape[0]},), got {self.parts.shape}")

    @property
    def num_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def face_normals(self) -> np.ndarray:
        """Unit normals ``(M, 3)`` by the right-hand rule on the vertex order (zero for degenerate)."""
        v = self.vertices
        t = self.triangles
        n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(norm > 0, n / norm, 0.0)

    def areas(self) -> np.ndarray:
        """Triangle areas ``(M,)`` (m²)."""
        v = self.vertices
        t = self.triangles
        return 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)

    def select(self, parts) -> TriangleMesh:
        """The sub-mesh of the triangles whose label is in ``parts`` (vertices re-indexed)."""
        keep = np.isin(self.parts, np.asarray([int(p) for p in parts], dtype=np.uint8))
        if not keep.any():
            raise MeshError("parts", f"no triangle carries any of the labels {list(parts)}")
        tri = self.triangles[keep]
        used, inverse = np.unique(tri.ravel(), return_inverse=True)
        return TriangleMesh(self.vertices[used], inverse.reshape(-1, 3), self.parts[keep])

    @classmethod
    def concatenate(cls, meshes) -> TriangleMesh:
        """Join meshes into one (vertex indices offset; no welding)."""
        meshes = list(meshes)
        if not meshes:
            raise MeshError("meshes", "nothing to concatenate")
        offsets = np.cumsum([0] + [m.vertices.shape[0] for m in meshes[:-1]])
        return cls(
            np.concatenate([m.vertices for m in meshes]),
            np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]),
            np.concatenate([m.parts for m in meshes]),
        )

    def index(self) -> MeshIndex:
        """Build the ray-casting / closest-point acceleration structure of this mesh."""
        return MeshIndex(self.vertices, self.triangles)

    def topology(self) -> dict:
        """:meth:`MeshIndex.topology`'s counts, from the edge adjacency alone (no index is built)."""
        return _topology_dict(self._topology().report())

    def orientation_flips(self) -> np.ndarray:
        """:meth:`MeshIndex.orientation_flips`, from the edge adjacency alone (no index is built)."""
        return self._topology().orientation_flips()

    def _topology(self):
        """The core's edge adjacency of this mesh (``_core.MeshTopology``)."""
        from .. import _core

        return _core.MeshTopology(self.vertices, self.triangles)

    def save(self, path) -> None:
        """Write the mesh as binary PLY (float64 vertices, ``part`` per face); atomic."""
        from ..io.ply import write_mesh_ply

        write_mesh_ply(path, self)

    @classmethod
    def load(cls, path) -> TriangleMesh:
        """Read a mesh written by :meth:`save` (or any triangle PLY)."""
        from ..io.ply import read_mesh_ply

        return read_mesh_ply(path)


@dataclass(frozen=True)
class RayHits:
    """Result of :meth:`MeshIndex.cast_rays`.

    Attributes
    ----------
    t : (N,) float64
        Distance along each ray to the nearest hit, in units of the direction's length (m for unit
        directions); ``inf`` on a miss.
    triangle : (N,) int64
        Index of the triangle hit, ``-1`` on a miss.
    normal : (N, 3) float64
        Unit geometric normal of the triangle hit (right-hand rule on its vertex order), zero on a miss.
    """

    t: np.ndarray
    triangle: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """``(N,)`` bool: the ray hit a triangle."""
        return self.triangle >= 0


class Feature(enum.IntEnum):
    """Where on its triangle a closest point fell (:attr:`ClosestPoints.feature`)."""

    NONE = -1  #: no triangle within ``max_distance``
    FACE = 0  #: inside the face
    EDGE = 1  #: on an edge
    VERTEX = 2  #: on a vertex


@dataclass(frozen=True)
class ClosestPoints:
    """Result of :meth:`MeshIndex.closest_points`.

    Attributes
    ----------
    points : (N, 3) float64
        Closest point on the mesh (m, the mesh's frame); NaN where none lies within ``max_distance``.
    triangle : (N,) int64
        Index of the triangle the closest point lies on; ``-1`` beyond ``max_distance``. Ties (a
        point nearest a shared edge or vertex) go to the lowest index.
    signed_distance : (N,) float64
        Distance to the mesh (m), positive on the side the triangle normals point to (right-hand
        rule on the vertex order), decided at edges and vertices by the angle-weighted
        pseudo-normal; NaN beyond ``max_distance``. :func:`troughscan.inspect` orients its reference
        so that the normals face the focus (+x): there positive means the measured point lies on
        the focus side of the reference.
    feature : (N,) int8
        :class:`Feature` of the closest point (``-1`` beyond ``max_distance``).
    boundary : (N,) bool
        The closest point lies on the surface's open boundary (an edge used by one triangle, or a
        vertex on one). Such points project off the surface: their sign is ill-defined and they
        are usually excluded from deviation statistics.
    """

    points: np.ndarray
    triangle: np.ndarray
    signed_distance: np.ndarray
    feature: np.ndarray
    boundary: np.ndarray

    @property
    def found(self) -> np.ndarray:
        """``(N,)`` bool: a triangle lies within ``max_distance``."""
        return self.triangle >= 0

    @property
    def distance(self) -> np.ndarray:
        """``(N,)`` unsigned distance (m)."""
        return np.abs(self.signed_distance)


class MeshIndex:
    """A bounding-volume hierarchy over a triangle mesh (Rust, float64), built once.

    Parameters
    ----------
    vertices : (N, 3) float64
        Vertex positions (m). NaN/inf rejected.
    triangles : (M, 3) integer
        Vertex indices. Degenerate triangles are kept: a zero-area one is never hit by a ray; for
        closest points every degenerate triangle (a sliver whose smallest altitude is below 1e-12
        of its longest edge) counts by its edges and vertices.
    """

    def __init__(self, vertices, triangles):
        vertices = points_array(vertices, "vertices")
        triangles = index_array(triangles, "triangles", columns=3)
        if triangles.shape[0] == 0:
            raise MeshError("triangles", "mesh has no triangles")
        from .. import _core

        self._inner = _core.MeshIndex(vertices, triangles)
        self.vertices = vertices
        self.triangles = triangles

    @property
    def num_triangles(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def native(self):
        """The native ``troughscan._core.MeshIndex`` (for the kernels of other stages, e.g. the
        scanner's ``_core.simulate_scan``)."""
        return self._inner

    def nbytes(self) -> int:
        """Bytes held by the Rust side (mesh copy plus BVH)."""
        return int(self._inner.nbytes())

    def cast_rays(self, origins, directions, *, t_max: float = np.inf) -> RayHits:
        """Nearest hit of each ray ``origin + t·direction``, ``0 < t < t_max``.

        Both faces of every triangle are hit (the test is double-sided). Rays that meet a shared
        edge or vertex exactly hit exactly one of the triangles around it (watertight).
        Runs in parallel with the GIL released.

        Parameters
        ----------
        origins, directions : (N, 3) float64
            Ray origins (m) and directions (any non-zero length; ``t`` is in units of it).
        t_max : float
            Hits at ``t ≥ t_max`` are ignored; > 0, ``inf`` (the default) for none. NaN is refused.
        """
        # (NaN, inf and zero-length directions are refused by the core, in one parallel pass)
        origins = points_array(origins, "origins", allow_empty=True, finite=False)
        directions = points_array(directions, "directions", allow_empty=True, finite=False)
        if origins.shape != directions.shape:
            raise InputError("directions", f"shape {directions.shape} does not match origins {origins.shape}")
        try:
            t_max = float(t_max)
        except (TypeError, ValueError):
            raise InputError("t_max", f"expected a number, got {t_max!r}") from None
        if not t_max > 0:
            raise InputError("t_max", f"must be > 0 (inf: unbounded), got {t_max!r}")
        t, tri, normal = self._inner.cast_rays(origins, directions, t_max)
        return RayHits(t, tri, normal)

    def cast_grid(self, origin, R_world_scan, grid):
        """Cast a scanner's angular grid from ``origin`` (see :func:`troughscan.scanner.instrument.cast_scan`).

        Parameters
        ----------
        origin : (3,) float
            Scanner centre, mesh frame (m).
        R_world_scan : (3, 3) float64
            Rotation of the scanner frame into the mesh frame.
        grid : tuple
            ``(el_top, del, nrows, az0, daz, ncols)``: the scanner's grid (rad, counts).

        Returns
        -------
        t, triangle : (nrows, ncols) float64 and int64
            Range to the nearest hit (m) and the triangle hit; ``inf`` / ``-1`` on a miss.
        """
        return self._inner.cast_grid(list(origin), np.ascontiguousarray(R_world_scan), *grid)

    def _surface(self):
        """The closest-point structure (pseudo-normals, topology), built on first use."""
        if getattr(self, "_surface_index", None) is None:
            from .. import _core

            self._surface_index = _core.SurfaceIndex(self._inner)
        return self._surface_index

    def topology(self) -> dict:
        """Counts of the surface topology: ``triangles``, ``degenerate_triangles``, ``edges``,
        ``boundary_edges`` (used by one triangle), ``non_manifold_edges`` (by three or more) and
        ``inconsistent_edges`` (shared by two triangles that traverse it in the same direction)."""
        return _topology_dict(self._surface().topology())

    def orientation_flips(self) -> np.ndarray:
        """``(M,)`` bool: the triangles to reverse for a consistent orientation, keeping in every
        edge-connected part the normals of its larger area."""
        return self._surface().orientation_flips()

    def best_fit(
        self,
        cloud,
        T_reference_cloud,
        gate: float,
        max_iterations: int,
        tolerance: float,
        exclude_boundary: bool,
        min_eigenvalue_ratio: float,
        trim_sigma: float,
        coarse_stride: int = 1,
        coarse_tolerance: float = 1e-4,
    ):
        """Rigid best-fit of ``cloud`` to this mesh (Rust): the kernel of :func:`troughscan.inspect`,
        which validates the arguments and documents them.

        Parameters
        ----------
        cloud : (N, 3) float64
            Points in the cloud frame (m), C-contiguous.
        T_reference_cloud : (4, 4) float64
            Initial transform, cloud frame → mesh (reference) frame.
        gate, max_iterations, tolerance, exclude_boundary, min_eigenvalue_ratio, trim_sigma
            As in :func:`troughscan.inspect` (m where a length).
        coarse_stride, coarse_tolerance
            Coarse-to-fine: first every ``coarse_stride``-th point of the cloud in Morton order (an
            even subsample) until a step is below ``coarse_tolerance`` (m), then every point from
            there (:func:`troughscan.inspect`'s ``coarse_stride``). 1: no coarse stage.

        Returns
        -------
        troughscan._core.BestFit
            The kernel's outcome: ``T_reference_cloud``, ``converged``, ``iterations``, the per-point
            ``signed_distance``, ``triangle``, ``feature``, ``boundary``, ``inlier``, the rotation
            ``centre`` and cloud ``radius`` (m), the scaled ``normal_matrix`` (6, 6), the
            ``fixed_directions``, the ``history_*`` arrays (the fit of every point) and
            ``coarse_iterations``.
        """
        return self._surface().best_fit(
            cloud,
            np.ascontiguousarray(T_reference_cloud),
            gate,
            int(max_iterations),
            tolerance,
            bool(exclude_boundary),
            min_eigenvalue_ratio,
            trim_sigma,
            int(coarse_stride),
            coarse_tolerance,
        )

    def closest_points(self, points, max_distance: float = np.inf) -> ClosestPoints:
        """Closest point on the mesh of each point, with its signed distance and feature.

        Exact (float64, every triangle considered), run in parallel with the GIL released;
        the result does not depend on the number of threads. Degenerate triangles (slivers, see
        the class) count by the nearest point of their edges; where they carry no pseudo-normal
        the result is flagged ``boundary`` (sign ill-defined).

        **Ties**: of the triangles at equal float64 distance the lowest index wins. Distances to a
        shared vertex or edge are computed the same way for every triangle around it (bit-identical),
        so a point nearest a shared feature always reports its lowest-index triangle.

        Parameters
        ----------
        points : (N, 3) float64
            Query points (m), in the mesh's frame.
        max_distance : float
            Points farther than this from every triangle get ``triangle = -1`` and NaN (m).
            A finite bound also makes the search faster.

        Returns
        -------
        ClosestPoints
        """
        from .._validate import positive

        points = points_array(points, "points", allow_empty=True)
        if max_distance != np.inf:
            max_distance = positive(max_distance, "max_distance", allow_zero=True)
        cp, tri, sd, feat, bnd = self._surface().closest_points(points, float(max_distance))
        return ClosestPoints(cp, tri, sd, feat, bnd)


def _topology_dict(report) -> dict:
    """The counts of a ``_core.TopologyReport`` as a dict."""
    keys = ("triangles", "degenerate_triangles", "edges", "boundary_edges", "non_manifold_edges", "inconsistent_edges")
    return {k: getattr(report, k) for k in keys}
