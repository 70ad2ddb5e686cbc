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

__all__ = ["SUNSHAPES", "OpticalSystem", "buie_radiance"]

#: Sunshapes both exports can describe.
SUNSHAPES = ("pillbox", "gaussian", "buie")

#: Buie's solar disc edge (rad); beyond it the circumsolar aureole.
BUIE_DISC_RADIUS = 4.65e-3
#: Where the Buie tables stop (rad): the aureole beyond carries < 0.1 % of the energy for χ ≤ 0.4.
BUIE_MAX_ANGLE = 43.6e-3


def buie_radiance(theta, csr: float) -> np.ndarray:
    """Buie et al. (2003) sunshape: radiance relative to the sun's centre at angles ``theta``
    (rad) from the centre, circumsolar ratio ``csr`` (0 < χ < 1).

    ``φ(θ) = cos(0.326 θ)/cos(0.308 θ)`` on the disc (θ ≤ 4.65 mrad, θ in mrad) and
    ``e^κ θ^γ`` in the aureole, ``κ = 0.9 ln(13.5 χ) χ^−0.3``,
    ``γ = 2.2 ln(0.52 χ) χ^0.43 − 0.1``; zero beyond 43.6 mrad.
    """
    chi = finite(csr, "csr")
    if not 0.0 < chi < 1.0:
        raise InputError("csr", f"the circumsolar ratio must be in (0, 1), got {csr!r}")
    t = np.asarray(theta, dtype=np.float64) * 1e3
    kappa = 0.9 * np.log(13.5 * chi) * chi**-0.3
    gamma = 2.2 * np.log(0.52 * chi) * chi**0.43 - 0.1
    disc = np.cos(0.326 * t) / np.cos(0.308 * t)
    with np.errstate(divide="ignore"):
        aureole = np.exp(kappa) * np.power(np.maximum(t, 1e-300), gamma)
    out = np.where(t <= BUIE_DISC_RADIUS * 1e3, disc, aureole)
    return np.where(t <= BUIE_MAX_ANGLE * 1e3, out, 0.0)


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
    sun : {"pillbox", "gaussian", "buie"}
        Sunshape (see the module docstring).
    sun_half_angle : float
        Pillbox half-angle (rad).
    sun_sigma : float
        Gaussian sun σ per axis (rad); the default is the pillbox's per-axis RMS (4.65/2 mrad).
    csr : float
        Buie circumsolar ratio (0 < χ < 1).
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
        if self.sun not in SUNSHAPES:
            raise InputError("sun", f"expected one of {', '.join(SUNSHAPES)}, got {self.sun!r}")
        half = positive(self.sun_half_angle, "sun_half_angle")
        sigma = positive(self.sun_sigma, "sun_sigma")
        for value, name in ((half, "sun_half_angle"), (sigma, "sun_sigma")):
            if value > 0.05:
                raise InputError(name, f"{value!r} rad is beyond any sun (did you give mrad? 4.65 mrad = 4.65e-3)")
        if self.sun == "buie":
            buie_radiance(0.0, self.csr)  # checks csr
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
            except TypeError:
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
