"""Load cases as composable displacement fields on the collector structure.

Every field maps reference (unloaded) positions ``X`` (N, 3) in the collector frame (x optical axis
toward the focus, y up, z along the length, origin at the reflective vertex; metres) to
displacements ``u(X)`` (N, 3) in metres, given the :class:`~troughscan.collector.Collector`:

    field.displacement(X, collector) -> u

:meth:`Collector.mesh(load=...) <troughscan.collector.Collector.mesh>` adds ``u`` to the structure
vertices (parts REFLECTIVE, REAR, RIB); the room never moves. Fields add up: a :class:`LoadCase`
is the sum of its fields, and ``field_a + field_b`` makes one. Every field and load case saves
itself with ``to_dict()`` and loads with :func:`field_from_dict` / :meth:`LoadCase.from_dict`.

The paper's two load cases (FE reference models) are stood in for by :meth:`LoadCase.gravity` and
:meth:`LoadCase.gravity_torsion`; a real FE result enters as a :class:`NodalDisplacement`.
"""

from __future__ import annotations

import contextvars
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from .._validate import finite, points_array, positive
from ..errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from .model import Collector

_REGISTRY: dict[str, type] = {}


def _register(cls):
    _REGISTRY[cls.__name__] = cls
    return cls


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise InputError(name, f"expected a pair of numbers, got {value!r}") from None
    return finite(a, name), finite(b, name)


class DisplacementField:
    """Base of the load fields: ``displacement(X, collector) -> (N, 3)`` metres."""

    def displacement(self, points, collector: Collector) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def to_dict(self) -> dict:
        """JSON-ready dict with a ``"type"`` key naming the class."""
        d = {"type": type(self).__name__}
        d.update(self._params())
        return d

    def _params(self) -> dict:  # pragma: no cover
        raise NotImplementedError

    def __add__(self, other) -> LoadCase:
        return LoadCase([self]) + other


def field_from_dict(data: dict) -> DisplacementField:
    """Rebuild a displacement field from its :meth:`~DisplacementField.to_dict`."""
    if not isinstance(data, dict) or data.get("type") not in _REGISTRY:
        raise InputError("data", f"expected a dict with 'type' in {sorted(_REGISTRY)}, got {data!r}")
    params = {k: v for k, v in data.items() if k != "type"}
    try:
        return _REGISTRY[data["type"]](**params)
    except TypeError as exc:
        raise InputError("data", f"bad parameters for {data['type']}: {exc}") from None


#: The points a :meth:`LoadCase.displacement` call is evaluating, its collector and their surface
#: coordinates once computed: its fields all ask for the same ones (per thread, for that call only).
_SHARED: contextvars.ContextVar = contextvars.ContextVar("troughscan_load_points", default=None)


def _surface_coordinates(X: np.ndarray, collector) -> tuple:
    """:meth:`Collector.surface_coordinates` of ``X``, computed once for all the fields of the
    :meth:`LoadCase.displacement` call evaluating ``X`` (the same object), else now."""
    shared = _SHARED.get()
    if shared is None or shared[0] is not X or shared[1] is not collector:
        return collector.surface_coordinates(X)
    if shared[2] is None:
        shared[2] = collector.surface_coordinates(X)
    return shared[2]


def _reference(points, collector) -> np.ndarray:
    if collector is None or not hasattr(collector, "surface_coordinates"):
        raise InputError("collector", f"expected a troughscan Collector, got {type(collector).__name__}")
    return points_array(points, "points", allow_empty=True)


