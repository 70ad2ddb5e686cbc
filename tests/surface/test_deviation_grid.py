"""DeviationGrid: the shared surface form (interpolant, geometry, files, bad input)."""

import numpy as np
import pytest

from troughscan import Collector
from troughscan.errors import FileFormatError, InputError
from troughscan.surface import DeviationGrid

C = Collector()


def _cubic(Y, Z):
    """A cubic polynomial d(y, z) (m) and its exact derivatives: the interpolant reproduces it exactly."""
    a = 1e-3
    d = a * (0.3 + 0.2 * Y - 0.1 * Z + Y * Y * Z / 4 + Y * Z * Z / 9 - Y**3 / 7 + Z**3 / 50)
    d_y = a * (0.2 + Y * Z / 2 + Z * Z / 9 - 3 * Y * Y / 7)
    d_z = a * (-0.1 + Y * Y / 4 + 2 * Y * Z / 9 + 3 * Z * Z / 50)
    return d, d_y, d_z


def _grid(fn=_cubic, spacing=0.3):
    return DeviationGrid.from_function(
        fn, focal_length=C.focal_length, aperture=C.aperture, length=C.length, spacing=spacing
    )


def test_interpolant_reproduces_cubics_exactly():
    g = _grid()
    rng = np.random.default_rng(3)
    y = rng.uniform(-C.aperture / 2, C.aperture / 2, 2000)
    z = rng.uniform(-C.length / 2, C.length / 2, 2000)
    for got, want in zip(g.evaluate(y, z), _cubic(y, z)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)
    # At the nodes the interpolant returns the stored values and slopes.
    Y, Z = np.meshgrid(g.y, g.z, indexing="ij")
    for got, want in zip(g.evaluate(Y, Z), (g.deviation, g.slope_y, g.slope_z)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


def test_interpolant_converges_at_fourth_order_on_a_smooth_field():
    def wave(Y, Z):
        k = 2 * np.pi / 1.5
        return (
            1e-3 * np.sin(k * Y) * np.cos(k * Z),
            1e-3 * k * np.cos(k * Y) * np.cos(k * Z),
            -1e-3 * k * np.sin(k * Y) * np.sin(k * Z),
        )

    rng = np.random.default_rng(4)
    y = rng.uniform(-2.8, 2.8, 4000)
    z = rng.uniform(-5.9, 5.9, 4000)
    err = [np.abs(_grid(wave, h).evaluate(y, z)[0] - wave(y, z)[0]).max() for h in (0.1, 0.05)]
    # Hermite bicubic: O(h⁴) in value; halving h divides the error by ≈ 16 (≥ 10 allows the estimated cross term).
    assert err[1] < err[0] / 10
    assert err[1] < 1e-3 * 1e-3  # < 1 µm on a 1 mm, 1.5 m wave at 5 cm nodes


def test_design_grid_is_the_parabola_and_its_normals():
    g = DeviationGrid.design(C)
    S, N = g.points_and_normals()
    np.testing.assert_allclose(S[..., 0], S[..., 1] ** 2 / (4 * C.focal_length), atol=1e-15)
    np.testing.assert_allclose(N, C.surface_normal(S[..., 1]), atol=1e-15)


def test_normals_follow_the_deviation_field():
    g = _grid(spacing=0.05)
    S, N = g.points_and_normals()
    i, j = 40, 100
    # Central differences of the node points (exact to O(h²) of the surface's curvature terms).
    n = np.cross(S[i + 1, j] - S[i - 1, j], S[i, j + 1] - S[i, j - 1])
    np.testing.assert_allclose(N[i, j], n / np.linalg.norm(n), atol=2e-6)


def test_save_load_round_trip(tmp_path):
    g = _grid()
    g.save(tmp_path / "g.npz")
    h = DeviationGrid.load(tmp_path / "g.npz")
    for name in ("y", "z", "deviation", "slope_y", "slope_z"):
        np.testing.assert_array_equal(getattr(h, name), getattr(g, name))
    assert h.focal_length == g.focal_length
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError):
        DeviationGrid.load(tmp_path / "bad.npz")


def test_bad_input_is_refused():
    g = _grid()
    with pytest.raises(InputError, match="strictly increasing"):
        DeviationGrid(g.y[::-1], g.z, g.deviation, g.slope_y, g.slope_z, 1.71)
    with pytest.raises(InputError, match="shape"):
        DeviationGrid(g.y, g.z, g.deviation[:-1], g.slope_y, g.slope_z, 1.71)
    bad = g.deviation.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        DeviationGrid(g.y, g.z, bad, g.slope_y, g.slope_z, 1.71)
    with pytest.raises(InputError, match="outside"):
        g.evaluate(10.0, 0.0)


def test_a_file_that_is_not_an_npz_is_named_as_such(tmp_path):
    from troughscan.surface import SurfaceModel

    bad = tmp_path / "surface_model.npz"
    bad.write_text("not an archive\n")
    for load in (DeviationGrid.load, SurfaceModel.load):
        with pytest.raises(FileFormatError, match="not a zip archive") as err:
            load(bad)
        assert "pickle" not in str(err.value)  # numpy's guess, which invites an unsafe load
