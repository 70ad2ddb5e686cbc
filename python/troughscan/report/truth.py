"""The known truth of the simulated study: what each step planted beside what it recovered.

Only a simulation can show this (paper §3 has no ground truth): the scans carry each point's true
hit point and part, the campaign each scan's true pose, the as-built collector its planted dents
and focal lengths. Compared here: the registered poses, the best-fit transform, the deviation of
every analysed point, the dents, the strip focal lengths and the strips' Δx against their uncertainty
budget (statistical and alignment parts, :mod:`troughscan.focus.budget`).

Frames: world = the reference scan's approximate pose frame (what registration gives); collector =
the reference frame. Lengths in mm in the returned dictionaries, angles in degrees.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..focus.strips import strip_focus
from ..geometry.parts import Part
from ..geometry.transforms import apply, invert, rotation_angle_deg

__all__ = [
    "DELTA_X_COVERAGE_K",
    "SHAPE_COVERAGE_K",
    "best_fit_frame",
    "known_truth",
    "merged_truth",
    "optics_truth",
    "pose_error",
    "surface_truth",
    "transverse_and_axial_slopes",
    "true_collector_pose",
]

#: Coverage factor of the Δx check: the error must lie within k total standard uncertainties. k = 2 is
#: the usual expanded uncertainty (≈ 95 % two-sided for a normal error); the budget counts the
#: modelled alignment shift as one standard uncertainty, so a shift predicted exactly uses one of the two.
DELTA_X_COVERAGE_K = 2.0


def merged_truth(scans, kept):
    """The true hit point (collector frame) and part of every merged point, in merge order: ``kept``
    is the merge's :func:`~troughscan.registration.kept_indices` (stride 1).

    Scan by scan (one scan's truth in hand at a time, e.g. read back from a ScanStore), copied straight
    into the preallocated outputs."""
    n = sum(int(i.size) for i in kept)
    pts, parts = np.empty((n, 3), dtype=np.float64), None
    start = 0
    for s, idx in zip(scans, kept):
        stop = start + int(idx.size)
        pts[start:stop] = s.truth.point_world[idx]
        part = s.truth.part[idx]
        parts = np.empty(n, dtype=part.dtype) if parts is None else parts
        parts[start:stop] = part
        start = stop
        del s
    return pts, parts


def pose_error(T_est: np.ndarray, T_true: np.ndarray, probe: np.ndarray) -> dict:
    """Rotation error (deg) and the largest displacement of the probe points (mm)."""
    dT = invert(T_true) @ T_est
    disp = np.linalg.norm(apply(T_est, probe) - apply(T_true, probe), axis=1)
    return {
        "rotation_deg": rotation_angle_deg(dT[:3, :3]),
        "max_displacement_mm": 1e3 * float(disp.max()),
        "translation_mm": 1e3 * float(np.linalg.norm(dT[:3, 3])),
    }


def known_truth(
    scans, reg, ins, foc, reference, truth_points, truth_parts, as_built, collector, fkw, reference_scan: int
) -> dict:
    """Planted vs recovered: poses, best-fit transform, dents, focal lengths.

    ``reference_scan`` is the 0-based index of the scan whose frame the registration is in;
    ``fkw`` the keyword arguments the measurement's :func:`strip_focus` was given.
    """
    probe = _probe_points(collector)
    T_true = [s.truth.T_world_scan for s in scans]
    poses = _registration_truth(scans, reg, T_true, probe, reference_scan)
    T_collector_world = true_collector_pose(scans, reference_scan)
    bestfit = pose_error(ins.T_reference_cloud, T_collector_world, apply(invert(T_collector_world), probe))

    # Deviation truth: signed distance of the noise-free hit points to the reference, both with
    # the ideal alignment and with the alignment the best-fit found (which absorbs part of the
    # as-built shape: the rigid fit of a non-rigid deviation). "measured − as aligned" is then
    # what the measurement itself (noise, artifacts, registration) adds.
    T_align_error = best_fit_frame(scans, ins, reference_scan)
    truth_aligned = apply(T_align_error, truth_points)
    index = ins.reference_index if ins.reference_index is not None else _reference_index(reference)
    dents = _dent_truth(as_built, collector, ins, index, truth_points, truth_aligned, truth_parts)
    err = _deviation_error(ins, index, truth_aligned)
    strips = _focus_truth(foc, as_built, truth_points, truth_aligned, truth_parts, fkw)
    return {
        "delta_x_budget": _delta_x_coverage(strips),
        "registration": poses,
        "bestfit": bestfit,
        "dents": dents,
        "focus": strips,
        "deviation_error": {
            "mean_mm": 1e3 * float(err.mean()),
            "sigma_mm": 1e3 * float(err.std()),
            "median_abs_mm": 1e3 * float(np.median(np.abs(err))),
            "points": int(err.size),
            "note": "measured minus true deviation of the analysed points, both at the best-fit alignment",
        },
        "as_built": as_built.to_dict(),
    }


def true_collector_pose(scans, reference_scan: int) -> np.ndarray:
    """``T_collector_world`` (4×4): the world (registration) frame is the reference scan's
    approximate pose; the true map to the collector frame follows from that scan's true pose."""
    return scans[reference_scan].truth.T_world_scan @ invert(scans[reference_scan].T_world_scan)


def best_fit_frame(scans, ins, reference_scan: int) -> np.ndarray:
    """``T_aligned_collector`` (4×4): the true collector frame → the frame the best-fit put the cloud in
    (the aligned cloud, the surface fitted to it); the identity for a perfect alignment."""
    return ins.T_reference_cloud @ invert(true_collector_pose(scans, reference_scan))


def _probe_points(collector) -> np.ndarray:
    """Nine points on the reflective surface (collector frame, m): both rims and the vertex line, at
    both ends and the middle; a pose error is judged by how far it moves them."""
    half = collector.length / 2
    w = collector.aperture / 2
    return np.array([[collector.surface_x(y), y, z] for y in (-w, 0.0, w) for z in (-half, 0.0, half)])


def _registration_truth(scans, reg, T_true, probe, reference_scan: int) -> list:
    """Each scan's registered pose relative to the reference scan against the true relative pose."""
    poses = []
    for k, s in enumerate(scans):
        T_true_rel = invert(T_true[reference_scan]) @ T_true[k]
        e = pose_error(reg.T_reference_scan(k), T_true_rel, apply(invert(T_true[k]), probe))
        poses.append({"scan": s.name, **e})
    return poses


def _dent_truth(as_built, collector, ins, index, truth_points, truth_aligned, truth_parts) -> list:
    """Each planted dent: true and measured mean deviation of the rear-face points near its centre."""
    dents = []
    z, rear = truth_points[:, 2], ins.analyzed & (truth_parts == Part.REAR)
    for d in as_built.dents:
        yc, zc = d.center_yz
        # Rear-face points whose surface coordinates lie within half the dent radius of its centre
        # (a point's surface z is its z: those that near in z are the only candidates).
        near = np.flatnonzero((np.abs(z - zc) < 0.5 * d.radius) & rear)
        ys, zs, _ = collector.surface_coordinates(truth_points[near])
        arc = np.abs(collector.arc_length(ys) - collector.arc_length(np.asarray(yc)))
        inside = near[np.hypot(arc, zs - zc) < 0.5 * d.radius]
        n = int(inside.size)

        def mean_mm(v, n=n):
            return 1e3 * float(np.nanmean(v)) if n else None

        dents.append(
            {
                "center_yz_m": [yc, zc],
                "radius_m": d.radius,
                "amplitude_mm": 1e3 * d.amplitude,
                "points": n,
                "true_mean_deviation_mm": mean_mm(index.closest_points(truth_points[inside]).signed_distance),
                "true_mean_deviation_as_aligned_mm": mean_mm(
                    index.closest_points(truth_aligned[inside]).signed_distance
                ),
                "measured_mean_deviation_mm": mean_mm(ins.deviation[inside]),
                "measured_sigma_mm": 1e3 * float(np.nanstd(ins.deviation[inside])) if n else None,
            }
        )
    return dents


def _deviation_error(ins, index, truth_aligned) -> np.ndarray:
    """Measured minus true deviation (m) over (a fixed subsample of at most 10⁶ of) the analysed points."""
    analyzed = np.flatnonzero(ins.analyzed & np.isfinite(ins.deviation))
    analyzed = analyzed[:: max(1, analyzed.size // 1_000_000)]
    true_dev_aligned = index.closest_points(truth_aligned[analyzed]).signed_distance
    ok = np.isfinite(true_dev_aligned)
    return ins.deviation[analyzed][ok] - true_dev_aligned[ok]


def _focus_truth(foc, as_built, truth_points, truth_aligned, truth_parts, fkw) -> list:
    """Focal lengths and Δx per strip: planted; the same fit on the noise-free points (ideal alignment,
    and as aligned); the measurement with its budget.

    The noise-free fits drop the ribs by their labels and clip no outliers: noise-free, a dent would
    otherwise be clipped as an outlier while the measurement cannot tell it from noise. The planted
    Δx is the noise-free fit's at the ideal alignment (the as-built reflector's focus in the true
    collector frame, its dents and the load included), with no alignment displacement to subtract;
    "as aligned" minus planted is what the best-fit's frame put into Δx.
    """
    truth_kw = {**fkw, "alignment_displacement": 0.0, "parts": truth_parts, "sigma_clip": None}
    fit_ideal = strip_focus(truth_points, **truth_kw)
    fit_aligned = strip_focus(truth_aligned, **truth_kw)
    strips = []
    for row, ideal, al in zip(foc.strips, fit_ideal.strips, fit_aligned.strips):
        strips.append(
            {
                "z_m": row.z_m,
                "planted_focal_length_mm": 1e3 * float(as_built.focal_length_at(row.z_m)),
                "noise_free_fit_focal_length_mm": ideal.focal_length_mm,
                "noise_free_fit_as_aligned_mm": al.focal_length_mm,
                "measured_focal_length_mm": row.focal_length_mm,
                "measured_sigma_mm": row.focal_length_sigma_mm,
                "error_vs_noise_free_as_aligned_mm": row.focal_length_mm - al.focal_length_mm,
                "error_vs_planted_mm": row.focal_length_mm - 1e3 * float(as_built.focal_length_at(row.z_m)),
                **_delta_x_truth(row, ideal, al),
            }
        )
    return strips


def _delta_x_truth(row, ideal, aligned) -> dict:
    """One strip's Δx: planted, as aligned (noise-free), measured, and the measured error against the
    budget (mm); the error in total σ."""
    error = row.delta_x_mm - ideal.delta_x_mm
    total = row.delta_x_sigma_total_mm
    return {
        "planted_delta_x_mm": ideal.delta_x_mm,
        "noise_free_as_aligned_delta_x_mm": aligned.delta_x_mm,
        "measured_delta_x_mm": row.delta_x_mm,
        "delta_x_error_mm": error,
        "delta_x_frame_error_mm": aligned.delta_x_mm - ideal.delta_x_mm,
        "delta_x_sigma_statistical_mm": row.delta_x_sigma_mm,
        "delta_x_alignment_shift_mm": row.delta_x_alignment_shift_mm,
        "delta_x_sigma_alignment_mm": row.delta_x_sigma_alignment_mm,
        "delta_x_sigma_total_mm": total,
        "delta_x_error_in_total_sigma": error / total if np.isfinite(total) and total > 0 else float("nan"),
    }


def _delta_x_coverage(strips: list) -> dict:
    """Whether the budget covers every strip's Δx error: ``|error| ≤ k·σ_total``, k =
    :data:`DELTA_X_COVERAGE_K`; and, for contrast, with the statistical σ alone."""
    ok = [s for s in strips if np.isfinite(s["delta_x_error_mm"])]
    k = DELTA_X_COVERAGE_K
    covered = [abs(s["delta_x_error_mm"]) <= k * s["delta_x_sigma_total_mm"] for s in ok]
    statistical = [abs(s["delta_x_error_mm"]) <= k * s["delta_x_sigma_statistical_mm"] for s in ok]
    return {
        "coverage_factor_k": k,
        "strips": len(ok),
        "covered_by_total_sigma": int(sum(covered)),
        "covered_by_statistical_sigma": int(sum(statistical)),
        "all_covered": bool(ok) and all(covered),
        "max_error_in_total_sigma": max((abs(s["delta_x_error_in_total_sigma"]) for s in ok), default=float("nan")),
        "note": (
            "measured minus planted Δx (the noise-free fit of the as-built reflector in the true frame) "
            "against k × the total σ (statistical ⊕ alignment)"
        ),
    }


def _reference_index(reference):
    """The MeshIndex of the reference prepared as the inspection prepares it (same sign)."""
    from ..inspection.reference import prepare_reference

    _, index, _ = prepare_reference(reference, warn=False)
    return index


#: Coverage factor of the surface's and the optics' truth checks, as for Δx: the fraction of grid nodes
#: whose error lies within k of the model's σ (≈ 95 % expected for a calibrated normal posterior), and
#: whether the measured γ lies within k of its stated uncertainty of the planted surface's γ.
SHAPE_COVERAGE_K = 2.0


def transverse_and_axial_slopes(grid) -> tuple[np.ndarray, np.ndarray]:
    """The slope deviations SDx (transverse, ``cos φ·∂d/∂y``, ``tan φ = y/(2f)``) and SDy (axial,
    ``∂d/∂z``) of a :class:`~troughscan.surface.DeviationGrid` at its nodes (rad), as grid.py defines them."""
    cos_phi = 1.0 / np.sqrt(1.0 + (grid.y / (2.0 * grid.focal_length)) ** 2)
    return cos_phi[:, None] * grid.slope_y, grid.slope_z.copy()


def surface_truth(fitted, sigma: dict, planted, *, statistics: dict | None = None) -> dict:
    """The fitted surface against the planted one on the same nodes (both in the best-fit's frame).

    Parameters
    ----------
    fitted : DeviationGrid
        The surface model's mean (m, m/m).
    sigma : dict
        The model's pointwise posterior σ at the same nodes: ``deviation`` (m), ``sdx`` and ``sdy`` (rad).
    planted : DeviationGrid
        :func:`~troughscan.collector.planted_surface.planted_surface` on the same nodes, expressed in
        the best-fit's frame (:func:`best_fit_frame`).
    statistics : dict, optional
        The model's own module statistics (RMS SDx/SDy with σ, mrad), reported beside the planted ones.

    Returns
    -------
    dict
        RMS and largest deviation error (mm), slope errors (mrad), the fractions of nodes within 1σ and
        :data:`SHAPE_COVERAGE_K`·σ, and the RMS SDx/SDy (area-weighted) of the fitted mean and of the
        planted surface over the same nodes (mrad).
    """
    if fitted.deviation.shape != planted.deviation.shape or not (
        np.allclose(fitted.y, planted.y) and np.allclose(fitted.z, planted.z)
    ):
        raise InputError("planted", "must be sampled on the fitted grid's nodes")
    k = SHAPE_COVERAGE_K
    out: dict = {"nodes": int(fitted.deviation.size), "coverage_factor_k": k}
    fx, fy = transverse_and_axial_slopes(fitted)
    px, py = transverse_and_axial_slopes(planted)
    pairs = {
        "deviation": (fitted.deviation, planted.deviation, 1e3, "mm"),
        "sdx": (fx, px, 1e3, "mrad"),
        "sdy": (fy, py, 1e3, "mrad"),
    }
    for name, (est, true, scale, unit) in pairs.items():
        err = est - true
        s = np.asarray(sigma[name], dtype=np.float64)
        out[f"{name}_rms_error_{unit}"] = scale * float(np.sqrt(np.mean(err**2)))
        out[f"{name}_max_abs_error_{unit}"] = scale * float(np.abs(err).max())
        out[f"{name}_median_sigma_{unit}"] = scale * float(np.median(s))
        out[f"{name}_within_1sigma"] = float(np.mean(np.abs(err) <= s))
        out[f"{name}_within_{k:g}sigma"] = float(np.mean(np.abs(err) <= k * s))
    # Module RMS over the aperture, area-weighted by the trapezoid rule over the nodes (as the model's
    # statistics are): the planted surface's, and the fitted mean field's (biased low by smoothing).
    A = _trapezoid(fitted.y)[:, None] * _trapezoid(fitted.z)[None, :]
    A /= A.sum()
    for name, est, true in (("sdx", fx, px), ("sdy", fy, py)):
        out[f"{name}_rms_fitted_mean_mrad"] = 1e3 * float(np.sqrt(np.sum(A * est**2)))
        out[f"{name}_rms_planted_mrad"] = 1e3 * float(np.sqrt(np.sum(A * true**2)))
    if statistics is not None:
        out["model_statistics"] = statistics
    out["note"] = (
        "fitted mean minus planted surface at every node of the fitted grid, the planted one in the best-fit's "
        "frame; within kσ: the fraction of nodes whose error is within k of the model's pointwise posterior σ"
    )
    return out


def _trapezoid(nodes: np.ndarray) -> np.ndarray:
    """Trapezoid-rule weights of regular nodes (m)."""
    w = np.full(nodes.size, float(nodes[1] - nodes[0]))
    w[[0, -1]] *= 0.5
    return w


def optics_truth(measured: dict, planted: dict, planted_as_aligned: dict | None = None) -> dict:
    """The measured surface's γ against the planted surface's (``optics.json`` documents, traced alike).

    The check: ``|γ_measured − γ_planted| ≤ k·u`` with ``u = √(σ² + se²)``, σ the measurement
    uncertainty over posterior samples and se the measured trace's Monte-Carlo error (the two traces
    share their rays, so their Monte-Carlo errors largely cancel: se bounds what is left), k =
    :data:`SHAPE_COVERAGE_K`. The planted surface is in the true collector frame (the receiver on the
    design focal line of the real trough); "as aligned" puts it in the best-fit's frame, as the
    measurement is.
    """
    g, gp = measured["intercept_factor"], planted["intercept_factor"]
    sigma = measured.get("intercept_factor_sigma")
    se = measured.get("intercept_factor_se") or 0.0
    u = float(np.hypot(sigma if sigma is not None else 0.0, se))
    error = g - gp
    out = {
        "intercept_factor_measured": g,
        "intercept_factor_measured_sigma": sigma,
        "intercept_factor_measured_se": se,
        "intercept_factor_planted": gp,
        "intercept_factor_planted_se": planted.get("intercept_factor_se"),
        "intercept_factor_design": measured.get("intercept_factor_design"),
        "loss_measured": measured.get("intercept_factor_loss"),
        "loss_planted": planted.get("intercept_factor_loss"),
        "error": error,
        "uncertainty": u,
        "error_in_uncertainty": error / u if u > 0 else float("nan"),
        "coverage_factor_k": SHAPE_COVERAGE_K,
        "within_uncertainty": bool(abs(error) <= SHAPE_COVERAGE_K * u),
        "note": "γ of the measured surface minus γ of the exact planted surface (true frame), same sun, receiver, rays",
    }
    if planted_as_aligned is not None:
        out["intercept_factor_planted_as_aligned"] = planted_as_aligned["intercept_factor"]
    return out
