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

__all__ = ["PALETTE_COLOURS", "new_figure", "png_palette", "save_png", "titled"]

#: Colours of the adaptive palette of a figure PNG (the most an 8-bit PNG palette holds).
PALETTE_COLOURS = 256


def titled(name: str | None, text: str) -> str:
    """A figure title: ``text`` led by the data's ``name`` (``"name: text"``), or ``text`` alone."""
    return f"{name}: {text}" if name else text


def new_figure(width: float, height: float, dpi: int = 120):
    """A matplotlib ``Figure`` of ``width`` × ``height`` inches on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def png_palette(png: bytes, colours: int = PALETTE_COLOURS) -> bytes:
    """``png`` (bytes of any PNG) re-encoded as an indexed PNG with an adaptive palette of at most
    ``colours`` colours (maximum coverage, no dithering: flat areas stay flat and edges sharp; on a
    deviation map it keeps every channel within about 10 of 255 and compresses best). A transparent
    image keeps its alpha channel in the palette (fast octree quantization)."""
    from PIL import Image

    from ..errors import InputError

    if isinstance(colours, bool) or not isinstance(colours, int) or not 2 <= colours <= 256:
        raise InputError("colours", f"expected an integer from 2 to 256, got {colours!r}")
    with Image.open(io.BytesIO(png)) as img:
        img.load()
        rgba = img.convert("RGBA")
    if rgba.getextrema()[3][0] == 255:  # opaque (matplotlib's default white figure)
        q = rgba.convert("RGB").quantize(colors=colours, method=Image.Quantize.MAXCOVERAGE, dither=0)
    else:
        q = rgba.quantize(colors=colours, method=Image.Quantize.FASTOCTREE, dither=0)
    out = io.BytesIO()
    q.save(out, format="PNG", optimize=True)
    return out.getvalue()


def save_png(fig, path, dpi: int | None = None, *, palette: bool = True) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically (complete or absent); returns the path.

    ``palette`` (default): an indexed PNG with an adaptive palette (:func:`png_palette`); same
    pixel size and layout as the RGBA image matplotlib renders. ``dpi``: dots per inch (default the
    figure's)."""
    path = Path(path)
    kwargs = {} if dpi is None else {"dpi": dpi}
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **kwargs)
    data = png_palette(buf.getvalue()) if palette else buf.getvalue()
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return path
