"""What the measured shape costs optically: the intercept factor γ of a trough surface by Monte-Carlo
ray trace, with its Monte-Carlo standard error, its measurement uncertainty over posterior samples
of the surface, the same for the design surface (so the loss Δγ = γ_design − γ is explicit), γ per
strip along the collector and per band across the aperture, the flux on the receiver, the focus
deviation FDx map, and the curves γ(tracking error) (acceptance angle) and γ(added slope error).

Frame: the collector frame; metres and radians in code, mm and mrad in :meth:`InterceptResult.to_dict`
(units in the keys). The trace itself: :mod:`troughscan.optics.trace`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..surface.grid import DeviationGrid
from .sun import Sun
from .trace import MirrorOptics, Receiver, Tally, prepare_surface, sun_vector, trace

__all__ = ["Acceptance", "InterceptResult", "acceptance_angles", "focus_deviation", "intercept_factor", "miss_distance"]

#: Tracking errors of the acceptance curve (rad): ±12 mrad in 1 mrad steps.
TRACKING_ERRORS = tuple(1e-3 * k for k in range(-12, 13))
#: Slope errors added (in quadrature, per axis) for the γ(slope error) curve (rad).
ADDED_SLOPE_ERRORS = tuple(1e-3 * k for k in range(0, 7))


@dataclass(frozen=True)
class Acceptance:
    """The acceptance angle: where γ(τ) falls to ``level`` × its peak on each side (rad; NaN when
    the curve does not fall that far), and the half-width ``(plus − minus)/2``."""

    level: float
    minus: float
    plus: float

    @property
    def half_width(self) -> float:
        return 0.5 * (self.plus - self.minus)

    def to_dict(self) -> dict:
        return {
            "level": self.level,
            "minus_mrad": 1e3 * self.minus,
            "plus_mrad": 1e3 * self.plus,
            "half_width_mrad": 1e3 * self.half_width,
        }


def acceptance_angles(tracking_error, gamma, level: float) -> Acceptance:
    """The crossings of ``level`` × max(γ) on both sides of the peak of the curve γ(τ), by linear
    interpolation between the samples (τ increasing, rad)."""
    t = np.asarray(tracking_error, dtype=float)
    g = np.asarray(gamma, dtype=float)
    k = int(np.argmax(g))
    target = level * g[k]

    def crossing(indices):
        prev = k
        for i in indices:
            if g[i] < target:
                w = (g[prev] - target) / (g[prev] - g[i])
                return float(t[prev] + w * (t[i] - t[prev]))
            prev = i
        return float("nan")

    return Acceptance(level, crossing(range(k - 1, -1, -1)), crossing(range(k + 1, len(t))))


def _central_rays(grid: DeviationGrid, receiver: Receiver, s: np.ndarray):
    """The central sun ray (direction −``s``) reflected at each node: node points ``S`` and reflected
    directions ``r`` (ny, nz, 3), the receiver's axis point and unit direction ``e``, and the unit
    direction ``m`` of the sun vector's part across the axis (collector frame)."""
    S, N = grid.points_and_normals()
    point, _ = receiver.resolved(grid)
    e = np.asarray(receiver.direction, dtype=float)
    e /= np.linalg.norm(e)
    m = s - np.dot(s, e) * e
    m /= np.linalg.norm(m)
    v = -s
    r = v - 2 * (N @ v)[..., None] * N
    return S, r, np.asarray(point, dtype=float), e, m


def focus_deviation(grid: DeviationGrid, receiver: Receiver, s: np.ndarray) -> np.ndarray:
    """FDx (m) at the grid's nodes: where the central sun ray (direction −``s``) reflected at each
    node crosses the receiver plane (through the receiver axis, normal to the sun vector's part
    across the axis), measured across the axis from it (for the default axis: the crossing's y, + up).
    (ny, nz)."""
    S, r, point, e, m = _central_rays(grid, receiver, s)
    t = ((point - S) @ m) / (r @ m)
    Q = S + t[..., None] * r
    return (Q - point) @ np.cross(e, m)


