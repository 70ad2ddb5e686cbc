"""The reference mesh made fit for signed closest-point queries, the first step of the inspection
(Guidi et al. 2020, §3.2.2, §4.1.1): the finite-element model of the load case, kept to the faces the
scanners saw, cleaned, consistently oriented and turned so that its normals face the focus.

Frame and units: the reference is in the collector frame ("reference": x optical axis toward the
focus, y up, z along the length; metres).

Sign: a deviation is positive on the side the reference's triangle normals point to, and by
default those are made to face the focus (+x; ``positive="focus"``) after the orientation has been
made consistent. So on the trough's scanned rear face a positive deviation means the measured
surface lies on the focus side of the model (into the shell as seen by the scanners), and a dent
pushed away from the focus — the paper's −5…−10 mm areas — reads negative. On a rib side the
consistent orientation makes + point into the rib, again away from the scanners.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, MeshError
from ..geometry.mesh import MeshIndex, TriangleMesh
from ..geometry.parts import Part

__all__ = ["SCANNED_PARTS", "ReferenceReport", "ReferenceWarning", "prepare_reference"]

#: The faces a scanner behind the collector sees: the rear face of the shell and the ribs. The
#: reflective face lies only film + metal (1.6 mm) in front of the rear face: left in, it would
#: capture every rear point whose noise reaches past the metal's mid-plane.
SCANNED_PARTS = (Part.REAR, Part.RIB)

#: Degenerate: smallest altitude below this fraction of the longest edge (the core's criterion).
_DEGENERATE = 1e-12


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
            out.append(
                f"{self.inconsistent_edges} edges had inconsistent orientation: flipped "
                f"{self.flipped_triangles} triangles so that every connected part keeps the "
                "normals of its larger area"
            )
        if self.turned_to_focus:
            out.append(
                f"reversed {self.turned_to_focus} triangles so that the normals face the focus "
                "side (+x): positive deviations lie toward the focus"
            )
        return out


def prepare_reference(
    mesh: TriangleMesh, *, parts="scanned", orient: str = "fix", positive: str = "focus", warn: bool = True
) -> tuple[TriangleMesh, MeshIndex, ReferenceReport]:
    """Make a reference mesh fit for signed closest-point queries.

    Steps, each reported in the returned :class:`ReferenceReport` (and as a
    :class:`ReferenceWarning` when ``warn`` and something was changed):

    1. keep the scanned parts (``parts="scanned"``: :data:`SCANNED_PARTS` when any triangle carries
       the :attr:`~Part.REAR` label, else the whole mesh; ``"all"``; or a sequence of
       :class:`~troughscan.geometry.parts.Part`);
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
    kept = _kept_parts(mesh, parts)
    if kept is not None:
        mesh = mesh.select(kept)
    clean, welded, degenerate, duplicate = _welded_and_cleaned(mesh)
    # (the edge adjacency alone: the index is built once, for the mesh as it ends up)
    topo = clean.topology()
    flipped = 0
    if topo["inconsistent_edges"]:
        if orient == "raise":
            raise MeshError(
                "reference_mesh",
                f"{topo['inconsistent_edges']} edges are shared by two "
                "triangles with opposite normals (inconsistent orientation); pass "
                "orient='fix' to re-orient",
            )
        flips = clean.orientation_flips()
        flipped = int(flips.sum())
        clean = _reversed(clean, flips)
    turned = 0
    if positive == "focus":
        turn = _components_facing_away_from_focus(clean)
        turned = int(turn.sum())
        if turned:
            clean = _reversed(clean, turn)
    index = clean.index()
    report = ReferenceReport(
        kept,
        clean.num_triangles,
        welded,
        degenerate,
        duplicate,
        int(topo["inconsistent_edges"]),
        flipped,
        turned,
        int(topo["boundary_edges"]),
        int(topo["non_manifold_edges"]),
    )
    if warn:
        for msg in report.messages():
            warnings.warn(ReferenceWarning(f"reference mesh: {msg}"), stacklevel=3)
    return clean, index, report


