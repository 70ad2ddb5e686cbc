"""The surface stage's folder: ``surface.json``, ``surface.npz``, ``surface_model.npz`` and figures
(deviation map, its σ, SDx and SDy maps in mrad, per-bay bars), written by :func:`write_outputs`
for the CLI and for any caller with a model (mirrors :func:`troughscan.cli.focus.write_outputs`).

Units: the JSON in millimetres and mrad with the unit in every key; the NPZ in metres and m/m
(``*_mrad`` arrays in mrad); the maps over the aperture y (m) and the length z (m).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..io._atomic import atomic_path
from ..io.figure_jobs import FigureJob, write_figures
from ..io.figures import new_figure, set_title, titled

__all__ = ["save_surface_figures", "surface_figure_jobs", "write_outputs"]

FORMAT = "troughscan-surface/1"


def _map(ax, y, z, field, label, cmap, vmin=None, vmax=None, ribs=()):
    im = ax.imshow(
        field,
        origin="lower",
        aspect="auto",
        extent=(z[0], z[-1], y[0], y[-1]),
        cmap=cmap,
        vmin=vmin,
        vmax=vmax,
        interpolation="nearest",
    )
    for zr in ribs:
        ax.axvline(zr, color="k", lw=0.5, alpha=0.5)
    ax.set_xlabel("z along the collector (m)")
    ax.set_ylabel("aperture y (m)")
    ax.figure.colorbar(im, ax=ax, label=label)


def save_surface_figures(model, grids: dict, stats: dict, out_dir, *, name=None) -> dict[str, Path]:
    """Write the stage's PNG figures into ``out_dir``; return ``{figure: path}``."""
    paths = write_figures(out_dir, surface_figure_jobs(model, grids, stats, name=name))
    return {p.stem.removeprefix("surface_"): p for p in paths}


def surface_figure_jobs(model, grids: dict, stats: dict, *, name=None) -> list[FigureJob]:
    """The figures of :func:`save_surface_figures` as jobs (:mod:`troughscan.io.figure_jobs`): each
    map holds its grid (mm or mrad), the bars their bays' statistics."""
    y, z = grids["y"], grids["z"]
    ribs = tuple(float(r) for r in model.collector.rib_z)
    specs = [
        ("deviation", 1e3 * grids["deviation"], "d (mm, + toward the focus)", "RdBu_r", True, "normal deviation, mean"),
        ("deviation_sigma", 1e3 * grids["deviation_sigma"], "σ of d (mm)", "viridis", False, "σ of the deviation"),
        ("sdx", grids["sdx_mrad"], "SDx (mrad)", "RdBu_r", True, "transverse slope deviation SDx, mean"),
        ("sdy", grids["sdy_mrad"], "SDy (mrad)", "RdBu_r", True, "axial slope deviation SDy, mean"),
    ]
    jobs = []
    for key, F, label, cmap, symmetric, title in specs:
        if symmetric:
            lim = float(np.nanpercentile(np.abs(F), 99.5)) or 1.0
            vmin, vmax = -lim, lim
        else:
            vmin, vmax = 0.0, None
        args = (y, z, F, label, cmap, vmin, vmax, ribs, titled(name, title))
        jobs.append(FigureJob((f"surface_{key}.png",), _draw_map, args))
    jobs.append(FigureJob(("surface_bays.png",), _draw_bays, (stats["bays"], name)))
    return jobs


def _draw_map(y, z, field, label, cmap, vmin, vmax, ribs, title, fontsize=None):
    """A 9 × 4 in figure of :func:`_map` of ``field`` under ``title``."""
    fig = new_figure(9.0, 4.0)
    ax = fig.subplots()
    _map(ax, y, z, field, label, cmap, vmin, vmax, ribs)
    set_title(ax, title, **({} if fontsize is None else {"fontsize": fontsize}))
    fig.tight_layout()
    return fig


