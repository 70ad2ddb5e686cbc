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

import csv
import io
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
from scipy.optimize import least_squares

from .._validate import finite, positive, points_array
from ..errors import InputError
from ..io._atomic import write_text_atomic
from ..geometry.parts import Part

__all__ = [
    "PAPER_STRIP_Z", "FocusTable", "StripFit", "focus_correction", "parabola_focus", "strip_focus",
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
#: A fitted focal length outside [nominal / this, nominal × this] is not this collector's parabola
#: (e.g. a flat surface near the vertex that passed the gate) and is reported as an error.
_PLAUSIBLE_FACTOR = 2.0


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
    bootstrap: int = 0
    rms_mm: float = _NAN
    error: str | None = None
    strip_y: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    strip_x: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False, compare=False)
    inlier: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool), repr=False,
                               compare=False)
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
        """The row as JSON-ready scalars, the issue's keys first (NaN → None; no point arrays)."""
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
            w.writerow(["nan" if row[k] is None and k != "error" else
                        ("" if row[k] is None else row[k]) for k in _COLUMNS])
        write_text_atomic(path, buf.getvalue())

    def save(self, out_dir) -> dict[str, Path]:
        """Write ``focus.json``, ``focus.csv`` and the figures into ``out_dir``; return the paths."""
        from .figures import save_focus_figures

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
                         f"{s.delta_x_mm:>7.2f} ± {s.delta_x_sigma_mm:.2f}")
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


def _clean(model_all, make_model, theta, sigma_clip, min_points):
    """Fit and reject outliers among the candidate points until the inlier set is stable.

    First a robust pass (threshold ``sigma_clip`` × 1.4826·MAD about the median residual, which
    one-sided contamination such as rib points behind the shell cannot inflate), then the paper's
    pass (``sigma_clip`` × the residual standard deviation, about zero). A rejected point comes back
    when the fit moves toward it.

    Parameters
    ----------
    model_all : residual model over every candidate point.
    make_model : callable(mask or indices) → residual model over those candidates.
    theta : starting ``(a, b, c)``.
    sigma_clip : float or None (no rejection).
    min_points : int

    Returns
    -------
    theta, inlier : the final fit and the inlier mask over the candidates.
    """
    inlier = np.ones(model_all.y.size, dtype=bool)
    passes = () if sigma_clip is None else (True, False)
    for robust in passes:
        for _ in range(_MAX_CLIP_ITERATIONS):
            theta = _lm_fit(make_model(inlier), theta)
            r = model_all.residuals(theta)
            r_in = r[inlier]
            if robust:
                centre = float(np.median(r_in))
                scale = 1.4826 * float(np.median(np.abs(r_in - centre)))
            else:
                centre = 0.0
                scale = math.sqrt(float(r_in @ r_in) / max(r_in.size - 3, 1))
            new = np.abs(r - centre) <= max(sigma_clip * scale, _CLIP_FLOOR)
            if new.sum() < min_points:
                raise _StripError(f"only {int(new.sum())} points left after {sigma_clip:g}σ outlier "
                                  f"rejection; need at least {min_points}")
            if np.array_equal(new, inlier):
                break
            inlier = new
    return _lm_fit(make_model(inlier), theta), inlier