@_register
@dataclass(frozen=True)
class Torsion(DisplacementField):
    """Differential twist: one end fixed, rotation growing linearly to the torque end.

    Each point rotates rigidly about the collector's rotation axis — the line parallel to z through
    ``a = (x_a, y_a)`` — by

        φ(z) = angle_rad · clip((z − z_fixed) / (z_torque − z_fixed), 0, 1),

        u = R_z(φ)·(X − a) + a − X        (exact rotation, not linearised; u_z = 0),

    with ``R_z(φ)`` the right-handed rotation about +z (positive φ turns +x toward +y, i.e. the
    optical axis upward). Distances to the axis are preserved.

    Parameters
    ----------
    angle_rad : float
        Rotation of the torque end relative to the fixed end (rad).
    fixed_end_z, torque_end_z : float, optional
        z of the fixed end and of the end where the torque is applied (m). Default: the shell ends
        −L/2 and +L/2 (−6 m and +6 m for the prototype), as in the paper's Fig. 6.
    axis_xy : (float, float), optional
        ``(x_a, y_a)`` of the rotation axis (m). Default
        :attr:`Collector.rotation_axis_xy <troughscan.collector.Collector.rotation_axis_xy>`: through
        the area centroid of the reflective surface (≈ (0.44, 0) m, between vertex and focus).
    """

    angle_rad: float
    fixed_end_z: float | None = None
    torque_end_z: float | None = None
    axis_xy: tuple | None = None

    def __post_init__(self):
        object.__setattr__(self, "angle_rad", finite(self.angle_rad, "angle_rad"))
        for name in ("fixed_end_z", "torque_end_z"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, finite(getattr(self, name), name))
        if self.axis_xy is not None:
            object.__setattr__(self, "axis_xy", _pair(self.axis_xy, "axis_xy"))
        if self.fixed_end_z is not None and self.fixed_end_z == self.torque_end_z:
            raise InputError("torque_end_z", "must differ from fixed_end_z")

    def ends(self, collector: Collector) -> tuple[float, float]:
        """``(z_fixed, z_torque)`` resolved for ``collector`` (m)."""
        z_fixed = -0.5 * collector.length if self.fixed_end_z is None else self.fixed_end_z
        z_torque = 0.5 * collector.length if self.torque_end_z is None else self.torque_end_z
        if z_fixed == z_torque:
            raise InputError("torque_end_z", f"resolves to the fixed end z = {z_fixed} m")
        return z_fixed, z_torque

    def twist(self, z, collector: Collector) -> np.ndarray:
        """Rotation angle φ(z) (rad)."""
        z_fixed, z_torque = self.ends(collector)
        s = (np.asarray(z, dtype=np.float64) - z_fixed) / (z_torque - z_fixed)
        return self.angle_rad * np.clip(s, 0.0, 1.0)

    def displacement(self, points, collector: Collector) -> np.ndarray:
        X = _reference(points, collector)
        xa, ya = collector.rotation_axis_xy if self.axis_xy is None else self.axis_xy
        phi = self.twist(X[:, 2], collector)
        dx, dy = X[:, 0] - xa, X[:, 1] - ya
        c1 = -2.0 * np.sin(0.5 * phi) ** 2  # cos φ − 1 without cancellation
        s = np.sin(phi)
        u = np.zeros_like(X)
        u[:, 0] = c1 * dx - s * dy
        u[:, 1] = s * dx + c1 * dy
        return u

    def _params(self) -> dict:
        return {
            "angle_rad": self.angle_rad,
            "fixed_end_z": self.fixed_end_z,
            "torque_end_z": self.torque_end_z,
            "axis_xy": None if self.axis_xy is None else list(self.axis_xy),
        }


