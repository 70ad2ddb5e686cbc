"""The study's figures rendered by a worker pool while the study computes are the files it writes
without one: the same names, the same bytes."""

import json
import time

from troughscan.io.figure_jobs import FigureJob
from troughscan.io.figure_pool import FigurePool
from troughscan.report.config import StudyConfig
from troughscan.report.study import case_figures, run_study


def test_the_study_writes_the_same_files_with_and_without_a_pool(tmp_path):
    cfg = StudyConfig(load_cases=("gravity",), quick=True)
    with FigurePool(2) as pool:
        study = run_study(cfg, pool=pool)
        case = study.cases["gravity"]
        assert case.figures is not None  # handed to the workers when the case was done
        study.write(tmp_path / "pooled", pool=pool)
    case.figures = None  # drawn here, one after another
    study.write(tmp_path / "serial")
    pooled = {p.relative_to(tmp_path / "pooled"): p.read_bytes() for p in (tmp_path / "pooled").rglob("*.png")}
    serial = {p.relative_to(tmp_path / "serial"): p.read_bytes() for p in (tmp_path / "serial").rglob("*.png")}
    assert len(serial) == 23 and pooled.keys() == serial.keys()
    assert [k for k in serial if pooled[k] != serial[k]] == []
    for name in ("results.json", "gravity/focus/focus.csv", "gravity/surface/surface.json"):
        assert (tmp_path / "pooled" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name
    assert json.loads((tmp_path / "serial" / "results.json").read_text())["gravity"]["focus"]["strips"]


def _slow_figure(seconds: float):
    """A figure that takes ``seconds`` to draw: keeps a worker busy (module level: it pickles)."""
    from troughscan.io.figures import new_figure

    time.sleep(seconds)
    return new_figure(1.0, 1.0, dpi=20)


class _CountingPool:
    """Stands in for a FigurePool: counts what is handed to it."""

    def __init__(self):
        self.submitted = []

    def submit(self, job):
        self.submitted.append(job)
        raise AssertionError("no figure work wanted")


def test_a_study_without_figures_does_no_figure_work(tmp_path):
    cfg = StudyConfig(load_cases=("gravity",), quick=True)
    counting = _CountingPool()
    study = run_study(cfg, pool=counting, figures=False)
    case = study.cases["gravity"]
    assert counting.submitted == [] and case.figures is None
    # Figures handed to a pool while the study ran, then not wanted: the ones no worker has begun are
    # dropped (the one worker is kept busy first, so that they are still queued).
    with FigurePool(1) as pool:
        busy = pool.submit(FigureJob(("busy.png",), _slow_figure, (3.0,)))
        case.figures = {k: [pool.submit(j) for j in v] for k, v in case_figures(case).items()}
        renderings = [r for v in case.figures.values() for r in v]
        study.write(tmp_path / "out", pool=pool, figures=False)
        # at most the call queue's prefetch (workers + 1) was already on its way to the worker
        assert sum(r._future.cancelled() for r in renderings) >= len(renderings) - 2
        busy.pngs()
    assert list((tmp_path / "out").rglob("*.png")) == []
    assert (tmp_path / "out" / "results.json").is_file() and (tmp_path / "out" / "report.html").is_file()
    # a dropped rendering is still there when asked for: drawn here
    assert renderings[-1].pngs() == renderings[-1].job.render()