def _fit_strip(row, y, x, *, offset, thickness, nominal_focal_length, alignment_displacement,
               gate, sigma_clip, min_points, bootstrap, rng):
    """Fill ``row`` (a :class:`StripFit`) from the strip's projected points ``y``, ``x`` (m)."""
    a_nominal = 1.0 / (4.0 * nominal_focal_length)
    near = np.abs(_gate_distance(y, x, (a_nominal, 0.0, 0.0), offset)) <= gate
    if near.sum() < min_points:
        raise _StripError(
            f"no parabola here: only {int(near.sum())} of {y.size} strip points lie within "
            f"{gate * 1e3:g} mm of the nominal rear surface ({offset * 1e3:g} mm behind "
            f"x = y²/(4·{nominal_focal_length:g} m)); need {min_points}. Is the cloud in the "
            "collector frame (x optical axis toward the focus, y up, z along, origin at the "
            "reflective vertex, metres)?")
    yc, xc = y[near], x[near]
    if row.method == "orthogonal":
        def make_model(mask):
            return _OrthogonalModel(yc[mask], xc[mask], offset)
        theta0 = np.array([a_nominal, 0.0, 0.0])
    else:
        def make_model(mask):
            return _VerticalModel(yc[mask], xc[mask])
        theta0 = np.array([a_nominal, 0.0, -offset])

    theta, inlier = _clean(make_model(np.ones(yc.size, dtype=bool)), make_model, theta0,
                           sigma_clip, min_points)
    if not theta[0] > 0:
        raise _StripError(f"degenerate fit: a = {theta[0]:.4g} 1/m ≤ 0, no parabola opening "
                          "toward +x (the focus side)")
    focal_length = 1.0 / (4.0 * theta[0])
    if not nominal_focal_length / _PLAUSIBLE_FACTOR <= focal_length <= (
            nominal_focal_length * _PLAUSIBLE_FACTOR):
        raise _StripError(f"no parabola of this collector: the fitted focal length "
                          f"{focal_length:.4g} m is not within a factor {_PLAUSIBLE_FACTOR:g} of "
                          f"the nominal {nominal_focal_length:g} m (a flat or foreign surface "
                          "cut by the gate?)")
    n = int(inlier.sum())
    cov, rms = _covariance(make_model(inlier), theta, n)

    row.inlier = np.zeros(y.size, dtype=bool)
    row.inlier[np.flatnonzero(near)[inlier]] = True
    row.residual = (_gate_distance(y, x, theta, offset) if row.method == "orthogonal"
                    else x - ((theta[0] * y + theta[1]) * y + theta[2]))
    row.residual[near] = make_model(np.ones(yc.size, dtype=bool)).residuals(theta)
    row.points_used = n
    row.outliers_removed = int(y.size - n)
    row.rms_mm = rms * 1e3
    corr = dict(thickness=thickness, alignment_displacement=alignment_displacement,
                nominal_focal_length=nominal_focal_length)
    values = _quantities(theta, **corr)
    grad = _quantity_gradient(theta)
    sigmas = np.sqrt(np.einsum("ij,jk,ik->i", grad, cov, grad))
    boot = np.full(values.size, _NAN)
    if bootstrap:
        samples = []
        used = np.flatnonzero(inlier)
        for _ in range(bootstrap):
            try:
                samples.append(_lm_fit(make_model(used[rng.integers(0, n, n)]), theta))
            except _StripError:
                continue
        if len(samples) >= 2:
            boot = np.std(_quantities(np.array(samples), **corr), axis=0, ddof=1)
        row.bootstrap = len(samples)
    for (stem, unit, scale), v, s, sb in zip(_QUANTITIES, values, sigmas, boot):
        setattr(row, stem + unit, float(v * scale))
        setattr(row, stem + "_sigma" + unit, float(s * scale))
        setattr(row, stem + "_sigma_boot" + unit, float(sb * scale))


# --------------------------------------------------------------------------------------------------
# Public entry point
# --------------------------------------------------------------------------------------------------

