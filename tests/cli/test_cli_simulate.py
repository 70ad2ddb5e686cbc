"""`troughscan simulate`: files, their contents, errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

import troughscan as ts
from troughscan.geometry.transforms import apply
from troughscan.io.ply import read_mesh_ply, read_points_ply


def run(*args):
    return subprocess.run([sys.executable, "-m", "troughscan.cli", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    r = run("simulate", "--out", str(out), "--resolution", "32", "--seed", "5", "--quiet", "--truth")
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""  # --quiet
    return out


def test_simulate_writes_the_campaign(sim_dir):
    doc = json.loads((sim_dir / "campaign.json").read_text())
    assert {"scans", "collector", "scanner", "seed"} <= set(doc)
    assert doc["seed"] == 5 and len(doc["scans"]) == 12
    assert [e["file"] for e in doc["scans"]] == [f"scan_{k:02d}.ply" for k in range(1, 13)]
    for e in doc["scans"]:
        T = np.array(e["T_world_scan"])
        Ta = np.array(e["T_world_scan_approx"])
        assert T.shape == (4, 4) and Ta.shape == (4, 4)
        pts, props = read_points_ply(sim_dir / e["file"])
        assert pts.dtype == np.float64 and len(pts) == e["points"]
        assert {"row", "col", "intensity"} <= set(props)
        assert props["row"].dtype == np.int32 and props["intensity"].dtype == np.float32
        # Points are in the scanner frame: the true pose maps them onto the true hit points
        # within the noise (rear face metal: a few mm; artifacts excluded).
        world = apply(T, pts)
        truth = np.column_stack([props["true_x"], props["true_y"], props["true_z"]])
        clean = props["flags"] == 0
        assert np.median(np.linalg.norm(world - truth, axis=1)[clean]) < 0.005
    ref = read_mesh_ply(sim_dir / "reference.ply")
    assert set(np.unique(ref.parts)) == {int(ts.Part.REFLECTIVE), int(ts.Part.REAR), int(ts.Part.RIB)}
    assert ref.vertices.dtype == np.float64


def test_simulate_is_reproducible(sim_dir, tmp_path):
    r = run("simulate", "--out", str(tmp_path), "--resolution", "32", "--seed", "5", "--quiet")
    assert r.returncode == 0, r.stderr
    a, _ = read_points_ply(sim_dir / "scan_07.ply")
    b, _ = read_points_ply(tmp_path / "scan_07.ply")
    assert np.array_equal(a, b)


def test_simulate_bad_arguments(tmp_path):
    r = run("simulate", "--out", str(tmp_path), "--resolution", "3", "--quiet")
    assert r.returncode != 0 and "resolution" in r.stderr
    r = run("simulate", "--out", str(tmp_path), "--load", "wind")
    assert r.returncode != 0 and "load" in r.stderr
    r = run("simulate")
    assert r.returncode != 0 and "--out" in r.stderr


def test_simulate_e57_campaign(tmp_path):
    r = run("simulate", "--out", str(tmp_path), "--resolution", "32", "--seed", "5", "--quiet", "--format", "e57")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "campaign.json").read_text())
    scans = ts.read_scans(tmp_path / "scans.e57")
    assert len(scans) == 12
    for e, scan in zip(doc["scans"], scans):
        assert e["file"] == "scans.e57" and len(scan) == e["points"]
        np.testing.assert_array_equal(scan.T_world_scan, np.array(e["T_world_scan_approx"]))
        assert scan.row is not None and scan.intensity is not None


def test_simulate_writes_a_run_folder_and_refuses_a_second_run(sim_dir):
    from troughscan.io.run_folder import verify_outputs

    doc = verify_outputs(sim_dir)
    assert doc["command"] == "simulate" and doc["options"]["seed"] == 5 and doc["inputs"] == []
    names = {o["path"] for o in doc["outputs"]}
    assert {"campaign.json", "reference.ply"} | {f"scan_{k:02d}.ply" for k in range(1, 13)} == names
    assert doc["results"]["scans"] == 12
    # The torsion run into the gravity run's folder: refused before simulating anything.
    r = run("simulate", "--out", str(sim_dir), "--resolution", "32", "--load", "torsion", "--quiet")
    assert r.returncode == 2 and "earlier `troughscan simulate` run" in r.stderr and len(r.stderr.splitlines()) == 1
    assert verify_outputs(sim_dir) == doc
