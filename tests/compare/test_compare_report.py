"""The comparison in the demo's report: the known-truth twist of a planted Torsion, the files of a
:class:`~troughscan.compare.demo.CaseComparison` and the HTML section with its tables and figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synth import SHORT, rear_cloud

import troughscan as ts
from troughscan.collector.as_built import AsBuilt
from troughscan.compare.demo import CaseComparison, planted_twist
from troughscan.report.html import HtmlReport, add_compare_section


def test_planted_twist_of_the_demo_load_cases():
    proto = ts.Collector.paper_prototype()
    ref = ts.LoadCase.gravity_torsion()
    built = AsBuilt().load(ref)
    assert planted_twist(ref, proto)[0] == pytest.approx(0.003 / 12.0)
    assert planted_twist(built, proto)[0] == pytest.approx(0.003 / 0.96 / 12.0)
    assert planted_twist(ts.LoadCase.gravity(), proto) == (0.0, None)


def test_section_shows_the_recovered_twist_beside_the_planted(tmp_path):
    torsion = ts.Torsion(0.002)  # 0.5 mrad/m over the 4 m module, about its default axis
    a, _ = rear_cloud(SHORT, lambda Y, Z: (0 * Y, 0 * Y, 0 * Y), seed=81, density=4000.0)
    b = a + torsion.displacement(a, SHORT)
    res = ts.compare(a, b, SHORT)
    rate, field = planted_twist(ts.LoadCase([torsion]), SHORT)
    # The same points moved: the change is their displacement, up to the few points the rotation's
    # tangential part (≤ 3 mm at the aperture's edges) moves across a cylinder's rim (measured 0.1 %).
    assert res.twist.rate == pytest.approx(rate, rel=0.01)
    z = np.linspace(-2, 2, 21)
    truth = {"planted_rate_mrad_per_m": 1e3 * rate, "recovered_rate_mrad_per_m": 1e3 * res.twist.rate}
    comp = CaseComparison(res, truth, (z, field.twist(z, SHORT)))
    paths = comp.write(tmp_path / "compare")
    doc = json.loads(paths["json"].read_text())
    assert doc["truth"]["planted_rate_mrad_per_m"] == pytest.approx(500.0 / 1e3)
    rep = HtmlReport("t")
    add_compare_section(rep, doc, tmp_path / "compare", "tmg-", truth)
    page = rep.html()
    for ident in ('id="tmg-compare"', 'id="tmg-compare-truth"', 'id="tmg-compare-compare_twist"'):
        assert ident in page
