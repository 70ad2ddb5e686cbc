"""troughscan — laser-scanner shape measurement of parabolic trough solar collectors.

The pipeline of Guidi et al. (Energies 2020, 13, 5607) as one package:
collector → scanner → registration → alignment → inspection → focus → report;
:func:`run_campaign` runs a site campaign through all of them (``troughscan run``).
Frame: x optical axis (vertex → focus), y up, z along the collector, origin at the reflective
vertex; metres and radians in code and files, millimetres in reports.
"""

import lazy_loader as _lazy

from . import _moved

# Every public name is imported on first use (SPEC 1 lazy loading, the names in ``__init__.pyi``), so
# that ``import troughscan`` and the command line start in milliseconds: the command re-executes
# itself for huge pages (:mod:`troughscan.allocator`) before it imports any stage.
_getattr, __dir__, _ = _lazy.attach_stub(__name__, __file__)


def __getattr__(name: str):
    if name == "__version__":
        from importlib import metadata

        return metadata.version("troughscan")
    return _getattr(name)


_moved.install()

__all__ = [
    "Alignment",
    "ArtifactFlag",
    "CampaignRun",
    "CampaignUncertainty",
    "CollectorBox",
    "Campaign",
    "ClosestPoints",
    "ComparisonResult",
    "Feature",
    "InspectionResult",
    "inspect",
    "Collector",
    "ConvergenceError",
    "DeviationGrid",
    "Dent",
    "ErrorModel",
    "FileFormatError",
    "FocalLengthChange",
    "FieldResult",
    "FocusTable",
    "GravitySag",
    "IcpResult",
    "IcpTarget",
    "InputError",
    "InterceptResult",
    "InternalError",
    "KdTree",
    "LoadCase",
    "Material",
    "MeshError",
    "MeshIndex",
    "NodalDisplacement",
    "Part",
    "PlanGoals",
    "PoseError",
    "RayHits",
    "Registration",
    "ResourceError",
    "Scan",
    "ScanTruth",
    "Scanner",
    "SimulatedCampaign",
    "Specular",
    "Station",
    "StationPlan",
    "StripFit",
    "SurfaceModel",
    "Sun",
    "Torsion",
    "TriangleMesh",
    "TroughscanError",
    "__version__",
    "align_point_pairs",
    "align_to_reference",
    "assess_stations",
    "compare",
    "fit_surface",
    "icp",
    "intercept_factor",
    "level_pose",
    "plan_stations",
    "read_cloud",
    "read_mesh",
    "read_scans",
    "register_scans",
    "run_campaign",
    "run_field",
    "simulate_campaign",
    "strip_focus",
    "write_mesh",
    "write_scans",
]
