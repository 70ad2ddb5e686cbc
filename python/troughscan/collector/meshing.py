"""Meshing of the collector: the welded triangle mesh of shell and ribs, and the whole scene.

Every structure vertex is ``P(y_s) + h·n(y_s)`` (see :mod:`.model`): the reflective grid
(``h = 0``), the rear grid (``h = −t``, ``t`` = film + metal) and, per rib, its two side layers
reaching ``rib_depth`` further back along −n. Shell and ribs share one vertex set and together
bound one closed, consistently oriented solid with outward normals; the rear face is left out
where a rib sits on it. The room (:mod:`.room`) is tiled with :func:`tiled_box`.

Collector frame, metres.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .._validate import positive
from ..errors import InputError
from ..geometry.parts import Part

if TYPE_CHECKING:
    from .model import Collector

#: Default largest shell grid spacing (m): across the aperture (y), along the length (z).
DEFAULT_RESOLUTION = (0.02, 0.05)
#: Refuse to build meshes larger than this (a resolution typo should not exhaust memory).
MAX_TRIANGLES = 50_000_000


def structure(collector: Collector, resolution=None, load=None, include_ribs: bool = True):
    """Welded vertices ``(N, 3)`` (m), triangles ``(M, 3)`` and part labels ``(M,)`` of shell and
    ribs, moved by ``load`` if given; the structure part of :meth:`Collector.mesh`."""
    dy, dz, n_y, n_z = resolution_spacing(collector, resolution)
    n_depth = max(1, math.ceil(collector.rib_depth / dz - 1e-9))
    est = 4 * n_y * n_z + (len(collector.rib_z) * 4 * n_y * (n_depth + 1) if include_ribs else 0)
    if est > MAX_TRIANGLES:
        raise InputError(
            "resolution", f"{resolution!r} would make about {est:.3g} triangles (limit {MAX_TRIANGLES:.3g})"
        )
    V, T, P = _reference_structure(collector, n_y, dz, n_depth, include_ribs)
    if load is not None:
        V = V + _load_displacement(load, V, collector)
    return V, T, P


def _load_displacement(load, V: np.ndarray, collector: Collector) -> np.ndarray:
    """The load case's displacement (m) at the reference structure vertices ``V``, checked."""
    if not callable(getattr(load, "displacement", None)):
        raise InputError(
            "load", f"expected a LoadCase or a displacement field from troughscan.loads, got {type(load).__name__}"
        )
    u = np.asarray(load.displacement(V, collector), dtype=np.float64)
    if u.shape != V.shape or not np.isfinite(u).all():
        raise InputError("load", f"displacement must be finite with shape {V.shape}")
    return u


def resolution_spacing(collector: Collector, resolution=None) -> tuple[float, float, int, int]:
    """The shell grid actually used for ``resolution``: ``(dy, dz, n_y, n_z)``; see
    :meth:`Collector.resolution_spacing`."""
    dy_req, dz_req = _resolution(resolution, collector)
    n_y = 2 * math.ceil(collector.aperture / (2.0 * dy_req) - 1e-9)
    zs, _ = z_grid(collector, dz_req)
    return collector.aperture / n_y, dz_req, n_y, zs.size - 1


