"""Length units of files: conversion to metres and detection of clouds and meshes written in mm.

Files are taken to be in metres unless the caller says otherwise with ``units=``. When the caller
does not say (``units=None``) the extent of the data is checked:

- **point clouds** whose robust extent exceeds :data:`CLOUD_MM_EXTENT_M` (1000 m; a terrestrial scan
  in metres spans a few hundred metres at most, a trough scan in millimetres spans thousands)
  raise :class:`UnitsError` telling the user to pass ``units="mm"`` (or ``units="m"`` to accept a
  genuinely huge cloud). Raising rather than warning is deliberate: a cloud silently taken in the
  wrong unit would make every later number wrong by 1000×.
- **meshes** (FE reference models) whose extent exceeds :data:`MESH_MM_EXTENT_M` (200 m; a collector
  module is 12 m, a full 150 m assembly still fits) are taken to be in millimetres and converted,
  with a :class:`UnitsWarning`; FE models are routinely built in mm.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import FileFormatError, InputError

#: Metres per unit of every unit name accepted by ``units=``.
UNIT_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "um": 1e-6, "in": 0.0254, "ft": 0.3048}

#: Robust extent (m) above which a cloud read with ``units=None`` is taken to be in millimetres.
CLOUD_MM_EXTENT_M = 1000.0
#: Extent (m) above which a mesh read with ``units=None`` is taken to be in millimetres.
MESH_MM_EXTENT_M = 200.0


class UnitsError(FileFormatError):
    """The data in a file do not look like metres; the message says which ``units=`` to pass."""


class UnitsWarning(UserWarning):
    """A file's units were guessed (a mesh in millimetres converted to metres)."""


def unit_factor(units) -> float | None:
    """Metres per file unit for ``units`` (``None`` → ``None``, meaning "detect")."""
    if units is None:
        return None
    key = str(units).strip().lower()
    if key not in UNIT_TO_M:
        raise InputError("units", f"unknown unit {units!r}; expected one of {sorted(UNIT_TO_M)}")
    return UNIT_TO_M[key]


def robust_extent(points: np.ndarray, *, max_samples: int = 200_000) -> float:
    """Largest per-axis spread of ``points`` (file units), ignoring the 0.1 % extreme points per side.

    A few far outliers (sky returns, multipath) must not make a metre cloud look like millimetres.
    At most ``max_samples`` evenly strided points are used, so this is cheap on huge clouds.
    """
    p = np.asarray(points)
    if p.shape[0] == 0:
        return 0.0
    if p.shape[0] > max_samples:
        p = p[:: int(np.ceil(p.shape[0] / max_samples))]
    if p.shape[0] < 1000:
        return float((p.max(axis=0) - p.min(axis=0)).max())
    lo, hi = np.percentile(p, [0.1, 99.9], axis=0)
    return float((hi - lo).max())


def check_cloud_units(path, point_sets, units) -> float:
    """Resolve the unit of a cloud file; return metres per file unit.

    Parameters
    ----------
    path : path-like
        The file (named in the error).
    point_sets : iterable of (N, 3) arrays
        The points of each scan, in file units.
    units : str or None
        What the caller said; ``None`` means detect and raise :class:`UnitsError` on a
        millimetre-looking extent.
    """
    factor = unit_factor(units)
    if factor is not None:
        return factor
    extent = max((robust_extent(p) for p in point_sets), default=0.0)
    if extent > CLOUD_MM_EXTENT_M:
        raise UnitsError(
            path,
            f"the cloud spans {extent:.6g} units, which looks like millimetres, not metres "
            f"(a terrestrial scan in metres spans < {CLOUD_MM_EXTENT_M:g} m); pass units='mm' "
            f"(CLI: --units mm) to convert, or units='m' if it really is in metres",
        )
    return 1.0


def resolve_mesh_units(path, vertices: np.ndarray, units) -> float:
    """Metres per file unit of a mesh: given by ``units``, or guessed from the extent (warns)."""
    factor = unit_factor(units)
    if factor is not None:
        return factor
    v = np.asarray(vertices)
    extent = float((v.max(axis=0) - v.min(axis=0)).max()) if v.shape[0] else 0.0
    if extent > MESH_MM_EXTENT_M:
        warnings.warn(
            f"{path}: the mesh spans {extent:.6g} units, which looks like millimetres; converting "
            f"to metres (pass units='m' to keep it as it is, or units='mm' to silence this)",
            UnitsWarning,
            stacklevel=3,
        )
        return UNIT_TO_M["mm"]
    return 1.0


def scale_scans(scans, factor: float, units) -> None:
    """Convert scans read in file units to metres in place (points and pose translation)."""
    if factor == 1.0:
        return
    for s in scans:
        s.points = s.points * factor
        T = s.T_world_scan.copy()
        T[:3, 3] *= factor
        s.T_world_scan = T
        s.extra.setdefault("source", {})["units"] = str(units)
