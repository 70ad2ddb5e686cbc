"""The "as built" collector of the demo: how the real prototype deviated from its FE model.

The paper found (§4.1–4.2): focal lengths a few millimetres long, varying along z (Table 6:
Δx +2.5…+12.5 mm), real dents of −5…−10 mm in the lower-right and upper-left-centre areas of
the deviation map seen from behind (Fig. 11), and under torsion a stiffness somewhat off the
model's. :class:`AsBuilt` plants exactly such deviations on top of a load case, so the demo can
compare what the pipeline recovers with what was planted.

Seen from behind (looking along +x, y up) the viewer's right is +z: "lower right" is y < 0,
z > 0; "upper left-centre" is y > 0, z slightly < 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..report.paper import NOMINAL_FOCAL_LENGTH_MM, TABLE_6
from .loads import Dent, FocalLengthChange, LoadCase, Torsion


def table_6_focal_knots(collector_length: float = 12.0) -> tuple:
    """(z, f) knots (m) with f(z) = 1.710 m + the paper's Δx at each strip (Table 6), held
    constant from the outermost strips to the collector ends."""
    zs = sorted(TABLE_6)
    knots = [(z, (NOMINAL_FOCAL_LENGTH_MM + TABLE_6[z][3]) / 1000.0) for z in zs]
    half = collector_length / 2
    return tuple([(-half, knots[0][1])] + knots + [(half, knots[-1][1])])


@dataclass(frozen=True)
class AsBuilt:
    """Deviations of the built collector from its reference (FE) model.

    Attributes
    ----------
    focal_knots : tuple of (z, f)
        The built reflector's focal length along z (m); default :func:`table_6_focal_knots`.
    dents : tuple of Dent
        Planted dents (amplitude along the reflective normal: negative = away from the focus).
    torsion_stiffness_ratio : float
        Built stiffness / model stiffness: under torsion the built twist is the model's divided
        by this (0.96: 4 % softer, so it twists 4.2 % more).
    """

    focal_knots: tuple = field(default_factory=table_6_focal_knots)
    dents: tuple = (Dent(-0.008, (-1.9, 3.0), 0.45), Dent(-0.006, (1.6, -1.0), 0.40))
    torsion_stiffness_ratio: float = 0.96

    def __post_init__(self):
        if not (0.5 < float(self.torsion_stiffness_ratio) < 2.0):
            raise InputError("torsion_stiffness_ratio", f"must lie in (0.5, 2), got {self.torsion_stiffness_ratio!r}")

    def focal_length_at(self, z) -> np.ndarray:
        """Planted focal length (m) at ``z`` (m)."""
        return FocalLengthChange(self.focal_knots).focal_length_at(z)

    def load(self, reference: LoadCase) -> LoadCase:
        """The built collector's load case: the reference's fields (torsion scaled by the
        stiffness ratio) plus the focal-length change and the dents."""
        fields = []
        for f in reference.fields:
            if isinstance(f, Torsion):
                f = Torsion(f.angle_rad / self.torsion_stiffness_ratio, f.fixed_end_z, f.torque_end_z, f.axis_xy)
            fields.append(f)
        fields.append(FocalLengthChange(self.focal_knots))
        fields.extend(self.dents)
        return LoadCase(fields, name=f"{reference.name}_as_built")

    def to_dict(self) -> dict:
        return {
            "focal_knots": [list(k) for k in self.focal_knots],
            "dents": [d.to_dict() for d in self.dents],
            "torsion_stiffness_ratio": float(self.torsion_stiffness_ratio),
        }
