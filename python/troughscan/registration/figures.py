"""Fig. 5a: the residual histogram of every registered scan with its Gaussian fit."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..io.figure_jobs import FigureJob, write_pngs
from ..io.figures import new_figure, set_title
from .residuals import RESIDUAL_GATE

#: The figure's file in a registration folder.
FILE = "residual_histograms.png"
#: Bin edges of the histograms (mm): 80 bins over the residual gate.
_EDGES = np.linspace(-1e3 * RESIDUAL_GATE, 1e3 * RESIDUAL_GATE, 81)
#: The residual axis' ticks (mm): the gate, its half and zero.
_TICKS = np.linspace(-1e3 * RESIDUAL_GATE, 1e3 * RESIDUAL_GATE, 5)


def scan_labels(names: Sequence[str] | None, n: int) -> list[str]:
    """The title of each of ``n`` scans' panels: its name (a station's name, a file's stem), with
    the scan's number (from 1, as in the paper's Table 3) when the name does not tell the scans
    apart (the scans of one E57 file share its stem); ``scan k`` when there are no names."""
    if names is None:
        return [f"scan {k + 1}" for k in range(n)]
    from ..errors import InputError

    names = [str(v) for v in names]
    if len(names) != n:
        raise InputError("names", f"expected {n} scan names, got {len(names)}")
    counts = {v: names.count(v) for v in names}
    return [v if v and counts[v] == 1 else f"{v or 'scan'} #{k + 1}" for k, v in enumerate(names)]


def plot_residual_histograms(reg, path, names: Sequence[str] | None = None) -> None:
    """Fig. 5a: the residual histogram of every scan of the :class:`Registration` ``reg`` with its
    Gaussian fit, written atomically as PNG (residuals in mm, the gate's span). Each panel's title
    names its scan (:func:`scan_labels` of ``names``, the scans' names in scan order)."""
    path = Path(path)
    job = residual_histograms_job(reg, names, file=path.name)
    write_pngs(path.parent, job.files, job.render())


def residual_histograms_job(reg, names: Sequence[str] | None = None, *, file: str = FILE) -> FigureJob:
    """The :class:`~troughscan.io.figure_jobs.FigureJob` of :func:`plot_residual_histograms`
    (the histograms binned here: the job holds 80 counts a scan, not the residuals)."""
    return FigureJob((file,), _draw_residual_histograms, (_panels(reg, names),), dpi=110)


def residual_histograms_figure(reg, names: Sequence[str] | None = None):
    """The matplotlib ``Figure`` of :func:`plot_residual_histograms` (not written)."""
    return _draw_residual_histograms(_panels(reg, names))


def _panels(reg, names) -> list[tuple]:
    """Each scan's panel: ``(title, density per bin or None without overlap, mean, σ)`` (mm)."""
    labels = scan_labels(names, len(reg.residuals))
    panels = []
    for k, r in enumerate(reg.residuals):
        if r.count:
            counts, _ = np.histogram(r.residuals_mm, bins=_EDGES, density=True)
            ref = " (ref)" if k == reg.reference else ""
            title = f"{labels[k]}{ref}: μ={r.mean_mm:+.3f}, σ={r.sigma_mm:.2f} mm"
            panels.append((title, counts, float(r.mean_mm), float(r.sigma_mm)))
        else:
            panels.append((f"{labels[k]}: no overlap", None, math.nan, math.nan))
    return panels


def _density_locator():
    """At most four density ticks a panel (matplotlib's default makes about eight)."""
    from matplotlib.ticker import MaxNLocator

    return MaxNLocator(4)


def _draw_residual_histograms(panels: list[tuple]):
    """The figure of the scans' ``panels`` (:func:`_panels`), four a row."""
    n = len(panels)
    cols = 4
    rows = (n + cols - 1) // cols
    fig = new_figure(3.2 * cols, 2.4 * rows, dpi=100)
    axes = fig.subplots(rows, cols, squeeze=False)
    edges = _EDGES
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_axis_off()
            continue
        title, counts, mean, sigma = panels[k]
        if counts is not None:
            ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.7)
            x = np.linspace(edges[0], edges[-1], 400)
            ax.plot(
                x,
                np.exp(-0.5 * ((x - mean) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi)),
                color="tab:red",
                lw=1,
            )
        set_title(ax, title, fontsize=8)
        ax.set_xlabel("residual (mm)", fontsize=7)
        ax.set_xticks(_TICKS)  # fixed ticks: neither located nor formatted at each draw
        ax.yaxis.set_major_locator(_density_locator())
        ax.tick_params(labelsize=6)
    fig.suptitle("Residual alignment error of each scan against all others (Gaussian fit in red)", fontsize=9)
    # fixed margins: tight_layout would re-measure every panel's text
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.08, top=1.0 - 0.75 / (2.4 * rows), wspace=0.25, hspace=0.75)
    return fig
