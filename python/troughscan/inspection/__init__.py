"""The inspection stage (paper §3.3, §4.1): the reference mesh prepared for comparison, the rigid
best-fit of the merged cloud to it, signed deviations, Tables 5/7 and the deviation maps.

Deviations are positive toward the focus side; metres in code, millimetres in reports.
"""

from .bestfit import (PARAMETERS, SCANNED_PARTS, DeviationStatistics, InspectionResult, ReferenceReport,
                      ReferenceWarning, inspect, prepare_reference, read_reference_mesh, read_transform_json,
                      write_inspection_json)
from .maps import PAPER_RANGES_MM, deviation_histogram, deviation_map, exceedance_map, save_deviation_maps

__all__ = [
    "DeviationStatistics", "InspectionResult", "PAPER_RANGES_MM", "PARAMETERS", "ReferenceReport",
    "ReferenceWarning", "SCANNED_PARTS", "deviation_histogram", "deviation_map", "exceedance_map", "inspect",
    "prepare_reference", "read_reference_mesh", "read_transform_json", "save_deviation_maps",
    "write_inspection_json",
]
