"""Picked point pairs, the paper's manual pre-alignment (§3.2.2): the same features picked in the
cloud and on the model give ``T_reference_cloud`` by Kabsch
(:func:`troughscan.registration.point_pairs.align_point_pairs`).

A pairs file is a CSV of rows ``x_cloud,y_cloud,z_cloud,x_ref,y_ref,z_ref`` (m; cloud frame, then
collector frame), at least 3 of them and not collinear; a header line and ``#`` comments are
allowed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import FileFormatError, InputError
from ..registration.point_pairs import align_point_pairs


def read_point_pairs(path) -> tuple[np.ndarray, np.ndarray]:
    """``(cloud_points, reference_points)``, two (K, 3) float64 arrays (m), from a pairs CSV file.

    Raises
    ------
    FileFormatError
        The file is missing, or a row is not six numbers.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(path, f"cannot read the point pairs ({exc})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.replace(";", ",").split(",")]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            if not rows and number == _first_content_line(text):
                continue  # a header
            raise FileFormatError(path, f"line {number}: expected six numbers, got {line!r}") from None
        if len(values) != 6 or not np.isfinite(values).all():
            raise FileFormatError(path, f"line {number}: expected six finite numbers, got {line!r}")
        rows.append(values)
    if not rows:
        raise FileFormatError(path, "no point pairs (rows x_cloud,y_cloud,z_cloud,x_ref,y_ref,z_ref)")
    a = np.asarray(rows, dtype=np.float64)
    return np.ascontiguousarray(a[:, :3]), np.ascontiguousarray(a[:, 3:])


def _first_content_line(text: str) -> int:
    for number, line in enumerate(text.splitlines(), start=1):
        if line.split("#", 1)[0].strip():
            return number
    return 0


def pairs_transform(pairs) -> np.ndarray:
    """``T_reference_cloud`` (4, 4) from picked pairs: a path to a pairs file, or a tuple
    ``(cloud_points, reference_points)`` of (K, 3) arrays (m), K ≥ 3, not collinear.

    Raises
    ------
    InputError
        Fewer than 3 pairs, shapes that differ, collinear points.
    FileFormatError
        An unreadable pairs file.
    """
    if isinstance(pairs, (str, os.PathLike)):
        cloud_points, reference_points = read_point_pairs(pairs)
    else:
        try:
            cloud_points, reference_points = pairs
        except (TypeError, ValueError):
            raise InputError("pairs", "expected a pairs file or (cloud_points, reference_points)") from None
    return align_point_pairs(cloud_points, reference_points)
