"""The user's report from small stage folders made here with the library (two stations of the
simulated campaign at 1/32 on a 0.2 m mesh, one bay): paper columns only when asked, provenance
with each input's SHA-256, the verdict and its margins, a CSV of every table, scan names in the
figure titles."""

import csv
import hashlib
import json
import subprocess
import sys
from html.parser import HTMLParser

import numpy as np
import pytest

import troughscan as ts
from troughscan.errors import InputError
from troughscan.focus.figures import delta_x_figure, strip_figure
from troughscan.inspection.maps import deviation_histogram, deviation_map, exceedance_map
from troughscan.io.figures import save_png
from troughscan.io.ply import read_points_ply, write_mesh_ply, write_points_ply, write_scan_ply
from troughscan.io.run_folder import RunFolder
from troughscan.registration.figures import residual_histograms_figure, scan_labels
from troughscan.report.config import StudyConfig, Tolerances
from troughscan.report.tables import Table, csv_text
from troughscan.report.user_report import tables_folder, write_user_report
from troughscan.report.verdict import Check, verdict
from troughscan.scanner.instrument import Scanner
from troughscan.scanner.simulate import simulate_campaign

#: Two strips inside the bay the two stations see (z = −6 … −4 m).
STRIP_Z = (-5.0, -4.6)


@pytest.fixture(scope="module")
def stages(tmp_path_factory):
    """register / inspect folders written as run folders (with manifests), focus as a plain folder
    (a folder from before manifests existed)."""
    root = tmp_path_factory.mktemp("stages")
    # A coarse mesh (0.2 m): the report needs stage files, not a fine shape.
    sim = simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=0, stations=[0, 1], resolution=0.2)
    scan_files = []
    for k, scan in enumerate(sim.scans):
        f = root / f"station_{k + 1:02d}.ply"
        write_scan_ply(f, scan)
        scan_files.append(f)
    reference = root / "reference.ply"
    write_mesh_ply(reference, sim.reference)

    reg = ts.register_scans(sim.scans, reference=1)
    names = [f.stem for f in scan_files]
    with RunFolder(
        root / "reg", command="register", argv=["register"], options={"reference": 1}, inputs=scan_files
    ) as run:
        ts.registration.write_registration_json(reg, run.path / "registration.json", [f.name for f in scan_files])
        ts.registration.plot_residual_histograms(reg, run.path / "residual_histograms.png", names=names)
        region = ts.registration.collector_region(ts.Collector.paper_prototype())
        cloud, ids = ts.registration.merge_scans(sim.scans, reg.T_world_scan, region=region)
        write_points_ply(run.path / "merged.ply", cloud, {"scan": ids})
    merged = root / "reg" / "merged.ply"

    cloud, _ = read_points_ply(merged)
    ins = ts.inspect(cloud, sim.reference, gate=0.20)
    aligned = ins.aligned(cloud)
    with RunFolder(
        root / "insp", command="inspect", argv=["inspect"], options={"gate": 0.2}, inputs=[merged, reference]
    ) as run:
        ts.inspection.write_inspection_json(run.path / "inspection.json", ins)
        write_points_ply(run.path / "aligned.ply", aligned, {"deviation": ins.deviation.astype(np.float64)})
        fig = ts.inspection.deviation_histogram(ins.deviation, ins.analyzed, name="stations 1–2")
        save_png(fig, run.path / "deviation_histogram.png")

    table = ts.strip_focus(aligned, z=STRIP_Z)
    table.save_json(root / "focus" / "focus.json")
    return {
        "root": root,
        "reg": root / "reg",
        "insp": root / "insp",
        "focus": root / "focus",
        "inputs": scan_files + [merged, reference],
        "aligned": aligned,
        "deviation": ins.deviation,
        "reg_result": reg,
    }


def _report(stages, out, **kw):
    return write_user_report(
        out, registration_dir=stages["reg"], inspection_dir=stages["insp"], focus_dir=stages["focus"], **kw
    )


class _Tables(HTMLParser):
    """Every table of a page: id → (header cells, rows of cell texts); and the page's paragraphs."""

    def __init__(self):
        super().__init__()
        self.tables, self.paragraphs = {}, []
        self._id = self._row = self._cell = None
        self._in_p = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self._id = a.get("id")
            self.tables[self._id] = ([], [])
        elif tag == "tr" and self._id:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "p":
            self._in_p, self._text = True, []

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_p:
            self._text.append(data)

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            head, rows = self.tables[self._id]
            if head:
                rows.append(self._row)
            else:
                head.extend(self._row)  # the first row: the <th> header
            self._row = None
        elif tag == "table":
            self._id = None
        elif tag == "p" and self._in_p:
            self.paragraphs.append("".join(self._text))
            self._in_p = False


