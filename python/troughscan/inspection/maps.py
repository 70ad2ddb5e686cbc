"""Figures of an inspection (paper Figs. 10, 11, 16, 17): false-colour maps of the signed deviations,
their histogram with a Gaussian fit, and where they exceed 3σ of the measurement uncertainty.

The maps are *unrolled on the (z, y) plane and seen from behind* the collector, as the paper shows
them: a viewer at the scanners (x < 0) looking toward the focus (+x) with y up has z increasing to
the right. Points are binned into square pixels (default: about four points each, 1–10 cm) and each
pixel shows the mean deviation of its points (mm), clipped to the display range (the statistics are
not clipped); rib planes are marked. Every title can start with the measured data's ``name`` (the
campaign or its scans, e.g. ``"site.e57, scans 1–12"``), so a figure taken out of its report still
says what it shows. Matplotlib's object API with the Agg canvas, PNG files written atomically.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validate import points_array, positive
from ..defaults import MEASUREMENT_SIGMA_MM
from ..errors import InputError
from ..io.figure_jobs import FigureJob, write_figures
from ..io.figures import new_figure, set_title, titled

__all__ = ["deviation_histogram", "deviation_map", "deviation_map_jobs", "exceedance_map", "save_deviation_maps"]

#: The paper's display ranges (mm): Figs. 10/16 and 11/17.
PAPER_RANGES_MM = (20.0, 10.0)
#: Bins of the deviation histogram over its range.
HISTOGRAM_BINS = 200
#: Multiple of the measurement uncertainty beyond which a deviation is a deformation (§3.2.1).
EXCEEDANCE_K = 3.0


def _default_rib_z():
    from ..collector.model import Collector

    return Collector.paper_prototype().rib_z


def _inputs(points_reference, deviation_m, analyzed):
    """The (z, y) of the analysed points (m) and their deviations (mm)."""
    P = points_array(points_reference, "points_reference")
    d = np.asarray(deviation_m, dtype=np.float64)
    if d.shape != (P.shape[0],):
        raise InputError("deviation_m", f"expected shape ({P.shape[0]},), got {d.shape}")
    a = np.isfinite(d) if analyzed is None else np.asarray(analyzed, dtype=bool)
    if a.shape != d.shape:
        raise InputError("analyzed", f"expected shape {d.shape}, got {a.shape}")
    a = a & np.isfinite(d)
    if not a.any():
        raise InputError("analyzed", "no analysed point to draw")
    return P[a, 2], P[a, 1], d[a] * 1e3


@dataclass(frozen=True)
class _Pixels:
    """The analysed points binned into the square pixels of a map on the (z, y) plane (once for all
    of an inspection's maps)."""

    #: Deviation of each analysed point (mm).
    d_mm: np.ndarray
    #: Flat pixel index (row y, column z) of each analysed point.
    index: np.ndarray
    #: ``(ny, nz)`` pixels.
    shape: tuple[int, int]
    #: ``(z0, z1, y0, y1)`` of the image (m).
    extent: tuple[float, float, float, float]
    #: Pixel size (m).
    pixel: float

    @property
    def points(self) -> int:
        return self.d_mm.size

    def mean_mm(self) -> np.ndarray:
        """``(ny, nz)`` mean deviation of each pixel's points (mm; NaN where none)."""
        m = self.shape[0] * self.shape[1]
        n = np.bincount(self.index, minlength=m)
        s = np.bincount(self.index, weights=self.d_mm, minlength=m)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, s / n, np.nan).reshape(self.shape)

    def frame(self) -> dict:
        """What a map of these pixels needs besides its image: ``extent`` (m), figure ``size``
        (in), ``points`` and ``pixel`` (m)."""
        return {"extent": self.extent, "size": self.figure_size(), "points": self.points, "pixel": self.pixel}

    def figure_size(self) -> tuple[float, float]:
        """Width and height (in) of a map of this extent: 10 in (×1.2) along its longer side."""
        w = self.extent[1] - self.extent[0]
        h = self.extent[3] - self.extent[2]
        return min(16.0, 2.0 + 10.0 * w / max(w, h) * 1.2), 1.6 + 10.0 * h / max(w, h) * 1.2 * 0.9


