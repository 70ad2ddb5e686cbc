"""Point-array kernels: the parallel transform, box cut and finiteness check agree with numpy."""

import numpy as np
import pytest

from troughscan._validate import finite_rows
from troughscan.geometry.transforms import PARALLEL_APPLY_POINTS, apply, in_box, make, rotation_about_axis


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(5)
    p = rng.normal(size=(PARALLEL_APPLY_POINTS + 1234, 3)) * [4.0, 2.0, 6.0]
    p[7] = [np.nan, 0.0, 1.0]
    p[11] = [0.0, np.inf, 1.0]
    T = make(rotation_about_axis([0.3, -0.4, 1.0], 0.7), [512345.6, 4123456.7, 301.2])
    return p, T


def test_parallel_apply_matches_numpy(cloud):
    p, T = cloud
    ref = p @ T[:3, :3].T + T[:3, 3]
    got = apply(T, p)
    assert got.shape == p.shape and got.dtype == np.float64
    ok = np.isfinite(ref).all(axis=1)
    # same formula, so equal to the last bits of site coordinates (~1e-9 m)
    np.testing.assert_allclose(got[ok], ref[ok], rtol=0, atol=1e-8)
    assert not np.isfinite(got[7]).all() and not np.isfinite(got[11]).all()
    # small inputs and non-finite transforms take numpy's path
    np.testing.assert_array_equal(apply(T, p[:10]), p[:10] @ T[:3, :3].T + T[:3, 3])
    bad = T.copy()
    bad[0, 3] = np.nan
    assert np.isnan(apply(bad, p)[:, 0]).all()


def test_in_box_and_finite_rows(cloud):
    p, T = cloud
    q = p @ T[:3, :3].T + T[:3, 3]
    lo, hi = q[100] - 3.0, q[100] + 3.0
    ref = np.all((q >= lo) & (q <= hi), axis=1)
    got = in_box(T, p, lo, hi)
    assert got.dtype == bool and got.shape == (p.shape[0],)
    np.testing.assert_array_equal(got, ref)
    assert not got[7] and not got[11]
    np.testing.assert_array_equal(finite_rows(p), np.isfinite(p).all(axis=1))
    np.testing.assert_array_equal(finite_rows(p[:20]), np.isfinite(p[:20]).all(axis=1))
