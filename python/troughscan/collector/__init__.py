"""The collector stage: the parametric trough (reflective and rear face, ribs, room), its load
cases as displacement fields, and the as-built shape of the simulated prototype.

Collector frame: x optical axis from the reflective vertex toward the focus, y up, z along the
collector (origin at mid-length); metres.
"""

from .as_built import AsBuilt
from .loads import Dent, DisplacementField, FocalLengthChange, GravitySag, LoadCase, NodalDisplacement, Torsion
from .model import DEFAULT_RESOLUTION, DEFAULT_ROOM_TILE, MAX_TRIANGLES, Collector

__all__ = [
    "AsBuilt",
    "Collector",
    "DEFAULT_RESOLUTION",
    "DEFAULT_ROOM_TILE",
    "Dent",
    "DisplacementField",
    "FocalLengthChange",
    "GravitySag",
    "LoadCase",
    "MAX_TRIANGLES",
    "NodalDisplacement",
    "Torsion",
]
