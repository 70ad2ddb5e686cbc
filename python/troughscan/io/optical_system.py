"""The optical system an export describes beside the mirror: sun (shape and direction), receiver
tube, mirror optics and the trace settings — one description both exports (SolTrace,
:mod:`.soltrace`; Tonatiuh++, :mod:`.tonatiuh`) write, so the two tools trace the same system.

Frame and units: the collector frame (DOMAIN.md: x optical axis toward the focus, y across the
aperture, z along the collector), metres and radians. Conventions (SolTrace's, so that a SolTrace
trace of the export is the reference it is compared with):

- **Sun direction.** ``sun_direction()`` is the unit vector *toward* the sun: the design sun is +x;
  the incidence angle θ turns it in the x–z plane (toward +z, the plane of the cosine and end
  losses), the tracking error τ then about z (toward +y):
  ``s = (cos θ cos τ, cos θ sin τ, sin θ)``.
- **Sunshapes.** ``pillbox``: uniform radiance within the half-angle (default 4.65 mrad).
  ``gaussian``: the angle from the sun's centre has independent Gaussian components of σ
  *per axis* (radial RMS √2 σ), as SolTrace samples its ``g`` sun. ``buie``: Buie et al. (2003)
  radiance profile with circumsolar ratio χ (:func:`buie_radiance`), which neither tool has
  built in: it is written as a table of relative radiance against angle.
- **Slope error.** Gaussian, σ per axis, applied to the surface normal (the reflected ray
  deviates by about 2σ per axis), as SolTrace applies ``RMSSlope`` with distribution ``g``;
  ``specularity_error`` (σ per axis) is applied to the reflected ray.
- **Receiver.** A tube of outer diameter ``receiver_diameter`` whose axis is parallel to z at
  ``receiver_position = (x, y)`` (default the design focal line ``(f, 0)``), of length
  ``receiver_length`` (default the mirror's length) centred on the mirror; a perfect absorber.
  No glass envelope; the tube does not shade the mirror (rays reach the mirror first).
- **γ** (intercept factor) is the fraction of rays reflected by the mirror that hit the tube;
  ``reflectivity`` removes rays at the mirror before that count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import finite, positive
from ..errors import InputError

__all__ = ["SUNSHAPES", "OpticalSystem", "buie_energy_csr", "buie_radiance", "buie_table"]

#: Sunshapes both exports can describe.
SUNSHAPES = ("pillbox", "gaussian", "buie")

#: Buie's solar disc edge (rad); beyond it the circumsolar aureole.
BUIE_DISC_RADIUS = 4.65e-3
#: Where the Buie tables stop (rad): the aureole beyond carries < 0.1 % of the energy for χ ≤ 0.4.
BUIE_MAX_ANGLE = 43.6e-3


def _buie_phi(t_mrad: np.ndarray, chi: float) -> np.ndarray:
    """Buie's profile at angles in mrad for the model parameter χ (not yet the CSR)."""
    kappa = 0.9 * np.log(13.5 * chi) * chi**-0.3
    gamma = 2.2 * np.log(0.52 * chi) * chi**0.43 - 0.1
    disc = np.cos(0.326 * t_mrad) / np.cos(0.308 * t_mrad)
    # The aureole's power law is only used beyond the disc; where it is not, it may overflow.
    with np.errstate(over="ignore", divide="ignore"):
        aureole = np.exp(kappa) * np.power(np.maximum(t_mrad, BUIE_DISC_RADIUS * 1e3), gamma)
    out = np.where(t_mrad <= BUIE_DISC_RADIUS * 1e3 * (1 + 1e-12), disc, aureole)  # the disc's edge: disc
    return np.where(t_mrad <= BUIE_MAX_ANGLE * 1e3 * (1 + 1e-12), out, 0.0)  # the table's last angle included


