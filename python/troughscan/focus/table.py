"""The strip table of the focus stage: one :class:`StripFit` row per strip and the
:class:`FocusTable` of a run (the paper's Table 6 with 1σ), saved as JSON, CSV and figures.

Collector frame; fit parameters in SI (``a`` in 1/m, ``b`` dimensionless, ``c`` in m), positions
and lengths in millimetres with ``_mm`` in their names.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from ..io._atomic import write_text_atomic

__all__ = ["FocusTable", "StripFit"]

_NAN = float("nan")


@dataclass
class StripFit:
    """The parabola fitted to one strip (one row of the paper's Table 6, with uncertainties).

    ``a``, ``b``, ``c`` (1/m, 1, m) describe ``x = a·y² + b·y + c`` in the collector frame: the
    reflective surface for ``method="orthogonal"``, the scanned points themselves for
    ``method="vertical"`` (the paper). Positions and lengths are in mm. ``*_sigma*`` are 1σ
    uncertainties from the fit covariance scaled by the residual variance; ``*_sigma_boot*`` the
    same from a pairs bootstrap (NaN unless requested). A strip that could not be fitted has
    ``error`` set and NaN numbers.

    Attributes
    ----------
    z_m : float
        Centre of the strip along the collector (m).
    points_in_strip : int
        Points of the cloud with ``|z − z_m| ≤ width/2``.
    parts_removed : int
        Points dropped by their part label (not shell: ribs, floor, walls).
    outliers_removed : int
        Points dropped geometrically: outside the gate around the nominal surface, or rejected by
        the robust and the iterated σ-clipping passes (rib points behind the shell, multipath
        outliers, mixed pixels).
    points_used : int
        Points in the final fit.
    rms_mm : float
        RMS residual of the final fit (mm): orthogonal (or vertical) distance to the fitted model.
    focal_length_mm : float
        ``1/(4a)``: for ``"orthogonal"`` the reflective surface's focal length.
    focus_to_trough_mm, delta_x_mm : float
        The paper's corrected focus and its deviation from the nominal focal length, see
        :func:`focus_correction`.
    delta_x_sigma_mm : float
        The statistical 1σ of Δx: the strip fit's covariance (the frame taken as exact).
    delta_x_sigma_pose_mm, delta_x_alignment_shift_mm, delta_x_sigma_alignment_mm, delta_x_sigma_total_mm : float
        The alignment part of Δx's budget (:mod:`troughscan.focus.budget`; NaN unless
        :func:`strip_focus` was given the best-fit as ``alignment``): the pose covariance propagated
        to the strip's vertex; the shift the rigid best-fit is modelled to have put into Δx by
        absorbing the measured focal-length change (signed: Δx reads that much high); their
        combination ``√(pose² + shift²)``; and the total ``√(statistical² + alignment²)``.
    vertex_y_sigma_pose_mm, vertex_y_alignment_shift_mm, vertex_y_sigma_alignment_mm, vertex_y_sigma_total_mm : float
        The same for the vertex y (the axis).
    error : str or None
        Why the strip has no fit, or None.
    strip_y, strip_x : ndarray
        The strip's points after part removal, projected on the x–y plane (m); for figures.
    inlier : ndarray of bool
        Which of them the final fit used.
    residual : ndarray
        Their residuals from the final fit (m): orthogonal for ``"orthogonal"`` (first-order for
        points outside the gate), vertical for ``"vertical"``; empty when there is no fit.
    """

    z_m: float
    method: str
    points_in_strip: int = 0
    parts_removed: int = 0
    outliers_removed: int = 0
    points_used: int = 0
    a: float = _NAN
    b: float = _NAN
    c: float = _NAN
    vertex_x_mm: float = _NAN
    vertex_y_mm: float = _NAN
    focus_x_mm: float = _NAN
    focus_y_mm: float = _NAN
    focal_length_mm: float = _NAN
    focus_to_trough_mm: float = _NAN
    delta_x_mm: float = _NAN
    a_sigma: float = _NAN
    b_sigma: float = _NAN
    c_sigma: float = _NAN
    vertex_x_sigma_mm: float = _NAN
    vertex_y_sigma_mm: float = _NAN
    focus_x_sigma_mm: float = _NAN
    focus_y_sigma_mm: float = _NAN
    focal_length_sigma_mm: float = _NAN
    focus_to_trough_sigma_mm: float = _NAN
    delta_x_sigma_mm: float = _NAN
    a_sigma_boot: float = _NAN
    b_sigma_boot: float = _NAN
    c_sigma_boot: float = _NAN
    vertex_x_sigma_boot_mm: float = _NAN
    vertex_y_sigma_boot_mm: float = _NAN
    focus_x_sigma_boot_mm: float = _NAN
    focus_y_sigma_boot_mm: float = _NAN
    focal_length_sigma_boot_mm: float = _NAN
    focus_to_trough_sigma_boot_mm: float = _NAN
    delta_x_sigma_boot_mm: float = _NAN
    delta_x_sigma_pose_mm: float = _NAN
    delta_x_alignment_shift_mm: float = _NAN
    delta_x_sigma_alignment_mm: float = _NAN
    delta_x_sigma_total_mm: float = _NAN
    vertex_y_sigma_pose_mm: float = _NAN
    vertex_y_alignment_shift_mm: float = _NAN
    vertex_y_sigma_alignment_mm: float = _NAN
    vertex_y_sigma_total_mm: float = _NAN
    bootstrap: int = 0
    rms_mm: float = _NAN
    error: str | None = None
    strip_y: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    strip_x: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    inlier: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool), repr=False, compare=False)
    residual: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """True when the strip has a fit (no ``error``)."""
        return self.error is None

    @property
    def theta(self) -> np.ndarray:
        """``(a, b, c)`` as an array (1/m, 1, m)."""
        return np.array([self.a, self.b, self.c])

    def to_json_dict(self) -> dict:
        """The row as JSON-ready scalars, Table 6's columns first (NaN → None; no point arrays)."""
        out = {}
        for name in _COLUMNS:
            v = getattr(self, name)
            if isinstance(v, (float, np.floating)):
                v = float(v) if math.isfinite(v) else None
            elif isinstance(v, np.integer):
                v = int(v)
            out[name] = v
        return out


