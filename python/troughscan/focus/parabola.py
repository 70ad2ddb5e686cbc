"""The parabola of a strip: its vertex, focus and corrected focus (paper §4.1.2), and the fits.

The paper fits ``x = a·y² + b·y + c`` to each strip projected on the x–y plane by
Levenberg–Marquardt and reads the parabola's *vertex* (``y = −b/(2a)``) and *focus*
(``x = (1 − b² + 4ac)/(4a)``); it then corrects the focus for the metal and film thickness and the
mean displacement left by the alignment (Table 6). This module holds that mathematics:

* **Two residual models.** The paper's vertical residual (``method="vertical"``), and ours: a laser
  scanner behind the collector sees the *rear* face of the shell, which lies ``t`` = metal + film
  behind the reflective face along its normal. The offset of a parabola is not a parabola: its
  vertex curvature radius is ``2f + t``, so the vertical-residual fit reads the focal length about
  ``t/2`` too long (≈ 0.44·t over the full 5.77 m aperture, where the offset curve also departs
  from a parabola). The orthogonal model fits the *reflective* parabola such that every scanned
  point lies at signed orthogonal distance ``−t`` from it (a geometric fit, exact for any
  aperture), so ``a``, ``b``, ``c`` and everything derived from them describe the reflective
  surface.
* **Every fitted quantity has a 1σ uncertainty**, from the Gauss–Newton covariance
  ``s²·(JᵀJ)⁻¹`` at the solution scaled by the residual variance ``s²``, propagated to the derived
  quantities to first order.

Frames and units: collector frame (x optical axis from the reflective vertex toward the focus, y
up), metres; ``a`` in 1/m, ``b`` dimensionless, ``c`` in m.
"""

from __future__ import annotations

import math

import numpy as np

from ..defaults import FOCAL_LENGTH_M

__all__ = ["focus_correction", "parabola_focus"]

#: The quantities derived from a fit, in the order of :func:`derived_quantities`: (attribute stem,
#: unit suffix, scale from SI). ``a``, ``b``, ``c`` are reported in SI (1/m, 1, m); the positions
#: and lengths in millimetres.
QUANTITIES = (
    ("a", "", 1.0),
    ("b", "", 1.0),
    ("c", "", 1.0),
    ("vertex_x", "_mm", 1e3),
    ("vertex_y", "_mm", 1e3),
    ("focus_x", "_mm", 1e3),
    ("focus_y", "_mm", 1e3),
    ("focal_length", "_mm", 1e3),
    ("focus_to_trough", "_mm", 1e3),
    ("delta_x", "_mm", 1e3),
)


class FitError(Exception):
    """A strip that cannot be fitted; becomes the strip row's ``error``.

    ``frame`` marks a failure that says the cloud may not be in the collector frame (no points near
    the design surface, no parabola opening toward the focus, a focal length far from the design's)
    rather than something local to the strip (too few points, no convergence).
    """

    def __init__(self, message: str, *, frame: bool = False):
        super().__init__(message)
        self.frame = frame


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
    return {
        "vertex_x": vertex_x,
        "vertex_y": vertex_y,
        "focus_x": focus_x,
        "focus_y": vertex_y,
        "focal_length": focal_length,
    }


def alignment_displacement_m(mean_deviation_mm: float) -> float:
    """The alignment displacement ``strip_focus`` subtracts from the focus (m) from the mean
    deviation of the best-fit (mm): the same sign — a cloud lying on average toward the focus side
    of the reference moves the fitted focus that way too — and metres (paper §4.1.2: the mean
    0.197 mm of Table 5 is subtracted as 0.000197 m)."""
    return float(mean_deviation_mm) * 1e-3


def focus_correction(focus_x, *, thickness, alignment_displacement, nominal_focal_length=FOCAL_LENGTH_M):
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


def derived_quantities(theta, thickness, alignment_displacement, nominal_focal_length):
    """Every reported quantity (SI) of one parameter vector or a stack ``(..., 3)`` of them."""
    theta = np.asarray(theta, dtype=np.float64)
    a, b, c = theta[..., 0], theta[..., 1], theta[..., 2]
    geo = parabola_focus(a, b, c)
    ftt, dx = focus_correction(
        geo["focus_x"],
        thickness=thickness,
        alignment_displacement=alignment_displacement,
        nominal_focal_length=nominal_focal_length,
    )
    return np.stack(
        [a, b, c, geo["vertex_x"], geo["vertex_y"], geo["focus_x"], geo["focus_y"], geo["focal_length"], ftt, dx],
        axis=-1,
    )


