"""The uncertainty budget of the focus displacement Δx: its statistical part and its alignment part.

Δx (paper §4.1.2, Table 6) is read from the focus of each strip's parabola in the frame the rigid
best-fit chose (paper §4.1.1). Its statistical σ (:mod:`troughscan.focus.parabola`, the strip fit's
covariance) says how well the points fix the parabola *in that frame*. It says nothing about the
frame, and the frame is the larger error: a rigid fit of a non-rigid shape absorbs part of the shape
into the pose. A reflector whose focal length grew by ``Δf(z)`` (the paper's +2.5…+12.5 mm) lies
behind its model at the rims and not at the vertex; the best-fit balances the deviations by moving
the whole cloud toward the focus, and every strip's vertex — so its focus, so Δx — moves with it
(on the demo by 1–2 mm, ten times the statistical σ).

The alignment part here has two terms, per strip:

* **pose**: the best-fit's statistical pose covariance ``s²·H⁺``
  (:class:`troughscan.inspection.BestFitPose`) propagated to the strip's vertex: its x (for Δx) and
  y (the axis) under the six parameters (the vertex moves with the material and, when the parabola
  turns about z, along the curve). With millions of points this is micrometres.
* **absorbed shift** (a model-based estimate): the rigid motion a least-squares fit takes up from the
  focal-length change the strips measure. The model is the measured reflector relative to the
  design, with its vertex line held where the design has it: a point of the shell at ``(y, z)`` lies
  ``d = u_x·n_x`` from the design along its normal, ``u_x = (y²/4)·(1/f(z) − 1/f₀)`` (the
  :class:`~troughscan.collector.loads.FocalLengthChange` field), ``f(z)`` interpolated between the
  strips' fitted focal lengths (constant beyond the end strips). A rigid fit of that deviation over
  the shell points of the cloud moves the cloud by ``θ = −H⁺ Σ Jᵢ dᵢ`` (``Jᵢ = [(pᵢ − c) × nᵢ, nᵢ]``,
  H the best-fit's own normal matrix, so its weights are the fit's). The shift of each strip's vertex
  under θ is what the frame put into Δx (and into the vertex y) under that model.

The absorbed shift is not subtracted: whether the real vertex line stayed where the model has it is
what a rigid fit cannot observe (the datum), and a real collector's deviation is not only a
focal-length change. It enters the budget as one standard uncertainty — more than a rectangular
``|shift|/√3``, because the model is first order and blind to other smooth deformations — and
``σ_alignment = √(σ_pose² + shift²)``, ``σ_total = √(σ_statistical² + σ_alignment²)``.

Frames and units: the cloud and the pose are in the collector (reference) frame, metres; the
budget's numbers are in millimetres with ``_mm`` in their names.
"""

from __future__ import annotations

import numpy as np

from .. import _core
from ..errors import InputError

__all__ = ["SHELL_BAND", "alignment_budget"]

#: Half-width (m) of the band around the design's rear surface whose points are the shell in the
#: absorption model: wider than the deformations it models (the paper's deviations are within
#: ±20 mm), narrow enough that ribs (0.25 m deep) put only their first 3 cm into it.
SHELL_BAND = 0.03

#: The cloud's shell points must number this fraction … this multiple of the points the best-fit
#: used (the trace of its normal matrix), else it is not the cloud that was fitted.
_POINTS_RATIO = (0.5, 1.5)


