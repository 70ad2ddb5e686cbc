"""Optics: what the measured shape costs — the intercept factor γ of the reflector by Monte-Carlo
ray trace (Rust), with its uncertainty, its loss against the design, the flux on the receiver, the
focus deviation map and the acceptance angle.

- :mod:`.sun`: the sunshapes (pillbox, Gaussian, Buie).
- :mod:`.trace`: one trace (the receiver, the sun vector, the counts).
- :mod:`.intercept`: :func:`intercept_factor`, the stage's orchestrator, and its result.
- :mod:`.setup`: the optical system of a trace or an export (sun, receiver, mirror, direction).
- :mod:`.outputs`: ``optics.json`` and the figures.
"""

from .intercept import (
    Acceptance,
    InterceptResult,
    acceptance_angles,
    focus_deviation,
    intercept_factor,
    miss_distance,
)
from .outputs import write_outputs
from .setup import OpticalSetup
from .sun import Sun, buie_energy_csr, buie_radiance, buie_table
from .trace import MirrorOptics, Receiver, Tally, sun_vector, trace

__all__ = [
    "Acceptance",
    "InterceptResult",
    "MirrorOptics",
    "OpticalSetup",
    "Receiver",
    "Sun",
    "Tally",
    "acceptance_angles",
    "buie_energy_csr",
    "buie_radiance",
    "buie_table",
    "focus_deviation",
    "intercept_factor",
    "miss_distance",
    "sun_vector",
    "trace",
    "write_outputs",
]