def derived_quantity_gradient(theta):
    """Gradient (10 × 3) of :func:`derived_quantities` w.r.t. ``(a, b, c)``, for first-order propagation."""
    a, b, _ = theta
    d_vertex_x = (b * b / (4 * a * a), -b / (2 * a), 1.0)
    d_vertex_y = (b / (2 * a * a), -1 / (2 * a), 0.0)
    d_focus_x = ((b * b - 1) / (4 * a * a), -b / (2 * a), 1.0)
    return np.array(
        [
            (1.0, 0.0, 0.0),
            (0.0, 1.0, 0.0),
            (0.0, 0.0, 1.0),
            d_vertex_x,
            d_vertex_y,
            d_focus_x,
            d_vertex_y,
            (-1 / (4 * a * a), 0.0, 0.0),
            d_focus_x,
            d_focus_x,
        ]
    )


# --------------------------------------------------------------------------------------------------
# Residual models: vertical (the paper) and orthogonal with the rear-face offset (ours)
# --------------------------------------------------------------------------------------------------


class VerticalModel:
    """The paper's fit: residual ``x − (a·y² + b·y + c)`` along x (m)."""

    def __init__(self, y, x):
        self.y, self.x = y, x

    def residuals(self, theta):
        a, b, c = theta
        return self.x - ((a * self.y + b) * self.y + c)

    def jacobian(self, theta):
        return -np.column_stack([self.y * self.y, self.y, np.ones_like(self.y)])


class OrthogonalModel:
    """Geometric fit of the reflective parabola to points ``offset`` behind it along its normal.

    Residual ``d + offset`` (m), where ``d`` is the signed orthogonal distance from the point to the
    parabola ``x = a·s² + b·s + c`` (positive on the focus side), found from the foot point ``s``
    on the curve by Newton's method. By the envelope theorem its derivative w.r.t. the parameters
    at a fixed foot point is ``−n_x·(s², s, 1)`` with ``n_x = 1/√(1 + (2as + b)²)``.
    """

    def __init__(self, y, x, offset):
        self.y = np.ascontiguousarray(y, dtype=np.float64)
        self.x = np.ascontiguousarray(x, dtype=np.float64)
        self.offset = offset
        self._key = None
        self._s = self._nx = None

    def _foot(self, theta):
        key = tuple(theta)
        if key != self._key:
            from .. import _core

            # Newton from the last parameters' foot points (LM's steps are small), else from s = y; each
            # point until its step is below 1e-13 m (30 steps at most), in Rust
            start = self.y if self._s is None else self._s
            if np.all(np.isfinite(theta)):
                self._s, self._nx = _core.parabola_foot(self.y, self.x, [float(v) for v in theta], start)
            else:  # (a diverged step: NaN residuals, which the fit reports as not converged)
                self._s, self._nx = np.full_like(self.y, np.nan), np.full_like(self.y, np.nan)
            self._key = key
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


def gate_distance(y, x, theta, offset):
    """Approximate signed orthogonal distance (m) of points from the curve ``offset`` behind the
    parabola ``theta``: the vertical residual times ``n_x``; exact to first order near the curve,
    cheap and safe for points far away (the floor, the walls)."""
    a, b, c = theta
    nx = 1.0 / np.sqrt(1.0 + (2 * a * y + b) ** 2)
    return (x - ((a * y + b) * y + c)) * nx + offset


# --------------------------------------------------------------------------------------------------
# Levenberg–Marquardt and the covariance of its solution
# --------------------------------------------------------------------------------------------------


def lm_fit(model, theta0):
    """Levenberg–Marquardt fit; returns the solution, raises :class:`FitError` on failure."""
    from scipy.optimize import least_squares  # (imported on the first fit: `import troughscan` stays light)

    res = least_squares(model.residuals, theta0, jac=model.jacobian, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    if res.status <= 0 or not np.all(np.isfinite(res.x)):
        raise FitError(f"Levenberg–Marquardt did not converge: {res.message}")
    return res.x


def covariance(model, theta, n):
    """``s²·(JᵀJ)⁻¹`` at ``theta`` with ``s² = Σr²/(n − 3)`` (via SVD); raises if singular."""
    r = model.residuals(theta)
    J = model.jacobian(theta)
    _, sv, vt = np.linalg.svd(J, full_matrices=False)
    if sv[-1] <= sv[0] * 1e-12:
        raise FitError(
            "degenerate fit: the points do not constrain a, b and c (singular "
            "normal matrix; does the strip span enough of y?)"
        )
    s2 = float(r @ r) / (n - 3)
    return (vt.T / sv**2) @ vt * s2, math.sqrt(float(r @ r) / n)
