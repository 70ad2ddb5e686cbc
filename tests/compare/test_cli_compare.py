"""``troughscan compare``: two aligned clouds (and an inspect folder with its best-fit pose) into a
run folder — compare.json with the API's numbers, changes.ply with its scalar fields, the figures,
the manifest — and refused input as one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synth import SHORT, rear_cloud, twist

import troughscan as ts
from troughscan.cli import main
from troughscan.inspection.bestfit import BestFitPose
from troughscan.io.ply import read_points_ply, write_points_ply
from troughscan.io.run_folder import read_manifest

FLAT = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731
RATE = 2.6e-4


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare_in")
    a, _ = rear_cloud(SHORT, FLAT, seed=71, density=4000.0)
    b, _ = rear_cloud(SHORT, twist(RATE), seed=72, density=4000.0)
    write_points_ply(d / "a.ply", a)
    # B as an inspect folder: its aligned cloud and the best-fit pose with a covariance.
    ins = d / "insp_b"
    ins.mkdir()
    write_points_ply(ins / "aligned.ply", b)
    cov = np.diag([1e-10, 1e-10, 1e-10, 1e-8, 1e-8, 1e-8])
    pose = BestFitPose(np.eye(4), np.zeros(3), np.eye(6), cov, 1.0)
    (ins / "inspection.json").write_text(json.dumps({"T_reference_cloud": np.eye(4).tolist(), "pose": pose.to_dict()}))
    coll = d / "collector.json"
    coll.write_text(json.dumps(SHORT.to_dict()))
    return d, a, b, pose, coll


def test_compare_writes_its_folder_with_the_apis_numbers(files, tmp_path, capsys):
    d, a, b, pose, coll = files
    out = tmp_path / "cmp"
    argv = ["compare", str(d / "a.ply"), str(d / "insp_b"), "--out", str(out), "--reference", str(coll)]
    argv += ["--torque", "2e4", "--radius", "6cm", "--spacing", "5cm"]
    assert main(argv) == 0
    doc = json.loads((out / "compare.json").read_text())
    api = ts.compare(a, b, SHORT, uncertainty_b=pose, torque=2e4, radius=0.06, spacing=0.05)
    assert doc["core_points_with_change"] == int(api.valid.sum())
    assert doc["significant_core_points"] == int(api.significant.sum())
    assert doc["twist"]["rate_mrad_per_m"] == pytest.approx(1e3 * api.twist.rate, rel=1e-12)
    assert doc["twist"]["gj_N_m2_per_rad"] == pytest.approx(api.twist.gj, rel=1e-12)
    assert doc["parameters"]["radius_m"] == pytest.approx(0.06)
    assert "inspection.json" in doc["uncertainty"]["b"]["source"]
    assert doc["uncertainty"]["b"]["pose_parameter_sigma"][3] == pytest.approx(1e-4)
    pts, props = read_points_ply(out / "changes.ply")
    assert pts.shape[0] == api.grid.size
    np.testing.assert_array_equal(props["significant"].astype(bool), api.significant)
    np.testing.assert_allclose(props["change_mm"], 1e3 * api.change, equal_nan=True)
    for name in ("compare_change.png", "compare_significant.png", "compare_twist.png"):
        assert (out / name).stat().st_size > 1000
    manifest = read_manifest(out)
    assert manifest["results"]["twist_rate_mrad_per_m"] == pytest.approx(doc["twist"]["rate_mrad_per_m"])
    said = capsys.readouterr().out
    assert "twist rate" in said
    assert "note: A is a bare cloud" in said and "B is" not in said  # A's LoD95 lacks its pose uncertainty
    # A second run into the same folder is refused; --overwrite replaces it.
    assert main(argv + ["--quiet"]) == 2
    assert main(argv + ["--quiet", "--overwrite", "--statistic", "median"]) == 0
    assert json.loads((out / "compare.json").read_text())["parameters"]["statistic"] == "median"


def test_refused_input_is_one_line(files, tmp_path, capsys):
    d, *_ = files
    # --out holding an input
    assert main(["compare", str(d / "a.ply"), str(d / "insp_b"), "--out", str(d / "insp_b"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("troughscan compare: error:") and "\n" not in err
    # a folder that is no inspect/run folder
    assert main(["compare", str(d / "a.ply"), str(d), "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert "aligned.ply" in capsys.readouterr().err
    # implausible lengths are refused by the option itself
    with pytest.raises(SystemExit):
        main(["compare", str(d / "a.ply"), str(d / "a.ply"), "--out", str(tmp_path / "y"), "--radius", "50"])
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()
