"""Peak memory of a campaign's run as a function of the scanner's resolution and the number of scans,
and the refusal, before any work, of a run that cannot fit.

The streaming flow (:class:`~troughscan.scanner.store.ScanStore`: scans made, written and read back
one at a time) has two peaks, whichever is larger:

* **the scans being made or read** (per ray of one scan): while simulating, two scans kept (the one
  being stored in the background, :mod:`~troughscan.scanner.handoff`, and the one just made: 86 B a point
  each, :data:`~troughscan.scanner.campaign.KEPT_BYTES_PER_POINT`) and the core's transient outputs (140 B
  a ray, :data:`~troughscan.scanner.campaign.TRANSIENT_BYTES_PER_RAY`); every later stage holds less of
  one scan (its mapped pages, 36 B a point);
* **what the later stages keep of the whole campaign** (:data:`CAMPAIGN_BYTES_PER_POINT` per point of
  every scan): registration's grid targets (every 3rd row and column: 1/9 of the points) and the merged
  collector cloud (about 11 % of the points in the paper's box at its stations) with the inspection's,
  the focus fits', the surface model's and the known truth's per-point arrays;

on top of a **fixed part** (:data:`FIXED_BYTES`): the interpreter, numpy/scipy, the scene and reference
meshes and their indexes at the default meshing, the surface model's basis and the ray trace.

:func:`run_peak_bytes` is ``FIXED_BYTES + streamed_bytes``. A run whose figures are rendered by a
:class:`~troughscan.io.figure_pool.FigurePool` (``troughscan demo``) also has the pool's worker processes,
each a separate resident set (:data:`FIGURE_WORKER_BYTES`, :func:`figure_pool_bytes`), which
:func:`check_run_memory` adds when told how many there are. The coefficients are fitted to the peak
resident set (``VmHWM``) measured on 2026-12-16 and bound them from above: ``troughscan demo`` (both load
cases, the first case's results kept while the second runs) 0.85 GB at 1/32 (12 × 0.41 M rays; estimate
0.95 GB) and 2.98 GB at 1/8 (12 × 6.56 M; estimate 3.16 GB); ``troughscan run`` of a 1/32 campaign 0.82 GB.
On transparent huge pages (:mod:`troughscan.allocator`, the command line's default since 2026-12-17) the 1/8
demo peaked at 2.99 and 3.15 GB (without them that day 2.98 and 3.11 GB): still within the estimate. On
2026-12-18 (quiet, 12 runs of ``demo --quick`` and 10 of ``troughscan demo``, this code and the day before's)
the quick demo peaked at 0.80–0.97 GB, above the 0.95 GB the fixed part of 0.80 GB then gave, and the 1/8
demo at 2.56–2.73 GB: the fixed part is 0.90 GB since (estimates 1.05 and 3.26 GB).
benchmarks/bench_memory.py measures ``troughscan simulate`` and ``troughscan run`` beside the estimate.
:func:`check_run_memory` raises :class:`~troughscan.errors.ResourceError` when an estimate exceeds
:data:`USABLE_FRACTION` of the memory available, naming the finest resolution that fits.

The figure workers were measured on 2026-12-17 (their ``VmHWM``, polled from ``/proc`` through four
quick demos, two workers each): 189–215 MB per worker once it has rendered its share of the demo's
figures (matplotlib, Pillow, numpy and the figures' binned inputs; about 78 MB right after its warm-up),
and 16–18 MB for the pool's ``resource_tracker`` process. The figures' inputs are binned, never a point
cloud, so this does not grow with the resolution. (``VmHWM`` counts the shared library pages in each
process: the sum bounds the workers' share from above.)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import ResourceError

__all__ = [
    "CAMPAIGN_BYTES_PER_POINT",
    "FIGURE_POOL_TRACKER_BYTES",
    "FIGURE_WORKER_BYTES",
    "FIXED_BYTES",
    "USABLE_FRACTION",
    "check_run_memory",
    "figure_pool_bytes",
    "refuse_if_over",
    "run_peak_bytes",
    "streamed_bytes",
]

#: Bytes the stages after the simulation hold per point of the whole campaign (see the module notes).
CAMPAIGN_BYTES_PER_POINT = 30
#: Bytes independent of the resolution (interpreter, libraries, meshes, indexes, surface model, optics).
FIXED_BYTES = 900_000_000
#: A run is refused when its estimate exceeds this fraction of the memory available.
USABLE_FRACTION = 0.8
#: Peak resident bytes of one figure worker process (measured 189–215 MB; see the module notes).
FIGURE_WORKER_BYTES = 230_000_000
#: Resident bytes of a figure pool's multiprocessing resource tracker (measured 16–18 MB).
FIGURE_POOL_TRACKER_BYTES = 20_000_000


def figure_pool_bytes(workers: int) -> int:
    """Peak bytes of a :class:`~troughscan.io.figure_pool.FigurePool`'s processes beside the run's own
    (bytes): ``workers`` × :data:`FIGURE_WORKER_BYTES` and its resource tracker; 0 without workers."""
    workers = int(workers)
    return workers * FIGURE_WORKER_BYTES + FIGURE_POOL_TRACKER_BYTES if workers > 0 else 0


def streamed_bytes(points_per_scan: int, scans: int) -> int:
    """The resolution-dependent part of :func:`run_peak_bytes` (bytes): the larger of the simulation's
    peak (:func:`~troughscan.scanner.campaign.campaign_peak_bytes` of a streamed campaign: two scans kept
    and one scan's transient buffers) and what the later stages keep of all ``scans`` scans of
    ``points_per_scan`` points."""
    from .scanner.campaign import KEPT_BYTES_PER_POINT, TRANSIENT_BYTES_PER_RAY

    n, scans = int(points_per_scan), int(scans)
    simulating = n * (min(2, scans) * KEPT_BYTES_PER_POINT + TRANSIENT_BYTES_PER_RAY)
    return int(max(simulating, scans * n * CAMPAIGN_BYTES_PER_POINT))


def run_peak_bytes(points_per_scan: int, scans: int) -> int:
    """Peak bytes of a streamed campaign run (simulate → register → merge → inspect → focus → surface →
    optics → truth, as ``troughscan demo`` runs a load case or ``troughscan run`` a campaign) of ``scans``
    scans of at most ``points_per_scan`` points each (a simulated scan: its grid's rays, the worst case):
    :data:`FIXED_BYTES` + :func:`streamed_bytes`."""
    return int(FIXED_BYTES + streamed_bytes(points_per_scan, scans))


def check_run_memory(scanner_or_points, scans: int, available: int | None = None, *, figure_workers: int = 0) -> None:
    """Refuse, before the run, a streamed campaign run whose :func:`run_peak_bytes` (plus, with
    ``figure_workers`` > 0, the :func:`figure_pool_bytes` of a figure pool of that many workers)
    exceeds :data:`USABLE_FRACTION` of the memory available (``available`` bytes; default what the
    system and its cgroup leave). ``scanner_or_points``: the
    :class:`~troughscan.scanner.instrument.Scanner` of a campaign to simulate (the message then names
    the finest resolution that fits), or the point count of the largest scan read from files.

    The workers count in full even when the pool is already running (``troughscan demo`` starts it
    first, to overlap its imports with the run): what they already hold is then also missing from the
    memory available, so the check errs toward refusing, by at most their size.

    Raises
    ------
    ResourceError
    """
    pool = figure_pool_bytes(figure_workers)
    workers = f" and {int(figure_workers)} figure workers" if pool else ""
    if isinstance(scanner_or_points, (int, np.integer)):
        points = int(scanner_or_points)
        what = f"{scans} scans of up to {points:,} points{workers}"
        _refuse(run_peak_bytes(points, scans) + pool, available, what, None)
        return
    refuse_if_over(
        lambda sc: run_peak_bytes(sc.points_per_scan, scans) + pool,
        scanner_or_points,
        f"{scans} scans",
        available,
        after=workers,
    )


def refuse_if_over(
    estimate: Callable[[object], int], scanner, what: str, available: int | None = None, *, after: str = ""
) -> None:
    """Raise :class:`ResourceError` before any work when ``estimate(scanner)`` (bytes) exceeds
    :data:`USABLE_FRACTION` of ``available`` (bytes; default what the system and its cgroup leave).

    The message says what the resolution needs (``what`` of the scanner's rays, then ``after``), what
    is available and the finest resolution (of :data:`~troughscan.scanner.instrument.RESOLUTIONS`)
    whose estimate fits.
    """
    from .scanner.instrument import RESOLUTIONS

    def hint(limit):
        fits = [k for k in RESOLUTIONS if estimate(scanner.with_(resolution=k)) <= limit]
        return f"use --resolution {fits[0]} (resolution={fits[0]})" if fits else "crop elevation_range"

    _refuse(
        int(estimate(scanner)),
        available,
        f"--resolution {scanner.resolution}: {what} of {scanner.points_per_scan:,} rays{after}",
        hint,
    )


def _refuse(need: int, available: int | None, what: str, hint) -> None:
    """:class:`ResourceError` when ``need`` bytes exceed :data:`USABLE_FRACTION` of ``available``."""
    from .io._common import available_memory_bytes

    if available is None:
        available = available_memory_bytes()
        if available is None:  # pragma: no cover - not Linux
            return
    limit = USABLE_FRACTION * available
    if need <= limit:
        return
    advice = hint(limit) if hint is not None else "use a coarser scan (troughscan.io.scans.subsample) or fewer scans"
    raise ResourceError(
        f"{what} need ~{need / 1e9:.1f} GB at the peak, {available / 1e9:.1f} GB available; {advice}",
        needed_bytes=int(need),
        available_bytes=int(available),
    )
