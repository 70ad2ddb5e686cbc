"""Automatic alignment of a registered cloud to the reference model, against the truth (issue 12, item 2).

The cloud is built from the loaded collector's mesh: its scanned faces (rear face, ribs) sampled by
area with 3 mm Gaussian noise (the scanner's per-point σ on the metal, Table 3), and the room's
floor, walls and ceiling sampled more sparsely around it. It lies in the collector frame, so the
true T_reference_cloud is the identity; each test moves it to another frame.
"""

import numpy as np
import pytest

import troughscan as ts
from troughscan.alignment import AlignmentModel, CollectorBox, align_to_reference, read_point_pairs
from troughscan.errors import ConvergenceError, FileFormatError, InputError
from troughscan.geometry.parts import Part
from troughscan.geometry.transforms import apply, invert, make, rotation_about_axis, rotation_angle_deg

NOISE = 0.003  # m, 1σ per point


def surface_points(mesh, spacing, rng):
    """About one point per spacing² of the mesh's surface, uniform by area."""
    area = mesh.areas()
    n = int(area.sum() / spacing**2)
    tri = mesh.triangles[rng.choice(area.size, n, p=area / area.sum())]
    r1 = np.sqrt(rng.random(n))[:, None]
    r2 = rng.random(n)[:, None]
    v = mesh.vertices
    return v[tri[:, 0]] * (1 - r1) + v[tri[:, 1]] * (r1 * (1 - r2)) + v[tri[:, 2]] * (r1 * r2)


@pytest.fixture(scope="module")
def scene():
    collector = ts.Collector.paper_prototype()
    return collector.mesh(resolution=(0.05, 0.1), load=ts.LoadCase.gravity())


@pytest.fixture(scope="module")
def reference(scene):
    return scene.select(Part.structure())


@pytest.fixture(scope="module")
def model(reference):
    return AlignmentModel.of(reference)


@pytest.fixture(scope="module")
def cloud(scene):
    """(points, is_structure): the scanned faces at ~4 cm and the room at ~15 cm, with noise."""
    rng = np.random.default_rng(7)
    structure = surface_points(scene.select([Part.REAR, Part.RIB]), 0.04, rng)
    room = surface_points(scene.select([Part.FLOOR, Part.WALL]), 0.15, rng)
    pts = np.concatenate([structure, room])
    pts += rng.normal(0.0, NOISE, pts.shape)
    return pts, np.arange(pts.shape[0]) < structure.shape[0]


@pytest.fixture(scope="module")
def at_truth(cloud, model):
    return align_to_reference(cloud[0], model)


def pose_difference(T_a, T_b, points):
    """(rotation angle in degrees, largest displacement over ``points`` in mm) between two poses."""
    D = invert(T_b) @ T_a
    return rotation_angle_deg(D[:3, :3]), 1e3 * float(np.abs(apply(T_a, points) - apply(T_b, points)).max())


def starting_poses():
    """T_moved_collector of ≥ 12 start poses: the half turns about x, y and z, and rotations up to
    180° about random axes with shifts of metres (fixed seed)."""
    rng = np.random.default_rng(2026)
    poses = [
        make(rotation_about_axis(axis, np.pi), shift)
        for axis, shift in zip(np.eye(3), ([3, 0, 0], [0, -2, 1], [0, 0, 4]))
    ]
    for angle in np.radians([10, 45, 90, 120, 150, 170, 179, 180, 30, 135]):
        poses.append(make(rotation_about_axis(rng.normal(size=3), angle), rng.uniform(-5, 5, 3)))
    return poses


def test_the_cloud_in_the_collector_frame_aligns_to_the_identity(cloud, at_truth):
    pts, structure = cloud
    assert at_truth.method == "auto" and at_truth.converged
    # Sampled from the reference itself with 3 mm noise over ~10^5 points: the fitted pose is
    # within noise/√N of the truth, except along the weak direction (a rotation about z traded
    # off with a y shift), which the ribs and rims pin to about a tenth of a millimetre.
    angle, shift = pose_difference(at_truth.T_reference_cloud, np.eye(4), pts[structure][::50])
    assert angle < 0.005 and shift < 0.5, (angle, shift)
    rms = at_truth.inspection.statistics.rms_mm
    assert abs(rms - 1e3 * NOISE) < 0.3, rms  # the cropped cloud's RMS is the noise
    assert at_truth.fitness > 0.98 and at_truth.coverage > 0.9
    # The trough's focal length is found from the shape (rear face: f + about half the panel).
    assert abs(at_truth.trough.focal_length - 1.710) < 0.005
    # The half-turned candidate fits the gravity-sagged trough visibly worse.
    right, wrong = at_truth.candidates
    assert not right.half_turn and wrong.robust_sigma_mm > 1.3 * right.robust_sigma_mm
    # The sliding along the trough is reported, never an error: the weakest direction is named.
    assert at_truth.weak_direction and 0 < at_truth.weak_ratio < 1


