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

Scan numbering: **0-based** everywhere (Python, CLI ``--reference``, ``registration.json``):
the paper's reference, scan 2, is ``reference=1``. The world frame of the result is the reference
scan's given ``T_world_scan`` (which it keeps).

Frames: ``Scan.points`` are in the scanner frame; poses ``T_world_scan``; all lengths in metres,
reports in millimetres.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from .. import _core
from .._validate import finite_rows, positive
from ..errors import ConvergenceError, InputError
from .icp import IcpResult, IcpTarget, columns_wrap, icp
from ..scanner.scan import Scan
from ..geometry.transforms import apply, exp_twist, in_box, invert, skew

SCHEMES = ("multiview", "star")

#: Residuals beyond this are not alignment error but outliers (mixed pixels, multipath up to
#: +20 mm; the paper's colour maps span ±20 mm) and are left out of the statistics (m).
RESIDUAL_GATE = 0.02

#: The pairwise ICP stages before the last of ``max_correspondence_distance`` stop at this
#: multiple of ``rotation_eps``/``translation_eps``; the last stage starts there and converges to
#: the tolerances themselves.
STAGE_EPS_FACTOR = 100.0

#: Height above the floor below which :func:`collector_region` cuts (m).
FLOOR_CLEARANCE = 0.08


# ----------------------------------------------------------------------------------------------
# Preparing one scan


@dataclass
class _Prepared:
    """What registration keeps of one scan: a target (tree, normals, local planes) and samples."""

    index: int
    target: IcpTarget
    source: np.ndarray  # ICP sample, scanner frame, spatially ordered
    multiview_source: np.ndarray  # every few of `source`: one per pair and iteration is plenty
    residual_source: np.ndarray  # sample for the residual statistics, scanner frame
    dropped: int
    finite: Optional[np.ndarray]  # mask of the scan's finite points; None: all are


def _prepare(k: int, scan: Scan, *, target_stride: int, source_points: int, residual_points: int,
             lowpass: bool, rng: np.random.Generator, multiview_stride: int = 3) -> _Prepared:
    pts = scan.points
    has_grid = scan.row is not None and scan.col is not None and scan.grid_shape is not None
    if lowpass and not has_grid:
        raise InputError("lowpass", f"scan {k} ({scan.name!r}) has no row/column grid to filter on")
    finite = None  # mask of the finite points, computed only when some are not
    if has_grid:
        rows, cols = (int(v) for v in scan.grid_shape)
        wrap = _is_full_turn(scan)
        if lowpass:
            finite = finite_rows(pts)
            fi = np.flatnonzero(finite)
            filt = np.asarray(_core.grid_lowpass(np.ascontiguousarray(pts[fi]), np.ascontiguousarray(scan.row[fi], dtype=np.int32),
                                                 np.ascontiguousarray(scan.col[fi], dtype=np.int32), (rows, cols), 1, 0.05, wrap))
            pts = pts.copy()
            pts[fi] = filt
        # Every target_stride-th row and column; normals from the 3×3 window of that grid (a
        # range jump above 5 cm is a depth edge, not the surface); ICP onto this target associates
        # projectively (3×3 cells), not by KD-tree.
        target = IcpTarget.from_grid(pts, scan.row, scan.col, (rows, cols), stride=target_stride, wrap=wrap)
        dropped = target.num_dropped
    else:
        finite = finite_rows(pts)
        tp = np.ascontiguousarray(pts[finite])
        if tp.shape[0] > 1_000_000:
            tp = tp[np.sort(rng.choice(tp.shape[0], 1_000_000, replace=False))]
        target = IcpTarget(tp, viewpoint=[0.0, 0.0, 0.0])
        dropped = int(pts.shape[0] - np.count_nonzero(finite))
    if dropped and finite is None:
        finite = finite_rows(pts)
    m = len(target)
    pick = np.sort(rng.choice(m, min(source_points, m), replace=False))
    # (a grid target's points are pts[target.index], in that order, kept in Rust)
    source = np.ascontiguousarray(pts[target.index[pick]] if has_grid else target.points[pick])
    n_fin = pts.shape[0] - dropped
    pick = np.sort(rng.choice(n_fin, min(residual_points, n_fin), replace=False))
    raw = scan.points  # (the residual statistics are measured on the raw points, filtered or not)
    residual_source = np.ascontiguousarray(raw[pick] if not dropped else raw[np.flatnonzero(finite)[pick]])
    mv = np.ascontiguousarray(source[:: max(1, multiview_stride)])
    return _Prepared(k, target, source, mv, residual_source, dropped, finite if dropped else None)


