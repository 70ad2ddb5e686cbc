"""The field's results: every collector's summary, the ranking by optical loss, ``field.json`` and
``field.csv``.

The ranking puts the measured collectors first, the largest optical loss Δγ = γ_design − γ (the
intercept factor lost to the measured shape, a fraction of the rays reaching the aperture) first;
then the collectors whose run did not converge (numbers written, to be judged with care), then the
failed ones with their error. Rank 1 is the collector that loses the most.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..io._atomic import write_text_atomic
from ..io.run_folder import jsonable
from .task import FAILED, NOT_CONVERGED, OK

__all__ = ["CSV_COLUMNS", "FIELD_FORMAT", "FieldResult"]

#: ``field.json``'s ``format`` value.
FIELD_FORMAT = "troughscan-field/1"

#: The columns of ``field.csv``, in order (units in the names: mm, mrad; γ and Δγ are fractions).
CSV_COLUMNS = (
    "rank",
    "id",
    "status",
    "x_east_m",
    "y_north_m",
    "optical_loss",
    "intercept_factor",
    "intercept_factor_sigma",
    "intercept_factor_design",
    "sdx_rms_mrad",
    "sdy_rms_mrad",
    "mean_delta_x_mm",
    "rms_deviation_mm",
    "mean_deviation_mm",
    "uncertainty_mm",
    "verdict",
    "skipped",
    "seconds",
    "error",
    "report",
)

_ORDER = {OK: 0, NOT_CONVERGED: 1, FAILED: 2}


@dataclass
class FieldResult:
    """The summaries of a field's collectors (:func:`~troughscan.field.task.run_collector`), ranked.

    Attributes
    ----------
    name : str
        The field's name.
    collectors : list of dict
        One summary per collector, ranked (:meth:`ranked`), each with its ``rank``.
    workers : int
        Worker processes (or threads of a remote cluster) the run had.
    seconds : float
        Wall time of the run (s).
    """

    name: str
    collectors: list
    workers: int = 0
    seconds: float = 0.0
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.collectors = self.ranked(self.collectors)

    @staticmethod
    def ranked(summaries) -> list:
        """``summaries`` sorted by status (ok, not converged, failed), then optical loss, largest
        first (ties by id), each given its 1-based ``rank``."""

        def key(s):
            loss = s.get("optical_loss")
            return (_ORDER.get(s.get("status"), 3), -(loss if loss is not None else float("-inf")), s["id"])

        out = sorted((dict(s) for s in summaries), key=key)
        for k, s in enumerate(out):
            s["rank"] = k + 1
        return out

    @property
    def failures(self) -> list:
        """The failed collectors' summaries (``id``, ``error``)."""
        return [s for s in self.collectors if s.get("status") == FAILED]

    @property
    def measured(self) -> list:
        """The collectors with numbers (ok or not converged), ranked."""
        return [s for s in self.collectors if s.get("status") != FAILED]

    def counts(self) -> dict:
        """Collectors by status, and how many were skipped as already done."""
        out = {k: sum(s.get("status") == k for s in self.collectors) for k in (OK, NOT_CONVERGED, FAILED)}
        out["skipped"] = sum(bool(s.get("skipped")) for s in self.collectors)
        out["total"] = len(self.collectors)
        return out

    def to_dict(self) -> dict:
        return jsonable(
            {
                "format": FIELD_FORMAT,
                "name": self.name,
                "frame": "position_m: plant frame, x east, y north (m); optical_loss = γ_design − γ",
                "counts": self.counts(),
                "workers": self.workers,
                "seconds": self.seconds,
                **self.meta,
                "collectors": self.collectors,
            }
        )

    def csv_text(self) -> str:
        """``field.csv``: one row per collector in rank order (:data:`CSV_COLUMNS`)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for s in self.collectors:
            pos = s.get("position_m") or (None, None)
            row = {**s, "x_east_m": pos[0], "y_north_m": pos[1]}
            w.writerow(["" if row.get(c) is None else row.get(c) for c in CSV_COLUMNS])
        return buf.getvalue()

    def write(self, out) -> dict:
        """Write ``field.json`` and ``field.csv`` into ``out`` (atomically); returns their paths."""
        out = Path(out)
        paths = {"json": out / "field.json", "csv": out / "field.csv"}
        write_text_atomic(paths["json"], json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n")
        write_text_atomic(paths["csv"], self.csv_text())
        return paths
