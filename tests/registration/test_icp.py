"""ICP and point-pair alignment against known transforms."""

import math

import numpy as np
import pytest

from troughscan import ConvergenceError, IcpTarget, InputError, align_point_pairs, icp
from troughscan.geometry.transforms import apply, invert, make, rotation_about_axis, rotation_angle_deg
from troughscan.registration.icp import DegenerateGeometryWarning

SIGMA = 0.002  # point noise (m)


def room(n, rng, noise=SIGMA):
    """Floor, two walls and a box: a scene that constrains all six degrees of freedom."""
    k = n // 4
    a = rng.uniform(0, 8, (4, k))
    b = rng.uniform(0, 4, (4, k))
    floor = np.column_stack([a[0], b[0] * 2, np.zeros(k)])
    wall1 = np.column_stack([a[1], np.zeros(k), b[1]])
    wall2 = np.column_stack([np.zeros(k), a[2], b[2]])
    box = np.column_stack([3 + b[3] / 4, 3 + np.zeros(k), a[3] / 8])  # face of a box at y = 3
    pts = np.concatenate([floor, wall1, wall2, box])
    return pts + rng.normal(0, noise, pts.shape)


def truth_T():
    R = rotation_about_axis([0.2, 0.3, 1.0], math.radians(1.5))
    return make(R, [0.04, -0.03, 0.02])


def errors(T, T_true, at):
    E = invert(T_true) @ T
    return rotation_angle_deg(E[:3, :3]), float(np.linalg.norm(apply(T, at[None]) - apply(T_true, at[None])))


@pytest.mark.parametrize("method", ["point_to_plane", "point_to_point"])
def test_recovers_known_transform(method):
    rng = np.random.default_rng(0)
    target = room(40000, rng)
    T_true = truth_T()  # T_target_source
    source = apply(invert(T_true), room(40000, rng))
    res = icp(source, target, method=method, max_correspondence_distance=0.2)
    assert res.converged
    rot, trans = errors(res.T_target_source, T_true, target.mean(axis=0))
    # The noise averages over ~1e4 points per plane: σ/√N ≈ 0.02 mm; allow point-to-point its
    # sampling bias (nearest point ≠ corresponding point, a fraction of the 2 cm spacing).
    tol_t, tol_r = (2e-4, 0.005) if method == "point_to_plane" else (2e-3, 0.03)
    assert trans < tol_t and rot < tol_r, (rot, trans)
    assert 0.9 < res.fitness <= 1.0
    expected_rmse = SIGMA * math.sqrt(2) if method == "point_to_plane" else None
    if expected_rmse:
        assert abs(res.inlier_rmse - expected_rmse) < 0.25 * expected_rmse
    assert res.information.shape == (6, 6) and res.constraint_ratio > 1e-3
    np.testing.assert_array_equal(res.transformation, res.T_target_source)


def test_site_coordinates_give_the_same_result():
    rng = np.random.default_rng(1)
    target = room(20000, rng)
    source = apply(invert(truth_T()), room(20000, rng))
    off = np.array([4.5e6, 5.6e6, 320.0])
    S = make(np.eye(3), off)
    a = icp(source, target)
    b = icp(source + off, target + off, init=S @ np.eye(4) @ invert(S))
    T_b_local = invert(S) @ b.T_target_source @ S
    rot, trans = errors(T_b_local, a.T_target_source, target.mean(axis=0))
    assert rot < 1e-7 and trans < 1e-7
    assert abs(a.inlier_rmse - b.inlier_rmse) < 1e-9 and a.num_iterations == b.num_iterations


def test_no_overlap_raises_with_diagnostics():
    rng = np.random.default_rng(2)
    target = room(5000, rng)
    with pytest.raises(ConvergenceError) as ei:
        icp(target + [100.0, 0.0, 0.0], target)
    e = ei.value
    assert e.iterations == 1 and e.fitness == 0.0 and math.isnan(e.inlier_rmse)


