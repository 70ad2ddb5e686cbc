"""The inspection stage's files: the reference mesh it reads, the initial transform (``--init``) and
the ``inspection.json`` it writes (the paper's Tables 5/7 over the gate and over the reporting range,
the iterations, convergence, ``T_reference_cloud`` — the 4×4 map of cloud points into the reference
frame — and the pose's information matrix and covariance; metres, deviations in mm), and the pose read
back for the focus stage's uncertainty budget.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._validate import transform_matrix
from ..errors import FileFormatError, InputError
from ._atomic import write_text_atomic
from ._common import check_readable
from .meshes import read_mesh

if TYPE_CHECKING:
    from ..geometry.mesh import TriangleMesh
    from ..inspection.bestfit import BestFitPose, InspectionResult

__all__ = ["read_best_fit_pose", "read_reference_mesh", "read_transform_json", "write_inspection_json"]


def read_reference_mesh(path, displacement=None, scale: float = 1.0, units=None) -> TriangleMesh:
    """Read a reference mesh with :func:`troughscan.io.read_mesh`: PLY (keeps ``part`` labels),
    STL, OBJ, OFF, Abaqus ``.inp``, VTK/VTU, optionally deformed by a nodal displacement field
    (``X + scale·U``). Errors name the file."""
    return read_mesh(path, displacement=displacement, scale=scale, units=units)


def write_inspection_json(path, result: InspectionResult) -> Path:
    """Write :meth:`InspectionResult.summary` as JSON, atomically."""
    path = Path(path)
    write_text_atomic(path, json.dumps(result.summary(), indent=1) + "\n")
    return path


def read_transform_json(path) -> np.ndarray:
    """A 4×4 ``T_reference_cloud`` from JSON: a bare 4×4 list, or an object with a
    ``T_reference_cloud`` (e.g. a previous ``inspection.json``) or ``T`` entry."""
    path = check_readable(path)
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"not readable JSON ({exc})") from None
    if isinstance(doc, dict):
        doc = doc.get("T_reference_cloud", doc.get("T"))
    try:
        return transform_matrix(doc, "init")
    except InputError as exc:
        raise FileFormatError(path, str(exc)) from None


def read_best_fit_pose(path) -> BestFitPose:
    """The best-fit's pose with its information matrix and covariance from an ``inspection.json``
    (its ``T_reference_cloud`` and ``pose`` entries): what
    :func:`troughscan.strip_focus` takes as ``alignment`` for the alignment part of Δx's budget."""
    from ..inspection.bestfit import BestFitPose

    path = check_readable(path)
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"not readable JSON ({exc})") from None
    if not isinstance(doc, dict) or "pose" not in doc or "T_reference_cloud" not in doc:
        raise FileFormatError(
            path, "no 'pose' and 'T_reference_cloud' entries (written by troughscan inspect before the pose was kept?)"
        )
    try:
        return BestFitPose.from_dict(doc["pose"], doc["T_reference_cloud"])
    except InputError as exc:
        raise FileFormatError(path, str(exc)) from None
