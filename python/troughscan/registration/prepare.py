"""Preparing one scan for registration (paper §3.2.1): its ICP target, its samples and, on request,
the paper's mild low-pass filter on the scan grid.

A scan with a row/column grid becomes a grid target (every ``target_stride``-th row and column,
local planes from the 3×3 window of that grid — its PCA plane for the coarse stages, its quadric patch
for the final pass — projective association); a scan without one becomes a KD-tree target. Frames:
everything here is in the scanner frame (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _core
from .._validate import finite_rows
from ..errors import InputError
from ..scanner.scan import Scan
from .quadric import cell_mean_planes
from .target import IcpTarget, columns_wrap

#: A KD-tree target (a scan without a grid) keeps at most this many points, drawn at random.
MAX_TREE_TARGET_POINTS = 1_000_000

#: Angular size of a grid target's cell (rad) that the projective association (3×3 cells) and the
#: normals (3×3 window) are made for: every 3rd row and column of a Focus3D scan at 1/8 (step
#: 360°/5120). A finer scan keeps it with a larger stride (1/4: 6, 1/2: 12) — with the stride fixed, the
#: association window would shrink with the step and the approximate poses of the far stations would fall
#: outside it (measured: at 1/4 two of the paper's 12 scans failed with stride 3 and converged with 6).
TARGET_CELL_RAD = 3 * 2.0 * np.pi / 5120
#: The registration's final pass (the pairwise ICP's last stage, the multi-view refinement and the
#: residuals) runs on grid targets whose local planes come from the quadric patch of each point's 3×3
#: window (its normal at the point, its mean height over the point's cell:
#: :func:`~troughscan.registration.quadric.cell_mean_planes`) rather than the window's PCA plane, which on
#: the curved rear face is biased ∝ the target's spacing² (issue 18). The coarse stages keep the window
#: planes: from the approximate poses, the quadric's tighter residuals narrow the robust kernel's basin
#: (measured at 1/8: two of the paper's 12 scans slid 0.1 m along the trough with them). ``False``: the
#: window planes throughout (for comparison). The quadric planes are made only for targets whose cell is
#: coarser than :data:`TARGET_CELL_RAD` by more than :data:`QUADRIC_CELL_FACTOR` (:func:`needs_quadric_planes`).
QUADRIC_PLANES = True
#: A target cell up to this factor above :data:`TARGET_CELL_RAD` keeps the window planes in the final pass
#: too: the window plane's bias grows ∝ cell², and at the design cell (every 3rd row and column at 1/8; 1/4
#: and finer keep that cell) the paper's 12 scans registered within 0.037 mm of their true poses at the rear
#: face with the window planes and with the quadric's alike, the quadric costing 1.67× the registration's
#: CPU time (26 → 43 CPU-s); at 1/32 (a cell 4× the design's) the window planes left 0.2–1.1 mm, the
#: quadric ≤ 0.07 mm.
QUADRIC_CELL_FACTOR = 1.25
#: The smallest automatic stride: coarser scans than 1/8 keep the stride 3 they were designed with.
MIN_TARGET_STRIDE = 3


@dataclass
class PreparedScan:
    """What registration keeps of one scan: a target (tree, normals, local planes) and samples."""

    index: int
    target: IcpTarget
    source: np.ndarray  # ICP sample, scanner frame, spatially ordered
    multiview_source: np.ndarray  # every few of `source`: one per pair and iteration is plenty
    residual_source: np.ndarray  # sample for the residual statistics, scanner frame
    dropped: int
    finite: np.ndarray | None  # mask of the scan's finite points; None: all are
    # The target has its final-pass planes (quadric patches) already, or has none to get (a KD-tree target).
    final: bool = True

    def fine_target(self) -> IcpTarget:
        """The target of the final pass: :attr:`target` with the local planes of
        :func:`~troughscan.registration.quadric.cell_mean_planes`, made from it now (nothing is kept for them
        before: registration holds one target a scan); :attr:`target` itself when it has them already."""
        return self.target if self.final else self.target.with_planes(*cell_mean_planes(self.target))


def use_fine_targets(prep: list, built: dict | None = None) -> None:
    """Every prepared scan's :attr:`~PreparedScan.target` replaced by its :meth:`~PreparedScan.fine_target`
    (those in ``built``, scan index → target, already made), one scan at a time."""
    built = built or {}
    for p in prep:
        if not p.final:
            p.target = built[p.index] if p.index in built else p.fine_target()
            p.final = True


def has_grid(scan: Scan) -> bool:
    """The scan carries its scanner's row/column grid."""
    return scan.row is not None and scan.col is not None and scan.grid_shape is not None


