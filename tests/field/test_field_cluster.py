"""A local field cluster's workers get the native threads asked for — Rust's and BLAS's, read before
numpy is imported — glibc's own malloc trimming and its huge pages; the client's process keeps its environment."""

import os

import pytest

from troughscan.allocator import huge_page_environment
from troughscan.field.cluster import THREAD_VARIABLES, field_client

threadpoolctl = pytest.importorskip("threadpoolctl")


def _worker_threads():
    from threadpoolctl import threadpool_info

    blas = sorted({d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"})
    return {v: os.environ.get(v) for v in (*THREAD_VARIABLES, "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")}, blas


def test_a_worker_runs_the_native_threads_it_is_given():
    before = {v: os.environ.get(v) for v in (*THREAD_VARIABLES, "MALLOC_TRIM_THRESHOLD_", "GLIBC_TUNABLES")}
    with field_client(workers=1, threads=2) as client:
        ((env, blas),) = client.run(_worker_threads).values()
    assert {v: env[v] for v in THREAD_VARIABLES} == dict.fromkeys(THREAD_VARIABLES, "2")
    # OpenBLAS took its count when the worker imported numpy (Dask's default there is 1).
    assert blas == [2]
    assert env["MALLOC_TRIM_THRESHOLD_"] is None
    # glibc's malloc on huge pages (troughscan.allocator), where this platform has the tunable.
    assert env["GLIBC_TUNABLES"] == (huge_page_environment(before) or before["GLIBC_TUNABLES"])
    assert {v: os.environ.get(v) for v in before} == before
