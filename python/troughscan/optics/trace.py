"""One Monte-Carlo trace of sun rays over a reflective surface to the receiver tube: the Python side
of the Rust tracer (``troughscan._core.trace_intercept``; the physics is described in
``rust/troughscan-core/src/optics/mod.rs``).

Frame: the collector frame (x optical axis toward the focus, y up, z along the collector, origin at
the design vertex); metres and radians. The sun vector points toward the sun:
``s = (cos θ cos τ, cos θ sin τ, sin θ)`` for incidence angle θ (in the x–z plane: cosine and end
loss) and tracking error τ (about z, in the x–y plane).

What counts: ``on_mirror`` rays (those whose line meets the mirror inside the grid) are
``blocked + hits + misses + end_losses + unconverged``; γ = hits / on_mirror. Blocking of incoming
rays by the tube (or its glass envelope) is modelled only when ``shading_diameter`` is given
(SolTrace's usual two-stage trough model does not block either).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import _core
from .._validate import finite, positive
from ..errors import ConvergenceError, InputError
from .sun import Sun

__all__ = ["MirrorOptics", "Receiver", "Tally", "prepare_surface", "sun_vector", "trace"]


def sun_vector(incidence: float = 0.0, tracking_error: float = 0.0) -> np.ndarray:
    """The unit sun vector (toward the sun) for ``incidence`` θ and ``tracking_error`` τ (rad)."""
    th = finite(incidence, "incidence")
    tau = finite(tracking_error, "tracking_error")
    if not abs(th) < math.radians(80):
        raise InputError("incidence", f"must be within ±80° (rad), got {th}")
    if not abs(tau) < 0.2:
        raise InputError("tracking_error", f"must be within ±0.2 rad, got {tau}")
    return np.array([math.cos(th) * math.cos(tau), math.cos(th) * math.sin(tau), math.sin(th)])


@dataclass(frozen=True)
class MirrorOptics:
    """The mirror's optical properties below the surface's resolution, as SolTrace describes them:
    ``reflectivity`` (0–1; scales the energy, not γ), a Gaussian ``slope_error`` σ per axis on the
    normal and a Gaussian ``specularity_error`` σ per axis on the reflected ray (rad)."""

    reflectivity: float = 1.0
    slope_error: float = 0.0
    specularity_error: float = 0.0

    def __post_init__(self):
        rho = finite(self.reflectivity, "reflectivity")
        if not 0.0 <= rho <= 1.0:
            raise InputError("reflectivity", f"must be in [0, 1], got {rho}")
        object.__setattr__(self, "reflectivity", rho)
        for name in ("slope_error", "specularity_error"):
            v = finite(getattr(self, name), name)
            if not 0.0 <= v < 0.05:
                raise InputError(name, f"must be in [0, 0.05) rad, got {v} (did you give mrad? 2 mrad = 2e-3)")
            object.__setattr__(self, name, v)

    def to_dict(self) -> dict:
        return {
            "reflectivity": self.reflectivity,
            "slope_error_mrad": 1e3 * self.slope_error,
            "specularity_error_mrad": 1e3 * self.specularity_error,
        }


@dataclass(frozen=True)
class Receiver:
    """The receiver tube: outer ``diameter`` (m), its axis through ``point`` along ``direction``
    (collector frame; default the design focal line x = f, y = 0), its extent ``length`` =
    ``(s_min, s_max)`` along the axis from ``point`` (m; ``None``: the mirror's z range), and an
    optional ``shading_diameter`` (m) of the cylinder about the axis that shades incoming rays (the
    tube's own diameter, or its glass envelope's; ``None``: no shading)."""

    diameter: float = 0.07
    point: tuple[float, float, float] | None = None
    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    length: tuple[float, float] | None = None
    shading_diameter: float | None = None

    def __post_init__(self):
        d = positive(self.diameter, "receiver_diameter")
        if d >= 1.0:
            raise InputError("receiver_diameter", f"must be below 1 m, got {d} (a length in metres)")
        object.__setattr__(self, "diameter", d)
        if self.shading_diameter is not None:
            object.__setattr__(self, "shading_diameter", positive(self.shading_diameter, "shading_diameter"))
        for name in ("point", "direction"):
            v = getattr(self, name)
            if v is not None:
                a = np.asarray(v, dtype=np.float64)
                if a.shape != (3,) or not np.isfinite(a).all():
                    raise InputError("receiver_axis", f"{name} must be 3 finite numbers, got {v!r}")
                object.__setattr__(self, name, tuple(float(x) for x in a))
        if self.length is not None:
            lo, hi = (float(v) for v in self.length)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InputError("receiver_length", f"expected (s_min, s_max) with s_min < s_max, got {self.length}")
            object.__setattr__(self, "length", (lo, hi))

    def resolved(self, grid) -> tuple[tuple[float, float, float], tuple[float, float]]:
        """The axis point and the length range for ``grid`` (a :class:`DeviationGrid`)."""
        point = self.point if self.point is not None else (grid.focal_length, 0.0, 0.0)
        if self.length is not None:
            return point, self.length
        # The mirror's z range, measured along the axis from the point (the axis runs along z).
        e = np.asarray(self.direction) / np.linalg.norm(self.direction)
        ends = sorted(((grid.z[0] - point[2]) / e[2], (grid.z[-1] - point[2]) / e[2]))
        return point, (float(ends[0]), float(ends[1]))


@dataclass(frozen=True)
class Tally:
    """The counts of one trace (see the module docstring) and its tallies by strip (along z), band
    (across the aperture) and on the tube (``flux``: angle bins over [−π, π) × axial bins over the
    tube's length, 0 rad facing the vertex)."""

    drawn: int
    on_mirror: int
    blocked: int
    hits: int
    misses: int
    end_losses: int
    strip_rays: np.ndarray
    strip_hits: np.ndarray
    band_rays: np.ndarray
    band_hits: np.ndarray
    flux: np.ndarray

    @property
    def gamma(self) -> float:
        """Intercept factor: hits / rays on the mirror."""
        return self.hits / self.on_mirror if self.on_mirror else float("nan")

    @property
    def gamma_se(self) -> float:
        """Binomial Monte-Carlo standard error of :attr:`gamma`."""
        g = self.gamma
        return math.sqrt(max(g * (1 - g), 0.0) / self.on_mirror) if self.on_mirror else float("nan")


def prepare_surface(grid) -> _core.TraceSurface:
    """``grid`` (a :class:`~troughscan.surface.DeviationGrid`) as the tracer's surface, with the
    grid's own cross derivative (one definition of the interpolant)."""
    return _core.TraceSurface(
        grid.y, grid.z, grid.focal_length, grid.deviation, grid.slope_y, grid.slope_z, grid.cross_derivative
    )


def trace(
    grid,
    *,
    sun: Sun,
    receiver: Receiver,
    rays: int,
    seed: int,
    mirror: MirrorOptics | None = None,
    incidence: float = 0.0,
    tracking_error: float = 0.0,
    strips: int = 12,
    bands: int = 10,
    flux_bins: tuple[int, int] = (72, 48),
    surface=None,
) -> Tally:
    """Trace ``rays`` sun rays over ``grid`` to ``receiver`` with the ``mirror``'s slope and
    specularity errors (default none); ``surface``: ``prepare_surface(grid)`` when the caller traces
    the same grid several times. Raises :class:`ConvergenceError` when a
    ray's intersection with the surface did not converge (a surface far from its parabola)."""
    if isinstance(rays, bool) or not isinstance(rays, (int, np.integer)) or not 1 <= rays <= 10**11:
        raise InputError("rays", f"expected an integer from 1 to 1e11, got {rays!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise InputError("seed", f"expected an integer ≥ 0, got {seed!r}")
    mirror = MirrorOptics() if mirror is None else mirror
    if not isinstance(sun, Sun):
        raise InputError("sun", f"expected a troughscan.optics.Sun, got {type(sun).__name__}")
    table = sun.radiance_table()
    point, (s_min, s_max) = receiver.resolved(grid)
    out = _core.trace_intercept(
        surface if surface is not None else prepare_surface(grid),
        sun_vector=list(sun_vector(incidence, tracking_error)),
        sunshape_name="table" if table is not None else sun.shape,
        sunshape_parameter=sun.parameter,
        sunshape_table=None if table is None else (table[0].tolist(), table[1].tolist()),
        slope_error=mirror.slope_error,
        specularity_error=mirror.specularity_error,
        receiver_point=list(point),
        receiver_axis=list(receiver.direction),
        receiver_radius=receiver.diameter / 2,
        receiver_range=(s_min, s_max),
        shading_radius=None if receiver.shading_diameter is None else receiver.shading_diameter / 2,
        rays=int(rays),
        seed=int(seed),
        strips=int(strips),
        bands=int(bands),
        flux_angle_bins=int(flux_bins[0]),
        flux_axial_bins=int(flux_bins[1]),
    )
    if out["unconverged"]:
        raise ConvergenceError(
            f"{out['unconverged']} of {out['on_mirror']} rays found no converged intersection with the surface "
            f"{grid.label!r} (is it a deviation of millimetres from its parabola?)"
        )
    return Tally(**{k: v for k, v in out.items() if k != "unconverged"})
