"""The alignment stage, between registration and inspection: a registered cloud brought into the
collector frame and cropped to the collector (the paper's manual pre-alignment, §3.2.2, made
automatic; issue 12, items 1–2).

:func:`align_to_reference` (module :mod:`.align`) is the orchestrator: ``align_to_reference(cloud,
reference, *, init=None, pairs=None, gate=0.20, ...) -> Alignment`` finds the trough in the cloud
(:mod:`.trough`), matches it to the model, resolves the trough's symmetry against the model, and
best-fits (:func:`troughscan.inspect`); picked point pairs (:mod:`.pairs`) and a start pose are the
alternatives. A poor fit raises :class:`~troughscan.errors.ConvergenceError`.

:mod:`.crop`: :class:`CollectorBox` (a box in the collector frame, posed in the cloud's), built from
the model's extent and a margin (:meth:`CollectorBox.from_mesh`) or parsed from the CLI's
``--crop auto|none|x0,x1,y0,y1,z0,z1`` (:func:`parse_crop`); :meth:`CollectorBox.crop` returns the
mask and the counts kept and cut. A CollectorBox is accepted as ``region`` by
:func:`troughscan.registration.merge_scans` and as ``residual_region`` by
:func:`troughscan.register_scans`; for a box known only after the alignment, Table 3 comes from
:func:`troughscan.registration.residuals.campaign_residuals`::

    campaign_residuals(scans, T_world_scan, region, *, target_stride=None, source_points=100_000,
                       residual_points=100_000, min_overlap=0.05, lowpass=False, seed=0)
        -> list[ScanResiduals]

(no ICP is run again). So a site campaign runs register → align → residuals in the box → merge
cropped::

    reg = ts.register_scans(scans)
    cloud, _ = ts.registration.merge_scans(scans, reg.T_world_scan, stride=4)
    al = align_to_reference(cloud, reference)
    box = CollectorBox.from_mesh(reference).posed(invert(al.T_reference_cloud))   # in the world frame
    table3 = campaign_residuals(scans, reg.T_world_scan, box)
    merged, scan_id = ts.registration.merge_scans(scans, reg.T_world_scan, region=box)

Frames: clouds in their own frame, the model and the box's ``lo``/``hi`` in the collector frame;
metres.
"""

from .align import METHODS, Alignment, AlignmentModel, Candidate, align_to_reference
from .crop import CROP_MARGIN, CollectorBox, Crop, parse_crop
from .pairs import pairs_transform, read_point_pairs
from .trough import TroughFrame, find_trough, thin_cloud

__all__ = [
    "CROP_MARGIN",
    "METHODS",
    "Alignment",
    "AlignmentModel",
    "Candidate",
    "CollectorBox",
    "Crop",
    "TroughFrame",
    "align_to_reference",
    "find_trough",
    "pairs_transform",
    "parse_crop",
    "read_point_pairs",
    "thin_cloud",
]
