"""Every writer's output read back by its reader, for every format: exact, or to the format's
stated precision (LAS: half its scale; PTS intensity: half of 1/4095; STL: float32)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from troughscan import Part, Scan, TriangleMesh
from troughscan.geometry.transforms import make, rotation_about_axis
from troughscan.io import read_displacement_csv, read_mesh, read_scans, write_mesh, write_scans
from troughscan.io.abaqus import write_inp
from troughscan.io.campaign_files import load_campaign
from troughscan.io.displacements import Displacement, write_displacement_csv
from troughscan.io.registration_files import read_registration_json, write_registration_json


def gridded_scan(n=500, seed=0, name="station 03 – ü") -> Scan:
    """A scan as the simulator writes it, with every optional field and two extra properties."""
    rng = np.random.default_rng(seed)
    return Scan(
        points=rng.normal(size=(n, 3)) * [5.0, 5.0, 1.5] + [6.0, 0.0, 0.0],
        T_world_scan=make(rotation_about_axis([0.1, -0.2, 1.0], 0.83), [512345.678901, 4123456.789012, 301.2345]),
        row=rng.integers(0, 1280, n).astype(np.int32),
        col=rng.integers(0, 5120, n).astype(np.int32),
        intensity=rng.random(n).astype(np.float32),
        color=rng.integers(0, 256, (n, 3)).astype(np.uint8),
        name=name,
        grid_shape=(1280, 5120),
        extra={"part": rng.integers(0, 5, n).astype(np.uint8), "range_true_m": rng.random(n) * 20.0},
    )


def assert_same_scan(b: Scan, s: Scan, *, world=False, xyz_tol=0.0, intensity_tol=0.0, pose=True, grid=True):
    pts = s.points_world() if world else s.points
    assert len(b) == len(s)
    assert np.abs(b.points - pts).max() <= xyz_tol
    if pose:
        assert np.array_equal(b.T_world_scan, np.eye(4) if world else s.T_world_scan)
    assert np.abs(b.intensity.astype(np.float64) - s.intensity).max() <= intensity_tol
    assert np.array_equal(b.color, s.color)
    if grid:
        assert np.array_equal(b.row, s.row) and np.array_equal(b.col, s.col) and b.grid_shape == s.grid_shape


CLOUDS = [("c.xyz", {}), ("c.txt", {}), ("c.csv", {}), ("c.ply", {}), ("c_ascii.ply", {"binary": False}), ("c.e57", {})]


@pytest.mark.parametrize("name,kw", CLOUDS)
def test_cloud_writers_round_trip_bit_exact(tmp_path, name, kw):
    s = gridded_scan()
    write_scans(tmp_path / name, s, **kw)
    (b,) = read_scans(tmp_path / name)
    assert_same_scan(b, s)
    assert b.name == s.name, "non-ASCII names survive (PLY headers are ASCII: the name is JSON-quoted there)"
    for k, v in s.extra.items():
        assert np.array_equal(b.extra[k], v), k


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_round_trip_to_its_quantisation(tmp_path, ext):
    s = gridded_scan(seed=1)
    write_scans(tmp_path / f"c.{ext}", s)
    (b,) = read_scans(tmp_path / f"c.{ext}")
    scale = float(b.extra["source"]["scale"][0])
    # coordinates are integers of the file's scale (rounded: half a step); intensity 16-bit
    assert_same_scan(b, s, xyz_tol=scale / 2 * (1 + 1e-6), intensity_tol=0.5 / 65535 + 1e-7)
    assert b.name == s.name and np.array_equal(b.extra["range_true_m"], s.extra["range_true_m"])


def test_pts_round_trip_world_frame_and_12_bit_intensity(tmp_path):
    a, c = gridded_scan(n=300, seed=2), gridded_scan(n=200, seed=3)
    write_scans(tmp_path / "two.pts", [a, c])
    back = read_scans(tmp_path / "two.pts")
    for b, s in zip(back, (a, c)):
        # PTS has no pose and no grid: world coordinates (bit-exact), intensity on 4095 steps
        assert_same_scan(b, s, world=True, intensity_tol=0.5 / 4095 + 1e-7, grid=False)


def test_e57_multi_scan_round_trip_bit_exact(tmp_path):
    scans = [gridded_scan(n=200 + 50 * k, seed=10 + k, name=f"scan_{k:02d}") for k in range(3)]
    write_scans(tmp_path / "m.e57", scans)
    back = read_scans(tmp_path / "m.e57")
    assert [b.name for b in back] == [s.name for s in scans]
    for b, s in zip(back, scans):
        assert_same_scan(b, s)


def test_empty_and_bare_scans_round_trip(tmp_path):
    import warnings

    from troughscan.io import EmptyCloudWarning

    for ext in ("xyz", "ply", "e57", "las", "pts"):
        for s in (Scan(np.zeros((0, 3))), Scan(np.array([[1.0, 2.0, 3.0]]))):
            write_scans(tmp_path / f"e.{ext}", s)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", EmptyCloudWarning)
                (b,) = read_scans(tmp_path / f"e.{ext}")
            assert np.abs(b.points - s.points).max(initial=0.0) <= 1e-5, ext


def mesh_with_parts() -> TriangleMesh:
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0.25], [0, 1, 0.5], [0.5, 0.5, 1.0 / 3.0]], float) + [0.1, 0.2, 0.3]
    t = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
    return TriangleMesh(v, t, np.array([Part.REAR, Part.REAR, Part.RIB, Part.REFLECTIVE], np.uint8))


@pytest.mark.parametrize("ext", [".ply", ".inp", ".vtu", ".vtk", ".obj", ".off", ".stl"])
def test_mesh_writers_round_trip(tmp_path, ext):
    mesh = mesh_with_parts()
    write_mesh(tmp_path / f"m{ext}", mesh)
    back = read_mesh(tmp_path / f"m{ext}")
    if ext == ".stl":  # float32 triangles without shared vertices: compare the triangles' corners
        corners = np.sort(back.vertices[back.triangles].reshape(-1, 9), axis=0)
        want = np.sort(mesh.vertices[mesh.triangles].reshape(-1, 9), axis=0)
        assert np.abs(corners - want).max() <= np.finfo(np.float32).eps * 2.0
        return
    assert np.array_equal(back.vertices, mesh.vertices) and np.array_equal(back.triangles, mesh.triangles)
    if ext in (".ply", ".inp", ".vtu", ".vtk"):  # the formats that keep the part labels
        assert np.array_equal(back.parts, mesh.parts)


def test_mesh_ply_is_the_file_plyfile_writes(tmp_path):
    """The faces written at once are byte for byte the file plyfile writes row by row."""
    from plyfile import PlyData, PlyElement

    from troughscan.io.ply import write_mesh_ply

    mesh = mesh_with_parts()
    write_mesh_ply(tmp_path / "ours.ply", mesh)
    verts = np.array([tuple(v) for v in mesh.vertices], dtype=[("x", "f8"), ("y", "f8"), ("z", "f8")])
    faces = np.empty(len(mesh.triangles), dtype=[("vertex_indices", "i4", (3,)), ("part", "u1")])
    faces["vertex_indices"], faces["part"] = mesh.triangles, mesh.parts
    PlyData([PlyElement.describe(verts, "vertex"), PlyElement.describe(faces, "face")]).write(str(tmp_path / "ref.ply"))
    assert (tmp_path / "ours.ply").read_bytes() == (tmp_path / "ref.ply").read_bytes()


@pytest.mark.parametrize("instance", [None, np.array(["PANEL-1"] * 5, dtype=object)])
def test_displacement_csv_round_trip_bit_exact(tmp_path, instance):
    rng = np.random.default_rng(4)
    d = Displacement(np.array([3, 1, 7, 100, 5]), rng.normal(size=(5, 3)) * 1e-3, instance)
    write_displacement_csv(tmp_path / "u.csv", d)
    b = read_displacement_csv(tmp_path / "u.csv")
    assert np.array_equal(b.node_ids, d.node_ids) and np.array_equal(b.values, d.values)
    assert (b.instance is None) == (instance is None)
    if instance is not None:
        assert list(b.instance) == list(instance)


def test_abaqus_mesh_and_displacement_deform_as_written(tmp_path):
    mesh = mesh_with_parts()
    write_inp(tmp_path / "m.inp", mesh)
    u = np.arange(15, dtype=float).reshape(5, 3) * 1e-3
    write_displacement_csv(tmp_path / "u.csv", Displacement(np.arange(1, 6), u))
    back = read_mesh(tmp_path / "m.inp", displacement=tmp_path / "u.csv", scale=2.0)
    assert np.array_equal(back.vertices, mesh.vertices + 2.0 * u)


def test_campaign_json_round_trip(tmp_path):
    """What ``simulate`` writes is what ``register`` loads: each scan with its approximate pose."""
    scans = [gridded_scan(n=100, seed=20 + k, name=f"scan_{k:02d}") for k in range(2)]
    entries = []
    for k, s in enumerate(scans):
        write_scans(tmp_path / f"scan_{k:02d}.ply", s)
        entries.append({"file": f"scan_{k:02d}.ply", "T_world_scan_approx": s.T_world_scan.tolist()})
    (tmp_path / "campaign.json").write_text(json.dumps({"scans": entries}))
    doc, back, files = load_campaign(tmp_path / "campaign.json")
    assert files == ["scan_00.ply", "scan_01.ply"]
    for b, s in zip(back, scans):
        assert_same_scan(b, s)


def test_registration_json_round_trip(tmp_path):
    from types import SimpleNamespace

    T = [make(rotation_about_axis([0, 0, 1], 0.1 * k), [k, 2.0 * k, 0.5]) for k in range(3)]
    doc = {
        "reference_scan": 1,
        "scans": [
            {"file": f"s{k}.ply", "T_world_scan": T[k].tolist(), "converged": True, "overlap_points": 10 * k}
            | {"residual_mean_mm": 0.01 * k, "residual_sigma_mm": 3.0 + k, "outlier_fraction": float("nan")}
            for k in range(3)
        ],
        "uncertainty_mm": 3.1,
    }
    write_registration_json(SimpleNamespace(to_dict=lambda files: doc), tmp_path / "registration.json")
    back = read_registration_json(tmp_path / "registration.json")
    assert back["reference_scan"] == 1
    for b, t in zip(back["scans"], T):
        assert np.array_equal(np.array(b["T_world_scan"]), t)