def _parse(path):
    p = _Tables()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def test_no_paper_columns_unless_asked(stages, tmp_path):
    plain_path = _report(stages, tmp_path / "plain.html").html
    plain = _parse(plain_path)
    text = plain_path.read_text(encoding="utf-8")
    for fid in ("fig5-residual_histograms", "deviation-deviation_histogram"):
        assert f'<figure id="{fid}"><img alt=' in text and "data:image/png;base64," in text
    for tid in ("table3", "table5", "table6"):
        head, _ = plain.tables[tid]
        assert not any("paper" in h for h in head), (tid, head)
    paper = _parse(_report(stages, tmp_path / "paper.html", compare_paper=True).html)
    assert "paper σ (mm)" in paper.tables["table3"][0]
    assert paper.tables["table5"][0] == ["quantity", "troughscan", "within ±20 mm", "paper"]
    assert {"paper x (mm)", "paper Δx (mm)"} <= set(paper.tables["table6"][0])
    # The paper's published σ of its scan 1 (Table 3) is what the column holds.
    row1 = paper.tables["table3"][1][0]
    assert row1[paper.tables["table3"][0].index("paper σ (mm)")] == f"{ts.report.paper.TABLE_3[1][1]:.3f}"


def test_provenance_lists_each_input_with_its_sha256(stages, tmp_path):
    page = _parse(_report(stages, tmp_path / "r.html").html)
    listed = {}
    for stage in ("registration", "inspection"):
        head, rows = page.tables[f"provenance-{stage}-inputs"]
        for r in rows:
            listed[r[head.index("resolved")]] = (r[head.index("SHA-256")], r[head.index("bytes")])
    for f in stages["inputs"]:
        digest = hashlib.sha256(f.read_bytes()).hexdigest()  # independently of troughscan
        assert listed[str(f.resolve())] == (digest, f"{f.stat().st_size:,}"), f
    # Every option, the times, versions and the machine are there; outputs still as written.
    run = dict(page.tables["provenance-inspection-run"][1])
    assert run["command"] == "inspect" and run["started (UTC)"].endswith("+00:00") and run["hostname"]
    assert dict(page.tables["provenance-inspection-options"][1]) == {"gate": "0.200"}
    assert "numpy" in dict(page.tables["provenance-inspection-versions"][1])
    head, rows = page.tables["provenance-inspection-outputs"]
    assert {r[0] for r in rows} >= {"inspection.json", "aligned.ply"}
    assert {r[head.index("as written")] for r in rows} == {"yes"}
    # The focus folder has no manifest: said so, not guessed.
    assert any(p.startswith("no manifest:") and str(stages["focus"]) in p for p in page.paragraphs)
    assert "provenance-focus-inputs" not in page.tables


def test_provenance_says_when_an_output_changed_after_its_run(stages, tmp_path):
    import shutil

    copy = tmp_path / "insp"
    shutil.copytree(stages["insp"], copy)
    doc = json.loads((copy / "inspection.json").read_text())
    (copy / "inspection.json").write_text(json.dumps({**doc, "rms_mm": 1.0}))
    page = _parse(write_user_report(tmp_path / "r.html", inspection_dir=copy).html)
    head, rows = page.tables["provenance-inspection-outputs"]
    status = {r[0]: r[head.index("as written")] for r in rows}
    assert status["inspection.json"] == "CHANGED since the run" and status["aligned.ply"] == "yes"


def _strip_rms_independently(stages, width=0.05):
    P, d = stages["aligned"], stages["deviation"]
    out = []
    for z in STRIP_Z:
        sel = (np.abs(P[:, 2] - z) <= width / 2) & np.isfinite(d)
        out.append(1e3 * np.sqrt(np.mean(d[sel] ** 2)))
    return out