@pytest.mark.parametrize("k", range(len(starting_poses())))
def test_any_starting_pose_ends_at_the_true_pose_alignment(cloud, model, at_truth, k):
    pts, structure = cloud
    M = starting_poses()[k]  # T_moved_collector
    moved = align_to_reference(apply(M, pts), model)
    # Issue 12's criterion: the same final alignment as from the true pose, within 0.01° and 0.1 mm.
    angle, shift = pose_difference(moved.T_reference_cloud @ M, at_truth.T_reference_cloud, pts[structure][::50])
    assert angle < 0.01 and shift < 0.1, (k, angle, shift, [c.to_dict() for c in moved.candidates])


def test_pairs_and_init_give_the_automatic_answer(cloud, model, at_truth, tmp_path):
    pts, structure = cloud
    M = make(rotation_about_axis([1.0, 2.0, -0.5], 2.0), [4.0, -3.0, 7.0])
    moved = apply(M, pts)
    auto = align_to_reference(moved, model)
    # Six picked features on the model and in the cloud, picked to ±1 cm as by hand.
    rng = np.random.default_rng(3)
    ref_pts = np.array(
        [[0.4, 2.5, -5.9], [0.0, 0.0, 5.9], [0.9, -2.8, 0.0], [1.0, 2.9, 4.0], [0.2, -1.2, -3.0], [0.1, 1.0, 2.0]]
    )
    cloud_pts = apply(M, ref_pts + rng.normal(0, 0.01, ref_pts.shape))
    f = tmp_path / "pairs.csv"
    f.write_text(
        "x_cloud,y_cloud,z_cloud,x_ref,y_ref,z_ref\n"
        + "\n".join(",".join(f"{v:.6f}" for v in row) for row in np.hstack([cloud_pts, ref_pts]))
    )
    by_file = align_to_reference(moved, model, pairs=f)
    by_arrays = align_to_reference(moved, model, pairs=(cloud_pts, ref_pts))
    # A start pose 0.5° and 4 cm off the truth (T_reference_cloud = M⁻¹).
    start = make(rotation_about_axis([0, 0, 1], np.radians(0.5)), [0.02, -0.01, 0.03]) @ invert(M)
    by_init = align_to_reference(moved, model, init=start)
    for a, method in ((by_file, "pairs"), (by_arrays, "pairs"), (by_init, "init")):
        assert a.method == method and not a.candidates
        angle, shift = pose_difference(a.T_reference_cloud, auto.T_reference_cloud, moved[structure][::50])
        assert angle < 0.01 and shift < 0.1, (method, angle, shift)
    c, r = read_point_pairs(f)
    np.testing.assert_allclose(r, ref_pts, atol=1e-6)


def test_bad_pairs_are_refused(cloud, model, tmp_path):
    pts, _ = cloud
    line = np.array([[0.0, 0.0, z] for z in (-3.0, 0.0, 2.0, 5.0)])
    with pytest.raises(InputError, match="collinear"):
        align_to_reference(pts, model, pairs=(line, line))
    with pytest.raises(InputError, match="at least 3"):
        align_to_reference(pts, model, pairs=(line[:2], line[:2]))
    with pytest.raises(InputError, match="not both"):
        align_to_reference(pts, model, pairs=(line, line), init=np.eye(4))
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2,3,4,5,6\n1,2,3,x,5,6\n")
    with pytest.raises(FileFormatError, match="line 2"):
        read_point_pairs(bad)


@pytest.mark.filterwarnings("ignore:best-fit stopped")  # (a plane slides on the model without end)
def test_a_cloud_without_a_trough_raises(scene, model):
    rng = np.random.default_rng(11)
    plane = np.column_stack([rng.uniform(-10, 10, 80_000), rng.normal(0, NOISE, 80_000), rng.uniform(-10, 10, 80_000)])
    room = surface_points(scene.select([Part.FLOOR, Part.WALL]), 0.1, rng)
    room += rng.normal(0, NOISE, room.shape)
    box = rng.uniform(-8, 8, (60_000, 3))
    for pts in (plane, room, box):
        with pytest.raises(ConvergenceError):
            align_to_reference(pts, model)
        # A start pose given by hand does not make a wrong cloud pass either.
        with pytest.raises(ConvergenceError):
            align_to_reference(pts, model, init=np.eye(4), max_iterations=60)


def test_a_wrong_start_pose_raises_instead_of_returning_numbers(cloud, model):
    pts, _ = cloud
    # Upside down and shifted by half a metre: the best-fit lands in a wrong frame.
    wrong = make(rotation_about_axis([0, 0, 1], np.pi), [0.5, 0.0, 0.0])
    with pytest.raises(ConvergenceError, match="ended poorly|failed|no cloud point"):
        align_to_reference(pts, model, init=wrong)


def test_the_automatic_crop_keeps_the_structure_and_counts_the_room(cloud, reference):
    pts, structure = cloud
    box = CollectorBox.from_mesh(reference)
    crop = box.crop(pts)
    # The box is the structure's extent + 10 cm: every noisy structure point is in (3 mm ≪ 10 cm),
    # the floor 15 cm below the lowest rib edge and the walls metres away are out.
    assert crop.mask[structure].all()
    assert crop.kept == structure.sum() and crop.cut == (~structure).sum()
    # Posed in another frame, the box crops the moved cloud identically.
    M = make(rotation_about_axis([0.3, 1.0, 0.2], 1.0), [2.0, 5.0, -1.0])
    np.testing.assert_array_equal(box.posed(M).crop(apply(M, pts)).mask, crop.mask)