def miss_distance(grid: DeviationGrid, receiver: Receiver, s: np.ndarray) -> np.ndarray:
    """How far the central sun ray reflected at each node passes from the receiver axis (m, its
    closest approach across the axis, signed like :func:`focus_deviation`): the quantity that
    decides a hit (|miss| < the tube's radius). Unlike FDx it does not grow for the rim's rays that
    cross the receiver plane at a grazing angle. (ny, nz)."""
    S, r, point, e, m = _central_rays(grid, receiver, s)
    w = S - point
    w = w - (w @ e)[..., None] * e
    rp = r - (r @ e)[..., None] * e
    t = -(w * rp).sum(-1) / (rp * rp).sum(-1)
    closest = w + t[..., None] * rp
    return np.linalg.norm(closest, axis=-1) * np.sign(closest @ np.cross(e, m))


@dataclass(frozen=True)
class InterceptResult:
    """The intercept factor of a surface and what explains it.

    Attributes
    ----------
    gamma, gamma_se : float
        γ of the surface (the mean grid; the mean over the grids when a list was given) and its
        Monte-Carlo standard error.
    gamma_sigma : float or None
        Measurement uncertainty: the standard deviation of γ over the posterior samples (traced with
        the same rays, so their Monte-Carlo noise largely cancels); ``None`` without samples.
    samples_gamma : (k,) float array
        γ of each posterior sample.
    gamma_design, gamma_design_se : float
        γ of the design parabola over the same aperture, with the same rays.
    tally, design_tally : Tally
        The counts of the two traces (rays, hits, misses, end losses, blocked; strips, bands, flux).
    strip_z, band_y : arrays
        Centres of the strips along z and the bands across the aperture (m).
    fdx : (ny, nz) float array
        Focus deviation FDx at the grid's nodes (m), :func:`focus_deviation`.
    miss : (ny, nz) float array
        The central ray's closest approach to the receiver axis at the nodes (m), :func:`miss_distance`.
    tracking_errors, gamma_tracking : arrays
        The acceptance curve γ(τ) (rad); ``acceptance``: its 95 % and 90 % crossings.
    added_slope_errors, gamma_slope : arrays
        γ with a slope error added in quadrature (rad, per axis).
    grid, receiver, sun, mirror : the traced surface and optical system; ``rays``, ``seed``,
        ``tracking_error``, ``incidence`` (rad) as given; ``seconds`` of the main trace.
    """

    gamma: float
    gamma_se: float
    gamma_sigma: float | None
    samples_gamma: np.ndarray
    gamma_design: float
    gamma_design_se: float
    tally: Tally
    design_tally: Tally
    strip_z: np.ndarray
    band_y: np.ndarray
    fdx: np.ndarray
    miss: np.ndarray
    grid: DeviationGrid
    receiver: Receiver
    sun: Sun
    rays: int
    seed: int
    mirror: MirrorOptics
    tracking_error: float
    incidence: float
    seconds: float
    tracking_errors: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gamma_tracking: np.ndarray = field(default_factory=lambda: np.zeros(0))
    acceptance: tuple[Acceptance, ...] = ()
    added_slope_errors: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gamma_slope: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def loss(self) -> float:
        """Δγ = γ_design − γ."""
        return self.gamma_design - self.gamma

    @property
    def loss_se(self) -> float:
        """Standard error of Δγ, bounded above as if the two traces were independent (they share
        their rays, so the true error is smaller)."""
        return math.hypot(self.gamma_se, self.gamma_design_se)

    @property
    def rays_per_second(self) -> float:
        """Rays drawn per second of the main trace."""
        return self.tally.drawn / self.seconds if self.seconds > 0 else float("nan")

    @property
    def strip_gamma(self) -> np.ndarray:
        """γ per strip along z (NaN for a strip without rays)."""
        return _ratio(self.tally.strip_hits, self.tally.strip_rays)

    @property
    def band_gamma(self) -> np.ndarray:
        """γ per band across the aperture."""
        return _ratio(self.tally.band_hits, self.tally.band_rays)

    @property
    def flux_concentration(self) -> np.ndarray:
        """Local concentration on the tube (flux / DNI) by (angle bin, axial bin): each ray on the
        mirror carries the aperture area normal to the sun over the rays (× reflectivity)."""
        t = self.tally
        na, nz = t.flux.shape
        point, (s0, s1) = self.receiver.resolved(self.grid)
        width = float(self.grid.y[-1] - self.grid.y[0])
        length = float(self.grid.z[-1] - self.grid.z[0])
        area = width * length * math.cos(self.incidence)
        bin_area = (self.receiver.diameter / 2) * (2 * math.pi / na) * ((s1 - s0) / nz)
        return t.flux * (self.mirror.reflectivity * area / max(t.on_mirror, 1) / bin_area)

    def to_dict(self) -> dict:
        """JSON-able summary (units in the keys)."""
        t = self.tally
        out = {
            "intercept_factor": self.gamma,
            "intercept_factor_se": self.gamma_se,
            "intercept_factor_sigma": self.gamma_sigma,
            "intercept_factor_samples": [float(g) for g in self.samples_gamma],
            "intercept_factor_design": self.gamma_design,
            "intercept_factor_design_se": self.gamma_design_se,
            "intercept_factor_loss": self.loss,
            "intercept_factor_loss_se": self.loss_se,
            "energy_on_receiver_fraction": self.mirror.reflectivity * self.gamma,
            "rays": int(t.on_mirror),
            "rays_drawn": int(t.drawn),
            "hits": int(t.hits),
            "misses": int(t.misses),
            "end_losses": int(t.end_losses),
            "blocked": int(t.blocked),
            "rays_per_second": self.rays_per_second,
            "seed": self.seed,
            "surface": self.grid.label,
            "sun": self.sun.to_dict(),
            "receiver": {
                "diameter_mm": 1e3 * self.receiver.diameter,
                "axis_point_m": list(self.receiver.resolved(self.grid)[0]),
                "axis_direction": list(self.receiver.direction),
                "length_m": list(self.receiver.resolved(self.grid)[1]),
                "shading_diameter_mm": None
                if self.receiver.shading_diameter is None
                else 1e3 * self.receiver.shading_diameter,
            },
            "slope_error_mrad": 1e3 * self.mirror.slope_error,
            "specularity_error_mrad": 1e3 * self.mirror.specularity_error,
            "reflectivity": self.mirror.reflectivity,
            "tracking_error_mrad": 1e3 * self.tracking_error,
            "incidence_deg": math.degrees(self.incidence),
            "strips": [
                {"z_m": float(z), "rays": int(n), "intercept_factor": _float(g)}
                for z, n, g in zip(self.strip_z, t.strip_rays, self.strip_gamma)
            ],
            "bands": [
                {"y_m": float(y), "rays": int(n), "intercept_factor": _float(g)}
                for y, n, g in zip(self.band_y, t.band_rays, self.band_gamma)
            ],
            "fdx_rms_mm": float(1e3 * np.sqrt(np.mean(self.fdx**2))),
            "fdx_max_abs_mm": float(1e3 * np.abs(self.fdx).max()),
            "miss_distance_rms_mm": float(1e3 * np.sqrt(np.mean(self.miss**2))),
            "miss_distance_max_abs_mm": float(1e3 * np.abs(self.miss).max()),
            "acceptance": {f"{round(100 * a.level)}%": a.to_dict() for a in self.acceptance},
            "tracking_curve": [
                {"tracking_error_mrad": 1e3 * float(a), "intercept_factor": float(g)}
                for a, g in zip(self.tracking_errors, self.gamma_tracking)
            ],
            "slope_error_curve": [
                {"added_slope_error_mrad": 1e3 * float(a), "intercept_factor": float(g)}
                for a, g in zip(self.added_slope_errors, self.gamma_slope)
            ],
        }
        return out


