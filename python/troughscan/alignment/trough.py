"""Finding the trough in a cloud: its axis, vertex line, optical axis and length, from the shape alone.

A parabolic trough is a parabolic cylinder: its surface normals are all perpendicular to the
collector axis and turn, across it, at the parabola's curvature 1/(2f) at the vertex, falling to
~0.4 of that at the rims of a 5.77 m aperture with f = 1.71 m. A room is planes (normals that do not
turn) and edges (normals that turn by 90° over a few centimetres). So on a thinned cloud
(:func:`thin_cloud`):

1. PCA normals of every point and the turn of the normals across its neighbourhood: the dominant
   direction of the normal differences is the direction of curvature, its rate the curvature κ, and
   the local axis is the normal × that direction (:func:`local_curvature`);
2. the *shell* points are those curved like a trough (κ between :data:`CURVATURE_RANGE`) whose local
   axes agree with the most common one; the collector axis is then refined as the direction the
   shell normals are all perpendicular to;
3. projected along the axis, the shell is a parabola: a robust fit of ``x' = y'²/(4f)`` in a rotated,
   shifted 2-D frame gives the vertex line, the optical axis (toward the concave side, i.e. the
   focus) and the focal length of the scanned face;
4. the shell's extent along the axis (robust quantiles) gives its mid-length and length.

The result is a :class:`TroughFrame`: the trough frame has the collector frame's axes (x the optical
axis toward the focus, z along the axis, y = z × x; origin on the vertex line at mid-length), up to
the trough's own symmetry — a half turn about x, which swaps the ends and mirrors y — which the data
cannot resolve by shape and :mod:`.align` resolves against the model. Metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import finite_rows, points_array, positive
from ..errors import ConvergenceError
from ..geometry.kdtree import KdTree
from ..geometry.transforms import make

#: Voxel edge of the thinned cloud the trough is found on (m): ~3500 voxels on a 12 m trough.
VOXEL = 0.15

#: The thinned cloud is made from at most this many input points (an even stride), so that finding
#: the trough in a 10 M-point cloud takes seconds; a voxel of the trough still holds tens of points.
MAX_INPUT_POINTS = 2_000_000

#: Neighbours of each thinned point for its normal and its curvature.
NEIGHBOURS = 16

#: Neighbours whose normal differs more than this (cos of 25°) lie on another face.
SAME_FACE_COS = float(np.cos(np.radians(25.0)))

#: Curvatures (1/m) of a trough's shell: from a rim of an f = 4 m trough (~0.05) to the vertex of an
#: f = 0.5 m one (1.0); planes read ~0.01 at this scale, edges several /m.
CURVATURE_RANGE = (0.04, 1.2)

#: Normal directions the local curvature is measured in must be explained this much by one
#: direction (a cylinder: 1; a sphere or noise: 0.5).
MIN_CYLINDRICITY = 0.85

#: A local axis within this angle of the collector axis counts as agreeing (rad).
AXIS_TOLERANCE = np.radians(8.0)

#: Fewer shell points than this: no trough in the cloud.
MIN_SHELL_POINTS = 500

#: Extent along the axis: the shell points between these quantiles (robust to stray points).
EXTENT_QUANTILES = (0.002, 0.998)


@dataclass(frozen=True)
class TroughFrame:
    """The trough found in a cloud.

    Attributes
    ----------
    T_cloud_trough : (4, 4) float64
        The trough frame in the cloud's frame: x the optical axis toward the focus, z along the
        collector axis (its sign arbitrary), y = z × x; origin on the fitted vertex line at the
        middle of the shell's extent along z.
    focal_length : float
        Focal length of the parabola fitted to the scanned face (m); the rear face's reads about
        half the panel thickness above the reflective face's.
    length : float
        Extent of the shell along the axis (m).
    shell_points : int
        Thinned points that took part in the parabola fit.
    fit_rms : float
        RMS distance of those points from the fitted parabola (m).
    """

    T_cloud_trough: np.ndarray
    focal_length: float
    length: float
    shell_points: int
    fit_rms: float


def thin_cloud(points, voxel: float = VOXEL, max_input_points: int = MAX_INPUT_POINTS) -> np.ndarray:
    """Centroids of the occupied voxels of ``points`` (same frame, m), from at most
    ``max_input_points`` of them (an even stride over the cloud); non-finite points are dropped.

    Centroids average the ranging noise of the points in a voxel, so the thinned cloud's surfaces
    are smoother than the scans' while keeping their shape at the voxel's scale.
    """
    points = points_array(points, "cloud", finite=False)
    voxel = positive(voxel, "voxel")
    stride = max(1, -(-points.shape[0] // int(max_input_points)))
    p = points[::stride]
    p = p[finite_rows(p)]
    if p.shape[0] == 0:
        return p
    origin = p.min(axis=0)
    key = np.floor((p - origin) / voxel).astype(np.int64)
    dims = key.max(axis=0) + 1
    flat = (key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    local = p - origin
    sums = np.column_stack([np.bincount(inverse, weights=local[:, c], minlength=counts.size) for c in range(3)])
    return sums / counts[:, None] + origin


def local_curvature(points: np.ndarray, neighbours: int | None = None):
    """Normal, curvature and local axis of every point of a thinned cloud (frame of the points).

    Returns
    -------
    normals : (N, 3) float64
        PCA normals (unoriented).
    curvature : (N,) float64
        Rate at which the normals turn along the direction they turn most (1/m); NaN without a
        neighbourhood.
    axis : (N, 3) float64
        Direction along which the normals do not turn (unit, unoriented): a cylinder's axis.
    cylindricity : (N,) float64
        Share of the normals' turning along one direction (1 on a cylinder, ~0.5 on a sphere).
    """
    _, idx = KdTree(points).query(points, k=neighbours or NEIGHBOURS)
    valid = idx >= 0
    safe = np.where(valid, idx, np.arange(points.shape[0])[:, None])
    nb = points[safe] - points[:, None, :]
    centred = (nb - nb.mean(axis=1, keepdims=True)) * valid[..., None]
    normals = np.ascontiguousarray(np.linalg.eigh(centred.transpose(0, 2, 1) @ centred)[1][:, :, 0])
    n_j = normals[safe]
    # Align each neighbour's normal with the point's own (PCA normals have no sign); neighbours on
    # another face (a rib's side beside the shell, the other wall at a corner) are left out.
    dot = (n_j @ normals[:, :, None])[..., 0]
    valid &= np.abs(dot) >= SAME_FACE_COS
    dn = (n_j * np.sign(dot)[..., None] - normals[:, None, :]) * valid[..., None]
    dp = nb * valid[..., None]
    evals, evecs = np.linalg.eigh(dn.transpose(0, 2, 1) @ dn)
    bend = np.ascontiguousarray(evecs[:, :, 2])  # the direction the normals turn in
    axis = np.cross(normals, bend)
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.divide(axis, norm, out=np.zeros_like(axis), where=norm > 0)
    s = (dp @ bend[:, :, None])[..., 0]
    t = (dn @ bend[:, :, None])[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        curvature = np.abs((s * t).sum(axis=1)) / (s * s).sum(axis=1)
        cylindricity = evals[:, 2] / evals.sum(axis=1)
    bad = (normals == 0).all(axis=1) | (valid.sum(axis=1) < 6)
    curvature[bad] = np.nan
    cylindricity[bad] = np.nan
    return normals, curvature, axis, cylindricity


def find_trough(points, *, voxel: float = VOXEL, thinned: bool = False) -> TroughFrame:
    """The trough in ``points`` (cloud frame, m): its frame, focal length and length.

    Parameters
    ----------
    points : (N, 3) array_like
        The cloud (m), any frame; room points may be in it.
    voxel : float
        Voxel edge of the thinned cloud the trough is found on (m).
    thinned : bool
        ``points`` are already thinned (:func:`thin_cloud`).

    Raises
    ------
    ConvergenceError
        Nothing in the cloud is curved like a trough (a plane, a room, random points), or its
        cross-section is not a parabola.
    """
    p = points_array(points, "cloud") if thinned else thin_cloud(points, voxel)
    if p.shape[0] < MIN_SHELL_POINTS:
        raise ConvergenceError(f"no trough found: only {p.shape[0]} points after thinning to {voxel} m voxels")
    normals, kappa, local_axis, cyl = local_curvature(p)
    curved = (kappa >= CURVATURE_RANGE[0]) & (kappa <= CURVATURE_RANGE[1]) & (cyl >= MIN_CYLINDRICITY)
    if curved.sum() < MIN_SHELL_POINTS:
        raise ConvergenceError(
            f"no trough found: {int(curved.sum())} of {p.shape[0]} thinned points are curved like a trough "
            f"(curvature {CURVATURE_RANGE[0]}–{CURVATURE_RANGE[1]} /m); is there a collector in the cloud?"
        )
    axis, shell = _collector_axis(normals[curved], local_axis[curved])
    idx = np.flatnonzero(curved)[shell]
    if idx.size < MIN_SHELL_POINTS:
        raise ConvergenceError(
            f"no trough found: only {idx.size} curved points share one axis direction (need {MIN_SHELL_POINTS})"
        )
    e1, e2 = _plane_basis(axis)
    q = np.column_stack([p[idx] @ e1, p[idx] @ e2])
    arc = _cross_section(q, voxel)
    idx, q = idx[arc], q[arc]
    if idx.size < MIN_SHELL_POINTS:
        raise ConvergenceError(
            f"no trough found: the largest curved cross-section has only {idx.size} points (need {MIN_SHELL_POINTS})"
        )
    n2 = np.column_stack([normals[idx] @ e1, normals[idx] @ e2])
    theta, vertex, f, rms, inlier = _fit_parabola(q, n2, kappa[idx])
    d = np.array([np.cos(theta), np.sin(theta)])  # optical axis in the plane, toward the focus
    along = p[idx[inlier]] @ axis
    z0, z1 = np.quantile(along, EXTENT_QUANTILES)
    x_axis = d[0] * e1 + d[1] * e2
    origin = vertex[0] * e1 + vertex[1] * e2 + 0.5 * (z0 + z1) * axis
    R = np.column_stack([x_axis, np.cross(axis, x_axis), axis])
    return TroughFrame(make(R, origin), float(f), float(z1 - z0), int(inlier.sum()), float(rms))


def _collector_axis(normals: np.ndarray, local_axis: np.ndarray):
    """The collector axis (unit) and the mask of the curved points that belong to the shell.

    The most common local axis (the one most local axes lie within :data:`AXIS_TOLERANCE` of, tried
    over a deterministic sample of them), refined as the direction the shell's normals are all
    perpendicular to (smallest eigenvector of Σ n nᵀ)."""
    cos_tol = np.cos(AXIS_TOLERANCE)
    trial = local_axis[:: max(1, local_axis.shape[0] // 400)]
    support = (np.abs(trial @ local_axis.T) >= cos_tol).sum(axis=1)
    axis = trial[int(np.argmax(support))]
    for _ in range(3):
        shell = np.abs(local_axis @ axis) >= cos_tol
        shell &= np.abs(normals @ axis) <= np.sin(AXIS_TOLERANCE)
        if shell.sum() < 3:
            break
        n = normals[shell]
        axis = np.linalg.eigh(n.T @ n)[1][:, 0]
    return axis / np.linalg.norm(axis), shell


def _cross_section(q: np.ndarray, voxel: float) -> np.ndarray:
    """Mask of the shell's cross-section among the curved points projected along the axis (2-D, m):
    the connected group of occupied voxel-sized cells (links up to 2.5 cells) with the most cells.
    Seen along the axis the shell is one long arc however many bays its ribs divide it into, while the edges of a room
    parallel to it (wall–floor, wall–ceiling) fold into small blobs."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    cells, of_point = np.unique(np.floor(q / voxel).astype(np.int64), axis=0, return_inverse=True)
    c3 = np.column_stack([cells, np.zeros(cells.shape[0])]).astype(np.float64)
    _, nb = KdTree(c3).query(c3, k=24, max_distance=2.5)
    rows = np.repeat(np.arange(cells.shape[0]), nb.shape[1])
    cols = nb.reshape(-1)
    keep = cols >= 0
    graph = coo_matrix((np.ones(int(keep.sum())), (rows[keep], cols[keep])), shape=(cells.shape[0],) * 2)
    _, label = connected_components(graph, directed=False)
    return label[of_point.reshape(-1)] == int(np.argmax(np.bincount(label)))


