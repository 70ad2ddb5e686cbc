"""`troughscan demo --quick` end to end: results.json keys, recovered vs truth, the HTML report."""

import json
import subprocess
import sys
from html.parser import HTMLParser

import pytest

REG_KEYS = {"file", "T_world_scan", "residual_mean_mm", "residual_sigma_mm", "overlap_points", "converged"}
INSP_KEYS = {
    "points_analyzed",
    "mean_mm",
    "sigma_mm",
    "rms_mm",
    "max_mm",
    "min_mm",
    "iterations",
    "converged",
    "T_reference_cloud",
}
FOCUS_KEYS = {
    "z_m",
    "points_used",
    "outliers_removed",
    "a",
    "b",
    "c",
    "vertex_y_mm",
    "focus_x_mm",
    "focus_y_mm",
    "focal_length_mm",
    "focal_length_sigma_mm",
    "focus_to_trough_mm",
    "delta_x_mm",
}


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    r = subprocess.run(
        [sys.executable, "-m", "troughscan.cli", "demo", "--quick", "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((out / "results.json").read_text())


def test_results_json_has_every_stage(demo):
    _, res = demo
    for case in ("gravity", "torsion"):
        c = res[case]
        assert {"registration", "inspection", "focus", "truth"} <= set(c)
        assert c["registration"]["reference_scan"] == 1 and len(c["registration"]["scans"]) == 12
        for s in c["registration"]["scans"]:
            assert REG_KEYS <= set(s)
        assert INSP_KEYS <= set(c["inspection"])
        assert len(c["focus"]["strips"]) == 8
        for s in c["focus"]["strips"]:
            assert FOCUS_KEYS <= set(s)
    assert res["run"]["seed"] == 0 and res["run"]["quick"] is True


def test_recovered_vs_truth(demo):
    _, res = demo
    for case in ("gravity", "torsion"):
        t = res[case]["truth"]
        # Registration (issue 3): every pose within 0.01° and 1 mm on the collector.
        for p in t["registration"]:
            assert p["rotation_deg"] < 0.01 and p["max_displacement_mm"] < 1.0, p
        # Inspection (issue 4): planted dents measured within 0.5 mm of the truth at the same
        # alignment, and no bias in the deviations overall.
        for d in t["dents"]:
            assert d["points"] > 200
            assert d["measured_mean_deviation_mm"] == pytest.approx(d["true_mean_deviation_as_aligned_mm"], abs=0.5)
            assert d["measured_mean_deviation_mm"] < -3.0  # the dent shows, whatever the alignment absorbed
        assert abs(t["deviation_error"]["mean_mm"]) < 0.2
        # Focus (issue 5): every strip's focal length within 4σ of the noise-free fit at the
        # same alignment, and σ honest in scale (not inflated: below 1 mm at this density).
        for f in t["focus"]:
            assert abs(f["error_vs_noise_free_as_aligned_mm"]) < 4 * f["measured_sigma_mm"], f
            assert 0.05 < f["measured_sigma_mm"] < 1.0
        # The best-fit is close to the true frame (the rigid fit absorbs part of the as-built shape).
        assert t["bestfit"]["rotation_deg"] < 0.2 and t["bestfit"]["max_displacement_mm"] < 15


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tables, self.figures, self.images, self._fig = set(), set(), {}, None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self.tables.add(a.get("id"))
        elif tag == "figure":
            self._fig = a.get("id")
            self.figures.add(self._fig)
        elif tag == "img" and self._fig:
            self.images[self._fig] = a.get("src", "")

    def handle_endtag(self, tag):
        if tag == "figure":
            self._fig = None


def test_report_has_every_table_and_figure(demo):
    out, _ = demo
    p = _Collect()
    p.feed((out / "report.html").read_text())
    for case, table in (("gravity", "table5"), ("torsion", "table7")):
        for t in ("table3", table, "table6", "truth-poses", "truth-dents", "truth-focus", "truth-bestfit"):
            assert f"{case}-{t}" in p.tables, f"{case}-{t}"
        for f in (
            "fig5-residual_histograms",
            "deviation-deviation_map_20mm",
            "deviation-deviation_map_10mm",
            "deviation-deviation_histogram",
            "deviation-deviation_3sigma",
            "fig14_15-focus_strip1",
            "fig14_15-focus_delta_x",
        ):
            fid = f"{case}-{f}"
            assert fid in p.figures, fid
            assert p.images[fid].startswith("data:image/png;base64,") and len(p.images[fid]) > 1000
    assert {"run-parameters", "run-timings"} <= p.tables
    assert "http://" not in (out / "report.html").read_text().replace("http://www.w3.org", "")


def test_report_command_from_stage_outputs(demo, tmp_path):
    out, _ = demo
    target = tmp_path / "report.html"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "troughscan.cli",
            "report",
            "--out",
            str(target),
            "--registration",
            str(out / "gravity" / "registration"),
            "--inspection",
            str(out / "gravity" / "inspection"),
            "--focus",
            str(out / "gravity" / "focus"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    p = _Collect()
    p.feed(target.read_text())
    assert {"table3", "table5", "table6"} <= p.tables
    r = subprocess.run(
        [sys.executable, "-m", "troughscan.cli", "report", "--out", str(target), "--focus", str(tmp_path / "missing")],
        capture_output=True,
        text=True,
    )
    assert r.returncode != 0 and "focus.json" in r.stderr
