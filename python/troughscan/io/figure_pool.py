"""Figures rendered in worker processes while this process goes on computing or writing.

A :class:`FigurePool` renders :class:`~troughscan.io.figure_jobs.FigureJob`\\ s to PNG bytes in
``spawn``-context worker processes (a fresh interpreter each: no fork of a threaded process, the
same on every platform), started when the pool is made so that their imports (matplotlib, Pillow:
about a second) overlap the caller's work. The bytes come back to this process, which alone writes
the files (atomically, in the order they were given: :class:`FigureWriter`), so a run folder holds
only complete files and its manifest sees them all.

- Without processes (``workers=0``, one CPU, or processes unavailable: no ``/dev/shm``, a
  sandbox) every job is rendered here, at once: the same bytes, one after another.
- A job's exception reaches the caller as the same exception (troughscan's errors pickle to
  themselves); a worker that died (killed, out of memory) is not an error: its jobs are rendered
  again here.
- Leaving the pool's ``with`` block waits for its workers; leaving it on an exception (or
  :meth:`FigurePool.close` with ``cancel=True``) drops the queued jobs and terminates the workers:
  no orphan processes.

Processes are started only by a pool the caller makes; a script that makes one must guard its
top level with ``if __name__ == "__main__":`` (``spawn`` imports the main module in each worker).
Without the guard each worker, reaching the script's pool while it starts, exits at once and quietly
(:data:`UNGUARDED_MAIN_EXIT`), and the caller renders the figures itself after one
:class:`RuntimeWarning` saying so.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import threading
import warnings
from collections.abc import Iterable
from concurrent.futures import CancelledError, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from .figure_jobs import FigureJob, write_pngs

__all__ = ["MAX_WORKERS", "UNGUARDED_MAIN_EXIT", "FigurePool", "FigureWriter", "Rendering", "default_workers"]

#: Most worker processes a pool starts by default (each holds matplotlib: 190–215 MB at its peak,
#: :data:`troughscan.memory.FIGURE_WORKER_BYTES`).
MAX_WORKERS = 4
#: Exit status of a worker that found a pool being made while it imported the caller's main script
#: (a script without ``if __name__ == "__main__":``): it leaves without a traceback, and the caller,
#: seeing the status, warns once and renders its figures itself.
UNGUARDED_MAIN_EXIT = 87
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
_UNGUARDED_WARNING = (
    "troughscan figure workers could not start: the main script makes a FigurePool outside an "
    "'if __name__ == \"__main__\":' guard (spawn runs the script again in each worker); "
    "rendering the figures in this process"
)


def default_workers() -> int:
    """Workers of a default pool: the CPUs this process may run on, at most :data:`MAX_WORKERS`;
    none on a single CPU (a worker would only take turns with this process)."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return 0 if cpus < 2 else min(MAX_WORKERS, cpus)


class Rendering:
    """A job handed to a pool: its PNG bytes when they are ready (:meth:`pngs`)."""

    def __init__(self, job: FigureJob, future: Future | None, pool: FigurePool | None = None):
        self.job = job
        self._future = future
        self._pool = pool
        self._pngs = None if future is not None else job.render()

    def pngs(self) -> tuple[bytes, ...]:
        """The job's PNG bytes, waiting for its worker; rendered here if the worker died. A job's
        exception is raised here."""
        if self._pngs is None:
            try:
                self._pngs = self._future.result()
            except (BrokenProcessPool, CancelledError) as exc:  # its worker died, or its pool was closed
                if isinstance(exc, BrokenProcessPool) and self._pool is not None:
                    self._pool._warn_if_unguarded()
                self._pngs = self.job.render()
        return self._pngs

    def cancel(self) -> None:
        """Drop the job if its worker has not started it (its bytes are then rendered here if asked for)."""
        if self._future is not None:
            self._future.cancel()

    def __getstate__(self) -> dict:
        # pickled with its bytes (a future and a pool do not pickle)
        return {"job": self.job, "_future": None, "_pool": None, "_pngs": self.pngs()}


def _leave_if_importing_main() -> None:
    """In a worker still importing the caller's main script (a script whose top level makes a pool:
    no ``if __name__ == "__main__":``), exit at once with :data:`UNGUARDED_MAIN_EXIT`: quietly, instead
    of multiprocessing's traceback about the bootstrapping phase, and before the script's own work
    runs again here. ``_inheriting`` is the flag multiprocessing itself checks for this."""
    if getattr(multiprocessing.current_process(), "_inheriting", False):
        raise SystemExit(UNGUARDED_MAIN_EXIT)


def _worker_start() -> None:
    """Every worker, when it starts: Ctrl-C reaches the whole process group, and the caller stops
    the workers (:meth:`FigurePool.close`), so a worker ignores it and prints nothing."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _interrupts_ignored_by_children():
    """Ctrl-C ignored while the workers are started, so that each is born ignoring it (an ignored
    signal stays ignored through ``exec``, and Python keeps it so): no window before
    :func:`_worker_start` in which a Ctrl-C would print a worker's traceback. Only the main thread
    may change a handler; elsewhere the workers rely on :func:`_worker_start` alone."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _warm_up() -> None:
    """A worker's first task: the imports and fonts of a figure, while the caller computes."""
    from .figures import figure_png, new_figure

    fig = new_figure(1.0, 1.0, dpi=20)
    fig.add_subplot().set_title("0")
    figure_png(fig)


