"""The grid target's stride follows the scan's angular step (registration.prepare.auto_target_stride):
its cell stays at the angle the projective association and the normals are made for (every 3rd row and
column of a Focus3D 1/8 scan), so that finer scans keep the association window the approximate poses need."""

import numpy as np
import pytest

from troughscan.errors import InputError
from troughscan.registration.prepare import (
    MIN_TARGET_STRIDE,
    TARGET_CELL_RAD,
    auto_target_stride,
    checked_target_stride,
    grid_step,
    needs_quadric_planes,
)
from troughscan.scanner.instrument import Scanner
from troughscan.scanner.scan import Scan


def grid_scan(resolution: int, rows: int = 60, cols: int = 400, *, noise_rad: float = 0.0, seed: int = 0) -> Scan:
    """A gridded scan of a sphere of radius 5 m around the scanner, stored row by row, at the Focus3D's
    angular step at ``resolution`` (with ``noise_rad`` of angular jitter per point)."""
    step = np.radians(Scanner.focus3d_120s(resolution=resolution).step_deg)
    r, c = np.divmod(np.arange(rows * cols), cols)
    rng = np.random.default_rng(seed)
    az = c * step + noise_rad * rng.normal(size=c.size)
    el = np.radians(30.0) - r * step + noise_rad * rng.normal(size=r.size)
    pts = 5.0 * np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    full = (rows, int(round(2 * np.pi / step)))
    return Scan(pts, row=r.astype(np.int32), col=c.astype(np.int32), grid_shape=full)


@pytest.mark.parametrize("resolution", [32, 16, 8, 4, 2, 1])
def test_the_step_is_read_from_the_points(resolution):
    # the encoders' noise (0.1 of a step, far above the Focus3D's) moves the median by ≪ 1 %
    step = np.radians(Scanner.focus3d_120s(resolution=resolution).step_deg)
    s = grid_scan(resolution, noise_rad=0.1 * step)
    assert grid_step(s) == pytest.approx(step, rel=0.01)


@pytest.mark.parametrize(
    ("resolution", "stride"), [(32, 3), (16, 3), (10, 3), (8, 3), (5, 5), (4, 6), (2, 12), (1, 24)]
)
def test_the_stride_keeps_the_cell_of_the_eighth_resolution(resolution, stride):
    s = grid_scan(resolution)
    assert auto_target_stride(s) == stride
    step = grid_step(s)
    if stride > MIN_TARGET_STRIDE:  # within half a step of the designed cell
        assert abs(stride * step - TARGET_CELL_RAD) <= 0.5 * step + 1e-12


def test_without_a_usable_grid_the_stride_is_the_default():
    s = grid_scan(4)
    shuffled = np.random.default_rng(1).permutation(len(s.points))
    mixed = Scan(s.points[shuffled], row=s.row[shuffled], col=s.col[shuffled], grid_shape=s.grid_shape)
    assert grid_step(mixed) is None and auto_target_stride(mixed) == MIN_TARGET_STRIDE
    bare = Scan(s.points)
    assert grid_step(bare) is None and auto_target_stride(bare) == MIN_TARGET_STRIDE


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "3"])
def test_a_bad_stride_is_refused(bad):
    with pytest.raises(InputError, match="target_stride"):
        checked_target_stride(bad)
    assert checked_target_stride(None) is None and checked_target_stride(6) == 6


@pytest.mark.parametrize(
    ("resolution", "quadric"), [(32, True), (16, True), (8, False), (5, False), (4, False), (2, False)]
)
def test_the_final_pass_takes_the_quadric_planes_only_on_targets_coarser_than_the_design_cell(resolution, quadric):
    # (1/16 and 1/32 keep stride 3: a cell 2× and 4× the design's; 1/5 and finer keep the design's cell)
    s = grid_scan(resolution)
    step = grid_step(s)
    assert needs_quadric_planes(auto_target_stride(s, step), step) is quadric
    assert needs_quadric_planes(1, None)  # the step unknown: the planes that hold at any spacing
