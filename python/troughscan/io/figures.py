"""Figures as PNG files: one matplotlib figure factory and one atomic PNG writer for every stage's
figures (registration Fig. 5a, inspection Figs. 10/11, focus Figs. 14/15).

Matplotlib's object API with the Agg canvas is used directly (no pyplot, no global backend), and
matplotlib is imported on the first figure only.

The PNGs are palette images (8-bit indexed, an adaptive palette of at most 256 colours by
maximum coverage, no dithering): same pixels and layout, every pixel edge sharp, at a quarter to a
fifth of the bytes of the RGBA file (the reports embed every figure; the demo's report was 99.8 %
PNG). The price is a colour error of at most about 11 of 255 per channel: near colours merge, so a
deviation map keeps about 50 of its colour map's 256 steps (0.4 mm at ±10 mm, 0.8 mm at ±20 mm, far
below the ~3 mm point noise) and its colour bar shows those steps. ``palette=False`` writes the
full RGBA image.
"""

from __future__ import annotations

import io
from pathlib import Path

from ._atomic import atomic_path

__all__ = [
    "PALETTE_COLOURS",
    "PNG_COMPRESS_LEVEL",
    "figure_png",
    "new_figure",
    "png_palette",
    "save_png",
    "set_title",
    "titled",
]

#: Colours of the adaptive palette of a figure PNG (the most an 8-bit PNG palette holds).
PALETTE_COLOURS = 256
#: zlib level of the PNG encoder. On the quick demo's 49 palette figures level 6 encodes in 0.9 s
#: to 1.98 MB, level 9 (Pillow's ``optimize=True``) in 4.8 s to 1.82 MB: 5× the time for 8 % of
#: the bytes.
PNG_COMPRESS_LEVEL = 6


def titled(name: str | None, text: str) -> str:
    """A figure title: ``text`` led by the data's ``name`` (``"name: text"``), or ``text`` alone."""
    return f"{name}: {text}" if name else text


def set_title(ax, text: str, **kwargs):
    """``ax.set_title(text, **kwargs)`` placed at the top of the axes (``y=1``, the title pad above):
    where matplotlib's automatic title position puts it when nothing is drawn above the axes (no
    top tick labels or x label, as in every figure here), without re-measuring the ticks of the
    axes and their siblings at each draw (a third of a strip figure's drawing time)."""
    return ax.set_title(text, y=1.0, **kwargs)


def new_figure(width: float, height: float, dpi: int = 120):
    """A matplotlib ``Figure`` of ``width`` × ``height`` inches on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def png_palette(png: bytes, colours: int = PALETTE_COLOURS) -> bytes:
    """``png`` (bytes of any PNG) re-encoded as an indexed PNG with an adaptive palette of at most
    ``colours`` colours (:func:`_palette_image`)."""
    from PIL import Image

    _check_colours(colours)
    with Image.open(io.BytesIO(png)) as img:
        img.load()
        rgba = img.convert("RGBA")
    return _encode(_palette_image(rgba, colours))


def figure_png(fig, dpi: float | None = None, *, palette: bool = True) -> bytes:
    """The bytes of ``fig`` as PNG: drawn on its Agg canvas and encoded from the canvas' RGBA buffer
    (one encode, no decode; the pixels of ``fig.savefig(format="png")``).

    ``palette`` (default): an indexed PNG with an adaptive palette (:func:`_palette_image`); else
    the RGBA image. ``dpi``: dots per inch for this rendering (default the figure's)."""
    from PIL import Image

    rgba = Image.fromarray(_render_rgba(fig, dpi))  # (h, w, 4) uint8: RGBA
    return _encode(_palette_image(rgba, PALETTE_COLOURS) if palette else rgba)


def save_png(fig, path, dpi: float | None = None, *, palette: bool = True) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically (complete or absent); returns the path.

    The bytes are :func:`figure_png`'s: ``palette`` (default) an indexed PNG with an adaptive
    palette, same pixel size and layout as the RGBA image matplotlib renders. ``dpi``: dots per inch (default the
    figure's)."""
    path = Path(path)
    data = figure_png(fig, dpi, palette=palette)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return path


def _render_rgba(fig, dpi: float | None):
    """``fig`` drawn on its Agg canvas at ``dpi`` (default the figure's): an ``(h, w, 4)`` uint8 copy
    of the canvas' buffer (the figure's dpi is restored)."""
    import numpy as np

    old = fig.dpi
    try:
        if dpi is not None:
            fig.dpi = dpi
        fig.canvas.draw()
        return np.array(fig.canvas.buffer_rgba(), copy=True)
    finally:
        fig.dpi = old


def _check_colours(colours) -> None:
    from ..errors import InputError

    if isinstance(colours, bool) or not isinstance(colours, int) or not 2 <= colours <= 256:
        raise InputError("colours", f"expected an integer from 2 to 256, got {colours!r}")


def _palette_image(rgba, colours: int):
    """The PIL ``RGBA`` image ``rgba`` as a ``P`` image with an adaptive palette of at most
    ``colours`` colours (maximum coverage, no dithering: flat areas stay flat and edges sharp; on a
    deviation map it keeps every channel within about 10 of 255 and compresses best). A transparent
    image keeps its alpha channel in the palette (fast octree quantization)."""
    from PIL import Image

    if rgba.getextrema()[3][0] == 255:  # opaque (matplotlib's default white figure)
        return rgba.convert("RGB").quantize(colors=colours, method=Image.Quantize.MAXCOVERAGE, dither=0)
    return rgba.quantize(colors=colours, method=Image.Quantize.FASTOCTREE, dither=0)


def _encode(img) -> bytes:
    """``img`` (PIL) as PNG bytes at zlib level :data:`PNG_COMPRESS_LEVEL`."""
    out = io.BytesIO()
    img.save(out, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return out.getvalue()
