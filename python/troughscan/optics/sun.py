"""The sun as the ray tracer sees it: a sunshape (the angular distribution of its rays about the
sun vector) and its parameter.

- ``pillbox``: uniform over a disc of half-angle ``half_angle`` (rad; 4.65 mrad, the solar disc).
- ``gaussian``: two independent Gaussian angles of σ per axis (rad), SolTrace's ``'g'`` sunshape.
- ``buie``: Buie et al. (2003), a limb-darkened disc to 4.65 mrad and a circumsolar aureole to
  43.6 mrad set by the circumsolar ratio CSR (the nominal χ of Buie's fit; SolTrace's optional CSR
  calibration is not applied). Sampled by inverse CDF from a table built once per trace.

The sun vector itself (incidence angle, tracking error) is an argument of the trace, see
:func:`troughscan.optics.intercept_factor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import InputError

__all__ = ["SUNSHAPES", "Sun"]

#: The sunshapes the tracer draws from.
SUNSHAPES = ("pillbox", "gaussian", "buie")

#: The solar disc's angular radius (rad).
SOLAR_DISC_RAD = 4.65e-3


@dataclass(frozen=True)
class Sun:
    """A sunshape: ``shape`` in :data:`SUNSHAPES` and its ``parameter`` (pillbox: half-angle, rad;
    gaussian: σ per axis, rad; buie: circumsolar ratio, 0 ≤ CSR < 1)."""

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
        if not (math.isfinite(p) and 0.0 <= p < limit):
            what = {"pillbox": "half-angle (rad)", "gaussian": "sigma (rad)", "buie": "CSR"}[self.shape]
            raise InputError("sun", f"{self.shape} {what} must be in [0, {limit}), got {p}")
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