def test_plane_is_singular_and_trough_is_weakly_constrained():
    rng = np.random.default_rng(3)
    plane = np.column_stack([rng.uniform(0, 1, (3000, 2)), np.zeros(3000)])
    with pytest.raises(ConvergenceError, match="singular"):
        icp(plane, plane, target_normals=np.tile([0.0, 0.0, 1.0], (3000, 1)))
    # A trough x = y²/4f along z with a sliver of rib: sliding along z is held only by the rib's
    # few points (with a large rib the next-weakest mode, rolling about the axis, shows instead).
    y = rng.uniform(-2.8, 2.8, 40000)
    z = rng.uniform(-6, 6, 40000)
    shell = np.column_stack([y**2 / (4 * 1.71), y, z])
    rib = np.column_stack([rng.uniform(0.0, 0.2, 20), rng.uniform(-2.8, 2.8, 20), np.full(20, 1.0)])
    cloud = np.concatenate([shell, rib])
    with pytest.warns(DegenerateGeometryWarning):
        res = icp(cloud + [0, 0, 0.01], cloud, max_correspondence_distance=0.1, max_iterations=5)
    w = res.weakest_direction
    assert abs(w[5]) > 0.9, w  # translation along z


def test_nan_rows_are_dropped_and_counted():
    rng = np.random.default_rng(4)
    target = room(20000, rng)
    source = apply(invert(truth_T()), room(20000, rng))
    source[::100] = np.nan
    target_nan = target.copy()
    target_nan[:7, 1] = np.inf
    res = icp(source, target_nan)
    assert res.num_dropped == (200, 7)
    assert errors(res.T_target_source, truth_T(), target.mean(axis=0))[1] < 2e-4


def test_prepared_target_and_bad_input():
    rng = np.random.default_rng(5)
    target = IcpTarget(room(5000, rng))
    with pytest.raises(InputError, match="method"):
        icp(target.points, target, method="gicp_plus")
    with pytest.raises(InputError, match="init"):
        icp(target.points, target, init=np.ones((4, 4)))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        icp(np.zeros((5, 2)), target)
    with pytest.raises(InputError, match="max_correspondence_distance"):
        icp(target.points, target, max_correspondence_distance=0)
    with pytest.raises(InputError, match="target_normals"):
        icp(target.points, target.points, target_normals=np.zeros((3, 3)))


@pytest.mark.parametrize("with_scale", [False, True])
def test_align_point_pairs(with_scale):
    rng = np.random.default_rng(6)
    src = rng.uniform(-1, 1, (6, 3)) + [4.5e6, 5.6e6, 300.0]
    T = truth_T()
    s = 1.3 if with_scale else 1.0
    tgt = (src @ T[:3, :3].T) * s + T[:3, 3]
    got = align_point_pairs(src, tgt, with_scale=with_scale)
    np.testing.assert_allclose(apply(got, src), tgt, atol=1e-8)
    np.testing.assert_allclose(got[:3, :3], s * T[:3, :3], atol=1e-12)
    with pytest.raises(InputError, match="3 pairs"):
        align_point_pairs(src[:2], tgt[:2])
    with pytest.raises(InputError, match="collinear"):
        line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
        align_point_pairs(line, line)
    with pytest.raises(InputError, match="shape"):
        align_point_pairs(src, tgt[:5])


@pytest.fixture(scope="module")
def scan_pair():
    from troughscan.scanner.instrument import Scanner
    from troughscan.scanner.simulate import simulate_campaign

    sim = simulate_campaign(scanner=Scanner.focus3d_120s(resolution=32), seed=4, stations=[0, 1])
    tgt, src = sim.scans[1], sim.scans[0]
    init = invert(tgt.T_world_scan) @ src.T_world_scan
    truth = invert(tgt.truth.T_world_scan) @ src.truth.T_world_scan
    return sim, tgt, src, init, truth