def _plane_basis(axis: np.ndarray):
    """Two unit vectors completing ``axis`` to an orthonormal right-handed basis (e1, e2, axis)."""
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    e1 = np.cross(helper, axis)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _fit_parabola(q: np.ndarray, n2: np.ndarray, kappa: np.ndarray):
    """Robust fit of a parabola to the shell's cross-section ``q`` (2-D, m) with its normals ``n2``:
    ``(θ, vertex (2,), f, rms, inlier mask)``, the optical axis at angle θ pointing to the concave side.

    The start: the optical axis is the mean normal (the normals of a symmetric aperture fan out
    evenly about it), the vertex where the normals are parallel to it, f = 1/(2κ) there; both signs
    of the axis are tried and the parabola that opens the way its points curve is kept."""
    from scipy.optimize import least_squares

    n2 = n2 / np.maximum(np.linalg.norm(n2, axis=1, keepdims=True), 1e-12)
    principal = np.linalg.eigh(n2.T @ n2)[1][:, 1]
    n2 = n2 * np.where(n2 @ principal < 0, -1.0, 1.0)[:, None]
    mean = n2.mean(axis=0)
    mean /= np.linalg.norm(mean)
    near = n2 @ mean >= np.cos(np.radians(3.0))
    if near.sum() < 10:
        near = n2 @ mean >= np.quantile(n2 @ mean, 0.95)
    vertex0 = np.median(q[near], axis=0)
    f0 = 0.5 / max(float(np.median(kappa[near])), 1e-3)
    sample = q[:: max(1, q.shape[0] // 20_000)]

    def residual(x, pts):
        th, u, v, f = x
        c, s = np.cos(th), np.sin(th)
        dx, dy = pts[:, 0] - u, pts[:, 1] - v
        xp = c * dx + s * dy
        yp = -s * dx + c * dy
        return (xp - yp * yp / (4.0 * f)) / np.sqrt(1.0 + (yp / (2.0 * f)) ** 2)

    best = None
    for sign in (1.0, -1.0):
        th0 = float(np.arctan2(sign * mean[1], sign * mean[0]))
        sol = least_squares(
            residual, [th0, vertex0[0], vertex0[1], f0], args=(sample,), loss="soft_l1", f_scale=0.01, max_nfev=200
        )
        if sol.x[3] > 0 and (best is None or sol.cost < best.cost):
            best = sol
    if best is None:
        raise ConvergenceError("no trough found: the curved points' cross-section is not a parabola")
    r = residual(best.x, q)
    sigma = max(1.4826 * float(np.median(np.abs(r))), 1e-4)
    inlier = np.abs(r) <= 3.0 * sigma
    sol = least_squares(residual, best.x, args=(q[inlier][:: max(1, int(inlier.sum()) // 20_000)],), max_nfev=100)
    r = residual(sol.x, q[inlier])
    th, u, v, f = sol.x
    return float(th), np.array([u, v]), float(f), float(np.sqrt(np.mean(r * r))), inlier