def _ratio(num, den) -> np.ndarray:
    den = np.asarray(den, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, np.asarray(num, dtype=float) / np.where(den > 0, den, 1), np.nan)


def _float(v) -> float | None:
    return None if not np.isfinite(v) else float(v)


def _design_of(grid: DeviationGrid) -> DeviationGrid:
    zero = np.zeros_like(grid.deviation)
    return DeviationGrid(grid.y, grid.z, zero, zero, zero, grid.focal_length, "design")


def _grids(surface, samples, seed: int, spacing):
    """(the grid to report, the posterior sample grids) of ``surface``."""
    if isinstance(surface, DeviationGrid):
        if samples:
            raise InputError("samples", "a single DeviationGrid has no posterior samples; pass a surface model")
        return surface, []
    if isinstance(surface, (list, tuple)):
        if not surface or not all(isinstance(g, DeviationGrid) for g in surface):
            raise InputError("surface", "expected a non-empty list of DeviationGrid")
        return surface[0], list(surface[1:])
    if hasattr(surface, "grid") and hasattr(surface, "sample_grids"):
        kw = {} if spacing is None else {"spacing": spacing}
        mean = surface.grid(**kw)
        n = 16 if samples is None else int(samples)
        return mean, list(surface.sample_grids(n, seed=seed, **kw)) if n > 0 else []
    raise InputError(
        "surface", f"expected a DeviationGrid, a list of them or a surface model, got {type(surface).__name__}"
    )