@_register
@dataclass(frozen=True)
class GravitySag(DisplacementField):
    """A smooth stand-in for the gravity deflection: three sags along −y, added.

    With ``ξ = clip((z + L/2)/L, 0, 1)``, ``η = y_s/(W/2)`` and the rib planes
    ``z_0 < … < z_m`` (``Collector.rib_z``), ``y_s`` the surface coordinate of the point
    (:meth:`Collector.surface_coordinates`; ``y_s = y`` on the reflective face):

        u_y = −[ δ_b·(16/5)(ξ − 2ξ³ + ξ⁴)          beam sag of a span simply supported at the ends
               + δ_r·η²                              rim droop of the cantilevered shell edges
               + δ_p·sin²(π (z − z_k)/(z_k+1 − z_k)) ]   panel sag between ribs k, k+1,

    ``u_x = u_z = 0``. The beam term is the elastic line of a uniformly loaded simply supported
    beam, normalised to ``δ_b`` at midspan and zero at ``z = ±L/2``; the panel term is zero on the
    rib planes and outside ``[z_0, z_m]`` (and everywhere with fewer than two ribs). The field
    depends on ``(y_s, z)`` only, so each fibre of the shell along its normal — reflective point,
    rear point, rib below — moves as one and the shell keeps its thickness.

    Parameters
    ----------
    midspan_sag, rim_droop, panel_sag : float
        ``δ_b``, ``δ_r``, ``δ_p`` (m, positive downward). Defaults 3, 2 and 1 mm.
    """

    midspan_sag: float = 0.003
    rim_droop: float = 0.002
    panel_sag: float = 0.001

    def __post_init__(self):
        for name in ("midspan_sag", "rim_droop", "panel_sag"):
            object.__setattr__(self, name, finite(getattr(self, name), name))

    def displacement(self, points, collector: Collector) -> np.ndarray:
        X = _reference(points, collector)
        y, z, _ = _surface_coordinates(X, collector)
        xi = np.clip((z + 0.5 * collector.length) / collector.length, 0.0, 1.0)
        sag = self.midspan_sag * (16.0 / 5.0) * (xi - 2.0 * xi**3 + xi**4)
        sag += self.rim_droop * (y / (0.5 * collector.aperture)) ** 2
        ribs = np.asarray(collector.rib_z, dtype=np.float64)
        if ribs.size >= 2 and self.panel_sag != 0.0:
            k = np.clip(np.searchsorted(ribs, z, side="right") - 1, 0, ribs.size - 2)
            frac = (z - ribs[k]) / (ribs[k + 1] - ribs[k])
            inside = (z >= ribs[0]) & (z <= ribs[-1])
            sag += np.where(inside, self.panel_sag * np.sin(np.pi * frac) ** 2, 0.0)
        u = np.zeros_like(X)
        u[:, 1] = -sag
        return u

    def _params(self) -> dict:
        return {"midspan_sag": self.midspan_sag, "rim_droop": self.rim_droop, "panel_sag": self.panel_sag}


