"""The demo's comparison (``troughscan demo``): the torsion case minus the gravity case, with the
planted truth — the twist the simulated as-built collector was given.

Both load cases share the gravity sag and the as-built deviations (focal lengths, dents), so their
difference is the torsion alone: the as-built twist ``φ(z)`` of
:class:`~troughscan.collector.Torsion`, the reference's angle divided by the as-built stiffness ratio
(:class:`~troughscan.collector.as_built.AsBuilt`). Each campaign's cloud is in its own best-fit's
frame (to its own reference), so the change field also holds the rigid difference between the two
best-fits — a constant θ and translations per strip — which leaves the twist *rate* untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..collector.loads import Torsion
from .campaigns import compare
from .uncertainty import CampaignUncertainty

__all__ = ["CaseComparison", "planted_twist", "torsion_minus_gravity"]


def planted_twist(load, collector) -> tuple[float, Torsion | None]:
    """``(planted twist rate (rad/m) between the fixed and the torque end, the Torsion field)`` of a
    load case (0 and None without torsion)."""
    fields = [f for f in getattr(load, "fields", [load]) if isinstance(f, Torsion)]
    if not fields:
        return 0.0, None
    t = fields[0]
    z_fixed, z_torque = t.ends(collector)
    return float(t.angle_rad / (z_torque - z_fixed)), t


@dataclass(frozen=True, eq=False)
class CaseComparison:
    """The demo's comparison: the result, the known truth and the planted twist curve ``(z, φ)``."""

    result: object
    truth: dict
    planted: tuple | None = None

    def to_dict(self) -> dict:
        return {**self.result.to_dict(), "truth": self.truth}

    def write(self, out, *, figures: bool = True, writer=None) -> dict:
        """``compare.json`` (with the truth), ``changes.ply`` and the figures into ``out`` (with
        ``writer``, a :class:`~troughscan.io.figure_pool.FigureWriter`, the figures at its finish)."""
        import json

        from ..io._atomic import write_text_atomic
        from ..surface.outputs import _finite
        from .outputs import write_outputs

        paths = write_outputs(
            out, self.result, figures=figures, name="torsion − gravity", planted_twist=self.planted, writer=writer
        )
        write_text_atomic(paths["json"], json.dumps(_finite(self.to_dict()), indent=1, allow_nan=False) + "\n")
        return paths


def torsion_minus_gravity(gravity, torsion, collector, as_built, reference_load) -> CaseComparison:
    """Compare the demo's two :class:`~troughscan.report.study.CaseResult` (B = torsion, A = gravity)
    with each campaign's best-fit pose and registration as its uncertainty; returns the
    :class:`CaseComparison`: the result, the known-truth summary (planted vs recovered twist rate
    and the stiffness ratio built/model, in mrad/m) and the planted twist curve.

    ``reference_load``: the torsion case's reference (FE model) load; its twist is the model's, the
    as-built's (``as_built.load(reference_load)``) the planted one."""
    ua = CampaignUncertainty.from_inspection(gravity.inspection, gravity.registration, source="gravity campaign")
    ub = CampaignUncertainty.from_inspection(torsion.inspection, torsion.registration, source="torsion campaign")
    result = compare(
        gravity.aligned_cloud,
        torsion.aligned_cloud,
        collector,
        uncertainty_a=ua,
        uncertainty_b=ub,
    )
    planted_rate, field = planted_twist(as_built.load(reference_load), collector)
    model_rate, _ = planted_twist(reference_load, collector)
    tw = result.twist
    ratio = model_rate / tw.rate if tw.rate else float("nan")
    truth = {
        "planted_rate_mrad_per_m": 1e3 * planted_rate,
        "model_rate_mrad_per_m": 1e3 * model_rate,
        "recovered_rate_mrad_per_m": 1e3 * tw.rate,
        "recovered_rate_sigma_mrad_per_m": 1e3 * tw.rate_sigma,
        "recovered_minus_planted_sigma": (tw.rate - planted_rate) / tw.rate_sigma if tw.rate_sigma else None,
        "stiffness_ratio_planted": float(as_built.torsion_stiffness_ratio),
        "stiffness_ratio_recovered": ratio,
        "stiffness_ratio_sigma": abs(ratio) * tw.rate_sigma / abs(tw.rate) if tw.rate else None,
        "note": "stiffness ratio built/model = model twist rate / measured twist rate (= GJ measured / GJ model "
        "for any torque)",
    }
    planted = None
    if field is not None:
        z = np.linspace(-collector.length / 2, collector.length / 2, 121)
        planted = (z, field.twist(z, collector))
    return CaseComparison(result, truth, planted)