def _is_full_turn(scan: Scan) -> bool:
    """A 360° scan's columns wrap around (the first and the last column are neighbours)."""
    return scan.grid_shape is not None and scan.col is not None and columns_wrap(scan.col, scan.grid_shape[1])


# ----------------------------------------------------------------------------------------------
# Results


@dataclass
class ScanResiduals:
    """Residual alignment error of one scan against all the others in their overlap (Table 3).

    Each sampled point of the scan is compared with the local surface (least-squares plane of a
    3×3 grid window) of the nearest other scan; residuals beyond :data:`RESIDUAL_GATE` are
    outliers and left out.

    Attributes
    ----------
    mean_mm, sigma_mm : float
        Mean and standard deviation of the signed residuals (mm).
    count : int
        Sampled points with a residual inside the gate (the overlap).
    sigma_robust_mm : float
        1.4826 × median absolute deviation (mm): equals σ for Gaussian residuals.
    skewness, excess_kurtosis : float
    ks_statistic : float
        Kolmogorov–Smirnov distance of the standardised residuals from N(0, 1).
    gaussian : bool
        The Gaussianity check (paper §3.2.1: Gaussian residuals mean no residual misalignment):
        ``ks_statistic < 0.03`` and ``|skewness| < 0.25``.
    outlier_fraction : float
        Fraction of matched points beyond the gate.
    residuals_mm : (count,) float32
        The residuals themselves (for the histograms).
    """

    mean_mm: float
    sigma_mm: float
    count: int
    sigma_robust_mm: float
    skewness: float
    excess_kurtosis: float
    ks_statistic: float
    gaussian: bool
    outlier_fraction: float
    residuals_mm: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        return {"residual_mean_mm": self.mean_mm, "residual_sigma_mm": self.sigma_mm, "overlap_points": self.count,
                "residual_sigma_robust_mm": self.sigma_robust_mm, "skewness": self.skewness,
                "excess_kurtosis": self.excess_kurtosis, "ks_statistic": self.ks_statistic,
                "gaussian": self.gaussian, "outlier_fraction": self.outlier_fraction}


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

    def to_dict(self, files: Optional[Sequence[str]] = None) -> dict:
        scans = []
        for k, T in enumerate(self.T_world_scan):
            d = {"file": None if files is None else str(files[k]), "T_world_scan": np.asarray(T).tolist(),
                 "converged": bool(self.converged[k]), "dropped_points": int(self.dropped_points[k]) if self.dropped_points else 0}
            d.update(self.residuals[k].to_dict())
            pw = next((v for (i, _), v in self.pairwise.items() if i == k), None)
            if pw is not None:
                d.update({"icp_fitness": pw.fitness, "icp_inlier_rmse_mm": 1e3 * pw.inlier_rmse,
                          "icp_iterations": pw.num_iterations, "icp_constraint_ratio": pw.constraint_ratio})
            scans.append(d)
        return {"reference_scan": int(self.reference), "numbering": "0-based", "scheme": self.scheme,
                "multiview_iterations": int(self.multiview_iterations), "scans": scans,
                "uncertainty_mm": self.uncertainty_mm, "deformation_threshold_mm": self.deformation_threshold_mm,
                "residual_gate_mm": 1e3 * RESIDUAL_GATE,
                "edges": [{"source": int(i), "target": int(j), "overlap": float(o)} for i, j, o in self.edges],
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()},
                "frame": "world = the reference scan's given T_world_scan; metres"}


# ----------------------------------------------------------------------------------------------
# The overlap graph


