"""The sun as the ray tracer sees it: a sunshape (the angular distribution of its rays about the
sun vector) and its parameter.

- ``pillbox``: uniform over a disc of half-angle ``half_angle`` (rad; 4.65 mrad, the solar disc).
- ``gaussian``: two independent Gaussian angles of σ per axis (rad), SolTrace's ``'g'`` sunshape.
- ``buie``: Buie et al. (2003), a limb-darkened disc to 4.65 mrad and a circumsolar aureole to
  43.6 mrad set by the circumsolar ratio CSR (Buie's χ, as SolTrace takes it; its optional CSR
  calibration is not applied; :func:`buie_energy_csr` gives the aureole's actual energy share).
  This module is the one home of Buie's formula (:func:`buie_radiance`): the tracer samples it by
  inverse CDF from a fine table of it (:meth:`Sun.radiance_table`), the exports write
  :func:`buie_table`.

The sun vector itself (incidence angle, tracking error) is an argument of the trace, see
:func:`troughscan.optics.intercept_factor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import finite
from ..errors import InputError

__all__ = ["BUIE_DISC_RADIUS", "BUIE_MAX_ANGLE", "SUNSHAPES", "Sun", "buie_energy_csr", "buie_radiance", "buie_table"]

#: The sunshapes the tracer draws from.
SUNSHAPES = ("pillbox", "gaussian", "buie")

#: The solar disc's angular radius (rad).
SOLAR_DISC_RAD = 4.65e-3
#: Buie's solar disc edge (rad); beyond it the circumsolar aureole.
BUIE_DISC_RADIUS = 4.65e-3
#: Where the Buie profile stops (rad): the aureole beyond carries < 0.1 % of the energy for χ ≤ 0.4.
BUIE_MAX_ANGLE = 43.6e-3


def _buie_phi(t_mrad: np.ndarray, chi: float) -> np.ndarray:
    """Buie's profile at angles in mrad for the model parameter χ."""
    kappa = 0.9 * np.log(13.5 * chi) * chi**-0.3
    gamma = 2.2 * np.log(0.52 * chi) * chi**0.43 - 0.1
    disc = np.cos(0.326 * t_mrad) / np.cos(0.308 * t_mrad)
    # The aureole's power law is only used beyond the disc; where it is not, it may overflow.
    with np.errstate(over="ignore", divide="ignore"):
        aureole = np.exp(kappa) * np.power(np.maximum(t_mrad, BUIE_DISC_RADIUS * 1e3), gamma)
    out = np.where(t_mrad <= BUIE_DISC_RADIUS * 1e3 * (1 + 1e-12), disc, aureole)  # the disc's edge: disc
    return np.where(t_mrad <= BUIE_MAX_ANGLE * 1e3 * (1 + 1e-12), out, 0.0)  # the table's last angle included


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
    """``(angle rad, relative radiance)`` of the Buie sunshape as the exports write it: 0.15 mrad
    steps on the disc, a point just past its edge (the step to the aureole), then 40 logarithmic
    steps to 43.6 mrad (linear interpolation between them is within 0.5 % of the power law)."""
    disc = np.linspace(0.0, BUIE_DISC_RADIUS, 32)
    aureole = np.geomspace(BUIE_DISC_RADIUS * (1 + 1e-4), BUIE_MAX_ANGLE, 41)
    theta = np.concatenate([disc, aureole])
    return theta, buie_radiance(theta, csr)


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


@dataclass(frozen=True)
class Sun:
    """A sunshape: ``shape`` in :data:`SUNSHAPES` and its ``parameter`` (pillbox: half-angle, rad;
    gaussian: σ per axis, rad; buie: circumsolar ratio χ, 0 < CSR < 1)."""

    shape: str = "pillbox"
    parameter: float = SOLAR_DISC_RAD

    def __post_init__(self):
        if self.shape not in SUNSHAPES:
            raise InputError("sun", f"unknown sunshape {self.shape!r}; expected one of {', '.join(SUNSHAPES)}")
        try:
            p = float(self.parameter)
        except (TypeError, ValueError):
            raise InputError("sun", f"the {self.shape} parameter must be a number, got {self.parameter!r}") from None
        limit = {"pillbox": 0.1, "gaussian": 0.05, "buie": 1.0}[self.shape]
        if not (math.isfinite(p) and 0.0 <= p < limit) or (self.shape == "buie" and p == 0.0):
            what = {"pillbox": "half-angle (rad)", "gaussian": "sigma (rad)", "buie": "CSR"}[self.shape]
            low = "(0" if self.shape == "buie" else "[0"
            raise InputError("sun", f"{self.shape} {what} must be in {low}, {limit}), got {p}")
        object.__setattr__(self, "parameter", p)

    @classmethod
    def pillbox(cls, half_angle: float = SOLAR_DISC_RAD) -> Sun:
        """Uniform over a disc of ``half_angle`` (rad; default the solar disc, 4.65 mrad)."""
        return cls("pillbox", half_angle)

    @classmethod
    def gaussian(cls, sigma: float) -> Sun:
        """Gaussian, ``sigma`` per axis (rad)."""
        return cls("gaussian", sigma)

    @classmethod
    def buie(cls, csr: float = 0.1) -> Sun:
        """Buie's sunshape with circumsolar ratio ``csr`` (default 0.1)."""
        return cls("buie", csr)

    def radiance_table(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The radial radiance profile the tracer samples (Buie: :func:`buie_radiance` on 2001
        points over the disc and 4000 logarithmic ones over the aureole, fine enough that linear
        interpolation is exact to 1e-6), or None for the shapes the tracer draws in closed form."""
        if self.shape != "buie":
            return None
        disc = np.linspace(0.0, BUIE_DISC_RADIUS, 2001)
        aureole = np.geomspace(BUIE_DISC_RADIUS * (1 + 1e-9), BUIE_MAX_ANGLE, 4000)
        theta = np.concatenate([disc, aureole])
        return theta, buie_radiance(theta, self.parameter)

    def describe(self) -> str:
        """E.g. ``pillbox 4.65 mrad``, ``buie CSR 0.1``."""
        if self.shape == "buie":
            return f"buie CSR {self.parameter:g}"
        what = "half-angle" if self.shape == "pillbox" else "sigma"
        return f"{self.shape} {what} {1e3 * self.parameter:g} mrad"

    def to_dict(self) -> dict:
        """JSON-able: the shape and its parameter with its unit in the key."""
        key = "csr" if self.shape == "buie" else ("half_angle_mrad" if self.shape == "pillbox" else "sigma_mrad")
        value = self.parameter if self.shape == "buie" else 1e3 * self.parameter
        return {"shape": self.shape, key: value}
