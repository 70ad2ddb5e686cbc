"""The quadric-patch planes of a grid target (registration.quadric): on a curved surface the point-to-plane
residuals of points spread over the target's cells average to zero, where the window planes of the coarse
grid are biased ∝ the spacing² (issue 18)."""

import numpy as np
import pytest

from troughscan.errors import InputError
from troughscan.registration.quadric import cell_mean_planes
from troughscan.registration.target import IcpTarget
from troughscan.scanner.instrument import Scanner

#: The surface: a cylinder of radius R (the trough's curvature at its vertex, 1/(2f) for f = 1.71 m) with
#: its axis along z at D from the scanner, its convex side toward it (the rear face seen from behind).
R, D = 3.42, 6.0
#: The scanner's step: the Focus3D at 1/32, the target every 3rd row and column (the tests' campaigns).
STEP = np.radians(Scanner.focus3d_120s(resolution=32).step_deg)
STRIDE = 3
AZ_MAX, EL_MAX = 0.58, 0.3  # rad: incidence on the cylinder from 0 to ≈ 75°


def on_cylinder(el, az):
    """Where the beams (elevation, azimuth; rad) from the origin hit the cylinder's near side (m)."""
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = -2.0 * D * d[:, 0]
    t = (-b - np.sqrt(b * b - 4.0 * a * (D * D - R * R))) / (2.0 * a)
    return d * t[:, None]


def grid_target(normal_window=1):
    rows, cols = int(2 * EL_MAX / STEP), int(2 * AZ_MAX / STEP)
    r, c = np.divmod(np.arange(rows * cols), cols)
    pts = on_cylinder(EL_MAX - r * STEP, -AZ_MAX + c * STEP)
    full = (rows, int(round(2 * np.pi / STEP)))
    return IcpTarget.from_grid(pts, r, c, full, stride=STRIDE, normal_window=normal_window)


def cell_points(n=200_000, seed=0):
    """Points spread uniformly over the target's cells (random beams inside its grid, a cell's margin in)."""
    rng = np.random.default_rng(seed)
    margin = 2 * STRIDE * STEP
    el = rng.uniform(-EL_MAX + margin, EL_MAX - margin, n)
    az = rng.uniform(-AZ_MAX + margin, AZ_MAX - margin, n)
    return on_cylinder(el, az)


def incidence_deg(q):
    """Incidence (°) of the beam to ``q`` on the cylinder."""
    n = q - [D, 0.0, 0.0]
    n[:, 2] = 0.0
    cos = np.abs(np.einsum("ij,ij->i", n, q)) / (np.linalg.norm(n, axis=1) * np.linalg.norm(q, axis=1))
    return np.degrees(np.arccos(cos))


def test_the_planes_hold_the_curved_surface_where_the_window_planes_do_not():
    target = grid_target()
    q = cell_points()
    before, _ = target.plane_residuals(q, max_distance=0.2)
    after, _ = target.with_planes(*cell_mean_planes(target)).plane_residuals(q, max_distance=0.2)
    assert np.isfinite(after).all() and np.isfinite(before).all()
    inc = incidence_deg(q)
    for lo in range(0, 60, 10):
        band = (inc >= lo) & (inc < lo + 10)
        assert band.sum() > 10_000
        b, a = before[band], after[band]
        # The window planes: biased by the curvature, 7/12 κ s² along the grid with s the target's spacing
        # (≈ 40 mm at 3 m): +0.12 mm at normal incidence, growing with it; beyond 40° their windows are
        # one-sided (depth edges of more than 5 cm between rows) and their planes tilted (mm).
        if lo < 40:
            assert 0.1e-3 < b.mean() < 0.3e-3, (lo, b.mean())
        # The quadric's planes: noise-free, the patch is exact to second order; what is left is the
        # cubic terms' share over a cell (≈ κ² s³ ~ 1e-5 m, of either sign cell by cell: the residuals'
        # RMS, 16–85 µm here) averaged over the band's cells, and the sample's own scatter (RMS/√n
        # ≤ 0.5 µm): bound 5 µm, against the window planes' ≥ 120 µm.
        assert abs(a.mean()) < 5e-6, (lo, b.mean(), a.mean())
        assert np.sqrt(np.mean(a**2)) < np.sqrt(np.mean(b**2))


def test_a_flat_target_keeps_its_planes():
    # a plane: the quadric patch is the plane, the offsets of noise-free points zero, the normals the plane's
    rows, cols = 40, 80
    r, c = np.divmod(np.arange(rows * cols), cols)
    el, az = 0.2 - r * STEP, -0.2 + c * STEP
    d = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    pts = d * (4.0 / d[:, 0])[:, None]  # the wall x = 4 m
    t = IcpTarget.from_grid(pts, r, c, (rows, int(round(2 * np.pi / STEP))), stride=STRIDE)
    n, o = cell_mean_planes(t)
    has = np.any(t.normals != 0, axis=1)
    assert np.allclose(n[has], [-1.0, 0.0, 0.0], atol=1e-9) and np.allclose(o, 0.0, atol=1e-12)


