"""Strip parabola fits: where the focus of each transversal strip of the reflector is (paper §4.1.2).

The paper (Guidi et al. 2020, §4.1.2, Table 6, Figs. 13–15) cuts 5 cm wide *strips* across the
collector at given z, removes the ribs and the > 3σ outliers, projects each strip onto the x–y
plane, fits ``x = a·y² + b·y + c`` by Levenberg–Marquardt and reads the parabola's *vertex*
(``y = −b/(2a)``) and *focus* (``x = (1 − b² + 4ac)/(4a)``). It then corrects the focus for the
metal and film thickness and the mean displacement left by the alignment, and compares it with the
nominal focal length (1710 mm).

This module does the same, with two improvements:

* **The rear-face offset is modelled.** A laser scanner behind the collector sees the *rear* face of
  the shell, which lies ``t`` = metal + film behind the reflective face along its normal. The offset
  of a parabola is not a parabola: its vertex curvature radius is ``2f + t``, so the paper's
  vertical-residual fit (``method="vertical"``) reads the focal length about ``t/2`` too long
  (≈ 0.44·t over the full 5.77 m aperture, where the offset curve also departs from a parabola).
  The default ``method="orthogonal"`` fits the *reflective* parabola ``x = a·y² + b·y + c`` such
  that every scanned point lies at signed orthogonal distance ``−t`` from it (a geometric fit,
  exact for any aperture), so ``a``, ``b``, ``c`` and everything derived from them describe the
  reflective surface.
* **Every fitted quantity has a 1σ uncertainty**, from the Gauss–Newton covariance
  ``s²·(JᵀJ)⁻¹`` at the solution scaled by the residual variance ``s²``, propagated to the derived
  quantities to first order; optionally checked by a pairs bootstrap.

Frames and units: the cloud is in the collector frame (x optical axis from the reflective vertex
toward the focus, y up, z along the collector, origin at the reflective vertex), in metres. The fit
parameters are in metres (``a`` in 1/m, ``b`` dimensionless, ``c`` in m); positions and lengths in
the table are in millimetres with ``_mm`` in their names.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from scipy.optimize import least_squares

from ._validate import finite, positive, points_array
from .errors import InputError
from .io._atomic import write_text_atomic
from .parts import Part

__all__ = [
    "PAPER_STRIP_Z", "FocusTable", "StripFit", "add_focus_subcommand", "focus_correction",
    "parabola_focus", "run_focus_cli", "strip_focus",
]

#: Centres of the paper's eight strips along the collector (m): strip1 … strip8 (§4.1.2, Fig. 13).
PAPER_STRIP_Z = (5.8, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -5.8)

METHODS = ("orthogonal", "vertical")

#: The quantities every strip reports, in table order: (attribute stem, unit suffix, scale from SI).
#: ``a``, ``b``, ``c`` are reported in SI (1/m, 1, m); the positions and lengths in millimetres.
_QUANTITIES = (
    ("a", "", 1.0), ("b", "", 1.0), ("c", "", 1.0),
    ("vertex_x", "_mm", 1e3), ("vertex_y", "_mm", 1e3),
    ("focus_x", "_mm", 1e3), ("focus_y", "_mm", 1e3),
    ("focal_length", "_mm", 1e3), ("focus_to_trough", "_mm", 1e3), ("delta_x", "_mm", 1e3),
)

_NAN = float("nan")
#: Residuals below this (m) are never rejected, so that noise-free data are not clipped on round-off.
_CLIP_FLOOR = 1e-7
_MAX_CLIP_ITERATIONS = 50


# --------------------------------------------------------------------------------------------------
# The parabola and the paper's corrections
# --------------------------------------------------------------------------------------------------

def parabola_focus(a, b, c):
    """Vertex, focus and focal length of the parabola ``x = a·y² + b·y + c``.

    Parameters
    ----------
    a, b, c : float or array_like
        Coefficients in metres: ``a`` in 1/m, ``b`` dimensionless, ``c`` in m. The axis is parallel
        to x; ``a > 0`` opens toward +x (toward the focus in the collector frame).

    Returns
    -------
    dict
        ``vertex_x``, ``vertex_y``, ``focus_x``, ``focus_y``, ``focal_length`` (m):
        vertex ``(c − b²/(4a), −b/(2a))``, focal length ``1/(4a)``, focus ``x = (1 − b² + 4ac)/(4a)``
        and ``y`` = vertex ``y`` (the paper's formulas, §4.1.2).
    """
    a, b, c = (np.asarray(v, dtype=np.float64) for v in (a, b, c))
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex_y = -b / (2.0 * a)
        vertex_x = c - b * b / (4.0 * a)
        focal_length = 1.0 / (4.0 * a)
        focus_x = (1.0 - b * b + 4.0 * a * c) / (4.0 * a)
    return {"vertex_x": vertex_x, "vertex_y": vertex_y, "focus_x": focus_x, "focus_y": vertex_y,
            "focal_length": focal_length}


def focus_correction(focus_x, *, thickness, alignment_displacement, nominal_focal_length=1.71):
    """The paper's correction of a fitted focus (Table 6): focus-to-trough distance and Δx.

    ``focus_to_trough = focus_x − thickness − alignment_displacement`` and
    ``delta_x = focus_to_trough − nominal_focal_length``. With the paper's numbers for strip 1
    (metres): ``1.72035 − (0.0015 + 0.0001) − 0.000197 = 1.718553`` and Δx = 8.553 mm.

    Parameters
    ----------
    focus_x : float or array_like
        Focus x of the fitted parabola in the collector frame (m).
    thickness : float
        What lies between the fitted curve and the reflective surface (m): metal + film (the
        paper's 1.5 + 0.1 mm) for a naive fit to the rear face; 0 for a fit that models the offset.
    alignment_displacement : float
        Mean signed displacement of the cloud from the reference left by the alignment (m); the
        paper's 0.197 mm (Table 5).
    nominal_focal_length : float
        Design focal length (m); the paper's 1.710 m.

    Returns
    -------
    (focus_to_trough, delta_x) : tuple of float or ndarray
        In metres.
    """
    focus_to_trough = np.asarray(focus_x, dtype=np.float64) - thickness - alignment_displacement
    return focus_to_trough, focus_to_trough - nominal_focal_length


def _quantities(theta, thickness, alignment_displacement, nominal_focal_length):
    """Every reported quantity (SI) of one parameter vector or a stack ``(..., 3)`` of them."""
    theta = np.asarray(theta, dtype=np.float64)
    a, b, c = theta[..., 0], theta[..., 1], theta[..., 2]
    geo = parabola_focus(a, b, c)
    ftt, dx = focus_correction(geo["focus_x"], thickness=thickness,
                               alignment_displacement=alignment_displacement,
                               nominal_focal_length=nominal_focal_length)
    return np.stack([a, b, c, geo["vertex_x"], geo["vertex_y"], geo["focus_x"], geo["focus_y"],
                     geo["focal_length"], ftt, dx], axis=-1)


def _quantity_gradient(theta):
    """Gradient (10 × 3) of :func:`_quantities` w.r.t. ``(a, b, c)``, for first-order propagation."""
    a, b, _ = theta
    d_vertex_x = (b * b / (4 * a * a), -b / (2 * a), 1.0)
    d_vertex_y = (b / (2 * a * a), -1 / (2 * a), 0.0)
    d_focus_x = ((b * b - 1) / (4 * a * a), -b / (2 * a), 1.0)
    return np.array([
        (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0),
        d_vertex_x, d_vertex_y, d_focus_x, d_vertex_y,
        (-1 / (4 * a * a), 0.0, 0.0), d_focus_x, d_focus_x,
    ])


# --------------------------------------------------------------------------------------------------
# Residual models: vertical (the paper) and orthogonal with the rear-face offset (ours)
# --------------------------------------------------------------------------------------------------

class _VerticalModel:
    """The paper's fit: residual ``x − (a·y² + b·y + c)`` along x (m)."""

    def __init__(self, y, x):
        self.y, self.x = y, x

    def residuals(self, theta):
        a, b, c = theta
        return self.x - ((a * self.y + b) * self.y + c)

    def jacobian(self, theta):
        return -np.column_stack([self.y * self.y, self.y, np.ones_like(self.y)])


class _OrthogonalModel:
    """Geometric fit of the reflective parabola to points ``offset`` behind it along its normal.

    Residual ``d + offset`` (m), where ``d`` is the signed orthogonal distance from the point to the
    parabola ``x = a·s² + b·s + c`` (positive on the focus side), found from the foot point ``s``
    on the curve by Newton's method. By the envelope theorem its derivative w.r.t. the parameters
    at a fixed foot point is ``−n_x·(s², s, 1)`` with ``n_x = 1/√(1 + (2as + b)²)``.
    """

    def __init__(self, y, x, offset):
        self.y, self.x, self.offset = y, x, offset
        self._key = None
        self._s = self._nx = None

    def _foot(self, theta):
        key = tuple(theta)
        if key != self._key:
            a, b, c = theta
            s = self.y.copy()
            for _ in range(30):
                slope = 2 * a * s + b
                dx = (a * s + b) * s + c - self.x
                g = dx * slope + (s - self.y)
                gp = slope * slope + 2 * a * dx + 1.0
                step = g / np.where(gp > 0.1, gp, 0.1)  # far points only; never met inside the gate
                s -= step
                if np.max(np.abs(step)) < 1e-13:
                    break
            self._key, self._s = key, s
            self._nx = 1.0 / np.sqrt(1.0 + (2 * a * s + b) ** 2)
        return self._s, self._nx

    def residuals(self, theta):
        a, b, c = theta
        s, nx = self._foot(theta)
        # d = (p − q(s))·n with n = n_x·(1, −(2as + b)); at the foot point p − q ∥ n.
        d = ((self.x - ((a * s + b) * s + c)) - (self.y - s) * (2 * a * s + b)) * nx
        return d + self.offset

    def jacobian(self, theta):
        s, nx = self._foot(theta)
        return -nx[:, None] * np.column_stack([s * s, s, np.ones_like(s)])


def _gate_distance(y, x, theta, offset):
    """Approximate signed orthogonal distance (m) of points from the curve ``offset`` behind the
    parabola ``theta``: the vertical residual times ``n_x``; exact to first order near the curve,
    cheap and safe for points far away (the floor, the walls)."""
    a, b, c = theta
    nx = 1.0 / np.sqrt(1.0 + (2 * a * y + b) ** 2)
    return (x - ((a * y + b) * y + c)) * nx + offset


# --------------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------------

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
    error : str or None
        Why the strip has no fit, or None.
    strip_y, strip_x : ndarray
        The strip's points after part removal, projected on the x–y plane (m); for figures.
    inlier : ndarray of bool
        Which of them the final fit used.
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
    bootstrap: int = 0
    rms_mm: float = _NAN
    error: str | None = None
    strip_y: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    strip_x: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    inlier: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool), repr=False,
                               compare=False)

    @property
    def ok(self) -> bool:
        """True when the strip has a fit (no ``error``)."""
        return self.error is None

    @property
    def theta(self) -> np.ndarray:
        """``(a, b, c)`` as an array (1/m, 1, m)."""
        return np.array([self.a, self.b, self.c])

    def to_json_dict(self) -> dict:
        """The row as JSON-ready scalars (NaN → None); the point arrays are left out."""
        out = {}
        for f in fields(self):
            if f.name in _ARRAY_FIELDS:
                continue
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            out[f.name] = v
        return out