def _overlap_graph(prep: list, poses: list, probe: int = 4000, radius: float = 0.05):
    """Fraction of each scan's sample that lies within ``radius`` of every other scan."""
    n = len(prep)
    ov = np.zeros((n, n))
    for i in range(n):
        s = prep[i].source
        s = s[:: max(1, s.shape[0] // probe)]
        for j in range(n):
            if i == j:
                continue
            M = invert(poses[j]) @ poses[i]
            d = prep[j].target.distances(s, M, radius)
            ov[i, j] = float(np.isfinite(d).mean())
    return ov


def _spanning_parents(ov: np.ndarray, reference: int, min_overlap: float) -> dict:
    """Maximum-overlap spanning tree rooted at the reference (Prim): scan → scan it registers onto.
    Scans overlapping the reference directly (≥ ``min_overlap``) register onto it (the star)."""
    n = ov.shape[0]
    sym = np.minimum(ov, ov.T)
    parent = {}
    placed = {reference}
    for k in range(n):
        if k != reference and sym[k, reference] >= min_overlap:
            parent[k] = reference
            placed.add(k)
    while len(placed) < n:
        best = (-1.0, None, None)
        for k in range(n):
            if k in placed:
                continue
            for p in placed:
                if sym[k, p] > best[0]:
                    best = (sym[k, p], k, p)
        o, k, p = best
        if o < min_overlap:
            missing = sorted(set(range(n)) - placed)
            raise ConvergenceError(f"scans {missing} overlap no placed scan (best overlap {o:.3f} < "
                                   f"min_overlap={min_overlap}); check their approximate poses",
                                   iterations=0, fitness=float(o), inlier_rmse=float("nan"))
        parent[k] = p
        placed.add(k)
    return parent


# ----------------------------------------------------------------------------------------------
# Multi-view refinement


def _multiview(prep: list, poses: list, edges: list, reference: int, *, max_correspondence_distance: float,
               max_iterations: int, rotation_eps: float, translation_eps: float, kernel: str):
    """Simultaneous point-to-plane refinement of all poses (reference fixed).

    For an edge (i → j) the residual of a point of i against j's local plane depends only on the
    relative pose, so its Jacobian w.r.t. a world perturbation of pose i is the negative of that
    w.r.t. pose j: each edge adds ``[[A, −A], [−A, A]]`` and ``[b, −b]`` to the joint system, with
    A, b the edge's ICP normal equations carried from j's (centred) frame to the world frame.
    """
    n = len(poses)
    free = [k for k in range(n) if k != reference]
    col = {k: m for m, k in enumerate(free)}
    # Rotations about a world point near the data keep the joint system well conditioned.
    w0 = np.mean([P[:3, 3] for P in poses], axis=0)
    poses = [P.copy() for P in poses]
    iters = 0
    converged = False
    for it in range(max_iterations):
        H = np.zeros((6 * len(free), 6 * len(free)))
        g = np.zeros(6 * len(free))
        for i, j in edges:
            M = invert(poses[j]) @ poses[i]
            sysd = prep[j].target._inner.normal_equations(prep[i].multiview_source, np.ascontiguousarray(M), "point_to_plane",
                                                          max_correspondence_distance, kernel, None,
                                                          "grid" if prep[j].target.has_grid else "kdtree")
            if sysd["count"] < 30:
                continue
            A_t, b_t = np.asarray(sysd["h"]), np.asarray(sysd["g"])
            Rj = poses[j][:3, :3]
            s = Rj @ prep[j].target.center + poses[j][:3, 3] - w0
            B = np.zeros((6, 6))
            B[:3, :3] = Rj
            B[:3, 3:] = skew(s) @ Rj
            B[3:, 3:] = Rj
            A = B @ A_t @ B.T
            b = B @ b_t
            for a, sa in ((i, 1.0), (j, -1.0)):
                if a not in col:
                    continue
                ia = 6 * col[a]
                g[ia:ia + 6] += sa * b
                for c, sc in ((i, 1.0), (j, -1.0)):
                    if c not in col:
                        continue
                    ic = 6 * col[c]
                    H[ia:ia + 6, ic:ic + 6] += sa * sc * A
        try:
            delta = np.linalg.solve(H, -g)
        except np.linalg.LinAlgError:
            raise ConvergenceError("multi-view refinement: singular joint system (a scan is not constrained)",
                                   iterations=it, fitness=float("nan"), inlier_rmse=float("nan")) from None
        if not np.isfinite(delta).all():
            raise ConvergenceError("multi-view refinement diverged", iterations=it, fitness=float("nan"),
                                   inlier_rmse=float("nan"))
        Tw, Tw_inv = np.eye(4), np.eye(4)
        Tw[:3, 3], Tw_inv[:3, 3] = w0, -w0
        step_r = step_t = 0.0
        for k in free:
            d = delta[6 * col[k]: 6 * col[k] + 6]
            poses[k] = Tw @ exp_twist(d) @ Tw_inv @ poses[k]
            # motion of the scan's data centre
            c = poses[k][:3, 3] - w0
            step_r = max(step_r, float(np.linalg.norm(d[:3])))
            step_t = max(step_t, float(np.linalg.norm(d[3:] + np.cross(d[:3], c))))
        iters = it + 1
        if step_r <= rotation_eps and step_t <= translation_eps:
            converged = True
            break
    return poses, iters, converged


# ----------------------------------------------------------------------------------------------
# Residual statistics (Table 3, Fig. 5a)


@dataclass
class _GridSurface:
    """A scan at full resolution with its grid (scanner frame), as a residual target."""

    points: np.ndarray
    row: np.ndarray
    col: np.ndarray
    grid_shape: tuple
    wrap: bool


def _residual_targets(scans: Sequence[Scan], prep: list, region) -> list:
    """The surfaces the residuals are measured to: each scan at full grid resolution, as 3×3 local
    planes on its scan grid (``_core.grid_plane_residuals``: matches found projectively on the
    grid, planes evaluated only where a residual asks).

    The registration targets use every ``target_stride``-th row and column; their local planes
    span that much more distance, and a plane through a curved patch sits off the surface by
    about κ·r²/2 — on the trough's rear face (κ ≈ 0.29 /m) about 0.1–0.25 mm for the far overlaps,
    which would show as a bias of every residual mean. At full resolution the patch is the
    smallest the scan has. Without a grid or a region the registration target is used.
    """
    out = []
    for k, s in enumerate(scans):
        has_grid = s.row is not None and s.col is not None and s.grid_shape is not None
        if region is None or not has_grid:
            out.append(prep[k].target)
            continue
        finite = prep[k].finite
        take = (lambda a: a) if finite is None else (lambda a, m=finite: a[m])
        out.append(_GridSurface(np.ascontiguousarray(take(s.points)), np.ascontiguousarray(take(s.row), dtype=np.int32),
                                np.ascontiguousarray(take(s.col), dtype=np.int32), tuple(int(v) for v in s.grid_shape),
                                _is_full_turn(s)))
    return out


def _residuals_onto(target, sources: list, Ms: list, max_distance: float) -> list:
    """``[(signed residual m, NaN unmatched; distance to the matched point m)]`` of each source
    mapped by its ``M`` (into the target's frame) onto a residual target of
    :func:`_residual_targets`."""
    Ms = [np.ascontiguousarray(M) for M in Ms]
    if isinstance(target, _GridSurface):
        try:
            return _core.grid_plane_residuals(target.points, target.row, target.col, target.grid_shape, target.wrap,
                                              sources, Ms, max_distance)
        except ValueError as exc:
            raise InputError("scans", f"residuals on a scan grid: {exc}") from None
    out = []
    for src, M in zip(sources, Ms):
        r, _, d = target._inner.residuals(src, M, "point_to_plane", max_distance)
        out.append((r, d))
    return out


def _residual_stats(prep: list, poses: list, overlaps: np.ndarray, region, min_overlap: float,
                    targets: Optional[list] = None) -> list:
    """Per scan: the residuals of its residual sample (inside ``region``) to the nearest other
    overlapping scan's surface, with their statistics (:class:`ScanResiduals`)."""
    from scipy import stats

    n = len(prep)
    targets = targets or [p.target for p in prep]
    srcs = []
    for i in range(n):
        src = prep[i].residual_source
        if region is not None:
            lo, hi = region
            src = np.ascontiguousarray(src[in_box(poses[i], src, lo, hi)])
        srcs.append(src)
    best_r = [np.full(src.shape[0], np.nan) for src in srcs]
    best_d = [np.full(src.shape[0], np.inf) for src in srcs]
    # Target by target (one full-resolution surface in memory at a time); a point keeps the
    # residual to its nearest surface, ties to the lower scan number.
    for j in range(n):
        who = [i for i in range(n) if i != j and overlaps[i, j] >= min_overlap and srcs[i].shape[0]]
        if not who:
            continue
        res = _residuals_onto(targets[j], [srcs[i] for i in who], [invert(poses[j]) @ poses[i] for i in who], 0.1)
        for i, (r, d) in zip(who, res):
            better = np.isfinite(r) & (d < best_d[i])
            best_r[i][better] = r[better]
            best_d[i][better] = d[better]
    out = []
    for i in range(n):
        best = best_r[i]
        matched = best[np.isfinite(best)]
        inside = matched[np.abs(matched) <= RESIDUAL_GATE]
        if inside.size < 10:
            out.append(ScanResiduals(float("nan"), float("nan"), int(inside.size), float("nan"), float("nan"),
                                     float("nan"), float("nan"), False, float("nan"), inside.astype(np.float32) * 1e3))
            continue
        mean = float(inside.mean())
        sd = float(inside.std(ddof=1))
        mad = float(1.4826 * np.median(np.abs(inside - np.median(inside))))
        z = (inside - mean) / sd
        ks = float(stats.kstest(z, "norm").statistic)
        skew = float(stats.skew(inside))
        kurt = float(stats.kurtosis(inside))
        out.append(ScanResiduals(1e3 * mean, 1e3 * sd, int(inside.size), 1e3 * mad, skew, kurt, ks,
                                 bool(ks < 0.03 and abs(skew) < 0.25),
                                 float(1.0 - inside.size / max(matched.size, 1)), (inside * 1e3).astype(np.float32)))
    return out


# ----------------------------------------------------------------------------------------------
# The public entry point


def register_scans(scans: Sequence[Scan], reference: int = 1, *, scheme: str = "multiview", lowpass: bool = False,
                   max_correspondence_distance: Sequence[float] = (0.2, 0.05), min_overlap: float = 0.05,
                   max_neighbours: int = 4, target_stride: int = 3, source_points: int = 100_000,
                   residual_points: int = 100_000, residual_region=None, multiview_iterations: int = 30,
                   rotation_eps: float = 1e-7, translation_eps: float = 1e-6, kernel: str = "tukey", seed: int = 0,
                   progress: Optional[Callable[[int, int], None]] = None) -> Registration:
    """Register a scan campaign into the reference scan's frame.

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
        Coarse-to-fine schedule of the pairwise ICP (m); the last value is also the multi-view gate.
    min_overlap : float
        Pairs overlapping less (fraction of the sample within 5 cm) are not neighbours.
    max_neighbours : int
        Multi-view edges: each scan with its best-overlapping ``max_neighbours`` others (and the
        reference).
    target_stride : int
        Targets use every ``target_stride``-th grid row and column.
    source_points, residual_points : int
        Sample sizes per scan for ICP and for the residual statistics.
    residual_region : ((3,), (3,)) array_like, optional
        World-frame box ``(lo, hi)`` to which the residual statistics are restricted (e.g. the
        collector, as in the paper); default all overlap.
    multiview_iterations : int
    rotation_eps, translation_eps : float
        Convergence of each ICP and of the multi-view refinement (rad, m per step).
    kernel : str
        Robust kernel of every ICP (see :func:`troughscan.icp.icp`).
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
    scans = list(scans)
    n = len(scans)
    if n < 2:
        raise InputError("scans", f"need at least 2 scans, got {n}")
    if isinstance(reference, bool) or not isinstance(reference, (int, np.integer)) or not 0 <= reference < n:
        raise InputError("reference", f"must be a 0-based scan index in 0..{n - 1}, got {reference!r}")
    if scheme not in SCHEMES:
        raise InputError("scheme", f"must be one of {SCHEMES}, got {scheme!r}")
    schedule = [positive(v, "max_correspondence_distance") for v in np.atleast_1d(max_correspondence_distance)]
    if residual_region is not None:
        lo, hi = (np.asarray(v, dtype=np.float64).reshape(3) for v in residual_region)
        residual_region = (lo, hi)
    for k, s in enumerate(scans):
        if not isinstance(s, Scan):
            raise InputError("scans", f"item {k} is not a Scan")
        if len(s) == 0:
            raise InputError("scans", f"scan {k} ({s.name!r}) is empty")
    timing = {}
    t0 = time.perf_counter()
    total_steps = 3 * n + (1 if scheme == "multiview" else 0)
    done = 0

    def tick():
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total_steps)

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x4E6]))
    prep = []
    for k, s in enumerate(scans):
        prep.append(_prepare(k, s, target_stride=int(target_stride), source_points=int(source_points),
                             residual_points=int(residual_points), lowpass=lowpass, rng=rng))
        tick()
    timing["prepare"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    poses = [np.asarray(s.T_world_scan, dtype=np.float64).copy() for s in scans]
    ov = _overlap_graph(prep, poses)
    parent = _spanning_parents(ov, reference, min_overlap)
    timing["overlap"] = time.perf_counter() - t1

    # Star: pairwise ICP onto the parent (the reference for every scan that overlaps it),
    # breadth-first so that a parent is placed before its children.
    t2 = time.perf_counter()
    order = []
    frontier = [reference]
    while frontier:
        nxt = []
        for p in frontier:
            for k in sorted(c for c, q in parent.items() if q == p):
                order.append(k)
                nxt.append(k)
        frontier = nxt
    pairwise = {}
    converged = [True] * n
    for k in order:
        p = parent[k]
        T = invert(poses[p]) @ poses[k]
        res = None
        for stage, mcd in enumerate(schedule):
            # (a stage before the last need not converge tightly: the next one starts from it)
            loose = 1.0 if stage == len(schedule) - 1 else STAGE_EPS_FACTOR
            try:
                res = icp(prep[k].source, prep[p].target, T, max_correspondence_distance=mcd, kernel=kernel,
                          rotation_eps=loose * rotation_eps, translation_eps=loose * translation_eps, warn_degenerate=False)
            except ConvergenceError as exc:
                raise ConvergenceError(f"scan {k} onto scan {p}: {exc}", iterations=exc.iterations,
                                       fitness=exc.fitness, inlier_rmse=exc.inlier_rmse) from None
            T = res.T_target_source
        pairwise[(k, p)] = res
        converged[k] = bool(res.converged)
        poses[k] = poses[p] @ T
        tick()
    timing["star"] = time.perf_counter() - t2

    edges_all = [(i, j, float(ov[i, j])) for i in range(n) for j in range(n) if i != j and min(ov[i, j], ov[j, i]) >= min_overlap]
    mv_iters = 0
    if scheme == "multiview":
        t3 = time.perf_counter()
        # Each scan with its best neighbours (and the reference); both directions of every pair.
        sym = np.minimum(ov, ov.T)
        pairs = set()
        for i in range(n):
            cand = [j for j in np.argsort(-sym[i]) if j != i and sym[i, j] >= min_overlap][: int(max_neighbours)]
            if reference != i and sym[i, reference] >= min_overlap:
                cand.append(reference)
            for j in cand:
                pairs.add((min(i, j), max(i, j)))
        pairs |= {(min(k, p), max(k, p)) for k, p in parent.items()}
        directed = sorted([(i, j) for i, j in pairs] + [(j, i) for i, j in pairs])
        poses, mv_iters, mv_conv = _multiview(prep, poses, directed, reference,
                                              max_correspondence_distance=schedule[-1],
                                              max_iterations=int(multiview_iterations), rotation_eps=rotation_eps,
                                              translation_eps=translation_eps, kernel=kernel)
        converged = [c and mv_conv for c in converged]
        converged[reference] = True
        timing["multiview"] = time.perf_counter() - t3
        tick()

    t4 = time.perf_counter()
    residuals = _residual_stats(prep, poses, ov, residual_region, min_overlap,
                                _residual_targets(scans, prep, residual_region))
    for _ in range(n):
        tick()
    timing["residuals"] = time.perf_counter() - t4
    timing["total"] = time.perf_counter() - t0
    return Registration(reference=int(reference), T_world_scan=poses, scheme=scheme, converged=converged,
                        pairwise=pairwise, edges=edges_all, residuals=residuals, multiview_iterations=mv_iters,
                        seconds=timing, dropped_points=[p.dropped for p in prep])


# ----------------------------------------------------------------------------------------------
# Merge, figures, files


def merge_scans(scans: Sequence[Scan], T_world_scan: Sequence[np.ndarray], *, region=None, stride: int = 1):
    """One cloud in the world frame with the scan id of every point.

    Parameters
    ----------
    scans : sequence of Scan
    T_world_scan : sequence of (4, 4)
        Registered poses.
    region : ((3,), (3,)), optional
        World-frame box to keep.
    stride : int
        Keep every ``stride``-th point of each scan.

    Returns
    -------
    points : (N, 3) float64
        World frame (m). Non-finite points are dropped.
    scan : (N,) uint16
        0-based scan index of each point.
    """
    pts, ids = [], []
    for k, (s, T) in enumerate(zip(scans, T_world_scan)):
        p = s.points[:: int(stride)]
        if region is not None:
            p = apply(T, p[in_box(T, p, region[0], region[1])])  # (non-finite points fall out)
        else:
            p = apply(T, p[finite_rows(p)])
        pts.append(p)
        ids.append(np.full(p.shape[0], k, dtype=np.uint16))
    return np.concatenate(pts), np.concatenate(ids)


def plot_residual_histograms(reg: Registration, path, names: Optional[Sequence[str]] = None) -> None:
    """Fig. 5a: the residual histogram of every scan with its Gaussian fit, written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io._atomic import atomic_path

    n = len(reg.residuals)
    cols = 4
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    edges = np.linspace(-1e3 * RESIDUAL_GATE, 1e3 * RESIDUAL_GATE, 81)
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_axis_off()
            continue
        r = reg.residuals[k]
        label = names[k] if names is not None else f"scan {k}"
        if r.count:
            counts, _ = np.histogram(r.residuals_mm, bins=edges, density=True)
            ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.7)
            x = np.linspace(edges[0], edges[-1], 400)
            ax.plot(x, np.exp(-0.5 * ((x - r.mean_mm) / r.sigma_mm) ** 2) / (r.sigma_mm * math.sqrt(2 * math.pi)),
                    color="tab:red", lw=1)
            ax.set_title(f"{label}{' (ref)' if k == reg.reference else ''}: μ={r.mean_mm:+.3f}, σ={r.sigma_mm:.2f} mm",
                         fontsize=8)
        else:
            ax.set_title(f"{label}: no overlap", fontsize=8)
        ax.set_xlabel("residual (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("Residual alignment error of each scan against all others (Gaussian fit in red)", fontsize=9)
    # fixed margins (tight_layout costs more than drawing the 12 panels)
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.08, top=1.0 - 0.75 / (2.4 * rows), wspace=0.25, hspace=0.75)
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def write_registration_json(reg: Registration, path, files: Optional[Sequence[str]] = None) -> None:
    """``registration.json``: reference, per-scan poses and Table 3 statistics, written atomically."""
    from ..io._atomic import write_text_atomic

    write_text_atomic(Path(path), json.dumps(reg.to_dict(files), indent=1))


# ----------------------------------------------------------------------------------------------
# CLI


def collector_region(collector_dict: dict, margin: float = 0.1):
    """World-frame box around the collector structure described by a campaign's ``collector``
    entry (m), with ``margin``: the paper's overlap statistics and merged cloud are of the trough.

    The floor is cut off (8 cm above it): the lowest rib edges come within ~15 cm of the floor,
    inside the inspection's ±20 cm gate, and floor points would pull the best-fit.
    """
    from ..collector.model import Collector

    c = Collector.from_dict(collector_dict)
    (x0, y0), (x1, y1) = c.structure_extent()
    half = 0.5 * c.length
    y_lo = max(y0 - margin, -c.vertex_height + FLOOR_CLEARANCE)
    return (np.array([x0 - margin, y_lo, -half - margin]), np.array([x1 + margin, y1 + margin, half + margin]))


def add_register_subcommand(subparsers) -> argparse.ArgumentParser:
    """Add ``troughscan register CAMPAIGN.json --out DIR [--reference K]``."""
    p = subparsers.add_parser(
        "register", help="register the scans of a campaign into one frame (ICP; Table 3, Fig. 5)",
        description="Read CAMPAIGN.json ({\"scans\": [{\"file\", \"T_world_scan_approx\"}]}, files relative to "
                    "it), register every scan into the reference scan's frame and write DIR/merged.ply "
                    "(world frame, 'scan' property, 0-based), DIR/registration.json and "
                    "DIR/residual_histograms.png.")
    p.add_argument("campaign", metavar="CAMPAIGN.json",
                   help="campaign JSON, or a multi-scan file (E57) whose header poses are the approximate poses")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--reference", type=int, default=1, metavar="K",
                   help="0-based index of the reference scan (default 1: the paper's scan 2)")
    p.add_argument("--scheme", choices=SCHEMES, default="multiview")
    p.add_argument("--lowpass", action="store_true", help="mild low-pass filter on the scan grid before alignment")
    p.add_argument("--all-points", action="store_true",
                   help="statistics and merged cloud over everything (default: the collector box when the "
                        "campaign describes the collector)")
    p.add_argument("--merge-stride", type=int, default=1, metavar="S", help="keep every S-th point in merged.ply")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--units", choices=("m", "mm"), default=None, help="units of the scan files (default metres)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run_register_cli)
    return p