def _pixels(points_reference, deviation_m, analyzed, pixel) -> _Pixels:
    """The analysed points binned into pixels of ``pixel`` m (None: about four points per pixel,
    1 cm to 10 cm)."""
    z, y, d = _inputs(points_reference, deviation_m, analyzed)
    if pixel is not None:
        pixel = positive(pixel, "pixel")
    else:
        area = np.ptp(z) * np.ptp(y)
        pixel = float(np.clip(np.sqrt(4.0 * area / max(z.size, 1)), 0.01, 0.10))
    z0, y0 = np.floor(z.min() / pixel) * pixel, np.floor(y.min() / pixel) * pixel
    nz = int(np.floor((z.max() - z0) / pixel)) + 1
    ny = int(np.floor((y.max() - y0) / pixel)) + 1
    iz = np.minimum(((z - z0) / pixel).astype(np.int64), nz - 1)
    iy = np.minimum(((y - y0) / pixel).astype(np.int64), ny - 1)
    return _Pixels(d, iy * nz + iz, (ny, nz), (z0, z0 + nz * pixel, y0, y0 + ny * pixel), pixel)


def _mark_ribs(ax, rib_z, extent):
    for k, z in enumerate(rib_z if rib_z is not None else ()):
        if extent[0] - 0.05 <= z <= extent[1] + 0.05:
            ax.axvline(z, color="black", lw=0.6, ls="--", alpha=0.6, label="rib" if k == 0 else None)


def deviation_map(
    points_reference,
    deviation_m,
    analyzed=None,
    *,
    range_mm: float = 20.0,
    rib_z=None,
    pixel: float | None = None,
    title: str | None = None,
    name: str | None = None,
):
    """False-colour map of the deviations on the (z, y) plane seen from behind.

    Parameters
    ----------
    points_reference : (N, 3) float64
        Points in the reference (collector) frame (m), i.e. aligned by ``T_reference_cloud``.
    deviation_m : (N,) float64
        Signed deviation of each point (m).
    analyzed : (N,) bool, optional
        Points to draw (default: finite deviations).
    range_mm : float
        Colour range ``[−range_mm, +range_mm]`` (mm); pixels beyond take the end colours.
    rib_z : sequence of float, optional
        Rib planes to mark (m); default the paper prototype's; ``()`` for none.
    pixel : float, optional
        Pixel size (m); default about four points per pixel, between 1 and 10 cm.
    title : str, optional
        The whole title; default the range, point count and pixel size, led by ``name``.
    name : str, optional
        The measured data's name (campaign, scans) leading the default title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    range_mm = positive(range_mm, "range_mm")
    px = _pixels(points_reference, deviation_m, analyzed, pixel)
    return _deviation_map(px, px.mean_mm(), range_mm, rib_z, title, name)


def _deviation_map(px: _Pixels, img, range_mm: float, rib_z, title, name):
    """:func:`deviation_map` of the binned points ``px`` with their pixel means ``img`` (mm)."""
    return _draw_deviation_map(img, px.frame(), range_mm, _rib_z(rib_z), title, name)


def _rib_z(rib_z) -> tuple[float, ...]:
    """The rib planes to mark (m): ``rib_z``, default the paper prototype's."""
    return tuple(float(z) for z in (_default_rib_z() if rib_z is None else rib_z))


def _draw_deviation_map(img, frame: dict, range_mm: float, rib_z, title, name):
    """The deviation map of the pixel means ``img`` (mm) in ``frame`` (:meth:`_Pixels.frame`)."""
    extent = frame["extent"]
    fig = new_figure(*frame["size"])
    ax = fig.add_subplot(1, 1, 1)
    ax.set_facecolor("0.15")
    im = ax.imshow(
        img,
        origin="lower",
        extent=extent,
        cmap="turbo",
        vmin=-range_mm,
        vmax=range_mm,
        interpolation="nearest",
        aspect="equal",
    )
    _mark_ribs(ax, rib_z, extent)
    cb = fig.colorbar(im, ax=ax, extend="both", fraction=0.03, pad=0.02)
    cb.set_label("deviation (mm)")
    ax.set_xlabel("z (m) — seen from behind")
    ax.set_ylabel("y (m)")
    points, pixel = frame["points"], frame["pixel"]
    set_title(
        ax,
        title
        or titled(
            name, f"deviation from the reference, ±{range_mm:g} mm ({points:,} points, {pixel * 100:g} cm pixels)"
        ),
    )
    fig.tight_layout()
    return fig


