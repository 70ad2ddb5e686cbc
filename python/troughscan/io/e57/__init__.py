"""E57 (ASTM E2807) scans through libE57Format, as bound by the maintained ``pye57`` package.

Reading (:func:`read_e57`) gives one :class:`~troughscan.scan.Scan` per ``data3D`` entry:

- ``points`` are the scan's *local* coordinates (the scanner frame), float64 exactly as decoded
  (FloatNode double/single or ScaledInteger with its scale and offset); spherical coordinates are
  converted with the E57 convention ``x = r cos(el) cos(az)``, ``y = r cos(el) sin(az)``,
  ``z = r sin(el)`` (radians).
- ``T_world_scan`` is the scan's ``pose`` (unit quaternion w, x, y, z and translation, m) mapping
  local to file coordinates; identity without a pose. Georeferenced translations (1e6 m) are kept
  in float64 and never added to the points.
- points flagged ``cartesianInvalidState``/``sphericalInvalidState`` ≠ 0 (1 = direction only,
  2 = no return) are dropped; ``extra["invalid_count"]`` says how many.
- ``intensity`` is mapped to 0..1 with ``intensityLimits`` (kept as is when already 0..1),
  ``color`` to uint8 with ``colorLimits``, ``row``/``col`` from ``rowIndex``/``columnIndex``;
  ``grid_shape`` from ``indexBounds`` (or troughscan's own grid extension).
- other point fields (``timeStamp``, ``returnIndex``, extension fields, …) go to ``extra`` under
  their E57 names (troughscan's own ``troughscan:`` prefix stripped).

Reading is chunked (``chunk`` points at a time) so a ``stride`` > 1 subsamples a huge scan without
holding it whole. Writing (:func:`write_e57`) is what a scanner export looks like: one ``data3D``
per scan, pose in its header, Cartesian float64 coordinates (bit-exact round trip), float32
intensity, RGB, row/column indices with ``indexBounds``; troughscan's extension namespace adds the
exact 4×4 pose, the full grid shape and the other per-point properties. Simulation truth is not
written.

Reading lives in :mod:`.reading`, writing in :mod:`.writing`, the libE57 node access both use in
:mod:`._nodes`.
"""

from ._nodes import NAMESPACE_PREFIX, NAMESPACE_URI
from .reading import e57_read_bytes, e57_scan_names, read_e57
from .writing import write_e57

__all__ = ["read_e57", "write_e57", "e57_read_bytes", "e57_scan_names", "NAMESPACE_URI", "NAMESPACE_PREFIX"]
