"""The registration stage (paper §3.2): point-to-plane ICP with a robust kernel, the star scheme
and a simultaneous multi-view refinement, Table 3 residuals, the merged cloud.

World frame = the reference scan's frame; poses are ``T_world_scan``.
"""

from .icp import DegenerateGeometryWarning, IcpResult, IcpTarget, align_point_pairs
from .register import (RESIDUAL_GATE, SCHEMES, Registration, ScanResiduals, collector_region, merge_scans,
                       plot_residual_histograms, register_scans, write_registration_json)

__all__ = [
    "DegenerateGeometryWarning", "IcpResult", "IcpTarget", "RESIDUAL_GATE", "Registration", "SCHEMES",
    "ScanResiduals", "align_point_pairs", "collector_region", "merge_scans", "plot_residual_histograms",
    "register_scans", "write_registration_json",
]