def is_full_turn(scan: Scan) -> bool:
    """A 360° scan's columns wrap around (the first and the last column are neighbours)."""
    return scan.grid_shape is not None and scan.col is not None and columns_wrap(scan.col, scan.grid_shape[1])


def grid_step(scan: Scan, pairs: int = 20_000) -> float | None:
    """The angular step (rad) between neighbouring columns of a gridded scan, from its points: the median
    of |Δazimuth| / |Δcolumn| over up to ``pairs`` points stored next to a point of the same row 1–4
    columns away (scanner frame: azimuth about z). ``None`` when the scan has no grid or too few such
    neighbours (points not stored in grid order)."""
    if not has_grid(scan) or len(scan.points) < 2:
        return None
    n = len(scan.points)
    i = np.unique(np.linspace(0, n - 2, min(pairs, n - 1)).astype(np.int64))
    dc = np.abs(scan.col[i + 1].astype(np.int64) - scan.col[i])
    ok = (scan.row[i + 1] == scan.row[i]) & (dc >= 1) & (dc <= 4)
    if np.count_nonzero(ok) < 100:
        return None
    i, dc = i[ok], dc[ok]
    a, b = np.asarray(scan.points[i]), np.asarray(scan.points[i + 1])
    daz = np.abs(np.angle(np.exp(1j * (np.arctan2(b[:, 1], b[:, 0]) - np.arctan2(a[:, 1], a[:, 0])))))
    step = float(np.median(daz / dc))
    return step if np.isfinite(step) and step > 0 else None


def auto_target_stride(scan: Scan, step=...) -> int:
    """The grid target stride that keeps a cell of :data:`TARGET_CELL_RAD` at the scan's :func:`grid_step`
    (``step``, rad, when already known; at least :data:`MIN_TARGET_STRIDE`; that when the step is unknown)."""
    step = grid_step(scan) if step is ... else step
    return MIN_TARGET_STRIDE if step is None else max(MIN_TARGET_STRIDE, int(round(TARGET_CELL_RAD / step)))


def needs_quadric_planes(stride: int, step: float | None) -> bool:
    """Whether a grid target of every ``stride``-th row and column of a scan with angular step ``step`` (rad;
    ``None``: unknown) gets the quadric planes for the final pass: when :data:`QUADRIC_PLANES` and its cell
    ``stride · step`` exceeds :data:`TARGET_CELL_RAD` by more than :data:`QUADRIC_CELL_FACTOR` (or the step is
    unknown)."""
    return QUADRIC_PLANES and (step is None or stride * step > QUADRIC_CELL_FACTOR * TARGET_CELL_RAD)


def checked_target_stride(target_stride) -> int | None:
    """``target_stride`` as given to the registration: ``None`` (automatic, :func:`auto_target_stride`)
    or an integer ≥ 1; raises :class:`InputError`."""
    if target_stride is None:
        return None
    if isinstance(target_stride, bool) or not isinstance(target_stride, (int, np.integer)) or target_stride < 1:
        raise InputError("target_stride", f"must be None (automatic) or an integer ≥ 1, got {target_stride!r}")
    return int(target_stride)


