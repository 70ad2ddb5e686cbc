"""numpy's BLAS on one thread inside a run (troughscan.blas), as it was outside."""

import numpy as np
from threadpoolctl import threadpool_info

from troughscan.blas import single_threaded_blas


def _blas_threads():
    return [d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"]


def test_blas_runs_on_one_thread_inside_the_block_and_as_before_after():
    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS loaded
    before = _blas_threads()
    assert before
    with single_threaded_blas():
        assert _blas_threads() == [1] * len(before)
    assert _blas_threads() == before


def test_a_run_holds_blas_to_one_thread(monkeypatch):
    # run_study is decorated: inside it (here: at its first step) the limit holds, after it not.
    import troughscan.report.study as study

    seen = []

    def stop(*args, **kwargs):
        seen.append(_blas_threads())
        raise RuntimeError("stop")

    before = _blas_threads()
    monkeypatch.setattr(study, "build_scanner", stop)
    try:
        study.run_study()
    except RuntimeError:
        pass
    assert seen == [[1] * len(before)]
    assert _blas_threads() == before