def buie_energy_csr(csr: float) -> float:
    """The share of the sun's energy in the aureole of Buie's profile with parameter ``csr``
    (small-angle solid angle θ dθ; Gauss–Legendre on the disc and on the aureole). Buie's χ is
    called the CSR but is not exactly that share (χ 0.1 → 0.100, χ 0.02 → 0.0058): troughscan's
    tracer and SolTrace use χ, Tonatiuh++'s ``SunBuie`` takes the share (and maps it back to χ)."""
    chi = _check_csr(csr)
    x, w = np.polynomial.legendre.leggauss(200)

    def integral(a, b):
        t = 0.5 * (b - a) * x + 0.5 * (a + b)
        return 0.5 * (b - a) * float(np.sum(w * _buie_phi(t, chi) * t))

    disc = integral(0.0, BUIE_DISC_RADIUS * 1e3)
    aureole = integral(BUIE_DISC_RADIUS * 1e3, BUIE_MAX_ANGLE * 1e3)
    return aureole / (disc + aureole)


def _check_csr(csr) -> float:
    c = finite(csr, "csr")
    if not 0.0 < c < 1.0:
        raise InputError("csr", f"the circumsolar ratio must be in (0, 1), got {csr!r}")
    return c


def buie_radiance(theta, csr: float) -> np.ndarray:
    """Buie et al. (2003) sunshape: radiance relative to the sun's centre at angles ``theta``
    (rad) from the centre, circumsolar ratio ``csr`` (Buie's χ, as troughscan's tracer and SolTrace
    take it; see :func:`buie_energy_csr`).

    ``φ(θ) = cos(0.326 θ)/cos(0.308 θ)`` on the disc (θ ≤ 4.65 mrad, θ in mrad) and
    ``e^κ θ^γ`` in the aureole, ``κ = 0.9 ln(13.5 χ) χ^−0.3``,
    ``γ = 2.2 ln(0.52 χ) χ^0.43 − 0.1``; zero beyond 43.6 mrad.
    """
    return _buie_phi(np.asarray(theta, dtype=np.float64) * 1e3, _check_csr(csr))


def buie_table(csr: float) -> tuple[np.ndarray, np.ndarray]:
    """``(angle rad, relative radiance)`` of the Buie sunshape as both exports write it: 0.15 mrad
    steps on the disc, a point just past its edge (the step to the aureole), then 40 logarithmic
    steps to 43.6 mrad (linear interpolation between them is within 0.5 % of the power law)."""
    disc = np.linspace(0.0, BUIE_DISC_RADIUS, 32)
    aureole = np.geomspace(BUIE_DISC_RADIUS * (1 + 1e-4), BUIE_MAX_ANGLE, 41)
    theta = np.concatenate([disc, aureole])
    return theta, buie_radiance(theta, csr)