@_register
@dataclass(frozen=True)
class FocalLengthChange(DisplacementField):
    """Change of focal length from the design ``f0`` to ``f(z)``, which may vary along z.

        u_x = (y_s²/4)·(1/f(z) − 1/f0),    u_y = u_z = 0,

    with ``y_s`` the surface coordinate of the point (:meth:`Collector.surface_coordinates`;
    ``y_s = y`` on the reflective face), so a point of the reflective face ``x = y²/(4 f0)`` moves
    exactly onto ``x = y²/(4 f(z))``. The rear face and the ribs move with the reflective point on
    their normal; the normal itself turns by ``Δθ ≈ y·Δf/(2f²)`` (≤ 5 mrad for a 10 mm change), so
    the rear face stays ``film + metal`` behind the new reflective face to within ``t·Δθ²/2``
    (< 0.1 µm for the prototype and a 10 mm change).

    Parameters
    ----------
    focal_length : float, callable or sequence of (z, f)
        The new focal length (m): a constant; a function ``f(z)`` of an array of z (m) returning an
        array of focal lengths; or knots ``[(z_0, f_0), (z_1, f_1), …]`` with increasing z,
        interpolated linearly and held constant beyond the end knots. A callable cannot be saved
        with :meth:`to_dict`.
    """

    focal_length: Any

    def __post_init__(self):
        f = self.focal_length
        if callable(f):
            return
        if np.ndim(f) == 0:
            object.__setattr__(self, "focal_length", positive(f, "focal_length"))
            return
        try:
            knots = np.asarray(f, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("focal_length", f"expected a number, a callable or (z, f) knots, got {f!r}") from None
        if knots.ndim != 2 or knots.shape[1] != 2 or knots.shape[0] < 1:
            raise InputError("focal_length", f"knots must have shape (K, 2), got {knots.shape}")
        if not np.isfinite(knots).all() or np.any(knots[:, 1] <= 0):
            raise InputError("focal_length", "knots need finite z and focal lengths > 0")
        if np.any(np.diff(knots[:, 0]) <= 0):
            raise InputError("focal_length", "knot z values must be strictly increasing")
        object.__setattr__(self, "focal_length", tuple((float(a), float(b)) for a, b in knots))

    def focal_length_at(self, z) -> np.ndarray:
        """``f(z)`` (m) for an array of z (m)."""
        z = np.asarray(z, dtype=np.float64)
        f = self.focal_length
        if callable(f):
            out = np.broadcast_to(np.asarray(f(z), dtype=np.float64), z.shape)
            if not np.isfinite(out).all() or np.any(out <= 0):
                raise InputError("focal_length", "the callable returned non-finite or non-positive values")
            return out
        if isinstance(f, float):
            return np.full(z.shape, f)
        knots = np.asarray(f)
        return np.interp(z, knots[:, 0], knots[:, 1])

    def displacement(self, points, collector: Collector) -> np.ndarray:
        X = _reference(points, collector)
        y_s, z, _ = _surface_coordinates(X, collector)
        fz = self.focal_length_at(z)
        u = np.zeros_like(X)
        u[:, 0] = 0.25 * y_s**2 * (1.0 / fz - 1.0 / collector.focal_length)
        return u

    def _params(self) -> dict:
        if callable(self.focal_length):
            raise InputError("focal_length", "a callable focal length cannot be saved; use knots")
        f = self.focal_length
        return {"focal_length": f if isinstance(f, float) else [list(k) for k in f]}


@_register
@dataclass(frozen=True)
class Dent(DisplacementField):
    """A local dent: a smooth bump of the shell along its normal.

        u = amplitude · g(d) · n(y_s),    g(d) = ½(1 + cos(π d / radius)) for d < radius, else 0,

    with ``(y_s, z)`` the surface coordinates of the point (its foot point on the reflective
    surface, :meth:`Collector.surface_coordinates`), ``n`` the reflective normal toward the focus,
    and ``d`` the geodesic distance on the surface from the centre,
    ``d = √((σ(y_s) − σ(y_c))² + (z − z_c)²)``, ``σ`` the arc length from the vertex
    (:meth:`Collector.arc_length`). Points with the same surface coordinates (a reflective vertex,
    the rear vertex behind it, the rib below) move by the same vector, so the shell keeps its
    thickness. The centre moves by exactly ``amplitude``; ``g`` and its slope vanish at ``radius``.

    Parameters
    ----------
    amplitude : float
        Displacement of the centre along n (m); negative pushes away from the focus, toward the
        scanners (the paper's real dents read −5…−10 mm).
    center_yz : (float, float)
        ``(y_c, z_c)`` of the centre on the reflective surface (m).
    radius : float
        Geodesic radius of the dent (m), > 0.
    """

    amplitude: float
    center_yz: tuple
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "amplitude", finite(self.amplitude, "amplitude"))
        object.__setattr__(self, "center_yz", _pair(self.center_yz, "center_yz"))
        object.__setattr__(self, "radius", positive(self.radius, "radius"))

    def profile(self, d) -> np.ndarray:
        """``g(d)``: 1 at the centre, 0 from ``radius`` on."""
        d = np.asarray(d, dtype=np.float64)
        return np.where(d < self.radius, 0.5 * (1.0 + np.cos(np.pi * np.minimum(d / self.radius, 1.0))), 0.0)

    def displacement(self, points, collector: Collector) -> np.ndarray:
        X = _reference(points, collector)
        y_s, z, _ = _surface_coordinates(X, collector)
        y_c, z_c = self.center_yz
        d = np.hypot(collector.arc_length(y_s) - collector.arc_length(y_c), z - z_c)
        return (self.amplitude * self.profile(d))[:, None] * collector.surface_normal(y_s)

    def _params(self) -> dict:
        return {"amplitude": self.amplitude, "center_yz": list(self.center_yz), "radius": self.radius}


