"""The registration stage's file: ``registration.json`` (reference scan, per-scan poses and
Table 3 statistics, the overlap graph; 0-based scan numbering, metres, statistics in mm)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from ._atomic import write_text_atomic


def write_registration_json(reg, path, files: Sequence[str] | None = None) -> None:
    """``registration.json`` of the :class:`~troughscan.registration.Registration` ``reg``
    (:meth:`~troughscan.registration.Registration.to_dict`), written atomically; ``files`` names
    the scans' files in scan order."""
    write_text_atomic(Path(path), json.dumps(reg.to_dict(files), indent=1))