_ARRAY_FIELDS = ("strip_y", "strip_x", "inlier", "residual")
#: The columns of the paper's Table 6 (with the point counts and the focal length's σ), first in
#: each JSON row, in order; the other fields follow in field order.
_TABLE_6_KEYS = (
    "z_m",
    "points_used",
    "outliers_removed",
    "a",
    "b",
    "c",
    "vertex_y_mm",
    "focus_x_mm",
    "focus_y_mm",
    "focal_length_mm",
    "focal_length_sigma_mm",
    "focus_to_trough_mm",
    "delta_x_mm",
)
#: Column order of the JSON rows and of the CSV.
_COLUMNS = _TABLE_6_KEYS + tuple(
    f.name for f in fields(StripFit) if f.name not in _ARRAY_FIELDS and f.name not in _TABLE_6_KEYS
)


@dataclass
class FocusTable:
    """The strips of one run of :func:`strip_focus` (the paper's Table 6) and the settings used.

    Iterating yields the :class:`StripFit` rows in the order of the requested z. Lengths in metres.
    """

    strips: list[StripFit]
    method: str
    width: float
    nominal_focal_length: float
    rear_offset: float
    alignment_displacement: float
    sigma_clip: float | None
    #: The alignment model's facts (:func:`troughscan.focus.budget.alignment_budget`); empty without one.
    alignment_budget: dict = field(default_factory=dict)

    def __iter__(self) -> Iterator[StripFit]:
        return iter(self.strips)

    def __len__(self) -> int:
        return len(self.strips)

    def __getitem__(self, i) -> StripFit:
        return self.strips[i]

    def to_json_dict(self) -> dict:
        """``{"strips": [row, …]}`` plus the settings (units in the key names); NaN → null."""
        return {
            "method": self.method,
            "width_m": self.width,
            "nominal_focal_length_mm": self.nominal_focal_length * 1e3,
            "rear_offset_mm": self.rear_offset * 1e3,
            "alignment_displacement_mm": self.alignment_displacement * 1e3,
            "sigma_clip": self.sigma_clip,
            "alignment_budget": self.alignment_budget,
            "strips": [s.to_json_dict() for s in self.strips],
        }

    def save_json(self, path) -> None:
        """Write :meth:`to_json_dict` to ``path`` atomically (strict JSON: no NaN)."""
        write_text_atomic(path, json.dumps(self.to_json_dict(), indent=2, allow_nan=False) + "\n")

    def to_csv(self, path) -> None:
        """Write one row per strip to ``path`` atomically; missing numbers as ``nan``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(_COLUMNS)
        for s in self.strips:
            row = s.to_json_dict()
            w.writerow(
                ["nan" if row[k] is None and k != "error" else ("" if row[k] is None else row[k]) for k in _COLUMNS]
            )
        write_text_atomic(path, buf.getvalue())

    def save(self, out_dir, name: str | None = None) -> dict[str, Path]:
        """Write ``focus.json``, ``focus.csv`` and the figures into ``out_dir`` (``name``, e.g. the
        cloud's, leads the figures' titles); return the paths."""
        from .figures import save_focus_figures

        out_dir = Path(out_dir)
        paths = {"json": out_dir / "focus.json", "csv": out_dir / "focus.csv"}
        self.save_json(paths["json"])
        self.to_csv(paths["csv"])
        paths.update(save_focus_figures(self, out_dir, name=name))
        return paths

    def summary(self) -> str:
        """A plain-text Table 6: z, points, focus x, focal length ± σ, Δx ± statistical σ (mm), and
        with an alignment budget the alignment σ and the total σ of Δx."""
        budget = any(math.isfinite(s.delta_x_sigma_total_mm) for s in self.strips)
        lines = [
            f"strip focus ({self.method} fit, width {self.width * 1e3:g} mm, nominal "
            f"{self.nominal_focal_length * 1e3:g} mm, rear offset {self.rear_offset * 1e3:g} mm)",
            f"{'strip':>5} {'z_m':>6} {'points':>7} {'focus_x_mm':>11} {'focal_length_mm':>20} {'delta_x_mm':>15}"
            + (f" {'σ_alignment':>11} {'σ_total':>8}" if budget else ""),
        ]
        for i, s in enumerate(self.strips, 1):
            if not s.ok:
                lines.append(f"{i:>5} {s.z_m:>6.2f} {s.points_used:>7}  error: {s.error}")
                continue
            lines.append(
                f"{i:>5} {s.z_m:>6.2f} {s.points_used:>7} {s.focus_x_mm:>11.2f} "
                f"{s.focal_length_mm:>11.2f} ± {s.focal_length_sigma_mm:<6.2f} "
                f"{s.delta_x_mm:>7.2f} ± {s.delta_x_sigma_mm:.2f}"
                + (f" {s.delta_x_sigma_alignment_mm:>11.2f} {s.delta_x_sigma_total_mm:>8.2f}" if budget else "")
            )
        return "\n".join(lines)
