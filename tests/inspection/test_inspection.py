"""Best-fit and deviations against known truth: planted dent, known rigid offset, weak directions,
bad input, the CLI."""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from plyfile import PlyData

from troughscan import FileFormatError, InputError, MeshError, TriangleMesh, inspect
from troughscan.collector.loads import Dent
from troughscan.collector.model import Collector
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import apply, invert, make, rotation_about_axis, rotation_angle_deg
from troughscan.inspection.reference import ReferenceWarning, prepare_reference
from troughscan.io.inspection_files import read_reference_mesh, write_inspection_json
from troughscan.io.ply import write_points_ply

COLLECTOR = Collector.paper_prototype()
DENT = Dent(amplitude=-0.008, center_yz=(0.8, 3.0), radius=0.3)


@pytest.fixture(scope="module")
def structure():
    """The unloaded reference: shell and ribs (the reflective face too; inspect keeps the scanned
    faces)."""
    return COLLECTOR.mesh(include_room=False).select(Part.structure())


def sample_scanned(mesh, n, rng):
    """``n`` points uniformly on the rear face and ribs of ``mesh`` (by area)."""
    m = mesh.select((Part.REAR, Part.RIB))
    A = m.areas()
    tri = rng.choice(len(A), n, p=A / A.sum())
    u = rng.random((n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    V, T = m.vertices, m.triangles[tri]
    return V[T[:, 0]] + (V[T[:, 1]] - V[T[:, 0]]) * u[:, :1] + (V[T[:, 2]] - V[T[:, 0]]) * u[:, 1:]


def dent_distance(points):
    """Geodesic distance of each point's surface coordinates from the dent centre (m)."""
    y_s, z, _ = COLLECTOR.surface_coordinates(points)
    y_c, z_c = DENT.center_yz
    return np.hypot(COLLECTOR.arc_length(y_s) - COLLECTOR.arc_length(y_c), z - z_c)


@pytest.fixture(scope="module")
def dented(structure):
    """A cloud of the dented collector with 3 mm isotropic noise, moved by a known rigid offset,
    and its best-fit to the undented reference."""
    rng = np.random.default_rng(7)
    truth = sample_scanned(structure, 2_000_000, rng)
    planted = DENT.displacement(truth, COLLECTOR)
    measured = truth + planted + rng.normal(0.0, 0.003, truth.shape)
    T_true = make(rotation_about_axis([0.2, -0.5, 1.0], np.radians(0.4)), [0.03, -0.02, 0.05])  # ref ← cloud
    cloud = apply(invert(T_true), measured)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceWarning)
        result = inspect(cloud, structure)
    return truth, planted, cloud, T_true, result


def test_dent_depth_is_measured(dented):
    truth, planted, _, _, result = dented
    d = dent_distance(truth)
    # Expected deviation per point: the planted displacement along the reference normal (+n, toward
    # the focus), i.e. amplitude·g(d); the raised cosine makes the mean over a disk shallower
    # than the centre's −8 mm.
    expected = DENT.amplitude * DENT.profile(d)
    inside = (d < 0.10) & result.analyzed
    assert inside.sum() > 500
    mean_expected = expected[inside].mean()
    assert -0.0080 < mean_expected < -0.0065
    assert abs(result.deviation[inside].mean() - mean_expected) < 0.5e-3
    # Point by point the deviation minus the planted dent is the noise.
    resid = result.deviation[inside] - expected[inside]
    assert abs(resid.std() - 0.003) < 0.0003


def test_statistics_outside_the_dent_match_the_noise(dented):
    truth, _, _, _, result = dented
    # The rear face away from the dent, the ribs and the rim: there the deviation is the noise along
    # the normal. (Near a rib corner or a rim isotropic noise can bring a point closer to the other
    # face, which narrows the distribution a little.)
    y_s, z, h = COLLECTOR.surface_coordinates(truth)
    rear = (np.abs(h + COLLECTOR.rear_offset) < 1e-4) & (np.abs(y_s) < 2.85)
    clear = np.min(np.abs(z[:, None] - np.asarray(COLLECTOR.rib_z)[None, :]), axis=1) > 0.03
    outside = (dent_distance(truth) > 0.35) & rear & clear & result.analyzed
    assert outside.sum() > 1_400_000
    dev = result.deviation[outside]
    assert abs(dev.mean()) < 0.05e-3
    assert abs(dev.std() - 0.003) < 0.05e-3
    s = result.statistics
    assert s.points_analyzed == int(result.analyzed.sum()) > 1_990_000
    assert abs(s.rms_mm**2 - (s.mean_mm**2 + s.sigma_mm**2)) < 1e-9
    assert s.max_mm > 12.0 and s.min_mm < -12.0  # not clipped to any display range


def test_coarse_to_fine_lands_on_the_all_points_fit(structure, dented):
    """The default coarse stage (every 8th point of the 2M) only saves iterations: the answer is
    the all-points fit's, to far below the 1 µm tolerance's effect on any point."""
    _, _, cloud, _, result = dented
    assert result.coarse_iterations > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceWarning)
        full = inspect(cloud, structure, coarse_stride=1)
        with pytest.raises(InputError, match="coarse_stride"):
            inspect(cloud[:1000], structure, coarse_stride=0)
    assert full.coarse_iterations == 0 and full.converged and result.converged
    assert result.iterations < full.iterations
    moved = np.linalg.norm(
        apply(result.T_reference_cloud, cloud[::97]) - apply(full.T_reference_cloud, cloud[::97]), axis=1
    )
    assert moved.max() < 2e-5, moved.max()
    both = result.analyzed & full.analyzed
    assert both.sum() > 0.9999 * full.analyzed.sum()
    assert np.abs(result.deviation[both] - full.deviation[both]).max() < 2e-5
    assert abs(result.statistics.sigma_mm - full.statistics.sigma_mm) < 1e-3


