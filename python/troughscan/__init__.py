"""troughscan — laser-scanner shape measurement of parabolic trough solar collectors.

The pipeline of Guidi et al. (Energies 2020, 13, 5607) as one package:
collector → scanner → registration → inspection → focus → report.
Frame: x optical axis (vertex → focus), y up, z along the collector, origin at the reflective
vertex; metres and radians in code and files, millimetres in reports.
"""

from .errors import ConvergenceError, FileFormatError, InputError, MeshError, TroughscanError
from .icp import IcpResult, IcpTarget, align_point_pairs, icp
from .kdtree import KdTree
from .mesh import MeshIndex, RayHits, TriangleMesh
from .parts import Part
from .registration import Registration, register_scans
from .scan import ArtifactFlag, Scan, ScanTruth

__version__ = "0.1.0"

__all__ = [
    "ArtifactFlag", "ConvergenceError", "FileFormatError", "IcpResult", "IcpTarget", "InputError", "KdTree",
    "MeshError", "MeshIndex", "Part", "RayHits", "Registration", "Scan", "ScanTruth", "TriangleMesh",
    "TroughscanError", "__version__", "align_point_pairs", "icp", "register_scans",
]
