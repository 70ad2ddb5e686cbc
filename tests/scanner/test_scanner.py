"""The Focus3D-class scanner: grid, error model, occlusion, determinism, the paper material."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

import troughscan as ts
from troughscan.errors import ResourceError
from troughscan.geometry.transforms import apply
from troughscan.registration.register import collector_region
from troughscan.scanner.campaign import Campaign, Station, level_pose
from troughscan.scanner.instrument import ErrorModel, Material, Scanner, cast_scan

TABLE_2 = {1: (17353, 40960), 2: (8676, 20480), 4: (4338, 10240), 5: (3470, 8192), 8: (2169, 5120)}


@pytest.mark.parametrize("k", sorted(TABLE_2))
def test_grid_shape_reproduces_table_2(k):
    rows, cols = Scanner.focus3d_120s(resolution=k, elevation_range=None).grid_shape
    assert cols == TABLE_2[k][1]
    assert abs(rows - TABLE_2[k][0]) <= 1


def test_point_spacing_table_2():
    for k, mm in {1: 1.53, 2: 3.07, 4: 6.14, 5: 7.67, 8: 12.27}.items():
        assert Scanner.focus3d_120s(resolution=k).point_spacing(10.0) * 1e3 == pytest.approx(mm, abs=0.006)


def test_cropped_grid_rows():
    s = Scanner.focus3d_120s()
    rows, cols = s.grid_shape
    el_top, step, n, *_ = s.core_grid()
    assert math.degrees(el_top) <= 45.0 + 1e-9 and math.degrees(el_top - (n - 1) * step) >= -45.0 - 1e-9
    assert rows == pytest.approx(90.0 / s.step_deg, abs=1.0)


@pytest.mark.parametrize(
    "kw",
    [
        dict(resolution=3),
        dict(quality=0),
        dict(elevation_range=(-70, 10)),
        dict(elevation_range=(10, 95)),
        dict(elevation_range=(20, 10)),
    ],
)
def test_bad_scanner_parameters(kw):
    with pytest.raises(ts.InputError):
        Scanner.focus3d_120s(**kw)


def test_datasheet_noise_power_law():
    """The noise model reproduces the four datasheet points within 10 %."""
    e = ErrorModel()
    for rho, R, mm in [(0.9, 10, 0.6), (0.1, 10, 1.2), (0.9, 25, 0.95), (0.1, 25, 2.2)]:
        assert e.noise_sigma(rho, 0.0, R) * 1e3 == pytest.approx(mm, rel=0.10)


def plane_scene(distance):
    """A 60 m × 60 m wall at x = distance, facing the origin."""
    v = np.array([[distance, -30, -30], [distance, 30, -30], [distance, 30, 30], [distance, -30, 30]], float)
    return ts.TriangleMesh(v, [[0, 1, 2], [0, 2, 3]], [int(ts.Part.WALL)] * 2)


@pytest.mark.parametrize("distance,reflectance", [(10.0, 0.9), (25.0, 0.1)])
def test_plane_scan_recovers_configured_noise(distance, reflectance):
    errors = ErrorModel(
        range_noise=True,
        range_offset_max=0.0,
        angular_sigma_deg=0.0,
        mixed_pixels=False,
        specular=False,
        multipath=False,
    )
    mats = {p: Material(reflectance) for p in ts.Part}
    scanner = Scanner.focus3d_120s(resolution=16, quality=1, elevation_range=(-20, 20), errors=errors, materials=mats)
    T = level_pose([0.0, 0.0, 0.0], 0.0)
    # Scanner frame z up → world y; its x looks along world x at azimuth 0.
    camp = Campaign([Station("plane", T, T)], scanner)
    (scan,) = camp.simulate(plane_scene(distance), seed=7)
    tr = scan.truth
    front = tr.incidence < math.radians(20)
    measured = np.linalg.norm(scan.points, axis=1)
    expected = np.array([errors.noise_sigma(reflectance, a, r) for a, r in zip(tr.incidence[front], tr.range[front])])
    z = (measured[front] - tr.range[front]) / expected
    n = z.size
    assert n > 20000
    # Normalised errors: unit variance within 4 standard errors (≈ 2 %), zero mean.
    assert abs(z.std() - 1.0) < 4 / math.sqrt(2 * n)
    assert abs(z.mean()) < 4 / math.sqrt(n)
    # And the absolute σ near normal incidence matches the datasheet within 10 %.
    normal = tr.incidence < math.radians(3)
    sd = (measured[normal] - tr.range[normal]).std()
    datasheet = {(10.0, 0.9): 0.6e-3, (25.0, 0.1): 2.2e-3}[(distance, reflectance)]
    assert sd == pytest.approx(datasheet, rel=0.10)


def test_quality_averaging_halves_noise_at_quality_4():
    e = ErrorModel()
    assert e.noise_sigma(0.5, 0.3, 7.0, quality=4) == pytest.approx(e.noise_sigma(0.5, 0.3, 7.0, quality=1) / 2)


@pytest.fixture(scope="module")
def ideal_scans(collector, scene, scene_index):
    scanner = Scanner.focus3d_120s(resolution=16, errors=ErrorModel.ideal())
    camp = Campaign.paper(collector, scanner, seed=2)
    return camp, camp.simulate(scene, index=scene_index, seed=2, stations=[0, 5])


def test_ideal_hits_lie_on_the_mesh(ideal_scans, scene):
    camp, scans = ideal_scans
    for scan in scans:
        tr = scan.truth
        world = apply(tr.T_world_scan, scan.points)
        np.testing.assert_allclose(world, tr.point_world, atol=1e-9)
        tri = scene.triangles[tr.triangle]
        a, b, c = (scene.vertices[tri[:, k]] for k in range(3))
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        assert np.abs(np.einsum("ij,ij->i", tr.point_world - a, n)).max() < 1e-9
        np.testing.assert_allclose(
            np.linalg.norm(tr.point_world - tr.T_world_scan[:3, 3], axis=1), tr.range, rtol=1e-12
        )


def test_grid_cast_agrees_with_bvh(ideal_scans, scene_index, rng):
    """The grid rasteriser and the per-ray BVH walk are independent: they must agree."""
    camp, scans = ideal_scans
    for scan in scans:
        tr = scan.truth
        pick = rng.choice(len(scan), 20000, replace=False)
        o = np.broadcast_to(tr.T_world_scan[:3, 3], (pick.size, 3)).copy()
        d = tr.point_world[pick] - o
        hits = scene_index.cast_rays(o, d)
        assert hits.hit.all()
        np.testing.assert_allclose(hits.t, 1.0, atol=1e-9)


def test_no_rear_face_point_is_hidden_behind_a_rib(ideal_scans, collector):
    """Occlusion: a rear-face point seen from a station must have a clear line of sight past
    every rib plate (independent geometric check), and none lies under a rib's foot."""
    camp, scans = ideal_scans
    for scan in scans:
        tr = scan.truth
        rear = tr.part == ts.Part.REAR
        p = tr.point_world[rear]
        o = tr.T_world_scan[:3, 3]
        inside_z = np.abs(p[:, 2]) < collector.length / 2 - 1e-6
        for lo, hi in collector.rib_planes:
            under = (p[:, 2] > lo + 1e-6) & (p[:, 2] < hi - 1e-6) & inside_z
            assert not under.any()
            for zr in (lo, hi):
                s = (zr - o[2]) / (p[:, 2] - o[2])
                cross = (s > 0) & (s < 1 - 1e-9)
                q = o + s[cross, None] * (p[cross] - o)
                # the plate spans from the rear face back by rib_depth (along -x, approx.)
                x_rear = collector.surface_x(q[:, 1]) - collector.rear_offset
                blocked = (
                    (q[:, 0] < x_rear - 1e-3)
                    & (q[:, 0] > x_rear - collector.rib_depth * 0.9)
                    & (np.abs(q[:, 1]) < collector.aperture / 2 - 0.01)
                )
                assert not blocked.any(), f"{blocked.sum()} rear points seen through rib at z={zr}"
        # The station sees many rear points and parts of several ribs.
        assert rear.sum() > 10000
        assert (tr.part == ts.Part.RIB).sum() > 1000


