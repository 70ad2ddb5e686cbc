"""Figures of the strip parabola fits (paper Figs. 14 and 15), as PNG files written atomically.

Axes follow the paper: y (m) horizontal, x (m) vertical for a strip; z (m) against Δx (mm). Every
default title can start with the measured data's ``name`` (the campaign or its scans), so a
figure taken out of its report still says what it shows.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..io.figure_jobs import FigureJob, write_figures
from ..io.figures import new_figure, save_png, set_title, titled

__all__ = ["delta_x_figure", "focus_figure_jobs", "plot_delta_x", "plot_strip", "save_focus_figures", "strip_figure"]

_MAX_DRAWN = 20000  # points drawn per strip (a 5 cm strip of the full cloud has ~36k)


def _thin(n, rng):
    idx = np.arange(n)
    return idx if n <= _MAX_DRAWN else np.sort(rng.choice(n, _MAX_DRAWN, replace=False))


def plot_strip(fit, path, *, title: str | None = None, name: str | None = None) -> Path:
    """Fig. 14 for one strip: its points, the fitted parabola and the focus, and the residuals.

    Parameters
    ----------
    fit : StripFit
        A row of :func:`~troughscan.focus.strip_focus` (its ``strip_y``, ``strip_x``, ``inlier``).
    path : path-like
        PNG to write.
    title : str, optional
        Figure title; default names the strip's z and fit, led by ``name``.
    name : str, optional
        The measured data's name (campaign, scans).

    Returns
    -------
    Path
        ``path``.
    """
    return save_png(strip_figure(fit, title=title, name=name), path)


def strip_figure(fit, *, title: str | None = None, name: str | None = None):
    """The matplotlib ``Figure`` of :func:`plot_strip` (not written)."""
    title = title or titled(name, f"strip at z = {fit.z_m:g} m ({fit.method} fit)")
    return _StripCanvas().show(fit, title) if fit.ok else _failed_strip_figure(fit, title)


def _strip_axes():
    """The figure of Fig. 14 and its axes (points and fit above, residuals below) with their
    labels, grids and fixed margins."""
    fig = new_figure(8.0, 6.0)
    ax, axr = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": (3, 1)})
    ax.set_ylabel("x (m)")
    ax.grid(alpha=0.3)
    axr.set_xlabel("y (m)")
    axr.set_ylabel("residual (mm)")
    axr.grid(alpha=0.3)
    # fixed margins for the fixed 8 × 6 in layout (tight_layout costs as much as the drawing)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.08, top=0.95, hspace=0.08)
    return fig, ax, axr


def _drawn_points(fit):
    """The strip's points drawn (at most ``_MAX_DRAWN``, the same for every drawing): indices, y, x
    (m) and inlier flags."""
    idx = _thin(fit.strip_y.size, np.random.default_rng(0))
    return idx, fit.strip_y[idx], fit.strip_x[idx], fit.inlier[idx]


def _legend(ax, fit, handles):
    from matplotlib.lines import Line2D

    counts = [
        Line2D([], [], ls="", marker="o", ms=4, color="0.6", label=f"rejected ({fit.outliers_removed})"),
        Line2D([], [], ls="", marker="o", ms=4, color="tab:green", label=f"used ({fit.points_used})"),
    ]
    ax.legend(handles=counts + handles, loc="lower right", fontsize=7)


class _StripCanvas:
    """Fig. 14 of fitted strips, one after another on one figure: the figure, its two axes and
    their ticks are made once (about half the time of drawing a strip's figure afresh); each strip
    sets the points, the parabola and focus, the residuals, the limits, legend and title."""

    def __init__(self):
        self.fig, self.ax, self.axr = _strip_axes()
        ax, axr = self.ax, self.axr
        # in the order a figure drawn afresh adds them (the same pixels)
        (self.rejected,) = ax.plot([], [], ".", ms=1.5, color="0.6")
        (self.used,) = ax.plot([], [], ".", ms=1.5, color="tab:green")
        (self.curve,) = ax.plot([], [], "-", color="tab:red", lw=1.2)
        (self.focus,) = ax.plot([], [], "+", color="tab:red", ms=12, mew=2)
        (self.rejected_r,) = axr.plot([], [], ".", ms=1.5, color="0.6")
        (self.used_r,) = axr.plot([], [], ".", ms=1.5, color="tab:green")
        axr.axhline(0.0, color="tab:red", lw=0.8)

    def show(self, fit, title: str):
        """The figure showing the fitted strip ``fit`` (``fit.ok``) under ``title``."""
        idx, y, x, inl = _drawn_points(fit)
        self.rejected.set_data(y[~inl], x[~inl])
        self.used.set_data(y[inl], x[inl])
        yi, xi = y[inl], x[inl]
        ys = np.linspace(yi.min(), yi.max(), 400)
        what = "reflective surface" if fit.method == "orthogonal" else "fitted parabola"
        self.curve.set_data(ys, (fit.a * ys + fit.b) * ys + fit.c)
        self.curve.set_label(f"{what}: f = {fit.focal_length_mm:.2f} ± {fit.focal_length_sigma_mm:.2f} mm")
        fy, fx = fit.focus_y_mm / 1e3, fit.focus_x_mm / 1e3
        self.focus.set_data([fy], [fx])
        self.focus.set_label(f"focus (y, x) = ({fit.focus_y_mm:.2f}, {fit.focus_x_mm:.2f}) mm")
        margin = 0.15
        self.ax.set_xlim(min(yi.min(), fy) - margin, max(yi.max(), fy) + margin)
        self.ax.set_ylim(min(xi.min(), fx) - margin, max(xi.max(), fx) + margin)
        r = fit.residual[idx] * 1e3
        self.rejected_r.set_data(y[~inl], r[~inl])
        self.used_r.set_data(y[inl], r[inl])
        lim = max(5 * fit.rms_mm, 1.0)
        self.axr.set_ylim(-lim, lim)
        _legend(self.ax, fit, [self.curve, self.focus])
        set_title(self.ax, title)
        return self.fig


def _failed_strip_figure(fit, title: str):
    """Fig. 14 of a strip that could not be fitted: its points and the error."""
    fig, ax, _ = _strip_axes()
    _, y, x, inl = _drawn_points(fit)
    ax.plot(y[~inl], x[~inl], ".", ms=1.5, color="0.6")
    ax.plot(y[inl], x[inl], ".", ms=1.5, color="tab:green")
    ax.text(
        0.5, 0.5, fit.error, transform=ax.transAxes, ha="center", va="center", wrap=True, fontsize=8, color="tab:red"
    )
    _legend(ax, fit, [])
    set_title(ax, title)
    return fig


def plot_delta_x(table, path, *, name: str | None = None) -> Path:
    """Fig. 15: focus Δx (mm) against z (m), with 1σ (and 2σ, thin) error bars.

    Strips that could not be fitted are marked by a grey dashed line at their z.

    Parameters
    ----------
    table : FocusTable
    path : path-like
        PNG to write.
    name : str, optional
        The measured data's name (campaign, scans), leading the title.

    Returns
    -------
    Path
        ``path``.
    """
    return save_png(delta_x_figure(table, name=name), path)


def delta_x_figure(table, *, name: str | None = None):
    """The matplotlib ``Figure`` of :func:`plot_delta_x` (not written)."""
    fig = new_figure(7.0, 4.0)
    ax = fig.subplots()
    ok = [s for s in table if s.ok]
    z = np.array([s.z_m for s in ok])
    dx = np.array([s.delta_x_mm for s in ok])
    sd = np.array([s.delta_x_sigma_mm for s in ok])
    if ok:
        ax.errorbar(z, dx, yerr=2 * sd, fmt="none", ecolor="tab:blue", elinewidth=0.8, capsize=2)
        ax.errorbar(z, dx, yerr=sd, fmt="o-", color="tab:blue", elinewidth=2, capsize=4, label="Δx ± 1σ (thin: 2σ)")
    failed = [s.z_m for s in table if not s.ok]
    for i, zf in enumerate(failed):
        ax.axvline(zf, color="0.6", ls="--", lw=0.8, label="no fit (see the table's error)" if i == 0 else None)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("z (m)")
    ax.set_ylabel("focus Δx (mm)")
    nominal = f"{table.nominal_focal_length * 1e3:g} mm"
    set_title(ax, titled(name, f"focus displacement from the nominal {nominal} ({table.method} fit)"))
    ax.grid(alpha=0.3)
    if ok or failed:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def save_focus_figures(table, out_dir, *, name: str | None = None) -> dict[str, Path]:
    """Write ``focus_strip<i>.png`` (Fig. 14, i = 1 … the paper's strip number) for every strip and
    ``focus_delta_x.png`` (Fig. 15) into ``out_dir``, each title led by ``name`` (the measured
    data's name); return ``{figure: path}``."""
    paths = write_figures(out_dir, focus_figure_jobs(table, name=name))
    return {p.stem.removeprefix("focus_"): p for p in paths}


def focus_figure_jobs(table, *, name: str | None = None) -> list[FigureJob]:
    """The figures of :func:`save_focus_figures` as jobs (:mod:`troughscan.io.figure_jobs`): the
    strips a few to a job (one figure redrawn for each), each strip with the points it draws only,
    then Fig. 15."""
    items = [
        (_drawn_only(fit), titled(name, f"strip{i}: z = {fit.z_m:g} m ({fit.method} fit)"), f"focus_strip{i}.png")
        for i, fit in enumerate(table, 1)
    ]
    jobs = [
        FigureJob(tuple(f for *_, f in group), _draw_strips, ([(fit, t) for fit, t, _ in group],))
        for group in (items[k : k + _STRIPS_PER_JOB] for k in range(0, len(items), _STRIPS_PER_JOB))
    ]
    light = replace(table, strips=[replace(s, **_NO_POINTS) for s in table])
    jobs.append(FigureJob(("focus_delta_x.png",), delta_x_figure, (light,), {"name": name}))
    return jobs


#: Strip figures drawn by one job (a job redraws one figure for each of its strips).
_STRIPS_PER_JOB = 5
_NO_POINTS = {
    "strip_y": np.empty(0),
    "strip_x": np.empty(0),
    "inlier": np.empty(0, dtype=bool),
    "residual": np.empty(0),
}


def _drawn_only(fit):
    """``fit`` holding only the points its figure draws (:func:`_drawn_points`: the same figure)."""
    idx = _thin(fit.strip_y.size, np.random.default_rng(0))
    if idx.size == fit.strip_y.size:
        return fit
    return replace(
        fit, strip_y=fit.strip_y[idx], strip_x=fit.strip_x[idx], inlier=fit.inlier[idx], residual=fit.residual[idx]
    )


def _draw_strips(items):
    """Fig. 14 of each ``(fit, title)`` of ``items`` in turn; the fitted strips on one figure."""
    canvas = None
    for fit, title in items:
        if fit.ok:
            canvas = canvas or _StripCanvas()
            yield canvas.show(fit, title)
        else:
            yield _failed_strip_figure(fit, title)
