"""The optics stage's files: ``optics.json`` (the intercept factor, its uncertainty, the design's,
the loss, rays and rays/s, per strip and band, acceptance), its figures as PNG (flux on the
receiver, FDx map, γ per strip, acceptance curve), and — given the optical setup — the traced
surface exported for SolTrace (``<name>.stinput`` + ``.csi``) and Tonatiuh++ (``<name>.tnhpp`` +
``.obj``, ``.tnhpps``) so users continue in the tools they know; all written atomically
(troughscan.io)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..io._atomic import write_text_atomic
from ..io.figure_jobs import FigureJob, write_figures
from ..io.figures import new_figure, set_title, titled

__all__ = ["FIGURES", "figure_jobs", "save_figures", "write_outputs"]

#: The figure files, by kind.
FIGURES = {
    "flux": "optics_flux.png",
    "fdx": "optics_fdx.png",
    "strips": "optics_strips.png",
    "acceptance": "optics_acceptance.png",
}


def _strict(value):
    """``value`` with NaN/inf as None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_outputs(
    stage_or_dir, result, *, name: str | None = None, figures: bool = True, setup=None, writer=None
) -> dict[str, Path]:
    """Write ``optics.json`` and the figures of ``result`` (an
    :class:`~troughscan.optics.InterceptResult`) into ``stage_or_dir`` (a run/stage folder, whose
    ``results`` get the headline numbers, or a plain directory); ``name`` leads the figure titles
    and names the exports, written when ``setup`` (the :class:`~troughscan.optics.OpticalSetup`
    traced) is given. Returns the paths written by kind. ``writer``: a
    :class:`~troughscan.io.figure_pool.FigureWriter` that renders and writes the figures (its
    pool's workers, at its ``finish``); default here, now."""
    folder = getattr(stage_or_dir, "path", stage_or_dir)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    doc = _strict(result.to_dict())
    paths = {"json": folder / "optics.json"}
    write_text_atomic(paths["json"], json.dumps(doc, indent=2, allow_nan=False) + "\n")
    if figures and writer is not None:
        paths.update(zip(FIGURES, writer.add(folder, figure_jobs(result, name=name)), strict=True))
    elif figures:
        paths.update(save_figures(result, folder, name=name))
    if setup is not None:
        from ..io.soltrace import write_soltrace
        from ..io.tonatiuh import write_tonatiuh

        stem = name or result.grid.label or "surface"
        paths["soltrace"] = write_soltrace(folder / f"{stem}.stinput", result.grid, setup).stinput
        paths["tonatiuh"] = write_tonatiuh(folder / f"{stem}.tnhpp", result.grid, setup).scene
    results = getattr(stage_or_dir, "results", None)
    if results is not None:
        results.update(
            {
                k: doc[k]
                for k in (
                    "intercept_factor",
                    "intercept_factor_se",
                    "intercept_factor_sigma",
                    "intercept_factor_design",
                    "intercept_factor_loss",
                    "rays",
                    "rays_per_second",
                )
            }
        )
        results["acceptance_half_width_mrad"] = {k: v["half_width_mrad"] for k, v in doc["acceptance"].items()}
    return paths


def save_figures(result, folder, *, name: str | None = None) -> dict[str, Path]:
    """The four figures of the optics stage into ``folder``; returns their paths by kind."""
    paths = write_figures(folder, figure_jobs(result, name=name))
    return dict(zip(FIGURES, paths, strict=True))


def figure_jobs(result, *, name: str | None = None) -> list[FigureJob]:
    """The figures of :func:`save_figures` as jobs (:mod:`troughscan.io.figure_jobs`) in
    :data:`FIGURES`' order, each holding the arrays it draws."""
    label = result.grid.label or "surface"
    _, (s0, s1) = result.receiver.resolved(result.grid)
    g = result.grid
    flux = (result.flux_concentration, (s0, s1), label, float(result.gamma), name)
    fdx = (1e3 * result.fdx, (g.z[0], g.z[-1], g.y[0], g.y[-1]), label, 1e3 * result.receiver.diameter / 2, name)
    strips = (result.strip_z, result.strip_gamma, float(result.gamma_design), label, name)
    acc = [(a.level, a.half_width, a.plus) for a in result.acceptance]
    acceptance = (result.tracking_errors, result.gamma_tracking, acc, label, name)
    draws = {"flux": (_draw_flux, flux), "fdx": (_draw_fdx, fdx), "strips": (_draw_strips, strips)}
    draws["acceptance"] = (_draw_acceptance, acceptance)
    return [FigureJob((FIGURES[k],), *draws[k]) for k in FIGURES]


def _draw_flux(c, span, label, gamma, name):
    """The concentration ``c`` on the receiver over ``span`` (m along it) × ±180°."""
    fig = new_figure(8.0, 4.5)
    ax = fig.add_subplot()
    im = ax.imshow(c, origin="lower", aspect="auto", extent=(span[0], span[1], -180, 180), cmap="inferno")
    fig.colorbar(im, ax=ax, label="local concentration (flux / DNI)")
    ax.set_xlabel("position along the receiver (m)")
    ax.set_ylabel("angle around the tube (°, 0 facing the vertex)")
    set_title(ax, titled(name, f"flux on the receiver ({label}), γ = {gamma:.4f}"))
    return fig


def _draw_fdx(fdx, extent, label, radius_mm, name):
    """The focus deviation map ``fdx`` (mm) over ``extent`` (z0, z1, y0, y1; m)."""
    fig = new_figure(8.0, 4.5)
    ax = fig.add_subplot()
    lim = max(float(np.abs(fdx).max()), 1e-3)
    im = ax.imshow(fdx, origin="lower", aspect="auto", extent=extent, cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax, label="FDx (mm)")
    ax.set_xlabel("z (m)")
    ax.set_ylabel("aperture y (m)")
    set_title(ax, titled(name, f"focus deviation FDx ({label}); receiver radius {radius_mm:g} mm"))
    return fig


def _draw_strips(strip_z, strip_gamma, gamma_design, label, name):
    """γ per strip against the strip centres (m), with the design's γ."""
    fig = new_figure(8.0, 4.0)
    ax = fig.add_subplot()
    ax.plot(strip_z, strip_gamma, "o-", label=label)
    ax.axhline(gamma_design, color="0.5", ls="--", label=f"design γ = {gamma_design:.4f}")
    ax.set_xlabel("strip centre z (m)")
    ax.set_ylabel("intercept factor γ")
    ax.legend()
    set_title(ax, titled(name, "intercept factor per strip along the collector"))
    return fig


def _draw_acceptance(tracking_errors, gamma_tracking, acceptance, label, name):
    """γ against the tracking error (rad), with each ``(level, half width, plus)`` of
    ``acceptance`` (fraction of the peak, rad, rad) marked."""
    fig = new_figure(8.0, 4.0)
    ax = fig.add_subplot()
    if tracking_errors.size:
        ax.plot(1e3 * tracking_errors, gamma_tracking, "o-", label=label)
        peak = float(np.max(gamma_tracking))
        for level, half_width, plus in acceptance:
            ax.axhline(level * peak, color="0.6", ls=":", lw=1)
            ax.annotate(f"{round(100 * level)} %: ±{1e3 * half_width:.2f} mrad", (1e3 * plus, level * peak), fontsize=8)
    ax.set_xlabel("tracking error (mrad)")
    ax.set_ylabel("intercept factor γ")
    if tracking_errors.size:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no acceptance curve traced", transform=ax.transAxes, ha="center")
    set_title(ax, titled(name, "acceptance: γ against tracking error"))
    return fig
