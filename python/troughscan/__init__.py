"""troughscan — laser-scanner shape measurement of parabolic trough solar collectors.

The pipeline of Guidi et al. (Energies 2020, 13, 5607) as one package:
collector → scanner → registration → alignment → inspection → focus → report;
:func:`run_campaign` runs a site campaign through all of them (``troughscan run``).
Frame: x optical axis (vertex → focus), y up, z along the collector, origin at the reflective
vertex; metres and radians in code and files, millimetres in reports.
"""

from importlib import metadata as _metadata

from . import _moved
from . import defaults as defaults  # the shared defaults, as ts.defaults
from . import report as report  # the study and its report, as ts.report
from .alignment import Alignment, CollectorBox, align_to_reference
from .collector import Collector, Dent, FocalLengthChange, GravitySag, LoadCase, NodalDisplacement, Torsion
from .compare import CampaignUncertainty, ComparisonResult, compare
from .errors import (
    ConvergenceError,
    FileFormatError,
    InputError,
    InternalError,
    MeshError,
    ResourceError,
    TroughscanError,
)
from .field import FieldResult, run_field
from .focus import FocusTable, StripFit, strip_focus
from .geometry import ClosestPoints, Feature, KdTree, MeshIndex, Part, RayHits, TriangleMesh
from .inspection import InspectionResult, inspect
from .io import read_cloud, read_mesh, read_scans, write_mesh, write_scans
from .optics import InterceptResult, Sun, intercept_factor
from .pipeline import CampaignRun, run_campaign
from .planning import PlanGoals, StationPlan, assess_stations, plan_stations
from .registration import IcpResult, IcpTarget, Registration, align_point_pairs, register_scans
from .registration.icp import icp
from .scanner import (
    ArtifactFlag,
    Campaign,
    ErrorModel,
    Material,
    PoseError,
    Scan,
    Scanner,
    ScanTruth,
    SimulatedCampaign,
    Specular,
    Station,
    level_pose,
    simulate_campaign,
)
from .surface import DeviationGrid, SurfaceModel, fit_surface

__version__ = _metadata.version("troughscan")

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
