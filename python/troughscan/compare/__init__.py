"""Comparing two campaigns (issue 16): what changed between two load cases or two dates, with its
significance, and the twist and torsional stiffness.

- :func:`compare` (:mod:`.campaigns`): the orchestrator.
- :class:`CoreGrid` (:mod:`.core_points`): core points on the design surface with its normals.
- :mod:`.m3c2`: cylinder statistics along the design normals (Rust), LoD95.
- :class:`CampaignUncertainty` (:mod:`.uncertainty`): registration and alignment uncertainty
  propagated to a core point's normal.
- :func:`fit_twist`, :class:`TwistResult` (:mod:`.twist`): rotation per strip, twist rate, GJ.
- :class:`ComparisonResult` (:mod:`.result`), :func:`write_outputs` (:mod:`.outputs`):
  ``compare.json``, ``changes.ply``, the maps and the twist plot.

Frame: the collector frame; metres and radians in code and files, mm and mrad in reports.
"""

from .campaigns import compare
from .core_points import CoreGrid
from .m3c2 import CylinderStatistics, cylinder_statistics, level_of_detection
from .outputs import write_outputs
from .result import ComparisonResult
from .twist import TwistResult, fit_twist
from .uncertainty import CampaignUncertainty, registration_sigma_m

__all__ = [
    "CampaignUncertainty",
    "ComparisonResult",
    "CoreGrid",
    "CylinderStatistics",
    "TwistResult",
    "compare",
    "cylinder_statistics",
    "fit_twist",
    "level_of_detection",
    "registration_sigma_m",
    "write_outputs",
]