@_register
@dataclass(frozen=True, eq=False, init=False)
class NodalDisplacement(DisplacementField):
    """An arbitrary displacement per structure vertex (e.g. finite-element results).

        u_i = displacement[i]

    It applies only to point sets of exactly the same length, in the same order: the structure
    vertices of :meth:`Collector.mesh` at the same resolution, i.e. the rows of
    ``collector.mesh(resolution, include_room=False).vertices``.

    Parameters
    ----------
    displacement : (N, 3) array_like
        Displacements (m), finite. ``to_dict`` writes them as nested lists (large).
    """

    displacement_array: np.ndarray

    def __init__(self, displacement):
        object.__setattr__(self, "displacement_array", points_array(displacement, "displacement"))

    def displacement(self, points, collector: Collector) -> np.ndarray:
        X = _reference(points, collector)
        n = self.displacement_array.shape[0]
        if X.shape[0] != n:
            raise InputError(
                "displacement",
                f"has {n} rows but the mesh has {X.shape[0]} structure "
                "vertices: it applies only to a mesh of the same resolution",
            )
        return self.displacement_array.copy()

    def _params(self) -> dict:
        return {"displacement": self.displacement_array.tolist()}


@dataclass(frozen=True)
class LoadCase(DisplacementField):
    """A load case: the sum of its displacement fields, ``u = Σ_k u_k(X)``.

    Parameters
    ----------
    fields : sequence of DisplacementField
        The fields to add (an empty sequence is the unloaded shape).
    name : str
        A label for reports and files, e.g. ``"gravity"``.
    """

    fields: tuple = ()
    name: str = "custom"

    GRAVITY_TORSION_ANGLE_RAD: ClassVar[float] = 0.003

    def __post_init__(self):
        items = tuple(self.fields)
        for i, f in enumerate(items):
            if not isinstance(f, DisplacementField):
                raise InputError("fields", f"item {i} is a {type(f).__name__}, not a displacement field")
        if not isinstance(self.name, str):
            raise InputError("name", f"expected a string, got {self.name!r}")
        object.__setattr__(self, "fields", items)

    @classmethod
    def gravity(cls) -> LoadCase:
        """The paper's first case, gravity only: :class:`GravitySag` with its defaults
        (3 mm beam sag at midspan, 2 mm rim droop, 1 mm panel sag)."""
        return cls([GravitySag()], name="gravity")

    @classmethod
    def gravity_torsion(cls, angle_rad: float = GRAVITY_TORSION_ANGLE_RAD) -> LoadCase:
        """The paper's second case: gravity plus a twist, z = −L/2 fixed and the torque applied
        at z = +L/2, rotating that end by ``angle_rad`` (default 3 mrad: ≈ 8 mm at the rims)."""
        return cls([GravitySag(), Torsion(angle_rad)], name="gravity_torsion")

    def displacement(self, points, collector: Collector) -> np.ndarray:
        X = _reference(points, collector)
        u = np.zeros_like(X)
        # (the fields of this call share the points' surface coordinates: one foot-point solve, not one each)
        token = _SHARED.set([X, collector, None])
        try:
            for f in self.fields:
                u += f.displacement(X, collector)
        finally:
            _SHARED.reset(token)
        return u

    def __add__(self, other) -> LoadCase:
        if isinstance(other, LoadCase):
            return LoadCase(self.fields + other.fields, name=self.name)
        if isinstance(other, DisplacementField):
            return LoadCase(self.fields + (other,), name=self.name)
        return NotImplemented

    def to_dict(self) -> dict:
        return {"name": self.name, "fields": [f.to_dict() for f in self.fields]}

    @classmethod
    def from_dict(cls, data: dict) -> LoadCase:
        """Inverse of :meth:`to_dict`."""
        if not isinstance(data, dict) or "fields" not in data:
            raise InputError("data", f"expected a dict with 'name' and 'fields', got {data!r}")
        return cls([field_from_dict(f) for f in data["fields"]], name=data.get("name", "custom"))
