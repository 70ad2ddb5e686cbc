"""The inspection stage (paper §4.1.1, §4.2): the reference mesh prepared for comparison
(:mod:`.reference`), the rigid best-fit of the merged cloud to it with the signed deviations and
Tables 5/7 (:mod:`.bestfit`, whose :func:`inspect` is the stage's orchestrator) and the deviation
maps (:mod:`.maps`). The stage's files are in :mod:`troughscan.io.inspection_files`.

Deviations are positive toward the focus side; metres in code, millimetres in reports.
"""

from ..io.inspection_files import read_reference_mesh, read_transform_json, write_inspection_json
from .bestfit import PARAMETERS, BestFitPose, DeviationStatistics, InspectionResult, InspectionStatistics, inspect
from .maps import PAPER_RANGES_MM, deviation_histogram, deviation_map, exceedance_map, save_deviation_maps
from .reference import SCANNED_PARTS, ReferenceReport, ReferenceWarning, prepare_reference

__all__ = [
    "BestFitPose",
    "DeviationStatistics",
    "InspectionResult",
    "InspectionStatistics",
    "PAPER_RANGES_MM",
    "PARAMETERS",
    "ReferenceReport",
    "ReferenceWarning",
    "SCANNED_PARTS",
    "deviation_histogram",
    "deviation_map",
    "exceedance_map",
    "inspect",
    "prepare_reference",
    "read_reference_mesh",
    "read_transform_json",
    "save_deviation_maps",
    "write_inspection_json",
]
