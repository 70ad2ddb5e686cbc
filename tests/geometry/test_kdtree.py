"""KdTree against scipy's cKDTree, on random clouds and on clouds full of equal coordinates."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from troughscan import InputError, KdTree


def _check_same(tree_pts, queries, k, max_distance):
    d, i = KdTree(tree_pts).query(queries, k=k, max_distance=max_distance)
    dr, ir = cKDTree(tree_pts).query(queries, k=k, distance_upper_bound=max_distance)
    ir = np.where(np.isfinite(dr), ir, -1)
    np.testing.assert_allclose(d, dr, rtol=0, atol=1e-12)
    # Ties may be ordered differently; the distances of the chosen indices must agree.
    offsets = tree_pts[np.maximum(i, 0)] - (queries[:, None] if k > 1 else queries)
    chosen = np.where(i >= 0, np.linalg.norm(offsets, axis=-1), np.inf)
    np.testing.assert_allclose(chosen, dr, rtol=0, atol=1e-12)
    assert ((i >= 0) == (ir >= 0)).all()


def test_matches_ckdtree_random():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-5, 5, (20000, 3))
    q = rng.uniform(-6, 6, (3000, 3))
    _check_same(pts, q, 1, np.inf)
    _check_same(pts, q, 8, np.inf)
    _check_same(pts, q, 8, 0.3)


def test_many_equal_coordinates():
    # Scan lines: all points of a line share z; many exact duplicates too.
    rng = np.random.default_rng(1)
    z = np.repeat(np.arange(20) * 0.1, 500)
    x = np.round(rng.uniform(0, 1, z.size), 2)
    pts = np.column_stack([x, np.zeros_like(x), z])
    q = np.column_stack([rng.uniform(0, 1, 500), rng.normal(0, 0.01, 500), rng.uniform(0, 2, 500)])
    _check_same(pts, q, 1, np.inf)
    _check_same(pts, q, 12, 0.05)
    same = np.ones((5000, 3))
    d, i = KdTree(same).query([[1.0, 1.0, 2.0]], k=3)
    assert np.allclose(d, 1.0) and (i >= 0).all()


def test_beyond_max_distance_is_minus_one_and_inf():
    t = KdTree(np.zeros((1, 3)))
    d, i = t.query([[0.0, 0.0, 2.0], [0.0, 0.0, 0.5]], max_distance=1.0)
    assert i.tolist() == [-1, 0] and np.isinf(d[0]) and d[1] == 0.5
    t3 = KdTree([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0], [0.0, 0.0, -7.0]])
    d, i = t3.query([[0.0, 0.0, 0.0]], k=3, max_distance=1.0)
    assert i.tolist() == [[0, -1, -1]] and np.isinf(d[0, 1:]).all()
    # More neighbours than the tree holds cannot exist: refused, not padded.
    with pytest.raises(InputError, match=r"k: must be <= the number of points in the tree \(1\)"):
        t.query([[0.0, 0.0, 0.0]], k=3)
    d, i = t.query([[np.nan, 0.0, 0.0]])
    assert i[0] == -1 and np.isinf(d[0])


def test_site_coordinates():
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 10, (5000, 3))
    q = rng.uniform(0, 10, (500, 3))
    off = np.array([4.5e6, 5.6e6, 350.0])
    d0, i0 = KdTree(pts).query(q)
    d1, i1 = KdTree(pts + off).query(q + off)
    assert (i0 == i1).all()
    # float64 spacing at 5.6e6 m is 1e-9 m: distances agree to that
    np.testing.assert_allclose(d0, d1, atol=5e-9)


def test_bad_input():
    with pytest.raises(InputError, match="points"):
        KdTree(np.zeros((0, 3)))
    with pytest.raises(InputError, match="NaN"):
        KdTree([[0.0, np.nan, 0.0]])
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        KdTree(np.zeros((4, 2)))
    t = KdTree(np.zeros((3, 3)))
    with pytest.raises(InputError, match="k"):
        t.query(np.zeros((1, 3)), k=0)
    with pytest.raises(InputError, match="max_distance"):
        t.query(np.zeros((1, 3)), max_distance=-1)


def test_normals_face_the_viewpoint():
    rng = np.random.default_rng(3)
    # plane through the origin with normal (1, 1, 0)/√2, seen from +x +y
    u = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    w = np.array([0.0, 0.0, 1.0])
    ab = rng.uniform(-1, 1, (4000, 2))
    pts = ab[:, :1] * u + ab[:, 1:] * w
    n, var = KdTree(pts).normals(k=10, viewpoint=[5.0, 5.0, 0.0])
    np.testing.assert_allclose(n, np.tile([1 / np.sqrt(2), 1 / np.sqrt(2), 0.0], (4000, 1)), atol=1e-9)
    assert np.nanmax(var) < 1e-12


def test_a_result_too_large_for_memory_is_a_resource_error_before_any_allocation():
    # 3e5 queries × k = 3e5 neighbours: 1.4 TB of distances and indices, refused up front (the
    # inputs are 7 MB each; nothing of the result is allocated).
    from troughscan.errors import ResourceError

    pts = np.random.default_rng(5).uniform(0, 1, (300_000, 3))
    with pytest.raises(ResourceError, match=r"needs 1440\.00 GB, .* available") as info:
        KdTree(pts).query(pts, k=300_000)
    assert isinstance(info.value, MemoryError)
    assert info.value.needed_bytes == 16 * 300_000**2
