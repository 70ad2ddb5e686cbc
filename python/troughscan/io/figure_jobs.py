"""Figures as jobs: a figure file (or a few) described by a module-level drawing function and its
small inputs (binned grids, histogram counts, curves — never a point cloud), so that it can be
rendered to PNG bytes wherever it runs, in this process or in a worker process
(:mod:`troughscan.io.figure_pool`), and written atomically by the caller.

A job's bytes depend on its inputs only, not on where or alongside what it was rendered.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ._atomic import atomic_path
from .figures import figure_png

__all__ = ["FigureJob", "write_figures", "write_pngs"]


@dataclass(frozen=True)
class FigureJob:
    """``files`` drawn by ``draw(*args, **kwargs)``: a matplotlib ``Figure`` when there is one
    file, else an iterable yielding one figure per file in order (each is rendered before the next
    is asked for, so one figure may be redrawn for the next file). Picklable when ``draw`` is a
    module-level function and ``args``/``kwargs`` are picklable. ``dpi``: dots per inch of the
    PNGs (default each figure's)."""

    #: File names (no folder), one per figure drawn.
    files: tuple[str, ...]
    draw: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    dpi: float | None = None

    def render(self) -> tuple[bytes, ...]:
        """The PNG bytes of each of :attr:`files` (:func:`~troughscan.io.figures.figure_png`)."""
        drawn = self.draw(*self.args, **self.kwargs)
        figures = [drawn] if len(self.files) == 1 and hasattr(drawn, "canvas") else drawn
        pngs = tuple(figure_png(fig, self.dpi) for fig in figures)
        if len(pngs) != len(self.files):
            raise RuntimeError(f"{getattr(self.draw, '__name__', self.draw)} drew {len(pngs)} figures for {self.files}")
        return pngs


def write_pngs(out_dir, files: Iterable[str], pngs: Iterable[bytes]) -> list[Path]:
    """Write each PNG of ``pngs`` to ``out_dir``/its name in ``files`` atomically (complete or
    absent); returns the paths."""
    paths = []
    for name, data in zip(files, pngs, strict=True):
        path = Path(out_dir) / name
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(data)
        paths.append(path)
    return paths


def write_figures(out_dir, jobs: Iterable[FigureJob]) -> list[Path]:
    """Render ``jobs`` here, one after another, and write their files into ``out_dir``; returns
    the paths in the jobs' order."""
    paths = []
    for job in jobs:
        paths += write_pngs(out_dir, job.files, job.render())
    return paths
