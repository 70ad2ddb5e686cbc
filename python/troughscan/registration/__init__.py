"""The registration stage (paper §3.2): point-to-plane ICP with a robust kernel, the star scheme
and a simultaneous multi-view refinement, Table 3 residuals, the merged cloud.

:func:`register_scans` (module :mod:`.register`) is the orchestrator; :mod:`.icp` is the module
(the function is ``troughscan.icp``). World frame = the reference scan's frame; poses are
``T_world_scan``.
"""

from ..io.registration_files import write_registration_json
from .figures import plot_residual_histograms
from .icp import DegenerateGeometryWarning, IcpResult, IcpTarget, align_point_pairs
from .merge import collector_region, kept_indices, merge_scans
from .register import SCHEMES, Registration, register_scans
from .residuals import RESIDUAL_GATE, ScanResiduals

__all__ = [
    "DegenerateGeometryWarning",
    "IcpResult",
    "IcpTarget",
    "RESIDUAL_GATE",
    "Registration",
    "SCHEMES",
    "ScanResiduals",
    "align_point_pairs",
    "collector_region",
    "kept_indices",
    "merge_scans",
    "plot_residual_histograms",
    "register_scans",
    "write_registration_json",
]