def deviation_histogram(
    deviation_m, analyzed=None, *, range_mm: float = 20.0, bins: int = HISTOGRAM_BINS, name: str | None = None
):
    """Histogram of the analysed deviations (mm) with the Gaussian of their mean and σ.

    Counts beyond ``±range_mm`` are not drawn but stated in the legend (the statistics include
    them). ``name``: the measured data's name, leading the title.
    """
    range_mm = positive(range_mm, "range_mm")
    d = np.asarray(deviation_m, dtype=np.float64)
    a = np.isfinite(d) if analyzed is None else (np.asarray(analyzed, dtype=bool) & np.isfinite(d))
    if not a.any():
        raise InputError("analyzed", "no analysed point to draw")
    return _deviation_histogram(d[a] * 1e3, range_mm, bins, name)


def _deviation_histogram(d, range_mm: float, bins: int, name):
    """:func:`deviation_histogram` of the analysed deviations ``d`` (mm)."""
    return _draw_deviation_histogram(_histogram(d, range_mm, bins), range_mm, name)


def _histogram(d, range_mm: float, bins: int) -> dict:
    """What the histogram of the deviations ``d`` (mm) shows: counts per bin over ``±range_mm``,
    the edges, the points, their mean and σ (mm) and how many lie beyond the range."""
    edges = np.linspace(-range_mm, range_mm, bins + 1)
    counts, _ = np.histogram(d, bins=edges)
    return {
        "counts": counts,
        "edges": edges,
        "points": int(d.size),
        "mean_mm": float(d.mean()),
        "sigma_mm": float(d.std()),
        "outside": int(np.sum(np.abs(d) > range_mm)),
    }