def alignment_budget(strips, cloud: np.ndarray, pose, *, nominal_focal_length: float, rear_offset: float) -> dict:
    """Fill the alignment part of each fitted strip's Δx and vertex-y budget; return the model's facts.

    Parameters
    ----------
    strips : sequence of StripFit
        The strips fitted on ``cloud`` (those with ``error`` set are left alone). Each gets
        ``delta_x_sigma_pose_mm``, ``delta_x_alignment_shift_mm``, ``delta_x_sigma_alignment_mm``,
        ``delta_x_sigma_total_mm`` and the same four for ``vertex_y``.
    cloud : (N, 3) float64
        The aligned cloud the strips were cut from (collector frame, m): the cloud the best-fit used,
        mapped by its ``T_reference_cloud``.
    pose : BestFitPose or InspectionResult
        Anything with ``rotation_center`` (3,), ``information`` (6, 6) and ``covariance`` (6, 6) in
        the parameters of :data:`troughscan.inspection.PARAMETERS` (rad about the center, m).
    nominal_focal_length, rear_offset : float
        The design focal length f₀ and the scanned face's offset behind the reflective one (m).

    Returns
    -------
    dict
        ``absorbed_pose`` (the six parameters θ of the modelled absorption: rad, m),
        ``shell_points`` (points of the model), ``focal_length_knots_m`` (the ``(z, f)`` used), the
        model in words.

    Raises
    ------
    InputError
        ``pose`` lacks the matrices, or ``cloud`` is not the cloud the best-fit used (its shell
        points are far fewer or more than the fit's).
    """
    c, H, C = _pose_matrices(pose)
    fitted = [s for s in strips if s.ok]
    if not fitted:
        return {}
    z_knots = np.array([s.z_m for s in fitted])
    f_knots = np.array([s.focal_length_mm for s in fitted]) * 1e-3
    order = np.argsort(z_knots)
    z_knots, f_knots = z_knots[order], f_knots[order]

    # The deviation of the measured reflector from the design, vertex line held (module notes), summed
    # over the shell points in one pass (Rust): their number and Σ Jᵢ dᵢ.
    shell_points, jtd = _core.absorbed_motion_rhs(
        np.ascontiguousarray(cloud, dtype=np.float64),
        float(nominal_focal_length),
        float(rear_offset),
        SHELL_BAND,
        np.ascontiguousarray(z_knots, dtype=np.float64),
        np.ascontiguousarray(f_knots, dtype=np.float64),
        [float(v) for v in c],
    )
    fit_points = float(np.trace(H[3:, 3:]))
    if not _POINTS_RATIO[0] * fit_points <= shell_points <= _POINTS_RATIO[1] * fit_points:
        raise InputError(
            "alignment",
            f"the cloud has {shell_points} shell points but the best-fit used {fit_points:.0f}: pass the "
            "aligned cloud of the inspection this pose comes from (InspectionResult.aligned(cloud))",
        )
    theta = -_pinv(H) @ jtd

    for s in fitted:
        vertex = np.array([s.vertex_x_mm * 1e-3, s.vertex_y_mm * 1e-3, s.z_m])
        for stem, sigma_stat, axis in (
            ("delta_x", s.delta_x_sigma_mm, 0),
            ("vertex_y", s.vertex_y_sigma_mm, 1),
        ):
            g = _vertex_gradient(vertex - c, axis, s.focal_length_mm * 1e-3)
            shift = 1e3 * float(g @ theta)
            sigma_pose = 1e3 * float(np.sqrt(max(g @ C @ g, 0.0)))
            sigma_alignment = float(np.hypot(sigma_pose, shift))
            setattr(s, f"{stem}_sigma_pose_mm", sigma_pose)
            setattr(s, f"{stem}_alignment_shift_mm", shift)
            setattr(s, f"{stem}_sigma_alignment_mm", sigma_alignment)
            setattr(s, f"{stem}_sigma_total_mm", float(np.hypot(sigma_stat, sigma_alignment)))
    return {
        "model": (
            "rigid motion a least-squares best-fit absorbs from the measured focal-length change f(z) with "
            "the vertex line held at the design (u_x = y²/4·(1/f(z) − 1/f0)); its shift of each strip's "
            "vertex is the alignment shift, counted as one standard uncertainty"
        ),
        "absorbed_pose": theta.tolist(),
        "absorbed_pose_units": "rad about rotation_center_m, then m",
        "rotation_center_m": c.tolist(),
        "shell_points": int(shell_points),
        "focal_length_knots_m": [[float(a), float(b)] for a, b in zip(z_knots, f_knots)],
    }


def _pose_matrices(pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rotation_center, information, covariance)`` of ``pose`` as float64 arrays, or :class:`InputError`."""
    try:
        c = np.asarray(pose.rotation_center, dtype=np.float64)
        H = np.asarray(pose.information, dtype=np.float64)
        C = np.asarray(pose.covariance, dtype=np.float64)
    except AttributeError:
        raise InputError(
            "alignment", f"expected the inspection's result or BestFitPose, got {type(pose).__name__}"
        ) from None
    if c.shape != (3,) or H.shape != (6, 6) or C.shape != (6, 6):
        raise InputError("alignment", "rotation_center must be (3,), information and covariance (6, 6)")
    if not (np.isfinite(c).all() and np.isfinite(H).all() and np.isfinite(C).all()):
        raise InputError("alignment", "the pose's matrices contain NaN or inf")
    return c, H, C


def _pinv(H: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of the normal matrix after Jacobi scaling (rotations in rad and translations in
    m differ in scale by the cloud's size); directions below 1e-9 of the largest are left out."""
    scale = np.sqrt(np.clip(np.diag(H), 1e-300, None))
    Hs = H / np.outer(scale, scale)
    return np.linalg.pinv(Hs, rcond=1e-9, hermitian=True) / np.outer(scale, scale)


def _vertex_gradient(r: np.ndarray, axis: int, focal_length: float) -> np.ndarray:
    """Gradient (6,) w.r.t. ``(ω, t)`` of the strip vertex's x (``axis`` 0) or y (1) under a small rigid
    motion, ``r`` the vertex relative to the rotation center (m).

    The vertex moves with the material, ``e·(ω × r + t)``, whose gradient is ``(r × e, e)`` since
    ``e·(ω × r) = ω·(r × e)``; and a turn ω_z of the parabola about z moves its vertex (where the
    slope is zero) along the curve to the point that had slope ω_z, ``y = 2f·ω_z``: +2f in y, second
    order in x (and in the focus x = vertex x + f).
    """
    e = np.zeros(3)
    e[axis] = 1.0
    g = np.concatenate([np.cross(r, e), e])
    if axis == 1:
        g[2] += 2.0 * focal_length
    return g
