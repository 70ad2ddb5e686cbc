"""The registration stage's public paths and the methods that replaced reach-ins to the native layer."""

import warnings

import numpy as np
import pytest

import troughscan as ts
from troughscan.collector.model import Collector
from troughscan.geometry.transforms import make, rotation_about_axis
from troughscan.registration.merge import collector_region


def plane_scene(n, seed):
    """Three noisy orthogonal planes (floor and two walls): every pose direction constrained."""
    rng = np.random.default_rng(seed)
    k = n // 3
    a, b = rng.uniform(0, 4, (2, 3, k))
    pts = np.concatenate(
        [
            np.column_stack([a[0], b[0], np.zeros(k)]),
            np.column_stack([a[1], np.zeros(k), b[1]]),
            np.column_stack([np.zeros(k), a[2], b[2]]),
        ]
    )
    return pts + rng.normal(0, 0.001, pts.shape)


def test_collector_region_takes_a_collector_or_its_dict():
    c = Collector.paper_prototype()
    lo, hi = collector_region(c)
    lo_d, hi_d = collector_region(c.to_dict())
    assert np.array_equal(lo, lo_d) and np.array_equal(hi, hi_d)
    assert lo[2] == pytest.approx(-0.5 * c.length - 0.1) and hi[2] == pytest.approx(0.5 * c.length + 0.1)


def test_one_merge_scans_on_every_documented_path():
    from troughscan.io import concatenate_scans
    from troughscan.registration.register import merge_scans as old_path

    assert ts.registration.merge_scans is old_path
    with pytest.warns(DeprecationWarning, match="concatenate_scans"):
        from troughscan.io import merge_scans as io_old_name
    assert io_old_name is concatenate_scans


def test_icp_result_iterations_and_its_old_name():
    tgt = plane_scene(6000, 0)
    T = make(rotation_about_axis([0, 0, 1], 0.01), [0.02, -0.01, 0.01])
    src = (tgt[::2] - T[:3, 3]) @ T[:3, :3]  # the target seen through T⁻¹
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = ts.icp(src, tgt, max_correspondence_distance=0.1)
    assert res.converged and 1 <= res.iterations <= 100
    assert res.num_iterations == res.iterations
    with pytest.raises(AttributeError):
        res.num_iterations = 3


def test_target_plane_residuals_and_normal_equations_match_the_native_layer():
    pts = plane_scene(6000, 1)
    target = ts.IcpTarget(pts)
    q = np.ascontiguousarray(pts[::5] + [0.0, 0.0, 0.003])
    M = np.eye(4)
    r, d = target.plane_residuals(q, M, 0.1, association="kdtree")
    r_native, _, d_native = target.native.residuals(q, M, "point_to_plane", 0.1)
    assert np.array_equal(r, r_native, equal_nan=True) and np.array_equal(d, d_native)
    H, g, count = target.normal_equations(q, M, 0.1, kernel="l2")
    native = target.native.normal_equations(q, M, "point_to_plane", 0.1, "l2", None, "kdtree")
    assert count == native.count > 0.9 * q.shape[0]
    assert np.array_equal(H, native.h) and np.array_equal(g, native.g) and H.shape == (6, 6)
