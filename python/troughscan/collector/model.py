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

The scene mesh (:meth:`Collector.mesh`: the structure from :mod:`.meshing`, the room from
:mod:`.room`) and its part labels (:class:`~troughscan.parts.Part`):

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

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, ClassVar

import numpy as np

from .._validate import finite, points_array, positive
from ..defaults import FILM_THICKNESS_M, FOCAL_LENGTH_M, METAL_THICKNESS_M
from ..errors import InputError
from ..geometry.mesh import TriangleMesh
from . import meshing
from .meshing import DEFAULT_RESOLUTION, MAX_TRIANGLES
from .room import DEFAULT_FEATURES, DEFAULT_ROOM_TILE, check_room, feature_boxes, room_mesh

__all__ = ["Collector", "DEFAULT_RESOLUTION", "DEFAULT_ROOM_TILE", "MAX_TRIANGLES"]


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

    focal_length: float = FOCAL_LENGTH_M
    length: float = 12.0
    aperture: float = 5.77
    rib_z: tuple = (-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0)
    rib_depth: float = 0.25
    rib_thickness: float = 0.010
    film_thickness: float = FILM_THICKNESS_M
    metal_thickness: float = METAL_THICKNESS_M
    vertex_height: float = 3.2
    room_x: tuple = (-9.0, 6.0)
    room_z: tuple = (-10.0, 10.0)
    ceiling_height: float = 8.7
    room_features: tuple = field(default=DEFAULT_FEATURES)

    DEFAULT_RESOLUTION: ClassVar[tuple] = DEFAULT_RESOLUTION

    def __post_init__(self):
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        for name in (
            "focal_length",
            "length",
            "aperture",
            "rib_depth",
            "rib_thickness",
            "metal_thickness",
            "vertex_height",
            "ceiling_height",
        ):
            set_(name, positive(getattr(self, name), name))
        set_("film_thickness", positive(self.film_thickness, "film_thickness", allow_zero=True))
        set_("rib_z", _sorted_floats(self.rib_z, "rib_z"))
        set_("room_x", _interval(self.room_x, "room_x"))
        set_("room_z", _interval(self.room_z, "room_z"))
        set_("room_features", feature_boxes(self.room_features))
        half_l = 0.5 * self.length
        if self.rib_z and (self.rib_z[0] < -half_l or self.rib_z[-1] > half_l):
            raise InputError("rib_z", f"every rib must lie within the shell, [{-half_l}, {half_l}] m; got {self.rib_z}")
        planes = self.rib_planes
        if planes.shape[0] > 1 and np.any(planes[1:, 0] <= planes[:-1, 1]):
            raise InputError("rib_thickness", f"ribs {self.rib_z} of thickness {self.rib_thickness} m overlap or touch")
        if self.rib_thickness >= self.length:
            raise InputError("rib_thickness", f"must be smaller than length ({self.length} m)")
        if self.rear_offset + self.rib_depth >= 2.0 * self.focal_length:
            raise InputError(
                "rib_depth",
                f"rear offset + rib depth must be below the vertex curvature radius 2f = {2 * self.focal_length} m",
            )
        check_room(self)

    # ------------------------------------------------------------------ constructors, I/O
    @classmethod
    def paper_prototype(cls) -> Collector:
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
    def from_dict(cls, data: dict) -> Collector:
        """Inverse of :meth:`to_dict`; missing keys take their defaults, unknown keys are refused."""
        if not isinstance(data, dict):
            raise InputError("data", f"expected a dict, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError("data", f"unknown collector parameters {unknown}")
        kwargs = dict(data)
        try:
            for key in ("rib_z", "room_x", "room_z", "room_features"):
                if key in kwargs and not isinstance(kwargs[key], (list, tuple)):
                    raise InputError(key, f"expected a list, got {type(kwargs[key]).__name__} {kwargs[key]!r}")
            for key in ("rib_z", "room_x", "room_z"):
                if key in kwargs:
                    kwargs[key] = tuple(kwargs[key])
            if "room_features" in kwargs:
                kwargs["room_features"] = tuple(tuple(f) for f in kwargs["room_features"])
            return cls(**kwargs)
        except InputError:
            raise
        except (TypeError, ValueError) as exc:
            raise InputError("data", f"collector parameters of the wrong type ({exc})") from None

    def replace(self, **changes) -> Collector:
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
            raise InputError(
                "points",
                f"surface coordinates need x < 2f = {2 * f} m (foot point not unique beyond the centre of curvature)",
            )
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
        return meshing.resolution_spacing(self, resolution)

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

    def mesh(
        self,
        resolution=None,
        load=None,
        include_room: bool = True,
        include_ribs: bool = True,
        room_tile: float = DEFAULT_ROOM_TILE,
    ) -> TriangleMesh:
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
        V, T, P = meshing.structure(self, resolution, load, include_ribs)
        if include_room:
            RV, RT, RP = room_mesh(self, positive(room_tile, "room_tile"))
            T = np.concatenate([T, RT + V.shape[0]])
            V = np.concatenate([V, RV])
            P = np.concatenate([P, RP])
        return TriangleMesh(V, T, P)

    def structure_extent(self) -> np.ndarray:
        """``[[x_min, y_min], [x_max, y_max]]`` of the structure's cross-section (m)."""
        y = np.linspace(-0.5 * self.aperture, 0.5 * self.aperture, 2001)
        prof = np.column_stack([self.surface_x(y), y])
        outer = prof - (self.rear_offset + self.rib_depth) * self.surface_normal(y)[:, :2]
        pts = np.concatenate([prof, outer])
        return np.stack([pts.min(axis=0), pts.max(axis=0)])


# ---------------------------------------------------------------------- helpers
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