def prepare_campaign(
    scans,
    *,
    seed: int,
    target_stride: int | None,
    source_points: int,
    residual_points: int,
    lowpass: bool,
    tick=None,
) -> list[PreparedScan]:
    """Every scan of a campaign prepared in order (:func:`prepare_scan`), its samples drawn from one
    generator seeded by ``seed``: the one place the seed becomes samples, so that
    :func:`~troughscan.registration.register_scans` and
    :func:`~troughscan.registration.residuals.campaign_residuals` draw the same ones. ``target_stride``
    ``None``: each scan's :func:`auto_target_stride`. ``tick()`` is called after each scan (progress)."""
    target_stride = checked_target_stride(target_stride)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x4E6]))
    prep = []
    for k, s in enumerate(scans):
        step = grid_step(s)
        stride = auto_target_stride(s, step) if target_stride is None else target_stride
        prep.append(
            prepare_scan(
                k,
                s,
                target_stride=stride,
                source_points=int(source_points),
                residual_points=int(residual_points),
                lowpass=lowpass,
                rng=rng,
                quadric=needs_quadric_planes(stride, step),
            )
        )
        if tick is not None:
            tick()
    return prep


def prepare_scan(
    k: int,
    scan: Scan,
    *,
    target_stride: int,
    source_points: int,
    residual_points: int,
    lowpass: bool,
    rng: np.random.Generator,
    multiview_stride: int = 3,
    quadric: bool = True,
) -> PreparedScan:
    """Target and samples of scan ``k`` (the samples drawn from ``rng``, in this order); a grid target gets
    the quadric planes for the final pass when ``quadric`` (:func:`needs_quadric_planes`)."""
    pts = scan.points
    gridded = has_grid(scan)
    if lowpass and not gridded:
        raise InputError("lowpass", f"scan {k} ({scan.name!r}) has no row/column grid to filter on")
    finite = None  # mask of the finite points, computed only when some are not
    if gridded:
        if lowpass:
            finite = finite_rows(pts)
            pts = _grid_lowpass(scan, pts, finite)
        # Every target_stride-th row and column; normals from the 3×3 window of that grid (a
        # range jump above 5 cm is a depth edge, not the surface; the quadric patch's planes for the
        # final pass are made from it when it is needed: PreparedScan.fine_target); ICP onto this target
        # associates projectively (3×3 cells), not by KD-tree.
        target = IcpTarget.from_grid(
            pts,
            scan.row,
            scan.col,
            tuple(int(v) for v in scan.grid_shape),
            stride=target_stride,
            wrap=is_full_turn(scan),
        )
        dropped = target.num_dropped
    else:
        finite = finite_rows(pts)
        tp = np.ascontiguousarray(pts[finite])
        if tp.shape[0] > MAX_TREE_TARGET_POINTS:
            tp = tp[np.sort(rng.choice(tp.shape[0], MAX_TREE_TARGET_POINTS, replace=False))]
        target = IcpTarget(tp, viewpoint=[0.0, 0.0, 0.0])
        dropped = int(pts.shape[0] - np.count_nonzero(finite))
    if dropped and finite is None:
        finite = finite_rows(pts)
    m = len(target)
    pick = np.sort(rng.choice(m, min(source_points, m), replace=False))
    # (a grid target's points are pts[target.index], in that order, kept in Rust)
    source = np.ascontiguousarray(pts[target.index[pick]] if gridded else target.points[pick])
    n_fin = pts.shape[0] - dropped
    pick = np.sort(rng.choice(n_fin, min(residual_points, n_fin), replace=False))
    raw = scan.points  # (the residual statistics are measured on the raw points, filtered or not)
    residual_source = np.ascontiguousarray(raw[pick] if not dropped else raw[np.flatnonzero(finite)[pick]])
    mv = np.ascontiguousarray(source[:: max(1, multiview_stride)])
    final = not (gridded and quadric and QUADRIC_PLANES)
    return PreparedScan(k, target, source, mv, residual_source, dropped, finite if dropped else None, final)


def _grid_lowpass(scan: Scan, pts: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """The scan's points with the finite ones replaced by their 3×3-window local-plane projection
    on the scan grid (depth edges above 5 cm left out): the paper's mild low-pass filter."""
    rows, cols = (int(v) for v in scan.grid_shape)
    fi = np.flatnonzero(finite)
    filt = np.asarray(
        _core.grid_lowpass(
            np.ascontiguousarray(pts[fi]),
            np.ascontiguousarray(scan.row[fi], dtype=np.int32),
            np.ascontiguousarray(scan.col[fi], dtype=np.int32),
            (rows, cols),
            1,
            0.05,
            is_full_turn(scan),
        )
    )
    pts = pts.copy()
    pts[fi] = filt
    return pts
