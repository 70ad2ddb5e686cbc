"""Figure PNGs as palette images: same pixel size and layout as matplotlib's RGBA rendering, at most
256 colours, a bounded colour error, a fraction of the bytes."""

import io

import numpy as np
import pytest
from PIL import Image

from troughscan.errors import InputError
from troughscan.inspection.maps import deviation_map
from troughscan.io.figures import PALETTE_COLOURS, figure_png, new_figure, png_palette, save_png, set_title


def _map_figure():
    """A ±20 mm deviation map of a synthetic 12 m × 5.8 m shell (fixed seed): σ 4.6 mm noise on a
    smooth pattern, the paper's Table 5 spread, at the quick demo's density."""
    rng = np.random.default_rng(7)
    n = 400_000
    z, y = rng.uniform(-6, 6, n), rng.uniform(-2.885, 2.885, n)
    dev = rng.normal(0.0, 4.6e-3, n) + 3e-3 * np.sin(z) * np.cos(2 * y)
    return deviation_map(np.column_stack([y * y / 6.84, y, z]), dev, range_mm=20.0, name="synthetic")


def _rgb(path_or_bytes):
    data = path_or_bytes.read_bytes() if hasattr(path_or_bytes, "read_bytes") else path_or_bytes
    with Image.open(io.BytesIO(data)) as im:
        return im.mode, np.asarray(im.convert("RGB")).astype(np.int16), im.getcolors(1 << 24)


def test_palette_png_round_trips_with_a_bounded_colour_error(tmp_path):
    fig = _map_figure()
    full = save_png(fig, tmp_path / "full.png", palette=False)
    pal = save_png(fig, tmp_path / "pal.png")
    mode_full, a, _ = _rgb(full)
    mode_pal, b, colours = _rgb(pal)
    assert mode_full == "RGBA" and mode_pal == "P"
    assert a.shape == b.shape  # same pixel size, same layout
    assert len(colours) <= PALETTE_COLOURS
    err = np.abs(a - b)
    # The rendering holds ~2000 colours (turbo's 256 and their blends at pixel edges, the greys of
    # anti-aliased text); maximum coverage splits the RGB cube into 256 boxes and maps each colour
    # to its box's colour, so the error is bounded by half a box: 11 of 255 measured on this map
    # and the demo's (one turbo step is up to 6), 16 asserted. Mean 1.9 measured, 3 asserted:
    # invisible (below 1.5 % of full scale).
    assert err.max() <= 16, err.max()
    assert err.mean() < 3.0
    # ... at well under half the bytes (measured about a quarter).
    assert pal.stat().st_size < 0.5 * full.stat().st_size


def test_transparent_figure_keeps_its_alpha(tmp_path):
    fig = new_figure(2.0, 1.0, dpi=50)
    fig.patch.set_alpha(0.0)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot([0, 1], [0, 1])
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    with Image.open(io.BytesIO(png_palette(buf.getvalue()))) as im:
        assert im.mode == "P" and im.size == (100, 50)
        alpha = np.asarray(im.convert("RGBA"))[..., 3]
    assert alpha.min() == 0 and alpha.max() == 255


@pytest.mark.parametrize("dpi", [None, 60])
def test_png_from_the_canvas_has_the_pixels_of_savefig_then_palette(tmp_path, dpi):
    """save_png draws on the Agg canvas and quantizes its buffer (no PNG decode): the same pixels as
    matplotlib's savefig PNG put through png_palette, at the figure's dpi or an override (restored)."""
    fig = _map_figure()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **({} if dpi is None else {"dpi": dpi}))
    mode_old, old, _ = _rgb(png_palette(buf.getvalue()))
    mode_new, new, colours = _rgb(save_png(fig, tmp_path / "new.png", dpi))
    assert mode_old == mode_new == "P"
    w, h = fig.get_size_inches() * (dpi or 120)
    assert new.shape == old.shape == (int(h), int(w), 3)  # Agg truncates
    assert np.array_equal(new, old)
    assert 64 < len(colours) <= PALETTE_COLOURS  # a full palette of turbo's steps, not a few greys
    assert fig.dpi == 120
    _, full, _ = _rgb(figure_png(fig, dpi, palette=False))
    assert np.abs(full - new).max() <= 16  # the RGBA rendering the palette quantized


def _two_panels(title):
    fig = new_figure(4.0, 3.0, dpi=60)
    ax, axr = fig.subplots(2, 1, sharex=True)
    for a in (ax, axr):
        a.plot([0, 1, 2], [3, 1, 2])
    fig.colorbar(ax.imshow([[0, 1], [2, 3]], extent=(0, 2, 1, 3)), ax=axr)
    title(ax, "a title over two shared panels")
    title(axr, "and the lower one's")
    return figure_png(fig, palette=False)


def test_title_at_the_top_is_where_matplotlib_places_it():
    """set_title's fixed y = 1 draws every pixel where the automatic title position does (nothing
    above the axes); a title moved by one point would not."""
    auto = _rgb(_two_panels(lambda ax, text: ax.set_title(text)))[1]
    assert np.array_equal(_rgb(_two_panels(set_title))[1], auto)
    assert not np.array_equal(_rgb(_two_panels(lambda ax, text: ax.set_title(text, pad=7.0)))[1], auto)


@pytest.mark.parametrize("colours", [1, 257, 2.5, True])
def test_palette_size_is_checked(colours):
    with pytest.raises(InputError, match="colours"):
        png_palette(b"", colours)