def strip_focus(cloud, z: Sequence[float] | float = PAPER_STRIP_Z, width: float = 0.05,
                nominal_focal_length: float = 1.71, rear_offset: float = 0.0016,
                alignment_displacement: float = 0.0, method: str = "orthogonal", parts=None,
                sigma_clip: float | None = 3.0, bootstrap: int = 0, seed: int = 0, *,
                gate: float = 0.1, min_points: int = 50) -> FocusTable:
    """Fit a parabola to each strip of a cloud and report vertex, focus and focal length (Table 6).

    For each centre ``z0`` the strip is the points with ``|z − z0| ≤ width/2``, projected on the
    x–y plane. Points that are not shell are dropped by their ``parts`` label (when given), then
    geometrically: only points within ``gate`` of the nominal rear surface are candidates, and
    among them a robust (median/MAD) and then the paper's iterated ``sigma_clip``·σ rejection keep
    the inliers (this removes rib points behind the shell, multipath outliers and mixed pixels).
    ``x = a·y² + b·y + c`` is then fitted by Levenberg–Marquardt.

    Parameters
    ----------
    cloud : (N, 3) array_like
        Points in the collector frame (x optical axis from the reflective vertex toward the focus,
        y up, z along the collector; metres), e.g. the rear-face scan aligned to the reference.
    z : float or sequence of float
        Strip centres along z (m); default the paper's eight (:data:`PAPER_STRIP_Z`).
    width : float
        Strip width along z (m); the paper's 5 cm.
    nominal_focal_length : float
        Design focal length (m): the start of the fit, the gate, and the reference of Δx.
    rear_offset : float
        Distance of the scanned face behind the reflective face along the normal (m): metal +
        film, 1.5 + 0.1 mm on the prototype. 0 for a cloud of the reflective face itself.
    alignment_displacement : float
        Mean signed deviation of the cloud from the reference left by the alignment (m), subtracted
        from the focus as in the paper (0.197 mm there).
    method : {"orthogonal", "vertical"}
        ``"orthogonal"`` (default): geometric fit of the reflective parabola with the points
        ``rear_offset`` behind it along its normal; ``a, b, c``, the vertex, the focus and the focal
        length are the reflective surface's, and ``focus_to_trough = focus_x −
        alignment_displacement``. ``"vertical"``: the paper's fit of the points themselves with
        residuals along x, ``focus_to_trough = focus_x − rear_offset − alignment_displacement``
        (Table 6); its focal length is the rear face's, ≈ ``rear_offset/2`` longer than the
        reflective one (0.44·t over the prototype's aperture). The paper's correction assumes the
        paper's alignment; in the collector frame, where the rear face lies ``t`` behind the
        reflective vertex, the vertical fit plus the correction reads the focus ≈ 1.56·t (2.5 mm
        on the prototype) short. Use it to compare with Table 6, not as a measurement.
    parts : (N,) array_like of int, optional
        :class:`~troughscan.parts.Part` label of each point (a PLY ``part`` property). Points not in
        :meth:`Part.shell` (ribs, floor, walls) are dropped before the fit.
    sigma_clip : float or None
        Rejection threshold in standard deviations (the paper's 3); None keeps every candidate.
    bootstrap : int
        Number of pairs-bootstrap resamples of each strip's inliers; their standard deviations are
        reported as ``*_sigma_boot*`` beside the covariance σ (0: not computed).
    seed : int
        Seed of the bootstrap resampling (strip ``i`` uses ``default_rng([seed, i])``).
    gate : float
        Half-width (m) of the band around the nominal rear surface outside which points are never
        candidates (floor, walls, the far parts of ribs); it must exceed the expected deformation.
    min_points : int
        Fewest points a strip needs at every stage.

    Returns
    -------
    FocusTable
        One :class:`StripFit` per ``z``. A strip that cannot be fitted has ``error`` set and NaN
        numbers: no points in its z range, too few points, no parabola near the nominal one (the
        cloud is not in the collector frame), a fit with ``a ≤ 0`` or a focal length not within a
        factor 2 of the nominal, a singular fit, no convergence.

    Raises
    ------
    InputError
        A malformed argument: ``cloud`` not ``(N, 3)`` finite, ``parts`` not ``(N,)`` integers,
        no or non-finite ``z``, a non-positive width or focal length, an unknown ``method``, …

    Notes
    -----
    σ is ``s²·(JᵀJ)⁻¹`` at the solution with ``s²`` the residual variance (n − 3 degrees of
    freedom), propagated to first order; it assumes independent point errors, so correlated
    errors (one scan's systematic range offset, registration error) are not in it. Real strips
    from several scans should be checked with ``bootstrap`` resampling by scan rather than by point.
    """
    pts = points_array(cloud, "cloud")
    zs = np.atleast_1d(np.asarray(z, dtype=np.float64)) if not isinstance(z, str) else None
    if zs is None or zs.ndim != 1 or zs.size == 0:
        raise InputError("z", f"expected one or more strip centres (m), got {z!r}")
    if not np.isfinite(zs).all():
        raise InputError("z", f"contains NaN or inf: {z!r}")
    width = positive(width, "width")
    nominal_focal_length = positive(nominal_focal_length, "nominal_focal_length")
    rear_offset = positive(rear_offset, "rear_offset", allow_zero=True)
    alignment_displacement = finite(alignment_displacement, "alignment_displacement")
    gate = positive(gate, "gate")
    if method not in METHODS:
        raise InputError("method", f"expected one of {METHODS}, got {method!r}")
    if sigma_clip is not None:
        sigma_clip = positive(sigma_clip, "sigma_clip")
    for name, v, lo in (("bootstrap", bootstrap, 0), ("seed", seed, 0), ("min_points", min_points, 4)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise InputError(name, f"expected an integer ≥ {lo}, got {v!r}")
    if parts is not None:
        parts = np.asarray(parts)
        if parts.shape != (pts.shape[0],) or not np.issubdtype(parts.dtype, np.integer):
            raise InputError("parts", f"expected ({pts.shape[0]},) integer part labels, got "
                                      f"{parts.dtype} array of shape {parts.shape}")
        is_shell = np.isin(parts, [int(p) for p in Part.shell()])
    thickness = rear_offset if method == "vertical" else 0.0

    strips = []
    for i, z0 in enumerate(zs):
        row = StripFit(z_m=float(z0), method=method)
        in_strip = np.abs(pts[:, 2] - z0) <= width / 2
        row.points_in_strip = int(in_strip.sum())
        if parts is not None:
            row.parts_removed = int((in_strip & ~is_shell).sum())
            in_strip &= is_shell
        sel = pts[in_strip]
        row.strip_y, row.strip_x = sel[:, 1].copy(), sel[:, 0].copy()
        row.inlier = np.zeros(sel.shape[0], dtype=bool)
        try:
            if row.points_in_strip == 0:
                raise _StripError(
                    f"empty z range: no points within z = {z0:g} ± {width / 2:g} m (the cloud "
                    f"spans z = {pts[:, 2].min():.3f} … {pts[:, 2].max():.3f} m)")
            if sel.shape[0] < min_points:
                raise _StripError(f"too few points: {sel.shape[0]} shell points in the strip, need "
                                  f"at least {min_points} (widen the strip?)")
            _fit_strip(row, row.strip_y, row.strip_x, offset=rear_offset, thickness=thickness,
                       nominal_focal_length=nominal_focal_length,
                       alignment_displacement=alignment_displacement, gate=gate,
                       sigma_clip=sigma_clip, min_points=min_points, bootstrap=bootstrap,
                       rng=np.random.default_rng([seed, i]))
        except _StripError as exc:
            row = _failed(row, str(exc))
        strips.append(row)
    return FocusTable(strips=strips, method=method, width=width,
                      nominal_focal_length=nominal_focal_length, rear_offset=rear_offset,
                      alignment_displacement=alignment_displacement, sigma_clip=sigma_clip)


def _failed(row: StripFit, message: str) -> StripFit:
    """A copy of ``row`` with every fitted number NaN, no inliers, and ``error`` set."""
    out = StripFit(z_m=row.z_m, method=row.method, points_in_strip=row.points_in_strip,
                   parts_removed=row.parts_removed, error=message)
    out.strip_y, out.strip_x = row.strip_y, row.strip_x
    out.inlier = np.zeros(row.strip_y.size, dtype=bool)
    out.outliers_removed = 0
    return out
