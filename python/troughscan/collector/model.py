"""The collector model: a parabolic trough shell with transversal ribs, standing in a simple room.

Frame (the paper's collector frame): **x** the optical axis, horizontal, from the reflector vertex
toward the focus; **y** vertical, up (gravity is −y); **z** along the collector length, origin at
mid-length. Origin = vertex of the reflective surface. Metres and radians.

The nominal reflective surface is the parabolic cylinder ``x = y² / (4 f)``, ``|y| ≤ W/2``,
``|z| ≤ L/2``. Its unit normal toward the focus side is

    n(y) = (1, −y / (2 f), 0) / s(y),    s(y) = √(1 + (y / (2 f))²).

A point of the structure is described by its *surface coordinates* ``(y_s, z, h)``: the foot point
``P(y_s) = (y_s²/(4f), y_s, z)`` on the reflective surface and the signed distance ``h`` along
``n(y_s)`` (``h = 0`` on the reflective face, ``h = −t`` on the rear face, ``t`` = film + metal,
``−t − rib_depth ≤ h`` on a rib). :meth:`Collector.mesh` builds every structure vertex as
``P(y_s) + h·n(y_s)``, so these coordinates are exact for the mesh's reference vertices.

The scene mesh (:meth:`Collector.mesh`) and its part labels (:class:`~troughscan.parts.Part`):

- ``REFLECTIVE`` — the reflective face, normals toward the focus (+x side).
- ``REAR`` — the rear face (offset by film + metal along −n, the face the scanners see; normals
  away from the focus, toward the stations at x ≈ −5 m), and the thin rim strips that close the
  shell at ``y = ±W/2`` and ``z = ±L/2`` (1.6 mm wide; part of the metal panel, so labelled REAR).
- ``RIB`` — the transversal ribs: solids between the planes ``z_lo`` and ``z_hi`` (see
  :attr:`Collector.rib_planes`) reaching from the rear face ``rib_depth`` further back along −n:
  two side faces, the outer rim strip and two end caps. The rear face is left out where a rib sits
  on it, so shell and ribs together bound one closed solid.
- ``FLOOR`` and ``WALL`` — a box room (floor, four walls, ceiling) and a few box features
  (pillars, a cabinet) that give registration something to lock onto along z; WALL includes the
  ceiling and the features. Room normals point into the room (into the air).

Shell and ribs (the *structure*) share one welded vertex set: the mesh of the structure is a closed,
consistently oriented 2-manifold with outward normals (every edge used by exactly two triangles, in
opposite directions). The room box is welded and closed too, oriented inward.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np

from .._validate import finite, points_array, positive
from ..errors import InputError
from ..geometry.mesh import TriangleMesh
from ..geometry.parts import Part

#: Default largest shell grid spacing (m): across the aperture (y), along the length (z).
DEFAULT_RESOLUTION = (0.02, 0.05)
#: Default edge length of the room's tiles (m).
DEFAULT_ROOM_TILE = 1.0
#: Refuse to build meshes larger than this (a resolution typo should not exhaust memory).
MAX_TRIANGLES = 50_000_000

# (x_min, x_max, z_min, z_max, height above the floor), metres. Two floor-to-ceiling pillars and a
# cabinet behind the scanner stations, placed asymmetrically in z so that the room fixes z.
_DEFAULT_FEATURES = (
    (-8.4, -8.0, -7.2, -6.8, 100.0),
    (-8.4, -8.0, 2.8, 3.2, 100.0),
    (-8.0, -7.2, 5.0, 6.2, 1.2),
)


@dataclass(frozen=True)
class Collector:
    """A parabolic trough collector and the room it stands in (collector frame, metres).

    The defaults are the prototype of Guidi et al. (Energies 2020, 13, 5607); see DOMAIN.md for the
    source of each number.

    Parameters
    ----------
    focal_length : float
        Focal length ``f`` of the reflective surface ``x = y²/(4f)`` (m). Default 1.710.
    length : float
        Length ``L`` along z; the shell spans ``−L/2 ≤ z ≤ L/2`` (m). Default 12.0.
    aperture : float
        Aperture width ``W``; the shell spans ``−W/2 ≤ y ≤ W/2`` (m). Default 5.77.
    rib_z : sequence of float
        Nominal planes of the transversal ribs (m), within ``[−L/2, L/2]``; stored sorted.
        Default −6, −4, …, +6.
    rib_depth : float
        Depth of each rib behind the rear face, along −n (m). Default 0.25.
    rib_thickness : float
        Thickness of each rib along z (m). Default 0.010. A rib whose nominal plane is closer than
        half a thickness to a shell end is shifted inward until it is flush with that end (a rib
        cannot overhang the panel); :attr:`rib_planes` gives the faces actually built.
    film_thickness, metal_thickness : float
        Reflective film and metal panel thickness (m). Defaults 0.0001 and 0.0015; the rear face
        lies :attr:`rear_offset` = film + metal behind the reflective face.
    vertex_height : float
        Height of the reflective vertex above the floor (m); the floor is the plane
        ``y = −vertex_height``. Default 3.2. The whole structure must clear the floor.
    room_x, room_z : (float, float)
        Extent of the box room along x and z (m). Defaults (−9, 6) and (−10, 10): 4 m of room behind
        the scanner stations at x ≈ −5 m, 4 m beyond each end of the collector.
    ceiling_height : float
        Height of the ceiling above the floor (m). Default 8.7 (ceiling at y = 5.5 m).
    room_features : sequence of (x_min, x_max, z_min, z_max, height)
        Boxes standing on the floor (m; height above the floor, clipped to the ceiling: a box that
        reaches it is a pillar). Default: two pillars and a cabinet behind the scanner stations.
    """

    focal_length: float = 1.710
    length: float = 12.0
    aperture: float = 5.77
    rib_z: tuple = (-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0)
    rib_depth: float = 0.25
    rib_thickness: float = 0.010
    film_thickness: float = 0.0001
    metal_thickness: float = 0.0015
    vertex_height: float = 3.2
    room_x: tuple = (-9.0, 6.0)
    room_z: tuple = (-10.0, 10.0)
    ceiling_height: float = 8.7
    room_features: tuple = field(default=_DEFAULT_FEATURES)

    DEFAULT_RESOLUTION: ClassVar[tuple] = DEFAULT_RESOLUTION

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        for name in ("focal_length", "length", "aperture", "rib_depth", "rib_thickness",
                     "metal_thickness", "vertex_height", "ceiling_height"):
            set_(name, positive(getattr(self, name), name))
        set_("film_thickness", positive(self.film_thickness, "film_thickness", allow_zero=True))
        set_("rib_z", _sorted_floats(self.rib_z, "rib_z"))
        set_("room_x", _interval(self.room_x, "room_x"))
        set_("room_z", _interval(self.room_z, "room_z"))
        set_("room_features", _features(self.room_features))
        half_l = 0.5 * self.length
        if self.rib_z and (self.rib_z[0] < -half_l or self.rib_z[-1] > half_l):
            raise InputError("rib_z", f"every rib must lie within the shell, [{-half_l}, {half_l}] m; "
                             f"got {self.rib_z}")
        planes = self.rib_planes
        if planes.shape[0] > 1 and np.any(planes[1:, 0] <= planes[:-1, 1]):
            raise InputError("rib_thickness", f"ribs {self.rib_z} of thickness {self.rib_thickness} m "
                             "overlap or touch")
        if self.rib_thickness >= self.length:
            raise InputError("rib_thickness", f"must be smaller than length ({self.length} m)")
        if self.rear_offset + self.rib_depth >= 2.0 * self.focal_length:
            raise InputError("rib_depth", "rear offset + rib depth must be below the vertex curvature "
                             f"radius 2f = {2 * self.focal_length} m")
        self._check_room()

    # ------------------------------------------------------------------ constructors, I/O
    @classmethod
    def paper_prototype(cls) -> "Collector":
        """The 12 m prototype of the paper (all defaults; see DOMAIN.md)."""
        return cls()

    def to_dict(self) -> dict:
        """JSON-ready dict of every parameter (metres; tuples as lists)."""
        d = asdict(self)
        d["rib_z"] = list(self.rib_z)
        d["room_x"] = list(self.room_x)
        d["room_z"] = list(self.room_z)
        d["room_features"] = [list(f) for f in self.room_features]
        return d

    @classmethod
    def from_dict(cls, data: dict) -> "Collector":
        """Inverse of :meth:`to_dict`; missing keys take their defaults, unknown keys are refused."""
        if not isinstance(data, dict):
            raise InputError("data", f"expected a dict, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError("data", f"unknown collector parameters {unknown}")
        kwargs = dict(data)
        for key in ("rib_z", "room_x", "room_z"):
            if key in kwargs:
                kwargs[key] = tuple(kwargs[key])
        if "room_features" in kwargs:
            kwargs["room_features"] = tuple(tuple(f) for f in kwargs["room_features"])
        return cls(**kwargs)

    def replace(self, **changes) -> "Collector":
        """A copy with some parameters changed (validated again)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ the analytic surface
    @property
    def rear_offset(self) -> float:
        """Distance from the reflective face to the rear (scanned) face: film + metal (m)."""
        return self.film_thickness + self.metal_thickness

    def surface_x(self, y, z=None) -> np.ndarray:
        """x of the nominal reflective surface, ``y² / (4 f)`` (m); ``z`` only broadcasts the shape."""
        y = np.asarray(y, dtype=np.float64)
        if z is not None:
            y, _ = np.broadcast_arrays(y, np.asarray(z, dtype=np.float64))
        return y * y / (4.0 * self.focal_length)

    def surface_normal(self, y) -> np.ndarray:
        """Unit normal ``n(y) = (1, −y/(2f), 0)/√(1 + (y/2f)²)`` of the reflective surface,
        pointing to the focus side; shape ``y.shape + (3,)``."""
        w = -np.asarray(y, dtype=np.float64) / (2.0 * self.focal_length)
        inv = 1.0 / np.sqrt(1.0 + w * w)
        return np.stack([inv, w * inv, np.zeros_like(inv)], axis=-1)

    def arc_length(self, y) -> np.ndarray:
        """Arc length along the reflective profile from the vertex to ``y`` (m, signed like y):
        ``σ(y) = f·(w√(1+w²) + asinh w)`` with ``w = y/(2f)``.

        The shell is a cylinder, which unrolls isometrically onto the ``(σ, z)`` plane, so
        distances in ``(σ, z)`` are geodesic distances on the surface.
        """
        w = np.asarray(y, dtype=np.float64) / (2.0 * self.focal_length)
        return self.focal_length * (w * np.sqrt(1.0 + w * w) + np.arcsinh(w))

    def surface_coordinates(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Surface coordinates ``(y_s, z, h)`` of points in the collector frame.

        ``y_s`` is the foot point of the perpendicular from the point to the profile
        ``x = y²/(4f)`` (the closest point of the parabola in the point's z-section), ``h`` the
        signed distance along ``n(y_s)`` (> 0 toward the focus). The foot point is the single real
        root of ``y_s³/(8f²) + y_s(1 − x/(2f)) − y = 0`` (Newton's method, to machine precision);
        it is unique for ``x < 2f`` (inside the parabola's evolute), which every point of the
        structure satisfies.

        Parameters
        ----------
        points : (N, 3) array_like
            Points in the collector frame (m), ``x < 2f``.

        Returns
        -------
        y_s, z, h : (N,) float64
            Metres.
        """
        X = points_array(points, "points", allow_empty=True)
        f = self.focal_length
        x, y = X[:, 0], X[:, 1]
        if np.any(x >= 2.0 * f):
            raise InputError("points", f"surface coordinates need x < 2f = {2 * f} m (foot point "
                             "not unique beyond the centre of curvature)")
        c1 = 1.0 - x / (2.0 * f)  # > 0
        k = 1.0 / (8.0 * f * f)
        u = y.copy()
        for _ in range(60):
            g = u * (k * u * u + c1) - y
            du = g / (3.0 * k * u * u + c1)
            u -= du
            if not np.any(np.abs(du) > 1e-15 * (1.0 + np.abs(u))):
                break
        n = self.surface_normal(u)
        h = (x - self.surface_x(u)) * n[:, 0] + (y - u) * n[:, 1]
        return u, X[:, 2].copy(), h

    @property
    def rotation_axis_xy(self) -> tuple[float, float]:
        """Default rotation (torque-tube) axis of the collector: the line parallel to z through
        ``(x̄, 0)``, ``x̄`` the area centroid of the reflective surface,
        ``x̄ = ∫ y²/(4f) ds / ∫ ds`` over the aperture (≈ 0.44 m for the prototype, between vertex
        and focus, where a trough is balanced about its drive). Metres."""
        nodes, weights = np.polynomial.legendre.leggauss(64)
        y = 0.5 * self.aperture * nodes
        ds = weights * np.sqrt(1.0 + (y / (2.0 * self.focal_length)) ** 2)
        return float(np.sum(self.surface_x(y) * ds) / np.sum(ds)), 0.0

    @property
    def rib_planes(self) -> np.ndarray:
        """``(n_ribs, 2)`` array of the z of each rib's two side faces ``(z_lo, z_hi)`` (m).

        ``z_lo, z_hi = rib_z ∓ rib_thickness/2``, shifted inward to be flush with the shell end
        where the nominal rib would overhang it."""
        half_l = 0.5 * self.length
        lo = np.asarray(self.rib_z, dtype=np.float64).reshape(-1) - 0.5 * self.rib_thickness
        lo = np.clip(lo, -half_l, half_l - self.rib_thickness)
        return np.column_stack([lo, lo + self.rib_thickness])

    # ------------------------------------------------------------------ meshing
    def resolution_spacing(self, resolution=None) -> tuple[float, float, int, int]:
        """The shell grid actually used for ``resolution``: ``(dy, dz, n_y, n_z)``.

        ``n_y`` is the number of (equal) intervals across the aperture, the smallest even number
        with ``W / n_y ≤`` the requested dy (even, so that the vertex line y = 0 is a grid line);
        ``dz`` is the requested spacing along z (each bay between ribs is divided into the fewest
        equal intervals no longer than dz, and each rib into one); ``n_z`` the number of z
        intervals.
        """
        dy_req, dz_req = _resolution(resolution, self)
        n_y = 2 * math.ceil(self.aperture / (2.0 * dy_req) - 1e-9)
        zs, _ = self._z_grid(dz_req)
        return self.aperture / n_y, dz_req, n_y, zs.size - 1

    def chordal_error(self, resolution=None) -> float:
        """Largest distance between the meshed and the analytic reflective surface (m).

        For a chord of length ``h`` on a curve of curvature radius ``ρ`` the sagitta is
        ``h² / (8ρ)``. The shell is sampled uniformly in y with spacing ``dy``; on the parabola the
        gap between the arc and any chord of y-extent ``dy`` is ``dy²/(16 f)`` along x, and its
        largest perpendicular part is at the vertex, where ``h = dy`` and ``ρ = 2f``: so this bound
        ``dy² / (16 f)`` is attained, nowhere exceeded. Along z the surface is straight and the
        mesh exact. Default resolution: ``dy = 5.77/290 m`` → 1.45e-5 m (0.014 mm), some 200 times
        below the scanner's ~3 mm noise.
        """
        dy, _, _, _ = self.resolution_spacing(resolution)
        return dy * dy / (8.0 * 2.0 * self.focal_length)

    def mesh(self, resolution=None, load=None, include_room: bool = True, include_ribs: bool = True,
             room_tile: float = DEFAULT_ROOM_TILE) -> TriangleMesh:
        """The whole scene as one triangle mesh in the collector frame (m), optionally loaded.

        Parameters
        ----------
        resolution : float or (float, float), optional
            Largest shell grid spacing (m): ``(dy across the aperture, dz along the length)``; one
            number is used for both. Default :data:`DEFAULT_RESOLUTION` ``(0.02, 0.05)``: about
            3.3e5 triangles with the room, chordal error :meth:`chordal_error` = 0.014 mm. Ribs are
            divided into ``ceil(rib_depth/dz)`` steps in depth.
        load : LoadCase or DisplacementField, optional
            Displacement field of the load case (:mod:`troughscan.loads`). It is evaluated at the
            reference (unloaded) position of every structure vertex (parts REFLECTIVE, REAR, RIB)
            and added to it; room vertices never move. ``None``: the unloaded design shape.
        include_room : bool
            Add the room (floor, walls, ceiling, features). Default True.
        include_ribs : bool
            Add the ribs (the rear face is then complete). Default True.
        room_tile : float
            Largest edge of the room's tiles (m). Default 1.0.

        Returns
        -------
        TriangleMesh
            Vertex order: the structure first — the reflective grid ``(n_y+1) × (n_z+1)`` (y
            slowest), the rear grid of the same shape, then for each rib its low-z and high-z side
            layers below the rear face — then the room. The first rows are therefore the same for
            ``include_room`` True and False, which is the order a
            :class:`~troughscan.loads.NodalDisplacement` must follow.
        """
        dy, dz, n_y, n_z = self.resolution_spacing(resolution)
        n_depth = max(1, math.ceil(self.rib_depth / dz - 1e-9))
        est = 4 * n_y * n_z + (len(self.rib_z) * 4 * n_y * (n_depth + 1) if include_ribs else 0)
        if est > MAX_TRIANGLES:
            raise InputError("resolution", f"{resolution!r} would make about {est:.3g} triangles "
                             f"(limit {MAX_TRIANGLES:.3g})")
        V, T, P = self._structure(n_y, dz, n_depth, include_ribs)
        if load is not None:
            if not callable(getattr(load, "displacement", None)):
                raise InputError("load", "expected a LoadCase or a displacement field from "
                                 f"troughscan.loads, got {type(load).__name__}")
            u = np.asarray(load.displacement(V, self), dtype=np.float64)
            if u.shape != V.shape or not np.isfinite(u).all():
                raise InputError("load", f"displacement must be finite with shape {V.shape}")
            V = V + u
        if include_room:
            room_tile = positive(room_tile, "room_tile")
            RV, RT, RP = self._room(room_tile)
            T = np.concatenate([T, RT + V.shape[0]])
            V = np.concatenate([V, RV])
            P = np.concatenate([P, RP])
        return TriangleMesh(V, T, P)

    # ------------------------------------------------------------------ internals
    def _z_grid(self, dz: float) -> tuple[np.ndarray, np.ndarray]:
        """Grid z values (m) and, per rib, the index of its ``z_lo`` line (``z_hi`` is the next)."""
        half_l = 0.5 * self.length
        planes = self.rib_planes
        breaks = np.unique(np.concatenate([[-half_l, half_l], planes.ravel()]))
        rib_lo = set(planes[:, 0].tolist())
        pieces = [breaks[:1]]
        for a, b in zip(breaks[:-1], breaks[1:]):
            n = 1 if a in rib_lo else max(1, math.ceil((b - a) / dz - 1e-9))
            pieces.append(np.linspace(a, b, n + 1)[1:])
        zs = np.concatenate(pieces)
        return zs, np.searchsorted(zs, planes[:, 0])

    def _structure(self, n_y: int, dz: float, n_depth: int, include_ribs: bool):
        """Welded vertices, triangles and labels of shell + ribs (reference shape)."""
        ys = np.linspace(-0.5 * self.aperture, 0.5 * self.aperture, n_y + 1)
        zs, rib_j = self._z_grid(dz)
        ny1, nz1 = ys.size, zs.size
        nrm = self.surface_normal(ys)[:, :2]
        prof = np.column_stack([self.surface_x(ys), ys])  # reflective profile P(y) in (x, y)
        t = self.rear_offset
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
        depth = t + self.rib_depth * np.arange(1, n_depth + 1) / n_depth  # (n_depth,)
        layers = prof[:, None, :] - depth[None, :, None] * nrm[:, None, :]  # (ny1, n_depth, 2)

        tris, labels = [], []

        def add(idx, flip, part, keep=None):
            tri = _grid_triangles(idx, flip, keep)
            tris.append(tri)
            labels.append(np.full(tri.shape[0], int(part), dtype=np.uint8))

        # Orientation: a grid (a, b) of vertex ids gets normals along ∂a × ∂b. With the tangent
        # τ(y) = (y/2f, 1, 0)/s: τ × e_z = +n, n × e_z = −τ, τ × n = −e_z.
        add(R, False, Part.REFLECTIVE)
        under_rib = np.ones((ny1 - 1, nz1 - 1), dtype=bool)
        under_rib[:, rib_j[:n_ribs]] = False
        add(B, True, Part.REAR, keep=under_rib)
        add(np.stack([B[0], R[0]]), False, Part.REAR)  # rim y = −W/2, normal −τ
        add(np.stack([B[-1], R[-1]]), True, Part.REAR)  # rim y = +W/2, normal +τ
        add(np.column_stack([B[:, 0], R[:, 0]]), False, Part.REAR)  # end z = −L/2, normal −z
        add(np.column_stack([B[:, -1], R[:, -1]]), True, Part.REAR)  # end z = +L/2, normal +z

        base = 2 * n_grid
        for r in range(n_ribs):
            sides = []
            for j in (rib_j[r], rib_j[r] + 1):
                ids = base + np.arange(n_layer).reshape(ny1, n_depth)
                V[base: base + n_layer, :2] = layers.reshape(-1, 2)
                V[base: base + n_layer, 2] = zs[j]
                base += n_layer
                sides.append(np.column_stack([B[:, j], ids]))  # (ny1, n_depth+1), depth along −n
            lo, hi = sides
            add(lo, True, Part.RIB)  # τ × (−n) = +z, flipped to −z
            add(hi, False, Part.RIB)
            add(np.column_stack([lo[:, -1], hi[:, -1]]), True, Part.RIB)  # outer rim, −n
            add(np.column_stack([lo[0], hi[0]]), True, Part.RIB)  # end cap y = −W/2, (−n) × z = +τ → −τ
            add(np.column_stack([lo[-1], hi[-1]]), False, Part.RIB)  # end cap y = +W/2, +τ
        return V, np.concatenate(tris), np.concatenate(labels)

    def _room(self, tile: float):
        """Vertices, triangles and labels of the room box (inward) and its features (outward)."""
        y_floor = -self.vertex_height
        y_ceil = self.ceiling_height - self.vertex_height
        lo = np.array([self.room_x[0], y_floor, self.room_z[0]])
        hi = np.array([self.room_x[1], y_ceil, self.room_z[1]])
        V, T, is_floor = _box(lo, hi, tile, inward=True, skip=())
        parts = [np.where(is_floor, int(Part.FLOOR), int(Part.WALL)).astype(np.uint8)]
        verts, tris, n = [V], [T], V.shape[0]
        for x0, x1, z0, z1, height in self.room_features:
            top = min(y_floor + height, y_ceil)
            skip = ("y-",) if top < y_ceil else ("y-", "y+")
            FV, FT, _ = _box(np.array([x0, y_floor, z0]), np.array([x1, top, z1]), tile,
                             inward=False, skip=skip)
            verts.append(FV)
            tris.append(FT + n)
            parts.append(np.full(FT.shape[0], int(Part.WALL), dtype=np.uint8))
            n += FV.shape[0]
        return np.concatenate(verts), np.concatenate(tris), np.concatenate(parts)

    def structure_extent(self) -> np.ndarray:
        """``[[x_min, y_min], [x_max, y_max]]`` of the structure's cross-section (m)."""
        y = np.linspace(-0.5 * self.aperture, 0.5 * self.aperture, 2001)
        prof = np.column_stack([self.surface_x(y), y])
        outer = prof - (self.rear_offset + self.rib_depth) * self.surface_normal(y)[:, :2]
        pts = np.concatenate([prof, outer])
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def _check_room(self) -> None:
        (x_min, y_min), (x_max, y_max) = self.structure_extent()
        half_l = 0.5 * self.length
        if y_min <= -self.vertex_height:
            raise InputError("vertex_height", f"the structure reaches y = {y_min:.4f} m, below the "
                             f"floor at y = {-self.vertex_height} m")
        if y_max >= self.ceiling_height - self.vertex_height:
            raise InputError("ceiling_height", f"the structure reaches {y_max + self.vertex_height:.4f} m "
                             "above the floor, above the ceiling")
        if not (self.room_x[0] < x_min and x_max < self.room_x[1]):
            raise InputError("room_x", f"the room {self.room_x} must contain the structure, "
                             f"x from {x_min:.4f} to {x_max:.4f} m")
        if not (self.room_z[0] < -half_l and half_l < self.room_z[1]):
            raise InputError("room_z", f"the room {self.room_z} must contain the shell, z from "
                             f"{-half_l} to {half_l} m")
        for i, (x0, x1, z0, z1, _) in enumerate(self.room_features):
            if not (self.room_x[0] <= x0 and x1 <= self.room_x[1] and self.room_z[0] <= z0
                    and z1 <= self.room_z[1]):
                raise InputError("room_features", f"feature {i} lies outside the room")
            if x0 < x_max and x1 > x_min and z0 < half_l and z1 > -half_l:
                raise InputError("room_features", f"feature {i} intersects the collector")


# ---------------------------------------------------------------------- helpers
def _grid_triangles(idx: np.ndarray, flip: bool, keep: np.ndarray | None = None) -> np.ndarray:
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


def _box(lo: np.ndarray, hi: np.ndarray, tile: float, *, inward: bool, skip=()):
    """A welded axis-aligned box tiled into cells no larger than ``tile``.

    Returns vertices, triangles and a per-triangle flag "on the y− face". Faces named ``"x-"``,
    ``"y+"``… in ``skip`` are left out. Normals point out of the box, or into it if ``inward``."""
    axes = [np.linspace(lo[k], hi[k], max(1, math.ceil((hi[k] - lo[k]) / tile - 1e-9)) + 1)
            for k in range(3)]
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
            tri = _grid_triangles(idx, flip=(outward_is_plus == inward))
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
        raise InputError("resolution", f"spacing {(dy, dz)} m exceeds the shell ({collector.aperture}, "
                         f"{collector.length}) m")
    return dy, dz


def _sorted_floats(values: Any, name: str) -> tuple:
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(name, f"expected a sequence of numbers, got {values!r}") from None
    if not np.isfinite(arr).all():
        raise InputError(name, "contains NaN or inf")
    return tuple(float(v) for v in np.sort(arr))


def _interval(values: Any, name: str) -> tuple:
    try:
        lo, hi = (finite(v, name) for v in values)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(name, f"expected (min, max) in metres, got {values!r}") from None
    if not lo < hi:
        raise InputError(name, f"expected min < max, got {values!r}")
    return (lo, hi)


def _features(values: Any) -> tuple:
    out = []
    try:
        items = list(values)
    except TypeError:
        raise InputError("room_features", f"expected a sequence of boxes, got {values!r}") from None
    for i, item in enumerate(items):
        try:
            x0, x1, z0, z1, height = (float(v) for v in item)
        except (TypeError, ValueError):
            raise InputError("room_features", f"feature {i}: expected (x_min, x_max, z_min, z_max, "
                             f"height), got {item!r}") from None
        if not all(map(math.isfinite, (x0, x1, z0, z1, height))) or not (x0 < x1 and z0 < z1
                                                                            and height > 0):
            raise InputError("room_features", f"feature {i}: need finite x_min < x_max, z_min < z_max, "
                             f"height > 0, got {item!r}")
        out.append((x0, x1, z0, z1, height))
    return tuple(out)
