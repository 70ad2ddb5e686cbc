"""Residual alignment error of each registered scan against all the others (paper Table 3, Fig. 5a).

Each sampled point of a scan is compared with the local surface (least-squares plane of a 3×3
grid window) of the nearest other overlapping scan; from the residuals inside
:data:`RESIDUAL_GATE` come the mean, σ and count of Table 3 and the Gaussianity check from which
the paper derives the a-posteriori measurement uncertainty. Metres in code, millimetres in the
statistics.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import _core
from ..errors import InputError
from ..geometry.transforms import invert
from ..scanner.scan import Scan
from .merge import region_mask
from .overlap import overlap_graph
from .prepare import has_grid, is_full_turn, prepare_campaign

#: Residuals beyond this are not alignment error but outliers (mixed pixels, multipath up to
#: +20 mm; the paper's colour maps span ±20 mm) and are left out of the statistics (m).
RESIDUAL_GATE = 0.02

#: A residual's match must lie within this of the point (m).
MATCH_DISTANCE = 0.1

#: Fewer residuals inside the gate than this give no statistics (NaN).
MIN_RESIDUALS = 10


def ks_normal_statistic(z: np.ndarray) -> float:
    """Kolmogorov–Smirnov distance ``sup |F_n(z) − Φ(z)|`` of the sample ``z`` from the standard
    normal (the statistic of ``scipy.stats.kstest(z, "norm")``, without its p-value)."""
    from scipy.special import ndtr

    z = np.sort(np.asarray(z, dtype=np.float64), kind="stable")
    n = z.size
    if n == 0:
        return float("nan")
    cdf = ndtr(z)
    steps = np.arange(1, n + 1, dtype=np.float64) / n
    return float(max((steps - cdf).max(), (cdf - (steps - 1.0 / n)).max()))


def _skewness_kurtosis(x: np.ndarray) -> tuple[float, float]:
    """Sample skewness ``m₃/m₂^{3/2}`` and excess kurtosis ``m₄/m₂² − 3`` from the central moments
    ``m_k`` (biased, as ``scipy.stats.skew`` and ``kurtosis``' defaults)."""
    d = np.asarray(x, dtype=np.float64)
    d = d - d.mean()
    d2 = d * d
    m2 = float(d2.mean())
    if m2 == 0.0:
        return float("nan"), float("nan")
    m3 = float((d2 * d).mean())
    m4 = float((d2 * d2).mean())
    return m3 / m2**1.5, m4 / (m2 * m2) - 3.0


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
        return {
            "residual_mean_mm": self.mean_mm,
            "residual_sigma_mm": self.sigma_mm,
            "overlap_points": self.count,
            "residual_sigma_robust_mm": self.sigma_robust_mm,
            "skewness": self.skewness,
            "excess_kurtosis": self.excess_kurtosis,
            "ks_statistic": self.ks_statistic,
            "gaussian": self.gaussian,
            "outlier_fraction": self.outlier_fraction,
        }

    @classmethod
    def from_residuals(cls, matched: np.ndarray) -> ScanResiduals:
        """Statistics of the matched residuals (m) of one scan: those inside :data:`RESIDUAL_GATE`."""
        inside = matched[np.abs(matched) <= RESIDUAL_GATE]
        if inside.size < MIN_RESIDUALS:
            return cls(
                float("nan"),
                float("nan"),
                int(inside.size),
                float("nan"),
                float("nan"),
                float("nan"),
                float("nan"),
                False,
                float("nan"),
                inside.astype(np.float32) * 1e3,
            )
        mean = float(inside.mean())
        sd = float(inside.std(ddof=1))
        mad = float(1.4826 * np.median(np.abs(inside - np.median(inside))))
        z = (inside - mean) / sd
        ks = ks_normal_statistic(z)
        skew, kurt = _skewness_kurtosis(inside)
        return cls(
            1e3 * mean,
            1e3 * sd,
            int(inside.size),
            1e3 * mad,
            skew,
            kurt,
            ks,
            bool(ks < 0.03 and abs(skew) < 0.25),
            float(1.0 - inside.size / max(matched.size, 1)),
            (inside * 1e3).astype(np.float32),
        )


@dataclass
class GridSurface:
    """A scan at full resolution with its grid (scanner frame), as a residual target."""

    points: np.ndarray
    row: np.ndarray
    col: np.ndarray
    grid_shape: tuple
    wrap: bool

    def plane_residuals(self, sources: list, Ms: list, max_distance: float) -> list:
        """``[(signed residual m, NaN unmatched; distance to the matched point m)]`` of each source
        mapped by its ``M`` (``T_scan_source``), matched projectively on the grid."""
        try:
            return _core.grid_plane_residuals(
                self.points, self.row, self.col, self.grid_shape, self.wrap, sources, Ms, max_distance
            )
        except ValueError as exc:
            raise InputError("scans", f"residuals on a scan grid: {exc}") from None


def residual_targets(scans: Sequence[Scan], prep: list, region) -> Sequence:
    """The surfaces the residuals are measured to: each scan at full grid resolution, as 3×3 local
    planes on its scan grid (``_core.grid_plane_residuals``: matches found projectively on the
    grid, planes evaluated only where a residual asks).

    The registration targets use every ``target_stride``-th row and column; their local planes
    span that much more distance, and a plane through a curved patch sits off the surface by
    about κ·r²/2 — on the trough's rear face (κ ≈ 0.29 /m) about 0.1–0.25 mm for the far overlaps,
    which would show as a bias of every residual mean. At full resolution the patch is the
    smallest the scan has. Without a grid or a region the registration target is used.

    The result is a sequence built on access (``targets[j]``): one full-resolution surface alive at a
    time when the scans are read back from disk (:class:`~troughscan.scanner.store.ScanStore`).
    """
    return _ResidualTargets(scans, prep, region)


class _ResidualTargets(Sequence):
    """:func:`residual_targets`' sequence: ``[j]`` makes scan ``j``'s residual target when asked."""

    def __init__(self, scans: Sequence[Scan], prep: list, region):
        self._scans, self._prep, self._region = scans, prep, region

    def __len__(self) -> int:
        return len(self._prep)

    def __getitem__(self, k: int):
        s = self._scans[k]
        if self._region is None or not has_grid(s):
            return self._prep[k].target
        finite = self._prep[k].finite
        take = (lambda a: a) if finite is None else (lambda a, m=finite: a[m])
        return GridSurface(
            np.ascontiguousarray(take(s.points)),
            np.ascontiguousarray(take(s.row), dtype=np.int32),
            np.ascontiguousarray(take(s.col), dtype=np.int32),
            tuple(int(v) for v in s.grid_shape),
            is_full_turn(s),
        )


def _residuals_onto(target, sources: list, Ms: list, max_distance: float) -> list:
    """``[(signed residual m, NaN unmatched; distance to the matched point m)]`` of each source
    mapped by its ``M`` (into the target's frame) onto a residual target of
    :func:`residual_targets`: a :class:`GridSurface`, or a registration target searched exactly
    (KD-tree)."""
    Ms = [np.ascontiguousarray(M) for M in Ms]
    if isinstance(target, GridSurface):
        return target.plane_residuals(sources, Ms, max_distance)
    return [target.plane_residuals(src, M, max_distance, association="kdtree") for src, M in zip(sources, Ms)]


def residual_statistics(
    prep: list, poses: list, overlaps: np.ndarray, region, min_overlap: float, targets: Sequence | None = None
) -> list:
    """Per scan: the residuals of its residual sample (inside ``region``) to the nearest other
    overlapping scan's surface, with their statistics (:class:`ScanResiduals`)."""
    srcs = [_in_region(p.residual_source, poses[i], region) for i, p in enumerate(prep)]
    targets = [p.target for p in prep] if targets is None else targets
    best = _nearest_surface_residuals(srcs, poses, overlaps, min_overlap, targets)
    return [ScanResiduals.from_residuals(r[np.isfinite(r)]) for r in best]


def _in_region(src: np.ndarray, T_world_scan: np.ndarray, region) -> np.ndarray:
    """The sample points (scanner frame) whose world position lies inside ``region`` (all without
    one): a world-frame ``(lo, hi)`` or an oriented box (:func:`.merge.region_mask`)."""
    if region is None:
        return src
    return np.ascontiguousarray(src[region_mask(region, T_world_scan, src)])


def _nearest_surface_residuals(
    srcs: list, poses: list, overlaps: np.ndarray, min_overlap: float, targets: Sequence
) -> list:
    """Per scan: the residual (m, NaN unmatched) of each sample point to the nearest surface of
    the other scans it overlaps."""
    n = len(srcs)
    best_r = [np.full(src.shape[0], np.nan) for src in srcs]
    best_d = [np.full(src.shape[0], np.inf) for src in srcs]
    # Target by target (one full-resolution surface in memory at a time); a point keeps the
    # residual to its nearest surface, ties to the lower scan number.
    for j in range(n):
        who = [i for i in range(n) if i != j and overlaps[i, j] >= min_overlap and srcs[i].shape[0]]
        if not who:
            continue
        res = _residuals_onto(
            targets[j], [srcs[i] for i in who], [invert(poses[j]) @ poses[i] for i in who], MATCH_DISTANCE
        )
        for i, (r, d) in zip(who, res):
            better = np.isfinite(r) & (d < best_d[i])
            best_r[i][better] = r[better]
            best_d[i][better] = d[better]
    return best_r


def campaign_residuals(
    scans: Sequence[Scan],
    T_world_scan: Sequence[np.ndarray],
    region,
    *,
    target_stride: int | None = None,
    source_points: int = 100_000,
    residual_points: int = 100_000,
    min_overlap: float = 0.05,
    lowpass: bool = False,
    seed: int = 0,
) -> list:
    """Table 3 of an already-registered campaign, restricted to a region known only now (e.g. the
    collector box found by the alignment), without running ICP again.

    Each scan is prepared as :func:`~troughscan.registration.register_scans` prepares it (same
    ``seed``, ``target_stride``, ``source_points``, ``residual_points`` and ``lowpass`` → the same
    residual samples), the overlap graph is measured at the given poses, and the residuals of every scan to the nearest
    overlapping scan's full-resolution surface inside ``region`` give its :class:`ScanResiduals`.

    Parameters
    ----------
    scans : sequence of Scan
        Points in each scanner's frame (m).
    T_world_scan : sequence of (4, 4)
        The registered poses (e.g. :attr:`Registration.T_world_scan`).
    region : ((3,), (3,)) or CollectorBox
        A world-frame box ``(lo, hi)`` (m) or an oriented box such as
        :class:`troughscan.alignment.CollectorBox` posed in the world frame.
    target_stride, source_points, residual_points, min_overlap, lowpass, seed
        As in :func:`~troughscan.registration.register_scans` (pass the same to reproduce its samples).

    Returns
    -------
    list of ScanResiduals
        One per scan, in order.
    """
    scans = scans if isinstance(scans, Sequence) else list(scans)
    poses = [np.asarray(T, dtype=np.float64) for T in T_world_scan]
    if len(poses) != len(scans) or len(scans) < 2:
        raise InputError(
            "T_world_scan", f"need one pose per scan and at least 2 scans, got {len(poses)} for {len(scans)}"
        )
    if region is None:
        raise InputError("region", "is required (the box the residuals are restricted to)")
    prep = prepare_campaign(
        scans,
        seed=seed,
        target_stride=target_stride,
        source_points=source_points,
        residual_points=residual_points,
        lowpass=lowpass,
    )
    overlaps = overlap_graph(prep, poses)
    return residual_statistics(prep, poses, overlaps, region, min_overlap, residual_targets(scans, prep, region))