def test_known_rigid_offset_is_undone(dented):
    _, _, cloud, T_true, result = dented
    assert result.converged
    E = result.T_reference_cloud @ invert(T_true)  # identity if the offset was undone
    assert rotation_angle_deg(E[:3, :3]) < 0.005
    # Every point of the cloud lands within 0.5 mm of where the true offset puts it.
    assert np.abs(apply(T_true, cloud) - apply(result.T_reference_cloud, cloud)).max() < 0.5e-3
    # The weakest combination is the trough's: rotation about z traded against a vertical shift.
    assert "rotation about z" in result.describe_weakest_direction()
    assert "translation along y" in result.describe_weakest_direction()
    assert len(result.fixed_directions) == 0
    assert np.all(np.isfinite(result.parameter_sigma))


def test_free_slide_along_z_is_held_fixed_not_a_crash():
    """An open parabolic cylinder (rear grid only, no ribs, no end strips) cannot tell where it is
    along z: that direction must be reported and held, the others solved."""
    full = COLLECTOR.replace(length=4.0, rib_z=(-2.0, 2.0)).mesh(include_room=False, include_ribs=False)
    rear = full.select((Part.REAR,))
    centroid_y = rear.vertices[rear.triangles].mean(axis=1)[:, 1]
    on_grid = np.abs(np.einsum("ij,ij->i", rear.face_normals(), COLLECTOR.surface_normal(centroid_y))) > 0.99
    sheet = TriangleMesh(rear.vertices, rear.triangles[on_grid])  # no rim or end strips
    rng = np.random.default_rng(3)
    A = sheet.areas()
    tri = rng.choice(len(A), 100_000, p=A / A.sum())
    u = rng.random((len(tri), 2))
    u[u.sum(1) > 1] = 1 - u[u.sum(1) > 1]
    V, T = sheet.vertices, sheet.triangles[tri]
    truth = V[T[:, 0]] + (V[T[:, 1]] - V[T[:, 0]]) * u[:, :1] + (V[T[:, 2]] - V[T[:, 0]]) * u[:, 1:]
    T_true = make(rotation_about_axis([1.0, 0.0, 0.0], np.radians(0.2)), [0.01, 0.02, 0.0])
    cloud = apply(invert(T_true), truth + rng.normal(0, 0.001, truth.shape))
    result = inspect(cloud, sheet, parts="all")
    assert result.converged
    assert len(result.fixed_directions) == 1
    assert abs(result.fixed_directions[0][5]) > 0.99
    assert np.isnan(result.parameter_sigma[5])
    err = apply(result.T_reference_cloud, cloud) - apply(T_true, cloud)
    assert np.abs(err[:, :2]).max() < 0.5e-3  # x and y recovered; z is free


