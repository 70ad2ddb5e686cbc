"""The optical system of a trace or an export, in one object: the sun (:class:`~.sun.Sun`), the
receiver (:class:`~.trace.Receiver`), the mirror's optics (:class:`~.trace.MirrorOptics`), the sun's
direction (incidence θ and tracking error τ, rad; :func:`~.trace.sun_vector`) and the trace's rays
and seed. ``troughscan optics`` and ``troughscan export`` build it from the same options
(``troughscan.cli.optics.add_optics_options``); the SolTrace and Tonatiuh++ writers take it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .sun import Sun
from .trace import MirrorOptics, Receiver, sun_vector

__all__ = ["OpticalSetup"]


@dataclass(frozen=True)
class OpticalSetup:
    """Sun, receiver, mirror optics, sun direction (rad) and trace settings (collector frame)."""

    sun: Sun = field(default_factory=Sun.pillbox)
    receiver: Receiver = field(default_factory=Receiver)
    mirror: MirrorOptics = field(default_factory=MirrorOptics)
    incidence: float = 0.0
    tracking_error: float = 0.0
    rays: int = 1_000_000
    seed: int = 0

    def __post_init__(self):
        for name, kind in (("sun", Sun), ("receiver", Receiver), ("mirror", MirrorOptics)):
            if not isinstance(getattr(self, name), kind):
                raise InputError(name, f"expected a troughscan.optics.{kind.__name__}, got {getattr(self, name)!r}")
        sun_vector(self.incidence, self.tracking_error)  # refuses a sun beyond 80° or a τ beyond 0.2 rad
        object.__setattr__(self, "incidence", float(self.incidence))
        object.__setattr__(self, "tracking_error", float(self.tracking_error))
        for name, low, high in (("rays", 1, 10**11), ("seed", 0, 2**64 - 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not low <= v <= high:
                raise InputError(name, f"expected an integer from {low} to {high}, got {v!r}")
            object.__setattr__(self, name, int(v))

    def sun_vector(self) -> np.ndarray:
        """The unit vector toward the sun, ``(cos θ cos τ, cos θ sin τ, sin θ)``."""
        return sun_vector(self.incidence, self.tracking_error)
