"""The Dask ``distributed`` client a field runs on: a local cluster of worker processes, or any
scheduler a user names.

Local (the default): ``LocalCluster(processes=True, threads_per_worker=1, n_workers=N,
memory_limit=…)`` — one task per process, so no two collectors share a GIL; each worker's Rust
kernels (rayon) and BLAS get ``cores // N`` threads through the worker's environment, set by its
nanny before the process starts, so that workers × threads ≤ cores and the machine is never
oversubscribed. A worker that exceeds ``memory_limit`` is restarted by its nanny and its task
retried elsewhere (up to :data:`ALLOWED_FAILURES` times, then the collector is recorded as failed).

Remote (``scheduler="tcp://host:8786"``): the cluster is the user's; start its workers with one
thread each (``dask worker ADDRESS --nthreads 1 --nworkers N``) and ``RAYON_NUM_THREADS`` set to the
machine's cores / N. The scans must be readable at the same paths on every worker (a shared file
system), since tasks read them from their paths.
"""

from __future__ import annotations

import contextlib
import os

from ..errors import InputError

__all__ = ["ALLOWED_FAILURES", "THREAD_VARIABLES", "field_client", "memory_limit_bytes", "rust_threads", "usable_cores"]

#: How many worker deaths one task may cause before its collector is recorded as failed.
ALLOWED_FAILURES = 3

#: Environment variables that bound a worker's native threads (rayon, OpenMP/BLAS).
THREAD_VARIABLES = ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


def rust_threads(workers: int, cores: int | None = None) -> int:
    """Native threads per worker so that ``workers × threads ≤ cores`` (at least 1)."""
    return max(1, (usable_cores() if cores is None else int(cores)) // max(1, int(workers)))


def memory_limit_bytes(text) -> int | None:
    """``--memory-limit`` (``6GB``, ``512MiB``, a number of bytes, or ``auto``/``none``) in bytes per
    worker; ``None`` for ``none`` (no limit); ``auto`` is the machine's memory / workers (Dask's)."""
    from dask.utils import parse_bytes

    if text is None:
        return None
    s = str(text).strip().lower()
    if s in ("none", "0"):
        return None
    if s == "auto":
        return -1
    try:
        value = parse_bytes(s)
    except (ValueError, TypeError):
        raise InputError("memory_limit", f"expected a size such as 6GB or 512MiB, got {text!r}") from None
    if value < 256 * 2**20:
        raise InputError("memory_limit", f"{text} per worker is too little for one collector (at least 256MiB)")
    return int(value)


@contextlib.contextmanager
def field_client(scheduler: str | None = None, *, workers: int | None = None, memory_limit=None, quiet=True):
    """A connected ``distributed.Client``, closed (and its local cluster shut down, its workers
    ended) when the block ends — also on Ctrl-C.

    Parameters
    ----------
    scheduler : str, optional
        The address of a running scheduler; None starts a local cluster.
    workers : int, optional
        Worker processes of the local cluster (default: the usable cores).
    memory_limit : str or int, optional
        Per worker, e.g. ``"6GB"`` (:func:`memory_limit_bytes`); default ``auto``.
    quiet : bool
        Keep Dask's own log lines below warnings off the console.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None and workers is not None:
        raise InputError("workers", "a scheduler address was given: its cluster's workers are its own")
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        if scheduler is not None:
            with Client(scheduler, timeout="30s") as client:
                yield client
            return
        n = usable_cores() if workers is None else int(workers)
        if n < 1:
            raise InputError("workers", f"expected at least 1 worker, got {workers!r}")
        limit = memory_limit_bytes("auto" if memory_limit is None else memory_limit)
        threads = str(rust_threads(n))
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            memory_limit="auto" if limit == -1 else (0 if limit is None else limit),
            dashboard_address=None,
            silence_logs=logging.ERROR if quiet else logging.WARNING,
            env=dict.fromkeys(THREAD_VARIABLES, threads),
        )
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
