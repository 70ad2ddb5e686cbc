"""Reading and writing the files people have.

Point clouds (:mod:`.scans`): :func:`read_scans` / :func:`write_scans` for E57, PLY, LAS/LAZ,
XYZ/TXT/CSV/ASC and PTS, format from the extension; :func:`estimate_read_bytes` for the memory a
read needs; :func:`concatenate_scans` joins scans into one world-frame cloud with every per-point
property (a registered campaign's merged cloud is :func:`troughscan.registration.merge_scans`).
Reference meshes (:mod:`.meshes`): :func:`read_mesh` for STL/OBJ/OFF/PLY, Abaqus ``.inp`` and
VTK/VTU (deformed by a nodal displacement field), :func:`write_mesh` (also ``.inp``: :func:`write_inp`);
nodal displacements :func:`read_displacement_csv` / :func:`write_displacement_csv`. OBJ/OFF are read
line by line (:func:`read_obj`, :func:`read_off`: every error names its line). Stage files:
:func:`read_registration_json` (every key its readers use checked).
Units (:mod:`.units`): metres in files unless ``units=`` says otherwise.
Exports of a surface with the optics stage's optical setup (sun, receiver, mirror optics) as a
complete system: :func:`write_soltrace` (NREL SolTrace ``.stinput`` with cubic-spline strip
profiles) and :func:`write_tonatiuh` (Tonatiuh++ ``.tnhpp`` with an OBJ mirror).
"""

from ._common import EmptyCloudWarning
from .abaqus import write_inp
from .displacements import Displacement, read_displacement_csv, write_displacement_csv
from .e57 import read_e57, write_e57
from .fe import FEModel, read_fe
from .las import read_las, write_las
from .meshes import fe_to_mesh, read_mesh, write_mesh
from .obj_off import read_obj, read_off
from .ply import read_mesh_ply, read_points_ply, read_scan_ply, write_mesh_ply, write_points_ply, write_scan_ply
from .registration_files import read_registration_json
from .scans import (
    CLOUD_FORMATS,
    cloud_format,
    concatenate_scans,
    estimate_read_bytes,
    read_cloud,
    read_points,
    read_scans,
    subsample,
    write_scans,
)
from .units import UnitsError, UnitsWarning
from .xyz import read_pts, read_xyz, write_pts, write_xyz

__all__ = [
    "CLOUD_FORMATS",
    "Displacement",
    "EmptyCloudWarning",
    "FEModel",
    "UnitsError",
    "UnitsWarning",
    "cloud_format",
    "concatenate_scans",
    "estimate_read_bytes",
    "fe_to_mesh",
    "read_cloud",
    "read_displacement_csv",
    "read_e57",
    "read_fe",
    "read_las",
    "read_mesh",
    "read_mesh_ply",
    "read_obj",
    "read_off",
    "read_points",
    "read_points_ply",
    "read_pts",
    "read_registration_json",
    "read_scan_ply",
    "read_scans",
    "read_xyz",
    "subsample",
    "write_displacement_csv",
    "write_e57",
    "write_inp",
    "write_las",
    "write_mesh",
    "write_mesh_ply",
    "write_points_ply",
    "write_pts",
    "write_scan_ply",
    "write_scans",
    "write_soltrace",
    "write_tonatiuh",
    "write_xyz",
]


#: The exports, imported on first use: they describe the optics stage's optical setup, which
#: reading a scan file never needs.
_EXPORTS = {"write_soltrace": ".soltrace", "write_tonatiuh": ".tonatiuh"}


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    # ``io.merge_scans`` was the name of concatenate_scans before the registration stage's
    # merge_scans became the one function of that name; kept for one release.
    if name == "merge_scans":
        import warnings

        warnings.warn(
            "troughscan.io.merge_scans is now troughscan.io.concatenate_scans (the merged cloud of a "
            "registered campaign is troughscan.registration.merge_scans); the old name goes in the next "
            "release",
            DeprecationWarning,
            stacklevel=2,
        )
        return concatenate_scans
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