def _load_campaign(path: Path, units=None):
    """Scans and approximate poses from a campaign JSON, or from a multi-scan file (E57: the poses
    in its header are the approximate poses). Scan files may be any format of :mod:`troughscan.io`;
    an entry with ``"scan_index": k`` takes the k-th scan of its file."""
    from ..errors import FileFormatError
    from ..io.scans import read_scans

    if path.suffix.lower() != ".json":
        scans = read_scans(path, units)
        if len(scans) < 2:
            raise FileFormatError(path, f"holds {len(scans)} scan(s): registration needs at least two")
        for s in scans:
            _fill_grid_shape(s)
        return {}, scans, [f"{path.name}#{k}" for k in range(len(scans))]
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"cannot read campaign JSON ({exc})") from None
    entries = doc.get("scans") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not entries:
        raise FileFormatError(path, "expected {\"scans\": [{\"file\", \"T_world_scan_approx\"}, ...]}")
    scans, files, cache = [], [], {}
    for k, e in enumerate(entries):
        if not isinstance(e, dict) or "file" not in e:
            raise FileFormatError(path, f"scans[{k}] lacks 'file'")
        f = (path.parent / e["file"]).resolve()
        if f not in cache:
            cache[f] = read_scans(f, units)
        index = int(e.get("scan_index", 0))
        if not 0 <= index < len(cache[f]):
            raise FileFormatError(path, f"scans[{k}]: {e['file']} has no scan {index}")
        scan = cache[f][index]
        T = e.get("T_world_scan_approx", e.get("T_world_scan_approximate"))
        if T is None:
            raise FileFormatError(path, f"scans[{k}] lacks 'T_world_scan_approx'")
        T = np.asarray(T, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise FileFormatError(path, f"scans[{k}].T_world_scan_approx is not a finite 4x4 matrix")
        scan.T_world_scan = T
        _fill_grid_shape(scan)
        scans.append(scan)
        files.append(e["file"] if "scan_index" not in e else f"{e['file']}#{index}")
    return doc, scans, files


def _fill_grid_shape(scan: Scan) -> None:
    if scan.grid_shape is None and scan.row is not None and len(scan):
        scan.grid_shape = (int(scan.row.max()) + 1, int(scan.col.max()) + 1)


def run_register_cli(args: argparse.Namespace) -> int:
    """Run ``troughscan register``; returns 0 when every scan converged, 1 otherwise (files are
    written anyway, with ``converged: false``)."""
    from ..io.ply import write_points_ply
    from ..progress import progress_bar

    path = Path(args.campaign)
    doc, scans, files = _load_campaign(path, args.units)
    region = None
    if not args.all_points and isinstance(doc.get("collector"), dict):
        region = collector_region(doc["collector"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with progress_bar(3 * len(scans) + 1, "registering", not args.quiet) as bar:
        reg = register_scans(scans, reference=args.reference, scheme=args.scheme, lowpass=args.lowpass,
                             residual_region=region, seed=args.seed, progress=bar)
    t1 = time.perf_counter()
    pts, ids = merge_scans(scans, reg.T_world_scan, region=region, stride=max(1, args.merge_stride))
    inputs = [path] + [path.parent / f.split("#")[0] for f in files]
    write_points_ply(out / "merged.ply", pts, {"scan": ids}, inputs=inputs,
                     comments=["troughscan registered campaign", "frame: world (reference scan's pose), metres",
                               f"reference_scan {reg.reference} (0-based)"])
    write_registration_json(reg, out / "registration.json", files)
    plot_residual_histograms(reg, out / "residual_histograms.png", names=[Path(f).stem for f in files])
    if not args.quiet:
        print(f"{len(scans)} scans registered ({reg.scheme}) in {t1 - t0:.1f} s; residual σ "
              f"{min(r.sigma_mm for r in reg.residuals):.2f}–{max(r.sigma_mm for r in reg.residuals):.2f} mm, "
              f"uncertainty {reg.uncertainty_mm:.2f} mm → {out}")
    return 0 if all(reg.converged) else 1
