"""troughscan — laser-scanner shape measurement of parabolic trough solar collectors.

The pipeline of Guidi et al. (Energies 2020, 13, 5607) as one package:
collector → scanner → registration → inspection → focus → report.
Frame: x optical axis (vertex → focus), y up, z along the collector, origin at the reflective
vertex; metres and radians in code and files, millimetres in reports.
"""

from .errors import ConvergenceError, FileFormatError, InputError, MeshError, TroughscanError
from .inspection import InspectionResult, inspect
from .mesh import ClosestPoints, Feature, MeshIndex, RayHits, TriangleMesh
from .parts import Part
from .scan import ArtifactFlag, Scan, ScanTruth

__version__ = "0.1.0"

__all__ = [
    "ArtifactFlag", "ClosestPoints", "ConvergenceError", "Feature", "InspectionResult", "FileFormatError", "InputError", "MeshError", "MeshIndex",
    "Part", "RayHits", "Scan", "ScanTruth", "TriangleMesh", "TroughscanError", "__version__", "inspect",
]