def _render(job: FigureJob) -> tuple[bytes, ...]:
    return job.render()


class FigurePool:
    """Worker processes rendering figure jobs (module docstring). ``workers``: processes to start
    (default :func:`default_workers`; 0 renders in this process). Use as a context manager, or
    call :meth:`close`."""

    def __init__(self, workers: int | None = None):
        from ..errors import InputError

        if workers is None:
            workers = default_workers()
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
            raise InputError("workers", f"expected an integer ≥ 0, got {workers!r}")
        if workers:
            _leave_if_importing_main()
        self._processes: list = []  # the workers started, to read their exit status when they die
        self._warned = False
        self._lock = threading.Lock()
        self._executor = self._start(workers) if workers else None
        self.workers = workers if self._executor is not None else 0

    def _start(self, workers: int):
        """A spawn-context executor with ``workers`` processes started (warming up), or None when
        processes cannot be made here."""
        try:
            ex = ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
            )
        except (OSError, ImportError, NotImplementedError):
            return None
        try:
            with _interrupts_ignored_by_children():
                for _ in range(workers):  # each submission starts a process (until there are `workers`)
                    ex.submit(_warm_up)
                    self._processes = list((getattr(ex, "_processes", None) or {}).values())
        except (OSError, BrokenProcessPool):
            _terminate(ex)
            self._warn_if_unguarded()
            return None
        except BaseException:
            _terminate(ex)
            raise
        return ex

    @property
    def parallel(self) -> bool:
        """True when jobs are rendered in worker processes."""
        return self._executor is not None

    def submit(self, job: FigureJob) -> Rendering:
        """Hand ``job`` to a worker (or render it here, now, without workers)."""
        if self._executor is not None:
            try:
                return Rendering(job, self._executor.submit(_render, job), self)
            except (BrokenProcessPool, RuntimeError, OSError):
                # workers gone (or the pool shut down): render here from now on
                _terminate(self._executor)
                self._executor = None
                self._warn_if_unguarded()
        return Rendering(job, None)

    def _warn_if_unguarded(self) -> None:
        """Once per pool: the :class:`RuntimeWarning` of workers that left because the main script
        has no ``if __name__ == "__main__":`` guard (their exit status says so; a worker killed or out
        of memory is not warned about: its jobs are simply rendered here)."""
        with self._lock:
            if self._warned or not any(p.exitcode == UNGUARDED_MAIN_EXIT for p in self._processes):
                return
            self._warned = True
        # attributed to the first caller outside troughscan (the user's line that made or used the pool)
        frame, level = sys._getframe(0), 1
        while frame.f_back is not None and frame.f_code.co_filename.startswith(_PACKAGE_DIR):
            frame, level = frame.f_back, level + 1
        warnings.warn(_UNGUARDED_WARNING, RuntimeWarning, stacklevel=level)

    def close(self, *, cancel: bool = False) -> None:
        """Stop the workers: after their jobs, or with ``cancel`` at once (queued jobs dropped,
        running ones killed)."""
        ex, self._executor = self._executor, None
        if ex is None:
            return
        if cancel:
            _terminate(ex)
        else:
            ex.shutdown(wait=True)

    def __enter__(self) -> FigurePool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(cancel=exc_type is not None)


def _terminate(ex: ProcessPoolExecutor) -> None:
    """Drop ``ex``'s queued jobs, kill its processes and reap them."""
    processes = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    for p in processes:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
            p.join()


class FigureWriter:
    """Figure files written by this process as their jobs finish: with a ``pool`` the jobs are
    rendered in its workers and :meth:`finish` writes their files, in the order they were added;
    without one, :meth:`add` renders and writes at once."""

    def __init__(self, pool: FigurePool | None = None):
        self.pool = pool
        self._pending: list[tuple[Path, Rendering]] = []

    def add(self, out_dir, jobs: Iterable[FigureJob | Rendering]) -> list[Path]:
        """Figure ``jobs`` (or jobs already handed to the pool) whose files go to ``out_dir``;
        returns the paths they have (now without a pool, after :meth:`finish` with one)."""
        out_dir = Path(out_dir)
        paths = []
        for job in jobs:
            r = job if isinstance(job, Rendering) else None
            if self.pool is None and r is None:
                paths += write_pngs(out_dir, job.files, job.render())
                continue
            r = r or self.pool.submit(job)
            self._pending.append((out_dir, r))
            paths += [out_dir / name for name in r.job.files]
        return paths

    def finish(self) -> list[Path]:
        """Write every pending job's files (waiting for their workers); returns the paths. On a
        job's exception the jobs not yet written are cancelled and the exception raised."""
        pending, self._pending = self._pending, []
        paths = []
        try:
            for out_dir, r in pending:
                paths += write_pngs(out_dir, r.job.files, r.pngs())
        except BaseException:
            for _, r in pending:
                r.cancel()
            raise
        return paths
