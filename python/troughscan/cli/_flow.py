"""Results that flow from one stage's folder to the next (issue 12, item 3).

A stage run on a file of an earlier stage's folder takes the number it needs from that folder, so
nothing is copied by hand: ``inspect`` on ``register``'s ``merged.ply`` takes the a-posteriori
measurement uncertainty (1σ, mm) for its 3σ map; ``focus`` on ``inspect``'s ``aligned.ply`` takes
the alignment displacement (the mean deviation, in metres) and the best-fit's pose with its
covariance (for the alignment part of Δx's uncertainty budget). The folder's ``manifest.json``
(``results``) is read first; a folder written before manifests falls back to the stage's own JSON
(``registration.json``, ``inspection.json``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import FileFormatError, TroughscanError
from ..focus.parabola import alignment_displacement_m
from ..io.run_folder import MANIFEST, read_manifest


@dataclass(frozen=True)
class StageValue:
    """A number taken from an earlier stage's folder, and the file it was read from."""

    value: float
    source: Path


def _stage_manifest(cloud: Path, command: str) -> dict | None:
    """The manifest of the ``command`` run whose folder holds ``cloud`` among its outputs, or None."""
    if not (cloud.parent / MANIFEST).is_file():
        return None
    try:
        doc = read_manifest(cloud.parent)
    except TroughscanError:
        return None
    listed = {o.get("path") for o in doc["outputs"] if isinstance(o, dict)}
    return doc if doc.get("command") == command and cloud.name in listed else None


def from_stage_folder(cloud, *, command: str, result: str, stage_file: str, stage_key: str) -> StageValue | None:
    """The number ``result`` of the ``command`` run whose folder holds ``cloud``, or ``None``.

    Read from the folder's manifest (``results[result]``, when the manifest is ``command``'s and
    lists ``cloud`` among its outputs), else from ``stage_file``'s ``stage_key`` when that file is
    beside ``cloud``. A value that is there but not a finite number is a :class:`FileFormatError`.
    """
    cloud = Path(cloud)
    folder = cloud.parent
    doc = _stage_manifest(cloud, command)
    if doc is not None and result in doc["results"]:
        return StageValue(_number(doc["results"][result], folder / MANIFEST, result), folder / MANIFEST)
    path = folder / stage_file
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read it for {stage_key!r} ({exc})") from None
    if not isinstance(doc, dict) or stage_key not in doc:
        return None
    return StageValue(_number(doc[stage_key], path, stage_key), path)


def _number(value, path: Path, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FileFormatError(path, f"{key}: expected a finite number, got {value!r}")
    return float(value)


def registration_uncertainty(cloud) -> StageValue | None:
    """The a-posteriori measurement uncertainty (1σ, mm; paper §3.2.1) of the registration whose
    folder holds ``cloud`` (``register``'s ``merged.ply``), or ``None``."""
    found = from_stage_folder(
        cloud, command="register", result="uncertainty_mm", stage_file="registration.json", stage_key="uncertainty_mm"
    )
    if found is not None and found.value <= 0:
        raise FileFormatError(found.source, f"uncertainty_mm: must be positive, got {found.value!r}")
    return found


def inspection_displacement(cloud) -> StageValue | None:
    """The alignment displacement (m) of the inspection whose folder holds ``cloud`` (``inspect``'s
    ``aligned.ply``): its mean deviation, by :func:`alignment_displacement_m`; or ``None``."""
    found = from_stage_folder(
        cloud, command="inspect", result="mean_deviation_mm", stage_file="inspection.json", stage_key="mean_mm"
    )
    if found is None:
        return None
    return StageValue(alignment_displacement_m(found.value), found.source)


def inspection_pose(cloud):
    """The best-fit pose (:class:`~troughscan.inspection.bestfit.BestFitPose`, with its information
    and covariance) of the inspection that wrote ``cloud`` (its ``aligned.ply``) and the
    ``inspection.json`` it was read from; ``(None, None)`` when ``cloud`` is not an inspection's
    output or its ``inspection.json`` predates the kept pose."""
    from ..io.inspection_files import read_best_fit_pose

    cloud = Path(cloud)
    path = cloud.parent / "inspection.json"
    if not path.is_file() or (_stage_manifest(cloud, "inspect") is None and cloud.name != "aligned.ply"):
        return None, None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read it for the best-fit pose ({exc})") from None
    if not isinstance(doc, dict) or "pose" not in doc:
        return None, None
    return read_best_fit_pose(path), path