def _draw_bays(bays: list[dict], name):
    """The bars of RMS SDx and SDy ± 1σ per bay (mrad)."""
    fig = new_figure(8.0, 4.0)
    ax = fig.subplots()
    x = np.arange(len(bays))
    for off, key, lab in ((-0.2, "sdx", "SDx"), (0.2, "sdy", "SDy")):
        v = [b[f"{key}_rms_mrad"] for b in bays]
        e = [b[f"{key}_rms_sigma_mrad"] for b in bays]
        ax.bar(x + off, v, 0.4, yerr=e, capsize=3, label=f"RMS {lab} ± 1σ")
    ax.set_xticks(x, [f"bay {b['bay']}\n{b['z_from_m']:g}…{b['z_to_m']:g} m" for b in bays], fontsize=7)
    ax.set_ylabel("RMS slope deviation (mrad)")
    set_title(ax, titled(name, "slope deviation per bay (between ribs)"))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def _grids(model, spacing):
    g = model.grid(spacing)
    s_d, s_y, s_z = model.grid_sigma(spacing)
    c = model._cos_phi(g.y)[:, None]
    return {
        "y": g.y,
        "z": g.z,
        "deviation": g.deviation,
        "deviation_sigma": s_d,
        "slope_y": g.slope_y,
        "slope_y_sigma": s_y,
        "slope_z": g.slope_z,
        "slope_z_sigma": s_z,
        "sdx_mrad": 1e3 * c * g.slope_y,
        "sdx_sigma_mrad": 1e3 * c * s_y,
        "sdy_mrad": 1e3 * g.slope_z,
        "sdy_sigma_mrad": 1e3 * s_z,
    }


def write_outputs(
    stage_or_dir,
    model,
    *,
    name: str | None = None,
    tolerance_mrad: float = 3.0,
    samples: int = 64,
    seed: int = 0,
    spacing: float = 0.05,
    strip_z=None,
    writer=None,
    figures: bool = True,
) -> dict[str, Path]:
    """Write a surface stage folder and return the paths written by kind.

    ``stage_or_dir``: a run or stage folder (its ``path`` gets the files and its ``results`` the
    headline numbers, as the other stages' ``write_outputs``) or a plain directory. Files:
    ``surface.json`` (kernel, hyperparameters, SDx/SDy RMS with σ for the module and per bay, the
    fraction above ``tolerance_mrad``, focal length per strip at ``strip_z`` (default the paper's
    strips), the coverage note), ``surface.npz`` (the grid at ``spacing``: y, z, mean, σ, slopes
    with σ, SDx/SDy in mrad), ``surface_model.npz`` (:meth:`SurfaceModel.save`) and PNG figures.
    σ's of the statistics and focal lengths from ``samples`` posterior samples with ``seed``.
    ``writer``: a :class:`~troughscan.io.figure_pool.FigureWriter` that renders and writes the
    figures (its pool's workers, at its ``finish``); default here, now. ``figures=False``: no
    figures drawn or written."""
    from ..focus.strips import PAPER_STRIP_Z

    folder = getattr(stage_or_dir, "path", None)
    out = Path(folder if folder is not None else stage_or_dir)
    out.mkdir(parents=True, exist_ok=True)
    stats = model.statistics(tolerance_mrad, samples=samples, seed=seed, spacing=spacing)
    zs = np.asarray(PAPER_STRIP_Z if strip_z is None else strip_z, dtype=np.float64)
    zs = zs[np.abs(zs) <= model.collector.length / 2]
    focal = model.focal_length(zs, samples=samples, seed=seed).to_dict() if zs.size else {"strips": []}
    grids = _grids(model, spacing)
    jobs = surface_figure_jobs(model, grids, stats, name=name) if figures else []
    # with a writer's pool the figures render while the files below are written
    figures = writer.add(out, jobs) if writer is not None else None
    doc = {
        "format": FORMAT,
        "model": model.to_dict(),
        "statistics": stats,
        "focal_length": focal,
        "coverage_note": stats["coverage_note"],
    }
    paths = {"json": out / "surface.json", "npz": out / "surface.npz", "model": out / "surface_model.npz"}
    with atomic_path(paths["json"]) as tmp:
        Path(tmp).write_text(json.dumps(_finite(doc), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    with atomic_path(paths["npz"]) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, format=np.array(FORMAT), **grids)
    model.save(paths["model"])
    if figures is None:
        figures = write_figures(out, jobs)
    paths.update({p.stem.removeprefix("surface_"): p for p in figures})
    results = getattr(stage_or_dir, "results", None)
    if results is not None:
        mod = stats["module"]
        results.update(
            {
                "sdx_rms_mrad": mod["sdx_rms_mrad"],
                "sdx_rms_sigma_mrad": mod["sdx_rms_sigma_mrad"],
                "sdy_rms_mrad": mod["sdy_rms_mrad"],
                "sdy_rms_sigma_mrad": mod["sdy_rms_sigma_mrad"],
                "sdx_fraction_above_tolerance": mod["sdx_fraction_above_tolerance"],
                "tolerance_mrad": stats["tolerance_mrad"],
                "noise_sigma_mm": 1e3 * math.sqrt(model.noise_var),
                "cells_used": model.info.get("cells_used"),
                "fit_seconds": model.info.get("fit_seconds"),
            }
        )
    return paths


def _finite(value):
    """NaN/inf → None for strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    return value