def test_no_point_within_the_gate(structure):
    far = sample_scanned(structure, 1000, np.random.default_rng(0)) + [0.0, 0.0, 20.0]
    with pytest.raises(InputError, match="gate"), warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceWarning)
        inspect(far, structure)


def test_degenerate_and_duplicate_triangles_are_cleaned_and_reported():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], float)
    T = np.array([[0, 1, 2], [0, 2, 3], [2, 0, 1], [0, 1, 4]])  # a rotated duplicate, a collinear sliver
    with pytest.warns(ReferenceWarning, match="degenerate"):
        clean, _, report = prepare_reference(TriangleMesh(V, T))
    assert (report.degenerate_triangles, report.duplicate_triangles, report.triangles) == (1, 1, 2)


def test_inconsistent_orientation_is_detected_and_fixed():
    xs = np.linspace(0, 1, 5)
    X, Y = np.meshgrid(xs, xs)
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    T = []
    for j in range(4):
        for i in range(4):
            a = 5 * j + i
            T += [(a, a + 1, a + 6), (a, a + 6, a + 5)]
    T = np.array(T)
    T[::5] = T[::5][:, [0, 2, 1]]  # a few flipped
    mesh = TriangleMesh(V, T)
    with pytest.raises(MeshError, match="inconsistent orientation"):
        prepare_reference(mesh, orient="raise")
    with pytest.warns(ReferenceWarning, match="flipped"):
        clean, index, report = prepare_reference(mesh)
    assert report.flipped_triangles == len(T[::5]) and report.inconsistent_edges > 0
    assert np.all(clean.face_normals()[:, 2] > 0.99)  # the majority (+z) won
    res = index.closest_points(np.array([[0.3, 0.6, 0.01], [0.71, 0.2, -0.02]]))
    assert np.allclose(res.signed_distance, [0.01, -0.02])


def test_unreadable_meshes_name_the_file(tmp_path):
    bad = tmp_path / "broken.stl"
    bad.write_bytes(b"solid nothing\n garbage garbage\n")
    with pytest.raises(FileFormatError, match="broken.stl"):
        read_reference_mesh(bad)
    with pytest.raises(FileFormatError, match="missing.obj"):
        read_reference_mesh(tmp_path / "missing.obj")
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(FileFormatError, match="junk.ply"):
        read_reference_mesh(junk)


def test_stl_and_obj_round_trip(tmp_path):
    import meshio

    m = COLLECTOR.replace(length=2.0, rib_z=(-1.0, 1.0)).mesh(resolution=0.2, include_room=False)
    for ext in ("stl", "obj"):
        path = tmp_path / f"ref.{ext}"
        meshio.write_points_cells(str(path), m.vertices, [("triangle", m.triangles)])
        back = read_reference_mesh(path)
        _, _, report = prepare_reference(back, parts="all", warn=False)
        assert report.triangles == m.num_triangles
        assert np.allclose(np.sort(back.areas()), np.sort(m.areas()), rtol=1e-5)