def _draw_deviation_histogram(h: dict, range_mm: float, name):
    """The histogram figure of ``h`` (:func:`_histogram`)."""
    mu, sigma, n, edges = h["mean_mm"], h["sigma_mm"], h["points"], h["edges"]
    fig = new_figure(7.5, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    width = edges[1] - edges[0]
    # one filled step outline, not a patch per bin: the same bars, a fraction of the drawing
    steps = ax.stairs(h["counts"], edges, fill=True, color="0.55", label="deviations")
    x = np.linspace(-range_mm, range_mm, 600)
    handles = []
    if sigma > 0:
        g = n * width * np.exp(-0.5 * ((x - mu) / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
        handles += ax.plot(x, g, color="C3", lw=1.5, label=f"Gaussian μ = {mu:.3f} mm, σ = {sigma:.3f} mm")
    outside = h["outside"]
    if outside:
        handles += ax.plot([], [], " ", label=f"{outside:,} points beyond ±{range_mm:g} mm not drawn")
    ax.set_xlabel("deviation (mm)")
    ax.set_ylabel("points per bin")
    set_title(ax, titled(name, f"deviations of {n:,} analysed points"))
    ax.legend(handles=[*handles, steps], loc="upper left", fontsize=8)  # the bars last, as a bar chart's
    fig.tight_layout()
    return fig


def exceedance_map(
    points_reference,
    deviation_m,
    analyzed=None,
    *,
    uncertainty_mm: float = MEASUREMENT_SIGMA_MM,
    k: float = EXCEEDANCE_K,
    rib_z=None,
    pixel: float | None = None,
    name: str | None = None,
):
    """Where |deviation| exceeds ``k`` σ of the measurement uncertainty (§3.2.1: beyond 3σ a deviation is
    a real deformation with 99.7 % confidence; the paper's σ ≈ 3.2 mm gives 9.6 mm).

    Grey: pixels with analysed points all within ``±k σ``; red: a point above ``+k σ``; blue: below
    ``−k σ``; purple: both.
    """
    uncertainty_mm = positive(uncertainty_mm, "uncertainty_mm")
    k = positive(k, "k")
    return _exceedance_map(_pixels(points_reference, deviation_m, analyzed, pixel), uncertainty_mm, k, rib_z, name)


def _exceedance_map(px: _Pixels, uncertainty_mm: float, k: float, rib_z, name):
    """:func:`exceedance_map` of the binned points ``px``."""
    return _draw_exceedance_map(*_exceedance(px, uncertainty_mm, k), px.frame(), k, _rib_z(rib_z), name)


def _exceedance(px: _Pixels, uncertainty_mm: float, k: float):
    """The exceedance image of ``px`` (``(ny, nz, 3)`` RGB), the limit ``k σ`` (mm) and the points
    above ``+k σ`` and below ``−k σ``."""
    idx, shape, d = px.index, px.shape, px.d_mm
    limit = k * uncertainty_mm
    m = shape[0] * shape[1]
    cover = np.bincount(idx, minlength=m) > 0
    pos = np.bincount(idx[d > limit], minlength=m) > 0
    neg = np.bincount(idx[d < -limit], minlength=m) > 0
    rgb = np.full((m, 3), 0.15)
    rgb[cover] = 0.8
    rgb[pos & ~neg] = (0.85, 0.1, 0.1)
    rgb[neg & ~pos] = (0.1, 0.3, 0.9)
    rgb[pos & neg] = (0.6, 0.1, 0.7)
    return rgb.reshape(shape + (3,)), limit, int(np.sum(d > limit)), int(np.sum(d < -limit))


def _draw_exceedance_map(rgb, limit: float, n_pos: int, n_neg: int, frame: dict, k: float, rib_z, name):
    """The exceedance figure of the image ``rgb`` (:func:`_exceedance`) in ``frame``."""
    extent = frame["extent"]
    fig = new_figure(*frame["size"])
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(rgb, origin="lower", extent=extent, interpolation="nearest", aspect="equal")
    _mark_ribs(ax, rib_z, extent)
    ax.set_xlabel("z (m) — seen from behind")
    ax.set_ylabel("y (m)")
    set_title(
        ax, titled(name, f"|deviation| > {k:g}σ = {limit:.1f} mm: {n_pos:,} points above (red), {n_neg:,} below (blue)")
    )
    fig.tight_layout()
    return fig


def save_deviation_maps(
    out_dir,
    points_reference,
    result,
    *,
    ranges_mm=PAPER_RANGES_MM,
    uncertainty_mm: float = MEASUREMENT_SIGMA_MM,
    rib_z=None,
    pixel: float | None = None,
    name: str | None = None,
) -> list[Path]:
    """Write the inspection figures of ``result`` (an :class:`~troughscan.inspection.InspectionResult`)
    for the aligned points into ``out_dir``: ``deviation_map_{R}mm.png`` for each range,
    ``deviation_histogram.png`` and ``deviation_3sigma.png``, each title led by ``name`` (the
    measured data's name). Returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    jobs = deviation_map_jobs(
        points_reference,
        result,
        ranges_mm=ranges_mm,
        uncertainty_mm=uncertainty_mm,
        rib_z=rib_z,
        pixel=pixel,
        name=name,
    )
    return write_figures(out, jobs)


def deviation_map_jobs(
    points_reference,
    result,
    *,
    ranges_mm=PAPER_RANGES_MM,
    uncertainty_mm: float = MEASUREMENT_SIGMA_MM,
    rib_z=None,
    pixel: float | None = None,
    name: str | None = None,
) -> list[FigureJob]:
    """The figures of :func:`save_deviation_maps` as jobs (:mod:`troughscan.io.figure_jobs`), in
    its order: the points binned here, once; each job holds its pixel image, not the points."""
    ranges_mm = [positive(r, "ranges_mm") for r in ranges_mm]
    uncertainty_mm = positive(uncertainty_mm, "uncertainty_mm")
    # the points binned once for every map (the full study's clouds hold millions)
    px = _pixels(points_reference, result.deviation, result.analyzed, pixel)
    img, frame, ribs = px.mean_mm(), px.frame(), _rib_z(rib_z)
    jobs = [
        FigureJob((f"deviation_map_{r:g}mm.png",), _draw_deviation_map, (img, frame, r, ribs, None, name))
        for r in ranges_mm
    ]
    top = max(ranges_mm)
    h = _histogram(px.d_mm, top, HISTOGRAM_BINS)
    jobs.append(FigureJob(("deviation_histogram.png",), _draw_deviation_histogram, (h, top, name)))
    ex = _exceedance(px, uncertainty_mm, EXCEEDANCE_K)
    jobs.append(FigureJob(("deviation_3sigma.png",), _draw_exceedance_map, (*ex, frame, EXCEEDANCE_K, ribs, name)))
    return jobs