def test_grid_association_agrees_with_the_kd_tree(scan_pair):
    """Projective association on the target's scanner grid lands on the KD-tree's pose."""
    sim, tgt, src, init, truth = scan_pair
    target = IcpTarget.from_grid(tgt.points, tgt.row, tgt.col, tgt.grid_shape)
    assert target.has_grid and not IcpTarget(tgt.points[:100]).has_grid
    # the fitted grid angles are the scanner's (Scanner.core_grid convention)
    el_top, d_el, _, az0, d_az, _ = sim.campaign.scanner.core_grid()
    g = target.grid_angles
    assert abs(g[0] - el_top) < 1e-6 and abs(g[1] - d_el) < 1e-8 and abs(g[2] - az0) < 1e-6 and abs(g[3] - d_az) < 1e-8
    at = src.points.mean(axis=0)
    out = {}
    for assoc in ("grid", "kdtree"):
        res = icp(src.points, target, init, max_correspondence_distance=0.2, association=assoc, warn_degenerate=False)
        assert res.converged and res.association == assoc
        out[assoc] = res
    rot_g, tr_g = errors(out["grid"].T_target_source, truth, at)
    rot_k, tr_k = errors(out["kdtree"].T_target_source, truth, at)
    # Tolerance from the noise: the pose's a-posteriori standard deviation (inlier RMSE² ×
    # information⁻¹; rotations as arc length at the lever arm), ~0.15 mm here. The two
    # associations agree far inside it (~2 µm) and are equally close to the truth.
    cov = out["kdtree"].pose_covariance
    lever = out["kdtree"].lever_arm
    sd = math.sqrt(np.trace(cov[3:, 3:]) + lever**2 * np.trace(cov[:3, :3]))
    assert tr_g < 1e-3 and rot_g < 0.01, (rot_g, tr_g)  # the paper's accuracy goal
    _, d = errors(out["grid"].T_target_source, out["kdtree"].T_target_source, at)
    assert d < sd, (d, sd, tr_g, tr_k, rot_g, rot_k)
    assert tr_g < tr_k + sd and rot_g < rot_k + math.degrees(sd / lever)
    assert out["grid"].fitness > 0.5 * out["kdtree"].fitness
    # "auto" takes the grid; a target without one falls back to the KD-tree, "grid" refuses it
    auto = icp(src.points, target, init, max_correspondence_distance=0.2, warn_degenerate=False)
    assert auto.association == "grid"
    np.testing.assert_array_equal(auto.T_target_source, out["grid"].T_target_source)
    plain = IcpTarget(tgt.points, target.normals, target.offsets)
    assert icp(src.points, plain, init, max_correspondence_distance=0.2, warn_degenerate=False).association == "kdtree"
    with pytest.raises(InputError):
        icp(src.points, plain, init, association="grid")
    with pytest.raises(InputError):
        icp(src.points, target, init, association="nearest")


def test_coarse_to_fine_lands_on_the_full_solution(scan_pair):
    _, tgt, src, init, truth = scan_pair
    target = IcpTarget.from_grid(tgt.points, tgt.row, tgt.col, tgt.grid_shape)
    full = icp(src.points, target, init, coarse_stride=1, warn_degenerate=False)
    coarse = icp(src.points, target, init, coarse_stride=8, warn_degenerate=False)
    assert full.converged and coarse.converged
    _, d = errors(coarse.T_target_source, full.T_target_source, src.points.mean(axis=0))
    assert d < 5e-5, d
    # the last system is over all points
    assert coarse.num_correspondences > 0.9 * full.num_correspondences
    with pytest.raises(InputError):
        icp(src.points, target, init, coarse_stride=0)