def _check_design_reuse(earlier, grid: DeviationGrid, **inputs) -> None:
    """Raise :class:`InputError` (argument ``design_from``) unless ``earlier``'s design trace is the one
    this call would make: same design grid (nodes ``y``, ``z`` and focal length of ``grid``) and same
    trace ``inputs`` (rays, seed, sun, receiver, mirror, tracking error, incidence, tally bins)."""
    if not isinstance(earlier, InterceptResult):
        raise InputError("design_from", f"expected an InterceptResult, got {type(earlier).__name__}")
    t = earlier.design_tally
    had = {
        "rays": earlier.rays,
        "seed": earlier.seed,
        "sun": earlier.sun,
        "receiver": earlier.receiver,
        "mirror": earlier.mirror,
        "tracking_error": earlier.tracking_error,
        "incidence": earlier.incidence,
        "strips": len(t.strip_rays),
        "bands": len(t.band_rays),
        "flux_bins": tuple(t.flux.shape),
    }
    for name, value in had.items():
        now = tuple(inputs[name]) if name == "flux_bins" else inputs[name]
        if value != now:
            raise InputError("design_from", f"its design was traced with {name} = {value!r}, this call has {now!r}")
    g = earlier.grid
    if g.focal_length != grid.focal_length:
        raise InputError(
            "design_from", f"its design has focal length {g.focal_length} m, this surface's {grid.focal_length} m"
        )
    for axis in ("y", "z"):
        if not np.array_equal(getattr(g, axis), getattr(grid, axis)):
            raise InputError("design_from", f"its design was traced on other {axis} nodes than this surface's")


class _TraceCount:
    """Counts the traces of one :func:`intercept_factor` call for its ``progress`` callback."""

    def __init__(self, total: int, progress: Callable[[int, int], None] | None):
        self.total, self.n, self.progress = total, 0, progress

    def done(self, tally):
        """Count one finished trace; returns its tally."""
        self.n += 1
        if self.progress is not None:
            self.progress(self.n, self.total)
        return tally


