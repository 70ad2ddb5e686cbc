"""What the two exports (:mod:`.soltrace`, :mod:`.tonatiuh`) share: the check of the optical setup
they write and where its receiver tube lies.

The optical setup is the optics stage's (``troughscan.optics``' ``OpticalSetup``: a
:class:`~troughscan.optics.Sun`, a :class:`~troughscan.optics.Receiver`, a
:class:`~troughscan.optics.MirrorOptics`, the sun direction's incidence θ and tracking error τ for
:func:`~troughscan.optics.sun_vector`, rays and seed), so an export describes exactly what
``troughscan optics`` traces. The exports place the tube as a cylinder parallel to z, so the
receiver's axis must run along z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError

FIELDS = ("sun", "receiver", "mirror", "incidence", "tracking_error", "rays", "seed")


@dataclass(frozen=True)
class ReceiverLine:
    """The receiver tube as the exports place it: axis ``(x, y)`` parallel to z from ``z_min`` to
    ``z_max`` (m, collector frame), ``radius`` (m)."""

    x: float
    y: float
    z_min: float
    z_max: float
    radius: float

    @property
    def length(self) -> float:
        """Length along z (m)."""
        return self.z_max - self.z_min

    @property
    def z_mid(self) -> float:
        """Centre along z (m)."""
        return 0.5 * (self.z_min + self.z_max)


def _integer(value, name: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= int(value) < high:
        raise InputError(name, f"expected an integer in [{low}, {high}), got {value!r}")
    return int(value)


def check_setup(setup):
    """``setup`` if it is an optical setup the exports can write (see the module docstring), else
    :class:`InputError` naming what is wrong."""
    from ..optics import MirrorOptics, Receiver, Sun, sun_vector

    missing = [f for f in FIELDS if not hasattr(setup, f)]
    if missing:
        raise InputError("setup", f"expected an optical setup (troughscan.optics), missing {', '.join(missing)}")
    for name, kind in (("sun", Sun), ("receiver", Receiver), ("mirror", MirrorOptics)):
        if not isinstance(getattr(setup, name), kind):
            got = type(getattr(setup, name)).__name__
            raise InputError(name, f"expected a troughscan.optics.{kind.__name__}, got {got}")
    e = np.asarray(setup.receiver.direction, dtype=np.float64)
    if abs(e[0]) > 1e-12 * abs(e[2]) or abs(e[1]) > 1e-12 * abs(e[2]):
        raise InputError("receiver", f"the exports need the tube's axis along z, got direction {tuple(e)}")
    sun_vector(setup.incidence, setup.tracking_error)  # checks both
    _integer(setup.rays, "rays", 1, 2**31)
    _integer(setup.seed, "seed", 0, 2**31)  # SolTrace's seed is an int
    return setup


def sun_direction(setup) -> np.ndarray:
    """Unit vector toward the sun in the collector frame (:func:`troughscan.optics.sun_vector`)."""
    from ..optics import sun_vector

    return sun_vector(setup.incidence, setup.tracking_error)


def receiver_line(setup, grid) -> ReceiverLine:
    """The tube of ``setup`` for ``grid`` (a DeviationGrid): axis (x, y), z extent, radius."""
    receiver = setup.receiver
    (x, y, z), (s_min, s_max) = receiver.resolved(grid)
    sign = 1.0 if receiver.direction[2] > 0 else -1.0
    lo, hi = sorted((z + sign * s_min, z + sign * s_max))
    return ReceiverLine(float(x), float(y), float(lo), float(hi), receiver.diameter / 2)
