"""The surface stage's files: write_outputs and ``troughscan surface CLOUD --out D``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synth import SHORT, dent, rear_cloud, total, waviness

from troughscan import SurfaceModel
from troughscan.cli import main
from troughscan.io.ply import write_points_ply
from troughscan.io.run_folder import read_manifest


@pytest.fixture(scope="module")
def cloud_files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("surface")
    field = total(waviness(0.002, 1.5, 3.0), dent(0.006, 0.8, 1.0, 0.25))
    pts, _ = rear_cloud(SHORT, field, seed=11, density=4000, sigma=0.0015)
    cloud = tmp / "aligned.ply"
    write_points_ply(cloud, pts)
    coll = tmp / "collector.json"
    coll.write_text(json.dumps(SHORT.to_dict()))
    return tmp, cloud, coll, field


def test_cli_writes_the_stage_folder(cloud_files, capsys):
    tmp, cloud, coll, field = cloud_files
    out = tmp / "run"
    argv = ["surface", str(cloud), "--out", str(out), "--collector", str(coll), "--samples", "8", "--z=-1,1"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "SDx RMS" in printed and "mrad" in printed
    doc = json.loads((out / "surface.json").read_text())
    assert doc["model"]["kernel"]["family"].startswith("sum of anisotropic Matérn-5/2")
    assert [b["bay"] for b in doc["statistics"]["bays"]] == [1, 2]
    assert "0.2–0.3 m" in doc["coverage_note"]
    assert len(doc["focal_length"]["strips"]) == 2
    for k in ("sdx_rms_mrad", "sdx_rms_sigma_mrad", "sdy_rms_mrad"):
        assert doc["statistics"]["module"][k] > 0
    with np.load(out / "surface.npz") as g:
        for k in ("y", "z", "deviation", "deviation_sigma", "slope_y", "slope_y_sigma", "sdx_mrad", "sdy_sigma_mrad"):
            assert np.isfinite(g[k]).all()
        Y, Z = np.meshgrid(g["y"], g["z"], indexing="ij")
        inner = (np.abs(Y) < 2.7) & (np.abs(Z) < 1.8)
        err = np.abs(g["deviation"] - field(Y, Z)[0])[inner] / g["deviation_sigma"][inner]
        assert np.mean(err < 2) > 0.85  # the written map is the model's (coverage checked in test_fit)
    model = SurfaceModel.load(out / "surface_model.npz")
    assert np.array_equal(model.grid().deviation, np.load(out / "surface.npz")["deviation"])
    for png in ("deviation", "deviation_sigma", "sdx", "sdy", "bays"):
        assert (out / f"surface_{png}.png").stat().st_size > 1000
    manifest = read_manifest(out)
    assert manifest["command"] == "surface"
    assert manifest["results"]["sdx_rms_mrad"] == doc["statistics"]["module"]["sdx_rms_mrad"]
    # a second run into the same folder is refused without --overwrite, accepted with it
    assert main(argv + ["--quiet"]) == 2
    assert main(argv + ["--quiet", "--overwrite"]) == 0


def test_cli_takes_an_inspection_folder(cloud_files, tmp_path):
    tmp, cloud, coll, _ = cloud_files
    argv = ["surface", str(tmp), "--out", str(tmp_path / "r"), "--collector", str(coll), "--quiet", "--samples", "2"]
    assert main(argv) == 0
    assert (tmp_path / "r" / "surface.json").is_file()
    # a folder without aligned.ply is refused as input
    (tmp_path / "empty").mkdir()
    assert main(["surface", str(tmp_path / "empty"), "--out", str(tmp_path / "r2"), "--quiet"]) == 2
