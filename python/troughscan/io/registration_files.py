"""The registration stage's file: ``registration.json`` (reference scan, per-scan poses and
Table 3 statistics, the overlap graph; 0-based scan numbering, metres, statistics in mm)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

from ..errors import FileFormatError
from ._atomic import write_text_atomic
from ._common import check_readable
from .campaign_files import pose_from_json

__all__ = ["read_registration_json", "write_registration_json"]

#: Per-scan statistics of ``registration.json`` (mm, or counts); each a number or null (NaN when
#: the overlap was too small to measure).
_SCAN_NUMBERS = ("residual_mean_mm", "residual_sigma_mm", "residual_sigma_robust_mm", "outlier_fraction")


def write_registration_json(reg, path, files: Sequence[str] | None = None) -> None:
    """``registration.json`` of the :class:`~troughscan.registration.Registration` ``reg``
    (:meth:`~troughscan.registration.Registration.to_dict`), written atomically; ``files`` names
    the scans' files in scan order."""
    write_text_atomic(Path(path), json.dumps(reg.to_dict(files), indent=1))


def read_registration_json(path) -> dict:
    """Read a ``registration.json`` and check what its readers use.

    Checked: an object with ``reference_scan`` (an integer indexing ``scans``) and a non-empty
    ``scans`` list; per scan ``T_world_scan`` a 4×4 rigid transform (m), ``file`` a string or null,
    ``converged`` a boolean, ``overlap_points`` an integer ≥ 0, the residual statistics numbers (mm)
    or null; ``uncertainty_mm`` a number or null when present.

    Returns
    -------
    dict
        The document as written by :func:`write_registration_json`.

    Raises
    ------
    FileFormatError
        Not JSON, or a key missing or of the wrong type, named in the message (``scans[3].T_world_scan: …``).
    """
    path = check_readable(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise FileFormatError(path, f"not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise FileFormatError(path, "expected an object with 'reference_scan' and 'scans'")
    scans = doc.get("scans")
    if not isinstance(scans, list) or not scans:
        raise FileFormatError(path, "scans: expected a non-empty list of per-scan objects")
    ref = doc.get("reference_scan")
    if not _is_int(ref) or not 0 <= ref < len(scans):
        raise FileFormatError(path, f"reference_scan: expected an integer in [0, {len(scans) - 1}], got {ref!r}")
    _number_or_null(path, doc, "uncertainty_mm", "uncertainty_mm")
    for k, s in enumerate(scans):
        where = f"scans[{k}]"
        if not isinstance(s, dict):
            raise FileFormatError(path, f"{where}: expected an object")
        if "T_world_scan" not in s:
            raise FileFormatError(path, f"{where} lacks 'T_world_scan'")
        pose_from_json(path, s["T_world_scan"], f"{where}.T_world_scan")
        if s.get("file") is not None and not isinstance(s["file"], str):
            raise FileFormatError(path, f"{where}.file: expected a string or null, got {s['file']!r}")
        if "converged" in s and not isinstance(s["converged"], bool):
            raise FileFormatError(path, f"{where}.converged: expected true or false, got {s['converged']!r}")
        if "overlap_points" in s and not (_is_int(s["overlap_points"]) and s["overlap_points"] >= 0):
            raise FileFormatError(path, f"{where}.overlap_points: expected an integer ≥ 0, got {s['overlap_points']!r}")
        for key in _SCAN_NUMBERS:
            _number_or_null(path, s, key, f"{where}.{key}")
    return doc


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _number_or_null(path, obj: dict, key: str, where: str) -> None:
    v = obj.get(key)
    if v is None:
        return
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isinf(v):
        raise FileFormatError(path, f"{where}: expected a number or null, got {v!r}")
