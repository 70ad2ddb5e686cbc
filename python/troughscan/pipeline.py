"""The whole pipeline on a site campaign, as one call: register → align → crop → inspect → focus →
surface → optics.

:func:`run_campaign` is what ``troughscan run`` computes (the CLI writes its stage folders). It
takes the scans of a campaign with approximate poses in any frame (a site's E57 header poses, or a
campaign JSON) and the reference model in the collector frame, and passes every result on:

1. **register** the scans into the reference scan's frame (``registered=True`` keeps the given
   poses: scans registered elsewhere);
2. **align** a thinned merged cloud to the model (:func:`troughscan.alignment.align_to_reference`:
   found by shape, or from picked point pairs or a start pose);
3. **crop**: the collector box from the model's extent and ``crop_margin``, cut above the floor
   found in the data (:func:`floor_height`), posed in the world frame by the alignment — or the
   user's box, or none; Table 3 is measured inside it
   (:func:`troughscan.registration.residuals.campaign_residuals`) and the merged cloud cut to it;
4. **inspect**: the best-fit of the cropped cloud from the alignment's pose (Tables 5/7);
5. **focus**: strip fits of the aligned cloud (Table 6) with the inspection's mean deviation as the
   alignment displacement and its pose in the Δx budget, against the design focal length — given,
   or the default when the model's own surface agrees with it (:func:`design_focal_length`);
6. **surface**: the non-parametric shape model of the aligned cloud (:func:`troughscan.fit_surface`)
   around the design parabola of the collector the model describes (:func:`collector_from_model`);
7. **optics**: the intercept factor of the measured surface by ray trace, with its σ over the
   model's posterior samples, the design's and the loss (:func:`troughscan.intercept_factor`).

Frames: scans in their scanner frames; the world frame is the reference scan's; the model, the box
and the aligned cloud in the collector frame (x optical axis toward the focus, y up, z along).
Metres in code.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ._validate import positive
from .alignment import Alignment, CollectorBox, align_to_reference, parse_crop
from .alignment.align import _surface_samples as surface_samples
from .collector.model import Collector
from .defaults import FOCAL_LENGTH_M, INSPECTION_GATE_M, REAR_OFFSET_M
from .errors import ConvergenceError, InputError
from .focus.parabola import alignment_displacement_m
from .focus.strips import FocusTable, strip_focus
from .geometry.mesh import TriangleMesh
from .geometry.parts import Part
from .geometry.transforms import apply, invert
from .inspection.bestfit import InspectionResult, inspect
from .progress import progress_bar
from .registration.merge import FLOOR_CLEARANCE, merge_scans
from .registration.register import Registration, register_scans
from .registration.residuals import campaign_residuals
from .scanner.scan import Scan

__all__ = [
    "CampaignRun",
    "collector_box",
    "collector_from_model",
    "design_focal_length",
    "floor_height",
    "model_rib_z",
    "run_campaign",
    "strip_centres",
]

#: Margin of the collector box around the model's structure (m): the demo's crop (report.study).
CROP_MARGIN_M = 0.35

#: Keep every this-th point of each scan in the cloud the alignment runs on (it thins further).
ALIGNMENT_STRIDE = 4

#: Relative difference between the design focal length and the model's own surface beyond which
#: the design value is not taken silently (the FE-deformed prototype differs by < 0.1 %).
FOCAL_LENGTH_AGREEMENT = 0.01

#: Strips end this far inside the ends of the shell (m): the paper's ±5.8 m on a 12 m collector.
STRIP_END_INSET = 0.2

#: Rib vertices further apart along z than this belong to different ribs (m).
RIB_GAP = 0.1

#: Spacing of the model's surface samples for its own focal length (m).
MODEL_SAMPLE_SPACING = 0.01

#: Least share of the points below the structure in one 2 cm height bin for it to be the floor.
FLOOR_SHARE = 0.2


@dataclass
class CampaignRun:
    """Everything one campaign run computed, stage by stage.

    Attributes
    ----------
    registration : Registration
        Poses ``T_world_scan`` and Table 3 measured inside :attr:`box` (``scheme`` "given" for
        scans registered elsewhere).
    alignment : Alignment
        The thinned cloud's alignment to the model (its ``T_reference_cloud`` maps world → collector).
    box : CollectorBox or None
        The collector box, posed in the world frame; None with ``crop="none"``.
    crop : dict
        What the crop kept and cut of the merged cloud (``kept``, ``cut``, ``floor_y_m``, ``box``).
    cloud : (N, 3) float64
        The merged cloud inside the box, world frame (m).
    scan_id : (N,) uint16
        0-based scan of each point of :attr:`cloud`.
    inspection : InspectionResult
        Best-fit of :attr:`cloud` to the reference (Tables 5/7).
    focus : FocusTable
        Table 6 of the aligned cloud.
    nominal_focal_length : float
        The design focal length Δx is measured against (m).
    model_focal_length : float
        The focal length of the reference model's own surface at the same strips (m).
    notes : list of str
        What the run decided on its own (floor found, focal length taken, weak direction), in words.
    collector : Collector
        The collector the model describes (:func:`collector_from_model`): the surface's design parabola.
    surface : SurfaceModel
        The shape model of the aligned cloud (:func:`troughscan.fit_surface`).
    optics : InterceptResult
        γ of :attr:`surface` with its σ, the design's γ and the loss (:func:`troughscan.intercept_factor`).
    """

    registration: Registration
    alignment: Alignment
    box: CollectorBox | None
    crop: dict
    cloud: np.ndarray = field(repr=False)
    scan_id: np.ndarray = field(repr=False)
    inspection: InspectionResult = field(repr=False)
    focus: FocusTable = field(repr=False)
    nominal_focal_length: float
    model_focal_length: float
    notes: list = field(default_factory=list)
    collector: Collector | None = None
    surface: object = field(default=None, repr=False)
    optics: object = field(default=None, repr=False)

    def aligned(self) -> np.ndarray:
        """:attr:`cloud` in the collector frame (m)."""
        return self.inspection.aligned(self.cloud)


def run_campaign(
    scans: Sequence[Scan],
    reference: TriangleMesh,
    *,
    registered: bool = False,
    reference_scan: int = 1,
    crop="auto",
    crop_margin: float = CROP_MARGIN_M,
    init=None,
    pairs=None,
    gate: float = INSPECTION_GATE_M,
    trim_sigma: float = 3.0,
    z: Sequence[float] | None = None,
    width: float = 0.05,
    rear_offset: float = REAR_OFFSET_M,
    focal_length: float | None = None,
    seed: int = 0,
    progress: bool = False,
    registration_options: dict | None = None,
    surface_options: dict | None = None,
    optics_options: dict | None = None,
) -> CampaignRun:
    """Run register → align → crop → inspect → focus → surface → optics on one campaign (see the
    module notes).

    Parameters
    ----------
    scans : sequence of Scan
        Each in its scanner frame (m) with ``T_world_scan`` its approximate pose (a few cm / ~1°
        off), or its final pose with ``registered``.
    reference : TriangleMesh
        The reference model (collector frame, m; part labels when it has them).
    registered : bool
        The poses are final: skip the ICP (Table 3 is still measured, at those poses).
    reference_scan : int
        0-based scan whose pose defines the world frame (the paper's scan 2 is 1).
    crop : "auto" | "none" | CollectorBox | ((3,), (3,))
        The collector box: from the model (``"auto"``), none, or given in the collector frame
        (a CollectorBox is posed in the world frame by the alignment).
    crop_margin : float
        Margin of the automatic box around the model's structure (m).
    init, pairs
        Alternatives to the automatic alignment (:func:`~troughscan.alignment.align_to_reference`).
    gate, trim_sigma
        The best-fit's gate (m) and trimming (:func:`troughscan.inspect`).
    z : sequence of float, optional
        Strip centres (m, collector frame); default :func:`strip_centres` of the model.
    width : float
        Strip width (m).
    rear_offset : float
        Scanned face behind the reflective face (m).
    focal_length : float, optional
        Design focal length (m); default :func:`design_focal_length`.
    seed : int
        Fixes every sample (registration, residuals): same seed, same numbers.
    progress : bool
        Progress bars on stderr, one per stage (default quiet).
    registration_options : dict, optional
        More keyword arguments of :func:`troughscan.register_scans` (``scheme``, ``lowpass``, …).
    surface_options, optics_options : dict, optional
        More keyword arguments of :func:`troughscan.fit_surface` and of
        :func:`troughscan.intercept_factor` (``receiver_diameter``, ``rays``, ``samples``, ``sun``, …;
        the ray seed is ``seed``).

    Returns
    -------
    CampaignRun

    Raises
    ------
    InputError
        Bad arguments; a design focal length the model disagrees with (give ``focal_length``).
    ConvergenceError
        The registration or the alignment failed (never numbers from a wrong frame).
    """
    # (a sequence, e.g. a ScanStore read back one scan at a time, is walked as it is, never listed)
    scans = scans if isinstance(scans, Sequence) else list(scans)
    if not isinstance(reference, TriangleMesh):
        raise InputError("reference", f"expected a TriangleMesh, got {type(reference).__name__}")
    if len(scans) < (1 if registered else 2):
        raise InputError("scans", f"got {len(scans)} scan(s); registration needs at least two")
    gate = positive(gate, "gate")
    width = positive(width, "width")
    crop_margin = positive(crop_margin, "crop_margin", allow_zero=True)
    notes: list[str] = []
    options = dict(registration_options or {})

    with progress_bar(3 * len(scans) + 1, "registering", progress and not registered, unit="step") as bar:
        reg = _registration(scans, registered, reference_scan, seed, bar, options)

    thin, _ = merge_scans(scans, reg.T_world_scan, stride=ALIGNMENT_STRIDE)
    try:
        alignment = align_to_reference(thin, reference, init=init, pairs=pairs, gate=gate, trim_sigma=trim_sigma)
    except ConvergenceError as exc:
        failed = [k for k, ok in enumerate(reg.converged) if not ok]
        if not failed:
            raise
        # A registration that failed merges a cloud that holds no one collector: say that first.
        sigma = ", ".join(f"{k}: {reg.residuals[k].sigma_mm:.1f} mm" for k in failed)
        raise ConvergenceError(
            f"the registration did not converge for scan(s) {failed} (0-based; residual σ {sigma}), so the "
            f"merged cloud may not hold the collector as one; then {exc.reason}",
            iterations=exc.iterations,
            fitness=exc.fitness,
            inlier_rmse=exc.inlier_rmse,
        ) from None
    notes.append(f"alignment ({alignment.method}): weakest direction {alignment.weak_direction}")
    T_world_collector = invert(alignment.T_reference_cloud)

    box, floor_y = collector_box(crop, reference, crop_margin, thin, alignment.T_reference_cloud)
    if floor_y is not None:
        notes.append(f"floor found at y = {floor_y:.3f} m (collector frame); the box is cut {FLOOR_CLEARANCE} m above")
    if box is not None:
        box = box.posed(T_world_collector)
        residuals = campaign_residuals(scans, reg.T_world_scan, box, seed=seed, **_residual_options(options))
        reg = dataclasses.replace(reg, residuals=residuals)
    cloud, scan_id = merge_scans(scans, reg.T_world_scan, region=box)
    total = int(sum(np.isfinite(s.points).all(axis=1).sum() for s in scans))
    crop_record = {
        "mode": crop if isinstance(crop, str) else "box",
        "kept": int(cloud.shape[0]),
        "cut": total - int(cloud.shape[0]),
        "floor_y_m": floor_y,
        "box": None if box is None else box.to_dict(),
    }

    with progress_bar(1, "inspecting", progress, unit="step") as bar:
        ins = inspect(cloud, reference, gate, alignment.T_reference_cloud, trim_sigma=trim_sigma, progress=bar)

    centres = tuple(strip_centres(reference) if z is None else z)
    model_f = model_focal_length(reference, centres, width, rear_offset)
    nominal = design_focal_length(model_f) if focal_length is None else positive(focal_length, "focal_length")
    if focal_length is None:
        notes.append(f"design focal length {nominal:.4f} m (the model's surface: {model_f:.4f} m)")
    aligned = ins.aligned(cloud)
    with progress_bar(len(centres), "strip fits", progress, unit="strip") as bar:
        table = strip_focus(
            aligned,
            z=centres,
            width=width,
            nominal_focal_length=nominal,
            rear_offset=rear_offset,
            alignment_displacement=alignment_displacement_m(ins.statistics.mean_mm),
            alignment=ins,
            progress=bar,
        )
    from .optics import intercept_factor
    from .surface import fit_surface

    collector = collector_from_model(reference, nominal, rear_offset)
    surface = fit_surface(aligned, collector, progress=progress, **dict(surface_options or {}))
    with progress_bar(1, "ray tracing", progress, unit="trace") as bar:
        optics = intercept_factor(surface, progress=bar, **{"seed": seed, **dict(optics_options or {})})
    return CampaignRun(
        reg,
        alignment,
        box,
        crop_record,
        cloud,
        scan_id,
        ins,
        table,
        nominal,
        model_f,
        notes,
        collector,
        surface,
        optics,
    )


def _registration(scans, registered: bool, reference_scan: int, seed: int, bar, options: dict) -> Registration:
    """The campaign registered by ICP, or (``registered``) taken at its given poses: Table 3 is then
    measured at those poses (here over all overlap; :func:`run_campaign` re-measures it in the box)."""
    if not registered:
        return register_scans(scans, reference=reference_scan, seed=seed, progress=bar, **options)
    if not 0 <= int(reference_scan) < len(scans):
        raise InputError("reference_scan", f"must be a 0-based scan index below {len(scans)}, got {reference_scan}")
    poses = [np.asarray(s.T_world_scan, dtype=np.float64) for s in scans]
    everywhere = (np.full(3, -1e9), np.full(3, 1e9))
    residuals = campaign_residuals(scans, poses, everywhere, seed=seed, **_residual_options(options))
    return Registration(
        reference=int(reference_scan),
        T_world_scan=poses,
        scheme="given",
        converged=[True] * len(scans),
        pairwise={},
        edges=[],
        residuals=residuals,
        dropped_points=[int((~np.isfinite(s.points).all(axis=1)).sum()) for s in scans],
    )


def _residual_options(options: dict) -> dict:
    """The registration options that fix Table 3's samples, so they are drawn as the registration drew them."""
    keys = ("target_stride", "source_points", "residual_points", "min_overlap", "lowpass")
    return {k: options[k] for k in keys if k in options}


def collector_box(crop, reference: TriangleMesh, margin: float, cloud, T_reference_cloud):
    """The collector box in the collector frame (or None) and the floor height it was cut above (or None).

    ``crop`` is ``"auto"`` (the model's structure grown by ``margin`` (m), cut 8 cm above the floor
    that :func:`floor_height` finds in ``cloud`` brought into the collector frame by
    ``T_reference_cloud``), ``"none"``, ``"x0,x1,y0,y1,z0,z1"`` (m, collector frame), a
    :class:`~troughscan.alignment.CollectorBox` or ``(lo, hi)``. Pose the box in the cloud's frame
    with ``box.posed(invert(T_reference_cloud))``."""
    if isinstance(crop, CollectorBox):
        return CollectorBox(crop.lo, crop.hi), None
    if isinstance(crop, str):
        text = crop.strip().lower()
        if text == "none":
            return None, None
        if text != "auto":
            return parse_crop(crop, reference, margin=margin), None
        lo, hi = structure_bounds(reference)
        floor_y = floor_height(apply(T_reference_cloud, cloud), lo, hi)
        return CollectorBox.from_mesh(reference, margin, floor_y=floor_y), floor_y
    try:
        lo, hi = (np.asarray(v, dtype=np.float64).reshape(3) for v in crop)
    except (TypeError, ValueError):
        raise InputError("crop", f'expected "auto", "none", a CollectorBox or (lo, hi), got {crop!r}') from None
    return CollectorBox(lo, hi), None


def structure_bounds(reference: TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corner of the model's structure (shell and ribs when labelled, else every
    used vertex), collector frame (m)."""
    labelled = np.isin(reference.parts, [int(p) for p in Part.structure()])
    tri = reference.triangles[labelled] if labelled.any() else reference.triangles
    v = reference.vertices[np.unique(tri)]
    return v.min(axis=0), v.max(axis=0)


def floor_height(points, lo, hi, *, bin_size: float = 0.02) -> float | None:
    """The height of the floor under the structure, from the data (collector frame, m), or None.

    The points below the structure's lowest point ``lo[1]`` and within its x–z extent are
    histogrammed in height (``bin_size`` bins); the floor is the fullest bin when it holds at least
    :data:`FLOOR_SHARE` of them (and 100 points): its points' median height. A collector on a
    mount with nothing below it has no floor there, and None keeps the box's margin whole.
    """
    p = np.asarray(points, dtype=np.float64)
    below = p[
        (p[:, 1] < lo[1])
        & (p[:, 0] >= lo[0])
        & (p[:, 0] <= hi[0])
        & (p[:, 2] >= lo[2])
        & (p[:, 2] <= hi[2])
        & np.isfinite(p).all(axis=1)
    ]
    if below.shape[0] < 100:
        return None
    y = below[:, 1]
    edges = np.arange(y.min(), lo[1] + bin_size, bin_size)
    if edges.size < 2:
        return None
    counts, edges = np.histogram(y, edges)
    k = int(np.argmax(counts))
    if counts[k] < max(100, FLOOR_SHARE * y.size):
        return None
    return float(np.median(y[(y >= edges[k]) & (y <= edges[k + 1])]))


def strip_centres(reference: TriangleMesh, *, inset: float = STRIP_END_INSET) -> tuple[float, ...]:
    """Strip centres along z for a model (m, collector frame, from +z to −z): midway between
    consecutive ribs and ``inset`` inside each end of the shell, rounded to 1 cm — on the paper's prototype (ribs
    every 2 m, ends at ±6 m) exactly its eight strips (Table 6). A model without rib labels gets
    eight strips evenly spaced between the insets."""
    shell = np.isin(reference.parts, [int(p) for p in Part.shell()])
    tri = reference.triangles[shell] if shell.any() else reference.triangles
    z = reference.vertices[np.unique(tri), 2]
    z0, z1 = float(z.min()) + inset, float(z.max()) - inset
    if not z1 > z0:
        raise InputError("reference", f"the model is {z.max() - z.min():.3f} m long: too short for strips")
    centres = np.linspace(z1, z0, 8)
    rib_z = model_rib_z(reference)
    if rib_z.size:
        mid = 0.5 * (rib_z[1:] + rib_z[:-1])
        centres = np.concatenate([[z1], mid[(mid < z1) & (mid > z0)], [z0]])
    return tuple(float(round(c, 2)) for c in sorted(centres, reverse=True))


def model_rib_z(reference: TriangleMesh) -> np.ndarray:
    """The mid-planes of the model's ribs along z (m, collector frame, increasing): its RIB-labelled
    vertices grouped by gaps wider than :data:`RIB_GAP`; empty for a model without rib labels."""
    ribs = reference.parts == int(Part.RIB)
    if not ribs.any():
        return np.zeros(0)
    rz = np.sort(reference.vertices[np.unique(reference.triangles[ribs]), 2])
    groups = np.split(rz, np.flatnonzero(np.diff(rz) > RIB_GAP) + 1)
    return np.array([0.5 * (g.min() + g.max()) for g in groups])


def collector_from_model(reference: TriangleMesh, focal_length: float, rear_offset: float) -> Collector:
    """The :class:`~troughscan.collector.Collector` a site's model describes, for the surface and optics
    stages: the design focal length (m), the reflective face's (else the shell's) aperture ``2·max|y|``
    and length ``2·max|z|`` (m, collector frame: origin at the reflective vertex and mid-length), its
    ribs (:func:`model_rib_z`) and the scanned face's offset behind the reflective one (m, as metal; no
    film). Its room is only what the class requires (a box around the structure): nothing scans it.
    """
    face = reference.parts == int(Part.REFLECTIVE)
    if not face.any():
        face = np.isin(reference.parts, [int(p) for p in Part.shell()])
    tri = reference.triangles[face] if face.any() else reference.triangles
    v = reference.vertices[np.unique(tri)]
    half_w = float(np.abs(v[:, 1]).max())
    z_lo, z_hi = float(v[:, 2].min()), float(v[:, 2].max())
    if abs(z_lo + z_hi) > 0.02 * (z_hi - z_lo):
        raise InputError(
            "reference",
            f"the model's shell spans z from {z_lo:.3f} to {z_hi:.3f} m; the collector frame has its origin at "
            "mid-length (DOMAIN.md), which the surface model's grid assumes",
        )
    half_l = max(abs(z_lo), abs(z_hi))
    rib_z = tuple(float(np.clip(r, -half_l, half_l)) for r in model_rib_z(reference))
    f = positive(focal_length, "focal_length")
    depth = Collector.rib_depth
    reach = half_w + positive(rear_offset, "rear_offset") + depth + 1.0
    return Collector(
        focal_length=f,
        length=2 * half_l,
        aperture=2 * half_w,
        rib_z=rib_z,
        film_thickness=0.0,
        metal_thickness=rear_offset,
        vertex_height=reach,
        room_x=(-reach - 1.0, 2 * f + 1.0),
        room_z=(-half_l - 1.0, half_l + 1.0),
        ceiling_height=2 * reach + 1.0,
        room_features=(),
    )


def model_focal_length(reference: TriangleMesh, z: Sequence[float], width: float, rear_offset: float) -> float:
    """The focal length of the model's own reflective surface (m): the median of the strip fits of
    noise-free samples of its rear face (or of every face when unlabelled) at ``z``."""
    rear = reference.parts == int(Part.REAR)
    mesh = reference.select([Part.REAR]) if rear.any() else reference
    # Only the triangles near a strip are sampled (a triangle reaches at most its longest edge away).
    corners = mesh.vertices[mesh.triangles]
    reach = 0.5 * width + np.ptp(corners[:, :, 2], axis=1)
    near = (
        np.abs(corners[:, :, 2].mean(axis=1)[:, None] - np.asarray(z, dtype=np.float64)[None, :]) <= reach[:, None]
    ).any(1)
    samples = surface_samples(TriangleMesh(mesh.vertices, mesh.triangles[near]), MODEL_SAMPLE_SPACING)
    table = strip_focus(samples, z=z, width=width, rear_offset=rear_offset if rear.any() else 0.0, sigma_clip=None)
    f = 1e-3 * np.array([s.focal_length_mm for s in table if s.ok])
    if f.size == 0:
        raise InputError("reference", "no strip of the reference model could be fitted: is it a parabolic trough?")
    return float(np.median(f))


def design_focal_length(model_focal_length: float, design: float = FOCAL_LENGTH_M) -> float:
    """The design focal length Δx is measured against (m): the default ``design`` when the model's
    own surface agrees with it within :data:`FOCAL_LENGTH_AGREEMENT`, else an :class:`InputError`
    asking for it — a Δx against another collector's focal length would be garbage."""
    if abs(model_focal_length - design) > FOCAL_LENGTH_AGREEMENT * design:
        raise InputError(
            "focal_length",
            f"the reference model's surface has a focal length of {model_focal_length:.4f} m, not the default "
            f"design value {design:.3f} m; give the collector's design focal length (--focal-length)",
        )
    return float(design)
