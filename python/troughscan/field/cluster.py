"""The Dask ``distributed`` client a field runs on: a local cluster of worker processes, or any
scheduler a user names.

Local (the default): ``LocalCluster(processes=True, threads_per_worker=1, n_workers=N,
memory_limit=…)`` — one task per process, so no two collectors share a GIL; each worker's Rust
kernels (rayon) and BLAS get ``cores // N`` threads (or ``threads``) through the worker's
environment, set by its nanny before the process starts, so that workers × threads ≤ cores and the
machine is never oversubscribed. A worker that exceeds ``memory_limit`` is restarted by its nanny
and its task retried elsewhere (up to :data:`ALLOWED_FAILURES` times, then the collector is
recorded as failed).

The cluster runs with :data:`CLUSTER_CONFIG`: Dask's statistical profiler off in the workers, its
event-loop, system and memory monitors polled less often. With Dask's defaults an idle 1-worker
cluster burns ~10 % of a core (measured: 0.83 CPU-s in the client's process — scheduler, nanny —
and 0.77 in the worker per 15 s), most of it the worker's profiler (a thread sampling every
thread's stack every 10 ms) and the 20 ms event-loop tick; with these settings 0.14 + 0.08. On a
field of 4 collectors (``benchmarks/bench_field.py``) Dask's own processes and threads then take
5.8–7.6 CPU-s a run in the client's process and 3.5–5.3 in each worker's event loop (its start-up
included), against ~150 CPU-s of the collectors' work.

Remote (``scheduler="tcp://host:8786"``): the cluster is the user's; start its workers with one
thread each (``dask worker ADDRESS --nthreads 1 --nworkers N``), ``RAYON_NUM_THREADS`` set to the
machine's cores / N, and :data:`CLUSTER_CONFIG` in their environment
(``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``, ``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s``,
…, and ``MALLOC_TRIM_THRESHOLD_: null`` under ``distributed.nanny.pre-spawn-environ`` in the workers'
Dask YAML, or ``dask worker --no-nanny``; ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1`` for huge pages,
:mod:`troughscan.allocator`): the client's configuration does not reach a cluster it did
not start. The scans must be
readable at the same paths on every worker (a shared file system), since tasks read them from their
paths.
"""

from __future__ import annotations

import contextlib
import os

from ..allocator import huge_page_environment
from ..errors import InputError

__all__ = [
    "ALLOWED_FAILURES",
    "CLUSTER_CONFIG",
    "THREAD_VARIABLES",
    "field_client",
    "memory_limit_bytes",
    "rust_threads",
    "usable_cores",
]

#: How many worker deaths one task may cause before its collector is recorded as failed.
ALLOWED_FAILURES = 3

#: Environment variables that bound a worker's native threads (rayon, OpenMP/BLAS).
THREAD_VARIABLES = ("RAYON_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: Dask settings of a local field cluster (its nannies hand them to the worker processes). A task is
#: minutes of one collector's numerical work: Dask's statistical profiler (a thread walking every
#: thread's stack every 10 ms), the event-loop tick (20 ms), the system monitor (500 ms) and the
#: memory monitor (100 ms) are polled for work whose scale is seconds. The memory monitor still
#: restarts a worker above its limit, within a second.
#:
#: And the nanny does not start its worker with glibc's ``MALLOC_TRIM_THRESHOLD_=65536`` (Dask's
#: default, so that freed memory goes back to the system at once): a fixed trim threshold also turns
#: off glibc's sliding mmap threshold, so every array above 128 KiB is a fresh ``mmap`` whose pages
#: fault in on first touch and are unmapped on free. A collector's run allocates and frees such
#: arrays by the thousand: measured on one 1/32 collector in a plain process, 978k minor page faults
#: against 134–141k, system time 5.4 s against 1.3–1.6 s, and 42.3 s against 34.3–36.9 s — most of
#: what made a task ~20 % slower on a worker than in a loop. Freed memory stays in the worker's heap
#: (glibc trims it past its own sliding threshold, ≤ 64 MiB), which a memory limit of GBs does not see.
CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}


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
def field_client(
    scheduler: str | None = None,
    *,
    workers: int | None = None,
    threads: int | None = None,
    memory_limit=None,
    quiet=True,
):
    """A connected ``distributed.Client``, closed (and its local cluster shut down, its workers
    ended) when the block ends — also on Ctrl-C.

    Parameters
    ----------
    scheduler : str, optional
        The address of a running scheduler; None starts a local cluster.
    workers : int, optional
        Worker processes of the local cluster (default: the usable cores).
    threads : int, optional
        Native (Rust, BLAS) threads of each local worker (default :func:`rust_threads`: cores // workers).
    memory_limit : str or int, optional
        Per worker, e.g. ``"6GB"`` (:func:`memory_limit_bytes`); default ``auto``.
    quiet : bool
        Keep Dask's own log lines below warnings off the console.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None and (workers is not None or threads is not None):
        raise InputError(
            "workers" if workers is not None else "threads",
            "a scheduler address was given: its cluster's workers are its own",
        )
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES, **CLUSTER_CONFIG}):
        if scheduler is not None:
            with Client(scheduler, timeout="30s") as client:
                yield client
            return
        n = usable_cores() if workers is None else int(workers)
        if n < 1:
            raise InputError("workers", f"expected at least 1 worker, got {workers!r}")
        limit = memory_limit_bytes("auto" if memory_limit is None else memory_limit)
        if threads is not None and (isinstance(threads, bool) or int(threads) != threads or threads < 1):
            raise InputError("threads", f"expected at least 1 native thread per worker, got {threads!r}")
        native = str(rust_threads(n) if threads is None else int(threads))
        # The thread counts go into the nannies' pre-spawn environment: OpenBLAS reads its variable
        # when numpy is first imported, which in a worker is before the nanny's ``env`` is applied
        # (measured: a 2-thread worker's OpenBLAS ran 1 thread, Dask's pre-spawn default, and its
        # tasks took 13 % more CPU than a 2-thread plain process). A nanny reads that environment
        # from this process's own variables first, then from the configuration: both are set while
        # the cluster is made.
        pre_spawn = {f"distributed.nanny.pre-spawn-environ.{v}": native for v in THREAD_VARIABLES}
        # And glibc's malloc on transparent huge pages (troughscan.allocator), read at the worker's start.
        tunables = huge_page_environment(os.environ)
        if tunables is not None:
            pre_spawn["distributed.nanny.pre-spawn-environ.GLIBC_TUNABLES"] = tunables
        # (The nanny copies its pre-spawn environment into this process's: put back what was there.)
        saved = {v: os.environ.get(v) for v in (*THREAD_VARIABLES, "GLIBC_TUNABLES")}
        os.environ.update(dict.fromkeys(THREAD_VARIABLES, native))
        try:
            with dask.config.set(pre_spawn):
                cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    memory_limit="auto" if limit == -1 else (0 if limit is None else limit),
                    dashboard_address=None,
                    silence_logs=logging.ERROR if quiet else logging.WARNING,
                    env=dict.fromkeys(THREAD_VARIABLES, native),
                )
        finally:
            for v, old in saved.items():
                if old is None:
                    os.environ.pop(v, None)
                else:
                    os.environ[v] = old
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()