def z_grid(collector: Collector, dz: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid z values (m) and, per rib, the index of its ``z_lo`` line (``z_hi`` is the next)."""
    half_l = 0.5 * collector.length
    planes = collector.rib_planes
    breaks = np.unique(np.concatenate([[-half_l, half_l], planes.ravel()]))
    rib_lo = set(planes[:, 0].tolist())
    pieces = [breaks[:1]]
    for a, b in zip(breaks[:-1], breaks[1:]):
        n = 1 if a in rib_lo else max(1, math.ceil((b - a) / dz - 1e-9))
        pieces.append(np.linspace(a, b, n + 1)[1:])
    zs = np.concatenate(pieces)
    return zs, np.searchsorted(zs, planes[:, 0])


class _Triangles:
    """Triangles and their part labels, gathered face by face in mesh order."""

    def __init__(self):
        self.tris, self.labels = [], []

    def add(self, idx, flip, part, keep=None):
        tri = grid_triangles(idx, flip, keep)
        self.tris.append(tri)
        self.labels.append(np.full(tri.shape[0], int(part), dtype=np.uint8))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.tris), np.concatenate(self.labels)


def _reference_structure(collector: Collector, n_y: int, dz: float, n_depth: int, include_ribs: bool):
    """Welded vertices, triangles and labels of shell + ribs (reference shape)."""
    ys = np.linspace(-0.5 * collector.aperture, 0.5 * collector.aperture, n_y + 1)
    zs, rib_j = z_grid(collector, dz)
    ny1, nz1 = ys.size, zs.size
    nrm = collector.surface_normal(ys)[:, :2]
    prof = np.column_stack([collector.surface_x(ys), ys])  # reflective profile P(y) in (x, y)
    t = collector.rear_offset
    n_ribs = len(rib_j) if include_ribs else 0
    n_grid = ny1 * nz1
    n_layer = ny1 * n_depth
    V = np.empty((2 * n_grid + 2 * n_ribs * n_layer, 3))
    grid = V[: 2 * n_grid].reshape(2, ny1, nz1, 3)
    for face, section in enumerate((prof, prof - t * nrm)):  # reflective, rear
        grid[face, :, :, :2] = section[:, None, :]
        grid[face, :, :, 2] = zs[None, :]
    R = np.arange(n_grid).reshape(ny1, nz1)
    B = R + n_grid
    out = _Triangles()
    _shell_faces(out, R, B, rib_j[:n_ribs])
    depth = t + collector.rib_depth * np.arange(1, n_depth + 1) / n_depth  # (n_depth,)
    layers = prof[:, None, :] - depth[None, :, None] * nrm[:, None, :]  # (ny1, n_depth, 2)
    base = 2 * n_grid
    for r in range(n_ribs):
        sides = []
        for j in (rib_j[r], rib_j[r] + 1):
            ids = base + np.arange(n_layer).reshape(ny1, n_depth)
            V[base : base + n_layer, :2] = layers.reshape(-1, 2)
            V[base : base + n_layer, 2] = zs[j]
            base += n_layer
            sides.append(np.column_stack([B[:, j], ids]))  # (ny1, n_depth+1), depth along −n
        _rib_faces(out, *sides)
    return (V, *out.arrays())


def _shell_faces(out: _Triangles, R: np.ndarray, B: np.ndarray, rib_j: np.ndarray) -> None:
    """Reflective face, rear face (without the cells under the ribs ``rib_j``) and the rim strips.

    ``R`` and ``B`` are the ``(n_y+1, n_z+1)`` vertex ids of the reflective and the rear grid."""
    # Orientation: a grid (a, b) of vertex ids gets normals along ∂a × ∂b. With the tangent
    # τ(y) = (y/2f, 1, 0)/s: τ × e_z = +n, n × e_z = −τ, τ × n = −e_z.
    out.add(R, False, Part.REFLECTIVE)
    under_rib = np.ones((R.shape[0] - 1, R.shape[1] - 1), dtype=bool)
    under_rib[:, rib_j] = False
    out.add(B, True, Part.REAR, keep=under_rib)
    out.add(np.stack([B[0], R[0]]), False, Part.REAR)  # rim y = −W/2, normal −τ
    out.add(np.stack([B[-1], R[-1]]), True, Part.REAR)  # rim y = +W/2, normal +τ
    out.add(np.column_stack([B[:, 0], R[:, 0]]), False, Part.REAR)  # end z = −L/2, normal −z
    out.add(np.column_stack([B[:, -1], R[:, -1]]), True, Part.REAR)  # end z = +L/2, normal +z


def _rib_faces(out: _Triangles, lo: np.ndarray, hi: np.ndarray) -> None:
    """One rib's side faces, outer rim and end caps from its low-z and high-z side grids
    ``(n_y+1, n_depth+1)`` of vertex ids (depth along −n)."""
    out.add(lo, True, Part.RIB)  # τ × (−n) = +z, flipped to −z
    out.add(hi, False, Part.RIB)
    out.add(np.column_stack([lo[:, -1], hi[:, -1]]), True, Part.RIB)  # outer rim, −n
    out.add(np.column_stack([lo[0], hi[0]]), True, Part.RIB)  # end cap y = −W/2, (−n) × z = +τ → −τ
    out.add(np.column_stack([lo[-1], hi[-1]]), False, Part.RIB)  # end cap y = +W/2, +τ


def grid_triangles(idx: np.ndarray, flip: bool, keep: np.ndarray | None = None) -> np.ndarray:
    """Two triangles per cell of a structured grid of vertex ids ``idx`` (A+1, B+1).

    Normals follow ``∂a × ∂b`` (a the first grid axis), reversed if ``flip``; ``keep`` (A, B) bool
    selects cells."""
    v00, v10, v11, v01 = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    if keep is not None:
        v00, v10, v11, v01 = v00[keep], v10[keep], v11[keep], v01[keep]
    first = np.stack([v00, v10, v11], axis=-1).reshape(-1, 3)
    second = np.stack([v00, v11, v01], axis=-1).reshape(-1, 3)
    tri = np.concatenate([first, second])
    return tri[:, [0, 2, 1]] if flip else tri


def tiled_box(lo: np.ndarray, hi: np.ndarray, tile: float, *, inward: bool, skip=()):
    """A welded axis-aligned box tiled into cells no larger than ``tile`` (m).

    Returns vertices, triangles and a per-triangle flag "on the y− face". Faces named ``"x-"``,
    ``"y+"``… in ``skip`` are left out. Normals point out of the box, or into it if ``inward``."""
    axes = [np.linspace(lo[k], hi[k], max(1, math.ceil((hi[k] - lo[k]) / tile - 1e-9)) + 1) for k in range(3)]
    verts, tris, floor, n = [], [], [], 0
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3  # e_a × e_b = e_k
        for side, value in (("-", lo[k]), ("+", hi[k])):
            if "xyz"[k] + side in skip:
                continue
            ga, gb = np.meshgrid(axes[a], axes[b], indexing="ij")
            P = np.empty(ga.shape + (3,))
            P[..., a], P[..., b], P[..., k] = ga, gb, value
            idx = n + np.arange(ga.size).reshape(ga.shape)
            outward_is_plus = side == "+"
            tri = grid_triangles(idx, flip=(outward_is_plus == inward))
            verts.append(P.reshape(-1, 3))
            tris.append(tri)
            floor.append(np.full(tri.shape[0], k == 1 and side == "-"))
            n += ga.size
    V = np.concatenate(verts)
    # Faces share their edge coordinates bit for bit (same linspace per axis): weld exactly.
    V, inverse = np.unique(V, axis=0, return_inverse=True)
    T = inverse.reshape(-1)[np.concatenate(tris)]
    return V, T, np.concatenate(floor)


def _resolution(resolution, collector: Collector) -> tuple[float, float]:
    if resolution is None:
        return DEFAULT_RESOLUTION
    if np.ndim(resolution) == 0:
        h = positive(resolution, "resolution")
        dy, dz = h, h
    else:
        values = list(np.asarray(resolution, dtype=object).ravel())
        if len(values) != 2:
            raise InputError("resolution", f"expected a spacing or (dy, dz) in metres, got {resolution!r}")
        dy, dz = positive(values[0], "resolution"), positive(values[1], "resolution")
    if dy > collector.aperture or dz > collector.length:
        raise InputError(
            "resolution", f"spacing {(dy, dz)} m exceeds the shell ({collector.aperture}, {collector.length}) m"
        )
    return dy, dz