def test_grid_target_bad_input(scan_pair):
    _, tgt, _, _, _ = scan_pair
    with pytest.raises(InputError):
        IcpTarget(tgt.points, row=tgt.row)  # col and grid_shape missing
    with pytest.raises(InputError):
        IcpTarget.from_grid(tgt.points, tgt.row[:-1], tgt.col, tgt.grid_shape)
    with pytest.raises(InputError):
        IcpTarget.from_grid(tgt.points, tgt.row, tgt.col, (int(tgt.grid_shape[0]) // 2, tgt.grid_shape[1]))
    with pytest.raises(InputError):
        IcpTarget.from_grid(tgt.points, tgt.row, tgt.col, tgt.grid_shape, window=9)


def test_thinned_grid_target_is_the_subset_with_its_grid_normals(scan_pair):
    """``from_grid(stride=k)`` (one Rust pass) equals thinning by hand and building the target
    from the sub-grid: same points, same grid normals and offsets, same ICP result."""
    from troughscan import _core

    _, tgt, src, init, _ = scan_pair
    pts = tgt.points.copy()
    pts[::97] = np.nan  # non-finite points are dropped before thinning
    k = 3
    target = IcpTarget.from_grid(pts, tgt.row, tgt.col, tgt.grid_shape, stride=k, wrap=True)
    keep = np.isfinite(pts).all(axis=1) & (tgt.row % k == 0) & (tgt.col % k == 0)
    idx = np.flatnonzero(keep)
    np.testing.assert_array_equal(target.index, idx)
    np.testing.assert_allclose(target.points, pts[idx], rtol=0, atol=1e-12)  # (stored centred in Rust)
    assert target.num_dropped == int((~np.isfinite(pts).all(axis=1)).sum())
    sr, sc = (tgt.row[idx] // k).astype(np.int32), (tgt.col[idx] // k).astype(np.int32)
    grid = (-(-tgt.grid_shape[0] // k), -(-tgt.grid_shape[1] // k))
    assert target.grid_shape == grid
    np.testing.assert_array_equal(target.row, sr)
    n, _, o = _core.grid_normals(np.ascontiguousarray(pts[idx]), sr, sc, grid, 1, 0.05, True)
    np.testing.assert_allclose(target.normals, np.asarray(n), atol=1e-12)
    np.testing.assert_allclose(target.offsets, np.asarray(o), atol=1e-12)
    by_hand = IcpTarget(pts[idx], np.asarray(n), np.asarray(o), row=sr, col=sc, grid_shape=grid, wrap=True)
    a = icp(src.points, target, init, warn_degenerate=False)
    b = icp(src.points, by_hand, init, warn_degenerate=False)
    np.testing.assert_allclose(a.T_target_source, b.T_target_source, atol=1e-12)
    with pytest.raises(InputError):
        IcpTarget.from_grid(pts, tgt.row, tgt.col, tgt.grid_shape, stride=0)
    with pytest.raises(InputError):
        IcpTarget.from_grid(np.full_like(pts, np.nan), tgt.row, tgt.col, tgt.grid_shape)


def test_gridded_target_kd_tree_and_distances(scan_pair):
    """A gridded target's KD-tree (built when first needed) holds its points; grid and KD-tree
    distances agree where the grid window holds the nearest point."""
    _, tgt, src, init, _ = scan_pair
    target = IcpTarget.from_grid(tgt.points, tgt.row, tgt.col, tgt.grid_shape)
    q = src.points[::50]
    d_grid = target.distances(q, init, 0.05)
    d_kd = target.distances(q, init, 0.05, association="kdtree")
    assert len(target.tree) == len(target)
    ref, _ = target.tree.query(apply(init, q), 1, 0.05)
    np.testing.assert_allclose(d_kd, ref, rtol=0, atol=1e-12)  # (transformed in another frame)
    both = np.isfinite(d_grid) & np.isfinite(d_kd)
    assert both.mean() > 0.3
    # the grid's pick is a target point, so never nearer than the nearest one; mostly the same
    assert np.all(d_grid[both] >= d_kd[both] - 1e-12)
    assert np.mean(np.abs(d_grid[both] - d_kd[both]) < 1e-9) > 0.8
    # KD-tree ICP on the same target: lands on the grid result within the noise (~0.1 mm)
    kd = icp(src.points, target, init, association="kdtree", warn_degenerate=False)
    gr = icp(src.points, target, init, association="grid", warn_degenerate=False)
    _, d = errors(kd.T_target_source, gr.T_target_source, src.points.mean(axis=0))
    assert d < 2e-4, d
    with pytest.raises(InputError):
        target.distances(q, init, -1.0)
    with pytest.raises(InputError):
        target.distances(q, init, 0.05, association="nearest")