def test_with_planes_keeps_the_target_and_checks_its_arrays():
    t = grid_target()
    same = t.with_planes(t.normals, t.offsets)
    q = cell_points(5000)
    assert np.array_equal(same.index, t.index) and same.grid_angles == t.grid_angles
    np.testing.assert_allclose(same.plane_residuals(q, max_distance=0.2)[0], t.plane_residuals(q, max_distance=0.2)[0])
    with pytest.raises(InputError, match="normals"):
        t.with_planes(t.normals[:-1], t.offsets)
    with pytest.raises(InputError, match="offsets"):
        t.with_planes(t.normals, t.offsets[:-1])


def _numpy_planes(target, max_range_jump=0.05):
    """The planes as the package made them before the Rust kernel (numpy, block by block): the reference."""
    from troughscan.registration.quadric import _WINDOW, _patch_operator

    pts = np.asarray(target.native.points())
    nrm, off = (np.array(a, dtype=np.float64) for a in target.native.normals())
    rows, cols = target.grid_shape
    cell = np.full(rows * cols, -1, dtype=np.int64)
    cell[target.row.astype(np.int64) * cols + target.col] = np.arange(len(target))
    i = np.arange(len(target))
    r, c = target.row[i].astype(np.int64), target.col[i].astype(np.int64)
    k = np.full((9, i.size), -1, dtype=np.int64)
    for j, (dr, dc) in enumerate(_WINDOW):
        rr, cc = r + dr, c + dc
        if target.wrap:
            cc %= cols
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        k[j, inside] = cell[rr[inside] * cols + cc[inside]]
    q = pts[np.maximum(k, 0)]
    rng = np.sqrt(np.einsum("jic,jic->ji", q, q))
    rng[k < 0] = np.nan
    step = rng - rng[4]
    q -= pts[i]
    with np.errstate(invalid="ignore"):
        on = (np.abs(step) <= max_range_jump) | (np.abs(step + step[::-1]) <= max_range_jump)
    on &= np.any(nrm[i] != 0.0, axis=1)
    code = (1 << np.arange(9)) @ on.astype(np.int64)
    table, fits = np.zeros((512, 3, 9)), np.zeros(512, dtype=bool)
    for cc_ in np.unique(code):
        rows_ = _patch_operator(int(cc_))
        if rows_ is not False:
            table[cc_], fits[cc_] = rows_, True
    W = table[code]
    d_a, d_b, mean = (sum(W[:, rr_, j, None] * q[j] for j in range(9)) for rr_ in range(3))
    n = np.cross(d_a, d_b)
    norm = np.sqrt(np.einsum("ij,ij->i", n, n))
    good = fits[code] & (norm > 0.0)
    n[good] /= norm[good, None]
    n[np.einsum("ij,ij->i", n, pts[i]) > 0.0] *= -1.0
    nrm[i[good]], off[i[good]] = n[good], np.einsum("ij,ij->i", n[good], mean[good])
    return nrm, off


def _stepped_full_turn_target():
    """A full-turn target (columns wrap) on a cylinder with a step in range (depth edges) and holes."""
    step = 2 * np.pi / 360
    rows, cols = 40, 360
    r, c = np.divmod(np.arange(rows * cols), cols)
    el, az = 0.3 - r * step * 0.5, c * step
    radius = 4.0 + 0.3 * (c % 90 < 30) + 0.002 * np.sin(7 * az)  # steps of 0.3 m: depth edges
    pts = np.column_stack([radius * np.cos(el) * np.cos(az), radius * np.cos(el) * np.sin(az), radius * np.sin(el)])
    keep = np.random.default_rng(5).random(rows * cols) > 0.05  # holes
    return IcpTarget.from_grid(pts[keep], r[keep], c[keep], (rows, cols), stride=1)


@pytest.mark.parametrize("make", [grid_target, _stepped_full_turn_target])
def test_the_kernel_gives_the_numpy_reference_planes(make):
    target = make()
    got_n, got_off = cell_mean_planes(target)
    want_n, want_off = _numpy_planes(target)
    np.testing.assert_allclose(got_n, want_n, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_off, want_off, rtol=0, atol=1e-12)
    moved = np.any(got_n != np.asarray(target.native.normals()[0]), axis=1)
    assert moved.mean() > 0.3  # (most points get a quadric plane: the test compares something)
