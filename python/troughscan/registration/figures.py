"""Fig. 5a: the residual histogram of every registered scan with its Gaussian fit."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..io.figures import new_figure, save_png, set_title
from .residuals import RESIDUAL_GATE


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
    save_png(residual_histograms_figure(reg, names), path, dpi=110)


def residual_histograms_figure(reg, names: Sequence[str] | None = None):
    """The matplotlib ``Figure`` of :func:`plot_residual_histograms` (not written)."""
    n = len(reg.residuals)
    cols = 4
    rows = (n + cols - 1) // cols
    fig = new_figure(3.2 * cols, 2.4 * rows, dpi=100)
    axes = fig.subplots(rows, cols, squeeze=False)
    edges = np.linspace(-1e3 * RESIDUAL_GATE, 1e3 * RESIDUAL_GATE, 81)
    labels = scan_labels(names, n)
    for k, ax in enumerate(axes.flat):
        if k >= n:
            ax.set_axis_off()
            continue
        r = reg.residuals[k]
        label = labels[k]
        if r.count:
            counts, _ = np.histogram(r.residuals_mm, bins=edges, density=True)
            ax.stairs(counts, edges, fill=True, color="tab:blue", alpha=0.7)
            x = np.linspace(edges[0], edges[-1], 400)
            ax.plot(
                x,
                np.exp(-0.5 * ((x - r.mean_mm) / r.sigma_mm) ** 2) / (r.sigma_mm * math.sqrt(2 * math.pi)),
                color="tab:red",
                lw=1,
            )
            set_title(
                ax,
                f"{label}{' (ref)' if k == reg.reference else ''}: μ={r.mean_mm:+.3f}, σ={r.sigma_mm:.2f} mm",
                fontsize=8,
            )
        else:
            set_title(ax, f"{label}: no overlap", fontsize=8)
        ax.set_xlabel("residual (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("Residual alignment error of each scan against all others (Gaussian fit in red)", fontsize=9)
    # fixed margins: tight_layout would re-measure every panel's text
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.08, top=1.0 - 0.75 / (2.4 * rows), wspace=0.25, hspace=0.75)
    return fig
