"""Loading a scan campaign for registration: a campaign JSON
``{"scans": [{"file", "T_world_scan_approx"[, "scan_index"]}], "collector": {...}}`` (files relative
to it, any point-cloud format of :mod:`troughscan.io`), or one multi-scan file (E57) whose header
poses are the approximate poses. Poses are ``T_world_scan`` 4×4, metres.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._validate import transform_matrix
from ..errors import FileFormatError, InputError
from ..scanner.scan import Scan
from .scans import read_scans


def load_campaign(path: Path, units=None, *, store=None):
    """Scans and approximate poses from a campaign JSON, or from a multi-scan file (E57: the poses
    in its header are the approximate poses). An entry with ``"scan_index": k`` takes the k-th scan
    of its file.

    ``store`` (a :class:`~troughscan.scanner.store.ScanStore`, optional): each scan of a campaign JSON
    goes into it as soon as it is read, and the store is returned as the scans — one file's scans in
    memory at a time instead of the campaign's (a multi-scan file is read whole, then stored).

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
        return _load_multi_scan_file(path, units, store)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as exc:
        raise FileFormatError(path, f"cannot read campaign JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise FileFormatError(path, 'expected an object {"scans": [{"file", "T_world_scan_approx"}, ...]}')
    entries = doc.get("scans")
    if not isinstance(entries, list) or not entries:
        raise FileFormatError(path, 'scans: expected a non-empty list [{"file", "T_world_scan_approx"}, ...]')
    if "collector" in doc:
        _check_collector(path, doc["collector"])
    scans, files, cache = ([] if store is None else store), [], {}
    for k, e in enumerate(entries):
        scan, file = _campaign_entry(path, k, e, cache, units, keep=store is None)
        scans.append(scan)
        del scan
        files.append(file)
    return doc, scans, files


def _load_multi_scan_file(path: Path, units, store=None):
    scans = read_scans(path, units)
    if len(scans) < 2:
        raise FileFormatError(path, f"holds {len(scans)} scan(s): registration needs at least two")
    for s in scans:
        _fill_grid_shape(s)
    files = [f"{path.name}#{k}" for k in range(len(scans))]
    if store is not None:
        while scans:
            store.append(scans.pop(0))
        scans = store
    return {}, scans, files


def _campaign_entry(path: Path, k: int, e, cache: dict, units, keep: bool = True):
    """Scan ``k`` of the campaign JSON at ``path`` (its file read once into ``cache``) and its file name.
    ``keep=False``: ``cache`` holds only the file read last (the entries of one file follow each other)."""
    where = f"scans[{k}]"
    if not isinstance(e, dict):
        raise FileFormatError(path, f"{where}: expected an object with 'file' and 'T_world_scan_approx'")
    file = e.get("file")
    if not isinstance(file, str) or not file.strip():
        raise FileFormatError(path, f"{where}.file: expected a file name (a non-empty string), got {file!r}")
    index = e.get("scan_index", 0)
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise FileFormatError(path, f"{where}.scan_index: expected an integer ≥ 0, got {index!r}")
    key = "T_world_scan_approx" if "T_world_scan_approx" in e else "T_world_scan_approximate"
    if key not in e:
        raise FileFormatError(path, f"{where} lacks 'T_world_scan_approx'")
    T = pose_from_json(path, e[key], f"{where}.{key}")
    f = (path.parent / file).resolve()
    if f not in cache:
        if not keep:
            cache.clear()
        cache[f] = read_scans(f, units)
    if index >= len(cache[f]):
        raise FileFormatError(path, f"{where}.scan_index: {file} has no scan {index} (it holds {len(cache[f])})")
    scan = cache[f][index]
    scan.T_world_scan = T
    _fill_grid_shape(scan)
    return scan, file if "scan_index" not in e else f"{file}#{index}"


def _check_collector(path: Path, value) -> None:
    """The campaign's ``collector`` entry must build a :class:`~troughscan.collector.model.Collector`
    (what ``register`` crops the overlap statistics with)."""
    from ..collector.model import Collector

    if not isinstance(value, dict):
        raise FileFormatError(path, f"collector: expected an object, got {_short(value)}")
    try:
        Collector.from_dict(value)
    except (InputError, TypeError, ValueError) as exc:  # TypeError: e.g. a number where a list belongs
        raise FileFormatError(path, f"collector: {exc}") from None


def pose_from_json(path, value, key: str) -> np.ndarray:
    """A 4×4 rigid ``T_<to>_<from>`` from a JSON value (4 lists of 4 numbers), or
    :class:`FileFormatError` naming ``key``."""
    rows_ok = isinstance(value, list) and len(value) == 4
    rows_ok = rows_ok and all(isinstance(r, list) and len(r) == 4 for r in value)
    if not rows_ok or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for r in value for v in r):
        raise FileFormatError(path, f"{key}: expected a 4x4 matrix of numbers (4 lists of 4), got {_short(value)}")
    try:
        return transform_matrix(np.array(value, dtype=np.float64), key)
    except InputError as exc:
        raise FileFormatError(path, str(exc)) from None


def _short(value) -> str:
    text = json.dumps(value) if not isinstance(value, float) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _fill_grid_shape(scan: Scan) -> None:
    """A scan with row/col but no grid shape gets the smallest grid that holds them."""
    if scan.grid_shape is None and scan.row is not None and len(scan):
        scan.grid_shape = (int(scan.row.max()) + 1, int(scan.col.max()) + 1)