def test_verdict_flips_when_a_tolerance_is_tightened_below_the_measured_value(stages, tmp_path):
    insp = json.loads((stages["insp"] / "inspection.json").read_text())
    focus = json.loads((stages["focus"] / "focus.json").read_text())
    rms, dx = insp["rms_mm"], [abs(s["delta_x_mm"]) for s in focus["strips"]]
    strip_rms = _strip_rms_independently(stages)
    # The simulated surface's deviations are a few mm RMS and its focus within a few mm of design
    # (noise σ ≈ 3 mm, the planted as-built shape): the default tolerances (5 mm, 10 mm) pass.
    assert rms < 5.0 and max(dx) < 10.0 and max(strip_rms) < 5.0
    ok = _report(stages, tmp_path / "ok.html").verdict
    assert ok.passed and len(ok.checks) == 1 + 2 * len(STRIP_Z) + 1
    by = {(c.quantity, c.where): c for c in ok.checks}
    assert by[("RMS deviation", "overall")].margin == pytest.approx(5.0 - rms, abs=1e-12)
    for z, r, x in zip(STRIP_Z, strip_rms, dx, strict=True):
        where = f"strip z = {z:g} m"
        # The per-strip RMS equals the one computed here from the same points (float64 sums
        # in a different order: 1e-9 mm).
        assert by[("RMS deviation", where)].measured == pytest.approx(r, abs=1e-9)
        assert by[("|Δx|", where)].margin == pytest.approx(10.0 - x, abs=1e-12)
    assert by[("|Δx|", "overall (worst strip)")].measured == pytest.approx(max(dx), abs=1e-12)

    # Tighten the RMS tolerance to 0.9 × the overall RMS: the overall check fails by 0.1 × RMS.
    tight = Tolerances(rms_deviation_mm=0.9 * rms)
    rep = _report(stages, tmp_path / "tight.html", tolerances=tight)
    v = rep.verdict
    assert not v.passed
    c = {(c.quantity, c.where): c for c in v.checks}[("RMS deviation", "overall")]
    assert not c.passed and c.margin == pytest.approx(-0.1 * rms, rel=1e-9)
    assert v.results()["verdict"] == "fail"
    # ... and the verdict is in the tables folder's manifest and on the page.
    manifest = json.loads((tables_folder(rep.html) / "manifest.json").read_text())
    assert manifest["results"]["verdict"] == "fail" and manifest["command"] == "report"
    assert any(p.startswith("FAIL: ") for p in _parse(rep.html).paragraphs)
    # Tighten |Δx| below the worst strip only: that strip and the overall fail, the other passes.
    mid = 0.5 * (min(dx) + max(dx))
    v = _report(stages, tmp_path / "dx.html", tolerances={"abs_delta_x_mm": mid}).verdict
    failed = {c.where for c in v.failed}
    worst = STRIP_Z[int(np.argmax(dx))]
    assert failed == {f"strip z = {worst:g} m", "overall (worst strip)"}


def test_a_check_that_was_not_measured_fails():
    c = Check("|Δx|", "strip z = 1 m", None, 10.0)
    assert not c.passed and c.margin is None
    v = verdict(None, {"strips": [{"z_m": 1.0, "delta_x_mm": None}, {"z_m": 2.0, "delta_x_mm": 3.0}]})
    assert [c.passed for c in v.checks] == [False, True, False]
    assert "not measured" in v.summary()
    nothing = verdict(None, None)
    assert not nothing.passed and nothing.results()["verdict"] == "none" and nothing.summary().startswith("No verdict")


def test_every_table_has_a_csv_equal_to_its_numbers(stages, tmp_path):
    rep = _report(stages, tmp_path / "r.html")
    assert rep.tables_dir == tmp_path / "r_tables"
    page = _parse(rep.html)
    assert set(rep.tables) == set(page.tables)
    rows = {}
    for tid, path in rep.tables.items():
        with path.open(encoding="utf-8", newline="") as f:
            got = list(csv.reader(f))
        assert got[0] == page.tables[tid][0], tid
        assert len(got) - 1 == len(page.tables[tid][1]), tid
        rows[tid] = [dict(zip(got[0], r, strict=True)) for r in got[1:]]
    reg = json.loads((stages["reg"] / "registration.json").read_text())
    for r, s in zip(rows["table3"], reg["scans"], strict=True):
        assert float(r["σ (mm)"]) == s["residual_sigma_mm"] and r["file"] == s["file"]
        assert r["converged"] == ("true" if s["converged"] else "false")
    insp = json.loads((stages["insp"] / "inspection.json").read_text())
    t5 = {r["quantity"]: r["troughscan"] for r in rows["table5"]}
    assert (
        float(t5["RMS deviation (mm)"]) == insp["rms_mm"] and int(t5["analysed 3D points"]) == insp["points_analyzed"]
    )
    focus = json.loads((stages["focus"] / "focus.json").read_text())
    for r, s in zip(rows["table6"], focus["strips"], strict=True):
        assert float(r["z (m)"]) == s["z_m"] and float(r["Δx (mm)"]) == s["delta_x_mm"]
        assert float(r["σ Δx statistical (mm)"]) == s["delta_x_sigma_mm"]
    margins = [float(r["margin (mm)"]) for r in rows["verdict"]]
    assert margins == [c.margin for c in rep.verdict.checks]
    # The tables folder is a run folder: its manifest lists every CSV with its SHA-256.
    manifest = json.loads((rep.tables_dir / "manifest.json").read_text())
    listed = {o["path"]: o["sha256"] for o in manifest["outputs"]}
    for path in rep.tables.values():
        assert listed[path.name] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_csv_cells():
    t = Table("t", "c", ["a", "b (mm)"], [[True, float("nan")], [None, 0.1 + 0.2], ["x,y", 3]])
    assert list(csv.reader(csv_text(t).splitlines())) == [
        ["a", "b (mm)"],
        ["true", ""],
        ["", "0.30000000000000004"],
        ["x,y", "3"],
    ]


