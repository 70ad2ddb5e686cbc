"""Strip parabola fits: where the focus of each transversal strip of the reflector is (paper §4.1.2).

The paper (Guidi et al. 2020, §4.1.2, Table 6, Figs. 13–15) cuts 5 cm wide *strips* across the
collector at given z, removes the ribs and the > 3σ outliers, projects each strip onto the x–y
plane, fits ``x = a·y² + b·y + c`` by Levenberg–Marquardt and reads the parabola's *vertex*
(``y = −b/(2a)``) and *focus* (``x = (1 − b² + 4ac)/(4a)``). It then corrects the focus for the
metal and film thickness and the mean displacement left by the alignment, and compares it with the
nominal focal length (1710 mm).

:func:`strip_focus` follows the same steps, with two improvements whose mathematics is in
:mod:`troughscan.focus.parabola`: the rear-face offset is modelled (the default
``method="orthogonal"`` fits the *reflective* parabola; ``"vertical"`` is the paper's fit of the
scanned points), and every fitted quantity has a 1σ uncertainty, optionally checked by a pairs
bootstrap.

Frames and units: the cloud is in the collector frame (x optical axis from the reflective vertex
toward the focus, y up, z along the collector, origin at the reflective vertex), in metres. The fit
parameters are in metres (``a`` in 1/m, ``b`` dimensionless, ``c`` in m); positions and lengths in
the table are in millimetres with ``_mm`` in their names.
"""

from __future__ import annotations

import concurrent.futures
import math
import os
from collections.abc import Callable, Sequence

import numpy as np

from .._validate import finite, points_array, positive
from ..defaults import FOCAL_LENGTH_M, INSPECTION_REPORTING_RANGE_M, MEASUREMENT_SIGMA_MM, REAR_OFFSET_M
from ..errors import InputError
from ..geometry.parts import Part
from .budget import alignment_budget
from .parabola import (
    QUANTITIES,
    FitError,
    OrthogonalModel,
    VerticalModel,
    covariance,
    derived_quantities,
    derived_quantity_gradient,
    gate_distance,
    lm_fit,
)
from .table import FocusTable, StripFit

__all__ = ["PAPER_STRIP_Z", "FocusTable", "StripFit", "strip_focus"]

#: Centres of the paper's eight strips along the collector (m): strip1 … strip8 (§4.1.2, Fig. 13).
PAPER_STRIP_Z = (5.8, 5.0, 3.0, 1.0, -1.0, -3.0, -5.0, -5.8)

METHODS = ("orthogonal", "vertical")

#: Residuals below this (m) are never rejected, so that noise-free data are not clipped on round-off.
_CLIP_FLOOR = 1e-7
_MAX_CLIP_ITERATIONS = 50
#: A fitted focal length outside [nominal / this, nominal × this] is not this collector's parabola
#: (e.g. a flat surface near the vertex that passed the gate) and is reported as an error.
_PLAUSIBLE_FACTOR = 2.0

# The frame check (``check_frame``): what a strip of a trough in the collector frame looks like.
#: Largest |vertex x| (m): after the best-fit the reflective vertex lies on the model's vertex line to
#: within the deviations the inspection reports (±20 mm, its reporting range).
PLAUSIBLE_VERTEX_X = INSPECTION_REPORTING_RANGE_M
#: Largest |vertex y| (m): the vertex y of a parabola turned by φ about z moves by ≈ 2f·φ (60 mm per
#: degree for f = 1.71 m); a load's twist moves it by millimetres (the demo's torsion: < 10 mm), so
#: 50 mm is a frame turned by ~0.8°, not a deformation.
PLAUSIBLE_VERTEX_Y = 0.05
#: Largest relative change of the focal length from the nominal: a trough's focal length deviates by
#: millimetres (the paper: +2.5…+12.5 mm of 1710, < 1 %); 5 % is another collector or a wrong scale.
PLAUSIBLE_FOCAL_CHANGE = 0.05
#: Largest residual RMS (mm): three times the campaign's measurement σ (< 3.2 mm, paper §3.2.1), the
#: paper's threshold of a real deformation; a fit scattering more is not fitting this surface.
PLAUSIBLE_RMS_MM = 3.0 * MEASUREMENT_SIGMA_MM
#: Width (m) of the band around each strip centre in which the point spacing is measured.
_SPACING_PROBE = 0.1
_ALIGN_FIRST = (
    "Is the cloud in the collector frame (x optical axis toward the focus, y up, z along the collector, "
    "origin at the reflective vertex, metres)? Align it to the reference first: `troughscan inspect CLOUD "
    "--reference MODEL` writes aligned.ply (from Python: inspect(cloud, reference).aligned(cloud)); "
    "check_frame=False skips this check"
)


