"""numpy's BLAS threads during a troughscan run.

numpy's wheels ship OpenBLAS, which starts a thread per core and, after every call big enough to use
them, keeps those threads spinning (busy-waiting for the next call, about 0.1 s) before they sleep. A
troughscan run makes many small BLAS calls from Python (the surface model's grid evaluations, the
stages' 3×3 and 6×6 algebra) between its heavy kernels, which run in Rust on rayon's threads, one per
core: the spinning threads take those cores. In a profile of ``troughscan demo`` (perf, 2026-12-18,
2 cores) OpenBLAS's thread loop (``blas_thread_server``, ``exec_blas``) held 5.3 % of all the CPU
samples, doing no arithmetic; ``demo --quick`` with OpenBLAS on one thread took 10 % fewer CPU
seconds (47.3 → 42.3, same results).

:func:`single_threaded_blas` limits numpy's BLAS libraries to one thread for a ``with`` block and
restores them after (threadpoolctl); :func:`~troughscan.report.study.run_study` and
:func:`~troughscan.pipeline.run_campaign` run inside it. A BLAS loaded after the block starts (numpy
not yet imported) is not limited; nothing else changes (a user's own thread settings outside the
block stay as they are).
"""

from __future__ import annotations

import contextlib

__all__ = ["single_threaded_blas"]


@contextlib.contextmanager
def single_threaded_blas():
    """numpy's BLAS (every BLAS library loaded in the process) on one thread inside the block."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