_ARRAY_FIELDS = ("strip_y", "strip_x", "inlier")
#: The keys the issue fixes for each JSON row, in order; the other fields follow in field order.
_ISSUE_KEYS = ("z_m", "points_used", "outliers_removed", "a", "b", "c", "vertex_y_mm", "focus_x_mm",
               "focus_y_mm", "focal_length_mm", "focal_length_sigma_mm", "focus_to_trough_mm",
               "delta_x_mm")
#: Column order of the JSON rows and of the CSV.
_COLUMNS = _ISSUE_KEYS + tuple(f.name for f in fields(StripFit)
                               if f.name not in _ARRAY_FIELDS and f.name not in _ISSUE_KEYS)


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
            "strips": [{k: s.to_json_dict()[k] for k in _COLUMNS} for s in self.strips],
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
            w.writerow(["nan" if row[k] is None and k != "error" else
                        ("" if row[k] is None else row[k]) for k in _COLUMNS])
        write_text_atomic(path, buf.getvalue())

    def save(self, out_dir) -> dict[str, Path]:
        """Write ``focus.json``, ``focus.csv`` and the figures into ``out_dir``; return the paths."""
        from .focus_figures import save_focus_figures

        out_dir = Path(out_dir)
        paths = {"json": out_dir / "focus.json", "csv": out_dir / "focus.csv"}
        self.save_json(paths["json"])
        self.to_csv(paths["csv"])
        paths.update(save_focus_figures(self, out_dir))
        return paths

    def summary(self) -> str:
        """A plain-text Table 6: z, points, focus x, focal length ± σ, Δx ± σ (mm)."""
        lines = [f"strip focus ({self.method} fit, width {self.width * 1e3:g} mm, nominal "
                 f"{self.nominal_focal_length * 1e3:g} mm, rear offset {self.rear_offset * 1e3:g} mm)",
                 f"{'strip':>5} {'z_m':>6} {'points':>7} {'focus_x_mm':>11} {'focal_length_mm':>20}"
                 f" {'delta_x_mm':>15}"]
        for i, s in enumerate(self.strips, 1):
            if not s.ok:
                lines.append(f"{i:>5} {s.z_m:>6.2f} {s.points_used:>7}  error: {s.error}")
                continue
            lines.append(f"{i:>5} {s.z_m:>6.2f} {s.points_used:>7} {s.focus_x_mm:>11.2f} "
                         f"{s.focal_length_mm:>11.2f} ± {s.focal_length_sigma_mm:<6.2f} "
                         f"{s.delta_x_mm:>7.2f} ± {s.delta_x_sigma_mm:<5.2f}")
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# Fitting one strip
# --------------------------------------------------------------------------------------------------

class _StripError(Exception):
    """A strip that cannot be fitted; becomes the row's ``error``."""


def _lm_fit(model, theta0):
    """Levenberg–Marquardt fit; returns the solution, raises :class:`_StripError` on failure."""
    res = least_squares(model.residuals, theta0, jac=model.jacobian, method="lm",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    if res.status <= 0 or not np.all(np.isfinite(res.x)):
        raise _StripError(f"Levenberg–Marquardt did not converge: {res.message}")
    return res.x


def _covariance(model, theta, n):
    """``s²·(JᵀJ)⁻¹`` at ``theta`` with ``s² = Σr²/(n − 3)`` (via SVD); raises if singular."""
    r = model.residuals(theta)
    J = model.jacobian(theta)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    if sv[-1] <= sv[0] * 1e-12:
        raise _StripError("degenerate fit: the points do not constrain a, b and c (singular "
                          "normal matrix; does the strip span enough of y?)")
    s2 = float(r @ r) / (n - 3)
    return (vt.T / sv**2) @ vt * s2, math.sqrt(float(r @ r) / n)