def test_campaign_geometry(collector):
    camp = Campaign.paper(collector, seed=0)
    assert len(camp) == 12
    origins = np.array([s.origin for s in camp.stations])
    np.testing.assert_allclose(sorted(set(np.round(origins[:, 2], 9))), [-5, -3, -1, 1, 3, 5])
    floor = -collector.vertex_height
    heights = np.round(origins[:, 1] - floor, 9)
    assert sorted(set(heights)) == [1.6, 3.6]
    assert (heights[0::2] == 3.6).all() and (heights[1::2] == 1.6).all()
    x_rear = collector.surface_x(origins[:, 1]) - collector.rear_offset
    np.testing.assert_allclose(x_rear - origins[:, 0], 5.0)
    for s in camp.stations:
        R = s.T_world_scan[:3, :3]
        np.testing.assert_allclose(R @ [0, 0, 1], [0, 1, 0], atol=1e-12)  # upright and level
        dT = np.linalg.inv(s.T_world_scan) @ s.T_world_scan_approx
        assert 1e-4 < np.linalg.norm(dT[:3, 3]) < 0.3
        ang = math.degrees(math.acos(np.clip((np.trace(dT[:3, :3]) - 1) / 2, -1, 1)))
        assert ang < 5.0


_DETERMINISM = """
import hashlib, numpy as np, troughscan as ts
sim = ts.simulate_campaign(scanner=ts.Scanner.focus3d_120s(resolution=32), seed=11, stations=[3])
s = sim.scans[0]
h = hashlib.sha256()
for a in (s.points, s.row, s.col, s.intensity, s.truth.flags, s.truth.point_world):
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def test_same_seed_bit_identical_for_any_thread_count():
    digests = []
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run([sys.executable, "-c", _DETERMINISM], env=env, capture_output=True, text=True, check=True)
        digests.append(out.stdout.strip())
    assert digests[0] == digests[1]


def test_different_seeds_differ():
    a = ts.simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=1, stations=[0]).scans[0]
    b = ts.simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=2, stations=[0]).scans[0]
    assert not np.array_equal(a.points[:1000], b.points[:1000])


def test_paper_material_overlap_sigma_like_table_3():
    """The paper material makes the 12 registered scans of the paper campaign (1/8, quality 4)
    disagree in their overlaps as in Table 3: σ 2.90–3.17 mm per scan.

    Measured the way the product reports Table 3 (:func:`register_scans` residual statistics on
    the collector). Tolerance ±0.2 mm around the paper's range: the sampling error of each σ is
    negligible (10⁵ points), what remains is the model's fidelity. Means within ±0.1 mm, as the
    paper's (−0.099…−0.002 mm): the standard error of each is ~0.01 mm; the per-scan range
    offsets (±0.05 mm) and multipath make the rest.
    """
    c = ts.Collector.paper_prototype()
    sim = ts.simulate_campaign(c, scanner=Scanner.focus3d_120s(resolution=8), seed=1)
    reg = ts.register_scans(sim.scans, reference=1, residual_region=collector_region(c.to_dict()))
    sig = np.array([r.sigma_mm for r in reg.residuals])
    mean = np.array([r.mean_mm for r in reg.residuals])
    assert (sig > 2.90 - 0.2).all() and (sig < 3.17 + 0.2).all(), sig
    assert np.abs(mean).max() < 0.1, mean
    assert 2.9 < reg.uncertainty_mm < 3.4  # the paper: "lower than 3.2 mm"


def test_artifacts_present_and_flagged(scene, scene_index, collector):
    scanner = Scanner.focus3d_120s(resolution=8)
    camp = Campaign.paper(collector, scanner, seed=4)
    (scan,) = camp.simulate(scene, index=scene_index, seed=4, corner_z=collector.rib_z, stations=[2])
    tr = scan.truth
    err = np.linalg.norm(scan.points, axis=1) - tr.range
    mp = tr.flags == ts.ArtifactFlag.MULTIPATH  # multipath alone (not also a mixed pixel)
    assert mp.sum() > 100
    # Multipath: too long by U(0, 20 mm), i.e. 10 mm on average (± 1 mm ≫ the standard error of
    # the mean of thousands of ~3–5 mm noisy points), near the rib planes only.
    clean = (tr.flags == 0) & (tr.part == ts.Part.REAR)
    assert err[mp].mean() - err[clean].mean() == pytest.approx(0.010, abs=0.001)
    zdist = np.min(np.abs(tr.point_world[mp, 2][:, None] - np.asarray(collector.rib_z)[None, :]), axis=1)
    assert zdist.max() < 0.05 + 1e-9
    sp = (tr.flags & ts.ArtifactFlag.SPECULAR) > 0
    assert sp.sum() > 10 and (tr.incidence[sp] < math.radians(2.0)).all()
    mixed = (tr.flags & ts.ArtifactFlag.MIXED_PIXEL) > 0
    assert mixed.sum() > 100
    # Dropouts: nothing beyond the incidence limit or outside the range window.
    assert tr.incidence.max() <= math.radians(85.0) and tr.range.min() >= 0.6


def test_cast_scan_full_field_sees_the_room(scene_index):
    scanner = Scanner.focus3d_120s(resolution=32, elevation_range=None)
    t, tri = cast_scan(scene_index, level_pose([-5.0, 0.4, -1.0], 0.3), scanner)
    assert t.shape == scanner.grid_shape
    assert (tri >= 0).all()  # a closed room: every ray hits, zenith and nadir rows included


def test_a_scan_too_large_for_memory_is_refused(scene, scene_index, collector):
    # Full field at 1/1: 711 M rays, ~90 GiB to simulate: a clear error, not an OOM kill.
    scanner = Scanner.focus3d_120s(resolution=1, elevation_range=None)
    camp = Campaign.paper(collector, scanner)
    with pytest.raises(ResourceError, match=r"--resolution 1: 1 scans of .* need ~\d+\.\d GB"):
        camp.simulate(scene, index=scene_index, stations=[0])
