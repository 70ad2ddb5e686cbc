"""troughscan — laser-scanner shape measurement of parabolic trough solar collectors.

The pipeline of Guidi et al. (Energies 2020, 13, 5607) as one package:
collector → scanner → registration → inspection → focus → report.
Frame: x optical axis (vertex → focus), y up, z along the collector, origin at the reflective
vertex; metres and radians in code and files, millimetres in reports.
"""

from importlib import metadata as _metadata

from . import _moved
from .scanner.campaign import Campaign, PoseError, Station, level_pose
from .collector.model import Collector
from .errors import ConvergenceError, FileFormatError, InputError, MeshError, TroughscanError
from .focus.strips import FocusTable, StripFit, strip_focus
from .registration.icp import IcpResult, IcpTarget, align_point_pairs, icp
from .io import read_cloud, read_mesh, read_scans, write_mesh, write_scans
from .geometry.kdtree import KdTree
from .collector.loads import Dent, FocalLengthChange, GravitySag, LoadCase, NodalDisplacement, Torsion
from .inspection.bestfit import InspectionResult, inspect
from .geometry.mesh import ClosestPoints, Feature, MeshIndex, RayHits, TriangleMesh
from .geometry.parts import Part
from .registration.register import Registration, register_scans
from .scanner.scan import ArtifactFlag, Scan, ScanTruth
from .scanner.instrument import ErrorModel, Material, Scanner, Specular
from .scanner.simulate import SimulatedCampaign, simulate_campaign

__version__ = _metadata.version("troughscan")

_moved.install()

__all__ = [
    "ArtifactFlag", "Campaign", "ClosestPoints", "Feature", "InspectionResult", "inspect", "Collector", "ConvergenceError", "Dent", "ErrorModel", "FileFormatError",
    "FocalLengthChange", "FocusTable", "GravitySag", "IcpResult", "IcpTarget", "InputError", "KdTree", "LoadCase",
    "Material", "MeshError", "MeshIndex", "NodalDisplacement", "Part", "PoseError", "RayHits", "Registration",
    "Scan", "ScanTruth", "Scanner", "SimulatedCampaign", "Specular", "Station", "StripFit", "Torsion",
    "TriangleMesh", "TroughscanError", "__version__", "align_point_pairs", "icp", "level_pose", "read_cloud",
    "read_mesh", "read_scans", "register_scans", "simulate_campaign", "strip_focus", "write_mesh", "write_scans",
]