def _count(value, name: str, *, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(name, f"expected an integer, got {value!r}")
    if int(value) < minimum:
        raise InputError(name, f"must be ≥ {minimum}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class OpticalSystem:
    """Sun, receiver, optics and trace settings of an exported trough (collector frame, m, rad).

    Attributes
    ----------
    sun : {"pillbox", "gaussian", "buie"} or troughscan.optics.Sun
        Sunshape (see the module docstring); a :class:`troughscan.optics.Sun` sets the shape and its
        parameter (half-angle, σ or CSR) at once.
    sun_half_angle : float
        Pillbox half-angle (rad).
    sun_sigma : float
        Gaussian sun σ per axis (rad); the default is the pillbox's per-axis RMS (4.65/2 mrad).
    csr : float
        Buie circumsolar ratio χ (0 < χ < 1).
    incidence, tracking_error : float
        Sun direction: incidence angle θ and tracking error τ (rad), see :meth:`sun_direction`.
    receiver_diameter : float
        Outer diameter of the receiver tube (m).
    receiver_position : (float, float) or None
        ``(x, y)`` of the tube's axis (m); None: the design focal line ``(f, 0)``.
    receiver_length : float or None
        Length of the tube (m), centred on the mirror; None: the mirror's length.
    reflectivity : float
        Mirror reflectivity (0..1].
    slope_error, specularity_error : float
        Residual Gaussian slope error on the normal and specularity error on the reflected ray,
        σ per axis (rad); zero by default (the exported surface carries the measured slopes).
    rays : int
        Ray count: SolTrace's number of ray intersections on the mirror, Tonatiuh's rays.
    seed : int
        Random seed written for the trace (0 ≤ seed < 2³¹).
    """

    sun: str = "pillbox"
    sun_half_angle: float = 4.65e-3
    sun_sigma: float = 2.325e-3
    csr: float = 0.1
    incidence: float = 0.0
    tracking_error: float = 0.0
    receiver_diameter: float = 0.07
    receiver_position: tuple[float, float] | None = None
    receiver_length: float | None = None
    reflectivity: float = 1.0
    slope_error: float = 0.0
    specularity_error: float = 0.0
    rays: int = 1_000_000
    seed: int = 1

    def __post_init__(self):
        if not isinstance(self.sun, str) and hasattr(self.sun, "shape") and hasattr(self.sun, "parameter"):
            # a troughscan.optics.Sun: its shape and parameter
            shape, value = self.sun.shape, self.sun.parameter
            key = {"pillbox": "sun_half_angle", "gaussian": "sun_sigma", "buie": "csr"}.get(shape)
            if key is None:
                raise InputError("sun", f"unknown sunshape {shape!r}")
            object.__setattr__(self, "sun", shape)
            object.__setattr__(self, key, value)
        if self.sun not in SUNSHAPES:
            raise InputError("sun", f"expected one of {', '.join(SUNSHAPES)}, got {self.sun!r}")
        half = positive(self.sun_half_angle, "sun_half_angle")
        sigma = positive(self.sun_sigma, "sun_sigma")
        for value, name in ((half, "sun_half_angle"), (sigma, "sun_sigma")):
            if value > 0.05:
                raise InputError(name, f"{value!r} rad is beyond any sun (did you give mrad? 4.65 mrad = 4.65e-3)")
        if self.sun == "buie":
            object.__setattr__(self, "csr", _check_csr(self.csr))
        for name in ("incidence", "tracking_error"):
            v = finite(getattr(self, name), name)
            if abs(v) >= np.pi / 2:
                raise InputError(name, f"must be within ±90° (rad), got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "sun_half_angle", half)
        object.__setattr__(self, "sun_sigma", sigma)
        object.__setattr__(self, "receiver_diameter", positive(self.receiver_diameter, "receiver_diameter"))
        if self.receiver_position is not None:
            try:
                x, y = (finite(v, "receiver_position") for v in self.receiver_position)
            except (TypeError, ValueError):
                raise InputError("receiver_position", f"expected (x, y) in m, got {self.receiver_position!r}") from None
            object.__setattr__(self, "receiver_position", (x, y))
        if self.receiver_length is not None:
            object.__setattr__(self, "receiver_length", positive(self.receiver_length, "receiver_length"))
        rho = positive(self.reflectivity, "reflectivity")
        if rho > 1.0:
            raise InputError("reflectivity", f"must be in (0, 1], got {self.reflectivity!r}")
        object.__setattr__(self, "reflectivity", rho)
        for name in ("slope_error", "specularity_error"):
            v = positive(getattr(self, name), name, allow_zero=True)
            if v > 0.05:
                raise InputError(name, f"{v!r} rad is implausible (did you give mrad? 2 mrad = 2e-3)")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "rays", _count(self.rays, "rays", minimum=1))
        seed = _count(self.seed, "seed", minimum=0)
        if seed >= 2**31:
            raise InputError("seed", f"must be below 2**31 (SolTrace's int), got {seed}")
        object.__setattr__(self, "seed", seed)

    def sun_direction(self) -> np.ndarray:
        """Unit vector toward the sun in the collector frame: ``(cos θ cos τ, cos θ sin τ, sin θ)``."""
        t, tau = self.incidence, self.tracking_error
        return np.array([np.cos(t) * np.cos(tau), np.cos(t) * np.sin(tau), np.sin(t)])

    def receiver_axis(self, focal_length: float) -> tuple[float, float]:
        """``(x, y)`` of the receiver's axis (m) for a trough of design focal length ``focal_length``."""
        if self.receiver_position is not None:
            return self.receiver_position
        return (float(focal_length), 0.0)

    def sunshape_table(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The Buie sunshape as ``(angle rad, relative radiance)`` (:func:`buie_table`), else None."""
        return buie_table(self.csr) if self.sun == "buie" else None