def _kept_parts(mesh: TriangleMesh, parts) -> tuple | None:
    """The part labels ``parts`` asks to keep (see :func:`prepare_reference`); None: the whole mesh."""
    if isinstance(parts, str):
        if parts == "scanned":
            return SCANNED_PARTS if np.any(mesh.parts == int(Part.REAR)) else None
        if parts != "all":
            raise InputError("parts", f"must be 'scanned', 'all' or a sequence of Part, got {parts!r}")
        return None
    return tuple(Part(int(p)) for p in parts)


def _welded_and_cleaned(mesh: TriangleMesh) -> tuple[TriangleMesh, int, int, int]:
    """``mesh`` with bit-identical vertices welded (unused ones drop out) and its degenerate and
    duplicate triangles removed; with the counts of welded vertices, degenerate and duplicate triangles."""
    verts, inverse = _unique_rows(mesh.vertices)
    tri = inverse[mesh.triangles]
    welded = mesh.vertices.shape[0] - verts.shape[0]
    # Degenerate triangles, by the core's criterion.
    a, b, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    twice_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest2 = np.max([np.einsum("ij,ij->i", e, e) for e in (b - a, c - a, c - b)], axis=0)
    degenerate = ~(twice_area > _DEGENERATE * longest2)
    # Duplicates: the same vertex set, in any order; the first occurrence stays.
    _, first = np.unique(_row_keys(np.sort(tri, axis=1), verts.shape[0]), return_index=True)
    unique = np.zeros(tri.shape[0], dtype=bool)
    unique[first] = True
    duplicate = ~unique & ~degenerate
    keep = ~degenerate & unique
    if not keep.any():
        raise MeshError("reference_mesh", "every triangle is degenerate")
    tri = tri[keep]
    used, inv2 = np.unique(tri.ravel(), return_inverse=True)
    clean = TriangleMesh(verts[used], inv2.reshape(-1, 3), mesh.parts[keep])
    return clean, int(welded), int(degenerate.sum()), int(duplicate.sum())


def _unique_rows(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of ``points`` (M, 3) in lexicographic order and, per row, its index among
    them: ``np.unique(points, axis=0, return_inverse=True)`` by one lexsort (that call sorts a
    structured view, several times slower on a mesh of 10⁵–10⁶ vertices)."""
    order = np.lexsort(points.T[::-1])
    ordered = points[order]
    new = np.empty(len(points), dtype=bool)
    new[:1] = True
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    inverse = np.empty(len(points), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return ordered[new], inverse


def _row_keys(rows: np.ndarray, base: int) -> np.ndarray:
    """One int64 per row of non-negative integers < ``base`` (the row's digits in that base), so that
    ``np.unique`` of rows is a 1-D unique; the rows themselves when the keys would overflow."""
    rows = np.asarray(rows, dtype=np.int64)
    if base ** rows.shape[1] >= 2**63:
        return np.unique(rows, axis=0, return_inverse=True)[1].reshape(-1)
    key = np.zeros(rows.shape[0], dtype=np.int64)
    for j in range(rows.shape[1]):
        key = key * base + rows[:, j]
    return key


def _reversed(mesh: TriangleMesh, which: np.ndarray) -> TriangleMesh:
    """``mesh`` with the vertex order (so the normal) of the triangles ``which`` (bool mask) reversed."""
    t2 = mesh.triangles.copy()
    t2[which] = t2[which][:, [0, 2, 1]]
    return TriangleMesh(mesh.vertices, t2, mesh.parts)


def _components_facing_away_from_focus(mesh: TriangleMesh) -> np.ndarray:
    """Per triangle: belongs to an edge-connected part whose area-weighted mean unit normal has
    x component < −0.1."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    T = mesh.triangles
    m = T.shape[0]
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, edge_id = np.unique(_row_keys(edges, int(T.max()) + 1), return_inverse=True)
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
