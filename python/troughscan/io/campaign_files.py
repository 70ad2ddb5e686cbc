"""Loading a scan campaign for registration: a campaign JSON
``{"scans": [{"file", "T_world_scan_approx"[, "scan_index"]}], "collector": {...}}`` (files relative
to it, any point-cloud format of :mod:`troughscan.io`), or one multi-scan file (E57) whose header
poses are the approximate poses. Poses are ``T_world_scan`` 4×4, metres.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import FileFormatError
from ..scanner.scan import Scan
from .scans import read_scans


def load_campaign(path: Path, units=None):
    """Scans and approximate poses from a campaign JSON, or from a multi-scan file (E57: the poses
    in its header are the approximate poses). An entry with ``"scan_index": k`` takes the k-th scan
    of its file.

    Returns
    -------
    doc : dict
        The campaign JSON (empty for a multi-scan file).
    scans : list of Scan
        With ``T_world_scan`` the approximate pose and ``grid_shape`` filled from row/col.
    files : list of str
        Per scan its file as listed (``file#k`` for the k-th scan of a file).
    """
    path = Path(path)
    if path.suffix.lower() != ".json":
        return _load_multi_scan_file(path, units)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read campaign JSON ({exc})") from None
    entries = doc.get("scans") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise FileFormatError(path, 'expected {"scans": [{"file", "T_world_scan_approx"}, ...]}')
    scans, files, cache = [], [], {}
    for k, e in enumerate(entries):
        scan, file = _campaign_entry(path, k, e, cache, units)
        scans.append(scan)
        files.append(file)
    return doc, scans, files


def _load_multi_scan_file(path: Path, units):
    scans = read_scans(path, units)
    if len(scans) < 2:
        raise FileFormatError(path, f"holds {len(scans)} scan(s): registration needs at least two")
    for s in scans:
        _fill_grid_shape(s)
    return {}, scans, [f"{path.name}#{k}" for k in range(len(scans))]


def _campaign_entry(path: Path, k: int, e, cache: dict, units):
    """Scan ``k`` of the campaign JSON at ``path`` (its file read once into ``cache``) and its file name."""
    if not isinstance(e, dict) or "file" not in e:
        raise FileFormatError(path, f"scans[{k}] lacks 'file'")
    f = (path.parent / e["file"]).resolve()
    if f not in cache:
        cache[f] = read_scans(f, units)
    index = int(e.get("scan_index", 0))
    if not 0 <= index < len(cache[f]):
        raise FileFormatError(path, f"scans[{k}]: {e['file']} has no scan {index}")
    scan = cache[f][index]
    T = e.get("T_world_scan_approx", e.get("T_world_scan_approximate"))
    if T is None:
        raise FileFormatError(path, f"scans[{k}] lacks 'T_world_scan_approx'")
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FileFormatError(path, f"scans[{k}].T_world_scan_approx is not a finite 4x4 matrix")
    scan.T_world_scan = T
    _fill_grid_shape(scan)
    return scan, e["file"] if "scan_index" not in e else f"{e['file']}#{index}"


def _fill_grid_shape(scan: Scan) -> None:
    """A scan with row/col but no grid shape gets the smallest grid that holds them."""
    if scan.grid_shape is None and scan.row is not None and len(scan):
        scan.grid_shape = (int(scan.row.max()) + 1, int(scan.col.max()) + 1)
