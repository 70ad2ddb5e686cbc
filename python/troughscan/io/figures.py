"""Figures as PNG files: one matplotlib figure factory and one atomic PNG writer for every stage's
figures (registration Fig. 5a, inspection Figs. 10/11, focus Figs. 14/15).

Matplotlib's object API with the Agg canvas is used directly (no pyplot, no global backend), and
matplotlib is imported on the first figure only.
"""

from __future__ import annotations

from pathlib import Path

from ._atomic import atomic_path

__all__ = ["new_figure", "save_png"]


def new_figure(width: float, height: float, dpi: int = 120):
    """A matplotlib ``Figure`` of ``width`` × ``height`` inches on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig, path, dpi: int | None = None) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically (complete or absent); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if dpi is None:
            fig.savefig(tmp, format="png")
        else:
            fig.savefig(tmp, format="png", dpi=dpi)
    return path