def test_the_report_never_lands_in_a_stage_folder(stages, tmp_path):
    for out in (stages["insp"] / "r.html", stages["reg"] / "sub" / "r.html"):
        with pytest.raises(InputError, match="out"):
            _report(stages, out)
    with pytest.raises(InputError, match="at least one"):
        write_user_report(tmp_path / "r.html")


def test_figure_titles_carry_the_scan_names(stages):
    # Registration (Fig. 5a): each panel's title is its scan's name, numbered when the names do
    # not tell the scans apart (the scans of one E57 file share its stem).
    assert scan_labels(["station_01", "station_02"], 2) == ["station_01", "station_02"]
    assert scan_labels(["scans", "scans"], 2) == ["scans #1", "scans #2"]
    assert scan_labels(None, 2) == ["scan 1", "scan 2"]
    fig = residual_histograms_figure(stages["reg_result"], ["station_01", "station_02"])
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles[0].startswith("station_01:") and titles[1].startswith("station_02 (ref):")
    # Inspection and focus figures: the data's name leads every default title.
    P, d = stages["aligned"], stages["deviation"]
    name = "site.e57, stations 1–2"
    for fig in (deviation_map(P, d, name=name), exceedance_map(P, d, name=name), deviation_histogram(d, name=name)):
        assert fig.axes[0].get_title().startswith(f"{name}: ")
    table = ts.strip_focus(P, z=STRIP_Z)
    assert strip_figure(table[0], name=name).axes[0].get_title().startswith(f"{name}: strip at z = -5 m")
    assert delta_x_figure(table, name=name).axes[0].get_title().startswith(f"{name}: focus displacement")


def test_config_tolerances(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[tolerances]\nrms_deviation_mm = 3.5\n")
    t = Tolerances.from_config(StudyConfig.load(p))
    assert t == Tolerances(rms_deviation_mm=3.5, abs_delta_x_mm=10.0)
    p.write_text("[tolerances]\nrms_mm = 3.5\n")
    with pytest.raises(ts.FileFormatError, match="rms_mm"):
        StudyConfig.load(p)
    with pytest.raises(InputError, match="abs_delta_x_mm"):
        Tolerances(abs_delta_x_mm=-1.0)


def test_report_command(stages, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[tolerances]\nrms_deviation_mm = 0.5\n")
    base = [sys.executable, "-m", "troughscan.cli", "report", "--registration", str(stages["reg"])]
    base += ["--inspection", str(stages["insp"]), "--focus", str(stages["focus"])]
    out = ["--out", str(tmp_path / "r.html"), "--config", str(cfg), "--compare-paper"]
    r = subprocess.run(base + out, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    # An RMS tolerance of 0.5 mm against ~3.6 mm measured: the verdict fails, the command does not.
    assert r.stdout.startswith("FAIL") and "r_tables" in r.stdout
    page = _parse(tmp_path / "r.html")
    assert "paper Δx (mm)" in page.tables["table6"][0]
    overall = {(row[0], row[1]): row for row in page.tables["verdict"][1]}[("RMS deviation", "overall")]
    assert overall[4].startswith("-") and overall[5] == "FAIL"
    r = subprocess.run(base + ["--out", str(stages["focus"] / "r.html")], capture_output=True, text=True)
    assert r.returncode != 0 and "focus folder" in r.stderr
