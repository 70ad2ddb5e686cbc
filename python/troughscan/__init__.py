"""troughscan — laser-scanner shape measurement of parabolic trough solar collectors.

The pipeline of Guidi et al. (Energies 2020, 13, 5607) as one package:
collector → scanner → registration → inspection → focus → report.
Frame: x optical axis (vertex → focus), y up, z along the collector, origin at the reflective
vertex; metres and radians in code and files, millimetres in reports.
"""

from .campaign import Campaign, PoseError, Station, level_pose
from .collector import Collector
from .errors import ConvergenceError, FileFormatError, InputError, MeshError, TroughscanError
from .focus import FocusTable, StripFit, strip_focus
from .icp import IcpResult, IcpTarget, align_point_pairs, icp
from .io import read_cloud, read_mesh, read_scans, write_mesh, write_scans
from .kdtree import KdTree
from .loads import Dent, FocalLengthChange, GravitySag, LoadCase, NodalDisplacement, Torsion
from .inspection import InspectionResult, inspect
from .mesh import ClosestPoints, Feature, MeshIndex, RayHits, TriangleMesh
from .parts import Part
from .registration import Registration, register_scans
from .scan import ArtifactFlag, Scan, ScanTruth
from .scanner import ErrorModel, Material, Scanner, Specular
from .simulate import SimulatedCampaign, simulate_campaign

__version__ = "0.1.0"

__all__ = [
    "ArtifactFlag", "Campaign", "ClosestPoints", "Feature", "InspectionResult", "inspect", "Collector", "ConvergenceError", "Dent", "ErrorModel", "FileFormatError",
    "FocalLengthChange", "FocusTable", "GravitySag", "IcpResult", "IcpTarget", "InputError", "KdTree", "LoadCase",
    "Material", "MeshError", "MeshIndex", "NodalDisplacement", "Part", "PoseError", "RayHits", "Registration",
    "Scan", "ScanTruth", "Scanner", "SimulatedCampaign", "Specular", "Station", "StripFit", "Torsion",
    "TriangleMesh", "TroughscanError", "__version__", "align_point_pairs", "icp", "level_pose", "read_cloud",
    "read_mesh", "read_scans", "register_scans", "simulate_campaign", "strip_focus", "write_mesh", "write_scans",
]