def intercept_factor(
    surface,
    receiver_diameter: float = 0.07,
    sun: Sun | None = None,
    rays: int = 1_000_000,
    seed: int = 0,
    *,
    slope_error: float = 0.0,
    tracking_error: float = 0.0,
    incidence: float = 0.0,
    reflectivity: float = 1.0,
    specularity_error: float = 0.0,
    samples: int | None = None,
    spacing: float | None = None,
    receiver: Receiver | None = None,
    strips: int = 12,
    bands: int = 10,
    flux_bins: tuple[int, int] = (72, 48),
    curves: bool = True,
    curve_rays: int | None = None,
    tracking_errors=TRACKING_ERRORS,
    added_slope_errors=ADDED_SLOPE_ERRORS,
    progress: Callable[[int, int], None] | None = None,
    design_from: InterceptResult | None = None,
) -> InterceptResult:
    """The intercept factor of ``surface`` by Monte-Carlo ray trace.

    Parameters
    ----------
    surface : DeviationGrid, list of DeviationGrid, or a surface model
        The reflective surface (collector frame). A list: posterior samples (γ is their mean). A
        surface model (``.grid(spacing)``, ``.sample_grids(n, seed=, spacing=)``): γ of its mean
        grid and the measurement σ over ``samples`` posterior samples (default 16).
    receiver_diameter : float
        Outer diameter of the tube (m), on the design focal line unless ``receiver`` says otherwise
        (``receiver`` wins when given).
    sun : Sun
        Sunshape (default :meth:`Sun.pillbox`, 4.65 mrad).
    rays, seed : int
        Rays drawn for the main trace (and the design's, the same rays), and the seed.
    slope_error : float
        Residual slope error σ per axis below the surface's resolution (rad), as SolTrace.
    tracking_error, incidence : float
        τ about the collector axis and θ along it (rad).
    reflectivity, specularity_error : float
        Mirror reflectivity (0–1: scales the energy on the receiver, not γ) and specularity error σ
        per axis on the reflected ray (rad); with ``slope_error`` a :class:`MirrorOptics`.
    samples, spacing : int, float
        Posterior samples to trace (surface models) and the grid spacing asked of the model (m).
    strips, bands, flux_bins : int, int, (int, int)
        Tally bins along z, across the aperture, and on the tube (angle, axial).
    curves : bool
        Also trace γ(tracking error) over ``tracking_errors`` and γ(added slope error) over
        ``added_slope_errors`` (rad), each point with ``curve_rays`` rays (default rays/10, ≥ 1e5).
    progress : callable, optional
        Called as ``progress(done, total)`` after each trace (the main one, the design's, each
        posterior sample's and each curve point's), e.g. :func:`troughscan.progress.progress_bar`'s
        callback; silent by default.
    design_from : InterceptResult, optional
        An earlier result whose design trace this call reuses instead of tracing the design parabola
        again (the same γ_design and tally, bit for bit; one trace fewer for ``progress``). The design
        trace depends only on the grid's nodes ``y``, ``z`` (m) and focal length, the rays, seed, sun,
        receiver, mirror, tracking error, incidence and tally bins, so every one of them must equal
        this call's: an :class:`~troughscan.errors.InputError` names the first that does not (e.g. the
        measured surface's result, given when tracing the planted surface on the same nodes).
    """
    sun = Sun.pillbox() if sun is None else sun
    if not isinstance(sun, Sun):
        raise InputError("sun", f"expected a troughscan.optics.Sun, got {type(sun).__name__}")
    receiver = Receiver(diameter=receiver_diameter) if receiver is None else receiver
    if not isinstance(receiver, Receiver):
        raise InputError("receiver", f"expected a troughscan.optics.Receiver, got {type(receiver).__name__}")
    mirror = MirrorOptics(reflectivity, slope_error, specularity_error)
    s = sun_vector(incidence, tracking_error)
    grid, sample_grids = _grids(surface, samples, seed, spacing)
    common = dict(
        sun=sun,
        receiver=receiver,
        seed=seed,
        mirror=mirror,
        incidence=incidence,
        strips=strips,
        bands=bands,
        flux_bins=flux_bins,
    )
    if design_from is not None:
        _check_design_reuse(
            design_from,
            grid,
            rays=rays,
            tracking_error=float(tracking_error),
            strips=strips,
            bands=bands,
            flux_bins=flux_bins,
            **{k: common[k] for k in ("sun", "receiver", "seed", "mirror", "incidence")},
        )
    n_curve = len(tracking_errors) + len(added_slope_errors) if curves else 0
    traces = _TraceCount((1 if design_from is not None else 2) + len(sample_grids) + n_curve, progress)
    prepared = prepare_surface(grid)
    start = time.perf_counter()
    main = traces.done(trace(grid, rays=rays, tracking_error=tracking_error, surface=prepared, **common))
    seconds = time.perf_counter() - start
    if design_from is not None:
        design_tally = design_from.design_tally
    else:
        design = _design_of(grid)
        design_tally = traces.done(
            trace(design, rays=rays, tracking_error=tracking_error, surface=prepare_surface(design), **common)
        )
    sample_gamma = np.array(
        [traces.done(trace(g, rays=rays, tracking_error=tracking_error, **common)).gamma for g in sample_grids],
        dtype=float,
    )
    gamma, gamma_se = main.gamma, main.gamma_se
    sigma = None
    if isinstance(surface, (list, tuple)):
        # The grids are all posterior samples: γ is their mean. They share their rays, so the
        # Monte-Carlo error of the mean is not reduced by their number: one trace's error stays.
        sample_gamma = np.concatenate([[main.gamma], sample_gamma])
        gamma = float(sample_gamma.mean())
    if len(sample_gamma) >= 2:
        sigma = float(sample_gamma.std(ddof=1))
    dz = (grid.z[-1] - grid.z[0]) / strips
    dy = (grid.y[-1] - grid.y[0]) / bands
    extra = {}
    if curves:
        n = max(100_000, rays // 10) if curve_rays is None else curve_rays
        taus = np.asarray(tracking_errors, dtype=float)
        g_tau = np.array(
            [traces.done(trace(grid, rays=n, tracking_error=t, surface=prepared, **common)).gamma for t in taus],
            dtype=float,
        )
        added = np.asarray(added_slope_errors, dtype=float)
        g_slope = np.array(
            [
                traces.done(
                    trace(
                        grid,
                        rays=n,
                        tracking_error=tracking_error,
                        surface=prepared,
                        **{
                            **common,
                            "mirror": MirrorOptics(
                                reflectivity, math.hypot(mirror.slope_error, a), mirror.specularity_error
                            ),
                        },
                    )
                ).gamma
                for a in added
            ],
            dtype=float,
        )
        extra = dict(
            tracking_errors=taus,
            gamma_tracking=g_tau,
            acceptance=(acceptance_angles(taus, g_tau, 0.95), acceptance_angles(taus, g_tau, 0.90)),
            added_slope_errors=added,
            gamma_slope=g_slope,
        )
    return InterceptResult(
        gamma=gamma,
        gamma_se=gamma_se,
        gamma_sigma=sigma,
        samples_gamma=sample_gamma,
        gamma_design=design_tally.gamma,
        gamma_design_se=design_tally.gamma_se,
        tally=main,
        design_tally=design_tally,
        strip_z=grid.z[0] + dz * (np.arange(strips) + 0.5),
        band_y=grid.y[0] + dy * (np.arange(bands) + 0.5),
        fdx=focus_deviation(grid, receiver, s),
        miss=miss_distance(grid, receiver, s),
        grid=grid,
        receiver=receiver,
        sun=sun,
        rays=rays,
        seed=seed,
        mirror=mirror,
        tracking_error=float(tracking_error),
        incidence=float(incidence),
        seconds=seconds,
        **extra,
    )
