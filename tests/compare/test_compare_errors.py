"""Bad input to the comparison is refused with troughscan's errors: empty clouds, NaN, clouds in
another frame, no overlap, bad options; the Rust kernel's refusals arrive as InputError."""

from __future__ import annotations

import numpy as np
import pytest
from synth import SHORT, rear_cloud

import troughscan as ts
from troughscan import _core
from troughscan.errors import InputError
from troughscan.geometry.transforms import apply, make, rotation_about_axis

FLAT = lambda Y, Z: (np.zeros_like(Y), np.zeros_like(Y), np.zeros_like(Y))  # noqa: E731


@pytest.fixture(scope="module")
def clouds():
    a, _ = rear_cloud(SHORT, FLAT, seed=61, density=3000.0, ribs=False)
    b, _ = rear_cloud(SHORT, FLAT, seed=62, density=3000.0, ribs=False)
    return a, b


def test_empty_and_nan(clouds):
    a, b = clouds
    with pytest.raises(InputError, match="empty"):
        ts.compare(np.zeros((0, 3)), b, SHORT)
    bad = b.copy()
    bad[7, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        ts.compare(a, bad, SHORT)


def test_mismatched_frames_and_no_overlap(clouds):
    a, b = clouds
    # B 3 cm off the surface (e.g. the unaligned cloud): not in the design's frame.
    with pytest.raises(InputError, match="off the design surface"):
        ts.compare(a, b + [0.03, 0.0, 0.0], SHORT, depth=0.05)
    # B still in a scanner-like frame (turned 90° about x, moved): nothing of it near the design.
    T = make(rotation_about_axis([1.0, 0.0, 0.0], np.pi / 2), [5.0, 0.0, 3.0])
    with pytest.raises(InputError, match="no overlap"):
        ts.compare(a, apply(T, b), SHORT)
    # Two halves of the trough that do not meet.
    with pytest.raises(InputError, match="no overlap"):
        ts.compare(a[a[:, 2] < -0.5], b[b[:, 2] > 0.5], SHORT)


def test_bad_options(clouds):
    a, b = clouds
    for kw in ({"radius": -0.05}, {"depth": 0.0}, {"statistic": "mode"}, {"min_points": 1}, {"spacing": 0}):
        with pytest.raises(InputError):
            ts.compare(a, b, SHORT, **kw)
    with pytest.raises(InputError, match="reference"):
        ts.compare(a, b, reference="prototype")
    with pytest.raises(InputError, match="uncertainty"):
        ts.compare(a, b, SHORT, uncertainty_a=3.2)
    with pytest.raises(InputError, match="margin"):
        ts.compare(a, b, SHORT, margin=3.0)


def test_kernel_refuses_rather_than_panics():
    pts = np.zeros((10, 3))
    core = np.zeros((2, 3))
    with pytest.raises(InputError, match="unit"):
        _core.compare_cylinders(pts, core, np.array([[2.0, 0, 0], [1.0, 0, 0]]), 0.05, 0.05)
    with pytest.raises(InputError, match="normals"):
        _core.compare_cylinders(pts, core, np.array([[1.0, 0, 0]]), 0.05, 0.05)
    with pytest.raises(InputError, match="radius"):
        _core.compare_cylinders(pts, core, np.array([[1.0, 0, 0]] * 2), np.inf, 0.05)
    with pytest.raises(InputError, match="NaN"):
        _core.compare_cylinders(np.full((3, 3), np.nan), core, np.array([[1.0, 0, 0]] * 2), 0.05, 0.05)


def test_partial_rescan_is_compared_where_both_are(clouds):
    """A re-scan of half the module: changes exist only where both clouds reach (core points whose
    cylinder lies inside B's half, z ≥ radius), none refused."""
    a, b = clouds
    res = ts.compare(a, b[b[:, 2] > 0.0], SHORT, min_points=5)
    _, z = res.grid.foot()
    assert not res.valid[z < -0.05].any()
    assert res.valid[z > 0.05].mean() > 0.95
