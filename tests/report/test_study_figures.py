"""The study's figures rendered by a worker pool while the study computes are the files it writes
without one: the same names, the same bytes."""

import json

from troughscan.io.figure_pool import FigurePool
from troughscan.report.config import StudyConfig
from troughscan.report.study import run_study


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
