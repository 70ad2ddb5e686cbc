"""Registration of the scan campaign into one frame (paper §3.2.1, Table 3, Fig. 5).

Starting from approximate station poses, :func:`register_scans` finds which scans overlap,
registers every scan into the reference scan's frame and measures the residual alignment error of
each scan against all the others in their overlap zones — the paper's Table 3 (mean, σ, count),
its error histograms (Fig. 5a) and the Gaussianity of the residuals, from which the paper derives
the a-posteriori measurement uncertainty (σ < 3.2 mm, so 3σ ≈ 9.6 mm marks a real deformation).

Two schemes:

``"star"`` (the paper's)
    Each scan registered pairwise onto the reference scan by point-to-plane ICP (scans without
    enough overlap with the reference are registered onto their best-overlapping neighbour
    already placed, along a maximum-overlap spanning tree).
``"multiview"`` (default)
    The star result refined by a simultaneous point-to-plane adjustment of all poses at once over
    every overlapping pair (the reference held fixed): each Gauss–Newton step solves one
    6(n−1)-unknown system, so that no scan's error is frozen in by the order of registration.

Both run a final pass on finer local planes: the pairwise ICP's last stage, the multi-view refinement and
the residual statistics measure against the quadric patch of each grid target point's window
(:mod:`.quadric`), the coarse stages against its window plane — on the curved rear face the window planes
of the every-3rd-point target bias point-to-plane ICP ∝ the target's spacing² (0.2–1.1 mm at 1/32).

The steps live beside this module: :mod:`.prepare` (targets and samples), :mod:`.overlap` (the
overlap graph and the star's spanning tree), :mod:`.icp`, :mod:`.multiview`, :mod:`.residuals`
(Table 3); :mod:`.merge` makes the merged cloud, :mod:`.figures` Fig. 5a.

Scan numbering: **0-based** everywhere (Python, CLI ``--reference``, ``registration.json``):
the paper's reference, scan 2, is ``reference=1``. The world frame of the result is the reference
scan's given ``T_world_scan`` (which it keeps).

Frames: ``Scan.points`` are in the scanner frame; poses ``T_world_scan``; all lengths in metres,
reports in millimetres.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .._validate import positive
from ..errors import ConvergenceError, InputError
from ..geometry.transforms import invert
from ..io.registration_files import write_registration_json
from ..scanner.scan import Scan
from .figures import plot_residual_histograms
from .icp import IcpResult, icp
from .merge import collector_region, merge_scans
from .multiview import refine_poses
from .overlap import breadth_first_order, multiview_pairs, overlap_edges, overlap_graph, spanning_parents
from .prepare import prepare_campaign, use_fine_targets
from .residuals import RESIDUAL_GATE, ScanResiduals, residual_statistics, residual_targets

# merge_scans, collector_region, plot_residual_histograms and write_registration_json are
# re-exported: importable from this module for one more release (their home is beside it).
__all__ = [
    "RESIDUAL_GATE",
    "SCHEMES",
    "STAGE_EPS_FACTOR",
    "Registration",
    "ScanResiduals",
    "collector_region",
    "merge_scans",
    "plot_residual_histograms",
    "register_scans",
    "write_registration_json",
]

SCHEMES = ("multiview", "star")

#: The pairwise ICP stages before the last of ``max_correspondence_distance`` stop at this
#: multiple of ``rotation_eps``/``translation_eps``; the last stage starts there and converges to
#: the tolerances themselves.
STAGE_EPS_FACTOR = 100.0


@dataclass
class Registration:
    """The registered campaign.

    Attributes
    ----------
    reference : int
        0-based index of the reference scan (its pose is kept).
    T_world_scan : list of (4, 4) float64
        Registered pose of every scan.
    scheme : str
    converged : list of bool
        Per scan: its pairwise ICP converged (and, for ``"multiview"``, the joint refinement).
    pairwise : dict (i, j) → IcpResult
        The star scheme's pairwise registrations of scan i onto scan j.
    edges : list of (i, j, overlap)
        The overlap graph: fraction of scan i's sample within 5 cm of scan j.
    residuals : list of ScanResiduals
        Per scan, against all other scans (the reference too; the paper's Table 3 omits it).
    multiview_iterations : int
    seconds : dict
        Wall time of the stages (s).
    dropped_points : list of int
        Non-finite points dropped per scan.
    """

    reference: int
    T_world_scan: list
    scheme: str
    converged: list
    pairwise: dict
    edges: list
    residuals: list
    multiview_iterations: int = 0
    seconds: dict = field(default_factory=dict)
    dropped_points: list = field(default_factory=list)

    @property
    def uncertainty_mm(self) -> float:
        """A-posteriori measurement uncertainty (mm): the largest per-scan residual σ — the
        paper's "lower than 3.2 mm" from Table 3."""
        return float(max(r.sigma_mm for r in self.residuals if r.count > 0))

    @property
    def deformation_threshold_mm(self) -> float:
        """3 × :attr:`uncertainty_mm`: a deviation beyond it is a real deformation (99.7 %)."""
        return 3.0 * self.uncertainty_mm

    def T_reference_scan(self, k: int) -> np.ndarray:
        """Pose of scan ``k`` in the reference scan's frame."""
        return invert(self.T_world_scan[self.reference]) @ self.T_world_scan[k]

    def to_dict(self, files: Sequence[str] | None = None) -> dict:
        """The content of ``registration.json``
        (:func:`troughscan.io.registration_files.write_registration_json`)."""
        scans = []
        for k, T in enumerate(self.T_world_scan):
            d = {
                "file": None if files is None else str(files[k]),
                "T_world_scan": np.asarray(T).tolist(),
                "converged": bool(self.converged[k]),
                "dropped_points": int(self.dropped_points[k]) if self.dropped_points else 0,
            }
            d.update(self.residuals[k].to_dict())
            pw = next((v for (i, _), v in self.pairwise.items() if i == k), None)
            if pw is not None:
                d.update(
                    {
                        "icp_fitness": pw.fitness,
                        "icp_inlier_rmse_mm": 1e3 * pw.inlier_rmse,
                        "icp_iterations": pw.iterations,
                        "icp_constraint_ratio": pw.constraint_ratio,
                    }
                )
            scans.append(d)
        return {
            "reference_scan": int(self.reference),
            "numbering": "0-based",
            "scheme": self.scheme,
            "multiview_iterations": int(self.multiview_iterations),
            "scans": scans,
            "uncertainty_mm": self.uncertainty_mm,
            "deformation_threshold_mm": self.deformation_threshold_mm,
            "residual_gate_mm": 1e3 * RESIDUAL_GATE,
            "edges": [{"source": int(i), "target": int(j), "overlap": float(o)} for i, j, o in self.edges],
            "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
            "frame": "world = the reference scan's given T_world_scan; metres",
        }


def register_scans(
    scans: Sequence[Scan],
    reference: int = 1,
    *,
    scheme: str = "multiview",
    lowpass: bool = False,
    max_correspondence_distance: Sequence[float] = (0.2, 0.05),
    min_overlap: float = 0.05,
    max_neighbours: int = 4,
    target_stride: int | None = None,
    source_points: int = 100_000,
    residual_points: int = 100_000,
    residual_region=None,
    multiview_iterations: int = 30,
    rotation_eps: float = 1e-7,
    translation_eps: float = 1e-6,
    kernel: str = "tukey",
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> Registration:
    """Register a scan campaign into the reference scan's frame (long: the parameters' documentation).

    Parameters
    ----------
    scans : sequence of Scan
        Points in each scanner's frame, ``T_world_scan`` the approximate pose (a few cm, ~1° off is
        fine). Row/column grids, when present, give fast normals and the low-pass filter.
        Non-finite points are dropped (counted in :attr:`Registration.dropped_points`).
    reference : int
        **0-based** index of the reference scan, whose pose is kept (default 1: the paper's scan 2).
    scheme : "multiview" | "star"
        See the module notes.
    lowpass : bool
        Apply the paper's mild low-pass filter on the scan grid (3×3 local plane, depth edges
        excluded) before alignment. Residual statistics are measured from the raw points (to the
        raw full-resolution scan surfaces when ``residual_region`` is given, else to the
        registration targets, which are filtered too).
    max_correspondence_distance : sequence of float
        Coarse-to-fine schedule of the pairwise ICP (m); the last value is also the multi-view gate. The
        last stage runs on the final pass's planes (module notes).
    min_overlap : float
        Pairs overlapping less (fraction of the sample within 5 cm) are not neighbours.
    max_neighbours : int
        Multi-view edges: each scan with its best-overlapping ``max_neighbours`` others (and the
        reference).
    target_stride : int, optional
        Targets use every ``target_stride``-th grid row and column. Default: per scan, the stride that
        keeps the target's cell at the angle the association is made for (3 at 1/8 and coarser, 6 at 1/4,
        12 at 1/2; :func:`~troughscan.registration.prepare.auto_target_stride`).
    source_points, residual_points : int
        Sample sizes per scan for ICP and for the residual statistics.
    residual_region : ((3,), (3,)) array_like or CollectorBox, optional
        World-frame box ``(lo, hi)``, or an oriented box (:class:`troughscan.alignment.CollectorBox`
        posed in the world frame), to which the residual statistics are restricted (e.g. the
        collector, as in the paper); default all overlap. For a box known only after the alignment,
        :func:`troughscan.registration.residuals.campaign_residuals` recomputes the statistics
        without re-running ICP.
    multiview_iterations : int
    rotation_eps, translation_eps : float
        Convergence of each ICP and of the multi-view refinement (rad, m per step).
    kernel : str
        Robust kernel of every ICP (see :func:`troughscan.icp`).
    seed : int
        Fixes the samples: same seed, same result for any number of threads.
    progress : callable(done, total), optional

    Returns
    -------
    Registration

    Raises
    ------
    ConvergenceError
        A scan overlaps no other, or an ICP fails (with iterations, fitness and RMSE).
    """
    scans, schedule, residual_region = _checked_inputs(
        scans, reference, scheme, max_correspondence_distance, residual_region
    )
    n = len(scans)
    clock = _StageClock(progress, total_steps=3 * n + (1 if scheme == "multiview" else 0))

    with clock.stage("prepare"):
        prep = prepare_campaign(
            scans,
            seed=seed,
            target_stride=target_stride,
            source_points=source_points,
            residual_points=residual_points,
            lowpass=lowpass,
            tick=clock.tick,
        )

    with clock.stage("overlap"):
        poses = [np.asarray(s.T_world_scan, dtype=np.float64).copy() for s in scans]
        ov = overlap_graph(prep, poses)
        parent = spanning_parents(ov, reference, min_overlap)

    with clock.stage("star"):
        pairwise, converged, fine = _register_star(
            prep,
            poses,
            parent,
            reference,
            schedule,
            rotation_eps=rotation_eps,
            translation_eps=translation_eps,
            kernel=kernel,
            tick=clock.tick,
        )
        # (the final pass: the multi-view refinement and the residuals on the fine planes too)
        use_fine_targets(prep, fine)
        del fine

    mv_iters = 0
    if scheme == "multiview":
        with clock.stage("multiview"):
            pairs = multiview_pairs(ov, parent, reference, min_overlap, max_neighbours)
            poses, mv_iters, mv_conv = refine_poses(
                prep,
                poses,
                pairs,
                reference,
                max_correspondence_distance=schedule[-1],
                max_iterations=int(multiview_iterations),
                rotation_eps=rotation_eps,
                translation_eps=translation_eps,
                kernel=kernel,
            )
            converged = [c and mv_conv for c in converged]
            converged[reference] = True
        clock.tick()

    with clock.stage("residuals"):
        residuals = residual_statistics(
            prep, poses, ov, residual_region, min_overlap, residual_targets(scans, prep, residual_region)
        )
        clock.tick(n)
    return Registration(
        reference=int(reference),
        T_world_scan=poses,
        scheme=scheme,
        converged=converged,
        pairwise=pairwise,
        edges=overlap_edges(ov, min_overlap),
        residuals=residuals,
        multiview_iterations=mv_iters,
        seconds=clock.finish(),
        dropped_points=[p.dropped for p in prep],
    )


def _checked_inputs(scans, reference, scheme, max_correspondence_distance, residual_region):
    """The scans as a list, the ICP schedule and the residual region as ``(lo, hi)`` arrays, or
    :class:`InputError` naming the bad argument."""
    # A sequence (a list, or a ScanStore read back one scan at a time) is kept as it is: never all
    # of a campaign's scans in memory at once.
    scans = scans if isinstance(scans, Sequence) else list(scans)
    n = len(scans)
    if n < 2:
        raise InputError("scans", f"need at least 2 scans, got {n}")
    if isinstance(reference, bool) or not isinstance(reference, (int, np.integer)) or not 0 <= reference < n:
        raise InputError("reference", f"must be a 0-based scan index in 0..{n - 1}, got {reference!r}")
    if scheme not in SCHEMES:
        raise InputError("scheme", f"must be one of {SCHEMES}, got {scheme!r}")
    schedule = [positive(v, "max_correspondence_distance") for v in np.atleast_1d(max_correspondence_distance)]
    if residual_region is not None and not hasattr(residual_region, "mask"):  # (an oriented box checks itself)
        try:
            lo, hi = (np.asarray(v, dtype=np.float64).reshape(3) for v in residual_region)
        except (TypeError, ValueError):
            raise InputError("residual_region", "expected a box (lo, hi) of two 3-vectors or a CollectorBox") from None
        residual_region = (lo, hi)
    for k, s in enumerate(scans):
        if not isinstance(s, Scan):
            raise InputError("scans", f"item {k} is not a Scan")
        if len(s) == 0:
            raise InputError("scans", f"scan {k} ({s.name!r}) is empty")
    return scans, schedule, residual_region


def _register_star(
    prep: list,
    poses: list,
    parent: dict,
    reference: int,
    schedule: list,
    *,
    rotation_eps: float,
    translation_eps: float,
    kernel: str,
    tick: Callable[[], None],
):
    """The star: each scan registered by pairwise ICP onto its parent (the reference for every scan
    that overlaps it), breadth-first so that a parent is placed before its children; the last stage of
    the schedule onto the parent's final-pass target (:meth:`PreparedScan.fine_target`, made once per
    parent). ``poses`` (``T_world_scan``) are updated in place; returns the pairwise results
    ``{(k, parent): IcpResult}``, per scan whether its ICP converged, and the final-pass targets made
    (scan → target)."""
    pairwise = {}
    converged = [True] * len(prep)
    fine = {}
    for k in breadth_first_order(parent, reference):
        p = parent[k]
        if p not in fine:
            fine[p] = prep[p].fine_target()
        res = _pairwise_icp(
            prep[k].source,
            (prep[p].target, fine[p]),
            k,
            p,
            invert(poses[p]) @ poses[k],
            schedule,
            rotation_eps=rotation_eps,
            translation_eps=translation_eps,
            kernel=kernel,
        )
        pairwise[(k, p)] = res
        converged[k] = bool(res.converged)
        poses[k] = poses[p] @ res.T_target_source
        tick()
    return pairwise, converged, fine


def _pairwise_icp(
    source: np.ndarray,
    targets: tuple,
    k: int,
    p: int,
    T: np.ndarray,
    schedule: list,
    *,
    rotation_eps: float,
    translation_eps: float,
    kernel: str,
) -> IcpResult:
    """Scan ``k``'s sample ``source`` onto scan ``p``'s targets ``(coarse, final)`` from ``T``
    (``T_p_k``), coarse to fine along ``schedule`` (its last stage onto the final target); a failure
    names both scans."""
    res = None
    for stage, mcd in enumerate(schedule):
        # (a stage before the last need not converge tightly: the next one starts from it)
        last = stage == len(schedule) - 1
        loose = 1.0 if last else STAGE_EPS_FACTOR
        try:
            res = icp(
                source,
                targets[1] if last else targets[0],
                T,
                max_correspondence_distance=mcd,
                kernel=kernel,
                rotation_eps=loose * rotation_eps,
                translation_eps=loose * translation_eps,
                warn_degenerate=False,
            )
        except ConvergenceError as exc:
            raise ConvergenceError(
                f"scan {k} onto scan {p}: {exc}",
                iterations=exc.iterations,
                fitness=exc.fitness,
                inlier_rmse=exc.inlier_rmse,
            ) from None
        T = res.T_target_source
    return res


class _StageClock:
    """Wall time of each stage (s, :attr:`seconds`) and the ``progress(done, total)`` steps."""

    def __init__(self, progress: Callable[[int, int], None] | None, total_steps: int):
        self.seconds = {}
        self._progress = progress
        self._total = total_steps
        self._done = 0
        self._t0 = time.perf_counter()

    def tick(self, steps: int = 1) -> None:
        for _ in range(steps):
            self._done += 1
            if self._progress is not None:
                self._progress(self._done, self._total)

    @contextlib.contextmanager
    def stage(self, name: str):
        t = time.perf_counter()
        yield
        self.seconds[name] = time.perf_counter() - t

    def finish(self) -> dict:
        """:attr:`seconds` with the ``"total"`` since the clock started."""
        self.seconds["total"] = time.perf_counter() - self._t0
        return self.seconds
