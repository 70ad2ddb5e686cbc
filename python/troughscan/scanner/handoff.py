"""A campaign's scans handed to their store in the background: scan k is stored (its files written) by
one thread while scan k+1 is simulated, so that the cores do not idle while a file is written.

At most one scan is being stored at a time, and the next is handed over only once the previous one is
stored: a streamed campaign holds at most two scans (the one being stored and the one just simulated)
beside the transient buffers of the one being simulated — what
:func:`~troughscan.scanner.campaign.campaign_peak_bytes` counts. The store's ``append`` is called from
that one thread, one scan at a time, in the campaign's order.

An exception of ``append`` surfaces, as it was raised, in the thread that hands the scans over (at the
next hand-over or at :meth:`StoreHandoff.finish`), and no scan is handed over after it. On an exception
in the handing thread (a failed simulation, Ctrl-C), leaving the ``with`` block waits for the scan being
stored before it lets the exception go on, so that no file is written after the caller has started to
clean up (a :class:`~troughscan.io.run_folder.RunFolder` deleting its partial folder).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

__all__ = ["StoreHandoff"]


class StoreHandoff:
    """Hands scans to ``store.append`` in one background thread (see the module notes).

    Parameters
    ----------
    store : object with ``append(scan)``
    progress : callable(done, total), optional
        Called in the handing thread each time a scan has been stored.
    total : int
        The number of scans the campaign hands over (for ``progress``).

    Use as a context manager: :meth:`put` each scan, then :meth:`finish`.
    """

    def __init__(self, store, progress: Callable[[int, int], None] | None = None, total: int = 0):
        self.store = store
        self.progress = progress
        self.total = int(total)
        self.stored = 0
        self._pool: ThreadPoolExecutor | None = None
        self._pending: Future | None = None

    def __enter__(self) -> StoreHandoff:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="troughscan-store")
        return self

    def put(self, scan) -> None:
        """Wait until the previous scan is stored (raising its exception, if any), then hand ``scan`` over."""
        self._wait()
        assert self._pool is not None, "StoreHandoff.put outside its with block"
        self._pending = self._pool.submit(self.store.append, scan)

    def finish(self) -> None:
        """Wait until the last scan is stored (raising its exception, if any)."""
        self._wait()

    def _wait(self) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        pending.result()
        self.stored += 1
        if self.progress is not None:
            self.progress(self.stored, self.total)

    def __exit__(self, exc_type, exc, tb) -> None:
        pool, self._pool = self._pool, None
        if exc_type is not None and self._pending is not None:
            # the first exception is the one that goes on; the scan being stored is only waited for
            with contextlib.suppress(BaseException):
                self._pending.result()
            self._pending = None
        if pool is not None:
            pool.shutdown(wait=True)