# --------------------------------------------------------------------------------------------------
# The strip fits of a cloud (Table 6)
# --------------------------------------------------------------------------------------------------


def strip_focus(
    cloud,
    z: Sequence[float] | float = PAPER_STRIP_Z,
    width: float = 0.05,
    nominal_focal_length: float = FOCAL_LENGTH_M,
    rear_offset: float = REAR_OFFSET_M,
    alignment_displacement: float = 0.0,
    method: str = "orthogonal",
    parts=None,
    sigma_clip: float | None = 3.0,
    bootstrap: int = 0,
    seed: int = 0,
    *,
    gate: float = 0.1,
    min_points: int = 50,
    alignment=None,
    check_frame: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> FocusTable:
    """Fit a parabola to each strip of a cloud: vertex, focus, focal length (Table 6). Long for its docstring.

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
    alignment : InspectionResult or BestFitPose, optional
        The best-fit that put ``cloud`` into the collector frame (``cloud`` being its aligned cloud):
        with it every strip's Δx (and vertex y) gets the alignment part of its uncertainty budget
        and a total σ (:mod:`troughscan.focus.budget`; ``*_sigma_pose_mm``,
        ``*_alignment_shift_mm``, ``*_sigma_alignment_mm``, ``*_sigma_total_mm``). Without it those
        are NaN: Δx's σ is then the statistical one only, which takes the frame as exact.
    check_frame : bool
        Refuse a cloud that is not in the collector frame instead of returning plausible-looking
        numbers (default True): every fitted strip's reflective vertex must lie within
        :data:`PLAUSIBLE_VERTEX_X` / :data:`PLAUSIBLE_VERTEX_Y` of x = y = 0, its focal length within
        :data:`PLAUSIBLE_FOCAL_CHANGE` of the nominal, its residual RMS below
        :data:`PLAUSIBLE_RMS_MM`; and when no strip could be fitted, none may have failed for a
        reason that points to the frame (no points near the design surface, no parabola opening
        toward the focus, a focal length far from the nominal).
    progress : callable(done, total), optional
        Called after each strip (and the budget), as :func:`troughscan.register_scans` takes it.
        Quiet by default.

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
        no or non-finite ``z``, a non-positive width or focal length, an unknown ``method``, …; a
        ``width`` narrower than the cloud's point spacing or wider than the cloud itself (a width
        given in millimetres); with ``check_frame``, a ``cloud`` not in the collector frame (argument
        ``"cloud"``, with a hint to align it first).

    Notes
    -----
    σ is ``s²·(JᵀJ)⁻¹`` at the solution with ``s²`` the residual variance (n − 3 degrees of
    freedom), propagated to first order; it assumes independent point errors, so correlated
    errors (one scan's systematic range offset, registration error) are not in it. Real strips
    from several scans should be checked with ``bootstrap`` resampling by scan rather than by point.
    """
    pts = points_array(cloud, "cloud")
    zs = _strip_centres(z)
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
        parts = _part_labels(parts, pts.shape[0])
    # per column: NumPy reduces an (N, 3) array along axis 0 several times slower
    lo, hi = (np.array([f(pts[:, k]) for k in range(3)]) for f in (np.min, np.max))
    # Every later step but the budget looks at the points near a strip centre only: pick them once, so that
    # the strips of a 10⁷-point cloud are cut from the few per cent of it within a probe band of a centre.
    near = _near_strips(pts[:, 2], zs, max(width, _SPACING_PROBE) / 2)
    bands, is_shell = pts[near], None if parts is None else _shell_points(parts[near])
    _check_width(bands, zs, width, nominal_focal_length, rear_offset, gate, min_points, float(np.max(hi - lo)))
    thickness = rear_offset if method == "vertical" else 0.0
    steps = len(zs) + (alignment is not None)

    def fit(i, z0):
        row = _cut_strip(bands, z0, width, is_shell, method)
        try:
            _check_strip_points(row, (float(lo[2]), float(hi[2])), width, min_points)
            _fit_strip(
                row,
                row.strip_y,
                row.strip_x,
                offset=rear_offset,
                thickness=thickness,
                nominal_focal_length=nominal_focal_length,
                alignment_displacement=alignment_displacement,
                gate=gate,
                sigma_clip=sigma_clip,
                min_points=min_points,
                bootstrap=bootstrap,
                rng=np.random.default_rng([seed, i]),
            )
        except FitError as exc:
            return _failed(row, str(exc)), exc.frame
        return row, False

    # The strips are independent (each its own points and random stream): fitted in threads (the fits'
    # array work and foot points release the GIL), reported in their order.
    strips, frame_failures = [], []
    workers = min(len(zs), os.cpu_count() or 1)
    with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
        for i, (row, frame) in enumerate(pool.map(fit, range(len(zs)), zs)):
            strips.append(row)
            if frame:
                frame_failures.append(row)
            if progress is not None:
                progress(i + 1, steps)
    if check_frame:
        _check_frame(strips, frame_failures, nominal_focal_length)
    budget = {}
    if alignment is not None:
        budget = alignment_budget(
            strips, pts, alignment, nominal_focal_length=nominal_focal_length, rear_offset=rear_offset
        )
        if progress is not None:
            progress(steps, steps)
    return FocusTable(
        strips=strips,
        method=method,
        width=width,
        nominal_focal_length=nominal_focal_length,
        rear_offset=rear_offset,
        alignment_displacement=alignment_displacement,
        sigma_clip=sigma_clip,
        alignment_budget=budget,
    )


def _near_strips(z: np.ndarray, zs: np.ndarray, half_width: float) -> np.ndarray:
    """Mask of the points whose ``z`` (m) lies within ``half_width`` of a strip centre in ``zs``."""
    # A pass per centre in one reused buffer: a few centres over 10⁷ points, where a search of the
    # sorted centres per point costs several times more (unordered z: a mispredicted branch a level).
    near = np.zeros(z.shape, dtype=bool)
    buf = np.empty(z.shape)
    within = np.empty(z.shape, dtype=bool)
    for c in np.unique(zs):
        np.subtract(z, c, out=buf)
        np.abs(buf, out=buf)
        np.less_equal(buf, half_width, out=within)
        near |= within
    return near


def _check_width(pts, zs, width, nominal_focal_length, rear_offset, gate, min_points, extent) -> None:
    """Refuse a strip ``width`` (m) that cannot mean a strip of this cloud: wider than the cloud's largest
    ``extent`` (m; a width in millimetres), or narrower than the spacing of the points on the shell.
    ``pts``: the cloud's points within ``max(width, 0.1 m)/2`` of a strip centre (the probe bands).

    The spacing is measured around each strip centre in a probe band ``max(width, 0.1 m)`` wide (a
    band that holds many points at any scanner resolution): n points near the design surface over an
    arc of length L in a band of width P have spacing ``s ≈ √(P·L/n)`` (uniform density); when the
    median over the strips exceeds ``width``, a strip would hold at most one row of points.
    """
    if width > extent:
        raise InputError(
            "width",
            f"{width:g} m is wider than the whole cloud ({extent:.3g} m at most): widths are in metres "
            "(the paper's strips are 0.05 = 5 cm)",
        )
    probe = max(width, _SPACING_PROBE)
    near = np.abs(gate_distance(pts[:, 1], pts[:, 0], (1.0 / (4.0 * nominal_focal_length), 0.0, 0.0), rear_offset))
    on_shell = pts[near <= gate]
    spacings = []
    for z0 in zs:
        y = on_shell[np.abs(on_shell[:, 2] - z0) <= probe / 2, 1]
        if y.size < min_points:
            continue
        arc = float(np.ptp(y)) * math.sqrt(1.0 + (float(np.max(np.abs(y))) / (2.0 * nominal_focal_length)) ** 2)
        spacings.append(math.sqrt(probe * arc / y.size))
    if spacings and float(np.median(spacings)) > width:
        raise InputError(
            "width",
            f"{width:g} m is narrower than the point spacing (≈ {float(np.median(spacings)):.3g} m on the "
            "shell): a strip would hold at most one row of points; widths are in metres (0.05 = 5 cm)",
        )


def _check_frame(strips, frame_failures, nominal_focal_length) -> None:
    """Raise :class:`InputError` (``"cloud"``, with the hint to align first) when a fitted strip does not
    look like a strip of the trough in the collector frame, or when nothing was fitted and some strip
    found no points near the design surface."""
    bad = []
    for s in strips:
        if not s.ok:
            continue
        why = []
        if abs(s.vertex_x_mm) > 1e3 * PLAUSIBLE_VERTEX_X:
            why.append(f"vertex x {s.vertex_x_mm:.1f} mm (|x| ≤ {1e3 * PLAUSIBLE_VERTEX_X:g})")
        if abs(s.vertex_y_mm) > 1e3 * PLAUSIBLE_VERTEX_Y:
            why.append(f"vertex y {s.vertex_y_mm:.1f} mm (|y| ≤ {1e3 * PLAUSIBLE_VERTEX_Y:g})")
        change = s.focal_length_mm / (1e3 * nominal_focal_length) - 1.0
        if abs(change) > PLAUSIBLE_FOCAL_CHANGE:
            why.append(f"focal length {s.focal_length_mm:.1f} mm ({100 * change:+.1f} % of the nominal)")
        if s.rms_mm > PLAUSIBLE_RMS_MM:
            why.append(f"residual RMS {s.rms_mm:.1f} mm (≤ {PLAUSIBLE_RMS_MM:g})")
        if why:
            bad.append(f"z = {s.z_m:g} m: " + ", ".join(why))
    if bad:
        raise InputError(
            "cloud", "the strips do not lie on a trough near the design: " + "; ".join(bad) + ". " + _ALIGN_FIRST
        )
    if frame_failures and not any(s.ok for s in strips):
        raise InputError(
            "cloud", f"no strip could be fitted ({frame_failures[0].error.split('. Is the cloud')[0]}). {_ALIGN_FIRST}"
        )


def _strip_centres(z) -> np.ndarray:
    """The strip centres ``z`` (m) as a non-empty finite 1-D array; raises :class:`InputError`."""
    zs = np.atleast_1d(np.asarray(z, dtype=np.float64)) if not isinstance(z, str) else None
    if zs is None or zs.ndim != 1 or zs.size == 0:
        raise InputError("z", f"expected one or more strip centres (m), got {z!r}")
    if not np.isfinite(zs).all():
        raise InputError("z", f"contains NaN or inf: {z!r}")
    return zs


def _part_labels(parts, n: int) -> np.ndarray:
    """The :class:`Part` labels of the ``n`` points as an array; raises :class:`InputError`."""
    parts = np.asarray(parts)
    if parts.shape != (n,) or not np.issubdtype(parts.dtype, np.integer):
        raise InputError(
            "parts", f"expected ({n},) integer part labels, got {parts.dtype} array of shape {parts.shape}"
        )
    return parts


def _shell_points(parts: np.ndarray) -> np.ndarray:
    """Which points are shell by their :class:`Part` label (``parts`` checked by :func:`_part_labels`)."""
    return np.isin(parts, [int(p) for p in Part.shell()])


# --------------------------------------------------------------------------------------------------
# One strip, in the paper's order: cut it, drop the ribs, keep the points near the nominal surface,
# reject the outliers, fit the parabola, read its vertex and focus, correct the focus; each with 1σ
# --------------------------------------------------------------------------------------------------


def _cut_strip(pts, z0, width, is_shell, method) -> StripFit:
    """The row of the strip ``|z − z0| ≤ width/2`` with its shell points projected on the x–y plane.

    Points that are not shell by their part label (``is_shell`` False: ribs, floor, walls) are
    counted in ``parts_removed`` and left out of ``strip_y``, ``strip_x``.
    """
    row = StripFit(z_m=float(z0), method=method)
    in_strip = np.abs(pts[:, 2] - z0) <= width / 2
    row.points_in_strip = int(in_strip.sum())
    if is_shell is not None:
        row.parts_removed = int((in_strip & ~is_shell).sum())
        in_strip &= is_shell
    sel = pts[in_strip]
    row.strip_y, row.strip_x = sel[:, 1].copy(), sel[:, 0].copy()
    row.inlier = np.zeros(sel.shape[0], dtype=bool)
    return row


def _check_strip_points(row: StripFit, cloud_z: tuple[float, float], width, min_points) -> None:
    """Raise :class:`FitError` when the strip is empty or has fewer than ``min_points`` shell points
    (``cloud_z``: the cloud's z range, m, for the message)."""
    if row.points_in_strip == 0:
        raise FitError(
            f"empty z range: no points within z = {row.z_m:g} ± {width / 2:g} m (the cloud "
            f"spans z = {cloud_z[0]:.3f} … {cloud_z[1]:.3f} m)"
        )
    if row.strip_y.size < min_points:
        raise FitError(
            f"too few points: {row.strip_y.size} shell points in the strip, need "
            f"at least {min_points} (widen the strip?)"
        )


def _fit_strip(
    row,
    y,
    x,
    *,
    offset,
    thickness,
    nominal_focal_length,
    alignment_displacement,
    gate,
    sigma_clip,
    min_points,
    bootstrap,
    rng,
):
    """Fill ``row`` (a :class:`StripFit`) from the strip's projected points ``y``, ``x`` (m)."""
    a_nominal = 1.0 / (4.0 * nominal_focal_length)
    near = _near_nominal_surface(y, x, a_nominal, offset, nominal_focal_length, gate, min_points)
    make_model, theta0 = _residual_model(row.method, y[near], x[near], a_nominal, offset)
    every_candidate = np.ones(int(near.sum()), dtype=bool)
    theta, inlier = _clean(make_model(every_candidate), make_model, theta0, sigma_clip, min_points)
    _check_plausible(theta, nominal_focal_length)
    n = int(inlier.sum())
    cov, rms = covariance(make_model(inlier), theta, n)

    row.inlier = np.zeros(y.size, dtype=bool)
    row.inlier[np.flatnonzero(near)[inlier]] = True
    row.residual = (
        gate_distance(y, x, theta, offset)
        if row.method == "orthogonal"
        else x - ((theta[0] * y + theta[1]) * y + theta[2])
    )
    row.residual[near] = make_model(every_candidate).residuals(theta)
    row.points_used = n
    row.outliers_removed = int(y.size - n)
    row.rms_mm = rms * 1e3
    corr = dict(
        thickness=thickness, alignment_displacement=alignment_displacement, nominal_focal_length=nominal_focal_length
    )
    _record_quantities(row, theta, cov, corr, make_model, inlier, bootstrap, rng)


def _near_nominal_surface(y, x, a_nominal, offset, nominal_focal_length, gate, min_points) -> np.ndarray:
    """The candidates: points within ``gate`` (m) of the nominal rear surface; raises :class:`FitError`
    when fewer than ``min_points`` are (the cloud is not in the collector frame)."""
    near = np.abs(gate_distance(y, x, (a_nominal, 0.0, 0.0), offset)) <= gate
    if near.sum() < min_points:
        raise FitError(
            f"no parabola here: only {int(near.sum())} of {y.size} strip points lie within "
            f"{gate * 1e3:g} mm of the nominal rear surface ({offset * 1e3:g} mm behind "
            f"x = y²/(4·{nominal_focal_length:g} m)); need {min_points}. Is the cloud in the "
            "collector frame (x optical axis toward the focus, y up, z along, origin at the "
            "reflective vertex, metres)?",
            frame=True,
        )
    return near


def _residual_model(method, yc, xc, a_nominal, offset):
    """``(make_model, theta0)``: the residual model of ``method`` over a mask or indices of the
    candidates ``yc``, ``xc`` (m), and the nominal parabola as the start of the fit."""
    if method == "orthogonal":

        def make_model(mask):
            return OrthogonalModel(yc[mask], xc[mask], offset)

        theta0 = np.array([a_nominal, 0.0, 0.0])
    else:

        def make_model(mask):
            return VerticalModel(yc[mask], xc[mask])

        theta0 = np.array([a_nominal, 0.0, -offset])
    return make_model, theta0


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
            theta = lm_fit(make_model(inlier), theta)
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
                raise FitError(
                    f"only {int(new.sum())} points left after {sigma_clip:g}σ outlier "
                    f"rejection; need at least {min_points}"
                )
            if np.array_equal(new, inlier):
                break
            inlier = new
    return lm_fit(make_model(inlier), theta), inlier


def _check_plausible(theta, nominal_focal_length) -> None:
    """Raise :class:`FitError` unless ``theta`` opens toward the focus with a focal length near the nominal."""
    if not theta[0] > 0:
        raise FitError(
            f"degenerate fit: a = {theta[0]:.4g} 1/m ≤ 0, no parabola opening toward +x (the focus side)", frame=True
        )
    focal_length = 1.0 / (4.0 * theta[0])
    if not nominal_focal_length / _PLAUSIBLE_FACTOR <= focal_length <= (nominal_focal_length * _PLAUSIBLE_FACTOR):
        raise FitError(
            f"no parabola of this collector: the fitted focal length "
            f"{focal_length:.4g} m is not within a factor {_PLAUSIBLE_FACTOR:g} of "
            f"the nominal {nominal_focal_length:g} m (a flat or foreign surface "
            "cut by the gate?)",
            frame=True,
        )


def _record_quantities(row, theta, cov, corr, make_model, inlier, bootstrap, rng) -> None:
    """Set the vertex, focus, focal length and corrected focus of ``row`` with their covariance σ
    and, when ``bootstrap`` > 0, their pairs-bootstrap σ over the ``inlier`` candidates."""
    n = int(inlier.sum())
    values = derived_quantities(theta, **corr)
    grad = derived_quantity_gradient(theta)
    sigmas = np.sqrt(np.einsum("ij,jk,ik->i", grad, cov, grad))
    boot = np.full(values.size, np.nan)
    if bootstrap:
        samples = []
        used = np.flatnonzero(inlier)
        for _ in range(bootstrap):
            try:
                samples.append(lm_fit(make_model(used[rng.integers(0, n, n)]), theta))
            except FitError:
                continue
        if len(samples) >= 2:
            boot = np.std(derived_quantities(np.array(samples), **corr), axis=0, ddof=1)
        row.bootstrap = len(samples)
    for (stem, unit, scale), v, s, sb in zip(QUANTITIES, values, sigmas, boot):
        setattr(row, stem + unit, float(v * scale))
        setattr(row, stem + "_sigma" + unit, float(s * scale))
        setattr(row, stem + "_sigma_boot" + unit, float(sb * scale))


def _failed(row: StripFit, message: str) -> StripFit:
    """A copy of ``row`` with every fitted number NaN, no inliers, and ``error`` set."""
    out = StripFit(
        z_m=row.z_m,
        method=row.method,
        points_in_strip=row.points_in_strip,
        parts_removed=row.parts_removed,
        error=message,
    )
    out.strip_y, out.strip_x = row.strip_y, row.strip_x
    out.inlier = np.zeros(row.strip_y.size, dtype=bool)
    out.outliers_removed = 0
    return out
