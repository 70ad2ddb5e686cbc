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
from .io import read_cloud, read_mesh, read_scans, write_mesh, write_scans
from .loads import Dent, FocalLengthChange, GravitySag, LoadCase, NodalDisplacement, Torsion
from .mesh import MeshIndex, RayHits, TriangleMesh
from .parts import Part
from .scan import ArtifactFlag, Scan, ScanTruth
from .scanner import ErrorModel, Material, Scanner, Specular
from .simulate import SimulatedCampaign, simulate_campaign

__version__ = "0.1.0"

__all__ = [
    "ArtifactFlag", "Campaign", "Collector", "ConvergenceError", "Dent", "ErrorModel", "FileFormatError",
    "FocalLengthChange", "FocusTable", "GravitySag", "InputError", "LoadCase", "Material", "MeshError",
    "MeshIndex", "NodalDisplacement", "Part", "PoseError", "RayHits", "Scan", "ScanTruth", "Scanner",
    "SimulatedCampaign", "Specular", "Station", "StripFit", "Torsion", "TriangleMesh", "TroughscanError",
    "__version__", "level_pose", "read_cloud", "read_mesh", "read_scans", "simulate_campaign", "strip_focus",
    "write_mesh", "write_scans",
]
