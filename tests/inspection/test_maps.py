"""The inspection figures (paper Figs. 10, 11): pixel means of the binned deviations, the histogram's
counts, and the files of save_deviation_maps drawn as the public figure functions draw them."""

import io
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from troughscan.inspection.maps import (
    HISTOGRAM_BINS,
    _pixels,
    deviation_histogram,
    deviation_map,
    exceedance_map,
    save_deviation_maps,
)
from troughscan.io.figures import figure_png


def _shell(n=60_000, seed=3):
    """Points on a 12 m × 5.8 m shell (reference frame) with 5 mm noise on a smooth pattern, a few
    points beyond ±20 mm, and 10 % not analysed (some of those NaN)."""
    rng = np.random.default_rng(seed)
    z, y = rng.uniform(-6, 6, n), rng.uniform(-2.9, 2.9, n)
    dev = rng.normal(0.0, 5e-3, n) + 4e-3 * np.sin(z) * np.cos(2 * y)
    dev[:50] = 0.03
    analyzed = rng.random(n) > 0.1
    analyzed[:50] = True
    dev[~analyzed & (rng.random(n) < 0.5)] = np.nan
    return np.column_stack([y * y / 6.84, y, z]), dev, analyzed


def _rgb(png: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(png)) as im:
        return np.asarray(im.convert("RGB"))


def test_pixel_means_are_the_means_of_each_pixels_points():
    P, dev, analyzed = _shell(5_000)
    px = _pixels(P, dev, analyzed, 0.5)
    img = px.mean_mm()
    use = analyzed & np.isfinite(dev)
    z0, y0 = px.extent[0], px.extent[2]
    assert px.points == use.sum() and img.shape == px.shape
    for iy, iz in [(0, 0), (3, 7), (px.shape[0] - 1, px.shape[1] - 1)]:
        inside = use & (np.floor((P[:, 2] - z0) / 0.5) == iz) & (np.floor((P[:, 1] - y0) / 0.5) == iy)
        assert inside.sum() > 3
        assert img[iy, iz] == pytest.approx(1e3 * dev[inside].mean(), rel=1e-12)


def test_histogram_draws_the_counts_of_np_histogram():
    P, dev, analyzed = _shell()
    fig = deviation_histogram(dev, analyzed, range_mm=20.0)
    (ax,) = fig.axes
    (steps,) = ax.patches  # one outline, not a patch per bin
    values, edges, _ = steps.get_data()
    d = 1e3 * dev[analyzed & np.isfinite(dev)]
    counts, expected = np.histogram(d, bins=np.linspace(-20.0, 20.0, HISTOGRAM_BINS + 1))
    assert np.array_equal(edges, expected)
    outside = int(np.sum(np.abs(d) > 20.0))
    assert np.array_equal(values, counts) and counts.sum() == d.size - outside and outside >= 50
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("Gaussian μ = ") and labels[-1] == "deviations"  # as the bar chart's legend
    assert labels[1] == f"{outside:,} points beyond ±20 mm not drawn"


def test_saved_maps_are_the_public_figures(tmp_path):
    """save_deviation_maps bins the points once for all four figures: each file has the pixels of
    the figure function called on the points alone."""
    P, dev, analyzed = _shell()
    result = SimpleNamespace(deviation=dev, analyzed=analyzed)  # what it reads of an InspectionResult
    paths = save_deviation_maps(tmp_path, P, result, uncertainty_mm=3.0, name="shell")
    assert [p.name for p in paths] == [
        "deviation_map_20mm.png",
        "deviation_map_10mm.png",
        "deviation_histogram.png",
        "deviation_3sigma.png",
    ]
    alone = [
        deviation_map(P, dev, analyzed, range_mm=20.0, name="shell"),
        deviation_map(P, dev, analyzed, range_mm=10.0, name="shell"),
        deviation_histogram(dev, analyzed, range_mm=20.0, name="shell"),
        exceedance_map(P, dev, analyzed, uncertainty_mm=3.0, name="shell"),
    ]
    for path, fig in zip(paths, alone, strict=True):
        assert np.array_equal(_rgb(path.read_bytes()), _rgb(figure_png(fig))), path.name
    assert not np.array_equal(_rgb(paths[0].read_bytes()), _rgb(paths[1].read_bytes()))