def test_cli_writes_the_table_the_cloud_and_the_maps(tmp_path, structure):
    from troughscan.cli import main

    small = COLLECTOR.replace(length=4.0, rib_z=(-2.0, 0.0, 2.0))
    ref = small.mesh(include_room=False).select(Part.structure())
    ref.save(tmp_path / "reference.ply")
    rng = np.random.default_rng(11)
    pts = sample_scanned(ref, 60_000, rng) + rng.normal(0, 0.003, (60_000, 3))
    T_init = make(np.eye(3), [0.004, 0.0, 0.0])
    write_points_ply(tmp_path / "cloud.ply", apply(invert(T_init), pts), {"intensity": np.ones(60_000, np.float32)})
    (tmp_path / "T.json").write_text(json.dumps({"T_reference_cloud": T_init.tolist()}))
    rc = main(
        [
            "inspect",
            str(tmp_path / "cloud.ply"),
            "--reference",
            str(tmp_path / "reference.ply"),
            "--out",
            str(tmp_path / "out"),
            "--init",
            str(tmp_path / "T.json"),
            "--quiet",
        ]
    )
    assert rc == 0
    doc = json.loads((tmp_path / "out" / "inspection.json").read_text())
    assert set(doc) == {
        "points_analyzed",
        "mean_mm",
        "sigma_mm",
        "rms_mm",
        "max_mm",
        "min_mm",
        "iterations",
        "converged",
        "T_reference_cloud",
        "statistics",
        "pose",
    }
    assert set(doc["statistics"]) >= {"gate_mm", "reporting_range_mm", "within_gate", "within_reporting_range"}
    assert abs(doc["sigma_mm"] - 3.0) < 0.1 and doc["converged"]
    ply = PlyData.read(str(tmp_path / "out" / "aligned.ply"))
    v = ply["vertex"].data
    assert v.dtype["deviation"] == np.float64 and "intensity" in v.dtype.names
    assert np.nanstd(v["deviation"]) == pytest.approx(0.003, rel=0.05)
    for name in ("deviation_map_20mm.png", "deviation_map_10mm.png", "deviation_histogram.png", "deviation_3sigma.png"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000
    # A reference that is not a mesh file: exit code 2 and the file named.
    (tmp_path / "bad.stl").write_text("no")
    assert (
        main(
            [
                "inspect",
                str(tmp_path / "cloud.ply"),
                "--reference",
                str(tmp_path / "bad.stl"),
                "--out",
                str(tmp_path / "out2"),
                "--quiet",
            ]
        )
        == 2
    )


_THREADS_SCRIPT = r"""
import hashlib, sys, warnings, numpy as np
sys.path.insert(0, sys.argv[1])
warnings.simplefilter("ignore")
from test_inspection import COLLECTOR, sample_scanned
from troughscan import inspect
from troughscan.parts import Part
ref = COLLECTOR.replace(length=4.0, rib_z=(-2.0, 0.0, 2.0)).mesh(include_room=False).select(Part.structure())
rng = np.random.default_rng(2)
pts = sample_scanned(ref, 50000, rng) + rng.normal(0, 0.003, (50000, 3)) + [0.01, 0.005, 0.0]
r = inspect(pts, ref)
h = hashlib.sha256()
for a in (r.T_reference_cloud, r.deviation, r.analyzed, r.information):
    h.update(np.ascontiguousarray(a).tobytes())
print(r.iterations, h.hexdigest())
"""


def test_best_fit_does_not_depend_on_the_thread_count():
    here = os.path.dirname(os.path.abspath(__file__))
    outs = set()
    for threads in ("1", "2", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run(
            [sys.executable, "-c", _THREADS_SCRIPT, here], env=env, capture_output=True, text=True, check=True
        )
        outs.add(out.stdout.strip())
    assert len(outs) == 1


def test_write_inspection_json_is_atomic_and_exact(tmp_path, dented):
    result = dented[-1]
    path = write_inspection_json(tmp_path / "inspection.json", result)
    doc = json.loads(path.read_text())
    assert doc["points_analyzed"] == result.statistics.points_analyzed
    assert np.array_equal(np.array(doc["T_reference_cloud"]), result.T_reference_cloud)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_bad_arguments(structure):
    pts = sample_scanned(structure, 100, np.random.default_rng(0))
    with pytest.raises(InputError, match="gate"):
        inspect(pts, structure, gate=0.0)
    with pytest.raises(InputError, match="init"):
        inspect(pts, structure, init=np.eye(3))
    with pytest.raises(InputError, match="reference_mesh"):
        inspect(pts, "mesh.ply")
    with pytest.raises(InputError, match="orient"):
        inspect(pts, structure, orient="maybe")


def test_rotation_centre_is_the_former_spelling_of_rotation_center(dented):
    result = dented[-1]
    with pytest.warns(DeprecationWarning, match="rotation_center"):
        old = result.rotation_centre
    assert old is result.rotation_center and result.rotation_center.shape == (3,)


def test_the_files_and_the_command_moved_out_of_bestfit_still_import_from_there():
    import troughscan.inspection.bestfit as bestfit
    from troughscan.cli import inspect as inspect_command
    from troughscan.io import inspection_files

    with pytest.warns(DeprecationWarning, match="io.inspection_files"):
        assert bestfit.write_inspection_json is inspection_files.write_inspection_json
    with pytest.warns(DeprecationWarning, match="cli.inspect"):
        assert bestfit.add_inspect_subcommand is inspect_command.add_parser
    assert not hasattr(bestfit, "no_such_name")


def test_statistics_within_the_reporting_range_and_the_gate(structure, tmp_path):
    """Tables 5/7 both ways: 3 mm noise plus 1 % multipath-like outliers +25…+60 mm off the surface.
    Within the gate (±20 cm) the outliers count and widen σ; within the reporting range (±20 mm, the
    paper's) they are left out and σ is the noise's: 3 mm to within 0.1 mm (the rim and rib corners
    narrow it a little, as above; the sampling error of σ over 300k points is 0.004 mm)."""
    rng = np.random.default_rng(31)
    truth = sample_scanned(structure, 300_000, rng)
    cloud = truth + rng.normal(0.0, 0.003, truth.shape)
    outlier = rng.random(truth.shape[0]) < 0.01
    normal_y = COLLECTOR.surface_normal(truth[outlier, 1])  # toward the focus on the shell
    cloud[outlier] = truth[outlier] + rng.uniform(0.025, 0.060, (outlier.sum(), 1)) * normal_y
    steps = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceWarning)
        result = inspect(cloud, structure, progress=lambda done, total: steps.append((done, total)))
    assert steps == [(1, 3), (2, 3), (3, 3)]
    s = result.statistics
    gate, rep = s.within_gate, s.within_reporting_range
    beyond = result.analyzed & (np.abs(result.deviation) > 0.020)
    assert s.beyond_reporting_range == int(beyond.sum()) == gate.points_analyzed - rep.points_analyzed
    assert 0.5 * outlier.sum() < s.beyond_reporting_range <= outlier.sum() + 10  # rib-side outliers may miss
    assert np.array_equal(result.within_reporting_range, result.analyzed & ~beyond)
    assert abs(rep.sigma_mm - 3.0) < 0.1 and gate.sigma_mm > 3.5
    assert -20.0 <= rep.min_mm and rep.max_mm <= 20.0 and gate.max_mm > 25.0
    assert (s.points_analyzed, s.mean_mm, s.sigma_mm, s.max_mm) == (
        gate.points_analyzed,
        gate.mean_mm,
        gate.sigma_mm,
        gate.max_mm,
    )
    assert (s.gate_mm, s.reporting_range_mm) == (200.0, 20.0)
    doc = json.loads(write_inspection_json(tmp_path / "inspection.json", result).read_text())
    assert doc["sigma_mm"] == gate.sigma_mm  # the top-level keys stay the gate's
    assert doc["statistics"]["within_reporting_range"]["points_analyzed"] == rep.points_analyzed
    assert doc["statistics"]["within_gate"]["points_analyzed"] == gate.points_analyzed
    assert np.allclose(doc["pose"]["covariance"], result.covariance)
    # The pose's covariance is s²·H⁻¹ (all six determined here): its diagonal is parameter_sigma².
    assert np.allclose(np.sqrt(np.diag(result.covariance)), result.parameter_sigma, rtol=1e-9)
    # A narrower reporting range counts fewer points; one wider than the gate is refused.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReferenceWarning)
        narrow = inspect(cloud, structure, reporting_range=0.010, init=result.T_reference_cloud)
        assert narrow.statistics.within_reporting_range.points_analyzed < rep.points_analyzed
        with pytest.raises(InputError) as info:
            inspect(cloud, structure, gate=0.05, reporting_range=0.06)
    assert info.value.argument == "reporting_range"
